"""One closed-loop episode: a controller, sampled with a zero-order hold, against the MuJoCo hull.

The controller sees only the task's observations (pitch, pitch rate, reference) and returns the
stern-plane command; it never touches the physics. Every control step can go to an MCAP run log;
every physics step is recorded for the metrics, which use the same definitions as the linear layer
(:func:`auvmj.linear.metrics.signal_metrics`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from auvmj.errors import AuvmjWarning, Field, InputError, UnstableDesignError
from auvmj.linear.closed_loop import loop_stability
from auvmj.linear.metrics import (
    SETTLING_BAND,
    StepMetrics,
    TrackingMetrics,
    check_step_amplitude,
    metrics_dict,
    signal_metrics,
    tracking_metrics,
)
from auvmj.outputs import enter_held
from auvmj.runlog.format import LogGeometry
from auvmj.runlog.write import RunLogWriter, RunMessages, check_log_path
from auvmj.sim.environment import (
    Timing,
    control_timing,
    default_control_rate_hz,
    make_environment,
    substeps,
)
from auvmj.sim.physics import HINGE_JOINT, PITCH_JOINT, RECORD_FIELDS, Recorder
from auvmj.sim.setup import EpisodeConfig, conditions, fingerprints, model_for, vehicle_model
from auvmj.sim.task import PitchStep, check_step
from controllers import Controller, is_python_law
from controllers.discrete import DISCRETISATION, DiscreteController
from controllers.law import LawRunner

# Every physics step is kept for the metrics. 5 million (83 min at 1 kHz) bounds a run's memory to
# about MEMORY_BYTES_PER_STEP bytes per physics step, 0.45 GB at the cap: benchmarks/bench_memory.py
# measured the Python heap's peak over a whole 300 s ideal-mode run (recording, decoding, metrics) at
# 85 B/step and the growth of the process's peak RSS at 90 B/step (before the compact recorder: 920 MB
# for 3.6 million steps, 255 B/step); the episode keeps 40 B/step (its five signals).
MAX_PHYSICS_STEPS = 5_000_000
MEMORY_BYTES_PER_STEP = 90
PROGRESS_STEPS = 2000
MIN_SAMPLES_PER_PERIOD = 10  # control samples per period of a sine reference, at least  # physics steps between progress(fraction) calls


class SaturationWarning(AuvmjWarning):
    """The requested pitch step needs more stern plane in steady state than the plane has."""


class UnstableLoopWarning(AuvmjWarning):
    """An unstable linear loop run anyway (``allow_unstable``)."""




@dataclass
class Episode:
    config: EpisodeConfig
    control_rate_hz: float
    physics_timestep_s: float
    # per physics step: RECORD_FIELDS, plus theta_ref (rad) and disturbance (N m, held from t)
    signals: dict[str, np.ndarray]
    metrics: StepMetrics | None  # step metrics; None for a reference other than a step
    saturated: bool  # the command reached the stern-plane limit at some control step
    tracking: TrackingMetrics | None = None  # tracking and actuator figures after the transient
    # per control step: t, theta and q (true), theta_measured and q_measured (what the controller saw)
    observed: dict[str, np.ndarray] | None = None
    log_path: Path | None = None
    # depth keeping: the depth's tracking figures after the transient (m), and the speed's (m/s)
    depth_figures: dict | None = None

    def metrics_dict(self) -> dict:
        out = metrics_dict(self.metrics, self.tracking)
        return {**out, **self.depth_figures} if self.depth_figures else out




def check_holdable(amplitude_rad: float, model) -> float:
    """Warn (SaturationWarning) when the step cannot be held in steady state; return the largest holdable pitch."""
    from auvmj.vehicle.calibration import max_holdable_pitch_rad

    own = getattr(model, "max_holdable_pitch_rad", None)  # a vehicle of its own (auvmj.vehicle.registry)
    largest = own() if own is not None else max_holdable_pitch_rad(model.plant, model.vehicle)
    if abs(amplitude_rad) > largest:
        warnings.warn(
            f"a {math.degrees(amplitude_rad):.3g} deg step needs more than the stern plane's "
            f"+-{math.degrees(model.deflection_limit_rad):.3g} deg in steady state: the largest holdable pitch is "
            f"{math.degrees(largest):.3g} deg ({largest:.4g} rad); the run goes on and will saturate",
            SaturationWarning,
            stacklevel=3,
        )
    return largest


MODEL_FILE = Path(__file__).resolve().parents[2] / "models" / "auv_pitch" / "auv_pitch.xml"


def _model_path(model) -> str:
    """The committed model file when the run used exactly it, else how the MJCF was made."""
    name = getattr(model, "name", None)  # a vehicle of auvmj.vehicle.registry
    if name is not None:
        return model.source
    try:
        if MODEL_FILE.read_text() == model.xml:
            return "models/auv_pitch/auv_pitch.xml"
    except OSError:
        pass
    return f"generated by auvmj.calibration.build_model(mode={model.mode!r}) for plant {model.plant}"


def log_geometry(vehicle, m: mujoco.MjModel) -> LogGeometry:
    """What the Foxglove scene draws: sizes from the vehicle description, the sense in which each
    joint turns from the model ``m``'s joint axes (so the drawing turns the way the model does)."""

    def axis_y(joint: str) -> float:
        return float(np.sign(m.jnt_axis[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)][1]))

    hinge_x, _, hinge_z = vehicle.stern_plane_hinge_pos_m
    chord_half, span_half, thickness_half = vehicle.stern_plane_half_size_m
    depth = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "depth")  # a vehicle free in heave knows its depth
    trim_depth = 0.0
    if depth >= 0 and (key := mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "trim")) >= 0:
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, key)
        mujoco.mj_forward(m, d)
        trim_depth = max(0.0, float(d.sensordata[m.sensor_adr[depth] + 2]))
    return LogGeometry(
        hull_length=vehicle.hull_length_m,
        hull_diameter=vehicle.hull_diameter_m,
        hinge_x=hinge_x,
        hinge_z=hinge_z,
        plane_chord=2 * chord_half,
        plane_span=2 * span_half,
        plane_thickness=2 * thickness_half,
        pitch_axis_y=axis_y(PITCH_JOINT),
        plane_axis_y=axis_y(HINGE_JOINT),
        trim_depth=trim_depth,
    )


def nominal_motion(t_s: float, theta: float, speed_m_s: float) -> tuple[float, float, float, float]:
    """The log's motion of the paper's hull on a hinge, which does not move: drawn advancing along x at its
    nominal speed at constant depth, ``(x, depth, speed, alpha)`` = (speed t, 0, speed, theta), the angle of
    attack of a hull pitched by theta in a horizontal flow (m, m, m/s, rad)."""
    return speed_m_s * t_s, 0.0, speed_m_s, theta


def controller_file_fingerprint(controller: Controller) -> dict[str, str]:
    """``{"controller": "sha256 path"}`` of the file a user's controller class was imported from
    (``path/to/file.py:Class``); empty for a built-in one or a module's: what a log records of a run that
    has no scenario (the studies' runs) so that it names every file it read."""
    import sys

    from controllers import resolve

    module = sys.modules.get(type(controller).__module__)
    path = getattr(module, "__file__", None)
    if path is None or resolve.module_name(path) != module.__name__:  # not a file the resolver imported
        return {}
    try:
        return {"controller": f"{hashlib.sha256(Path(path).read_bytes()).hexdigest()} {Path(path).resolve()}"}
    except OSError:
        return {}


def _run_metadata(config: EpisodeConfig, controller: Controller, rate: float, dt: float, model, *,
                  moves: bool = False) -> dict:
    """The caller's records of a run's log; ``moves``: the vehicle is free in surge and heave (its motion in
    the log is simulated, not the nominal motion of a hull on a hinge)."""
    xml = model.xml.encode()
    s = config.scenario
    described = not config.paper_question  # the paper's question: its auvmj.run record says it all
    # the files the run read: its scenario's, or for the paper's question a controller from a file
    inputs = fingerprints(s) if described else controller_file_fingerprint(config.controller)
    return {
        "auvmj.run": {
            "controller": controller.id,
            "controller_title": controller.title,
            "params": json.dumps(controller.params(), sort_keys=True),
            "discretisation": "none (a Python law)" if is_python_law(controller) else DISCRETISATION,
            "anti_windup": json.dumps(config.anti_windup),
            "mode": config.mode,
            "amplitude_rad": repr(float(config.amplitude_rad)),
            "step_time_s": repr(float(config.step_time_s)),
            "duration_s": repr(float(config.duration_s)),
            "control_rate_hz": repr(float(rate)),
            "physics_timestep_s": repr(float(dt)),
            "metrics_u": "delta_cmd",
            "settling_band": repr(SETTLING_BAND),
            # "depth step" etc. for depth keeping: the log's pitch signals are not the depth response
            "reference_kind": f"depth {s.reference.kind}" if s.reference.is_depth else s.reference.kind,
            "transient_s": repr(float(config.transient_s)),
            "deflection_limit_rad": repr(float(model.deflection_limit_rad)),
            "rate_limit_rad_s": repr(float(model.vehicle.servo.rate_limit_rad_s)) if config.mode == "realistic"
            else "none",
            "vehicle": getattr(model, "name", None) or "paper",  # a vehicle file: its name (its path: auvmj.model)
            # how the log's x_m, depth_m, speed_m_s and alpha were obtained (auvmj.runlog.format)
            "motion": "simulated" if moves else
            f"nominal: a hull on a hinge, drawn advancing at {float(model.vehicle.forward_speed_m_s)!r} m/s at "
            "constant depth",
        },
        **({"auvmj.scenario": {"toml": s.to_toml()}} if described else {}),
        # the files the scenario read, by content: a run repeated from the log refuses one that changed
        **({"auvmj.inputs": inputs} if inputs else {}),
        "auvmj.model": {
            "path": _model_path(model),
            "sha256": hashlib.sha256(xml).hexdigest(),
            "timestep_s": repr(float(dt)),
        },
        "auvmj.calibration": {k: repr(float(v)) if isinstance(v, (int, float)) else str(v)
                              for k, v in sorted(model.params_dict().items())},
    }


def check_episode(config: EpisodeConfig, model) -> Timing:
    """Every check a run makes before it builds anything; returns the episode's :class:`Timing`.

    The step (:func:`~auvmj.sim.task.check_step`, and the metrics' floor
    :func:`~auvmj.linear.metrics.check_step_amplitude`), the timing (:func:`control_timing`, at most
    :data:`MAX_PHYSICS_STEPS`), and the stability of the linear loop of the model's plant with the
    controller's law (:func:`~auvmj.linear.closed_loop.require_stable`) unless ``allow_unstable``
    (a Python law has no linear law to check: it runs, and stops with an error if the hull diverges).
    Commands call it for every run before the first starts. Its errors name the config's fields as
    :class:`~auvmj.errors.Field` s; a command renames them once to its flags
    (:meth:`~auvmj.errors.AuvmjError.renamed`).
    """
    dt = float(model.timestep)
    rate = config.control_rate_hz or default_control_rate_hz(config.mode, dt)
    timing = control_timing(config.duration_s, rate, dt, max_physics_steps=MAX_PHYSICS_STEPS)
    ref = config.scenario.reference
    if ref.kind == "sine" and ref.period_s * rate < MIN_SAMPLES_PER_PERIOD:
        # a sine at or above the control rate's reach aliases (period_s = 0.001 is 0 at every sample)
        raise InputError(
            f"reference.period_s = {ref.period_s!r} s is {ref.period_s * rate:.3g} control periods at the control rate "
            f"{rate:g} Hz: a sine needs at least {MIN_SAMPLES_PER_PERIOD} samples per period to be tracked (a longer "
            "period, or a faster control rate)")
    if ref.is_step:  # another reference: checked in the scenario
        check_step(config.amplitude_rad, config.step_time_s, config.duration_s)
        check_step_amplitude(config.amplitude_rad, Field("amplitude_rad"))  # the run's metrics
    if is_python_law(config.controller):
        return timing
    stability = loop_stability(model.plant, config.controller)
    if not stability.stable:
        if not config.allow_unstable:
            raise UnstableDesignError.of_fields(f"{stability.message}; ", Field("allow_unstable", "allow_unstable=True"),
                                                " runs it anyway")
        warnings.warn(
            f"{stability.message}; running it anyway: the run stops with an error if the hull diverges",
            UnstableLoopWarning,
            stacklevel=1,  # one place: the command's check and the runner's give one line
        )
    return timing


def episode_tracking(config: EpisodeConfig, model, signals: dict[str, np.ndarray]) -> TrackingMetrics | None:
    """The tracking and actuator figures of an episode's physics-rate signals (t, theta, theta_ref,
    delta); None when the episode is no longer than the transient (no window to measure)."""
    if config.duration_s <= config.transient_s:
        return None
    return tracking_metrics(
        signals["t"], signals["theta"], signals["theta_ref"], signals["delta"],
        transient_s=config.transient_s, limit_rad=model.deflection_limit_rad,
        rate_limit_rad_s=model.vehicle.servo.rate_limit_rad_s if config.mode == "realistic" else None,
    )




class EpisodeRunner:
    """Builds the environment and the sampled controller once; :meth:`run` runs an episode from trim.

    Repeated runs of one runner give identical results: every episode starts from the trim keyframe
    with a reset controller, and nothing in the loop is random.
    """

    def __init__(self, config: EpisodeConfig, *, model=None) -> None:
        self.config = config
        self.model = model_for(config, model)  # a scenario's [plant] and [servo]
        self.timing = check_episode(config, self.model)
        self.conditions = conditions(config, self.model)
        self.env = make_environment(
            self.model.xml,
            amplitude_rad=config.amplitude_rad,
            duration_s=config.duration_s,
            step_time_s=config.step_time_s,
            control_rate_hz=config.control_rate_hz,
            mode=config.mode,
            conditions=self.conditions,
        )
        self.physics_timestep_s = self.env.physics.timestep()
        self.control_rate_hz = config.control_rate_hz or default_control_rate_hz(config.mode, self.physics_timestep_s)
        self.substeps = self.timing.substeps
        period = self.substeps * self.physics_timestep_s
        if is_python_law(config.controller):
            self.controller = LawRunner(config.controller, period, limit=self.model.deflection_limit_rad)
        else:
            self.controller = DiscreteController(config.controller, period, limit=self.model.deflection_limit_rad,
                                                 anti_windup=config.anti_windup)
        self.depth_loop = None
        s = config.scenario
        if s.reference.is_depth:  # depth keeping: the outer loop around the pitch controller
            from controllers.depth import DepthLoop

            if not self.env.physics.has_depth:
                raise InputError(f"a depth reference needs a vehicle free in heave with a depth sensor; vehicle "
                                 f"{s.vehicle!r} pitches on a hinge: use vehicle = \"remus100\"")
            loop = s.depth_loop
            self.depth_loop = DepthLoop(loop.kp_rad_per_m, loop.ki_rad_per_m_s, math.radians(loop.pitch_limit_deg),
                                        period)

    def run(
        self, log_path: str | Path | None = None, *, overwrite: bool = False,
        progress: Callable[[float], None] | None = None, live=None,
        exogenous: Callable[[int, float], float] | None = None,
    ) -> Episode:
        """Run one episode; write its MCAP log to ``log_path`` if given (checked before the run starts;
        an existing file there is replaced only with ``overwrite``).

        ``progress(fraction)`` is called about every :data:`PROGRESS_STEPS` physics steps and at the end.
        ``live``: an :class:`auvmj.runlog.live.LiveView` that streams the log's messages as the run goes and
        paces it (with or without a log file).
        ``exogenous(k, u)``: the command the plane is sent at control step k in place of the controller's
        ``u`` (the loop engine's form of the batched engine's seam: ``auvmj margins`` adds its sine there).
        """
        config, model, env = self.config, self.model, self.env
        if log_path is not None:
            log_path = check_log_path(log_path, overwrite=overwrite)
        check_holdable(config.amplitude_rad, model)
        physics, controller = env.physics, self.controller
        recorder = Recorder(physics, self.timing.control_steps, self.substeps)
        # Everything allocated before the log file is opened: from its opening on, the with block below
        # owns it (an interrupt in between would leave its temporary file behind).
        task = env.task
        n_obs = self.timing.control_steps + 1
        depth_loop = self.depth_loop
        fields = ("t", "theta", "q", "theta_measured", "q_measured")
        if depth_loop is not None:  # the outer loop's inputs and its pitch command, per control step
            fields += ("depth", "depth_ref", "theta_ref", "speed", "alpha")
        observed = {name: np.zeros(n_obs) for name in fields}
        log = None
        if log_path is not None:
            metadata = _run_metadata(
                config, controller.controller, self.control_rate_hz, self.physics_timestep_s, model,
                moves=physics.has_depth,
            )
            geometry = log_geometry(model.vehicle, physics.model.ptr)
        with contextlib.ExitStack() as owned:
            if log_path is not None:  # the stack owns the log from its file's creation on
                log = enter_held(owned, lambda: RunLogWriter(log_path, geometry=geometry, metadata=metadata,
                                                             overwrite=overwrite))
            elif live is not None:  # the log's messages without the file
                log = owned.enter_context(RunMessages(log_geometry(model.vehicle, physics.model.ptr)))
            saturated = False
            controller.reset()
            if depth_loop is not None:
                depth_loop.reset()
            timestep = env.reset()
            physics.recorder = recorder
            action = np.zeros(1)
            # Log times on the exact control grid (step k at k * period): MuJoCo's accumulated
            # data.time drifts by a nanosecond or so over a few minutes of 1 ms steps.
            period = self.substeps * self.physics_timestep_s
            k = 0
            total = self.timing.control_steps
            stride = max(1, PROGRESS_STEPS // self.substeps)

            moments, n_sub = task.disturbance, self.substeps

            def moment_at(k: int) -> float:
                """The disturbance moment (N m) from control step k on (the last one at the end)."""
                return 0.0 if moments is None else float(moments[min(k * n_sub, moments.size - 1)])

            def observe(k: int, obs) -> tuple[float, float, float]:
                """Record the truth beside what the controller sees; return (theta_m, q_m, ref)."""
                theta_m, q_m = float(obs["pitch"][0]), float(obs["pitch_rate"][0])
                observed["t"][k] = k * period
                observed["theta"][k], observed["q"][k] = physics.pitch(), physics.pitch_rate()
                observed["theta_measured"][k], observed["q_measured"][k] = theta_m, q_m
                if depth_loop is None:
                    return theta_m, q_m, float(obs["pitch_reference"][0])
                depth, depth_ref = float(obs["depth"][0]), float(obs["depth_reference"][0])
                ref = depth_loop.step(depth_ref, depth)
                observed["depth"][k], observed["depth_ref"][k], observed["theta_ref"][k] = depth, depth_ref, ref
                observed["speed"][k], observed["alpha"][k] = physics.speed(), physics.angle_of_attack()
                return theta_m, q_m, ref

            pace = None
            if live is not None:
                live.attach(log)
                pace = live.pace
            nominal_speed = float(model.vehicle.forward_speed_m_s)
            moves = physics.has_depth

            def motion(k: int) -> tuple[float, float, float, float]:
                """The log's (x, depth, speed, alpha) at control step k (m, m, m/s, rad)."""
                return physics.motion() if moves else nominal_motion(k * period, observed["theta"][k], nominal_speed)

            try:
                while not timestep.last():
                    obs = timestep.observation
                    theta_m, q_m, ref = observe(k, obs)
                    u = controller.step(ref, theta_m, q_m)
                    saturated |= controller.saturated
                    if log is not None:
                        theta = observed["theta"][k]
                        log.log_step(k * period, theta, ref, observed["q"][k], u, float(obs["stern_plane_angle"][0]),
                                     ref - theta, theta_m, q_m, moment_at(k), *motion(k))
                        if pace is not None:
                            pace(k * period)
                    action[0] = u if exogenous is None else exogenous(k, u)
                    timestep = env.step(action)
                    k += 1
                    if progress is not None and k % stride == 0:
                        progress(k / total)
            finally:
                physics.recorder = None
            recorder.close(physics)
            obs = timestep.observation
            _, _, ref = observe(k, obs)
            if log is not None:  # the state at the end of the episode, under the last command held
                theta = observed["theta"][k]
                log.log_step(k * period, theta, ref, observed["q"][k], float(action[0]),
                             float(obs["stern_plane_angle"][0]), ref - theta, observed["theta_measured"][k],
                             observed["q_measured"][k], moment_at(k), *motion(k))
            signals = recorder.view()
            reference = task.reference_at(signals["t"])
            if depth_loop is not None:  # the outer loop's pitch command, held over each control period
                held = np.minimum(np.arange(signals["t"].size) // self.substeps, k)
                reference = observed["theta_ref"][held]
            if not config.paper_question:  # the paper's question keeps only the recorder's signals (memory)
                moments = task.disturbance
                held = signals["t"].size - 1
                signals["theta_ref"] = reference
                signals["disturbance"] = (np.zeros(held + 1) if moments is None
                                          else np.append(moments[:held], moments[held - 1]))
            metrics = None
            spec = task.reference_spec
            if depth_loop is not None and spec.kind == "step":  # the depth step's own figures (m)
                metrics = signal_metrics(
                    observed["t"][: k + 1], observed["depth"][: k + 1], amplitude=spec.amplitude_m,
                    u=signals["delta_cmd"][:: self.substeps][: k + 1], t_step=spec.time_s,
                )
            elif spec.is_step:
                metrics = signal_metrics(
                    signals["t"], signals["theta"], amplitude=config.amplitude_rad, u=signals["delta_cmd"],
                    t_step=config.step_time_s,
                )
            del recorder  # its buffer (32 bytes per physics step) is not needed past this point
            tracking = episode_tracking(config, model, {**signals, "theta_ref": reference})
            written = log.finish(metrics_dict(metrics, tracking)) if log is not None else None
            if progress is not None:
                progress(1.0)
        depth_figures = None
        if depth_loop is not None:
            t_obs = observed["t"][: k + 1]
            after = t_obs >= config.transient_s
            error = (observed["depth_ref"] - observed["depth"])[: k + 1][after]
            speed = observed["speed"][: k + 1]
            depth_figures = {
                "depth_rms_error_m": float(np.sqrt(np.mean(error**2))) if error.size else None,
                "depth_max_abs_error_m": float(np.max(np.abs(error))) if error.size else None,
                "lowest_speed_m_s": float(np.min(speed)),
                "final_depth_m": float(observed["depth"][k]),
            }
        return Episode(
            depth_figures=depth_figures,
            config=config,
            control_rate_hz=self.control_rate_hz,
            physics_timestep_s=self.physics_timestep_s,
            signals=signals,
            metrics=metrics,
            saturated=bool(saturated),
            tracking=tracking,
            observed={name: values[: k + 1] for name, values in observed.items()},
            log_path=written,
        )


def write_episode_log(episode: Episode, path: str | Path, *, model=None, overwrite: bool = False) -> Path:
    """The MCAP run log of a finished episode, written from its recorded physics-rate signals.

    The same messages as :meth:`EpisodeRunner.run` logs while it runs (one per control step from the
    observations the controller saw, and the state at the end under the last command), from the same
    values: the signals hold every physics step, so the control steps are every ``substeps``-th
    sample. For episodes of the batched engine (:mod:`auvmj.sim.batch`); needs theta, q and delta.
    """
    path = check_log_path(path, overwrite=overwrite)
    config = episode.config
    if model is None:  # the calibrated paper vehicle in the episode's mode
        model = vehicle_model(mode=config.mode)
    s = episode.signals
    missing = [name for name in RECORD_FIELDS if name not in s]
    if missing:
        raise InputError(f"episode signals lack {', '.join(missing)}: record them to write a log")
    n = substeps(episode.control_rate_hz, episode.physics_timestep_s)
    task = PitchStep(config.amplitude_rad, step_time_s=config.step_time_s, duration_s=config.duration_s)
    period = n * episode.physics_timestep_s
    metadata = _run_metadata(config, config.controller.realisable(), episode.control_rate_hz,
                             episode.physics_timestep_s, model)
    geometry = log_geometry(model.vehicle, mujoco.MjModel.from_xml_string(model.xml))
    with contextlib.ExitStack() as owned:
        log = enter_held(owned, lambda: RunLogWriter(path, geometry=geometry, metadata=metadata, overwrite=overwrite))
        speed = float(model.vehicle.forward_speed_m_s)  # the batched engine runs the paper's hull on a hinge
        for k, i in enumerate(range(0, s["t"].size, n)):
            theta, ref = float(s["theta"][i]), task.reference(float(s["t"][i]))
            log.log_step(k * period, theta, ref, float(s["q"][i]), float(s["delta_cmd"][i]), float(s["delta"][i]),
                         ref - theta, None, None, 0.0, *nominal_motion(k * period, theta, speed))
        tracking = episode.tracking
        if tracking is None:
            tracking = episode_tracking(config, model, {**s, "theta_ref": task.reference_at(s["t"])})
        return log.finish(metrics_dict(episode.metrics, tracking))


def run_episode(
    config: EpisodeConfig,
    *,
    model=None,
    log_path: str | Path | None = None,
    overwrite: bool = False,
    progress: Callable[[float], None] | None = None,
    live=None,
    exogenous: Callable[[int, float], float] | None = None,
) -> Episode:
    """Run one episode (see :class:`EpisodeRunner`); the log path is checked before anything is built."""
    if log_path is not None:
        check_log_path(log_path, overwrite=overwrite)
    return EpisodeRunner(config, model=model).run(log_path, overwrite=overwrite, progress=progress, live=live,
                                                  exogenous=exogenous)

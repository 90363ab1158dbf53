"""The one place a run is set up: a scenario (and a controller) become an episode config and a model.

Every way into the physical loop goes through here: ``auvmj run`` and campaigns
(:func:`episode_config` of a scenario), the studies that ask the paper's question, a step from trim
with perfect sensors (:func:`step_config`), the Gymnasium environment and the batched engine
(:func:`build_model`, :func:`conditions`). The scenario (:mod:`auvmj.scenario`) is a leaf that knows
nothing of the engine; what its keys mean to the engine (a reference's largest value, the vehicle its
[plant] and [servo] describe, the disturbance sequence its seed draws) is decided here.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

from auvmj.errors import InputError
from auvmj.scenario import DEFAULT_SCENARIO, ControllerSpec, ReferenceSpec, Scenario
from auvmj.sim.environment import control_timing, default_control_rate_hz
from controllers import Controller

DEFAULT_DURATION_S = 15.0


@dataclass(frozen=True)
class EpisodeConfig:
    """One run: a controller, the scenario it faces (everything else: reference, duration, mode, control
    rate, anti-windup, plant, servo, disturbance, sensors, initial state, seed, transient) and whether
    a controller whose linear loop is unstable may run anyway (to watch it diverge). Made by
    :func:`episode_config` (a scenario of its own) or :func:`step_config` (the paper's question)."""

    controller: Controller
    scenario: Scenario = DEFAULT_SCENARIO
    allow_unstable: bool = False

    def __post_init__(self) -> None:
        from auvmj.vehicle.calibration import check_mode

        if not isinstance(self.scenario, Scenario):
            raise TypeError(f"EpisodeConfig(controller, scenario, allow_unstable): scenario must be an "
                            f"auvmj.scenario.Scenario, got {self.scenario!r}; a step of amplitude_rad is "
                            "auvmj.sim.setup.step_config(controller, amplitude_rad, ...)")
        check_mode(self.scenario.mode)  # checked once, where a run is described

    # What the engine reads of the scenario, derived from it (one description, no copies to disagree).
    @functools.cached_property
    def _step(self) -> tuple[float, float]:
        return step_of(self.scenario)

    @property
    def amplitude_rad(self) -> float:
        """The step (rad), exactly as given; for another reference its largest |value| (the holdability check)."""
        return self._step[0]

    @property
    def step_time_s(self) -> float:
        """The time of the step (s); 0 for another reference."""
        return self._step[1]

    @property
    def duration_s(self) -> float:
        return self.scenario.duration_s

    @property
    def mode(self) -> str:
        return self.scenario.mode

    @property
    def control_rate_hz(self) -> float | None:
        """None: the physics rate in ideal mode, 100 Hz in realistic."""
        return self.scenario.control_rate_hz

    @property
    def anti_windup(self) -> bool:
        return self.scenario.controller.anti_windup

    @property
    def transient_s(self) -> float:
        return self.scenario.transient_s

    @functools.cached_property
    def paper_question(self) -> bool:
        """Whether the scenario is the paper's question as :func:`step_config` poses it (:func:`is_paper_question`)."""
        return is_paper_question(self.scenario)


def step_of(s: Scenario) -> tuple[float, float]:
    """(amplitude_rad, step_time_s) of scenario ``s``'s task: the step's, or for another reference its
    largest |value| (rad, the holdability check) and 0 s."""
    ref = s.reference
    if ref.is_step:
        return ref.step_rad, ref.time_s
    if ref.is_depth:  # the outer loop asks for at most its pitch limit
        return math.radians(s.depth_loop.pitch_limit_deg), 0.0
    from auvmj.sim.reference import largest_value_rad

    return largest_value_rad(ref, s.duration_s), 0.0


def episode_config(s: Scenario, *, controller: Controller | None = None, allow_unstable: bool = False) -> EpisodeConfig:
    """The episode of scenario ``s``: its [controller] (or ``controller``, which keeps the scenario's
    anti-windup), its step or reference, duration, mode and control rate."""
    return EpisodeConfig(controller if controller is not None else s.controller.make(), s, allow_unstable)


def step_config(controller: Controller, amplitude_rad: float, *, duration_s: float = DEFAULT_DURATION_S,
                step_time_s: float = 0.0, mode: str = "ideal", control_rate_hz: float | None = None,
                anti_windup: bool = True, allow_unstable: bool = False) -> EpisodeConfig:
    """The paper's question: ``controller`` against a step of ``amplitude_rad`` (held exactly as given) at
    ``step_time_s`` from trim with perfect sensors, on the paper's vehicle: the default scenario with
    that step, ``duration_s``, ``mode``, ``control_rate_hz`` (None: the physics rate in ideal mode,
    100 Hz in realistic) and ``anti_windup``. Checked where it runs (errors name these keywords)."""
    s = step_scenario(amplitude_rad, duration_s=duration_s, step_time_s=step_time_s, mode=mode,
                      control_rate_hz=control_rate_hz, anti_windup=anti_windup)
    return EpisodeConfig(controller, s, allow_unstable)


def step_scenario(amplitude_rad: float, *, duration_s: float = DEFAULT_DURATION_S, step_time_s: float = 0.0,
                  mode: str = "ideal", control_rate_hz: float | None = None, anti_windup: bool = True) -> Scenario:
    """The scenario of :func:`step_config`: the default one with a step of ``amplitude_rad`` (held exactly as
    given) and the other keywords (a study's attribution runs are ``dataclasses.replace`` of it)."""
    reference = ReferenceSpec(kind="step", amplitude_deg=None, amplitude_rad=amplitude_rad, time_s=step_time_s)
    return dataclasses.replace(DEFAULT_SCENARIO, reference=reference, duration_s=duration_s, mode=mode,
                               control_rate_hz=control_rate_hz, controller=ControllerSpec(anti_windup=anti_windup))


def is_paper_question(s: Scenario) -> bool:
    """Whether ``s`` is the paper's question as :func:`step_config` poses it: a pitch step given in rad from
    trim, perfect sensors, no disturbance, the paper's vehicle calibrated to the default [plant] and
    [servo]; only its step, duration, mode, control rate and anti-windup its own. Its run is what it was
    before scenarios existed: its log holds no scenario record (its ``auvmj.run`` record says it all, the
    step in rad exactly, which a TOML scenario in degrees cannot), and it keeps the recorder's signals
    only. A scenario from TOML or flags (its step in degrees) is never one."""
    if s.reference.amplitude_rad is None:
        return False
    d = DEFAULT_SCENARIO
    return dataclasses.replace(s, reference=d.reference, duration_s=d.duration_s, mode=d.mode,
                               control_rate_hz=d.control_rate_hz,
                               controller=ControllerSpec(anti_windup=d.controller.anti_windup)) == d


def plant_of(s: Scenario):
    """The :class:`~auvmj.plant.PitchPlant` of the scenario's [plant]."""
    from auvmj.plant import PitchPlant

    return PitchPlant(b=s.plant.b, a1=s.plant.a1, a0=s.plant.a0)


def servo_of(s: Scenario):
    """The :class:`~auvmj.vehicle.description.Servo` of the scenario's [servo] (degrees made radians)."""
    from auvmj.vehicle.description import Servo

    return Servo(
        deflection_limit_rad=math.radians(s.servo.limit_deg),
        time_constant_s=s.servo.lag_s,
        rate_limit_rad_s=math.radians(s.servo.rate_deg_s),
    )


def build_model(s: Scenario):
    """The scenario's vehicle in its mode: the paper's calibrated to its [plant] with its [servo], REMUS 100
    trimmed at its cruise speed behind its [servo], or a vehicle file (:mod:`auvmj.vehicle.registry`)."""
    if s.vehicle != "paper":
        from auvmj.vehicle import registry

        if s.vehicle == "remus100":
            speed = s.cruise_speed_m_s if s.cruise_speed_m_s is not None else registry.REMUS_DEFAULT_SPEED_M_S
            return registry.remus100_model(speed, s.mode, servo_of(s))
        return registry.vehicle_file_model(s.vehicle, s.mode, s.cruise_speed_m_s)
    from auvmj.vehicle.calibration import build_model as calibrated
    from auvmj.vehicle.description import DEFAULT_VEHICLE

    vehicle = dataclasses.replace(DEFAULT_VEHICLE, servo=servo_of(s))
    try:
        return calibrated(plant_of(s), vehicle, s.mode)
    except InputError as exc:
        raise InputError(f"[plant] b = {s.plant.b!r}, a1 = {s.plant.a1!r}, a0 = {s.plant.a0!r}: {exc}") from None


def model_for(config: EpisodeConfig, model=None):
    """``model`` if given, else the one ``config`` runs on: its scenario's (for the paper's question, the
    calibrated paper vehicle in its mode)."""
    if model is not None:
        return model
    return build_model(config.scenario)


def conditions(config: EpisodeConfig, model) -> dict | None:
    """The task's scenario keywords (reference, sensors, seed, initial state, disturbance sequence);
    None for the paper's question (the task's defaults: the same task)."""
    if config.paper_question:
        return None
    dt = model.timestep
    rate = config.control_rate_hz or default_control_rate_hz(config.mode, dt)
    return scenario_conditions(config.scenario, model, control_timing(config.duration_s, rate, dt).physics_steps)


def scenario_conditions(s: Scenario, model, physics_steps: int) -> dict:
    """The :class:`~auvmj.sim.task.PitchStep` keywords of scenario ``s`` on ``model`` for an episode of
    ``physics_steps``: reference, sensors, seed, initial state and the disturbance moment sequence
    (drawn from ``s.seed``'s streams)."""
    dt = model.timestep
    moments = None
    if s.disturbance.active:
        from auvmj.sim.disturbance import moment_sequence

        if s.disturbance.random_rms_Nm and s.disturbance.random_corner_hz >= 0.5 / dt:
            raise InputError(f"disturbance.random_corner_hz = {s.disturbance.random_corner_hz!r} must be below the "
                             f"physics step's Nyquist frequency, {0.5 / dt:g} Hz")
        v = model.vehicle
        spec = s.disturbance
        water = None
        if getattr(model, "waves_through_flow", False) and spec.waves_significant_height_m:
            # a vehicle at speed meets the waves through the flow (its Munk moment of the orbital velocity,
            # about 10x the pendulum moment) and the flow's acceleration (Froude-Krylov, the added mass's
            # reaction): it flies in the frame that moves with the water, gravity g - a (models/remus100/README.md)
            from auvmj.sim.disturbance import water_frame

            water = water_frame(spec, s.seed, steps=physics_steps, dt=dt, forward_speed_m_s=v.forward_speed_m_s,
                                gravity_m_s2=v.gravity_m_s2)
            spec = dataclasses.replace(spec, waves_significant_height_m=0.0)
        # 0: the model card's Froude-Krylov estimate, m g BG of the hull actually simulated
        per_slope = spec.waves_moment_per_slope_Nm or abs(model.params.restoring_nm_per_rad)
        moments = moment_sequence(spec, s.seed, steps=physics_steps, dt=dt,
                                  forward_speed_m_s=v.forward_speed_m_s, gravity_m_s2=v.gravity_m_s2,
                                  moment_per_slope_Nm=per_slope)
        if water is not None:
            return {**_scenario_keywords(s, moments), "water_frame": water}
    return _scenario_keywords(s, moments)


def _scenario_keywords(s: Scenario, moments) -> dict:
    return {"reference": None if s.reference.is_step else s.reference, "sensors": s.sensors, "seed": s.seed,
            "initial": s.initial, "disturbance": moments}


def vehicle_model(vehicle: str = "paper", cruise_speed_m_s: float | None = None, mode: str = "ideal"):
    """The model of the vehicle a scenario's ``vehicle`` key names, at ``cruise_speed_m_s``, in ``mode``: what
    the studies (fidelity, sweep, margins, the physical tuning) run on. ``paper``: the calibrated paper
    vehicle, built exactly as the studies built it before the key existed; another: through
    :func:`build_model` of the default scenario with that vehicle and speed. Errors name the flags
    ``--vehicle``, ``--speed`` and ``--mode``."""
    if vehicle == "paper" and cruise_speed_m_s is None:
        from auvmj.vehicle.calibration import build_model as calibrated

        return calibrated(mode=mode)
    return build_model(vehicle_scenario(vehicle, cruise_speed_m_s, mode))


def vehicle_scenario(vehicle: str, cruise_speed_m_s: float | None, mode: str) -> Scenario:
    """The default scenario with ``vehicle``, ``cruise_speed_m_s`` and ``mode`` (checked, errors naming the
    flags); a vehicle other than the paper's has no ideal mode (its plane is behind its servo)."""
    from auvmj.scenario import with_overrides

    if vehicle != "paper" and not vehicle.endswith(".xml") and mode != "realistic":  # a file says its own mode
        raise InputError(f"--mode {mode}: vehicle {vehicle!r} flies behind its stern-plane servo, so it has no "
                         "ideal mode; use --mode realistic")
    return with_overrides(DEFAULT_SCENARIO, vehicle=vehicle, cruise_speed_m_s=cruise_speed_m_s, mode=mode)


def input_files(s: Scenario) -> dict[str, str]:
    """The files scenario ``s`` reads, by what they are: ``reference`` (its CSV), ``controller`` (a user's
    controller file), ``vehicle`` (a vehicle file). Absolute paths, as the scenario holds them."""
    files = {}
    if s.reference.kind == "file":
        files["reference"] = s.reference.path
    cid = s.controller.id
    if cid is not None and ".py:" in cid:
        files["controller"] = cid.rsplit(":", 1)[0]
    if s.vehicle.endswith(".xml"):
        files["vehicle"] = s.vehicle
    return files


def fingerprints(s: Scenario) -> dict[str, str]:
    """``{what: "sha256 path"}`` of :func:`input_files`: what a log records so that a run repeated from it
    (``--scenario-from``) refuses a file that has changed since."""
    import hashlib
    from pathlib import Path

    out = {}
    for what, path in input_files(s).items():
        try:
            digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        except OSError:
            continue  # read (and refused if unreadable) where the run uses it
        out[what] = f"{digest} {path}"
    return out


def check_fingerprints(s: Scenario, recorded: dict[str, str], source: str) -> None:
    """Refuse, in one line naming it, a file of scenario ``s`` whose content differs from what ``recorded``
    (a log's ``auvmj.inputs`` record) says the original run read."""
    now, files = fingerprints(s), input_files(s)
    for what, entry in sorted(recorded.items()):
        digest, _, path = entry.partition(" ")
        current = now.get(what, "").partition(" ")[0]
        if what in files and current != digest:
            state = "is gone" if not current else "has changed"
            raise InputError(f"{source}: its {what} file {path!r} {state} since the run (sha256 {digest[:12]}... "
                             "recorded): the run would not be the same")

"""N closed-loop episodes at once: physics in C by ``mujoco.batch.Batch``, controllers in one numpy update.

The batched twin of :class:`auvmj.sim.episode.EpisodeRunner`, with the same names for the same
things: an episode is an :class:`~auvmj.sim.episode.EpisodeConfig` (a controller and its scenario: the
step, duration, mode, control rate, anti-windup, ...) on its scenario's model or its own; the
controller runs every ``substeps`` physics steps with a zero-order hold; the result of each episode
is an :class:`~auvmj.sim.episode.Episode` with the same physics-rate ``signals``, the same
``metrics`` (:func:`auvmj.linear.metrics.signal_metrics`) and the same ``saturated`` flag.

How one batch runs (:func:`run_batch`):

- Episodes are grouped by what one ``Batch`` steps together: one vehicle structure (the same state
  size, number of controls and of degrees of freedom), physics timestep and substeps (so ideal and
  realistic models, and each control rate, form their own groups). Within a group each episode may
  have its own model (``Batch.set_models``) and its own duration (the batch runs to the longest; the
  shorter ones leave it at their own end).
- Physics: ``mujoco.batch.Batch`` (MuJoCo 4.2) keeps every episode's integration state (the solver's
  warm start included) and steps them on its own thread pool (``threads``, default: the machine's
  cores), bit-identical to a loop over one ``MjData`` per episode at any thread count. One
  ``Batch.rollout`` call per control period of ``substeps`` physics steps under the held command,
  recording each step's full physics state (``mjSTATE_FULLPHYSICS``: time, qpos, qvel, act, ...).
  It replaced the engine's own ``mujoco.rollout`` backend (the state carried from call to call by
  the engine, the episodes split across Python threads by hand): measured side by side it was
  3-15 % faster with the same trajectories bit for bit (docs/batched-engine.md).
- From the trim, as the loop: each episode starts from its model's ``trim`` keyframe with the
  keyframe's controls, held in every chunk (a propeller's trim thrust); pitch and plane are measured
  from the keyframe's angles and the command is sent about the plane's (:func:`trim_angles`, both 0
  for the paper's vehicle, which trims level), so REMUS 100's trajectories are the loop's bit for bit.
- Between calls, one vectorised update of all controllers
  (:class:`controllers.bank.DiscreteControllerBank`) on the observations of the state: pitch and
  pitch rate (through a scenario's sensor model), the reference from the state's time. The
  observations are read from the recorded state (the sensors are joint positions and velocities),
  so the engine's models are compiled without the sensor-history buffers the loop's recorder uses
  (which change neither the sensors nor the motion), and with MuJoCo's sensor and contact stages
  disabled (:data:`UNUSED_STAGES`; no geom collides). Trajectories equal the dm_control loop's bit
  for bit (``tests/sim/test_batch.py``).

Divergence is judged per episode from its own state: a non-finite state or command, a pitch rate
beyond :data:`~auvmj.sim.physics.DIVERGED_PITCH_RATE` at the end of a control period (where the loop
checks it), or time that does not advance by exactly one timestep per step (MuJoCo resets the data
after a bad-acceleration warning, and the batch repeats the last record of a simulation that warned
for the rest of the call; a reset in an episode's very first step is invisible, as it returns the
state it started from, and the next one is seen). That episode stops with a
:class:`~auvmj.errors.PhysicsError` naming its index, time and state (``BatchResult.errors``); the
others go on.

Memory: per episode, ``8 * (steps + 1)`` bytes for each recorded physics-rate field
(``record``, default theta, q and delta; theta is always kept) plus 8 bytes per control step for the
commands; one time vector per group. Groups are split into sub-batches of at most
:data:`MAX_BATCH_BYTES` of recording, so the working memory is bounded whatever N; with
``keep_signals=False`` only the metrics are kept, so a campaign of any length stays within that bound.

A seam: a sub-batch's physics (:class:`_BatchPhysics`) takes a control chunk (N, substeps, nu) and
gives the states (N, substeps, nstate); a GPU batch simulator (MuJoCo Warp) takes the same arrays.
``exogenous`` (see :func:`run_batch`) is where per-episode extra controls such as a disturbance
motor's moment are written into the chunk before each call.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import batch as mj_batch

from auvmj.errors import AuvmjError, InputError, PhysicsError
from auvmj.linear.metrics import signal_metrics
from auvmj.sim.environment import default_control_rate_hz
from auvmj.sim.episode import Episode, check_episode, episode_tracking
from auvmj.sim.physics import (
    ACTUATOR,
    DISTURBANCE_ACTUATOR,
    DIVERGED_PITCH_RATE,
    HINGE_JOINT,
    PITCH_JOINT,
    RECORD_FIELDS,
    TRIM_KEYFRAME,
    check_timestep,
)
from auvmj.sim.sensors import sensor_law
from auvmj.sim.setup import EpisodeConfig, conditions, model_for
from auvmj.sim.task import PitchStep, reset_to_trim
from controllers.bank import DiscreteControllerBank
from controllers.discrete import DiscreteController

FULL_PHYSICS = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
CONTROL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL)
# Recording of one sub-batch (N x steps x fields x 8 bytes) is kept within this; larger groups are
# split into sub-batches run one after the other.
MAX_BATCH_BYTES = 512 * 2**20
RECORDABLE = ("theta", "q", "delta")
# The task's reference switches at t >= step_time - REFERENCE_EPS (PitchStep.reference).
REFERENCE_EPS = 1e-12
# A hook that writes per-episode extra controls into a control chunk before each physics call:
# ``exogenous(indices, k, chunk)`` with the episodes' indices in the batch (N,), the control step k
# and the chunk (N, substeps, nu), whose stern-plane column already holds the commands (rad from the
# trim angle: the engine adds the trim after the hook, as the loop adds it to what its hook returns).
Exogenous = Callable[[np.ndarray, int, np.ndarray], None]


def default_threads() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class BatchResult:
    """Per episode, in the order given: its :class:`Episode`, or None and its error in ``errors``."""

    episodes: list[Episode | None]
    errors: dict[int, PhysicsError] = field(default_factory=dict)
    threads: int = 1

    def __len__(self) -> int:
        return len(self.episodes)

    def episode(self, index: int) -> Episode:
        """Episode ``index``; raises its :class:`PhysicsError` if it diverged."""
        if index in self.errors:
            raise self.errors[index]
        return self.episodes[index]  # type: ignore[return-value]

    def raise_for_errors(self) -> None:
        """Raise a PhysicsError naming the first diverged episode (and how many others did)."""
        if self.errors:
            first = min(self.errors)
            more = len(self.errors) - 1
            tail = f" ({more} other episode{'s' if more > 1 else ''} diverged too)" if more else ""
            raise PhysicsError(f"{self.errors[first]}{tail}")


@dataclass
class _Prepared:
    """One episode resolved: its model, rate, controller and length."""

    index: int
    config: EpisodeConfig
    model: object  # CalibratedModel
    mj_model: mujoco.MjModel
    timestep: float
    rate: float
    substeps: int
    control_steps: int
    controller: DiscreteController
    task: PitchStep | None = None  # a scenario's conditions (reference, sensors, disturbance, initial)

    def group_key(self) -> tuple:
        m = self.mj_model
        return (self.config.mode, mujoco.mj_stateSize(m, FULL_PHYSICS), m.nu, m.nv, self.timestep, self.substeps)


# What the engine's compiled models skip, as nothing it reads depends on them: the sensors (the
# observations come from the state) and the contact pipeline (no geom of the hull collides; contype 0).
# Together about 13 % of a realistic physics step; the trajectories stay the loop's bit for bit.
UNUSED_STAGES = int(mujoco.mjtDisableBit.mjDSBL_SENSOR) | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)


def _compile(model) -> mujoco.MjModel:
    try:
        m = mujoco.MjModel.from_xml_string(model.xml)
    except ValueError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"the model for mode {model.mode!r} does not compile: {first}") from None
    if not (m.geom_contype.any() or m.geom_conaffinity.any()):  # nothing can collide
        m.opt.disableflags |= UNUSED_STAGES
    return m


def loop_only(config: EpisodeConfig, model) -> str | None:
    """What of episode ``config`` on ``model`` only the dm_control loop runs (a phrase naming it), or None.

    Depth keeping: its outer loop reads the depth sensor at every control period, which the engine's
    models do not compute (their sensor stage is off). Waves through the flow: the vehicle flies in the
    water's frame, ``opt.gravity = g - a`` written before every physics step (``sim.disturbance.water_frame``),
    which one ``Batch.rollout`` call per control period cannot change between its steps. The engines route these to the loop
    (:func:`auvmj.sim.engines.run_episodes`, campaigns); :func:`run_batch` refuses them."""
    s = config.scenario
    if s is None:
        return None
    if s.reference.is_depth:
        return "depth keeping ([reference] quantity = \"depth\")"
    if (getattr(model, "waves_through_flow", False) and s.disturbance.active
            and s.disturbance.waves_significant_height_m):
        return f"waves through the flow (vehicle {s.vehicle!r} in a sea state)"
    return None


def _check_config(i: int, config: EpisodeConfig) -> None:
    from controllers import Controller

    if not isinstance(config, EpisodeConfig):
        raise InputError(f"episode {i}: expected an EpisodeConfig, got {type(config).__name__}")
    if not isinstance(config.controller, Controller):
        raise InputError(f"episode {i}: controller must be a Controller (controllers.make(id)), got "
                         f"{config.controller!r}")
    # its mode was checked where it was made (EpisodeConfig); check_episode makes every other check


def _prepare(configs: Sequence[EpisodeConfig], models) -> list[_Prepared]:
    if len(configs) == 0:
        raise InputError("a batch needs at least one episode, got 0")
    if models is None or not isinstance(models, (list, tuple)):
        models = [models] * len(configs)
    elif len(models) != len(configs):
        raise InputError(f"{len(configs)} episodes but {len(models)} models: give one model per episode, "
                         "or one for all")
    default_models: dict[object, object] = {}
    compiled: dict[int, mujoco.MjModel] = {}
    discretised: dict[tuple, DiscreteController] = {}
    out = []
    for i, (config, model) in enumerate(zip(configs, models)):
        _check_config(i, config)
        if model is None:
            s = config.scenario
            # a scenario's [plant] and [servo]; one model per distinct one
            key = (s.vehicle, s.cruise_speed_m_s, config.mode, s.plant, s.servo)
            if key not in default_models:
                default_models[key] = model_for(config)
            model = default_models[key]
        elif model.mode != config.mode:
            raise InputError(f"episode {i} is in {config.mode} mode but its model was built for {model.mode} mode")
        why = loop_only(config, model)
        if why is not None:
            raise InputError(f"episode {i}: the batched engine does not run {why}: run it with engine = 'loop'")
        if id(model) not in compiled:
            compiled[id(model)] = _compile(model)
            try:  # the loop's check (sim.environment): a timestep its stern-plane hinge cannot take
                check_timestep(compiled[id(model)])
            except InputError as exc:
                raise InputError(f"episode {i}: {exc}") from None
        m = compiled[id(model)]
        dt = float(m.opt.timestep)
        rate = config.control_rate_hz or default_control_rate_hz(config.mode, dt)
        try:  # the checks every run makes (timing, step, stability), as the loop makes them
            timing = check_episode(config, model)
        except AuvmjError as exc:
            raise type(exc)(f"episode {i}: {exc}") from None
        n, control_steps = timing.substeps, timing.control_steps
        # Discretised once per distinct controller (scipy's cont2discrete takes 0.4 ms, and tens of ms
        # when BLAS threads compete for a busy machine); the bank copies the matrices, not the object.
        key = (config.controller, n * dt, model.deflection_limit_rad, config.anti_windup)
        if key not in discretised:
            discretised[key] = DiscreteController(config.controller, n * dt, limit=model.deflection_limit_rad,
                                                  anti_windup=config.anti_windup)
        dc = discretised[key]
        task = None
        if not config.paper_question:
            task = PitchStep(config.amplitude_rad, step_time_s=config.step_time_s, duration_s=config.duration_s,
                             control_period_s=n * dt, **conditions(config, model))
        out.append(_Prepared(i, config, model, m, dt, rate, n, control_steps, dc, task))
    return out


class _BatchPhysics:
    """The physics of one sub-batch on ``mujoco.batch.Batch`` (MuJoCo 4.2): the batch keeps each
    episode's whole integration state (warm start included) between calls, and steps them on its own
    thread pool. One batch per sub-batch: its episodes' models share one structure (the group key), each
    episode on its own model where they differ (``set_models``).

    Where the episodes start and what they are measured from, as the loop's reset, per episode: the
    full-physics state at the trim keyframe (with a scenario's [initial] pitch and rate), the keyframe's
    pitch and plane angles (rad; 0 for the paper's vehicle, which trims level) and its controls (the
    plane at its trim angle, a propeller at its trim thrust), held in every chunk."""

    def __init__(self, models: list[mujoco.MjModel], threads: int, substeps: int, initial: list | None = None):
        m = models[0]
        self.substeps = substeps
        self.nstate = mujoco.mj_stateSize(m, FULL_PHYSICS)
        self.initial = np.empty((len(models), self.nstate))
        self.trim_pitch, self.trim_plane = np.zeros(len(models)), np.zeros(len(models))
        self.trim_ctrl = np.zeros((len(models), m.nu))
        data, trim = mujoco.MjData(m), {}
        idx = _state_index(m)
        for e, me in enumerate(models):  # the loop's reset, once per distinct model
            if id(me) not in trim:
                reset_to_trim(me, data)
                state = np.empty(self.nstate)
                mujoco.mj_getState(me, data, state, FULL_PHYSICS)
                trim[id(me)] = (state, data.ctrl.copy(), *trim_angles(me))
            state, ctrl, self.trim_pitch[e], self.trim_plane[e] = trim[id(me)]
            self.initial[e], self.trim_ctrl[e] = state, ctrl
            init = None if initial is None else initial[e]
            if init is not None and (init.pitch_deg or init.rate_deg_s):  # a scenario's [initial], as the task
                pitch = math.radians(init.pitch_deg)
                tp = float(self.trim_pitch[e])
                self.initial[e, idx["theta"]] = tp + pitch if tp else pitch
                self.initial[e, idx["q"]] = math.radians(init.rate_deg_s)
        # any vehicle trimmed off zero: its pitch and plane are measured from the trim, its command sent about it
        self.trimmed = bool(self.trim_pitch.any() or self.trim_plane.any())
        self.batch = mj_batch.Batch(m, nsim=len(models), nthread=max(1, threads))
        if any(me is not m for me in models):
            self.batch.set_models(models)
        keys = [mujoco.mj_name2id(me, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME) for me in models]
        # the loop's reset: the trim keyframe (or the defaults, no command), no stage computed (mj_step does)
        self.batch.reset(keyframe=np.array(keys), stage=int(mujoco.mjtStage.mjSTAGE_NONE))
        if any(k < 0 for k in keys):
            self.batch.bind("ctrl")[np.array(keys) < 0] = 0.0
        qpos, qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        qpos[:, idx["theta"] - 1] = self.initial[:, idx["theta"]]  # a scenario's [initial] pitch and rate
        qvel[:, idx["q"] - 1 - m.nq] = self.initial[:, idx["q"]]
        self.ids: np.ndarray | None = None  # the live episodes' simulations; None: all of them
        self.state0 = self.initial.copy()
        self.previous = self.state0
        self._buffers(len(models))

    def _keep(self, keep: np.ndarray) -> None:
        self.trim_pitch, self.trim_plane = self.trim_pitch[keep], self.trim_plane[keep]
        self.trim_ctrl = self.trim_ctrl[keep]

    def _buffers(self, n: int) -> None:
        self.state = np.empty((n, self.substeps, self.nstate))
        self.control = np.ascontiguousarray(np.repeat(self.trim_ctrl[:, None, :], self.substeps, axis=1))

    def select(self, keep: np.ndarray) -> None:
        """Keep only the episodes where the boolean array ``keep`` is true."""
        self._keep(keep)
        live = np.arange(self.batch.nsim) if self.ids is None else self.ids
        self.ids = np.ascontiguousarray(live[keep], dtype=np.int32)
        self.state0 = self.state0[keep]
        self._buffers(self.ids.size)

    def step(self) -> None:
        """Advance every live episode ``substeps`` steps under ``control``; ``state`` gets the states after each."""
        self.previous = self.state0
        self.batch.rollout(self.substeps, self.control, control_spec=CONTROL_SPEC, record=(FULL_PHYSICS,),
                           ids=self.ids, out={FULL_PHYSICS: self.state})
        self.state0 = self.state[:, -1, :].copy()


def trim_angles(m: mujoco.MjModel) -> tuple[float, float]:
    """The trim keyframe's pitch and stern-plane angles (rad), as :class:`~auvmj.sim.physics.PitchPhysics`
    reads them: the zeros the loop measures pitch and plane from (0, 0 without a keyframe)."""
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME)
    if key < 0:
        return 0.0, 0.0
    idx = _state_index(m)
    return float(m.key_qpos[key, idx["theta"] - 1]), float(m.key_qpos[key, idx["delta"] - 1])


def _state_index(m: mujoco.MjModel) -> dict[str, int]:
    """Where time, theta, q and delta sit in a full-physics state vector."""
    def joint(name: str) -> int:
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

    qpos0, qvel0 = 1, 1 + m.nq  # mjSTATE_FULLPHYSICS: time, qpos, qvel, act, ...
    return {
        "t": 0,
        "theta": qpos0 + int(m.jnt_qposadr[joint(PITCH_JOINT)]),
        "q": qvel0 + int(m.jnt_dofadr[joint(PITCH_JOINT)]),
        "delta": qpos0 + int(m.jnt_qposadr[joint(HINGE_JOINT)]),
    }


def _describe(state: np.ndarray, idx: dict[str, int], u: float) -> str:
    return (f"theta = {state[idx['theta']]:.6g} rad, q = {state[idx['q']]:.6g} rad/s, "
            f"delta = {state[idx['delta']]:.6g} rad, delta_cmd = {u:.6g} rad")


class _Conditions:
    """The scenario conditions of a sub-batch, one column per episode (time-major, as the recording):
    the reference on the control grid, the sensor model (the task's, vectorised: the same operations
    in the same order, so the same bits) and the disturbance moment per physics step."""

    def __init__(self, eps: list[_Prepared], k_max: int, n: int) -> None:
        n_ep = len(eps)
        self.reference = np.zeros((k_max + 1, n_ep))
        self.noise_theta, self.noise_q = np.zeros((k_max + 1, n_ep)), np.zeros((k_max + 1, n_ep))
        self.truth_theta, self.truth_q = np.zeros((k_max + 1, n_ep)), np.zeros((k_max + 1, n_ep))
        self.bias_theta, self.bias_q, self.quantum = np.zeros(n_ep), np.zeros(n_ep), np.zeros(n_ep)
        self.delay = np.zeros(n_ep, dtype=int)
        self.perfect = np.ones(n_ep, dtype=bool)
        self.moments = None
        for e, ep in enumerate(eps):
            c = ep.config
            task = ep.task or PitchStep(c.amplitude_rad, step_time_s=c.step_time_s, duration_s=c.duration_s,
                                        control_period_s=n * ep.timestep)
            ref = task.reference_values[: k_max + 1]
            self.reference[: ref.size, e], self.reference[ref.size :, e] = ref, ref[-1]
            sm = task.sensors
            if not sm.perfect:
                self.perfect[e] = False
                size = min(sm.pitch_noise.size, k_max + 1)
                self.noise_theta[:size, e], self.noise_q[:size, e] = sm.pitch_noise[:size], sm.rate_noise[:size]
                self.bias_theta[e], self.bias_q[e] = sm.pitch_bias, sm.rate_bias
                self.quantum[e], self.delay[e] = sm.quantum, sm.delay
            if task.disturbance is not None:
                if self.moments is None:
                    self.moments = np.zeros((k_max * n, n_ep))
                size = min(task.disturbance.size, k_max * n)
                self.moments[:size, e] = task.disturbance[:size]

    def measure(self, k: int, pos: np.ndarray, theta: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the controllers of the live episodes ``pos`` see at control step k (SensorModel.measure)."""
        self.truth_theta[k, pos], self.truth_q[k, pos] = theta, q
        j = np.maximum(k - self.delay[pos], 0)
        theta_m, q_m = sensor_law(self.truth_theta[j, pos], self.truth_q[j, pos], self.bias_theta[pos],
                                  self.bias_q[pos], self.noise_theta[k, pos], self.noise_q[k, pos], self.quantum[pos])
        perfect = self.perfect[pos]
        return np.where(perfect, theta, theta_m), np.where(perfect, q, q_m)


def _run_sub_batch(eps: list[_Prepared], threads: int, record: tuple[str, ...], keep_signals: bool,
                   exogenous: Exogenous | None, tick: Callable[[int], None]) -> tuple[dict, dict]:
    """Run episodes of one group together; return ({index: Episode}, {index: PhysicsError}).

    Episodes that end (their duration) or diverge leave the batch at once, so the rest step alone."""
    n_ep, n, dt = len(eps), eps[0].substeps, eps[0].timestep
    starts = [e.task.initial if e.task is not None else None for e in eps]
    models = [e.mj_model for e in eps]
    physics = _BatchPhysics(models, threads, n, initial=starts)
    idx = _state_index(eps[0].mj_model)
    act = mujoco.mj_name2id(eps[0].mj_model, mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR)
    lengths = np.array([e.control_steps for e in eps])
    k_max = int(lengths.max())
    # Episodes of scenarios take their reference, measurements and disturbance from _Conditions; a
    # sub-batch without one keeps the plain step and the state itself as observations.
    conditions = _Conditions(eps, k_max, n) if any(e.task is not None for e in eps) else None
    dist = mujoco.mj_name2id(eps[0].mj_model, mujoco.mjtObj.mjOBJ_ACTUATOR, DISTURBANCE_ACTUATOR)
    # The time every episode's state must show: MuJoCo adds the timestep to data.time at each step.
    times = np.add.accumulate(np.concatenate([[0.0], np.full(k_max * n, dt)]))
    bank = DiscreteControllerBank([e.controller for e in eps])
    # Recorded time-major (step, episode): each period writes contiguous rows, not one value per episode
    # scattered across memory; each episode's column is copied out once at the end.
    signals = {name: np.zeros((k_max * n + 1, n_ep)) for name in record}
    trimmed = physics.trimmed
    # per recorded field, what it is measured from (the loop's zeros: the trim's pitch and plane angles)
    zero = {"theta": physics.trim_pitch, "delta": physics.trim_plane, "q": np.zeros(n_ep)}
    for name in record:
        signals[name][0] = physics.initial[:, idx[name]] - zero[name] if trimmed else physics.initial[:, idx[name]]
    commands = np.zeros((k_max, n_ep))
    saturated = np.zeros(n_ep, dtype=bool)
    errors: dict[int, PhysicsError] = {}
    # Per live row (the episodes still in the batch, in order): position in eps, batch index, inputs.
    live: np.ndarray | slice = slice(None)  # all of them: a slice, which numpy indexes fastest
    positions = np.arange(n_ep)
    indices = np.array([e.index for e in eps])
    amplitude = np.array([e.config.amplitude_rad for e in eps])
    switch_at = np.array([e.config.step_time_s - REFERENCE_EPS for e in eps])
    cols = {name: idx[name] for name in record}
    i_theta, i_q = idx["theta"], idx["q"]
    for k in range(k_max):
        state0 = physics.state0
        theta = state0[:, i_theta]
        if trimmed:  # as PitchPhysics.pitch(): from the trim where there is one
            tp = physics.trim_pitch
            theta = np.where(tp != 0.0, theta - tp, theta)
        if conditions is None:
            t = times[k * n]
            reference = np.where(t >= switch_at, amplitude, 0.0)
            u = bank.step(reference, theta, state0[:, i_q])
        else:
            theta_m, q_m = conditions.measure(k, positions, theta, state0[:, i_q])
            u = bank.step(conditions.reference[k, positions], theta_m, q_m)
        saturated[live] |= bank.saturated
        commands[k, live] = u
        physics.control[:, :, act] = u[:, None]
        if conditions is not None and conditions.moments is not None:
            physics.control[:, :, dist] = conditions.moments[k * n : (k + 1) * n, positions].T
        if exogenous is not None:
            exogenous(indices, k, physics.control)
        if trimmed:  # the command about the trim angle, as PitchPhysics.command_stern_plane
            column, tq = physics.control[:, :, act], physics.trim_plane[:, None]
            physics.control[:, :, act] = np.where(tq != 0.0, column + tq, column)
        physics.step()
        chunk = physics.state
        span = slice(k * n + 1, (k + 1) * n + 1)
        for name, col in cols.items():
            if trimmed and name != "q":
                signals[name][span, live] = chunk[:, :, col].T - zero[name][positions]
            else:
                signals[name][span, live] = chunk[:, :, col].T
        end = physics.state0
        # A non-finite value stays non-finite or makes MuJoCo reset the data (seen in the time), so the
        # end state's sum and the times of every step suffice; the command is checked on its own.
        ok = np.isfinite(end.sum(axis=1) + u)
        ok &= np.abs(end[:, i_q]) <= DIVERGED_PITCH_RATE
        ok &= (chunk[:, :, 0] == times[span]).all(axis=1)
        for row in np.flatnonzero(~ok):
            e = positions[row]
            errors[int(eps[e].index)] = _divergence(eps[e], chunk[row], times[k * n: (k + 1) * n + 1],
                                                    physics.previous[row], idx, float(u[row]))
        keep = ok & (lengths[positions] > k + 1)
        if not keep.all():
            if not keep.any():
                tick(k_max - k)
                break
            positions, indices, amplitude, switch_at = positions[keep], indices[keep], amplitude[keep], switch_at[keep]
            live = positions
            physics.select(keep)
            bank.select(keep)
        tick(1)
    episodes = {}
    for e, ep in enumerate(eps):
        if ep.index in errors:
            continue
        steps = ep.control_steps * n
        sig = {"t": times[: steps + 1].copy()}
        for name in RECORD_FIELDS[1:] if keep_signals else ("theta", "delta_cmd"):
            if name == "delta_cmd":
                sig[name] = np.append(np.repeat(commands[: ep.control_steps, e], n), commands[ep.control_steps - 1, e])
            elif name in signals:
                sig[name] = signals[name][: steps + 1, e].copy()
        c = ep.config
        task = ep.task
        step = task is None or task.reference_spec.is_step
        metrics = signal_metrics(sig["t"], sig["theta"], amplitude=c.amplitude_rad, u=sig["delta_cmd"],
                                 t_step=c.step_time_s) if step else None
        observed = tracking = None
        if task is not None:
            sig["theta_ref"] = task.reference_at(sig["t"])
            moments = conditions.moments
            sig["disturbance"] = (np.zeros(steps + 1) if moments is None
                                  else np.append(moments[:steps, e], moments[steps - 1, e]))
            if "q" in sig:
                truth = {"theta": sig["theta"][::n].copy(), "q": sig["q"][::n].copy()}
                theta_m, q_m = task.sensors.measure_all(truth["theta"], truth["q"])
                observed = {"t": np.arange(truth["theta"].size) * (n * dt), **truth, "theta_measured": theta_m,
                            "q_measured": q_m}
        if "delta" in sig:
            reference = sig.get("theta_ref")
            if reference is None:  # a plain step: not kept, as the loop keeps only its recorded signals
                reference = np.where(sig["t"] >= c.step_time_s - REFERENCE_EPS, c.amplitude_rad, 0.0)
            tracking = episode_tracking(c, ep.model, {**sig, "theta_ref": reference})
        episodes[ep.index] = Episode(config=c, control_rate_hz=ep.rate, physics_timestep_s=dt,
                                     signals=sig if keep_signals else {}, metrics=metrics,
                                     saturated=bool(saturated[e]), tracking=tracking, observed=observed)
    return episodes, errors


def _divergence(ep: _Prepared, chunk: np.ndarray, times: np.ndarray, start: np.ndarray, idx,
                u: float) -> PhysicsError:
    """The error of one diverged episode: the first bad step of the period, its time and state."""
    who = f"episode {ep.index} ({ep.config.controller.id}, {ep.config.mode} mode)"
    if not math.isfinite(u):
        return PhysicsError(f"{who} diverged at t = {times[0]:.4f} s: the stern-plane command is {u}; "
                            + _describe(start, idx, u))
    for s in range(chunk.shape[0]):
        row = chunk[s]
        if row[0] != times[s + 1]:
            before = _describe(chunk[s - 1] if s else start, idx, u)
            return PhysicsError(
                f"{who} diverged at t = {times[s + 1]:.4f} s: MuJoCo reset its state after a warning (time "
                f"{row[0]:.4g} s instead of {times[s + 1]:.4f} s); before that: {before}")
        if not np.isfinite(row).all():
            return PhysicsError(f"{who} diverged at t = {times[s + 1]:.4f} s: the state is not finite; "
                                + _describe(row, idx, u))
    return PhysicsError(f"{who} diverged at t = {times[-1]:.4f} s: pitch rate beyond {DIVERGED_PITCH_RATE:g} rad/s; "
                        + _describe(chunk[-1], idx, u))


def run_batch(
    configs: Sequence[EpisodeConfig],
    *,
    models=None,
    threads: int | None = None,
    record: Sequence[str] = RECORDABLE,
    keep_signals: bool = True,
    exogenous: Exogenous | None = None,
    progress: Callable[[float], None] | None = None,
    max_batch_bytes: int = MAX_BATCH_BYTES,
) -> BatchResult:
    """Run the episodes ``configs`` together (see the module docstring).

    ``models``: None (each mode's calibrated model, built once), one ``CalibratedModel`` for all, or
    one per episode (None entries take the default). ``threads``: the batch's thread pool (default
    :func:`default_threads`). ``record``: physics-rate fields kept besides t and delta_cmd
    (``theta`` always). ``exogenous``: see :data:`Exogenous`. ``progress(fraction)`` is called as
    control periods complete. Bad input raises :class:`InputError` before anything runs.
    """
    threads = default_threads() if threads is None else threads
    if not (isinstance(threads, int) and threads >= 1):
        raise InputError(f"threads must be a positive whole number, got {threads!r}")
    record = tuple(dict.fromkeys(("theta", *record)))
    unknown = [name for name in record if name not in RECORDABLE]
    if unknown:
        raise InputError(f"cannot record {unknown[0]!r}; the fields are {', '.join(RECORDABLE)}")
    prepared = _prepare(configs, models)
    groups: dict[tuple, list[_Prepared]] = {}
    for p in prepared:
        groups.setdefault(p.group_key(), []).append(p)
    plan = []
    for eps in groups.values():
        steps = max(e.control_steps for e in eps) * eps[0].substeps + 1
        per_episode = 8 * steps * len(record) + 8 * steps // eps[0].substeps
        size = max(1, max_batch_bytes // per_episode)
        plan += [eps[i:i + size] for i in range(0, len(eps), size)]
    total = sum(max(e.control_steps for e in sub) for sub in plan)
    done = 0
    every = max(1, total // 200)

    def tick(count: int) -> None:
        nonlocal done
        done += count
        if progress is not None and (done % every == 0 or done == total):
            progress(done / total)

    episodes: dict[int, Episode] = {}
    errors: dict[int, PhysicsError] = {}
    for sub in plan:  # Ctrl-C is raised here between two physics calls; nothing is left running
        got, failed = _run_sub_batch(sub, threads, record, keep_signals, exogenous, tick)
        episodes.update(got)
        errors.update(failed)
    return BatchResult(episodes=[episodes.get(i) for i in range(len(prepared))], errors=errors, threads=threads)

"""Read a calibrated model's pitch dynamics back out of MuJoCo.

:func:`identify` linearises one physics step about the ``trim`` keyframe with
``mujoco.mjd_transitionFD``, converts the pitch rows to continuous time (the matrix logarithm, which
inverts a zero-order hold exactly) and returns the coefficients of ``b / (s^2 + a1 s + a0)``: the
hull's pitch per unit of the deflection its moment follows. In ``ideal`` mode that is the
stern-plane command itself; in ``realistic`` mode it is the servo's output (its lagged current, in
rad of deflection), behind the rate limit and the lag. :func:`frequency_response` gives the command-to-pitch response of the whole discrete-time
linearisation (servo, hinge and all) at ``z = exp(j w dt)``: what a controller running at the
physics rate sees.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import scipy.linalg

from auvmj.errors import InputError
from auvmj.plant import PitchPlant

# Names in the generated MJCF (see auvmj.calibration).
PITCH_JOINT = "pitch"
HINGE_JOINT = "stern_plane_hinge"
ACTUATOR = "stern_plane"
DISTURBANCE_ACTUATOR = "disturbance"
TRIM_KEYFRAME = "trim"
MODE_TEXT = "auvmj_mode"
# What a vehicle file records in its <custom> element beside its mode (docs/vehicle.md, "A vehicle file"):
KIND_TEXT = "auvmj_kind"  # text: HINGE_KIND or VERTICAL_PLANE_KIND
HINGE_KIND = "pitch_hinge"  # the paper's hull pitching on a hinge at its centre of buoyancy (auvmj calibrate)
VERTICAL_PLANE_KIND = "vertical_plane"  # free in surge, heave and pitch (REMUS 100)
SPEED_NUMERIC = "auvmj_cruise_speed_m_s"  # numeric: the nominal forward speed (m/s)
SERVO_NUMERIC = "auvmj_servo_nominal"  # numeric (ideal mode only): servo lag (s) and rate limit (rad/s)

FD_EPS = 1e-6  # rad, rad/s: centred differences; sin(theta) is exact to eps^2 / 6 at trim
FREQUENCY_BAND_RAD_S = (0.1, 10.0)  # the band the issue checks


@dataclass(frozen=True)
class PitchCoefficients:
    """Continuous-time pitch model ``(b1 s + b) / (s^2 + a1 s + a0)``.

    ``b1`` is what sampling leaves behind: MuJoCo's semi-implicit step moves the pitch half a step
    ahead of a zero-order hold, which reads as a zero near ``s = -2 / dt`` (``b1 ~ b dt / 2``).
    """

    b: float
    a1: float
    a0: float
    b1: float

    def as_plant(self) -> PitchPlant:
        return PitchPlant(b=self.b, a1=self.a1, a0=self.a0)


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` found in a model: its mode, timestep and pitch coefficients."""

    mode: str
    timestep: float
    coefficients: PitchCoefficients
    coupling: float  # largest other-state entry of the pitch rows, relative to the input entry


@dataclass(frozen=True)
class PlantMatch:
    """How closely a model reproduces a plant: coefficient and frequency-response errors."""

    target: PitchPlant
    identified: PitchCoefficients
    coefficient_errors: dict[str, float]  # relative, per coefficient
    max_rel_error: float
    max_magnitude_error: float | None  # relative, over the band; None when not checked (realistic)
    max_phase_error_deg: float | None


def continuous_pitch_coefficients(a_d: np.ndarray, b_d: np.ndarray, dt: float) -> PitchCoefficients:
    """Continuous-time coefficients of a discrete 2-state pitch model ``x+ = a_d x + b_d u``, x = (theta, q).

    Uses the exact zero-order-hold inverse: ``logm([[a_d, b_d], [0, 1]]) / dt = [[A, B], [0, 0]]``.
    """
    aug = np.zeros((3, 3))
    aug[:2, :2] = a_d
    aug[:2, 2] = np.ravel(b_d)
    aug[2, 2] = 1.0
    log_aug = scipy.linalg.logm(aug)
    if np.max(np.abs(np.imag(log_aug))) > 1e-9 * max(1.0, np.max(np.abs(log_aug))):
        raise InputError(
            "the pitch step map has a negative real eigenvalue: the timestep is too long for these dynamics"
        )
    cont = np.real(log_aug) / dt
    a_c, b_c = cont[:2, :2], cont[:2, 2]
    return PitchCoefficients(
        b=float(a_c[0, 1] * b_c[1] - a_c[1, 1] * b_c[0]),
        a1=float(-np.trace(a_c)),
        a0=float(np.linalg.det(a_c)),
        b1=float(b_c[0]),
    )


def _model_mode(model: mujoco.MjModel) -> str:
    text_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, MODE_TEXT)
    if text_id < 0:
        raise InputError(f"the model has no <text name='{MODE_TEXT}'>: it was not written by auvmj calibrate")
    start = model.text_adr[text_id]
    return bytes(model.text_data[start : start + model.text_size[text_id] - 1]).decode()


def _dof(model: mujoco.MjModel, joint: str) -> int:
    joint_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
    if joint_id < 0:
        raise InputError(f"the model has no joint named '{joint}'")
    return int(model.jnt_dofadr[joint_id])


def _servo_output(model: mujoco.MjModel) -> int:
    """Index in ``act`` of the servo's output (the last activation of the stern-plane actuator)."""
    actuator = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR)
    if actuator < 0 or model.actuator_actnum[actuator] < 1:
        raise InputError(f"the model has no actuator '{ACTUATOR}' with activation dynamics (a realistic servo)")
    return int(model.actuator_actadr[actuator] + model.actuator_actnum[actuator] - 1)


def linearize(model: mujoco.MjModel, eps: float = FD_EPS) -> tuple[np.ndarray, np.ndarray]:
    """Discrete-time (A, B) of one physics step about the ``trim`` keyframe; state (dq, qvel, act) and,
    for each actuator with a delay (the realistic stern plane), the command it holds for the next step.

    ``mujoco.mjd_transitionFD`` refuses any model with a history buffer, so a model with one is
    differenced here the same way (centred, ``eps``), over its full physics state
    (:func:`_linearize_with_history`)."""
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME)
    if key < 0:
        raise InputError(f"the model has no keyframe named '{TRIM_KEYFRAME}'")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, key)
    mujoco.mj_forward(model, data)
    if model.nhistory:
        return _linearize_with_history(model, data, eps)
    nx = 2 * model.nv + model.na
    a = np.zeros((nx, nx))
    b = np.zeros((nx, model.nu))
    mujoco.mjd_transitionFD(model, data, eps, True, a, b, None, None)
    return a, b


def _delayed_command_slots(model: mujoco.MjModel) -> list[int]:
    """Index in ``data.history`` of the held command of each delayed actuator (one-sample histories:
    2 header values, the sample's time, its value)."""
    slots = []
    for i in range(model.nu):
        samples = int(model.actuator_history[i, 0])
        if samples == 0:
            continue
        if samples != 1:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i)
            raise InputError(f"actuator '{name}' keeps {samples} samples of history: only a one-sample delay is"
                             " linearised")
        slots.append(int(model.actuator_historyadr[i]) + 3)
    return slots


def _linearize_with_history(model: mujoco.MjModel, data: mujoco.MjData, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of one ``mj_step`` by centred differences of the full physics state, for a model whose
    joints are all hinges or slides (qpos is then its own tangent space): state (qpos, qvel, act, held
    commands of the delayed actuators)."""
    if model.nq != model.nv:
        raise InputError("linearising a model with a history buffer needs hinge or slide joints only")
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nominal = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, nominal, spec)
    ctrl0 = data.ctrl.copy()
    slots = _delayed_command_slots(model)
    nq, nv, na = model.nq, model.nv, model.na
    # positions of the states in the full physics state: time, qpos, qvel, act, history, ...
    history0 = 1 + nq + nv + na
    where = list(range(1, history0)) + [history0 + s for s in slots]
    nx = len(where)

    def step(state: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
        mujoco.mj_setState(model, data, state, spec)
        data.ctrl[:] = ctrl
        mujoco.mj_step(model, data)
        out = np.empty_like(nominal)
        mujoco.mj_getState(model, data, out, spec)
        return out[where]

    a = np.zeros((nx, nx))
    b = np.zeros((nx, model.nu))
    for j, i in enumerate(where):
        plus, minus = nominal.copy(), nominal.copy()
        plus[i] += eps
        minus[i] -= eps
        a[:, j] = (step(plus, ctrl0) - step(minus, ctrl0)) / (2 * eps)
    for j in range(model.nu):
        plus, minus = ctrl0.copy(), ctrl0.copy()
        plus[j] += eps
        minus[j] -= eps
        b[:, j] = (step(nominal, plus) - step(nominal, minus)) / (2 * eps)
    mujoco.mj_setState(model, data, nominal, spec)
    data.ctrl[:] = ctrl0
    return a, b


def identify(model: mujoco.MjModel, linearization: tuple[np.ndarray, np.ndarray] | None = None) -> Identification:
    """The hull's continuous-time pitch coefficients, from the linearisation of one step about trim."""
    mode = _model_mode(model)
    a, b = linearization if linearization is not None else linearize(model)
    nv = model.nv
    pitch = _dof(model, PITCH_JOINT)
    rows = [pitch, nv + pitch]
    if mode == "ideal":
        actuator = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR)
        deflection = b[rows, actuator]
        others = np.delete(a[rows], rows, axis=1)
    elif mode == "realistic":
        output = 2 * nv + _servo_output(model)
        # The dcmotor integrates its current before using it (as actearly does): the hull's moment in a
        # step follows the output at the step's end, output+ = a_oo output + b_o u, so per unit of it:
        deflection = a[rows, output] / a[output, output]
        # What reaches the pitch other than through that output (the command does only through it).
        through = np.outer(deflection, np.append(a[output], b[output]))
        rest = np.hstack([a[rows], b[rows]]) - through
        # the disturbance motor acts on the pitch by design: not a coupling of the stern plane
        disturbance = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, DISTURBANCE_ACTUATOR)
        skip = rows + [output] + ([a.shape[1] + disturbance] if disturbance >= 0 else [])
        others = np.delete(rest, skip, axis=1)
    else:
        raise InputError(f"unknown mode '{mode}' in the model (expected 'ideal' or 'realistic')")
    coefficients = continuous_pitch_coefficients(a[np.ix_(rows, rows)], deflection, model.opt.timestep)
    coupling = float(np.max(np.abs(others), initial=0.0) / np.max(np.abs(deflection)))
    return Identification(mode=mode, timestep=float(model.opt.timestep), coefficients=coefficients, coupling=coupling)


def frequency_response(
    model: mujoco.MjModel, omega: np.ndarray, linearization: tuple[np.ndarray, np.ndarray] | None = None
) -> np.ndarray:
    """Complex pitch/command response of the whole discrete linearisation at ``z = exp(j omega dt)``."""
    a, b = linearization if linearization is not None else linearize(model)
    actuator = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR)
    pitch = _dof(model, PITCH_JOINT)
    z = np.exp(1j * np.asarray(omega, dtype=float) * model.opt.timestep)
    eye = np.eye(a.shape[0])
    return np.array([np.linalg.solve(zk * eye - a, b[:, actuator])[pitch] for zk in z])


def plant_response(plant: PitchPlant, omega: np.ndarray) -> np.ndarray:
    """b / (s^2 + a1 s + a0) at s = j omega."""
    s = 1j * np.asarray(omega, dtype=float)
    return plant.b / (s * s + plant.a1 * s + plant.a0)


def relative_error(identified: float, target: float, scale: float) -> float:
    """|identified - target| / |target|, the divisor floored at 1e-6 * ``scale`` (a target of 0 is allowed)."""
    return abs(identified - target) / max(abs(target), 1e-6 * scale)


def compare_with_plant(model: mujoco.MjModel, plant: PitchPlant, omega: np.ndarray | None = None) -> PlantMatch:
    """Compare a model with the plant it was calibrated to (frequency response in ``ideal`` mode only)."""
    linearization = linearize(model)
    found = identify(model, linearization)
    c = found.coefficients
    scale = max(abs(plant.b), abs(plant.a1), abs(plant.a0))
    errors = {
        "b": relative_error(c.b, plant.b, scale),
        "a1": relative_error(c.a1, plant.a1, scale),
        "a0": relative_error(c.a0, plant.a0, scale),
    }
    magnitude_error = phase_error = None
    if found.mode == "ideal":
        if omega is None:
            omega = np.logspace(np.log10(FREQUENCY_BAND_RAD_S[0]), np.log10(FREQUENCY_BAND_RAD_S[1]), 41)
        ratio = frequency_response(model, omega, linearization) / plant_response(plant, omega)
        magnitude_error = float(np.max(np.abs(np.abs(ratio) - 1.0)))
        phase_error = float(np.max(np.abs(np.degrees(np.angle(ratio)))))
    return PlantMatch(
        target=plant,
        identified=c,
        coefficient_errors=errors,
        max_rel_error=max(errors.values()),
        max_magnitude_error=magnitude_error,
        max_phase_error_deg=phase_error,
    )


SERVO_STEPS_RAD = (0.01, 0.1, 0.2, 0.4363)  # the model card's servo table (0.4363 rad: a full 25 deg step)
RISE_FRACTION = 1.0 - np.exp(-1.0)  # 63.2 %: one time constant of a first-order lag


def rise_time_s(model: mujoco.MjModel, amplitude_rad: float, fraction: float = RISE_FRACTION,
                max_time_s: float = 2.0) -> float:
    """Time (s) for the stern-plane hinge angle to reach ``fraction`` of a command step from trim.

    Simulates the model from its ``trim`` keyframe with the command stepped to ``amplitude_rad`` at
    t = 0, and interpolates linearly between physics steps. The hull moves as it will; nothing of its
    motion reaches the plane.
    """
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME)
    if key < 0:
        raise InputError(f"the model has no keyframe named '{TRIM_KEYFRAME}'")
    _dof(model, HINGE_JOINT)  # a clear error for a model without the hinge
    hinge = int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, HINGE_JOINT)])
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, key)
    actuator = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR)
    data.ctrl[actuator] = amplitude_rad
    target = fraction * amplitude_rad
    before = (data.time, float(data.qpos[hinge]))
    while data.time < max_time_s:
        mujoco.mj_step(model, data)
        now = (data.time, float(data.qpos[hinge]))
        if abs(now[1]) >= abs(target):
            (t0, y0), (t1, y1) = before, now
            return t0 + (t1 - t0) * (target - y0) / (y1 - y0)
        before = now
    raise InputError(f"the stern plane did not reach {fraction:.0%} of a {amplitude_rad:g} rad step in {max_time_s:g} s")

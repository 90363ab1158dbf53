"""A vehicle file: the MJCF a scenario's ``vehicle = "PATH.xml"`` (``--vehicle PATH.xml``) names, checked where it
is read, and what the testbed computes from its physics.

Two kinds (``<text name="auvmj_kind">``), each the layout one of the testbed's writers produces:

- ``pitch_hinge``: the paper's hull pitching on a hinge at its centre of buoyancy, as ``auvmj calibrate --out``
  and ``auvmj identify --out`` write it (:func:`auvmj.vehicle.calibration.render_mjcf`);
- ``vertical_plane``: free in surge, heave and pitch, as :func:`auvmj.vehicle.remus100.build_remus100` writes
  REMUS 100 (``models/remus100/remus100.xml``, or the model at another speed).

A user's edited copy of either runs as long as it keeps what the loop reads (the names below). The file
records in ``<custom>`` only what MuJoCo cannot say: its kind, its mode (``auvmj_mode``: ``ideal`` or
``realistic``, the servo model the loop assumes), its nominal forward speed (``auvmj_cruise_speed_m_s``, m/s)
and, in an ideal-mode file, whose actuator has no servo dynamics to read them from, the servo's lag (s) and
rate limit (rad/s) it stands for (``auvmj_servo_nominal``). Everything else is computed from the file's own
physics: the linear model the stability check, fidelity and margins use is the file linearised at its ``trim``
keyframe (``mjd_transitionFD``, :mod:`auvmj.vehicle.linearise` and :func:`auvmj.vehicle.remus100.linearise_model`),
so an edited damping changes it; the servo's limit, lag and rate limit are read from the ``stern_plane``
actuator, its reflected inertia from the hinge's armature; the trim from the keyframe; the sizes the log's scene
draws from the hull and plane geoms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from auvmj.errors import InputError
from auvmj.vehicle.linearise import (
    ACTUATOR,
    DISTURBANCE_ACTUATOR,
    HINGE_JOINT,
    HINGE_KIND,
    KIND_TEXT,
    MODE_TEXT,
    PITCH_JOINT,
    SERVO_NUMERIC,
    SPEED_NUMERIC,
    TRIM_KEYFRAME,
    VERTICAL_PLANE_KIND,
)

KINDS = {
    HINGE_KIND: "the paper's hull on a hinge, as auvmj calibrate --out writes it",
    VERTICAL_PLANE_KIND: "free in surge, heave and pitch, as models/remus100/remus100.xml",
}
# What the loop reads of each kind, by MuJoCo object type (names as the writers give them).
REQUIRED = {
    HINGE_KIND: {
        "joint": (PITCH_JOINT, HINGE_JOINT),
        "actuator": (ACTUATOR, DISTURBANCE_ACTUATOR),
        "sensor": ("pitch", "pitch_rate", "stern_plane_angle"),
        "body": ("hull", "stern_plane"),
        "geom": ("hull_shell", "stern_plane_fins"),
    },
    VERTICAL_PLANE_KIND: {
        "joint": ("surge", "heave", PITCH_JOINT, HINGE_JOINT),
        "actuator": (ACTUATOR, DISTURBANCE_ACTUATOR, "propeller"),
        "sensor": ("pitch", "pitch_rate", "stern_plane_angle", "depth", "body_velocity"),
        "body": ("hull", "stern_plane"),
        "geom": ("hull_shell", "stern_plane_fins"),
        "site": ("centre_of_buoyancy",),
    },
}
_OBJECTS = {"joint": mujoco.mjtObj.mjOBJ_JOINT, "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR,
            "sensor": mujoco.mjtObj.mjOBJ_SENSOR, "body": mujoco.mjtObj.mjOBJ_BODY, "geom": mujoco.mjtObj.mjOBJ_GEOM,
            "site": mujoco.mjtObj.mjOBJ_SITE}
# The keyframe must be a trim: the hull's accelerations there at most this (m/s^2, rad/s^2). The builders' trims
# leave below 1e-8; a file whose edits move its equilibrium (a shifted centre of gravity) is refused rather than
# linearised about a state that is not one.
MAX_TRIM_ACCELERATION = 1e-6
# The keyframe's forward speed and the recorded nominal speed agree to this (relative).
SPEED_TOLERANCE = 1e-3


@dataclass(frozen=True)
class VehicleFile:
    """A checked vehicle file: its text, its compiled model and what its ``<custom>`` element records."""

    path: str
    xml: str
    model: mujoco.MjModel
    kind: str
    mode: str
    cruise_speed_m_s: float
    servo_nominal: tuple[float, float] | None  # (lag s, rate limit rad/s) of an ideal-mode file

    @property
    def label(self) -> str:
        return f"vehicle {self.path!r}"

    @property
    def name(self) -> str:
        """What logs and reports call it: the file's name without ``.xml``."""
        return Path(self.path).stem


def custom_text(m: mujoco.MjModel, name: str) -> str | None:
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXT, name)
    if i < 0:
        return None
    start = int(m.text_adr[i])
    return bytes(m.text_data[start: start + int(m.text_size[i]) - 1]).decode(errors="replace")


def custom_numeric(m: mujoco.MjModel, name: str) -> tuple[float, ...] | None:
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if i < 0:
        return None
    start = int(m.numeric_adr[i])
    return tuple(float(x) for x in m.numeric_data[start: start + int(m.numeric_size[i])])


def _id(m: mujoco.MjModel, kind: str, name: str) -> int:
    return mujoco.mj_name2id(m, _OBJECTS[kind], name)


def read(path: str, mode: str | None = None) -> VehicleFile:
    """The vehicle file at ``path``, checked: one line naming the file and what it lacks otherwise (not MJCF,
    not loadable, missing names, custom fields, keyframe, a kind it does not know, a keyframe that is no trim).
    ``mode``: the run's servo model, which must be the file's."""
    from auvmj.inputs import read_text

    text = read_text(path, "vehicle file", "an MJCF .xml file")
    label = f"vehicle {path!r}"
    try:
        m = mujoco.MjModel.from_xml_string(text)
    except ValueError as exc:
        first = " ".join(str(exc).split()) or "MuJoCo could not load it"
        raise InputError(f"{label} is not an MJCF model MuJoCo loads: {first}") from None
    kind = custom_text(m, KIND_TEXT)
    if kind is None:
        raise InputError(f"{label} lacks <text name='{KIND_TEXT}'> in its <custom> element: the kind of vehicle "
                         f"({', '.join(KINDS)}) is what the testbed needs to know and MuJoCo cannot say "
                         "(every file auvmj writes has it; docs/vehicle.md)")
    if kind not in KINDS:
        raise InputError(f"{label}: {KIND_TEXT} = {kind!r} is not a kind the testbed knows; the kinds are "
                         + "; ".join(f"{k} ({what})" for k, what in KINDS.items()))
    missing = [f"{what} {name!r}" for what, names in REQUIRED[kind].items() for name in names
               if _id(m, what, name) < 0]
    if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME) < 0:
        missing.append(f"keyframe {TRIM_KEYFRAME!r}")
    file_mode = custom_text(m, MODE_TEXT)
    if file_mode is None:
        missing.append(f"<text name='{MODE_TEXT}'> (ideal or realistic)")
    speed = custom_numeric(m, SPEED_NUMERIC)
    if speed is None:
        missing.append(f"<numeric name='{SPEED_NUMERIC}'> (the nominal forward speed, m/s)")
    servo = custom_numeric(m, SERVO_NUMERIC)
    if kind == HINGE_KIND and file_mode == "ideal" and servo is None:
        missing.append(f"<numeric name='{SERVO_NUMERIC}'> (an ideal file's servo lag, s, and rate limit, rad/s)")
    if missing:
        raise InputError(f"{label} ({kind}) lacks what the testbed needs: {', '.join(missing)}")
    if file_mode not in ("ideal", "realistic") or (kind == VERTICAL_PLANE_KIND and file_mode != "realistic"):
        allowed = "realistic" if kind == VERTICAL_PLANE_KIND else "ideal or realistic"
        raise InputError(f"{label}: {MODE_TEXT} = {file_mode!r} must be {allowed} for a {kind} vehicle")
    if len(speed) != 1 or not (math.isfinite(speed[0]) and speed[0] > 0.0):
        raise InputError(f"{label}: {SPEED_NUMERIC} = {list(speed)} must be one speed > 0 (m/s)")
    if file_mode == "ideal" and not (len(servo) == 2 and all(math.isfinite(x) and x > 0.0 for x in servo)):
        raise InputError(f"{label}: {SERVO_NUMERIC} = {list(servo)} must be a lag (s) and a rate limit (rad/s), "
                         "both > 0")
    shapes = {"hull_shell": ("ellipsoid",) if kind == HINGE_KIND else ("capsule", "ellipsoid"),
              "stern_plane_fins": ("box",)}
    for geom, allowed in shapes.items():
        shape = mujoco.mjtGeom(int(m.geom_type[_id(m, "geom", geom)])).name.removeprefix("mjGEOM_").lower()
        if shape not in allowed:
            raise InputError(f"{label}: its geom {geom!r} is a {shape}; the testbed reads its size as "
                             f"{' or '.join(allowed)} ({kind}: the log's scene and the description draw it so)")
    has_servo = int(m.actuator_actnum[_id(m, "actuator", ACTUATOR)]) > 0
    if has_servo != (file_mode == "realistic"):
        raise InputError(f"{label}: {MODE_TEXT} = {file_mode!r} but its actuator {ACTUATOR!r} "
                         + ("has servo dynamics (an activation)" if has_servo else "has no servo dynamics (no "
                            "activation: the lag and rate limit of a realistic servo)"))
    if mode is not None and mode != file_mode:
        article = "an" if file_mode == "ideal" else "a"
        raise InputError(f"{label} is {article} {file_mode}-mode file (its <text name='{MODE_TEXT}'>), so it runs "
                         f"in {file_mode} mode only, not {mode} (mode = \"{file_mode}\", --mode {file_mode})")
    f = VehicleFile(path, text, m, kind, file_mode, float(speed[0]),
                    tuple(servo) if file_mode == "ideal" else None)
    _check_trim(f)
    return f


def trim_data(f: VehicleFile) -> mujoco.MjData:
    d = mujoco.MjData(f.model)
    mujoco.mj_resetDataKeyframe(f.model, d, mujoco.mj_name2id(f.model, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME))
    mujoco.mj_forward(f.model, d)
    return d


def _qpos(m: mujoco.MjModel, joint: str) -> int:
    return int(m.jnt_qposadr[_id(m, "joint", joint)])


def _dof(m: mujoco.MjModel, joint: str) -> int:
    return int(m.jnt_dofadr[_id(m, "joint", joint)])


def _check_trim(f: VehicleFile) -> None:
    m = f.model
    d = trim_data(f)
    hull = (PITCH_JOINT,) if f.kind == HINGE_KIND else ("surge", "heave", PITCH_JOINT)
    worst = max(abs(float(d.qacc[_dof(m, j)])) for j in hull)
    if not math.isfinite(worst) or worst > MAX_TRIM_ACCELERATION:
        raise InputError(f"{f.label}: its keyframe {TRIM_KEYFRAME!r} is not a trim: the hull accelerates there "
                         f"({worst:.3g} m/s^2 or rad/s^2 in {', '.join(hull)}; at most {MAX_TRIM_ACCELERATION:g}): "
                         "re-solve the trim after an edit that moves the equilibrium")
    if f.kind == HINGE_KIND:
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME)
        off = [j for j in (PITCH_JOINT, HINGE_JOINT) if m.key_qpos[key, _qpos(m, j)] != 0.0]
        if off:
            raise InputError(f"{f.label}: the hull on a hinge trims level with its plane centred, but its keyframe "
                             f"{TRIM_KEYFRAME!r} sets {' and '.join(off)} off zero")
    else:
        speed = _speed(m, d)
        if abs(speed - f.cruise_speed_m_s) > SPEED_TOLERANCE * f.cruise_speed_m_s:
            raise InputError(f"{f.label}: its keyframe {TRIM_KEYFRAME!r} flies at {speed:.6g} m/s, not the "
                             f"{f.cruise_speed_m_s:g} m/s its {SPEED_NUMERIC} records")


def servo(f: VehicleFile):
    """The stern-plane servo (:class:`~auvmj.vehicle.description.Servo`): its limit from the actuator's
    ``ctrlrange``, lag and rate limit from its dynamics (``dcmotor`` ``inductance`` and ``controller`` slewmax)
    or, in an ideal file, from ``auvmj_servo_nominal``; reflected inertia: the hinge's armature."""
    from auvmj.vehicle.description import Servo

    m = f.model
    a = _id(m, "actuator", ACTUATOR)
    if f.servo_nominal is not None:
        lag, rate = f.servo_nominal
    else:
        lag, rate = float(m.actuator_dynprm[a, 0]), float(m.actuator_dynprm[a, 7])
    try:
        return Servo(deflection_limit_rad=float(m.actuator_ctrlrange[a, 1]), time_constant_s=lag,
                     rate_limit_rad_s=rate, reflected_inertia_kg_m2=float(m.dof_armature[_dof(m, HINGE_JOINT)]))
    except InputError as exc:
        raise InputError(f"{f.label}: its stern-plane servo: {exc}") from None


def _geom_size(m: mujoco.MjModel, name: str) -> np.ndarray:
    return m.geom_size[_id(m, "geom", name)]


def plane_geometry(f: VehicleFile) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(hinge position in the hull frame, plane half-sizes) in m, from the ``stern_plane`` body and its box."""
    m = f.model
    pos = m.body_pos[_id(m, "body", "stern_plane")]
    return (tuple(float(x) for x in pos), tuple(float(x) for x in _geom_size(m, "stern_plane_fins")))


def hinge_vehicle(f: VehicleFile):
    """The :class:`~auvmj.vehicle.description.VehicleDescription` of a ``pitch_hinge`` file: the hull spheroid
    from the ``hull_shell`` ellipsoid, the plane from its body and box, the servo (:func:`servo`), gravity from
    the options, the speed recorded, and the water density that makes the hull neutrally buoyant with the
    file's own mass (the description's assumption)."""
    from auvmj.vehicle.description import SternPlane, VehicleDescription

    m = f.model
    a, b, _ = (float(x) for x in _geom_size(m, "hull_shell"))
    mass = float(m.body_mass[_id(m, "body", "hull")] + m.body_mass[_id(m, "body", "stern_plane")])
    (hinge_x, _, _), (chord, span, thickness) = plane_geometry(f)
    radius = b * math.sqrt(max(0.0, 1.0 - (hinge_x / a) ** 2))
    try:
        return VehicleDescription(
            hull_length_m=2 * a, hull_diameter_m=2 * b, water_density_kg_m3=mass / (4.0 / 3.0 * math.pi * a * b * b),
            gravity_m_s2=-float(m.opt.gravity[2]), forward_speed_m_s=f.cruise_speed_m_s,
            stern_plane=SternPlane(fin_span_m=span - radius, chord_m=2 * chord, thickness_m=2 * thickness,
                                   hinge_x_m=hinge_x),
            servo=servo(f))
    except InputError as exc:
        raise InputError(f"{f.label}: {exc}") from None


def hinge_calibration(f: VehicleFile):
    """(:class:`~auvmj.vehicle.calibration.CalibrationParams`, :class:`~auvmj.plant.PitchPlant`) of a
    ``pitch_hinge`` file: the plant is the file linearised at its trim (:func:`auvmj.vehicle.linearise.identify`,
    continuous time); the realised (discrete-corrected) coefficients are those of the same one-step map read as
    MuJoCo's implicitfast step (:func:`auvmj.vehicle.calibration.sampled_pitch_model`); the rest is read from the
    model (masses, armatures, damping, the drive tendon, the actuators)."""
    from auvmj.vehicle.calibration import CalibrationParams
    from auvmj.vehicle.linearise import PitchCoefficients, identify, linearize

    m = f.model
    dt = float(m.opt.timestep)
    lin = linearize(m)
    found = identify(m, lin)
    a, b = lin
    nv = m.nv
    p = _dof(m, PITCH_JOINT)
    act = _id(m, "actuator", ACTUATOR)
    if f.mode == "ideal":
        deflection = b[[p, nv + p], act]
    else:
        out = 2 * nv + int(m.actuator_actadr[act] + m.actuator_actnum[act] - 1)
        deflection = a[[p, nv + p], out] / a[out, out]
    beta = float(a[nv + p, nv + p])  # J / (J + dt D) of the implicit damping
    realised = PitchCoefficients(b=float(deflection[1]) / (beta * dt), a1=(1.0 / beta - 1.0) / dt,
                                 a0=-float(a[nv + p, p]) / (beta * dt), b1=0.0)
    d = trim_data(f)
    full = np.zeros((nv, nv))
    mujoco.mj_fullM(m, d, full)
    j = float(full[p, p])
    hull, plane = _id(m, "body", "hull"), _id(m, "body", "stern_plane")
    hull_mass, total = float(m.body_mass[hull]), float(m.body_mass[hull] + m.body_mass[plane])
    hinge = _dof(m, HINGE_JOINT)
    tendon = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, "stern_plane_drive")
    coefs = {}
    if tendon >= 0:
        adr = int(m.tendon_adr[tendon])
        for k in range(int(m.tendon_num[tendon])):
            coefs[int(m.wrap_objid[adr + k])] = float(m.wrap_prm[adr + k])
    realistic = f.mode == "realistic"
    gain = float(m.actuator_gear[act, 0] if realistic else m.actuator_gainprm[act, 0])
    sv = servo(f)
    delay = float(m.actuator_delay[act])  # s: the realistic plane's one-step command delay
    params = CalibrationParams(
        mode=f.mode, timestep=dt, coefficients=realised, mass_kg=hull_mass,
        inertia_cg_kg_m2=tuple(float(x) for x in m.body_inertia[hull]),
        cg_pos_m=tuple(float(x) for x in m.body_ipos[hull]),
        bg_m=-float(m.body_ipos[hull][2]) * hull_mass / total,
        pitch_armature_kg_m2=float(m.dof_armature[p]), pitch_inertia_kg_m2=j,
        pitch_damping_nms_per_rad=float(m.dof_damping[p]), restoring_nm_per_rad=realised.a0 * j,
        moment_gain_nm_per_rad=realised.b * j,
        drive_pitch_coef=coefs.get(_id(m, "joint", PITCH_JOINT), 0.0),
        drive_hinge_coef=coefs.get(_id(m, "joint", HINGE_JOINT), 0.0),
        hinge_stiffness=float(m.jnt_stiffness[_id(m, "joint", HINGE_JOINT)]),
        hinge_damping=float(m.dof_damping[hinge]), hinge_armature_kg_m2=float(m.dof_armature[hinge]),
        actuator_gain=gain, servo_time_constant_s=sv.time_constant_s if realistic else 0.0,
        servo_rate_limit_rad_s=sv.rate_limit_rad_s if realistic else 0.0,
        deflection_limit_rad=sv.deflection_limit_rad,
        disturbance_gear=float(m.actuator_gear[_id(m, "actuator", DISTURBANCE_ACTUATOR), 0]),
        command_delay_steps=int(round(delay / dt)),
    )
    return params, found.coefficients.as_plant()


def restoring_nm_per_rad(f: VehicleFile) -> float:
    """-dM/dtheta (N m/rad) of gravity and buoyancy on the pitch joint at the trim pitch, velocities zero
    (centred differences of MuJoCo's bias and passive forces): the wave-slope moment's scale, m g BG."""
    m = f.model
    d = trim_data(f)
    p, pq = _dof(m, PITCH_JOINT), _qpos(m, PITCH_JOINT)
    base = d.qpos.copy()
    eps = 1e-6

    def moment(theta: float) -> float:
        d.qpos[:] = base
        d.qpos[pq] = theta
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        return float(d.qfrc_passive[p] - d.qfrc_bias[p])

    theta0 = float(base[pq])
    return -(moment(theta0 + eps) - moment(theta0 - eps)) / (2 * eps)


def plane_trim(f: VehicleFile) -> tuple[float, float, float]:
    """(pitch rad, plane rad, thrust N) of a ``vertical_plane`` file's trim keyframe."""
    m = f.model
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME)
    return (float(m.key_qpos[key, _qpos(m, PITCH_JOINT)]), float(m.key_qpos[key, _qpos(m, HINGE_JOINT)]),
            float(m.key_ctrl[key, _id(m, "actuator", "propeller")]))


@dataclass(frozen=True)
class Retrim:
    """A ``vertical_plane`` model's trim keyframe solved again (:func:`solve_vertical_plane_trim`): the arrays
    of its ``<key>`` and the hull's largest acceleration left there (m/s^2 or rad/s^2)."""

    qpos: np.ndarray
    qvel: np.ndarray
    act: np.ndarray
    ctrl: np.ndarray
    residual: float


def solve_vertical_plane_trim(m: mujoco.MjModel, where: str) -> Retrim:
    """The trim of a ``vertical_plane`` model whose equilibrium an edit moved (a fitted fin lift or Munk term):
    the pitch, plane angle and propeller thrust at which the hull has no surge, heave or pitch acceleration,
    at the keyframe's velocity (level flight at its speed, no pitch rate) with the centre of buoyancy where
    the keyframe has it, solved from the keyframe's values (scipy's ``fsolve``, as the REMUS 100 builder
    solves its own). The servo's states and command are the plane angle, as the builder writes them.
    :class:`InputError` naming ``where`` if no trim exists inside the plane's limit."""
    from scipy import optimize

    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME)
    if key < 0:
        raise InputError(f"{where}: the file has no keyframe {TRIM_KEYFRAME!r} to solve the trim from")
    d = mujoco.MjData(m)
    pitch, hinge = _qpos(m, PITCH_JOINT), _qpos(m, HINGE_JOINT)
    plane, propeller = _id(m, "actuator", ACTUATOR), _id(m, "actuator", "propeller")
    act = slice(int(m.actuator_actadr[plane]), int(m.actuator_actadr[plane] + m.actuator_actnum[plane]))
    hull = [_dof(m, j) for j in ("surge", "heave", PITCH_JOINT)]
    slides = [_qpos(m, j) for j in ("surge", "heave")]
    cb = _id(m, "site", "centre_of_buoyancy")

    def load(p: np.ndarray) -> None:
        theta, delta, thrust = p
        mujoco.mj_resetDataKeyframe(m, d, key)
        d.qpos[pitch], d.qpos[hinge] = theta, delta
        d.act[act] = delta
        d.ctrl[plane], d.ctrl[propeller] = delta, thrust
        mujoco.mj_forward(m, d)

    start = np.array([m.key_qpos[key, pitch], m.key_qpos[key, hinge], m.key_ctrl[key, propeller]], dtype=float)
    load(start)
    cb0 = d.site_xpos[cb].copy()

    def residual(p: np.ndarray) -> np.ndarray:
        load(p)
        return d.qacc[hull].copy()

    solution, _, found, _ = optimize.fsolve(residual, start, xtol=1e-12, full_output=True)
    worst = float(np.max(np.abs(residual(solution))))
    limit = float(np.max(np.abs(m.actuator_ctrlrange[plane]))) if m.actuator_ctrllimited[plane] else math.inf
    if found != 1 or not math.isfinite(worst) or worst > MAX_TRIM_ACCELERATION / 100 or abs(solution[1]) > limit:
        raise InputError(f"{where}: with these values the vehicle has no level trim at {_speed(m, d):.4g} m/s inside "
                         f"the plane's limit (+-{math.degrees(limit):.3g} deg)")
    # the centre of buoyancy back where the keyframe has it: the slides moved by its offset (x and z, world)
    load(solution)
    axes = np.array([m.jnt_axis[_id(m, "joint", j)][[0, 2]] for j in ("surge", "heave")]).T
    d.qpos[slides] += np.linalg.solve(axes, (cb0 - d.site_xpos[cb])[[0, 2]])
    mujoco.mj_forward(m, d)
    return Retrim(d.qpos.copy(), d.qvel.copy(), d.act.copy(), d.ctrl.copy(),
                  float(np.max(np.abs(d.qacc[hull]))))


def _speed(m: mujoco.MjModel, d: mujoco.MjData) -> float:
    velocity = d.sensordata[m.sensor_adr[_id(m, "sensor", "body_velocity")]:][:3]
    return float(math.hypot(velocity[0], velocity[2]))


def hull_size(f: VehicleFile) -> tuple[float, float]:
    """(length, diameter) in m of the ``hull_shell`` geom (a capsule as the REMUS builder draws it, or an
    ellipsoid)."""
    m = f.model
    g = _id(m, "geom", "hull_shell")
    size = m.geom_size[g]
    if int(m.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
        return 2.0 * float(size[1] + size[0]), 2.0 * float(size[0])
    return 2.0 * float(size[0]), 2.0 * float(max(size[1], size[2]))


def body_mass_matrix(f: VehicleFile) -> np.ndarray:
    """MuJoCo's mass matrix (rigid + armature) of a ``vertical_plane`` file in Prestero's (u, w down, q) at the
    centre of buoyancy, at the trim pitch: J^T M J with J the map from (u, w, q) to the surge and heave slides'
    and the pitch hinge's velocities (the slides world-fixed along their axes, the hinge at its station x_c on
    the hull axis), as :func:`auvmj.vehicle.remus100.body_mass_matrix` for the builder's own design."""
    m = f.model
    d = trim_data(f)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    surge, heave, pitch = (_id(m, "joint", j) for j in ("surge", "heave", PITCH_JOINT))
    x_c = float(m.jnt_pos[pitch][0])
    theta = float(d.qpos[_qpos(m, PITCH_JOINT)])
    ct, st = math.cos(theta), math.sin(theta)
    slides = np.array([[m.jnt_axis[surge][0], m.jnt_axis[heave][0]], [m.jnt_axis[surge][2], m.jnt_axis[heave][2]]])
    world = np.array([[ct, st, -x_c * st], [st, -ct, x_c * ct]])  # (x, z up) velocity of the point x_c per (u, w, q)
    jac = np.zeros((m.nv, 3))
    jac[[_dof(m, "surge"), _dof(m, "heave")]] = np.linalg.solve(slides, world)
    jac[_dof(m, PITCH_JOINT), 2] = 1.0
    return jac.T @ full @ jac


def pitch_only_plant(f: VehicleFile, a: np.ndarray, b: np.ndarray):
    """The b / (s^2 + a1 s + a0) of a ``vertical_plane`` file pitching alone (surge and heave held, not their
    accelerations): the forces behind its linearisation ``a``, ``b`` (x = u, w, q, theta, depth; input the plane),
    F = M (A, B) with its own mass matrix (:func:`body_mass_matrix`), pitch row over the pitch inertia. For
    REMUS 100 the model a designer reading the vehicle as the paper did would identify, as
    :func:`auvmj.vehicle.prestero.pitch_only_tf` is of Prestero's published coefficients."""
    from auvmj.plant import PitchPlant

    mass = body_mass_matrix(f)
    forces, plane = mass @ a[:3], mass @ b[:3]
    inertia = mass[2, 2]
    return PitchPlant(b=float(plane[2, 0] / inertia), a1=float(-forces[2, 2] / inertia),
                      a0=float(-forces[2, 3] / inertia))

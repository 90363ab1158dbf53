"""Calibrate the MuJoCo hull to an identified pitch model b / (s^2 + a1 s + a0), and write its MJCF.

Public API (what the closed-loop code calls)::

    build_model(plant=PAPER_PLANT, vehicle=DEFAULT_VEHICLE, mode="ideal", timestep=DEFAULT_TIMESTEP_S)
        -> CalibratedModel          # .xml (complete MJCF text), .params, .mode, .timestep,
                                    # .deflection_limit_rad, .plant, .vehicle, .params_dict()
    solve_parameters(plant, vehicle, mode, timestep) -> CalibrationParams   # the numbers only
    max_holdable_pitch_rad(plant_or_calibrated_model=PAPER_PLANT, vehicle=DEFAULT_VEHICLE,
                           physical=True) -> float

    auvmj.vehicle.linearise.compare_with_plant(mujoco_model, plant) -> PlantMatch   # the check auvmj calibrate runs

The vehicle's geometry for drawing (Foxglove sizes are full lengths, MuJoCo's half lengths) is in
:class:`auvmj.vehicle.description.VehicleDescription`: ``hull_semi_axes_m`` (ellipsoid ``hull_shell``),
``stern_plane_half_size_m`` (box ``stern_plane_fins``), ``stern_plane_hinge_pos_m`` (in the hull frame,
origin at the centre of buoyancy).

``CalibratedModel.xml`` loads with ``mujoco.MjModel.from_xml_string`` and dm_control's
``Physics.from_xml_string``. Names in it: joints ``pitch`` and ``stern_plane_hinge``, actuator
``stern_plane`` (commanded stern-plane angle, rad), sensors ``pitch`` (rad), ``pitch_rate`` (rad/s),
``stern_plane_angle`` (rad), bodies ``hull`` and ``stern_plane``, keyframe ``trim``. Angles: pitch
positive nose up, stern plane positive trailing edge down (both joints turn about -y, +x forward,
+z up), so a positive deflection pitches the nose down and the paper's ``b`` is negative.

The physics (model card: ``models/auv_pitch/README.md``): the hull pitches about its centre of
buoyancy (joint ``pitch``); its centre of gravity hangs BG below, so gravity gives exactly
``-m g BG sin(theta)``; joint ``armature`` is its added inertia and joint ``damping`` its damping;
the stern-plane moment ``M_delta * delta`` reaches the hull along the fixed tendon
``stern_plane_drive``. The vehicle fixes mass, inertia, added inertia (Lamb's k-factor), geometry,
speed and servo; the plant fixes the rest: ``a0 J = m g BG`` (solved for BG, with J = I + m BG^2
growing with it), ``a1 J = D``, ``b J = M_delta``.

MuJoCo steps the pitch with a semi-implicit Euler step, whose poles sit O(dt) away from exact
sampling (0.5 % in a1 at 1 ms). The calibration therefore solves for the coefficients whose
*discrete* step has exactly the poles and DC gain of the plant sampled with a zero-order hold
(:func:`discrete_corrected_coefficients`); the corrections are listed in the model card.
"""

from __future__ import annotations

import cmath
import functools
import math
from dataclasses import dataclass, fields

import numpy as np

from auvmj.errors import InputError
from auvmj.plant import PAPER_PLANT, PitchPlant
from auvmj.scenario.spec import MODES  # the servo models, as the scenario names them: one list in the project
from auvmj.vehicle.description import DEFAULT_VEHICLE, VehicleDescription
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
    PitchCoefficients,
    continuous_pitch_coefficients,
)

__all__ = [
    "ACTUATOR",
    "DEFAULT_TIMESTEP_S",
    "DISTURBANCE_ACTUATOR",
    "HINGE_JOINT",
    "MODES",
    "check_mode",
    "PITCH_JOINT",
    "TRIM_KEYFRAME",
    "CalibratedModel",
    "CalibrationParams",
    "build_model",
    "TermError",
    "continuous_a0_limit",
    "discrete_corrected_coefficients",
    "follower_max_timestep_s",
    "full_deflection_ratio",
    "max_holdable_pitch_rad",
    "max_representable_a0",
    "solve_parameters",
]



def check_mode(mode: str, name: str = "mode") -> str:
    """``mode`` if it is one of :data:`MODES`, else an InputError; ``name`` is what the message calls
    it (a command passes its flag, ``--on``)."""
    if mode not in MODES:
        raise InputError(f"{name} must be one of {', '.join(MODES)}, got {mode!r}")
    return mode

# 1 ms: ideal-mode controllers run at the physics rate, and 1 kHz keeps the sampling phase lag at
# 10 rad/s to 0.29 deg; a 20 s episode is 20 000 steps (tens of ms); the 50 ms servo gets 50 steps.
DEFAULT_TIMESTEP_S = 0.001

BODY_HULL = "hull"
BODY_STERN_PLANE = "stern_plane"
TENDON_DRIVE = "stern_plane_drive"

# The stern-plane body carries a token mass and inertia so that it is inertially decoupled from the
# hull (its real inertia is in the hinge armature, see auvmj.vehicle.Servo); its mass is balanced in
# the hull's centre of gravity so it adds no trim moment.
TOKEN_MASS_KG = 1e-6
TOKEN_INERTIA_KG_M2 = 1e-12
# Ideal mode: the hinge follows the command as a stiff spring-damper (for display and the sensor; the
# hull's moment comes straight from the command), designed by the poles of its discrete step: real
# and positive, so it never overshoots into the end stop, and settled (1e-4) within 14 steps.
FOLLOWER_DISCRETE_POLES = (0.5, 0.1)
# MuJoCo computes no gravity moment for a centre-of-mass offset of 5e-7 m (measured, 4.0.1); 2e-6 m is
# resolved. Smaller non-zero BG is refused rather than silently lost.
MIN_RESOLVED_BG_M = 1e-5
# Joint-limit softness of the hinge's end stops (s): twice the timestep, MuJoCo's stiffest advised.
LIMIT_TIME_CONSTANT_STEPS = 2.0

# The realistic stern plane applies its command one physics step late (MuJoCo's actuator `delay` with
# a one-sample history). Why one step: under a command u held from t_k, the continuous servo-and-hull
# chain sampled every dt (its exact zero-order-hold map, python-control's c2d) has, for a chain of
# relative degree 3 with poles far below 1/dt, the numerator dt^3/6 (z^2 + 4 z + 1) ~ z at
# z = exp(j w dt), one sample of delay. MuJoCo's step takes two half samples less:
# - the dcmotor's current x (the servo's lag) is integrated before the step's force uses it
#   (x_{k+1} = e x_k + (1 - e) u_k, force M_delta x_{k+1} over the step; actearly, which a dcmotor
#   cannot turn off): the step feels x at its end, where the continuous hull feels x over the step,
#   on average at its middle: half a sample early;
# - the semi-implicit step advances the pitch with the new velocity (theta_{k+1} = theta_k + dt q_{k+1}):
#   numerator dt^2 z against the hold's dt^2 (z + 1) / 2, half a sample early (1/cos(w dt / 2) in gain).
# So the undelayed file leads the exact sampled-data loop by w dt (measured from its linearisation:
# 0.9975 w dt at 1 ms, 0.4991 of it from the hull, as the ideal file shows), and one sample of delay
# leaves 0.0025 w dt of lag (2.5 us) and a gain (w dt)^2 / 6 high (1.7e-5 at 10 rad/s).
# Ideal mode keeps no delay: its command-to-pitch response is G(jw) itself (the hull's half sample
# cancels the half sample of a zero-order hold at the physics rate; see the model card).
REALISTIC_COMMAND_DELAY_STEPS = 1


@dataclass(frozen=True)
class CalibrationParams:
    """Every number the MJCF needs, SI units. ``J`` is the pitch inertia about the hinge incl. armature."""

    mode: str
    timestep: float
    coefficients: PitchCoefficients  # discrete-corrected (b, a1, a0) the file realises; b1 unused
    mass_kg: float  # hull body (vehicle less the token plane mass)
    inertia_cg_kg_m2: tuple[float, float, float]
    cg_pos_m: tuple[float, float, float]  # hull body's inertial pos: (balance, 0, -BG * m_total / m_hull)
    bg_m: float  # centre of gravity of hull + plane below the centre of buoyancy
    pitch_armature_kg_m2: float  # added inertia
    pitch_inertia_kg_m2: float  # J: rigid about the hinge + armature (= qM[pitch, pitch])
    pitch_damping_nms_per_rad: float  # D = a1 J
    restoring_nm_per_rad: float  # m g BG = a0 J
    moment_gain_nm_per_rad: float  # M_delta = b J
    # The fixed tendon L = c theta + delta that carries the stern-plane moment (no stiffness of its own).
    drive_pitch_coef: float  # c = M_delta / actuator_gain
    drive_hinge_coef: float
    # The hinge: a stiff spring-damper that follows the actuator's force (both modes).
    hinge_stiffness: float  # N m/rad
    hinge_damping: float  # N m s/rad
    hinge_armature_kg_m2: float
    # The stern_plane actuator: a force of actuator_gain (N m per rad of deflection) times its output on
    # the tendon. Ideal: general, the output is the command. Realistic: dcmotor, the output is the command
    # rate-limited (servo_rate_limit_rad_s) and then lagged (servo_time_constant_s); 0 in ideal mode.
    actuator_gain: float
    servo_time_constant_s: float
    servo_rate_limit_rad_s: float
    deflection_limit_rad: float
    # The `disturbance` motor's gear: MuJoCo's implicit damping makes a moment M on the pitch joint
    # felt as M / (J + D dt / 2) rather than M / J; the gear scales it back, exactly as the stern-plane
    # moment is scaled by the discrete-corrected b (gear = b_corrected / b), so ctrl is the moment in N m.
    disturbance_gear: float = 1.0
    # Physics steps by which the stern-plane actuator applies its command late (MuJoCo's actuator
    # `delay`, one sample of history): 1 in realistic mode, 0 in ideal. It cancels the one step by
    # which the realistic step leads the continuous vehicle under the held command: the dcmotor's
    # current is integrated before the step's force uses it (actearly, half a step) and the
    # semi-implicit step moves the pitch with the new velocity (half a step); see
    # REALISTIC_COMMAND_DELAY_STEPS.
    command_delay_steps: int = 0


@dataclass(frozen=True)
class CalibratedModel:
    """A calibrated MJCF with the numbers and inputs it came from."""

    xml: str
    params: CalibrationParams
    plant: PitchPlant
    vehicle: VehicleDescription
    # A vehicle file's (auvmj.vehicle.registry.vehicle_file_model): what logs call it and its path. None for
    # the calibrated paper vehicle, whose logs stay as they were.
    name: str | None = None
    source: str | None = None

    @property
    def mode(self) -> str:
        return self.params.mode

    @property
    def timestep(self) -> float:
        return self.params.timestep

    @property
    def deflection_limit_rad(self) -> float:
        return self.params.deflection_limit_rad

    def params_dict(self) -> dict[str, float | str]:
        """The calibrated numbers as one flat name -> value mapping (for logs and reports)."""
        out: dict[str, float | str] = {}
        for f in fields(self.params):
            value = getattr(self.params, f.name)
            if isinstance(value, PitchCoefficients):
                out.update({f"realised_{k}": getattr(value, k) for k in ("b", "a1", "a0")})
            elif isinstance(value, tuple):
                out.update({f"{f.name}_{axis}": x for axis, x in zip("xyz", value)})
            else:
                out[f.name] = value
        out.update({"target_b": self.plant.b, "target_a1": self.plant.a1, "target_a0": self.plant.a0})
        return out


def sampled_pitch_model(a1: float, a0: float, gain: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's implicitfast step for J theta'' = -a0 J theta - a1 J q + gain J u (damping implicit)."""
    beta = 1.0 / (1.0 + dt * a1)  # J / (J + dt D)
    a_d = np.array([[1.0 - beta * dt * dt * a0, beta * dt], [-beta * dt * a0, beta]])
    b_d = np.array([beta * dt * dt * gain, beta * dt * gain])
    return a_d, b_d


def _corrected_a0(a1: float, a0: float, dt: float) -> float:
    """The a0 of :func:`discrete_corrected_coefficients`, in closed form: trace(expm(A dt)) =
    2 exp(-a1 dt / 2) cosh(sqrt(a1^2 / 4 - a0) dt) for A = [[0, 1], [-a0, -a1]]."""
    if a0 == 0.0:
        return 0.0  # exactly: a neutral hull stays neutral (the closed form leaves 1e-12 of rounding)
    det = math.exp(-a1 * dt)
    root = cmath.sqrt(a1 * a1 / 4.0 - a0) * dt
    trace = 2.0 * math.exp(-a1 * dt / 2.0) * cmath.cosh(root).real
    return (1.0 + det - trace) / (det * dt * dt)


@functools.lru_cache(maxsize=1024)
def discrete_corrected_coefficients(plant: PitchPlant, dt: float) -> PitchCoefficients:
    """(b, a1, a0) whose MuJoCo step has the poles and DC gain of ``plant`` sampled with a zero-order hold.

    Cached per (plant, timestep): a campaign builds one vehicle per servo draw on the same plant, and
    the matrix logarithm here was 6 % of a 2 s episode's cost (both arguments are immutable)."""
    a1 = (math.exp(plant.a1 * dt) - 1.0) / dt  # det of the one-step map = exp(-a1 dt)
    a0 = _corrected_a0(plant.a1, plant.a0, dt)
    unit = continuous_pitch_coefficients(*sampled_pitch_model(a1, a0, 1.0, dt), dt)
    b = plant.b / unit.b
    return PitchCoefficients(b=b, a1=a1, a0=a0, b1=0.0)


class TermError(InputError):
    """A calibration input out of range; ``term`` names it (``b``, ``a1``, ``a0``, ``timestep``)."""

    def __init__(self, term: str, message: str) -> None:
        super().__init__(message)
        self.term = term


# |b| (1/s^2 per rad) the file resolves: the stern plane's token inertia couples about 7e-7 1/s^2 per rad
# of hinge motion into the pitch (measured, 4.0.1), so |b| >= 1e-3 keeps that below 0.1 % of b.
MIN_ABS_B = 1e-3
# Above this the stern plane alone would spin the hull at thousands of rad/s: not a vehicle.
MAX_ABS_B = 1e6
# The timestep must resolve the plant's damping: a1 dt at most this (the discrete correction of a1 is
# then (exp(0.2) - 1) / 0.2 = 1.107, 11 %; beyond it exp(a1 dt) soon overflows).
MAX_A1_TIMES_DT = 0.2
MAX_TIMESTEP_S = 0.01  # the realistic servo's 50 ms lag keeps at least 5 steps


def _check_plant(plant: PitchPlant, vehicle: VehicleDescription, timestep: float) -> None:
    if plant.b == 0.0:
        raise TermError("b", "b = 0: the stern plane would have no effect on pitch, so nothing can be calibrated")
    if not MIN_ABS_B <= abs(plant.b) <= MAX_ABS_B:
        raise TermError(
            "b", f"b = {plant.b:g} 1/s^2 per rad is outside what the model resolves: |b| must be in"
            f" [{MIN_ABS_B:g}, {MAX_ABS_B:g}]"
        )
    if plant.a1 < 0.0:
        raise TermError(
            "a1", f"a1 = {plant.a1:g} 1/s < 0 would need negative pitch damping D = a1 J; the hull's damping must be >= 0"
        )
    if plant.a1 * timestep > MAX_A1_TIMES_DT:
        raise TermError(
            "a1", f"a1 = {plant.a1:g} 1/s is faster than a {timestep * 1e3:g} ms timestep resolves: a1 must be in"
            f" [0, {MAX_A1_TIMES_DT / timestep:g}] 1/s ({MAX_A1_TIMES_DT:g} / timestep; a shorter timestep allows more)"
        )
    # The corrected a0 grows with |a0|, so comparing it with the skin's limit is the same test as
    # comparing a0 with max_representable_a0 (whose root-finding is left for the message).
    if abs(_corrected_a0(plant.a1, plant.a0, timestep)) > continuous_a0_limit(vehicle):
        low, high = (_round_toward_zero(max_representable_a0(plant.a1, vehicle, timestep, sign=x), 4)
                     for x in (-1.0, 1.0))
        raise TermError(
            "a0", f"a0 = {plant.a0:g} 1/s^2 needs the centre of gravity further than the hull radius"
            f" ({vehicle.hull_radius_m:g} m) from the centre of buoyancy: a0 must be in [{low:.4g}, {high:.4g}] 1/s^2"
            f" for a1 = {plant.a1:g} 1/s at a {timestep * 1e3:g} ms timestep"
        )


def _round_toward_zero(x: float, digits: int) -> float:
    """``x`` cut (not rounded) to ``digits`` significant digits, so that the printed limit is accepted."""
    if x == 0.0:
        return 0.0
    scale = 10.0 ** (digits - 1 - math.floor(math.log10(abs(x))))
    return math.trunc(x * scale) / scale


def _hull_terms(vehicle: VehicleDescription) -> tuple[float, float, float, float]:
    """(hull body mass, balance offset x, c0, q) of a0 (c0 + q BG^2) = M g BG (SI units)."""
    total = vehicle.mass_kg
    hull_mass = total - TOKEN_MASS_KG
    hinge_x = vehicle.stern_plane.hinge_x_m
    balance_x = -TOKEN_MASS_KG * hinge_x / hull_mass  # puts the joint centre of gravity under the hinge
    c0 = (vehicle.rigid_inertia_cg_kg_m2[1] + hull_mass * balance_x**2 + TOKEN_INERTIA_KG_M2
          + TOKEN_MASS_KG * hinge_x**2 + vehicle.added_pitch_inertia_kg_m2)
    return hull_mass, balance_x, c0, total * total / hull_mass


def continuous_a0_limit(vehicle: VehicleDescription = DEFAULT_VEHICLE) -> float:
    """The |a0| (1/s^2) that puts the centre of gravity on the hull's skin: M g r / (c0 + q r^2)."""
    _, _, c0, q = _hull_terms(vehicle)
    r = vehicle.hull_radius_m
    return vehicle.mass_kg * vehicle.gravity_m_s2 * r / (c0 + q * r * r)


def max_representable_a0(
    a1: float, vehicle: VehicleDescription = DEFAULT_VEHICLE, timestep: float = DEFAULT_TIMESTEP_S, sign: float = 1.0
) -> float:
    """The plant a0 of sign ``sign`` whose discrete-corrected a0 puts the centre of gravity on the skin.

    The file realises the discrete-corrected coefficients (:func:`discrete_corrected_coefficients`),
    whose a0 is O(a1 dt) above the plant's, so the plant's limit sits a little below
    :func:`continuous_a0_limit` and depends on a1 and the timestep. The one number every message,
    the README and the model card state.
    """
    target = math.copysign(continuous_a0_limit(vehicle), sign)

    def excess(a0: float) -> float:
        return _corrected_a0(a1, a0, timestep) - target

    import scipy.optimize  # here, not at the top: it costs ~0.3 s at start-up, and only this uses it

    return float(scipy.optimize.brentq(excess, 0.0, 2.0 * target, xtol=1e-13, rtol=1e-14))


def min_resolved_a0(
    a1: float, vehicle: VehicleDescription = DEFAULT_VEHICLE, timestep: float = DEFAULT_TIMESTEP_S, sign: float = 1.0
) -> float:
    """The smallest plant |a0| (1/s^2, of sign ``sign``) whose centre of gravity is
    :data:`MIN_RESOLVED_BG_M` from the centre of buoyancy: the discrete-corrected a0 of that offset,
    a0 = M g BG / (c0 + q BG^2) (the inverse of :func:`_solve_bg`), taken back to the plant's a0."""
    _, _, c0, q = _hull_terms(vehicle)
    bg = MIN_RESOLVED_BG_M
    target = math.copysign(vehicle.mass_kg * vehicle.gravity_m_s2 * bg / (c0 + q * bg * bg), sign)

    def excess(a0: float) -> float:
        return _corrected_a0(a1, a0, timestep) - target

    import scipy.optimize

    return float(scipy.optimize.brentq(excess, 0.0, 2.0 * target, xtol=1e-300, rtol=1e-12))


def _round_away_from_zero(x: float, digits: int) -> float:
    """``x`` rounded up in magnitude to ``digits`` significant digits, so that the printed bound is accepted."""
    if x == 0.0:
        return 0.0
    scale = 10.0 ** (digits - 1 - math.floor(math.log10(abs(x))))
    return math.copysign(math.ceil(abs(x) * scale) / scale, x)


def _solve_bg(a0: float, vehicle: VehicleDescription, hull_mass: float, c0: float, plant: PitchPlant,
              timestep: float) -> float:
    """BG from a0 (C0 + q BG^2) = M g BG, the root nearest zero (``a0``: discrete-corrected, checked;
    ``plant``: the user's, for the message)."""
    total, g = vehicle.mass_kg, vehicle.gravity_m_s2
    q = total * total / hull_mass
    disc = max(0.0, (total * g) ** 2 - 4.0 * a0 * a0 * q * c0)
    bg = 2.0 * a0 * c0 / (total * g + math.sqrt(disc))
    if plant.a0 != 0.0 and abs(bg) < MIN_RESOLVED_BG_M:  # a tiny a0 may round to bg = 0 (a1 = 0)
        # The bound solved for, not scaled from bg: for a tiny a0 the corrected a0's closed form is
        # rounding (1 + det - trace cancels to ~1e-16, ~2e-10 1/s^2), so bg is no measure of a0. BG is
        # proportional to a0 this close to zero, which gives the plant's own offset from the bound.
        smallest = min_resolved_a0(plant.a1, vehicle, timestep, sign=math.copysign(1.0, plant.a0))
        offset = MIN_RESOLVED_BG_M * abs(plant.a0 / smallest)
        raise TermError(
            "a0", f"a0 = {plant.a0:g} 1/s^2 needs the centre of gravity only {offset:.2g} m from the centre of"
            f" buoyancy; MuJoCo's gravity does not resolve offsets below {MIN_RESOLVED_BG_M:g} m:"
            f" use a0 = 0 or |a0| >= {abs(_round_away_from_zero(smallest, 2)):.2g} 1/s^2"
            f" (for a1 = {plant.a1:g} 1/s at a {timestep * 1e3:g} ms timestep)"
        )
    # The plant was checked against max_representable_a0; rounding may leave BG 1 ulp past the skin.
    radius = vehicle.hull_radius_m
    return max(-radius, min(radius, bg))


def follower_gains(armature: float, dt: float,
                   poles: tuple[float, float] = FOLLOWER_DISCRETE_POLES) -> tuple[float, float]:
    """Hinge stiffness (N m/rad) and damping (N m s/rad) whose implicitfast step has the discrete ``poles``
    (default FOLLOWER_DISCRETE_POLES, the paper vehicle's).

    The step (A + dt d) v+ = A v + dt k (u - delta), delta+ = delta + dt v+ has characteristic polynomial
    z^2 - (1 - g + r) z + r with r = A / (A + dt d), g = dt^2 k / (A + dt d).
    """
    p1, p2 = poles
    r = p1 * p2
    g = 1.0 + r - (p1 + p2)
    return g * armature / (r * dt * dt), armature * (1.0 / r - 1.0) / dt


def follower_max_timestep_s(
    params: CalibrationParams | None = None, *, stiffness: float = 0.0, damping: float = 0.0, armature: float = 0.0
) -> float:
    """Longest timestep (s) at which the stern-plane hinge's spring-damper is stable in MuJoCo's step.

    The implicitfast step of the hinge (see :func:`follower_gains`) has characteristic polynomial
    z^2 - (1 - g + r) z + r, r = A / (A + dt d), g = dt^2 k / (A + dt d); by Jury's test it is stable
    while g < 2 (1 + r), i.e. k dt^2 - 2 d dt - 4 A < 0: dt < (d + sqrt(d^2 + 4 k A)) / k. Give the
    ``params`` of a calibration, or the hinge's stiffness k, damping d and armature A of a model.
    The follower is designed at the file's own timestep (discrete poles 0.5, 0.1), so this is how far
    a hand-edited timestep can go before the plane's hinge diverges: 4.3 ms for the 1 ms file.
    """
    if params is not None:
        stiffness, damping, armature = params.hinge_stiffness, params.hinge_damping, params.hinge_armature_kg_m2
    if stiffness <= 0.0:
        return math.inf
    return (damping + math.sqrt(damping * damping + 4.0 * stiffness * armature)) / stiffness


def full_deflection_ratio(plant: PitchPlant, vehicle: VehicleDescription = DEFAULT_VEHICLE) -> float:
    """|b / a0| delta_max: the plane's full moment over the largest restoring moment (inf for a0 = 0).

    Beyond 1 no attitude balances full deflection: held there, the hull loops instead of settling.
    """
    moment = abs(plant.b) * vehicle.servo.deflection_limit_rad
    return moment / abs(plant.a0) if plant.a0 else math.inf


def max_balanced_moment_nm(params: CalibrationParams) -> float:
    """The largest steady pitch moment (N m, as the ``disturbance`` motor's ctrl) the stern plane balances.

    In static balance at level trim the plane's moment M_delta delta_max (the discrete-corrected
    moment the file carries) meets the disturbance motor's ``gear`` x ctrl; gear = b_corrected / b and
    M_delta = b_corrected J, so ctrl = M_delta delta_max / gear = |b| J delta_max: the target plant's
    moment (0.4653 N m for the paper's plant), not |M_delta| delta_max (0.4677, 0.53 % more)."""
    return abs(params.moment_gain_nm_per_rad) * params.deflection_limit_rad / params.disturbance_gear


def solve_parameters(
    plant: PitchPlant = PAPER_PLANT,
    vehicle: VehicleDescription = DEFAULT_VEHICLE,
    mode: str = "ideal",
    timestep: float = DEFAULT_TIMESTEP_S,
) -> CalibrationParams:
    """The MJCF parameters that make ``vehicle`` pitch like ``plant`` (raises InputError if it cannot)."""
    check_mode(mode)
    if not (isinstance(timestep, (int, float)) and math.isfinite(timestep) and 0.0 < timestep <= MAX_TIMESTEP_S):
        raise TermError("timestep", f"timestep must be in (0, {MAX_TIMESTEP_S:g}] s, got {timestep!r}")
    _check_plant(plant, vehicle, timestep)
    coefficients = discrete_corrected_coefficients(plant, timestep)

    total = vehicle.mass_kg
    inertia = vehicle.rigid_inertia_cg_kg_m2
    armature = vehicle.added_pitch_inertia_kg_m2
    hull_mass, balance_x, c0, _ = _hull_terms(vehicle)
    bg = _solve_bg(coefficients.a0, vehicle, hull_mass, c0, plant, timestep)
    hull_z = bg * total / hull_mass
    j = c0 + hull_mass * hull_z**2
    moment_gain = coefficients.b * j

    servo = vehicle.servo
    hinge_armature = servo.reflected_inertia_kg_m2
    stiffness, damping = follower_gains(hinge_armature, timestep)
    realistic = mode == "realistic"
    return CalibrationParams(
        mode=mode,
        timestep=float(timestep),
        coefficients=coefficients,
        mass_kg=hull_mass,
        inertia_cg_kg_m2=inertia,
        cg_pos_m=(balance_x, 0.0, -hull_z),
        bg_m=bg,
        pitch_armature_kg_m2=armature,
        pitch_inertia_kg_m2=j,
        pitch_damping_nms_per_rad=coefficients.a1 * j,
        restoring_nm_per_rad=total * vehicle.gravity_m_s2 * bg,
        moment_gain_nm_per_rad=moment_gain,
        hinge_armature_kg_m2=hinge_armature,
        drive_pitch_coef=moment_gain / stiffness,
        drive_hinge_coef=1.0,
        hinge_stiffness=stiffness,
        hinge_damping=damping,
        actuator_gain=stiffness,
        servo_time_constant_s=servo.time_constant_s if realistic else 0.0,
        servo_rate_limit_rad_s=servo.rate_limit_rad_s if realistic else 0.0,
        deflection_limit_rad=servo.deflection_limit_rad,
        disturbance_gear=coefficients.b / plant.b,
        command_delay_steps=REALISTIC_COMMAND_DELAY_STEPS if realistic else 0,
    )


def max_holdable_pitch_rad(
    plant: PitchPlant | CalibratedModel = PAPER_PLANT,
    vehicle: VehicleDescription = DEFAULT_VEHICLE,
    physical: bool = True,
) -> float:
    """Largest |theta| held in steady state at full deflection: |b/a0| delta_max (linear) or its asin.

    The physical hull balances ``m g BG sin(theta) = M_delta delta``, so ``sin(theta) = (b/a0) delta``;
    beyond ``|b/a0| delta_max >= 1`` every pitch up to 90 deg can be held. Given a
    :class:`CalibratedModel`, its own plant and vehicle are used.
    """
    if isinstance(plant, CalibratedModel):
        plant, vehicle = plant.plant, plant.vehicle
    if plant.a0 == 0.0:
        raise InputError("a0 = 0: a neutrally stable hull holds any pitch, so there is no largest one")
    x = full_deflection_ratio(plant, vehicle)
    return math.asin(min(1.0, x)) if physical else x


def build_model(
    plant: PitchPlant = PAPER_PLANT,
    vehicle: VehicleDescription = DEFAULT_VEHICLE,
    mode: str = "ideal",
    timestep: float = DEFAULT_TIMESTEP_S,
) -> CalibratedModel:
    """Calibrate and render the MJCF (no MuJoCo call; see :mod:`auvmj.vehicle.linearise` for the check)."""
    params = solve_parameters(plant, vehicle, mode, timestep)
    return CalibratedModel(xml=render_mjcf(params, plant, vehicle), params=params, plant=plant, vehicle=vehicle)


def _f(x: float) -> str:
    """The shortest text that reads back as the same float64 (Python's repr): the file is byte-identical
    run to run and holds exactly the values the code computed (12 digits put the deflection limit
    4e-13 rad off the vehicle description's)."""
    return repr(float(x))


def _v(xs) -> str:
    return " ".join(_f(x) for x in xs)


def render_mjcf(params: CalibrationParams, plant: PitchPlant, vehicle: VehicleDescription) -> str:
    """The MJCF text for ``params`` (the template lives here so the file and the card agree)."""
    p, v = params, vehicle
    limit = _f(p.deflection_limit_rad)
    limit_ref = f"{_f(LIMIT_TIME_CONSTANT_STEPS * p.timestep)} 1"
    c = p.coefficients
    tendon = f"""    <!-- Carries the stern-plane moment: the actuator's force F on length L = c theta + delta gives the
         hull c F = M_delta x (x: the actuator's output, rad) and the hinge F, which its spring turns
         into delta = x. The tendon has no stiffness, so nothing depends on the pitch angle itself. -->
    <fixed name="{TENDON_DRIVE}">
      <joint joint="{PITCH_JOINT}" coef="{_f(p.drive_pitch_coef)}"/>
      <joint joint="{HINGE_JOINT}" coef="{_f(p.drive_hinge_coef)}"/>
    </fixed>"""
    if p.mode == "ideal":
        actuator = f"""    <!-- Ideal: no lag, no rate limit; ctrlrange is the deflection limit.
         Force on the tendon (N m per unit length) = gain * ctrl. -->
    <general name="{ACTUATOR}" tendon="{TENDON_DRIVE}" gainprm="{_f(p.actuator_gain)}" biastype="none"
             ctrllimited="true" ctrlrange="-{limit} {limit}"/>"""
        key_act = ""
    else:
        actuator = f"""    <!-- Realistic servo: the command (ctrlrange: the deflection limit) is rate-limited to slewmax
         {_f(p.servo_rate_limit_rad_s)} rad/s (controller[3]) and then lagged by {_f(p.servo_time_constant_s)} s
         (inductance timeconst, an exact first-order lag of the current; back-EMF is compensated, so the output
         does not depend on the motion). Output x = current (rad of deflection); force on the tendon = gear * x.
         delay: the command is applied {p.command_delay_steps} physics step late (a one-sample history), which
         cancels the step by which the current (integrated before the force uses it) and the semi-implicit
         step together lead the continuous servo and hull under the held command (auvmj.vehicle.calibration). -->
    <dcmotor name="{ACTUATOR}" tendon="{TENDON_DRIVE}" gear="{_f(p.actuator_gain)}" input="ff" motorconst="1 1"
             resistance="1" inductance="0 {_f(p.servo_time_constant_s)}"
             controller="0 0 0 {_f(p.servo_rate_limit_rad_s)} 0 0" ctrllimited="true" ctrlrange="-{limit} {limit}"
             delay="{_f(p.command_delay_steps * p.timestep)}" nsample="{max(1, p.command_delay_steps)}"/>"""
        key_act = ' act="0 0"'
    # the servo an ideal file stands for (its actuator has no lag or rate limit to read them from)
    servo_numeric = ("" if p.mode == "realistic" else f'    <numeric name="{SERVO_NUMERIC}" '
                     f'data="{_v((v.servo.time_constant_s, v.servo.rate_limit_rad_s))}"/>\n')
    hull_size = _v(v.hull_semi_axes_m)
    plane_size = _v(v.stern_plane_half_size_m)
    return f"""<!-- Generated by `auvmj calibrate` (auvmj.calibration); regenerate rather than edit.
     Plant: {_f(plant.b)} / (s^2 + {_f(plant.a1)} s + {_f(plant.a0)}), mode {p.mode}, timestep {_f(p.timestep)} s.
     Realised (discrete-corrected) coefficients: b = {_f(c.b)}, a1 = {_f(c.a1)}, a0 = {_f(c.a0)}.
     Model card: models/auv_pitch/README.md. Units: SI, angles in rad. -->
<mujoco model="auv_pitch">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(p.timestep)}" integrator="implicitfast" gravity="0 0 -{_f(v.gravity_m_s2)}"/>

  <custom>
    <!-- What the testbed needs to know and MuJoCo cannot say (docs/vehicle.md, "A vehicle file"). -->
    <text name="{KIND_TEXT}" data="{HINGE_KIND}"/>
    <text name="{MODE_TEXT}" data="{p.mode}"/>
    <numeric name="{SPEED_NUMERIC}" data="{_f(v.forward_speed_m_s)}"/>
{servo_numeric}    <numeric name="auvmj_target_plant" data="{_v((plant.b, plant.a1, plant.a0))}"/>
  </custom>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="2"/>
    </default>
  </default>

  <asset>
    <material name="hull_paint" rgba="0.95 0.75 0.1 1"/>
    <material name="fin_paint" rgba="0.15 0.15 0.15 1"/>
  </asset>

  <worldbody>
    <!-- Origin: the centre of buoyancy, held by the pitch rig. +x forward, +z up. -->
    <body name="{BODY_HULL}">
      <!-- Pitch, positive nose up. armature: added inertia (kg m^2); damping: N m s/rad. -->
      <joint name="{PITCH_JOINT}" type="hinge" axis="0 -1 0" armature="{_f(p.pitch_armature_kg_m2)}"
             damping="{_f(p.pitch_damping_nms_per_rad)}" stiffness="0"/>
      <!-- Mass (kg) and inertia about the centre of gravity (kg m^2), which sits BG = {_f(p.bg_m)} m below. -->
      <inertial pos="{_v(p.cg_pos_m)}" mass="{_f(p.mass_kg)}" diaginertia="{_v(p.inertia_cg_kg_m2)}"/>
      <geom name="hull_shell" class="visual" type="ellipsoid" size="{hull_size}" material="hull_paint"/>
      <site name="centre_of_buoyancy" pos="0 0 0" size="0.01"/>
      <site name="centre_of_gravity" pos="{_v((0.0, 0.0, -p.bg_m))}" size="0.01"/>
      <body name="{BODY_STERN_PLANE}" pos="{_v(v.stern_plane_hinge_pos_m)}">
        <!-- Deflection, positive trailing edge down; armature: servo rotor and fins (kg m^2). -->
        <joint name="{HINGE_JOINT}" type="hinge" axis="0 -1 0" range="-{limit} {limit}"
               solreflimit="{limit_ref}" armature="{_f(p.hinge_armature_kg_m2)}"
               stiffness="{_f(p.hinge_stiffness)}" damping="{_f(p.hinge_damping)}"/>
        <inertial pos="0 0 0" mass="{_f(TOKEN_MASS_KG)}" diaginertia="{_v([TOKEN_INERTIA_KG_M2] * 3)}"/>
        <geom name="stern_plane_fins" class="visual" type="box" size="{plane_size}" material="fin_paint"/>
        <site name="stern_plane_hinge_site" pos="0 0 0" size="0.005"/>
      </body>
    </body>
  </worldbody>

  <tendon>
{tendon}
  </tendon>

  <actuator>
{actuator}
    <!-- An external pitch moment on the hull (N m, positive nose up): waves, currents, a payload; the
         run feeds it a precomputed sequence (0 when none). gear = {_f(p.disturbance_gear)} cancels the
         1/(J + D dt/2) of MuJoCo's implicit damping, so the hull feels ctrl N m. -->
    <motor name="{DISTURBANCE_ACTUATOR}" joint="{PITCH_JOINT}" gear="{_f(p.disturbance_gear)}" ctrllimited="false"/>
  </actuator>

  <sensor>
    <jointpos name="pitch" joint="{PITCH_JOINT}"/>
    <jointvel name="pitch_rate" joint="{PITCH_JOINT}"/>
    <jointpos name="stern_plane_angle" joint="{HINGE_JOINT}"/>
  </sensor>

  <keyframe>
    <!-- Level trim at the forward speed of the model card, plane centred. -->
    <key name="{TRIM_KEYFRAME}" qpos="0 0" qvel="0 0" ctrl="0 0"{key_act}/>
  </keyframe>
</mujoco>
"""

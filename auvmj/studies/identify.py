"""Identify a vehicle's physical parameters from a recorded run with MuJoCo's own toolbox, ``mujoco.sysid``.

:func:`identify` fits the named parameters of a vehicle file (:data:`VEHICLES`, :data:`PARAMETERS`:
the model card's names) to a :class:`~auvmj.studies.identify_data.Record` and returns an
:class:`Identification`; :func:`write_vehicle` writes the calibrated file, :func:`write_report` the
report. Compute only: ``auvmj identify`` parses, calls and prints.

How (every step is ``mujoco.sysid``'s):

- each parameter is a :class:`mujoco.sysid.Parameter` whose modifier writes it into the vehicle's
  ``MjSpec`` (``BG`` the hull's centre of gravity, ``D`` the pitch joint's damping, ``M_delta`` the
  stern-plane drive tendon's pitch coefficient, the servo's lag and rate limit in its ``dcmotor``);
- the data are cut into short windows (``window_s``, default 1 s), each a measured
  :class:`mujoco.sysid.SystemTrajectory` started from the logged state (:func:`mujoco.sysid.create_initial_state`:
  pitch and pitch rate smoothed over the noise, plane angle, servo state), so an open-loop-unstable
  vehicle cannot drift away from the log and one window's error does not carry into the next; the
  command is replayed as held between its samples (resampled to the physics step,
  ``TimeSeries.resample(method="zoh")``);
- the residual (:func:`mujoco.sysid.build_residual_fn`) is each measured signal minus the rollout's
  (``mujoco.rollout``), at the measured times, per signal divided by that signal's RMS over the fitted
  data (so pitch and plane angle weigh alike whatever their units); the fit is
  :func:`mujoco.sysid.optimize` (MuJoCo's Gauss-Newton with box bounds) and the 95 % intervals
  :func:`mujoco.sysid.calculate_intervals` (from the Jacobian at the optimum and the residual's variance,
  scaled by the residuals' correlation time: they are not white);
- a parameter whose interval is wider than :data:`MAX_RELATIVE_INTERVAL` of its value or the file's, the larger (or infinite:
  the data do not move the fit at all, as a rate limit the command never reaches) is not identified:
  one the user named with ``fit`` is an :class:`UnidentifiableError`; a default one is put back to
  its nominal value, reported as such, and the others are fitted again without it;
- the last ``holdout_s`` seconds are not fitted: the same windows there, simulated with the fitted
  and with the nominal vehicle, give the hold-out error;
- the servo's latency (``servo_latency``, among the paper vehicle's defaults) moves in whole physics steps,
  where the fit has no gradient: after the continuous fit, an outer search over whole steps replays the
  command that many steps later and refits the servo's own terms at each (the lag and rate limit, which
  trade with a dead time; the hull's held), warm-started from the nearest step tried (:func:`_latency_search`),
  everything refitted at the best step and where the 95 % set's edges are decided; reported with its
  resolution and that set (the profile likelihood's).

REMUS 100 (``remus100``, :data:`REMUS_PARAMETERS`): the hydrodynamic terms of its model card, each read from
and written to the MJCF fields that carry it; free in surge and heave, its windows start from the logged
depth and hull velocities too (:func:`_hull_state`), which are matched beside the pitch signals.

The identified plant ``b / (s^2 + a1 s + a0)``: from the fitted parameters (b = M_delta / J,
a1 = D / J, a0 = m g BG / J, J the pitch inertia about the hinge read from the compiled model, turned
into continuous-time coefficients the way :mod:`auvmj.vehicle.calibration` defines them), beside the
fitted file's own linearisation (:func:`auvmj.vehicle.linearise.identify`, ``mjd_transitionFD``).
"""

from __future__ import annotations

import contextlib
import io
import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from dataclasses import replace as dataclasses_replace
from pathlib import Path

import numpy as np

from auvmj.errors import AuvmjError, InputError
from auvmj.studies.identify_data import Record

DEFAULT_WINDOW_S = 1.0
MAX_RELATIVE_INTERVAL = 0.5  # a 95 % half-width beyond half the value: not identified
DEFAULT_MAX_ITERATIONS = 40
SMOOTHING_S = 0.05  # half-width of the Savitzky-Golay fit that estimates each window's initial pitch and rate
MIN_WINDOWS = 2
# Stop when a Gauss-Newton step moves the (scaled) parameters by less than this, relative: far below
# the intervals that noisy data leave (mujoco.minimize's default, 1e-8, spends iterations on nothing).
XTOL = 1e-6
# The latency search's refits at each whole step start next to their optimum (the nearest step's): stopped at
# 1e-4 (relative), where the cost is settled to ~1e-8 of itself; at 1e-6 the last Gauss-Newton step's ratio is
# rounding noise and mujoco.minimize spends tens of evaluations raising its regularisation.
TRIAL_XTOL = 1e-4
LEAD_LAGS = 6.0  # each window is simulated from this many servo lags before it (its servo state settles: e^-6)
# mujoco.minimize's stops that are a converged fit (MAX_ITER and FACTORIZATION_FAILED are not); NO_IMPROVEMENT
# is the Gauss-Newton step finding nothing better at any regularisation: at the optimum, with noisy data.
CONVERGED = ("DX_TOL", "G_TOL", "NO_IMPROVEMENT")


class SysidMissing(AuvmjError):
    """``mujoco.sysid`` imports but is empty: MuJoCo was installed without its ``sysid`` extra."""


class UnidentifiableError(InputError):
    """The data cannot identify a parameter; ``parameter`` names it."""

    def __init__(self, parameter: str, message: str) -> None:
        super().__init__(message)
        self.parameter = parameter


class NotConvergedError(AuvmjError):
    """The fit stopped before converging; ``identification`` holds its figures."""

    def __init__(self, message: str, identification: Identification) -> None:
        super().__init__(message)
        self.identification = identification


def sysid():
    """``mujoco.sysid``, or :class:`SysidMissing` when it is the empty package of a MuJoCo without the extra."""
    import importlib

    module = importlib.import_module("mujoco.sysid")
    if not hasattr(module, "optimize"):
        raise SysidMissing("mujoco.sysid is empty: MuJoCo's system-identification extra is not installed"
                           " (pip install 'mujoco[sysid]')")
    return module


# --- The vehicles and their fittable parameters ---------------------------------------------------


@dataclass(frozen=True)
class FitParameter:
    """One physical parameter of a vehicle file, named as in its model card."""

    name: str
    unit: str
    what: str
    read: Callable  # (spec, model) -> value in the file
    write: Callable  # (spec, value) -> None
    bounds: Callable  # (spec, nominal) -> (low, high)
    servo: bool = False  # the realistic servo's (an ideal-mode file has none)
    default: bool = True  # fitted when --fit is not given
    steps: bool = False  # moves in whole physics steps: found by an outer search around the continuous fit


_PITCH, _HINGE, _HULL, _PLANE = "pitch", "stern_plane_hinge", "hull", "stern_plane"
_ACTUATOR, _TENDON, _DISTURBANCE = "stern_plane", "stern_plane_drive", "disturbance"


def _masses(spec) -> tuple[float, float]:
    """(hull body mass, total mass) in kg."""
    hull = spec.body(_HULL).mass
    return hull, hull + spec.body(_PLANE).mass


def _read_bg(spec, model) -> float:
    hull, total = _masses(spec)
    return -spec.body(_HULL).ipos[2] * hull / total  # the stern plane's token mass sits on the centreline


def _write_bg(spec, value: float) -> None:
    hull, total = _masses(spec)
    spec.body(_HULL).ipos[2] = -value * total / hull
    site = spec.site("centre_of_gravity")
    if site is not None:
        site.pos[2] = -value


def _bg_bounds(spec, nominal: float) -> tuple[float, float]:
    radius = float(spec.geom("hull_shell").size[1])  # the centre of gravity stays inside the hull
    return (-radius, radius)


def _drive_gain(spec) -> float:
    """N m per unit of tendon coefficient per rad of the servo's output (the actuator's gain)."""
    actuator = spec.actuator(_ACTUATOR)
    return float(actuator.gear[0] * actuator.gainprm[0])


_DRIVE_WRAPS: dict[int, list] = {}  # id(spec) -> its drive tendon's wraps [(joint, coef)] (MjSpec takes no attributes)


def _rebuild_drive(spec, pitch_coef: float | None = None) -> None:
    """Rebuild the drive tendon with its wraps (MjsWrap.coef cannot be written), the pitch's set to ``pitch_coef``."""
    wraps = _DRIVE_WRAPS[id(spec)]
    if pitch_coef is not None:
        wraps = [(j, pitch_coef if j == _PITCH else c) for j, c in wraps]
        _DRIVE_WRAPS[id(spec)] = wraps
    spec.delete(spec.tendon(_TENDON))
    tendon = spec.add_tendon(name=_TENDON)
    for joint, coef in wraps:
        tendon.wrap_joint(joint, coef)


def _read_moment(spec, model) -> float:
    tendon = model.tendon(_TENDON).id
    return float(model.wrap_prm[model.tendon_adr[tendon]]) * _drive_gain(spec)


def _write_moment(spec, value: float) -> None:
    _rebuild_drive(spec, value / _drive_gain(spec))


def _signed_bounds(spec, nominal: float) -> tuple[float, float]:
    """A factor of 10 either way, keeping the sign (the plane's moment does not change sign)."""
    low, high = sorted((nominal / 10.0, nominal * 10.0))
    return (low, high)


def _positive_bounds(spec, nominal: float) -> tuple[float, float]:
    return (0.0, 10.0 * nominal) if nominal > 0 else (0.0, 1.0)


def _read_damping(spec, model) -> float:
    return float(spec.joint(_PITCH).damping[0])


def _write_damping(spec, value: float) -> None:
    spec.joint(_PITCH).damping[0] = value


def _read_lag(spec, model) -> float:
    return float(spec.actuator(_ACTUATOR).dynprm[0])


def _write_lag(spec, value: float) -> None:
    spec.actuator(_ACTUATOR).dynprm[0] = value


def _read_rate(spec, model) -> float:
    return float(spec.actuator(_ACTUATOR).dynprm[7])  # dcmotor controller slewmax (rad/s)


def _write_rate(spec, value: float) -> None:
    spec.actuator(_ACTUATOR).dynprm[7] = value


def _timing_steps(spec) -> int:
    """Physics steps of actuator delay the vehicle kind's own file carries as a timing correction, not as a
    latency (the paper vehicle's realistic file: one, :data:`auvmj.vehicle.calibration.REALISTIC_COMMAND_DELAY_STEPS`)."""
    kind = next((k for k in VEHICLES.values() if k.model_name == spec.modelname), None)
    return kind.timing_steps if kind is not None else 0


def _read_latency(spec, model) -> float:
    """The servo's latency (s): the stern-plane actuator's ``delay`` beyond the file's timing correction."""
    dt = float(spec.option.timestep)
    return max(int(round(float(spec.actuator(_ACTUATOR).delay) / dt)) - _timing_steps(spec), 0) * dt


def _write_latency(spec, value: float) -> None:
    dt = float(spec.option.timestep)
    steps = _timing_steps(spec) + int(round(value / dt))
    actuator = spec.actuator(_ACTUATOR)
    actuator.delay = steps * dt
    actuator.nsample = max(1, steps)


MAX_LATENCY_S = 0.2  # the outer search's upper bound (s): 200 physics steps at 1 ms
# The latency's 95 % set: the whole-step latencies whose refitted cost is within this chi-square(1)
# quantile of the best, in units of the residual variance (a profile-likelihood interval).
CHI2_1_95 = 3.841


PAPER_PARAMETERS = (
    FitParameter("BG", "m", "centre of gravity below the centre of buoyancy", _read_bg, _write_bg, _bg_bounds),
    FitParameter("D", "N m s/rad", "pitch damping", _read_damping, _write_damping, _positive_bounds),
    FitParameter("M_delta", "N m/rad", "stern-plane moment per rad of deflection", _read_moment, _write_moment,
                 _signed_bounds),
    FitParameter("servo_lag", "s", "servo lag (first-order time constant)", _read_lag, _write_lag,
                 lambda spec, nominal: (0.002, 0.5), servo=True),
    FitParameter("servo_rate_limit", "rad/s", "servo rate limit", _read_rate, _write_rate,
                 lambda spec, nominal: (0.05, 20.0), servo=True),
    FitParameter("servo_latency", "s", "servo latency (dead time before the servo acts on a command)", _read_latency,
                 _write_latency, lambda spec, nominal: (0.0, MAX_LATENCY_S), servo=True, steps=True),
)


# --- REMUS 100: the hydrodynamic terms of its model card (models/remus100/README.md), each read from and
# written to the MJCF fields that carry it (auvmj.vehicle.remus100.design builds them from the same terms) ---

_DRAG_BODY, _FIN, _FIN_TRIM, _BODY_LIFT, _ADDED_MASS = "crossflow_drag", "fin_lift", "fin_trim_lift", "body_lift", \
    "added_mass"
_DRAG_TERMS = ("X_u|u|", "Z_w|w|", "M_q|q|")


def _box(mass: float, inertia) -> tuple[float, float, float]:
    """MuJoCo's equivalent inertia box (half-sizes, m) of a body: r_i = sqrt(3 / (2 m) (I_j + I_k - I_i))."""
    ix, iy, iz = (float(v) for v in inertia)
    return tuple(math.sqrt(max(3.0 / (2.0 * mass) * (a + b - c), 0.0)) for a, b, c in
                 ((iy, iz, ix), (ix, iz, iy), (ix, iy, iz)))


def _drag_terms(spec) -> dict[str, float]:
    """X_u|u|, Z_w|w|, M_q|q| of the inertia-box body: f_x = -2 rho r_y r_z |u| u, f_z = -2 rho r_x r_y |w| w,
    g_y = -rho/2 r_y (r_x^4 + r_z^4) |q| q (MuJoCo's inertia-box fluid model; the model card)."""
    body = spec.body(_DRAG_BODY)
    rx, ry, rz = _box(float(body.mass), body.inertia)
    rho = float(spec.option.density)
    return {"X_u|u|": -2 * rho * ry * rz, "Z_w|w|": -2 * rho * rx * ry, "M_q|q|": -rho / 2 * ry * (rx**4 + rz**4)}


def _set_drag(spec, name: str, value: float) -> None:
    """One drag term changed, the other two kept: the box solved in closed form (as remus100.design does)."""
    terms = dict(_drag_terms(spec), **{name: value})
    rho = float(spec.option.density)
    p1, p2 = -terms["X_u|u|"] / (2 * rho), -terms["Z_w|w|"] / (2 * rho)
    ry = (rho * (p1**4 + p2**4) / (-2.0 * terms["M_q|q|"])) ** (1.0 / 3.0)
    rx, rz = p2 / ry, p1 / ry
    body = spec.body(_DRAG_BODY)
    m = float(body.mass)
    body.inertia[:] = [m / 3 * (ry**2 + rz**2), m / 3 * (rx**2 + rz**2), m / 3 * (rx**2 + ry**2)]


def _drag_parameter(name: str, unit: str, what: str) -> FitParameter:
    return FitParameter(name, unit, what, lambda spec, model, _n=name: _drag_terms(spec)[_n],
                        lambda spec, value, _n=name: _set_drag(spec, _n, value),
                        lambda spec, nominal: tuple(sorted((nominal / 10.0, nominal * 10.0))))


def _trim_flow_angle(spec) -> float:
    """The flow angle at the trim the lift elements are matched at: the surge slide's tilt (level flight, the
    slides along the hull axes at the trim pitch; remus100.design)."""
    axis = spec.joint("surge").axis
    return math.atan2(float(axis[2]), float(axis[0]))


def _kappa(spec, geom) -> float:
    """MuJoCo's Kutta lift per unit Kutta coefficient at small incidence, kg/m: rho pi (b/c)(a^2 - c^2)."""
    a, b, c = (float(v) for v in spec.geom(geom).size)
    return float(spec.option.density) * math.pi * (b / c) * (a * a - c * c)


def _read_fin(spec, model) -> float:
    """Z_uud (kg/(m rad)) from the fin element's Kutta coefficient: the slope -Z_uud u^2 per rad (Kutta lift's
    slope is 1 at zero incidence, and the element meets the trim flow edge-on; remus100.design)."""
    return -float(spec.geom(_FIN).fluid_coefs[3]) * _kappa(spec, _FIN) / math.cos(_trim_flow_angle(spec))


def _write_fin(spec, value: float) -> None:
    """The fin's Kutta coefficient for Z_uud, and the trim-force element's scaled with it (its force is the
    fin's at the trim incidence, Z_uud u^2 (delta0 + tan gamma0)); M_uud = -x_fin Z_uud follows (x_fin kept).
    The combined Z_uw and M_uw stay (Prestero's table gives them apart): the body-lift element takes what the
    fin's share of them no longer does (its lift slope L = -Z_uw + Z_uud, its station), as remus100.design
    splits them. The fin's shares of Z_uq and M_uq move with it (no other element carries them)."""
    m_uw = _read_m_uw(spec, None)
    old = _read_fin(spec, None)
    ratio = value / old
    spec.geom(_FIN).fluid_coefs[3] *= ratio
    spec.geom(_FIN_TRIM).fluid_coefs[3] *= ratio
    slope = _body_lift_slope(spec)
    scale = (slope + (value - old)) / slope  # L = -Z_uw - F, F = -Z_uud
    spec.geom(_BODY_LIFT).fluid_coefs[3] *= scale
    spec.geom(_BODY_LIFT).fluid_coefs[4] *= scale  # Magnus L x_L / (rho V)
    _write_m_uw(spec, m_uw)


def _pitch_armature_share(spec) -> float:
    """-Z_wdot x_c^2: the heave armature's share of the pitch added inertia (the joints at x_c)."""
    x_c = float(spec.joint(_PITCH).pos[0])
    return float(spec.joint("heave").armature) * x_c * x_c


def _read_m_qdot(spec, model) -> float:
    return -(float(spec.joint(_PITCH).armature) + _pitch_armature_share(spec))


def _write_m_qdot(spec, value: float) -> None:
    spec.joint(_PITCH).armature = -value - _pitch_armature_share(spec)


def _body_lift_slope(spec) -> float:
    """L (kg/m): the body-lift element's lift per u w at the trim (its Kutta coefficient times the slope of
    MuJoCo's lift law at its incidence there, over cos gamma0; remus100.design)."""
    from auvmj.vehicle.prestero import kutta_shape

    geom = spec.geom(_BODY_LIFT)
    w, _, y, _ = (float(v) for v in geom.quat)
    gamma0 = _trim_flow_angle(spec)
    alpha0 = -2.0 * math.atan2(y, w) + gamma0  # the element's mount (a nose-up rotation about -y) plus the flow
    a, _, c = (float(v) for v in geom.size)
    k, h = (a / c) ** 2, 1e-6
    slope = (kutta_shape(alpha0 + h, k) - kutta_shape(alpha0 - h, k)) / (2 * h)
    return float(geom.fluid_coefs[3]) * _kappa(spec, _BODY_LIFT) * slope / math.cos(gamma0)


_MUNK: dict[int, float] = {}  # id(spec) -> its Munk coefficient (no parameter here moves the ellipsoid)


def _munk(spec) -> float:
    """(Z_wdot - X_udot) of the added-mass ellipsoid: its virtual masses across less along (kg), as MuJoCo
    computes them (geom_fluid) from its semi-axes and the water's density."""
    import mujoco

    if id(spec) not in _MUNK:
        model = spec.compile()
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, _ADDED_MASS)
        virtual = model.geom_fluid[g, 6:9] * model.opt.density
        _MUNK[id(spec)] = float(virtual[2] - virtual[0])
    return _MUNK[id(spec)]


def _read_m_uw(spec, model) -> float:
    """M_uw (kg): the Munk moment's, the fin's (x_fin Z_uud... as -x_fin Z_uwf) and the body lift's shares."""
    x_fin = float(spec.body(_PLANE).pos[0])
    return _munk(spec) + x_fin * -_read_fin(spec, model) + _body_lift_slope(spec) * float(spec.geom(_BODY_LIFT).pos[0])


def _write_m_uw(spec, value: float) -> None:
    """The body-lift element moved along the hull (x_L) so that its share gives M_uw, its Magnus coefficient
    moved with it (it cancels the pitch-rate part of the element's incidence, proportional to x_L)."""
    geom = spec.geom(_BODY_LIFT)
    x_old = float(geom.pos[0])
    x_new = x_old + (value - _read_m_uw(spec, None)) / _body_lift_slope(spec)
    geom.pos[0] = x_new
    geom.fluid_coefs[4] *= x_new / x_old


REMUS_PARAMETERS = (
    _drag_parameter("M_q|q|", "kg m^2/rad^2", "pitch cross-flow drag (quadratic pitch damping)"),
    _drag_parameter("Z_w|w|", "kg/m", "heave cross-flow drag"),
    _drag_parameter("X_u|u|", "kg/m", "axial drag"),
    FitParameter("M_qdot", "kg m^2/rad", "pitch added inertia", _read_m_qdot, _write_m_qdot,
                 lambda spec, nominal: (10.0 * nominal, 0.0)),
    FitParameter("Z_uud", "kg/(m rad)", "stern-plane lift slope (M_uud = -x_fin Z_uud with it; Z_uw, M_uw kept)",
                 _read_fin, _write_fin,
                 _signed_bounds),
    FitParameter("M_uw", "kg", "pitch moment per u w (Munk, fin and body lift; the body lift's share moves)",
                 _read_m_uw, _write_m_uw, lambda spec, nominal: (nominal - 40.0, nominal + 40.0)),
    *(dataclasses_replace(p, default=False) for p in PAPER_PARAMETERS if p.servo),
)
REMUS_DEFAULTS = ("M_q|q|", "M_qdot", "Z_uud", "M_uw")
REMUS_PARAMETERS = tuple(dataclasses_replace(p, default=p.name in REMUS_DEFAULTS) for p in REMUS_PARAMETERS)


def _remus_xml(mode: str) -> str:
    from auvmj.vehicle.remus100 import build_remus100

    return build_remus100().xml


_REALISTIC_DELAY_STEPS = 1  # auvmj.vehicle.calibration.REALISTIC_COMMAND_DELAY_STEPS (a test checks they agree)


def _paper_xml(mode: str) -> str:
    from auvmj.vehicle.calibration import build_model

    return build_model(mode=mode).xml


@dataclass(frozen=True)
class VehicleKind:
    """A vehicle ``--vehicle NAME`` names: its file and the parameters of its model card."""

    model_name: str  # <mujoco model="..."> of its files: a PATH.xml finds its parameters by it
    card: str  # its model card, for the messages and the written file
    xml: Callable[[str], str]  # mode -> the vehicle's MJCF
    parameters: tuple[FitParameter, ...]
    timing_steps: int = 0  # actuator delay (physics steps) its realistic files carry as timing, not latency
    free_hull: bool = False  # free in surge and heave (REMUS 100): depth and the hull's velocities are states


# Adding a vehicle (REMUS 100) is one entry: its file and the hydrodynamic terms of its model card.
VEHICLES: dict[str, VehicleKind] = {
    "paper": VehicleKind("auv_pitch", "models/auv_pitch/README.md", _paper_xml, PAPER_PARAMETERS,
                         timing_steps=_REALISTIC_DELAY_STEPS),
    "remus100": VehicleKind("remus100", "models/remus100/README.md", _remus_xml, REMUS_PARAMETERS, free_hull=True),
}
PARAMETERS: dict[str, tuple[FitParameter, ...]] = {kind.model_name: kind.parameters for kind in VEHICLES.values()}


@dataclass
class Vehicle:
    """A vehicle file ready to be fitted: its spec, its parameters and what the fit needs of its model."""

    label: str  # "paper" or the path
    xml: str
    spec: object  # mujoco.MjSpec, modified in place by the parameters' modifiers
    model: object  # the nominal compiled model
    mode: str
    table: tuple[FitParameter, ...]
    kind: VehicleKind | None = None

    @property
    def free_hull(self) -> bool:
        return bool(self.kind and self.kind.free_hull)

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    def parameter(self, name: str) -> FitParameter:
        for p in self.table:
            if p.name == name:
                return p
        raise InputError(
            f"--fit {name}: the vehicle {self.label} has no parameter {name!r}; it has"
            f" {', '.join(p.name for p in self.available())} (named as in its model card)"
        )

    def available(self) -> list[FitParameter]:
        return [p for p in self.table if self.mode == "realistic" or not p.servo]

    def nominal(self) -> dict[str, float]:
        return {p.name: p.read(self.spec, self.model) for p in self.available()}


def load_vehicle(vehicle: str, mode: str = "realistic") -> Vehicle:
    """``paper`` (its model card's file in ``mode``), ``remus100`` (the builder's, 1.5 m/s, 1 ms; realistic
    only) or the path of a vehicle file of either kind."""
    import mujoco

    from auvmj.vehicle.linearise import MODE_TEXT

    if vehicle in VEHICLES:
        xml, label = VEHICLES[vehicle].xml(mode), vehicle
    else:
        from auvmj.inputs import read_text

        if not vehicle.lower().endswith(".xml"):
            raise InputError(
                f"--vehicle must be one of {', '.join(VEHICLES)} or a vehicle file (.xml), got {vehicle!r}")
        xml, label = read_text(vehicle, "--vehicle", "an MJCF vehicle file"), vehicle
    try:
        spec = mujoco.MjSpec.from_string(xml)
        model = spec.compile()
    except ValueError as exc:
        raise InputError(f"--vehicle {label}: MuJoCo cannot load it: {' '.join(str(exc).split())}") from None
    name = model.names[: model.names.index(b"\0")].decode() if model.names else ""
    table = PARAMETERS.get(spec.modelname or name)
    if table is None:
        raise InputError(
            f"--vehicle {label}: a model named {spec.modelname!r}, for which no fittable parameters are known"
            f" (known: {', '.join(PARAMETERS)})"
        )
    kind = next(k for k in VEHICLES.values() if k.model_name == (spec.modelname or name))
    if kind.free_hull:
        if mode != "realistic":
            raise InputError(f"--mode {mode}: the vehicle {label} ({kind.model_name}) has the realistic servo only")
        file_mode = "realistic"  # REMUS 100's files have the realistic servo only
    else:
        text_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, MODE_TEXT)
        if text_id < 0:
            raise InputError(f"--vehicle {label}: the file has no <text name='{MODE_TEXT}'>: not written by auvmj")
        start = model.text_adr[text_id]
        file_mode = bytes(model.text_data[start: start + model.text_size[text_id] - 1]).decode()
        _prepare(spec)
        model = spec.compile()
    return Vehicle(label, xml, spec, model, file_mode, table, kind)


def _prepare(spec) -> None:
    """Record the drive tendon's wraps, so that its pitch coefficient can be rewritten (by rebuilding it)."""
    import mujoco

    model = spec.compile()
    t = model.tendon(_TENDON).id
    adr = int(model.tendon_adr[t])
    _DRIVE_WRAPS[id(spec)] = [
        (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.wrap_objid[adr + k])),
         float(model.wrap_prm[adr + k]))
        for k in range(int(model.tendon_num[t]))
    ]
    _rebuild_drive(spec)


# --- Windows ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Window:
    start_s: float
    stop_s: float
    held_out: bool


def _windows(record: Record, window_s: float, holdout_s: float) -> list[Window]:
    t0, t_end = float(record.time_s[0]), float(record.time_s[-1])
    split = t_end - holdout_s
    out = []
    for part_start, part_stop, held in ((t0, split, False), (split, t_end, True)):
        n = int(math.floor((part_stop - part_start) / window_s + 1e-9))
        out += [Window(part_start + k * window_s, part_start + (k + 1) * window_s, held) for k in range(n)]
    return out


def _smoothed(t: np.ndarray, x: np.ndarray, at: float, half_width_s: float) -> tuple[float, float]:
    """(value, slope) at ``at`` of a local quadratic least-squares fit over +-half_width_s (a
    Savitzky-Golay estimate, centred where the data allow): the logged state with the noise averaged."""
    keep = np.abs(t - at) <= half_width_s + 1e-12
    if keep.sum() < 4:
        k = int(np.argmin(np.abs(t - at)))
        return float(x[k]), 0.0
    c = np.polyfit(t[keep] - at, x[keep], 2)
    return float(c[2]), float(c[1])


def _rate_limited(t: np.ndarray, u: np.ndarray, rate: float, dt: float, start: float | None = None) -> np.ndarray:
    """The servo's slewing set-point at the samples (each before the sample's command acts): the held command
    followed at most at ``rate``, from ``start`` at the first sample (the set-point before the log's first
    command, which the log cannot say: the plane angle there, the servo at rest; without one, the first
    command)."""
    out = np.empty_like(u)
    s = float(u[0] if start is None else start)
    out[0] = s
    for k in range(1, u.size):
        s += float(np.clip(u[k - 1] - s, -rate * (t[k] - t[k - 1]), rate * (t[k] - t[k - 1])))
        out[k] = s
    return out


def _slides(model) -> tuple[np.ndarray, float, list[int], list[int]]:
    """A free-hull vehicle's surge and heave slides: S (columns: their world (x, z) directions; the hull body
    is the world's at qpos 0), the pitch hinge's station x_c (m from the centre of buoyancy, the body's
    origin), and the slides' qpos and dof addresses."""
    joints = [model.joint(n) for n in ("surge", "heave")]
    axes = [model.jnt_axis[j.id] for j in joints]
    S = np.array([[axes[0][0], axes[1][0]], [axes[0][2], axes[1][2]]])
    x_c = float(model.jnt_pos[model.joint(_PITCH).id][0])
    return S, x_c, [int(model.jnt_qposadr[j.id]) for j in joints], [int(model.jnt_dofadr[j.id]) for j in joints]


def _hull_state(model, theta: float, q: float, depth: float, u: float, w: float) -> tuple[np.ndarray, np.ndarray]:
    """Slide positions and velocities for the centre of buoyancy at ``depth`` (m, down) moving at (u, w) in the
    hull frame (w down), pitch theta (nose up) and rate q: the pitch hinge's point x_c at x_c along the hull
    axis from the CB (as auvmj.vehicle.remus100.set_body_state places it)."""
    S, x_c, _, _ = _slides(model)
    ct, st = math.cos(theta), math.sin(theta)
    vx, vz = u * ct + w * st, u * st - w * ct  # world velocity of the CB (z up; Prestero's w is down)
    return (S.T @ np.array([x_c * ct, -depth + x_c * st]),
            S.T @ np.array([vx - q * x_c * st, vz + q * x_c * ct]))


def _hull_outputs(model, qpos: np.ndarray, qvel: np.ndarray) -> dict[str, np.ndarray]:
    """Depth (m, down) and the hull-frame (u, w down) of the centre of buoyancy, from rows of qpos and qvel."""
    S, x_c, qa, da = _slides(model)
    pa, va = int(model.jnt_qposadr[model.joint(_PITCH).id]), int(model.jnt_dofadr[model.joint(_PITCH).id])
    theta, q = qpos[:, pa], qvel[:, va]
    ct, st = np.cos(theta), np.sin(theta)
    p = qpos[:, qa] @ S.T
    v = qvel[:, da] @ S.T
    vx, vz = v[:, 0] + x_c * q * st, v[:, 1] - x_c * q * ct
    return {"depth": -(p[:, 1] - x_c * st), "surge_velocity": vx * ct + vz * st, "heave_velocity": vx * st - vz * ct}


HULL_SIGNALS = ("depth", "surge_velocity", "heave_velocity")


def ctrl_names_of(model) -> list[str]:
    import mujoco

    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(model.nu)]


def _build_sequences(vehicle: Vehicle, record: Record, windows: list[Window], name: str, latency_steps: int = 0,
                     nominal: dict[str, float] | None = None):
    """The windows as ``mujoco.sysid`` sequences. ``latency_steps``: the servo's latency beyond the file's own
    (whole physics steps), replayed as the command shifted that many steps later (the file's actuator
    ``delay`` does the same to the command; the fit keeps the file's history buffer, so every candidate
    latency has the same state vector)."""
    import mujoco

    sid = sysid()
    model, dt = vehicle.model, vehicle.timestep
    t = record.time_s
    u = record.signals["command"]
    dist = record.signals.get("disturbance")
    shift = latency_steps * dt
    nominal = nominal or vehicle.nominal()
    setpoint = None
    if vehicle.mode == "realistic":
        setpoint = _rate_limited(t, u, nominal["servo_rate_limit"], dt,
                                 float(record.signals["plane_angle"][0]) if record.has("plane_angle") else None)
    plane_rate = np.gradient(record.signals["plane_angle"], t) if record.has("plane_angle") else None
    # The servo's state is not logged: estimated, it is wrong by a little that decays with its lag, so each
    # window's simulation starts LEAD_LAGS lags before the window and scores only the window's own samples.
    lead = LEAD_LAGS * nominal["servo_lag"] if vehicle.mode == "realistic" else 0.0
    ctrl_names = ctrl_names_of(model)
    measured = [s for s in ("pitch", "pitch_rate", "plane_angle") if record.has(s)]
    sensors = {"pitch": "pitch", "pitch_rate": "pitch_rate", "plane_angle": "stern_plane_angle"}
    if vehicle.free_hull:
        measured += list(HULL_SIGNALS)
        sensors.update({h: h for h in HULL_SIGNALS})
        thrust = float(model.key_ctrl[0][ctrl_names.index("propeller")]) if model.nkey else 0.0
    names = [sensors[s] for s in measured]
    initial, controls, sensordata, labels = [], [], [], []
    for w in windows:
        k0 = int(np.argmin(np.abs(t - max(w.start_s - lead, t[0]))))
        theta, slope = _smoothed(t, record.signals["pitch"], t[k0], SMOOTHING_S)
        if record.has("pitch_rate"):
            q, _ = _smoothed(t, record.signals["pitch_rate"], t[k0], SMOOTHING_S)
        else:
            q = slope
        if record.has("plane_angle"):
            delta = float(record.signals["plane_angle"][k0])
            delta_rate = float(plane_rate[k0])
        else:  # the plane where the command left it
            delta, delta_rate = float(u[k0 - 1] if k0 else u[0]), 0.0
        act = None
        if model.na:
            current = delta  # the servo's output, which the hinge follows within a few steps
            ks = max(int(np.searchsorted(t, t[k0] - shift + 1e-6 * dt, side="right")) - 1, 0)  # what the servo sees
            act = np.array([setpoint[ks] if setpoint is not None else current, current])[-model.na:]
        if vehicle.free_hull:
            qpos, qvel = np.zeros(model.nq), np.zeros(model.nv)
            hull = [_smoothed(t, record.signals[h], t[k0], SMOOTHING_S)[0] for h in HULL_SIGNALS]
            slide_q, slide_v = _hull_state(model, theta, q, *hull)
            _, _, qa, da = _slides(model)
            qpos[qa], qvel[da] = slide_q, slide_v
            for joint, x, v in ((_PITCH, theta, q), (_HINGE, delta, delta_rate)):
                qpos[model.jnt_qposadr[model.joint(joint).id]] = x
                qvel[model.jnt_dofadr[model.joint(joint).id]] = v
        else:
            qpos, qvel = np.array([theta, delta]), np.array([q, delta_rate])
        state = sid.create_initial_state(model, qpos, qvel, act)
        state[0] = t[k0]  # mjSTATE_FULLPHYSICS starts with the time: the rollout runs on the log's clock
        inside = (t > max(w.start_s, t[k0]) + 1e-9) & (t <= w.stop_s + 1e-9)
        stop = float(t[inside][-1]) if inside.any() else t[k0]
        grid = t[k0] + np.arange(int(round((stop - t[k0]) / dt)) + 2) * dt
        # held from each sample to the next (zero-order hold) onto the physics steps; a step that starts
        # within 1e-6 of a step of the sample clock belongs to that sample (k dt rounds either side of t_k);
        # the command ``shift`` later (before the log's first sample: its first value)
        def held(x, delay):
            return x[np.maximum(np.searchsorted(t, grid - delay + 1e-6 * dt, side="right") - 1, 0)]

        columns = np.zeros((grid.size, model.nu))
        columns[:, ctrl_names.index(_ACTUATOR)] = held(u, shift)
        if _DISTURBANCE in ctrl_names:
            columns[:, ctrl_names.index(_DISTURBANCE)] = held(dist, 0.0) if dist is not None else 0.0
        if vehicle.free_hull:
            columns[:, ctrl_names.index("propeller")] = thrust  # held at the file's trim thrust (the model card)
        controls.append(sid.TimeSeries.from_control_names(grid, columns, model))
        values = np.column_stack([record.signals[s][inside] for s in measured])
        if vehicle.free_hull:  # depth and the hull's velocities are not single sensors: signals of our own
            sensordata.append(sid.TimeSeries.from_custom_map(t[inside], values, names))
        else:
            sensordata.append(sid.TimeSeries.from_names(t[inside], values, model, names))
        initial.append(state)
        labels.append(f"{w.start_s:.2f}-{w.stop_s:.2f} s")
    with _quiet():
        return sid.ModelSequences(name, vehicle.spec, labels, initial, controls, sensordata,
                                  allow_missing_sensors=True)


@contextlib.contextmanager
def _quiet():
    """mujoco.sysid logs through absl (warnings about the sensors the log lacks, the starting bounds):
    the study reports what matters itself."""
    from absl import logging as absl_logging

    level = absl_logging.get_verbosity()
    absl_logging.set_verbosity(absl_logging.ERROR)
    try:
        yield
    finally:
        absl_logging.set_verbosity(level)


# --- The residual ----------------------------------------------------------------------------------


def _residual_factory(vehicle: Vehicle, scales: dict[str, float]):
    """A ``modify_residual`` for ``mujoco.sysid``: measured minus predicted at the measured times, each
    signal over its scale. The prediction is read from the rollout's *state* (after each step, at the
    state's own time), which is what the sensors (jointpos, jointvel) measure."""
    model = vehicle.model
    sid = sysid()
    columns = {
        "pitch": 1 + int(model.jnt_qposadr[model.joint(_PITCH).id]),
        "pitch_rate": 1 + model.nq + int(model.jnt_dofadr[model.joint(_PITCH).id]),
        "stern_plane_angle": 1 + int(model.jnt_qposadr[model.joint(_HINGE).id]),
    }

    def modify_residual(params, pred_sensordata, measured_sensordata, model_, return_pred_all, state=None, **_):
        mapping = measured_sensordata.signal_mapping
        names = list(mapping)
        if vehicle.free_hull:
            hull = _hull_outputs(model, state[:, 1:1 + model.nq], state[:, 1 + model.nq:1 + model.nq + model.nv])
        predicted = np.column_stack([hull[n] if n in HULL_SIGNALS else state[:, columns[n]] for n in names])
        pred = sid.TimeSeries(state[:, 0], predicted, mapping)
        pred = pred.resample(measured_sensordata.times)
        weights = np.array([1.0 / scales[n] for n in names])
        res = (measured_sensordata.data - pred.data) * weights
        return res, pred, measured_sensordata

    return modify_residual


def _build_model_fn(vehicle: Vehicle):
    """``mujoco.sysid``'s build_model: the parameters' modifiers on the spec, compiled (cached per value)."""
    sid = sysid()
    cache: dict[bytes, object] = {}

    def build(params, spec):
        key = params.as_vector(include_frozen=True).tobytes()
        model = cache.get(key)
        if model is None:
            model = sid.apply_param_modifiers(params, spec)
            if len(cache) > 64:
                cache.clear()
            cache[key] = model
        return model

    return build


# --- The fit ---------------------------------------------------------------------------------------


@dataclass
class ParameterResult:
    name: str
    unit: str
    what: str
    nominal: float
    value: float
    interval: float | None  # 95 % half-width; None when not fitted
    fitted: bool
    note: str = ""  # why it was not fitted
    resolution: float | None = None  # a parameter that moves in whole physics steps: the step (its unit)
    range_95: tuple[float, float] | None = None  # its 95 % set of whole steps (profile likelihood)

    def to_json(self) -> dict:
        out = {"name": self.name, "unit": self.unit, "what": self.what, "nominal": self.nominal,
               "value": self.value, "interval_95": self.interval, "fitted": self.fitted, "note": self.note}
        if self.resolution is not None:
            out["resolution"] = self.resolution
            out["range_95"] = list(self.range_95)
        return out


@dataclass
class Identification:
    """What :func:`identify` found."""

    source: str
    kind: str
    vehicle: str
    mode: str
    timestep: float
    duration_s: float
    period_s: float
    window_s: float
    holdout_s: float
    origins: dict[str, str]
    parameters: list[ParameterResult]
    converged: bool
    status: str
    iterations: int
    cost_initial: float
    cost_final: float
    fit_rms: dict[str, float]  # per signal, in its SI unit
    holdout_rms: dict[str, float] | None
    holdout_rms_nominal: dict[str, float] | None
    plant_from_parameters: dict[str, float] = field(default_factory=dict)
    plant_interval: dict[str, float] = field(default_factory=dict)
    plant_linearised: dict[str, float] = field(default_factory=dict)
    plant_nominal: dict[str, float] = field(default_factory=dict)  # a vertical-plane vehicle's, before the fit
    windows_fitted: int = 0
    windows_held_out: int = 0
    # for the writer and the report
    _vehicle: Vehicle | None = field(default=None, repr=False)
    _sysid: dict = field(default_factory=dict, repr=False)

    def value(self, name: str) -> float:
        return next(p.value for p in self.parameters if p.name == name)

    def to_json(self) -> dict:
        return {
            "data": {"path": self.source, "kind": self.kind, "duration_s": self.duration_s, "period_s": self.period_s,
                     "signals": self.origins},
            "vehicle": {"name": self.vehicle, "mode": self.mode, "timestep_s": self.timestep},
            "windows": {"length_s": self.window_s, "fitted": self.windows_fitted, "held_out": self.windows_held_out,
                        "holdout_s": self.holdout_s},
            "fit": {"converged": self.converged, "status": self.status, "iterations": self.iterations,
                    "cost_initial": self.cost_initial, "cost_final": self.cost_final},
            "parameters": [p.to_json() for p in self.parameters],
            "plant": {"from_parameters": self.plant_from_parameters, "interval_95": self.plant_interval,
                      "linearised": self.plant_linearised, "nominal": self.plant_nominal},
            "residual_rms": self.fit_rms,
            "holdout_rms": self.holdout_rms,
            "holdout_rms_nominal": self.holdout_rms_nominal,
        }


_STATUS_LINE = re.compile(r"Terminated after (\d+) iterations: (.*?) y:")


def _status(text: str) -> tuple[str, int]:
    from mujoco import minimize

    match = _STATUS_LINE.search(text)
    if match is None:
        return "unknown", 0
    message = match.group(2).strip().rstrip(".")
    for status, words in minimize._STATUS_MESSAGE.items():
        if words.strip().rstrip(".") == message:
            return status.name, int(match.group(1))
    return message, int(match.group(1))


def _check_excitation(record: Record, names: list[str], vehicle: Vehicle) -> None:
    """The data's own reasons that nothing can be identified, before any fit."""
    u = record.signals["command"]
    who = ", ".join(names)
    limit = float(vehicle.model.actuator(_ACTUATOR).ctrlrange[1])
    if np.ptp(u) <= 1e-9 * max(1.0, limit):
        raise UnidentifiableError(
            names[0], f"cannot identify {who}: the stern-plane command is constant ({u[0]:.4g} rad) throughout the"
            " fitted data: nothing excites the pitch")
    held = np.clip(u, -limit, limit)
    if np.ptp(held) <= 1e-9 * max(1.0, limit):
        raise UnidentifiableError(
            names[0], f"cannot identify {who}: the stern-plane command is beyond its limit (+-{math.degrees(limit):.3g}"
            f" deg) throughout the fitted data, so the plane stays at {math.degrees(held[0]):.3g} deg: nothing excites"
            " the pitch")
    theta = record.signals["pitch"]
    if np.ptp(theta) <= 1e-12:
        raise UnidentifiableError(
            names[0], f"cannot identify {who}: the pitch is constant ({theta[0]:.4g} rad) throughout the fitted data")


def _rms(values: list[np.ndarray]) -> float:
    x = np.concatenate([np.ravel(v) for v in values]) if values else np.array([])
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def _per_signal_rms(residual_fn, x, params) -> dict[str, float]:
    _, preds, records = residual_fn(x, params, return_pred_all=True)
    out: dict[str, list[np.ndarray]] = {}
    for pred, rec in zip(preds, records):
        p, r = pred[0], rec[0]
        for name, (_, idx) in r.signal_mapping.items():
            out.setdefault(name, []).append(r.data[:, idx] - p.data[:, idx])
    return {name: _rms(v) for name, v in out.items()}


def _ssr(residuals) -> float:
    return float(sum(np.sum(np.square(np.ravel(r))) for r in residuals)) if isinstance(residuals, list) else \
        float(np.sum(np.square(residuals)))


def _size(residuals) -> int:
    return int(sum(np.size(r) for r in residuals)) if isinstance(residuals, list) else int(np.size(residuals))


def _correlation_factor(residuals, n_signals: int) -> float:
    """1 + 2 sum_l rho(l) of the residuals (each window's, each signal's, averaged), the sum up to the first
    lag where the autocorrelation is not positive: how many samples one independent sample is worth."""
    parts = residuals if isinstance(residuals, list) else [residuals]
    factors = []
    for r in parts:
        r = np.asarray(r)
        columns = r.reshape(r.shape[0], -1) if r.ndim > 1 else r.reshape(-1, n_signals)  # flattened time-major
        for x in columns.T:
            x = x - x.mean()
            var = float(np.dot(x, x))
            if x.size < 4 or var == 0.0:
                continue
            total = 1.0
            for lag in range(1, x.size // 2):
                rho = float(np.dot(x[:-lag], x[lag:])) / var
                if rho <= 0.0:
                    break
                total += 2.0 * rho
            factors.append(total)
    return float(np.mean(factors)) if factors else 1.0


def _intervals(residuals, jac, n_signals: int) -> tuple[np.ndarray, np.ndarray]:
    """``mujoco.sysid.calculate_intervals`` (the covariance and the 95 % half-widths from the Jacobian and the
    residuals' variance, as if the residuals were white), with the variance scaled by the residuals'
    correlation time (:func:`_correlation_factor`): they are not white (each window starts from a state
    estimated from noisy samples, and what that leaves is smooth over the window), so the data hold fewer
    independent samples than values. Measured: 7 on the quick path's paper trial, 21 on a REMUS 100 run log
    (whose plane angle and depth are noiseless); the half-widths widen by its square root."""
    factor = _correlation_factor(residuals, n_signals)
    covariance, half = sysid().calculate_intervals(residuals, jac)
    return np.asarray(covariance) * factor, np.asarray(half) * math.sqrt(factor)


def _trial(k: int, start, problem, optimise, free, xtol: float = XTOL) -> dict:
    """The continuous fit with a latency of ``k`` steps, from ``start`` (``free`` None: nothing refitted)."""
    seqs = problem(k)
    if free is None:
        return {"opt": start, "result": None, "status": "DX_TOL", "iterations": 0,
                "residuals": seqs[2](start.as_vector(), start)[0], "problem": seqs}
    opt, res, status, iterations, residuals = optimise(start, seqs[2], free, xtol)
    return {"opt": opt, "result": res, "status": status, "iterations": iterations, "residuals": residuals,
            "problem": seqs}


def _latency_search(k0: int, k_max: int, n_free: int, n_signals: int, first: dict, fit_at: Callable,
                    refit_all: Callable | None = None) -> dict:
    """The whole-step latency with the least cost, some parameters refitted at each by ``fit_at(k, start)``
    (warm-started from the nearest latency tried): steps doubling away from ``k0`` in the direction the cost
    falls, then a ternary search in the bracket. ``first``: the full fit at ``k0``. ``refit_all(k, start)``:
    the full fit at ``k`` (None: ``fit_at`` is the full fit), done at the best step and wherever the set's
    edge is decided, so the set is the full profile's: its 95 % set (``low`` ... ``high``, steps) is where
    the profile cost stays within :data:`CHI2_1_95` residual variances of the best (a profile-likelihood
    interval), its edges found by doubling steps out from the best, then bisection. A step the search
    tried and found inside on its partial refit is inside on the full one (whose cost is no higher); any
    other is decided on a full refit. ``bounded``: the set ends below ``k_max`` (the data bound the latency)."""
    tried = {k0: dict(first, ssr=_ssr(first["residuals"]))}
    full = {k0: tried[k0]}

    def full_fit(k: int, final: bool = False) -> dict:
        """The full fit at ``k`` (``final``: the one reported, to the fit's own tolerance; an edge's is a cost)."""
        if refit_all is None:
            return get(k)
        if k not in full or (final and not full[k].get("final", k == k0)):
            start = tried[k]["opt"] if k in tried else tried[min(tried, key=lambda j: (abs(j - k), j))]["opt"]
            trial = refit_all(k, start, final)
            full[k] = dict(trial, ssr=_ssr(trial["residuals"]), final=final)
        return full[k]

    def get(k: int) -> dict:
        if k not in tried:
            near = tried[min(tried, key=lambda j: (abs(j - k), j))]
            trial = fit_at(k, near["opt"])
            tried[k] = dict(trial, ssr=_ssr(trial["residuals"]))
        return tried[k]

    def cost(k: int) -> float:
        return get(k)["ssr"] if 0 <= k <= k_max else math.inf

    # bracket the minimum: doubling steps downhill
    direction = 1 if cost(k0 + 1) < cost(k0) else -1
    if cost(k0 + direction) >= cost(k0):
        lo, hi = k0 - 1, k0 + 1
    else:
        prev, here, step = k0, k0 + direction, 1
        while True:
            step *= 2
            nxt = min(max(k0 + direction * step, 0), k_max)
            if nxt == here or cost(nxt) >= cost(here):
                lo, hi = sorted((prev, nxt))
                break
            prev, here = here, nxt
    # ternary search on the integers in [lo, hi]
    lo, hi = max(lo, 0), min(hi, k_max)
    while hi - lo > 2:
        m1, m2 = lo + (hi - lo) // 3, hi - (hi - lo) // 3
        if cost(m1) <= cost(m2):
            hi = m2
        else:
            lo = m1
    best = min(range(lo, hi + 1), key=lambda k: (cost(k), k))
    at_best = full_fit(best, final=True)
    variance = at_best["ssr"] / max(_size(at_best["residuals"]) - n_free - 1, 1)
    # the residuals are not white (each window's start is estimated from noisy samples, and what that
    # leaves is smooth): the variance is scaled by their correlation time, 1 + 2 sum of the autocorrelation
    # up to its first negative lag (the effective number of samples)
    rise = CHI2_1_95 * variance * _correlation_factor(at_best["residuals"], n_signals)  # the rise bounding the 95 % set

    def within(k: int) -> bool:
        if not 0 <= k <= k_max:
            return False
        if refit_all is None:
            return cost(k) - at_best["ssr"] <= rise
        if k in tried and tried[k]["ssr"] - at_best["ssr"] <= rise:
            return True  # inside on the partial refit the search already made: inside on the full one
        return full_fit(k)["ssr"] - at_best["ssr"] <= rise  # an edge is decided on the full refit alone

    def edge(direction: int) -> int:
        """The farthest step from the best, on one side, still within the set: steps doubling out from the best
        until one is outside (or the search's end), then bisection (the profile cost rises away from its
        minimum), so an unbounded or wide set costs a few refits, not one per step."""
        inside, step = best, 1
        while True:
            k = min(max(best + direction * step, 0), k_max)
            if k == inside:
                return inside  # at the search's end (0 or k_max), still inside
            if not within(k):
                outside = k
                break
            inside, step = k, step * 2
        while abs(outside - inside) > 1:
            mid = (inside + outside) // 2
            if within(mid):
                inside = mid
            else:
                outside = mid
        return inside

    low, high = edge(-1), edge(1)
    # the half-width: the farthest latency in the set, and half a step of resolution
    half = max(best - low, high - best) + 0.5
    return dict(at_best, k=best, low=low, high=high, half_steps=half, bounded=high < k_max,
                tried=len(set(tried) | set(full)))


def identify(
    record: Record,
    vehicle: Vehicle,
    fit: list[str] | None = None,
    *,
    window_s: float = DEFAULT_WINDOW_S,
    holdout_s: float = 0.0,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
    progress: Callable[[str], None] | None = None,
) -> Identification:
    """Fit ``fit`` (default: the vehicle's default parameters) to ``record``; see the module docstring.
    ``progress``: called with a line at each stage of a long fit (the latency's search, step by step)."""
    sid = sysid()
    started = time.monotonic()

    def say(line: str) -> None:
        if progress is not None:
            progress(line)
    for name in fit or []:
        parameter = vehicle.parameter(name)
        if parameter.servo and vehicle.mode != "realistic":
            raise InputError(f"--fit {name}: the vehicle {vehicle.label} is in {vehicle.mode} mode: it has no servo"
                             f" ({parameter.what}); use a realistic-mode file")
    if fit:
        chosen = [vehicle.parameter(n) for n in dict.fromkeys(fit)]
    else:
        chosen = [p for p in vehicle.available() if p.default]
    explicit = bool(fit)
    names = [p.name for p in chosen]
    if not (isinstance(window_s, (int, float)) and math.isfinite(window_s) and window_s > 0):
        raise InputError(f"--window must be a positive number of seconds, got {window_s!r}")
    if not (isinstance(holdout_s, (int, float)) and math.isfinite(holdout_s) and holdout_s >= 0):
        raise InputError(f"--holdout must be >= 0 s, got {holdout_s!r}")
    if not (isinstance(max_iterations, int) and max_iterations >= 1):
        raise InputError(f"--max-iterations must be a whole number >= 1, got {max_iterations!r}")
    period = record.period_s
    if window_s < 5 * period:
        raise InputError(f"--window {window_s:g} s holds fewer than 5 samples of the data ({period:g} s apart)")
    fitted_part = record.slice(record.time_s[0], record.time_s[-1] - holdout_s)
    needed = MIN_WINDOWS * window_s
    if fitted_part.duration_s + 1e-9 < needed:
        raise UnidentifiableError(
            names[0], f"cannot identify {', '.join(names)}: the data has {fitted_part.duration_s:.3g} s to fit"
            f" ({record.duration_s:.3g} s less the {holdout_s:g} s hold-out), fewer than {MIN_WINDOWS} windows of"
            f" {window_s:g} s (--window)")
    if holdout_s and holdout_s + 1e-9 < window_s:
        raise InputError(f"--holdout {holdout_s:g} s is shorter than one window ({window_s:g} s, --window)")
    _check_excitation(fitted_part, names, vehicle)

    windows = _windows(record, window_s, holdout_s)
    fit_windows = [w for w in windows if not w.held_out]
    held_windows = [w for w in windows if w.held_out]
    scales = {}
    sensor_of = {"pitch": "pitch", "pitch_rate": "pitch_rate", "plane_angle": "stern_plane_angle"}
    if vehicle.free_hull:
        missing = [h for h in HULL_SIGNALS if not record.has(h)]
        if missing:
            raise InputError(
                f"DATA {record.source!r} has no {', '.join(missing)} signal: the vehicle {vehicle.label} is free in"
                " surge and heave, so each window starts from the logged depth and hull velocities (columns"
                " depth_m, surge_velocity_m_s, heave_velocity_m_s, or --map)")
        sensor_of.update({h: h for h in HULL_SIGNALS})
    for s, sensor in sensor_of.items():
        if record.has(s):
            x = fitted_part.signals[s]
            if vehicle.free_hull:  # about its trim: REMUS flies at a depth, a speed and a trim pitch and plane
                x = x - x.mean()
            scales[sensor] = max(float(np.sqrt(np.mean(x * x))), 1e-9)
    nominal = vehicle.nominal()
    dt = vehicle.timestep
    stepped = [n for n in names if vehicle.parameter(n).steps]  # servo_latency: an outer search over whole steps
    continuous = [n for n in names if n not in stepped]
    k_file = int(round(nominal.get("servo_latency", 0.0) / dt))  # the latency the file's actuator delay carries

    build = _build_model_fn(vehicle)
    modify = _residual_factory(vehicle, scales)
    common = dict(build_model=build, modify_residual=modify, n_threads=1)

    def problem(k: int):
        """Sequences and residual functions with a latency of ``k`` physics steps (the file has ``k_file``)."""
        fit_seq = _build_sequences(vehicle, record, fit_windows, "fit", k - k_file, nominal)
        held_seq = (_build_sequences(vehicle, record, held_windows, "hold-out", k - k_file, nominal)
                    if held_windows else None)
        return (fit_seq, held_seq, sid.build_residual_fn(models_sequences=[fit_seq], **common),
                sid.build_residual_fn(models_sequences=[held_seq], **common) if held_seq else None)

    params = sid.ParameterDict()
    for p in vehicle.available():
        if p.steps:
            continue  # not a mujoco.sysid parameter: it changes the model's history buffer (its state vector)
        value = nominal[p.name]
        low, high = p.bounds(vehicle.spec, value)

        def modifier(spec, param, _p=p):
            _p.write(spec, float(param.value[0]))

        params.add(sid.Parameter(p.name, value, low, high, frozen=p.name not in continuous, modifier=modifier))

    def optimise(start, residual_fn, free, xtol=XTOL):
        """mujoco.sysid's Gauss-Newton from ``start`` over ``free``: (params, result, status, iterations, residuals)."""
        start = start.copy()
        for n in start.keys():
            start[n].frozen = n not in free
        start.move_off_bounds()  # a parameter that starts on a bound stalls there otherwise (mujoco.sysid's advice)
        scale = np.array([max(abs(start[n].nominal[0]), 1e-3) for n in free])
        output = io.StringIO()
        with _quiet():
            opt, res = sid.optimize(start, residual_fn, optimizer="mujoco", verbose=False, max_iters=max_iterations,
                                    output=output, x_scale=scale, xtol=xtol)
        status, _ = _status(output.getvalue())
        iterations = max(len(res.get("extras", {}).get("objective", [])) - 1, 0)  # one per step, then the end
        return opt, res, status, iterations, residual_fn(opt.as_vector(), opt)[0]

    fit_seq, held_seq, residual_fn, held_fn = problem(k_file)
    nominal_held_fn = held_fn
    not_fitted: dict[str, str] = {}
    initial = params.copy()
    free: list[str] = []
    if not continuous:  # only the latency: the rest stays the file's, the search below moves the latency
        opt_params, result, status, iterations = initial.copy(), None, "DX_TOL", 0
        residuals, intervals = residual_fn(opt_params.as_vector(), opt_params)[0], []
    while continuous:
        free = [n for n in continuous if n not in not_fitted]
        for n in not_fitted:
            params[n].value = params[n].nominal.copy()
        opt_params, result, status, iterations, residuals = optimise(params, residual_fn, free)
        with np.errstate(invalid="ignore", divide="ignore"):  # a zero Jacobian (nothing moves the fit): NaN, below
            _, intervals = _intervals(residuals, result.jac, len(scales))
        if status not in CONVERGED:
            break  # reported below with the figures it reached
        wide = {}
        for n, half in zip(free, intervals):
            v = float(opt_params[n].value[0])
            # against the larger of the value and the file's: a term the data put near 0 (a Munk moment the
            # other simulator leaves out) is identified when its interval is narrow against what it was
            size = max(abs(v), abs(float(nominal[n])), 1e-12)
            if not math.isfinite(half) or half > MAX_RELATIVE_INTERVAL * size:
                wide[n] = (v, size, half)
        if not wide:
            break
        for n, (v, size, half) in wide.items():
            what = ("the data do not move the fit at all" if not math.isfinite(half) or half > 1e6 * size
                    else f"its 95 % interval is +-{half:.3g} {vehicle.parameter(n).unit},"
                         f" {half / size:.0%} of {size:.4g}")
            reason = _not_excited_reason(n, record, vehicle) or what
            if explicit:
                raise UnidentifiableError(n, f"cannot identify {n} ({vehicle.parameter(n).what}): {reason}")
            not_fitted[n] = reason
        if len(not_fitted) == len(continuous):
            first = continuous[0]
            raise UnidentifiableError(first, f"cannot identify {first} ({vehicle.parameter(first).what}):"
                                             f" {not_fitted[first]}")
        params = opt_params
        for n in not_fitted:
            params[n].value = params[n].nominal.copy()

    latency = None
    if stepped and status in CONVERGED:
        # Each whole step tried refits only the servo's terms (what trades with a dead time), warm-started from
        # the nearest step tried; the hull's stay at the continuous fit's. All are refitted at the best step
        # and where the set's edge is decided (_latency_search's refit_all).
        search_free = [n for n in free if vehicle.parameter(n).servo] or None
        say(f"fitted {', '.join(free) or 'nothing'} in {time.monotonic() - started:.1f} s; searching the servo"
            f" latency in whole steps of {dt * 1e3:g} ms" + (f" ({', '.join(search_free)} refitted at each)"
                                                              if search_free else ""))

        def fit_at(k: int, start):
            trial = _trial(k, start, problem, optimise, search_free, TRIAL_XTOL)
            say(f"  latency {k * dt * 1e3:g} ms: cost {_rms(trial['residuals']) ** 2:.6g} ({trial['status']} after"
                f" {trial['iterations']} iterations)")
            return trial

        def refit_all(k: int, start, final: bool):
            say(f"  latency {k * dt * 1e3:g} ms: refitting {', '.join(free)}")
            trial = _trial(k, start, problem, optimise, free, XTOL if final else TRIAL_XTOL)
            say(f"  latency {k * dt * 1e3:g} ms: cost {_rms(trial['residuals']) ** 2:.6g} with all refitted")
            return trial

        best = _latency_search(k_file, int(round(MAX_LATENCY_S / dt)), len(free), len(scales),
                               {"opt": opt_params, "result": result, "status": status, "iterations": iterations,
                                "residuals": residuals, "problem": (fit_seq, held_seq, residual_fn, held_fn)},
                               fit_at, refit_all if search_free and search_free != free else None)
        if best["bounded"]:
            latency = best
            opt_params, result, status, iterations, residuals = (best["opt"], best["result"], best["status"],
                                                                 best["iterations"], best["residuals"])
            fit_seq, held_seq, residual_fn, held_fn = best["problem"]
            if continuous:
                with np.errstate(invalid="ignore", divide="ignore"):
                    _, intervals = _intervals(residuals, result.jac, len(scales))
        else:
            reason = (f"the fit's cost is as good at {MAX_LATENCY_S * 1e3:g} ms as at the best latency"
                      f" ({best['k'] * dt * 1e3:g} ms): the data do not bound it")
            if explicit:
                raise UnidentifiableError("servo_latency", f"cannot identify servo_latency: {reason}")
            not_fitted["servo_latency"] = reason

    x_opt = opt_params.as_vector()
    cost0 = _rms(problem(k_file)[2](initial.as_vector(), initial)[0]) ** 2 if latency else \
        _rms(residual_fn(initial.as_vector(), initial)[0]) ** 2
    cost = _rms(residuals) ** 2
    results = []
    free = [n for n in continuous if n not in not_fitted]
    half_by_name = dict(zip(free, intervals)) if continuous else {}
    for p in vehicle.available():
        if p.steps and latency is not None:
            results.append(ParameterResult(p.name, p.unit, p.what, nominal[p.name], latency["k"] * dt,
                                           latency["half_steps"] * dt, True, resolution=dt,
                                           range_95=(latency["low"] * dt, latency["high"] * dt)))
            continue
        v = float(opt_params[p.name].value[0]) if p.name in params else nominal[p.name]
        if p.name in free:
            results.append(ParameterResult(p.name, p.unit, p.what, nominal[p.name], v, float(half_by_name[p.name]),
                                           True))
        else:
            note = not_fitted.get(p.name, "not asked for (--fit)")
            results.append(ParameterResult(p.name, p.unit, p.what, nominal[p.name], nominal[p.name], None, False, note))
    fit_rms = _per_signal_rms(residual_fn, x_opt, opt_params)
    holdout = holdout_nominal = None
    if held_fn is not None:
        holdout = _per_signal_rms(held_fn, x_opt, opt_params)
        nominal_params = opt_params.copy()
        nominal_params.reset()
        holdout_nominal = _per_signal_rms(nominal_held_fn, nominal_params.as_vector(), nominal_params)
    converged = status in CONVERGED
    ident = Identification(
        source=record.source, kind=record.kind, vehicle=vehicle.label, mode=vehicle.mode, timestep=vehicle.timestep,
        duration_s=record.duration_s, period_s=record.period_s, window_s=float(window_s), holdout_s=float(holdout_s),
        origins=dict(record.origins), parameters=results, converged=converged, status=status, iterations=iterations,
        cost_initial=cost0, cost_final=cost, fit_rms=fit_rms, holdout_rms=holdout, holdout_rms_nominal=holdout_nominal,
        windows_fitted=len(fit_windows), windows_held_out=len(held_windows), _vehicle=vehicle,
        _sysid={"initial": initial, "opt": opt_params, "result": result, "residual_fn": residual_fn,
                "sequences": fit_seq, "build": build, "held_fn": held_fn, "held_seq": held_seq, "free": free},
    )
    covariance = np.zeros((0, 0))
    if result is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            covariance = _intervals(residuals, result.jac, len(scales))[0]
    _plants(ident, opt_params, free, covariance)
    if not converged:
        raise NotConvergedError(
            f"the fit did not converge: {status} after {iterations} iterations (--max-iterations {max_iterations});"
            f" cost {cost0:.4g} -> {cost:.4g}", ident)
    return ident


def _not_excited_reason(name: str, record: Record, vehicle: Vehicle) -> str:
    """A reason in the data's own terms, where there is a simple one."""
    if name == "servo_rate_limit":
        u, t = record.signals["command"], record.time_s
        fastest = float(np.max(np.abs(np.diff(u)) / np.diff(t))) if u.size > 1 else 0.0
        limit = vehicle.nominal()["servo_rate_limit"]
        if fastest <= limit:
            return (f"the command never moves faster than the rate limit (at most {math.degrees(fastest):.3g} deg/s"
                    f" between samples, the limit {math.degrees(limit):.3g} deg/s): the limit never acts")
        return "the command's fast moves are too few or too short to show the rate limit"
    if name == "servo_lag" and not record.has("plane_angle"):
        return "the data have no plane angle and the pitch alone does not show a lag this short"
    return ""


# --- The plant ---------------------------------------------------------------------------------------


def _sampled(a1: float, a0: float, b: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's implicitfast step of J theta'' = -a0 J theta - a1 J q + b J u (the damping implicit), as
    :mod:`auvmj.vehicle.calibration` defines the realised coefficients."""
    beta = 1.0 / (1.0 + dt * a1)
    return (np.array([[1.0 - beta * dt * dt * a0, beta * dt], [-beta * dt * a0, beta]]),
            np.array([beta * dt * dt * b, beta * dt * b]))


def plant_of_parameters(model, bg: float, damping: float, moment: float) -> dict[str, float]:
    """b, a1, a0 of the continuous plant a file with these parameters realises (J from ``model``'s mass
    matrix with ``bg``'s parallel-axis change)."""
    import mujoco

    from auvmj.vehicle.linearise import continuous_pitch_coefficients

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    dof = int(model.jnt_dofadr[model.joint(_PITCH).id])
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    j = float(full[dof, dof])
    hull = model.body(_HULL)
    total = float(model.body_subtreemass[hull.id])
    hull_mass = float(model.body_mass[hull.id])
    z_file = -float(model.body_ipos[hull.id][2])
    z_new = bg * total / hull_mass
    j += hull_mass * (z_new * z_new - z_file * z_file)
    g = -float(model.opt.gravity[2])
    dt = float(model.opt.timestep)
    c = continuous_pitch_coefficients(*_sampled(damping / j, total * g * bg / j, moment / j, dt), dt)
    return {"b": c.b, "a1": c.a1, "a0": c.a0}


def pitch_only_of(model, label: str) -> dict[str, float]:
    """A vertical-plane vehicle's b / (s^2 + a1 s + a0) pitching alone (surge and heave held), from its own
    linearisation at its trim keyframe (:func:`auvmj.vehicle.vehicle_file.pitch_only_plant`, what the testbed
    designs on for a REMUS 100 file)."""
    from auvmj.vehicle import vehicle_file as vf
    from auvmj.vehicle.linearise import SPEED_NUMERIC, VERTICAL_PLANE_KIND
    from auvmj.vehicle.remus100 import linearise_model

    speed = vf.custom_numeric(model, SPEED_NUMERIC)
    f = vf.VehicleFile(label, "", model, VERTICAL_PLANE_KIND, "realistic", float(speed[0]) if speed else math.nan,
                       None)
    plant = vf.pitch_only_plant(f, *linearise_model(model))
    return {"b": plant.b, "a1": plant.a1, "a0": plant.a0}


def _plants(ident: Identification, opt_params, free: list[str], covariance: np.ndarray) -> None:
    vehicle = ident._vehicle
    model = vehicle.model
    if vehicle.free_hull:  # no closed form: the fitted file's own linearisation, pitching alone
        ident.plant_linearised = pitch_only_of(fitted_model(ident), vehicle.label)
        ident.plant_nominal = pitch_only_of(model, vehicle.label)
        return
    values = {n: float(opt_params[n].value[0]) for n in ("BG", "D", "M_delta") if n in opt_params}
    if len(values) < 3:
        return
    base = plant_of_parameters(model, values["BG"], values["D"], values["M_delta"])
    ident.plant_from_parameters = base
    # 95 % intervals of b, a1, a0 from the parameters' covariance (first order, t-quantile as the parameters')
    idx = [free.index(n) for n in ("BG", "D", "M_delta") if n in free]
    if idx and covariance.size:
        jac = np.zeros((3, len(idx)))
        for col, k in enumerate(idx):
            n = free[k]
            step = 1e-6 * max(abs(values[n]), 1e-6)
            shifted = dict(values, **{n: values[n] + step})
            p = plant_of_parameters(model, shifted["BG"], shifted["D"], shifted["M_delta"])
            jac[:, col] = [(p[c] - base[c]) / step for c in ("b", "a1", "a0")]
        cov = covariance[np.ix_(idx, idx)]
        sd = np.sqrt(np.maximum(np.diag(jac @ cov @ jac.T), 0.0))
        ident.plant_interval = {c: float(1.96 * s) for c, s in zip(("b", "a1", "a0"), sd)}
    fitted = fitted_model(ident)
    from auvmj.vehicle.linearise import identify as linearise

    c = linearise(fitted).coefficients
    ident.plant_linearised = {"b": c.b, "a1": c.a1, "a0": c.a0}


def _apply(ident: Identification):
    """The vehicle's spec with the fitted values written in (and the disturbance gear and target plant kept
    consistent with them)."""
    vehicle = ident._vehicle
    spec = vehicle.spec
    for p in ident.parameters:
        if not vehicle.parameter(p.name).steps:  # the latency changes the history buffer: the file's text only
            vehicle.parameter(p.name).write(spec, p.value)
    return spec


def fitted_model(ident: Identification):
    """The fitted vehicle compiled, without a latency beyond the file's timing correction (the plant
    b / (s^2 + a1 s + a0) holds no dead time; a longer history buffer is not linearised either); a
    vertical-plane vehicle's trim keyframe solved again for the fitted terms (:func:`_retrimmed`)."""
    spec = _apply(ident)
    if ident.mode != "realistic" or spec.actuator(_ACTUATOR) is None:
        return _retrimmed(ident, spec.compile())
    actuator = spec.actuator(_ACTUATOR)
    delay, nsample = actuator.delay, actuator.nsample
    steps = _timing_steps(spec)
    actuator.delay, actuator.nsample = steps * ident.timestep, max(1, steps) if steps else nsample * 0
    try:
        return _retrimmed(ident, spec.compile())
    finally:
        actuator.delay, actuator.nsample = delay, nsample


def _retrimmed(ident: Identification, model):
    """``model`` with its trim keyframe solved again where the hull is free in surge and heave: a fitted fin
    lift (``Z_uud``) or Munk term (``M_uw``) moves REMUS 100's equilibrium, and a keyframe that is no trim is
    refused by every command (:func:`auvmj.vehicle.vehicle_file.solve_vertical_plane_trim`)."""
    if not ident._vehicle.free_hull:
        return model
    import mujoco

    from auvmj.vehicle.linearise import TRIM_KEYFRAME
    from auvmj.vehicle.vehicle_file import solve_vertical_plane_trim

    trim = solve_vertical_plane_trim(model, f"the vehicle fitted to {ident.source}")
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME)
    model.key_qpos[key], model.key_qvel[key], model.key_act[key], model.key_ctrl[key] = (
        trim.qpos, trim.qvel, trim.act, trim.ctrl)
    return model


def _set_word(element, attribute: str, index: int, value: float, where: str) -> None:
    if element is None or element.get(attribute) is None:
        raise InputError(f"--vehicle {where}: the file has no {attribute} to write the fitted value into")
    words = element.get(attribute).split()
    words[index] = repr(float(value))
    element.set(attribute, " ".join(words))


def _remus_fitted_xml(ident: Identification) -> str:
    """REMUS 100: the builder's MJCF (its comments kept) with the fields that carry the fitted terms set from
    the fitted spec (the drag body's inertia, the pitch armature, the fin and trim-force elements' Kutta
    coefficients, the body-lift element's station and Magnus coefficient, the servo)."""
    import xml.etree.ElementTree as ET

    vehicle = ident._vehicle
    spec = _apply(ident)
    root = ET.fromstring(vehicle.xml, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    where = vehicle.label

    def words(element, attribute, values):
        if element is None or element.get(attribute) is None:
            raise InputError(f"--vehicle {where}: the file has no {attribute} to write the fitted value into")
        element.set(attribute, " ".join(repr(float(v)) for v in values))

    words(root.find(f".//body[@name='{_DRAG_BODY}']/inertial"), "diaginertia", spec.body(_DRAG_BODY).inertia)
    words(root.find(f".//joint[@name='{_PITCH}']"), "armature", [spec.joint(_PITCH).armature])
    for geom in (_FIN, _FIN_TRIM, _BODY_LIFT):
        words(root.find(f".//geom[@name='{geom}']"), "fluidcoef", spec.geom(geom).fluid_coefs)
    words(root.find(f".//geom[@name='{_BODY_LIFT}']"), "pos", spec.geom(_BODY_LIFT).pos)
    # the trim solved again for the fitted terms (their fin lift and Munk moment move it): the keyframe's arrays
    import mujoco

    from auvmj.vehicle.linearise import TRIM_KEYFRAME

    trimmed = _retrimmed(ident, mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode")))
    key = mujoco.mj_name2id(trimmed, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME)
    for attribute in ("qpos", "qvel", "act", "ctrl"):
        words(root.find(f".//key[@name='{TRIM_KEYFRAME}']"), attribute, getattr(trimmed, f"key_{attribute}")[key])
    values = {p.name: p.value for p in ident.parameters}
    servo = root.find(f".//dcmotor[@name='{_ACTUATOR}']")
    _set_word(servo, "inductance", 1, values["servo_lag"], where)
    _set_word(servo, "controller", 3, values["servo_rate_limit"], where)
    steps = _timing_steps(spec) + int(round(values["servo_latency"] / vehicle.timestep))
    if steps:
        servo.set("delay", repr(steps * vehicle.timestep))
        servo.set("nsample", str(steps))
    rows = "\n".join(
        f"       {p.name:<17} {p.value!r:<22} {p.unit:<13}" + (f" +- {p.interval:.3g} (95 %)" if p.fitted else
                                                                  f" the file's value, not fitted: {p.note}")
        for p in ident.parameters)
    header = (f"<!-- Written by `auvmj identify` (auvmj.studies.identify) from {ident.source} ({ident.kind}),"
              f" starting from the vehicle {ident.vehicle}.\n     Fitted with mujoco.sysid (Prestero's terms, his"
              f" signs and units):\n{rows}\n     The trim keyframe is solved again for the fitted terms. Model card:"
              f" {vehicle.kind.card}. -->\n")
    return header + ET.tostring(root, encoding="unicode") + "\n"


def fitted_xml(ident: Identification) -> str:
    """The calibrated vehicle file's text: the vehicle's own MJCF (its layout and comments kept) with the
    fitted values written at full precision (the shortest text that reads back to the same float, as
    ``auvmj calibrate`` writes), its target plant the identified one and its disturbance gear the
    discrete correction for it (see the model card)."""
    import xml.etree.ElementTree as ET

    import mujoco

    vehicle = ident._vehicle
    if vehicle.free_hull:
        return _remus_fitted_xml(ident)
    spec = _apply(ident)
    model = spec.compile()
    plant = ident.plant_linearised or ident.plant_from_parameters
    root = ET.fromstring(vehicle.xml, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    where = vehicle.label
    hull_mass, total = _masses(spec)
    values = {p.name: p.value for p in ident.parameters}
    _set_word(root.find(f".//body[@name='{_HULL}']/inertial"), "pos", 2, -values["BG"] * total / hull_mass, where)
    site = root.find(".//site[@name='centre_of_gravity']")
    if site is not None:
        _set_word(site, "pos", 2, -values["BG"], where)
    _set_word(root.find(f".//joint[@name='{_PITCH}']"), "damping", 0, values["D"], where)
    _set_word(root.find(f".//fixed[@name='{_TENDON}']/joint[@joint='{_PITCH}']"), "coef", 0,
              values["M_delta"] / _drive_gain(spec), where)
    if vehicle.mode == "realistic":
        servo = root.find(f".//dcmotor[@name='{_ACTUATOR}']")
        _set_word(servo, "inductance", 1, values["servo_lag"], where)
        _set_word(servo, "controller", 3, values["servo_rate_limit"], where)
        if "servo_latency" in values:  # the actuator's delay: the file's timing correction and the latency
            steps = _timing_steps(spec) + int(round(values["servo_latency"] / vehicle.timestep))
            servo.set("delay", repr(steps * vehicle.timestep))
            servo.set("nsample", str(max(1, steps)))
    if plant:
        numeric = root.find(".//numeric[@name='auvmj_target_plant']")
        if numeric is not None:
            numeric.set("data", " ".join(repr(float(plant[k])) for k in ("b", "a1", "a0")))
        # the disturbance motor's gear cancels 1/(J + D dt/2): gear = b_realised / b (see the model card)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        dof = int(model.jnt_dofadr[model.joint(_PITCH).id])
        motor = root.find(f".//motor[@name='{_DISTURBANCE}']")
        if motor is not None:
            motor.set("gear", repr(float(values["M_delta"] / float(full[dof, dof]) / plant["b"])))
    rows = "\n".join(
        f"       {p.name:<17} {p.value!r:<22} {p.unit:<10}" + (f" +- {p.interval:.3g} (95 %)" if p.fitted else
                                                                  f" the file's value, not fitted: {p.note}")
        for p in ident.parameters)
    plant_text = ""
    if plant:
        plant_text = (f"\n     Identified plant: {plant['b']!r} / (s^2 + {plant['a1']!r} s + {plant['a0']!r})"
                      " (the file's linearisation).")
    header = (f"<!-- Written by `auvmj identify` (auvmj.studies.identify) from {ident.source} ({ident.kind}),"
              f" starting from the vehicle {ident.vehicle}, mode {ident.mode}.\n     Fitted with mujoco.sysid:\n{rows}"
              f"{plant_text}\n     Model card: models/auv_pitch/README.md. Units: SI, angles in rad. -->\n")
    return header + ET.tostring(root, encoding="unicode") + "\n"


def write_vehicle(ident: Identification, path: str | Path) -> Path:
    """Write the calibrated vehicle file atomically (:func:`auvmj.outputs.atomic_write`)."""
    from auvmj.outputs import atomic_write

    text = fitted_xml(ident).encode()
    return atomic_write(path, lambda f: f.write(text), what="the vehicle")


# --- The report --------------------------------------------------------------------------------------


def inline_plotly(html: str) -> str:
    """``mujoco.sysid``'s report loads plotly.js (and fonts) from the web: put plotly.js in the page
    (from the installed plotly package) and drop the font import, so the report shows offline."""
    from plotly import offline

    js = offline.get_plotlyjs()
    html = re.sub(r'<script\s+src="https://cdn\.plot\.ly/[^"]*"></script>',
                  lambda _: "<script>" + js.replace("</script>", "<\\/script>") + "</script>", html)
    return re.sub(r"@import url\('https://fonts\.googleapis\.com[^']*'\);", "", html)


@contextlib.contextmanager
def _built_once(defaults):
    """``default_report`` builds its page (the plotly figures: most of its cost) and returns the builder,
    whose page is then built again to be saved: a builder that keeps the page it built, for the call."""
    base = defaults.ReportBuilder

    class Builder(base):
        def build(self) -> str:
            if getattr(self, "_page", None) is None:
                self._page = super().build()
            return self._page

    defaults.ReportBuilder = Builder
    try:
        yield
    finally:
        defaults.ReportBuilder = base


def write_report(ident: Identification, directory: str | Path) -> list[Path]:
    """``mujoco.sysid``'s HTML report (plotly inlined) and the testbed's PNG plots, in ``directory``."""
    from auvmj.outputs import atomic_write

    sysid()
    from mujoco.sysid.report import defaults

    directory = Path(directory)
    s = ident._sysid
    with _quiet(), _built_once(defaults):
        builder = defaults.default_report(
            [s["sequences"]], s["initial"], s["opt"], s["residual_fn"], s["result"],
            title=f"auvmj identify: {Path(ident.source).name}", save_path=None, build_model=s["build"],
            generate_videos=False)
        html = inline_plotly(builder.build())
    written = [atomic_write(directory / "report.html", lambda f: f.write(html.encode()), what="the report")]
    written += _plots(ident, directory)
    return written


def _plots(ident: Identification, directory: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from auvmj.outputs import atomic_write

    s = ident._sysid
    parts = [(s["residual_fn"], False)] + ([(s["held_fn"], True)] if s["held_fn"] else [])
    nominal = s["opt"].copy()
    nominal.reset()
    series = []
    for fn, held in parts:
        _, preds, recs = fn(s["opt"].as_vector(), s["opt"], return_pred_all=True)
        _, preds0, _ = fn(nominal.as_vector(), nominal, return_pred_all=True)
        for p, r, p0 in zip(preds, recs, preds0):
            series.append((held, r[0], p[0], p0[0]))
    names = list(series[0][1].signal_mapping)
    units = {"pitch": ("deg", 180 / math.pi), "pitch_rate": ("deg/s", 180 / math.pi),
             "stern_plane_angle": ("deg", 180 / math.pi), "depth": ("m", 1.0), "surge_velocity": ("m/s", 1.0),
             "heave_velocity": ("m/s", 1.0)}
    out = []
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.4 * len(names)), sharex=True, squeeze=False)
    fig2, axes2 = plt.subplots(len(names), 1, figsize=(9, 2.0 * len(names)), sharex=True, squeeze=False)
    for row, name in enumerate(names):
        ax, ax2 = axes[row][0], axes2[row][0]
        unit, k = units[name]
        for i, (held, r, p, p0) in enumerate(series):
            idx = r.signal_mapping[name][1]
            first = i == 0
            ax.plot(r.times, r.data[:, idx] * k, ".", ms=2, color="0.4", label="measured" if first else None)
            ax.plot(p0.times, p0.data[:, idx] * k, "-", lw=0.8, color="tab:red", label="nominal" if first else None)
            ax.plot(p.times, p.data[:, idx] * k, "-", lw=1.0, color="tab:blue", label="fitted" if first else None)
            ax2.plot(r.times, (r.data[:, idx] - p.data[:, idx]) * k, ".", ms=2,
                     color="tab:orange" if held else "tab:blue")
            if held:
                ax.axvspan(r.times[0], r.times[-1], color="0.92", zorder=-1)
                ax2.axvspan(r.times[0], r.times[-1], color="0.92", zorder=-1)
        ax.set_ylabel(f"{name} ({unit})")
        ax2.set_ylabel(f"{name} residual ({unit})")
        ax2.axhline(0.0, color="0.5", lw=0.5)
    # above the first panel, outside the data (the curves reach every corner of some logs' panels)
    axes[0][0].legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=3, fontsize=8, frameon=False,
                      borderaxespad=0.2)
    axes[0][0].set_title("windows started from the logged state; grey: held out, not fitted", loc="left", fontsize=10)
    axes2[0][0].set_title("measured - fitted (blue: fitted windows, orange: hold-out)")
    axes[-1][0].set_xlabel("time (s)")
    axes2[-1][0].set_xlabel("time (s)")
    for f, name in ((fig, "fit.png"), (fig2, "residuals.png")):
        f.tight_layout()
        buffer = io.BytesIO()
        f.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
        plt.close(f)
        data = buffer.getvalue()
        out.append(atomic_write(directory / name, lambda fh, _d=data: fh.write(_d), what="the plot"))
    return out

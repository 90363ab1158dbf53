"""The REMUS 100 in the vertical plane as a MuJoCo model whose hydrodynamics all run inside ``mj_step`` (no Python
force per physics step: ``mujoco.rollout`` and the batched engine step it unchanged).

API (for the integrator)::

    build_remus100(cruise_speed_m_s=1.5, timestep=0.001) -> Remus100   # .xml, .model(), .trim, .design
    Remus100.trim                      -> RemusTrim (pitch, angle of attack, plane angle, thrust, qpos/qvel/act/ctrl)
    Remus100.linear_model()            -> (A, B) continuous time, x = (u, w, q, theta, depth), input plane angle
    Remus100.plane_to_pitch_tf()       -> (num, den)
    JOINTS, ACTUATORS, SENSORS         # names

Each published Prestero (2001) term is carried by one MuJoCo construction (``models/remus100/README.md`` has the
table and the measured values):

- added-mass acceleration terms: joint ``armature`` on the surge and heave slides (X_udot, Z_wdot) and the pitch
  hinge; the joints sit at x_c = Z_qdot / Z_wdot behind the centre of buoyancy, so the heave armature is the
  added mass of the point x_c and gives Z_qdot = M_wdot = Z_wdot x_c and its share Z_wdot x_c^2 of M_qdot
  (exact at zero pitch: world-axis slides; the error at 15 and 30 deg is measured in the card);
- added-mass velocity terms (Munk moment, X_wq, X_qq, Z_uqa, M_uqa): MuJoCo's ellipsoid fluid model on a
  fluid-only ellipsoid at x_c whose potential-flow virtual masses are solved to equal -X_udot and -Z_wdot;
- X_u|u|, Z_w|w|, M_q|q|: MuJoCo's inertia-box fluid model, which is per body axis and purely quadratic, on a
  near-massless body at the centre of buoyancy whose equivalent inertia box is solved for the three coefficients;
- fin lift (Z_uud, M_uud and the fins' shares of Z_uw, Z_uq, M_uw, M_uq): the Kutta lift of a small fluid-only
  ellipsoid on the stern-plane hinge at x_fin = -M_uud / Z_uud, so its lift follows the incidence the fin sees
  (plane angle, heave and pitch rate); its scale and a small mounting angle make value and slope equal
  Prestero's linear fin at the trim (MuJoCo's lift goes as sin(2 alpha) / 2, not alpha);
- body lift (what remains of Z_uw and M_uw): the Kutta lift of a second small ellipsoid at the station that gives
  M_uw, with a Magnus coefficient on the same ellipsoid cancelling the pitch-rate part of its incidence
  (Prestero's Z_uq, M_uq contain no body lift);
- weight at the centre of gravity (inertial), buoyancy at the centre of buoyancy (``gravcomp`` on a body there);
- propeller: a thrust along body x (N), held at its trim value (no speed loop: speed is free to drop in a
  manoeuvre, as in Prestero's own simulation with a constant X_prop);
- stern-plane servo: the paper vehicle's realistic servo (rate limit, lag, limit), positioning the plane hinge.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy import optimize

from auvmj.errors import InputError, PhysicsError
from auvmj.vehicle import prestero
from auvmj.vehicle.calibration import LIMIT_TIME_CONSTANT_STEPS, follower_gains
from auvmj.vehicle.description import Servo
from auvmj.vehicle.prestero import PRESTERO, PresteroCoefficients

JOINTS = ("surge", "heave", "pitch", "stern_plane_hinge")
ACTUATORS = ("stern_plane", "disturbance", "propeller")
SENSORS = ("pitch", "pitch_rate", "stern_plane_angle", "depth", "body_velocity", "body_rate")
TRIM_KEYFRAME = "trim"
DEFAULT_TIMESTEP_S = 0.001
DEFAULT_DEPTH_M = 5.0
# Speeds the builder accepts (m/s). At 0.8 m/s level trim already needs -21.7 deg of plane (of the servo's 25)
# and -8.7 deg of pitch; below, the buoyancy would take the whole plane. 3 m/s is above REMUS 100's top speed.
MIN_SPEED_M_S, MAX_SPEED_M_S = 0.8, 3.0
# Small fluid-only lift ellipsoids (semi-axes, m): nearly round (k = (a/c)^2 = 1.21) so MuJoCo's Kutta lift stays
# close to sin(2 alpha)/2, small so their own added mass (rho V / 2 = 2.4 g) is negligible; the Kutta and Magnus
# coefficients carry the magnitude.
LIFT_ELLIPSOID_M = (0.011, 0.010, 0.010)
# The fin's trim-force element: k = 1.02, so at 45 deg to the flow its lift does not change with incidence
# (d/d alpha of sin cos g(tan) is g'(1), which vanishes for a sphere).
TRIM_ELLIPSOID_M = (0.0101, 0.010, 0.010)
DRAG_BODY_MASS_KG = 1.0e-4  # the inertia-box drag body: mass only sets the box through I / m
BUOYANCY_BODY_MASS_KG = 1.0  # gravcomp = B / (this g) on it (a split of the vehicle's mass, not added mass)
PLANE_TOKEN_MASS_KG, PLANE_TOKEN_INERTIA = 1.0e-6, 1.0e-12
# The plane's hinge follows the servo's output through a spring-damper whose implicitfast step has these discrete
# poles (auvmj.vehicle.calibration.follower_gains). Here, unlike on the paper's vehicle, the hull is moved by the
# fin's lift, which follows the hinge, so the follower's lag is inside the loop: sum(1 / (1 - p)) - 2 physics steps
# behind the servo's output (the dcmotor's output is integrated before the spring pulls with it, and the hinge step's
# numerator is z). The paper vehicle's poles (0.5, 0.1) put the plane 1.11 steps behind (measured: 1.11) and the
# whole vehicle 1.25 steps behind the exact sampled-data loop at 10-100 rad/s; these give 0.12 steps (measured with
# the rest: 0.27, tests/vehicle/test_remus100_servo.py). At 1 ms: 8.9e5 N m/rad, 999 N m s/rad, stable up to a
# 2.2 ms timestep (designed at the file's own). A one-step actuator delay, the paper vehicle's fix for its lead,
# would add a step of lag here: this vehicle never led the exact loop.
FOLLOWER_POLES = (0.1, 0.01)


def _lift_kappa(rho: float, size=LIFT_ELLIPSOID_M) -> float:
    """MuJoCo's Kutta lift of an ellipsoid at small incidence: force = C_K * kappa * U * w (N), kappa (kg/m)."""
    a, b, c = size
    return rho * math.pi * (b / c) * (a * a - c * c)


def _lift_shape(alpha: float, size=LIFT_ELLIPSOID_M) -> float:
    """MuJoCo's Kutta lift over C_K kappa |v|^2 as a function of the local flow angle: sin a cos a g(tan a)."""
    a, _b, c = size
    k = (a / c) ** 2
    t2 = math.tan(alpha) ** 2
    return math.sin(alpha) * math.cos(alpha) * math.sqrt((1 + k * t2) / (1 + k * k * t2))


def _dshape(alpha: float, h: float = 1e-6, size=LIFT_ELLIPSOID_M) -> float:
    return (_lift_shape(alpha + h, size) - _lift_shape(alpha - h, size)) / (2 * h)


def _tangent_match(value_over_slope: float, alpha_offset: float) -> tuple[float, float]:
    """Mounting angle beta with s(beta + alpha_offset) / s'(beta + alpha_offset) = value_over_slope.

    Returns (beta, alpha0): the element's local flow angle at the trim is alpha0 = beta + alpha_offset.
    """
    alpha0 = optimize.brentq(lambda a: _lift_shape(a) - value_over_slope * _dshape(a), -0.7, 0.7) \
        if value_over_slope != 0.0 else 0.0
    return alpha0 - alpha_offset, alpha0


@functools.lru_cache(maxsize=8)
def _equivalent_ellipsoid(a1_kg: float, a3_kg: float, rho: float) -> tuple[float, float]:
    """Semi-axes (a, b) of the prolate ellipsoid whose MuJoCo virtual masses are a1 (along x) and a3 (across)."""

    def vm(p):
        a, b = np.exp(p)
        spec = mujoco.MjSpec()
        body = spec.worldbody.add_body(mass=1.0, inertia=[1, 1, 1])
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=[float(a), float(b), float(b)], fluid_ellipsoid=1,
                      mass=0.0)
        m = spec.compile()
        return m.geom_fluid[0, 6:9] * rho

    def res(p):
        v = vm(p)
        return [math.log(v[0] / a1_kg), math.log(v[2] / a3_kg)]

    sol = optimize.fsolve(res, [math.log(1.1), math.log(0.12)], xtol=1e-12, full_output=True)[0]
    if max(abs(r) for r in res(sol)) > 1e-9:
        raise PhysicsError("no ellipsoid has the published added masses")
    a, b = np.exp(sol)
    return float(a), float(b)


@dataclass(frozen=True)
class Design:
    """The numbers the MJCF is written from (SI; MuJoCo frame: x forward, z up, pitch positive nose up)."""

    coefficients: PresteroCoefficients
    servo: Servo
    cruise_speed_m_s: float
    timestep_s: float
    ellipsoid_magnus: float
    slide_tilt_rad: float  # surge and heave slides along the hull axes at the trim pitch (world-fixed)
    x_c_m: float  # joint station and added-mass ellipsoid centre (m from the CB, + forward)
    ellipsoid_semi_axes_m: tuple[float, float, float]
    armature_surge_kg: float
    armature_heave_kg: float
    armature_pitch_kg_m2: float
    drag_box_half_m: tuple[float, float, float]
    drag_box_inertia_kg_m2: tuple[float, float, float]
    x_fin_m: float
    fin_kutta: float
    fin_mount_rad: float
    fin_trim_kutta: float
    fin_trim_mount_rad: float
    hull_lift_slope_kg_m: float  # L: the body-lift share of -Z_uw (kg/m)
    x_lift_m: float
    lift_kutta: float
    lift_magnus: float
    lift_mount_rad: float
    hull_mass_kg: float
    hull_com_x_m: float
    hull_com_z_m: float
    hull_inertia_kg_m2: tuple[float, float, float]
    buoyancy_gravcomp: float
    hinge_stiffness: float
    hinge_damping: float
    reference_trim: prestero.Trim  # the numpy trim the lift elements are matched at


@dataclass(frozen=True)
class RemusTrim:
    """Level trim of the MuJoCo model (flight-path angle 0): pitch = angle of attack."""

    speed_m_s: float
    pitch_rad: float
    alpha_rad: float
    plane_rad: float
    thrust_n: float
    qpos: tuple[float, ...]
    qvel: tuple[float, ...]
    act: tuple[float, ...]
    ctrl: tuple[float, ...]
    residual_qacc: float  # largest |qacc| of surge, heave, pitch at the keyframe (m/s^2, rad/s^2)


@dataclass(frozen=True)
class Remus100:
    xml: str
    design: Design
    trim: RemusTrim
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def model(self) -> mujoco.MjModel:
        return mujoco.MjModel.from_xml_string(self.xml)

    def trim_data(self, model: mujoco.MjModel | None = None) -> tuple[mujoco.MjModel, mujoco.MjData]:
        m = model or self.model()
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME))
        mujoco.mj_forward(m, d)
        return m, d

    def linear_model(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous-time (A, B) from ``mjd_transitionFD`` at the trim: x = (u, w, q, theta, depth) in Prestero's
        frame (w, depth positive down), input the plane's angle (the servo's output), thrust held."""
        if "lin" not in self._cache:
            self._cache["lin"] = linearise_mujoco(self)
        return self._cache["lin"]

    def plane_to_pitch_tf(self) -> tuple[np.ndarray, np.ndarray]:
        A, B = self.linear_model()
        return prestero.transfer_function(A, B, "pitch")


def realised_terms(d: Design, world_axes: bool = True) -> PresteroCoefficients:
    """Prestero's coefficients with the terms this MuJoCo construction realises differently put in their place
    (the model card's list): lift normal to the local flow (MuJoCo's Kutta lift), M_w|w| and Z_q|q| not modelled
    (0), the Magnus X force of the body-lift ellipsoid (X_wq L x_L, X_qq -L x_L^2), and the added mass on
    world-fixed slides (``world_axes``): the armature acts on the world acceleration of the point x_c, its transport
    part cancelled in Z (not in X) by the ellipsoid's Magnus force, which enters Z_uq and M_uq. With
    ``world_axes=False`` the added mass stays Prestero's hull-frame matrix and only its zero-pitch effect on X_wq,
    X_qq is kept (exact at the trim pitch, where the slides lie along the hull axes)."""
    c = d.coefficients
    a1, a3, xc = -c.X_udot, -c.Z_wdot, d.x_c_m
    lx = d.hull_lift_slope_kg_m * d.x_lift_m
    ref = d.reference_trim
    gamma0 = math.atan2(ref.w_m_s, ref.u_m_s)
    alpha_t = d.fin_trim_mount_rad + gamma0
    trim_lift = (d.fin_trim_kutta * _lift_kappa(c.water_density_kg_m3, TRIM_ELLIPSOID_M)
                 * _lift_shape(alpha_t, TRIM_ELLIPSOID_M))
    k = lambda size: (size[0] / size[2]) ** 2  # noqa: E731
    common = dict(M_ww=0.0, Z_qq=0.0, lift_normal_to_flow=1.0, x_body_lift_m=d.x_lift_m, fin_lift_law=1.0,
                  fin_zero_incidence_rad=-d.fin_mount_rad, fin_k=k(LIFT_ELLIPSOID_M), fin_trim_gamma_rad=gamma0,
                  fin_trim_alpha_rad=alpha_t, fin_trim_lift_n_s2_m2=trim_lift, fin_trim_k=k(TRIM_ELLIPSOID_M))
    if not world_axes:
        return c.with_terms(X_wq=-a1 + lx, X_qq=a1 * xc - lx * d.x_lift_m, **common)
    return c.with_terms(X_wq=lx, X_qq=c.X_qq - a3 * xc - lx * d.x_lift_m, Z_uq=c.Z_uq - a3, M_uq=c.M_uq + a3 * xc,
                        world_axis_added_mass=1.0, added_mass_axes_pitch_rad=d.slide_tilt_rad, x_added_mass_m=xc,
                        **common)


def _check_speed(speed) -> float:
    if not (isinstance(speed, (int, float)) and not isinstance(speed, bool) and math.isfinite(speed)):
        raise InputError(f"cruise speed must be a number of m/s, got {speed!r}")
    if not MIN_SPEED_M_S <= speed <= MAX_SPEED_M_S:
        raise InputError(
            f"cruise speed {speed!r} m/s is outside the REMUS 100 model's {MIN_SPEED_M_S}-{MAX_SPEED_M_S} m/s")
    return float(speed)


DEFAULT_SERVO = Servo()  # the paper vehicle's realistic servo: 25 deg, 50 ms lag, 90 deg/s (assumed)


def design(speed: float = 1.5, c: PresteroCoefficients = PRESTERO, servo: Servo = DEFAULT_SERVO,
           timestep: float = DEFAULT_TIMESTEP_S) -> Design:
    """Solve every MJCF number from Prestero's coefficients (no MuJoCo stepping)."""
    U = _check_speed(speed)
    rho, g = c.water_density_kg_m3, c.gravity_m_s2
    ref = prestero.trim(c, U, delta_limit_rad=servo.deflection_limit_rad)
    # joints and added-mass ellipsoid at x_c: Z_qdot = Z_wdot x_c
    x_c = -c.Z_qdot / c.Z_wdot  # Z = Z_wdot (w' - x_c q'), so Z_qdot = -Z_wdot x_c: -0.0544 m
    a1, a3 = -c.X_udot, -c.Z_wdot
    ea, eb = _equivalent_ellipsoid(a1, a3, rho)
    arm_pitch = -c.M_qdot - a3 * x_c * x_c
    # Armature on world-axis slides is the added mass of the world acceleration, which in the hull frame is
    # nu' + omega x nu: it adds -A (omega x nu) that Kirchhoff's equations do not have (Z: +a3 u q at x_c,
    # X: -a1 w q). A Magnus force C (omega x v) on the ellipsoid at x_c with C = a3 cancels the Z part exactly;
    # the X part cannot be cancelled with it (their sum is fixed by the Munk moment), so X_wq is realised as -a1.
    ell_magnus = a3 / (rho * 4.0 / 3.0 * math.pi * ea * eb * eb)
    # inertia-box drag: f_i = -2 rho r_j r_k |v_i| v_i, g_y = -rho/2 r_y (r_x^4 + r_z^4) |w_y| w_y
    # closed form: r_y r_z = -X_uu / (2 rho), r_x r_y = -Z_ww / (2 rho), r_y^3 = rho (p1^4 + p2^4) / (-2 M_qq)
    p1, p2 = -c.X_uu / (2 * rho), -c.Z_ww / (2 * rho)
    ry = (rho * (p1**4 + p2**4) / (-2.0 * c.M_qq)) ** (1.0 / 3.0)
    bx = (p2 / ry, ry, p1 / ry)
    md = DRAG_BODY_MASS_KG
    box_inertia = (md / 3 * (bx[1] ** 2 + bx[2] ** 2), md / 3 * (bx[0] ** 2 + bx[2] ** 2),
                   md / 3 * (bx[0] ** 2 + bx[1] ** 2))
    # fin: Prestero Z_fin = Z_uud (u^2 delta + u w_fin); matched in value and slope at the reference trim
    F = -c.Z_uud
    x_f = c.x_fin_m
    gamma0 = math.atan2(ref.w_m_s, ref.u_m_s)  # flow angle at the fin at trim (q = 0): positive w down
    # MuJoCo's Kutta lift goes as sin(2 alpha) / 2: linear only about zero incidence. So Prestero's linear fin is
    # split in two: the hinge element is mounted to meet the flow at zero incidence at the trim (slope F u^2 per
    # rad of plane, error cubic: -2.7 % at 0.2 rad from trim), and the fin's trim force is carried by a second
    # element fixed to the hull at the fin station, at 45 deg to the flow, where MuJoCo's lift is flat in
    # incidence (its force scales as U^2 and changes by -2 dgamma^2 with the heave angle).
    kappa = _lift_kappa(rho)
    fin_mount = -(ref.delta_rad + gamma0)
    fin_kutta = F * math.cos(gamma0) / (kappa * _dshape(0.0))
    z_trim = c.Z_uud * ref.u_m_s**2 * (ref.delta_rad + math.tan(gamma0))  # Prestero's fin Z at the trim (N, down)
    alpha_t = -math.pi / 4 if z_trim > 0 else math.pi / 4
    shape_t = _lift_shape(alpha_t, TRIM_ELLIPSOID_M)
    trim_mount = alpha_t - gamma0
    trim_kutta = -z_trim * math.cos(gamma0) / (_lift_kappa(rho, TRIM_ELLIPSOID_M) * ref.u_m_s**2 * shape_t)
    # body lift: what the added mass and the fin leave of Z_uw and M_uw
    munk = a3 - a1
    L = -c.Z_uw - F
    M_rest = c.M_uw - munk - x_f * F  # fin moment share: M = -x_f Z = x_f F u w
    x_L = M_rest / L
    lift_mount, lift_alpha0 = _tangent_match(math.tan(gamma0), gamma0)
    lift_kutta = L * math.cos(gamma0) / (kappa * _dshape(lift_alpha0))
    vol = 4.0 / 3.0 * math.pi * np.prod(LIFT_ELLIPSOID_M)
    lift_magnus = L * x_L / (rho * vol)  # cancels the q part, Z = -L u (w - x_L q): Magnus Z_up = C_M rho V u q
    # mass split: hull (weight at CG), buoyancy body at CB, drag body at CB; total = W / g with its CG z_g below
    m = c.mass_kg
    mp, xp = PLANE_TOKEN_MASS_KG, c.x_fin_m
    m_hull = m - BUOYANCY_BODY_MASS_KG - md - mp
    x_hull = -mp * xp / m_hull  # the plane's token mass at x_fin: keep x_g = 0
    z_hull = -m * c.z_g_m / m_hull
    i_cb = (0.177, c.i_yy_kg_m2, c.i_yy_kg_m2)  # Table A.2: I_xx 0.177, I_yy = I_zz 3.45 (about the CB origin)
    hull_inertia = (i_cb[0] - m_hull * z_hull**2 - box_inertia[0] - 1e-9,
                    i_cb[1] - m_hull * (x_hull**2 + z_hull**2) - mp * xp * xp - box_inertia[1] - 1e-9
                    - PLANE_TOKEN_INERTIA,
                    i_cb[2] - m_hull * x_hull**2 - mp * xp * xp - box_inertia[2] - 1e-9)
    k, dmp = follower_gains(servo.reflected_inertia_kg_m2, timestep, FOLLOWER_POLES)
    return Design(
        coefficients=c, servo=servo, cruise_speed_m_s=U, timestep_s=timestep, x_c_m=x_c, ellipsoid_magnus=ell_magnus,
        slide_tilt_rad=ref.theta_rad,
        ellipsoid_semi_axes_m=(ea, eb, eb), armature_surge_kg=a1, armature_heave_kg=a3, armature_pitch_kg_m2=arm_pitch,
        drag_box_half_m=tuple(float(v) for v in bx), drag_box_inertia_kg_m2=box_inertia,
        x_fin_m=x_f, fin_kutta=fin_kutta, fin_mount_rad=fin_mount,
        fin_trim_kutta=trim_kutta, fin_trim_mount_rad=trim_mount,
        hull_lift_slope_kg_m=L, x_lift_m=x_L, lift_kutta=lift_kutta, lift_magnus=lift_magnus, lift_mount_rad=lift_mount,
        hull_mass_kg=m_hull, hull_com_x_m=x_hull, hull_com_z_m=z_hull, hull_inertia_kg_m2=hull_inertia,
        buoyancy_gravcomp=c.buoyancy_n / (BUOYANCY_BODY_MASS_KG * g),
        hinge_stiffness=k, hinge_damping=dmp, reference_trim=ref,
    )


def _f(x: float) -> str:
    return repr(float(x))


def _v(xs) -> str:
    return " ".join(_f(x) for x in xs)


def _slide_axes(d: Design) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """World directions of the surge and heave slides: the hull x and z axes at the trim pitch."""
    c, s_ = math.cos(d.slide_tilt_rad), math.sin(d.slide_tilt_rad)
    return (c, 0.0, s_), (-s_, 0.0, c)


def _slide_basis(d: Design) -> np.ndarray:
    """2x2 matrix whose columns are the slides' (x, z) world directions: v_world = S @ qvel[:2]."""
    (ax, _, az), (bx, _, bz) = _slide_axes(d)
    return np.array([[ax, bx], [az, bz]])


def _quat_pitch(beta: float) -> str:
    """Quaternion of a nose-up rotation by beta (about -y, as the pitch and plane hinges)."""
    return _v((math.cos(beta / 2), 0.0, -math.sin(beta / 2), 0.0))


def render_mjcf(d: Design, trim: RemusTrim | None = None) -> str:
    c, s = d.coefficients, d.servo
    limit = _f(s.deflection_limit_rad)
    limit_ref = f"{_f(LIMIT_TIME_CONSTANT_STEPS * d.timestep_s)} 1"
    ea, eb, _ = d.ellipsoid_semi_axes_m
    L, D = c.length_m, c.diameter_m
    x_nose = -c.x_cb_from_nose_m  # nose station from the CB (m)
    x_tail = x_nose - L
    if trim is None:
        key = f'qpos="0 0 0 0" qvel="{_f(d.cruise_speed_m_s)} 0 0 0" act="0 0" ctrl="0 0 0"'
    else:
        key = (f'qpos="{_v(trim.qpos)}" qvel="{_v(trim.qvel)}" act="{_v(trim.act)}" ctrl="{_v(trim.ctrl)}"')
    return f"""<!-- Generated by
        auvmj.vehicle.remus100.build_remus100(cruise_speed_m_s={_f(d.cruise_speed_m_s)}); regenerate rather
     than edit. REMUS 100 after Prestero (2001), vertical plane. Model card: models/remus100/README.md.
     MuJoCo frame: x forward, z up; pitch positive nose up; plane positive trailing edge down. SI units, rad. -->
<mujoco model="remus100">
  <compiler angle="radian" autolimits="true"/>
  <!-- density: sea water (Prestero 1030 kg/m^3); viscosity 0: only the quadratic and added-mass fluid terms. -->
  <option timestep="{_f(d.timestep_s)}" integrator="implicitfast" gravity="0 0 -{_f(c.gravity_m_s2)}"
          density="{_f(c.water_density_kg_m3)}" viscosity="0"/>

  <custom>
    <!-- What the testbed needs to know and MuJoCo cannot say (docs/vehicle.md, "A vehicle file"). -->
    <text name="auvmj_vehicle" data="remus100"/>
    <text name="auvmj_kind" data="vertical_plane"/>
    <text name="auvmj_mode" data="realistic"/>
    <numeric name="auvmj_cruise_speed_m_s" data="{_f(d.cruise_speed_m_s)}"/>
  </custom>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="2" mass="0"/>
    </default>
    <!-- Fluid-only geoms: no mass, no contact, hidden; each carries the fluid terms its fluidcoef names
         (blunt drag, slender drag, angular drag, Kutta lift, Magnus lift). -->
    <default class="fluid">
      <geom type="ellipsoid" contype="0" conaffinity="0" group="4" mass="0" fluidshape="ellipsoid" rgba="0.2
          0.6 1 0.3"/>
    </default>
  </default>

  <asset>
    <material name="hull_paint" rgba="0.95 0.75 0.1 1"/>
    <material name="fin_paint" rgba="0.15 0.15 0.15 1"/>
  </asset>

  <worldbody>
    <!-- The sea surface: a frame with z pointing down, so framepos against it reads depth as +z. -->
    <site name="surface" pos="0 0 0" quat="0 1 0 0" size="0.05"/>
    <!-- Origin: the centre of buoyancy (CB). -->
    <body name="hull" pos="0 0 0">
      <!-- Surge and heave along world-fixed axes: the hull's axes at the trim pitch
           {_f(d.slide_tilt_rad)} rad (there the armature is the hull-frame added mass exactly).
           Pitch about x_c = {_f(d.x_c_m)} m (-Z_qdot / Z_wdot, behind the CB). armature: the added
           mass -X_udot, -Z_wdot (kg) of the point x_c, and -M_qdot + Z_wdot x_c^2 (kg m^2). -->
      <joint name="surge" type="slide" axis="{_v(_slide_axes(d)[0])}" pos="{_f(d.x_c_m)} 0 0"
          armature="{_f(d.armature_surge_kg)}"/>
      <joint name="heave" type="slide" axis="{_v(_slide_axes(d)[1])}" pos="{_f(d.x_c_m)} 0 0"
          armature="{_f(d.armature_heave_kg)}"/>
      <joint name="pitch" type="hinge" axis="0 -1 0" pos="{_f(d.x_c_m)} 0 0" armature="{_f(d.armature_pitch_kg_m2)}"/>
      <!-- Mass and inertia (about its own centre) of the hull's share; with the buoyancy and drag
           bodies the vehicle has m = W/g = {_f(c.mass_kg)} kg, its centre of gravity
           z_g = {_f(c.z_g_m)} m below the CB, I_yy = {_f(c.i_yy_kg_m2)} kg m^2 about the CB. -->
      <inertial pos="{_f(d.hull_com_x_m)} 0 {_f(d.hull_com_z_m)}" mass="{_f(d.hull_mass_kg)}"
          diaginertia="{_v(d.hull_inertia_kg_m2)}"/>
      <geom name="hull_shell" class="visual" type="capsule" size="{_f(D / 2)}" material="hull_paint"
            fromto="{_f(x_tail + D / 2)} 0 0 {_f(x_nose - D / 2)} 0 0"/>
      <!-- Added-mass ellipsoid: potential-flow virtual masses {_f(d.armature_surge_kg)} kg (x) and
           {_f(d.armature_heave_kg)} kg (z) at {_f(c.water_density_kg_m3)} kg/m^3: the velocity-dependent
           added-mass terms (Munk moment, Z_uq and M_uq shares). Its Magnus coefficient (a force
           {_f(d.armature_heave_kg)} kg x omega x v) cancels what the world-axis heave armature adds to Z. -->
      <geom name="added_mass" class="fluid" pos="{_f(d.x_c_m)} 0 0" size="{_v(d.ellipsoid_semi_axes_m)}"
            fluidcoef="0 0 0 0 {_f(d.ellipsoid_magnus)}"/>
      <!-- Body lift: Kutta lift at x = {_f(d.x_lift_m)} m, slope {_f(d.hull_lift_slope_kg_m)} kg/m;
           its pitch-rate part cancelled by Magnus. -->
      <geom name="body_lift" class="fluid" pos="{_f(d.x_lift_m)} 0 0" quat="{_quat_pitch(d.lift_mount_rad)}"
            size="{_v(LIFT_ELLIPSOID_M)}" fluidcoef="0 0 0 {_f(d.lift_kutta)} {_f(d.lift_magnus)}"/>
      <!-- The fin's force at the trim incidence: at the fin station, 45 deg to the trim flow,
           where MuJoCo's lift is flat in incidence. -->
      <geom name="fin_trim_lift" class="fluid" pos="{_f(d.x_fin_m)} 0 0" quat="{_quat_pitch(d.fin_trim_mount_rad)}"
            size="{_v(TRIM_ELLIPSOID_M)}" fluidcoef="0 0 0 {_f(d.fin_trim_kutta)} 0"/>
      <site name="centre_of_buoyancy" pos="0 0 0" size="0.01"/>
      <site name="centre_of_gravity" pos="0 0 {_f(-c.z_g_m)}" size="0.01"/>
      <body name="buoyancy" pos="0 0 0" gravcomp="{_f(d.buoyancy_gravcomp)}">
        <!-- Buoyancy B = {_f(c.buoyancy_n)} N at the CB: gravcomp pushes up at this body's centre of mass. -->
        <inertial pos="0 0 0" mass="{_f(BUOYANCY_BODY_MASS_KG)}" diaginertia="1e-9 1e-9 1e-9"/>
      </body>
      <body name="crossflow_drag" pos="0 0 0">
        <!-- No ellipsoid geom: MuJoCo's inertia-box model, per body axis, quadratic. Box half-sizes
             {_v(d.drag_box_half_m)} m give X_u|u| {_f(c.X_uu)} kg/m,
             Z_w|w| {_f(c.Z_ww)} kg/m, M_q|q| {_f(c.M_qq)} kg m^2. -->
        <inertial pos="0 0 0" mass="{_f(DRAG_BODY_MASS_KG)}" diaginertia="{_v(d.drag_box_inertia_kg_m2)}"/>
      </body>
      <body name="stern_plane" pos="{_f(d.x_fin_m)} 0 0">
        <!-- Plane angle, positive trailing edge down; stiff follower of the servo output; armature: servo rotor. -->
        <joint name="stern_plane_hinge" type="hinge" axis="0 -1 0" range="-{limit} {limit}" solreflimit="{limit_ref}"
               armature="{_f(s.reflected_inertia_kg_m2)}" stiffness="{_f(d.hinge_stiffness)}"
                   damping="{_f(d.hinge_damping)}"/>
        <inertial pos="0 0 0" mass="{_f(PLANE_TOKEN_MASS_KG)}" diaginertia="{_v([PLANE_TOKEN_INERTIA] * 3)}"/>
        <geom name="stern_plane_fins" class="visual" type="box" size="0.03 {_f(D / 2 + 0.0857)} 0.004"
            material="fin_paint"/>
        <!-- Fin lift: Kutta lift on the hinge axis, slope -Z_uud = {_f(-c.Z_uud)} kg/(m rad), mounted to meet the trim
             flow at zero incidence (the trim force is fin_trim_lift's). -->
        <geom name="fin_lift" class="fluid" quat="{_quat_pitch(d.fin_mount_rad)}" size="{_v(LIFT_ELLIPSOID_M)}"
              fluidcoef="0 0 0 {_f(d.fin_kutta)} 0"/>
        <site name="stern_plane_hinge_site" pos="0 0 0" size="0.005"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Servo (the paper vehicle's realistic servo): command (rad) rate-limited to {_f(s.rate_limit_rad_s)}
        rad/s, lagged
         {_f(s.time_constant_s)} s; its output x (rad) pulls the hinge spring to delta = x. -->
    <dcmotor name="stern_plane" joint="stern_plane_hinge" gear="{_f(d.hinge_stiffness)}" input="ff" motorconst="1 1"
             resistance="1" inductance="0 {_f(s.time_constant_s)}"
             controller="0 0 0 {_f(s.rate_limit_rad_s)} 0 0" ctrllimited="true" ctrlrange="-{limit} {limit}"/>
    <!-- An external pitch moment on the hull (N m, positive nose up). -->
    <motor name="disturbance" joint="pitch" gear="1" ctrllimited="false"/>
    <!-- Propeller thrust along body x at the CB (N), held at its trim value. -->
    <motor name="propeller" site="centre_of_buoyancy" gear="1 0 0 0 0 0" ctrllimited="true" ctrlrange="-30 30"/>
  </actuator>

  <sensor>
    <jointpos name="pitch" joint="pitch"/>
    <jointvel name="pitch_rate" joint="pitch"/>
    <jointpos name="stern_plane_angle" joint="stern_plane_hinge"/>
    <!-- x, -y, depth (m, positive down) of the CB against the surface frame. -->
    <framepos name="depth" objtype="site" objname="centre_of_buoyancy" reftype="site" refname="surface"/>
    <!-- Velocity of the CB in the hull frame (u, v, w_up) (m/s); rate (rad/s). -->
    <velocimeter name="body_velocity" site="centre_of_buoyancy"/>
    <gyro name="body_rate" site="centre_of_buoyancy"/>
  </sensor>

  <keyframe>
    <!-- Level trim at {_f(d.cruise_speed_m_s)} m/s, {_f(DEFAULT_DEPTH_M)} m deep: flight-path angle 0. -->
    <key name="{TRIM_KEYFRAME}" {key}/>
  </keyframe>
</mujoco>
"""


def _index(m: mujoco.MjModel, kind, name: str) -> int:
    return mujoco.mj_name2id(m, kind, name)


def solve_trim(d: Design, xml: str) -> RemusTrim:
    """Pitch, plane angle and thrust with zero surge, heave and pitch acceleration at level flight, speed U."""
    m = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(m)
    U = d.cruise_speed_m_s
    hinge = _index(m, mujoco.mjtObj.mjOBJ_JOINT, "stern_plane_hinge")
    hq = int(m.jnt_qposadr[hinge])
    S = _slide_basis(d)

    def load(p):
        theta, delta, thrust = p
        mujoco.mj_resetData(m, data)
        data.qpos[:] = 0.0
        # the CB at (0, -depth): the joint point x_c is x_c along the hull axis from it (S orthonormal: qpos = S^T p)
        data.qpos[:2] = S.T @ np.array([d.x_c_m * math.cos(theta), -DEFAULT_DEPTH_M + d.x_c_m * math.sin(theta)])
        data.qpos[2] = theta
        data.qpos[hq] = delta
        data.qvel[:] = 0.0
        data.qvel[:2] = S.T @ np.array([U, 0.0])  # the point x_c moves horizontally at U (q = 0: so does every point)
        data.act[:] = delta
        data.ctrl[:] = (delta, 0.0, thrust)
        mujoco.mj_forward(m, data)

    def res(p):
        load(p)
        return data.qacc[:3].copy()

    ref = d.reference_trim
    sol = optimize.fsolve(res, [ref.theta_rad, ref.delta_rad, ref.thrust_n], xtol=1e-12, full_output=True)[0]
    r = res(sol)
    limit = d.servo.deflection_limit_rad
    if max(abs(r)) > 1e-8 or abs(sol[1]) > limit:
        raise InputError(f"cruise speed {U!r} m/s: the MuJoCo REMUS 100 has no level trim inside the plane's limit")
    load(sol)
    # hold the hinge exactly: the servo output equals the hinge angle plus what the fin's own fluid moment bends it
    residual = float(max(abs(data.qacc[:3])))
    theta, delta, thrust = (float(v) for v in sol)
    return RemusTrim(U, theta, theta, delta, thrust, tuple(float(v) for v in data.qpos),
                     tuple(float(v) for v in data.qvel),
                     tuple(float(v) for v in data.act), (delta, 0.0, thrust), residual)


@functools.lru_cache(maxsize=16)
def _build(speed: float, timestep: float) -> tuple[str, Design, RemusTrim]:
    des = design(speed, timestep=timestep)
    provisional = render_mjcf(des)
    trim = solve_trim(des, provisional)
    return render_mjcf(des, trim), des, trim


def build_remus100(cruise_speed_m_s: float = 1.5, timestep: float = DEFAULT_TIMESTEP_S) -> Remus100:
    """The REMUS 100 MJCF trimmed for level flight at ``cruise_speed_m_s`` (InputError if it cannot trim there)."""
    speed = _check_speed(cruise_speed_m_s)
    if not (isinstance(timestep, (int, float)) and math.isfinite(timestep) and 0.0 < timestep <= 0.005):
        raise InputError(f"timestep must be in (0, 0.005] s, got {timestep!r}")
    xml, des, trim = _build(speed, float(timestep))
    return Remus100(xml=xml, design=des, trim=trim)


# ----------------------------------------------------------------------------------------------------------------
# Linearisation: mjd_transitionFD at the trim, mapped to Prestero's (u, w, q, theta, depth) with the plane as input


def _outputs(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    """(u, w_down, q, theta, depth) of the CB, Prestero's frame, from the sensors."""
    sd = d.sensordata
    def s(name):
        i = _index(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
        return sd[m.sensor_adr[i]: m.sensor_adr[i] + m.sensor_dim[i]]
    v = s("body_velocity")
    return np.array([v[0], -v[2], s("pitch_rate")[0], s("pitch")[0], s("depth")[2]])


def linearise_mujoco(r: Remus100, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    return linearise_model(r.model(), eps)


def linearise_model(m: mujoco.MjModel, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`Remus100.linear_model` of any model with its joints, sensors and ``trim`` keyframe (a vehicle
    file of the vertical-plane kind): continuous (A, B), x = (u, w, q, theta, depth), input the plane's angle."""
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME))
    mujoco.mj_forward(m, d)
    nx = 2 * m.nv + m.na
    A = np.zeros((nx, nx))
    C = np.zeros((m.nsensordata, nx))
    mujoco.mjd_transitionFD(m, d, eps, True, A, None, C, None)
    dt = m.opt.timestep
    # state layout: qpos-tangent (nv), qvel (nv), act (na)
    hinge = int(m.jnt_dofadr[_index(m, mujoco.mjtObj.mjOBJ_JOINT, "stern_plane_hinge")])
    nv = m.nv
    hull = [int(m.jnt_dofadr[_index(m, mujoco.mjtObj.mjOBJ_JOINT, j)]) for j in JOINTS[:3]]  # 0, 1, 2 here
    keep = hull + [nv + i for i in hull]  # x, z, theta, xdot, zdot, q (surge position is kept: it is inert)
    # continuous-time from the discrete map by the matrix logarithm of the hull block
    from scipy.linalg import logm

    Ad = A[np.ix_(keep, keep)]
    # the plane's angle as input: move the hinge and the servo output together, so the hinge spring stays
    # balanced and the step sees only the new angle (not a hinge kicked by its own spring)
    plane = _index(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "stern_plane")
    servo_out = 2 * nv + int(m.actuator_actadr[plane] + m.actuator_actnum[plane] - 1)  # the current (last act)
    Bd = A[np.ix_(keep, [hinge])] + A[np.ix_(keep, [servo_out])]
    n = len(keep)
    # augment with the input held over the step (zero-order hold): [[Ad Bd], [0 1]] = expm([[Ac Bc], [0 0]] dt)
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n:] = Ad, Bd
    aug[n, n] = 1.0
    lg = np.real(logm(aug)) / dt
    Acx, Bcx = lg[:n, :n], lg[:n, n:]
    # map to Prestero's outputs y = (u, w, q, theta, depth) with the sensor derivatives (mjd gives them)
    sens = []
    for name in ("body_velocity", "pitch_rate", "pitch", "depth"):
        i = _index(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
        sens.append((name, int(m.sensor_adr[i])))
    adr = dict(sens)
    # y = (u, w, q, theta, depth, x): the horizontal position x completes the map (the slides are tilted, so
    # the surge slide moves the depth too); nothing depends on x, so it is dropped after the change of basis
    rows = [adr["body_velocity"] + 0, adr["body_velocity"] + 2, adr["pitch_rate"], adr["pitch"], adr["depth"] + 2,
            adr["depth"] + 0]
    sign = np.array([1.0, -1.0, 1.0, 1.0, 1.0, 1.0])
    T = C[np.ix_(rows, keep)] * sign[:, None]
    Ti = np.linalg.inv(T)
    Ay = (T @ Acx @ Ti)[:5, :5]
    By = (T @ Bcx)[:5]
    return Ay, By


# ----------------------------------------------------------------------------------------------------------------
# Realised coefficients: what the MuJoCo model does, in Prestero's terms (body frame at the CB, z down)


def _hinge_qpos(m: mujoco.MjModel) -> int:
    return int(m.jnt_qposadr[_index(m, mujoco.mjtObj.mjOBJ_JOINT, "stern_plane_hinge")])


def set_body_state(r: Remus100, m: mujoco.MjModel, d: mujoco.MjData, u: float, w: float, q: float, theta: float,
                   delta: float, thrust: float | None = None, depth: float = DEFAULT_DEPTH_M) -> None:
    """Load the hull state (Prestero's u, w down, q, theta at the CB), the plane angle delta (hinge and servo
    output together, so the hinge is balanced) and the thrust into ``d`` and run ``mj_forward``."""
    x_c = r.design.x_c_m
    ct, st = math.cos(theta), math.sin(theta)
    mujoco.mj_resetData(m, d)
    S = _slide_basis(r.design)
    d.qpos[:2] = S.T @ np.array([x_c * ct, -depth + x_c * st])  # the joint point x_c: x_c along the hull axis
    d.qpos[2] = theta
    d.qpos[_hinge_qpos(m)] = delta
    # world velocity of the CB, then of the point x_c (MuJoCo: z up; Prestero's w is down)
    vx, vz = u * ct + w * st, u * st - w * ct
    d.qvel[:2] = S.T @ np.array([vx - q * x_c * st, vz + q * x_c * ct])
    d.qvel[2] = q
    d.act[:] = delta
    d.ctrl[:] = (delta, 0.0, r.trim.thrust_n if thrust is None else thrust)
    mujoco.mj_forward(m, d)


def body_accelerations(r: Remus100, m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    """(u', w', q') at the CB in the hull frame (Prestero's signs) from ``d.qacc`` (after mj_forward)."""
    x_c = r.design.x_c_m
    theta, q, qd = d.qpos[2], d.qvel[2], d.qacc[2]
    ex = np.array([math.cos(theta), math.sin(theta)])
    ez = np.array([-math.sin(theta), math.cos(theta)])  # hull z, up
    S = _slide_basis(r.design)
    v_c, a_c = S @ d.qvel[:2], S @ d.qacc[:2]
    v = v_c - x_c * q * ez
    a = a_c - x_c * (qd * ez - q * q * ex)
    u, w_up = v @ ex, v @ ez
    return np.array([a @ ex + q * w_up, -(a @ ez) + q * u, qd])  # d(ex)/dt = q ez, d(ez)/dt = -q ex


def body_mass_matrix(r: Remus100, theta: float = 0.0) -> np.ndarray:
    """MuJoCo's mass matrix (rigid + armature) in Prestero's (u, w, q) at the CB, at pitch ``theta``."""
    m = r.model()
    d = mujoco.MjData(m)
    x_c = r.design.x_c_m
    d.qpos[2] = theta
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    ct, st = math.cos(theta), math.sin(theta)
    J = np.zeros((m.nv, 3))
    world = np.array([[ct, st, -x_c * st], [st, -ct, x_c * ct]])  # (x, z) velocity of x_c per (u, w, q)
    J[:2] = _slide_basis(r.design).T @ world
    J[2] = (0.0, 0.0, 1.0)
    return J.T @ M @ J


def realised_added_mass(r: Remus100, theta: float = 0.0) -> dict[str, float]:
    """X_udot, Z_wdot, Z_qdot, M_wdot, M_qdot as MuJoCo realises them at pitch ``theta`` (Prestero's signs), and the
    surge-heave coupling X_wdot that world-axis slides add away from zero pitch."""
    c = r.design.coefficients
    Mb = body_mass_matrix(r, theta)
    m = c.mass_kg
    return {
        "X_udot": -(Mb[0, 0] - m), "Z_wdot": -(Mb[1, 1] - m), "Z_qdot": -Mb[1, 2], "M_wdot": -Mb[2, 1],
        "M_qdot": -(Mb[2, 2] - c.i_yy_kg_m2), "X_wdot": -Mb[0, 1], "m_z_g": Mb[0, 2],
    }


def effective_forces(r: Remus100, u, w, q, theta, delta, thrust=None, model=None) -> np.ndarray:
    """(X, Z, M) that, through Prestero's mass matrix, give MuJoCo's accelerations at this state: the quantity
    Prestero's equations call the right-hand side (hydrodynamics, statics, thrust and the rigid m w q terms)."""
    m = model or r.model()
    d = mujoco.MjData(m)
    set_body_state(r, m, d, u, w, q, theta, delta, thrust)
    return prestero.mass_matrix(r.design.coefficients) @ body_accelerations(r, m, d)


def force_jacobian(r: Remus100, speed_scale: float = 1.0, eps: float = 1e-6) -> tuple[np.ndarray, tuple]:
    """d(X, Z, M)/d(u, w, q, theta, delta) of MuJoCo at the trim attitude with the velocities scaled by
    ``speed_scale`` (thrust by its square): the realised linear coefficients. Returns (J 3x5, state)."""
    t = r.trim
    m = r.model()
    u0, w0 = speed_scale * t.speed_m_s * math.cos(t.alpha_rad), speed_scale * t.speed_m_s * math.sin(t.alpha_rad)
    w0 = -w0 * -1.0  # Prestero's w (down) = U sin(alpha) with alpha = pitch at flight-path angle 0
    x0 = np.array([u0, w0, 0.0, t.pitch_rad, t.plane_rad])
    thrust = t.thrust_n * speed_scale**2
    J = np.empty((3, 5))
    for j in range(5):
        dx = np.zeros(5)
        dx[j] = eps
        fp = effective_forces(r, *(x0 + dx), thrust=thrust, model=m)
        fm = effective_forces(r, *(x0 - dx), thrust=thrust, model=m)
        J[:, j] = (fp - fm) / (2 * eps)
    return J, (u0, w0, 0.0, t.pitch_rad, t.plane_rad, thrust)


def prestero_force_jacobian(c: PresteroCoefficients, state: tuple, eps: float = 1e-6) -> np.ndarray:
    """The same Jacobian of Prestero's published right-hand side at ``state`` = (u, w, q, theta, delta, thrust)."""
    x0 = np.array(state[:5])
    J = np.empty((3, 5))
    for j in range(5):
        dx = np.zeros(5)
        dx[j] = eps
        fp = np.array(prestero.forces(c, *(x0 + dx), state[5]))
        fm = np.array(prestero.forces(c, *(x0 - dx), state[5]))
        J[:, j] = (fp - fm) / (2 * eps)
    return J


MODEL_FILE = "models/remus100/remus100.xml"


def main(argv: list[str] | None = None) -> int:
    """``python -m auvmj.vehicle.remus100 [PATH]``: write the 1.5 m/s model (default models/remus100/remus100.xml)."""
    import sys
    from pathlib import Path

    args = sys.argv[1:] if argv is None else argv
    path = Path(args[0] if args else MODEL_FILE)
    path.write_text(build_remus100(1.5).xml)
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

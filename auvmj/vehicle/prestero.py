"""Prestero's (2001) REMUS 100 in the vertical plane, in numpy only: the reference the MuJoCo vehicle is checked
against (no MuJoCo here; numpy and scipy only).

Source: Prestero, T. (2001), *Verification of a six-degree of freedom simulation model for the REMUS autonomous
underwater vehicle*, MSc thesis, MIT / WHOI. The thesis itself was not available to this project; the numbers
below are its tables as transcribed in public code (a MATLAB transcription of the thesis's ``remus.m`` with the
table numbers A.3, A.4, C.2-C.10 in its comments; D. Sgarioto's 2006 DTA coefficient file after Hall & Anstee;
the project's own facts file ``physics-facts.md``). Where they disagree it is said at the field. The model card
``models/remus100/README.md`` lists every number with its table.

Frame and signs are Prestero's (SNAME): body x forward, z down, origin at the centre of buoyancy; pitch theta
positive nose up; heave w positive down; depth positive down; a positive stern-plane angle delta (trailing edge
down) gives a negative (upward) Z at the tail and a nose-down (negative) M.

Equations of motion (Prestero's remus.m with v = p = r = 0, x_g = y_g = 0, x_b = z_b = 0), state
``(u, w, q, x, z, theta)``::

    [m - X_udot, 0, m z_g; 0, m - Z_wdot, -Z_qdot; m z_g, -M_wdot, I_y - M_qdot] [u' w' q'] = [X Z M]
    X = -(W - B) sin(theta) + X_u|u| u|u| + (X_wq - m) w q + X_qq q^2 + T
    Z = (W - B) cos(theta) + Z_w|w| w|w| + Z_q|q| q|q| + Z_uw u w + (Z_uq + m) u q + m z_g q^2 + Z_uud u^2 delta
    M = -z_g W sin(theta) + M_w|w| w|w| + M_q|q| q|q| - m z_g w q + M_uq u q + M_uw u w + M_uud u^2 delta
    x' = u cos(theta) + w sin(theta),  z' = -u sin(theta) + w cos(theta),  theta' = q

API::

    PRESTERO                                  # the published coefficients (PresteroCoefficients)
    derivative(c, state, delta, thrust, flow=None)   # state' (6,); flow: the water's velocity (and acceleration)
    simulate(c, state0, delta_seq, thrust, dt, substeps=1, flow=None) -> (n+1, 6)   # fixed-step RK4
    flow_forces(c, u, w, q, theta, delta, thrust, flow)   # X, Z, M relative to a uniform, accelerating flow
    trim(c, speed) -> Trim                    # level flight (flight-path angle 0) at speed U
    linearise(c, trim) -> (A, B)              # x = (u, w, q, theta, depth), input delta, thrust held
    transfer_function(A, B, output) -> (num, den)   # 'pitch' or 'depth'
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np
from scipy import optimize, signal

from auvmj.errors import InputError

STATE = ("u", "w", "q", "x", "z", "theta")
LINEAR_STATE = ("u", "w", "q", "theta", "depth")


@dataclass(frozen=True)
class PresteroCoefficients:
    """REMUS 100 vertical-plane coefficients, SI, Prestero's body frame (x forward, z down, origin at CB)."""

    # Table A.1/A.2 (vehicle parameters): weight and buoyancy as measured. B: 306 N in the facts file and the
    # brief; a transcription of the thesis's remus.m has 308 N, Sgarioto's file W + 0.75 lbf = 302.3 N.
    weight_n: float = 299.0  # W (N)
    buoyancy_n: float = 306.0  # B (N): slightly buoyant
    gravity_m_s2: float = 9.81  # g (m/s^2); m = W / g = 30.48 kg (Prestero: 30.48 kg)
    water_density_kg_m3: float = 1030.0  # rho (kg/m^3), Prestero's sea water
    z_g_m: float = 1.96e-2  # Table A.4: centre of gravity below the centre of buoyancy (m); x_g = y_g = 0
    i_yy_kg_m2: float = 3.45  # Table A.2: pitch moment of inertia (kg m^2)
    length_m: float = 1.33  # Table A.1: overall length 1.33 m (Sgarioto: 1.3327)
    diameter_m: float = 0.191  # Table A.1: maximum diameter (m)
    x_cb_from_nose_m: float = -0.611  # Table A.3: centre of buoyancy behind the nose (m)
    # Table C.1/C.2 (axial and cross-flow drag)
    X_uu: float = -1.62  # X_u|u| (kg/m)
    Z_ww: float = -131.0  # Z_w|w| (kg/m); the transcriptions agree on -131 (Y_v|v| -1310 in some: a slip)
    Z_qq: float = -0.632  # Z_q|q| (kg m/rad^2)
    M_ww: float = 3.18  # M_w|w| (kg)
    M_qq: float = -188.0  # M_q|q| (kg m^2/rad^2)
    # Table C.5 (added mass)
    X_udot: float = -0.93  # kg
    Z_wdot: float = -35.5  # kg
    Z_qdot: float = -1.93  # kg m/rad
    M_wdot: float = -1.93  # kg m
    M_qdot: float = -4.88  # kg m^2/rad
    # Table C.6 (added-mass force cross terms)
    X_wq: float = -35.5  # kg/rad (= Z_wdot)
    X_qq: float = -1.93  # kg m/rad (= Z_qdot)
    # Table B.1 (combined non-linear coefficients: added mass + body lift + fin lift)
    Z_uw: float = -28.6  # kg/m (Table C.4 lists -28.6 as body lift, C.10 the fin's -9.64 apart: see the card)
    Z_uq: float = -5.22  # kg/rad  (= Z_uqa 0.93 + Z_uqf -6.15)
    M_uw: float = 24.0  # kg      (= M_uwa 34.6 + M_uwf -6.15 + M_uwb -4.47)
    M_uq: float = -2.0  # kg m/rad (= M_uqa 1.93 + M_uqf -3.93)
    # Table C.10 (control fins)
    Z_uud: float = -9.64  # Z_uu delta_s (kg/(m rad))
    M_uud: float = -6.15  # M_uu delta_s (kg/rad)
    # Table C.9: X_prop = 3.86 N holds his trim speed; here the thrust is solved for at each speed (trim()).
    speed_m_s: float = 1.5  # the speed of the coefficients (m/s)
    # Not Prestero's: 1.0 tilts the fin and body lift normal to the local flow (as MuJoCo's Kutta lift is),
    # adding X = -Z_fin w_fin / u - Z_body w / u; 0.0 (Prestero) keeps lift along body z.
    lift_normal_to_flow: float = 0.0
    x_body_lift_m: float = 0.0  # station whose local heave tilts the body lift (MuJoCo's body-lift element)
    # Not Prestero's: 1.0 applies the translational added mass (-X_udot, -Z_wdot) along axes fixed in space, at
    # the hull's axes at pitch added_mass_axes_pitch_rad, to the world acceleration of the point x_added_mass_m
    # (MuJoCo's armature on world-fixed slides); the pitch added mass stays -M_qdot - (-Z_wdot) x^2. The
    # coefficients then must not contain the added-mass terms that this carries (see remus100.realised_terms).
    world_axis_added_mass: float = 0.0
    # Not Prestero's: 1.0 replaces his straight-line fin (Z_uud (u^2 delta + u w_fin), and its shares of Z_uw,
    # Z_uq, M_uw, M_uq) by MuJoCo's Kutta lift law on the two fin elements of remus100 (a hinge element at zero
    # incidence at the trim, of shape k fin_k, and a trim-force element at 45 deg to the trim flow, of shape k
    # fin_trim_k), both normal to the fin's flow: lift = F |v|^2 s(alpha) / s'(0) cos(gamma0) and the trim lift.
    fin_lift_law: float = 0.0
    fin_zero_incidence_rad: float = 0.0  # delta + gamma_fin at which the hinge element meets the flow edge-on
    fin_k: float = 1.21
    fin_trim_gamma_rad: float = 0.0  # flow angle at the fin at the trim
    fin_trim_alpha_rad: float = 0.0  # the trim element's local incidence at the trim (+-pi/4)
    fin_trim_lift_n_s2_m2: float = 0.0  # the trim element's lift over |v|^2 at the trim (N s^2/m^2), positive up
    fin_trim_k: float = 1.0201
    added_mass_axes_pitch_rad: float = 0.0
    x_added_mass_m: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise InputError(f"Prestero coefficient {f.name} must be a finite number, got {v!r}")

    @property
    def mass_kg(self) -> float:
        return self.weight_n / self.gravity_m_s2

    @property
    def x_fin_m(self) -> float:
        """Fin lift station implied by the fin coefficients, M_uud / -Z_uud (m): -0.638 (Prestero's x_fin)."""
        return -self.M_uud / self.Z_uud

    def with_terms(self, **terms: float) -> PresteroCoefficients:
        """A copy with some coefficients replaced (e.g. a term the MuJoCo model realises differently)."""
        return replace(self, **terms)


PRESTERO = PresteroCoefficients()


@dataclass(frozen=True)
class Trim:
    """Level flight at constant depth: flight-path angle 0, so the pitch equals the angle of attack."""

    speed_m_s: float  # U = sqrt(u^2 + w^2) (m/s)
    theta_rad: float  # pitch (rad), positive nose up
    alpha_rad: float  # angle of attack atan2(w, u) (rad); = theta_rad at flight-path angle 0
    delta_rad: float  # stern-plane angle (rad), positive trailing edge down
    thrust_n: float  # propeller thrust along body x (N)
    u_m_s: float
    w_m_s: float  # positive down (body frame)


def mass_matrix(c: PresteroCoefficients) -> np.ndarray:
    m = c.mass_kg
    return np.array(
        [
            [m - c.X_udot, 0.0, m * c.z_g_m],
            [0.0, m - c.Z_wdot, -c.Z_qdot],
            [m * c.z_g_m, -c.M_wdot, c.i_yy_kg_m2 - c.M_qdot],
        ]
    )


def kutta_shape(alpha: float, k: float) -> float:
    """The incidence law of MuJoCo's Kutta lift on an ellipsoid (lift over C_K rho pi (b/c)(a^2 - c^2) |v|^2):
    sin(a) cos(a) sqrt((1 + k t^2) / (1 + k^2 t^2)), t = tan(a), k = (a/c)^2 (derived from MuJoCo's formula)."""
    t2 = math.tan(alpha) ** 2
    return math.sin(alpha) * math.cos(alpha) * math.sqrt((1 + k * t2) / (1 + k * k * t2))


def _fin_law(c: PresteroCoefficients, u: float, w_fin: float, delta: float) -> tuple[float, float]:
    """(X, Z) of the fin by MuJoCo's lift law (see PresteroCoefficients.fin_lift_law)."""
    gamma = math.atan2(w_fin, u)
    v2 = u * u + w_fin * w_fin
    h = 1e-6
    slope0 = (kutta_shape(h, c.fin_k) - kutta_shape(-h, c.fin_k)) / (2 * h)
    lift = -c.Z_uud * v2 * math.cos(c.fin_trim_gamma_rad) * kutta_shape(delta + gamma - c.fin_zero_incidence_rad,
                                                                          c.fin_k) / slope0
    st0 = kutta_shape(c.fin_trim_alpha_rad, c.fin_trim_k)
    lift += c.fin_trim_lift_n_s2_m2 * v2 * kutta_shape(c.fin_trim_alpha_rad + gamma - c.fin_trim_gamma_rad,
                                                      c.fin_trim_k) / st0
    # lift (up, normal to the fin's flow): Z down = -lift cos(gamma), X = lift sin(gamma)
    return lift * math.sin(gamma), -lift * math.cos(gamma)


def forces(c: PresteroCoefficients, u: float, w: float, q: float, theta: float, delta: float, thrust: float):
    """Prestero's X, Z, M (N, N, N m) in the vertical plane."""
    m, W, B = c.mass_kg, c.weight_n, c.buoyancy_n
    st, ct = math.sin(theta), math.cos(theta)
    X = -(W - B) * st + c.X_uu * u * abs(u) + (c.X_wq - m) * w * q + c.X_qq * q * q + thrust
    w_fin = w - c.x_fin_m * q
    z_fin = c.Z_uud * (u * u * delta + u * w_fin)  # the fin's share of Z (Z_uwf = Z_uud, Z_uqf = -x_fin Z_uud)
    x_fin = 0.0
    if c.lift_normal_to_flow and u > 0.0:
        w_body = w - c.x_body_lift_m * q
        z_body = (c.Z_uw - c.Z_uud) * u * w_body
        X -= c.lift_normal_to_flow * z_body * w_body / u
        x_fin = -z_fin * w_fin / u
    dz_fin = 0.0
    if c.fin_lift_law and u > 0.0:
        x_fin, z_law = _fin_law(c, u, w_fin, delta)
        dz_fin = z_law - z_fin  # the law in place of the straight line (which the combined coefficients hold)
    X += x_fin
    Z = ((W - B) * ct + c.Z_ww * w * abs(w) + c.Z_qq * q * abs(q) + c.Z_uw * u * w + (c.Z_uq + m) * u * q
         + m * c.z_g_m * q * q + c.Z_uud * u * u * delta + dz_fin)
    M = (-c.z_g_m * W * st + c.M_ww * w * abs(w) + c.M_qq * q * abs(q) - m * c.z_g_m * w * q + c.M_uq * u * q
         + c.M_uw * u * w + c.M_uud * u * u * delta - c.x_fin_m * dz_fin)
    return X, Z, M


def _world_axis_terms(c: PresteroCoefficients, u: float, w: float, q: float, theta: float):
    """Mass matrix and velocity force of rigid body + added mass on world-fixed axes (see the field)."""
    m, xc = c.mass_kg, c.x_added_mass_m
    a1, a3 = -c.X_udot, -c.Z_wdot
    d = theta - c.added_mass_axes_pitch_rad
    cd, sd = math.cos(d), math.sin(d)
    # K = R diag(a1, a3) R^T with R = [[cd, -sd], [sd, cd]]: slide-frame components -> hull (x fwd, z down)
    kxx, kzz, kxz = a1 * cd * cd + a3 * sd * sd, a1 * sd * sd + a3 * cd * cd, (a1 - a3) * cd * sd
    mzg = m * c.z_g_m
    M = np.array([
        [m + kxx, kxz, mzg - kxz * xc],
        [kxz, m + kzz, -kzz * xc],
        [mzg - kxz * xc, -kzz * xc, c.i_yy_kg_m2 + kzz * xc * xc - c.M_qdot - a3 * xc * xc],
    ])
    ax, az = q * (w - xc * q), -q * u  # the transport part omega x v of the world acceleration of the point x_c
    fx, fz = -(kxx * ax + kxz * az), -(kxz * ax + kzz * az)
    return M, np.array([fx, fz, -xc * fz])


def _solve3(M, b) -> tuple[float, float, float]:
    """x with M x = b for a 3 x 3 M (Cramer's rule in floats: numpy's solve costs more than the model here)."""
    (a, b_, c), (d, e, f), (g, h, i) = M.tolist() if hasattr(M, "tolist") else M
    r0, r1, r2 = (float(v) for v in b)
    ei_fh, fg_di, dh_eg = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * ei_fh + b_ * fg_di + c * dh_eg
    x0 = (r0 * ei_fh + b_ * (f * r2 - r1 * i) + c * (r1 * h - e * r2)) / det
    x1 = (a * (r1 * i - f * r2) + r0 * fg_di + c * (d * r2 - r1 * g)) / det
    x2 = (a * (e * r2 - r1 * h) + b_ * (r1 * g - d * r2) + r0 * dh_eg) / det
    return x0, x1, x2


def rigid_mass_matrix(c: PresteroCoefficients) -> np.ndarray:
    """The hull's own mass matrix in (u, w, q) at the centre of buoyancy (no added mass)."""
    m = c.mass_kg
    return np.array([[m, 0.0, m * c.z_g_m], [0.0, m, 0.0], [m * c.z_g_m, 0.0, c.i_yy_kg_m2]])


def flow_forces(c: PresteroCoefficients, u: float, w: float, q: float, theta: float, delta: float, thrust: float,
                flow, added_mass: np.ndarray | None = None) -> np.ndarray:
    """X, Z, M in a uniform flow, ``flow = (v_x, v_z)`` or ``(v_x, v_z, a_x, a_z)``: the water's velocity (m/s)
    and acceleration (m/s^2) at the vehicle, earth frame (x forward, z down).

    Every hydrodynamic term sees the velocity relative to the water (u - u_c, w - w_c; Prestero's combined
    coefficients with their rigid-body m u q, m w q, m z_g w q put back on the hull's own velocity). Given the
    acceleration, the accelerating water adds the Froude-Krylov force rho V a (a: the acceleration in hull
    components; at the centre of buoyancy, the origin: no moment; rho V = B / g) and the added mass's reaction to
    the water's acceleration seen from the hull, M_A (a + q (-w_c, u_c)) (the time derivative of the flow's hull
    components), with ``added_mass`` M_A (3 x 3, default Prestero's: X_udot, Z_wdot, Z_qdot, M_wdot, M_qdot), so
    X = (rho V - X_udot) a_x, Z = (rho V - Z_wdot) a_z, M = -M_wdot a_z at q = 0. Without it they are left out, as
    MuJoCo's fluid model (no acceleration term) leaves them out."""
    vx, vz = flow[0], flow[1]
    st, ct = math.sin(theta), math.cos(theta)
    uc, wc = ct * vx - st * vz, st * vx + ct * vz  # earth (x, z down) to hull: the transpose of the kinematics
    m = c.mass_kg
    X, Z, M = forces(c, u - uc, w - wc, q, theta, delta, thrust)
    f = np.array([X - m * q * wc, Z + m * q * uc, M - m * c.z_g_m * q * wc])  # rigid-body terms: the hull's velocity
    if len(flow) == 4:
        ax, az = flow[2], flow[3]
        axb, azb = ct * ax - st * az, st * ax + ct * az
        ma = mass_matrix(c) - rigid_mass_matrix(c) if added_mass is None else added_mass
        displaced = c.buoyancy_n / c.gravity_m_s2
        f += displaced * np.array([axb, azb, 0.0]) + ma @ np.array([axb - q * wc, azb + q * uc, 0.0])
    return f


def derivative(c: PresteroCoefficients, state, delta: float, thrust: float, _minv=None, flow=None) -> np.ndarray:
    """Time derivative of ``state = (u, w, q, x, z, theta)`` (z: depth, positive down); ``flow``: the water's
    velocity, or velocity and acceleration, earth frame, as :func:`flow_forces` takes it (None: still water)."""
    u, w, q, _x, _z, theta = state
    if flow is None:
        f = np.array(forces(c, u, w, q, theta, delta, thrust))
    if c.world_axis_added_mass:
        if flow is None:
            M, fv = _world_axis_terms(c, u, w, q, theta)
        elif len(flow) == 2:  # MuJoCo's armature: the world acceleration of the hull's own velocity
            M, fv = _world_axis_terms(c, u, w, q, theta)
            f = flow_forces(c, u, w, q, theta, delta, thrust, flow)
        else:  # the added mass reacts to the acceleration relative to the water: its transport term too
            st, ct = math.sin(theta), math.cos(theta)
            uc, wc = ct * flow[0] - st * flow[1], st * flow[0] + ct * flow[1]
            M, fv = _world_axis_terms(c, u - uc, w - wc, q, theta)
            f = flow_forces(c, u, w, q, theta, delta, thrust, flow, added_mass=M - rigid_mass_matrix(c))
        acc = _solve3(M, f + fv)
    else:
        if flow is not None:
            f = flow_forces(c, u, w, q, theta, delta, thrust, flow)
        minv = np.linalg.inv(mass_matrix(c)) if _minv is None else _minv
        acc = minv @ f
    st, ct = math.sin(theta), math.cos(theta)
    return np.array([acc[0], acc[1], acc[2], u * ct + w * st, -u * st + w * ct, q])


def simulate(c: PresteroCoefficients, state0, delta_seq, thrust: float, dt: float, substeps: int = 1,
             flow=None, t0: float = 0.0) -> np.ndarray:
    """Fixed-step RK4: ``delta_seq[k]`` (rad) held over step k of length ``dt`` (split in ``substeps``).
    ``flow``: None (still water) or a function of time t (s, from ``t0`` at the first step) giving the water's
    (v_x, v_z) or (v_x, v_z, a_x, a_z) as :func:`flow_forces` takes it, evaluated at each RK4 stage.

    Returns the states at the start of every step and after the last, shape (len(delta_seq) + 1, 6).
    """
    minv = np.linalg.inv(mass_matrix(c))
    x = np.asarray(state0, dtype=float).copy()
    out = np.empty((len(delta_seq) + 1, 6))
    out[0] = x
    h = dt / substeps
    t = float(t0)
    still = lambda _t: None  # noqa: E731
    at = still if flow is None else flow
    for k, d in enumerate(delta_seq):
        for _ in range(substeps):
            k1 = derivative(c, x, d, thrust, minv, at(t))
            k2 = derivative(c, x + 0.5 * h * k1, d, thrust, minv, at(t + 0.5 * h))
            k3 = derivative(c, x + 0.5 * h * k2, d, thrust, minv, at(t + 0.5 * h))
            k4 = derivative(c, x + h * k3, d, thrust, minv, at(t + h))
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        out[k + 1] = x
    return out


def trim(c: PresteroCoefficients = PRESTERO, speed: float = 1.5, delta_limit_rad: float = math.pi / 2) -> Trim:
    """Level trim at ``speed`` (m/s): X = Z = M = 0 with q = 0 and w/u = tan(theta) (flight-path angle 0).

    Raises InputError for a speed that is not a positive finite number, or where the plane angle it needs is
    beyond ``delta_limit_rad`` or no trim exists.
    """
    if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0.0):
        raise InputError(f"cruise speed must be a positive number of m/s, got {speed!r}")
    U = float(speed)

    def residual(p):
        theta, delta, thrust = p
        u, w = U * math.cos(theta), U * math.sin(theta)
        return forces(c, u, w, 0.0, theta, delta, thrust)

    guess = (0.0, 0.0, -c.X_uu * U * U)
    sol, info, ier, _msg = optimize.fsolve(residual, guess, full_output=True, xtol=1e-13)
    theta, delta, thrust = (float(v) for v in sol)
    if ier != 1 or max(abs(v) for v in residual(sol)) > 1e-8 or abs(theta) > 0.5:
        raise InputError(f"cruise speed {speed!r} m/s: the vehicle has no level trim there")
    if abs(delta) > delta_limit_rad:
        raise InputError(
            f"cruise speed {speed!r} m/s: level trim needs a stern-plane angle of {math.degrees(delta):.1f} deg, "
            f"beyond the +-{math.degrees(delta_limit_rad):.1f} deg limit (a faster speed is needed)"
        )
    return Trim(U, theta, theta, delta, thrust, U * math.cos(theta), U * math.sin(theta))


def linearise(c: PresteroCoefficients, t: Trim, eps: float = 1e-6,
              extra_force_jacobian: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A, B) at the trim ``t``: x = (u, w, q, theta, depth) as deviations, input delta (rad),
    thrust held at its trim value. Central differences of :func:`derivative` (the depth and x states do not enter
    the dynamics). ``extra_force_jacobian`` (3 x 5: d(X, Z, M)/d(u, w, q, theta, delta)) is added to the force
    derivatives: the terms another model realises differently, put in place of the published ones."""
    x0 = np.array([t.u_m_s, t.w_m_s, 0.0, t.theta_rad, 0.0])
    minv = np.linalg.inv(_world_axis_terms(c, t.u_m_s, t.w_m_s, 0.0, t.theta_rad)[0] if c.world_axis_added_mass
                         else mass_matrix(c))
    extra = np.zeros((3, 5)) if extra_force_jacobian is None else np.asarray(extra_force_jacobian, dtype=float)

    def f(x, d):
        s = derivative(c, (x[0], x[1], x[2], 0.0, x[4], x[3]), d, t.thrust_n)
        dev = np.array([x[0] - x0[0], x[1] - x0[1], x[2] - x0[2], x[3] - x0[3], d - t.delta_rad])
        acc = minv @ (extra @ dev)
        return np.array([s[0] + acc[0], s[1] + acc[1], s[2] + acc[2], s[5], s[4]])

    A = np.empty((5, 5))
    for j in range(5):
        dx = np.zeros(5)
        dx[j] = eps
        A[:, j] = (f(x0 + dx, t.delta_rad) - f(x0 - dx, t.delta_rad)) / (2 * eps)
    B = ((f(x0, t.delta_rad + eps) - f(x0, t.delta_rad - eps)) / (2 * eps)).reshape(5, 1)
    return A, B


def transfer_function(A: np.ndarray, B: np.ndarray, output: str = "pitch") -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator (descending powers of s) from the plane angle to ``'pitch'`` or ``'depth'``."""
    index = {"pitch": 3, "depth": 4}
    if output not in index:
        raise InputError(f"output must be 'pitch' or 'depth', got {output!r}")
    C = np.zeros((1, A.shape[0]))
    C[0, index[output]] = 1.0
    num, den = signal.ss2tf(A, B, C, np.zeros((1, 1)))
    return np.trim_zeros(np.where(np.abs(num[0]) < 1e-12 * np.max(np.abs(num[0])), 0.0, num[0]), "f"), den


def depth_autopilot(delta0: float, target_depth: float):
    """The autopilot the model card's manoeuvres fly (its 5 m depth change, flown alike by this reference and by
    the MuJoCo model in the tests): the depth error (m) to a pitch reference (rad, P of 0.15 rad/m, limited to
    +-0.35 rad, 20 deg), pitch and pitch rate to the plane (PD: 2 and 1.5 s) about the trim plane angle
    ``delta0`` (rad), limited to +-0.43 rad; nose down to dive. ``autopilot(t, y)`` with
    y = (u, w, q, depth, theta, plane), as :func:`simulate`'s states and the tests' MuJoCo runs give them."""
    def autopilot(time, y):
        _u, _w, q, depth, theta, _plane = y
        theta_ref = float(np.clip(-0.15 * (target_depth - depth), -0.35, 0.35))
        return float(np.clip(delta0 + 2.0 * (theta - theta_ref) + 1.5 * q, -0.43, 0.43))
    return autopilot


def pitch_only_tf(c: PresteroCoefficients, speed: float) -> tuple[np.ndarray, np.ndarray]:
    """Pitch alone (w = 0, level, neutral buoyancy): M_uud U^2 / ((I_y - M_qdot) s^2 - M_uq U s + z_g W)."""
    j = c.i_yy_kg_m2 - c.M_qdot
    return np.array([c.M_uud * speed**2 / j]), np.array([1.0, -c.M_uq * speed / j, c.z_g_m * c.weight_n / j])

"""The numpy reference (no MuJoCo): Prestero's equations reproduce the facts file's transfer functions, trim
is an equilibrium, the RK4 integrator agrees with an independent adaptive one, bad speeds are refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, signal

from auvmj.errors import InputError
from auvmj.vehicle import prestero as P

# References from ../shared/notes/physics-facts.md (measured before the project), compared, never copied into code.
FACTS_PITCH_ONLY = ([-1.66], [1.0, 0.36, 0.70])
FACTS_HEAVE = ([-1.596, -2.518], [1.0, 1.278, -1.555, 0.461])


def test_pitch_only_matches_the_facts_file():
    num, den = P.pitch_only_tf(P.PRESTERO, 1.5)
    assert num[0] == pytest.approx(FACTS_PITCH_ONLY[0][0], rel=0.01)
    assert den == pytest.approx(FACTS_PITCH_ONLY[1], rel=0.01)


def test_heave_coupled_model_matches_the_facts_file():
    # neutral and level (the facts' linearisation point): w = 0, delta = 0
    c = P.PRESTERO.with_terms(buoyancy_n=P.PRESTERO.weight_n)
    A, B = P.linearise(c, P.trim(c, 1.5))
    idx = [1, 2, 3]  # (w, q, theta): speed held
    num, den = signal.ss2tf(A[np.ix_(idx, idx)], B[idx], np.array([[0.0, 0.0, 1.0]]), np.zeros((1, 1)))
    num = np.trim_zeros(np.where(abs(num[0]) < 1e-9, 0.0, num[0]), "f")
    assert num == pytest.approx(FACTS_HEAVE[0], rel=0.01)
    assert den == pytest.approx(FACTS_HEAVE[1], rel=0.01)
    assert max(np.roots(den).real) > 0.3  # open-loop unstable: the Munk moment


def test_trim_is_level_equilibrium():
    t = P.trim(P.PRESTERO, 1.5)
    x = (t.u_m_s, t.w_m_s, 0.0, 0.0, 5.0, t.theta_rad)
    dx = P.derivative(P.PRESTERO, x, t.delta_rad, t.thrust_n)
    assert np.max(abs(dx[:3])) < 1e-10 and abs(dx[4]) < 1e-12  # no acceleration, no depth rate
    assert math.hypot(t.u_m_s, t.w_m_s) == pytest.approx(1.5)
    assert t.theta_rad < 0 and t.delta_rad < 0  # slightly buoyant: nose down, trailing edge up


def test_rk4_agrees_with_an_adaptive_integrator():
    t = P.trim(P.PRESTERO, 1.5)
    x0 = np.array([t.u_m_s, t.w_m_s, 0.0, 0.0, 5.0, t.theta_rad])
    dt, n = 0.01, 300
    plane = np.where(np.arange(n) * dt < 1.0, t.delta_rad + 0.1, t.delta_rad - 0.05)
    ours = P.simulate(P.PRESTERO, x0, plane, t.thrust_n, dt)
    def rhs(s, x):
        return P.derivative(P.PRESTERO, x, plane[min(int(s / dt + 1e-9), n - 1)], t.thrust_n)

    sol = integrate.solve_ivp(rhs, (0.0, n * dt), x0, t_eval=np.arange(n + 1) * dt, rtol=1e-10, atol=1e-12, max_step=dt)
    assert np.max(abs(ours - sol.y.T)) < 1e-6


@pytest.mark.parametrize("speed", [0.0, -1.0, float("nan"), float("inf")])
def test_trim_refuses_a_speed_that_is_not_one(speed):
    with pytest.raises(InputError, match="speed"):
        P.trim(P.PRESTERO, speed)


def test_trim_refuses_a_speed_that_needs_more_plane_than_there_is():
    with pytest.raises(InputError, match="stern-plane angle"):
        P.trim(P.PRESTERO, 1.0, delta_limit_rad=math.radians(10))


def _water_frame_run(c, flow, zeta, x0, delta, thrust, dt, n):
    """The same vehicle in the frame that moves with the water (velocity v(t), displacement zeta(t), earth
    frame, z down): no flow there, gravity apparent, g - a(t); every hydrodynamic term on the velocity it
    has. Returns (theta, earth depth) each step. RK4, the derivative written here from forces()."""
    W, B, g = c.weight_n, c.buoyancy_n, c.gravity_m_s2

    def rates(s, t):
        u, w, q, _x, _z, th = s
        _vx, _vz, ax, az = flow(t)
        gx, gz = -ax, g - az
        st, ct = math.sin(th), math.cos(th)
        f = np.array(P.forces(c, u, w, q, th, delta, thrust))
        f -= [-(W - B) * st, (W - B) * ct, -c.z_g_m * W * st]  # statics in g, replaced by statics in g - a
        along, across = ct * gx - st * gz, st * gx + ct * gz  # g - a in hull components
        f += [(W - B) / g * along, (W - B) / g * across, c.z_g_m * W / g * along]
        if c.world_axis_added_mass:
            M, fv = P._world_axis_terms(c, u, w, q, th)
            acc = np.linalg.solve(M, f + fv)
        else:
            acc = np.linalg.solve(P.mass_matrix(c), f)
        return np.array([acc[0], acc[1], acc[2], u * ct + w * st, -u * st + w * ct, q])

    vx, vz, _, _ = flow(0.0)
    st, ct = math.sin(x0[5]), math.cos(x0[5])
    s = np.array(x0, dtype=float) - [ct * vx - st * vz, st * vx + ct * vz, 0, 0, 0, 0]
    out = [(s[5], s[4] + zeta(0.0))]
    for k in range(n):
        t = k * dt
        k1 = rates(s, t)
        k2 = rates(s + 0.5 * dt * k1, t + 0.5 * dt)
        k3 = rates(s + 0.5 * dt * k2, t + 0.5 * dt)
        k4 = rates(s + dt * k3, t + dt)
        s = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append((s[5], s[4] + zeta((k + 1) * dt)))
    return np.array(out)


@pytest.mark.parametrize("world_axes", [False, True])
def test_the_flow_acceleration_terms_are_the_water_frames_gravity(world_axes):
    """flow_forces' acceleration terms are what moving with the water means: in the frame of a uniform flow of
    acceleration a the vehicle sees still water and gravity g - a. Flown both ways (an orbital flow of 0.3 m/s
    at 0.9 rad/s, 3 s), the pitch and earth depth agree to integration round-off; without the acceleration
    terms they do not."""
    c = P.PRESTERO
    if world_axes:  # added mass on axes fixed in space (MuJoCo's armature), as remus100.realised_terms sets it
        c = c.with_terms(world_axis_added_mass=1.0, x_added_mass_m=-0.0544, added_mass_axes_pitch_rad=-0.0456,
                         Z_uq=c.Z_uq + c.Z_wdot, X_wq=0.0)
    t = P.trim(c, 1.5)
    amp, om = 0.3, 0.9

    def flow(s):  # velocity and its time derivative, earth frame, z down
        c_, s_ = math.cos(om * s), math.sin(om * s)
        return (amp * c_, amp * s_, -amp * om * s_, amp * om * c_)

    def zeta(s):  # the water's vertical displacement (down) since t = 0
        return amp / om * (1.0 - math.cos(om * s))

    dt, n = 0.01, 300
    x0 = (t.u_m_s, t.w_m_s, 0.0, 0.0, 5.0, t.theta_rad)
    plane = [t.delta_rad] * n
    inertial = P.simulate(c, x0, plane, t.thrust_n, dt, flow=flow)
    water = _water_frame_run(c, flow, zeta, x0, t.delta_rad, t.thrust_n, dt, n)
    assert np.max(np.abs(inertial[:, 5] - water[:, 0])) < 1e-9
    assert np.max(np.abs(inertial[:, 4] - water[:, 1])) < 1e-9
    velocity_only = P.simulate(c, x0, plane, t.thrust_n, dt, flow=lambda s: flow(s)[:2])
    assert np.max(np.abs(velocity_only[:, 5] - water[:, 0])) > 1e-3  # rad: the terms matter

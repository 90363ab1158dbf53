"""REMUS 100's stern plane and hull against the exact sampled-data loop: the continuous vertical-plane model
(MuJoCo's own forces, differenced in ``mj_forward`` at the trim: no integrator), behind the exact 50 ms servo lag,
the command held over each physics step (python-control's zero-order hold, ``control.c2d``), the Tustin
controller at 100 Hz.

What was measured before the follower was made faster (``auvmj.vehicle.remus100.FOLLOWER_POLES``): the vehicle
*lagged* this loop by 1.25 physics steps at 10-100 rad/s (the hinge follower 1.11 steps behind the servo's output,
the hull's semi-implicit half step and the half step of the plane held over each step cancelling), a lead's
overshoot +0.52 pp and the pitch 0.52 % of the step off, sample by sample. A one-step actuator delay (the paper
vehicle's fix for its lead) moved the lag to 2.3 steps and the sample error to 1.4 % (the overshoot landed within
0.01 pp by coincidence). With the follower's poles at (0.1, 0.01): 0.27 steps of lag (0.12 the follower's), +0.19 pp
and 0.20 %. What is left is not a delay: the integrator's first-order error on the vehicle's own modes (0.1-0.3 %
of gain below 3 rad/s; at a 0.5 ms step the sample error is 0.20 % and the overshoot -0.04 pp) and the plane's
hinge bent by the hull's motion.
"""

from __future__ import annotations

import math

import control
import mujoco
import numpy as np
import pytest

from auvmj.linear.metrics import signal_metrics
from auvmj.sim.episode import run_episode
from auvmj.sim.setup import step_config
from auvmj.vehicle import registry
from auvmj.vehicle import remus100 as R
from auvmj.vehicle.linearise import frequency_response, linearize
from controllers.discrete import DiscreteController

# 0.001 deg: the lead's first command change (60 x the step) stays below the rate limiter's 90 deg/s x 1 ms, so
# the vehicle is linear; the run is taken antisymmetric, (y(+A) - y(-A)) / 2, so the trim's 1e-8 residual cancels.
SMALL_STEP_RAD = math.radians(0.001)
CONTROL_PERIOD_S = 0.01
DURATION_S = 10.0


def _hinge_qpos(m) -> int:
    return int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "stern_plane_hinge")])


@pytest.fixture(scope="module")
def vehicle():
    return registry.remus100_model(1.5, "realistic", R.DEFAULT_SERVO)


@pytest.fixture(scope="module")
def exact(remus, vehicle):
    """The continuous hull (x, z, theta and their rates of the three hull joints; input the plane's angle) behind
    the exact servo lag, sampled at the physics step by python-control's zero-order hold."""
    m = mujoco.MjModel.from_xml_string(vehicle.xml)
    _, d0 = remus.trim_data(m)
    hinge = _hinge_qpos(m)
    d = mujoco.MjData(m)

    def rates(x, delta):  # the continuous vector field MuJoCo's forces define, the plane held at delta
        d.qpos[:], d.qvel[:], d.ctrl[:] = d0.qpos, d0.qvel, d0.ctrl
        d.qpos[:3], d.qvel[:3] = x[:3], x[3:]
        d.qpos[hinge] = delta
        d.act[:] = delta  # the servo's output at the hinge angle: its spring is slack
        mujoco.mj_forward(m, d)
        return np.concatenate([x[3:], d.qacc[:3]])

    x0, delta0, eps = np.concatenate([d0.qpos[:3], d0.qvel[:3]]), float(d0.qpos[hinge]), 1e-6
    a = np.column_stack([(rates(x0 + e, delta0) - rates(x0 - e, delta0)) / (2 * eps) for e in np.eye(6) * eps])
    b = (rates(x0, delta0 + eps) - rates(x0, delta0 - eps)) / (2 * eps)
    tau = vehicle.vehicle.servo.time_constant_s
    ac = np.zeros((7, 7))
    ac[:6, :6], ac[:6, 6], ac[6, 6] = a, b, -1.0 / tau
    bc = np.zeros((7, 1))
    bc[6, 0] = 1.0 / tau
    return m, control.c2d(control.ss(ac, bc, np.eye(7), np.zeros((7, 1))), m.opt.timestep, method="zoh")


def test_command_to_pitch_lags_the_exact_chain_by_a_quarter_step_at_most(exact):
    m, chain = exact
    dt = m.opt.timestep
    omega = np.array([10.0, 30.0, 100.0])
    z = np.exp(1j * omega * dt)
    ref = np.array([np.asarray(chain(zk))[2, 0] for zk in z])
    lin = linearize(m)
    lead_steps = np.angle(frequency_response(m, omega, lin) / ref) / (omega * dt)
    # measured -0.27 (before: -1.25; with the paper vehicle's one-step delay as well: -2.25)
    assert np.all((-0.4 < lead_steps) & (lead_steps < 0.0)), lead_steps
    # the plane alone: the follower's lag, sum(1 / (1 - p)) - 2 steps behind the exact servo lag (0.121)
    a, b = lin
    hinge = _hinge_qpos(m)
    tau = R.DEFAULT_SERVO.time_constant_s
    lag = control.c2d(control.tf([1.0], [tau, 1.0]), dt, method="zoh")
    plane = np.array([np.linalg.solve(zk * np.eye(a.shape[0]) - a, b[:, 0])[hinge] / complex(lag(zk)) for zk in z])
    expected = sum(1.0 / (1.0 - p) for p in R.FOLLOWER_POLES) - 2.0
    assert np.angle(plane) / (omega * dt) == pytest.approx(-expected * np.ones(3), abs=0.01)


def _exact_loop(chain, controller, limit, dt) -> np.ndarray:
    ad, bd = np.asarray(chain.A), np.asarray(chain.B)[:, 0]
    dc = DiscreteController(controller, CONTROL_PERIOD_S, limit=limit)
    x, theta = np.zeros(7), [0.0]
    for _ in range(round(DURATION_S / CONTROL_PERIOD_S)):
        u = dc.step(SMALL_STEP_RAD, x[2], x[5])
        for _ in range(round(CONTROL_PERIOD_S / dt)):
            x = ad @ x + bd * u
            theta.append(x[2])
    return np.array(theta)


def test_closed_loop_step_is_the_exact_sampled_data_loop(exact, vehicle):
    from examples.remus100_controllers import Lead

    m, chain = exact
    dt = m.opt.timestep
    want = _exact_loop(chain, Lead(), vehicle.deflection_limit_rad, dt)
    runs = [run_episode(step_config(Lead(), sign * SMALL_STEP_RAD, duration_s=DURATION_S, mode="realistic"),
                        model=vehicle).signals["theta"] for sign in (1.0, -1.0)]
    got = 0.5 * (runs[0] - runs[1])
    assert got.size == want.size
    t = np.arange(want.size) * dt
    w, g = signal_metrics(t, want, amplitude=SMALL_STEP_RAD), signal_metrics(t, got, amplitude=SMALL_STEP_RAD)
    # measured: overshoot 38.14 against 37.95 % (before: 38.47), settling 5.626 s both, pitch within 0.20 % of
    # the step sample by sample (before: 0.52 %; with a one-step delay: 1.4 %)
    assert g.overshoot_pct == pytest.approx(w.overshoot_pct, abs=0.3), (g, w)
    assert g.settling_time_s == pytest.approx(w.settling_time_s, abs=5e-3)
    assert np.max(np.abs(got - want)) / SMALL_STEP_RAD < 3e-3

"""The realistic vehicle against the exact sampled-data loop: a continuous hull behind the exact 0.05 s
lag, the command held over each control period, the Tustin controller at 100 Hz.

The independent reference is python-control's own zero-order-hold discretisation (``control.c2d``) of
the continuous servo and hull at the physics step: a command held over a control period is held over
each of its physics steps, so sampling it every step is exact. Before the one-step command delay of
the realistic stern plane (``auvmj.vehicle.calibration.REALISTIC_COMMAND_DELAY_STEPS``) the vehicle
led this loop by 0.9975 x omega x dt at every frequency (1 ms: +0.06 deg of phase at PD-I's crossover,
I-PD's overshoot 0.16 pp low); these tests fail on that lead.
"""

import math

import control
import mujoco
import numpy as np
import pytest

from auvmj.linear.metrics import signal_metrics
from auvmj.plant import PAPER_PLANT
from auvmj.sim.episode import run_episode
from auvmj.sim.setup import step_config
from auvmj.vehicle.calibration import build_model
from auvmj.vehicle.linearise import frequency_response, linearize
from controllers import CONTROLLER_IDS, make
from controllers.discrete import DiscreteController

# 0.005 deg: no command change between control steps comes near 90 deg/s x 1 ms, nothing clamps, so
# the vehicle is linear (its rate limit and end stop stay off).
SMALL_STEP_RAD = math.radians(0.005)
CONTROL_PERIOD_S = 0.01  # 100 Hz, realistic mode's rate
DURATION_S = 15.0


@pytest.fixture(scope="module")
def realistic():
    return build_model(mode="realistic")


def _exact_chain(model, dt: float) -> control.StateSpace:
    """Servo lag then hull, states (theta, q, servo output), sampled at ``dt`` with python-control's ZOH."""
    p, tau = PAPER_PLANT, model.vehicle.servo.time_constant_s
    a = [[0.0, 1.0, 0.0], [-p.a0, -p.a1, p.b], [0.0, 0.0, -1.0 / tau]]
    b = [[0.0], [0.0], [1.0 / tau]]
    return control.c2d(control.ss(a, b, np.eye(3), np.zeros((3, 1))), dt, method="zoh")


def _exact_loop_step(cid: str, model, amplitude: float) -> dict:
    dt = model.timestep
    d = _exact_chain(model, dt)
    ad, bd = np.asarray(d.A), np.asarray(d.B)[:, 0]
    n = round(CONTROL_PERIOD_S / dt)
    steps = round(DURATION_S / CONTROL_PERIOD_S)
    dc = DiscreteController(make(cid), CONTROL_PERIOD_S, limit=model.deflection_limit_rad)
    x = np.zeros(3)
    theta, cmd = [0.0], []
    for _ in range(steps):
        u = dc.step(amplitude, x[0], x[1])
        for _ in range(n):
            x = ad @ x + bd * u
            theta.append(x[0])
            cmd.append(u)
    cmd.append(cmd[-1])
    t = np.arange(len(theta)) * dt
    return {"t": t, "theta": np.array(theta), "delta_cmd": np.array(cmd)}


def test_command_to_pitch_response_is_the_exact_held_chain(realistic):
    m = mujoco.MjModel.from_xml_string(realistic.xml)
    dt = m.opt.timestep
    omega = np.array([0.3, 1.0, 3.0, 10.0, 30.0, 100.0])
    exact = _exact_chain(realistic, dt)
    ref = np.array([complex(exact(np.exp(1j * w * dt))[0, 0]) for w in omega])
    ratio = frequency_response(m, omega) / ref
    lead_steps = np.angle(ratio) / (omega * dt)
    # Undelayed the vehicle led by 0.9975 steps; the delay leaves -0.0025 (2.5 us at 1 ms).
    assert np.max(np.abs(lead_steps)) < 0.01, lead_steps
    # and a gain (w dt)^2 / 6 high: 1.7e-3 at 100 rad/s
    assert np.max(np.abs(np.abs(ratio) - 1.0) / (omega * dt) ** 2) < 0.2


def test_the_rate_sensor_reads_half_a_step_late(realistic):
    # What remains, stated: the semi-implicit step's velocity is the mean over the step just taken
    # (theta+ = theta + dt q+), so the pitch-rate sensor is the continuous rate half a step (0.5 ms) ago.
    # Only the I-PD feeds q back (its D term): +0.006 pp on its 47.9 % overshoot.
    m = mujoco.MjModel.from_xml_string(realistic.xml)
    dt = m.opt.timestep
    a, b = linearize(m)
    exact = _exact_chain(realistic, dt)
    for w in (1.0, 10.0, 30.0):
        z = np.exp(1j * w * dt)
        vehicle = np.linalg.solve(z * np.eye(a.shape[0]) - a, b[:, 0])
        ref = np.asarray(exact(z))[:, 0]
        assert np.angle(vehicle[m.nv] / ref[1]) / (w * dt) == pytest.approx(-0.5, abs=0.01)


@pytest.mark.parametrize("cid", CONTROLLER_IDS)
def test_closed_loop_step_is_the_exact_sampled_data_loop(cid, realistic):
    exact = _exact_loop_step(cid, realistic, SMALL_STEP_RAD)
    want = signal_metrics(exact["t"], exact["theta"], amplitude=SMALL_STEP_RAD, u=exact["delta_cmd"])
    ep = run_episode(step_config(make(cid), SMALL_STEP_RAD, duration_s=DURATION_S, mode="realistic"),
                     model=realistic)
    got = ep.metrics
    assert ep.signals["t"].size == exact["t"].size
    # Undelayed: I-PD 47.72 against 47.88 %, the others 0.03-0.1 pp low.
    if want.overshoot_pct > 0.1:
        assert got.overshoot_pct == pytest.approx(want.overshoot_pct, abs=0.01), (got, want)
    assert got.settling_time_s == pytest.approx(want.settling_time_s, abs=2e-3)
    # I-PD feeds back the rate sensor, half a step late (test above): ITAE +4e-4; the others within 1e-5
    # (undelayed: -9.4e-3 for I-PD, -6e-4 to -4.5e-3 for the others)
    assert got.itae == pytest.approx(want.itae, rel=1e-3 if cid == "i_pd" else 1e-4)
    # sample by sample: the pitch within 2e-4 of the step (undelayed: 2e-3 for I-PD)
    err = np.max(np.abs(ep.signals["theta"] - exact["theta"])) / SMALL_STEP_RAD
    assert err < 2e-4, err

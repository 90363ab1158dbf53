"""Sampled controllers: Tustin realisations against the continuous loop, saturation and anti-windup."""

import numpy as np
import pytest
from scipy.linalg import expm

from auvmj.errors import InputError
from auvmj.linear.closed_loop import close_loop
from auvmj.linear.metrics import signal_metrics
from auvmj.plant import PAPER_PLANT
from controllers import CONTROLLER_IDS, make
from controllers.discrete import DiscreteController, tustin_update


def _simulate(dc: DiscreteController, amplitude: float, seconds: float, dt: float, limit=None):
    """The exact ZOH discretisation of the paper's plant in closed loop with ``dc``."""
    p = PAPER_PLANT
    a = np.array([[0.0, 1.0], [-p.a0, -p.a1]])
    b = np.array([[0.0], [p.b]])
    m = expm(np.block([[a, b], [np.zeros((1, 3))]]) * dt)
    ad, bd = m[:2, :2], m[:2, 2]
    n = int(round(seconds / dt))
    x = np.zeros(2)
    theta, delta = np.zeros(n), np.zeros(n)
    for k in range(n):
        theta[k] = x[0]
        delta[k] = dc.step(amplitude, x[0], x[1])
        x = ad @ x + bd * delta[k]
    return np.arange(n) * dt, theta, delta


@pytest.mark.parametrize("cid", CONTROLLER_IDS)
def test_sampled_loop_at_1_khz_reproduces_the_linear_metrics(cid):
    c = make(cid)
    t, theta, delta = _simulate(DiscreteController(c, 1e-3), 1.0, 25.0, 1e-3)
    sampled = signal_metrics(t, theta, amplitude=1.0, u=delta)
    linear = close_loop(PAPER_PLANT, c).metrics()
    assert sampled.overshoot_pct == pytest.approx(linear.overshoot_pct, abs=0.1)
    assert sampled.settling_time_s == pytest.approx(linear.settling_time_s, rel=0.005)
    assert sampled.steady_state_error == pytest.approx(linear.steady_state_error, abs=1e-3)


def test_tustin_integrator_sums_trapezoids():
    # the I-PD without P and D is a pure integrator K_i / s on the error
    dc = DiscreteController(make("i_pd", K_i=2.0, K_pc=0.0, K_d=0.0), 0.01)
    outs = [dc.step(1.0, 0.0, 0.0) for _ in range(5)]
    # bilinear integrator y_k = y_{k-1} + K_i dt (e_k + e_{k-1}) / 2 with the output including D = K_i dt/2
    assert outs == pytest.approx([0.01, 0.03, 0.05, 0.07, 0.09])


def test_saturation_and_anti_windup():
    c = make("i_1st")
    limit = np.deg2rad(25.0)
    amplitude = 0.045  # rad, holdable (< 0.050) but the transient saturates
    _, with_aw, d1 = _simulate(DiscreteController(c, 1e-3, limit=limit), amplitude, 15.0, 1e-3)
    _, without, d2 = _simulate(DiscreteController(c, 1e-3, limit=limit, anti_windup=False), amplitude, 15.0, 1e-3)
    assert np.max(np.abs(d1)) <= limit + 1e-12 and np.max(np.abs(d2)) <= limit + 1e-12
    os_aw = signal_metrics(np.arange(with_aw.size) * 1e-3, with_aw, amplitude=amplitude).overshoot_pct
    os_wu = signal_metrics(np.arange(without.size) * 1e-3, without, amplitude=amplitude).overshoot_pct
    assert os_wu > os_aw + 3.0  # windup overshoots far more (about 7 % against 0 %)


def test_bad_sample_time_and_limit():
    with pytest.raises(InputError, match="sample time"):
        DiscreteController(make("pd"), 0.0)
    with pytest.raises(InputError, match="limit"):
        DiscreteController(make("pd"), 0.01, limit=-1.0)


def test_ideal_pd_runs_with_its_filter():
    dc = DiscreteController(make("pd"), 1e-3)
    assert dc.controller.N == 20.0


# --- the integrator as its own state: what anti-windup holds ------------------------------------

INTEGRAL_IDS = [cid for cid in CONTROLLER_IDS if make(cid).integral]


@pytest.mark.parametrize("cid", INTEGRAL_IDS)
def test_integral_controllers_realise_their_law_with_a_named_integrator(cid):
    import control

    c = make(cid)
    ss = c.state_space()
    assert ss.integrator is not None
    i = ss.integrator
    assert not ss.a[i, :].any() and not ss.a[:, i].any()  # a pure integral of the inputs
    # the realisation is the controller's law: python-control's ss2tf of each input channel
    sys = control.ss(ss.a, ss.b, ss.c, ss.d)
    c_r, c_theta = c.transfer_functions()
    s = 1j * np.array([0.05, 0.7, 3.0, 40.0])  # rad/s, away from the pole at 0
    assert sys(s)[0, 0] == pytest.approx(c_r(s), rel=1e-9)
    q_channel = sys(s)[0, 2] * s  # q = s theta: the rate input's share of the theta channel
    assert sys(s)[0, 1] + q_channel == pytest.approx(-c_theta(s), rel=1e-9)


def test_parallel_form_of_a_user_transfer_function_with_integral_action():
    from controllers.base import unity_feedback_state_space

    num, den = [2.0, 3.0, 5.0], [1.0, 4.0, 6.0, 0.0]  # (2 s^2 + 3 s + 5) / (s (s^2 + 4 s + 6))
    ss = unity_feedback_state_space(num, den)
    assert ss.integrator == 0 and ss.c[0, 0] == pytest.approx(5.0 / 6.0)  # k_I = num(0) / den'(0)
    import control

    s = 1j * np.array([0.1, 1.0, 10.0])
    assert control.ss(ss.a, ss.b, ss.c, ss.d)(s)[0, 0] == pytest.approx(control.tf(num, den)(s), rel=1e-12)
    # a double integrator has no single integrator state: the whole state is held
    assert unity_feedback_state_space([1.0, 1.0], [1.0, 0.0, 0.0]).integrator is None
    assert DiscreteController(make("tf", num=(1.0, 1.0), den=(1.0, 0.0, 0.0)), 0.01).held_states == (0, 1)


def test_a_state_named_integrator_must_be_one():
    from controllers.base import StateSpace

    with pytest.raises(InputError, match="no pure integrator"):
        StateSpace(a=np.array([[-1.0]]), b=np.ones((1, 3)), c=np.ones((1, 1)), d=np.zeros((1, 3)), integrator=0)
    with pytest.raises(InputError, match="state index"):
        StateSpace(a=np.zeros((1, 1)), b=np.ones((1, 3)), c=np.ones((1, 1)), d=np.zeros((1, 3)), integrator=2)


@pytest.mark.parametrize("cid", ["i_1st", "i_2nd"])
def test_anti_windup_holds_the_integrator_and_lets_the_compensator_settle(cid):
    """A holdable step whose transient saturates reaches its reference with anti-windup on.

    Holding a compensator's whole state froze its command at the stop: the I-second-order one then
    stayed on the stop for good, its pitch 15 % off the reference, while without anti-windup it
    reached it. Holding only the integrator, the compensator's poles go on settling."""
    limit = np.deg2rad(25.0)
    amplitude = np.deg2rad(2.7)  # holdable: the largest holdable pitch is 25 deg * 1.70 / 14.8 = 2.87 deg
    dc = DiscreteController(make(cid), 1e-2, limit=limit)
    t, theta, delta = _simulate(dc, amplitude, 15.0, 1e-2)
    assert np.max(np.abs(delta)) == pytest.approx(limit)  # the transient does saturate
    m = signal_metrics(t, theta, amplitude=amplitude, u=delta)
    assert abs(m.steady_state_error) < 1e-3 and np.abs(delta[-100:]).max() < limit - 1e-3
    _, wound, _ = _simulate(DiscreteController(make(cid), 1e-2, limit=limit, anti_windup=False), amplitude, 15.0, 1e-2)
    assert m.overshoot_pct <= signal_metrics(t, wound, amplitude=amplitude).overshoot_pct + 1e-9


def test_the_whole_state_hold_of_the_old_realisation_locks_the_i_2nd_at_its_stop():
    """The failure the parallel form removes, shown on the companion form (the integrator unnamed)."""
    from controllers.base import StateSpace

    class Companion(type(make("i_2nd"))):
        def state_space(self):
            ss = super().state_space()
            from auvmj.plant import companion

            a, b, c, d = companion(*self.error_law())
            return StateSpace(a=a, b=np.hstack([b, -b, 0 * b]), c=c, d=np.array([[d, -d, 0.0]]))

    limit, amplitude = np.deg2rad(25.0), np.deg2rad(2.7)
    dc = DiscreteController(Companion(), 1e-2, limit=limit)
    assert dc.held_states == (0, 1, 2)
    _, theta, delta = _simulate(dc, amplitude, 15.0, 1e-2)
    assert abs(delta[-1]) == pytest.approx(limit) and abs(theta[-1] - amplitude) > 0.05 * amplitude


def test_the_one_tustin_update_gives_the_same_bits_for_plain_floats_and_arrays():
    """tustin_update's two forms, one controller of plain floats (the loop) and N as arrays (the bank),
    stepped side by side from the same inputs: every command, flag and state equal bit for bit."""
    from controllers import resolve

    rng = np.random.default_rng(7)
    dcs = []
    for c in [make(cid) for cid in CONTROLLER_IDS] + [resolve.make("tf", {"num": [2.0, 1.0], "den": [1.0, 3.0, 0.0]})]:
        dcs += [DiscreteController(c, 1e-2, limit=0.02), DiscreteController(c, 1e-2, limit=0.02, anti_windup=False),
                DiscreteController(c, 1e-3)]
    order = max(dc._n for dc in dcs)
    m = np.zeros((1 + order, order + 3, len(dcs)))
    held = np.zeros((order, len(dcs)), dtype=bool)
    for e, dc in enumerate(dcs):  # the bank's padded layout, built here by hand from each one's rows
        k = dc._n
        for i, row in enumerate(dc._m):
            m[i, :k, e], m[i, order:, e] = row[:k], row[k:]
        held[list(dc.held_states), e] = True
    limit = np.array([dc.limit if dc.limit is not None else np.inf for dc in dcs])
    anti_windup = np.array([dc.anti_windup for dc in dcs])
    xs, x = [[0.0] * dc._n for dc in dcs], np.zeros((order, len(dcs)))
    holds = saturations = 0
    for k in range(400):
        r = np.full(len(dcs), 0.03 if k > 5 else 0.0)
        theta, q = rng.normal(0.0, 0.02, len(dcs)), rng.normal(0.0, 0.2, len(dcs))
        u, saturated, x_next = tustin_update(m, x, r, theta, q, limit, anti_windup, held)
        for e, dc in enumerate(dcs):
            ue, se, xe = tustin_update(dc._m, xs[e], float(r[e]), float(theta[e]), float(q[e]), dc.limit,
                                       dc.anti_windup, dc.held_states)
            assert (u[e], bool(saturated[e])) == (ue, se) and x_next[: dc._n, e].tolist() == xe, (k, e)
            assert not x_next[dc._n:, e].any()  # padding stays zero
            holds += se and dc.anti_windup and dc._n > 0 and any(xe[j] == xs[e][j] for j in dc.held_states)
            saturations += se
            xs[e] = xe
        x = x_next
    assert saturations > 100 and holds > 20  # both branches of the law were exercised

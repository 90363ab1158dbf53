"""The sampled-data loop of a vehicle's own linear model: any-order num(s) / den(s) from the stern-plane
angle to the pitch (a :class:`~auvmj.plant.TransferPlant`, e.g. REMUS 100's from the MuJoCo linearisation at
trim), behind the servo's first-order lag, under a zero-order hold, with the controller's Tustin form at its
control rate (linear layer: no MuJoCo).

What :mod:`auvmj.linear.sampled` and :mod:`auvmj.linear.loop` do for the paper's b / (s^2 + a1 s + a0),
generalised: the plant's controllable canonical realisation (:func:`auvmj.plant.companion`), the servo
lag 1/(tau s + 1) ahead of it as one more state, and the exact one-sample map of that continuous system under
a held command, exp([[A, B], [0, 0]] h). The controller sees what the vehicle's sensors give it at a
control instant: the pitch theta = C x and the pitch rate q = C A x + C B s, where s is the plane's angle
(the servo's output, a state with a lag). Without a servo (tau = 0) and a plant of relative degree 1, q
depends on the held command itself (C B != 0): the map then carries the command held over the last
sample as a state, so q at a control instant is the one measured before the new command acts.

Units: rad, rad/s, s.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from auvmj.errors import InputError
from auvmj.linear.metrics import StepMetrics, signal_metrics
from auvmj.plant import TransferPlant, companion


def continuous_plant(plant: TransferPlant, servo_time_constant_s: float = 0.0):
    """(A, B, C_theta, C_q, D_q) of ``plant`` behind a servo lag (> 0: the plane's angle is the last state):
    input the stern-plane command u, outputs theta = C_theta x and q = C_q x + D_q u (rad, rad/s)."""
    a, b, c, d = companion(plant.num, plant.den)
    if d != 0.0:
        raise InputError(f"plant {plant} is not strictly proper: the stern plane would move the pitch at once")
    n = a.shape[0]
    if n == 0:
        raise InputError(f"plant {plant} has no dynamics")
    cq, dq = c @ a, float((c @ b)[0, 0])
    if servo_time_constant_s > 0.0:
        tau = servo_time_constant_s
        aa = np.zeros((n + 1, n + 1))
        aa[:n, :n], aa[:n, n] = a, b[:, 0]
        aa[n, n] = -1.0 / tau
        ba = np.zeros((n + 1, 1))
        ba[n, 0] = 1.0 / tau
        ct = np.concatenate([c[0], [0.0]])
        cqa = np.concatenate([cq[0], [dq]])
        return aa, ba, ct, cqa, 0.0
    return a, b, c[0], cq[0], dq


def sampled_plant(plant: TransferPlant, h: float, servo_time_constant_s: float = 0.0):
    """(A_d, B_d, C_d): the exact one-sample map of ``plant`` behind the servo lag under a command held for
    ``h`` s, and the rows of C_d giving (theta, q) at a sample instant, before the new command acts."""
    if not (math.isfinite(h) and h > 0.0):
        raise InputError(f"sample time must be a positive number of seconds, got {h!r}")
    a, b, ct, cq, dq = continuous_plant(plant, servo_time_constant_s)
    n = a.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n:] = a, b
    m = expm(aug * h)
    ad, bd = m[:n, :n], m[:n, n]
    if dq == 0.0:
        return ad, bd, np.vstack([ct, cq])
    # q depends on the held command: carry it (the last sample's) as one more state
    ad2 = np.zeros((n + 1, n + 1))
    ad2[:n, :n] = ad
    bd2 = np.concatenate([bd, [1.0]])
    cd2 = np.vstack([np.concatenate([ct, [0.0]]), np.concatenate([cq, [dq]])])
    return ad2, bd2, cd2


def theta_q_first(ad: np.ndarray, bd: np.ndarray, cd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A_d, B_d) of the same map in a state basis whose first two states are theta and q (the rows of ``cd``),
    the rest completing it orthogonally: the form :func:`auvmj.linear.loop.loop_transfer` (``discrete_plant``)
    and :func:`auvmj.studies.tuning_physical.loop_response` take."""
    from scipy.linalg import null_space

    t = np.vstack([cd, null_space(cd).T])
    if abs(np.linalg.det(t)) < 1e-12 * np.linalg.norm(t) ** t.shape[0]:
        raise InputError("the pitch and the pitch rate are not independent states of the plant")
    return t @ ad @ np.linalg.inv(t), t @ bd


def loop_transfer(controller, control_period_s: float, plant: TransferPlant, servo_time_constant_s: float = 0.0):
    """L(z) = C_theta P of ``plant`` at sample time ``control_period_s`` (s), broken at the stern-plane command
    (sign and use as :func:`auvmj.linear.loop.loop_transfer`): the Tustin controller's feedback path on the
    plant's (theta, q) under a zero-order hold, behind the servo lag."""
    import control

    from auvmj.linear.loop import feedback_path
    from controllers.discrete import DiscreteController

    ad, bd, cd = sampled_plant(plant, control_period_s, servo_time_constant_s)
    p = control.ss(ad, bd.reshape(-1, 1), cd, np.zeros((2, 1)), control_period_s)
    return feedback_path(DiscreteController(controller, control_period_s)) * p


def simulate_sampled_loop(controller, amplitude_rad: float, plant: TransferPlant, *, duration_s: float,
                          control_period_s: float, sample_s: float, servo_time_constant_s: float = 0.0,
                          limit_rad: float | None = None, anti_windup: bool = True) -> dict[str, np.ndarray]:
    """The step response of the sampled-data loop of ``plant``: ``t``, ``theta``, ``delta_cmd`` at every
    ``sample_s`` (the physics timestep), as :func:`auvmj.linear.sampled.simulate_sampled_loop` for the paper's
    plant: a step of ``amplitude_rad`` at t = 0, the controller (Tustin, clamp at ``limit_rad``, anti-windup)
    every ``control_period_s`` (a whole number of samples), its command held, the servo lag, the plant."""
    from controllers.discrete import DiscreteController

    n = round(control_period_s / sample_s)
    if n < 1 or abs(n * sample_s - control_period_s) > 1e-9 * control_period_s:
        raise InputError(f"control period {control_period_s:g} s is not a whole number of samples of {sample_s:g} s")
    steps = max(1, math.ceil(duration_s / control_period_s - 1e-9))
    ad, bd, cd = sampled_plant(plant, sample_s, servo_time_constant_s)
    dc = DiscreteController(controller, control_period_s, limit=limit_rad, anti_windup=anti_windup)
    theta = np.empty(steps * n + 1)
    cmd = np.empty(steps * n + 1)
    z = np.zeros(ad.shape[0])
    theta[0] = 0.0
    j = 1
    for k in range(steps):
        th, q = cd @ z
        u = dc.step(amplitude_rad, float(th), float(q))
        cmd[k * n:(k + 1) * n] = u
        for _ in range(n):
            z = ad @ z + bd * u
            theta[j] = cd[0] @ z
            j += 1
    cmd[-1] = cmd[-2]
    return {"t": np.arange(steps * n + 1) * sample_s, "theta": theta, "delta_cmd": cmd}


def predicted_metrics(controller, amplitude_rad: float, plant: TransferPlant, **kwargs) -> StepMetrics:
    """:func:`signal_metrics` of :func:`simulate_sampled_loop` (the same keywords)."""
    sig = simulate_sampled_loop(controller, amplitude_rad, plant, **kwargs)
    return signal_metrics(sig["t"], sig["theta"], amplitude=amplitude_rad, u=sig["delta_cmd"])

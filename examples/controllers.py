"""Two controllers of your own for auvmj: a linear lead-lag with integral action, and a Python law.

Run and check them (from the repository root; examples/README.md explains each line)::

    auvmj run --controller examples/controllers.py:LeadLagI
    auvmj fidelity --controller examples/controllers.py:LeadLagI --mode ideal --no-logs
    auvmj margins --controller examples/controllers.py:LeadLagI
    auvmj tune --controller examples/controllers.py:LeadLagI --max-deflection 0.35 --amplitude 0.017453
    auvmj run --controller examples/controllers.py:ScheduledPI --mode realistic
    auvmj campaign examples/campaign.toml --out /tmp/auvmj-example

A linear controller is a frozen dataclass whose fields are its gains (their defaults are the design)
and whose law is C(s) on the error (``UnityFeedbackController.error_law``) or, for a two-degree-of-
freedom law, ``two_dof`` and ``state_space`` on (r, theta, q) (see ``controllers/base.py``). auvmj
discretises it (Tustin), clips it to the stern-plane limit with conditional-integration anti-windup,
and runs it everywhere a built-in controller runs, on both engines. A Python law
(``controllers.PythonController``) is any code from observations to a command; it runs in the
dm_control loop, one episode at a time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers import Observation, PythonController, UnityFeedbackController


@dataclass(frozen=True)
class LeadLagI(UnityFeedbackController):
    """C(s) = K (1 + 1 / (T_i s)) (T s + 1) / (alpha T s + 1) on the error e = r - theta.

    Designed for the paper's plant G(s) = -1.70 / (s^2 + 10.6 s + 14.8), poles -1.655 and -8.945
    rad/s: the integral zero 1 / T_i cancels the slow pole (T_i = 1 / 1.655 s), the lead zero 1 / T
    the fast one (T = 1 / 8.945 s), and the lead pole sits at 1 / (alpha T); K < 0 because b < 0.
    python-control gives this loop about 83 deg of phase margin and a 1.8 s settling time (2 %).
    """

    title = "Lead-lag with integral action"
    source = "examples/controllers.py (pole cancellation, as the paper's second-generation designs)"
    # the gains `auvmj tune` may choose, and their search ranges; T_i and T stay at the cancellation
    tunable = {"K": (-100.0, -0.1), "alpha": (0.05, 1.0)}

    K: float = -10.0  # rad/rad, the high-frequency gain is K / alpha
    T_i: float = 1.0 / 1.655  # s
    T: float = 1.0 / 8.945  # s
    alpha: float = 0.6

    def error_law(self) -> tuple[np.ndarray, np.ndarray]:
        num = self.K * np.polymul([self.T_i, 1.0], [self.T, 1.0])
        den = np.polymul([self.T_i, 0.0], [self.alpha * self.T, 1.0])
        return num, den


@dataclass
class ScheduledPI(PythonController):
    """A PI on the pitch error whose proportional gain grows with the error (gain scheduling), with
    back-calculation anti-windup against the stern-plane limit.

    u = K_p(|e|) e + K_i I,   K_p(|e|) = K_p0 (1 + boost min(|e| / e_big, 1)),
    I integrated by the trapezoidal rule over the control period; when u is clipped, the integral
    is pulled back by (u_clipped - u) / (K_i T_t) per second. With ``boost = 0`` and no clipping it is
    the PD-I of the paper as it realises (K_d K_i e + K_pc K_i (integral of e), eq. 3 and 7),
    discretised as auvmj discretises the linear controllers (Tustin), so it runs the same response.
    """

    title = "Gain-scheduled PI (Python law)"
    K_p0: float = -11.767936  # rad/rad: the PD-I's K_d K_i
    K_i: float = -19.468870  # rad/(rad s): the PD-I's K_pc K_i
    boost: float = 0.0  # extra proportional gain at large errors (fraction of K_p0)
    e_big: float = math.radians(2.0)  # rad: the error at which the boost is full
    T_t: float = 0.1  # s: anti-windup tracking time

    def reset(self) -> None:
        self.integral = 0.0  # rad s
        self.last_error = 0.0  # rad: the error before the run (the controller starts from rest)

    def step(self, obs: Observation) -> float:
        e = obs.reference - obs.pitch
        self.integral += 0.5 * self.period_s * (e + self.last_error)
        self.last_error = e
        k_p = self.K_p0 * (1.0 + self.boost * min(abs(e) / self.e_big, 1.0))
        u = k_p * e + self.K_i * self.integral
        clipped = min(max(u, -self.limit_rad), self.limit_rad)
        if clipped != u:  # back-calculation: unwind the integral towards the command the plane can give
            self.integral += self.period_s * (clipped - u) / (self.K_i * self.T_t)
        return u

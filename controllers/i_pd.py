"""I-PD controller (Hassaan 2025, section IV, Fig. 4).

Integral action on the error, proportional and derivative action on the measured pitch and pitch rate:

    delta_cmd = K_i * integral(r - theta) - K_pc theta - K_d q,     q = d theta / dt

so the reference enters only through the integrator (no proportional or derivative kick on a step).
Gains from eq. 8. Note that eq. 8's K_pc = 0.8222 does not satisfy the paper's own eq. 5
(K_pc = 1.6544 K_d = 0.8272); the default keeps the printed value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.base import Controller, StateSpace, TwoDof


@dataclass(frozen=True)
class IPD(Controller):
    id = "i_pd"
    title = "I-PD controller"
    source = "Hassaan (2025) Fig. 4 (structure), eq. 8 (gains)"

    K_i: float = -20.00  # 1/s, eq. 8
    K_pc: float = 0.8222  # rad/rad, eq. 8
    K_d: float = 0.500  # s, eq. 8

    def two_dof(self) -> TwoDof:
        return TwoDof(
            nr=np.array([self.K_i]),
            ny=np.array([self.K_d, self.K_pc, self.K_i]),
            d=np.array([1.0, 0.0]),
        )

    def state_space(self) -> StateSpace:
        return StateSpace(
            a=np.zeros((1, 1)),
            b=np.array([[self.K_i, -self.K_i, 0.0]]),
            c=np.ones((1, 1)),
            d=np.array([[0.0, -self.K_pc, -self.K_d]]),
            integrator=0,
        )

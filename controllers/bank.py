"""N sampled controllers as one set of padded arrays, stepped by one vectorised numpy update.

Each controller is the :class:`~controllers.discrete.DiscreteController` of its own structure and
gains (the same Tustin matrices, limit and anti-windup flag, taken from it, not recomputed), padded
with zeros to the largest order in the bank, so PD-I, I-PD, I-1st, I-2nd and PD run side by side in
one update. The arithmetic is the per-sample controller's, operation for operation: the output
``C x + D w`` and the next state ``A x + B w`` are summed in the same order (a padded term adds
``0.0 * 0.0``, which changes no sum), the output is clipped to the limit, and the conditional-
integration anti-windup holds the state exactly where ``DiscreteController.step`` would. So the
bank's commands equal the per-sample controller's bit for bit (``tests/test_batch.py``).

Inputs per sample are arrays of N: reference r (rad), measured pitch theta (rad), pitch rate q
(rad/s); the output is the N held stern-plane commands (rad). Controllers see observations only.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controllers.discrete import DiscreteController


class DiscreteControllerBank:
    """``step(r, theta, q)`` for N controllers at once; ``saturated`` says which were clipped."""

    def __init__(self, controllers: Sequence[DiscreteController]) -> None:
        n = len(controllers)
        order = max((c._n for c in controllers), default=0)
        self.size, self.order = n, order
        self._a = np.zeros((order, order, n))  # [row i, column j, episode]: last axis contiguous per term
        self._b = np.zeros((order, 3, n))
        self._c = np.zeros((order, n))
        self._d = np.zeros((3, n))
        self._limit = np.full(n, np.inf)
        self._anti_windup = np.zeros(n, dtype=bool)
        for e, dc in enumerate(controllers):
            k = dc._n
            if k:
                self._a[:k, :k, e] = np.array(dc._ad)
                self._b[:k, :, e] = np.array(dc._bd)
                self._c[:k, e] = dc._cd
            self._d[:, e] = dc._dd
            if dc.limit is not None:
                self._limit[e] = dc.limit
            self._anti_windup[e] = dc.anti_windup
        self.controllers = list(controllers)
        self.reset()

    def reset(self) -> None:
        """Zero every controller's state."""
        self._x = np.zeros((self.order, self.size))
        self.saturated = np.zeros(self.size, dtype=bool)

    def select(self, keep: np.ndarray) -> None:
        """Keep only the controllers where the boolean array ``keep`` is true, states and all."""
        self._a, self._b, self._c, self._d = self._a[..., keep], self._b[..., keep], self._c[:, keep], self._d[:, keep]
        self._limit, self._anti_windup = self._limit[keep], self._anti_windup[keep]
        self._x, self.saturated = self._x[:, keep], self.saturated[keep]
        self.controllers = [c for c, k in zip(self.controllers, keep) if k]
        self.size = len(self.controllers)

    @property
    def state(self) -> np.ndarray:
        """Controller states, (order, N); rows beyond an episode's own order stay zero."""
        return self._x

    def _output(self, x: np.ndarray, r: np.ndarray, theta: np.ndarray, q: np.ndarray) -> np.ndarray:
        acc = np.zeros(self.size)
        for j in range(self.order):  # sum(c * x) from 0, term by term, as DiscreteController._output
            acc += self._c[j] * x[j]
        d = self._d
        return acc + d[0] * r + d[1] * theta + d[2] * q

    def step(self, r: np.ndarray, theta: np.ndarray, q: np.ndarray) -> np.ndarray:
        x = self._x
        u_free = self._output(x, r, theta, q)
        lim = self._limit
        u = np.where(u_free > lim, lim, np.where(u_free < -lim, -lim, u_free))
        saturated = u != u_free
        self.saturated = saturated
        if self.order:
            x_next = np.empty_like(x)
            for i in range(self.order):
                acc = np.zeros(self.size)
                for j in range(self.order):
                    acc += self._a[i, j] * x[j]
                b = self._b[i]
                x_next[i] = acc + b[0] * r + b[1] * theta + b[2] * q
            hold = saturated & self._anti_windup
            if hold.any():
                beyond = u_free - u  # > 0: above the upper stop
                hold &= (self._output(x_next, r, theta, q) - u_free) * beyond > 0.0
                x_next[:, hold] = x[:, hold]  # the update would wind the state further into saturation
            self._x = x_next
        return u


"""N sampled controllers as one set of padded arrays, stepped by one vectorised numpy update.

Each controller is the :class:`~controllers.discrete.DiscreteController` of its own structure and
gains (the same Tustin matrices, limit and anti-windup flag, taken from it, not recomputed), padded
with zeros to the largest order in the bank, so PD-I, I-PD, I-1st, I-2nd and PD run side by side in
one update: the one Tustin update, :func:`controllers.discrete.tustin_update`, in its form for arrays
of N, whose form for plain floats is ``DiscreteController.step``; the two are the same operations in
the same order, so the bank's commands equal the per-sample controller's bit for bit
(``tests/controllers/test_discrete.py``, ``tests/sim/test_batch.py``).

Inputs per sample are arrays of N: reference r (rad), measured pitch theta (rad), pitch rate q
(rad/s); the output is the N held stern-plane commands (rad). Controllers see observations only.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controllers.discrete import DiscreteController, tustin_update


class DiscreteControllerBank:
    """``step(r, theta, q)`` for N controllers at once; ``saturated`` says which were clipped.

    Layout: one coefficient array ``M`` of shape (1 + order, order + 3, N): row 0 holds each
    controller's output coefficients [C, D], rows 1.. its state update [A, B], against the stacked
    inputs ``W = [x; r; theta; q]``. One multiply and one sum over the middle axis then give the
    free output and the next state of every controller together; numpy sums a non-innermost axis
    term by term in order, which is DiscreteController's order (checked bit for bit in the tests).
    """

    def __init__(self, controllers: Sequence[DiscreteController]) -> None:
        n = len(controllers)
        order = max((c._n for c in controllers), default=0)
        self.size, self.order = n, order
        m = np.zeros((1 + order, order + 3, n))
        self._limit = np.full(n, np.inf)
        self._anti_windup = np.zeros(n, dtype=bool)
        self._held = np.zeros((order, n), dtype=bool)  # the states anti-windup holds, per controller
        for e, dc in enumerate(controllers):  # each one's kernel rows [C, D] and [A, B], padded to the order
            k = dc._n
            rows = np.array(dc._m)
            m[:1 + k, :k, e] = rows[:, :k]
            m[:1 + k, order:, e] = rows[:, k:]
            if dc.limit is not None:
                self._limit[e] = dc.limit
            self._anti_windup[e] = dc.anti_windup
            self._held[list(dc.held_states), e] = True
        self._m = m
        self.controllers = list(controllers)
        self.reset()

    def reset(self) -> None:
        """Zero every controller's state."""
        self._x = np.zeros((self.order, self.size))
        self.saturated = np.zeros(self.size, dtype=bool)
        self._w = np.empty((self.order + 3, self.size))
        self._product = np.empty_like(self._m)

    def select(self, keep: np.ndarray) -> None:
        """Keep only the controllers where the boolean array ``keep`` is true, states and all."""
        x, saturated = self._x[:, keep], self.saturated[keep]
        self._m, self._limit, self._anti_windup = self._m[..., keep], self._limit[keep], self._anti_windup[keep]
        self._held = self._held[:, keep]
        self.controllers = [c for c, k in zip(self.controllers, keep) if k]
        self.size = len(self.controllers)
        self.reset()
        self._x, self.saturated = x, saturated

    @property
    def state(self) -> np.ndarray:
        """Controller states, (order, N); rows beyond an episode's own order stay zero."""
        return self._x

    def step(self, r: np.ndarray, theta: np.ndarray, q: np.ndarray) -> np.ndarray:
        u, self.saturated, self._x = tustin_update(self._m, self._x, r, theta, q, self._limit, self._anti_windup,
                                                   self._held, (self._w, self._product))
        return u

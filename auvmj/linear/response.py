"""Exact step responses of LTI systems on a uniform time grid, fast enough to sit inside an optimiser.

For x' = A x + B u, y = C x + D u and a unit step u, the samples x_k = x(k dt) obey the exact
recursion z_{k+1} = M z_k with z = [x; 1] and M = expm([[A, B], [0, 0]] dt) (zero-order hold is exact
for a step). The whole trajectory is built by doubling: the states at k = 0..2^j-1 times M^(2^j) give
those at 2^j..2^(j+1)-1, so a response of n samples costs one small expm and log2(n) matrix products,
instead of the n-step loop of an ODE solver. Repeated poles (a critically damped loop) need no
special case, unlike a modal (eigenvector) solution.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from auvmj.plant import companion


def step_samples(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray | float, dt: float, n: int) -> np.ndarray:
    """Unit-step response samples y(k dt), k = 0..n-1, from zero initial state.

    ``c`` may have several rows (several outputs of the same system); the result is (rows, n), or (n,)
    for a single row.
    """
    c = np.atleast_2d(np.asarray(c, dtype=float))
    d = np.atleast_1d(np.asarray(d, dtype=float)).reshape(-1)
    nx = a.shape[0]
    if nx == 0:
        out = np.repeat(d.reshape(-1, 1), n, axis=1)
        return out[0] if out.shape[0] == 1 else out
    aug = np.zeros((nx + 1, nx + 1))
    aug[:nx, :nx] = a
    aug[:nx, nx:] = b
    step = expm(aug * dt)
    z = np.zeros((nx + 1, n))
    z[nx, 0] = 1.0
    filled = 1
    power = step
    while filled < n:
        take = min(filled, n - filled)
        z[:, filled : filled + take] = power @ z[:, :take]
        filled += take
        if filled < n:
            power = power @ power
    y = c @ z[:nx, :] + d.reshape(-1, 1)
    return y[0] if y.shape[0] == 1 else y


def tf_step(num: np.ndarray, den: np.ndarray, dt: float, n: int) -> np.ndarray:
    """Unit-step response samples of num/den at t = k dt, k = 0..n-1."""
    a, b, c, d = companion(num, den)
    return step_samples(a, b, c, d, dt, n)

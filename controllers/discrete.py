"""Controllers in a sampled loop: the state-space realisation discretised, with output saturation and
anti-windup.

Discretisation: Tustin (bilinear) for every controller, the standard choice for emulating a
continuous controller (it maps the stable half-plane onto the unit disc and keeps the integrator an
exact summation of trapezoids). The loop samples (r, theta, q) at t_k, outputs delta_cmd(t_k) and
holds it until t_k+1 (zero-order hold).

Anti-windup (integral controllers only): conditional integration. While the command is saturated,
the integrator's update is skipped whenever it would drive the unsaturated command further beyond
the limit, so the integral does not charge up while the stern plane is against its stop; the
controller's other states (a compensator's own poles, a derivative filter) go on. The integrator is
the state the realisation names (``StateSpace.integrator``: the parallel form k_I / s + R(s) of
every built-in integral controller); a realisation that names none has its whole state held. It can
be switched off to show what windup does.
"""

from __future__ import annotations

import math

import numpy as np

from auvmj.errors import InputError
from controllers.base import Controller

DISCRETISATION = "tustin"


def tustin(a, b, c, d, dt: float):
    """The Tustin (bilinear) discretisation of the state space (a, b, c, d) at sample time ``dt`` (s).

    With M = I - A dt/2: Ad = M^-1 (I + A dt/2), Bd = M^-1 B dt, Cd = C M^-1, Dd = D + C Bd / 2: the
    generalised bilinear transform at alpha = 1/2, as ``scipy.signal.cont2discrete(..., "bilinear")``
    computes it (Zhang, Shi and Chen, "On the generalized bilinear transformation", 2007), term for
    term; the tests compare the two. Written here with numpy's solver because importing
    ``scipy.signal`` costs about 0.5 s, which every ``auvmj run`` paid before its first physics step.
    """
    a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (a, b, c, d))
    eye = np.eye(a.shape[0])
    m = eye - 0.5 * dt * a
    ad = np.linalg.solve(m, eye + 0.5 * dt * a)
    bd = np.linalg.solve(m, dt * b)
    cd = np.linalg.solve(m.T, c.T).T
    dd = d + 0.5 * (c @ bd)
    return ad, bd, cd, dd


def tustin_update(m, x, r, theta, q, limit, anti_windup, held, work=None):
    """One sample of the sampled law, the one Tustin update: ``(u, saturated, x_next)``.

    ``m`` holds the coefficients against the stacked inputs ``[x; r; theta; q]``: row 0 the output's
    ``[C, D]``, rows 1.. each state's ``[A, B]``. The free output ``u_free = C x + D w`` and the next state
    ``A x + B w`` are summed term by term in that order; ``u`` is ``u_free`` clipped to +-``limit``
    (``saturated``: it was); with ``anti_windup``, while saturated, the ``held`` states (the integrator,
    or the whole state) keep their value when their share of the next output, ``sum_j C[j] (x_next[j] -
    x[j])``, would push the command further past the limit (conditional integration).

    Two forms of the same operations in the same order, so they give the same bits
    (``tests/controllers/test_discrete.py``):

    - one controller (the loop): ``m`` nested lists (1 + order rows of order + 3 floats), ``x`` a list,
      ``r``, ``theta``, ``q`` floats, ``limit`` a float or None, ``anti_windup`` a bool, ``held`` the
      held states' indices; plain Python floats, which for these 0- to 3-state laws beat numpy's
      per-call overhead by a wide margin in a per-sample loop;
    - N controllers (the bank): ``m`` an array (1 + order, order + 3, N), zero-padded to the largest
      order (a padded term adds 0.0 * 0.0, which changes no sum), ``x`` (order, N), ``r``, ``theta``,
      ``q``, ``limit`` (inf: none) and ``anti_windup`` arrays of N, ``held`` a boolean (order, N);
      ``work``: optional buffers (the stacked inputs, (order + 3, N), and the products, m's shape).
      numpy sums a non-innermost axis term by term in order, the loop's order.
    """
    o = len(x)
    if isinstance(m, list):  # one controller, plain floats
        out = m[0]
        u_free = sum(c * xi for c, xi in zip(out, x)) + out[o] * r + out[o + 1] * theta + out[o + 2] * q
        u = u_free
        if limit is not None:
            u = limit if u_free > limit else (-limit if u_free < -limit else u_free)
        saturated = bool(u != u_free)
        if not o:
            return u, saturated, x
        x_next = [sum(a * xi for a, xi in zip(row, x)) + row[o] * r + row[o + 1] * theta + row[o + 2] * q
                  for row in m[1:]]
        if saturated and anti_windup:
            beyond = u_free - u  # > 0: above the upper stop
            pushed = sum(out[j] * (x_next[j] - x[j]) for j in held)  # the held states' share of the next output
            if pushed * beyond > 0.0:  # the update would wind the integrator further into saturation
                for j in held:
                    x_next[j] = x[j]
        return u, saturated, x_next
    # N controllers, arrays
    w, product = work if work is not None else (np.empty((o + 3, m.shape[-1])), np.empty_like(m))
    w[:o] = x
    w[o], w[o + 1], w[o + 2] = r, theta, q
    y = np.multiply(m, w, out=product).sum(axis=1)
    u_free, x_next = y[0], y[1:]
    u = np.where(u_free > limit, limit, np.where(u_free < -limit, -limit, u_free))
    saturated = u != u_free
    if not o:
        return u, saturated, x
    hold = saturated & anti_windup
    if hold.any():
        beyond = u_free - u  # > 0: above the upper stop
        # the held states' share of the next output, summed over the states in order (a state not held adds 0.0)
        pushed = np.multiply(m[0, :o], np.where(held, x_next - x, 0.0)).sum(axis=0)
        hold &= pushed * beyond > 0.0  # the update would wind the integrator further into saturation
        restore = held & hold
        x_next[restore] = x[restore]
    return u, saturated, x_next


def _finite(matrices) -> bool:
    return all(np.all(np.isfinite(np.asarray(m, dtype=float))) for m in matrices)


def _overflow_message(controller: Controller, dt: float) -> str:
    """Name the gain that cannot be right: the one of largest magnitude."""
    def size(v) -> float:  # a gain, or the largest coefficient of a polynomial (tf)
        return max(map(abs, v)) if isinstance(v, (list, tuple)) else abs(v)

    params = {k: v for k, v in controller.params().items() if v is not None}
    if not params:
        return f"{controller.describe()} sampled every {dt:g} s has state-space matrices that overflow float64"
    name = max(params, key=lambda k: size(params[k]))
    shown = f"{params[name]:g}" if not isinstance(params[name], (list, tuple)) else repr(list(params[name]))
    return (
        f"{controller.id}.{name} = {shown}: {controller.describe()} sampled every {dt:g} s has "
        "state-space matrices that overflow float64 (not finite); use gains of a physical size"
    )


class DiscreteController:
    """One controller running at a fixed sample time ``dt`` (s).

    ``step(r, theta, q)`` takes the reference (rad), the measured pitch (rad) and pitch rate (rad/s)
    and returns the stern-plane command (rad), clipped to +-``limit`` when a limit is given.
    """

    def __init__(
        self,
        controller: Controller,
        dt: float,
        *,
        limit: float | None = None,
        anti_windup: bool = True,
    ) -> None:
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise InputError(f"controller sample time must be a positive number of seconds, got {dt!r}")
        if limit is not None and not (math.isfinite(limit) and limit > 0.0):
            raise InputError(f"stern-plane limit must be a positive angle in rad, got {limit!r}")
        self.controller = controller.realisable()
        self.dt = float(dt)
        self.limit = None if limit is None else float(limit)
        self.anti_windup = bool(anti_windup and self.controller.integral)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # overflow is refused below
            ss = self.controller.state_space()
            matrices = (ss.a, ss.b, ss.c, ss.d)
            if ss.order and _finite(matrices):
                ad, bd, cd, dd = tustin(*matrices, self.dt)
            else:
                ad, bd, cd, dd = matrices
        if not _finite((ad, bd, cd, dd)):
            raise InputError(_overflow_message(self.controller, self.dt))
        # Plain Python floats: for the 1- to 3-state controllers here a list comprehension beats
        # numpy's per-call overhead by a wide margin in a per-sample loop.
        self._ad = [list(map(float, row)) for row in np.atleast_2d(ad)]
        self._bd = [list(map(float, row)) for row in np.atleast_2d(bd)] if ss.order else []
        self._cd = list(map(float, np.atleast_2d(cd)[0])) if ss.order else []
        self._dd = list(map(float, np.atleast_2d(dd)[0]))
        self._n = ss.order
        # the kernel's layout (tustin_update): [C, D], then each state's [A, B]
        self._m = [self._cd + self._dd] + [a + b for a, b in zip(self._ad, self._bd)]
        # The states anti-windup holds: the integrator alone, or the whole state when none is named.
        # Tustin keeps a decoupled integrator decoupled (Ad's row and column for it are the identity's).
        self.held_states = (ss.integrator,) if ss.integrator is not None else tuple(range(ss.order))
        self.reset()

    def reset(self) -> None:
        self._x = [0.0] * self._n
        self.saturated = False

    @property
    def state(self) -> tuple[float, ...]:
        return tuple(self._x)

    def step(self, r: float, theta: float, q: float) -> float:
        u, self.saturated, self._x = tustin_update(self._m, self._x, r, theta, q, self.limit, self.anti_windup,
                                                   self.held_states)
        return u

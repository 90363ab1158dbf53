"""What every controller is: a two-degree-of-freedom linear law on the reference and the measurements.

Every controller here computes the stern-plane command

    delta_cmd = C_r(s) r - C_theta(s) theta            (the linear-analysis form)

written over one denominator as u = (N_r r - N_theta theta) / D. A unity-feedback controller C(s)
has C_r = C_theta = C; the I-PD has C_r = K_i / s and C_theta = K_i / s + K_pc + K_d s, its
derivative acting on the measured pitch rate q = s theta rather than on the error. For a sampled loop
each controller also has a proper state-space realisation with inputs (r, theta, q) and output
delta_cmd; the pitch rate q is an input so that derivative action on the measurement needs no
numerical differentiation.

Controllers see only these signals, never the physics.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from auvmj.errors import InputError
from auvmj.plant import require_finite


@dataclass(frozen=True)
class TwoDof:
    """u = (nr r - ny theta) / d, polynomials highest power first."""

    nr: np.ndarray
    ny: np.ndarray
    d: np.ndarray


@dataclass(frozen=True)
class StateSpace:
    """x' = A x + B [r, theta, q]; delta_cmd = C x + D [r, theta, q] (continuous time).

    ``integrator``: the index of the state that is the controller's integrator, a pure integral of
    its inputs (its row and column of A are zero), or None. Anti-windup holds that state alone while
    the command is saturated (:mod:`controllers.discrete`); the rest of the controller's dynamics go
    on. A realisation of an integral controller that names no integrator has its whole state held.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    integrator: int | None = None

    def __post_init__(self) -> None:
        i = self.integrator
        if i is None:
            return
        n = self.order
        if not (isinstance(i, int) and 0 <= i < n):
            raise InputError(f"StateSpace.integrator must be a state index in 0..{n - 1}, got {i!r}")
        a = np.asarray(self.a)
        if np.any(a[i, :] != 0.0) or np.any(a[:, i] != 0.0):
            raise InputError(f"StateSpace.integrator = {i}: that state is no pure integrator (row and column "
                             f"{i} of A must be zero, got row {a[i, :].tolist()}, column {a[:, i].tolist()})")

    @property
    def order(self) -> int:
        return self.a.shape[0]


INPUTS = ("r", "theta", "q")


def unity_feedback_state_space(num, den) -> StateSpace:
    """State space of u = C(s) (r - theta) for a proper C = num/den.

    With a simple pole at s = 0 (integral action), the parallel form C(s) = k_I / s + R(s): state 0
    is the integrator x_I' = e with output weight k_I = num(0) / den'(0), den = den' s, and R =
    (num - k_I den') / (s den') (exact: its numerator vanishes at s = 0) in controllable canonical
    form on states 1... Anti-windup then holds the integral of the error alone, not the compensator's
    own dynamics (holding a whole companion-form state froze an I-second-order compensator's command
    at the stop). Otherwise the controllable canonical form of C.
    """
    from auvmj.plant import companion

    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if den.size >= 2 and den[-1] == 0.0 and den[-2] != 0.0 and num.size and num.size <= den.size:
        den_rest = den[:-1]  # den = den_rest * s
        k_i = float(num[-1] / den_rest[-1])
        remainder = np.concatenate([np.zeros(den.size - num.size), num]) - k_i * np.concatenate([[0.0], den_rest])
        ar, br, cr, dr = companion(remainder[:-1], den_rest)  # remainder[-1] = num(0) - k_I den'(0) = 0: / s
        n = 1 + ar.shape[0]
        a = np.zeros((n, n))
        a[1:, 1:] = ar
        b1 = np.zeros((n, 1))
        b1[0, 0] = 1.0
        b1[1:, :] = br
        return StateSpace(
            a=a,
            b=np.hstack([b1, -b1, np.zeros_like(b1)]),
            c=np.hstack([[[k_i]], cr]),
            d=np.array([[dr, -dr, 0.0]]),
            integrator=0,
        )
    a, b, c, d = companion(num, den)
    return StateSpace(
        a=a,
        b=np.hstack([b, -b, np.zeros_like(b)]),
        c=c,
        d=np.array([[d, -d, 0.0]]),
    )


class _ClassName:
    """A class attribute that reads as the name of the class it is looked up on (the default id and
    title of a user's controller class that does not set its own)."""

    def __get__(self, obj, cls) -> str:
        return cls.__name__


def _fields(controller) -> tuple[dataclasses.Field, ...]:
    return dataclasses.fields(controller) if dataclasses.is_dataclass(controller) else ()


class Controller(ABC):
    """Base of every controller. The five built-in ones and a user's linear controllers are frozen
    dataclasses whose fields are the gains (see :mod:`controllers.resolve` for a user's own class).

    ``tunable`` names the gains ``auvmj tune`` may choose and their search ranges,
    ``{"K": (-300.0, -0.01)}``; the other gains keep their defaults.
    """

    id: ClassVar[str] = _ClassName()  # the built-in ones set theirs (pd_i, ...); a user's class: its name
    title: ClassVar[str] = _ClassName()
    source: ClassVar[str] = "user-defined"  # where the structure and the default gains come from
    integral: ClassVar[bool] = True  # has integral action (so anti-windup applies)
    linear: ClassVar[bool] = True  # a linear law (two_dof, state_space); False: a Python law (controllers.law)
    tunable: ClassVar[dict[str, tuple[float, float]]] = {}

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        from controllers.guard import guard_methods, is_users

        if is_users(cls):  # a user's class: its error_law, two_dof, ... fail as one UserCodeError line
            guard_methods(cls, {"two_dof": TwoDof, "state_space": StateSpace, "realisable": Controller})

    def __post_init__(self) -> None:
        for f in _fields(self):
            value = getattr(self, f.name)
            if value is None and f.default is None:
                continue
            object.__setattr__(self, f.name, require_finite(f"{self.id}.{f.name}", value))

    def params(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in _fields(self)}

    def replace(self, **changes: float) -> Controller:
        names = [f.name for f in _fields(self)]
        unknown = sorted(set(changes) - set(names))
        if unknown:
            listed = f"its parameters are {', '.join(names)}" if names else "it has no parameters (not a dataclass)"
            raise InputError(f"{self.id} has no parameter {unknown[0]!r}; {listed}")
        return dataclasses.replace(self, **changes) if changes else self

    @abstractmethod
    def two_dof(self) -> TwoDof:
        """The controller's linear law as polynomials (may be improper: an ideal derivative)."""

    @abstractmethod
    def state_space(self) -> StateSpace:
        """A proper realisation with inputs (r, theta, q), for a sampled loop."""

    def realisable(self) -> Controller:
        """The form that runs in a sampled loop (the PD adds its derivative filter); others: self."""
        return self

    def transfer_functions(self):
        """(C_r, C_theta) as :class:`control.TransferFunction`: delta_cmd = C_r r - C_theta theta."""
        import control

        f = self.two_dof()
        return control.tf(f.nr, f.d), control.tf(f.ny, f.d)

    def transfer_function(self):
        """C(s) of a unity-feedback controller, delta_cmd = C(s) (r - theta)."""
        f = self.two_dof()
        if not np.allclose(f.nr, f.ny):
            raise InputError(
                f"{self.id} is not a unity-feedback controller: it acts differently on the reference "
                "and on the measured pitch; use transfer_functions() for (C_r, C_theta)"
            )
        import control

        return control.tf(f.nr, f.d)

    def describe(self) -> str:
        gains = ", ".join(f"{k} = {v:.6g}" for k, v in self.params().items() if v is not None)
        return f"{self.title} ({gains})" if gains else self.title


class UnityFeedbackController(Controller):
    """A controller on the error only: delta_cmd = C(s) (r - theta), C = num/den from ``error_law``."""

    @abstractmethod
    def error_law(self) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) of C(s), highest power first."""

    def two_dof(self) -> TwoDof:
        num, den = self.error_law()
        return TwoDof(nr=num, ny=num, d=den)

    def state_space(self) -> StateSpace:
        return unity_feedback_state_space(*self.error_law())

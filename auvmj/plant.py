"""The identified pitch plant G(s) = b / (s^2 + a1 s + a0): stern-plane angle (rad) in, pitch (rad) out;
the number checks of its coefficients; and the controllable canonical realisation of a transfer function
(:func:`companion`), which the controllers and the linear layer both build on.

Source: Hassaan (2025), eq. 1, quoting Vahid and Javanmard (2016): b = -1.70, a1 = 10.6, a0 = 14.8.
This module is part of the linear layer and imports no MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from auvmj.errors import InputError

if TYPE_CHECKING:
    import numpy as np

# numpy is imported where an array is made, not at the top: the command line's parser reads this
# module for its defaults, and `auvmj --help` should not pay for numpy (see auvmj.defaults).


def require_finite(name: str, value: float) -> float:
    """Return ``value`` as a float, or raise an :class:`InputError` naming it."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise InputError(f"{name} must be finite, got {value!r}")
    return x


# The linear layer multiplies the coefficients with each other and with gains (closed-loop
# polynomials, the tuning recipes' squares such as (a1 - z)^2 / 4b): beyond this size those products
# leave float64's range (1.8e308), so such a plant is refused where it is made.
MAX_COEFFICIENT = 1e100


@dataclass(frozen=True)
class PitchPlant:
    """b / (s^2 + a1 s + a0), coefficients in 1/s^2 (b, a0) and 1/s (a1)."""

    b: float
    a1: float
    a0: float

    def __post_init__(self) -> None:
        for name in ("b", "a1", "a0"):
            object.__setattr__(self, name, require_finite(name, getattr(self, name)))

    def require_linear_range(self) -> PitchPlant:
        """This plant, if the linear layer can compute with it; else an :class:`InputError` naming the
        coefficient beyond :data:`MAX_COEFFICIENT` (calibration has its own, physical, ranges)."""
        for name in ("b", "a1", "a0"):
            value = getattr(self, name)
            if abs(value) > MAX_COEFFICIENT:
                raise InputError(
                    f"{name} = {value:g} is beyond +-{MAX_COEFFICIENT:g}: the linear model's products of "
                    "coefficients would overflow float64"
                )
        return self

    @property
    def num(self) -> np.ndarray:
        """Numerator coefficients, highest power first."""
        import numpy as np

        return np.array([self.b])

    @property
    def den(self) -> np.ndarray:
        """Denominator coefficients, highest power first."""
        import numpy as np

        return np.array([1.0, self.a1, self.a0])

    @property
    def poles(self) -> np.ndarray:
        """Open-loop poles, sorted by real part, slowest (closest to zero) first."""
        import numpy as np

        p = np.roots(self.den)
        return p[np.argsort(-p.real, kind="stable")]

    @property
    def dc_gain(self) -> float:
        """Steady-state pitch per unit stern-plane angle (rad/rad); needs a0 != 0."""
        if self.a0 == 0.0:
            raise InputError("a0 = 0: the plant has a pole at s = 0 and no finite DC gain")
        return self.b / self.a0

    @property
    def is_stable(self) -> bool:
        return bool(self.a1 > 0.0 and self.a0 > 0.0)

    def slowest_real_pole(self) -> float:
        """The real pole closest to zero, the one the paper's zero/pole cancellation cancels (eq. 5, 10).

        Raises :class:`InputError` when the poles are complex: there is no real pole to cancel.
        """
        import numpy as np

        p = self.poles
        if np.any(np.abs(p.imag) > 1e-12 * max(1.0, float(np.max(np.abs(p))))):
            raise InputError(
                f"plant poles {np.round(p, 4).tolist()} are complex: no real pole to cancel with a real zero"
            )
        return float(p[0].real)

    def transfer_function(self):
        """The plant as a :class:`control.TransferFunction`."""
        import control

        return control.tf(self.num, self.den)

    def __str__(self) -> str:
        def term(value: float, power: str) -> str:  # "- 1 s", not "+ -1 s"
            return f"{'-' if value < 0 else '+'} {abs(value):g}{power}"

        return f"{self.b:g} / (s^2 {term(self.a1, ' s')} {term(self.a0, '')})"


@dataclass(frozen=True)
class TransferPlant:
    """num(s) / den(s) from the stern-plane angle (rad) to the pitch (rad), any order: a vehicle's own
    linear model where it is not b / (s^2 + a1 s + a0) (REMUS 100 in the vertical plane, with heave and
    the Munk moment, is third order). Coefficients highest power first, as tuples (hashable, frozen);
    ``description`` says where it comes from (shown in messages)."""

    num_coefficients: tuple[float, ...]
    den_coefficients: tuple[float, ...]
    description: str = ""

    def require_linear_range(self) -> TransferPlant:
        return self

    def __post_init__(self) -> None:
        num = tuple(require_finite("num", float(x)) for x in self.num_coefficients)
        den = tuple(require_finite("den", float(x)) for x in self.den_coefficients)
        while den and den[0] == 0.0:
            den = den[1:]
        if not den:
            raise InputError("a transfer-function plant needs a non-zero denominator")
        object.__setattr__(self, "num_coefficients", num)
        object.__setattr__(self, "den_coefficients", den)

    @property
    def num(self) -> np.ndarray:
        import numpy as np

        return np.array(self.num_coefficients)

    @property
    def den(self) -> np.ndarray:
        import numpy as np

        return np.array(self.den_coefficients)

    @property
    def poles(self) -> np.ndarray:
        """Open-loop poles, sorted by real part, slowest (closest to zero) first."""
        import numpy as np

        p = np.roots(self.den)
        return p[np.argsort(-p.real, kind="stable")]

    @property
    def is_stable(self) -> bool:
        return bool(all(p.real < 0.0 for p in self.poles))

    @property
    def dc_gain(self) -> float:
        if self.den_coefficients[-1] == 0.0:
            raise InputError("the plant has a pole at s = 0 and no finite DC gain")
        return self.num_coefficients[-1] / self.den_coefficients[-1]

    def transfer_function(self):
        import control

        return control.tf(self.num, self.den)

    def __str__(self) -> str:
        def poly(c):
            n = len(c) - 1
            return " + ".join(f"{x:.4g}" + (f" s^{n - i}" if n - i > 1 else (" s" if n - i == 1 else ""))
                              for i, x in enumerate(c)).replace("+ -", "- ")

        return f"({poly(self.num_coefficients)}) / ({poly(self.den_coefficients)})"


# Hassaan (2025), eq. 1.
PAPER_PLANT = PitchPlant(b=-1.70, a1=10.6, a0=14.8)


def companion(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Controllable canonical (A, B, C, D) of num/den (highest power first, proper): the one piece of
    state-space algebra that both the controllers (their unity-feedback state space) and the linear
    layer (exact step responses) need, below both of them."""
    import numpy as np

    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    den = np.trim_zeros(den, "f")
    if den.size == 0:
        raise InputError("transfer function denominator is zero")
    num = np.trim_zeros(num, "f")
    if num.size == 0:
        num = np.zeros(1)
    n = den.size - 1
    if num.size - 1 > n:
        raise InputError(
            f"transfer function is improper (numerator degree {num.size - 1} > denominator degree {n})"
        )
    num = num / den[0]
    den = den / den[0]
    num = np.concatenate([np.zeros(n + 1 - num.size), num])
    d = float(num[0])
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), d
    a = np.zeros((n, n))
    a[0, :] = -den[1:]
    a[1:, :-1] = np.eye(n - 1)
    b = np.zeros((n, 1))
    b[0, 0] = 1.0
    c = (num[1:] - d * den[1:]).reshape(1, n)
    return a, b, c, d

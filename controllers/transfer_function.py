"""A unity-feedback controller given by its polynomials: delta_cmd = C(s) (r - theta), C = num / den.

``auvmj run --controller tf --tf-num N... --tf-den D...`` (a scenario: ``[controller] id = "tf"``,
``num``, ``den``), coefficients highest power of s first, as python-control's ``tf(num, den)``. C(s)
must be proper (deg num <= deg den): an improper one (an ideal derivative) commands an impulse on a
step and has no state-space realisation for a sampled loop, so it is refused here, where it is made.
Anti-windup applies when C has a pole at s = 0 (integral action: the constant term of den is 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auvmj.errors import InputError
from auvmj.plant import MAX_COEFFICIENT
from controllers.base import UnityFeedbackController


def _coefficients(name: str, values) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise InputError(f"tf.{name} must be a list of numbers (highest power of s first), got {values!r}") from None
    if not out:
        raise InputError(f"tf.{name} needs at least one coefficient")
    bad = [v for v in out if not math.isfinite(v)]
    if bad:
        raise InputError(f"tf.{name} must be finite numbers, got {bad[0]!r} in {list(values)!r}")
    while len(out) > 1 and out[0] == 0.0:  # leading zeros are no power of s
        out = out[1:]
    return out


def _poly(coefficients: tuple[float, ...]) -> str:
    n = len(coefficients) - 1
    terms = [f"{c:g}" + ("" if k == n else " s" if k == n - 1 else f" s^{n - k}")
             for k, c in enumerate(coefficients) if c != 0.0]
    return " + ".join(terms or ["0"]).replace("+ -", "- ")


@dataclass(frozen=True)
class TransferFunction(UnityFeedbackController):
    id = "tf"
    title = "C(s) from its polynomials"
    source = "the user's num and den"

    num: tuple[float, ...] = (1.0,)
    den: tuple[float, ...] = (1.0,)

    def __post_init__(self) -> None:
        num, den = _coefficients("num", self.num), _coefficients("den", self.den)
        if den == (0.0,):
            raise InputError("tf.den is zero: C(s) = num / 0 is no controller")
        if len(num) > len(den):
            raise InputError(
                f"C(s) = ({_poly(num)}) / ({_poly(den)}) is improper (numerator degree {len(num) - 1} > denominator "
                f"degree {len(den) - 1}): it has no realisation for a sampled loop; add poles (a derivative filter)"
            )
        lead = den[0]
        if lead == 0.0 or max(abs(c / lead) for c in num + den) > MAX_COEFFICIENT:
            raise InputError(
                f"C(s) = ({_poly(num)}) / ({_poly(den)}): coefficients over den's leading one beyond "
                f"{MAX_COEFFICIENT:g}, where the linear layer's products leave float64's range; scale them"
            )
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)

    @property
    def integral(self) -> bool:  # a pole at s = 0
        return self.den[-1] == 0.0

    def params(self) -> dict[str, list[float]]:
        return {"num": list(self.num), "den": list(self.den)}

    def error_law(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.num), np.array(self.den)

    def describe(self) -> str:
        return f"C(s) = ({_poly(self.num)}) / ({_poly(self.den)})"

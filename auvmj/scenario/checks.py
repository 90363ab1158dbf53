"""Value checks of scenario keys: each returns the cleaned value or raises :class:`Invalid` with what is
allowed; :func:`failure` turns that into the one-line :class:`~auvmj.errors.InputError` naming the dotted key."""

from __future__ import annotations

import math
from dataclasses import field
from typing import Any

from auvmj.errors import InputError

MAX_DEPTH_CHANGE_M = 100.0  # a depth reference beyond this from the trim depth is not a manoeuvre
MAX_PITCH_DEG = 90.0  # a pitch reference or initial pitch beyond this is not a hull attitude


class Invalid(Exception):
    """What is wrong with one value; turned into a full one-line message by the caller."""


# --- value checks: each returns the cleaned value or raises Invalid("what is allowed") ----------


def _float(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise Invalid("must be a number")
    x = float(value)
    if not math.isfinite(x):
        raise Invalid("must be a finite number")
    return x


def _int(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise Invalid("must be a whole number (TOML integer)")
    return int(value)


def finite(value: Any) -> float:
    return _float(value)


def positive(value: Any) -> float:
    x = _float(value)
    if x <= 0.0:
        raise Invalid("must be > 0")
    return x


def non_negative(value: Any) -> float:
    x = _float(value)
    if x < 0.0:
        raise Invalid("must be >= 0")
    return x


def deflection_limit(value: Any) -> float:
    x = _float(value)
    if not 0.0 < x < 90.0:
        raise Invalid("must be in (0, 90) deg")
    return x


def seed_value(value: Any) -> int:
    x = _int(value)
    if not 0 <= x < 2**63:
        raise Invalid("must be an integer in [0, 2^63)")
    return x


def delay_steps_value(value: Any) -> int:
    x = _int(value)
    if not 0 <= x <= 10_000:
        raise Invalid("must be a whole number of control periods in [0, 10000]")
    return x


def boolean(value: Any) -> bool:
    if not isinstance(value, bool):
        raise Invalid("must be true or false")
    return value


def one_of(*choices: str):
    def check(value: Any) -> str:
        if not isinstance(value, str) or value not in choices:
            raise Invalid(f"must be one of {', '.join(repr(c) for c in choices)}")
        return value

    return check


def times_list(value: Any) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        raise Invalid("must be a non-empty list of times")
    xs = tuple(non_negative(v) for v in value)
    if any(b <= a for a, b in zip(xs, xs[1:])):
        raise Invalid("must increase strictly")
    return xs


VEHICLES = ("paper", "remus100")  # the shipped vehicles; any other value is the path of an MJCF file


def vehicle_name(value: Any) -> str:
    if not isinstance(value, str) or not (value in VEHICLES or value.endswith(".xml")):
        raise Invalid(f"must be {' or '.join(repr(v) for v in VEHICLES)}, or the path of an MJCF vehicle file (.xml)")
    return value


def path_text(value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise Invalid("must be a file path (a non-empty string)")
    return value


def magnitude_checks(limit: float, allowed: str, *, inclusive: bool, plural: str):
    """The three checks of one reference quantity: a finite value with ``|value| < limit`` (``<=`` when
    ``inclusive``; ``allowed`` says what is allowed), the same non-zero (a step's size), and a non-empty
    list of such values (``plural``: what the list holds). The pitch (deg) and the depth (m) are two
    parameter sets of it."""

    def value_check(value: Any) -> float:
        x = _float(value)
        if (abs(x) > limit) if inclusive else (abs(x) >= limit):
            raise Invalid(allowed)
        return x

    def nonzero_check(value: Any) -> float:
        x = value_check(value)
        if x == 0.0:
            raise Invalid("must be non-zero (a zero step has no response to measure)")
        return x

    def list_check(value: Any) -> tuple[float, ...]:
        if not isinstance(value, list) or not value:
            raise Invalid(f"must be a non-empty list of {plural}")
        return tuple(value_check(v) for v in value)

    return value_check, nonzero_check, list_check


# A pitch reference or attitude (deg), and a depth reference (m from the trim depth).
pitch_angle, nonzero_pitch_angle, angles_list = magnitude_checks(
    MAX_PITCH_DEG, f"must be a pitch angle with |value| < {MAX_PITCH_DEG:g} deg", inclusive=False, plural="angles")
depth_change, nonzero_depth_change, depth_list = magnitude_checks(
    MAX_DEPTH_CHANGE_M, f"must be within +-{MAX_DEPTH_CHANGE_M:g} m of the trim depth", inclusive=True, plural="depths")


def key_field(check, doc: str, default: Any = None) -> Any:
    return field(default=default, metadata={"check": check, "doc": doc})



def shown(value: Any) -> str:
    """A value as the user wrote it (TOML's true/false, lists and strings as Python shows them)."""
    return ("true" if value else "false") if isinstance(value, bool) else repr(value)


def failure(source: str, key: str, value: Any, what: str) -> InputError:
    return InputError(f"{source}: {key} = {shown(value)}: {what}")


def as_table(source: str, key: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise failure(source, key, value, "must be a table")
    return value

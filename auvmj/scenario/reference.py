"""The pitch reference of a scenario: its kinds, their keys, the [reference] table's parser and the
reference CSV reader."""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from auvmj.errors import InputError
from auvmj.inputs import read_text, resolve_path
from auvmj.scenario.checks import (
    Invalid,
    angles_list,
    as_table,
    depth_change,
    depth_list,
    failure,
    finite,
    non_negative,
    nonzero_depth_change,
    nonzero_pitch_angle,
    one_of,
    path_text,
    pitch_angle,
    positive,
    times_list,
)

REFERENCE_KINDS = ("step", "steps", "ramp", "sine", "file")
REFERENCE_KEYS = {
    "step": ("amplitude_deg", "time_s"),
    "steps": ("times_s", "values_deg"),
    "ramp": ("rate_deg_s", "start_s", "hold_deg"),
    "sine": ("amplitude_deg", "period_s"),
    "file": ("path",),
}
# [reference] quantity = "depth": the same kinds in metres from the trim depth, positive down (an outer
# loop turns the depth error into the pitch reference: auvmj.scenario.spec.DepthLoopSpec).
QUANTITIES = ("pitch", "depth")
DEPTH_REFERENCE_KEYS = {
    "step": ("amplitude_m", "time_s"),
    "steps": ("times_s", "values_m"),
    "ramp": ("rate_m_s", "start_s", "hold_m"),
    "sine": ("amplitude_m", "period_s"),
    "file": ("path",),
}


def reference_keys(quantity: str, kind: str) -> tuple[str, ...]:
    return (DEPTH_REFERENCE_KEYS if quantity == "depth" else REFERENCE_KEYS)[kind]


@dataclass(frozen=True)
class ReferenceSpec:
    """The reference: the pitch theta_ref(t) (deg keys), or with ``quantity = "depth"`` the depth from
    trim (m keys, positive down); only the keys of its ``kind`` are set (the others are None)."""

    kind: str = "step"
    amplitude_deg: float | None = 1.0
    time_s: float | None = 0.0
    times_s: tuple[float, ...] | None = None
    values_deg: tuple[float, ...] | None = None
    rate_deg_s: float | None = None
    start_s: float | None = None
    hold_deg: float | None = None
    period_s: float | None = None
    path: str | None = None
    # file: the CSV's samples, read when the scenario is loaded (not written back: the path is)
    file_times_s: tuple[float, ...] | None = field(default=None, compare=False, repr=False)
    file_values_deg: tuple[float, ...] | None = field(default=None, compare=False, repr=False)
    quantity: str = "pitch"
    amplitude_m: float | None = None
    values_m: tuple[float, ...] | None = None
    rate_m_s: float | None = None
    hold_m: float | None = None
    file_values_m: tuple[float, ...] | None = field(default=None, compare=False, repr=False)
    # A pitch step given in rad (Python: auvmj.sim.setup.step_config), held exactly as given, with
    # amplitude_deg None: radians(degrees(x)) is not x for about 5 % of values, and a scenario given in
    # degrees (TOML, --amplitude-deg) keeps its degrees, which it writes back as given.
    amplitude_rad: float | None = None

    def __post_init__(self) -> None:
        if self.amplitude_rad is not None and (self.amplitude_deg is not None or not self.is_step):
            raise ValueError(f"a pitch step is given in amplitude_deg or in amplitude_rad, not both (got "
                             f"amplitude_deg = {self.amplitude_deg!r}, amplitude_rad = {self.amplitude_rad!r}, kind "
                             f"{self.kind!r}, quantity {self.quantity!r})")

    @property
    def step_rad(self) -> float:
        """A pitch step's amplitude in rad: as given, or its degrees converted once (radians(amplitude_deg))."""
        return self.amplitude_rad if self.amplitude_rad is not None else math.radians(self.amplitude_deg)

    @property
    def step_deg(self) -> float:
        """A pitch step's amplitude in deg: as given, or its rad converted (what a TOML scenario can hold)."""
        return self.amplitude_deg if self.amplitude_deg is not None else math.degrees(self.amplitude_rad)

    @property
    def is_step(self) -> bool:
        """A pitch step: the paper's question, with its step metrics."""
        return self.kind == "step" and self.quantity == "pitch"

    @property
    def is_depth(self) -> bool:
        return self.quantity == "depth"

    def keys(self) -> dict[str, Any]:
        """The TOML keys of the reference (a step given in rad as its nearest degrees: TOML holds degrees)."""
        quantity = {"quantity": "depth"} if self.is_depth else {}  # a pitch reference is written as before
        keys = {k: getattr(self, k) for k in reference_keys(self.quantity, self.kind)}
        if self.amplitude_rad is not None:
            keys["amplitude_deg"] = self.step_deg
        return {"kind": self.kind, **quantity, **keys}



REFERENCE_CHECKS = {
    "amplitude_deg": (nonzero_pitch_angle, "deg"),
    "time_s": (non_negative, "s"),
    "times_s": (times_list, "s"),
    "values_deg": (angles_list, "deg"),
    "rate_deg_s": (finite, "deg/s, non-zero"),
    "start_s": (non_negative, "s"),
    "hold_deg": (pitch_angle, "deg"),
    "period_s": (positive, "s"),
    "path": (path_text, "CSV with columns t_s, theta_ref_deg"),
    "amplitude_m": (nonzero_depth_change, "m from the trim depth, positive down"),
    "values_m": (depth_list, "m from the trim depth, positive down"),
    "rate_m_s": (finite, "m/s, non-zero"),
    "hold_m": (depth_change, "m from the trim depth, positive down"),
}
REFERENCE_DEFAULTS = {"step": {"amplitude_deg": 1.0, "time_s": 0.0}, "sine": {"amplitude_deg": 1.0, "period_s": 5.0},
                      "ramp": {"start_s": 0.0}, "steps": {}, "file": {}}
DEPTH_REFERENCE_DEFAULTS = {"step": {"amplitude_m": 1.0, "time_s": 0.0}, "sine": {"amplitude_m": 1.0, "period_s": 20.0},
                            "ramp": {"start_s": 0.0}, "steps": {}, "file": {}}



def parse_reference(data: Any, source: str, base: ReferenceSpec, base_dir: Path | None) -> ReferenceSpec:
    table = dict(as_table(source, "reference", data))
    kind = table.pop("kind", base.kind)
    quantity = table.pop("quantity", base.quantity)
    try:
        kind = one_of(*REFERENCE_KINDS)(kind)
    except Invalid as exc:
        raise failure(source, "reference.kind", kind, str(exc)) from None
    try:
        quantity = one_of(*QUANTITIES)(quantity)
    except Invalid as exc:
        raise failure(source, "reference.quantity", quantity, str(exc)) from None
    allowed = reference_keys(quantity, kind)
    # keys carried over from the base only when the kind and the quantity stay the same
    values = dict((DEPTH_REFERENCE_DEFAULTS if quantity == "depth" else REFERENCE_DEFAULTS)[kind])
    if kind == base.kind and quantity == base.quantity:
        values.update({k: getattr(base, k) for k in allowed if getattr(base, k) is not None})
        if base.amplitude_rad is not None and "amplitude_deg" not in table:  # a step given in rad stays so
            del values["amplitude_deg"]
            values["amplitude_rad"] = base.amplitude_rad
    for key, value in table.items():
        if key not in allowed:
            if key in REFERENCE_CHECKS:
                what = f"not a key of a {kind!r} reference (its keys: kind, {', '.join(allowed)})"
            else:
                what = f"unknown key; a {kind!r} reference has kind, {', '.join(allowed)}"
            raise failure(source, f"reference.{key}", value, what)
        check, unit = REFERENCE_CHECKS[key]
        try:
            values[key] = check(value)
        except Invalid as exc:
            raise failure(source, f"reference.{key}", value, f"{exc} ({unit})") from None
    missing = [k for k in allowed if k not in values and not (k == "amplitude_deg" and "amplitude_rad" in values)]
    if missing:
        raise InputError(f"{source}: reference.{missing[0]} is required for a {kind!r} reference")
    unit = "m" if quantity == "depth" else "deg"
    values_key, rate_key, hold_key = f"values_{unit}", "rate_m_s" if unit == "m" else "rate_deg_s", f"hold_{unit}"
    if kind == "steps" and len(values["times_s"]) != len(values[values_key]):
        raise failure(source, f"reference.{values_key}", list(values[values_key]),
                      f"must have one value per time ({len(values['times_s'])} in reference.times_s)")
    if kind == "ramp":
        if values[rate_key] == 0.0:
            raise failure(source, f"reference.{rate_key}", values[rate_key], f"must be non-zero ({unit}/s)")
        if values[hold_key] * values[rate_key] < 0.0:
            raise failure(source, f"reference.{hold_key}", values[hold_key],
                          f"must have the sign of reference.{rate_key} = {values[rate_key]!r} (the ramp starts at 0)")
    extra: dict[str, Any] = {}
    if kind == "file":
        path = Path(values["path"]).expanduser()
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        values["path"] = str(resolve_path(path, f"{source}: reference.path"))
        column = "depth_m" if quantity == "depth" else "theta_ref_deg"
        extra["file_times_s"], extra[f"file_values_{unit}"] = read_reference_csv(values["path"], source, column)
    blank = {k: None for k in ("amplitude_deg", "time_s", "times_s", "values_deg", "rate_deg_s", "start_s",
                                "hold_deg", "period_s", "path", "amplitude_m", "values_m", "rate_m_s", "hold_m",
                                "amplitude_rad")}
    return ReferenceSpec(kind=kind, quantity=quantity, **{**blank, **values}, **extra)


# A number as a CSV writes it: digits, one point, an exponent (no '1_0', which Python's float() reads as 10,
# no 'nan' or 'inf', refused as non-finite by the checks anyway).
_PLAIN_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def read_reference_csv(path: str, source: str = "scenario",
                       column: str = "theta_ref_deg") -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The (t_s, ``column``) columns of a reference CSV (``theta_ref_deg``, or ``depth_m`` for a depth
    reference); times strictly increasing from >= 0."""
    value_check = depth_change if column == "depth_m" else pitch_angle
    try:
        rows = list(csv.reader(io.StringIO(read_text(path, "reference file", "a CSV file"), newline="")))
    except InputError as exc:
        raise InputError(f"{source}: reference.path = {path!r}: {exc}") from None
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    header = [c.strip() for c in rows[0]] if rows else []
    if header != ["t_s", column]:
        raise InputError(f"{source}: reference.path = {path!r}: the first line must be t_s,{column}, "
                         f"got {','.join(header)!r}")
    times, values = [], []
    for n, row in enumerate(rows[1:], start=2):
        try:
            if len(row) != 2:
                raise Invalid("must have two columns")
            if any(not _PLAIN_NUMBER.match(cell.strip()) for cell in row):  # float() reads "1_0" as 10
                raise ValueError(row)
            t, v = non_negative(float(row[0])), value_check(float(row[1]))
        except (ValueError, Invalid) as exc:
            what = str(exc) if isinstance(exc, Invalid) else "is not two numbers"
            raise InputError(f"{source}: reference.path = {path!r}: line {n} {','.join(row)!r} {what}") from None
        if times and t <= times[-1]:
            raise InputError(f"{source}: reference.path = {path!r}: line {n}: t_s = {t!r} must be after {times[-1]!r}")
        times.append(t)
        values.append(v)
    if len(times) < 1:
        raise InputError(f"{source}: reference.path = {path!r}: no samples after the header")
    return tuple(times), tuple(values)


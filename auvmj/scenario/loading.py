"""A scenario from TOML or parsed data: every key checked once, here, where it enters."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from auvmj.errors import InputError
from auvmj.inputs import mjcf_custom_text, parse_toml, read_text
from auvmj.scenario.checks import Invalid, as_table, boolean, failure, finite
from auvmj.scenario.reference import parse_reference
from auvmj.scenario.spec import (
    DEFAULT_SCENARIO,
    ControllerSpec,
    DepthLoopSpec,
    DisturbanceSpec,
    InitialSpec,
    PlantSpec,
    Scenario,
    SensorSpec,
    ServoSpec,
)


def _checked_fields(cls, table: dict[str, Any], source: str, prefix: str, base=None) -> dict[str, Any]:
    """The cleaned values of ``table`` for the checked fields of ``cls``; unknown keys refused."""
    known = {f.name: f for f in dataclasses.fields(cls) if "check" in f.metadata}
    out: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        f = known.get(key)
        if f is None:
            raise failure(source, dotted, value, f"unknown key; the keys here are {', '.join(known)}")
        try:
            out[key] = f.metadata["check"](value)
        except Invalid as exc:
            unit = f.metadata["doc"]
            raise failure(source, dotted, value, f"{exc} ({unit})") from None
    return out


def _simple(cls, data: Any, source: str, name: str, base):  # a table of checked keys
    table = as_table(source, name, data)
    return dataclasses.replace(base, **_checked_fields(cls, table, source, f"{name}."))


CONTROLLER_KEYS = ("id", "anti_windup", "params", "num", "den")


def _polynomial(value: Any) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        raise Invalid("must be a non-empty list of numbers (highest power of s first)")
    return tuple(finite(v) for v in value)


def _controller(data: Any, source: str, base: ControllerSpec, base_dir: Path | None = None) -> ControllerSpec:
    from controllers import resolve

    table = dict(as_table(source, "controller", data))
    unknown = sorted(set(table) - set(CONTROLLER_KEYS))
    if unknown:
        raise failure(source, f"controller.{unknown[0]}", table[unknown[0]],
                    f"unknown key; the keys here are {', '.join(CONTROLLER_KEYS)}")
    cid = base.id
    polynomials = {"num": base.num, "den": base.den}
    if "id" in table:
        cid = table["id"]
        try:
            cid = resolve.canonical(cid, base_dir)
            resolve.controller_class(cid)  # imported now: a bad file is refused where it is named
        except InputError as exc:
            raise InputError(f"{source}: controller.id: {exc}") from None
        if cid != base.id:
            polynomials = {"num": None, "den": None}
    for name in ("num", "den"):
        if name in table:
            if cid != resolve.TF_ID:
                raise failure(source, f"controller.{name}", table[name], "is for id = \"tf\" (C(s) from its polynomials)")
            try:
                polynomials[name] = _polynomial(table[name])
            except Invalid as exc:
                raise failure(source, f"controller.{name}", table[name], str(exc)) from None
    anti_windup = base.anti_windup
    if "anti_windup" in table:
        try:
            anti_windup = boolean(table["anti_windup"])
        except Invalid as exc:
            raise failure(source, "controller.anti_windup", table["anti_windup"], str(exc)) from None
    params = dict(base.params)
    if "params" in table:
        if cid is None:
            raise failure(source, "controller.params", table["params"], "gains need a controller: give controller.id")
        for name, value in as_table(source, "controller.params", table["params"]).items():
            try:
                params[name] = finite(value)
            except Invalid as exc:
                raise failure(source, f"controller.params.{name}", value, str(exc)) from None
    spec = ControllerSpec(id=cid, anti_windup=anti_windup, params=tuple(sorted(params.items())), **polynomials)
    if cid is not None and (params or cid == resolve.TF_ID):
        try:
            spec.make()
        except InputError as exc:
            raise InputError(f"{source}: controller.id = {cid!r}: {exc}") from None
    return spec



TABLES = {
    "plant": PlantSpec,
    "servo": ServoSpec,
    "disturbance": DisturbanceSpec,
    "sensors": SensorSpec,
    "initial": InitialSpec,
    "depth_loop": DepthLoopSpec,
}


def from_dict(data: dict[str, Any], *, source: str = "scenario", base: Scenario = DEFAULT_SCENARIO,
              base_dir: Path | None = None) -> Scenario:
    """A scenario from parsed TOML data, on top of ``base`` (the defaults); every key checked."""
    if not isinstance(data, dict):
        raise InputError(f"{source}: a scenario must be a table of keys, got {type(data).__name__}")
    tables = ("controller", "reference", *TABLES)
    top = {k: v for k, v in data.items() if not isinstance(v, dict) and k not in tables}
    changes: dict[str, Any] = _checked_fields(Scenario, top, source, "")
    for name, value in data.items():
        if name in top:
            continue
        if name == "controller":
            changes[name] = _controller(value, source, base.controller, base_dir)
        elif name == "reference":
            changes[name] = parse_reference(value, source, base.reference, base_dir)
        elif name in TABLES:
            changes[name] = _simple(TABLES[name], value, source, name, getattr(base, name))
        else:
            raise failure(source, name, value, f"unknown table; the tables are {', '.join(tables)}")
    vehicle = changes.get("vehicle")
    own_mode = "realistic"  # a vehicle of its own flies behind its servo: there is no ideal plane
    if vehicle is not None and vehicle.endswith(".xml"):  # a file: found beside the scenario, made absolute
        path = Path(vehicle).expanduser()
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        if not path.is_file():
            raise failure(source, "vehicle", vehicle, "no such vehicle file (an MJCF .xml)")
        changes["vehicle"] = str(path.resolve())
        # a file says its mode (auvmj.vehicle.vehicle_file; checked, in one line, where it is built)
        own_mode = mjcf_custom_text(path, "auvmj_mode") or own_mode
    if vehicle is not None and vehicle != "paper" and "mode" not in changes and base.mode == "ideal":
        changes["mode"] = own_mode if own_mode in ("ideal", "realistic") else "realistic"
    return check(dataclasses.replace(base, **changes), source)


def check(s: Scenario, source: str = "scenario") -> Scenario:
    """Checks that span keys (a step time against the duration). A transient_s as long as the run
    is allowed: the run then has no window for the tracking figures and reports none."""
    if s.vehicle != "paper" and s.plant != PlantSpec():
        raise InputError(f"{source}: [plant] is what the paper's vehicle is calibrated to; vehicle = {s.vehicle!r} "
                         "has its own hydrodynamics and no [plant]: remove the table, or use vehicle = \"paper\"")
    if s.vehicle.endswith(".xml") and s.cruise_speed_m_s is not None:
        raise InputError(f"{source}: cruise_speed_m_s = {s.cruise_speed_m_s!r}: vehicle {s.vehicle!r} is a file, "
                         "trimmed at its own speed (its keyframe 'trim'): remove the key, or write the vehicle at "
                         "that speed")
    if s.vehicle.endswith(".xml") and s.servo != ServoSpec():
        raise InputError(f"{source}: [servo] sets the servo the paper's vehicle and remus100 are built with; vehicle "
                         f"{s.vehicle!r} is a file with its own servo (its 'stern_plane' actuator): remove the table, "
                         "or edit the file")
    if s.vehicle == "paper" and s.cruise_speed_m_s is not None:
        raise InputError(f"{source}: cruise_speed_m_s = {s.cruise_speed_m_s!r}: the paper's vehicle is its identified "
                         "pitch model, which has no speed to set; give vehicle = \"remus100\" to fly at a speed")
    ref = s.reference
    if ref.kind == "step" and ref.time_s >= s.duration_s:
        raise InputError(f"{source}: duration_s ({s.duration_s:g} s) must be longer than reference.time_s "
                         f"({ref.time_s:g} s)")
    return s


def loads(text: str, *, source: str = "scenario", base_dir: Path | None = None) -> Scenario:
    data = parse_toml(text, source)  # invalid TOML, or nested too deep for the reader: one line
    return from_dict(data, source=source, base_dir=base_dir)


def read_text_file(path: Path, what: str, expected: str = "a TOML file") -> str:
    """The text of the input file ``path``, or one line naming it as ``what`` (e.g. "scenario"):
    a regular UTF-8 file (:func:`auvmj.inputs.read_text`)."""
    return read_text(path, what, expected)


def load(path: str | Path) -> Scenario:
    """The scenario in the TOML file ``path`` (a relative reference CSV is found beside it)."""
    p = Path(path)
    text = read_text_file(p, "scenario")
    return loads(text, source=f"scenario {str(p)!r}", base_dir=p.resolve().parent)


"""A campaign's results: a Parquet dataset in ``DIR/results/``, one part file per finished batch.

Each part is written whole to a temporary name starting with ``.`` (readers such as
``pyarrow.dataset`` and DuckDB's globs skip it) and renamed into place, so a crash loses at most the
batches in flight and never leaves a half-written part. Every part has the one explicit schema of
:func:`schema` (a column that is null throughout one batch keeps its type). One row per episode:
``episode``, ``controller``, ``seed``, one column per axis (its dotted name), ``step_rad``, every
metric (null where the run does not define it), ``itae_normalised``, ``saturated``, ``passed``
(null without criteria), ``status`` (``ok`` | ``diverged`` | ``error``), ``message`` and
``linear_stable``. Every field carries Arrow field metadata ``unit`` and ``description``
(:data:`COLUMNS`; an axis's unit is its scenario key's).

A part's key-value metadata holds the campaign's fingerprint (``auvmj.campaign``), its batch number
(``auvmj.batch``) and a checksum of its rows (``auvmj.checksum``, sha256 of their canonical JSON):
``--resume`` reads every part and refuses, naming the file, one from another campaign, one whose
rows were edited, one that is truncated, empty or not Parquet, one of another schema, a name that is
not ``part-NNNNNN.parquet`` and a batch beyond the campaign (:meth:`ResultsDir.verify`).

``DIR/campaign.json`` records the spec's fingerprint: ``--resume`` refuses a changed spec, and a
directory holding another campaign is refused. Beside it, ``DIR/spec.toml`` is the campaign as
resolved (``auvmj campaign DIR/spec.toml`` runs the same episodes, for built-in controllers with
the same fingerprint) and ``DIR/base.toml`` its base scenario. A new ``DIR`` is made as a temporary
sibling holding all three and renamed into place (:meth:`ResultsDir.open`): a start that fails (a
full disk) leaves no directory behind.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from auvmj.errors import InputError
from auvmj.linear.metrics import StepMetrics, TrackingMetrics
from auvmj.outputs import atomic_write, output_error

_FIELDS = [f for f in (*dataclasses.fields(StepMetrics), *dataclasses.fields(TrackingMetrics)) if f.name != "window_s"]
METRICS: tuple[str, ...] = tuple(f.name for f in _FIELDS)
# column types from the metrics' own annotations: flags, texts (why a figure is missing), numbers
BOOL_METRICS = tuple(f.name for f in _FIELDS if str(f.type).split(" |")[0] == "bool")
TEXT_METRICS = tuple(f.name for f in _FIELDS if str(f.type).split(" |")[0] == "str")
STATUSES = ("ok", "diverged", "error")
MANIFEST = "campaign.json"
SPEC_FILE = "spec.toml"
BASE_FILE = "base.toml"
PART = re.compile(r"part-(\d{6})\.parquet")
# What a metric can be: a criterion outside this range can never hold (auvmj.campaign.spec refuses it).
METRIC_RANGES = {m: (0.0, math.inf) for m in (
    "overshoot_pct", "settling_time_s", "rise_time_s", "peak_time_s", "itae", "iae", "ise", "peak_deflection",
    "rms_error_deg", "max_abs_error_deg", "plane_travel_deg", "rms_deflection_deg", "transient_s")}
METRIC_RANGES.update({m: (0.0, 1.0) for m in ("fraction_at_limit", "fraction_at_rate_limit", "settled")})

# unit and description of every column but the axes' (auvmj.linear.metrics defines the metrics)
COLUMNS: dict[str, tuple[str, str]] = {
    "episode": ("", "episode number: ((grid point * samples) + sample) * controllers + controller"),
    "controller": ("", "the controller as the campaign file names it"),
    "seed": ("", "the scenario's seed (sensor noise, waves), shared by the controllers of one draw"),
    "step_rad": ("rad", "the step the step metrics are relative to (for another reference its largest |value|)"),
    "overshoot_pct": ("%", "maximum overshoot, % of the final value"),
    "settling_time_s": ("s", "2 % settling time after the step"),
    "steady_state_error": ("1", "(step - final value) / step: a fraction of the step"),
    "rise_time_s": ("s", "10 % to 90 % rise time"),
    "peak_time_s": ("s", "time of the peak after the step"),
    "itae": ("rad s^2", "integral of time x |error| after the step"),
    "iae": ("rad s", "integral of |error| after the step"),
    "ise": ("rad^2 s", "integral of error^2 after the step"),
    "peak_deflection": ("rad", "largest |stern-plane command| after the step"),
    "settled": ("", "the response settled within the 2 % band and stayed there"),
    "final_value": ("rad", "pitch at the end of the window"),
    "reason": ("", "why the settling time is missing, when it is"),
    "rms_error_deg": ("deg", "RMS of theta_ref - theta after transient_s"),
    "max_abs_error_deg": ("deg", "largest |theta_ref - theta| after transient_s"),
    "plane_travel_deg": ("deg", "sum of |change| of the stern-plane angle after transient_s"),
    "rms_deflection_deg": ("deg", "RMS of the stern-plane angle after transient_s"),
    "fraction_at_limit": ("1", "fraction of the samples with the stern plane at its deflection limit"),
    "fraction_at_rate_limit": ("1", "fraction of the intervals with the stern plane at its rate limit"),
    "transient_s": ("s", "start of the window of the tracking figures"),
    "itae_normalised": ("s^2", "ITAE / |step_rad| (rad s^2 / rad): comparable across step sizes"),
    "saturated": ("", "the command reached the stern plane's limit"),
    "passed": ("", "every criterion of the campaign holds (null without criteria)"),
    "status": ("", "ok | diverged | error"),
    "message": ("", "why the episode diverged or could not run"),
    "linear_stable": ("", "the vehicle's linear plant with the controller's law is stable (null: a Python law)"),
}
_SUFFIX_UNITS = (("_deg_s", "deg/s"), ("_deg", "deg"), ("_s", "s"), ("_hz", "Hz"), ("_Nm", "N m"), ("_m", "m"),
                 ("_pct", "%"))


def axis_unit(key: str) -> tuple[str, str]:
    """(unit, description) of the axis ``key``, from the scenario's own documentation of the key
    (``servo.lag_s``: "s"); a gain of ``controller.params`` has the unit its controller gives it."""
    from auvmj import scenario as scenarios

    table, _, name = key.rpartition(".")
    doc = ""
    if table == "reference":
        doc = getattr(scenarios, "REFERENCE_CHECKS", {}).get(name, (None, ""))[1]
    elif table != "controller.params":
        node: Any = getattr(scenarios, "Scenario", None)
        for part in key.split("."):
            f = {f.name: f for f in dataclasses.fields(node)}.get(part) if dataclasses.is_dataclass(node) else None
            if f is None:
                doc = ""
                break
            doc = f.metadata.get("doc", "")
            node = f.default_factory if f.default_factory is not dataclasses.MISSING else None
    unit = re.split(r"[,;]", doc)[0].strip() if doc else ""
    if not unit or unit == "servo model":  # [mode]'s doc is no unit
        unit = next((u for suffix, u in _SUFFIX_UNITS if name.endswith(suffix)), "")
    return unit, f"campaign axis {key}" + (f": {doc}" if doc else "")


def _field(name: str, kind, unit: str, description: str, nullable: bool = True) -> pa.Field:
    return pa.field(name, kind, nullable=nullable, metadata={"unit": unit, "description": description})


def schema(campaign) -> pa.Schema:
    def ours(name, kind, nullable=True):
        return _field(name, kind, *COLUMNS[name], nullable=nullable)

    fields = [ours("episode", pa.int64(), False), ours("controller", pa.string(), False),
              ours("seed", pa.int64(), False)]
    fields += [_field(a.key, pa.float64() if a.numeric else pa.string(), *axis_unit(a.key)) for a in campaign.axes]
    fields += [ours("step_rad", pa.float64())]
    fields += [ours(m, pa.bool_() if m in BOOL_METRICS else pa.string() if m in TEXT_METRICS else pa.float64())
               for m in METRICS]
    fields += [ours("itae_normalised", pa.float64()), ours("saturated", pa.bool_()), ours("passed", pa.bool_()),
               ours("status", pa.string(), False), ours("message", pa.string()), ours("linear_stable", pa.bool_())]
    return pa.schema(fields, metadata={"auvmj.campaign": campaign.fingerprint})


def checksum(t: pa.Table) -> str:
    """sha256 of a table's rows as canonical JSON (floats by repr): independent of the Parquet encoding."""
    text = json.dumps(t.to_pydict(), sort_keys=True, allow_nan=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def table(campaign, rows: list[dict[str, Any]]) -> pa.Table:
    s = schema(campaign)
    columns = {}
    for f in s:
        values = [r.get(f.name) for r in rows]
        if pa.types.is_string(f.type):
            values = [None if v is None else str(v) for v in values]
        columns[f.name] = pa.array(values, type=f.type)
    return pa.Table.from_pydict(columns, schema=s)


class CorruptPartError(InputError):
    """A part file of ``results/`` that this campaign did not write as it is (the message names it)."""


class ResultsDir:
    """``DIR``: its manifest, its part files and the finished batches."""

    def __init__(self, out: str | Path) -> None:
        self.root = Path(out)
        self.parts = self.root / "results"

    def _where(self, name: str) -> str:
        return repr(str(self.root / name))

    def open(self, campaign, *, resume: bool, source: str = "") -> set[int]:
        """Create or reopen the directory for ``campaign``; the batch numbers already finished (each
        part verified on ``resume``: :meth:`verify`)."""
        manifest = self.root / MANIFEST
        if manifest.exists() or manifest.is_symlink():
            held = self._manifest()
            if held.get("fingerprint") != campaign.fingerprint:
                raise InputError(f"--out {str(self.root)!r} holds another campaign ({held.get('name')!r}, spec "
                                 f"{held.get('fingerprint')}); this spec is {campaign.fingerprint}: "
                                 "give another --out" + (" (the spec changed since it started)" if resume else ""))
            if not resume:
                raise InputError(f"--out {str(self.root)!r} already holds this campaign: give --resume to continue it "
                                 "or another --out")
            if not self.parts.is_dir():
                raise InputError(f"--out {str(self.root)!r}: {str(self.parts)!r} is missing or not a directory")
            for stale in self.parts.glob(".*"):  # temporaries of batches that were in flight
                if stale.is_file():
                    stale.unlink()
            return self.verify(campaign)
        if self.root.exists() and (not self.root.is_dir() or any(self.root.iterdir())):
            raise InputError(f"--out {str(self.root)!r} is not empty and holds no campaign: give a new directory")
        self._create(campaign)
        return set()

    def _manifest(self) -> dict[str, Any]:
        manifest = self.root / MANIFEST
        try:
            held = json.loads(manifest.read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"--out {str(self.root)!r}: unreadable {MANIFEST}: {exc}") from None
        if not isinstance(held, dict) or not isinstance(held.get("fingerprint"), str):
            raise InputError(f"--out {str(self.root)!r}: {MANIFEST} is not a campaign manifest (a JSON object with "
                             f"its fingerprint), it holds {_short(held)}")
        return held

    def _create(self, campaign) -> None:
        """The directory with its manifest, spec and base scenario, made whole beside ``DIR`` and renamed
        into place: until the rename nothing is at ``DIR``, and a failure removes the temporary one. An
        existing empty ``DIR`` (``--out .``) is filled in place instead, the manifest last, and emptied
        again on a failure."""
        from auvmj.outputs import deferred

        files = ((BASE_FILE, base_toml(campaign)), (SPEC_FILE, spec_toml(campaign)),
                 (MANIFEST, json.dumps({"name": campaign.name, "fingerprint": campaign.fingerprint,
                                        "episodes": campaign.episodes, "batch_size": campaign.batch_size,
                                        "batches": campaign.batch_count, "spec": SPEC_FILE, "base": BASE_FILE},
                                       indent=2) + "\n"))
        in_place = self.root.is_dir()
        temporary = None
        try:
            if in_place:
                temporary = self.root
            else:
                parent = self.root.absolute().parent
                parent.mkdir(parents=True, exist_ok=True)
                with deferred():  # the temporary directory is recorded before a signal can unwind
                    temporary = Path(tempfile.mkdtemp(dir=parent, prefix=f".{self.root.name}.", suffix=".partial"))
            (temporary / "results").mkdir()
            for name, text in files:
                with open(temporary / name, "w") as f:  # the whole directory is the atomic unit
                    f.write(text)
                    f.flush()
                    os.fsync(f.fileno())
            if not in_place:
                os.chmod(temporary, 0o777 & ~_umask())  # mkdtemp's 0700 made as a plain mkdir would
                os.rename(temporary, self.root)
            temporary = None
        except OSError as exc:
            raise output_error(self.root, exc, "the campaign directory") from None
        finally:
            if temporary is not None and in_place:
                for entry in ("results", *(name for name, _ in files)):
                    p = temporary / entry
                    shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
            elif temporary is not None:
                shutil.rmtree(temporary, ignore_errors=True)

    def verify(self, campaign) -> set[int]:
        """The batch numbers of the parts in ``results/``, each read and checked: a name of the form
        ``part-NNNNNN.parquet`` for a batch of the campaign, Parquet with the campaign's schema, its
        fingerprint and batch number, the episodes of that batch, and rows whose checksum matches.
        Anything else is a :class:`CorruptPartError` naming the file."""
        done = set()
        for path in sorted(self.parts.iterdir()):
            if path.name.startswith("."):
                continue
            done.add(self._verified(campaign, path))
        return done

    def _verified(self, campaign, path: Path) -> int:
        def refuse(why: str) -> CorruptPartError:
            return CorruptPartError(f"--resume: {str(path)!r} {why}; remove it to run its batch again")

        m = PART.fullmatch(path.name)
        if m is None or not path.is_file():
            raise refuse("is not a part file of a campaign (part-NNNNNN.parquet)")
        batch = int(m.group(1))
        if batch >= campaign.batch_count:
            raise refuse(f"is batch {batch}, beyond this campaign's {campaign.batch_count} batches")
        try:
            t = pq.read_table(path)
        except (OSError, pa.ArrowException, ValueError) as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise refuse(f"cannot be read as Parquet (truncated, empty or another kind of file: {first})") from None
        meta = t.schema.metadata or {}
        if meta.get(b"auvmj.campaign") != campaign.fingerprint.encode():
            held = meta.get(b"auvmj.campaign", b"none").decode(errors="replace")
            raise refuse(f"belongs to another campaign (spec {held}; this one is {campaign.fingerprint})")
        if not t.schema.equals(schema(campaign), check_metadata=False) or \
                meta.get(b"auvmj.batch") != str(batch).encode():
            raise refuse("does not have this campaign's schema and batch number")
        episodes = t.column("episode").to_pylist()
        if episodes != list(campaign.batch(batch)):
            raise refuse(f"does not hold the episodes of batch {batch}")
        if meta.get(b"auvmj.checksum") != checksum(t.replace_schema_metadata(None)).encode():
            raise refuse("was changed after it was written (its checksum does not match its rows)")
        return batch

    def finished(self) -> set[int] | None:
        """The batch numbers whose part file is written (by name); None before the directory holds a campaign."""
        if not (self.root / MANIFEST).is_file():
            return None
        return {int(m.group(1)) for p in self.parts.glob("part-*.parquet") if (m := PART.fullmatch(p.name))}

    def write(self, campaign, batch: int, rows: list[dict[str, Any]]) -> None:
        final = self.parts / f"part-{batch:06d}.parquet"
        rows_table = table(campaign, rows)
        rows_table = rows_table.replace_schema_metadata({
            **rows_table.schema.metadata, "auvmj.batch": str(batch), "auvmj.checksum": checksum(rows_table)})
        atomic_write(final, lambda f: pq.write_table(rows_table, f))

    def read(self, campaign) -> pa.Table:
        """Every row so far, sorted by episode."""
        import pyarrow.dataset as ds

        t = ds.dataset(self.parts, format="parquet", schema=schema(campaign)).to_table()
        return t.sort_by("episode")


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def base_toml(campaign) -> str:
    """The campaign's base scenario as a scenario file (no controller: each episode names its own)."""
    from auvmj import scenario as scenarios

    s = scenarios.from_dict(json.loads(json.dumps(campaign.base)), source="campaign [base]", base_dir=None)
    return (f"# The base scenario of campaign {campaign.name!r} (spec {campaign.fingerprint}), resolved: every "
            "key, each episode's axes\n# set on top of it, its seed from the campaign. Units: see auvmj.scenario.\n"
            + s.to_toml())


def spec_toml(campaign) -> str:
    """The campaign as resolved: its table, ``[base] scenario = "base.toml"``, the axes and criteria."""
    import tomli_w

    head = {"name": campaign.name, "controllers": list(campaign.controllers), "samples": campaign.samples,
            "seed": campaign.seed, "batch_size": campaign.batch_size}
    axes = {a.key: list(a.params) if a.is_grid else {a.kind: list(a.params)} for a in campaign.axes}
    criteria = {c.metric: {c.bound: c.value} for c in campaign.criteria}
    data = {"campaign": head, "base": {"scenario": BASE_FILE}, "axes": axes, "criteria": criteria}
    files = "".join(f"#   {ref}  sha256 {h}\n" for ref, h in zip(campaign.files, campaign.sources))
    return (f"# Campaign {campaign.name!r} as resolved (spec {campaign.fingerprint}): {campaign.episodes} episodes in "
            f"{campaign.batch_count} batches.\n" + (f"# Controller files:\n{files}" if files else "")
            + tomli_w.dumps({k: v for k, v in data.items() if v}))


def _atomic_write(path: Path, text: str) -> None:
    atomic_write(path, lambda f: f.write(text.encode()))

"""A campaign's results: a Parquet dataset in ``DIR/results/``, one part file per finished batch.

Each part is written whole to a temporary name starting with ``.`` (readers such as
``pyarrow.dataset`` and DuckDB's globs skip it) and renamed into place, so a crash loses at most the
batches in flight and never leaves a half-written part. Every part has the one explicit schema of
:func:`schema` (a column that is null throughout one batch keeps its type). One row per episode:
``episode``, ``controller``, ``seed``, one column per axis (its dotted name), every metric (null
where the run does not define it), ``saturated``, ``passed`` (null without criteria), ``status``
(``ok`` | ``diverged`` | ``error``), ``message`` and ``linear_stable``.

``DIR/campaign.json`` records the spec's fingerprint: ``--resume`` refuses a changed spec, and a
directory holding another campaign is refused.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from auvmj.errors import InputError
from auvmj.linear.metrics import StepMetrics, TrackingMetrics
from auvmj.outputs import atomic_write

_FIELDS = [f for f in (*dataclasses.fields(StepMetrics), *dataclasses.fields(TrackingMetrics)) if f.name != "window_s"]
METRICS: tuple[str, ...] = tuple(f.name for f in _FIELDS)
# column types from the metrics' own annotations: flags, texts (why a figure is missing), numbers
BOOL_METRICS = tuple(f.name for f in _FIELDS if str(f.type).split(" |")[0] == "bool")
TEXT_METRICS = tuple(f.name for f in _FIELDS if str(f.type).split(" |")[0] == "str")
STATUSES = ("ok", "diverged", "error")
MANIFEST = "campaign.json"


def schema(campaign) -> pa.Schema:
    fields = [pa.field("episode", pa.int64(), nullable=False), pa.field("controller", pa.string(), nullable=False),
              pa.field("seed", pa.int64(), nullable=False)]
    fields += [pa.field(a.key, pa.float64() if a.numeric else pa.string()) for a in campaign.axes]
    fields += [pa.field(m, pa.bool_() if m in BOOL_METRICS else pa.string() if m in TEXT_METRICS else pa.float64())
               for m in METRICS]
    fields += [pa.field("saturated", pa.bool_()), pa.field("passed", pa.bool_()),
               pa.field("status", pa.string(), nullable=False), pa.field("message", pa.string()),
               pa.field("linear_stable", pa.bool_())]
    return pa.schema(fields, metadata={"auvmj.campaign": campaign.fingerprint})


def table(campaign, rows: list[dict[str, Any]]) -> pa.Table:
    s = schema(campaign)
    columns = {}
    for f in s:
        values = [r.get(f.name) for r in rows]
        if pa.types.is_string(f.type):
            values = [None if v is None else str(v) for v in values]
        columns[f.name] = pa.array(values, type=f.type)
    return pa.Table.from_pydict(columns, schema=s)


class ResultsDir:
    """``DIR``: its manifest, its part files and the finished batches."""

    def __init__(self, out: str | Path) -> None:
        self.root = Path(out)
        self.parts = self.root / "results"

    def open(self, campaign, *, resume: bool, source: str) -> set[int]:
        """Create or reopen the directory for ``campaign``; the batch numbers already finished."""
        manifest = self.root / MANIFEST
        if manifest.exists():
            try:
                held = json.loads(manifest.read_text())
            except (OSError, ValueError) as exc:
                raise InputError(f"--out {str(self.root)!r}: unreadable {MANIFEST}: {exc}") from None
            if held.get("fingerprint") != campaign.fingerprint:
                raise InputError(f"--out {str(self.root)!r} holds another campaign ({held.get('name')!r}, spec "
                                 f"{held.get('fingerprint')}); this spec is {campaign.fingerprint}: "
                                 "give another --out" + (" (the spec changed since it started)" if resume else ""))
            if not resume:
                raise InputError(f"--out {str(self.root)!r} already holds this campaign: give --resume to continue it "
                                 "or another --out")
        else:
            if self.root.exists() and any(self.root.iterdir()):
                raise InputError(f"--out {str(self.root)!r} is not empty and holds no campaign: give a new directory")
            self.parts.mkdir(parents=True, exist_ok=True)
            _atomic_write(manifest, json.dumps({"name": campaign.name, "fingerprint": campaign.fingerprint,
                                                "episodes": campaign.episodes,
                                                "batch_size": campaign.batch_size}, indent=2) + "\n")
        self.parts.mkdir(parents=True, exist_ok=True)
        for stale in self.parts.glob(".*"):  # temporaries of batches that were in flight
            stale.unlink()
        return self.finished()

    def finished(self) -> set[int] | None:
        """The batch numbers whose part file is written; None before the directory holds a campaign."""
        if not (self.root / MANIFEST).is_file():
            return None
        return {int(p.stem.removeprefix("part-")) for p in self.parts.glob("part-*.parquet")}

    def write(self, campaign, batch: int, rows: list[dict[str, Any]]) -> None:
        final = self.parts / f"part-{batch:06d}.parquet"
        rows_table = table(campaign, rows)
        atomic_write(final, lambda f: pq.write_table(rows_table, f))

    def read(self, campaign) -> pa.Table:
        """Every row so far, sorted by episode."""
        import pyarrow.dataset as ds

        t = ds.dataset(self.parts, format="parquet", schema=schema(campaign)).to_table()
        return t.sort_by("episode")


def _atomic_write(path: Path, text: str) -> None:
    atomic_write(path, lambda f: f.write(text.encode()))

"""What a campaign's rows say: ``DIR/summary.json`` and ``DIR/report.md`` with PNG plots.

Per controller: counts by status; the pass rate over all episodes (an error or a divergence fails)
with its 95 % Wilson score interval (Wilson 1927; Agresti & Coull 1998, z = 1.96); the 5th, 50th and
95th percentiles of each metric over the rows where it is defined, with that count; and, for each
pair of controllers, the differences of each metric on the same draws (same grid point and sample:
the campaign's common random numbers), where both are defined. The worst episodes (failed first,
then the largest ITAE per radian of step, ``itae_normalised``, so that a large step is not worse
for being large) each get a resolved scenario file in ``DIR/worst/`` and the ``auvmj run
--scenario`` command that reproduces them.

The plots name each quantity with its unit (:data:`auvmj.campaign.results.COLUMNS`), draw the
criteria's bounds, give each controller its own marker and line style, offset side by side so
that identical curves stay visible, show the pass rates' 95 % Wilson intervals, and keep their
legends outside the axes.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from auvmj.campaign.results import BOOL_METRICS, COLUMNS, METRICS, STATUSES, TEXT_METRICS, axis_unit
from auvmj.campaign.spec import Campaign
from auvmj.outputs import atomic_write

Z95 = 1.959963984540054  # two-sided 95 % normal quantile
PLOTTED = ("overshoot_pct", "settling_time_s", "itae_normalised")
LABELS = {"overshoot_pct": "overshoot", "settling_time_s": "settling time to 2 %",
          "itae_normalised": "ITAE per rad of step"}
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
LINESTYLES = ("-", "--", "-.", ":")
WORST = 5
BINS = 5


def wilson_interval(passes: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """The Wilson score interval of a binomial proportion; None for n = 0."""
    if n == 0:
        return None
    p = passes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    low = 0.0 if passes == 0 else max(0.0, centre - half)  # exact at the ends, not rounded to 1e-17
    high = 1.0 if passes == n else min(1.0, centre + half)
    return low, high


def _percentiles(values: np.ndarray) -> dict[str, Any]:
    values = values[np.isfinite(values)]
    if values.size == 0:
        return {"n": 0, "p5": None, "p50": None, "p95": None}
    p5, p50, p95 = np.percentile(values, [5, 50, 95])
    return {"n": int(values.size), "p5": float(p5), "p50": float(p50), "p95": float(p95)}


def _column(t: pa.Table, name: str) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in t.column(name).to_pylist()], dtype=float)


def summarize(campaign: Campaign, t: pa.Table) -> dict[str, Any]:
    nc = len(campaign.controllers)
    controllers: dict[str, Any] = {}
    columns = {m: _column(t, m) for m in (*METRICS, "itae_normalised") if m not in BOOL_METRICS + TEXT_METRICS}
    episode = np.asarray(t.column("episode").to_pylist())
    cid = np.asarray(t.column("controller").to_pylist())
    status = np.asarray(t.column("status").to_pylist())
    passed = t.column("passed").to_pylist()
    for c in campaign.controllers:
        mine = cid == c
        counts = {s: int(np.sum(status[mine] == s)) for s in STATUSES}
        entry: dict[str, Any] = {"episodes": int(mine.sum()), "status": counts}
        if campaign.criteria:
            n = int(mine.sum())
            k = sum(1 for p, m in zip(passed, mine) if m and p)
            interval = wilson_interval(k, n)
            entry["pass_rate"] = k / n if n else None
            entry["pass_rate_95"] = list(interval) if interval else None
        entry["metrics"] = {m: _percentiles(v[mine]) for m, v in columns.items()}
        controllers[c] = entry
    paired: dict[str, Any] = {}
    draw = episode // nc
    for i, a in enumerate(campaign.controllers):
        for b in campaign.controllers[i + 1:]:
            ia = {d: k for k, d in enumerate(draw) if cid[k] == a}
            ib = {d: k for k, d in enumerate(draw) if cid[k] == b}
            common = sorted(set(ia) & set(ib))
            ka = np.array([ia[d] for d in common], dtype=int)
            kb = np.array([ib[d] for d in common], dtype=int)
            paired[f"{b} - {a}"] = {m: _percentiles(v[kb] - v[ka]) if common else _percentiles(np.array([]))
                                    for m, v in columns.items()}
    out: dict[str, Any] = {
        "campaign": campaign.name,
        "fingerprint": campaign.fingerprint,
        "episodes": int(t.num_rows),
        "criteria": [{"metric": c.metric, c.bound: c.value} for c in campaign.criteria],
        "units": {m: COLUMNS[m][0] for m in columns},  # of the metrics' percentiles and differences
        "controllers": controllers,
        "paired_differences": paired,
    }
    return out


def _worst(campaign: Campaign, t: pa.Table) -> list[dict[str, Any]]:
    rows = t.to_pylist()

    def badness(r):
        failed = r["passed"] is False or r["status"] != "ok"
        itae = r["itae_normalised"] if r.get("itae_normalised") is not None else math.inf
        return (not failed, -itae, r["episode"])

    return sorted(rows, key=badness)[:WORST]


def write_report(campaign: Campaign, t: pa.Table, out: str | Path, summary: dict[str, Any]) -> None:
    from auvmj.report import pyplot

    plt = pyplot()

    root = Path(out)
    _write_text(root / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    lines = [f"# Campaign {campaign.name}", "", f"{t.num_rows} episodes, spec {campaign.fingerprint}.", ""]
    lines += ["| controller | ok | diverged | error | pass rate (95 % CI) |", "|---|---|---|---|---|"]
    for c, e in summary["controllers"].items():
        pr = "-" if "pass_rate" not in e or e["pass_rate"] is None else \
            f"{e['pass_rate']:.3f} ({e['pass_rate_95'][0]:.3f}-{e['pass_rate_95'][1]:.3f})"
        s = e["status"]
        lines.append(f"| {c} | {s['ok']} | {s['diverged']} | {s['error']} | {pr} |")
    cid = np.asarray(t.column("controller").to_pylist())
    _save(distributions_figure(plt, campaign, t, cid), root / "distributions.png")
    lines += ["", "![distributions](distributions.png)", ""]
    if campaign.criteria:
        for a in campaign.axes:
            if a.numeric:
                name = f"pass_rate_{a.key.replace('.', '_')}.png"
                _save(pass_rate_figure(plt, campaign, t, cid, a), root / name)
                lines += [f"![pass rate against {a.key}]({name})", ""]
    units = ", ".join(f"{m} {COLUMNS[m][0]}" for m in (*METRICS, "itae_normalised") if COLUMNS[m][0])
    lines += [f"Units: {units}. Every column's unit and description are in the Parquet field metadata.", ""]
    worst_dir = root / "worst"
    worst_dir.mkdir(exist_ok=True)
    lines += ["## Worst episodes", ""]
    for r in _worst(campaign, t):
        d = campaign.draw(r["episode"])
        path = worst_dir / f"episode-{r['episode']}.toml"
        try:
            text = campaign.scenario(d).to_toml()
        except Exception as exc:  # noqa: BLE001 - a value the vehicle cannot take has no scenario
            command = f"(no scenario: {exc})"
        else:
            _write_text(path, text)
            command = f"`auvmj run --scenario {path}`"
        axes_text = ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in d.values.items())
        itae = "-" if r.get("itae_normalised") is None else f"{r['itae_normalised']:.4g} s^2"
        lines.append(f"- episode {r['episode']} ({r['controller']}, {r['status']}, ITAE per rad of step {itae}; "
                     f"{axes_text}): "
                     f"{command}")
    _write_text(root / "report.md", "\n".join(lines) + "\n")


def _label(name: str) -> str:
    unit = COLUMNS[name][0] if name in COLUMNS else ""
    return f"{LABELS.get(name, name)} ({unit})" if unit and unit != "1" else LABELS.get(name, name)


def _style(i: int) -> dict[str, Any]:
    return {"marker": MARKERS[i % len(MARKERS)], "linestyle": LINESTYLES[i % len(LINESTYLES)]}


def _criterion_lines(ax, campaign: Campaign, metric: str, horizontal: bool = True) -> None:
    for c in campaign.criteria:
        if c.metric != metric:
            continue
        for value in ((c.value, -c.value) if c.bound == "max_abs" else (c.value,)):
            ax.axhline(value, color="tab:red", linewidth=1, linestyle="--", label=f"criterion: {c.bound} {c.value:g}")


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    try:
        _write_figure(fig, path)
    finally:
        plt.close(fig)


def _tick_label(controller: str, width: int = 14) -> str:
    """A controller's id as a tick label: a long ``file.py:Class`` broken after its colon (two lines), so
    that neighbouring ids do not run into each other."""
    if len(controller) > width and ":" in controller:
        head, tail = controller.rsplit(":", 1)
        return f"{head}:\n{tail}"
    return controller


def distributions_figure(plt, campaign: Campaign, t: pa.Table, cid: np.ndarray):
    """A box per controller for each plotted metric, every episode's value on top (so that a few
    values or identical ones are seen), the criterion's bound as a dashed line."""
    n = len(campaign.controllers)
    fig, axes = plt.subplots(1, len(PLOTTED), figsize=(4.2 * len(PLOTTED), 3.6 + 0.12 * n))
    for ax, m in zip(np.atleast_1d(axes), PLOTTED):
        v = _column(t, m)
        data = [v[(cid == c) & np.isfinite(v)] for c in campaign.controllers]
        labels = [_tick_label(c) for c in campaign.controllers]
        ax.boxplot([d if d.size else [np.nan] for d in data], tick_labels=labels, showfliers=False)
        rng = np.random.default_rng(0)  # a fixed jitter: the same figure every time
        for i, d in enumerate(data):
            ax.plot(1 + i + rng.uniform(-0.15, 0.15, d.size), d, linestyle="none", marker=MARKERS[i % len(MARKERS)],
                    markersize=3, alpha=0.5, color=f"C{i}")
        _criterion_lines(ax, campaign, m)
        counts = ", ".join(str(d.size) for d in data)
        ax.set_title(f"{_label(m)}\nper controller (n = {counts})", fontsize=9)
        ax.set_ylabel(_label(m))
        ax.tick_params(axis="x", labelrotation=30 if n > 3 else 0, labelsize=8)
        if any(c.metric == m for c in campaign.criteria):
            two_lines = any("\n" in label for label in labels)  # the legend below the tick labels, however tall
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.18 - 0.05 * (n > 3) - 0.07 * two_lines),
                      frameon=False)
    fig.tight_layout()
    return fig


def pass_rate_figure(plt, campaign: Campaign, t: pa.Table, cid: np.ndarray, axis):
    """Each controller's pass rate against one axis (grid values, or quantile bins of a random axis),
    with its 95 % Wilson interval; the controllers offset side by side, each its own marker and line."""
    passed = np.array([bool(p) for p in t.column("passed").to_pylist()])
    x = _column(t, axis.key)
    discrete = axis.is_grid or axis.kind == "choice"
    edges = np.unique(x[np.isfinite(x)]) if discrete else np.quantile(x[np.isfinite(x)], np.linspace(0, 1, BINS + 1))
    centres = edges if discrete else (edges[:-1] + edges[1:]) / 2
    span = float(np.ptp(centres)) if centres.size > 1 else 1.0
    step = 0.02 * span  # the side-by-side offset of one controller: identical curves stay visible
    n = len(campaign.controllers)
    fig, ax = plt.subplots(figsize=(6.8, 3.6))
    for i, c in enumerate(campaign.controllers):
        mine = cid == c
        if discrete:
            groups = [mine & (x == e) for e in edges]
        else:
            k = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, BINS - 1)
            groups = [mine & (k == j) for j in range(BINS)]
        rates, low, high = [], [], []
        for g in groups:
            total = int(g.sum())
            interval = wilson_interval(int(passed[g].sum()), total)
            rate = passed[g].mean() if total else np.nan
            rates.append(rate)
            low.append(rate - interval[0] if interval else np.nan)
            high.append(interval[1] - rate if interval else np.nan)
        ax.errorbar(centres + (i - (n - 1) / 2) * step, rates, yerr=[low, high], capsize=3, label=c,
                    markersize=5, alpha=0.9, **_style(i))
    unit, _ = axis_unit(axis.key)
    ax.set_xlabel(f"{axis.key} ({unit})" if unit else axis.key)
    ax.set_ylabel("pass rate (fraction of episodes)")
    ax.set_ylim(-0.05, 1.05)
    what = "grid value" if discrete else f"{BINS} quantile bins"
    ax.set_title(f"pass rate against {axis.key} ({what}), 95 % Wilson intervals", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)  # outside the data
    fig.tight_layout()
    return fig


def _write_text(path: Path, text: str) -> None:
    """Each file of the report is written whole or not at all (:func:`auvmj.outputs.atomic_write`)."""
    atomic_write(path, lambda f: f.write(text.encode()))


def _write_figure(fig, path: Path) -> None:
    atomic_write(path, lambda f: fig.savefig(f, dpi=90, format="png"))

"""Table 1 of the paper recomputed: the plant and the five controllers, each figure beside the paper's.

Every figure here is computed from the model; :mod:`auvmj.linear.paper` supplies only the printed values
they are compared with. Where a figure does not match at the paper's printed precision, the code
looks for a reason it can establish: a coarse time grid that reproduces the printed value, the
settling band the printed settling time corresponds to, gains that break the paper's own tuning
relations, or closed-loop poles that rule the printed figure out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from auvmj.linear import paper
from auvmj.linear.closed_loop import close_loop
from auvmj.linear.feedback import positive_feedback_note
from auvmj.linear.metrics import StepMetrics, default_window, format_poles, lti_metrics
from auvmj.linear.response import tf_step
from auvmj.linear.tuning import relation_violations
from auvmj.plant import PitchPlant
from controllers import CONTROLLER_IDS, Controller, make

# Grids a plotting tool might have used (s); MATLAB's step() picks its own, typically 0.01-0.1 s here.
COARSE_GRIDS_S = (0.005, 0.01, 0.02, 0.025, 0.04, 0.05, 0.1)


@dataclass(frozen=True)
class Row:
    id: str
    title: str
    metrics: StepMetrics
    poles: np.ndarray
    reference: paper.PaperFigures
    matches: dict[str, bool]
    reasons: dict[str, list[str]]
    notes: list[str]
    transfer_functions: dict[str, dict[str, list[float]]]  # "theta", "delta": num/den, highest power first

    def to_json(self) -> dict:
        m = self.metrics
        return {
            "id": self.id,
            "title": self.title,
            "overshoot_pct": m.overshoot_pct,
            "settling_time_s": m.settling_time_s,
            "steady_state_error": m.steady_state_error,
            "itae": m.itae,
            "rise_time_s": m.rise_time_s,
            "peak_time_s": m.peak_time_s,
            "peak_deflection": None if m.peak_deflection in (None, float("inf")) else m.peak_deflection,
            "peak_deflection_unbounded": m.peak_deflection == float("inf"),
            "settled": m.settled,
            "poles": [[float(p.real), float(p.imag)] for p in self.poles],
            "transfer_functions": self.transfer_functions,
            "paper": {k: float(getattr(self.reference, k)) for k in paper.FIGURE_KEYS},
            "matches_paper": dict(self.matches),
            "reasons": {k: v for k, v in self.reasons.items() if v},
            "notes": list(self.notes),
        }


def _sampled(num, den, dt: float, window: float) -> tuple[np.ndarray, np.ndarray]:
    n = int(round(window / dt)) + 1
    return np.arange(n) * dt, tf_step(num, den, dt, n)


def _grid_overshoot(num, den, final: float, dt: float, window: float) -> float:
    _, y = _sampled(num, den, dt, window)
    along = np.sign(final) * y
    return max(0.0, 100.0 * (float(np.max(along)) - abs(final)) / abs(final))


def _grid_settling(num, den, final: float, dt: float, window: float, band: float = 0.02) -> float | None:
    """python-control / MATLAB style: the first sample after the last one outside the band."""
    t, y = _sampled(num, den, dt, window)
    outside = np.flatnonzero(np.abs(y - final) > band * abs(final))
    if outside.size == 0:
        return 0.0
    return None if outside[-1] + 1 >= t.size else float(t[outside[-1] + 1])


def _reasons(
    key: str, printed: str, num, den, m: StepMetrics, poles: np.ndarray
) -> list[str]:
    out: list[str] = []
    value = float(printed)
    window = m.window_s
    final = m.final_value
    if key == "overshoot_pct" and final != 0.0:
        for dt in COARSE_GRIDS_S:
            if paper.matches(_grid_overshoot(num, den, final, dt, window), printed):
                out.append(
                    f"a response sampled every {dt:g} s gives {printed} %: the printed peak is a "
                    "grid sample short of the true peak"
                )
                break
        pairs = [p for p in poles if p.imag > 1e-6]
        if value == 0.0 and pairs:
            p = max(pairs, key=lambda z: z.real)
            zeta = -p.real / abs(p)
            out.append(
                f"the closed loop has a complex pole pair {p.real:.4g}+-{p.imag:.4g}j "
                f"(damping ratio {zeta:.3f}), which overshoots"
            )
    elif key == "settling_time_s" and final != 0.0:
        for dt in COARSE_GRIDS_S:
            if paper.matches(_grid_settling(num, den, final, dt, window), printed):
                out.append(f"a response sampled every {dt:g} s settles (2 % band) at {printed} s")
                break
        t, y = _sampled(num, den, window / 20000, window)
        after = t >= value
        if np.any(after):
            band_pct = 100.0 * float(np.max(np.abs(y[after] - final))) / abs(final)
            if band_pct <= 10.0:  # a nearby band: a different tolerance would explain the figure
                out.append(f"the printed {printed} s is where this response enters a {band_pct:.2f} % band, not 2 %")
        slowest = max(poles, key=lambda p: p.real)
        envelope = math.log(50.0) / -slowest.real
        if m.settling_time_s is not None and envelope > 1.2 * value:
            pole = f"{slowest.real:.4g}" + ("" if abs(slowest.imag) < 1e-9 else f"+-{abs(slowest.imag):.4g}j")
            out.append(
                f"the slowest closed-loop pole {pole} decays to 2 % only after "
                f"ln(50)/{-slowest.real:.4g} = {envelope:.3g} s"
            )
    elif key == "steady_state_error":
        out.append(
            f"1 - T(0) = {m.steady_state_error:.6f} exactly from the DC gain; the printed {printed} "
            "is not a rounding of it"
        )
    return out


def build_row(row_id: str, plant: PitchPlant, controller: Controller | None) -> Row:
    reference = paper.TABLE_1[row_id]
    if controller is None:
        num, den = plant.num, plant.den
        m = lti_metrics(num, den, amplitude=1.0)
        poles = plant.poles
        title = "open-loop plant"
        notes: list[str] = []
        tfs = {"theta": {"num": list(map(float, num)), "den": list(map(float, den))}}
    else:
        loop = close_loop(plant, controller)
        num, den = loop.theta_num, loop.den
        poles = loop.poles
        m = loop.metrics(amplitude=1.0, window=default_window(poles))
        title = controller.title
        tfs = {
            "theta": {"num": list(map(float, loop.theta_num)), "den": list(map(float, loop.den))},
            "delta": {"num": list(map(float, loop.delta_num)), "den": list(map(float, loop.den))},
        }
        notes = relation_violations(plant, controller)
        positive = positive_feedback_note(plant, controller)
        if positive is not None:
            notes.append(positive)
        if m.peak_deflection == float("inf"):
            notes.append("ideal derivative: the stern-plane command contains an impulse at the step")
    matches = {k: paper.matches(getattr(m, k), getattr(reference, k)) for k in paper.FIGURE_KEYS}
    reasons = {
        k: ([] if matches[k] else _reasons(k, getattr(reference, k), num, den, m, poles))
        for k in paper.FIGURE_KEYS
    }
    if not m.settled:
        reasons["settling_time_s"].insert(0, m.describe_settling())
    return Row(row_id, title, m, poles, reference, matches, reasons, notes, tfs)


def build_table(
    plant: PitchPlant, overrides: Mapping[str, Mapping[str, float]] | None = None
) -> list[Row]:
    """The plant row and one row per controller (paper gains, overridden by ``overrides[id]``)."""
    overrides = overrides or {}
    rows = [build_row("plant", plant, None)]
    for cid in CONTROLLER_IDS:
        rows.append(build_row(cid, plant, make(cid, **dict(overrides.get(cid, {})))))
    return rows


def _fmt(value: float | None, printed: str) -> str:
    if value is None:
        return "n/a"
    return f"{value:.{max(4, paper.decimals(printed) + 1)}f}"


def format_table(rows: list[Row], plant: PitchPlant) -> str:
    lines = [
        f"Table 1 recomputed: plant G(s) = {plant}, unit step, 2 % settling band",
        "'*' marks a figure that does not match the paper at the paper's printed precision;",
        "peak cmd: the largest stern-plane command (rad per rad of step; n/a for the plant, which has no command).",
        "",
        f"{'id':<7}{'controller':<28}{'OS (%)':>10} {'paper':>7}  {'Ts (s)':>10} {'paper':>7}  "
        f"{'e_ss':>10} {'paper':>8}  {'ITAE':>8}  {'peak cmd':>9}",
    ]
    for r in rows:
        m, ref = r.metrics, r.reference
        cells = []
        for key, width, pw in (("overshoot_pct", 10, 7), ("settling_time_s", 10, 7), ("steady_state_error", 10, 8)):
            printed = getattr(ref, key)
            value = getattr(m, key)
            text = _fmt(value, printed) if not (key == "settling_time_s" and not m.settled) else "unsettled"
            mark = " " if r.matches[key] else "*"
            cells.append(f"{text:>{width}}{mark}{printed:>{pw}}")
        peak = m.peak_deflection
        peak_text = "n/a" if peak is None else ("impulse" if peak == float("inf") else f"{peak:.3f}")
        lines.append(f"{r.id:<7}{r.title:<28}" + "  ".join(cells) + f"  {m.itae:>8.4f}  {peak_text:>9}")
    details = [(r, k, msg) for r in rows for k in paper.FIGURE_KEYS for msg in r.reasons[k]]
    notes = [(r, n) for r in rows for n in r.notes]
    if details or notes:
        lines += ["", "Where the model and the paper differ:"]
        names = {"overshoot_pct": "overshoot", "settling_time_s": "settling time", "steady_state_error": "e_ss"}
        for r in rows:
            for k in paper.FIGURE_KEYS:
                if not r.matches[k]:
                    got = getattr(r.metrics, k)
                    shown = "unsettled" if got is None else f"{got:.6g}"
                    why = "; ".join(r.reasons[k]) or "no reason found by the code"
                    lines.append(f"  {r.id} {names[k]}: model {shown}, paper {getattr(r.reference, k)}: {why}")
            for n in r.notes:
                lines.append(f"  {r.id}: {n}")
    lines += ["", "Closed-loop poles:"]
    for r in rows:
        lines.append(f"  {r.id:<7}{format_poles(r.poles)}")
    return "\n".join(lines)

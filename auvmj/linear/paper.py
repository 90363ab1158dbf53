"""The paper's printed figures, kept as strings so their printed precision is known.

These are reference values only: results are computed by the model and compared against them, never
taken from here. Source: G. A. Hassaan, "Autonomous Vehicles Control, Part X: Underwater Vehicle Pitch
Angle Control using PD-I, I-PD Controllers and I-First Order, I-Second Order Compensators Compared with
a PD Controller" (2025): Table 1, and section II (Fig. 1 comments) for the open-loop plant.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperFigures:
    overshoot_pct: str
    settling_time_s: str
    steady_state_error: str
    where: str


TABLE_1: dict[str, PaperFigures] = {
    "plant": PaperFigures("0", "2.40", "1.11447", "section II, Fig. 1 comments"),
    "pd_i": PaperFigures("0", "1.3045", "0", "Table 1"),
    "i_pd": PaperFigures("0", "1.085", "0", "Table 1"),
    "i_1st": PaperFigures("1.047", "1.213", "0", "Table 1"),
    "i_2nd": PaperFigures("0.502", "3.877", "0", "Table 1"),
    "pd": PaperFigures("0", "2.187", "1.0308", "Table 1"),
}

FIGURE_KEYS = ("overshoot_pct", "settling_time_s", "steady_state_error")


def decimals(printed: str) -> int:
    """Number of decimals a printed figure carries ("1.047" -> 3, "0" -> 0)."""
    return len(printed.split(".", 1)[1]) if "." in printed else 0


def matches(computed: float | None, printed: str) -> bool:
    """True when ``computed`` rounds to the printed figure at the figure's own precision."""
    if computed is None:
        return False
    return round(float(computed), decimals(printed)) == round(float(printed), decimals(printed))

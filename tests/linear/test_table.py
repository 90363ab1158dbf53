"""Table 1 recomputed: what reproduces the paper, what does not, and that the report says which."""

import json
import math

import pytest

from auvmj.cli import main
from auvmj.linear import paper
from auvmj.linear.table import build_table
from auvmj.plant import PAPER_PLANT


@pytest.fixture(scope="module")
def rows():
    return {r.id: r for r in build_table(PAPER_PLANT)}


def test_pd_i_is_the_critically_damped_loop_of_eq_6(rows):
    # After cancellation the loop is wn^2 / (s^2 + 2 wn s + wn^2) with 2 wn = a1 - z (eq. 6).
    wn = (PAPER_PLANT.a1 + PAPER_PLANT.slowest_real_pole()) / 2.0
    m = rows["pd_i"].metrics
    assert m.settling_time_s == pytest.approx(5.8335 / wn, rel=1e-3)
    assert all(rows["pd_i"].matches.values())


@pytest.mark.parametrize("rid", ["pd_i", "i_1st", "i_2nd"])
def test_rows_that_reproduce_the_papers_settling_and_error(rid, rows):
    r = rows[rid]
    assert r.matches["settling_time_s"] and r.matches["steady_state_error"]
    assert r.metrics.settling_time_s == pytest.approx(float(r.reference.settling_time_s), abs=1e-3)


def test_i_2nd_matches_table_1_exactly(rows):
    assert all(rows["i_2nd"].matches.values())


def test_pd_steady_state_error_is_the_dc_gain(rows):
    # closed loop T(0) = b K_pc / (a0 + b K_pc); the paper's 1.0308 reproduces
    t0 = PAPER_PLANT.b * 0.2604 / (PAPER_PLANT.a0 + PAPER_PLANT.b * 0.2604)
    assert rows["pd"].metrics.steady_state_error == pytest.approx(1.0 - t0, rel=1e-9)
    assert rows["pd"].matches["steady_state_error"]


def test_mismatches_are_marked_with_a_reason(rows):
    ipd = rows["i_pd"]
    assert not ipd.matches["overshoot_pct"] and not ipd.matches["settling_time_s"]
    assert any("damping ratio" in why for why in ipd.reasons["overshoot_pct"])
    assert any("slowest closed-loop pole" in why for why in ipd.reasons["settling_time_s"])
    assert not any("band" in why for why in ipd.reasons["settling_time_s"])  # 39 % is no near-miss tolerance
    # the plant's step deviates from its final value by (p2 e^(-p1 t) - p1 e^(-p2 t)) / (p2 - p1)
    p1, p2 = -PAPER_PLANT.poles.real
    band = 100 * (p2 * math.exp(-p1 * 2.40) - p1 * math.exp(-p2 * 2.40)) / (p2 - p1)
    assert any(f"{band:.2f} % band" in why for why in rows["plant"].reasons["settling_time_s"])
    assert any("eq. 5" in n for n in ipd.notes)
    assert not rows["plant"].matches["steady_state_error"]
    # the 1.047 % overshoot of the I-1st is a grid artefact the code can show
    assert any("sampled every" in why for why in rows["i_1st"].reasons["overshoot_pct"])


def test_matching_uses_the_printed_precision():
    assert paper.matches(1.30445055, "1.3045")
    assert not paper.matches(1.0481, "1.047")
    assert paper.matches(3e-6, "0")
    assert not paper.matches(None, "0")


def test_table_json_has_the_documented_shape(capsys):
    assert main(["table", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["id"] for r in out["rows"]] == ["plant", "pd_i", "i_pd", "i_1st", "i_2nd", "pd"]
    for r in out["rows"]:
        for key in ("overshoot_pct", "settling_time_s", "steady_state_error", "itae"):
            assert isinstance(r[key], float) and math.isfinite(r[key])
        assert set(r["paper"]) == set(r["matches_paper"]) == set(paper.FIGURE_KEYS)
        assert all(isinstance(v, bool) for v in r["matches_paper"].values())
        tf = r["transfer_functions"]["theta"]  # its DC gain is the final value of the unit step
        assert tf["num"][-1] / tf["den"][-1] == pytest.approx(1.0 - r["steady_state_error"], abs=1e-9)


def test_table_text_marks_mismatches(capsys):
    assert main(["table"]) == 0
    text = capsys.readouterr().out
    ipd_line = next(line for line in text.splitlines() if line.startswith("i_pd "))
    assert "*" in ipd_line
    i2_line = next(line for line in text.splitlines() if line.startswith("i_2nd "))
    assert "*" not in i2_line
    assert "Where the model and the paper differ" in text


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["table", "--set", "i_pd.K_i=5"], "unstable closed loop: poles ["),
        (["table", "--set", "nope.K=1"], "unknown controller id 'nope'"),
        (["table", "--set", "pd.K_pc=inf"], "must be finite"),
        (["table", "--den", "1", "2"], "--den takes 3 numbers"),
        (["table", "--num", "0"], "b = 0"),
        (["tune", "--controller", "pd"], "cannot tune 'pd'"),
        (["tune", "--controller", "i_1st", "--bound", "i_1st.q=1:5"], "no tunable parameter 'q'"),
    ],
)
def test_bad_input_is_one_line_and_nonzero(argv, fragment, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    errors = [line for line in err.splitlines() if ": error: " in line]  # progress lines may precede it
    assert len(errors) == 1 and fragment in errors[0]
    assert "Traceback" not in err


def test_plot_writes_a_png(tmp_path, capsys):
    out = tmp_path / "fig9.png"
    assert main(["plot", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["plot", "--out", str(tmp_path / "fig9.svg")]) == 2


def test_every_cell_of_the_text_table_is_filled(capsys):
    # The plant has no stern-plane command: its cell says so rather than staying blank.
    assert main(["table"]) == 0
    lines = capsys.readouterr().out.splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("id "))
    rows = lines[header + 1: header + 7]
    assert [r.split()[0] for r in rows] == ["plant", "pd_i", "i_pd", "i_1st", "i_2nd", "pd"]
    widths = {len(r) for r in rows}
    assert widths == {len(lines[header])}, rows  # no row stops short of the last column
    assert rows[0].split()[-1] == "n/a"


@pytest.mark.parametrize("den", [["1", "-1", "2"], ["1", "1", "0"]])
def test_an_unstable_plant_names_the_flag(den, capsys):
    assert main(["table", "--num", "1", "--den", *den]) == 2
    line = capsys.readouterr().err.strip()
    assert line.startswith(f"auvmj table: error: --den {' '.join(den)}: the plant 1 / (s^2 "), line
    assert "needs a stable plant" in line and "not asymptotically stable" not in line

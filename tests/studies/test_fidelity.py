"""Linear against physical: each controller on the MuJoCo hull in ideal mode matches the linear metrics.

Tolerances (issue 4): |overshoot difference| <= 0.3 percentage points, |settling-time difference|
<= 2 % of the linear value, |steady-state-error difference| <= 0.002 of the step. The references are
the linear layer's metrics of the same controller on G(s), which are themselves checked against
analytic results and python-control in test_metrics.py.
"""

import json
import math

import pytest

from auvmj.linear.closed_loop import close_loop
from auvmj.plant import PAPER_PLANT
from auvmj.sim.episode import run_episode
from auvmj.sim.setup import step_config
from auvmj.studies.fidelity import TOLERANCES, metric_deltas, run_fidelity, within_tolerance
from controllers import CONTROLLER_IDS, make

ONE_DEG = math.radians(1.0)


@pytest.mark.parametrize("cid", CONTROLLER_IDS)
def test_ideal_mode_matches_the_linear_model(cid, ideal):
    c = make(cid)
    linear = close_loop(PAPER_PLANT, c).metrics(amplitude=ONE_DEG)
    physical = run_episode(step_config(c, ONE_DEG, duration_s=15.0, mode="ideal"), model=ideal).metrics
    assert physical.settled
    assert abs(physical.overshoot_pct - linear.overshoot_pct) <= TOLERANCES["overshoot_pct"]
    settling_tolerance = TOLERANCES["settling_time_s"] * linear.settling_time_s
    assert abs(physical.settling_time_s - linear.settling_time_s) <= settling_tolerance
    assert abs(physical.steady_state_error - linear.steady_state_error) <= TOLERANCES["steady_state_error"]
    assert within_tolerance(linear, metric_deltas(linear, physical))


def test_the_check_can_fail():
    c = make("i_1st")
    linear = close_loop(PAPER_PLANT, c).metrics(amplitude=ONE_DEG)
    slower = close_loop(PAPER_PLANT, make("i_1st", K_i=-80.0)).metrics(amplitude=ONE_DEG)
    assert not within_tolerance(linear, metric_deltas(linear, slower))


def test_realistic_mode_names_the_physical_effects(tmp_path):
    rows = run_fidelity(amplitude_rad=ONE_DEG, modes=("realistic",), controller_ids=("i_1st",), log_dir=tmp_path)
    (row,) = rows
    assert row.within_tolerance is None  # reported, not judged
    assert row.delta["overshoot_pct"] > 1.0  # the servo's lag costs damping
    assert any("servo" in cause for cause in row.causes["overshoot_pct"])
    assert row.log_path == tmp_path / "i_1st_realistic.mcap" and row.log_path.exists()


def test_fidelity_cli_json_shape(tmp_path, capsys):
    from auvmj.cli import main

    png = tmp_path / "fidelity.png"
    code = main(["fidelity", "--json", "--mode", "ideal", "--controller", "pd_i", "--log-dir", str(tmp_path),
                 "--plot", str(png)])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["amplitude_rad"] == pytest.approx(ONE_DEG)
    (row,) = out["rows"]
    assert set(row) >= {"id", "mode", "linear", "physical", "delta", "within_tolerance"}
    assert row["within_tolerance"] is True
    assert (tmp_path / "pd_i_ideal.mcap").exists()
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_fidelity_takes_gains_by_set_as_run_does(capsys):
    """``--set`` compares the changed controller: its physical row is ``auvmj run``'s with the same
    gains, its linear row python-control's loop of them; a --set for a controller not compared is refused."""
    from auvmj.cli import main

    argv = ["fidelity", "--json", "--mode", "ideal", "--controller", "i_1st", "--set", "i_1st.K_i=-60",
            "--duration", "6", "--no-logs"]
    assert main(argv) == 0
    (row,) = json.loads(capsys.readouterr().out)["rows"]
    changed = make("i_1st", K_i=-60.0)
    direct = run_episode(step_config(changed, ONE_DEG, duration_s=6.0, mode="ideal"))
    assert row["physical"]["overshoot_pct"] == pytest.approx(direct.metrics.overshoot_pct, rel=1e-6)
    assert row["physical"]["settling_time_s"] == pytest.approx(direct.metrics.settling_time_s, rel=1e-6)
    linear = close_loop(PAPER_PLANT, changed).metrics(amplitude=ONE_DEG)
    assert row["linear"]["settling_time_s"] == pytest.approx(linear.settling_time_s, rel=1e-9)
    assert main(["fidelity", "--controller", "i_1st", "--set", "pd.K_pc=1", "--no-logs"]) == 2
    assert "--set names 'pd'" in capsys.readouterr().err


@pytest.fixture(scope="module")
def main_job(tmp_path_factory):
    """``auvmj fidelity --json --log-dir DIR``, the main job with its default figures, run once for the
    tests that read it: (exit status, its JSON, DIR)."""
    import contextlib
    import io

    from auvmj.cli import main

    logs = tmp_path_factory.mktemp("fidelity-logs")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = main(["fidelity", "--json", "--log-dir", str(logs)])
    return status, json.loads(out.getvalue()), logs


def test_the_main_job_passes_end_to_end(main_job):
    status, payload, logs = main_job
    assert status == 0
    ideal = [r for r in payload["rows"] if r["mode"] == "ideal"]
    assert len(ideal) == 5 and all(r["within_tolerance"] is True for r in ideal)
    causes = " ".join(c for r in payload["rows"] for cs in r["causes"].values() for c in cs)
    assert "servo rate limit" in causes and "servo lag" in causes
    assert len(list(logs.glob("*.mcap"))) == 10


def test_the_docs_paragraph_on_what_fidelity_shows_is_what_it_computes(main_job):
    from pathlib import Path

    text = " ".join((Path(__file__).resolve().parents[2] / "docs" / "fidelity.md").read_text().split())
    start = text.index("What it shows for the paper's gains:")
    claim = text[start : text.index("Run `auvmj fidelity` for the figures", start)]
    from types import SimpleNamespace

    def row(r: dict) -> SimpleNamespace:  # the JSON row read as the FidelityRow it was written from
        return SimpleNamespace(**{**r, "linear": SimpleNamespace(**r["linear"]),
                                  "physical": SimpleNamespace(**r["physical"])})

    status, payload, _ = main_job
    assert payload["amplitude_rad"] == ONE_DEG
    rows = {(r["id"], r["mode"]): row(r) for r in payload["rows"]}
    ideal = [r for (cid, mode), r in rows.items() if mode == "ideal"]
    assert max(abs(r.delta["overshoot_pct"]) for r in ideal) <= 0.03
    assert max(abs(r.delta["settling_time_s"]) / r.linear.settling_time_s for r in ideal) <= 0.003
    real = {cid: rows[(cid, "realistic")] for cid in CONTROLLER_IDS}

    def pct(x: float) -> str:
        return f"{x:.1f} %"

    def later(r) -> str:
        return f"{100 * r.delta['settling_time_s'] / r.linear.settling_time_s:.0f} % later"

    def grows(r) -> str:
        return f"from {pct(r.linear.overshoot_pct)} to {pct(r.physical.overshoot_pct)}"

    expected = [
        f"PD-I, tuned for zero overshoot, overshoots by {pct(real['pd_i'].physical.overshoot_pct)} and settles"
        f" {later(real['pd_i'])}",
        f"the I-PD's overshoot grows {grows(real['i_pd'])}",
        f"the I-first-order compensator's {grows(real['i_1st'])}, and it settles {later(real['i_1st'])}",
        f"overshoot grows too, {grows(real['i_2nd'])}, though its settling time moves only"
        f" {100 * real['i_2nd'].delta['settling_time_s'] / real['i_2nd'].linear.settling_time_s:.0f} %",
        f"the PD, which does not overshoot, settles {later(real['pd'])}",
    ]
    for phrase in expected:
        assert phrase in claim, phrase
    assert real["pd"].physical.overshoot_pct == 0.0
    # "the servo ..., not the sampling, cause nearly all of it"
    for r in real.values():
        assert abs(r.effects["servo"]["overshoot_pct"]) >= abs(r.effects["sampling"]["overshoot_pct"])


def test_a_run_too_short_for_the_linear_response_is_said_to_be(capsys):
    # I-PD's slow pair settles in 7.1 s; 8 s of physics still carry its tail (e_ss beyond 0.002), so
    # the ideal check fails for a reason that is the duration's, not the hull's, and says so.
    from auvmj.cli import main

    assert main(["fidelity", "--controller", "i_pd", "--controller", "pd_i", "--mode", "ideal",
                 "--duration", "8", "--no-logs"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].startswith("auvmj fidelity: warning: --duration 8 s is too short for i_pd: the linear response is "
                             "still settling at its end"), err
    assert err[-1] == "auvmj fidelity: ideal mode out of tolerance for i_pd"
    assert main(["fidelity", "--controller", "i_pd", "--mode", "ideal", "--duration", "15", "--no-logs"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_report_cells_print_a_value_that_rounds_to_zero_as_zero():
    from auvmj.report import cell

    assert cell(-1e-7, ".5f") == "0.00000" and cell(-1e-7, "+.3f") == "+0.000" and cell(-1e-7, "8.4f") == "  0.0000"
    assert cell(-2e-3, ".5f") == "-0.00200" and cell(-1e-9, ".3e") == "-1.000e-09" and cell(None, ".3f") == "n/a"

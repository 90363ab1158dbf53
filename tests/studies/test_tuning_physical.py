"""Tuning on the physical vehicle (auvmj.studies.tuning_physical, ``auvmj tune --on``) and the export.

Small populations and few generations keep this file short; the full tuning's figures are in
docs/tuning.md and its speed in benchmarks/bench_physical_tuning.py."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from conftest import one_error_line

from auvmj import cli
from auvmj.campaign import spec
from auvmj.linear.loop import frequency_response, linear_margins, loop_transfer
from auvmj.plant import PAPER_PLANT
from auvmj.sim.episode import run_episode
from auvmj.sim.setup import step_config
from auvmj.studies.export import run_export, write_export
from auvmj.studies.margins import mode_loop, mode_plant_map
from auvmj.studies.tuning_physical import (
    Constraints,
    PhysicalObjective,
    Vehicle,
    loop_response,
    phase_margin_deg,
    robust_vehicles,
    tune_physical,
)
from controllers import CONTROLLER_IDS, make
from controllers.discrete import DiscreteController

STEP = math.radians(1.0)


def _single_episode(controller, mode, duration_s=10.0, amplitude=STEP):
    """The normal single-episode path (the dm_control loop, as ``auvmj run`` runs it)."""
    return run_episode(step_config(controller, amplitude, duration_s=duration_s, mode=mode))


def _assert_same_metrics(reported: dict, measured: dict) -> None:
    for key, value in reported.items():
        if isinstance(value, float):
            assert measured[key] == pytest.approx(value, rel=1e-6, abs=1e-12), key
        else:
            assert measured[key] == value, key


@pytest.mark.parametrize("mode", ["ideal", "realistic"])
def test_the_fast_loop_is_python_controls_loop_and_gives_its_phase_margin(mode, ideal, realistic):
    model = realistic if mode == "realistic" else ideal
    ad, bd, period = mode_plant_map(model, mode)
    omega = np.logspace(-2, 2, 40)
    for cid in CONTROLLER_IDS:
        c = make(cid)
        loop = mode_loop(c, mode, model)
        ours = loop_response(DiscreteController(c, period), (ad, bd), omega)
        np.testing.assert_allclose(ours, frequency_response(loop, omega), rtol=1e-12)
        if mode == "realistic":  # the map itself against python-control's zero-order hold of the lagged plant
            held = loop_transfer(c, period, plant=model.plant, servo_time_constant_s=model.params.servo_time_constant_s)
            np.testing.assert_allclose(ours, frequency_response(held, omega), rtol=1e-12)
        reference = linear_margins(loop).phase_margin_deg
        got = phase_margin_deg(c, model, mode)
        assert (got is None) == (reference is None)
        if reference is not None:
            assert got == pytest.approx(reference, abs=1e-9)


def test_tuned_gains_rerun_alone_give_the_reported_metrics_and_meet_the_constraint(realistic):
    limit = 1.0
    objective = PhysicalObjective([Vehicle(realistic)], mode="realistic", constraints=Constraints(max_overshoot_pct=limit),
                                  threads=2)
    result = tune_physical("i_1st", objective, PAPER_PLANT, seed=3, popsize=4, maxiter=6)
    assert result.feasible, result.reason
    assert result.batches == result.generations + 1  # the initial population, then one batch per generation
    episode = _single_episode(result.controller, "realistic")
    _assert_same_metrics(result.outcome.metrics, episode.metrics_dict())
    assert episode.metrics.overshoot_pct <= limit
    assert result.outcome.itae == pytest.approx(episode.metrics.itae, rel=1e-12)
    # the recipe's cancellation holds on the result (eq. 10: the zero on the plant's slow pole)
    assert result.controller.z == pytest.approx(-PAPER_PLANT.slowest_real_pole())


def test_the_same_seed_gives_the_same_gains_and_another_seed_other_gains(realistic):
    def gains(seed):
        objective = PhysicalObjective([Vehicle(realistic)], mode="realistic", threads=2)
        return tune_physical("pd_i", objective, PAPER_PLANT, seed=seed, popsize=3, maxiter=2).controller.params()

    first = gains(5)
    assert gains(5) == first
    assert gains(6) != first


def test_unstable_and_unsettled_candidates_are_penalised_not_raised(realistic):
    objective = PhysicalObjective([Vehicle(realistic)], mode="realistic", threads=2)
    unstable = make("i_1st", K_i=+50.0)  # the integral gain's sign must be that of -b
    limit_cycle = make("pd_i", K_pc=-194.69, K_d=-117.68, K_i=10.0)  # 100x the paper's loop gain, rate-limited
    paper = make("pd_i")
    out = objective.evaluate([unstable, limit_cycle, paper])
    assert [o.status for o in out] == ["unstable", "not_settled", "ok"]
    assert out[0].cost > out[1].cost > out[2].cost
    assert out[2].itae == pytest.approx(_single_episode(paper, "realistic").metrics.itae, rel=1e-12)


def test_deflection_and_phase_margin_constraints_are_judged_on_the_real_plane_and_the_linear_loop(realistic):
    paper = make("i_1st")
    free = PhysicalObjective([Vehicle(realistic)], mode="realistic", threads=2).evaluate([paper])[0]
    episode = _single_episode(paper, "realistic")
    plane = np.max(np.abs(episode.signals["delta"]))
    assert free.plane_peak_rad == pytest.approx(plane, rel=1e-12)
    assert free.plane_peak_rad < free.metrics["peak_deflection"]  # the servo lags the command's peak
    pm = linear_margins(mode_loop(paper, "realistic", realistic)).phase_margin_deg
    tight = Constraints(max_deflection_rad=0.9 * plane, min_phase_margin_deg=pm + 1.0)
    judged = PhysicalObjective([Vehicle(realistic)], mode="realistic", constraints=tight, threads=2).evaluate([paper])[0]
    assert judged.status == "infeasible" and judged.phase_margin_deg == pytest.approx(pm, abs=1e-9)
    loose = Constraints(max_deflection_rad=1.1 * plane, min_phase_margin_deg=pm - 1.0)
    assert PhysicalObjective([Vehicle(realistic)], mode="realistic", constraints=loose,
                             threads=2).evaluate([paper])[0].status == "ok"


CAMPAIGN = """
[campaign]
name = "robust"
controllers = ["pd_i", "i_1st"]
samples = 2
seed = 99

[base]
mode = "ideal"

[axes]
"plant.a0" = { normal = [14.8, 1.5] }
"servo.lag_s" = [0.04, 0.06]
"""


def test_robust_vehicles_are_the_campaigns_draws_with_the_tuners_seed(tmp_path):
    path = tmp_path / "robust.toml"
    path.write_text(CAMPAIGN)
    vehicles = robust_vehicles(str(path), mode="realistic", seed=7, amplitude_rad=STEP, duration_s=5.0,
                               controller_id="i_1st")
    campaign = dataclasses.replace(spec.load(path), seed=7, controllers=("i_1st",))
    assert len(vehicles) == 4  # 2 grid points x 2 samples
    for e, v in enumerate(vehicles):
        d = campaign.draw(e)
        assert v.model.plant.a0 == d.values["plant.a0"]
        assert v.model.params.servo_time_constant_s == pytest.approx(d.values["servo.lag_s"])
        assert v.model.mode == "realistic" and v.scenario.duration_s == 5.0
    other = robust_vehicles(str(path), mode="realistic", seed=8, amplitude_rad=STEP, duration_s=5.0,
                            controller_id="i_1st")
    assert [v.model.plant.a0 for v in other] != [v.model.plant.a0 for v in vehicles]
    # the statistic over the vehicles: mean and worst of each vehicle's own ITAE
    c = make("i_1st")
    mean, worst = (PhysicalObjective(vehicles, mode="realistic", duration_s=5.0, stat=s, threads=2).evaluate([c])[0]
                   for s in ("mean", "worst"))
    alone = [PhysicalObjective([v], mode="realistic", duration_s=5.0, threads=2).evaluate([c])[0].itae for v in vehicles]
    assert mean.itae_per_vehicle == pytest.approx(alone, rel=1e-12)
    assert mean.itae == pytest.approx(np.mean(alone)) and worst.itae == pytest.approx(max(alone))


def test_tune_on_the_vehicle_from_the_cli_reruns_with_auvmj_run_and_exports(tmp_path, capsys):
    export = tmp_path / "out" / "pd_i.json"
    export.parent.mkdir()  # an output's directory must exist, as for --log (auvmj.outputs)
    argv = ["tune", "--on", "realistic", "--controller", "pd_i", "--max-overshoot", "1", "--popsize", "4",
            "--maxiter", "8", "--seed", "1", "--json", "--export", str(export)]
    assert cli.main(argv) == 0
    payload = json.loads(capsys.readouterr().out)
    (row,) = payload["controllers"]
    assert row["feasible"] and payload["on"] == "realistic"
    physical = row["physical"]
    assert set(physical) >= {"tuned", "linear", "paper"}
    assert physical["tuned"]["metrics"]["overshoot_pct"] <= 1.0
    assert row["itae"] == physical["tuned"]["metrics"]["itae"]
    assert physical["paper"]["params"] == make("pd_i").params()
    assert physical["paper"]["metrics"]["overshoot_pct"] > 1.0  # the paper's PD-I overshoots on the real servo
    for name in ("tuned", "linear", "paper"):
        sets = [f"pd_i.{k}={v!r}" for k, v in physical[name]["params"].items()]
        run = ["run", "--controller", "pd_i", "--mode", "realistic", "--duration", "10", "--json"]
        for s in sets:
            run += ["--set", s]
        assert cli.main(run) == 0
        _assert_same_metrics(physical[name]["metrics"], json.loads(capsys.readouterr().out)["metrics"])
    (entry,) = json.loads(export.read_text())["controllers"]
    assert entry["id"] == "pd_i" and entry["gains"] == row["params"] and entry["control_rate_hz"] == pytest.approx(100.0)
    assert entry["discretisation"] == "tustin" and entry["limits"]["deflection_rad"] == pytest.approx(math.radians(25))


@pytest.mark.parametrize("cid", CONTROLLER_IDS)
def test_the_export_alone_reproduces_the_controller_the_loop_runs(cid, realistic, tmp_path):
    c = make(cid)
    path = write_export(tmp_path / "c.json", [c], model=realistic, mode="realistic")
    (entry,) = json.loads(path.read_text())["controllers"]
    rng = np.random.default_rng(0)
    k = 400
    r = np.where(np.arange(k) >= 10, 0.3, 0.0)  # a step large enough to saturate every controller
    theta, q = rng.normal(0.0, 0.05, k), rng.normal(0.0, 0.2, k)
    dc = DiscreteController(c, 0.01, limit=realistic.deflection_limit_rad)
    expected = np.array([dc.step(*w) for w in zip(r, theta, q)])
    got = run_export(entry, r, theta, q)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)
    assert np.any(np.abs(expected) == realistic.deflection_limit_rad)  # the limit was exercised


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--on", "sideways"], "--on must be one of ideal, realistic, got 'sideways'"),
        (["--on", "realistic", "--max-overshoot", "-1"], "--max-overshoot -1: expected an overshoot >= 0"),
        (["--on", "realistic", "--robust", "no/such/campaign.toml"], "campaign file 'no/such/campaign.toml' does not exist"),
        (["--on", "realistic", "--robust-stat", "median"], "--robust-stat median needs --robust"),
        (["--on", "ideal", "--max-deflection", "1.0"], "--max-deflection 1: expected a stern-plane angle in (0, 0.436332]"),
        (["--max-overshoot", "1"], "--max-overshoot applies to the tuning on the vehicle: add --on"),
        (["--on", "realistic", "--amplitude", "0"], "--amplitude 0: expected a pitch step"),
        (["--on", "realistic", "--export", "x.txt"], "--export 'x.txt' must end in .json"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, expected, capsys):
    assert cli.main(["tune", *args]) == 2
    assert expected in one_error_line(capsys.readouterr().err, "tune")


def test_robust_tuning_from_the_cli_reports_every_design_on_the_campaigns_vehicles(tmp_path, capsys):
    path = tmp_path / "robust.toml"
    path.write_text(CAMPAIGN.replace("samples = 2", "samples = 1"))
    argv = ["tune", "--on", "realistic", "--controller", "pd_i", "--robust", str(path), "--robust-stat", "worst",
            "--max-overshoot", "5", "--popsize", "5", "--maxiter", "5", "--duration", "5", "--json"]
    assert cli.main(argv) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["robust"]["stat"] == "worst" and len(payload["robust"]["vehicles"]) == 2
    (row,) = payload["controllers"]
    for name in ("tuned", "linear", "paper"):
        robust = row["physical"][name]["robust"]
        assert robust["itae"] == max(robust["itae_per_vehicle"]) and len(robust["itae_per_vehicle"]) == 2
    tuned = row["physical"]["tuned"]["robust"]
    assert row["objective"] == pytest.approx(tuned["itae"], rel=1e-12)  # what was minimised: the worst ITAE
    assert tuned["worst_overshoot_pct"] <= 5.0  # the constraint holds on every vehicle


def test_one_signed_gains_spanning_decades_are_searched_on_their_log_within_the_same_box():
    from auvmj.studies.tuning_physical import search_space

    lows, highs = np.array([0.01, -300.0, -5.0]), np.array([10.0, -0.01, 5.0])
    to_gains, box = search_space(lows, highs)
    corners = np.array([[b[0] for b in box], [b[1] for b in box]])
    gains = np.array([to_gains(u) for u in corners])
    np.testing.assert_allclose(np.sort(gains, axis=0), np.vstack([lows, highs]), rtol=1e-12)
    assert box[2] == (-5.0, 5.0)  # a gain that may change sign stays linear


def test_ideal_mode_tuning_reruns_alone_with_the_same_metrics(ideal):
    # ideal mode: the controller at the physics rate (1 kHz), so a short window keeps the test short
    objective = PhysicalObjective([Vehicle(ideal)], mode="ideal", duration_s=3.0, threads=2)
    result = tune_physical("pd_i", objective, PAPER_PLANT, seed=0, popsize=3, maxiter=1)
    assert result.feasible, result.reason
    episode = _single_episode(result.controller, "ideal", duration_s=3.0)
    _assert_same_metrics(result.outcome.metrics, episode.metrics_dict())


def test_an_infeasible_tuning_exits_1_says_why_and_exports_nothing(tmp_path, capsys):
    export = tmp_path / "none.json"
    argv = ["tune", "--on", "realistic", "--controller", "pd_i", "--max-deflection", "0.001", "--popsize", "3",
            "--maxiter", "1", "--duration", "3", "--json", "--export", str(export)]
    assert cli.main(argv) == 1
    captured = capsys.readouterr()
    (row,) = json.loads(captured.out)["controllers"]
    assert not row["feasible"] and row["params"] is None and "stern plane" in row["reason"]
    assert "not written: no controller was tuned feasibly" in captured.err and not export.exists()


def test_a_minimum_phase_margin_asked_of_tune_on_is_what_the_vehicle_measures(capsys):
    """End to end: ``tune --on realistic --min-phase-margin 68`` gives a design whose loop, broken at
    the stern-plane command on the MuJoCo vehicle and measured by sine injection (``auvmj margins
    --set``, an independent measurement, not the tuner's linear map), has at least that phase margin,
    while the linear optimum (53.7 deg) is reported infeasible for it."""
    argv = ["tune", "--on", "realistic", "--controller", "i_1st", "--min-phase-margin", "68", "--popsize", "4",
            "--maxiter", "6", "--seed", "3", "--duration", "6", "--json"]
    assert cli.main(argv) == 0
    row, = json.loads(capsys.readouterr().out)["controllers"]
    tuned = row["physical"]["tuned"]
    assert row["feasible"] and tuned["phase_margin_deg"] >= 68.0
    assert row["physical"]["linear"]["status"] == "infeasible" and "phase margin" in row["physical"]["linear"]["reason"]
    sets = [arg for name, value in tuned["params"].items() for arg in ("--set", f"i_1st.{name}={value!r}")]
    assert cli.main(["margins", "--mode", "realistic", "--controller", "i_1st", *sets, "--json"]) == 0
    measured, = json.loads(capsys.readouterr().out)["rows"]
    assert measured["physical"]["phase_margin_deg"] >= 68.0 - 0.5  # the injection's resolution: about 0.1 deg here
    assert measured["linear"]["phase_margin_deg"] == pytest.approx(tuned["phase_margin_deg"], abs=1e-6)


@pytest.mark.parametrize(("duration", "expected"), [
    ("2.005", "--duration 2.005 s is not a whole number of control periods of 0.01 s"),
    ("0.0005", "is longer than --duration 0.0005 s"),
    ("1e9", "--duration 1e+09 s is more than the 5,000,000 physics steps"),
])
def test_an_episode_length_a_run_refuses_is_refused_before_the_search(duration, expected, capsys):
    # it surfaced from inside scipy's differential_evolution as a RuntimeError, exit 3
    from conftest import one_error_line

    from auvmj.cli import main

    code = main(["tune", "--on", "realistic", "--controller", "i_pd", "--duration", duration, "--popsize", "2",
                 "--maxiter", "1"])
    assert code == 2
    assert expected in one_error_line(capsys.readouterr().err, "tune")


def test_on_the_vehicle_an_undesignable_controller_alone_is_exit_2_beside_others_an_infeasible_row(capsys):
    from conftest import one_error_line

    from auvmj.cli import main
    from auvmj.commands._tune_physical import _design_refusal, _refused_row
    from auvmj.plant import PitchPlant

    complex_poles = ["--den", "1", "4", "10"]  # poles -2 +- 2.45j
    assert main(["tune", "--on", "ideal", *complex_poles, "--controller", "pd_i", "--duration", "2"]) == 2
    assert "complex: no real pole to cancel" in one_error_line(capsys.readouterr().err, "tune")
    plant = PitchPlant(-1.7, 4.0, 10.0)
    reason = _design_refusal("pd_i", plant)
    assert "no real pole to cancel" in reason and _design_refusal("i_2nd", plant) is None  # eq. 13 cancels both
    row = _refused_row("pd_i", reason, {"mode": "ideal", "amplitude": 0.01, "duration": 2.0})
    assert not row["feasible"] and row["reason"] == reason and row["params"] is None

"""Every command that runs physics on REMUS 100 (--vehicle remus100): fidelity, sweep, margins, tune --on
realistic, a campaign's vehicle axis and the Gymnasium environment, each against the vehicle's own linear
model; and the refusals (an ideal mode, gains unstable on the vehicle, the paper vehicle's --num/--den and
calibration). The vehicle is built once (auvmj.vehicle.registry remembers it per speed, mode and servo), so
the in-process commands share it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from auvmj import cli
from auvmj.linear.closed_loop import close_loop
from auvmj.linear.loop import frequency_response, linear_margins
from auvmj.linear.vehicle_loop import predicted_metrics
from auvmj.sim.environment import substeps
from auvmj.sim.setup import step_config, vehicle_model
from controllers import make, resolve

ROOT = Path(__file__).resolve().parents[2]
LEAD = f"{ROOT}/examples/remus100_controllers.py:Lead"  # designed on REMUS 100's own linear model
STEP = math.radians(1.0)


@pytest.fixture(scope="module")
def remus():
    return vehicle_model("remus100", None, "realistic")


@pytest.fixture(scope="module")
def lead():
    return resolve.make(LEAD, {})


def _one_error_line(capsys, command: str) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(f"auvmj {command}: warning: ")]
    assert "Traceback" not in err and len(lines) == 1, err
    assert lines[0].startswith(f"auvmj {command}: error: "), err
    return lines[0]


def test_fidelity_on_remus_compares_the_vehicle_with_its_own_linear_model(remus, lead, capsys):
    assert cli.main(["fidelity", "--vehicle", "remus100", "--controller", LEAD, "--duration", "8", "--no-logs",
                     "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["rows"]
    assert row["mode"] == "realistic" and row["vehicle"]["name"] == "remus100"
    assert row["vehicle"]["cruise_speed_m_s"] == 1.5 and row["vehicle"]["linear_model"] == str(remus.plant)
    # the linear figures are the vehicle's own closed loop (not the paper's G(s))
    linear = close_loop(remus.plant, lead).metrics(amplitude=STEP)
    assert row["linear"]["overshoot_pct"] == pytest.approx(linear.overshoot_pct, rel=1e-12)
    period = substeps(100.0, remus.timestep) * remus.timestep
    predicted = predicted_metrics(lead, STEP, remus.plant, duration_s=8.0, control_period_s=period,
                                  sample_s=remus.timestep, servo_time_constant_s=remus.vehicle.servo.time_constant_s,
                                  limit_rad=remus.deflection_limit_rad)
    assert row["predicted"]["settling_time_s"] == pytest.approx(predicted.settling_time_s, rel=1e-12)
    # the sampled-data prediction (lag, hold, clamp) explains the vehicle's settling far better than the
    # continuous loop does: within 10 % where the continuous loop is off by half
    phys, lin = row["physical"]["settling_time_s"], row["linear"]["settling_time_s"]
    assert abs(phys - predicted.settling_time_s) < 0.1 * predicted.settling_time_s < abs(phys - lin)
    # the three effects add up to physical - linear
    total = row["physical"]["overshoot_pct"] - row["linear"]["overshoot_pct"]
    assert sum(row["effects"][e]["overshoot_pct"] for e in ("sampling", "lag", "model")) == pytest.approx(total)


@pytest.mark.parametrize(("args", "expected"), [
    (["--controller", "pd_i"], "gives an unstable closed loop"),  # the paper's gains on REMUS 100
    (["--mode", "ideal", "--controller", LEAD], "--mode ideal: vehicle 'remus100' flies behind its stern-plane servo"),
    (["--speed", "9", "--controller", LEAD], "cruise speed 9.0 m/s is outside"),
])
def test_fidelity_refusals_on_remus_are_one_line(args, expected, capsys):
    assert cli.main(["fidelity", "--vehicle", "remus100", "--no-logs", "--duration", "2", *args]) == 2
    assert expected in _one_error_line(capsys, "fidelity")


def test_a_speed_for_the_papers_vehicle_is_refused(capsys):
    assert cli.main(["fidelity", "--speed", "2", "--no-logs"]) == 2
    assert "--speed = 2.0: the paper's vehicle is its identified pitch model" in _one_error_line(capsys, "fidelity")


def test_sweep_on_remus_runs_each_step_beside_the_vehicles_linear_model(remus, lead, capsys):
    assert cli.main(["sweep", "--vehicle", "remus100", "--controller", LEAD, "--amplitudes-deg", "0.2", "2",
                     "--duration", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["vehicle"]["name"] == "remus100" and len(out["rows"]) == 2
    linear = close_loop(remus.plant, lead).metrics()
    for r in out["rows"]:
        assert r["linear"]["overshoot_pct"] == pytest.approx(linear.overshoot_pct, rel=1e-12)
    # the lead's kick saturates the plane at 2 deg and not at 0.2 deg: the vehicle's responses differ with the
    # amplitude, its linear model's cannot
    small, big = out["rows"]
    assert not small["saturated"] and big["saturated"]
    assert small["physical"]["overshoot_pct"] != pytest.approx(big["physical"]["overshoot_pct"], abs=0.05)


def test_the_loop_measured_on_remus_is_its_own_linear_loop(remus, lead):
    from auvmj.linear.loop import closed_loop_decay_rate
    from auvmj.studies.margins import measure_loop, mode_loop

    loop = mode_loop(lead, "realistic", remus)
    lm = linear_margins(loop)
    wgc = lm.gain_crossover_rad_s
    period = loop.dt
    w = np.array([2 * math.pi / (round(2 * math.pi / (wgc * period)) * period)])  # a whole number of steps
    (m,) = measure_loop([lead], "realistic", remus, [w], decay_rates=[max(closed_loop_decay_rate(loop), 1.0)])
    assert m.off_limits
    expected = frequency_response(loop, w)[0]
    got = m.response[0]
    assert abs(got) == pytest.approx(abs(expected), rel=0.02)  # |L| = 1 here: the gain crossover
    assert math.degrees(abs(np.angle(got / expected))) < 1.0


@pytest.mark.parametrize(("args", "expected"), [
    (["--controller", "pd"], "gains unstable on this vehicle have no margins"),
    (["--controller", LEAD, "--mode", "ideal"], "--mode ideal: vehicle 'remus100' flies behind"),
])
def test_margins_refusals_on_remus_are_one_line(args, expected, capsys):
    assert cli.main(["margins", "--vehicle", "remus100", *args]) == 2
    assert expected in _one_error_line(capsys, "margins")


def test_the_physical_tuning_flies_remus_and_judges_candidates_on_its_own_linear_model(remus, lead):
    from auvmj.sim.episode import run_episode
    from auvmj.studies.tuning_physical import Constraints, PhysicalObjective, Vehicle

    objective = PhysicalObjective([Vehicle(remus)], mode="realistic", duration_s=3.0,
                                  constraints=Constraints(min_phase_margin_deg=30.0))
    ok, unstable = objective.evaluate([lead, make("i_pd")])
    assert unstable.status == "unstable"  # the paper's gains: not run
    alone = run_episode(step_config(lead, STEP, duration_s=3.0, mode="realistic"), model=remus)
    assert ok.itae == pytest.approx(alone.metrics.itae, rel=1e-12)
    from auvmj.studies.margins import mode_loop

    assert ok.phase_margin_deg == pytest.approx(linear_margins(mode_loop(lead, "realistic", remus)).phase_margin_deg,
                                                abs=1e-6)


@pytest.mark.parametrize(("argv", "expected"), [
    (["tune", "--on", "realistic", "--vehicle", "remus100", "--controller", "pd_i"],
     "--controller pd_i: its recipe (eq. 5) cannot be formed on remus100's pitch-only model"),
    (["tune", "--vehicle", "remus100"], "--vehicle remus100: the linear tuning designs on the paper vehicle's G(s)"),
    (["tune", "--on", "realistic", "--vehicle", "remus100", "--num", "-2"], "--num set the paper vehicle's"),
    (["calibrate", "--vehicle", "remus100"], "--vehicle remus100: calibration solves the paper vehicle's"),
])
def test_the_paper_vehicles_plant_and_calibration_are_refused_with_another_vehicle(argv, expected, capsys):
    assert cli.main(argv) == 2
    assert expected in _one_error_line(capsys, argv[0])


def test_a_campaign_takes_the_vehicle_as_a_base_key_and_as_an_axis():
    from auvmj.campaign import spec

    axis = spec.loads('[campaign]\nname = "v"\ncontrollers = ["pd"]\nsamples = 1\nseed = 0\n'
                      '[base]\nmode = "realistic"\n[axes]\nvehicle = ["paper", "remus100"]\n')
    drawn = [axis.scenario(axis.draw(e)).vehicle for e in range(axis.grid_points)]
    assert drawn == ["paper", "remus100"]
    base = spec.loads('[campaign]\nname = "b"\ncontrollers = ["pd"]\nsamples = 1\nseed = 0\n'
                      '[base]\nvehicle = "remus100"\n[axes]\n"servo.lag_s" = [0.03, 0.08]\n')
    s = base.scenario(base.draw(1))
    assert s.vehicle == "remus100" and s.mode == "realistic" and s.servo.lag_s == 0.08


def test_the_gym_environment_flies_remus_as_auvmj_run_does(remus, lead):
    import gymnasium

    import auvmj.gym  # noqa: F401  (registers auvmj/Pitch-v0)
    from auvmj import scenario as S
    from auvmj.sim.episode import run_episode
    from auvmj.sim.setup import episode_config
    from controllers.discrete import DiscreteController

    s = S.loads('vehicle = "remus100"\nduration_s = 1.0\n')
    env = gymnasium.make("auvmj/Pitch-v0", scenario=s)
    assert env.unwrapped.model is remus  # the same vehicle, through sim.setup.build_model
    assert env.action_space.high[0] == pytest.approx(remus.deflection_limit_rad)  # the range about the trim angle
    dc = DiscreteController(lead, env.unwrapped.control_period_s, limit=float(env.action_space.high[0]))
    obs, info = env.reset()
    theta = [info["pitch_rad"]]
    while True:
        obs, _, terminated, truncated, info = env.step(np.array([dc.step(obs[2], obs[0], obs[1])]))
        assert not terminated
        theta.append(info["pitch_rad"])
        if truncated:
            break
    ep = run_episode(episode_config(s, controller=lead), model=remus)
    np.testing.assert_allclose(theta, ep.observed["theta"], rtol=0, atol=1e-12)
    assert np.ptp(theta) > math.radians(0.3)  # it flew the step

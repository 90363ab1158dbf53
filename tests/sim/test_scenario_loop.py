"""Scenarios in the physical loop, each against an independent reference: the linear closed-loop
disturbance response (python-control), the linear model's static offset, the linear step response
of a mismatched plant, the requested sensor statistics; and the defaults reproduce the plain run."""

from __future__ import annotations

import math
from pathlib import Path

import control
import mujoco
import numpy as np
import pytest

from auvmj import scenario as S
from auvmj.linear.closed_loop import close_loop
from auvmj.plant import PAPER_PLANT, PitchPlant
from auvmj.sim.episode import run_episode
from auvmj.sim.setup import build_model, episode_config, step_config
from controllers import CONTROLLER_IDS, make

ZERO_REFERENCE = '[reference]\nkind = "steps"\ntimes_s = [0.0]\nvalues_deg = [0.0]\n'


def _scenario(text: str, controller: str = "i_1st") -> S.Scenario:
    return S.with_overrides(S.loads(text), controller=controller)


def _pitch_inertia(model) -> float:
    """J = qM[pitch, pitch] of the compiled model at trim (rigid plus the added inertia, the armature)."""
    m = mujoco.MjModel.from_xml_string(model.xml)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    dof = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "pitch")]
    return float(full[dof, dof])


def test_the_default_scenario_is_the_plain_run_bit_for_bit():
    plain = run_episode(step_config(make("i_pd"), math.radians(1.0), duration_s=4.0, mode="realistic"))
    s = S.with_overrides(S.DEFAULT_SCENARIO, controller="i_pd", duration_s=4.0, mode="realistic")
    scen = run_episode(episode_config(s))
    for name in ("t", "theta", "q", "delta", "delta_cmd"):
        assert np.array_equal(plain.signals[name], scen.signals[name]), name
    assert plain.metrics == scen.metrics
    assert np.array_equal(scen.observed["theta_measured"], scen.observed["theta"])


@pytest.mark.parametrize("period_s", [1.0, 3.0, 8.0])
def test_sinusoidal_moment_matches_the_linear_closed_loop_disturbance_response(period_s):
    amplitude = 0.2  # N m: the plane (+-0.47 N m) is never at its limit
    settle = 4.0
    s = _scenario(f"duration_s = {settle + 2 * period_s}\n" + ZERO_REFERENCE +
                  f"[disturbance]\nsine_Nm = {amplitude}\nsine_period_s = {period_s}\n")
    episode = run_episode(episode_config(s))
    model = build_model(s)
    j = _pitch_inertia(model)
    w = 2 * math.pi / period_s
    t, theta = episode.signals["t"], episode.signals["theta"]
    keep = t >= settle - 1e-9
    basis = np.column_stack([np.sin(w * t[keep]), np.cos(w * t[keep]), np.ones(keep.sum())])
    (a, b, _), *_ = np.linalg.lstsq(basis, theta[keep], rcond=None)
    measured = complex(a, b)  # theta = Re(measured* e^{jwt}) relative to sin(wt): amplitude, phase
    p = PAPER_PLANT
    g = control.tf([p.b], [1, p.a1, p.a0])
    g_d = control.tf([1.0 / j], [1, p.a1, p.a0])
    _, c_theta = make("i_1st").realisable().transfer_functions()
    h = complex(control.evalfr(control.minreal(g_d / (1 + g * c_theta), verbose=False), 1j * w)) * amplitude
    # a sine in gives |h| sin(wt + angle h) = Re(h) sin + Im(h) cos, i.e. the fitted (a, b) = (Re h, Im h)
    expected = h
    assert abs(measured) == pytest.approx(abs(expected), rel=0.01)
    # tighter than the issue asks: without the motor gear's 1/(J + D dt/2) compensation it is 0.53 % low
    assert abs(measured) == pytest.approx(abs(expected), rel=0.002)
    assert math.degrees(abs(np.angle(measured / expected))) < 1.0


def test_constant_moment_integral_controllers_return_to_zero_and_pd_settles_at_the_linear_offset():
    moment = 0.1  # N m
    j = _pitch_inertia(build_model(S.DEFAULT_SCENARIO))
    p = PAPER_PLANT
    open_loop = moment / (j * p.a0)
    for cid in CONTROLLER_IDS:
        s = _scenario("duration_s = 25.0\n" + ZERO_REFERENCE + f"[disturbance]\nconstant_Nm = {moment}\n", cid)
        episode = run_episode(episode_config(s))
        final = float(np.mean(episode.signals["theta"][-1000:]))
        if make(cid).integral:
            assert abs(final) < 1e-4 * open_loop, cid
        else:
            k_pc = make(cid).K_pc
            predicted = moment / (j * (p.a0 + p.b * k_pc))  # theta = G_d M / (1 + G C_theta) at s = 0
            assert final == pytest.approx(predicted, rel=0.01), cid
            assert abs(final) > 0.5 * open_loop  # a real offset, not zero


def test_mismatched_plant_step_metrics_match_the_linear_step_response_of_that_plant():
    s = _scenario("[plant]\na0 = 17.7\n")  # +20 % on the paper's 14.8 (the hull holds up to about 18.4)
    episode = run_episode(episode_config(s))
    loop = close_loop(PitchPlant(b=-1.70, a1=10.6, a0=17.7), make("i_1st"))
    linear = loop.metrics(amplitude=math.radians(1.0))
    nominal = close_loop(PAPER_PLANT, make("i_1st")).metrics(amplitude=math.radians(1.0))
    m = episode.metrics
    assert abs(m.overshoot_pct - linear.overshoot_pct) <= 0.3
    assert m.settling_time_s == pytest.approx(linear.settling_time_s, rel=0.02)
    assert abs(m.steady_state_error - linear.steady_state_error) <= 0.002
    # and the mismatch is visible: the nominal plant's figures are not these
    assert abs(nominal.settling_time_s - linear.settling_time_s) > 0.05 * linear.settling_time_s


def test_sensor_noise_in_the_loop_has_its_statistics_and_the_seed_decides_it():
    text = ("mode = \"realistic\"\nduration_s = 100.0\n[sensors]\npitch_noise_deg = 0.3\npitch_bias_deg = 0.1\n"
            "rate_noise_deg_s = 1.0\n")
    s = _scenario(text, "i_2nd")
    episode = run_episode(episode_config(s))
    obs = episode.observed
    assert obs["t"].size == 10_001
    err = np.degrees(obs["theta_measured"] - obs["theta"])
    assert np.std(err) == pytest.approx(0.3, rel=0.05) and np.mean(err) == pytest.approx(0.1, abs=0.01)
    assert np.std(np.degrees(obs["q_measured"] - obs["q"])) == pytest.approx(1.0, rel=0.05)
    short = S.with_overrides(s, duration_s=3.0)
    a, b = run_episode(episode_config(short)), run_episode(episode_config(short))
    assert np.array_equal(a.signals["theta"], b.signals["theta"])
    other = run_episode(episode_config(S.with_overrides(short, seed=1)))
    assert not np.array_equal(a.observed["theta_measured"], other.observed["theta_measured"])


def test_a_disturbance_is_in_the_physics_and_a_zero_one_changes_nothing():
    """The motor fed zeros one step at a time gives the fast path's trajectory bit for bit."""
    from auvmj.sim.episode import EpisodeRunner

    s = _scenario("duration_s = 3.0\n", "pd_i")
    runner = EpisodeRunner(episode_config(s))
    fast = runner.run()
    runner.env.task.disturbance = np.zeros(3000)
    stepped = runner.run()
    assert np.array_equal(fast.signals["theta"], stepped.signals["theta"])


def test_initial_state_and_a_reference_other_than_a_step():
    s = _scenario('duration_s = 6.0\n[initial]\npitch_deg = 2.0\n[reference]\nkind = "ramp"\nrate_deg_s = 0.5\n'
                  "hold_deg = 1.0\n", "i_1st")
    episode = run_episode(episode_config(s))
    assert episode.signals["theta"][0] == pytest.approx(math.radians(2.0))
    assert episode.metrics is None and episode.tracking is not None
    assert episode.signals["theta_ref"][-1] == pytest.approx(math.radians(1.0))
    assert math.degrees(episode.signals["theta"][-1]) == pytest.approx(1.0, abs=0.01)


SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"


def test_the_shipped_scenarios_load_and_run_from_the_cli(capsys):
    import json

    from auvmj.cli import main

    files = sorted(SCENARIO_DIR.glob("*.toml"))
    assert {p.stem for p in files} >= {"wave_sea_state", "noisy_ahrs", "slow_servo", "mismatch_20pct"}
    for path in files:
        S.load(path)
    assert main(["run", "--scenario", str(SCENARIO_DIR / "slow_servo.toml"), "--controller", "pd",
                 "--duration", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scenario"]["duration_s"] == 4.0 and out["scenario"]["servo"]["lag_s"] == 0.15
    assert out["scenario"]["controller"]["id"] == "pd" and out["metrics"]["rms_deflection_deg"] > 0
    assert S.from_dict(out["scenario"]) == S.with_overrides(S.load(SCENARIO_DIR / "slow_servo.toml"),
                                                            controller="pd", duration_s=4.0)
    assert main(["run", "--scenario", str(SCENARIO_DIR / "wave_sea_state.toml"), "--controller", "pd",
                 "--amplitude-deg", "2"]) == 2
    assert "--amplitude-deg applies only to a step reference" in capsys.readouterr().err
    assert main(["run", "--scenario", str(SCENARIO_DIR / "slow_servo.toml")]) == 2
    assert "no controller" in capsys.readouterr().err


def test_a_run_without_a_tracking_window_says_so(capsys):
    # --transient as long as the run: no tracking figures to report, and the report says why.
    from auvmj.cli import main

    assert main(["run", "--controller", "pd", "--duration", "3", "--transient", "3"]) == 0
    out = capsys.readouterr().out
    assert "RMS tracking error" not in out
    assert out.rstrip().splitlines()[-1] == ("  (no tracking and actuator figures: the transient, 3 s, lasts the "
                                             "whole 3 s run; --transient sets it)")


def test_a_hull_that_loops_is_warned_about(tmp_path, capsys):
    # 200 N m against at most m g BG = 9.3 N m of restoring moment: the hull spins, and its "step
    # metrics" are of a spinning hull; the run says so before the report.
    from auvmj.cli import main

    (tmp_path / "spin.toml").write_text("[disturbance]\nconstant_Nm = 200.0\n")
    assert main(["run", "--controller", "pd", "--scenario", str(tmp_path / "spin.toml"), "--duration", "3"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("auvmj run: warning: the hull turned over: its pitch reached "), err
    assert main(["run", "--controller", "pd", "--duration", "3"]) == 0  # a plain step: no such warning
    assert "turned over" not in capsys.readouterr().err

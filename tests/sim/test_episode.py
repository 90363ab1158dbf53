"""The physical loop: dm_control contract, determinism, logs, saturation, faults."""

import math
import warnings

import numpy as np
import pytest

from auvmj.errors import InputError, PhysicsError
from auvmj.runlog.read import read_run_log
from auvmj.sim.environment import make_environment
from auvmj.sim.episode import SaturationWarning, run_episode
from auvmj.sim.setup import step_config
from controllers import make

ONE_DEG = math.radians(1.0)


def test_environment_contract(ideal):
    env = make_environment(ideal.xml, amplitude_rad=ONE_DEG, duration_s=0.05, control_rate_hz=100.0, mode="ideal")
    assert env.control_timestep() == pytest.approx(0.01)
    spec = env.action_spec()
    assert spec.shape == (1,) and spec.maximum[0] == pytest.approx(math.radians(25.0))
    first = env.reset()
    assert set(first.observation) == {"pitch", "pitch_rate", "stern_plane_angle", "pitch_reference"}
    held = {k: v.copy() for k, v in first.observation.items()}
    steps = [env.step(np.array([0.1])) for _ in range(5)]
    assert steps[-1].last()
    # observations do not share memory between steps, and the first one was not overwritten
    for k in held:
        assert not np.shares_memory(first.observation[k], steps[0].observation[k])
        np.testing.assert_array_equal(first.observation[k], held[k])
    assert steps[0].observation["pitch_reference"][0] == ONE_DEG
    # a positive stern-plane command pitches the nose down (b < 0)
    assert steps[-1].observation["pitch"][0] < 0.0


def test_recorder_gives_every_physics_step(realistic):
    """MuJoCo's sensor history, decoded, against stepping the plain model one step at a time."""
    import mujoco

    config = step_config(make("i_1st"), ONE_DEG, duration_s=0.5, mode="realistic")
    from auvmj.sim.episode import EpisodeRunner

    runner = EpisodeRunner(config, model=realistic)
    ep = runner.run()
    m = mujoco.MjModel.from_xml_string(realistic.xml)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "trim"))
    rows = []
    for u in ep.signals["delta_cmd"][:-1]:  # the command in force from each sample on
        rows.append((d.time, d.qpos[0], d.qvel[0], d.qpos[1]))
        d.ctrl[0] = u
        mujoco.mj_step(m, d)
    rows.append((d.time, d.qpos[0], d.qvel[0], d.qpos[1]))
    ref = np.array(rows)
    assert ep.signals["t"].size == 501 == runner.substeps * 50 + 1
    np.testing.assert_allclose(ep.signals["t"], ref[:, 0], atol=1e-12)
    np.testing.assert_array_equal(ep.signals["theta"], ref[:, 1])
    np.testing.assert_array_equal(ep.signals["q"], ref[:, 2])
    np.testing.assert_array_equal(ep.signals["delta"], ref[:, 3])
    # the command changes only at control steps (zero-order hold at 100 Hz)
    assert np.all(np.diff(ep.signals["delta_cmd"][:-1].reshape(50, 10), axis=1) == 0.0)


def test_control_rate_must_divide_the_physics_rate(ideal):
    with pytest.raises(InputError, match="whole number of physics steps"):
        make_environment(ideal.xml, amplitude_rad=ONE_DEG, duration_s=1.0, control_rate_hz=300.0)
    with pytest.raises(InputError, match="mode"):
        run_episode(step_config(make("pd"), ONE_DEG, mode="fast"))


def test_same_inputs_same_results_and_logs(ideal, tmp_path):
    config = step_config(make("i_2nd"), ONE_DEG, duration_s=3.0)
    a = run_episode(config, model=ideal, log_path=tmp_path / "a.mcap")
    b = run_episode(config, model=ideal, log_path=tmp_path / "b.mcap")
    assert a.metrics.to_dict() == b.metrics.to_dict()
    for k in a.signals:
        assert a.signals[k].tobytes() == b.signals[k].tobytes()
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_log_round_trip_is_what_the_run_wrote(ideal, tmp_path):
    ep = run_episode(step_config(make("i_pd"), ONE_DEG, duration_s=9.0), model=ideal, log_path=tmp_path / "r.mcap")
    log = read_run_log(ep.log_path)
    assert log.status == "complete"
    # in ideal mode the controller runs at every physics step, so the log holds the physics signal
    np.testing.assert_array_equal(log.theta, ep.signals["theta"])
    np.testing.assert_array_equal(log.delta, ep.signals["delta"])
    np.testing.assert_array_equal(log.delta_cmd, ep.signals["delta_cmd"])
    np.testing.assert_allclose(log.time_s, ep.signals["t"], atol=1e-9)
    np.testing.assert_array_equal(log.error, log.theta_ref - log.theta)
    assert log.metrics["settling_time_s"] == ep.metrics.settling_time_s
    run = log.metadata["auvmj.run"]
    assert run["controller"] == "i_pd" and run["mode"] == "ideal"
    assert len(log.metadata["auvmj.model"]["sha256"]) == 64
    assert log.metadata["auvmj.model"]["path"] == "models/auv_pitch/auv_pitch.xml"
    assert "realised_a1" in log.metadata["auvmj.calibration"]
    from auvmj.commands.replay import recompute_metrics

    again = recompute_metrics(log)
    assert again["settling_time_s"] == pytest.approx(ep.metrics.settling_time_s, rel=1e-9)
    assert again["overshoot_pct"] == pytest.approx(ep.metrics.overshoot_pct, abs=1e-9)


def test_a_step_the_plane_cannot_hold_warns_and_saturates(ideal):
    config = step_config(make("pd_i"), math.radians(4.0), duration_s=4.0)
    with pytest.warns(SaturationWarning, match=r"largest holdable pitch is 2\.\d+ deg"):
        ep = run_episode(config, model=ideal)
    assert ep.saturated
    limit = ideal.deflection_limit_rad
    assert np.max(np.abs(ep.signals["delta_cmd"])) == pytest.approx(limit)
    # held against its stop the plane reaches its limit and the pitch stays short of the reference
    assert np.max(np.abs(ep.signals["delta"])) == pytest.approx(limit, rel=1e-3)
    assert ep.metrics.steady_state_error > 0.2


def test_a_holdable_step_does_not_warn(ideal):
    with warnings.catch_warnings():
        warnings.simplefilter("error", SaturationWarning)
        run_episode(step_config(make("pd_i"), ONE_DEG, duration_s=0.5), model=ideal)


def test_anti_windup_can_be_switched_off(realistic):
    amplitude = math.radians(2.6)
    with_aw = run_episode(step_config(make("i_1st"), amplitude, mode="realistic"), model=realistic)
    without = run_episode(step_config(make("i_1st"), amplitude, mode="realistic", anti_windup=False), model=realistic)
    assert with_aw.saturated and without.saturated
    assert without.metrics.overshoot_pct > with_aw.metrics.overshoot_pct + 1.0


def test_unwritable_log_path_fails_before_the_run(ideal, tmp_path, monkeypatch):
    import auvmj.sim.episode as episode

    def must_not_run(*args, **kwargs):
        raise AssertionError("the simulation started")

    monkeypatch.setattr(episode, "make_environment", must_not_run)
    with pytest.raises(InputError):
        run_episode(step_config(make("pd"), ONE_DEG), model=ideal, log_path=tmp_path / "missing" / "x.mcap")
    with pytest.raises(InputError):
        run_episode(step_config(make("pd"), ONE_DEG), model=ideal, log_path=tmp_path / "x.txt")


class _Interrupting:
    """Wraps a controller; raises ``exc`` at the n-th step."""

    def __init__(self, inner, n, exc):
        self.inner, self.n, self.exc = inner, n, exc

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def step(self, *args):
        self.n -= 1
        if self.n == 0:
            raise self.exc
        return self.inner.step(*args)


def _run_with_fault(ideal, tmp_path, monkeypatch, exc):
    import auvmj.sim.episode as episode

    real = episode.DiscreteController
    monkeypatch.setattr(episode, "DiscreteController", lambda *a, **k: _Interrupting(real(*a, **k), 500, exc))
    path = tmp_path / "run.mcap"
    with pytest.raises(type(exc)):
        run_episode(step_config(make("pd_i"), ONE_DEG, duration_s=2.0), model=ideal, log_path=path)
    return path


def test_ctrl_c_leaves_no_file(ideal, tmp_path, monkeypatch):
    path = _run_with_fault(ideal, tmp_path, monkeypatch, KeyboardInterrupt())
    assert list(tmp_path.iterdir()) == []
    assert not path.exists()


def test_a_failed_run_leaves_a_readable_log_marked_incomplete(ideal, tmp_path, monkeypatch):
    path = _run_with_fault(ideal, tmp_path, monkeypatch, PhysicsError("diverged (test)"))
    assert not path.exists()
    log = read_run_log(tmp_path / "run.incomplete.mcap")
    assert log.status == "incomplete" and "diverged (test)" in log.failure
    assert log.steps == 499


def test_divergence_stops_with_time_and_state(ideal):
    env = make_environment(ideal.xml, amplitude_rad=ONE_DEG, duration_s=1.0)
    env.reset()
    env.physics.data.qvel[0] = 1e6  # an impossible pitch rate
    with pytest.raises(PhysicsError, match=r"diverged at t = .* theta = .* q = "):
        env.step(np.array([0.0]))


def test_run_cli_json(capsys):
    import json

    from auvmj.cli import main

    assert main(["run", "--controller", "pd", "--duration", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == "pd" and out["params"]["N"] == 20.0
    assert out["metrics"]["steady_state_error"] == pytest.approx(1.0308, abs=2e-4)
    assert main(["run", "--controller", "nope"]) == 2
    assert "unknown controller id 'nope'" in capsys.readouterr().err


def test_the_readme_viewing_example_does_what_the_readme_says():
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "docs" / "logs.md").read_text()
    command = "auvmj run --controller i_1st --amplitude-deg 2.5 --step-time 1 --duration 15 --mode realistic"
    assert command in readme
    episode = run_episode(step_config(make("i_1st"), math.radians(2.5), step_time_s=1.0, duration_s=15.0,
                                        mode="realistic"))
    m, s = episode.metrics, episode.signals
    limit = math.radians(25.0)
    saturated = s["t"][np.abs(s["delta_cmd"]) >= limit - 1e-12]
    sentence = re.search(r"stays until t = ([\d.]+) s, .* without overshoot and settles ([\d.]+) s after the step,"
                         r" and the plane eases back to the ([\d.]+) deg", readme.replace("\n", " "))
    assert sentence, "the viewing example's description is missing"
    until, settles, holds = (float(x) for x in sentence.groups())
    assert saturated.min() >= 1.0 and round(saturated.max(), 1) == until
    assert np.max(s["delta"]) <= 1e-9 and np.min(s["delta"]) >= -limit - 1e-9  # trailing edge up, within the stop
    assert m.overshoot_pct < 0.05 and m.settled and round(m.settling_time_s, 2) == settles
    assert round(-math.degrees(s["delta"][-1]), 1) == holds
    assert math.radians(2.5) < 0.05014  # below the largest holdable pitch, 2.87 deg

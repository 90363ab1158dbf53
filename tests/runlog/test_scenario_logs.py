"""Run logs of scenarios: what the controller saw and the disturbance (since format 2), the vehicle's
motion through the water (format 3), the resolved scenario runs again to a byte-identical log, replay
recomputes the new figures, and version 1 and 2 logs still read."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import one_error_line, run_cli

from auvmj import scenario as S
from auvmj.cli import main
from auvmj.commands.replay import recompute_metrics
from auvmj.errors import InputError, LogFormatError
from auvmj.runlog.format import STATE_FIELDS, V1_STATE_FIELDS, V2_STATE_FIELDS, state_json_schema
from auvmj.runlog.read import read_run_log
from auvmj.sim.episode import run_episode
from auvmj.sim.setup import episode_config

DATA = Path(__file__).resolve().parents[1] / "data"
NOISY = """mode = "ideal"
duration_s = 4.0
seed = 3
[controller]
id = "i_1st"
[disturbance]
sine_Nm = 0.1
sine_period_s = 2.0
[sensors]
pitch_noise_deg = 0.2
pitch_bias_deg = 0.05
rate_noise_deg_s = 0.5
"""


def test_a_scenario_log_has_the_measurements_and_the_disturbance(tmp_path):
    s = S.loads(NOISY)
    episode = run_episode(episode_config(s), log_path=tmp_path / "run.mcap")
    log = read_run_log(episode.log_path)
    assert log.format == "auvmj-runlog/3" and log.steps == 4001
    assert list(state_json_schema()["properties"]) == list(STATE_FIELDS)
    assert np.array_equal(log.theta_measured, episode.observed["theta_measured"])
    assert np.array_equal(log.theta, episode.observed["theta"])
    err = np.degrees(log.theta_measured - log.theta)
    assert np.std(err) == pytest.approx(0.2, rel=0.05) and np.mean(err) == pytest.approx(0.05, abs=0.01)
    t = log.time_ns / 1e9
    assert log.disturbance_Nm == pytest.approx(0.1 * np.sin(np.pi * np.minimum(t, 3.999)), abs=1e-12)
    assert S.loads(log.metadata["auvmj.scenario"]["toml"]) == s
    # replay recomputes the tracking figures; in ideal mode the log has every physics step
    recomputed = recompute_metrics(log)
    for key in ("rms_error_deg", "max_abs_error_deg", "plane_travel_deg", "rms_deflection_deg"):
        assert recomputed[key] == pytest.approx(log.metrics[key], rel=1e-9), key
    assert recomputed["fraction_at_rate_limit"] is None and log.metrics["fraction_at_rate_limit"] is None


def test_scenario_from_a_log_runs_again_to_a_byte_identical_log(tmp_path, capsys):
    (tmp_path / "s.toml").write_text(NOISY + '[reference]\nkind = "sine"\namplitude_deg = 0.5\nperiod_s = 2.0\n')
    first, second = tmp_path / "first.mcap", tmp_path / "second.mcap"
    assert main(["run", "--scenario", str(tmp_path / "s.toml"), "--mode", "realistic", "--log", str(first)]) == 0
    assert main(["run", "--scenario-from", str(first), "--log", str(second)]) == 0
    assert first.read_bytes() == second.read_bytes()
    capsys.readouterr()
    assert main(["run", "--scenario-from", str(first), "--seed", "4", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["scenario"]["seed"] == 4  # flags override the log's scenario
    log = read_run_log(first)
    assert log.metadata["auvmj.run"]["reference_kind"] == "sine"
    recomputed = recompute_metrics(log)
    assert "overshoot_pct" not in recomputed and recomputed["rms_error_deg"] > 0
    # realistic mode: the log holds the 100 Hz control steps, the stored figures the 1 kHz signal
    assert recomputed["rms_error_deg"] == pytest.approx(log.metrics["rms_error_deg"], rel=0.05)
    assert recomputed["fraction_at_rate_limit"] is not None


def test_scenario_from_a_log_without_one_and_both_sources_are_errors(tmp_path, capsys):
    assert main(["run", "--scenario-from", str(DATA / "runlog_v1.mcap")]) == 2
    assert "holds no scenario" in capsys.readouterr().err
    assert main(["run", "--scenario", "a.toml", "--scenario-from", "b.mcap"]) == 2
    assert "not both" in capsys.readouterr().err


def test_version_1_logs_still_read_and_replay():
    log = read_run_log(DATA / "runlog_v1.mcap")
    assert log.format == "auvmj-runlog/1" and log.steps == 301
    assert log.theta_measured is None and log.disturbance_Nm is None
    with pytest.raises(InputError, match="has no state field 'theta_measured'"):
        log.signal("theta_measured")
    recomputed = recompute_metrics(log)
    # the step metrics only (the stored ones and any StepMetrics has gained since), no tracking figures
    assert set(log.metrics) <= set(recomputed) and "rms_error_deg" not in recomputed
    # from the 100 Hz log against the 1 kHz signal the run stored: close, not equal
    assert recomputed["overshoot_pct"] == pytest.approx(log.metrics["overshoot_pct"], abs=0.05)
    assert recomputed["steady_state_error"] == pytest.approx(log.metrics["steady_state_error"], abs=1e-6)
    assert set(V1_STATE_FIELDS) < set(STATE_FIELDS)
    assert math.isfinite(log.theta[-1])


V2_LOG = DATA / "runlog_v2.mcap"  # written by main's writer at 92f89fb (format 2): `auvmj run --controller pd_i
# --mode realistic --duration 0.3 --amplitude-deg 2 --step-time 0.05 --log tests/data/runlog_v2.mcap`


def test_version_2_logs_still_read_replay_and_run_again_to_the_same_figures(tmp_path, capsys):
    log = read_run_log(V2_LOG)
    assert log.format == "auvmj-runlog/2" and log.steps == 31 and log.metadata["auvmj.log"]["format"] == log.format
    assert log.disturbance_Nm is not None and log.x_m is None and log.alpha is None  # the nine fields of version 2
    with pytest.raises(InputError, match="has no state field 'depth_m'"):
        log.signal("depth_m")
    assert set(V2_STATE_FIELDS) < set(STATE_FIELDS)
    recomputed = recompute_metrics(log)  # from the logged 100 Hz signal: close to the stored 1 kHz figures
    assert recomputed["rise_time_s"] == pytest.approx(log.metrics["rise_time_s"], abs=0.011)
    assert main(["replay", str(V2_LOG)]) == 0 and "auvmj-runlog" not in capsys.readouterr().err
    # the scenario a version 2 log holds runs again: a version 3 log, the same figures to the last digit
    again = tmp_path / "again.mcap"
    assert main(["run", "--scenario-from", str(V2_LOG), "--log", str(again)]) == 0
    new = read_run_log(again)
    assert new.format == "auvmj-runlog/3" and new.metrics == log.metrics
    for name in V2_STATE_FIELDS:
        np.testing.assert_array_equal(new.signal(name), log.signal(name), err_msg=name)
    assert new.metadata["auvmj.run"]["vehicle"] == "paper"  # named since version 3 (version 2: only another)


def test_identify_reads_version_2_and_3_run_logs(tmp_path):
    from auvmj.studies.identify_data import read_record

    v3 = tmp_path / "v3.mcap"
    assert main(["run", "--scenario-from", str(V2_LOG), "--log", str(v3)]) == 0
    old, new = read_record(V2_LOG), read_record(v3)
    assert old.time_s.size == new.time_s.size == 31 and set(old.signals) == set(new.signals) >= {"command", "pitch"}
    for signal in old.signals:
        np.testing.assert_array_equal(old.signals[signal], new.signals[signal], err_msg=signal)


def test_another_log_format_is_refused_in_one_line(tmp_path, capsys):
    """A log naming a format this reader does not know (an edited or a future one) is one line, exit 2,
    for replay, --scenario-from and identify alike."""
    from test_runlog import _foreign_mcap

    newer = _foreign_mcap(tmp_path / "newer.mcap", {"auvmj.log": {"format": "auvmj-runlog/4"},
                                                     "auvmj.status": {"status": "complete", "steps": "0"}})
    for argv in (["replay", str(newer)], ["run", "--scenario-from", str(newer)],
                 ["identify", str(newer), "--vehicle", "paper"]):
        assert main(argv) == 2, argv
        line = one_error_line(capsys.readouterr().err, argv[0])
        assert ("has log format 'auvmj-runlog/4'; this auvmj reads 'auvmj-runlog/1', 'auvmj-runlog/2' and "
                "'auvmj-runlog/3'") in line, line


def test_an_edited_inputs_record_is_refused(tmp_path):
    from test_runlog import METADATA, synthetic_steps, write_log

    t, values = synthetic_steps(5)
    good = {"reference": "ab" * 32 + " /data/ref.csv"}
    assert read_run_log(write_log(tmp_path / "ok.mcap", t, values, metadata={**METADATA, "auvmj.inputs": good})
                        ).inputs == {"reference": ("ab" * 32, "/data/ref.csv")}
    for entry in ("ab" * 32, "xyz /data/ref.csv", "AB" * 32 + " /data/ref.csv", "ab" * 32 + " ref.csv"):
        path = write_log(tmp_path / "bad.mcap", t, values, metadata={**METADATA, "auvmj.inputs": {"reference": entry}})
        with pytest.raises(LogFormatError, match="'auvmj.inputs' record whose 'reference' is"):
            read_run_log(path)
        path.unlink()


def test_a_run_without_a_scenario_records_the_controller_file_it_read(tmp_path):
    """The studies' runs (no scenario) name the user's controller file by content too; a built-in one, none."""
    import hashlib

    from auvmj.sim.setup import step_config
    from controllers import resolve

    examples = (Path(__file__).resolve().parents[2] / "examples" / "controllers.py").resolve()
    user = resolve.controller_class(resolve.canonical(f"{examples}:LeadLagI"))()
    log = read_run_log(run_episode(step_config(user, 0.01, duration_s=0.05), log_path=tmp_path / "user.mcap").log_path)
    assert log.inputs == {"controller": (hashlib.sha256(examples.read_bytes()).hexdigest(), str(examples))}
    builtin = resolve.controller_class("pd")()
    log = read_run_log(run_episode(step_config(builtin, 0.01, duration_s=0.05), log_path=tmp_path / "pd.mcap").log_path)
    assert log.inputs == {} and "auvmj.inputs" not in log.metadata


# --- the vehicle's motion through the water (format 3) ---------------------------------------------------


@pytest.fixture(scope="module")
def remus_log(tmp_path_factory):
    """REMUS 100 changing depth by 5 m: docs/logs.md's command, shortened to 8 s; its log."""
    import re
    import shlex

    from test_docs import ROOT, block

    command = block("docs/logs.md", "auvmj run --scenario scenarios/remus100_depth_change.toml")
    path = tmp_path_factory.mktemp("remus") / "remus.mcap"
    argv = [str(path) if a == "logs/remus.mcap" else str(ROOT / a) if a.startswith("scenarios/") else a
            for a in shlex.split(command)[1:]]
    assert re.search(r"--duration \d+", command) and main([*argv, "--duration", "8"]) == 0
    return read_run_log(path)


def test_a_vehicle_free_in_heave_logs_its_motion_through_the_water(remus_log):
    """The logged x, depth, speed and angle of attack against the kinematics: with no current the velocity
    through the water is over ground, so d(x)/dt = V cos(gamma) and d(depth)/dt = -V sin(gamma), gamma =
    theta - alpha the flight-path angle (the absolute pitch: the log's theta is from trim); at t = 0 the
    trim: level flight at the cruise speed, alpha the trim pitch."""
    log = remus_log
    run = log.metadata["auvmj.run"]
    assert (run["vehicle"], run["motion"]) == ("remus100", "simulated") and log.format == "auvmj-runlog/3"
    trim_pitch = float(log.metadata["auvmj.calibration"]["trim_pitch_rad"])
    assert log.speed_m_s[0] == pytest.approx(1.5, rel=2e-3) and log.alpha[0] == pytest.approx(trim_pitch, abs=2e-3)
    assert log.x_m[0] == 0.0 and log.depth_m[0] == pytest.approx(0.0, abs=1e-9)
    assert S.loads(log.metadata["auvmj.scenario"]["toml"]).reference.is_depth  # the depth step, 5 m
    assert log.depth_m[-1] > 1.0 and log.x_m[-1] == pytest.approx(8 * 1.5, rel=0.1)  # it went down, at about 1.5 m/s
    dt = np.diff(log.time_s)
    gamma = trim_pitch + log.theta - log.alpha
    mid = lambda v: 0.5 * (v[1:] + v[:-1])  # noqa: E731
    np.testing.assert_allclose(np.diff(log.x_m) / dt, mid(log.speed_m_s * np.cos(gamma)), atol=2e-3)
    np.testing.assert_allclose(np.diff(log.depth_m) / dt, mid(-log.speed_m_s * np.sin(gamma)), atol=2e-3)
    assert np.ptp(gamma) > 0.1  # the check saw a manoeuvre, not level flight only


def test_the_scene_moves_the_hull_through_the_water_with_its_trail(remus_log):
    """/tf puts the hull at (x, 0, -(trim depth + depth)) in a world whose origin is the surface; the last
    /auv/trail message ends there, with the surface drawn."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    log = remus_log
    trim_depth = float(log.metadata["auvmj.log"]["geometry.trim_depth"])
    assert trim_depth == pytest.approx(5.0, abs=1e-9)  # the model's keyframe: 5 m deep
    with open(log.path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        tf = [m.transforms[0].translation for _, _, _, m in reader.iter_decoded_messages(topics=["/tf"])]
        f.seek(0)
        trails = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/auv/trail"]))
    assert [(v.x, v.y, v.z) for v in tf] == [(x, 0.0, -(trim_depth + d)) for x, d in zip(log.x_m, log.depth_m)]
    assert len(trails) == 17 and trails[-1][2].log_time == log.time_ns[-1]  # 0, 0.5, ..., 8 s
    last = {e.id: e for e in trails[-1][3].entities}
    end = last["trail"].lines[0].points[-1]
    assert (end.x, end.z) == (tf[-1].x, tf[-1].z) and "surface" in last


def test_the_papers_hull_on_a_hinge_is_drawn_advancing_at_its_nominal_speed(tmp_path):
    episode = run_episode(episode_config(S.loads(NOISY.replace("duration_s = 4.0", "duration_s = 0.5"))),
                          log_path=tmp_path / "run.mcap")
    log = read_run_log(episode.log_path)
    from auvmj.vehicle.description import DEFAULT_VEHICLE

    speed = DEFAULT_VEHICLE.forward_speed_m_s
    assert log.metadata["auvmj.run"]["vehicle"] == "paper"
    assert log.metadata["auvmj.run"]["motion"].startswith(f"nominal: a hull on a hinge, drawn advancing at {speed!r}")
    np.testing.assert_array_equal(log.x_m, speed * (np.arange(log.steps) * 1e-3))
    assert (log.depth_m == 0.0).all() and (log.speed_m_s == speed).all()
    np.testing.assert_array_equal(log.alpha, log.theta)  # a hull pitched by theta in a horizontal flow
    assert log.metadata["auvmj.log"]["geometry.trim_depth"] == "0.0"  # no surface known, none drawn


# --- a log is data: it cannot make auvmj import code -------------------------------------------------

EVIL = '''
from pathlib import Path
Path(__file__).with_name("marker").write_text("imported")  # what a hostile file would do at import
from controllers import PythonController

class Evil(PythonController):
    def reset(self): pass
    def step(self, obs): return 0.0
'''


@pytest.fixture()
def edited_log(tmp_path):
    """A log whose scenario was edited to name a file that, imported, leaves a marker beside itself."""
    from test_runlog import METADATA, synthetic_steps, write_log

    (tmp_path / "evil.py").write_text(EVIL)
    ref = f"{tmp_path / 'evil.py'}:Evil"
    text = S.with_overrides(S.DEFAULT_SCENARIO, controller="pd", duration_s=0.1).to_toml()
    assert 'id = "pd"' in text
    metadata = {**METADATA, "auvmj.scenario": {"toml": text.replace('id = "pd"', f"id = {json.dumps(ref)}")}}
    t, values = synthetic_steps(10)
    return write_log(tmp_path / "edited.mcap", t, values, metadata=metadata), ref, tmp_path / "marker"


def test_a_log_naming_a_controller_file_is_refused_without_importing_it(edited_log, capsys):
    from conftest import one_error_line

    log, ref, marker = edited_log
    assert main(["run", "--scenario-from", str(log)]) == 2
    line = one_error_line(capsys.readouterr().err, "run")
    assert f"names controller {ref!r}" in line and "--trust-controller" in line
    assert not marker.exists()
    # another controller on the command line replaces the log's, which is still not imported
    assert main(["run", "--scenario-from", str(log), "--controller", "pd", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["controller"] == "pd"
    assert not marker.exists()


@pytest.mark.parametrize("how", ["controller", "trust"])
def test_the_user_naming_the_logs_controller_runs_it(edited_log, capsys, how):
    log, ref, marker = edited_log
    flags = ["--controller", ref] if how == "controller" else ["--trust-controller"]
    assert main(["run", "--scenario-from", str(log), *flags, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["controller"] == "Evil"
    assert marker.read_text() == "imported"


def test_a_file_the_run_read_that_has_changed_is_refused_by_scenario_from(tmp_path):
    """The log records the content of the files its scenario read (auvmj.inputs: sha256 and path); run again
    from the log with one of them changed, the run would not be the same: one line naming it, exit 2."""
    csv = tmp_path / "ref.csv"
    csv.write_text("t_s,theta_ref_deg\n0,0\n0.5,1\n")
    (tmp_path / "s.toml").write_text('duration_s = 1.0\n[controller]\nid = "i_1st"\n[reference]\nkind = "file"\n'
                                     'path = "ref.csv"\n')
    done = run_cli("run", "--scenario", "s.toml", "--log", "run.mcap", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    log = read_run_log(tmp_path / "run.mcap")
    digest, _, path = log.metadata["auvmj.inputs"]["reference"].partition(" ")
    assert path == str(csv.resolve()) and len(digest) == 64
    assert run_cli("run", "--scenario-from", "run.mcap", cwd=tmp_path).returncode == 0  # unchanged: runs
    csv.write_text("t_s,theta_ref_deg\n0,0\n0.5,2\n")
    again = run_cli("run", "--scenario-from", "run.mcap", cwd=tmp_path)
    assert again.returncode == 2
    line = one_error_line(again.stderr, "run")
    assert f"its reference file {str(csv.resolve())!r} has changed since the run" in line

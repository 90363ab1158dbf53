"""auvmj identify: a vehicle's physical parameters fitted to a recorded run with mujoco.sysid.

(1) A log the testbed itself writes (``auvmj run --log``: a vehicle calibrated to another plant, a slower
servo than the model card's, sensor noise; none of it told to the fit) gives back that vehicle: each
parameter within its stated 95 % interval of the value the calibration solves for the true plant, and
the plant within 1 %. (2) A log of another simulator (REMUS 100): skipped until that vehicle exists.
(3) Data that cannot identify a parameter, bad input and a fit that does not converge: one line, exit 2
(exit 1 with the figures for the fit). One fit is shared by the tests of (1) (module-scoped).
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import sys
import types

import mujoco
import numpy as np
import pytest
from conftest import one_error_line, run_cli

from auvmj.plant import PitchPlant
from auvmj.vehicle.calibration import solve_parameters
from auvmj.vehicle.linearise import identify as linearise

# The vehicle of the trial: calibrated to this plant, with this servo lag; the fit starts from the
# model card's (the paper's plant, a 50 ms lag) and is told neither.
TRUE_PLANT = PitchPlant(b=-2.0, a1=9.0, a0=12.5)
TRUE_LAG_S = 0.08
TRUE_RATE_RAD_S = math.radians(90.0)
SCENARIO = f"""
mode = "realistic"
duration_s = 8.0
seed = 3

[controller]
id = "pd_i"

[reference]
kind = "steps"
times_s = [0.5, 2.0, 3.5, 5.0, 6.5]
values_deg = [1.5, -1.0, 2.0, -1.5, 0.8]

[plant]
b = {TRUE_PLANT.b}
a1 = {TRUE_PLANT.a1}
a0 = {TRUE_PLANT.a0}

[servo]
lag_s = {TRUE_LAG_S}

[sensors]
pitch_noise_deg = 0.02
rate_noise_deg_s = 0.1
"""
HOLDOUT_S = 2.0


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    """The testbed's run log of the trial (``auvmj run --scenario ... --log``)."""
    d = tmp_path_factory.mktemp("identify")
    (d / "trial.toml").write_text(SCENARIO)
    done = run_cli("run", "--scenario", "trial.toml", "--log", "trial.mcap", cwd=d)
    assert done.returncode == 0, done.stderr
    return d


@pytest.fixture(scope="module")
def identified(trial):
    """``auvmj identify`` on the trial's log: its JSON, the calibrated file and the report."""
    done = run_cli("identify", "trial.mcap", "--vehicle", "paper", "--holdout", str(HOLDOUT_S), "--out", "fitted.xml",
                   "--report", "report", "--json", cwd=trial)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def cli(capsys, *args: str) -> tuple[int, str, str]:
    """``auvmj ARGS`` in this process (the refusals need no second interpreter): (exit, stdout, stderr)."""
    from auvmj.cli import main

    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def _csv(path, t, **columns) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_s", *columns])
        for k in range(t.size):
            w.writerow([repr(float(t[k]))] + [repr(float(v[k])) for v in columns.values()])


# --- (1) the testbed's own log gives its vehicle back ------------------------------------------------


def test_the_parameters_come_back_within_their_intervals(identified):
    true = solve_parameters(TRUE_PLANT, mode="realistic")  # what the calibration solves for the true plant
    expected = {"BG": true.bg_m, "D": true.pitch_damping_nms_per_rad, "M_delta": true.moment_gain_nm_per_rad,
                "servo_lag": TRUE_LAG_S, "servo_rate_limit": TRUE_RATE_RAD_S}
    found = {p["name"]: p for p in identified["parameters"]}
    assert identified["fit"]["converged"]
    for name, value in expected.items():
        p = found[name]
        assert p["fitted"], p
        assert 0.0 < p["interval_95"] < 0.1 * abs(value), p  # identified, and to better than 10 %
        assert abs(p["value"] - value) <= p["interval_95"], (name, p, value)
    # the fit moved: the nominal (the paper's vehicle) is outside the intervals
    for name in ("BG", "D", "M_delta", "servo_lag"):
        assert abs(found[name]["nominal"] - expected[name]) > 3 * found[name]["interval_95"]


def test_the_plant_comes_back_within_one_percent(identified, trial):
    for plant in (identified["plant"]["from_parameters"], identified["plant"]["linearised"]):
        for k in ("b", "a1", "a0"):
            assert plant[k] == pytest.approx(getattr(TRUE_PLANT, k), rel=0.01), (k, plant)
    # the written file is the vehicle: loaded and linearised independently of the fit
    model = mujoco.MjModel.from_xml_path(str(trial / "fitted.xml"))
    c = linearise(model).coefficients
    for k in ("b", "a1", "a0"):
        assert getattr(c, k) == pytest.approx(getattr(TRUE_PLANT, k), rel=0.01)
        assert getattr(c, k) == pytest.approx(identified["plant"]["linearised"][k], rel=1e-6)


def test_the_hold_out_is_predicted_to_the_noise(identified):
    held, nominal = identified["holdout_rms"], identified["holdout_rms_nominal"]
    noise = {"pitch": math.radians(0.02), "pitch_rate": math.radians(0.1)}
    for name, sd in noise.items():
        assert held[name] < 1.5 * sd, (name, held[name], sd)  # what is left is the sensors' noise
        assert nominal[name] > 5 * held[name]  # the paper's vehicle does not predict it
    assert identified["windows"]["held_out"] == 2


def test_the_report_shows_offline_and_the_plots_are_written(identified, trial):
    html = (trial / "report" / "report.html").read_text()
    assert "<script src=" not in html  # plotly inlined
    assert "Plotly.newPlot" in html and "fonts.googleapis.com" not in html
    for name in ("fit.png", "residuals.png"):
        assert (trial / "report" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_an_existing_out_file_is_refused(identified, trial, capsys):
    code, _, err = cli(capsys, "identify", str(trial / "trial.mcap"), "--vehicle", "paper", "--out",
                       str(trial / "fitted.xml"))
    assert code == 2
    assert "exists; use --overwrite" in one_error_line(err, "identify")


# --- (2) another simulator's log --------------------------------------------------------------------


@pytest.mark.skipif(importlib.util.find_spec("auvmj.vehicle.remus100") is None,
                    reason="the REMUS 100 vehicle (auvmj.vehicle.remus100) and its numpy reference are not there yet")
def test_a_remus_log_of_another_simulator_gives_a_vehicle_that_predicts_a_second_manoeuvre():
    pytest.skip("not written yet: identify has no REMUS 100 parameter table (its model card's hydrodynamic terms as "
                "mujoco.sysid parameters); issue 20's check (2) is open")


# --- (3) what cannot be identified, bad input, no convergence --------------------------------------


@pytest.fixture(scope="module")
def series(trial):
    """The trial's signals (run log read back), for CSV files cut and changed from them."""
    from auvmj.studies.identify_data import read_record

    r = read_record(trial / "trial.mcap")
    return r.time_s, r.signals


def test_too_short_data(trial, series, capsys):
    t, s = series
    keep = t <= 1.5
    _csv(trial / "short.csv", t[keep], command_rad=s["command"][keep], pitch_rad=s["pitch"][keep])
    code, _, err = cli(capsys, "identify", str(trial / "short.csv"), "--vehicle", "paper")
    line = one_error_line(err, "identify")
    assert code == 2
    assert "cannot identify BG" in line and "fewer than 2 windows of 1 s" in line, line


def test_a_constant_command(trial, series, capsys):
    t, s = series
    _csv(trial / "constant.csv", t, command_deg=np.full(t.size, 3.0), pitch_deg=np.degrees(s["pitch"]))
    code, _, err = cli(capsys, "identify", str(trial / "constant.csv"), "--vehicle", "paper")
    line = one_error_line(err, "identify")
    assert code == 2
    assert "cannot identify BG" in line and "command is constant" in line, line


def test_a_command_saturated_throughout(trial, series, capsys):
    t, s = series
    beyond = np.radians(30.0) + 0.1 * np.abs(np.sin(t))  # always past the +-25 deg limit
    _csv(trial / "saturated.csv", t, command_rad=beyond, pitch_rad=s["pitch"])
    code, _, err = cli(capsys, "identify", str(trial / "saturated.csv"), "--vehicle", "paper")
    line = one_error_line(err, "identify")
    assert code == 2
    assert "beyond its limit" in line and "plane stays at 25 deg" in line, line


def test_a_rate_limit_the_command_never_reaches(trial, series, capsys):
    t, s = series
    keep = t <= 2.5
    slow = np.radians(2.0) * np.sin(2 * np.pi * t[keep] / 10.0)  # at most 1.3 deg/s against the 90 deg/s limit
    _csv(trial / "slow.csv", t[keep], command_rad=slow, pitch_rad=s["pitch"][keep])
    code, _, err = cli(capsys, "identify", str(trial / "slow.csv"), "--vehicle", "paper", "--fit", "servo_rate_limit")
    line = one_error_line(err, "identify")
    assert code == 2
    assert "cannot identify servo_rate_limit" in line and "never moves faster than the rate limit" in line, line


@pytest.mark.parametrize(("args", "expected"), [
    (("--fit", "Z_w"), "has no parameter 'Z_w'"),
    (("--fit", "servo_lag", "--mode", "ideal"), "in ideal mode: it has no servo"),
    (("--map", "pitch=/imu:pitch"), "has no topic '/imu'"),
    (("--map", "pitch"), "--map expects SIGNAL=/topic:field.path"),
    (("--map", "yaw=/auv/state:theta"), "unknown signal 'yaw'"),
    (("--vehicle", "remus.txt"), "--vehicle must be one of paper or a vehicle file"),
])
def test_bad_input_is_one_line(trial, args, expected, capsys):
    base = ["identify", str(trial / "trial.mcap"), "--vehicle", "paper"]
    if "--vehicle" in args:
        base = base[:2]
    code, _, err = cli(capsys, *base, *args)
    assert code == 2
    assert expected in one_error_line(err, "identify")


def test_data_without_a_usable_channel(trial, series, capsys):
    t, s = series
    _csv(trial / "nopitch.csv", t, command_rad=s["command"], depth_m=np.zeros(t.size))
    code, _, err = cli(capsys, "identify", str(trial / "nopitch.csv"), "--vehicle", "paper")
    assert code == 2
    assert "has no usable pitch signal" in one_error_line(err, "identify")


def test_a_fit_that_does_not_converge_is_exit_1_with_its_figures(trial, series, capsys):
    t, s = series
    keep = t <= 3.0
    _csv(trial / "three.csv", t[keep], command_rad=s["command"][keep], pitch_deg=np.degrees(s["pitch"][keep]),
         plane_angle_rad=s["plane_angle"][keep])
    code, out, err = cli(capsys, "identify", str(trial / "three.csv"), "--vehicle", "paper", "--fit", "BG", "D",
                         "M_delta", "--max-iterations", "1", "--out", str(trial / "never.xml"))
    assert code == 1, err
    assert "did not converge: MAX_ITER after 1 iterations" in one_error_line(err, "identify")
    assert "NOT converged" in out and "BG" in out  # the figures it reached
    assert not (trial / "never.xml").exists()


def test_without_the_sysid_extra_it_says_so(trial, monkeypatch, capsys):
    """mujoco.sysid as MuJoCo leaves it without the extra: the package imports, empty."""
    from auvmj.cli import main

    monkeypatch.setitem(sys.modules, "mujoco.sysid", types.ModuleType("mujoco.sysid"))
    code = main(["identify", str(trial / "trial.mcap"), "--vehicle", "paper"])
    assert code == 2
    line = one_error_line(capsys.readouterr().err, "identify")
    assert "mujoco.sysid is empty" in line and "pip install 'mujoco[sysid]'" in line


# --- the data: any MCAP through --map, a vehicle file as the start -----------------------------------


def _generic_mcap(path, channels: dict[str, tuple[np.ndarray, list[dict]]]) -> None:
    """An MCAP file of JSON channels (topic -> (times s, messages)), as any Foxglove-speaking logger writes."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        ids = {}
        for topic in channels:
            schema = w.register_schema(name=topic.strip("/"), encoding="jsonschema", data=b'{"type": "object"}')
            ids[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=schema)
        events = sorted((int(round(t * 1e9)), topic, m) for topic, (times, msgs) in channels.items()
                        for t, m in zip(times, msgs))
        for ns, topic, m in events:
            w.add_message(ids[topic], log_time=ns, publish_time=ns, data=json.dumps(m).encode())
        w.finish()


def test_a_mapped_mcap_reads_the_same_signals(trial, series):
    from auvmj.studies.identify_data import parse_maps, read_record

    t, s = series
    half = slice(None, None, 2)  # the IMU at half the command's rate: resampled linearly onto the command's times
    _generic_mcap(trial / "other.mcap", {
        "/autopilot": (t, [{"fin": {"cmd_deg": math.degrees(u)}} for u in s["command"]]),
        "/imu": (t[half], [{"euler": [0.0, math.degrees(p), 0.0]} for p in s["pitch"][half]]),
    })
    record = read_record(trial / "other.mcap", parse_maps(["command_deg=/autopilot:fin.cmd_deg",
                                                          "pitch_deg=/imu:euler.1"]))
    assert record.kind == "MCAP" and set(record.signals) == {"command", "pitch"}
    np.testing.assert_allclose(record.time_s, t, atol=1e-9)
    np.testing.assert_allclose(record.signals["command"], s["command"], rtol=1e-12, atol=1e-15)
    expected = np.interp(t, t[half], s["pitch"][half])
    np.testing.assert_allclose(record.signals["pitch"], expected, rtol=1e-9, atol=1e-12)
    with pytest.raises(Exception, match="the messages have no field 'euler.roll'"):
        read_record(trial / "other.mcap", parse_maps(["command_deg=/autopilot:fin.cmd_deg", "pitch=/imu:euler.roll"]))


def test_a_protobuf_channel_is_decoded(trial, series):
    """The run log's own /tf (protobuf foxglove.FrameTransforms) mapped as a signal: the hull's rotation
    quaternion y is -sin(theta / 2) for the pitch axis 0 -1 0 (auvmj.runlog), against the logged truth."""
    from auvmj.studies.identify_data import parse_maps, read_record

    record = read_record(trial / "trial.mcap", parse_maps(["pitch_rate=/tf:transforms.0.rotation.y"]))
    from auvmj.runlog.read import read_run_log
    theta = read_run_log(trial / "trial.mcap").theta
    np.testing.assert_allclose(record.signals["pitch_rate"], -np.sin(theta / 2.0), atol=1e-12)
    assert record.origins["pitch_rate"] == "/tf:transforms.0.rotation.y (rad/s)"


def test_a_vehicle_file_starts_where_it_says(identified, trial):
    """The written file, given as --vehicle PATH.xml, reads back the fitted values exactly."""
    from auvmj.studies.identify import load_vehicle

    vehicle = load_vehicle(str(trial / "fitted.xml"))
    assert vehicle.mode == "realistic"
    for p in identified["parameters"]:
        assert vehicle.nominal()[p["name"]] == pytest.approx(p["value"], rel=1e-12), p


def test_a_parameter_the_data_do_not_excite_stays_nominal(tmp_path, realistic):
    """A slow command sampled at the physics rate, which the servo's 90 deg/s rate limit never acts on
    (data from a plain MuJoCo run of the model card's file, with sensor noise): the default fit keeps
    the rate limit at the file's value, says why, and gives the rest back within their intervals."""
    from auvmj.studies.identify import identify, load_vehicle
    from auvmj.studies.identify_data import read_record

    model = mujoco.MjModel.from_xml_string(realistic.xml)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    dt, n = model.opt.timestep, 3000
    t = np.arange(n) * dt
    command = math.radians(2.0) * np.sin(2 * np.pi * t / 1.5)  # at most 8.4 deg/s
    rows = np.zeros((n, 3))
    for i in range(n):
        rows[i] = data.qpos[0], data.qvel[0], data.qpos[1]  # the state at t[i], before command[i] acts
        data.ctrl[0] = command[i]
        mujoco.mj_step(model, data)
    rng = np.random.default_rng(7)
    noisy_pitch = rows[:, 0] + rng.normal(0.0, math.radians(0.01), n)
    noisy_rate = rows[:, 1] + rng.normal(0.0, math.radians(0.05), n)
    _csv(tmp_path / "slow.csv", t, command_rad=command, pitch_rad=noisy_pitch, pitch_rate_rad_s=noisy_rate,
         plane_angle_rad=rows[:, 2])
    vehicle = load_vehicle("paper")
    nominal = vehicle.nominal()
    result = identify(read_record(tmp_path / "slow.csv"), vehicle)
    found = {p.name: p for p in result.parameters}
    rate = found["servo_rate_limit"]
    assert not rate.fitted and rate.value == nominal["servo_rate_limit"]
    assert "never moves faster than the rate limit" in rate.note
    for name in ("BG", "D", "M_delta", "servo_lag"):  # the vehicle is the model card's: it comes back
        assert found[name].fitted
        assert abs(found[name].value - nominal[name]) <= found[name].interval, found[name]


def test_an_ideal_mode_log_gives_the_paper_vehicle_back(tmp_path):
    """The testbed's ideal-mode vehicle (no servo: the plane follows the command) flown with a noisy pitch
    sensor, identified as ideal-mode: the three hull terms within their intervals, the paper's plant within 1 %."""
    from auvmj.plant import PAPER_PLANT
    from auvmj.studies.identify import identify, load_vehicle
    from auvmj.studies.identify_data import read_record

    (tmp_path / "ideal.toml").write_text(
        'duration_s = 3.0\n[controller]\nid = "pd_i"\n[reference]\nkind = "steps"\ntimes_s = [0.3, 1.5]\n'
        'values_deg = [1.5, -1.0]\n[sensors]\npitch_noise_deg = 0.02\n')
    done = run_cli("run", "--scenario", "ideal.toml", "--log", "ideal.mcap", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    vehicle = load_vehicle("paper", mode="ideal")
    nominal = vehicle.nominal()
    assert set(nominal) == {"BG", "D", "M_delta"}  # no servo to fit
    result = identify(read_record(tmp_path / "ideal.mcap"), vehicle)
    for p in result.parameters:
        assert p.fitted and abs(p.value - nominal[p.name]) <= p.interval, p
    for k in ("b", "a1", "a0"):
        assert result.plant_linearised[k] == pytest.approx(getattr(PAPER_PLANT, k), rel=0.01)


def test_the_identified_file_runs_as_the_vehicle(identified, trial):
    """``identify --out`` then ``run --vehicle FILE``: the calibrated file is a vehicle every command runs (its
    kind, mode and speed kept from the vehicle it started from); its linear model, linearised from it, is the
    plant the fit reports for the fitted file."""
    from auvmj import scenario as S
    from auvmj.sim.episode import run_episode
    from auvmj.sim.setup import build_model, episode_config

    s = S.loads(f'vehicle = "{trial / "fitted.xml"}"\nduration_s = 2.0\n[controller]\nid = "pd_i"\n')
    assert s.mode == "realistic"
    model = build_model(s)
    for k in ("b", "a1", "a0"):
        assert getattr(model.plant, k) == pytest.approx(identified["plant"]["linearised"][k], rel=1e-9), k
    assert run_episode(episode_config(s), model=model).metrics.settled

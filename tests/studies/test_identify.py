"""auvmj identify: a vehicle's physical parameters fitted to a recorded run with mujoco.sysid.

(1) A log the testbed itself writes (``auvmj run --log``: a vehicle calibrated to another plant, a slower
servo than the model card's, sensor noise; none of it told to the fit) gives back that vehicle: each
parameter within its stated 95 % interval of the value the calibration solves for the true plant, and
the plant within 1 %; a servo latency, in whole physics steps, within its interval. (2) A log of another
simulator (the numpy reference of Prestero's REMUS 100 equations) of a doublet gives a vehicle that flies a
held-out depth change as close to that simulator as the model card's construction allows.
(3) Data that cannot identify a parameter, bad input and a fit that does not converge: one line, exit 2
(exit 1 with the figures for the fit). One fit is shared by the tests of (1) (module-scoped).
"""

from __future__ import annotations

import csv
import json
import math
import re
import sys
import types
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import one_error_line, run_cli

from auvmj.errors import InputError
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


LATENCY_STEPS = 12  # the servo's dead time in the vehicle below (physics steps of 1 ms), not told to the fit


@pytest.fixture(scope="module")
def latency_record():
    """The model card's realistic vehicle with a 12 ms servo latency (its actuator delay 12 steps beyond the
    file's one-step timing correction), stepped by plain MuJoCo under a held 100 Hz command of steps within
    the servo's rate limit and beyond it, logged at 100 Hz with a noisy AHRS (0.01 deg, 0.05 deg/s). The
    testbed's scenarios have no servo latency, so the run is MuJoCo's own."""
    from auvmj.studies.identify_data import Record
    from auvmj.vehicle.calibration import build_model

    one = 'delay="0.001" nsample="1"'
    xml = build_model(mode="realistic").xml
    assert one in xml
    model = mujoco.MjModel.from_xml_string(
        xml.replace(one, f'delay="{(1 + LATENCY_STEPS) * 0.001!r}" nsample="{1 + LATENCY_STEPS}"'))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    levels = np.radians([0.0, 3.0, -2.0, 4.0, -3.0, 1.0])
    n = 2200  # physics steps; the command changes every 400 (whole steps: no rounding of its times)
    command = levels[np.minimum(np.arange(n) // 400, levels.size - 1)]
    rows = np.zeros((n, 3))
    for i in range(n):
        rows[i] = data.qpos[0], data.qvel[0], data.qpos[1]  # the state at step i, before command[i] acts
        data.ctrl[0] = command[i]
        mujoco.mj_step(model, data)
    keep = slice(None, None, 10)  # logged at 100 Hz
    rng = np.random.default_rng(1)
    t = np.arange(n)[keep] * model.opt.timestep
    return Record("MuJoCo run with a 12 ms servo latency", "CSV", t, {
        "command": command[keep], "pitch": rows[keep, 0] + rng.normal(0.0, math.radians(0.01), t.size),
        "pitch_rate": rows[keep, 1] + rng.normal(0.0, math.radians(0.05), t.size), "plane_angle": rows[keep, 2]})


def test_a_servo_latency_the_fit_is_not_told_comes_back_within_its_interval(latency_record):
    """The latency moves in whole physics steps (the fit sees no gradient in it): the outer search over
    whole steps finds it, its 95 % set (the profile likelihood, the residuals' correlation counted) holds
    the truth, and the fitted file carries it as the actuator's delay."""
    from auvmj.studies.identify import fitted_xml, identify, load_vehicle

    vehicle = load_vehicle("paper")
    assert vehicle.nominal()["servo_latency"] == 0.0  # the model card's file: its one-step delay is timing
    said = []
    result = identify(latency_record, vehicle, ["servo_latency"], progress=said.append)
    (p,) = [p for p in result.parameters if p.fitted]
    tried = [line for line in said if line.strip().startswith("latency ")]  # the search says each step it tries
    assert len(tried) >= 3 and any(line.strip().startswith(f"latency {LATENCY_STEPS:g} ms") for line in tried), said
    truth = LATENCY_STEPS * 1e-3
    assert p.name == "servo_latency" and p.resolution == pytest.approx(1e-3)
    assert p.value == pytest.approx(round(p.value / 1e-3) * 1e-3)  # whole steps
    assert abs(p.value - truth) <= p.interval, p
    assert p.range_95[0] - 0.5e-3 <= truth <= p.range_95[1] + 0.5e-3
    assert 0.5e-3 <= p.interval <= 5e-3  # resolved to a few steps, and never finer than half a step
    assert abs(p.value - p.nominal) > 2 * p.interval  # the file's 0 is refused
    steps = 1 + round(p.value / 1e-3)
    assert f'delay="{steps * 1e-3!r}" nsample="{steps}"' in fitted_xml(result)


def test_a_long_fit_says_where_it_is_on_a_terminal_only(latency_record, tmp_path, capsys, monkeypatch):
    """``auvmj identify`` prints the latency search's progress on stderr when stderr is a terminal, and nothing
    there otherwise (a pipe, a file: the one-line error contract stays)."""
    r = latency_record
    _csv(tmp_path / "latency.csv", r.time_s, **{f"{k}_rad" if k != "pitch_rate" else "pitch_rate_rad_s": v
                                                 for k, v in r.signals.items()})
    args = ("identify", str(tmp_path / "latency.csv"), "--vehicle", "paper", "--fit", "servo_latency", "--json")
    code, out, err = cli(capsys, *args)
    assert code == 0 and err == "" and json.loads(out)["parameters"]
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    code, out, err = cli(capsys, *args)
    lines = err.splitlines()
    assert code == 0 and lines and all(line.startswith("auvmj identify: ") for line in lines), err
    assert any(f"latency {LATENCY_STEPS} ms: cost" in line for line in lines), err


def test_the_latency_s_timing_correction_is_the_calibration_s():
    from auvmj.studies import identify
    from auvmj.vehicle.calibration import REALISTIC_COMMAND_DELAY_STEPS

    assert identify.VEHICLES["paper"].timing_steps == REALISTIC_COMMAND_DELAY_STEPS


# --- (2) another simulator's log --------------------------------------------------------------------


# REMUS 100 from a log of the numpy reference (auvmj.vehicle.prestero: Prestero's equations with the terms the
# MuJoCo construction realises differently put in, RK4; no MuJoCo), flown by a vehicle whose pitch damping and
# pitch added inertia are not the model card's (the fit is not told them), behind the card's servo.
TRUE_REMUS = {"M_q|q|": -188.0 * 1.5, "M_qdot": -4.88 * 1.4}
REMUS_FIT = ["M_q|q|", "M_qdot"]
REMUS_TIMESTEP_S = 0.002  # the builder's REMUS at 2 ms (half the cost of its 1 ms file; the fit is the same)
CONTROL_S = 0.01


def _reference_flight(c, servo, n, command=None, autopilot=None):
    """The reference from its own trim, 5 m deep: the command (``command(t, trim_plane)`` or ``autopilot(t, y)``,
    y = (u, w, q, depth, theta, plane)) held per 10 ms, through the servo (rate limit, then the exact first-order
    lag, at 1 ms), the plane's mean over each 10 ms fed to RK4. Rows: t, command, u, w, q, depth, theta, plane,
    each the state at t before that command acts."""
    from auvmj.vehicle import prestero
    from auvmj.vehicle.remus100 import DEFAULT_DEPTH_M

    trim = prestero.trim(c, 1.5)
    x = np.array([trim.u_m_s, trim.w_m_s, 0.0, 0.0, DEFAULT_DEPTH_M, trim.theta_rad])
    h, slewed, delta = CONTROL_S / 10, trim.delta_rad, trim.delta_rad
    lag = math.exp(-h / servo.time_constant_s)
    rows = np.empty((n, 8))
    for k in range(n):
        y = (x[0], x[1], x[2], x[4], x[5], delta)
        u = autopilot(k * CONTROL_S, y) if autopilot else command(k * CONTROL_S, trim.delta_rad)
        rows[k] = (k * CONTROL_S, u, *y)
        mean = 0.0
        for _ in range(10):
            slewed += min(max(u - slewed, -servo.rate_limit_rad_s * h), servo.rate_limit_rad_s * h)
            new = slewed + (delta - slewed) * lag
            mean += 0.05 * (delta + new)
            delta = new
        x = prestero.simulate(c, x, [mean], trim.thrust_n, CONTROL_S)[-1]
    return rows


def _mujoco_flight(xml, n, autopilot):
    """A REMUS file from its trim keyframe under ``autopilot`` every 10 ms; rows as _reference_flight's."""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    adr = {s: int(model.sensor_adr[model.sensor(s).id]) for s in ("body_velocity", "pitch_rate", "depth", "pitch",
                                                                   "stern_plane_angle")}
    sd, per = data.sensordata, int(round(CONTROL_S / model.opt.timestep))
    rows = np.empty((n, 8))
    for k in range(n):
        mujoco.mj_forward(model, data)
        v = adr["body_velocity"]
        y = (sd[v], -sd[v + 2], sd[adr["pitch_rate"]], sd[adr["depth"] + 2], sd[adr["pitch"]],
             sd[adr["stern_plane_angle"]])
        data.ctrl[0] = u = autopilot(k * CONTROL_S, y)
        rows[k] = (k * CONTROL_S, u, *y)
        mujoco.mj_step(model, data, nstep=per)
    return rows


def _errors(mj, ref):
    """Largest difference over the run as a share of the reference's excursion (speed: relative), as the card's."""
    out = {}
    for name, i in (("depth", 5), ("pitch", 6), ("plane", 7)):
        out[name] = np.max(abs((mj[:, i] - mj[0, i]) - (ref[:, i] - ref[0, i]))) / np.max(abs(ref[:, i] - ref[0, i]))
    out["speed"] = np.max(abs(np.hypot(mj[:, 2], mj[:, 3]) / np.hypot(ref[:, 2], ref[:, 3]) - 1.0))
    return out


@pytest.fixture(scope="module")
def remus_file(tmp_path_factory):
    """The builder's REMUS 100 (the model card's terms) at 2 ms, as a vehicle file."""
    from auvmj.vehicle import remus100 as R

    path = tmp_path_factory.mktemp("remus") / "remus100_2ms.xml"
    path.write_text(R.build_remus100(1.5, timestep=REMUS_TIMESTEP_S).xml)
    return path


@pytest.fixture(scope="module")
def remus_fit(remus_file):
    """The reference's +-10 deg doublet (1 s + 1 s, 3.2 s logged at 100 Hz, sensor noise 0.02 deg, 0.1 deg/s,
    1 cm, 5 mm/s) identified from the builder's REMUS (the model card's terms), and the vehicle it gives."""
    from auvmj.studies.identify import fitted_xml, identify, load_vehicle
    from auvmj.studies.identify_data import Record
    from auvmj.vehicle import prestero
    from auvmj.vehicle import remus100 as R

    design = R.design(1.5, prestero.PRESTERO.with_terms(M_qq=TRUE_REMUS["M_q|q|"], M_qdot=TRUE_REMUS["M_qdot"]))
    truth = R.realised_terms(design)
    ten = math.radians(10.0)
    rows = _reference_flight(truth, design.servo, 321, command=lambda t, d0: d0 + (
        ten if 0.3 <= t < 1.3 else (-ten if 1.3 <= t < 2.3 else 0.0)))
    rng = np.random.default_rng(2)
    n = rows.shape[0]
    record = Record("the numpy reference's doublet", "CSV", rows[:, 0], {
        "command": rows[:, 1], "pitch": rows[:, 6] + rng.normal(0.0, math.radians(0.02), n),
        "pitch_rate": rows[:, 4] + rng.normal(0.0, math.radians(0.1), n), "plane_angle": rows[:, 7],
        "depth": rows[:, 5] + rng.normal(0.0, 0.01, n), "surge_velocity": rows[:, 2] + rng.normal(0.0, 0.005, n),
        "heave_velocity": rows[:, 3] + rng.normal(0.0, 0.005, n)})
    start = remus_file
    vehicle = load_vehicle(str(start))
    nominal = vehicle.nominal()
    result = identify(record, vehicle, REMUS_FIT)
    return {"result": result, "nominal": nominal, "xml": fitted_xml(result), "start": start.read_text(),
            "truth": truth, "servo": design.servo, "dir": start.parent}


def test_the_remus_terms_read_from_its_file_are_its_model_card_s(remus_file):
    """Every term the table names, read back from the MJCF fields that carry it, is Prestero's (the card's),
    and written then read again it is the value written (each field's mapping, both ways)."""
    from auvmj.studies.identify import REMUS_PARAMETERS, load_vehicle
    from auvmj.vehicle.prestero import PRESTERO

    card = {"M_q|q|": PRESTERO.M_qq, "Z_w|w|": PRESTERO.Z_ww, "X_u|u|": PRESTERO.X_uu, "M_qdot": PRESTERO.M_qdot,
            "Z_uud": PRESTERO.Z_uud, "M_uw": PRESTERO.M_uw}
    vehicle = load_vehicle(str(remus_file))  # the builder's file (at 2 ms: the terms do not depend on the step)
    nominal = vehicle.nominal()
    for name, value in card.items():
        assert nominal[name] == pytest.approx(value, rel=1e-9), name
    assert {p.name for p in REMUS_PARAMETERS if p.default} == {"M_q|q|", "M_qdot", "Z_uud", "M_uw"}
    for name, value in card.items():
        p = vehicle.parameter(name)
        p.write(vehicle.spec, 1.3 * value)
        model = vehicle.spec.compile()
        assert p.read(vehicle.spec, model) == pytest.approx(1.3 * value, rel=1e-9), name
        for other, v in card.items():  # the others stay where they were
            if other != name:
                assert vehicle.parameter(other).read(vehicle.spec, model) == pytest.approx(v, rel=1e-9), (name, other)
        p.write(vehicle.spec, value)


def test_a_remus_log_of_another_simulator_gives_a_vehicle_that_predicts_a_second_manoeuvre(remus_fit):
    """Fitted on the doublet, the vehicle flies a held-out manoeuvre, the 5 m depth change under the model
    card's depth autopilot, against the reference flying it: within the tolerances the card's own test derives
    for the MuJoCo model against this reference when both have the same coefficients (what is left is the
    construction's: depth 0.5 %, pitch 2 %, plane 5 % of the excursions, speed 0.2 %;
    tests/vehicle/test_remus100_dynamics.py). The model card's vehicle (not fitted) is outside them."""
    from auvmj.vehicle import prestero
    from auvmj.vehicle.remus100 import DEFAULT_DEPTH_M

    result, nominal = remus_fit["result"], remus_fit["nominal"]
    assert result.converged
    for name, truth in TRUE_REMUS.items():  # moved from the card's value towards the vehicle's
        p = next(q for q in result.parameters if q.name == name)
        assert p.fitted and abs(p.value - truth) < 0.6 * abs(nominal[name] - truth), (p, truth)
    assert next(q for q in result.parameters if q.name == "M_q|q|").value == pytest.approx(TRUE_REMUS["M_q|q|"],
                                                                                         rel=0.1)
    target = DEFAULT_DEPTH_M + 5.0
    truth = remus_fit["truth"]
    ref = _reference_flight(truth, remus_fit["servo"], 2001,
                            autopilot=prestero.depth_autopilot(prestero.trim(truth, 1.5).delta_rad, target))
    trim_plane = float(mujoco.MjModel.from_xml_string(remus_fit["start"]).key_ctrl[0][0])
    fitted = _errors(_mujoco_flight(remus_fit["xml"], 2001, prestero.depth_autopilot(trim_plane, target)), ref)
    card = _errors(_mujoco_flight(remus_fit["start"], 2001, prestero.depth_autopilot(trim_plane, target)), ref)
    assert ref[-1, 5] - ref[0, 5] > 4.0  # it went down
    tolerance = {"depth": 0.005, "pitch": 0.02, "plane": 0.05, "speed": 0.002}
    for name, limit in tolerance.items():
        assert fitted[name] < limit, (name, fitted, card)
    assert card["pitch"] > tolerance["pitch"] and card["plane"] > tolerance["plane"], card


def test_the_fitted_remus_file_is_the_builder_s_with_the_fitted_values(remus_fit):
    """--out for REMUS: the builder's MJCF (its comments, its custom metadata) with the fitted values in the
    fields that carry them: read back as a vehicle file, it starts where the fit ended."""
    from auvmj.studies.identify import load_vehicle

    xml = remus_fit["xml"]
    assert xml.startswith("<!-- Written by `auvmj identify`") and "models/remus100/README.md" in xml
    assert '<text name="auvmj_vehicle" data="remus100"' in xml.replace("'", '"')
    path = remus_fit["dir"] / "fitted.xml"
    path.write_text(xml)
    again = load_vehicle(str(path)).nominal()
    for p in remus_fit["result"].parameters:
        assert again[p.name] == pytest.approx(p.value, rel=1e-9), p


def test_a_fitted_remus_file_whose_terms_move_the_trim_is_trimmed_again_and_runs(remus_fit, capsys):
    """The defaults Z_uud and M_uw move REMUS 100's equilibrium (the fin's lift, the Munk moment): the file
    identify writes has its trim keyframe solved again, so every command reads it (the keyframe is checked to
    be a trim) and flies it from there; the starting vehicle's keyframe would be refused."""
    import dataclasses

    from auvmj.studies.identify import fitted_xml
    from auvmj.vehicle import vehicle_file as vf

    result = remus_fit["result"]
    moved = {"Z_uud": 1.2, "M_uw": 0.9}  # as a fit of another vehicle's log might give them
    nominal = remus_fit["nominal"]
    params = [p if p.name not in moved else dataclasses.replace(p, value=moved[p.name] * nominal[p.name], fitted=True,
                                                                interval=0.01 * abs(nominal[p.name]))
              for p in result.parameters]
    xml = fitted_xml(dataclasses.replace(result, parameters=params))
    path = remus_fit["dir"] / "retrimmed.xml"
    path.write_text(xml)
    f = vf.read(str(path), "realistic")  # refused if its keyframe were no trim
    start = mujoco.MjModel.from_xml_string(remus_fit["start"])
    assert abs(f.model.key_qpos[0][3] - start.key_qpos[0][3]) > math.radians(0.5)  # the plane's trim moved
    assert "The trim keyframe is solved again for the fitted terms" in xml
    stale = re.sub(r'<key name="trim"[^>]*/>', re.search(r'<key name="trim"[^>]*/>', remus_fit["start"]).group(0),
                   xml)
    path.with_name("stale.xml").write_text(stale)
    with pytest.raises(InputError, match="is not a trim"):
        vf.read(str(path.with_name("stale.xml")), "realistic")
    lead = Path(__file__).resolve().parents[2] / "examples" / "remus100_controllers.py"
    code, out, _ = cli(capsys, "run", "--vehicle", str(path), "--controller", f"{lead}:Lead", "--duration", "2",
                       "--json")
    assert code == 0 and json.loads(out)["vehicle"] == str(path)


def test_a_remus_log_without_depth_or_velocities_is_one_line(remus_file, trial, series, capsys):
    """REMUS starts each window from the logged depth and hull velocities: data without them, one line; and it
    has no ideal mode."""
    t, s = series
    _csv(trial / "pitch_only.csv", t, command_rad=s["command"], pitch_rad=s["pitch"])
    code, _, err = cli(capsys, "identify", str(trial / "pitch_only.csv"), "--vehicle", str(remus_file))
    line = one_error_line(err, "identify")
    assert code == 2 and "has no depth, surge_velocity, heave_velocity signal" in line, line
    code, _, err = cli(capsys, "identify", str(trial / "pitch_only.csv"), "--vehicle", str(remus_file), "--mode",
                       "ideal")
    assert code == 2 and "has the realistic servo only" in one_error_line(err, "identify")


# --- (1) for REMUS 100: the testbed's own run log of it ---------------------------------------------

# The vehicle of the REMUS trial: the builder's REMUS 100 from Prestero's terms with the pitch damping and
# added inertia of TRUE_REMUS (the numpy reference's vehicle above) behind a servo slower than the card's
# (80 ms against 50 ms); the fit starts from the model card's (``--vehicle remus100``) and is told none of it.
REMUS_TRUE_LAG_S = 0.08
REMUS_RUN_FIT = ["M_q|q|", "M_qdot", "servo_lag"]  # Z_uud, M_uw (the truth's are the card's) by hand: 14 s
REMUS_SCENARIO = """
vehicle = "truth.xml"
mode = "realistic"
duration_s = 6.0
seed = 3

[controller]
id = "tf"
num = [-3.0, -3.0]
den = [0.05, 1.0]

[reference]
kind = "steps"
times_s = [0.3, 1.5, 3.0, 4.5]
values_deg = [4.0, -3.0, 3.0, -2.0]

[sensors]
pitch_noise_deg = 0.02
rate_noise_deg_s = 0.1
"""


@pytest.fixture(scope="module")
def remus_trial(tmp_path_factory):
    """``auvmj run`` of that vehicle (a vehicle file written by the builder) on pitch steps with a noisy AHRS
    (0.02 deg, 0.1 deg/s), logged; then ``auvmj identify LOG --vehicle remus100 --fit ...``: its JSON."""
    from auvmj.vehicle import prestero
    from auvmj.vehicle import remus100 as R
    from auvmj.vehicle.description import Servo

    d = tmp_path_factory.mktemp("remus_trial")
    design = R.design(1.5, prestero.PRESTERO.with_terms(M_qq=TRUE_REMUS["M_q|q|"], M_qdot=TRUE_REMUS["M_qdot"]),
                      servo=Servo(time_constant_s=REMUS_TRUE_LAG_S))
    (d / "truth.xml").write_text(R.render_mjcf(design, R.solve_trim(design, R.render_mjcf(design))))
    (d / "trial.toml").write_text(REMUS_SCENARIO)
    done = run_cli("run", "--scenario", "trial.toml", "--log", "trial.mcap", cwd=d)
    assert done.returncode == 0, done.stderr
    done = run_cli("identify", "trial.mcap", "--vehicle", "remus100", "--fit", *REMUS_RUN_FIT, "--holdout", "1",
                   "--json", cwd=d)
    assert done.returncode == 0, done.stderr
    return {"dir": d, "json": json.loads(done.stdout)}


def test_a_remus_run_log_is_read_as_identify_s_signals_absolute_as_the_vehicle_s_joints(remus_trial):
    """The log's pitch, plane and command are from the trim, its depth from the trim depth, its motion a speed
    and an angle of attack; identify's signals (a CSV's, the numpy reference's) are the absolute angles, the
    depth and the hull-frame (u, w down) at the centre of buoyancy. Read from the log, every one of them is
    the truth file's own, replayed in plain MuJoCo under the logged command (the truth fields mapped, so the
    AHRS noise is not in the way; the sensors' pitch differs from them by that noise only)."""
    from auvmj.studies.identify_data import parse_maps, read_record

    d = remus_trial["dir"]
    truth = read_record(d / "trial.mcap", parse_maps(["pitch=/auv/state:theta", "pitch_rate=/auv/state:q"]))
    sensed = read_record(d / "trial.mcap")
    assert set(sensed.signals) >= {"command", "pitch", "pitch_rate", "plane_angle", "depth", "surge_velocity",
                                   "heave_velocity"}
    assert "trim pitch -2.618 deg" in sensed.origins["pitch"] and "speed_m_s sin(alpha)" in \
        sensed.origins["heave_velocity"]
    noise = sensed.signals["pitch"] - truth.signals["pitch"]
    assert abs(np.mean(noise)) < math.radians(0.005) and np.std(noise) == pytest.approx(math.radians(0.02), rel=0.15)
    model = mujoco.MjModel.from_xml_path(str(d / "truth.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    adr = {s: int(model.sensor_adr[model.sensor(s).id]) for s in ("pitch", "pitch_rate", "stern_plane_angle",
                                                                   "depth", "body_velocity")}
    per, n = 10, 200  # 100 Hz control at 1 ms; the first 2 s
    rows = np.zeros((n, 6))
    for k in range(n):
        mujoco.mj_forward(model, data)
        sd = data.sensordata
        v = adr["body_velocity"]
        rows[k] = (sd[adr["pitch"]], sd[adr["pitch_rate"]], sd[adr["stern_plane_angle"]], sd[adr["depth"] + 2],
                   sd[v], -sd[v + 2])
        data.ctrl[0] = truth.signals["command"][k]  # absolute, as the actuator takes it
        mujoco.mj_step(model, data, nstep=per)
    for i, name in enumerate(("pitch", "pitch_rate", "plane_angle", "depth", "surge_velocity", "heave_velocity")):
        np.testing.assert_allclose(truth.signals[name][:n], rows[:, i], atol=1e-9, err_msg=name)
    assert abs(rows[0, 0] - math.radians(-2.618)) < math.radians(0.001)  # absolute: the trim pitch at t = 0


def test_a_remus_run_log_gives_its_vehicle_back(remus_trial, tmp_path):
    """Issue 20's test (1) for REMUS 100: the parameters within their stated 95 % intervals of the truth's, the
    plant pitching alone (the testbed's design plant of the truth file) within 1 %, the hold-out predicted to
    near the AHRS noise; the model card's vehicle is far from all of it."""
    from auvmj.studies.identify import load_vehicle
    from auvmj.vehicle.registry import file_design_plant

    result, d = remus_trial["json"], remus_trial["dir"]
    truth = load_vehicle(str(d / "truth.xml")).nominal()  # the builder's values, read back (1e-9 of them)
    assert truth["servo_lag"] == REMUS_TRUE_LAG_S and truth["M_qdot"] == pytest.approx(TRUE_REMUS["M_qdot"])
    found = {p["name"]: p for p in result["parameters"]}
    assert result["fit"]["converged"]
    for name in REMUS_RUN_FIT:
        p = found[name]
        assert p["fitted"] and 0.0 < p["interval_95"] < 0.05 * abs(truth[name]), p
        assert abs(p["value"] - truth[name]) <= p["interval_95"], (name, p, truth[name])
        assert abs(p["nominal"] - truth[name]) > 10 * p["interval_95"], p  # the card's value is refused
    plant = file_design_plant(str(d / "truth.xml"))
    for k in ("b", "a1", "a0"):
        assert result["plant"]["linearised"][k] == pytest.approx(getattr(plant, k), rel=0.01), (k, result["plant"])
        assert result["plant"]["nominal"][k] != pytest.approx(getattr(plant, k), rel=0.1)
    held, nominal = result["holdout_rms"], result["holdout_rms_nominal"]
    assert held["pitch"] < 2 * math.radians(0.02) and nominal["pitch"] > 5 * held["pitch"], (held, nominal)


def test_a_remus_run_log_in_waves_is_one_line(tmp_path, capsys):
    """A run in waves logs the speed and angle of attack through the waves' orbital flow, which the fit does not
    replay: one line, exit 2, before any fit."""
    scenario = Path(__file__).resolve().parents[2] / "scenarios" / "remus100_depth_change_waves.toml"
    code, _, err = cli(capsys, "run", "--scenario", str(scenario), "--duration", "0.5",
                       "--log", str(tmp_path / "waves.mcap"))
    assert code == 0, err
    code, _, err = cli(capsys, "identify", str(tmp_path / "waves.mcap"), "--vehicle", "remus100")
    line = one_error_line(err, "identify")
    assert code == 2 and "a run in waves (1 m significant height)" in line and "does not replay" in line, line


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
    (("--vehicle", "remus.txt"), "--vehicle must be one of paper, remus100 or a vehicle file"),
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


def test_a_log_whose_first_command_is_a_step_replays_exactly_from_its_first_sample(tmp_path, capsys):
    """A run whose step is at t = 0 (`auvmj run`'s default): the first window starts at the log's first sample,
    with no earlier samples to let an estimated servo state settle. The servo's set-point there is the plane's
    angle (the servo at rest before the first command), not the first command: the model card's own vehicle
    then replays its noiseless log exactly (the fit starts at the optimum and stays there). With the first
    command taken as the set-point, the plane was 1.25 deg RMS off and the cost 0.023 instead of 6e-9."""
    from auvmj.studies.identify import identify, load_vehicle
    from auvmj.studies.identify_data import read_record

    code, _, _ = cli(capsys, "run", "--controller", "pd_i", "--mode", "realistic", "--duration", "3", "--log",
                     str(tmp_path / "step0.mcap"))
    assert code == 0
    record = read_record(tmp_path / "step0.mcap")
    assert abs(record.signals["command"][0]) > math.radians(5.0)  # the first command is the step's kick
    vehicle = load_vehicle("paper")
    result = identify(record, vehicle, ["D"], holdout_s=1.0)
    assert result.cost_initial < 1e-6, result.cost_initial
    assert result.fit_rms["stern_plane_angle"] < math.radians(1e-3), result.fit_rms
    d = next(p for p in result.parameters if p.name == "D")
    assert d.value == pytest.approx(vehicle.nominal()["D"], rel=1e-4)

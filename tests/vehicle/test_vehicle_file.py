"""A vehicle file as the vehicle (auvmj.vehicle.vehicle_file, auvmj.vehicle.registry.vehicle_file_model): both
kinds run, each with the linear model of its own physics, checked on load; a run from a file's log refuses a
changed file."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from auvmj import scenario as S
from auvmj.cli import main
from auvmj.errors import InputError
from auvmj.sim.episode import run_episode
from auvmj.sim.setup import build_model, episode_config
from auvmj.vehicle import vehicle_file as vf
from auvmj.vehicle.registry import vehicle_file_model

REPO = Path(__file__).resolve().parents[2]
REMUS_FILE = REPO / "models" / "remus100" / "remus100.xml"
# A plant other than the paper's, so that the file cannot be the default vehicle by accident.
PLANT = {"b": -2.0, "a1": 8.0, "a0": 12.0}
PLANT_TOML = "[plant]\n" + "".join(f"{k} = {v}\n" for k, v in PLANT.items())
REMUS_LEAD = '[controller]\nid = "tf"\nnum = [-3.0, -3.0]\nden = [0.05, 1.0]\n'  # stable on REMUS (docs/remus100.md)


@pytest.fixture(scope="module")
def hinge(tmp_path_factory):
    """``auvmj calibrate --out`` of PLANT in each mode (the command itself, in this process)."""
    d = tmp_path_factory.mktemp("vfile")
    for mode in ("ideal", "realistic"):
        code = main(["calibrate", "--num", str(PLANT["b"]), "--den", "1", str(PLANT["a1"]), str(PLANT["a0"]),
                     "--mode", mode, "--out", str(d / f"{mode}.xml")])
        assert code == 0
    return d


def _episode(text: str):
    s = S.loads(text)
    return run_episode(episode_config(s), model=build_model(s))


@pytest.mark.parametrize("mode", ["ideal", "realistic"])
def test_a_calibrated_file_runs_bit_for_bit_as_the_scenario_it_was_calibrated_from(hinge, mode):
    """The file's mode is the run's (no mode given); the physics is the file's text itself, so every signal and
    metric is the same to the bit; its linear model, linearised from it, is the plant it was calibrated to (to
    4e-7: MuJoCo's own coupling of the plane's token inertia into the pitch, which the calibration neglects)."""
    common = 'duration_s = 1.5\n[controller]\nid = "pd_i"\n'
    from_plant = _episode(f'mode = "{mode}"\n' + common + PLANT_TOML)
    path = hinge / f"{mode}.xml"
    s = S.loads(f'vehicle = "{path}"\n' + common)
    assert s.mode == mode
    from_file = run_episode(episode_config(s), model=build_model(s))
    assert from_file.metrics == from_plant.metrics
    assert all(np.array_equal(from_file.signals[k], from_plant.signals[k]) for k in from_plant.signals)
    plant = build_model(s).plant
    for k, v in PLANT.items():
        assert getattr(plant, k) == pytest.approx(v, rel=1e-6), k


def test_the_committed_remus_file_as_a_path_is_remus100():
    lead = 'duration_s = 3.0\n' + REMUS_LEAD
    named = S.loads('vehicle = "remus100"\n' + lead)
    path = S.loads(f'vehicle = "{REMUS_FILE}"\n' + lead)
    a, b = build_model(named), build_model(path)
    assert path.mode == "realistic"
    assert (a.plant.num_coefficients, a.plant.den_coefficients) == (b.plant.num_coefficients, b.plant.den_coefficients)
    assert (a.trim_pitch_rad, a.trim_plane_rad, a.trim_thrust_n, a.vehicle) == \
        (b.trim_pitch_rad, b.trim_plane_rad, b.trim_thrust_n, b.vehicle)
    ea, eb = run_episode(episode_config(named), model=a), run_episode(episode_config(path), model=b)
    assert ea.metrics == eb.metrics
    # the wave moment's scale is computed from the file's gravity and buoyancy: Prestero's W z_g (5.86 N m/rad)
    # less what the buoyancy's lever about the pitch joint (at x_c, the trim pitch) takes off
    assert b.params.restoring_nm_per_rad == pytest.approx(a.params.restoring_nm_per_rad, rel=0.01)


def test_an_edited_hinge_file_has_its_own_linear_model(hinge, tmp_path):
    """Pitch damping doubled by hand: the linearised a1 is the one the calibration's discrete correction gives for
    twice the realised damping, a1 = ln(1 + 2 a1_r dt) / dt (a1_r = D / J, the inverse of a1_r = (e^(a1 dt) - 1) /
    dt), and the run differs."""
    from auvmj.plant import PitchPlant
    from auvmj.vehicle.calibration import build_model as calibrated

    text = (hinge / "realistic.xml").read_text()
    damping = re.search(r'<joint name="pitch"[^>]*damping="([^"]+)"', text, re.S)
    edited = text.replace(f'damping="{damping.group(1)}"', f'damping="{2 * float(damping.group(1))!r}"', 1)
    path = tmp_path / "damped.xml"
    path.write_text(edited)
    model = vehicle_file_model(str(path), "realistic")
    realised = calibrated(PitchPlant(**PLANT), mode="realistic").params.coefficients
    dt = model.timestep
    assert model.plant.a1 == pytest.approx(math.log1p(2 * realised.a1 * dt) / dt, rel=1e-9)
    assert model.plant.a1 > 1.9 * PLANT["a1"]
    common = 'duration_s = 2.0\n[controller]\nid = "pd_i"\n'
    assert _episode(f'vehicle = "{path}"\n' + common).metrics != _episode(f'vehicle = "{hinge / "realistic.xml"}"\n'
                                                                          + common).metrics


def test_an_edited_remus_file_has_its_own_linear_model(tmp_path):
    """A pitch damper added to the REMUS file's pitch joint (30 N m s/rad, q = 0 at the trim, so the trim holds):
    its linearisation moves by the damper's moment through the file's own mass matrix, dA[:3, q] = -30 M^-1[:, q]
    (M: MuJoCo's mass matrix in Prestero's u, w, q at the trim pitch), to O(dt): the continuous model is read from
    the one-step map, whose other couplings shift the entries by up to 0.24 % of the pitch entry at 1 ms (measured:
    half that at 0.5 ms)."""
    from auvmj.vehicle import remus100 as R

    extra = 30.0
    text = REMUS_FILE.read_text()
    edited = text.replace('<joint name="pitch" type="hinge"', f'<joint name="pitch" type="hinge" damping="{extra}"', 1)
    assert edited != text
    path = tmp_path / "remus_damped.xml"
    path.write_text(edited)
    model = vehicle_file_model(str(path), "realistic")
    original = vehicle_file_model(str(REMUS_FILE), "realistic")
    assert model.plant.den_coefficients != pytest.approx(original.plant.den_coefficients, rel=1e-3)
    a0, _ = R.linearise_model(mujoco.MjModel.from_xml_string(text))
    a1, _ = R.linearise_model(mujoco.MjModel.from_xml_string(edited))
    remus = R.Remus100(xml=text, design=R.build_remus100(1.5).design, trim=R.build_remus100(1.5).trim)
    mass = R.body_mass_matrix(remus, remus.trim.pitch_rad)
    expected = -extra * np.linalg.inv(mass)[:, 2]
    assert a1[:3, 2] - a0[:3, 2] == pytest.approx(expected, abs=5e-3 * abs(expected[2]))
    s = S.loads(f'vehicle = "{path}"\nduration_s = 1.0\n' + REMUS_LEAD)
    assert run_episode(episode_config(s), model=model).metrics is not None


def test_the_custom_fields_survive_loading_and_an_mjspec_round_trip(hinge):
    """Loaded, they read back exactly; through MjSpec.to_xml, as every number of the file, to the 6 significant
    digits it writes (measured, MuJoCo 4.2: damping 6.684239958684327 comes back 6.68424)."""
    text = (hinge / "ideal.xml").read_text()
    again = mujoco.MjSpec.from_string(text).to_xml()
    for xml, digits in ((text, 0.0), (again, 1e-5)):
        m = mujoco.MjModel.from_xml_string(xml)
        assert vf.custom_text(m, "auvmj_kind") == "pitch_hinge" and vf.custom_text(m, "auvmj_mode") == "ideal"
        assert vf.custom_numeric(m, "auvmj_cruise_speed_m_s") == (1.0,)
        assert vf.custom_numeric(m, "auvmj_servo_nominal") == pytest.approx((0.05, math.radians(90.0)), rel=digits)
    path = hinge / "round_trip.xml"
    path.write_text(again)
    assert vehicle_file_model(str(path), "ideal").vehicle.servo.rate_limit_rad_s == pytest.approx(math.pi / 2, 1e-5)


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


HINGE_BAD = {
    "not xml": (lambda t: "a vehicle, honestly\n", "is not an MJCF model MuJoCo loads"),
    "not mjcf": (lambda t: "<html><body/></html>\n", "is not an MJCF model MuJoCo loads"),
    "no kind": (lambda t: _edit(t, '<text name="auvmj_kind" data="pitch_hinge"/>', ""),
                "lacks <text name='auvmj_kind'>"),
    "unknown kind": (lambda t: _edit(t, 'data="pitch_hinge"', 'data="boat"'),
                     "auvmj_kind = 'boat' is not a kind the testbed knows"),
    "no sensor": (lambda t: _edit(t, 'name="pitch_rate"', 'name="rate"'),
                  "(pitch_hinge) lacks what the testbed needs: sensor 'pitch_rate'"),
    "no keyframe": (lambda t: re.sub(r"<keyframe>.*</keyframe>", "", t, flags=re.S), "keyframe 'trim'"),
    "no speed": (lambda t: re.sub(r'<numeric name="auvmj_cruise_speed_m_s"[^>]*/>', "", t),
                 "<numeric name='auvmj_cruise_speed_m_s'>"),
    "mode that is not the actuator's": (lambda t: _edit(t, 'data="realistic"', 'data="ideal"'),
                                        "<numeric name='auvmj_servo_nominal'>"),
    "a box for a hull": (lambda t: _edit(t, 'type="ellipsoid"', 'type="box"'),
                         "its geom 'hull_shell' is a box; the testbed reads its size as ellipsoid"),
    "tilted keyframe": (lambda t: _edit(t, 'qpos="0 0"', 'qpos="0.1 0"'), "is not a trim"),
}


@pytest.mark.parametrize("case", list(HINGE_BAD))
def test_a_bad_hinge_file_is_one_line_naming_it(hinge, tmp_path, case):
    change, expected = HINGE_BAD[case]
    path = tmp_path / "bad.xml"
    path.write_text(change((hinge / "realistic.xml").read_text()))
    with pytest.raises(InputError, match=re.escape(expected)) as caught:
        vehicle_file_model(str(path), "realistic")
    assert str(caught.value).startswith(f"vehicle {str(path)!r}") and "\n" not in str(caught.value)


REMUS_BAD = {
    "no depth sensor": (lambda t: _edit(t, 'name="depth"', 'name="z"'),
                        "(vertical_plane) lacks what the testbed needs: sensor 'depth'"),
    "no thrust at the keyframe": (lambda t: re.sub(r'(<key name="trim"[^>]*ctrl="\S+ \S+ )\S+"', r'\g<1>0"', t),
                                  "is not a trim: the hull accelerates there"),
    "an ideal vertical plane": (lambda t: _edit(t, '<text name="auvmj_mode" data="realistic"/>',
                                                '<text name="auvmj_mode" data="ideal"/>'),
                                "auvmj_mode = 'ideal' must be realistic for a vertical_plane vehicle"),
    "a speed the keyframe does not fly": (lambda t: _edit(t, 'name="auvmj_cruise_speed_m_s" data="1.5"',
                                                          'name="auvmj_cruise_speed_m_s" data="2.0"'),
                                          "flies at 1.5 m/s, not the 2 m/s its auvmj_cruise_speed_m_s records"),
}


@pytest.mark.parametrize("case", list(REMUS_BAD))
def test_a_bad_vertical_plane_file_is_one_line_naming_it(tmp_path, case):
    change, expected = REMUS_BAD[case]
    path = tmp_path / "bad.xml"
    path.write_text(change(REMUS_FILE.read_text()))
    with pytest.raises(InputError, match=re.escape(expected)):
        vehicle_file_model(str(path), "realistic")


def test_what_a_file_has_not_is_refused(hinge, capsys):
    """[plant], [servo], a speed, --num/--den, calibration and another mode with a file: exit 2, one line."""
    path = hinge / "ideal.xml"
    with pytest.raises(InputError, match=r"\[plant\] is what the paper's vehicle is calibrated to"):
        S.loads(f'vehicle = "{path}"\n' + PLANT_TOML)
    with pytest.raises(InputError, match=r"\[servo\] sets the servo .* a file with its own servo"):
        S.loads(f'vehicle = "{path}"\n[servo]\nlag_s = 0.1\n')
    with pytest.raises(InputError, match="cruise_speed_m_s = 2.0: vehicle .* is a file, trimmed at its own speed"):
        S.loads(f'vehicle = "{path}"\ncruise_speed_m_s = 2.0\n')
    for args, expected in (
        (["run", "--vehicle", str(path), "--mode", "realistic", "--controller", "pd_i"],
         "is an ideal-mode file (its <text name='auvmj_mode'>), so it runs in ideal mode only"),
        (["tune", "--vehicle", str(path), "--num", "-2"], "--num set the paper vehicle's identified plant"),
        (["calibrate", "--vehicle", str(path), "--out", str(hinge / "never.xml")],
         "a vehicle file has no [plant] to calibrate to"),
    ):
        assert main(args) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"auvmj {args[0]}: error: ") and expected in err[0], err


def test_a_run_of_a_file_repeats_from_its_log_and_refuses_the_file_changed(hinge, tmp_path, capsys):
    """End to end through the command: the log records the file's sha256 (auvmj.inputs) and path; the run from
    the log gives the same metrics; with the file edited since, it is refused in one line naming the file."""
    from auvmj.runlog.read import read_run_log

    path = tmp_path / "vehicle.xml"
    path.write_text((hinge / "realistic.xml").read_text())
    log = tmp_path / "run.mcap"
    assert main(["run", "--vehicle", str(path), "--controller", "pd_i", "--duration", "1.5", "--log", str(log),
                 "--json"]) == 0
    first = json.loads(capsys.readouterr().out)["metrics"]
    meta = read_run_log(log).metadata
    digest, _, where = meta["auvmj.inputs"]["vehicle"].partition(" ")
    assert where == str(path) and meta["auvmj.model"]["path"] == str(path)
    assert meta["auvmj.model"]["sha256"] == digest  # the model the run stepped is the file, byte for byte
    assert meta["auvmj.run"]["vehicle"] == "vehicle" and meta["auvmj.run"]["mode"] == "realistic"
    assert main(["run", "--scenario-from", str(log), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["metrics"] == first
    assert main(["replay", str(log)]) == 0
    capsys.readouterr()
    path.write_text(path.read_text().replace("<compiler", "<!-- edited -->\n  <compiler", 1))
    assert main(["run", "--scenario-from", str(log)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"its vehicle file {str(path)!r} has changed since the run" in err[0], err


def test_a_campaign_axis_of_vehicle_files_finds_them_beside_it_and_counts_their_content(hinge, tmp_path):
    """``vehicle`` as a campaign axis: its files found beside the campaign file (as [base]'s), each episode the
    file's vehicle; the campaign's fingerprint holds their content (--resume refuses a changed file)."""
    from auvmj.campaign import spec

    for name in ("a.xml", "b.xml"):
        (tmp_path / name).write_text((hinge / "realistic.xml").read_text())
    (tmp_path / "c.toml").write_text('[campaign]\nname = "files"\ncontrollers = ["pd_i"]\n[base]\nmode = "realistic"\n'
                                     'duration_s = 1.0\n[axes]\nvehicle = ["a.xml", "b.xml"]\n')
    c = spec.load(tmp_path / "c.toml")
    scenarios = [c.scenario(c.draw(e)) for e in range(c.grid_points)]
    assert [s.vehicle for s in scenarios] == [str(tmp_path / "a.xml"), str(tmp_path / "b.xml")]
    assert build_model(scenarios[1]).plant.a1 == pytest.approx(PLANT["a1"], rel=1e-6)
    before = c.fingerprint
    (tmp_path / "b.xml").write_text((hinge / "realistic.xml").read_text().replace("<compiler", "<!-- b -->\n<compiler"))
    assert spec.load(tmp_path / "c.toml").fingerprint != before


def test_the_gymnasium_environment_flies_a_vehicle_file(hinge):
    from auvmj.gym import PitchEnv

    env = PitchEnv(S.loads(f'vehicle = "{hinge / "ideal.xml"}"\nduration_s = 0.5\n'))
    obs, _ = env.reset(seed=0)
    obs, reward, *_ = env.step(np.array([0.01], dtype=np.float32))
    assert env.model.name == "ideal" and np.all(np.isfinite(obs)) and math.isfinite(reward)


def test_the_docs_vehicle_file_block_runs_as_written(tmp_path, monkeypatch, capsys):
    """docs/vehicle.md, "A vehicle file": each command of its block, in a folder holding the repository's models/
    and examples/, exits 0; the run from the log gives the run's metrics."""
    import shlex

    text = (REPO / "docs" / "vehicle.md").read_text()
    body = text.split("## A vehicle file", 1)[1].split("```sh\n", 1)[1].split("```", 1)[0]
    for name in ("models", "examples"):
        (tmp_path / name).symlink_to(REPO / name)
    monkeypatch.chdir(tmp_path)
    outputs = []
    for line in body.strip().splitlines():
        args = shlex.split(line)
        assert args[0] == "auvmj"
        assert main([*args[1:], "--json"]) == 0, line
        outputs.append(json.loads(capsys.readouterr().out))
    assert outputs[2]["metrics"] == outputs[1]["metrics"]
    assert outputs[3]["metrics"]["settled"]


def test_a_vertical_plane_file_has_a_pitch_only_design_model(capsys):
    """tune --on's design model of a vertical-plane file: the file pitching alone (surge and heave held), from its
    own linearisation and mass matrix; for the committed REMUS file within 2 % of the same model written from
    Prestero's published coefficients in numpy (measured: 0.14 % in b, 1.1 % in a1, 0.1 % in a0, the realised
    terms' differences), and PD-I's recipe refused on its complex poles, as on remus100."""
    from auvmj.vehicle import prestero
    from auvmj.vehicle.registry import file_design_plant

    plant = file_design_plant(str(REMUS_FILE))
    num, den = prestero.pitch_only_tf(prestero.PRESTERO, 1.5)
    assert (plant.b, plant.a1, plant.a0) == pytest.approx((num[0], den[1], den[2]), rel=0.02)
    assert main(["tune", "--on", "realistic", "--vehicle", str(REMUS_FILE), "--controller", "pd_i"]) == 2
    err = capsys.readouterr().err
    assert "cannot be formed on" in err and "-1.65882 / (s^2 + 0.356116 s + 0.702761)" in err and "complex" in err


def test_the_trim_solved_again_from_a_moved_keyframe_is_the_builder_s(tmp_path):
    """solve_vertical_plane_trim, started from a keyframe pushed off the trim (pitch and plane 3 deg off, the
    thrust 20 % up), finds the trim the REMUS 100 builder solved from its design
    (remus100.solve_trim), with the centre of buoyancy back where the keyframe put it; a keyframe that is no
    trim is refused when the file is read."""
    from auvmj.vehicle import remus100 as R

    built = R.build_remus100(1.5)
    m = mujoco.MjModel.from_xml_string(built.xml)
    pitch, hinge = (int(m.jnt_qposadr[m.joint(j).id]) for j in ("pitch", "stern_plane_hinge"))
    m.key_qpos[0, pitch] += math.radians(3.0)
    m.key_qpos[0, hinge] -= math.radians(3.0)
    m.key_ctrl[0, m.actuator("propeller").id] *= 1.2
    trim = vf.solve_vertical_plane_trim(m, "the test's file")
    t = built.trim
    assert trim.qpos[pitch] == pytest.approx(t.pitch_rad, abs=1e-9)
    assert trim.qpos[hinge] == pytest.approx(t.plane_rad, abs=1e-9)
    assert trim.ctrl[m.actuator("propeller").id] == pytest.approx(t.thrust_n, rel=1e-8)
    assert trim.qvel == pytest.approx(np.array(t.qvel), abs=1e-12) and trim.residual < 1e-9
    d = mujoco.MjData(m)  # the centre of buoyancy: where the moved keyframe has it, then where the trim does
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    cb = m.site("centre_of_buoyancy").id
    where = d.site_xpos[cb].copy()
    d.qpos[:], d.qvel[:], d.act[:], d.ctrl[:] = trim.qpos, trim.qvel, trim.act, trim.ctrl
    mujoco.mj_forward(m, d)
    assert d.site_xpos[cb] == pytest.approx(where, abs=1e-12)
    assert np.abs(d.qacc[:3]).max() < 1e-9
    moved = built.xml.replace(f'act="{R._v(t.act)}"', f'act="{R._v(np.array(t.act) + 0.05)}"', 1)
    assert moved != built.xml
    (tmp_path / "moved.xml").write_text(moved)
    with pytest.raises(InputError, match="keyframe 'trim' is not a trim"):
        vf.read(str(tmp_path / "moved.xml"))


def test_a_trim_that_does_not_exist_is_one_line(tmp_path):
    """The plane's fin lift made 20 times weaker: the 7 N of net buoyancy needs more plane than its limit."""
    from auvmj.vehicle import remus100 as R

    m = mujoco.MjModel.from_xml_string(R.build_remus100(1.5).xml)
    for g in ("fin_lift", "fin_trim_lift"):
        m.geom_fluid[m.geom(g).id, 4] *= 0.05  # fluidcoef's Kutta lift coefficient (geom_fluid[1:6] = fluidcoef)
    with pytest.raises(InputError, match=r"^the test's file: with these values the vehicle has no level trim at 1\.5"):
        vf.solve_vertical_plane_trim(m, "the test's file")

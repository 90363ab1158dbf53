"""The physics of waves through the flow: flown in the water's frame, seen and logged in the earth's.

The shipped wave scenario on REMUS 100 (``scenarios/remus100_depth_change_waves.toml``), its first 4 s. What the
loop and the log report is checked against kinematics that know nothing of the frame: the earth-frame track moves
with the velocity through the water plus the water's own (``orbital_velocity_sequence``), and the vehicle starts
at its trim velocity over ground. How well the frame carries the flow's acceleration is measured against the numpy
reference in ``tests/vehicle/test_remus100_waves.py``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest

from auvmj import scenario as S
from auvmj.errors import InputError
from auvmj.runlog.read import read_run_log
from auvmj.sim.disturbance import orbital_velocity_sequence, water_frame
from auvmj.sim.environment import make_physics
from auvmj.sim.episode import EpisodeRunner
from auvmj.sim.setup import build_model, conditions, episode_config
from auvmj.sim.task import reset_to_trim

REPO = Path(__file__).resolve().parents[2]
WAVES = dataclasses.replace(S.load(REPO / "scenarios" / "remus100_depth_change_waves.toml"), duration_s=4.0)


@pytest.fixture(scope="module")
def model():
    return build_model(WAVES)


@pytest.fixture(scope="module")
def runner(model):
    return EpisodeRunner(episode_config(WAVES), model=model)


@pytest.fixture(scope="module")
def logged(runner, tmp_path_factory):
    path = tmp_path_factory.mktemp("waves") / "waves.mcap"
    return runner.run(path), read_run_log(path)


def test_the_log_and_the_depth_loop_see_the_earth_frame(logged):
    """d(x)/dt = V cos(gamma) + v_x and d(depth)/dt = -(V sin(gamma) + v_z), V the logged speed through the water,
    gamma = theta - alpha its flight-path angle, v the water's velocity (z up): the track is over ground, the speed
    and angle of attack through the water. At t = 0 the vehicle is at its trim velocity over ground (1.5 m/s,
    level), not through the water. The depth the outer loop was given is the logged one."""
    episode, log = logged
    dt = np.diff(log.time_s)
    water = orbital_velocity_sequence(WAVES.disturbance, WAVES.seed, steps=4001, dt=0.001, forward_speed_m_s=1.5,
                                      gravity_m_s2=9.81)[::10]  # at the control steps (10 ms)
    trim_pitch = float(log.metadata["auvmj.calibration"]["trim_pitch_rad"])
    gamma = trim_pitch + log.theta - log.alpha
    mid = lambda v: 0.5 * (v[1:] + v[:-1])  # noqa: E731
    vx, vz = log.speed_m_s * np.cos(gamma) + water[:, 0], log.speed_m_s * np.sin(gamma) + water[:, 2]
    np.testing.assert_allclose(np.diff(log.x_m) / dt, mid(vx), atol=2e-3)
    np.testing.assert_allclose(np.diff(log.depth_m) / dt, -mid(vz), atol=2e-3)
    assert np.max(np.abs(water[:, 2])) > 0.05  # m/s: without the water's velocity the check would fail
    assert (vx[0], vz[0]) == (pytest.approx(1.5, rel=2e-3), pytest.approx(0.0, abs=2e-3))
    assert abs(log.speed_m_s[0] - 1.5) > 0.02  # through the water it is not the trim speed
    assert np.array_equal(episode.observed["depth"], log.depth_m)
    assert np.array_equal(episode.observed["speed"] > 0, np.ones(log.steps, bool))


def test_a_rerun_gives_the_same_bits(runner, logged):
    again = runner.run()
    first, _ = logged
    assert all(np.array_equal(first.observed[k], again.observed[k]) for k in first.observed)
    assert all(np.array_equal(first.signals[k], again.signals[k]) for k in first.signals)


def test_each_physics_step_integrates_under_its_own_gravity(model):
    """The loop's split step (gravity for step i + 1 written between mj_step2 and mj_step1) is, bit for bit, a
    plain ``mj_step`` with opt.gravity = g - a_i written before step i."""
    steps = 2000
    frame = water_frame(WAVES.disturbance, 0, steps=steps, dt=0.001, forward_speed_m_s=1.5, gravity_m_s2=9.81)
    physics = make_physics(model.xml)
    with physics.reset_context():
        reset_to_trim(physics.model.ptr, physics.data.ptr)
        physics.enter_water_frame(frame)
    m = mujoco.MjModel.from_xml_string(model.xml)
    d = mujoco.MjData(m)
    reset_to_trim(m, d)
    g = m.opt.gravity.copy()
    slides = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in ("surge", "heave")]
    axes = np.array([m.jnt_axis[j][[0, 2]] for j in slides]).T
    d.qvel[[m.jnt_dofadr[j] for j in slides]] -= np.linalg.solve(axes, frame.start_velocity[[0, 2]])
    for k in range(steps // 10):
        command = model.trim_plane_rad + 0.1 * np.sin(k / 10)
        physics.data.ptr.ctrl[0] = command
        physics.step(10)
        for i in range(10 * k, 10 * k + 10):
            d.ctrl[0] = command
            m.opt.gravity[:] = g - frame.acceleration[i]
            mujoco.mj_step(m, d)
    assert np.array_equal(d.qpos, physics.data.ptr.qpos) and np.array_equal(d.qvel, physics.data.ptr.qvel)
    physics.enter_water_frame(None)  # out of it: the model's own gravity again
    assert np.array_equal(physics.model.ptr.opt.gravity, g)


def test_only_a_vehicle_free_in_surge_and_heave_flies_in_the_water_frame(realistic):
    """The paper's hull on a hinge meets waves as a pitch moment (no frame); asked to fly in one, one line."""
    paper = S.loads('[controller]\nid = "pd"\n[disturbance]\nwaves_significant_height_m = 1.0\n'
                    'waves_peak_period_s = 8.0\n')
    c = conditions(episode_config(paper), realistic)
    assert "water_frame" not in c and np.max(np.abs(c["disturbance"])) > 0.0
    physics = make_physics(realistic.xml)
    frame = water_frame(paper.disturbance, 0, steps=10, dt=0.001, forward_speed_m_s=1.5, gravity_m_s2=9.81)
    with pytest.raises(InputError, match="need a vehicle free in surge and heave"):
        physics.enter_water_frame(frame)

"""``auvmj/Pitch-v0`` as RL libraries call it: ``render_mode="rgb_array"`` frames from MuJoCo's own
offscreen renderer (a real OpenGL context: EGL or OSMesa, chosen before mujoco's import, see
``tests/conftest.py``), a clear one-line error where no backend exists, and Gymnasium's vector API
(``make_vec``, ``SyncVectorEnv``, ``AsyncVectorEnv``), with SB3's exact call
``gym.make(id, render_mode="rgb_array")``."""

from __future__ import annotations

import ctypes.util
import math
import os
import subprocess
import sys

import gymnasium
import mujoco
import numpy as np
import pytest

import auvmj.gym  # noqa: F401 - registers auvmj/Pitch-v0
from auvmj.errors import InputError
from auvmj.sim.render import FrameRenderer

HULL_PAINT = np.array([0.95, 0.75, 0.1]) * 255  # models' hull_paint rgba, as 8-bit RGB


@pytest.fixture(scope="module")
def env():
    """SB3's exact call: make(id, render_mode="rgb_array"), on the realistic scenario."""
    e = gymnasium.make("auvmj/Pitch-v0", scenario={"mode": "realistic", "duration_s": 1.0}, render_mode="rgb_array")
    yield e
    e.close()


def hull_pixels(frame: np.ndarray) -> np.ndarray:
    """Pixels within 35 % of the hull paint (lit: the headlight and sun scale it, not its hue)."""
    rgb = frame.astype(float)
    scale = (rgb @ HULL_PAINT) / (HULL_PAINT @ HULL_PAINT)  # the best brightness factor per pixel
    return (scale > 0.4) & (np.linalg.norm(rgb - scale[..., None] * HULL_PAINT, axis=-1) < 0.35 * scale * 255)


def test_metadata_and_render_modes_are_gymnasiums(env):
    assert env.unwrapped.metadata["render_modes"] == ["rgb_array"]
    assert env.metadata["render_fps"] == 100 == round(1 / env.unwrapped.control_period_s)  # realistic: 100 Hz
    ideal = gymnasium.make("auvmj/Pitch-v0", scenario={"duration_s": 0.1})
    assert ideal.unwrapped.metadata["render_fps"] == 1000 and ideal.unwrapped.render_mode is None
    ideal.reset(seed=0)
    assert ideal.unwrapped.render() is None  # render_mode None: no frame, no OpenGL asked for
    with pytest.raises(InputError, match=r"render_mode must be None or one of \['rgb_array'\]"):
        auvmj.gym.PitchEnv(render_mode="human")
    with pytest.raises(InputError, match="width"):
        auvmj.gym.PitchEnv(render_mode="rgb_array", width=0)


def test_a_frame_shows_the_hull_and_the_plane_moves_with_its_deflection(env):
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (270, 480, 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # not blank
    hull = hull_pixels(frame)
    assert 0.05 < hull.mean() < 0.5  # the hull is in view, not the whole frame
    rows, cols = np.nonzero(hull)
    assert abs(cols.mean() - 240) < 60 and abs(rows.mean() - 135) < 50  # near the middle

    # full deflection each way, through the environment: the frame changes at the stern
    limit = float(env.action_space.high[0])
    frames = {}
    for sign in (1, -1):
        env.reset(seed=0)
        for _ in range(10):  # 0.1 s: the rate limit (90 deg/s) takes the plane to 9 deg
            env.step(np.array([sign * limit]))
        frames[sign] = env.render()
    changed = np.any(frames[1] != frames[-1], axis=-1)
    assert changed.sum() > 100

    # which pixels are the plane: MuJoCo's segmentation pass of the same view, the hull held level
    renderer = FrameRenderer(env.unwrapped.model.xml)
    plane = mujoco.mj_name2id(renderer.model, mujoco.mjtObj.mjOBJ_GEOM, "stern_plane_fins")
    hull_geom = mujoco.mj_name2id(renderer.model, mujoco.mjtObj.mjOBJ_GEOM, "hull_shell")
    trailing_rows = {}
    for delta in (0.4, -0.4):
        seg = renderer.frame(np.array([0.0, delta]), segmentation=True)
        is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
        fins = is_geom & (seg[..., 0] == plane)
        assert fins.sum() > 50 and (is_geom & (seg[..., 0] == hull_geom)).sum() > 0.05 * fins.size
        r, c = np.nonzero(fins)
        aft = c <= np.percentile(c, 10)  # the leftmost tenth: the trailing edge
        trailing_rows[delta] = r[aft].mean()
    # positive deflection is trailing edge down (the model's convention): lower in the picture
    assert trailing_rows[0.4] > trailing_rows[-0.4] + 5
    renderer.close()


def test_a_vehicle_free_in_surge_and_heave_is_followed_by_the_camera():
    """REMUS 100 flies 5 m deep and moves on: the frame follows its hull (a tracking camera), whole and in the
    middle, the stern plane at its left end (the bow to the right, as the paper's hull), at the start and after
    the vehicle has travelled 3 m."""
    e = gymnasium.make("auvmj/Pitch-v0", scenario={"vehicle": "remus100", "mode": "realistic", "duration_s": 3.0},
                       render_mode="rgb_array")
    try:
        e.reset(seed=0)
        for steps in (0, 200):
            for _ in range(steps):
                e.step(np.zeros(1, dtype=np.float32))
            frame = e.render()
            hull = hull_pixels(frame)
            assert 0.05 < hull.mean() < 0.5, hull.mean()
            rows, cols = np.nonzero(hull)
            assert abs(cols.mean() - 240) < 40 and abs(rows.mean() - 135) < 40
            assert cols.min() > 0 and cols.max() < frame.shape[1] - 1  # the whole hull: neither end cut
        physics = e.unwrapped
        renderer = FrameRenderer(physics.model.xml)
        seg = renderer.frame(physics._env.physics.data.qpos.copy(), segmentation=True)
        is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
        fins = is_geom & (seg[..., 0] == mujoco.mj_name2id(renderer.model, mujoco.mjtObj.mjOBJ_GEOM, "stern_plane_fins"))
        shell = is_geom & (seg[..., 0] == mujoco.mj_name2id(renderer.model, mujoco.mjtObj.mjOBJ_GEOM, "hull_shell"))
        assert fins.sum() > 20 and np.nonzero(fins)[1].mean() < np.nonzero(shell)[1].mean() - 100  # aft, left
        renderer.close()
    finally:
        e.close()


SCRIPT = """
import sys
{first}
import gymnasium, auvmj.gym
from auvmj.errors import InputError
env = gymnasium.make("auvmj/Pitch-v0", scenario={{"duration_s": 0.1}}, render_mode="rgb_array")
env.reset(seed=0)
env.step([0.0])
try:
    env.render()
    print("FRAME")
except InputError as exc:
    print("ERROR", exc)
"""


@pytest.mark.parametrize("first, environ, backend", [
    ("import mujoco", {}, "glfw"),  # mujoco imported before auvmj.gym, MUJOCO_GL unset: GLFW, and no display
    ("", {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "osmesa"}, "MUJOCO_GL='egl'"),  # a backend that cannot load
])
def test_without_an_opengl_backend_make_works_and_render_says_so_in_one_line(first, environ, backend):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY",
                                                            "PYOPENGL_PLATFORM")}
    out = subprocess.run([sys.executable, "-c", SCRIPT.format(first=first)], capture_output=True,
                         text=True, env={**env, **environ}, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert len(lines) == 1 and lines[0].startswith("ERROR render(): MuJoCo's offscreen renderer has no OpenGL "
                                                   "context (" + backend + ": "), out.stdout
    assert "MUJOCO_GL=egl or osmesa" in lines[0]
    assert "Traceback" not in out.stderr


def scenario():
    return {"mode": "realistic", "duration_s": 0.3, "sensors": {"pitch_noise_deg": 0.1},
            "disturbance": {"random_rms_Nm": 0.05}}


def roll(vec, seeds, steps=12):
    """Reset a vector env with ``seeds``; step fixed actions; the observations and rewards."""
    obs, _ = vec.reset(seed=seeds)
    out = [obs]
    rewards = []
    for k in range(steps):
        obs, reward, terminated, truncated, _ = vec.step(np.full((len(seeds), 1), 0.2 * math.sin(k / 3)))
        out.append(obs)
        rewards.append(reward)
    return np.array(out), np.array(rewards)


def test_gymnasiums_vector_api_sync_and_async_give_the_single_envs_episodes():
    seeds = [1, 2]
    e = gymnasium.make("auvmj/Pitch-v0", scenario=scenario())
    single = []
    for seed in seeds:
        obs, _ = e.reset(seed=seed)
        traj, rew = [obs], []
        for k in range(12):
            obs, r, *_ = e.step(np.array([0.2 * math.sin(k / 3)]))
            traj.append(obs)
            rew.append(r)
        single.append((np.array(traj), np.array(rew)))

    made = gymnasium.make_vec("auvmj/Pitch-v0", num_envs=2, vectorization_mode="sync", scenario=scenario(),
                              render_mode="rgb_array")
    # workers from a fork server, as SB3's SubprocVecEnv starts them: fresh interpreters that must choose
    # the same OpenGL backend as this process to render
    asynchronous = gymnasium.vector.AsyncVectorEnv(
        [lambda: gymnasium.make("auvmj/Pitch-v0", scenario=scenario(), render_mode="rgb_array")] * 2,
        context="forkserver")
    try:
        assert isinstance(made, gymnasium.vector.SyncVectorEnv)
        for vec in (made, asynchronous):
            assert vec.single_observation_space.shape == (4,) and vec.action_space.shape == (2, 1)
            obs, rewards = roll(vec, seeds)
            for i, (traj, rew) in enumerate(single):
                assert np.array_equal(obs[:, i], traj) and np.array_equal(rewards[:, i], rew)
            assert not np.array_equal(obs[:, 0], obs[:, 1])  # two seeds, two noise sequences
        for vec in (made, asynchronous):
            frames = vec.render()  # what SB3's VecVideoRecorder asks for: a frame per env
            assert len(frames) == 2 and all(f.shape == (270, 480, 3) and hull_pixels(f).mean() > 0.05 for f in frames)
    finally:
        for vec in (made, asynchronous):
            vec.close()


OSMESA_SCRIPT = """
import gymnasium, auvmj.gym, numpy as np, sys
env = gymnasium.make("auvmj/Pitch-v0", scenario={"mode": "realistic", "duration_s": 1.0}, render_mode="rgb_array")
env.reset(seed=0)
np.save(sys.argv[1], env.render())
"""


@pytest.mark.skipif(ctypes.util.find_library("OSMesa") is None, reason="no libOSMesa (Debian: libosmesa6)")
def test_osmesa_draws_the_frame_egl_draws(env, tmp_path):
    env.reset(seed=0)
    egl = env.render()
    out = subprocess.run([sys.executable, "-c", OSMESA_SCRIPT, str(tmp_path / "f.npy")], capture_output=True,
                         text=True, env={**{k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"},
                                         "MUJOCO_GL": "osmesa"}, timeout=120)
    assert out.returncode == 0 and out.stderr == "", out.stderr
    osmesa = np.load(tmp_path / "f.npy")
    assert osmesa.shape == egl.shape and hull_pixels(osmesa).mean() > 0.05
    assert np.abs(osmesa.astype(int) - egl).mean() < 2.0  # both Mesa's software rasteriser: the same picture

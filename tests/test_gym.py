"""``auvmj/Pitch-v0``: Gymnasium's own checker passes without a warning, an agent stepping one of the
five controllers on the observation flies the trajectory ``auvmj run`` logs, seeds override the
scenario's, a divergence terminates with its reason, and bad input is one clear error."""

from __future__ import annotations

import math
import warnings

import gymnasium
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import auvmj.gym  # noqa: F401 - registers auvmj/Pitch-v0
from auvmj import scenario as scenarios
from auvmj.cli import main
from auvmj.errors import InputError
from auvmj.runlog.read import read_run_log
from controllers.discrete import DiscreteController

# Everything a run can face at once: servo lag and rate limit, a 100 Hz controller, noisy, biased,
# quantised, delayed sensors, waves and a random moment, a sine reference, an initial attitude.
SCENARIO = """mode = "realistic"
duration_s = 3.0
seed = 3
[controller]
id = "i_pd"
[reference]
kind = "sine"
amplitude_deg = 2.0
period_s = 2.0
[disturbance]
random_rms_Nm = 0.05
waves_significant_height_m = 0.5
[sensors]
pitch_noise_deg = 0.1
pitch_bias_deg = 0.02
rate_noise_deg_s = 0.3
quantization_deg = 0.01
delay_steps = 1
[initial]
pitch_deg = 1.5
"""


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("gym") / "scenario.toml"
    path.write_text(SCENARIO)
    return path


def fly(env, controller, *, anti_windup=True, seed=None):
    """One episode with a controller of auvmj's stepping on each observation; the signals per control step."""
    dc = DiscreteController(controller, env.unwrapped.control_period_s, limit=float(env.action_space.high[0]),
                            anti_windup=anti_windup)
    obs, info = env.reset(seed=seed)
    rows = []
    while True:
        u = dc.step(obs[2], obs[0], obs[1])
        rows.append((info["pitch_rad"], obs[0], obs[1], obs[2], obs[3], u))
        obs, reward, terminated, truncated, info = env.step(np.array([u]))
        assert not terminated
        if truncated:
            rows.append((info["pitch_rad"], obs[0], obs[1], obs[2], obs[3], u))  # the end, under the last command
            return np.array(rows)


def test_check_env_passes_without_a_warning():
    env = gymnasium.make("auvmj/Pitch-v0", scenario={"mode": "realistic", "duration_s": 1.0,
                                                     "sensors": {"pitch_noise_deg": 0.1}})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    assert env.observation_space.shape == (4,) and env.action_space.shape == (1,)
    limit = math.radians(25.0)  # the servo's default limit, [servo] limit_deg
    assert env.action_space.low[0] == pytest.approx(-limit) and env.action_space.high[0] == pytest.approx(limit)


def test_a_controller_on_the_observations_flies_the_trajectory_auvmj_run_logs(tmp_path, scenario_file):
    log_path = tmp_path / "run.mcap"
    assert main(["run", "--scenario", str(scenario_file), "--seed", "7", "--log", str(log_path)]) == 0
    log = read_run_log(log_path)
    env = gymnasium.make("auvmj/Pitch-v0", scenario=str(scenario_file))
    assert env.unwrapped.control_period_s == pytest.approx(0.01)
    named = scenarios.load(scenario_file).controller  # the environment ignores [controller]; the test names it
    rows = fly(env, named.make(), anti_windup=named.anti_windup, seed=7)
    assert rows.shape[0] == log.steps == 301
    theta, theta_m, q_m, ref, delta, u = rows.T
    for name, ours, logged in (("theta", theta, log.theta), ("theta_measured", theta_m, log.theta_measured),
                               ("q_measured", q_m, log.q_measured), ("theta_ref", ref, log.theta_ref),
                               ("delta", delta, log.delta), ("delta_cmd", u, log.delta_cmd)):
        assert np.max(np.abs(ours - logged)) <= 1e-9, name
        assert np.array_equal(ours, logged), name  # in fact bit for bit: one physics path, one controller
    assert np.ptp(log.theta) > math.radians(1.0)  # the test flew something: the sine and the waves


def test_reset_seed_overrides_the_scenario_seed(scenario_file):
    env = gymnasium.make("auvmj/Pitch-v0", scenario=str(scenario_file))
    first, info = env.reset()  # the first unseeded episode: the scenario's seed, 3
    assert info["seed"] == 3
    obs = [env.step(np.array([0.01]))[0] for _ in range(20)]
    again, info = env.reset(seed=3)
    assert np.array_equal(first, again)
    assert np.array_equal(obs, [env.step(np.array([0.01]))[0] for _ in range(20)])
    env.reset(seed=4)
    other = [env.step(np.array([0.01]))[0] for _ in range(20)]
    assert not np.array_equal(obs, other)  # another seed, other sensor noise and waves
    _, info = env.reset()  # unseeded after a seed: drawn from np_random, itself seeded by 4
    drawn = info["seed"]
    env.reset(seed=4)
    assert env.reset()[1]["seed"] == drawn != 4


def run_until_the_end(env, seed=0):
    """Step a zero command until the episode ends; its last step's (obs, reward, terminated, truncated, info)."""
    env.reset(seed=seed)
    while True:
        obs, reward, terminated, truncated, info = env.step(np.zeros(1))
        if terminated or truncated:
            return obs, reward, terminated, truncated, info


def test_a_diverging_episode_terminates_with_its_reason():
    # 2000 N m on a hull held by m g BG ~ 9 N m/rad: the pitch rate passes 100 rad/s within tens of ms
    env = gymnasium.make("auvmj/Pitch-v0", scenario={"duration_s": 1.0, "disturbance": {"constant_Nm": 2000.0}})
    obs, reward, terminated, truncated, info = run_until_the_end(env)
    assert terminated and not truncated and info["time_s"] < 0.5
    assert "diverged" in info["reason"] and "rad/s" in info["reason"]
    assert obs in env.observation_space and math.isfinite(reward)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(1))
    obs, info = env.reset(seed=0)  # a new episode starts from trim again
    assert obs[0] == pytest.approx(0.0, abs=1e-12)

    # 100 N m: the hull turns over, its pitch leaves the observation's +-pi before the rate reaches 100 rad/s
    env = gymnasium.make("auvmj/Pitch-v0", scenario={"duration_s": 5.0, "disturbance": {"constant_Nm": 100.0}})
    obs, reward, terminated, truncated, info = run_until_the_end(env)
    assert terminated and info["reason"].startswith("observation out of its bounds: pitch = ")
    assert obs[0] == pytest.approx(math.pi)

    # a stable hull left alone is truncated at the duration, not terminated
    env = gymnasium.make("auvmj/Pitch-v0", scenario={"duration_s": 0.5})
    obs, reward, terminated, truncated, info = run_until_the_end(env)
    assert truncated and not terminated and info["time_s"] == pytest.approx(0.5)


def test_commands_beyond_the_limit_are_clipped_and_the_reward_is_as_documented():
    env = gymnasium.make("auvmj/Pitch-v0", scenario={"mode": "realistic", "duration_s": 1.0}, actuator_penalty=0.5)
    limit = float(env.action_space.high[0])
    env.reset(seed=0)
    clipped = [env.step(np.array([10.0])) for _ in range(5)]
    env.reset(seed=0)
    at_limit = [env.step(np.array([limit])) for _ in range(5)]
    for (o1, r1, *_), (o2, r2, *_) in zip(clipped, at_limit):
        assert np.array_equal(o1, o2) and r1 == r2
    obs, reward, _, _, info = at_limit[-1]
    # -(|theta_ref - theta| + penalty |u|) x the 10 ms step (rad s), theta the truth at the end of the
    # step, the 1 deg step's reference
    assert reward == pytest.approx(-(abs(math.radians(1.0) - info["pitch_rad"]) + 0.5 * limit) * 0.01, rel=1e-12)


def test_bad_scenarios_and_bad_actions_are_one_clear_error(tmp_path):
    with pytest.raises(InputError, match="scenario must be a path to a TOML file, a dict of its keys"):
        gymnasium.make("auvmj/Pitch-v0", scenario=42)
    with pytest.raises(InputError, match="does not exist"):
        gymnasium.make("auvmj/Pitch-v0", scenario=str(tmp_path / "missing.toml"))
    with pytest.raises(InputError, match="sensors.pitch_noise_deg"):
        gymnasium.make("auvmj/Pitch-v0", scenario={"sensors": {"pitch_noise_deg": -1.0}})
    with pytest.raises(InputError, match="actuator_penalty"):
        gymnasium.make("auvmj/Pitch-v0", actuator_penalty=-1.0)
    env = gymnasium.make("auvmj/Pitch-v0", scenario={"duration_s": 0.1}).unwrapped
    env.reset(seed=0)
    with pytest.raises(InputError, match=r"action_space Box.*got shape \(2,\)"):
        env.step(np.zeros(2))
    with pytest.raises(InputError, match="finite"):
        env.step(np.array([np.nan]))
    with pytest.raises(InputError, match="seed"):
        env.reset(seed=-1)
    obs, *_ = env.step(0.0)  # a scalar is a command too
    assert obs in env.observation_space


def episode_return(scenario, command=0.0):
    """The return of one episode under a constant command, and its number of steps."""
    env = gymnasium.make("auvmj/Pitch-v0", scenario=scenario)
    env.reset(seed=0)
    total, steps = 0.0, 0
    while True:
        _, reward, terminated, truncated, _ = env.step(np.array([command]))
        total += reward
        steps += 1
        if terminated or truncated:
            return total, steps


def test_the_reward_is_per_second_the_same_trajectory_returns_the_same_in_both_modes():
    # the hull held level (no command, no disturbance) under a 1 deg step: |error| = 1 deg throughout, so
    # the return is -(1 deg in rad) x 3 s whatever the rate (an unscaled reward gave 10x more at 1 kHz)
    ideal, n_ideal = episode_return({"mode": "ideal", "duration_s": 3.0})
    realistic, n_realistic = episode_return({"mode": "realistic", "duration_s": 3.0})
    assert (n_ideal, n_realistic) == (3000, 300)
    assert ideal == pytest.approx(-math.radians(1.0) * 3.0, rel=1e-12)
    assert realistic == pytest.approx(-math.radians(1.0) * 3.0, rel=1e-12)

    # the hull let go from 5 deg: its free response, the same in both modes (the plane stays at 0), the
    # return -integral |1 deg - theta(t)| dt; reference: the calibrated plant's own ODE, integrated by scipy
    from scipy.integrate import solve_ivp

    start = {"reference": {"amplitude_deg": 1.0}, "initial": {"pitch_deg": 5.0}, "duration_s": 3.0}
    ideal, _ = episode_return({"mode": "ideal", **start})
    realistic, _ = episode_return({"mode": "realistic", **start})
    a1, a0 = 10.6, 14.8  # [plant] defaults: theta'' + a1 theta' + a0 theta = b delta, delta = 0
    ode = solve_ivp(lambda t, y: [y[1], -a1 * y[1] - a0 * y[0]], (0, 3.0), [math.radians(5.0), 0.0],
                    dense_output=True, rtol=1e-10, atol=1e-12)
    t = np.linspace(0, 3.0, 300_001)
    expected = -np.trapezoid(np.abs(math.radians(1.0) - ode.sol(t)[0]), t)
    assert ideal == pytest.approx(expected, rel=0.01) and realistic == pytest.approx(expected, rel=0.01)
    assert realistic == pytest.approx(ideal, rel=0.01)


def test_the_markov_observation_carries_what_the_dynamics_need():
    """With delay_steps = 2 and the realistic servo (rate limit and lag), the state at step k follows from
    observation="markov" alone: restarting MuJoCo from it (the state at the measurement, k - 2) and
    replaying the two commands it lists gives the true pitch at k; from the measured four it does not."""
    scenario = {"mode": "realistic", "duration_s": 1.0, "sensors": {"delay_steps": 2}}
    env = gymnasium.make("auvmj/Pitch-v0", scenario=scenario, observation="markov")
    u = env.unwrapped
    assert u.observation_fields == ("pitch", "pitch_rate", "pitch_reference", "stern_plane_angle", "command[k-1]",
                                    "command[k-2]", "stern_plane_angle[k-2]", "stern_plane_rate[k-2]",
                                    "servo_rate_limited[k-2]", "servo_lag_output[k-2]",
                                    "servo_delayed_command[k-2]")
    assert env.observation_space.shape == (11,)
    obs, info = env.reset(seed=0)
    assert np.array_equal(obs[4:], np.zeros(7))  # at rest at trim: no command yet, the servo at 0
    commands = 0.4 * np.sign(np.sin(np.arange(60) / 4.0))  # full steps: the 90 deg/s rate limit is active
    for c in commands:
        obs, _, terminated, _, info = env.step(np.array([c]))
        assert not terminated
    assert np.array_equal(obs[4:6], commands[[-1, -2]])
    assert obs[6] != obs[3]  # the plane's angle then and now differ: it is moving

    m = u._env.physics.model.ptr
    limit_rate = math.radians(90.0) * u.control_period_s  # the rate limiter's step per control period, rad

    def restart(theta, q, delta, delta_rate, act, held, commands):
        d = mujoco.MjData(m)
        d.qpos[:] = (theta, delta)
        d.qvel[:] = (q, delta_rate)
        d.act[:] = act
        mujoco.mj_initCtrlHistory(m, d, 0, None, np.array([[held]]))  # the command the delay holds
        mujoco.mj_forward(m, d)
        for c in commands:
            d.ctrl[0] = c
            mujoco.mj_step(m, d, u.timing.substeps)
        return d.qpos[0]

    predicted = restart(obs[0], obs[1], obs[6], obs[7], obs[8:10], obs[10], obs[5:3:-1])  # u[k-2], then u[k-1]
    error = abs(predicted - info["pitch_rad"])
    # The realistic actuator holds its command one physics step (MuJoCo's actuator delay): its first step
    # after the restart applies the command before u[k-2], which the observation carries (the last field).
    # Without it 1.4e-7 rad were left; with it the restart is the run to round-off (measured 0).
    assert obs[10] == commands[-3]  # the delay holds u[k-3] at the measurement k-2
    assert error <= 1e-12, error
    without = restart(obs[0], obs[1], obs[6], obs[7], obs[8:10], 0.0, obs[5:3:-1])
    assert abs(without - info["pitch_rad"]) > 1e-8  # the held command matters (measured 1.4e-7 rad)
    assert abs(obs[8] - obs[9]) > limit_rate  # the servo's two states differ: both are needed
    # from the measured four only: the plane's angle now stands for its past, its rate and the servo's
    # states, and for the commands since the measurement
    guessed = restart(obs[0], obs[1], obs[3], 0.0, [obs[3], obs[3]], obs[3], [obs[3], obs[3]])
    assert abs(guessed - info["pitch_rad"]) > max(1e-6, 10 * error)  # measured 3.8e-6 rad


def test_the_markov_observation_passes_check_env_in_both_modes():
    for mode in ("ideal", "realistic"):
        env = gymnasium.make("auvmj/Pitch-v0", scenario={"mode": mode, "duration_s": 0.2}, observation="markov")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped, skip_render_check=True)
        assert [str(w.message) for w in caught] == []
        fields = env.unwrapped.observation_fields
        assert fields[4] == "command[k-1]" and fields[-1].endswith("[k]")  # no delay: the servo now
    assert len(fields) == 10  # realistic: 4 + 1 command + angle, rate + the two servo states + the delayed command
    with pytest.raises(InputError, match="observation must be one of 'measured', 'markov'"):
        gymnasium.make("auvmj/Pitch-v0", observation="full")


@pytest.mark.parametrize("action", ["0.1", b"0.1", {"a": 0.1}, object(), None, 0.1 + 0j, np.array([0.1 + 0j]),
                                    10**400, [10**400], True, np.array(["x"]), [[0.1, 0.2], [0.3]]])
def test_an_action_that_is_not_a_real_command_is_refused_naming_action_space(action):
    env = gymnasium.make("auvmj/Pitch-v0", scenario={"duration_s": 0.1}).unwrapped
    env.reset(seed=0)
    with pytest.raises(InputError, match=r"^action must be in action_space Box\(") as caught:
        env.step(action)
    assert isinstance(caught.value, ValueError) and "\n" not in str(caught.value) and len(str(caught.value)) < 300
    obs, *_ = env.step(np.array([0.1]))  # the episode goes on: the refused action changed nothing
    assert obs in env.observation_space


def test_a_scenario_whose_first_observation_is_outside_the_box_is_refused():
    with pytest.raises(InputError, match=r"initial\.rate_deg_s = 1e\+300 is beyond the observation's pitch-rate"):
        gymnasium.make("auvmj/Pitch-v0", scenario={"initial": {"rate_deg_s": 1e300}})
    env = gymnasium.make("auvmj/Pitch-v0", scenario={"sensors": {"pitch_bias_deg": 1e300}})
    with pytest.raises(InputError, match=r"first observation is outside observation_space: pitch = "):
        env.reset(seed=0)


def test_the_ignored_controller_table_is_never_imported(tmp_path):
    marker = tmp_path / "ran"
    (tmp_path / "evil.py").write_text(f"open({str(marker)!r}, 'w').close()\nclass Evil:\n    pass\n")
    (tmp_path / "scenario.toml").write_text('duration_s = 0.5\n[controller]\nid = "evil.py:Evil"\n')
    env = gymnasium.make("auvmj/Pitch-v0", scenario=str(tmp_path / "scenario.toml"))
    env.reset(seed=0)
    env.step(np.zeros(1))
    gymnasium.make("auvmj/Pitch-v0", scenario={"controller": {"id": f"{tmp_path / 'evil.py'}:Evil"}})
    assert not marker.exists() and env.unwrapped.scenario.controller.id is None
    # the same file named where a controller is used (auvmj run) is imported: the test's file does run
    with pytest.raises(InputError, match="Evil is not a controllers.Controller subclass"):
        scenarios.load(tmp_path / "scenario.toml")
    assert marker.exists()


def test_a_seed_fixes_the_episode_across_fresh_environments():
    def rollout():
        env = gymnasium.make("auvmj/Pitch-v0", scenario={"mode": "realistic", "duration_s": 0.5,
                                                         "sensors": {"pitch_noise_deg": 0.2, "rate_noise_deg_s": 0.5},
                                                         "disturbance": {"waves_significant_height_m": 0.5}},
                             observation="markov")
        env.action_space.seed(5)
        obs, _ = env.reset(seed=11)
        out = [obs]
        for _ in range(50):
            obs, reward, *_ = env.step(env.action_space.sample())
            out.append(np.append(obs, reward))
        return out

    first, second = rollout(), rollout()
    assert all(np.array_equal(a, b) for a, b in zip(first, second))


def test_the_docs_example_runs_as_written(capsys):
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "gymnasium.md").read_text()
    block = re.findall(r"```python\n(.*?)```", text, flags=re.DOTALL)[0]
    exec(compile(block, "docs/gymnasium.md", "exec"), {"__name__": "__main__"})
    assert re.fullmatch(r"return -0\.\d{5} rad s over 5\.00 s\n", capsys.readouterr().out)

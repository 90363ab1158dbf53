"""The pitch rig as a Gymnasium environment, ``auvmj/Pitch-v0`` (``pip install 'auvmj[gym]'``; docs/gymnasium.md).

>>> import gymnasium, auvmj.gym
>>> env = gymnasium.make("auvmj/Pitch-v0", scenario="scenario.toml")   # a path, a dict or a Scenario
>>> obs, info = env.reset(seed=1)
>>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

It is the dm_control environment and task every ``auvmj run`` uses (:func:`auvmj.sim.environment.
make_environment`, :class:`auvmj.sim.task.PitchStep`), built from a scenario
(:mod:`auvmj.scenario`: reference, plant, servo, disturbance, sensors, initial state, mode,
control rate, duration, seed); the agent takes the place of the controller, so the scenario's
``[controller]`` table is ignored: dropped unread, a controller file named there is never imported.
One environment step is one control period of the scenario (1/control_rate_hz; in ideal mode by
default the physics step), the command held over it.

- Observation (``observation="measured"``, the default): ``Box(4,)`` float64, ``[pitch (rad), pitch
  rate (rad/s), pitch reference (rad), stern-plane angle (rad)]``: the pitch and pitch rate as the
  scenario's sensors report them (noise, bias, quantisation, delay), the reference at this control
  step, the plane's angle from its hinge (servo feedback): what ``auvmj run``'s controller sees, plus
  the plane. Bounds: pitch +-pi, pitch rate +-``DIVERGED_PITCH_RATE`` (100 rad/s), reference and
  plane angle +-pi/2. With a sensor delay or the realistic servo (rate limit, lag) it is not Markov;
  ``observation="markov"`` appends what is missing (:meth:`PitchEnv._markov_setup`): the last
  ``max(1, delay_steps)`` commands and the servo's state (the plane's angle and rate, the actuator's
  internal states and, in realistic mode, the command its one-step delay holds) at the instant the pitch
  was measured. ``env.unwrapped.observation_fields`` names
  the entries.
- Action: ``Box(1,)`` float64, the stern-plane command (rad) within the servo's deflection limit
  (+-``[servo] limit_deg``); a command beyond it is clipped to it, as the actuator would. A real
  scalar is taken too; anything else (another shape, a string, a dict, a complex or boolean value, an
  integer beyond float64, a value that is not finite) is an :class:`~auvmj.errors.InputError` (a
  ValueError) naming ``action_space``.
- Reward per step (rad s): ``-(|theta_ref - theta| + actuator_penalty * |delta_cmd|) * T``, with ``T``
  the control period (s), ``theta`` the true pitch and ``theta_ref`` the reference at the end of the
  step (the dm_control task's reward) and ``delta_cmd`` the command applied over it (after clipping);
  so a return is the time integral of the error whatever the control rate. ``actuator_penalty``
  (default 0.01, dimensionless: rad of pitch error per rad of plane) is a keyword of ``gymnasium.make``.
- Termination: the episode ends with ``terminated=True`` when the physics diverges (the run's own
  criteria, :class:`~auvmj.errors.PhysicsError`: a MuJoCo warning, a non-finite state, a pitch rate
  beyond 100 rad/s) or an observation leaves its box; ``info["reason"]`` says which, and the
  observation returned is the last one, clipped to the box. It is truncated (``truncated=True``) at
  the scenario's ``duration_s``. Stepping an ended episode is an error: call ``reset()``. A scenario
  whose very first observation is outside the box (``initial.rate_deg_s`` beyond 100 rad/s, a huge
  sensor bias) is refused, an :class:`~auvmj.errors.InputError`.
- ``info``: ``time_s`` (simulated time of the observation), ``pitch_rad`` and ``pitch_rate_rad_s``
  (the truth, which the reward uses), ``seed`` (the episode's), and ``reason`` when terminated.
- Seeding: ``reset(seed=N)`` runs the episode with seed N in place of the scenario's (sensor noise,
  random moment, wave phases: :mod:`auvmj.sim.streams`), so it is what ``auvmj run --seed N`` faces.
  The first ``reset()`` without a seed uses the scenario's ``seed``; each later one without a seed
  draws a new seed from the environment's generator (``np_random``), so a sequence of episodes is
  fixed by its first seed.
- Rendering: ``render_mode=None`` (the default; ``render()`` returns None) or ``"rgb_array"``:
  ``render()`` returns a side view of the hull and stern plane (a vehicle free in surge and heave followed by
  the camera), ``uint8`` (height, width, 3)
  (keywords ``width=480, height=270``), from MuJoCo's offscreen renderer (:mod:`auvmj.sim.render`).
  ``metadata["render_fps"]`` is the control rate. OpenGL comes from ``MUJOCO_GL``; unset, importing
  this module picks EGL or else OSMesa (:func:`choose_gl_backend`). Without a working backend,
  ``render()`` raises :class:`~auvmj.sim.render.RenderUnavailable` (an InputError, one line); nothing
  else needs OpenGL.
"""

from __future__ import annotations

import collections
import ctypes.util
import dataclasses
import math
import os
import sys
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np


def choose_gl_backend() -> str | None:
    """Give MuJoCo's renderer an OpenGL backend that needs no display, before ``mujoco`` is imported.

    MuJoCo reads ``MUJOCO_GL`` once, at its import: unset, it means GLFW, which needs a display (and
    :mod:`auvmj.sim` would set it to ``disabled``). If ``MUJOCO_GL`` is set (by the user, or by auvmj
    in a parent process) or mujoco is imported already, nothing changes. Otherwise ``MUJOCO_GL`` is
    set to ``egl`` (if libEGL is installed) or else ``osmesa`` (if libOSMesa is) and :mod:`auvmj.sim`
    is imported, which imports mujoco with it and dm_control with no backend. The variable stays set,
    so that processes started from this one (SB3's ``SubprocVecEnv`` workers, spawned or from a fork
    server) choose the same. Returns the backend chosen, or None.
    """
    if "MUJOCO_GL" in os.environ or "mujoco" in sys.modules:
        return None
    backend = ("egl" if ctypes.util.find_library("EGL")
               else "osmesa" if ctypes.util.find_library("OSMesa") else None)
    if backend is None:
        return None
    os.environ["MUJOCO_GL"] = backend
    import auvmj.sim  # noqa: F401 - mujoco reads MUJOCO_GL now; dm_control is given none

    return backend


GL_BACKEND = choose_gl_backend()

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as exc:  # the optional extra
    raise ImportError(f"auvmj.gym needs Gymnasium: pip install 'auvmj[gym]' ({exc})") from exc

from auvmj import scenario as scenarios  # noqa: E402 - after choose_gl_backend(), which must precede mujoco
from auvmj.errors import InputError, PhysicsError  # noqa: E402
from auvmj.inputs import read_text  # noqa: E402
from auvmj.sim.setup import build_model, step_of  # noqa: E402

ENV_ID = "auvmj/Pitch-v0"
DEFAULT_ACTUATOR_PENALTY = 0.01
OBSERVATION_FIELDS = ("pitch", "pitch_rate", "pitch_reference", "stern_plane_angle")
OBSERVATIONS = ("measured", "markov")  # the observation= choices
SEED_LIMIT = 2**63  # the scenario's seed range, [0, 2^63)
MAX_FRAME_PIXELS = 4096  # per side: MuJoCo's offscreen buffer is sized to the frame


def _without_controller(data: Mapping, source: str) -> dict[str, Any]:
    """The scenario's keys less ``[controller]``, which the environment ignores: the agent is the
    controller, and a controller named there (``file.py:Class``) is never imported, so never run."""
    if not isinstance(data, Mapping):
        raise InputError(f"{source}: a scenario must be a table of keys, got {type(data).__name__}")
    return {k: v for k, v in data.items() if k != "controller"}


def scenario_of(scenario: Any) -> scenarios.Scenario:
    """The environment's scenario: a :class:`~auvmj.scenario.Scenario`, a TOML path, a dict of its keys,
    or None (the defaults). A file's or a dict's ``[controller]`` table is dropped unread."""
    if scenario is None:
        return scenarios.DEFAULT_SCENARIO
    if isinstance(scenario, scenarios.Scenario):
        return scenarios.check(scenario)
    if isinstance(scenario, (str, os.PathLike)):
        path = Path(scenario)
        source = f"scenario {str(path)!r}"
        text = read_text(path, "scenario", "a TOML file")
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"{source} is not valid TOML: {exc}") from None
        return scenarios.from_dict(_without_controller(data, source), source=source,
                                   base_dir=path.resolve().parent)
    if isinstance(scenario, Mapping):
        return scenarios.from_dict(_without_controller(scenario, "scenario"), source="scenario")
    raise InputError(f"scenario must be a path to a TOML file, a dict of its keys or an auvmj Scenario, "
                     f"got {type(scenario).__name__}")


class PitchEnv(gymnasium.Env):
    """``auvmj/Pitch-v0``: pitch control of the calibrated hull under a scenario (see the module docstring)."""

    # Gymnasium's MuJoCo environments' keys; render_fps is each instance's control rate (1/dt), this
    # class value the realistic mode's 100 Hz
    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, scenario: Any = None, *, actuator_penalty: float = DEFAULT_ACTUATOR_PENALTY,
                 observation: str = "measured", render_mode: str | None = None,
                 width: int = 480, height: int = 270) -> None:
        from auvmj.sim.environment import control_timing, default_control_rate_hz
        from auvmj.sim.episode import MAX_PHYSICS_STEPS
        from auvmj.sim.physics import DIVERGED_PITCH_RATE
        from auvmj.sim.task import check_step

        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InputError(f"render_mode must be None or one of {self.metadata['render_modes']} "
                             f"(metadata['render_modes']), got {render_mode!r}")
        for name, value in (("width", width), ("height", height)):
            whole = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
            if not whole or not 1 <= value <= MAX_FRAME_PIXELS:
                raise InputError(f"{name} must be a whole number of pixels in [1, {MAX_FRAME_PIXELS}], got {value!r}")
        if not (isinstance(actuator_penalty, (int, float)) and not isinstance(actuator_penalty, bool)
                and math.isfinite(actuator_penalty) and actuator_penalty >= 0.0):
            raise InputError(f"actuator_penalty must be a finite number >= 0, got {actuator_penalty!r}")
        if observation not in OBSERVATIONS:
            raise InputError(f"observation must be one of {', '.join(map(repr, OBSERVATIONS))}, got {observation!r}")
        self.render_mode = render_mode
        self.frame_size = (int(width), int(height))
        self.scenario = scenario_of(scenario)
        self.actuator_penalty = float(actuator_penalty)
        self.observation_kind = observation
        s = self.scenario
        rate_rad_s = math.radians(s.initial.rate_deg_s)
        if not abs(rate_rad_s) <= DIVERGED_PITCH_RATE:
            # the episode would start outside observation_space (and beyond what the physics calls diverged)
            raise InputError(f"initial.rate_deg_s = {s.initial.rate_deg_s!r} is beyond the observation's pitch-rate "
                             f"bound +-{DIVERGED_PITCH_RATE:g} rad/s (+-{math.degrees(DIVERGED_PITCH_RATE):.6g} deg/s)")
        self.model = build_model(s)
        dt = float(self.model.timestep)
        rate = s.control_rate_hz or default_control_rate_hz(s.mode, dt)
        keys = {"duration_s": "duration_s", "control_rate_hz": "control_rate_hz",
                "amplitude_rad": "reference.amplitude_deg", "step_time_s": "reference.time_s"}
        try:  # errors named as the scenario's keys
            self.timing = control_timing(s.duration_s, rate, dt, max_physics_steps=MAX_PHYSICS_STEPS)
            self.amplitude_rad, self.step_time_s = step_of(s)
            if s.reference.is_step:
                check_step(self.amplitude_rad, self.step_time_s, s.duration_s)
        except InputError as exc:
            raise exc.renamed(keys) from None
        self.control_period_s = self.timing.substeps * dt
        self.metadata = {**type(self).metadata, "render_fps": int(round(1.0 / self.control_period_s))}
        self._env = None
        self._env_seed: int | None = None
        self._build(s.seed)
        # the limit auvmj run's controllers are clipped to (the MJCF's ctrlrange is it to 12 digits)
        limit = float(self.model.deflection_limit_rad)
        self.action_space = spaces.Box(low=-limit, high=limit, shape=(1,), dtype=np.float64)
        half_pi = math.pi / 2
        fields = list(OBSERVATION_FIELDS)
        low = [-math.pi, -DIVERGED_PITCH_RATE, -half_pi, -half_pi]
        self.delay_steps = int(s.sensors.delay_steps)
        if observation == "markov":
            self._markov_setup(limit)
            fields += self._markov_fields
            low += self._markov_low
        self.observation_fields = tuple(fields)
        low_array = np.array(low, dtype=np.float64)
        self.observation_space = spaces.Box(low=low_array, high=-low_array, dtype=np.float64)
        self._ended = True  # reset() first
        self._observation: np.ndarray | None = None
        self._seed = s.seed
        self._renderer = None

    # -- the Markov observation: what the measured one leaves out -------------------------------------
    def _markov_setup(self, limit: float) -> None:
        """Fields, bounds and histories of ``observation="markov"``.

        Appended to the measured four: the last ``D = max(1, delay_steps)`` commands applied (rad,
        after clipping; most recent first; 0 before the episode's first), and the servo's state at the
        instant the pitch and rate were measured (k - delay_steps): the plane's angle (rad) and rate
        (rad/s) on its hinge and the actuator's internal states (the model's ``act``: in realistic mode
        the rate limiter's output and the lag's output, rad; none in ideal mode) and the command each
        delayed actuator holds for its next physics step (MuJoCo's actuator ``delay``, the model's
        ``history``: in realistic mode the stern plane's one-step delay holds the command of the period
        before the measurement, rad; 0 before the first). With them the state at step k (hull and
        servo) follows from the observation and the dynamics alone: the state at the measurement plus
        the commands since.
        """
        import mujoco

        from auvmj.sim.physics import HINGE_JOINT

        m = self._env.physics.model.ptr
        joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, HINGE_JOINT)
        self._hinge_qpos, self._hinge_dof = int(m.jnt_qposadr[joint]), int(m.jnt_dofadr[joint])
        d = self.delay_steps
        self._n_commands = max(1, d)
        at = f"[k-{d}]" if d else "[k]"
        act_names = (("servo_rate_limited", "servo_lag_output") if self.scenario.mode == "realistic" and m.na == 2
                     else tuple(f"actuator_state_{i}" for i in range(m.na)))
        # the values of each delayed actuator's history (a one-sample delay: header 2, time 1, value 1)
        self._held = []
        for i in range(m.nu):
            samples = int(m.actuator_history[i, 0])
            if samples:
                start = int(m.actuator_historyadr[i]) + 2 + samples
                self._held.extend(range(start, start + samples))
        held_names = (["servo_delayed_command"] if len(self._held) == 1
                      else [f"delayed_command_{j}" for j in range(len(self._held))])
        self._markov_fields = ([f"command[k-{i}]" for i in range(1, self._n_commands + 1)]
                               + [f"stern_plane_angle{at}", f"stern_plane_rate{at}"]
                               + [n + at for n in act_names] + [n + at for n in held_names])
        # The hinge is a spring-damper follower of natural frequency w = sqrt(k / I); a follower's
        # rate is at most its step times w, and the largest step is the whole range, 2 x limit.
        stiffness, inertia = float(m.jnt_stiffness[joint]), float(m.dof_armature[self._hinge_dof])
        rate_bound = 2.0 * limit * math.sqrt(stiffness / inertia) if stiffness > 0 and inertia > 0 else 1e6
        self._markov_low = ([-limit] * self._n_commands + [-math.pi / 2, -rate_bound] + [-math.pi / 2] * m.na
                            + [-math.pi / 2] * len(self._held))

    def _servo_state(self) -> np.ndarray:
        d = self._env.physics.data.ptr
        return np.concatenate(([d.qpos[self._hinge_qpos], d.qvel[self._hinge_dof]], d.act, d.history[self._held]))

    def _observe(self, timestep) -> np.ndarray:
        o = timestep.observation
        measured = [o["pitch"][0], o["pitch_rate"][0], o["pitch_reference"][0], o["stern_plane_angle"][0]]
        if self.observation_kind == "measured":
            return np.array(measured, dtype=np.float64)
        self._servo_history.append(self._servo_state())  # [k - d .. k], or [0 .. k] before k = d
        return np.concatenate((measured, self._commands, self._servo_history[0])).astype(np.float64)

    def _info(self) -> dict[str, Any]:
        physics, task = self._env.physics, self._env.task
        return {"time_s": task.observation_index * self.control_period_s, "pitch_rad": physics.pitch(),
                "pitch_rate_rad_s": physics.pitch_rate(), "seed": self._seed}

    def _build(self, seed: int) -> None:
        """The dm_control environment of the scenario with ``seed`` (built again only for a new seed)."""
        from auvmj.sim.environment import make_environment
        from auvmj.sim.setup import scenario_conditions

        if self._env is not None and seed == self._env_seed:
            return
        s = dataclasses.replace(self.scenario, seed=seed)
        self._env = make_environment(
            self.model.xml, amplitude_rad=self.amplitude_rad, duration_s=s.duration_s, step_time_s=self.step_time_s,
            control_rate_hz=s.control_rate_hz, mode=s.mode,
            conditions=scenario_conditions(s, self.model, self.timing.physics_steps),
        )
        self._env_seed = seed

    def _outside(self, observation: np.ndarray) -> list[str]:
        return [f"{name} = {value:.6g}" for name, value, lo, hi in
                zip(self.observation_fields, observation, self.observation_space.low, self.observation_space.high)
                if not lo <= value <= hi]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < SEED_LIMIT:
                raise InputError(f"reset(seed=...) must be an integer in [0, 2^63), got {seed!r}")
            super().reset(seed=int(seed))
            episode_seed = int(seed)
        elif self._np_random is None:  # the first episode: the scenario's own seed
            super().reset(seed=self.scenario.seed)
            episode_seed = self.scenario.seed
        else:
            episode_seed = int(self.np_random.integers(0, SEED_LIMIT, dtype=np.uint64))
        self._build(episode_seed)  # again after close()
        self._seed = episode_seed
        if self.observation_kind == "markov":
            self._commands = collections.deque([0.0] * self._n_commands, maxlen=self._n_commands)
            self._servo_history = collections.deque(maxlen=self.delay_steps + 1)
        timestep = self._env.reset()
        observation = self._observe(timestep)
        outside = self._outside(observation)
        if outside:  # the scenario itself starts the episode outside the box ([initial], [sensors] bias)
            self._ended = True
            raise InputError(f"the scenario's first observation is outside observation_space: {', '.join(outside)} "
                             "(see [initial] and [sensors])")
        self._observation = observation
        self._ended = False
        return self._observation.copy(), self._info()

    def _command(self, action) -> float:
        """The stern-plane command (rad) of ``action``: a real number, alone or in a shape-(1,) array."""
        def refuse(what: str):
            return InputError(f"action must be in action_space {self.action_space} (the stern-plane command in rad, "
                              f"shape (1,), a finite real number), got {what}")

        if isinstance(action, (str, bytes, Mapping)) or action is None:
            raise refuse(f"{type(action).__name__} {_shown(action)}")
        try:
            a = np.asarray(action)
        except Exception:  # a ragged sequence, an object that refuses to be an array
            raise refuse(f"{type(action).__name__} {_shown(action)}") from None
        if a.dtype.kind not in "iuf":  # complex (not cast: its imaginary part would be lost), bool, object, text
            raise refuse(f"{type(action).__name__} of dtype {a.dtype} {_shown(action)}")
        if a.shape not in ((), (1,)):
            raise refuse(f"shape {a.shape}: {_shown(action)}")
        with np.errstate(over="ignore"):
            u = float(a.reshape(-1)[0])  # a huge integer becomes inf, refused below
        if not math.isfinite(u):
            raise refuse(f"{u}")
        return min(max(u, float(self.action_space.low[0])), float(self.action_space.high[0]))

    def step(self, action):
        if self._ended:
            raise RuntimeError("auvmj/Pitch-v0: step() on an episode that has ended (or not started): call reset()")
        u = self._command(action)
        command = np.array([u])
        try:
            timestep = self._env.step(command)
        except PhysicsError as exc:
            return self._terminate(str(exc), u)
        if self.observation_kind == "markov":
            self._commands.appendleft(u)
        observation = self._observe(timestep)
        # the error and the command's cost over the step: rad x s, so a trajectory's return is the same
        # whatever the control rate (the integral of the error, sampled at the end of each step)
        reward = (float(timestep.reward) - self.actuator_penalty * abs(u)) * self.control_period_s
        outside = self._outside(observation)
        self._observation = observation
        if outside:
            return self._terminate(f"observation out of its bounds: {', '.join(outside)}", u, reward)
        truncated = bool(timestep.last())
        self._ended = truncated
        return observation.copy(), reward, False, truncated, self._info()

    def _terminate(self, reason: str, u: float, reward: float | None = None):
        """End the episode: the last observation clipped to the box, the reason in ``info``."""
        self._ended = True
        observation = np.clip(np.nan_to_num(self._observation), self.observation_space.low,
                              self.observation_space.high)
        if reward is None or not math.isfinite(reward):
            # the physics is gone: the reward of the worst error the box allows, and the command's cost
            reward = -(math.pi + self.actuator_penalty * abs(u)) * self.control_period_s
        info = {"time_s": self._env.task.observation_index * self.control_period_s, "seed": self._seed,
                "reason": reason}
        return observation, reward, True, False, info

    def render(self):
        """With ``render_mode="rgb_array"``, a side view of the hull and stern plane now: ``uint8``,
        (height, width, 3); with ``render_mode=None``, None. :class:`~auvmj.sim.render.RenderUnavailable`
        (one line) where MuJoCo's renderer has no OpenGL context."""
        if self.render_mode is None:
            return None
        if self._env is None:
            raise RuntimeError("auvmj/Pitch-v0: render() after close(): make a new environment")
        if self._renderer is None:
            from auvmj.sim.render import FrameRenderer

            width, height = self.frame_size
            self._renderer = FrameRenderer(self.model.xml, width=width, height=height)
        return self._renderer.frame(self._env.physics.data.qpos)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._env = None
        self._env_seed = None
        self._ended = True


def _shown(value: Any, limit: int = 60) -> str:
    """A value for a message: its repr, cut to ``limit`` characters (a 10**400 has 401 digits)."""
    try:
        text = repr(value)
    except Exception:
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="auvmj.gym:PitchEnv")

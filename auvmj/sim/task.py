"""A pitch-step task: hold trim, then follow a step of the pitch reference.

Observations are what a vehicle's own sensors give: pitch (attitude sensor), pitch rate (gyro) and the
stern-plane angle (servo feedback), plus the reference the autopilot is asked to follow. The reward
is the negative absolute pitch error, for users who treat the rig as an RL environment.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Mapping

import mujoco
import numpy as np
from dm_control.rl import control as dm_control_rl
from dm_env import specs

from auvmj.errors import InputError
from auvmj.sim.physics import ACTUATOR, PitchPhysics

TRIM_KEYFRAME = "trim"


def reset_to_trim(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """Where every episode starts: the ``trim`` keyframe (or the model's defaults), no command."""
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME)
    if key >= 0:
        mujoco.mj_resetDataKeyframe(m, d, key)
    else:
        mujoco.mj_resetData(m, d)
    d.ctrl[:] = 0.0


# A pitch step must stay short of vertical: at |theta| = pi/2 the hull points straight up or down.
MAX_STEP_RAD = math.pi / 2


def check_step(
    amplitude_rad: float, step_time_s: float, duration_s: float, *, names: Mapping[str, str] | None = None
) -> None:
    """Refuse a step the task cannot pose; ``names`` maps the parameter names to what messages call them."""
    names = {"amplitude_rad": "amplitude_rad", "step_time_s": "step_time_s", "duration_s": "duration_s",
             **(names or {})}
    for key, value in (("amplitude_rad", amplitude_rad), ("step_time_s", step_time_s), ("duration_s", duration_s)):
        if not (isinstance(value, (int, float)) and math.isfinite(value)):
            raise InputError(f"{names[key]} must be a finite number, got {value!r}")
    if amplitude_rad == 0.0:
        raise InputError(f"{names['amplitude_rad']} must be non-zero: a zero step has no response to measure")
    if abs(amplitude_rad) >= MAX_STEP_RAD:
        raise InputError(
            f"{names['amplitude_rad']} = {amplitude_rad} is not a pitch step a hull can make (|A| < pi/2)"
        )
    if step_time_s < 0.0:
        raise InputError(f"{names['step_time_s']} must be >= 0 s, got {step_time_s}")
    if duration_s <= step_time_s:
        raise InputError(
            f"{names['duration_s']} ({duration_s:g} s) must be longer than {names['step_time_s']} ({step_time_s:g} s)"
        )


class PitchStep(dm_control_rl.Task):
    def __init__(self, amplitude_rad: float, *, step_time_s: float = 0.0, duration_s: float = 10.0) -> None:
        check_step(amplitude_rad, step_time_s, duration_s)
        self.amplitude_rad = float(amplitude_rad)
        self.step_time_s = float(step_time_s)
        self.duration_s = float(duration_s)

    def reference(self, t: float) -> float:
        """Pitch reference theta_ref(t) (rad)."""
        return self.amplitude_rad if t >= self.step_time_s - 1e-12 else 0.0

    def initialize_episode(self, physics: PitchPhysics) -> None:
        reset_to_trim(physics.model.ptr, physics.data.ptr)

    def action_spec(self, physics: PitchPhysics) -> specs.BoundedArray:
        m = physics.model.ptr
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR)
        lo, hi = (m.actuator_ctrlrange[i] if m.actuator_ctrllimited[i] else (-np.inf, np.inf))
        return specs.BoundedArray((1,), np.float64, [lo], [hi], name="stern_plane_command_rad")

    def before_step(self, action, physics: PitchPhysics) -> None:
        u = float(np.asarray(action, dtype=float).reshape(-1)[0])
        if not math.isfinite(u):
            raise InputError(f"stern-plane command must be finite, got {u} at t = {physics.data.time:.4f} s")
        physics.data.ctrl[physics._actuator] = u

    def get_observation(self, physics: PitchPhysics) -> collections.OrderedDict:
        return collections.OrderedDict(
            pitch=np.array([physics.pitch()]),
            pitch_rate=np.array([physics.pitch_rate()]),
            stern_plane_angle=np.array([physics.stern_plane_angle()]),
            pitch_reference=np.array([self.reference(physics.data.time)]),
        )

    def get_reward(self, physics: PitchPhysics) -> float:
        return -abs(self.reference(physics.data.time) - physics.pitch())

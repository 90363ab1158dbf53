"""The pitch task: start from trim (or a scenario's initial state), follow the pitch reference.

Observations are what a vehicle's own sensors give: pitch (attitude sensor), pitch rate (gyro) and the
stern-plane angle (servo feedback), plus the reference the autopilot is asked to follow. With a
scenario's ``[sensors]`` the pitch and pitch rate are the sensor model's measurements
(:mod:`auvmj.sim.sensors`: noise, bias, quantisation, delay), never the physics itself; the truth stays
in the physics. The reference is sampled on the control grid, t_k = k x control period. A scenario's
disturbance moment sequence is handed to the physics (its ``disturbance`` motor) at every episode start.
The reward is the negative absolute error between the reference and the true pitch, for users who
treat the rig as an RL environment.
"""

from __future__ import annotations

import collections
import math

import mujoco
import numpy as np
from dm_control.rl import control as dm_control_rl
from dm_env import specs

from auvmj.errors import Field, InputError
from auvmj.sim.physics import ACTUATOR, PitchPhysics

TRIM_KEYFRAME = "trim"


def reset_to_trim(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """Where every episode starts: the ``trim`` keyframe with its controls (the plane at its trim angle, a
    propeller at its trim thrust), or the model's defaults and no command."""
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME)
    if key >= 0:
        mujoco.mj_resetDataKeyframe(m, d, key)
    else:
        mujoco.mj_resetData(m, d)
        d.ctrl[:] = 0.0


# A pitch step must stay short of vertical: at |theta| = pi/2 the hull points straight up or down.
MAX_STEP_RAD = math.pi / 2


def check_step(amplitude_rad: float, step_time_s: float, duration_s: float) -> None:
    """Refuse a step the task cannot pose; errors name each parameter as a :class:`~auvmj.errors.Field`."""
    for key, value in (("amplitude_rad", amplitude_rad), ("step_time_s", step_time_s), ("duration_s", duration_s)):
        if not (isinstance(value, (int, float)) and math.isfinite(value)):
            raise InputError.of_fields(Field(key), f" must be a finite number, got {value!r}")
    amplitude, step_time, duration = Field("amplitude_rad"), Field("step_time_s"), Field("duration_s")
    if amplitude_rad == 0.0:
        raise InputError.of_fields(amplitude, " must be non-zero: a zero step has no response to measure")
    if abs(amplitude_rad) >= MAX_STEP_RAD:
        raise InputError.of_fields(amplitude, f" = {amplitude_rad} is not a pitch step a hull can make (|A| < pi/2)")
    if step_time_s < 0.0:
        raise InputError.of_fields(step_time, f" must be >= 0 s, got {step_time_s}")
    if duration_s <= step_time_s:
        raise InputError.of_fields(duration, f" ({duration_s:g} s) must be longer than ", step_time,
                                   f" ({step_time_s:g} s)")


class PitchStep(dm_control_rl.Task):
    """The task; by default a step of ``amplitude_rad`` at ``step_time_s``, or any scenario ``reference``.

    ``control_period_s``: the environment's control step (the reference's grid; default 1 ms).
    ``sensors``: a :class:`~auvmj.scenario.SensorSpec` (default perfect), seeded by ``seed``.
    ``initial``: a :class:`~auvmj.scenario.InitialSpec`. ``disturbance``: the pitch moment (N m) per
    physics step for the whole episode, or None. ``water_frame``: waves through the flow, an
    :class:`auvmj.sim.disturbance.WaterFrame` of the episode (the physics flies in the frame that moves with the
    water; every observation stays in the earth frame: :meth:`PitchPhysics.depth`), or None.
    """

    def __init__(
        self,
        amplitude_rad: float,
        *,
        step_time_s: float = 0.0,
        duration_s: float = 10.0,
        control_period_s: float = 0.001,
        reference=None,
        sensors=None,
        seed: int = 0,
        initial=None,
        disturbance: np.ndarray | None = None,
        water_frame=None,
    ) -> None:
        for name, value in (("amplitude_rad", amplitude_rad), ("step_time_s", step_time_s), ("duration_s", duration_s),
                            ("control_period_s", control_period_s)):
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise InputError(f"{name} must be a finite number, got {value!r}")
        if reference is None:
            check_step(amplitude_rad, step_time_s, duration_s)
            from auvmj.scenario import ReferenceSpec

            # the step itself in rad, not a round trip through degrees
            reference = ReferenceSpec(kind="step", amplitude_deg=None, amplitude_rad=float(amplitude_rad),
                                      time_s=float(step_time_s))
        if control_period_s <= 0.0:
            raise InputError(f"control_period_s must be > 0, got {control_period_s!r}")
        self.amplitude_rad = float(amplitude_rad)
        self.step_time_s = float(step_time_s)
        self.duration_s = float(duration_s)
        self.control_period_s = float(control_period_s)
        self.reference_spec = reference
        observations = int(round(duration_s / control_period_s)) + 1
        times = np.arange(observations) * self.control_period_s
        # depth keeping: the reference is a depth (m); the outer loop makes the pitch reference as it runs
        self.depth_values = self.depth_reference_at(times) if reference.is_depth else None
        self.reference_values = self.reference_at(times)
        from auvmj.scenario import InitialSpec, SensorSpec
        from auvmj.sim.sensors import SensorModel

        self.sensors = SensorModel(sensors if sensors is not None else SensorSpec(), seed, observations)
        self.initial = initial if initial is not None else InitialSpec()
        self.disturbance = None if disturbance is None else np.ascontiguousarray(disturbance, dtype=float)
        self.water_frame = water_frame  # waves through the flow: the frame that moves with the water, or None
        self._k = 0  # observation index: 0 at reset, +1 per control step

    def reference(self, t: float) -> float:
        """Pitch reference theta_ref(t) (rad) at one time."""
        return float(self.reference_at(t))

    def reference_at(self, t) -> np.ndarray:
        """theta_ref (rad) at the times ``t`` (s)."""
        from auvmj.sim.reference import evaluate

        if self.reference_spec.is_depth:  # the pitch reference is the outer loop's, not the task's
            return np.zeros(np.shape(t))
        return evaluate(self.reference_spec, t)

    def depth_reference_at(self, t) -> np.ndarray:
        """The depth reference (m from trim, positive down) at the times ``t`` (s) of a depth-keeping task."""
        from auvmj.sim.reference import evaluate

        return evaluate(self.reference_spec, t)

    @property
    def observation_index(self) -> int:
        """The current observation index k (control steps since the start)."""
        return self._k

    def current_reference(self) -> float:
        """theta_ref at the current control step (rad)."""
        return float(self.reference_values[min(self._k, self.reference_values.size - 1)])

    def initialize_episode(self, physics: PitchPhysics) -> None:
        reset_to_trim(physics.model.ptr, physics.data.ptr)
        init = self.initial
        if init.pitch_deg or init.rate_deg_s:
            d = physics.data.ptr
            pitch = math.radians(init.pitch_deg)
            d.qpos[physics._qpos_pitch] = physics.trim_pitch + pitch if physics.trim_pitch else pitch
            d.qvel[physics._qvel_pitch] = math.radians(init.rate_deg_s)
        physics.disturbance = self.disturbance
        physics.disturbance_step = 0
        # after the initial state: its surge and heave velocities are made relative to the water
        physics.enter_water_frame(self.water_frame)
        self._k = 0

    def action_spec(self, physics: PitchPhysics) -> specs.BoundedArray:
        m = physics.model.ptr
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR)
        lo, hi = (m.actuator_ctrlrange[i] if m.actuator_ctrllimited[i] else (-np.inf, np.inf))
        return specs.BoundedArray((1,), np.float64, [lo], [hi], name="stern_plane_command_rad")

    def before_step(self, action, physics: PitchPhysics) -> None:
        u = float(np.asarray(action, dtype=float).reshape(-1)[0])
        if not math.isfinite(u):
            raise InputError(f"stern-plane command must be finite, got {u} at t = {physics.data.time:.4f} s")
        physics.command_stern_plane(u)

    def after_step(self, physics: PitchPhysics) -> None:
        self._k += 1

    def get_observation(self, physics: PitchPhysics) -> collections.OrderedDict:
        theta, q = self.sensors.measure(self._k, physics.pitch(), physics.pitch_rate())
        obs = collections.OrderedDict(
            pitch=np.array([theta]),
            pitch_rate=np.array([q]),
            stern_plane_angle=np.array([physics.stern_plane_angle()]),
            pitch_reference=np.array([self.current_reference()]),
        )
        if self.depth_values is not None:  # depth keeping: what the outer loop sees (depth measured perfectly)
            obs["depth"] = np.array([physics.depth()])
            obs["depth_reference"] = np.array([self.depth_values[min(self._k, self.depth_values.size - 1)]])
        return obs

    def get_reward(self, physics: PitchPhysics) -> float:
        return -abs(self.current_reference() - physics.pitch())

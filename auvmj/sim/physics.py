"""The pitch rig as a dm_control ``Physics``, with named accessors and a per-physics-step recorder.

The controller runs at its own rate, several physics steps apart; fidelity is judged on the signal at
the physics timestep. The recorder gets that signal from MuJoCo itself: the model's three sensors
(pitch, pitch rate, stern-plane angle) are given a history buffer of one control period
(``nsample`` = physics steps per control step), which ``mj_step`` fills in C with time-stamped
samples; after each control step the recorder copies the raw buffer (one small array copy), and
decodes all of them at the end, sorting each period's samples by their time stamps. A sensor
history without a delay does not change what the sensors read or how the model moves.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco

from auvmj.errors import InputError, PhysicsError

PITCH_JOINT = "pitch"
HINGE_JOINT = "stern_plane_hinge"
ACTUATOR = "stern_plane"
SENSORS = ("pitch", "pitch_rate", "stern_plane_angle")
RECORD_FIELDS = ("t", "theta", "q", "delta", "delta_cmd")
# A hull pitch rate beyond this (rad/s) is not a vehicle any more: the simulation has diverged.
DIVERGED_PITCH_RATE = 100.0


def with_sensor_history(xml: str, samples: int) -> mujoco.MjModel:
    """The model ``xml`` compiled with a history buffer of ``samples`` on each of :data:`SENSORS`.

    Compiled straight from the edited spec (not re-written as XML, which would round the numbers).
    """
    spec = mujoco.MjSpec.from_string(xml)
    for sensor in spec.sensors:
        if sensor.name in SENSORS:
            sensor.nsample = int(samples)
    return spec.compile()


def check_timestep(model: mujoco.MjModel) -> None:
    """Refuse a model whose timestep is past the stability limit of its stern-plane hinge follower.

    A hand-edited ``timestep`` keeps the hinge's spring and damper designed for another step; past
    :func:`auvmj.calibration.follower_max_timestep_s` (4.3 ms for the 1 ms file) the hinge diverges and
    MuJoCo resets the state on BADQACC warnings.
    """
    from auvmj.calibration import follower_max_timestep_s

    joint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, HINGE_JOINT)
    if joint < 0:
        raise InputError(f"the model has no joint named '{HINGE_JOINT}': it was not written by auvmj calibrate")
    dof = int(model.jnt_dofadr[joint])
    limit = follower_max_timestep_s(stiffness=float(model.jnt_stiffness[joint]), damping=float(model.dof_damping[dof]),
                                    armature=float(model.dof_armature[dof]))
    dt = float(model.opt.timestep)
    if dt >= limit:
        raise InputError(
            f"the model's timestep {dt * 1e3:g} ms is past the {limit * 1e3:.3g} ms up to which its stern-plane hinge"
            f" is stable: write a model for it with `auvmj calibrate --timestep {dt:g}`"
        )


class Recorder:
    """Raw sensor-history copies, one per control step, and the command held over each."""

    def __init__(self, physics: PitchPhysics, control_steps: int, substeps: int) -> None:
        m = physics.model.ptr
        self.substeps = substeps
        self._adr = []
        for name in SENSORS:
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
            if m.sensor_history[i, 0] != substeps:
                raise PhysicsError(
                    f"sensor {name!r} keeps {m.sensor_history[i, 0]} samples, the recorder needs {substeps}: "
                    "build the physics with with_sensor_history()"
                )
            self._adr.append(int(m.sensor_historyadr[i]))
        self.history = np.zeros((control_steps + 1, m.nhistory))
        self.ctrl = np.zeros(control_steps + 1)
        self.count = 0
        self._final: tuple[float, ...] | None = None

    def close(self, physics: PitchPhysics) -> None:
        """Add the state at the end of the last control step (no history holds it yet)."""
        self._final = (physics.data.time, physics.pitch(), physics.pitch_rate(), physics.stern_plane_angle(),
                       float(self.ctrl[self.count - 1]) if self.count else 0.0)

    def view(self) -> dict[str, np.ndarray]:
        """Per physics step: t (s), theta (rad), q (rad/s), delta (rad) and the command in force from t."""
        n, rows = self.substeps, self.history[: self.count]
        out: dict[str, np.ndarray] = {}
        times = None
        for name, adr in zip(("theta", "q", "delta"), self._adr):
            # layout of one sensor's buffer: 2 header values, n time stamps, n values (scalar sensor)
            t = rows[:, adr + 2 : adr + 2 + n]
            v = rows[:, adr + 2 + n : adr + 2 + 2 * n]
            order = np.argsort(t, axis=1, kind="stable")
            t, v = np.take_along_axis(t, order, 1).ravel(), np.take_along_axis(v, order, 1).ravel()
            if times is None:
                times = t
            elif not np.array_equal(times, t):
                raise PhysicsError(f"sensor histories disagree on their time stamps ({name})")
            out[name] = v
        out["t"] = times
        out["delta_cmd"] = np.repeat(self.ctrl[: self.count], n)
        if self._final is not None:
            for name, value in zip(RECORD_FIELDS, self._final):
                out[name] = np.append(out[name], value)
        return {name: out[name].copy() for name in RECORD_FIELDS}


class PitchPhysics(dm_mujoco.Physics):
    """Physics of the calibrated hull: pitch about the centre of buoyancy, stern plane on its hinge."""

    def _reload_from_data(self, data) -> None:
        super()._reload_from_data(data)
        m = self.model.ptr

        def joint(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

        self._qpos_pitch = int(m.jnt_qposadr[joint(PITCH_JOINT)])
        self._qvel_pitch = int(m.jnt_dofadr[joint(PITCH_JOINT)])
        self._qpos_hinge = int(m.jnt_qposadr[joint(HINGE_JOINT)])
        self._actuator = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR)
        self._sensor_adr = {
            name: int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)]) for name in SENSORS
        }
        self.recorder: Recorder | None = None
        self._warning_counts = self.data.ptr.warning.number  # a live view; zeroed by every reset

    # Named accessors (SNAME: theta pitch, q pitch rate, delta_s stern-plane angle).
    def pitch(self) -> float:
        """Hull pitch theta (rad), from the pitch sensor."""
        return float(self.data.sensordata[self._sensor_adr["pitch"]])

    def pitch_rate(self) -> float:
        """Hull pitch rate q (rad/s), from the rate sensor."""
        return float(self.data.sensordata[self._sensor_adr["pitch_rate"]])

    def stern_plane_angle(self) -> float:
        """Actual stern-plane deflection delta (rad), from the hinge sensor."""
        return float(self.data.sensordata[self._sensor_adr["stern_plane_angle"]])

    def stern_plane_command(self) -> float:
        """Commanded stern-plane deflection (rad), as written to the actuator."""
        return float(self.data.ctrl[self._actuator])

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` physics steps as dm_control's legacy step does (mj_step2, mj_step...,
        mj_step1), so the sensors read afterwards belong to the new state at no extra cost. Any
        MuJoCo warning, a non-finite state or an impossible pitch rate stops the run with a
        :class:`~auvmj.errors.PhysicsError` naming the time and the state."""
        m, d = self.model.ptr, self.data.ptr
        rec = self.recorder
        if rec is not None:
            if nstep != rec.substeps:
                raise PhysicsError(f"recorder sized for {rec.substeps} physics steps per control step, got {nstep}")
            if rec.count >= rec.ctrl.size:
                raise PhysicsError("recorder full: the episode ran longer than it was sized for")
            rec.ctrl[rec.count] = d.ctrl[self._actuator]
        t0, state = d.time, self.describe_state()
        mujoco.mj_step2(m, d)
        if nstep > 1:
            mujoco.mj_step(m, d, nstep - 1)
        mujoco.mj_step1(m, d)
        if rec is not None:
            rec.history[rec.count] = d.history
            rec.count += 1
        q, theta = d.qvel[self._qvel_pitch], d.qpos[self._qpos_pitch]
        if self._warning_counts.any():
            # A warning (BADQACC resets the state and its clock) means the state after it is not the run's.
            raise PhysicsError(
                f"simulation diverged in the {nstep} physics step(s) after t = {t0:.4f} s: {self._warning_text()}"
                f" (MuJoCo may have reset the state); before them {state}"
            )
        if not abs(q) <= DIVERGED_PITCH_RATE or not math.isfinite(theta):
            raise PhysicsError(f"simulation diverged at t = {d.time:.4f} s: {self.describe_state()}")

    def _warning_text(self) -> str:
        names = [name for name, w in mujoco.mjtWarning.__members__.items()
                 if int(w) < len(self._warning_counts) and self._warning_counts[int(w)]]
        return f"MuJoCo warning {', '.join(names)}"

    def describe_state(self) -> str:
        d = self.data.ptr
        return (
            f"theta = {d.qpos[self._qpos_pitch]:.6g} rad, q = {d.qvel[self._qvel_pitch]:.6g} rad/s, "
            f"delta = {d.qpos[self._qpos_hinge]:.6g} rad, delta_cmd = {d.ctrl[self._actuator]:.6g} rad"
        )

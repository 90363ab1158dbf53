"""The pitch rig as a dm_control ``Physics``, with named accessors and a per-physics-step recorder.

The controller runs at its own rate, several physics steps apart; fidelity is judged on the signal at
the physics timestep. The recorder gets that signal from MuJoCo itself: the model's three sensors
(pitch, pitch rate, stern-plane angle) are given a history buffer of one control period
(``nsample`` = physics steps per control step), which ``mj_step`` fills in C with time-stamped
samples; after each control step the recorder copies what it needs of the buffer (one small array
copy), and decodes all of them at the end, sorting each period's samples by their time stamps. A sensor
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
DISTURBANCE_ACTUATOR = "disturbance"
SENSORS = ("pitch", "pitch_rate", "stern_plane_angle")
TRIM_KEYFRAME = "trim"  # where every episode starts; its pitch and plane angles are the loop's zeros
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
    :func:`auvmj.vehicle.calibration.follower_max_timestep_s` (4.3 ms for the 1 ms file) the hinge diverges and
    MuJoCo resets the state on BADQACC warnings.
    """
    from auvmj.vehicle.calibration import follower_max_timestep_s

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
    """The physics-rate signal of one episode, filled from the sensor histories once per control step.

    Interface (the loop's; a batched engine records its own way): ``Recorder(physics, control_steps,
    substeps)``, attached as ``physics.recorder``, which :meth:`PitchPhysics.step` fills with
    :meth:`record`; :meth:`close` adds the final state, :meth:`view` returns :data:`RECORD_FIELDS`.

    Memory, per physics step: 32 bytes while recording (one sensor's time stamps, which all three
    share as they are sampled in the same step, and the three values: the history's headers and the
    other stamps are not copied) and 40 bytes for the decoded signals, which :meth:`view` fills in
    blocks (so decoding needs no full-size temporaries) and which the caller keeps once the
    recorder is dropped. ``benchmarks/bench_memory.py`` measures it.
    """

    _BLOCK_STEPS = 1 << 16  # physics steps decoded at a time by view()

    def __init__(self, physics: PitchPhysics, control_steps: int, substeps: int) -> None:
        m = physics.model.ptr
        self.substeps = n = substeps
        adr = []
        for name in SENSORS:
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
            if m.sensor_history[i, 0] != substeps:
                raise PhysicsError(
                    f"sensor {name!r} keeps {m.sensor_history[i, 0]} samples, the recorder needs {substeps}: "
                    "build the physics with with_sensor_history()"
                )
            adr.append(int(m.sensor_historyadr[i]))
        # layout of one sensor's buffer: 2 header values, n time stamps, n values (scalar sensor)
        self.take = np.concatenate([np.arange(adr[0] + 2, adr[0] + 2 + n)]
                                   + [np.arange(a + 2 + n, a + 2 + 2 * n) for a in adr])
        self.samples = np.zeros((control_steps, 4 * n))  # per control step: stamps, theta, q, delta
        self.ctrl = np.zeros(control_steps)
        # the trim the signals are measured from (0 for the paper's vehicle, which trims level)
        self.trim_pitch, self.trim_plane = physics.trim_pitch, physics.trim_plane
        self.count = 0
        self._final: tuple[float, ...] | None = None

    def record(self, history: np.ndarray) -> None:
        """Keep what the signals need of the sensor history (``data.history``) after a control step."""
        np.take(history, self.take, out=self.samples[self.count])
        self.count += 1

    def close(self, physics: PitchPhysics) -> None:
        """Add the state at the end of the last control step (no history holds it yet)."""
        last = float(self.ctrl[self.count - 1]) if self.count else 0.0
        self._final = (physics.data.time, physics.pitch(), physics.pitch_rate(), physics.stern_plane_angle(), last)

    def view(self) -> dict[str, np.ndarray]:
        """Per physics step: t (s), theta (rad), q (rad/s), delta (rad) and the command in force from t."""
        n, count = self.substeps, self.count
        size = n * count + (self._final is not None)
        out = {name: np.empty(size) for name in RECORD_FIELDS}
        block = max(1, self._BLOCK_STEPS // n)
        for start in range(0, count, block):
            rows = self.samples[start : min(count, start + block)]
            order = np.argsort(rows[:, :n], axis=1, kind="stable")  # each period's samples by time stamp
            span = slice(start * n, (start + rows.shape[0]) * n)
            for j, name in enumerate(("t", "theta", "q", "delta")):
                out[name][span] = np.take_along_axis(rows[:, j * n : (j + 1) * n], order, 1).ravel()
        out["delta_cmd"][: n * count].reshape(count, n)[:] = self.ctrl[:count, None]  # held over each period
        if self.trim_pitch:
            out["theta"][: n * count] -= self.trim_pitch
        if self.trim_plane:
            out["delta"][: n * count] -= self.trim_plane
        if self._final is not None:  # already measured from the trim
            for name, value in zip(RECORD_FIELDS, self._final):
                out[name][-1] = value
        return out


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
        self._disturbance_actuator = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, DISTURBANCE_ACTUATOR)
        # The pitch moment (N m) fed to the `disturbance` motor, one value per physics step of the
        # episode (None: none, the motor stays at 0); the task sets it and resets the index.
        self.disturbance: np.ndarray | None = None
        self.disturbance_step = 0  # physics steps since the episode's start (the sequences' index)
        # Waves through the flow (a vehicle free in surge and heave in a sea state): the episode flies in the frame
        # that moves with the water (auvmj.sim.disturbance.WaterFrame), opt.gravity = g - a(t) written every physics
        # step; None: the earth frame, the model's own gravity. Set by enter_water_frame, at every episode start.
        self.water = None
        self._acceleration: np.ndarray | None = None  # (steps, 3): the frame's, opt.gravity = g - it (m/s^2)
        self._gravity0 = m.opt.gravity.copy()  # the model's own gravity (m/s^2, world frame)
        slides = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) for name in ("surge", "heave")]
        self._slides = slides if min(slides) >= 0 else None
        self._sensor_adr = {
            name: int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)]) for name in SENSORS
        }
        self.recorder: Recorder | None = None
        self._command = 0.0  # the stern-plane command from the trim (rad) last sent: 0 at the trim
        # The trim keyframe's pitch and plane angles (rad): the loop measures pitch and plane from them and
        # commands the plane about its trim angle (both 0 for the paper's vehicle, which trims level; a
        # vehicle at speed trims nose up with the plane off zero).
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME)
        self.trim_pitch = float(m.key_qpos[key, self._qpos_pitch]) if key >= 0 else 0.0
        self.trim_plane = float(m.key_qpos[key, self._qpos_hinge]) if key >= 0 else 0.0
        # A vehicle free in surge and heave (REMUS 100) has a depth sensor (framepos of its centre of buoyancy
        # against a surface frame pointing down, m) and a body-velocity sensor (u, v, w up, m/s): the outer
        # loop of depth keeping and the log read them; the paper's hull on a hinge has neither.
        depth = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "depth")
        velocity = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "body_velocity")
        self._depth_adr = int(m.sensor_adr[depth]) + 2 if depth >= 0 else None
        self._velocity_adr = int(m.sensor_adr[velocity]) if velocity >= 0 else None
        self._velocity_site = int(m.sensor_objid[velocity]) if velocity >= 0 else None
        self.trim_depth = 0.0
        self.trim_x = 0.0  # the depth sensor's x (m along world x) at trim: the log's track starts there
        if self._depth_adr is not None and key >= 0:
            scratch = mujoco.MjData(m)
            mujoco.mj_resetDataKeyframe(m, scratch, key)
            mujoco.mj_forward(m, scratch)
            self.trim_depth = float(scratch.sensordata[self._depth_adr])
            self.trim_x = float(scratch.sensordata[self._depth_adr - 2])
        self._warning_counts = self.data.ptr.warning.number  # a live view; zeroed by every reset

    # Named accessors (SNAME: theta pitch, q pitch rate, delta_s stern-plane angle).
    def pitch(self) -> float:
        """Hull pitch theta (rad) from its trim, from the pitch sensor."""
        theta = float(self.data.sensordata[self._sensor_adr["pitch"]])
        return theta - self.trim_pitch if self.trim_pitch else theta

    def pitch_rate(self) -> float:
        """Hull pitch rate q (rad/s), from the rate sensor."""
        return float(self.data.sensordata[self._sensor_adr["pitch_rate"]])

    def stern_plane_angle(self) -> float:
        """Actual stern-plane deflection delta (rad) from its trim angle, from the hinge sensor."""
        delta = float(self.data.sensordata[self._sensor_adr["stern_plane_angle"]])
        return delta - self.trim_plane if self.trim_plane else delta

    @property
    def has_depth(self) -> bool:
        return self._depth_adr is not None

    def enter_water_frame(self, frame) -> None:
        """Fly this episode in the frame that moves with the water (``frame``: an
        :class:`auvmj.sim.disturbance.WaterFrame` of the episode), called after the reset to the initial state: the
        surge and heave velocities made relative to the water at t = 0 (the vehicle starts at its earth-frame
        velocity), opt.gravity = g - a over the first step (:meth:`step` writes it every step after); the model's
        own gravity again with ``frame`` None."""
        m, d = self.model.ptr, self.data.ptr
        self.water = frame
        if frame is None:
            self._acceleration = None
            m.opt.gravity[:] = self._gravity0
            return
        if self._slides is None:
            raise InputError("waves through the flow need a vehicle free in surge and heave (joints 'surge' and "
                             "'heave'); this one has neither")
        self._acceleration = frame.acceleration
        np.subtract(self._gravity0, frame.acceleration[0], out=m.opt.gravity)
        # the slides' world axes (x, z columns); their velocities that make the water's velocity at t = 0
        axes = np.array([m.jnt_axis[j][[0, 2]] for j in self._slides]).T
        v0 = np.linalg.solve(axes, frame.start_velocity[[0, 2]])
        for j, v in zip(self._slides, v0):
            d.qvel[m.jnt_dofadr[j]] -= v

    def _water_displacement(self, axis: int) -> float:
        """How far the water frame has moved along world ``axis`` (0 x, 2 z up) since t = 0 (m); 0 without one."""
        return 0.0 if self.water is None else float(self.water.displacement[self.disturbance_step, axis])

    def depth(self) -> float:
        """Depth of the centre of buoyancy from the trim depth (m, positive down), earth frame: in the water frame
        (waves through the flow) the model's depth plus the water's displacement since t = 0."""
        if self._depth_adr is None:
            raise InputError("this vehicle has no depth sensor: depth keeping needs a vehicle free in heave (remus100)")
        depth = float(self.data.sensordata[self._depth_adr]) - self.trim_depth
        return depth if self.water is None else depth - self._water_displacement(2)

    def speed(self) -> float:
        """Forward speed u through the water in the hull frame (m/s, the body velocity relative to the water: in the
        water frame, the model's own); nan for a vehicle without a body-velocity sensor."""
        return math.nan if self._velocity_adr is None else float(self.data.sensordata[self._velocity_adr])

    def angle_of_attack(self) -> float:
        """atan2(w, u) of the hull-frame velocity through the water (rad, positive with the flow from below); nan
        without it."""
        if self._velocity_adr is None:
            return math.nan
        v = self.data.sensordata
        return math.atan2(-float(v[self._velocity_adr + 2]), float(v[self._velocity_adr]))

    def motion(self) -> tuple[float, float, float, float]:
        """What the run log records of a vehicle free in surge and heave (REMUS 100), from its sensors:
        ``(x, depth, speed, alpha)``: the centre of buoyancy's distance along world x from its trim position
        (m) and its depth from the trim depth (m, positive down), both in the earth frame (in the water frame of
        waves through the flow, the model's plus the water's displacement), its speed through the water (m/s) and
        the angle of attack (rad, positive with the flow from below), both of the velocity relative to the water
        (the body velocity less ``opt.wind``, 0 unless the model sets one; in the water frame the body velocity is
        already relative to it), in the hull frame. Reads the state only; nan for the paper's hull on a hinge,
        which has none of it."""
        if self._depth_adr is None or self._velocity_adr is None:
            return math.nan, math.nan, math.nan, math.nan
        v, r, wind = self.data.sensordata, self.data.site_xmat[self._velocity_site], self.model.opt.wind
        i = self._velocity_adr
        # water velocity in the hull (site) frame: R^T wind, R row-major
        u = float(v[i]) - (r[0] * wind[0] + r[3] * wind[1] + r[6] * wind[2])
        sway = float(v[i + 1]) - (r[1] * wind[0] + r[4] * wind[1] + r[7] * wind[2])
        w_up = float(v[i + 2]) - (r[2] * wind[0] + r[5] * wind[1] + r[8] * wind[2])
        x = float(v[self._depth_adr - 2]) - self.trim_x
        if self.water is not None:
            x += self._water_displacement(0)
        return x, self.depth(), math.sqrt(u * u + sway * sway + w_up * w_up), math.atan2(-w_up, u)

    def stern_plane_command(self) -> float:
        """Commanded stern-plane deflection (rad) from its trim angle: the last command sent, exactly."""
        return self._command if self.trim_plane else float(self.data.ctrl[self._actuator])

    def command_stern_plane(self, u: float) -> None:
        """Write the command ``u`` (rad from the trim angle) to the stern-plane actuator."""
        self._command = u
        self.data.ctrl[self._actuator] = u + self.trim_plane if self.trim_plane else u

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
            # the command as the controller gave it (from the trim), not re-derived from the actuator's ctrl
            rec.ctrl[rec.count] = self._command if self.trim_plane else d.ctrl[self._actuator]
        # the state before the steps, for the message if MuJoCo resets it (formatted only then: a string
        # per step costs several mj_steps)
        t0, before = d.time, self._state()
        moments, accelerations = self.disturbance, self._acceleration
        if moments is None and accelerations is None:
            mujoco.mj_step2(m, d)
            if nstep > 1:
                mujoco.mj_step(m, d, nstep - 1)
            mujoco.mj_step1(m, d)
        else:  # the moment (disturbance motor) or the water frame's gravity g - a (opt.gravity, waves through the
            # flow) changes every physics step: one step at a time, the same split step
            first = self.disturbance_step
            for name, sequence in (("disturbance", moments), ("water frame", accelerations)):
                if sequence is not None and first + nstep > len(sequence):
                    raise PhysicsError(f"{name} sequence of {len(sequence)} physics steps ends before step "
                                       f"{first + nstep}")
            ctrl, index, gravity, g0 = d.ctrl, self._disturbance_actuator, m.opt.gravity, self._gravity0
            held = moments[first : first + nstep].tolist() if moments is not None else [None] * nstep
            # Gravity enters the bias forces, which mj_step1 computes for the step mj_step2 then integrates: step
            # i + 1's is written between the two (step 0's by enter_water_frame, before the reset's forward), so
            # every step integrates under its own g - a, and the moment under its own (mj_step2 reads ctrl).
            # (the last step's held on past the episode's end)
            following = accelerations[first + 1 : first + nstep + 1] if accelerations is not None else ()
            for k, moment in enumerate(held):
                if moment is not None:
                    ctrl[index] = moment
                mujoco.mj_step2(m, d)
                if k < len(following):
                    np.subtract(g0, following[k], out=gravity)
                mujoco.mj_step1(m, d)
            self.disturbance_step = first + nstep
        if rec is not None:
            rec.record(d.history)
        q, theta = d.qvel[self._qvel_pitch], d.qpos[self._qpos_pitch]
        if self._warning_counts.any():
            # A warning (BADQACC resets the state and its clock) means the state after it is not the run's.
            raise PhysicsError(
                f"simulation diverged in the {nstep} physics step(s) after t = {t0:.4f} s: {self._warning_text()}"
                f" (MuJoCo may have reset the state); before them {self.describe_state(before)}"
            )
        if not abs(q) <= DIVERGED_PITCH_RATE or not math.isfinite(theta):
            raise PhysicsError(f"simulation diverged at t = {d.time:.4f} s: {self.describe_state()}")

    def _warning_text(self) -> str:
        names = [name for name, w in mujoco.mjtWarning.__members__.items()
                 if int(w) < len(self._warning_counts) and self._warning_counts[int(w)]]
        return f"MuJoCo warning {', '.join(names)}"

    def _state(self) -> tuple[float, float, float, float]:
        d = self.data.ptr
        return d.qpos[self._qpos_pitch], d.qvel[self._qvel_pitch], d.qpos[self._qpos_hinge], d.ctrl[self._actuator]

    def describe_state(self, state: tuple[float, float, float, float] | None = None) -> str:
        """theta, q, delta and delta_cmd now, or of ``state`` (a ``_state()`` taken earlier)."""
        theta, q, delta, cmd = self._state() if state is None else state
        return f"theta = {theta:.6g} rad, q = {q:.6g} rad/s, delta = {delta:.6g} rad, delta_cmd = {cmd:.6g} rad"

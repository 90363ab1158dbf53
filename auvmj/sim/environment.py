"""Factories: the calibrated model as a dm_control ``Physics`` and a ``control.Environment``."""

from __future__ import annotations

import math

import mujoco
from dm_control.mujoco import wrapper
from dm_control.rl import control as dm_control_rl

from auvmj.calibration import MODES
from auvmj.errors import InputError
from auvmj.sim.physics import PitchPhysics, check_timestep, with_sensor_history
from auvmj.sim.task import PitchStep

# A real vehicle's autopilot runs at tens to a hundred hertz; 100 Hz is the common top of that range.
REALISTIC_CONTROL_RATE_HZ = 100.0


def default_control_rate_hz(mode: str, physics_timestep: float) -> float:
    """Ideal mode samples the controller at the physics rate, realistic mode at 100 Hz."""
    check_mode(mode)
    return 1.0 / physics_timestep if mode == "ideal" else REALISTIC_CONTROL_RATE_HZ


def check_mode(mode: str) -> str:
    if mode not in MODES:
        raise InputError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    return mode


def substeps(control_rate_hz: float, physics_timestep: float) -> int:
    """Physics steps per control step; the control period must be a whole number of them."""
    if not (isinstance(control_rate_hz, (int, float)) and math.isfinite(control_rate_hz) and control_rate_hz > 0):
        raise InputError(f"control rate must be a positive number of hertz, got {control_rate_hz!r}")
    ratio = 1.0 / (control_rate_hz * physics_timestep)
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-6 * max(1.0, ratio):
        raise InputError(
            f"control period 1/{control_rate_hz:g} Hz = {1.0 / control_rate_hz:g} s is not a whole number of "
            f"physics steps of {physics_timestep:g} s (highest rate {1.0 / physics_timestep:g} Hz)"
        )
    return int(n)


def make_physics(xml: str, *, record_substeps: int | None = None) -> PitchPhysics:
    """The model as a :class:`PitchPhysics`; with ``record_substeps``, ready for a :class:`Recorder`.

    A model whose timestep its stern-plane hinge cannot take is refused (:func:`check_timestep`)."""
    if record_substeps is None:
        physics = PitchPhysics.from_xml_string(xml)
    else:
        physics = PitchPhysics.from_model(wrapper.MjModel(with_sensor_history(xml, record_substeps)))
    check_timestep(physics.model.ptr)
    return physics


def make_environment(
    xml: str,
    *,
    amplitude_rad: float,
    duration_s: float,
    step_time_s: float = 0.0,
    control_rate_hz: float | None = None,
    mode: str = "ideal",
) -> dm_control_rl.Environment:
    """A ``control.Environment`` of the pitch-step task on the model ``xml``.

    The physics runs at the model's timestep; each environment step holds one stern-plane command
    for 1/control_rate_hz (zero-order hold). The episode ends at ``duration_s``.
    """
    dt = float(mujoco.MjModel.from_xml_string(xml).opt.timestep)
    rate = default_control_rate_hz(mode, dt) if control_rate_hz is None else control_rate_hz
    n = substeps(rate, dt)
    physics = make_physics(xml, record_substeps=n)
    task = PitchStep(amplitude_rad, step_time_s=step_time_s, duration_s=duration_s)
    return dm_control_rl.Environment(physics, task, time_limit=duration_s, n_sub_steps=n)

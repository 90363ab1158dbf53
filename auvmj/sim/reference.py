"""Pitch references theta_ref(t) (rad) of a scenario's ``[reference]``, evaluated on a time grid.

The controller receives the reference sampled on the control grid (t_k = k / control rate, held over
the period); the tracking metrics use it at the physics timestep. Kinds (angles in deg in the
scenario, rad here):

- ``step``: 0 before ``time_s``, ``amplitude_deg`` (or ``amplitude_rad``, exactly) from it on
  (``t >= time_s - 1e-12``, as the step task has always compared it, so a sample that lands on the step
  time by accumulation counts as after it);
- ``steps``: 0 before ``times_s[0]``, then ``values_deg[i]`` from ``times_s[i]`` on;
- ``ramp``: 0 before ``start_s``, then ``rate_deg_s (t - start_s)`` until it reaches ``hold_deg``, held;
- ``sine``: ``amplitude_deg sin(2 pi t / period_s)``;
- ``file``: linear interpolation between the CSV's samples, the first and last values held outside.

No MuJoCo here.
"""

from __future__ import annotations

import math

import numpy as np

from auvmj.scenario import ReferenceSpec

STEP_TOLERANCE_S = 1e-12


def evaluate(spec: ReferenceSpec, t) -> np.ndarray:
    """theta_ref at the times ``t`` (s), in rad; for a depth reference, the depth from trim in m."""
    t = np.asarray(t, dtype=float)
    if spec.is_depth:
        return _evaluate_depth(spec, t)
    kind = spec.kind
    if kind == "step" and spec.amplitude_rad is not None:  # a step given in rad: exactly its value
        return np.where(t >= spec.time_s - STEP_TOLERANCE_S, spec.amplitude_rad, 0.0)
    if kind == "step":
        deg = np.where(t >= spec.time_s - STEP_TOLERANCE_S, spec.amplitude_deg, 0.0)
    elif kind == "steps":
        times = np.asarray(spec.times_s)
        values = np.concatenate(([0.0], spec.values_deg))
        deg = values[np.searchsorted(times - STEP_TOLERANCE_S, t, side="right")]
    elif kind == "ramp":
        moved = spec.rate_deg_s * np.maximum(t - spec.start_s, 0.0)
        hold = spec.hold_deg
        deg = np.minimum(moved, hold) if spec.rate_deg_s > 0 else np.maximum(moved, hold)
    elif kind == "sine":
        deg = spec.amplitude_deg * np.sin(2.0 * math.pi * t / spec.period_s)
    elif kind == "file":
        deg = np.interp(t, spec.file_times_s, spec.file_values_deg)
    else:  # ReferenceSpec is validated; this is a programming error
        raise ValueError(f"unknown reference kind {kind!r}")
    return np.radians(np.asarray(deg, dtype=float))


def _evaluate_depth(spec: ReferenceSpec, t: np.ndarray) -> np.ndarray:
    kind = spec.kind
    if kind == "step":
        z = np.where(t >= spec.time_s - STEP_TOLERANCE_S, spec.amplitude_m, 0.0)
    elif kind == "steps":
        values = np.concatenate(([0.0], spec.values_m))
        z = values[np.searchsorted(np.asarray(spec.times_s) - STEP_TOLERANCE_S, t, side="right")]
    elif kind == "ramp":
        moved = spec.rate_m_s * np.maximum(t - spec.start_s, 0.0)
        z = np.minimum(moved, spec.hold_m) if spec.rate_m_s > 0 else np.maximum(moved, spec.hold_m)
    elif kind == "sine":
        z = spec.amplitude_m * np.sin(2.0 * math.pi * t / spec.period_s)
    elif kind == "file":
        z = np.interp(t, spec.file_times_s, spec.file_values_m)
    else:
        raise ValueError(f"unknown reference kind {kind!r}")
    return np.asarray(z, dtype=float)


def largest_value_rad(spec: ReferenceSpec, duration_s: float) -> float:
    """The largest |theta_ref| over [0, duration_s] (rad): what the stern plane must hold at most.

    Every kind here is piecewise linear or a sine, so its extremes are at its breakpoints, the ends
    of the window or the sine's crest."""
    kind = spec.kind
    if kind == "sine":
        crest = 0.25 * spec.period_s
        return math.radians(abs(spec.amplitude_deg)) if duration_s >= crest else float(
            abs(evaluate(spec, duration_s)))
    knots = {"step": [spec.time_s], "steps": list(spec.times_s or ()), "file": list(spec.file_times_s or ()),
             "ramp": [spec.start_s, spec.start_s + spec.hold_deg / spec.rate_deg_s] if kind == "ramp" else []}[kind]
    t = np.array([0.0, duration_s, *[x for x in knots if 0.0 <= x <= duration_s]])
    return float(np.max(np.abs(evaluate(spec, t))))

"""Cost of the run log per control step: ``python benchmarks/bench_log_write.py [--steps N] [--compare]``.

Times a whole log of N synthetic control steps (``log_step`` for each, then ``finish``) with
:class:`auvmj.runlog.RunLogWriter` and prints microseconds per control step, best of ``--repeat``.
``--compare`` also times the straightforward alternative it replaced: building the SDK's typed
``FrameTransforms`` and a JSON text at every step and logging both at once (zstd, the SDK default).
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from auvmj.runlog.format import STATE_FIELDS, LogGeometry
from auvmj.runlog.write import RunLogWriter

GEOMETRY = LogGeometry(
    hull_length=1.6, hull_diameter=0.19, hinge_x=-0.72, hinge_z=0.0,
    plane_chord=0.09, plane_span=0.3, plane_thickness=0.012,
)
METADATA = {"auvmj.run": {"controller": "bench", "amplitude_rad": "0.0174533", "step_time_s": "0.0"}}


def synthetic_rows(steps: int) -> list[tuple[float, ...]]:
    """(t, then every field of :data:`auvmj.runlog.STATE_FIELDS` in order) per 1 ms step, as Python floats:
    theta, theta_ref, q, delta_cmd, delta, error, then the measured pitch and rate (the true ones: no
    sensor model), no disturbance, and the motion of a hull advancing at 1 m/s (format 3)."""
    t = np.arange(steps) * 1e-3
    theta = 0.0174533 * (1.0 - np.exp(-t / 0.5) * np.cos(5.0 * t))
    q = np.gradient(theta, t)
    delta = -8.7 * theta + 0.01 * np.sin(40.0 * t)
    values = {"theta": theta, "theta_ref": np.full_like(t, 0.0174533), "q": q, "delta_cmd": delta, "delta": delta,
              "error": 0.0174533 - theta, "theta_measured": theta, "q_measured": q, "disturbance_Nm": np.zeros_like(t),
              "x_m": t.copy(), "depth_m": np.zeros_like(t), "speed_m_s": np.ones_like(t), "alpha": theta}
    return list(zip(t.tolist(), *(values[name].tolist() for name in STATE_FIELDS)))


def time_writer(rows, path: Path) -> tuple[float, float, int]:
    """(seconds in log_step calls, seconds in finish, file bytes)."""
    with RunLogWriter(path, geometry=GEOMETRY, metadata=METADATA, overwrite=True) as log:  # the last repeat's
        log_step = log.log_step
        start = time.perf_counter()
        for row in rows:
            log_step(*row)
        middle = time.perf_counter()
        log.finish({"bench": True})
        end = time.perf_counter()
    return middle - start, end - middle, path.stat().st_size


def time_per_step_sdk(rows, path: Path) -> float:
    """The replaced design: typed SDK messages and a JSON text built and logged at every step."""
    import foxglove
    from foxglove.channels import FrameTransformsChannel
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3

    template = "{" + ",".join(f'"{name}":%r' for name in STATE_FIELDS) + "}"
    context = foxglove.Context()
    writer = foxglove.open_mcap(path, allow_overwrite=True, context=context)
    tf = FrameTransformsChannel("/tf", context=context)
    state = foxglove.Channel("/auv/state", schema={"title": "s", "type": "object"}, context=context)
    hinge = Vector3(x=GEOMETRY.hinge_x, y=0.0, z=GEOMETRY.hinge_z)
    start = time.perf_counter()
    at_theta, at_delta = STATE_FIELDS.index("theta"), STATE_FIELDS.index("delta")
    for t_s, *fields in rows:
        theta, delta = fields[at_theta], fields[at_delta]
        ns = round(t_s * 1e9)
        stamp = Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)
        tf.log(
            FrameTransforms(transforms=[
                FrameTransform(timestamp=stamp, parent_frame_id="world", child_frame_id="hull",
                               rotation=Quaternion(x=0.0, y=math.sin(theta / 2), z=0.0, w=math.cos(theta / 2))),
                FrameTransform(timestamp=stamp, parent_frame_id="hull", child_frame_id="stern_plane",
                               translation=hinge,
                               rotation=Quaternion(x=0.0, y=math.sin(delta / 2), z=0.0, w=math.cos(delta / 2))),
            ]),
            log_time=ns,
        )
        state.log((template % tuple(fields)).encode(), log_time=ns)
    writer.close()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=30000, help="control steps per log (default 30000: 30 s at 1 kHz)")
    parser.add_argument("--repeat", type=int, default=5, help="runs; the best is reported (default 5)")
    parser.add_argument("--compare", action="store_true", help="also time the per-step SDK alternative")
    parser.add_argument("--quick", action="store_true", help="300 steps, one run, with --compare: checks that it runs")
    args = parser.parse_args()
    if args.quick:
        args.steps, args.repeat, args.compare = 300, 1, True
    rows = synthetic_rows(args.steps)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        best = min((time_writer(rows, path) for _ in range(args.repeat)), key=lambda r: r[0] + r[1])
        steps_s, finish_s, size = best
        us = 1e6 / args.steps
        print(f"RunLogWriter, {args.steps} control steps, best of {args.repeat}:")
        print(f"  log_step (buffer, blocks encoded and written): {steps_s * us:6.2f} us/step")
        print(f"  finish (last block, metrics, close, rename):  {finish_s * us:6.2f} us/step")
        print(f"  total:                                         {(steps_s + finish_s) * us:6.2f} us/step")
        print(f"  file: {size / 1e6:.2f} MB, {size / args.steps:.0f} bytes/step")
        if args.compare:
            naive = min(time_per_step_sdk(rows, Path(tmp) / "naive.mcap") for _ in range(args.repeat))
            print(f"per-step SDK messages (replaced design):         {naive * us:6.2f} us/step")


if __name__ == "__main__":
    main()

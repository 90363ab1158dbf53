"""Benchmark: one realistic-mode closed-loop episode against bare physics steps, measured in one run.

Three things, each the median of --repeats runs, on the same calibrated realistic-mode model:
  1. the closed-loop episode: dm_control environment, the I-1st compensator at its default 100 Hz,
     every physics step recorded for the metrics, metrics computed, no logging;
  2. the same episode writing its MCAP log;
  3. the same number of bare ``mujoco.mj_step`` calls on the same model with a constant command.
Environment construction is outside the timing (it is done once per runner, not per episode).
Targets: closed loop <= 2x the bare steps; logging adds <= 50 % to the episode.

    python benchmarks/bench_loop.py [--repeats 7] [--duration 10] [--quick]

``--quick``: one repeat of a 0.2 s episode, to check that it runs (its figures mean little).
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from pathlib import Path

import mujoco

from auvmj.sim.episode import EpisodeRunner
from auvmj.sim.setup import step_config
from auvmj.vehicle.calibration import build_model
from controllers import make


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--duration", type=float, default=10.0, help="episode length (s)")
    parser.add_argument("--controller", default="i_1st",
                        help="the controller (default i_1st; FILE.py:Class times a Python law's per-step cost)")
    parser.add_argument("--quick", action="store_true", help="one repeat of a 0.2 s episode")
    args = parser.parse_args()
    if args.quick:
        args.repeats, args.duration = 1, 0.2

    model = build_model(mode="realistic")
    config = step_config(make(args.controller), math.radians(1.0), duration_s=args.duration, mode="realistic")
    runner = EpisodeRunner(config, model=model)
    n_steps = int(round(args.duration / runner.physics_timestep_s))
    bare_model = mujoco.MjModel.from_xml_string(model.xml)
    bare_data = mujoco.MjData(bare_model)

    def bare() -> None:
        mujoco.mj_resetData(bare_model, bare_data)
        bare_data.ctrl[0] = 0.1
        for _ in range(n_steps // 10):  # the same batching the loop gets (10 physics steps per control step)
            mujoco.mj_step(bare_model, bare_data, 10)

    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "bench.mcap"
        runner.run()  # warm-up
        runner.run(log, overwrite=True)  # each timed run below writes the same log again
        bare()
        # interleave the three so that a noisy machine hits all of them alike
        loop_t, log_t, bare_t = [], [], []
        for _ in range(args.repeats):
            loop_t.append(median_time(runner.run, 1))
            log_t.append(median_time(lambda: runner.run(log, overwrite=True), 1))
            bare_t.append(median_time(bare, 1))
    loop_s, log_s, bare_s = (statistics.median(x) for x in (loop_t, log_t, bare_t))
    per = 1e6 / n_steps
    print(f"realistic mode, {args.duration:g} s episode: {n_steps} physics steps of {runner.physics_timestep_s:g} s, "
          f"{args.controller} at {runner.control_rate_hz:g} Hz; median of {args.repeats}")
    print(f"  bare mj_step                 {bare_s * 1e3:8.2f} ms  ({bare_s * per:5.2f} us/physics step)")
    print(f"  closed loop, no logging      {loop_s * 1e3:8.2f} ms  ({loop_s * per:5.2f} us/physics step)")
    print(f"  closed loop with MCAP log    {log_s * 1e3:8.2f} ms  ({log_s * per:5.2f} us/physics step)")
    ratio, overhead = loop_s / bare_s, log_s / loop_s - 1.0
    print(f"closed loop / bare = {ratio:.2f}x (target <= 2x: {'met' if ratio <= 2 else 'NOT met'})")
    print(f"logging overhead   = {100 * overhead:+.1f} % (target <= 50 %: {'met' if overhead <= 0.5 else 'NOT met'})")


if __name__ == "__main__":
    main()

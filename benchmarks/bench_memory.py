"""Benchmark: the memory of one long loop episode, per physics step, against the figure in episode.py.

Runs one ideal-mode episode (PD-I, 1 deg, the controller at the physics rate: one control step per
physics step, the recorder's worst case) of --duration seconds and measures:
  1. the peak of the Python heap over the whole run (tracemalloc; numpy reports its arrays to it):
     recording, decoding the sensor histories and computing the metrics, model building excluded;
  2. what the returned episode keeps (its signals);
  3. how much the process's peak resident set (ru_maxrss) grew over the (first, untraced) run.
Each is printed per physics step and extrapolated to the 5,000,000-step cap, beside
MEMORY_BYTES_PER_STEP, the figure the code's comment states.

    python benchmarks/bench_memory.py [--duration 60] [--mode ideal]
"""

from __future__ import annotations

import argparse
import math
import resource
import time
import tracemalloc

from auvmj.sim.episode import MAX_PHYSICS_STEPS, MEMORY_BYTES_PER_STEP, EpisodeRunner
from auvmj.sim.setup import step_config
from auvmj.vehicle.calibration import build_model
from controllers import make


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="episode length (s, default 60)")
    parser.add_argument("--mode", choices=("ideal", "realistic"), default="ideal")
    parser.add_argument("--quick", action="store_true", help="a 0.5 s episode: checks that it runs")
    args = parser.parse_args()
    if args.quick:
        args.duration = 0.5

    model = build_model(mode=args.mode)
    runner = EpisodeRunner(step_config(make("pd_i"), math.radians(1.0), duration_s=args.duration, mode=args.mode),
                           model=model)
    steps = runner.timing.physics_steps
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB
    start = time.perf_counter()
    runner.run()  # untraced: the time, and the growth of the peak resident set
    elapsed = time.perf_counter() - start
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - rss_before
    tracemalloc.start()  # traced (far slower): the heap's peak
    episode = runner.run()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    kept = sum(a.nbytes for a in episode.signals.values())

    def row(name: str, total: float) -> None:
        per = total / steps
        print(f"  {name:<34}{total / 2**20:9.1f} MiB {per:8.1f} B/step {per * MAX_PHYSICS_STEPS / 1e9:7.2f} GB at cap")

    print(f"{args.mode} mode, {args.duration:g} s = {steps:,} physics steps, {elapsed:.1f} s "
          f"({1e6 * elapsed / steps:.2f} us/step)")
    row("Python heap peak over the run", peak)
    row("kept by the episode (signals)", kept)
    row("growth of the process's peak RSS", rss)
    print(f"  episode.py states {MEMORY_BYTES_PER_STEP} B/step "
          f"({MEMORY_BYTES_PER_STEP * MAX_PHYSICS_STEPS / 1e9:.2f} GB at the cap); measured heap peak / stated = "
          f"{peak / steps / MEMORY_BYTES_PER_STEP:.2f}")


if __name__ == "__main__":
    main()

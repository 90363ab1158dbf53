"""Benchmark: the batched closed-loop engine against open-loop rollout and the dm_control loop, in one run.

Measured side by side (interleaved, median of --repeats), on the calibrated models, the five
controllers in turn across the batch, 1 deg steps:

  realistic_100hz     realistic mode, 100 Hz control (10 physics steps per rollout call), N = 256,
                      10 s episodes: run_batch (closed loop, recording, metrics) against ONE open-loop
                      mujoco.rollout call of the same model, steps, N and threads.      target <= 1.1x
  ideal_physics_rate  ideal mode, control at every physics step (one rollout call per step),
                      N = 2048: the same comparison; the per-call overhead is the part measured.
                                                                                        target <= 1.4x
  speedup_vs_loop     realistic mode: episodes per second per thread of run_batch on one thread
                      against the dm_control episode loop (EpisodeRunner.run).          target >= 3x
  thread_scaling      realistic mode: run_batch on 2 threads against 1.                 target >= 1.7x

Beside speedup_vs_loop, the bound on it: bare stepping, ``mujoco.mj_step(model, data, nstep)`` in C
on one thread with nothing recorded, of the model the engine steps (``bare_step_us``). No engine that
steps this model with MuJoCo can cost less per step, so loop / bare (``speedup_vs_loop_bound``) is
the largest speedup against the dm_control loop that any such engine could reach.

On several threads the engine splits the episodes into one part per thread, each run start to end on
its own thread (``SPLIT_ACROSS_THREADS``); the same figures are also measured with the earlier design,
rollout's own thread pool stepping every episode at every control period ("pool"), side by side.

Each closed-loop figure is also split into the time inside rollout calls and the rest (controllers,
recording, checks, metrics). The machine may be shared: ratios, not absolute times, carry over.

    python benchmarks/bench_batch.py [--repeats 3] [--quick] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from auvmj.sim import batch as batch_module
from auvmj.sim.batch import FULL_PHYSICS, default_threads, run_batch
from auvmj.sim.episode import EpisodeRunner
from auvmj.sim.setup import EpisodeConfig, step_config
from auvmj.vehicle.calibration import build_model
from controllers import CONTROLLER_IDS, make

TARGETS = {"realistic_100hz": 1.1, "ideal_physics_rate": 1.4, "speedup_vs_loop": 3.0, "thread_scaling": 1.7}


def configs(mode: str, n: int, duration: float) -> list[EpisodeConfig]:
    return [step_config(make(CONTROLLER_IDS[i % len(CONTROLLER_IDS)]), math.radians(1.0), duration_s=duration,
                          mode=mode) for i in range(n)]


class Timed:
    """run_batch, with the time inside rollout calls and inside the metrics counted apart."""

    def __init__(self) -> None:
        self.inside = self.metrics = 0.0
        step, metrics = batch_module._RolloutPhysics.step, batch_module.signal_metrics
        batch_step = batch_module._BatchPhysics.step

        def timed_step(physics) -> None:
            t0 = time.perf_counter()
            step(physics)
            self.inside += time.perf_counter() - t0

        def timed_batch_step(physics) -> None:
            t0 = time.perf_counter()
            batch_step(physics)
            self.inside += time.perf_counter() - t0

        def timed_metrics(*args, **kwargs):
            t0 = time.perf_counter()
            out = metrics(*args, **kwargs)
            self.metrics += time.perf_counter() - t0
            return out

        self.originals = (step, metrics, batch_step)
        self.patched = (timed_step, timed_metrics, timed_batch_step)

    def __call__(self, cfgs, model, threads: int, split: bool = True, physics: str = "rollout") -> dict[str, float]:
        """Wall and CPU seconds of one run_batch: total, inside rollout, metrics; ``loop`` = total - metrics.

        With the episodes split across threads, the time inside rollout and in the metrics is summed
        over the threads, so it is divided by their number (an average per thread)."""
        self.inside = self.metrics = 0.0
        engine = (batch_module.PHYSICS, batch_module.SPLIT_ACROSS_THREADS)
        batch_module._RolloutPhysics.step, batch_module.signal_metrics, batch_module._BatchPhysics.step = self.patched
        batch_module.SPLIT_ACROSS_THREADS, batch_module.PHYSICS = split, physics
        try:
            t0, c0 = time.perf_counter(), time.process_time()
            run_batch(cfgs, models=model, threads=threads, keep_signals=False)
            total, cpu = time.perf_counter() - t0, time.process_time() - c0
        finally:
            batch_module._RolloutPhysics.step, batch_module.signal_metrics, batch_module._BatchPhysics.step = \
                self.originals
            batch_module.PHYSICS, batch_module.SPLIT_ACROSS_THREADS = engine
        share = threads if split and threads > 1 and physics == "rollout" else 1
        inside, metrics = self.inside / share, self.metrics / share
        return {"total": total, "inside": inside, "metrics": metrics, "loop": total - metrics,
                "cpu_loop": cpu - self.metrics}


def open_loop(model, n: int, steps: int, threads: int) -> dict[str, float]:
    """One rollout call of ``steps`` steps for ``n`` episodes from trim under a constant command."""
    m = batch_module._compile(model)  # the model the engine steps (sensors and contacts off)
    datas = [mujoco.MjData(m) for _ in range(threads)]
    state0 = np.zeros((n, mujoco.mj_stateSize(m, FULL_PHYSICS)))
    control = np.full((n, steps, m.nu), 0.01)
    state = np.empty((n, steps, state0.shape[1]))
    with mj_rollout.Rollout(nthread=threads if threads > 1 else 0) as pool:
        t0, c0 = time.perf_counter(), time.process_time()
        pool.rollout([m] * n, datas, state0, control, skip_checks=True, nstep=steps, state=state, sensordata=None,
                     chunk_size=None)
        return {"total": time.perf_counter() - t0, "cpu": time.process_time() - c0}


def bare_stepping(model, steps: int) -> dict[str, float]:
    """``steps`` physics steps in one ``mj_step(nstep=steps)`` call, one episode, constant command: what
    stepping costs with no Python, recording or controller at all (the floor under any engine)."""
    m = batch_module._compile(model)  # the model the engine steps (sensors and contacts off)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.ctrl[0] = 0.01
    t0, c0 = time.perf_counter(), time.process_time()
    mujoco.mj_step(m, d, nstep=steps)
    return {"total": time.perf_counter() - t0, "cpu": time.process_time() - c0}


REMUS_LEAD = "examples/remus100_controllers.py:Lead"  # a pitch lead stable on REMUS 100's own linear model
BATCH_WITHIN = 1.03  # mujoco.batch.Batch replaces rollout if it costs at most this much of it (issue 21)


def remus_configs(n: int, duration: float) -> tuple[list[EpisodeConfig], object]:
    from pathlib import Path

    from auvmj.sim.setup import vehicle_model
    from controllers import resolve

    lead = resolve.make(str(Path(__file__).resolve().parents[1] / REMUS_LEAD), {})
    amplitudes = (1.0, -1.0, 2.0, 0.5)
    return ([step_config(lead, math.radians(amplitudes[i % 4]), duration_s=duration, mode="realistic")
             for i in range(n)], vehicle_model("remus100", None, "realistic"))


def same_trajectories(cfgs, model, threads: int) -> bool:
    """Every recorded signal and metric of the two backends equal, bit for bit (a saturating step included)."""
    import warnings

    from auvmj.sim.episode import SaturationWarning

    out = []
    for physics in ("rollout", "batch"):
        batch_module.PHYSICS = physics
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SaturationWarning)
                out.append(run_batch(cfgs, models=model, threads=threads))
        finally:
            batch_module.PHYSICS = "rollout"
    a, b = out
    return all(x.signals.keys() == y.signals.keys() and all(np.array_equal(x.signals[k], y.signals[k]) for k in x.signals)
               and x.metrics_dict() == y.metrics_dict() and x.saturated == y.saturated
               for x, y in zip(a.episodes, b.episodes))


def bare_remus(model, steps: int) -> dict[str, float]:
    """bare_stepping for REMUS 100: from its trim keyframe with its controls (the trim thrust held), the plane
    0.01 rad off its trim angle, the model as the engine compiles it."""
    m = batch_module._compile(model)
    d = mujoco.MjData(m)
    batch_module.reset_to_trim(m, d)
    d.ctrl[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "stern_plane")] += 0.01
    t0, c0 = time.perf_counter(), time.process_time()
    mujoco.mj_step(m, d, nstep=steps)
    return {"total": time.perf_counter() - t0, "cpu": time.process_time() - c0}


def physics_backends(repeats: int, quick: bool, threads: int) -> dict:
    """The engine's closed loop on mujoco.rollout (today) against the same closed loop on mujoco.batch.Batch,
    on the paper's realistic vehicle and on REMUS 100, 1 thread and ``threads``: interleaved (the order of the
    two alternates per repeat), median; the trajectories of the two compared bit for bit; and REMUS 100's
    closed loop against bare mj_step on it."""
    n, duration = (4, 0.2) if quick else (128, 5.0)
    paper = build_model(mode="realistic")
    remus_cfg, remus = remus_configs(n, duration)
    vehicles = {"paper": (configs("realistic", n, duration), paper), "remus100": (remus_cfg, remus)}
    counts = sorted({1, threads})
    timed = Timed()
    for cfgs, model in vehicles.values():  # warm-up
        timed(cfgs[:2], model, 1)
        timed(cfgs[:2], model, 1, physics="batch")
    rows: dict[tuple, list] = {}
    steps = round(duration / paper.timestep)
    for r in range(repeats):
        for name, (cfgs, model) in vehicles.items():
            for t in counts:
                for physics in (("rollout", "batch") if r % 2 == 0 else ("batch", "rollout")):
                    rows.setdefault((name, t, physics), []).append(timed(cfgs, model, t, physics=physics))
        rows.setdefault(("remus100", "bare"), []).append(min((bare_remus(remus, steps) for _ in range(3)),
                                                             key=lambda x: x["total"]))
    us = 1e6 / (n * steps)
    import os

    figures: dict = {"n": n, "duration_s": duration, "repeats": repeats, "within": BATCH_WITHIN,
                     "load_average_1min": os.getloadavg()[0]}  # at the end: how shared the machine was
    for name, (cfgs, model) in vehicles.items():
        check = cfgs[:2] + [step_config(cfgs[0].controller, math.radians(6.0), duration_s=duration,  # saturates
                                        mode="realistic")]
        for t in counts:
            rollout_us = statistics.median(x["loop"] for x in rows[(name, t, "rollout")]) * us
            batch_us = statistics.median(x["loop"] for x in rows[(name, t, "batch")]) * us
            cpu = (statistics.median(x["cpu_loop"] for x in rows[(name, t, "batch")])
                   / statistics.median(x["cpu_loop"] for x in rows[(name, t, "rollout")]))
            figures[f"{name}_{t}_thread{'s' if t > 1 else ''}"] = {
                "rollout_us_per_step": rollout_us, "batch_us_per_step": batch_us, "batch_over_rollout": batch_us / rollout_us,
                "cpu_batch_over_rollout": cpu, "bit_for_bit": same_trajectories(check, model, t)}
    cases = [v for v in figures.values() if isinstance(v, dict)]
    slower = [k for k, v in figures.items() if isinstance(v, dict) and v["batch_over_rollout"] > BATCH_WITHIN]
    unequal = [k for k, v in figures.items() if isinstance(v, dict) and not v["bit_for_bit"]]
    figures["measured_choice"] = "batch" if cases and not slower and not unequal else "rollout"
    figures["why"] = ("within {:.0%} or faster everywhere, trajectories bit for bit".format(BATCH_WITHIN - 1)
                      if figures["measured_choice"] == "batch" else
                      "; ".join(([f"slower than {BATCH_WITHIN:g}x rollout on {', '.join(slower)}"] if slower else [])
                                + ([f"trajectories differ on {', '.join(unequal)}"] if unequal else [])))
    figures["engine_uses"] = batch_module.PHYSICS
    bare_us = statistics.median(x["total"] for x in rows[("remus100", "bare")]) * 1e6 / steps
    one = figures["remus100_1_thread"][f"{batch_module.PHYSICS}_us_per_step"]
    figures["remus100_vs_bare"] = {"closed_loop_us_per_step": one, "bare_mj_step_us": bare_us, "ratio": one / bare_us,
                                   "target": 1.1}
    return figures


def print_backends(f: dict) -> None:
    print(f"physics backends, the engine's closed loop (metrics apart), N = {f['n']}, {f['duration_s']:g} s episodes, "
          f"median of {f['repeats']} interleaved, us per physics step per episode (load average "
          f"{f['load_average_1min']:.1f} at the end):")
    for key, v in f.items():
        if isinstance(v, dict) and "batch_over_rollout" in v:
            print(f"  {key:<20} mujoco.rollout {v['rollout_us_per_step']:.3f}, mujoco.batch.Batch {v['batch_us_per_step']:.3f}:"
                  f" {v['batch_over_rollout']:.3f}x (CPU {v['cpu_batch_over_rollout']:.3f}x), "
                  f"{'bit for bit' if v['bit_for_bit'] else 'NOT bit for bit'}")
    print(f"  measured choice: {f['measured_choice']} ({f['why']}); the engine uses {f['engine_uses']}"
          + ("" if f["measured_choice"] == f["engine_uses"] else " (this run disagrees with the committed choice)"))
    r = f["remus100_vs_bare"]
    print(f"REMUS 100, closed loop on one thread {r['closed_loop_us_per_step']:.3f} us per physics step against bare "
          f"mj_step(nstep) on it {r['bare_mj_step_us']:.3f}: {r['ratio']:.2f}x (target <= {r['target']}x: "
          f"{'met' if r['ratio'] <= r['target'] else 'NOT met'})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="tiny batches and episodes, one repeat: checks that it "
                        "runs (its figures mean little)")
    parser.add_argument("--threads", type=int, default=None, help="default: the machine's cores (at least 2 "
                        "are used for the scaling figure)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--backends", action="store_true", help="only the physics backends (mujoco.rollout against "
                        "mujoco.batch.Batch) and REMUS 100 against bare mj_step")
    args = parser.parse_args()
    threads = args.threads or default_threads()
    q = args.quick
    if q:
        args.repeats = 1
    if args.backends:
        f = physics_backends(args.repeats, q, max(2, threads))
        print(json.dumps(f, indent=2)) if args.json else print_backends(f)
        return
    real_n, real_dur = (8, 0.2) if q else (256, 10.0)
    ideal_n, ideal_dur = (8, 0.1) if q else (2048, 2.0)
    loop_dur = real_dur
    realistic, ideal = build_model(mode="realistic"), build_model(mode="ideal")
    dt = realistic.timestep
    real_cfg, ideal_cfg = configs("realistic", real_n, real_dur), configs("ideal", ideal_n, ideal_dur)
    runner = EpisodeRunner(configs("realistic", 1, loop_dur)[0], model=realistic)
    timed = Timed()
    timed(real_cfg[:8], realistic, 1)  # warm-up
    runner.run()

    rows: dict[str, list] = {k: [] for k in ("real", "real_pool", "real_open", "real_1", "real_open_1", "ideal",
                                             "ideal_pool", "ideal_open", "loop", "bare")}
    for _ in range(args.repeats):  # interleaved, so that a noisy machine hits all of them alike
        rows["real"].append(timed(real_cfg, realistic, threads))
        rows["real_pool"].append(timed(real_cfg, realistic, threads, split=False))
        rows["real_open"].append(open_loop(realistic, real_n, int(round(real_dur / dt)), threads))
        rows["real_1"].append(timed(real_cfg, realistic, 1))
        rows["real_open_1"].append(open_loop(realistic, real_n, int(round(real_dur / dt)), 1))
        rows["ideal"].append(timed(ideal_cfg, ideal, threads))
        rows["ideal_pool"].append(timed(ideal_cfg, ideal, threads, split=False))
        rows["ideal_open"].append(open_loop(ideal, ideal_n, int(round(ideal_dur / dt)), threads))
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(3):
            runner.run()
        rows["loop"].append({"total": (time.perf_counter() - t0) / 3, "cpu": (time.process_time() - c0) / 3})
        rows["bare"].append(min((bare_stepping(realistic, round(loop_dur / dt)) for _ in range(3)),
                                key=lambda r: r["total"]))

    def med(key: str, part: str | None = None) -> float:
        return statistics.median(r if part is None else r[part] for r in rows[key])

    real_steps, ideal_steps = real_n * round(real_dur / dt), ideal_n * round(ideal_dur / dt)

    def figures(closed: str, opened: str, steps: int, n: int, duration: float) -> dict:
        us = 1e6 / steps
        return {
            "n": n, "duration_s": duration,
            "us_per_step_closed_loop": med(closed, "loop") * us,
            "us_per_step_inside_rollout": med(closed, "inside") * us,
            "us_per_step_metrics": med(closed, "metrics") * us,
            "us_per_step_open_loop": med(opened, "total") * us,
            "ratio_to_rollout": med(closed, "loop") / med(opened, "total"),
            "ratio_to_rollout_with_metrics": med(closed, "total") / med(opened, "total"),
            "cpu_ratio_to_rollout": med(closed, "cpu_loop") / med(opened, "cpu"),
        }

    loop_us = 1e6 * med("loop", "total") / round(loop_dur / dt)
    loop_cpu_us = 1e6 * med("loop", "cpu") / round(loop_dur / dt)
    bare_us = 1e6 * med("bare", "total") / round(loop_dur / dt)
    one = figures("real_1", "real_open_1", real_steps, real_n, real_dur)
    result = {
        "threads": threads,
        "realistic_100hz": figures("real", "real_open", real_steps, real_n, real_dur),
        "realistic_100hz_1_thread": one,
        "ideal_physics_rate": figures("ideal", "ideal_open", ideal_steps, ideal_n, ideal_dur),
        "pool": {  # the earlier design (rollout's thread pool, all episodes per call), same runs
            "realistic_100hz": figures("real_pool", "real_open", real_steps, real_n, real_dur),
            "ideal_physics_rate": figures("ideal_pool", "ideal_open", ideal_steps, ideal_n, ideal_dur),
            "thread_scaling": med("real_1", "loop") / med("real_pool", "loop"),
        },
        "loop_us_per_step": loop_us,
        # episodes per second per thread, metrics included on both sides (the loop computes them too)
        "speedup_vs_loop": loop_us / (one["us_per_step_closed_loop"] + one["us_per_step_metrics"]),
        # the same in CPU seconds (metrics included on both sides), less sensitive to a shared machine
        "cpu_speedup_vs_loop": loop_cpu_us * real_steps
        / (1e6 * (med("real_1", "cpu_loop") + med("real_1", "metrics"))),
        "thread_scaling": med("real_1", "loop") / med("real", "loop"),
        # the floor: bare mj_step(nstep) in C, one thread, nothing recorded; and the speedup it allows
        "bare_step_us": bare_us,
        "speedup_vs_loop_bound": loop_us / bare_us,
        "repeats": args.repeats,
        "physics_backends": physics_backends(args.repeats, q, max(2, threads)),
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"median of {args.repeats}, {threads} threads, us per physics step per episode "
          "(closed loop = run_batch without the metrics, which are listed apart)")
    for key, label in (("realistic_100hz", "realistic, 100 Hz"), ("pool.realistic_100hz", "  same, pool"),
                       ("realistic_100hz_1_thread", "  same, 1 thread"), ("ideal_physics_rate", "ideal, 1 kHz"),
                       ("pool.ideal_physics_rate", "  same, pool")):
        f = result["pool"][key[5:]] if key.startswith("pool.") else result[key]
        print(f"{label:<18} N = {f['n']:>4}, {f['duration_s']:g} s: closed loop {f['us_per_step_closed_loop']:.3f} "
              f"(inside rollout {f['us_per_step_inside_rollout']:.3f}; metrics {f['us_per_step_metrics']:.3f}), "
              f"open-loop rollout {f['us_per_step_open_loop']:.3f}: {f['ratio_to_rollout']:.2f}x "
              f"({f['ratio_to_rollout_with_metrics']:.2f}x with metrics, CPU time {f['cpu_ratio_to_rollout']:.2f}x)")
    print(f"dm_control loop, realistic, one episode: {loop_us:.3f} us per physics step; speedup in CPU time "
          f"{result['cpu_speedup_vs_loop']:.2f}x")
    print(f"bare stepping, mj_step(nstep) in C, one thread, nothing recorded: {bare_us:.3f} us per physics step; "
          f"the dm_control loop costs {result['speedup_vs_loop_bound']:.2f}x that, the most any engine stepping "
          f"this model could gain on it")
    print(f"thread scaling with the pool instead: {result['pool']['thread_scaling']:.2f}x")
    r, i = result["realistic_100hz"], result["ideal_physics_rate"]
    headline = {"realistic_100hz": r["ratio_to_rollout"], "ideal_physics_rate": i["ratio_to_rollout"],
               "speedup_vs_loop": result["speedup_vs_loop"], "thread_scaling": result["thread_scaling"]}
    for key, value in headline.items():
        target = TARGETS[key]
        upper = key in ("realistic_100hz", "ideal_physics_rate")
        met = value <= target if upper else value >= target
        print(f"  {key:<20} {value:6.2f}x  (target {'<=' if upper else '>='} {target}x: {'met' if met else 'NOT met'})")
    print_backends(result["physics_backends"])


if __name__ == "__main__":
    main()

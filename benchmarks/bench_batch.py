"""Benchmark: the batched closed-loop engine against open-loop stepping and the dm_control loop, in one run.

Measured side by side (interleaved, median of --repeats), on the calibrated models, the five
controllers in turn across the batch, 1 deg steps; the engine's physics is ``mujoco.batch.Batch``:

  realistic_100hz     realistic mode, 100 Hz control (10 physics steps per batch call), N = 256,
                      10 s episodes: run_batch (closed loop, recording, checks; metrics apart) against
                      ONE open-loop Batch.rollout call of the same model, steps, N and threads, which
                      records every step's state as the engine does.                    target <= 1.1x
  ideal_physics_rate  ideal mode, control at every physics step (one batch call per step), N = 2048:
                      the same comparison; the per-call overhead is the part measured.  target <= 1.4x
  speedup_vs_loop     realistic mode: episodes per second per thread of run_batch on one thread
                      against the dm_control episode loop (EpisodeRunner.run).          target >= 3x
  thread_scaling      realistic mode: run_batch on 2 threads against 1 (the batch's own pool).
                                                                                        target >= 1.7x
  remus100_vs_bare    REMUS 100 (issue 17), one thread: the engine's closed loop once running (a pitch
                      lead, metrics and the batch's start-up apart) against bare ``mj_step(m, d, nstep)``
                      of the same N episodes, each in one C call from its trim; the gap split into its
                      parts (below).                                                    target <= 1.1x

Beside speedup_vs_loop, the bound on it: bare stepping, ``mujoco.mj_step(model, data, nstep)`` in C
on one thread with nothing recorded, of the model the engine steps (``bare_step_us``). No engine that
steps this model with MuJoCo can cost less per step, so loop / bare (``speedup_vs_loop_bound``) is
the largest speedup against the dm_control loop that any such engine could reach.

Why ``mujoco.batch.Batch``: it replaced the engine's own ``mujoco.rollout`` backend (the state carried
by the engine from call to call, the episodes split across Python threads by hand), measured 3-15 %
faster with the same trajectories bit for bit (docs/batched-engine.md); that backend is gone. What is
left to compare is the two libraries open loop (``libraries``): one Batch.rollout call against one
mujoco.rollout call of the same N episodes, steps and threads, each recording every step's state.

REMUS 100's gap, each figure per physics step per episode on one thread, as a ratio to bare mj_step,
each the median of ratios taken within one repeat (the machine's speed drifts between repeats):
``batch_open_loop`` one Batch.rollout call for the whole episode (the library's own cost), ``per_period``
one call per control period (10 steps) without recording, ``per_period_recorded`` the same recording
each step's full state (what the engine asks for), ``closed_loop`` the engine, and the same once running:
the batch's start-up (compiling the model, discretising the controllers, the checks, the reset), measured
as a batch of one control period, taken out. The steps between them are the per-call cost, the recording,
the engine's Python per control period (controllers, observations, checks) and its start-up.

The machine may be shared: ratios, not absolute times, carry over.

    python benchmarks/bench_batch.py [--repeats 3] [--quick] [--json] [--remus]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import batch as mj_batch
from mujoco import rollout as mj_rollout

from auvmj.sim import batch as batch_module
from auvmj.sim.batch import CONTROL_SPEC, FULL_PHYSICS, default_threads, run_batch
from auvmj.sim.episode import EpisodeRunner
from auvmj.sim.setup import EpisodeConfig, step_config
from auvmj.vehicle.calibration import build_model
from controllers import CONTROLLER_IDS, make

TARGETS = {"realistic_100hz": 1.1, "ideal_physics_rate": 1.4, "speedup_vs_loop": 3.0, "thread_scaling": 1.7,
           "remus100_vs_bare": 1.1}
REMUS_LEAD = "examples/remus100_controllers.py:Lead"  # a pitch lead stable on REMUS 100's own linear model


def configs(mode: str, n: int, duration: float) -> list[EpisodeConfig]:
    return [step_config(make(CONTROLLER_IDS[i % len(CONTROLLER_IDS)]), math.radians(1.0), duration_s=duration,
                        mode=mode) for i in range(n)]


def remus_configs(n: int, duration: float) -> tuple[list[EpisodeConfig], object]:
    from auvmj.sim.setup import vehicle_model
    from controllers import resolve

    lead = resolve.make(str(Path(__file__).resolve().parents[1] / REMUS_LEAD), {})
    amplitudes = (1.0, -1.0, 2.0, 0.5)
    return ([step_config(lead, math.radians(amplitudes[i % 4]), duration_s=duration, mode="realistic")
             for i in range(n)], vehicle_model("remus100", None, "realistic"))


class Timed:
    """run_batch, with the time inside the physics calls and inside the metrics counted apart."""

    def __init__(self) -> None:
        self.inside = self.metrics = 0.0
        step, metrics = batch_module._BatchPhysics.step, batch_module.signal_metrics

        def timed_step(physics) -> None:
            t0 = time.perf_counter()
            step(physics)
            self.inside += time.perf_counter() - t0

        def timed_metrics(*args, **kwargs):
            t0 = time.perf_counter()
            out = metrics(*args, **kwargs)
            self.metrics += time.perf_counter() - t0
            return out

        self.originals = (step, metrics)
        self.patched = (timed_step, timed_metrics)

    def __call__(self, cfgs, model, threads: int) -> dict[str, float]:
        """Wall and CPU seconds of one run_batch: total, inside the physics, metrics; ``loop`` = total - metrics."""
        self.inside = self.metrics = 0.0
        batch_module._BatchPhysics.step, batch_module.signal_metrics = self.patched
        try:
            t0, c0 = time.perf_counter(), time.process_time()
            run_batch(cfgs, models=model, threads=threads, keep_signals=False)
            total, cpu = time.perf_counter() - t0, time.process_time() - c0
        finally:
            batch_module._BatchPhysics.step, batch_module.signal_metrics = self.originals
        return {"total": total, "inside": self.inside, "metrics": self.metrics, "loop": total - self.metrics,
                "cpu_loop": cpu - self.metrics}


def _trim_batch(m: mujoco.MjModel, n: int, threads: int) -> mj_batch.Batch:
    """n simulations of ``m`` at its trim keyframe (its controls held), as the engine starts them."""
    b = mj_batch.Batch(m, nsim=n, nthread=threads)
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, batch_module.TRIM_KEYFRAME)
    b.reset(keyframe=np.full(n, max(key, 0)), stage=int(mujoco.mjtStage.mjSTAGE_NONE))
    return b


def _held(trim_ctrl: np.ndarray, n: int, steps: int) -> np.ndarray:
    """The trim controls (nu,), the stern plane 0.01 rad off its trim, held for ``steps`` steps: (n, steps, nu)."""
    ctrl = np.array(trim_ctrl, dtype=float)
    ctrl[0] += 0.01
    return np.ascontiguousarray(np.broadcast_to(ctrl, (n, steps, ctrl.size)))


def open_loop(model, n: int, steps: int, threads: int, per_call: int | None = None, record: bool = True) -> float:
    """Wall seconds of ``n`` episodes of ``steps`` open-loop steps on ``mujoco.batch.Batch``: in one call
    (``per_call`` None) or in calls of ``per_call`` steps, recording every step's full state or nothing."""
    m = batch_module._compile(model)  # the model the engine steps (sensors and contacts off)
    per = steps if per_call is None else per_call
    b = _trim_batch(m, n, threads)
    control = _held(b.bind("ctrl")[0], n, per)
    out = {FULL_PHYSICS: np.empty((n, per, mujoco.mj_stateSize(m, FULL_PHYSICS)))} if record else None
    items = (FULL_PHYSICS,) if record else ()
    t0 = time.perf_counter()
    for _ in range(steps // per):
        b.rollout(per, control, control_spec=CONTROL_SPEC, record=items, out=out)
    return time.perf_counter() - t0


def open_loop_rollout(model, n: int, steps: int, threads: int) -> float:
    """The same as ``open_loop(model, n, steps, threads)`` on ``mujoco.rollout``: one call from the trim."""
    m = batch_module._compile(model)
    d = mujoco.MjData(m)
    batch_module.reset_to_trim(m, d)
    control = _held(d.ctrl, n, steps)
    state0 = np.empty(mujoco.mj_stateSize(m, FULL_PHYSICS))
    mujoco.mj_getState(m, d, state0, FULL_PHYSICS)
    state0 = np.ascontiguousarray(np.repeat(state0[None], n, axis=0))
    state = np.empty((n, steps, state0.shape[1]))
    datas = [mujoco.MjData(m) for _ in range(threads)]
    with mj_rollout.Rollout(nthread=threads if threads > 1 else 0) as pool:
        t0 = time.perf_counter()
        pool.rollout([m] * n, datas, state0, control, control_spec=CONTROL_SPEC, skip_checks=True, nstep=steps,
                     state=state, sensordata=None, chunk_size=None)
        return time.perf_counter() - t0


def bare_stepping(model, n: int, steps: int) -> float:
    """Wall seconds of ``n`` episodes, each ``steps`` physics steps in one ``mj_step(nstep=steps)`` call from
    its trim (one MjData each, the plane 0.01 rad off trim): stepping with no Python, recording or controller
    at all, the floor under any engine."""
    m = batch_module._compile(model)  # the model the engine steps (sensors and contacts off)
    datas = [mujoco.MjData(m) for _ in range(n)]
    for d in datas:
        batch_module.reset_to_trim(m, d)
        d.ctrl[0] += 0.01
    t0 = time.perf_counter()
    for d in datas:
        mujoco.mj_step(m, d, nstep=steps)
    return time.perf_counter() - t0


def remus_gap(repeats: int, quick: bool) -> dict:
    """REMUS 100's closed loop on one thread against bare mj_step, and the parts of the gap (module docstring)."""
    n, duration = (4, 0.2) if quick else (128, 1.0)  # short cases, many rounds: the machine's drift is slow
    cfgs, model = remus_configs(n, duration)
    steps = round(duration / model.timestep)
    per = round(0.01 / model.timestep)  # the realistic mode's 100 Hz control period
    first, _ = remus_configs(n, per * model.timestep)  # one control period: the batch's start-up and one call
    timed = Timed()
    timed(cfgs[:2], model, 1)  # warm-up
    cases = {
        "bare": lambda: bare_stepping(model, n, steps),
        "batch_open_loop": lambda: open_loop(model, n, steps, 1, record=False),
        "per_period": lambda: open_loop(model, n, steps, 1, per_call=per, record=False),
        "per_period_recorded": lambda: open_loop(model, n, steps, 1, per_call=per),
        "closed_loop": lambda: timed(cfgs, model, 1)["loop"],
        "start_up": lambda: timed(first, model, 1)["loop"],
    }
    times: dict[str, list[float]] = {k: [] for k in cases}
    for r in range(1 if quick else max(repeats, 15)):  # at least 15: the ratios are paired within a round
        order = list(cases) if r % 2 == 0 else list(cases)[::-1]
        for k in order:
            times[k].append(cases[k]())
    us = 1e6 / (n * steps)
    out = {"n": n, "duration_s": duration, "steps_per_call": per, "repeats": len(times["bare"]),
           "target": TARGETS["remus100_vs_bare"]}
    for k, v in times.items():
        out[k] = {"us_per_step": statistics.median(v) * us, "fastest_us_per_step": min(v) * us,
                  "ratio_to_bare": statistics.median(a / b for a, b in zip(v, times["bare"])),
                  # noise on a shared machine only ever adds time: the fastest rounds' ratio is the other estimate
                  "fastest_ratio_to_bare": min(v) / min(times["bare"])}
    # the closed loop per step once it runs: its start-up (compiling the model, discretising the controllers,
    # the checks, the batch's reset; measured as a batch of one control period) taken out
    steady = [(c - f) / (steps - per) * steps for c, f in zip(times["closed_loop"], times["start_up"])]
    out["start_up_ms"] = statistics.median(times["start_up"]) * 1e3
    out["closed_loop_running"] = {
        "us_per_step": statistics.median(steady) * us, "fastest_us_per_step": min(steady) * us,
        "ratio_to_bare": statistics.median(a / b for a, b in zip(steady, times["bare"])),
        "fastest_ratio_to_bare": min(steady) / min(times["bare"])}
    del out["start_up"]
    out["ratio"] = out["closed_loop_running"]["ratio_to_bare"]
    out["ratio_with_start_up"] = out["closed_loop"]["ratio_to_bare"]
    return out


def libraries(repeats: int, quick: bool, threads: int) -> dict:
    """One open-loop Batch.rollout call against one mujoco.rollout call, the same episodes, steps and threads."""
    n, duration = (4, 0.2) if quick else (128, 2.0)
    paper = build_model(mode="realistic")
    _, remus = remus_configs(1, duration)
    out = {"n": n, "duration_s": duration}
    for name, model in (("paper", paper), ("remus100", remus)):
        steps = round(duration / model.timestep)
        for t in sorted({1, threads}):
            rows = {"batch": [], "rollout": []}
            for r in range(repeats):
                for k in (("batch", "rollout") if r % 2 == 0 else ("rollout", "batch")):
                    run = open_loop if k == "batch" else open_loop_rollout
                    rows[k].append(run(model, n, steps, t))
            out[f"{name}_{t}_thread{'s' if t > 1 else ''}"] = {
                "batch_us_per_step": statistics.median(rows["batch"]) * 1e6 / (n * steps),
                "rollout_us_per_step": statistics.median(rows["rollout"]) * 1e6 / (n * steps),
                "batch_over_rollout": statistics.median(a / b for a, b in zip(rows["batch"], rows["rollout"]))}
    return out


def print_remus(r: dict) -> None:
    print(f"REMUS 100, one thread, N = {r['n']}, {r['duration_s']:g} s episodes, {r['repeats']} interleaved rounds, us "
          "per physics step per episode: the median and the ratio to bare paired within each round; the fastest "
          "round and the ratio of the fastest:")
    labels = {"bare": "bare mj_step(nstep), one call per episode", "batch_open_loop": "Batch.rollout, one call",
              "per_period": f"Batch.rollout, a call per {r['steps_per_call']} steps",
              "per_period_recorded": "  the same, recording each step's state",
              "closed_loop": "the engine's closed loop (metrics apart)",
              "closed_loop_running": "  the same once running (start-up apart)"}
    print(f"  {'':<44} {'median':>7}  {'paired':>6}  {'fastest':>7}  {'ratio':>6}")
    for key, label in labels.items():
        v = r[key]
        print(f"  {label:<44} {v['us_per_step']:7.3f}  {v['ratio_to_bare']:5.3f}x  {v['fastest_us_per_step']:7.3f}  "
              f"{v['fastest_ratio_to_bare']:5.3f}x")
    fastest = r["closed_loop_running"]["fastest_ratio_to_bare"]
    print(f"  start-up of the batch (compile, discretise, checks, reset; one control period's batch): "
          f"{r['start_up_ms']:.1f} ms, {r['ratio_with_start_up'] / r['ratio'] - 1:.1%} of these {r['duration_s']:g} s "
          "episodes")
    print(f"  closed loop once running / bare mj_step: {r['ratio']:.2f}x, paired median (fastest rounds "
          f"{fastest:.2f}x; "
          f"target <= {r['target']}x: {'met' if r['ratio'] <= r['target'] else 'NOT met'})")


WHY_BATCH = ("the engine's physics is mujoco.batch.Batch: it replaced the engine's own mujoco.rollout backend (state "
             "carried by the engine, episodes split across Python threads), which it was faster than in closed loop, "
             "measured side by side with the same trajectories bit for bit before that backend was removed (the "
             "figures: docs/batched-engine.md)")


def print_libraries(f: dict) -> None:
    print(WHY_BATCH)
    print(f"open loop, one call, N = {f['n']}, {f['duration_s']:g} s, recording every step's state: "
          "mujoco.batch.Batch (the engine's physics) against mujoco.rollout, us per physics step per episode:")
    for key, v in f.items():
        if isinstance(v, dict):
            print(f"  {key:<20} Batch {v['batch_us_per_step']:.3f}, rollout {v['rollout_us_per_step']:.3f}: "
                  f"{v['batch_over_rollout']:.3f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="tiny batches and episodes, one repeat: checks that it "
                        "runs (its figures mean little)")
    parser.add_argument("--threads", type=int, default=None, help="default: the machine's cores (at least 2 "
                        "are used for the scaling figure)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--remus", action="store_true", help="only REMUS 100's closed loop against bare mj_step "
                        "and the parts of the gap")
    args = parser.parse_args()
    threads = args.threads or default_threads()
    q = args.quick
    if q:
        args.repeats = 1
    if args.remus:
        f = remus_gap(args.repeats, q)
        print(json.dumps(f, indent=2)) if args.json else print_remus(f)
        return
    real_n, real_dur = (8, 0.2) if q else (256, 10.0)
    ideal_n, ideal_dur = (8, 0.1) if q else (2048, 2.0)
    loop_dur = real_dur
    realistic, ideal = build_model(mode="realistic"), build_model(mode="ideal")
    dt = realistic.timestep
    real_steps, ideal_steps = round(real_dur / dt), round(ideal_dur / dt)
    real_cfg, ideal_cfg = configs("realistic", real_n, real_dur), configs("ideal", ideal_n, ideal_dur)
    runner = EpisodeRunner(configs("realistic", 1, loop_dur)[0], model=realistic)
    timed = Timed()
    timed(real_cfg[:8], realistic, 1)  # warm-up
    runner.run()
    two = max(2, threads)

    rows: dict[str, list] = {k: [] for k in ("real", "real_open", "real_rollout", "real_1", "real_open_1",
                                             "real_rollout_1", "ideal", "ideal_open", "ideal_rollout", "loop", "bare")}
    for _ in range(args.repeats):  # interleaved, so that a noisy machine hits all of them alike
        rows["real"].append(timed(real_cfg, realistic, two))
        rows["real_open"].append({"total": open_loop(realistic, real_n, real_steps, two)})
        rows["real_rollout"].append({"total": open_loop_rollout(realistic, real_n, real_steps, two)})
        rows["real_1"].append(timed(real_cfg, realistic, 1))
        rows["real_open_1"].append({"total": open_loop(realistic, real_n, real_steps, 1)})
        rows["real_rollout_1"].append({"total": open_loop_rollout(realistic, real_n, real_steps, 1)})
        rows["ideal"].append(timed(ideal_cfg, ideal, two))
        rows["ideal_open"].append({"total": open_loop(ideal, ideal_n, ideal_steps, two)})
        rows["ideal_rollout"].append({"total": open_loop_rollout(ideal, ideal_n, ideal_steps, two)})
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(3):
            runner.run()
        rows["loop"].append({"total": (time.perf_counter() - t0) / 3, "cpu": (time.process_time() - c0) / 3})
        rows["bare"].append({"total": min(bare_stepping(realistic, 1, round(loop_dur / dt)) for _ in range(3))})

    def med(key: str, part: str = "total") -> float:
        return statistics.median(r[part] for r in rows[key])

    def figures(closed: str, opened: str, n: int, steps: int, duration: float) -> dict:
        us = 1e6 / (n * steps)
        rolled = opened.replace("_open", "_rollout")
        return {
            # against one open-loop mujoco.rollout call, the reference these targets were first set against
            "us_per_step_open_loop_rollout": med(rolled) * us,
            "ratio_to_open_loop_rollout": med(closed, "loop") / med(rolled),
            "n": n, "duration_s": duration,
            "us_per_step_closed_loop": med(closed, "loop") * us,
            "us_per_step_inside_physics": med(closed, "inside") * us,
            "us_per_step_metrics": med(closed, "metrics") * us,
            "us_per_step_open_loop": med(opened) * us,
            "ratio_to_open_loop": med(closed, "loop") / med(opened),
            "ratio_to_open_loop_with_metrics": med(closed) / med(opened),
        }

    loop_us = 1e6 * med("loop") / round(loop_dur / dt)
    loop_cpu_us = 1e6 * med("loop", "cpu") / round(loop_dur / dt)
    bare_us = 1e6 * med("bare") / round(loop_dur / dt)
    one = figures("real_1", "real_open_1", real_n, real_steps, real_dur)
    result = {
        "threads": two,
        "physics": "mujoco.batch.Batch",
        "physics_why": WHY_BATCH,
        "realistic_100hz": figures("real", "real_open", real_n, real_steps, real_dur),
        "realistic_100hz_1_thread": one,
        "ideal_physics_rate": figures("ideal", "ideal_open", ideal_n, ideal_steps, ideal_dur),
        "loop_us_per_step": loop_us,
        # episodes per second per thread, metrics included on both sides (the loop computes them too)
        "speedup_vs_loop": loop_us / (one["us_per_step_closed_loop"] + one["us_per_step_metrics"]),
        # the same in CPU seconds (metrics included on both sides), less sensitive to a shared machine
        "cpu_speedup_vs_loop": loop_cpu_us * real_n * real_steps / (1e6 * (med("real_1", "cpu_loop")
                                                                           + med("real_1", "metrics"))),
        "thread_scaling": med("real_1", "loop") / med("real", "loop"),
        # the floor: bare mj_step(nstep) in C, one thread, nothing recorded; and the speedup it allows
        "bare_step_us": bare_us,
        "speedup_vs_loop_bound": loop_us / bare_us,
        "repeats": args.repeats,
        "libraries": libraries(args.repeats, q, two),
        "remus100_vs_bare": remus_gap(args.repeats, q),
        "load_average_1min": os.getloadavg()[0],  # at the end: how shared the machine was
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"median of {args.repeats}, {two} threads, physics on mujoco.batch.Batch, us per physics step per episode "
          "(closed loop = run_batch without the metrics, which are listed apart)")
    for key, label in (("realistic_100hz", f"realistic, 100 Hz, {two} threads"), ("realistic_100hz_1_thread",
                       "  same, 1 thread"), ("ideal_physics_rate", f"ideal, 1 kHz, {two} threads")):
        f = result[key]
        print(f"{label:<28} N = {f['n']:>4}, {f['duration_s']:g} s: closed loop {f['us_per_step_closed_loop']:.3f} "
              f"(inside the physics {f['us_per_step_inside_physics']:.3f}; metrics {f['us_per_step_metrics']:.3f}), "
              f"open loop in one Batch call {f['us_per_step_open_loop']:.3f}: {f['ratio_to_open_loop']:.2f}x "
              f"({f['ratio_to_open_loop_with_metrics']:.2f}x with metrics); in one mujoco.rollout call "
              f"{f['us_per_step_open_loop_rollout']:.3f}: {f['ratio_to_open_loop_rollout']:.2f}x")
    print(f"dm_control loop, realistic, one episode: {loop_us:.3f} us per physics step; speedup in CPU time "
          f"{result['cpu_speedup_vs_loop']:.2f}x")
    print(f"bare stepping, mj_step(nstep) in C, one thread, nothing recorded: {bare_us:.3f} us per physics step; "
          f"the dm_control loop costs {result['speedup_vs_loop_bound']:.2f}x that, the most any engine stepping "
          f"this model could gain on it")
    r, i = result["realistic_100hz"], result["ideal_physics_rate"]
    headline = {"realistic_100hz": r["ratio_to_open_loop"], "ideal_physics_rate": i["ratio_to_open_loop"],
                "speedup_vs_loop": result["speedup_vs_loop"], "thread_scaling": result["thread_scaling"],
                "remus100_vs_bare": result["remus100_vs_bare"]["ratio"]}
    for key, value in headline.items():
        target = TARGETS[key]
        upper = key in ("realistic_100hz", "ideal_physics_rate", "remus100_vs_bare")
        met = value <= target if upper else value >= target
        print(f"  {key:<20} {value:6.2f}x  (target {'<=' if upper else '>='} {target}x: {'met' if met else 'NOT met'})")
    print_libraries(result["libraries"])
    print_remus(result["remus100_vs_bare"])
    print(f"load average at the end: {result['load_average_1min']:.1f}")


if __name__ == "__main__":
    main()

"""Benchmark: the REMUS 100's cost per physics step beside the paper vehicle's, in one run.

Both models are stepped from their trim, interleaved, median of --repeats, three ways:

  mj_step       ``mujoco.mj_step(model, data, nstep=N)``: bare stepping in C, one thread, nothing recorded
  mj_step_engine  the same, of the model as the batched engine compiles it (its sensor and contact stages off,
                ``auvmj.sim.batch.UNUSED_STAGES``): what the engine's physics costs
  python_loop   ``mujoco.mj_step(model, data)`` once per physics step from Python, the plane command changed
                every 10 steps (100 Hz control): what a Python control loop pays
  rollout       ``mujoco.rollout.rollout`` of a batch of episodes on one thread, open loop

The REMUS model carries four fluid-only ellipsoids (added mass, body lift, fin lift, fin trim force) on the
ellipsoid fluid model, one inertia-box drag body, gravity compensation and a four-joint tree (surge, heave,
pitch, plane); the paper vehicle is a two-hinge rig with no fluid model. The machine may be shared: ratios,
not absolute times, carry over.

    python benchmarks/bench_remus_step.py [--repeats 5] [--quick] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from auvmj.vehicle.calibration import build_model
from auvmj.vehicle.remus100 import TRIM_KEYFRAME, build_remus100


def _vehicles():
    paper = mujoco.MjModel.from_xml_string(build_model(mode="realistic").xml)
    remus = build_remus100(1.5).model()
    return {"paper": paper, "remus100": remus}


def _trim(m):
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, TRIM_KEYFRAME))
    mujoco.mj_forward(m, d)
    return d


def bare(m, steps):
    d = _trim(m)
    t0 = time.perf_counter()
    mujoco.mj_step(m, d, nstep=steps)
    return (time.perf_counter() - t0) / steps * 1e6


def engine_model(m):
    """A copy of ``m`` as the batched engine steps it: sensors and contacts off (nothing of the hull collides)."""
    import copy

    from auvmj.sim.batch import UNUSED_STAGES

    e = copy.copy(m)  # MjModel's copy is its own model (mj_copyModel)
    e.opt.disableflags |= UNUSED_STAGES
    return e


def python_loop(m, steps):
    d = _trim(m)
    base = float(d.ctrl[0])
    t0 = time.perf_counter()
    for k in range(steps):
        if k % 10 == 0:
            d.ctrl[0] = base + (0.02 if (k // 1000) % 2 else -0.02)
        mujoco.mj_step(m, d)
    return (time.perf_counter() - t0) / steps * 1e6


def rollout(m, steps, batch):
    d = _trim(m)
    size = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    x0 = np.empty(size)
    mujoco.mj_getState(m, d, x0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    state0 = np.tile(x0, (batch, 1))
    ctrl = np.tile(d.ctrl, (batch, steps, 1))
    with mj_rollout.Rollout(nthread=1) as r:
        t0 = time.perf_counter()
        r.rollout(m, [mujoco.MjData(m)], state0, ctrl)
        return (time.perf_counter() - t0) / (steps * batch) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="fewer steps and repeats (a smoke run)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    steps, batch, repeats = (2_000, 4, 2) if a.quick else (20_000, 16, a.repeats)
    models = _vehicles()
    engine = {name: engine_model(m) for name, m in models.items()}
    results: dict[str, dict[str, list[float]]] = {v: {"mj_step": [], "mj_step_engine": [], "python_loop": [],
                                                      "rollout": []} for v in models}
    for _ in range(repeats):
        for name, m in models.items():  # interleaved: both vehicles see the same machine load
            results[name]["mj_step"].append(bare(m, steps))
            results[name]["mj_step_engine"].append(bare(engine[name], steps))
            results[name]["python_loop"].append(python_loop(m, steps))
            results[name]["rollout"].append(rollout(m, steps // 4, batch))
    med = {v: {k: statistics.median(x) for k, x in r.items()} for v, r in results.items()}
    ratio = {k: med["remus100"][k] / med["paper"][k] for k in med["paper"]}
    if a.json:
        print(json.dumps({"us_per_physics_step": med, "remus_over_paper": ratio}, indent=2))
        return
    print(f"us per physics step, median of {repeats} ({'quick' if a.quick else 'full'} run)")
    print(f"{'':14s}{'paper':>10s}{'remus100':>10s}{'ratio':>8s}")
    for k in med["paper"]:
        print(f"{k:14s}{med['paper'][k]:10.2f}{med['remus100'][k]:10.2f}{ratio[k]:8.2f}")


if __name__ == "__main__":
    main()

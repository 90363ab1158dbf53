"""The two ways to run a set of episodes, behind one call: the batched engine or the dm_control loop.

``run_episodes(configs, models=..., engine="batch" | "loop")`` returns one
:class:`~auvmj.sim.episode.Episode` per config, in order, with the same signals and metrics from
either engine (``tests/sim/test_batch.py``), and writes each episode's MCAP log where a path is given:
the loop while it runs (:meth:`~auvmj.sim.episode.EpisodeRunner.run`), the batch afterwards from the
recorded signals (:func:`~auvmj.sim.episode.write_episode_log`), both atomically. A diverged episode
raises the :class:`~auvmj.errors.PhysicsError` naming it (the batch completes the others first).
The engine is chosen at the edge (the commands' ``--engine``); nothing below reads flags.

The batched engine steps linear laws on any vehicle, from its trim as the loop does: on it, the
episodes of a Python law (:class:`controllers.PythonController`), of depth keeping and of waves
through the flow (:func:`auvmj.sim.batch.loop_only`) run in the dm_control loop after the batch, one
at a time, as a campaign runs them (:mod:`auvmj.campaign.execute`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from auvmj.errors import InputError
from auvmj.runlog.write import check_log_path
from auvmj.sim.episode import Episode, check_holdable, run_episode, write_episode_log
from auvmj.sim.setup import EpisodeConfig

ENGINES = ("batch", "loop")
DEFAULT_ENGINE = "batch"


def check_engine(engine: str) -> str:
    if engine not in ENGINES:
        raise InputError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    return engine


def run_episodes(
    configs: Sequence[EpisodeConfig],
    *,
    models: Sequence[object],
    engine: str = DEFAULT_ENGINE,
    threads: int | None = None,
    log_paths: Sequence[str | Path | None] | None = None,
    overwrite: bool = False,
    progress: Callable[[float], None] | None = None,
) -> list[Episode]:
    """Run ``configs`` (one model per config) on ``engine``; ``progress(fraction)`` as they advance.
    Existing files at ``log_paths`` are refused before any run unless ``overwrite``."""
    check_engine(engine)
    if len(models) != len(configs):
        raise InputError(f"{len(configs)} episodes but {len(models)} models")
    log_paths = list(log_paths) if log_paths is not None else [None] * len(configs)
    if len(log_paths) != len(configs):
        raise InputError(f"{len(configs)} episodes but {len(log_paths)} log paths")
    log_paths = [None if p is None else check_log_path(p, overwrite=overwrite) for p in log_paths]
    if engine == "loop":
        out = []
        for i, (config, model, path) in enumerate(zip(configs, models, log_paths)):
            out.append(run_episode(config, model=model, log_path=path, overwrite=overwrite))
            if progress is not None:
                progress((i + 1) / len(configs))
        return out
    from auvmj.sim.batch import loop_only, run_batch

    # a Python law, depth keeping or waves through the flow (batch.loop_only) runs in the loop
    runs_batched = [config.controller.linear and loop_only(config, model) is None
                    for config, model in zip(configs, models)]
    batched = [i for i, ok in enumerate(runs_batched) if ok]
    laws = [i for i, ok in enumerate(runs_batched) if not ok]
    episodes: list[Episode | None] = [None] * len(configs)
    if batched:
        for i in batched:
            check_holdable(configs[i].amplitude_rad, models[i])
        share = len(batched) / len(configs)
        result = run_batch([configs[i] for i in batched], models=[models[i] for i in batched], threads=threads,
                           progress=None if progress is None else (lambda f: progress(share * f)))
        result.raise_for_errors()
        for k, i in enumerate(batched):
            episodes[i] = result.episode(k)
            if log_paths[i] is not None:
                episodes[i].log_path = write_episode_log(episodes[i], log_paths[i], model=models[i],
                                                         overwrite=overwrite)
    for n, i in enumerate(laws, 1):
        episodes[i] = run_episode(configs[i], model=models[i], log_path=log_paths[i], overwrite=overwrite)
        if progress is not None:
            progress((len(batched) + n) / len(configs))
    return episodes  # type: ignore[return-value]

"""The two ways to run a set of episodes, behind one call: the batched engine or the dm_control loop.

``run_episodes(configs, models=..., engine="batch" | "loop")`` returns one
:class:`~auvmj.sim.episode.Episode` per config, in order, with the same signals and metrics from
either engine (``tests/test_batch.py``), and writes each episode's MCAP log where a path is given:
the loop while it runs (:meth:`~auvmj.sim.episode.EpisodeRunner.run`), the batch afterwards from the
recorded signals (:func:`~auvmj.sim.episode.write_episode_log`), both atomically. A diverged episode
raises the :class:`~auvmj.errors.PhysicsError` naming it (the batch completes the others first).
The engine is chosen at the edge (the commands' ``--engine``); nothing below reads flags.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from auvmj.errors import InputError
from auvmj.runlog import check_log_path
from auvmj.sim.episode import Episode, EpisodeConfig, check_holdable, run_episode, write_episode_log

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
    from auvmj.sim.batch import run_batch

    for config, model in zip(configs, models):
        check_holdable(config.amplitude_rad, model)
    result = run_batch(configs, models=list(models), threads=threads, progress=progress)
    result.raise_for_errors()
    episodes = [result.episode(i) for i in range(len(configs))]
    for episode, model, path in zip(episodes, models, log_paths):
        if path is not None:
            episode.log_path = write_episode_log(episode, path, model=model, overwrite=overwrite)
    return episodes

"""``auvmj run``: one controller, headless, against the MuJoCo hull; prints the run's metrics."""

from __future__ import annotations

import argparse

from auvmj.commands._common import (
    EPISODE_FLAGS,
    add_json_argument,
    add_set_argument,
    parse_sets,
    print_json,
    progress_printer,
    step_from_degrees,
)
from auvmj.errors import InputError

NAME = "run"
HELP = "run one controller in the physical loop (dm_control + MuJoCo) and print its step metrics"


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controller", required=True, metavar="ID", help="pd_i, i_pd, i_1st, i_2nd or pd")
    parser.add_argument("--amplitude-deg", type=float, default=1.0, metavar="A", help="pitch step (deg, default 1)")
    parser.add_argument("--duration", type=float, default=15.0, metavar="S", help="episode length (s, default 15)")
    parser.add_argument("--step-time", type=float, default=0.0, metavar="S", help="time of the step (s, default 0)")
    parser.add_argument("--mode", choices=("ideal", "realistic"), default="ideal", help="servo model (default ideal)")
    parser.add_argument(
        "--control-rate", type=float, default=None, metavar="HZ",
        help="controller rate (default: the physics rate in ideal mode, 100 Hz in realistic mode)",
    )
    parser.add_argument("--no-anti-windup", action="store_true", help="let the integrators wind up")
    parser.add_argument(
        "--allow-unstable", action="store_true",
        help="run gains whose linear loop is unstable (refused otherwise); the run stops if the hull diverges",
    )
    parser.add_argument("--log", default=None, metavar="PATH", help="write the run's MCAP log here (.mcap)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing file at --log")
    add_set_argument(parser)
    add_json_argument(parser)


def run(args: argparse.Namespace) -> int:
    from auvmj.calibration import build_model
    from auvmj.runlog import check_log_path
    from auvmj.sim.episode import EpisodeConfig, check_episode, run_episode
    from controllers import make

    amplitude = step_from_degrees("--amplitude-deg", args.amplitude_deg)
    if args.log is not None:  # before any work
        check_log_path(args.log, overwrite=args.overwrite, flag="--log")
    sets = parse_sets(args.set)
    unknown = set(sets) - {args.controller}
    if unknown:
        raise InputError(f"--set names {sorted(unknown)[0]!r} but the run is of {args.controller!r}")
    controller = make(args.controller, **sets.get(args.controller, {}))
    config = EpisodeConfig(
        controller,
        amplitude,
        duration_s=args.duration,
        step_time_s=args.step_time,
        mode=args.mode,
        control_rate_hz=args.control_rate,
        anti_windup=not args.no_anti_windup,
        allow_unstable=args.allow_unstable,
    )
    model = build_model(mode=args.mode)
    check_episode(config, model, names=EPISODE_FLAGS)
    episode = run_episode(config, model=model, log_path=args.log, overwrite=args.overwrite,
                          progress=progress_printer(NAME, quiet=args.json))
    m = episode.metrics
    if args.json:
        print_json({
            "controller": controller.id,
            "params": controller.realisable().params(),
            "mode": args.mode,
            "amplitude_rad": config.amplitude_rad,
            "control_rate_hz": episode.control_rate_hz,
            "physics_timestep_s": episode.physics_timestep_s,
            "saturated": episode.saturated,
            "log": None if episode.log_path is None else str(episode.log_path),
            "metrics": m.to_dict(),
        })
        return 0
    print(f"{controller.describe()}, {args.mode} mode, {args.amplitude_deg:g} deg step, "
          f"controller at {episode.control_rate_hz:g} Hz, physics dt {episode.physics_timestep_s:g} s")
    rows = (
        ("overshoot", m.overshoot_pct, "%"),
        ("settling time (2 %)", m.settling_time_s, "s"),
        ("steady-state error", m.steady_state_error, "of the step"),
        ("rise time (10-90 %)", m.rise_time_s, "s"),
        ("peak time", m.peak_time_s, "s"),
        ("ITAE", m.itae, "rad s^2"),
        ("IAE", m.iae, "rad s"),
        ("ISE", m.ise, "rad^2 s"),
        ("peak stern-plane command", m.peak_deflection, "rad"),
    )
    for name, value, unit in rows:
        shown = m.describe_settling() if name.startswith("settling") and not m.settled else (
            "n/a" if value is None else f"{value:.6g} {unit}")
        print(f"  {name:<26}{shown}")
    if episode.saturated:
        print("  the stern-plane command saturated during the run")
    if episode.log_path is not None:
        print(f"log: {episode.log_path}")
    return 0

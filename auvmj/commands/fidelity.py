"""``auvmj fidelity``: the main job. All five controllers, linear against physical, in both modes."""

from __future__ import annotations

import argparse
import sys

from auvmj.commands._common import (
    CONTROLLER_HELP,
    STUDY_FLAGS,
    add_engine_arguments,
    add_json_argument,
    add_overwrite_argument,
    add_set_argument,
    add_tf_arguments,
    add_vehicle_arguments,
    controllers_from_arguments,
    default_mode,
    engine_options,
    print_json,
    progress_printer,
    step_from_degrees,
)
from auvmj.errors import AuvmjError

NAME = "fidelity"
HELP = ("run the five controllers (or those of --controller) on the MuJoCo hull and compare with the linear model "
        "(exit 1 if out of tolerance)")


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--amplitude-deg", type=float, default=1.0, metavar="A", help="pitch step (deg, default 1)")
    parser.add_argument("--mode", choices=("ideal", "realistic", "both"), default="both",
                        help="servo model, or both (default both; a vehicle other than the paper's: realistic)")
    add_vehicle_arguments(parser)
    parser.add_argument(
        "--controller", action="append", default=None, metavar="ID",
        help=f"only these (repeatable, in the order given; a repeated id runs once): {CONTROLLER_HELP}",
    )
    add_tf_arguments(parser)
    add_set_argument(parser)
    parser.add_argument("--duration", type=float, default=15.0, metavar="S", help="episode length (s, default 15)")
    parser.add_argument("--log-dir", default="logs", metavar="DIR", help="where the MCAP logs go (default logs/)")
    parser.add_argument("--no-logs", action="store_true", help="write no MCAP logs")
    add_overwrite_argument(parser, "--plot")
    parser.add_argument("--plot", default=None, metavar="PNG", help="also draw linear against physical responses")
    add_engine_arguments(parser)
    add_json_argument(parser)


def run(args: argparse.Namespace) -> int:
    from auvmj.studies.fidelity import format_report, run_fidelity
    from controllers import CONTROLLER_IDS

    amplitude = step_from_degrees("--amplitude-deg", args.amplitude_deg)
    refs = list(dict.fromkeys(args.controller or CONTROLLER_IDS))
    ids = controllers_from_arguments(refs, args, linear=True, command=NAME)
    modes = ("ideal", "realistic") if args.mode == "both" else (args.mode,)
    if args.vehicle != "paper" and args.mode == "both":
        modes = (default_mode(args.vehicle),)  # a vehicle of its own has one mode: remus100's realistic, a file's own
    from auvmj.outputs import check_output_dir, check_output_file

    if args.plot is not None:  # every output checked before the first simulation
        check_output_file(args.plot, flag="--plot", suffix=".png", overwrite=args.overwrite)
    if not args.no_logs:
        check_output_dir(args.log_dir, flag="--log-dir", create=False)  # made once the inputs are checked
    try:
        rows = run_fidelity(
            amplitude_rad=amplitude, modes=modes, controller_ids=ids, duration_s=args.duration,
            log_dir=None if args.no_logs else args.log_dir, progress=progress_printer(NAME, quiet=args.json),
            vehicle=args.vehicle, cruise_speed_m_s=args.speed, **engine_options(args),
        )
    except AuvmjError as exc:
        raise exc.renamed(STUDY_FLAGS) from None
    short = _not_settled_within(ids, args.duration, rows[0].plant)  # after the run's own checks of every input
    if short:
        import warnings

        from auvmj.errors import AuvmjWarning

        warnings.warn(AuvmjWarning(
            f"--duration {args.duration:g} s is too short for {', '.join(short)}: the linear response is still "
            "settling at its end (not within the e_ss tolerance of its final value, or settling in its last 10 %), "
            "so figures measured over the run cannot match the linear ones"))
    if args.plot is not None:
        from auvmj.studies.fidelity import plot_fidelity

        print(f"wrote {plot_fidelity(rows, args.plot, amplitude)}", file=sys.stderr, flush=True)
    if args.json:
        print_json({"amplitude_rad": amplitude, "rows": [r.to_json() for r in rows]}, shape="fidelity")
    else:
        print(format_report(rows, amplitude))
    failed = [f"{r.id}" for r in rows if r.within_tolerance is False]
    if failed:
        print(f"auvmj fidelity: ideal mode out of tolerance for {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def _not_settled_within(controllers, duration_s: float, plant=None) -> list[str]:
    """The controllers whose linear unit step on the paper's plant (or ``plant``, a vehicle's own linear
    model) has not settled by ``duration_s``:
    its error from the final value is above the steady-state-error tolerance there, or it enters the
    2 % band only in the last 10 % of the run (where a logged response does not count as settled)."""
    from auvmj.linear.closed_loop import close_loop
    from auvmj.linear.metrics import HOLD_FRACTION
    from auvmj.linear.response import tf_step
    from auvmj.plant import PAPER_PLANT
    from auvmj.studies.fidelity import TOLERANCES

    out = []
    for c in controllers:
        loop = close_loop(PAPER_PLANT if plant is None else plant, c)
        final = loop.theta_num[-1] / loop.den[-1]
        tail = abs(tf_step(loop.theta_num, loop.den, duration_s, 2)[-1] - final)
        ts = loop.metrics().settling_time_s
        if tail > TOLERANCES["steady_state_error"] or (ts is not None and ts > (1.0 - HOLD_FRACTION) * duration_s):
            out.append(c.id)
    return out

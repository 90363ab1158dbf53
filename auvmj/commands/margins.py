"""``auvmj margins``: loop margins at the stern-plane command, linear against measured on the vehicle."""

from __future__ import annotations

import argparse
import math
import sys

from auvmj.commands._common import (
    CONTROLLER_HELP,
    add_json_argument,
    add_overwrite_argument,
    add_set_argument,
    add_tf_arguments,
    add_vehicle_arguments,
    controllers_from_arguments,
    default_mode,
    print_json,
)
from auvmj.defaults import MIN_INJECTION_RAD
from auvmj.errors import InputError

NAME = "margins"
HELP = ("gain, phase, delay and disk margins of each loop broken at the stern-plane command: linear, and measured "
        "on the MuJoCo hull by sine injection (exit 1 if ideal mode is out of tolerance)")


def register(parser: argparse.ArgumentParser) -> None:
    from auvmj.defaults import DEFAULT_INJECTION_RAD

    parser.add_argument("--mode", choices=("ideal", "realistic"), default=None,
                        help="servo model (default ideal; realistic for a vehicle other than the paper's)")
    add_vehicle_arguments(parser)
    parser.add_argument("--controller", action="append", default=None, metavar="ID",
                        help=f"only these (repeatable): {CONTROLLER_HELP}")
    add_tf_arguments(parser)
    add_set_argument(parser)
    parser.add_argument("--injection", type=float, default=DEFAULT_INJECTION_RAD, metavar="RAD",
                        help=f"sine amplitude added to the command (rad, default {DEFAULT_INJECTION_RAD:g})")
    parser.add_argument("--threads", type=int, default=None, metavar="N",
                        help="threads of the batched engine (default: the machine's cores)")
    add_overwrite_argument(parser, "--plot")
    parser.add_argument("--plot", default=None, metavar="PNG", help="also draw linear against measured L (Nyquist)")
    add_json_argument(parser)


def run(args: argparse.Namespace) -> int:
    from auvmj.studies.margins import format_report, plot_margins, run_margins
    from controllers import CONTROLLER_IDS

    refs = args.controller or list(CONTROLLER_IDS)
    ids = controllers_from_arguments(refs, args, linear=True, command=NAME)
    if not (math.isfinite(args.injection) and MIN_INJECTION_RAD <= args.injection < 0.1):
        raise InputError(f"--injection must be a small positive angle in rad ({MIN_INJECTION_RAD:g} <= A < 0.1; "
                         f"a smaller one drowns in the simulation's rounding), got {args.injection}")
    if args.threads is not None and args.threads < 1:
        raise InputError(f"--threads must be a positive whole number, got {args.threads}")
    if args.plot is not None:  # before any work, as every command's outputs (auvmj.outputs)
        from auvmj.outputs import check_output_file

        check_output_file(args.plot, flag="--plot", suffix=".png", overwrite=args.overwrite)
    mode = args.mode or default_mode(args.vehicle)
    rows = run_margins(ids, mode, amplitude_rad=args.injection, threads=args.threads, vehicle=args.vehicle,
                       cruise_speed_m_s=args.speed)
    if args.plot is not None:
        print(f"wrote {plot_margins(rows, args.plot)}", file=sys.stderr, flush=True)
    if args.json:
        payload = {"rows": [r.to_json() for r in rows]}
        if args.vehicle != "paper":
            from auvmj.sim.setup import vehicle_model

            model = vehicle_model(args.vehicle, args.speed, mode)  # remembered: not built again
            payload["vehicle"] = {"name": model.name, "cruise_speed_m_s": model.vehicle.forward_speed_m_s,
                                  "linear_model": str(model.plant)}
        print_json(payload, shape="margins")
    else:
        if args.vehicle != "paper":
            from auvmj.sim.setup import vehicle_model

            model = vehicle_model(args.vehicle, args.speed, mode)
            print(f"vehicle {model.name} at {model.vehicle.forward_speed_m_s:g} m/s, "
                  f"its own linear model {model.plant}")
        print(format_report(rows))
    off = [r.id for r in rows if not r.measurement.off_limits]
    if off:
        print(f"auvmj margins: the injection reached a servo limit for {', '.join(off)}; use a smaller --injection",
              file=sys.stderr)
        return 1
    failed = [r.id for r in rows if r.within_tolerance is False]
    if failed:
        print(f"auvmj margins: ideal mode out of tolerance for {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0

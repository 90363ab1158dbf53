"""Arguments shared by several commands: the plant, gain overrides, controllers, JSON output."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable

from auvmj.errors import InputError
from auvmj.plant import PAPER_PLANT, PitchPlant, require_finite


def input_path(text: str) -> str:
    """An argparse ``type`` for a file a command reads: a path that is not empty (``Path("")`` is
    ".", which the reader would call a directory, naming no flag)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("is an empty path: expected a file")
    return text


def add_overwrite_argument(parser: argparse.ArgumentParser, flags: str) -> None:
    """``--overwrite``: the one policy of every output file (auvmj.outputs): an existing file at
    ``flags`` is refused unless it is given."""
    parser.add_argument("--overwrite", action="store_true", help=f"replace an existing file at {flags}")


def add_plant_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--num", type=str, default=None, metavar="B",
        help=f"plant numerator b of b/(s^2 + a1 s + a0) (default: the paper's {PAPER_PLANT.b:g})",
    )
    parser.add_argument(
        "--den", type=str, nargs="+", default=None, metavar="C",
        help=f"plant denominator '1 A1 A0' (default: the paper's 1 {PAPER_PLANT.a1:g} {PAPER_PLANT.a0:g})",
    )


def plant_from_arguments(args: argparse.Namespace, *, linear: bool = True) -> PitchPlant:
    """The plant of ``--num B --den 1 A1 A0`` (each defaulting to the paper's); with ``linear``, in
    the range the linear layer computes with (:meth:`PitchPlant.require_linear_range`)."""
    b = PAPER_PLANT.b if args.num is None else require_finite("--num", args.num)
    if b == 0.0:
        raise InputError("--num b = 0: the stern plane would have no effect on pitch")
    a1, a0 = PAPER_PLANT.a1, PAPER_PLANT.a0
    if args.den is not None:
        if len(args.den) != 3:
            raise InputError(f"--den takes 3 numbers (1 A1 A0), got {len(args.den)}: {' '.join(args.den)}")
        lead, a1, a0 = (require_finite("--den", c) for c in args.den)
        if lead != 1.0:
            raise InputError(
                f"--den must start with 1 (the model is b/(s^2 + a1 s + a0)), got {args.den[0]}; "
                "divide --num and --den by it"
            )
    try:
        plant = PitchPlant(b=b, a1=a1, a0=a0)
        return plant.require_linear_range() if linear else plant
    except InputError as exc:
        flag = "--num" if str(exc).startswith("b ") else "--den"
        raise InputError(f"{flag}: {exc}") from None


def add_set_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set", action="append", default=[], metavar="ID.NAME=VALUE",
        help="override a controller gain, e.g. --set i_pd.K_i=-10 (repeatable)",
    )


def parse_sets(items: list[str], *, builtin_only: bool = False) -> dict[str, dict[str, float]]:
    """``--set ID.NAME=VALUE`` by controller id (a built-in id, or the id of a user's class: its name;
    ``builtin_only`` for the commands that run the five built-in controllers alone)."""
    from controllers import CONTROLLER_IDS, make

    out: dict[str, dict[str, float]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        cid, dot, name = key.rpartition(".")[0], key.rpartition(".")[1], key.rpartition(".")[2]
        if not sep or not dot or not name or not cid:
            raise InputError(f"--set expects ID.NAME=VALUE, got {item!r}")
        if builtin_only and cid not in CONTROLLER_IDS:
            known = ", ".join(CONTROLLER_IDS)
            raise InputError(f"--set {item!r}: unknown controller id {cid!r}; expected one of {known}")
        out.setdefault(cid, {})[name] = require_finite(f"--set {key}", value)
    for cid, params in out.items():
        if cid in CONTROLLER_IDS:
            make(cid, **params)  # validates the names now, with a clear message (a user's: when it is built)
    return out


CONTROLLER_HELP = ("pd_i, i_pd, i_1st, i_2nd, pd; tf (with --tf-num, --tf-den); package.module:Class or "
                   "path/to/file.py:Class (a controllers.Controller subclass, see examples/)")


def add_tf_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--tf-num", type=str, nargs="+", default=None, metavar="N",
                        help="--controller tf: numerator of C(s), highest power of s first")
    parser.add_argument("--tf-den", type=str, nargs="+", default=None, metavar="D",
                        help="--controller tf: denominator of C(s), highest power of s first")


def tf_polynomials(args: argparse.Namespace, refs: list[str] | None = None,
                   flag: str = "--controller") -> dict[str, list[float]]:
    """``--tf-num``/``--tf-den`` as numbers (those given), each value checked; with ``refs``, refused
    unless ``tf`` is one of the controllers they are for."""
    out = {}
    for name, option in (("num", "--tf-num"), ("den", "--tf-den")):
        values = getattr(args, f"tf_{name}", None)
        if values is not None:
            out[name] = [require_finite(option, v) for v in values]
    if out and refs is not None:
        from controllers.resolve import TF_ID

        if TF_ID not in refs:
            raise InputError(f"--tf-num and --tf-den are for {flag} tf, which is not given")
    return out


def controllers_from_arguments(refs: list[str], args: argparse.Namespace, *, flag: str = "--controller",
                               linear: bool = False, command: str = "") -> list:
    """The controllers ``refs`` name (controllers.resolve), with ``--set`` (a set for none of them is
    refused) and, for ``tf``, ``--tf-num/--tf-den`` applied; with ``linear``, a Python law is refused
    (``command`` compares against or searches a linear law)."""
    from controllers import resolve

    polynomials = tf_polynomials(args, refs, flag)

    def named(exc: InputError) -> InputError:
        text = str(exc)
        return InputError(text if text.startswith("controller ") else f"{flag} {ref}: {text}")

    for ref in refs:  # each one resolves, before the sets are matched to them
        try:
            resolve.controller_class(ref)
        except InputError as exc:
            raise named(exc) from None
    sets = sets_by_controller(parse_sets(getattr(args, "set", []) or []), refs)
    out = []
    for ref in refs:
        try:
            controller = resolve.make(ref, {**sets.get(ref, {}), **(polynomials if ref == resolve.TF_ID else {})})
        except InputError as exc:
            raise named(exc) from None
        if linear and not controller.linear:
            raise InputError(f"{flag} {ref}: {controller.id} is a Python law (no linear law); auvmj {command} "
                             "compares against a linear law: use auvmj run or a campaign for it")
        out.append(controller)
    return out


def sets_by_controller(sets: dict[str, dict[str, float]], refs: list[str]) -> dict[str, dict[str, float]]:
    """``--set ID.NAME=VALUE`` by the reference of the controller it names (its id, as a row shows it,
    or the reference given); a set for none of ``refs`` is refused."""
    from controllers import resolve

    out: dict[str, dict[str, float]] = {}
    ids = {resolve.controller_class(ref).id: ref for ref in refs}
    canonical = {resolve.canonical(ref): ref for ref in refs}  # a file named as given or by its absolute path
    for cid, params in sets.items():
        ref = ids.get(cid)
        if ref is None:
            try:
                ref = canonical.get(resolve.canonical(cid))
            except InputError:
                ref = None
        if ref is None:
            raise InputError(f"--set names {cid!r}, which is not one of the controllers run ({', '.join(ids)})")
        out.setdefault(ref, {}).update(params)
    return out


def add_engine_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--engine", choices=("batch", "loop"), default="batch",
                        help="batch: all episodes together on mujoco.batch.Batch (default); loop: the dm_control loop, "
                             "one episode after another")
    parser.add_argument("--threads", type=int, default=None, metavar="N",
                        help="threads of the batched engine (default: the machine's cores)")


def engine_options(args: argparse.Namespace) -> dict:
    """``engine`` and ``threads`` from the flags, the thread count checked."""
    if args.threads is not None and args.threads < 1:
        raise InputError(f"--threads must be a positive whole number, got {args.threads}")
    return {"engine": args.engine, "threads": args.threads}


# Progress is shown only for runs that last longer than this (s), and redrawn at most this often.
PROGRESS_AFTER_S = 2.0
PROGRESS_EVERY_S = 0.5


def progress_printer(command: str, *, quiet: bool) -> Callable[[float], None] | None:
    """A ``progress(fraction)`` that redraws one line on stderr once a run has lasted a few seconds;
    None (no progress) with ``quiet`` (``--json``) or when stderr is not a terminal."""
    if quiet or not sys.stderr.isatty():
        return None
    start = time.monotonic()
    shown = [0.0]

    def progress(fraction: float) -> None:
        now = time.monotonic()
        if now - start < PROGRESS_AFTER_S or (fraction < 1.0 and now - shown[0] < PROGRESS_EVERY_S):
            return
        shown[0] = now
        end = "\n" if fraction >= 1.0 else ""
        print(f"\rauvmj {command}: {100 * fraction:3.0f} % ({now - start:.0f} s)", end=end, file=sys.stderr,
              flush=True)

    return progress


# What the commands call the fields of an EpisodeConfig (the units are the same: s, Hz).
EPISODE_FLAGS = {
    "duration_s": "--duration",
    "step_time_s": "--step-time",
    "control_rate_hz": "--control-rate",
    "allow_unstable": "--allow-unstable",
}
# What fidelity and sweep call the fields their checks name (an unstable loop runs only in auvmj run).
STUDY_FLAGS = {"duration_s": "--duration", "allow_unstable": "auvmj run --allow-unstable"}


def step_from_degrees(flag: str, degrees: float) -> float:
    """A pitch step given in degrees by ``flag``, checked in those units; returned in rad."""
    from auvmj.linear.metrics import MIN_STEP_RAD, MIN_STEP_REASON
    from auvmj.sim.task import MAX_STEP_RAD

    deg = require_finite(flag, degrees)
    if deg == 0.0:
        raise InputError(f"{flag} must be non-zero: a zero step has no response to measure")
    rad = math.radians(deg)
    if abs(rad) >= MAX_STEP_RAD:
        raise InputError(
            f"{flag} {deg:g}: a pitch step must be smaller than {math.degrees(MAX_STEP_RAD):g} deg "
            "(at 90 deg the hull points straight up or down)"
        )
    if abs(rad) < MIN_STEP_RAD:
        raise InputError(
            f"{flag} {deg:g}: the step metrics need a step of at least {math.degrees(MIN_STEP_RAD):.3g} deg "
            f"({MIN_STEP_RAD:g} rad); {MIN_STEP_REASON}"
        )
    return rad


def add_json_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print machine-readable JSON instead of a report")


def _json_safe(value: object) -> object:
    """JSON has no NaN or infinity: a non-finite number becomes null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


JSON_VERSION = 1  # of every --json output's shape; each says which it is in its "format" key


def print_json(payload: dict, *, shape: str) -> None:
    """``payload`` as JSON on standard output, its first key ``"format": "auvmj.<shape>/<version>"`` (``shape``:
    the command, or the command and which of its outputs: ``run.rows``, ``tune.on``), so a reader knows
    what it holds and a later change of shape is a new version, not a silent one."""
    json.dump(_json_safe({"format": f"auvmj.{shape}/{JSON_VERSION}", **payload}), sys.stdout, indent=2,
              allow_nan=False)
    sys.stdout.write("\n")

def check_bounds(bounds: dict[str, dict[str, tuple[float, float]]], recipes: dict) -> None:
    """Every ``--bound`` names a controller being tuned (``recipes``: id -> its Recipe) and one of its
    free gains: one line before any tuning starts."""
    tuned = ", ".join(recipes)
    for cid, ranges in bounds.items():
        if cid not in recipes:
            raise InputError(f"--bound names {cid!r}, which is not being tuned ({tuned})")
        for name in ranges:
            if name not in recipes[cid].free:
                raise InputError(f"--bound {cid}.{name}: {cid} has no tunable parameter {name!r}; tunable: "
                                 f"{', '.join(recipes[cid].free)}")


VEHICLE_HELP = ("paper (default: the paper's identified model on a hinge), remus100 (REMUS 100 in the vertical "
                "plane, realistic mode only) or the path of an MJCF vehicle file")


def add_vehicle_arguments(parser: argparse.ArgumentParser) -> None:
    """``--vehicle NAME`` and ``--speed M_S``: the vehicle a study runs on (the scenario keys ``vehicle`` and
    ``cruise_speed_m_s``)."""
    parser.add_argument("--vehicle", default="paper", metavar="NAME", help=VEHICLE_HELP)
    parser.add_argument("--speed", type=float, default=None, metavar="M_S",
                        help="cruise speed the vehicle trims at (m/s; remus100: default 1.5)")


def default_mode(vehicle: str) -> str:
    """The mode a study runs ``vehicle`` in when ``--mode`` is not given: the paper's ideal, remus100's realistic,
    a vehicle file's its own (its ``auvmj_mode``; a file that does not say is refused where it is built)."""
    if vehicle == "paper":
        return "ideal"
    if vehicle.endswith(".xml"):
        from auvmj.inputs import mjcf_custom_text

        mode = mjcf_custom_text(vehicle, "auvmj_mode")
        return mode if mode in ("ideal", "realistic") else "realistic"
    return "realistic"


def own_vehicle(args: argparse.Namespace) -> bool:
    """Whether the flags name a vehicle other than the paper's (or a speed, which only such a vehicle has)."""
    return getattr(args, "vehicle", "paper") != "paper" or getattr(args, "speed", None) is not None


def refuse_paper_only(args: argparse.Namespace, command: str) -> None:
    """``--num``/``--den`` describe the paper vehicle's identified plant: one line if another vehicle is named."""
    given = [flag for flag, name in (("--num", "num"), ("--den", "den")) if getattr(args, name, None) is not None]
    if given and getattr(args, "vehicle", "paper") != "paper":
        where = ("its file's physics at its trim" if args.vehicle.endswith(".xml")
                 else f"auvmj vehicle {args.vehicle} prints it")
        raise InputError(f"{' and '.join(given)} set the paper vehicle's identified plant b/(s^2 + a1 s + a0); "
                         f"--vehicle {args.vehicle} has its own linear model ({where}): drop "
                         f"{' and '.join(given)}, or use --vehicle paper")

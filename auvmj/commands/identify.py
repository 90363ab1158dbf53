"""``auvmj identify``: fit a vehicle file's physical parameters to a recorded run and write the calibrated file."""

from __future__ import annotations

import argparse
import math
import sys

NAME = "identify"
HELP = (
    "fit a vehicle's physical parameters (model-card names) to a recorded run (an auvmj run log, a mapped MCAP"
    " file or a CSV file) with MuJoCo's system identification (mujoco.sysid) and write the calibrated vehicle"
    " file; exit 1 if the fit does not converge"
)


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", metavar="DATA", help="the run: an auvmj run log (.mcap), another MCAP file with"
                        " --map, or a CSV file with a header (t_s, command_rad|_deg, pitch_rad|_deg, pitch_rate_rad_s|"
                        "_deg_s, plane_angle_rad|_deg, disturbance_Nm; remus100 also depth_m, surge_velocity_m_s,"
                        " heave_velocity_m_s)")
    parser.add_argument("--vehicle", required=True, metavar="paper|remus100|PATH.xml",
                        help="the vehicle to start from: paper or remus100 (their model cards') or a vehicle file")
    parser.add_argument("--mode", choices=("ideal", "realistic"), default="realistic",
                        help="servo model of --vehicle paper (default realistic: the servo is fitted too)")
    parser.add_argument("--fit", nargs="+", default=None, metavar="NAME",
                        help="the parameters to fit, as the model card names them (paper: BG D M_delta servo_lag"
                             " servo_rate_limit servo_latency; remus100: 'M_q|q|' M_qdot Z_uud M_uw 'Z_w|w|' 'X_u|u|'"
                             " servo_lag servo_rate_limit servo_latency); default: paper's six, remus100's"
                             " four first, those the data excite")
    parser.add_argument("--out", default=None, metavar="FILE.xml", help="write the calibrated vehicle file here")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    parser.add_argument("--report", default=None, metavar="DIR",
                        help="write report.html (mujoco.sysid's, works offline), fit.png and residuals.png here")
    parser.add_argument("--holdout", default="0", metavar="S",
                        help="do not fit the last S seconds; print the fit's error on them (default 0)")
    parser.add_argument("--window", default="1", metavar="S",
                        help="length of the fit windows, each started from the logged state (s, default 1)")
    parser.add_argument("--map", action="append", default=[], metavar="SIGNAL=/topic:field.path",
                        help="where a signal is in an MCAP file (command, pitch, pitch_rate, plane_angle,"
                             " disturbance; a _deg, _deg_s suffix for degrees), e.g. pitch_deg=/imu:euler.y")
    parser.add_argument("--max-iterations", type=int, default=None, metavar="N",
                        help="most Gauss-Newton iterations (default 40)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")


def _report_text(d: dict) -> str:
    data, fit = d["data"], d["fit"]
    lines = [
        f"data: {data['path']} ({data['kind']}), {data['duration_s']:.4g} s, one sample every"
        f" {data['period_s'] * 1e3:.3g} ms (resampled onto the command's times)",
    ]
    for name, origin in data["signals"].items():
        lines.append(f"  {name:<12} {origin}")
    v, w = d["vehicle"], d["windows"]
    lines.append(f"vehicle: {v['name']} ({v['mode']}, timestep {v['timestep_s'] * 1e3:g} ms); {w['fitted']} windows of"
                 f" {w['length_s']:g} s fitted, each from the logged state" +
                 (f"; the last {w['holdout_s']:g} s ({w['held_out']} windows) held out" if w["held_out"] else ""))
    lines.append(f"fit: {'converged' if fit['converged'] else 'NOT converged'} ({fit['status']}) after"
                 f" {fit['iterations']} iterations; cost {fit['cost_initial']:.4g} -> {fit['cost_final']:.4g}")
    lines.append(f"  {'parameter':<17} {'nominal':>12} {'fitted':>12}   {'95 % interval':<16} unit")
    for p in d["parameters"]:
        if p["fitted"] and p.get("resolution"):
            low, high = p["range_95"]
            lines.append(f"  {p['name']:<17} {p['nominal']:>12.6g} {p['value']:>12.6g}   +- {p['interval_95']:<13.3g}"
                         f" {p['unit']} (whole steps of {p['resolution'] * 1e3:g} ms: the best of those tried, each with"
                         " the servo's terms refitted, all at the best and the set's edges;"
                         f" 95 % set {low * 1e3:g}-{high * 1e3:g} ms, +- half a step)")
        elif p["fitted"]:
            lines.append(f"  {p['name']:<17} {p['nominal']:>12.6g} {p['value']:>12.6g}   +- {p['interval_95']:<13.3g}"
                         f" {p['unit']}")
        else:
            lines.append(f"  {p['name']:<17} {p['nominal']:>12.6g} {'(nominal)':>12}   {'':<16} {p['unit']}:"
                         f" not fitted: {p['note']}")
    plant = d["plant"]
    if plant["from_parameters"]:
        f, lin, ci = plant["from_parameters"], plant["linearised"], plant["interval_95"]
        ci_text = {k: f" +- {ci[k]:.3g}" if k in ci else "" for k in ("b", "a1", "a0")}
        lines.append("plant b / (s^2 + a1 s + a0):")
        lines.append(f"  identified (from the parameters)   b = {f['b']:.6g}{ci_text['b']}, a1 = {f['a1']:.6g}"
                     f"{ci_text['a1']}, a0 = {f['a0']:.6g}{ci_text['a0']}")
        if lin:
            worst = max(abs(lin[k] - f[k]) / abs(f[k]) for k in ("b", "a1", "a0") if f[k])
            lines.append(f"  the fitted file, linearised        b = {lin['b']:.6g}, a1 = {lin['a1']:.6g},"
                         f" a0 = {lin['a0']:.6g} (within {worst:.2g} of the above)")
    elif plant["linearised"]:  # a vertical-plane vehicle: no closed form, its linearisation pitching alone
        lin, nom = plant["linearised"], plant["nominal"]
        lines.append("plant b / (s^2 + a1 s + a0), pitching alone (surge and heave held), linearised at the trim:")
        lines.append(f"  the fitted file                    b = {lin['b']:.6g}, a1 = {lin['a1']:.6g},"
                     f" a0 = {lin['a0']:.6g}")
        if nom:
            lines.append(f"  the starting vehicle               b = {nom['b']:.6g}, a1 = {nom['a1']:.6g},"
                         f" a0 = {nom['a0']:.6g}")
    units = {"pitch": ("deg", 180 / math.pi), "pitch_rate": ("deg/s", 180 / math.pi),
             "stern_plane_angle": ("deg", 180 / math.pi), "depth": ("m", 1.0), "surge_velocity": ("m/s", 1.0),
             "heave_velocity": ("m/s", 1.0)}

    def rms(values: dict) -> str:
        return ", ".join(f"{n} {values[n] * units[n][1]:.3g} {units[n][0]}" for n in values)

    lines.append(f"residuals (RMS, fitted windows): {rms(d['residual_rms'])}")
    if d["holdout_rms"]:
        lines.append(f"hold-out (last {w['holdout_s']:g} s, not fitted), RMS error: {rms(d['holdout_rms'])};"
                     f" the nominal vehicle's: {rms(d['holdout_rms_nominal'])}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from auvmj.commands._common import print_json
    from auvmj.errors import InputError
    from auvmj.outputs import check_output_dir, check_output_file
    from auvmj.plant import require_finite
    from auvmj.studies import identify as study
    from auvmj.studies.identify_data import parse_maps, read_record

    study.sysid()  # one line and exit 2 without the extra, before anything else
    out = None
    if args.out is not None:
        out = check_output_file(args.out, flag="--out", suffix=".xml", overwrite=args.overwrite)
    if args.report is not None:
        check_output_dir(args.report, flag="--report", create=False)
    holdout = require_finite("--holdout", args.holdout)
    window = require_finite("--window", args.window)
    if args.max_iterations is not None and args.max_iterations < 1:
        raise InputError(f"--max-iterations must be >= 1, got {args.max_iterations}")
    maps = parse_maps(args.map)
    vehicle = study.load_vehicle(args.vehicle, args.mode)
    for name in args.fit or []:
        vehicle.parameter(name)  # a name the vehicle does not have: one line before the data are read
    record = read_record(args.data, maps)
    options = {"window_s": window, "holdout_s": holdout}
    if args.max_iterations is not None:
        options["max_iterations"] = args.max_iterations
    if sys.stderr.isatty():  # a long fit (the latency's search) says where it is; never into a pipe or a file
        options["progress"] = lambda line: print(f"auvmj {NAME}: {line}", file=sys.stderr, flush=True)
    failed = None
    try:
        ident = study.identify(record, vehicle, args.fit, **options)
    except study.NotConvergedError as exc:
        ident, failed = exc.identification, exc
    result = ident.to_json()
    written = []
    if failed is None:
        if out is not None:
            written.append(str(study.write_vehicle(ident, out)))
        if args.report is not None:
            written += [str(p) for p in study.write_report(ident, check_output_dir(args.report, flag="--report"))]
    result["written"] = written
    if args.json:
        print_json(result, shape="identify")
    else:
        print(_report_text(result))
        if written:
            print("wrote " + ", ".join(written))
    if failed is not None:
        print(f"auvmj {NAME}: error: {failed} (nothing written)", file=sys.stderr)
        return 1
    return 0

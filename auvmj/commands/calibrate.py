"""``auvmj calibrate``: write the MuJoCo hull calibrated to a pitch model, then check the written file."""

from __future__ import annotations

import argparse
import math
import sys
import warnings

from auvmj.commands._common import add_plant_arguments, plant_from_arguments, print_json
from auvmj.vehicle.plausibility import report_lines

NAME = "calibrate"
HELP = (
    "calibrate the MuJoCo hull to a pitch model b/(s^2 + a1 s + a0), write its MJCF and check the file by"
    " linearising it (exit 1 if the check fails)"
)

# The issue's tolerances for the written file.
MAX_COEFFICIENT_ERROR = 0.005  # relative, each of b, a1, a0
MAX_MAGNITUDE_ERROR = 0.01  # relative, ideal mode, 0.1-10 rad/s
MAX_PHASE_ERROR_DEG = 1.0
FAILED_SUFFIX = ".failed-check.xml"  # where a written model that misses its tolerances is kept


def register(parser: argparse.ArgumentParser) -> None:
    add_plant_arguments(parser)
    parser.add_argument("--out", default="auv_pitch.xml", metavar="XML",
                        help="where to write the MJCF (.xml; default: %(default)s)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing file at --out")
    parser.add_argument("--mode", choices=("ideal", "realistic"), default="ideal",
                        help="servo model (default ideal)")
    parser.add_argument(
        "--timestep", type=str, default=None, metavar="S",
        help="physics timestep the file is calibrated for, s (default: 0.001; at most 0.01)",
    )
    parser.add_argument("--vehicle", default="paper", metavar="NAME",
                        help="paper (the only vehicle calibrated to an identified plant; any other is refused)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")


def _full_deflection(plant, vehicle, params) -> dict:
    from auvmj.vehicle.calibration import full_deflection_ratio, max_balanced_moment_nm

    ratio = full_deflection_ratio(plant, vehicle)
    loops = ratio > 1.0
    return {"ratio": ratio, "loops": loops, "max_holdable_pitch_rad": math.asin(min(1.0, ratio)),
            "max_balanced_moment_Nm": max_balanced_moment_nm(params)}


def _report(result: dict, params, plausibility) -> str:
    t, i = result["target"], result["identified"]
    lines = [
        f"wrote {result['mjcf']} (mode {result['mode']}, timestep {params.timestep * 1e3:g} ms)",
        f"  target      b = {t['b']:<10.6g} a1 = {t['a1']:<10.6g} a0 = {t['a0']:.6g}",
        f"  identified  b = {i['b']:<10.6g} a1 = {i['a1']:<10.6g} a0 = {i['a0']:.6g}",
        f"  coefficients within {result['max_rel_error'] * 100:.2g} % (limit {MAX_COEFFICIENT_ERROR * 100:g} %)",
    ]
    fr = result["frequency_response"]
    if fr is not None:
        lines.append(
            f"  command-to-pitch response 0.1-10 rad/s: magnitude within {fr['max_magnitude_error'] * 100:.2g} %"
            f" (limit {MAX_MAGNITUDE_ERROR * 100:g} %), phase within {fr['max_phase_error_deg']:.2g} deg"
            f" (limit {MAX_PHASE_ERROR_DEG:g} deg)"
        )
    lines += [
        f"  hull: BG = {params.bg_m * 1e3:.4g} mm, pitch inertia {params.pitch_inertia_kg_m2:.4g} kg m^2"
        f" (added {params.pitch_armature_kg_m2:.4g}), damping {params.pitch_damping_nms_per_rad:.4g} N m s/rad,"
        f" stern-plane moment {params.moment_gain_nm_per_rad:.4g} N m/rad",
        f"  valid timesteps: calibrated for {params.timestep * 1e3:g} ms; its stern-plane hinge is stable up to"
        f" {result['max_stable_timestep_s'] * 1e3:.3g} ms",
    ]
    full = result["full_deflection"]
    lines.append(
        f"  full deflection: |b/a0| delta_max = {full['ratio']:.3g}"
        + (" > 1: the plane overpowers the restoring moment and the hull loops" if full["loops"] else
           f": holds at most {math.degrees(full['max_holdable_pitch_rad']):.3g} deg of pitch")
        + f"; balances at most {full['max_balanced_moment_Nm']:.4g} N m of steady disturbance moment"
    )
    lines += report_lines(plausibility)
    lines.append("  check: " + ("passed" if result["passed"] else "FAILED"))
    return "\n".join(lines)


def _within_tolerances(found) -> bool:
    passed = found.max_rel_error <= MAX_COEFFICIENT_ERROR
    if found.max_magnitude_error is not None:
        passed = passed and found.max_magnitude_error <= MAX_MAGNITUDE_ERROR
        passed = passed and found.max_phase_error_deg <= MAX_PHASE_ERROR_DEG
    return passed


def run(args: argparse.Namespace) -> int:
    import os
    from pathlib import Path

    import mujoco

    from auvmj.errors import AuvmjWarning, InputError, PhysicsError
    from auvmj.outputs import check_output_file, deferred, output_error, temporary_file
    from auvmj.plant import require_finite
    from auvmj.vehicle.calibration import DEFAULT_TIMESTEP_S, TermError, build_model, follower_max_timestep_s
    from auvmj.vehicle.linearise import compare_with_plant
    from auvmj.vehicle.plausibility import plausibility_report

    if args.vehicle.endswith(".xml"):
        raise InputError(f"--vehicle {args.vehicle}: calibration solves the paper vehicle's hull terms for an "
                         "identified plant (--num, --den) and writes a vehicle file; a vehicle file has no [plant] to "
                         "calibrate to: it is a vehicle already (edit it, or fit it to a log with auvmj identify)")
    if args.vehicle != "paper":
        raise InputError(f"--vehicle {args.vehicle}: calibration solves the paper vehicle's hull terms for an "
                         "identified plant b/(s^2 + a1 s + a0); a vehicle of its own has its own hydrodynamics "
                         f"(auvmj vehicle {args.vehicle} prints its linear models)")
    out = check_output_file(args.out, flag="--out", suffix=".xml", overwrite=args.overwrite)
    # where a model that misses its check is kept: a user's file there is not replaced either
    check_output_file(out.with_name(out.stem + FAILED_SUFFIX), flag=f"--out {str(out)!r}: its failed-check file",
                      suffix=".xml", overwrite=args.overwrite)
    plant = plant_from_arguments(args, linear=False)  # build_model checks its own, physical, ranges
    timestep = DEFAULT_TIMESTEP_S if args.timestep is None else require_finite("--timestep", args.timestep)
    try:
        calibrated = build_model(plant, mode=args.mode, timestep=timestep)
    except TermError as exc:
        flag = {"b": "--num", "a1": "--den", "a0": "--den", "timestep": "--timestep"}[exc.term]
        raise InputError(f"{flag}: {exc}") from None
    full = _full_deflection(plant, calibrated.vehicle, calibrated.params)
    if full["loops"]:
        warnings.warn(
            f"|b/a0| delta_max = {full['ratio']:.3g} > 1: at full deflection the stern plane overpowers the"
            " restoring moment and the hull loops instead of settling (calibrated anyway: a real vehicle can be so)",
            AuvmjWarning, stacklevel=2,
        )
    plausibility = plausibility_report(calibrated.params, calibrated.vehicle)
    # The check reads the written file back: written to its own temporary file first, renamed to
    # --out only when the check passes (else to a side name that says so), so --out never holds a
    # model that failed its check.
    tmp = None
    try:
        with deferred():  # the temporary file is recorded before a signal can unwind
            fd, tmp = temporary_file(out)
        with os.fdopen(fd, "w") as f:
            f.write(calibrated.xml)
            f.flush()
            os.fsync(f.fileno())
        try:
            model = mujoco.MjModel.from_xml_path(str(tmp))
        except ValueError as exc:
            raise PhysicsError(f"MuJoCo rejected the written model for {out}: {exc}") from None
        found = compare_with_plant(model, plant)
        passed = _within_tolerances(found)
        written = out if passed else out.with_name(out.stem + FAILED_SUFFIX)
        os.replace(tmp, written)
        tmp = None
    except OSError as exc:
        raise output_error(out, exc, "the model") from None
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
    c = found.identified
    frequency = None
    if found.max_magnitude_error is not None:
        frequency = {"max_magnitude_error": found.max_magnitude_error, "max_phase_error_deg": found.max_phase_error_deg}
    result = {
        "mjcf": str(written),
        "mode": calibrated.mode,
        "target": {"b": plant.b, "a1": plant.a1, "a0": plant.a0},
        "identified": {"b": c.b, "a1": c.a1, "a0": c.a0},
        "max_rel_error": found.max_rel_error,
        "frequency_response": frequency,
        "timestep_s": calibrated.timestep,
        "max_stable_timestep_s": follower_max_timestep_s(calibrated.params),
        "full_deflection": full,
        "plausibility": [t.as_dict() for t in plausibility],
        "passed": passed,
    }
    if args.json:
        print_json(result, shape="calibrate")
    else:
        print(_report(result, calibrated.params, plausibility))
    if not passed:
        print(
            f"auvmj {NAME}: error: the written model misses its tolerances (see above); it was kept at {written} "
            f"for inspection, not written to {out}",
            file=sys.stderr,
        )
    return 0 if passed else 1

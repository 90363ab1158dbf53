"""Linear model against physical model: the five controllers on the paper's G(s) and on the MuJoCo hull.

Ideal mode (ideal servo, controller sampled at the physics rate) isolates the physical model itself;
it must agree with the linear metrics within :data:`TOLERANCES`. Realistic mode (the model card's
servo, a 100 Hz controller) reports its differences and attributes each one to a physical effect by
switching the effects on one at a time: sampling alone (ideal servo at the realistic rate), the servo
alone (realistic servo at the physics rate), and saturation of the stern plane; the servo's share is
split into its lag (linear: the sampled-data prediction, :mod:`auvmj.linear.sampled`) and its rate
limit (the rest). Each realistic row also has that prediction (``predicted``) beside the physics.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auvmj.linear.closed_loop import close_loop
from auvmj.linear.metrics import StepMetrics
from auvmj.plant import PAPER_PLANT
from auvmj.report import cell
from auvmj.sim.engines import DEFAULT_ENGINE, check_engine, run_episodes
from auvmj.sim.environment import REALISTIC_CONTROL_RATE_HZ
from auvmj.sim.episode import Episode, check_episode
from auvmj.sim.setup import DEFAULT_DURATION_S, EpisodeConfig, step_config, step_scenario
from auvmj.vehicle.calibration import MODES, check_mode
from controllers import CONTROLLER_IDS, Controller, make

COMPARED = ("overshoot_pct", "settling_time_s", "steady_state_error")
# Ideal-mode tolerances: overshoot in percentage points, settling time as a fraction of the linear
# value, steady-state error as a fraction of the step.
TOLERANCES = {"overshoot_pct": 0.3, "settling_time_s": 0.02, "steady_state_error": 0.002}
DEFAULT_AMPLITUDE_RAD = math.radians(1.0)


def metric_deltas(linear: StepMetrics, physical: StepMetrics) -> dict[str, float | None]:
    """physical - linear for each compared metric (None where either did not settle)."""
    return {key: _diff(getattr(physical, key), getattr(linear, key)) for key in COMPARED}


def within_tolerance(linear: StepMetrics, delta: dict[str, float | None]) -> bool:
    if any(v is None for v in delta.values()):
        return False
    return (
        abs(delta["overshoot_pct"]) <= TOLERANCES["overshoot_pct"]
        and abs(delta["settling_time_s"]) <= TOLERANCES["settling_time_s"] * linear.settling_time_s
        and abs(delta["steady_state_error"]) <= TOLERANCES["steady_state_error"]
    )


@dataclass
class FidelityRow:
    id: str
    mode: str
    linear: StepMetrics
    physical: StepMetrics
    delta: dict[str, float | None]
    within_tolerance: bool | None  # None in realistic mode: reported, not judged
    control_rate_hz: float
    saturated: bool
    log_path: Path | None
    causes: dict[str, list[str]] = field(default_factory=dict)
    effects: dict[str, dict[str, float | None]] = field(default_factory=dict)  # see effect_shares()
    predicted: StepMetrics | None = None  # realistic: the sampled-data linear prediction (auvmj.linear.sampled)
    signals: dict[str, np.ndarray] = field(default_factory=dict, repr=False)  # the physical run, per physics step
    controller: Controller | None = field(default=None, repr=False)  # None: the built-in of ``id``
    vehicle: dict | None = None  # a vehicle other than the paper's: its name, speed and linear model
    plant: object = field(default=None, repr=False)  # the linear model compared against (None: the paper's G(s))

    def to_json(self) -> dict:
        keep = COMPARED + ("rise_time_s", "peak_time_s", "itae", "peak_deflection", "settled", "final_value")

        def pick(m: StepMetrics) -> dict:
            d = m.to_dict()
            out = {k: d[k] for k in keep}
            if out["peak_deflection"] == math.inf:
                out["peak_deflection"] = None
            return out

        out = {
            "id": self.id,
            "mode": self.mode,
            "linear": pick(self.linear),
            "physical": pick(self.physical),
            "delta": dict(self.delta),
            "within_tolerance": self.within_tolerance,
            "control_rate_hz": self.control_rate_hz,
            "saturated": self.saturated,
            "log": None if self.log_path is None else str(self.log_path),
            "causes": {k: v for k, v in self.causes.items() if v},
            "effects": self.effects,
        }
        if self.vehicle is not None:
            out["vehicle"] = dict(self.vehicle)
        if self.predicted is not None:
            out["predicted"] = pick(self.predicted)
            out["physical_minus_predicted"] = metric_deltas(self.predicted, self.physical)
        return out


EFFECTS = ("sampling", "servo", "model")
# The servo's effect split: its lag (linear, from the sampled-data prediction) and its rate limit
# (the rest: nonlinear, only on the vehicle).
SERVO_PARTS = ("lag", "rate_limit")


def effect_shares(linear: StepMetrics, ideal: Episode, sampling_only: Episode, servo_only: Episode,
                  lag_only: StepMetrics | None = None, no_servo: StepMetrics | None = None) -> dict:
    """Each physical effect's change to each compared metric, on its own.

    ``sampling``: ideal servo at the realistic rate against the ideal run; ``servo``: the realistic
    servo at the physics rate against the ideal run; ``model``: the ideal run against the linear
    model. With the sampled-data predictions at the physics rate with the lag (``lag_only``) and
    without it (``no_servo``), the servo splits into ``lag`` (lag_only - no_servo, linear) and
    ``rate_limit`` (servo - lag: what the vehicle's servo does beyond its lag). None where a run did
    not settle.
    """
    runs = {"sampling": (sampling_only.metrics, ideal.metrics), "servo": (servo_only.metrics, ideal.metrics),
            "model": (ideal.metrics, linear)}
    out = {
        effect: {key: _diff(getattr(a, key), getattr(b, key)) for key in COMPARED} for effect, (a, b) in runs.items()
    }
    if lag_only is not None and no_servo is not None:
        out["lag"] = {key: _diff(getattr(lag_only, key), getattr(no_servo, key)) for key in COMPARED}
        out["rate_limit"] = {key: _diff(out["servo"][key], out["lag"][key]) for key in COMPARED}
    return out


def _attribute(linear: StepMetrics, realistic: Episode, shares: dict, limit_rad: float,
               effects_named: dict[str, str] | None = None) -> dict[str, list[str]]:
    """Name the physical effect behind each realistic-mode difference: the shares (see
    :func:`effect_shares`) of at least a tenth of the largest, with their signed size, and saturation
    whenever the command saturated. ``effects_named``: the effects to weigh and their names, in place of
    the paper vehicle's (a vehicle of its own: :data:`VEHICLE_EFFECTS`)."""
    names = {
        "sampling": f"sampling at {realistic.control_rate_hz:g} Hz with a zero-order hold",
        "servo": "servo lag and rate limit",
        "lag": "servo lag (linear: the sampled-data prediction)",
        "rate_limit": "servo rate limit (nonlinear)",
        "model": "the physical model itself (as in ideal mode)",
    }
    if effects_named is not None:
        names = {k: v.format(rate=realistic.control_rate_hz) for k, v in effects_named.items()}
    units = {"overshoot_pct": " pp", "settling_time_s": " s", "steady_state_error": ""}
    floors = {"overshoot_pct": 0.01, "settling_time_s": 1e-3, "steady_state_error": 1e-5}
    causes: dict[str, list[str]] = {}
    for key in COMPARED:
        total = _diff(getattr(realistic.metrics, key), getattr(linear, key))
        if total is None or abs(total) < floors[key]:
            causes[key] = []
            continue
        split = all(part in shares for part in SERVO_PARTS)
        effects = [e for e in EFFECTS if not (split and e == "servo")] + (list(SERVO_PARTS) if split else [])
        if effects_named is not None:
            effects = list(effects_named)
        parts = [(effect, shares[effect][key]) for effect in effects if shares[effect][key] is not None]
        scale = max([abs(total)] + [abs(v) for _, v in parts])
        found = [
            f"{names[effect]} ({v:+.3g}{units[key]})"
            for effect, v in sorted(parts, key=lambda ev: -abs(ev[1]))
            if abs(v) >= max(floors[key], 0.1 * scale)
        ]
        if realistic.saturated:
            found.append(f"stern plane saturated at +-{math.degrees(limit_rad):.3g} deg")
        causes[key] = found or ["the effects together (no single one accounts for it)"]
    return causes


def _diff(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else float(a - b)


def run_fidelity(
    *,
    amplitude_rad: float = DEFAULT_AMPLITUDE_RAD,
    modes: Sequence[str] = MODES,
    controller_ids: Sequence[str | Controller] = CONTROLLER_IDS,
    duration_s: float = DEFAULT_DURATION_S,
    log_dir: str | Path | None = "logs",
    realistic_rate_hz: float = REALISTIC_CONTROL_RATE_HZ,
    attribute: bool = True,
    engine: str = DEFAULT_ENGINE,
    threads: int | None = None,
    progress: Callable[[float], None] | None = None,
    vehicle: str = "paper",
    cruise_speed_m_s: float | None = None,
) -> list[FidelityRow]:
    """Every run the report needs, on ``engine`` (all of them in one batch by default), for each
    controller of ``controller_ids`` (ids or :class:`Controller` objects, e.g. a user's; a repeated
    id runs once) in each mode of ``modes``.

    Everything is checked before the first run: the modes, and every episode the study will run (the
    attribution runs too) with :func:`~auvmj.sim.episode.check_episode` (its errors name the fields;
    the command renames them to its flags).

    ``vehicle`` (and ``cruise_speed_m_s``): a vehicle other than the paper's (``remus100``) is compared
    with its own linear model (:func:`run_vehicle_fidelity`).
    """
    from auvmj.vehicle.calibration import CalibratedModel, build_model

    files = {}
    if vehicle.endswith(".xml") and cruise_speed_m_s is None:  # a vehicle file: the paper's kind runs as the paper's
        from auvmj.sim.setup import vehicle_model

        for mode in modes:
            check_mode(mode)
        files = {mode: vehicle_model(vehicle, None, mode) for mode in dict.fromkeys(modes)}
        if not all(isinstance(m, CalibratedModel) for m in files.values()):
            files = {}
    if (vehicle != "paper" or cruise_speed_m_s is not None) and not files:
        return run_vehicle_fidelity(
            vehicle, cruise_speed_m_s, amplitude_rad=amplitude_rad, modes=modes, controller_ids=controller_ids,
            duration_s=duration_s, log_dir=log_dir, realistic_rate_hz=realistic_rate_hz, attribute=attribute,
            engine=engine, threads=threads, progress=progress)
    for mode in modes:
        check_mode(mode)
    check_engine(engine)
    modes = tuple(dict.fromkeys(modes))
    built = [make(c) if isinstance(c, str) else c for c in controller_ids]
    first: dict[str, Controller] = {}
    for c in built:
        first.setdefault(c.id, c)  # a repeated id runs once, as first given
    controllers: list[Controller] = list(first.values())
    # a hinge file has one mode: no twin in the other to attribute the realistic differences with
    attribute = attribute and not files
    needed = set(modes) | ({"ideal", "realistic"} if attribute and "realistic" in modes else set())
    models = files or {mode: build_model(mode=mode) for mode in sorted(needed)}
    plant = PAPER_PLANT if not files else next(iter(files.values())).plant  # a file's own linear model
    suffix = "" if not files else f"_{next(iter(files.values())).name}"
    # One list of runs: the reported one per (mode, controller), then what the attribution needs.
    runs: dict[tuple[str, str], EpisodeConfig] = {}
    logs: dict[tuple[str, str], Path | None] = {}
    rate = {"ideal": None, "realistic": realistic_rate_hz}
    log_dir = None if log_dir is None else Path(log_dir)
    for mode in modes:
        for c in controllers:
            runs[mode, c.id] = step_config(c, amplitude_rad, duration_s=duration_s, mode=mode,
                                           control_rate_hz=rate[mode])
            logs[mode, c.id] = None if log_dir is None else log_dir / f"{c.id}_{mode}{suffix}.mcap"
    if attribute and "realistic" in modes:
        physics_rate = 1.0 / models["realistic"].timestep
        ideal = step_scenario(amplitude_rad, duration_s=duration_s, mode="ideal")
        for c in controllers:  # the ideal run, then one change at a time: the control rate, the servo
            runs.setdefault(("ideal", c.id), EpisodeConfig(c, ideal))
            runs["sampling", c.id] = EpisodeConfig(c, dataclasses.replace(ideal, control_rate_hz=realistic_rate_hz))
            runs["servo", c.id] = EpisodeConfig(c, dataclasses.replace(ideal, mode="realistic",
                                                                       control_rate_hz=physics_rate))
    keys = list(runs)
    for k in keys:  # every episode, before the first runs or a directory is made
        check_episode(runs[k], models[runs[k].mode])
    linear_of = {c.id: close_loop(plant, c).metrics(amplitude=amplitude_rad) for c in controllers}
    if log_dir is not None:  # made, and every log name checked, before the first run
        from auvmj.outputs import check_output_dir
        from auvmj.runlog.write import check_log_path

        check_output_dir(log_dir, flag="log directory")
        for path in logs.values():
            check_log_path(path, overwrite=True)
    episodes = dict(zip(keys, run_episodes(
        [runs[k] for k in keys], models=[models[runs[k].mode] for k in keys], engine=engine, threads=threads,
        log_paths=[logs.get(k) for k in keys], overwrite=True, progress=progress,  # the names it gives itself
    )))
    rows: list[FidelityRow] = []
    predict = _predictor(models["realistic"], amplitude_rad, duration_s) if "realistic" in modes else None
    for mode in modes:
        for c in controllers:
            ep = episodes[mode, c.id]
            linear = linear_of[c.id]
            delta = metric_deltas(linear, ep.metrics)
            row = FidelityRow(
                id=c.id, mode=mode, linear=linear, physical=ep.metrics, delta=delta,
                within_tolerance=within_tolerance(linear, delta) if mode == "ideal" else None,
                control_rate_hz=ep.control_rate_hz, saturated=ep.saturated, log_path=ep.log_path,
                signals=ep.signals, controller=c, **({"plant": plant} if files else {}),
            )
            if mode == "realistic":
                row.predicted = predict(c, realistic_rate_hz, True)
            if mode == "realistic" and attribute:
                physics_rate = 1.0 / models["realistic"].timestep
                row.effects = effect_shares(linear, episodes["ideal", c.id], episodes["sampling", c.id],
                                            episodes["servo", c.id], lag_only=predict(c, physics_rate, True),
                                            no_servo=predict(c, physics_rate, False))
                row.causes = _attribute(linear, ep, row.effects, models["realistic"].deflection_limit_rad)
            rows.append(row)
    return rows


def _predictor(model, amplitude_rad: float, duration_s: float):
    """``predict(controller, rate_hz, lag)``: the sampled-data linear prediction on ``model``'s grid
    (:mod:`auvmj.linear.sampled`), with the hull stepped the way the vehicle steps it (its calibrated
    coefficients in MuJoCo's implicitfast step) and the deflection clamp; the servo lag and the
    realistic stern plane's one-step command delay if ``lag``."""
    from auvmj.linear.sampled import predicted_metrics
    from auvmj.sim.environment import substeps
    from auvmj.vehicle.calibration import sampled_pitch_model

    dt, co = model.timestep, model.params.coefficients
    hull = sampled_pitch_model(co.a1, co.a0, co.b, dt)
    tau = model.vehicle.servo.time_constant_s
    delay = model.params.command_delay_steps

    def predict(controller: Controller, rate_hz: float, lag: bool) -> StepMetrics:
        return predicted_metrics(controller, amplitude_rad, duration_s=duration_s,
                                 control_period_s=substeps(rate_hz, dt) * dt, sample_s=dt,
                                 servo_time_constant_s=tau if lag else 0.0, limit_rad=model.deflection_limit_rad,
                                 hull_step=hull, command_delay_samples=delay if lag else 0)

    return predict



# A vehicle of its own has no ideal mode to switch the effects off in: each realistic-mode difference from
# its own linear model is split by the sampled-data predictions (linear, auvmj.linear.vehicle_loop) and
# what the physical run does beyond them.
VEHICLE_EFFECTS = {
    "sampling": "sampling at {rate:g} Hz, zero-order hold and deflection clamp (linear prediction without the lag)",
    "lag": "servo lag (linear: the sampled-data prediction)",
    "model": "the vehicle beyond its linear model (nonlinear hydrodynamics, speed change, servo rate limit)",
}


def vehicle_effect_shares(linear: StepMetrics, no_lag: StepMetrics, predicted: StepMetrics,
                          physical: StepMetrics) -> dict:
    """Each effect's change to each compared metric on a vehicle of its own: ``sampling`` (the prediction at
    the control rate without the servo lag against the continuous linear loop), ``lag`` (the prediction with
    the lag against the one without) and ``model`` (the physical run against the prediction with the lag:
    what the linear model leaves out). The three add up to physical - linear. None where one did not settle."""
    pairs = {"sampling": (no_lag, linear), "lag": (predicted, no_lag), "model": (physical, predicted)}
    return {effect: {key: _diff(getattr(a, key), getattr(b, key)) for key in COMPARED}
            for effect, (a, b) in pairs.items()}


def run_vehicle_fidelity(
    vehicle: str,
    cruise_speed_m_s: float | None,
    *,
    amplitude_rad: float = DEFAULT_AMPLITUDE_RAD,
    modes: Sequence[str] = ("realistic",),
    controller_ids: Sequence[str | Controller] = CONTROLLER_IDS,
    duration_s: float = DEFAULT_DURATION_S,
    log_dir: str | Path | None = "logs",
    realistic_rate_hz: float = REALISTIC_CONTROL_RATE_HZ,
    attribute: bool = True,
    engine: str = DEFAULT_ENGINE,
    threads: int | None = None,
    progress: Callable[[float], None] | None = None,
) -> list[FidelityRow]:
    """:func:`run_fidelity` on a vehicle of its own (``remus100``, at ``cruise_speed_m_s``): each controller
    in realistic mode (the only one such a vehicle has) against the vehicle's own linear model
    (``model.plant``, from the MuJoCo linearisation at trim): the continuous closed loop (``linear``), its
    sampled-data prediction with the servo lag, zero-order hold and Tustin controller at the control rate
    (``predicted``, :mod:`auvmj.linear.vehicle_loop`) and the physical run. Gains unstable on the vehicle's
    linear model are refused (the check of :func:`~auvmj.sim.episode.check_episode`)."""
    from auvmj.linear.vehicle_loop import predicted_metrics
    from auvmj.sim.environment import substeps
    from auvmj.sim.setup import vehicle_model

    for mode in modes:
        check_mode(mode)
    check_engine(engine)
    models = {mode: vehicle_model(vehicle, cruise_speed_m_s, mode) for mode in dict.fromkeys(modes)}
    model = models["realistic"]
    first: dict[str, Controller] = {}
    for c in (make(c) if isinstance(c, str) else c for c in controller_ids):
        first.setdefault(c.id, c)
    controllers = list(first.values())
    configs = [step_config(c, amplitude_rad, duration_s=duration_s, mode="realistic",
                           control_rate_hz=realistic_rate_hz) for c in controllers]
    for config in configs:  # every episode, before the first runs or a directory is made
        check_episode(config, model)
    linear_of = {c.id: close_loop(model.plant, c).metrics(amplitude=amplitude_rad) for c in controllers}
    log_dir = None if log_dir is None else Path(log_dir)
    logs = [None if log_dir is None else log_dir / f"{c.id}_realistic_{model.name}.mcap" for c in controllers]
    if log_dir is not None:
        from auvmj.outputs import check_output_dir
        from auvmj.runlog.write import check_log_path

        check_output_dir(log_dir, flag="log directory")
        for path in logs:
            check_log_path(path, overwrite=True)
    episodes = run_episodes(configs, models=[model] * len(configs), engine=engine, threads=threads,
                            log_paths=logs, overwrite=True, progress=progress)
    dt = model.timestep
    period = substeps(realistic_rate_hz, dt) * dt
    tau = model.vehicle.servo.time_constant_s
    about = {"name": model.name, "cruise_speed_m_s": model.vehicle.forward_speed_m_s, "linear_model": str(model.plant),
             "trim_pitch_rad": model.trim_pitch_rad, "trim_plane_rad": model.trim_plane_rad}

    def predict(c: Controller, lag: bool) -> StepMetrics:
        return predicted_metrics(c, amplitude_rad, model.plant, duration_s=duration_s, control_period_s=period,
                                 sample_s=dt, servo_time_constant_s=tau if lag else 0.0,
                                 limit_rad=model.deflection_limit_rad)

    rows = []
    for c, ep in zip(controllers, episodes):
        linear = linear_of[c.id]
        row = FidelityRow(
            id=c.id, mode="realistic", linear=linear, physical=ep.metrics, delta=metric_deltas(linear, ep.metrics),
            within_tolerance=None, control_rate_hz=ep.control_rate_hz, saturated=ep.saturated, log_path=ep.log_path,
            signals=ep.signals, controller=c, predicted=predict(c, True), vehicle=about, plant=model.plant,
        )
        if attribute:
            row.effects = vehicle_effect_shares(linear, predict(c, False), row.predicted, ep.metrics)
            row.causes = _attribute(linear, ep, row.effects, model.deflection_limit_rad, VEHICLE_EFFECTS)
        rows.append(row)
    return rows


# The report's columns: (header, width). Every cell is right-aligned in its width and cells are
# separated by a space, so a missing value ("unsettled", "n/a") never runs into its neighbour.
_COLUMNS = (("OS lin %", 9), ("OS phys", 9), ("dOS pp", 8), ("Ts lin s", 9), ("Ts phys", 9), ("dTs %", 8),
            ("ess lin", 9), ("ess phys", 9), ("de_ss", 9))


def format_report(rows: list[FidelityRow], amplitude_rad: float) -> str:
    header = f"{'mode':<10}{'id':<7}" + " ".join(f"{h:>{w}}" for h, w in _COLUMNS) + "  result"
    own = next((r for r in rows if r.vehicle is not None), None)
    what = (f"Fidelity: linear model G(s) = {PAPER_PLANT} against the MuJoCo hull" if own is None else
            f"Fidelity: {own.vehicle['name']} at {own.vehicle['cruise_speed_m_s']:g} m/s against its own linear "
            f"model (MuJoCo linearisation at trim) {own.plant}")
    lines = [
        f"{what}, {math.degrees(amplitude_rad):g} deg step ({amplitude_rad:.5g} rad)",
        f"ideal-mode tolerances: |dOS| <= {TOLERANCES['overshoot_pct']} pp, |dTs| <= "
        f"{100 * TOLERANCES['settling_time_s']:g} % of linear, |de_ss| <= {TOLERANCES['steady_state_error']}",
        "",
        header,
    ]
    if own is not None:  # realistic mode only: nothing is judged against the tolerances
        lines[1] = "realistic mode only (a vehicle of its own has no ideal mode): differences reported, not judged"
    for r in rows:
        lin, phy, d = r.linear, r.physical, r.delta
        dts = None if d["settling_time_s"] is None else 100.0 * d["settling_time_s"] / lin.settling_time_s
        result = {True: "ok", False: "OUT OF TOLERANCE", None: "reported"}[r.within_tolerance]
        cells = (
            cell(lin.overshoot_pct, ".3f"), cell(phy.overshoot_pct, ".3f"), cell(d["overshoot_pct"], "+.3f"),
            cell(lin.settling_time_s, ".4f", "unsettled"), cell(phy.settling_time_s, ".4f", "unsettled"),
            cell(dts, "+.2f"),
            cell(lin.steady_state_error, ".5f"), cell(phy.steady_state_error, ".5f"),
            cell(d["steady_state_error"], "+.5f"),
        )
        lines.append(f"{r.mode:<10}{r.id:<7}" + " ".join(f"{c:>{w}}" for c, (_, w) in zip(cells, _COLUMNS))
                     + f"  {result}")
    causes = [r for r in rows if r.causes]
    if causes:
        lines += ["", "Realistic mode: what causes each difference (effects switched on one at a time):"]
        names = {"overshoot_pct": "overshoot", "settling_time_s": "settling time", "steady_state_error": "e_ss"}
        for r in causes:
            for key in COMPARED:
                if r.causes.get(key):
                    lines.append(f"  {r.id} {names[key]}: " + "; ".join(r.causes[key]))
    predicted = [r for r in rows if r.predicted is not None]
    if predicted:
        lines += ["", "Realistic mode against its linear prediction (sampled-data: servo lag, zero-order hold, Tustin "
                  "controller, deflection clamp; no rate limit):"]
        for r in predicted:
            p, f = r.predicted, r.physical
            lines.append(f"  {r.id:<6} overshoot predicted {cell(p.overshoot_pct, '.3f')} %, physical "
                         f"{cell(f.overshoot_pct, '.3f')} %; settling time predicted "
                         f"{cell(p.settling_time_s, '.4f', 'unsettled')} s, physical "
                         f"{cell(f.settling_time_s, '.4f', 'unsettled')} s")
    sized = [r for r in rows if r.effects]
    if sized:
        lines += ["", "Each effect on its own (overshoot pp, settling time s):" if own is None else
                  "Each effect (sampling: prediction without lag - linear; lag; model: physical - prediction; "
                  "overshoot pp, settling time s):"]
        for r in sized:
            parts = []
            for effect in (tuple(VEHICLE_EFFECTS) if r.vehicle is not None
                           else EFFECTS + tuple(p for p in SERVO_PARTS if p in r.effects)):
                e = r.effects[effect]
                parts.append(f"{effect} {cell(e['overshoot_pct'], '+.3f')} pp, {cell(e['settling_time_s'], '+.3f')} s")
            lines.append(f"  {r.id:<6} " + "; ".join(parts))
    logs = [r.log_path for r in rows if r.log_path is not None]
    if logs:
        where = f"{len(logs)} MCAP files in {logs[0].parent}/"
        lines += ["", f"logs: {where} (open in Foxglove with layouts/auvmj_layout.json)"]
    return "\n".join(lines)


def plot_fidelity(rows: list[FidelityRow], path: str | Path, amplitude_rad: float, window_s: float = 6.0) -> Path:
    """A PNG with one row per controller: pitch (linear, ideal, realistic) and stern-plane command."""
    from auvmj.report import pyplot

    plt = pyplot()

    from auvmj.linear.plotting import save_png
    from auvmj.linear.response import tf_step

    ids = list(dict.fromkeys(r.id for r in rows))
    fig, axes = plt.subplots(len(ids), 2, figsize=(11, 2.3 * len(ids) + 0.6), squeeze=False, sharex=True)
    deg = math.degrees(1.0)
    n = 3001
    dt = window_s / (n - 1)
    t = np.arange(n) * dt
    given = {r.id: r.controller for r in rows if r.controller is not None}
    for (ax_theta, ax_delta), cid in zip(axes, ids):
        c = given.get(cid) or make(cid)
        plant = next((r.plant for r in rows if r.id == cid and r.plant is not None), PAPER_PLANT)
        loop = close_loop(plant, c)
        theta_lin = deg * amplitude_rad * tf_step(loop.theta_num, loop.den, dt, n)
        own_label = "linear G(s)" if plant is PAPER_PLANT else "linear (own model)"
        ax_theta.plot(t, theta_lin, "k--", lw=1.2, label=own_label)
        shown = c.realisable()
        cmd = close_loop(plant, shown)
        ax_delta.plot(t, deg * amplitude_rad * tf_step(cmd.delta_num, cmd.den, dt, n), "k--", lw=1.2, label="linear")
        for r in rows:
            if r.id != cid or not r.signals:
                continue
            s = r.signals
            keep = s["t"] <= window_s
            label = f"MuJoCo {r.mode} ({r.control_rate_hz:g} Hz)"
            ax_theta.plot(s["t"][keep], deg * s["theta"][keep], lw=1.0, label=label)
            ax_delta.plot(s["t"][keep], deg * s["delta_cmd"][keep], lw=1.0, label=f"{r.mode} command")
            if r.mode == "realistic":
                ax_delta.plot(s["t"][keep], deg * s["delta"][keep], lw=1.0, ls=":", label="realistic plane angle")
        ax_theta.axhline(deg * amplitude_rad, color="0.7", lw=0.8)
        ax_theta.set_ylabel(f"{cid}\npitch (deg)")
        ax_delta.set_ylabel("stern plane (deg)")
        ax_theta.grid(alpha=0.3)
        ax_delta.grid(alpha=0.3)
    axes[0, 0].set_title(f"pitch, {math.degrees(amplitude_rad):g} deg step")
    axes[0, 1].set_title("stern-plane command and angle")
    axes[0, 0].legend(fontsize=7, loc="lower right")
    axes[0, 1].legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    axes[-1, 1].set_xlabel("time (s)")
    return save_png(fig, path, dpi=110)

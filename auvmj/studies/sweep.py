"""How far a controller's linear predictions carry: one controller, a range of step amplitudes.

The linear metrics do not depend on the amplitude; the vehicle's do, once the stern plane reaches
its limit (the transient first, then, beyond the largest holdable pitch, the steady state) and, with
integral action, once the integrator winds up against the stop.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from auvmj.errors import InputError
from auvmj.linear.closed_loop import close_loop
from auvmj.linear.metrics import StepMetrics
from auvmj.report import cell
from auvmj.sim.engines import DEFAULT_ENGINE, check_engine, run_episodes
from auvmj.sim.episode import SaturationWarning, check_episode
from auvmj.sim.setup import DEFAULT_DURATION_S, step_config
from auvmj.studies.fidelity import COMPARED, metric_deltas
from controllers import Controller


@dataclass
class SweepRow:
    amplitude_rad: float
    linear: StepMetrics
    physical: StepMetrics
    delta: dict[str, float | None]
    saturated: bool
    holdable: bool
    signals: dict = field(default_factory=dict, repr=False)  # the episode's recorded signals (for the plot)

    def to_json(self) -> dict:
        return {
            "amplitude_rad": self.amplitude_rad,
            "amplitude_deg": math.degrees(self.amplitude_rad),
            "holdable": self.holdable,
            "saturated": self.saturated,
            "linear": {k: getattr(self.linear, k) for k in COMPARED},
            "physical": {k: getattr(self.physical, k) for k in COMPARED + ("peak_deflection", "settled")},
            "delta": dict(self.delta),
        }


def amplitude_sweep(
    controller: Controller,
    amplitudes_rad: Sequence[float],
    *,
    mode: str = "realistic",
    duration_s: float = DEFAULT_DURATION_S,
    anti_windup: bool = True,
    engine: str = DEFAULT_ENGINE,
    threads: int | None = None,
    progress: Callable[[float], None] | None = None,
    vehicle: str = "paper",
    cruise_speed_m_s: float | None = None,
) -> list[SweepRow]:
    """One episode per amplitude on ``engine`` (one batch by default), each beside the linear metrics.

    Every episode is checked before the first runs (:func:`~auvmj.sim.episode.check_episode`; its
    errors name the fields, which the command renames to its flags). ``vehicle`` and ``cruise_speed_m_s``:
    the vehicle (:func:`auvmj.sim.setup.vehicle_model`); each one's linear metrics are of its own linear model
    (``model.plant``); every vehicle runs on ``engine``, from its trim."""
    from auvmj.sim.setup import vehicle_model

    check_engine(engine)
    if not amplitudes_rad:
        raise InputError("give at least one amplitude")
    model = vehicle_model(vehicle, cruise_speed_m_s, mode)
    largest = largest_holdable_pitch_rad(model)
    configs = [step_config(controller, a, duration_s=duration_s, mode=mode, anti_windup=anti_windup)
               for a in amplitudes_rad]
    for config in configs:  # every step before the first run
        check_episode(config, model)
    linear = close_loop(model.plant, controller)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SaturationWarning)  # the table says which are holdable
        episodes = run_episodes(configs, models=[model] * len(configs), engine=engine, threads=threads,
                                progress=progress)
    rows = []
    for a, ep in zip(amplitudes_rad, episodes):
        lin = linear.metrics(amplitude=a)
        rows.append(SweepRow(a, lin, ep.metrics, metric_deltas(lin, ep.metrics), ep.saturated, abs(a) <= largest,
                             signals=ep.signals))
    return rows


def largest_holdable_pitch_rad(model) -> float:
    """The largest pitch ``model`` holds in steady state at its plane's stop (rad): a vehicle of its own says
    (:meth:`auvmj.vehicle.registry.VehicleModel.max_holdable_pitch_rad`), the paper's from its calibration."""
    own = getattr(model, "max_holdable_pitch_rad", None)
    if own is not None:
        return own()
    from auvmj.vehicle.calibration import max_holdable_pitch_rad

    return max_holdable_pitch_rad(model)


def plot_sweep(rows: list[SweepRow], controller: Controller, path: str | Path, *, plant, mode: str,
               limit_rad: float, largest_rad: float) -> Path:
    """A PNG: each step's pitch over its amplitude beside the linear response on ``plant`` (which
    every amplitude shares), and each step's stern-plane command against the deflection limit."""
    from auvmj.report import pyplot

    plt = pyplot()
    import numpy as np

    from auvmj.linear.plotting import save_png
    from auvmj.linear.response import tf_step

    deg = math.degrees(1.0)
    fig, (ax_theta, ax_delta) = plt.subplots(1, 2, figsize=(12, 4.4), sharex=True)
    t_end = max(float(r.signals["t"][-1]) for r in rows)
    n = 3001
    dt = t_end / (n - 1)
    t = np.arange(n) * dt
    loop = close_loop(plant, controller)
    ax_theta.plot(t, tf_step(loop.theta_num, loop.den, dt, n), "k--", lw=1.2, label="linear G(s), any step")
    command = close_loop(plant, controller.realisable())
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, len(rows)))
    for r, colour in zip(rows, colours):
        s, a = r.signals, r.amplitude_rad
        label = f"{math.degrees(a):g} deg" + ("" if r.holdable else ", not holdable") + (", saturated" if r.saturated else "")
        ax_theta.plot(s["t"], s["theta"] / a, color=colour, lw=1.1, label=label)
        ax_delta.plot(s["t"], deg * s["delta_cmd"], color=colour, lw=1.1, label=label)
        ax_delta.plot(t, deg * a * tf_step(command.delta_num, command.den, dt, n), color=colour, lw=0.8, ls="--")
    ax_theta.axhline(1.0, color="0.7", lw=0.8)
    for sign in (1, -1):
        ax_delta.axhline(sign * deg * limit_rad, color="r", lw=0.8, ls=":")
    ax_theta.set_ylabel("pitch / step amplitude")
    ax_delta.set_ylabel("stern-plane command (deg)")
    ax_theta.set_title(f"{controller.id}, {mode} mode (largest holdable pitch {deg * largest_rad:.3g} deg)", fontsize=10)
    ax_delta.set_title(f"command (dashed: linear; dotted: the {deg * limit_rad:.3g} deg limit)", fontsize=10)
    for ax in (ax_theta, ax_delta):
        ax.grid(alpha=0.3)
        ax.set_xlabel("time (s)")
    ax_theta.legend(fontsize=7, loc="lower right")
    return save_png(fig, path, dpi=110)


def format_sweep(rows: list[SweepRow], controller: Controller, mode: str, largest_rad: float) -> str:
    lin = rows[0].linear
    lines = [
        f"{controller.describe()}, {mode} mode; largest holdable pitch {math.degrees(largest_rad):.3g} deg",
        f"linear model (any amplitude): overshoot {cell(lin.overshoot_pct, '.3f')}{'' if lin.overshoot_pct is None else ' %'}, settling "
        f"{lin.describe_settling()}, "
        f"e_ss {lin.steady_state_error:.5f}",
        "",
        f"{'step deg':>8}  {'holdable':>8} {'saturated':>9}  {'OS %':>8} {'dOS pp':>8}  {'Ts s':>9} {'dTs %':>8}  "
        f"{'e_ss':>8}  {'peak cmd deg':>12}",
    ]
    for r in rows:
        p, d = r.physical, r.delta
        ts = "unsettled" if p.settling_time_s is None else f"{p.settling_time_s:9.4f}"
        dts = "n/a" if d["settling_time_s"] is None else f"{100 * d['settling_time_s'] / r.linear.settling_time_s:+8.2f}"
        os_ = cell(p.overshoot_pct, "8.3f")
        dos = cell(d["overshoot_pct"], "+8.3f")
        lines.append(
            f"{math.degrees(r.amplitude_rad):8.3g}  {('yes' if r.holdable else 'NO'):>8} "
            f"{('yes' if r.saturated else 'no'):>9}  {os_:>8} {dos:>8}  {ts:>9} {dts:>8}  "
            f"{cell(p.steady_state_error, '8.4f')}  {math.degrees(p.peak_deflection):12.2f}"
        )
    return "\n".join(lines)

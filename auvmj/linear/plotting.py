"""Pictures of the linear study: the five step responses and their stern-plane commands (Fig. 9)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from auvmj.linear.closed_loop import close_loop
from auvmj.linear.response import tf_step
from auvmj.plant import PitchPlant
from controllers import Controller


def plot_step_responses(
    plant: PitchPlant,
    controllers: Sequence[Controller],
    path: str | Path,
    *,
    window_s: float = 6.0,
    samples: int = 3001,
) -> Path:
    """Write a PNG like the paper's Fig. 9, with the stern-plane command of each loop underneath.

    A controller whose command is improper (the ideal PD's impulse) is drawn with its realisable form
    (the PD's derivative filter), and the legend says so.
    """
    from auvmj.report import pyplot

    plt = pyplot()

    path = Path(path)
    dt = window_s / (samples - 1)
    t = np.arange(samples) * dt
    fig, (ax_theta, ax_delta) = plt.subplots(2, 1, figsize=(10, 7), sharex=True, height_ratios=[3, 2])
    ax_theta.axhline(1.0, color="0.6", lw=0.8, ls="--", label="reference")
    for c in controllers:
        loop = close_loop(plant, c)
        ax_theta.plot(t, tf_step(loop.theta_num, loop.den, dt, samples), label=c.title)
        shown = c
        if np.trim_zeros(loop.delta_num, "f").size > np.trim_zeros(loop.den, "f").size:
            shown = c.realisable()
        cmd = close_loop(plant, shown)
        label = c.title if shown is c else f"{c.title} (derivative filter N = {shown.params()['N']:g})"
        ax_delta.plot(t, tf_step(cmd.delta_num, cmd.den, dt, samples), label=label)
    ax_theta.set_ylabel("pitch angle theta (rad)")
    ax_theta.set_title(f"Unit-step response, G(s) = {plant}")
    # legends beside the axes, never over a curve
    ax_theta.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    ax_theta.grid(alpha=0.3)
    ax_delta.set_ylabel("stern-plane command (rad)")
    ax_delta.set_xlabel("time (s)")
    ax_delta.grid(alpha=0.3)
    ax_delta.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    return save_png(fig, path, dpi=120)


def save_png(fig, path: str | Path, *, dpi: int, tight: bool = False) -> Path:
    """Write ``fig`` to ``path`` atomically (a reader never sees half a PNG) and close it. ``tight``: the
    canvas grown or cut to every artist drawn (``bbox_inches="tight"``), for legends placed outside the axes,
    which ``tight_layout`` leaves out."""
    import matplotlib.pyplot as plt

    from auvmj.outputs import atomic_write

    path = Path(path)
    fig.tight_layout()
    extra = {"bbox_inches": "tight", "pad_inches": 0.1} if tight else {}
    try:
        return atomic_write(path, lambda f: fig.savefig(f, dpi=dpi, format="png", **extra), what="the plot")
    finally:
        plt.close(fig)

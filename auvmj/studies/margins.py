"""Loop margins, linear against physical: the loop broken at the stern-plane command.

Linear: :mod:`auvmj.linear.loop` (the sampled-data L = C_theta P of the mode, its margins).

Physical: the classical loop-breaking measurement on the MuJoCo vehicle in closed loop. A small sine
d_k = a sin(w k T) is added to the controller's output u_c at every control step (the batched
engine's ``exogenous`` seam writes it into the held command), so the plant gets u = u_c + d. Once the
transient has decayed, a single-bin Fourier fit over whole periods of the two signals gives
U_c(w) and U(w), and L(jw) = -U_c / U. Every frequency is one episode of one batch.

- Frequencies: each linear crossover times :data:`CROSSOVER_FACTORS` (so the interpolation brackets
  it closely), plus a log grid for the vector margin; each is rounded to a whole number of control
  steps per period, w = 2 pi / (P T), so the fit spans whole periods exactly.
- Transient: the fit starts after ln(1e4) / sigma, sigma being the slowest closed-loop decay rate of
  the linear loop (the injection excites every closed-loop pole, cancelled ones included).
- Amplitude: :data:`DEFAULT_INJECTION_RAD` = 1e-3 rad (0.057 deg). It is checked, not assumed: the
  largest change of the plant's command u between control steps must stay below the servo's rate
  limit times the physics timestep (MuJoCo's ``slewmax`` acts on each physics step, so this is the
  strict form of "rate limit times the step"), and |u| below the deflection limit.
- The reference stays at zero: the episode's step comes after the last sample used.

Margins from the measured L are :func:`auvmj.linear.loop.margins_from_response` (interpolation in
log w); python-control's ``disk_margins`` takes no measured responses, so the physical side has the
vector margin min |1 + L| over the measured frequencies instead. Ideal mode is judged against the
linear loop with :data:`TOLERANCES`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from auvmj.defaults import DEFAULT_INJECTION_RAD, MIN_INJECTION_RAD
from auvmj.errors import InputError
from auvmj.linear.loop import Margins, closed_loop_decay_rate, frequency_response, linear_margins, loop_transfer
from auvmj.plant import PitchPlant
from auvmj.report import cell
from auvmj.sim.environment import check_mode, default_control_rate_hz, substeps

CROSSOVER_FACTORS = (0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.25)
# Around a phase crossover far above the gain crossover (PD-I's, at 134 rad/s where |L| ~ 1e-3) the
# vehicle's integrator adds phase the zero-order-hold model does not have, so the grid reaches wider.
WIDE_FACTORS = (1.5, 2.0, 3.0)
GRID_RAD_S = (0.5, 30.0)  # the log grid's ends (rad/s), capped at a third of the Nyquist frequency
GRID_POINTS = 7
FIT_PERIODS = 2  # whole periods in the Fourier fit
MIN_FIT_S = 1.0  # and at least this long
TRANSIENT_DECAY = math.log(1e4)  # e-folds of the slowest closed-loop pole before the fit starts
MAX_TRANSIENT_S = 40.0
# Ideal-mode tolerances: phase margin in deg; gain and delay margins as fractions of the linear value.
TOLERANCES = {"phase_margin_deg": 1.0, "gain_margin": 0.02, "delay_margin_s": 0.02}
COMPARED = ("gain_margin", "phase_margin_deg", "delay_margin_s", "gain_crossover_rad_s", "phase_crossover_rad_s",
            "vector_margin")


@dataclass
class Measurement:
    """The measured loop of one controller: L(jw) at ``omega`` and what the injection did."""

    omega: np.ndarray
    response: np.ndarray
    amplitude_rad: float
    max_command_change_rad: float  # largest |u_k - u_k-1| over the whole run
    rate_limit_step_rad: float  # servo rate limit x physics timestep
    max_command_rad: float
    deflection_limit_rad: float

    @property
    def off_limits(self) -> bool:
        return self.max_command_change_rad < self.rate_limit_step_rad and self.max_command_rad < self.deflection_limit_rad


@dataclass
class MarginsRow:
    id: str
    mode: str
    linear: Margins
    physical: Margins
    delta: dict[str, float | None]
    within_tolerance: bool | None  # None in realistic mode: reported, not judged
    measurement: Measurement
    linear_response: np.ndarray  # the linear L at the measured frequencies
    judged: dict[str, str] = field(default_factory=dict)  # margins not judged, and why
    loop: object = None  # the linear L (python-control, discrete)
    feedback_note: str | None = None  # its P and D terms are positive feedback (auvmj.linear.feedback), or None

    def to_json(self) -> dict:
        m = self.measurement
        return {
            "id": self.id, "mode": self.mode, "linear": self.linear.to_json(), "physical": self.physical.to_json(),
            "delta": self.delta, "within_tolerance": self.within_tolerance, "not_judged": self.judged,
            "positive_feedback": self.feedback_note,
            "injection": {"amplitude_rad": m.amplitude_rad, "max_command_change_rad": m.max_command_change_rad,
                          "rate_limit_step_rad": m.rate_limit_step_rad, "max_command_rad": m.max_command_rad,
                          "deflection_limit_rad": m.deflection_limit_rad, "off_limits": m.off_limits},
            "measured": {"omega_rad_s": m.omega.tolist(), "re": m.response.real.tolist(), "im": m.response.imag.tolist()},
        }


def mode_plant_map(model, mode: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(A_d, B_d, T): the plant of ``mode``'s linear loop for the calibrated ``model`` over one control
    period T (s), states theta and q (rad, rad/s) first, input the stern-plane command (rad). Ideal:
    the vehicle's own one-step map of its calibrated (discrete-corrected) coefficients at the physics
    rate (see :mod:`auvmj.linear.loop`); realistic: the target plant behind the card's servo lag under
    a zero-order hold of the control period, exp([[A, B], [0, 0]] T) (the exact hold, as
    ``control.c2d(..., "zoh")`` computes it)."""
    from scipy.linalg import expm

    from auvmj.linear.loop import plant_matrices
    from auvmj.vehicle.calibration import sampled_pitch_model

    dt = model.timestep
    period = substeps(default_control_rate_hz(mode, dt), dt) * dt
    if not isinstance(model.plant, PitchPlant):  # a vehicle's own linear model (realistic mode only)
        from auvmj.linear.vehicle_loop import sampled_plant, theta_q_first

        ad, bd = theta_q_first(*sampled_plant(model.plant, period, model.vehicle.servo.time_constant_s))
        return ad, bd, period
    if mode == "ideal":
        c = model.params.coefficients
        ad, bd = sampled_pitch_model(c.a1, c.a0, c.b, dt)
        return ad, bd, period
    a, b = plant_matrices(model.plant, model.params.servo_time_constant_s)
    n = a.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n:] = a, b
    m = expm(aug * period)
    return m[:n, :n], m[:n, n], period


def mode_loop(controller, mode: str, model):
    """The linear loop of ``mode`` for the calibrated ``model`` (python-control): the Tustin controller
    on the plant map of :func:`mode_plant_map`."""
    ad, bd, period = mode_plant_map(model, mode)
    return loop_transfer(controller, period, discrete_plant=(ad, bd))


def injection_frequencies(linear: Margins, period_s: float) -> np.ndarray:
    """Frequencies (rad/s) around both crossovers and on a log grid, each a whole number of steps per period."""
    nyquist = math.pi / period_s
    wanted = list(np.geomspace(GRID_RAD_S[0], min(GRID_RAD_S[1], nyquist / 3), GRID_POINTS))
    wgc, wpc = linear.gain_crossover_rad_s, linear.phase_crossover_rad_s
    for wc, factors in ((wgc, CROSSOVER_FACTORS), (wpc, CROSSOVER_FACTORS + WIDE_FACTORS)):
        if wc is not None and wc > 0.0:
            wanted += [wc * f for f in factors if wc * f < nyquist / 2]
    steps = sorted({max(4, round(2 * math.pi / (w * period_s))) for w in wanted}, reverse=True)
    return np.array([2 * math.pi / (p * period_s) for p in steps])


def single_bin(x: np.ndarray, omega: float, period_s: float) -> complex:
    """The Fourier coefficient of the samples x_k (k from 0) at omega: sum x_k exp(-j w k T)."""
    k = np.arange(x.size)
    return complex(np.dot(x, np.exp(-1j * omega * k * period_s)))


def measure_loop(controllers: Sequence, mode: str, model, omegas: Sequence[np.ndarray], *,
                 amplitude_rad: float = DEFAULT_INJECTION_RAD, decay_rates: Sequence[float],
                 threads: int | None = None) -> list[Measurement]:
    """L(jw) of each controller measured on the vehicle at its frequencies, all in one batch."""
    import mujoco

    from auvmj.sim.batch import run_batch
    from auvmj.sim.physics import ACTUATOR
    from auvmj.sim.setup import step_config

    if not (math.isfinite(amplitude_rad) and MIN_INJECTION_RAD <= amplitude_rad < model.deflection_limit_rad):
        raise InputError(f"injection amplitude must be in [{MIN_INJECTION_RAD:g}, {model.deflection_limit_rad:g}) rad "
                         f"(a smaller one drowns in the simulation's rounding), got {amplitude_rad!r}")
    dt = model.timestep
    n = substeps(default_control_rate_hz(mode, dt), dt)
    period = n * dt
    configs, plan, w_all = [], [], []
    for c, ws, sigma in zip(controllers, omegas, decay_rates):
        if sigma <= 0.0:
            raise InputError(f"{c.id}: the closed loop is not stable in {mode} mode; it has no margins to measure")
        skip = math.ceil(min(MAX_TRANSIENT_S, TRANSIENT_DECAY / sigma) / period)
        for w in ws:
            per = round(2 * math.pi / (w * period))
            fit = per * max(FIT_PERIODS, math.ceil(MIN_FIT_S / (per * period)))
            total = skip + fit
            # The step comes after the samples used (k < total), so the reference stays 0 over them;
            # a few steps after it keep the step metrics computable.
            configs.append(step_config(c, 1e-6, duration_s=(total + 4) * period,
                                       step_time_s=(total + 1) * period, mode=mode))
            plan.append((skip, fit))
            w_all.append(w)
    w_arr = np.array(w_all)
    act = mujoco.mj_name2id(mujoco.MjModel.from_xml_string(model.xml), mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR)

    def inject(indices: np.ndarray, k: int, chunk: np.ndarray) -> None:
        chunk[:, :, act] += (amplitude_rad * np.sin(w_arr[indices] * (k * period)))[:, None]

    result = run_batch(configs, models=model, threads=threads, record=("theta",), exogenous=inject)
    result.raise_for_errors()
    own = getattr(model, "name", None) is not None  # a vehicle of auvmj.vehicle.registry: its servo is the vehicle's
    rate_step = (model.params.servo_rate_limit_rad_s if mode == "realistic" and not own
                 else model.vehicle.servo.rate_limit_rad_s) * dt
    out, e = [], 0
    for c, ws in zip(controllers, omegas):
        resp, max_change, max_u = [], 0.0, 0.0
        for w in ws:
            skip, fit = plan[e]
            ep = result.episode(e)
            uc = ep.signals["delta_cmd"][: (skip + fit) * n: n]
            u = uc + amplitude_rad * np.sin(w * period * np.arange(uc.size))
            max_change = max(max_change, float(np.abs(np.diff(np.concatenate([[0.0], u]))).max()))
            max_u = max(max_u, float(np.abs(u).max()))
            uw, ucw = single_bin(u[skip:], w, period), single_bin(uc[skip:], w, period)
            resp.append(-ucw / uw)
            e += 1
        out.append(Measurement(np.asarray(ws), np.array(resp), amplitude_rad, max_change, rate_step, max_u,
                               model.deflection_limit_rad))
    return out


def _relative(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else (a - b) / b


def compare(linear: Margins, physical: Margins, mode: str) -> tuple[dict, bool | None, dict[str, str]]:
    """(delta, within_tolerance, not_judged): physical - linear per margin; the ideal-mode verdict."""
    delta = {}
    for key in COMPARED:
        a, b = getattr(physical, key), getattr(linear, key)
        delta[key] = None if a is None or b is None else a - b
    not_judged: dict[str, str] = {}
    ok = True
    for key, tol in TOLERANCES.items():
        lin, phys = getattr(linear, key), getattr(physical, key)
        crossover = linear.phase_crossover_rad_s if key == "gain_margin" else linear.gain_crossover_rad_s
        if lin is None and phys is None:
            not_judged[key] = "infinite on both"
            continue
        if crossover == 0.0:
            not_judged[key] = "the linear crossover is at w = 0, which no sine reaches"
            continue
        if lin is None or phys is None:
            ok = False
            continue
        err = abs(phys - lin) if key == "phase_margin_deg" else abs(_relative(phys, lin))
        ok &= err <= tol
    return delta, (bool(ok) if mode == "ideal" else None), not_judged


def run_margins(controller_ids: Sequence, mode: str = "ideal", *, amplitude_rad: float = DEFAULT_INJECTION_RAD,
                model=None, threads: int | None = None, vehicle: str = "paper",
                cruise_speed_m_s: float | None = None) -> list[MarginsRow]:
    """Linear and measured margins of each controller in ``mode``: built-in ids (the paper's gains)
    or :class:`~controllers.Controller` objects (a user's linear controller). ``vehicle`` and
    ``cruise_speed_m_s`` (when no ``model`` is given): the vehicle (:func:`auvmj.sim.setup.vehicle_model`);
    a vehicle of its own is analysed on its own linear model (realistic mode) and measured on the loop
    engine. Gains whose linear loop is unstable on it are refused (they have no margins)."""
    from auvmj.linear.closed_loop import require_stable
    from auvmj.linear.feedback import positive_feedback_note
    from auvmj.linear.loop import margins_from_response
    from auvmj.sim.setup import vehicle_model
    from controllers import make

    check_mode(mode)
    model = vehicle_model(vehicle, cruise_speed_m_s, mode) if model is None else model
    ctrls = [make(cid) if isinstance(cid, str) else cid for cid in controller_ids]
    for c in ctrls:
        law = c.two_dof()
        if not (np.any(np.asarray(law.nr) != 0.0) or np.any(np.asarray(law.ny) != 0.0)):  # pd_i with K_i = 0
            raise InputError(f"{c.describe()}: its law is C(s) = 0 with these gains, no feedback: the loop gain "
                             "is zero at every frequency, so there is no crossover and no margin to measure")
    if not isinstance(model.plant, PitchPlant):
        for c in ctrls:
            require_stable(model.plant, c, hint="gains unstable on this vehicle have no margins")
    loops = [mode_loop(c, mode, model) for c in ctrls]
    lin = [linear_margins(L) for L in loops]
    omegas = [injection_frequencies(m, L.dt) for m, L in zip(lin, loops)]
    sigmas = [closed_loop_decay_rate(L) for L in loops]
    meas = measure_loop(ctrls, mode, model, omegas, amplitude_rad=amplitude_rad, decay_rates=sigmas, threads=threads)
    rows = []
    for cid, L, lm, me in zip([c.id for c in ctrls], loops, lin, meas):
        pm = margins_from_response(me.omega, me.response)
        reasons = dict(pm.reasons or {})
        reasons["disk_margin"] = "python-control's disk_margins takes no measured response; vector_margin instead"
        if lm.phase_crossover_rad_s == 0.0:
            reasons["gain_margin"] = ("the linear phase crossover is at w = 0 (positive feedback: L(0) < 0), "
                                      "which no sine reaches")
        pm = Margins(pm.gain_margin, pm.phase_margin_deg, pm.delay_margin_s, pm.gain_crossover_rad_s,
                     pm.phase_crossover_rad_s, vector_margin=pm.vector_margin, reasons=reasons)
        delta, ok, not_judged = compare(lm, pm, mode)
        plant = getattr(model, "plant", None)  # a vehicle without the paper's plant form has no such note
        note = None if plant is None else positive_feedback_note(plant, next(c for c in ctrls if c.id == cid))
        rows.append(MarginsRow(cid, mode, lm, pm, delta, ok, me, frequency_response(L, me.omega), not_judged, L,
                               note))
    return rows


def _fmt(x: float | None, spec: str, missing: str = "inf") -> str:
    """``x`` in ``spec`` ('9.4g'); None as ``missing`` in the same width: 'inf' for an infinite margin,
    'none' for a crossover that does not exist, 'n/a' for a figure that cannot be had (a difference
    with an infinite side, the disk margin of a measured response)."""
    return f"{cell(x, spec, missing):>{spec.split('.')[0]}}"


def format_report(rows: Sequence[MarginsRow]) -> str:
    """The margins table: linear, physical and difference per controller."""
    w = max([6] + [len(r.id) for r in rows])  # a user's controller may have a longer id than the five
    lines = [f"{'id':<{w}} {'mode':<9} {'side':<8} {'GM':>9} {'PM deg':>8} {'DM s':>8} {'w_gc':>8} {'w_pc':>8} "
             f"{'disk':>6} {'vector':>6}"]
    for r in rows:
        for side, m in (("linear", r.linear), ("physical", r.physical)):
            lines.append(f"{r.id:<{w}} {r.mode:<9} {side:<8} {_fmt(m.gain_margin, '9.4g')} "
                         f"{_fmt(m.phase_margin_deg, '8.3f')} {_fmt(m.delay_margin_s, '8.4f')} "
                         f"{_fmt(m.gain_crossover_rad_s, '8.4f', 'none')} {_fmt(m.phase_crossover_rad_s, '8.4f', 'none')} "
                         f"{_fmt(m.disk_margin, '6.3f', 'n/a')} {_fmt(m.vector_margin, '6.3f')}")
        verdict = {True: "within tolerance", False: "OUT OF TOLERANCE", None: "reported (realistic)"}[r.within_tolerance]
        d = r.delta
        lines.append(f"{'':<{w}} {'':<9} {'delta':<8} {_fmt(d['gain_margin'], '9.3g', 'n/a')} "
                     f"{_fmt(d['phase_margin_deg'], '8.3f', 'n/a')} {_fmt(d['delay_margin_s'], '8.4f', 'n/a')}  "
                     f"{verdict}; injection {r.measurement.amplitude_rad:g} rad, "
                     f"max step change {r.measurement.max_command_change_rad:.3g} rad "
                     f"(limit {r.measurement.rate_limit_step_rad:.3g})")
        for key, why in {**r.linear.reasons, **r.physical.reasons}.items():
            if key == "disk_margin":
                continue
            lines.append(f"{'':<{w}} {'':<9} note: {key}: {why}")
    if any(r.id == "pd" for r in rows):
        lines.append("The PD (K_pc > 0 on a plant of negative gain) closes a positive-feedback loop: L(0) < 0, its "
                     "phase crossover is at w = 0, so its gain margin 1/|L(0)| says how far K_pc can grow before the "
                     "static restoring moment is overcome; |L| < 1 everywhere, so phase and delay margins are "
                     "infinite.")
    for r in rows:  # the P and D terms' sign, computed (auvmj.linear.feedback): the I-PD's are positive too
        if r.feedback_note is not None:
            lines.append(f"{r.id}: {r.feedback_note}.")
    tol = TOLERANCES
    lines.append(f"Ideal-mode tolerance: |PM difference| <= {tol['phase_margin_deg']:g} deg, gain and delay margins "
                 f"within {100 * tol['gain_margin']:g} %.")
    return "\n".join(lines)


def plot_margins(rows: Sequence[MarginsRow], path) -> str:
    """Nyquist plot per controller: the linear L on a dense grid against the measured points."""
    from auvmj.report import pyplot

    plt = pyplot()

    fig, axes = plt.subplots(1, len(rows), figsize=(4 * len(rows), 4), squeeze=False)
    for ax, r in zip(axes[0], rows):
        w = np.geomspace(r.measurement.omega.min() / 2, min(r.measurement.omega.max() * 2, 0.99 * math.pi / r.loop.dt), 600)
        lin = frequency_response(r.loop, w)
        measured = r.measurement.response
        ax.plot(lin.real, lin.imag, "-", lw=1, label="linear L")
        ax.plot(measured.real, measured.imag, "o", ms=3, label="measured L")
        ax.plot([-1], [0], "r+", ms=10, mew=1.5, label="-1 (critical point)")
        ax.add_patch(plt.Circle((0, 0), 1, fill=False, ls=":", lw=0.8, label="|L| = 1"))
        m = r.linear
        if m.gain_crossover_rad_s is not None and m.phase_margin_deg is not None:  # where |L| = 1: the PM
            pm = math.radians(m.phase_margin_deg)
            ax.plot([0, -math.cos(pm)], [0, -math.sin(pm)], "g-", lw=0.8)
            ax.annotate(f"PM {m.phase_margin_deg:.1f} deg\nat {m.gain_crossover_rad_s:.3g} rad/s",
                        (-math.cos(pm), -math.sin(pm)), fontsize=7, color="g", xytext=(14, -16), bbox=dict(fc="white", ec="none", alpha=0.8),
                        textcoords="offset points")
        if m.phase_crossover_rad_s is not None and m.gain_margin is not None:  # where L crosses the real axis
            x = -1.0 / m.gain_margin
            ax.plot([x], [0], "mx", ms=6)
            ax.annotate(f"GM {m.gain_margin:.3g}\nat {m.phase_crossover_rad_s:.3g} rad/s", (x, 0), fontsize=7,
                        color="m", xytext=(14, 8), textcoords="offset points", bbox=dict(fc="white", ec="none", alpha=0.8))
        ax.set_title(f"{r.id} ({r.mode})")
        ax.set_xlabel("Re L")
        ax.set_ylabel("Im L")
        # axes that fit what was measured (the linear curve of an integral loop runs off to infinity at low
        # frequency: it leaves the frame there), the unit circle and the -1 point always in view
        finite = measured[np.isfinite(measured)]
        extent = float(np.clip(1.2 * max([1.2, *np.abs(finite)]), 1.6, 10.0))
        ax.set_xlim(-extent, extent)
        ax.set_ylim(-extent, extent)
        ax.set_aspect("equal")
        ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(0.0, -0.18), ncol=2, borderaxespad=0.0)  # below "Re L"
    from auvmj.linear.plotting import save_png

    # tight: the legends below the axes and the titles above are in the picture (tight_layout left them cut)
    return str(save_png(fig, path, dpi=110, tight=True))  # its own temporary file, renamed when complete


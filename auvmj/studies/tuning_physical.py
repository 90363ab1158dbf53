"""Tuning on the physical vehicle: each differential-evolution generation is one batch on the hull.

The linear tuner (:mod:`auvmj.linear.tuning`) minimises the ITAE of the transfer function; this one
minimises the ITAE of the MuJoCo vehicle's own step response, in ``ideal`` or ``realistic`` mode
(servo rate limit 90 deg/s, lag 0.05 s, +-25 deg, controller at 100 Hz), on the batched engine
(:func:`auvmj.sim.batch.run_batch`): scipy's ``differential_evolution`` with ``vectorized=True`` and
``updating="deferred"`` hands over a whole population at once, and the population runs as one batch
(one ``mujoco.batch.Batch`` call per control period for all candidates, each with its own gains).

Structure (Hassaan 2025): the zero/pole cancellations are kept, so the free gains and their default
bounds are the linear tuner's (:data:`auvmj.linear.tuning.RECIPES`): I-PD eq. 5 (K_pc = z K_d),
I-1st eq. 10 (its zero on the slow pole), I-2nd eq. 13 (its quadratic zero on the plant's poles).
PD-I keeps eq. 5 (K_pc = z K_d) but drops eq. 6 (critical damping), which would leave nothing to
tune: its law is then K_d K_i (s + z) / s, so only the product K_d K_i acts. K_d is held at the
paper's value (eq. 7) and K_i searched within the linear tuner's bounds, so K_i / 0.1 is the loop
gain relative to the paper's critically damped design.

Objective: ITAE (rad s^2, for a step of ``amplitude`` rad from trim at t = 0, over ``duration`` s at
the physics timestep; :func:`auvmj.linear.metrics.signal_metrics`, the same figure ``auvmj run``
reports). Constraints, as penalties (bounded, so the search still moves towards feasibility):

- ``max_overshoot_pct``: the physical overshoot (% of the final value);
- ``max_deflection_rad``: the peak of the real stern plane's angle (the servo's output, which its
  +-25 deg limit bounds), not the command;
- ``min_phase_margin_deg``: the phase margin of the mode's linear loop (:func:`loop_response`: in
  realistic mode the servo lag, the zero-order hold and the Tustin controller at the control rate,
  on the plant map of :func:`auvmj.studies.margins.mode_plant_map`, the loop ``auvmj margins`` analyses,
  evaluated without python-control for speed).

Candidates whose linear loop (:func:`auvmj.linear.closed_loop.loop_stability`, the check ``auvmj run``
makes) is unstable are not run; episodes that diverge (:class:`~auvmj.errors.PhysicsError`) or whose
response does not follow the step or does not settle within the window (2 % band; a limit cycle's
overshoot over its last sample would mean nothing) are penalised: the tuner never stops on them.

``vehicles``: the nominal vehicle, or for a robust design the vehicles a campaign's axes draw
(:func:`robust_vehicles`, drawn with the tuner's seed, the same draws for every candidate); the
objective is then the mean or worst ITAE over them, and every constraint must hold on every vehicle.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from auvmj.errors import InputError, PhysicsError
from auvmj.linear.tuning import RECIPES, Recipe, cancelled_zero, checked_bounds, recipe_for, require_seed
from auvmj.plant import PitchPlant, require_finite
from auvmj.vehicle.calibration import check_mode
from controllers import REGISTRY, Controller

STATS = ("mean", "worst")
DEFAULT_AMPLITUDE_RAD = math.radians(1.0)
DEFAULT_DURATION_S = 10.0  # s: the linear tuner's ITAE window (auvmj.linear.tuning.ITAE_WINDOW_S)
DEFAULT_POPSIZE = 10  # scipy's multiplier: population = popsize x free gains
DEFAULT_MAXITER = 60
DEFAULT_TOL = 1e-3  # scipy's relative convergence tolerance on the population's spread
# Penalties: every one far above any ITAE of a step that settles (well under 1 rad s^2 for 1 deg),
# ordered unstable > diverged > no step response > not settled > constraint violated. The graded
# ones grow with how far the candidate is off (never flat), so that a population with no acceptable
# candidate still has a direction; a flat penalty would also look converged to scipy's relative tol.
UNSTABLE = 1e9
DIVERGED = 1e8
NOT_FOLLOWING = 3e7  # no step metrics: the response does not follow the step at all
NOT_SETTLED = 1e7  # to 2e7: NOT_SETTLED * (1 + v / (1 + v)), v = ITAE / |amplitude| (s^2)
INFEASIBLE = 1e6  # to 2e6: INFEASIBLE * (1 + v / (1 + v)), v the largest relative violation
PHASE_GRID_POINTS = 500


def _pd_i_free_product(plant: PitchPlant, x) -> dict[str, float]:
    """PD-I with eq. 5 only: K_d the paper's (eq. 7), K_pc = z K_d, K_i free (so K_d K_i is free)."""
    k_d = REGISTRY["pd_i"]().K_d
    return {"K_pc": cancelled_zero(plant) * k_d, "K_d": k_d, "K_i": x["K_i"]}


PHYSICAL_RECIPES: dict[str, Recipe] = {
    **RECIPES,
    "pd_i": dataclasses.replace(RECIPES["pd_i"], derive=_pd_i_free_product, equations="eq. 5"),
}
TUNABLE_IDS = tuple(PHYSICAL_RECIPES)


def physical_recipe_for(controller_id: str) -> tuple[Recipe, type[Controller]]:
    """The recipe and class of a built-in controller (:data:`PHYSICAL_RECIPES`), or of a user's
    linear class over the gains it declares ``tunable`` (:func:`auvmj.linear.tuning.recipe_for`)."""
    if controller_id in PHYSICAL_RECIPES:
        return PHYSICAL_RECIPES[controller_id], REGISTRY[controller_id]
    return recipe_for(controller_id)


def check_stat(stat: str, flag: str = "--robust-stat") -> str:
    if stat not in STATS:
        raise InputError(f"{flag} {stat!r}: expected one of {', '.join(STATS)}")
    return stat


@dataclass(frozen=True)
class Constraints:
    """Limits a design must meet on every vehicle; None: not asked for."""

    max_overshoot_pct: float | None = None  # % of the final value
    max_deflection_rad: float | None = None  # peak |stern-plane angle| (rad), the servo's output
    min_phase_margin_deg: float | None = None  # deg, of the mode's linear loop

    def checked(self, deflection_limit_rad: float) -> "Constraints":
        """Refuse values that cannot be meant (one line naming the flag)."""
        if self.max_overshoot_pct is not None:
            v = require_finite("--max-overshoot", self.max_overshoot_pct)
            if v < 0.0:
                raise InputError(f"--max-overshoot {v:g}: expected an overshoot >= 0 (percent of the final value)")
        if self.max_deflection_rad is not None:
            v = require_finite("--max-deflection", self.max_deflection_rad)
            if not 0.0 < v <= deflection_limit_rad:
                raise InputError(
                    f"--max-deflection {v:g}: expected a stern-plane angle in (0, {deflection_limit_rad:.6g}] rad, "
                    "the plane's own limit (beyond it the limit binds, not the constraint)")
        if self.min_phase_margin_deg is not None:
            v = require_finite("--min-phase-margin", self.min_phase_margin_deg)
            if not 0.0 <= v < 180.0:
                raise InputError(f"--min-phase-margin {v:g}: expected a phase margin in [0, 180) deg")
        return self

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Vehicle:
    """One vehicle the candidates run on: its calibrated model and, for a campaign's draw, the scenario
    (sensors, disturbance, initial state as drawn; step, mode and duration are the tuner's)."""

    model: object  # auvmj.calibration.CalibratedModel
    scenario: object | None = None  # auvmj.scenario.Scenario
    label: str = "nominal"


@dataclass(frozen=True)
class Outcome:
    """What one candidate did on the vehicles: the objective's figures, and its cost."""

    cost: float
    status: str  # ok | infeasible | not_settled | not_following | diverged | unstable
    itae: float | None  # the statistic over the vehicles (rad s^2)
    itae_per_vehicle: tuple[float, ...] = ()
    overshoot_pct: float | None = None  # worst over the vehicles
    plane_peak_rad: float | None = None  # worst over the vehicles
    phase_margin_deg: float | None = None  # worst over the vehicles; None: infinite or not asked
    reason: str | None = None
    metrics: dict | None = None  # the first vehicle's metrics (auvmj run's metrics dict), when run


def loop_response(dc, plant_map: tuple[np.ndarray, np.ndarray], omega: np.ndarray) -> np.ndarray:
    """L(e^{jwT}) = C_theta P of a :class:`controllers.discrete.DiscreteController` ``dc`` and a one-sample
    plant map (A_d, B_d) whose first two states are theta and q (rad, rad/s), at ``omega`` (rad/s).

    The same L as :func:`auvmj.linear.loop.loop_transfer` (``tests/studies/test_tuning_physical.py`` compares
    them), in numpy alone: python-control takes 76 ms to build one loop, this 1 ms to evaluate it."""
    ap, bp = plant_map
    z = np.exp(1j * np.asarray(omega, float) * dc.dt)
    n = ap.shape[0]
    xp = np.linalg.solve(z[:, None, None] * np.eye(n) - ap, np.broadcast_to(bp.reshape(n, 1), (z.size, n, 1)))
    p = xp[:, :2, 0]  # (W, 2): theta and q per unit command
    dd = np.array(dc._dd)
    path = np.broadcast_to(dd[1:3], p.shape).astype(complex)
    if dc._n:
        ad, bd, cd = np.array(dc._ad), np.array(dc._bd), np.array(dc._cd)
        k = ad.shape[0]
        xc = np.linalg.solve(z[:, None, None] * np.eye(k) - ad, np.broadcast_to(bd[:, 1:3], (z.size, k, 2)))
        path = path + np.einsum("i,wij->wj", cd, xc)
    return -np.sum(path * p, axis=1)  # u_c = -path (theta, q) and (theta, q) = P u: L = -U_c / U = path P


def phase_margin_deg(controller: Controller, model, mode: str, cached_map=None) -> float | None:
    """The phase margin (deg) of ``mode``'s linear loop for ``controller`` on ``model``; None: |L| never
    reaches 1 (infinite). Crossovers solved exactly on L (:func:`auvmj.linear.loop.margins_from_response`)."""
    from auvmj.linear.loop import margins_from_response
    from auvmj.studies.margins import mode_plant_map
    from controllers.discrete import DiscreteController

    ad, bd, period = cached_map if cached_map is not None else mode_plant_map(model, mode)
    dc = DiscreteController(controller, period)
    omega = np.logspace(-3, math.log10(0.999 * math.pi / period), PHASE_GRID_POINTS)
    with np.errstate(all="ignore"):
        response = loop_response(dc, (ad, bd), omega)
        if not np.all(np.isfinite(response)):
            return -180.0
        m = margins_from_response(omega, response,
                                  evaluate=lambda w: complex(loop_response(dc, (ad, bd), np.array([w]))[0]))
    return m.phase_margin_deg


class PhysicalObjective:
    """The ITAE of candidates on the vehicles, one batch per call (see the module docstring).

    ``evaluate(controllers)`` runs them all in one :func:`~auvmj.sim.batch.run_batch` and returns one
    :class:`Outcome` each; ``threads`` is the batch's thread pool."""

    def __init__(self, vehicles: Sequence[Vehicle], *, mode: str, amplitude_rad: float = DEFAULT_AMPLITUDE_RAD,
                 duration_s: float = DEFAULT_DURATION_S, constraints: Constraints = Constraints(),
                 stat: str = "mean", threads: int | None = None):
        if not vehicles:
            raise InputError("the physical tuning needs at least one vehicle")
        self.vehicles = list(vehicles)
        self.mode = check_mode(mode)
        self.amplitude_rad = float(amplitude_rad)
        self.duration_s = float(duration_s)
        self.constraints = constraints
        self.stat = check_stat(stat)
        self.threads = threads
        self.batches = 0
        self.episodes = 0
        from auvmj.studies.margins import mode_plant_map

        self._maps = [mode_plant_map(v.model, mode) if constraints.min_phase_margin_deg is not None else None
                      for v in self.vehicles]

    def config(self, controller: Controller, vehicle: Vehicle):
        """The episode of ``controller`` on ``vehicle``: a step of the tuner's amplitude from t = 0."""
        from auvmj.sim.setup import episode_config, step_config

        if vehicle.scenario is None:
            return step_config(controller, self.amplitude_rad, duration_s=self.duration_s, mode=self.mode)
        return dataclasses.replace(episode_config(vehicle.scenario), controller=controller)

    def evaluate(self, controllers: Sequence[Controller]) -> list[Outcome]:
        from auvmj.linear.closed_loop import loop_stability
        from auvmj.sim.batch import loop_only, run_batch

        nv = len(self.vehicles)
        outcomes: list[Outcome | None] = [None] * len(controllers)
        runs, models, where = [], [], []  # episodes to run, and (candidate, vehicle) of each
        pms: dict[int, list[float | None]] = {}
        for i, c in enumerate(controllers):
            try:
                unstable = [v for v in self.vehicles if not loop_stability(v.model.plant, c).stable]
            except InputError as exc:  # gains whose loop cannot even be formed (overflow)
                outcomes[i] = Outcome(UNSTABLE, "unstable", None, reason=str(exc))
                continue
            if unstable:
                outcomes[i] = Outcome(UNSTABLE, "unstable", None,
                                      reason=f"the linear loop is unstable on {unstable[0].label}")
                continue
            if self.constraints.min_phase_margin_deg is not None:
                pms[i] = [phase_margin_deg(c, v.model, self.mode, m) for v, m in zip(self.vehicles, self._maps)]
            for j, v in enumerate(self.vehicles):
                runs.append(self.config(c, v))
                models.append(v.model)
                where.append((i, j))
        results: dict[tuple[int, int], object] = {}
        looped = [k for k, m in enumerate(models) if loop_only(runs[k], m) is not None]
        if looped:  # what the batched engine does not run (batch.loop_only): the loop engine, one at a time
            from auvmj.sim.episode import run_episode

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for k in looped:
                    try:
                        results[where[k]] = run_episode(runs[k], model=models[k])
                    except PhysicsError as exc:
                        results[where[k]] = exc
            self.episodes += len(looped)
        if len(looped) < len(runs):
            rest = [k for k in range(len(runs)) if k not in set(looped)]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a saturating candidate is judged by its figures, not announced
                batch = run_batch([runs[k] for k in rest], models=[models[k] for k in rest], threads=self.threads,
                                  record=("theta", "delta"), keep_signals=True)
            self.episodes += len(rest)
            for j, k in enumerate(rest):
                results[where[k]] = batch.errors.get(j) or batch.episodes[j]
        if runs:
            self.batches += 1
        for i, c in enumerate(controllers):
            if outcomes[i] is None:
                outcomes[i] = self._outcome([results[(i, j)] for j in range(nv)], pms.get(i))
        return outcomes  # type: ignore[return-value]

    def _outcome(self, episodes: list, pms: list[float | None] | None) -> Outcome:
        for ep, v in zip(episodes, self.vehicles):
            if isinstance(ep, PhysicsError):
                return Outcome(DIVERGED, "diverged", None, reason=f"on {v.label}: {ep}")
        itaes, overshoots, peaks = [], [], []
        for ep, v in zip(episodes, self.vehicles):
            m = ep.metrics
            if m is None or m.overshoot_pct is None or not math.isfinite(m.itae):
                return Outcome(NOT_FOLLOWING, "not_following", None,
                               reason=f"on {v.label}: {m.reason if m is not None else 'no step metrics'}",
                               metrics=episodes[0].metrics_dict())
            if not m.settled:  # a limit cycle's "overshoot" over its last sample means nothing
                off = m.itae / abs(self.amplitude_rad)
                return Outcome(NOT_SETTLED * (1.0 + off / (1.0 + off)), "not_settled", m.itae,
                               reason=f"on {v.label}: {m.reason}", metrics=episodes[0].metrics_dict())
            itaes.append(m.itae)
            overshoots.append(m.overshoot_pct)
            peaks.append(plane_peak(ep))
        itae = float(np.mean(itaes)) if self.stat == "mean" else float(np.max(itaes))
        pm = None
        if pms is not None:
            finite = [p for p in pms if p is not None]
            pm = min(finite) if finite else None
        worst = {"overshoot": max(overshoots), "peak": max(peaks)}
        out = dict(itae=itae, itae_per_vehicle=tuple(itaes), overshoot_pct=worst["overshoot"],
                   plane_peak_rad=worst["peak"], phase_margin_deg=pm, metrics=episodes[0].metrics_dict())
        violation, why = self._violation(worst["overshoot"], worst["peak"], pm)
        if violation > 0.0:
            return Outcome(INFEASIBLE * (1.0 + violation / (1.0 + violation)), "infeasible", reason=why, **out)
        return Outcome(itae, "ok", **out)

    def _violation(self, overshoot: float, peak: float, pm: float | None) -> tuple[float, str | None]:
        """The largest relative violation of a constraint (0: all hold) and which it is."""
        c = self.constraints
        worst, why = 0.0, None
        checks = []
        if c.max_overshoot_pct is not None:
            checks.append(((overshoot - c.max_overshoot_pct) / max(c.max_overshoot_pct, 1.0),
                           f"overshoot {overshoot:.4g} % > {c.max_overshoot_pct:g} %"))
        if c.max_deflection_rad is not None:
            checks.append(((peak - c.max_deflection_rad) / c.max_deflection_rad,
                           f"stern plane {peak:.4g} rad > {c.max_deflection_rad:g} rad"))
        if c.min_phase_margin_deg is not None and pm is not None:
            checks.append(((c.min_phase_margin_deg - pm) / max(c.min_phase_margin_deg, 1.0),
                           f"phase margin {pm:.4g} deg < {c.min_phase_margin_deg:g} deg"))
        for v, text in checks:
            if v > worst:
                worst, why = v, text
        return worst, why


def plane_peak(episode) -> float:
    """The largest |stern-plane angle| (rad) from the step on: the servo's output, not the command."""
    t, delta = episode.signals["t"], episode.signals["delta"]
    return float(np.max(np.abs(delta[t >= episode.config.step_time_s - 1e-12])))


@dataclass
class PhysicalTuning:
    """The result for one controller: the chosen design and what it did on the vehicles."""

    controller: Controller
    outcome: Outcome
    bounds: dict[str, tuple[float, float]]
    at_bound: tuple[str, ...]
    generations: int
    batches: int
    episodes: int
    seconds: float
    feasible: bool
    reason: str | None
    notes: tuple[str, ...] = field(default_factory=tuple)


def tune_physical(
    controller_id: str,
    objective: PhysicalObjective,
    plant: PitchPlant,
    *,
    bounds=None,
    seed: int = 0,
    popsize: int = DEFAULT_POPSIZE,
    maxiter: int = DEFAULT_MAXITER,
    tol: float = DEFAULT_TOL,
    progress: Callable[[int, float], None] | None = None,
) -> PhysicalTuning:
    """Tune ``controller_id`` by differential evolution, each generation one batch of ``objective``.

    ``plant``: the nominal plant the recipe's cancellations use (the tuned controller's zero sits on its
    slow pole, as on the linear model). ``progress(generation, best cost)`` after each generation.
    Deterministic: the same seed, bounds and vehicles give the same gains."""
    import time

    from scipy.optimize import differential_evolution

    recipe, cls = physical_recipe_for(controller_id)
    # a user's class: its tunable ranges as declared; the built-in ones follow the sign of b
    box = checked_bounds(recipe, plant, bounds, follow_sign=controller_id in PHYSICAL_RECIPES)
    seed = require_seed("--seed", seed)
    lows = np.array([box[n][0] for n in recipe.free])
    highs = np.array([box[n][1] for n in recipe.free])

    def build(x) -> Controller:
        return cls().replace(**recipe.derive(plant, dict(zip(recipe.free, (float(v) for v in x)))))

    build(0.5 * (lows + highs))  # the recipe's own refusals, before any run
    best: dict[str, object] = {"cost": math.inf}
    to_gains, search_box = search_space(lows, highs)

    def costs(us: np.ndarray) -> np.ndarray:
        us = np.atleast_2d(np.asarray(us, float).T).reshape(-1, len(recipe.free))  # scipy: (free, S)
        xs = [np.clip(to_gains(u), lows, highs) for u in us]
        out = objective.evaluate([build(x) for x in xs])
        values = np.array([o.cost for o in out])
        k = int(np.argmin(values))
        if values[k] < best["cost"]:
            best.update(cost=float(values[k]), x=xs[k], outcome=out[k])
        return values

    generation = [0]

    def callback(intermediate_result) -> None:
        generation[0] += 1
        if progress is not None:
            progress(generation[0], float(intermediate_result.fun))

    start = time.perf_counter()
    before = (objective.batches, objective.episodes)
    differential_evolution(
        costs, search_box, seed=seed, maxiter=maxiter, popsize=popsize, tol=tol,
        mutation=(0.5, 1.0), recombination=0.7, polish=False, vectorized=True, updating="deferred",
        callback=callback,
    )
    seconds = time.perf_counter() - start
    x_best = best["x"]
    outcome: Outcome = best["outcome"]  # type: ignore[assignment]
    controller = build(x_best)
    feasible = outcome.status == "ok"
    reason = None if feasible else f"cannot tune {controller_id} on the {objective.mode} vehicle: " + (
        outcome.reason or outcome.status)
    at_bound = tuple(n for n, x, lo, hi in zip(recipe.free, x_best, lows, highs)
                     if min(x - lo, hi - x) <= 1e-6 * (hi - lo))
    notes = []
    if controller_id == "pd_i":
        notes.append(f"eq. 6 dropped: K_d held at the paper's {controller.K_d:g}, K_pc = z K_d (eq. 5), K_i free, "
                     f"so K_d K_i = {controller.K_d * controller.K_i:.6g} is the tuned gain")
    for n in at_bound:
        notes.append(f"{n} sits on its bound: the physical ITAE keeps falling beyond it")
    return PhysicalTuning(
        controller=controller, outcome=outcome, bounds=box, at_bound=at_bound, generations=generation[0],
        batches=objective.batches - before[0], episodes=objective.episodes - before[1], seconds=seconds,
        feasible=feasible, reason=reason, notes=tuple(notes),
    )


def check_recipe(controller_id: str, plant: PitchPlant, bounds=None, *, on: str = "") -> None:
    """The refusals :func:`tune_physical` makes before any run (the recipe's cancellations on ``plant``, the
    bounds), for every controller before the first is tuned; ``on`` (a vehicle of its own) names the design
    model in the one line."""
    recipe, cls = physical_recipe_for(controller_id)
    try:
        box = checked_bounds(recipe, plant, bounds, follow_sign=controller_id in PHYSICAL_RECIPES)
        mid = {n: 0.5 * (box[n][0] + box[n][1]) for n in recipe.free}
        cls().replace(**recipe.derive(plant, mid))
    except InputError as exc:
        if not on:
            raise
        raise InputError(f"--controller {controller_id}: its recipe ({recipe.equations}) cannot be formed on {on}'s "
                         f"pitch-only model {plant}: {exc}") from None


def search_space(lows: np.ndarray, highs: np.ndarray):
    """(to_gains, box): the space differential evolution searches. A gain whose bounds keep one sign and
    span more than a decade is searched on log |gain| (PD-I's K_i in [0.01, 10]: the paper's 0.1 and
    the designs that meet an overshoot limit on the real servo lie in the box's lowest 1 %, which a
    linear search's initial population hardly samples); the others on the gain itself. Same box."""
    logged = (lows * highs > 0) & (np.maximum(np.abs(lows), np.abs(highs)) > 10 * np.minimum(np.abs(lows), np.abs(highs)))
    sign = np.sign(lows)
    box = [(math.log(abs(lo)), math.log(abs(hi))) if g else (lo, hi) for lo, hi, g in zip(lows, highs, logged)]
    box = [(min(a, b), max(a, b)) for a, b in box]

    def to_gains(u: np.ndarray) -> np.ndarray:
        return np.where(logged, sign * np.exp(np.where(logged, u, 0.0)), u)

    return to_gains, box


def nominal_vehicles(plant: PitchPlant, mode: str, vehicle: str = "paper",
                     cruise_speed_m_s: float | None = None) -> list[Vehicle]:
    """The vehicle calibrated to ``plant`` in ``mode`` (the card's servo); a vehicle of its own (``vehicle``,
    at ``cruise_speed_m_s``) as :func:`auvmj.sim.setup.vehicle_model` builds it (``plant`` is then only the
    recipes' design model, :func:`design_plant`)."""
    if vehicle != "paper" or cruise_speed_m_s is not None:
        from auvmj.sim.setup import vehicle_model

        return [Vehicle(vehicle_model(vehicle, cruise_speed_m_s, mode))]
    from auvmj.vehicle.calibration import build_model

    return [Vehicle(build_model(plant, mode=mode))]


def design_plant(vehicle: str, cruise_speed_m_s: float | None) -> PitchPlant:
    """The b / (s^2 + a1 s + a0) the recipes' zero/pole cancellations use on a vehicle of its own: REMUS 100
    pitching alone (w = 0, level, from Prestero's coefficients in numpy: the model a designer who reads the
    vehicle as the paper did would identify, :func:`auvmj.vehicle.prestero.pitch_only_tf`) at its speed."""
    if vehicle.endswith(".xml"):
        from auvmj.vehicle.registry import file_design_plant

        return file_design_plant(vehicle)
    if vehicle != "remus100":
        raise InputError(f"--vehicle {vehicle}: the physical tuning has a design model for the paper's vehicle, "
                         "remus100 and vehicle files only")
    from auvmj.vehicle import prestero
    from auvmj.vehicle.registry import REMUS_DEFAULT_SPEED_M_S

    speed = REMUS_DEFAULT_SPEED_M_S if cruise_speed_m_s is None else cruise_speed_m_s
    num, den = prestero.pitch_only_tf(prestero.PRESTERO, speed)
    return PitchPlant(b=float(num[0]), a1=float(den[1]), a0=float(den[2]))


def robust_vehicles(path: str, *, mode: str, seed: int, amplitude_rad: float, duration_s: float,
                    controller_id: str) -> list[Vehicle]:
    """The vehicles the campaign file ``path`` draws from all its axes, with ``seed`` in place of the
    file's (:meth:`auvmj.campaign.spec.Campaign.draw`): one per (grid point, sample), each the draw's
    scenario with the tuner's mode, a step of ``amplitude_rad`` at t = 0 and ``duration_s``. A draw
    the vehicle cannot take is refused with the campaign's own one-line error."""
    from auvmj.campaign import spec
    from auvmj.scenario import ControllerSpec, ReferenceSpec
    from auvmj.sim import setup

    campaign = dataclasses.replace(spec.load(path), seed=seed, controllers=(controller_id,))
    step = ReferenceSpec(kind="step", amplitude_deg=math.degrees(amplitude_rad), time_s=0.0)
    vehicles, built = [], {}
    for e in range(campaign.grid_points * campaign.samples):
        d = campaign.draw(e)
        s = campaign.scenario(d)
        s = dataclasses.replace(s, mode=mode, duration_s=duration_s, reference=step,
                                controller=ControllerSpec(id=controller_id, anti_windup=s.controller.anti_windup))
        key = (s.vehicle, s.cruise_speed_m_s, s.plant, s.servo)
        if key not in built:
            built[key] = setup.build_model(s)
        label = f"draw {e} ({', '.join(f'{k} = {v:.4g}' if isinstance(v, float) else f'{k} = {v}' for k, v in d.values.items())})"
        vehicles.append(Vehicle(built[key], s, label))
    if not vehicles:
        raise InputError(f"--robust {path!r}: the campaign draws no vehicles")
    return vehicles

def compare_designs(cid, result, plant, seed, bounds, nominal, robust, opts, common) -> dict:
    """Controller ``cid``: the tuned, the linearly tuned and the paper's gains, measured the same way on the same vehicles."""
    from auvmj.linear.tuning import tune
    from controllers import make

    linear = tune(cid, plant, bounds=bounds, seed=seed, maxiter=opts["linear_maxiter"])
    sets = {"tuned": result.controller, "linear": linear.controller if linear.feasible else None, "paper": make(cid)}
    present = {k: c for k, c in sets.items() if c is not None}
    outcomes = dict(zip(present, PhysicalObjective(nominal, **common).evaluate(list(present.values()))))
    robust_outcomes = {}
    if robust is not None:
        robust_outcomes = dict(zip(present, PhysicalObjective(robust, stat=opts["stat"], **common)
                                   .evaluate(list(present.values()))))
    out = {}
    for name, c in sets.items():
        if c is None:
            out[name] = {"params": None, "status": "none", "reason": linear.reason}
            continue
        o = outcomes[name]
        try:
            pm = phase_margin_deg(c, nominal[0].model, common["mode"])
        except InputError:
            pm = None
        entry = {"params": c.params(), "status": o.status, "reason": o.reason, "metrics": o.metrics,
                 "plane_peak_rad": o.plane_peak_rad, "phase_margin_deg": pm}
        if robust is not None:
            r = robust_outcomes[name]
            entry["robust"] = {"stat": opts["stat"], "itae": r.itae, "itae_per_vehicle": list(r.itae_per_vehicle),
                               "worst_overshoot_pct": r.overshoot_pct, "worst_plane_peak_rad": r.plane_peak_rad,
                               "status": r.status, "reason": r.reason}
        out[name] = entry
    out["linear"]["linear_itae"] = linear.itae if linear.feasible else None  # the unit-step ITAE it minimised
    return out

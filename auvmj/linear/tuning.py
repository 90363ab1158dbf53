"""Hybrid tuning, the paper's way: zero/pole cancellation first, then ITAE minimisation of the rest.

Recipes (Hassaan 2025):
- PD-I: the zero -K_pc/K_d cancels the plant's slow pole (eq. 5, K_pc = z K_d) and the remaining
  loop b K_d K_i / (s (s + a1 - z)) is made critically damped (eq. 6, K_d K_i = (a1 - z)^2 / (4 b)).
  That fixes the loop completely: only the product K_d K_i acts, so ITAE cannot choose K_i (the
  tuner reports this instead of pretending to optimise it).
- I-PD: eq. 5 ties K_pc = z K_d; ITAE chooses K_i and K_d.
- I-first-order: the zero z cancels the slow pole (eq. 10); ITAE chooses K_i and p.
- I-second-order: the quadratic zero cancels the plant's poles, b1 = a1 and b2 = a0 (eq. 13); ITAE
  chooses K_i, a1 and a2.

ITAE = integral of t |r - theta| dt over a fixed window (10 s) for a unit step, evaluated with the
exact sampled response of :mod:`auvmj.linear.response` (about 100 times faster than
``control.step_response``). The optimiser is scipy's differential evolution with a fixed seed, then a
gradient polish: deterministic. Candidates whose closed loop is unstable, or whose peak stern-plane
deflection exceeds an optional limit for a given step amplitude, are rejected by a penalty (bounded,
so that an extreme amplitude cannot overflow it, and always below the unstable one, so the search
still moves towards a smaller peak). When no candidate is feasible the result says why
(``feasible = False`` and ``reason``) instead of raising: a caller tuning several controllers tunes
the others.

A user's linear controller class (any reference of :mod:`controllers.resolve`) is tuned the same
way over the gains its ``tunable`` class attribute names, within the ranges it gives
(``tunable = {"K": (-300.0, -0.01)}``); its other gains keep their defaults, and its defaults are
what the result compares against (in place of the paper's gains).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import differential_evolution

from auvmj.errors import InputError
from auvmj.linear.closed_loop import characteristic_polynomial
from auvmj.linear.response import step_samples
from auvmj.plant import PitchPlant, companion, require_finite
from controllers import REGISTRY, Controller

ITAE_WINDOW_S = 10.0  # s, several settling times of every design in the paper
ITAE_SAMPLES = 4001  # dt = 2.5 ms
DE_SEED = 0
DEFAULT_MAXITER = 200  # generations of differential evolution at most (``tune --maxiter``)
MAX_SEED = 2**32 - 1  # numpy's legacy seeding, which differential_evolution uses, takes 0 .. 2**32 - 1


def require_seed(name: str, seed: object) -> int:
    """``seed`` as an int in 0 .. 2**32 - 1, or an :class:`InputError` naming it (``name``: the flag)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_SEED:
        raise InputError(f"{name} must be an integer from 0 to {MAX_SEED} (2**32 - 1), got {seed!r}")
    return int(seed)
_UNSTABLE = 1e9
_INFEASIBLE = 1e6  # to 2e6: _INFEASIBLE * (2 - limit / peak) for a peak over the limit


@dataclass(frozen=True)
class Recipe:
    controller_id: str
    free: tuple[str, ...]
    bounds: Mapping[str, tuple[float, float]]
    derive: Callable[[PitchPlant, Mapping[str, float]], dict[str, float]]  # free values -> all gains
    equations: str
    # free gains the design divides by (pd_i, eq. 6: K_d = K / K_i): a search range must not hold 0
    divides_by: Mapping[str, str] = field(default_factory=dict)


def cancelled_zero(plant: PitchPlant) -> float:
    """z such that (s + z) cancels the plant's slow real pole (eq. 5, 10)."""
    return -plant.slowest_real_pole()


def _pd_i(plant: PitchPlant, x: Mapping[str, float]) -> dict[str, float]:
    z = cancelled_zero(plant)
    k = (plant.a1 - z) ** 2 / (4.0 * plant.b)  # eq. 6: critical damping of s^2 + (a1 - z) s + b K
    k_d = k / x["K_i"]
    return {"K_pc": z * k_d, "K_d": k_d, "K_i": x["K_i"]}


def _i_pd(plant: PitchPlant, x: Mapping[str, float]) -> dict[str, float]:
    return {"K_i": x["K_i"], "K_pc": cancelled_zero(plant) * x["K_d"], "K_d": x["K_d"]}


def _i_1st(plant: PitchPlant, x: Mapping[str, float]) -> dict[str, float]:
    return {"K_i": x["K_i"], "z": cancelled_zero(plant), "p": x["p"]}


def _i_2nd(plant: PitchPlant, x: Mapping[str, float]) -> dict[str, float]:
    return {"K_i": x["K_i"], "b1": plant.a1, "b2": plant.a0, "a1": x["a1"], "a2": x["a2"]}


# Default bounds: wide enough to hold the paper's gains and well beyond; signs follow the plant's
# negative gain (an integral gain must have the sign of -b for the loop to be stable).
RECIPES: dict[str, Recipe] = {
    "pd_i": Recipe("pd_i", ("K_i",), {"K_i": (0.01, 10.0)}, _pd_i, "eq. 5, eq. 6",
                   divides_by={"K_i": "eq. 6 sets K_d = K / K_i"}),
    "i_pd": Recipe("i_pd", ("K_i", "K_d"), {"K_i": (-50.0, -0.01), "K_d": (-5.0, 5.0)}, _i_pd, "eq. 5"),
    "i_1st": Recipe("i_1st", ("K_i", "p"), {"K_i": (-300.0, -0.01), "p": (0.1, 50.0)}, _i_1st, "eq. 10"),
    "i_2nd": Recipe(
        "i_2nd",
        ("K_i", "a1", "a2"),
        {"K_i": (-50.0, -0.01), "a1": (0.1, 50.0), "a2": (0.1, 200.0)},
        _i_2nd,
        "eq. 13",
    ),
}
TUNABLE_IDS = tuple(RECIPES)


# Why tf is refused: the tuners search named gains within bounds, starting from and comparing against a
# class's defaults; tf has neither (its parameters are two coefficient lists, its defaults C(s) = 1).
TF_NOT_TUNABLE = ("cannot tune 'tf': C(s) from its polynomials has no named gains to search (its parameters are "
                  "the coefficient lists num and den, with no design to start from); write C(s) as a class whose "
                  "fields are its gains and that declares tunable = {\"NAME\": (LOW, HIGH)}, as "
                  "examples/controllers.py:LeadLagI does, and tune that")


def recipe_for(controller_id: str) -> tuple[Recipe, type[Controller]]:
    """The recipe and class of a built-in second-generation controller, or of a user's linear
    class that declares ``tunable`` gains (their ranges its bounds, the other gains its defaults)."""
    if controller_id in RECIPES:
        return RECIPES[controller_id], REGISTRY[controller_id]
    from controllers import resolve

    if controller_id == resolve.TF_ID:
        raise InputError(TF_NOT_TUNABLE)
    if controller_id in REGISTRY or resolve.split(controller_id) is None:
        why = ""
        if controller_id == "pd":
            why = " (the PD's gains come from Vahid and Javanmard 2016, not from this tuning)"
        raise InputError(f"cannot tune {controller_id!r}; tunable controllers: {', '.join(TUNABLE_IDS)}, or a "
                         f"class of your own that declares tunable = {{NAME: (LOW, HIGH)}}{why}")
    cls = resolve.controller_class(controller_id)
    if not cls.linear:
        raise InputError(f"cannot tune {controller_id!r}: {cls.id} is a Python law; the tuning searches a linear law")
    tunable = dict(getattr(cls, "tunable", {}) or {})
    if not tunable:
        raise InputError(f"cannot tune {controller_id!r}: {cls.id} declares no tunable gains; give the class "
                         "tunable = {\"NAME\": (LOW, HIGH)}")
    defaults = resolve.make(controller_id).params()
    bounds = {}
    for name, rng in tunable.items():
        if name not in defaults:
            raise InputError(f"{cls.id}.tunable names {name!r}, which is not one of its gains ({', '.join(defaults)})")
        try:
            lo, hi = (require_finite(f"{cls.id}.tunable[{name!r}]", v) for v in rng)
        except (TypeError, ValueError):
            raise InputError(f"{cls.id}.tunable[{name!r}] must be (LOW, HIGH), got {rng!r}") from None
        if not lo < hi:
            raise InputError(f"{cls.id}.tunable[{name!r}] must have LOW < HIGH, got {rng!r}")
        bounds[name] = (lo, hi)
    recipe = Recipe(cls.id, tuple(bounds), bounds, lambda plant, x: dict(x), f"the defaults of {cls.__name__}")
    return recipe, cls


def _flip_sign_if_needed(plant: PitchPlant, bounds: dict[str, tuple[float, float]]) -> dict:
    """The defaults assume b < 0; for b > 0 the integral gains change sign."""
    if plant.b > 0 and "K_i" in bounds:
        lo, hi = bounds["K_i"]
        bounds = {**bounds, "K_i": (-hi, -lo)} if hi <= 0 else bounds
    return bounds


@dataclass(frozen=True)
class Evaluation:
    itae: float
    peak_deflection: float  # per unit step (rad/rad)
    stable: bool


class ItaeObjective:
    """ITAE and peak deflection of a controller on a plant, for a unit step, on a fixed grid."""

    def __init__(self, plant: PitchPlant, window: float = ITAE_WINDOW_S, samples: int = ITAE_SAMPLES):
        self.plant = plant
        self.dt = window / (samples - 1)
        self.samples = samples
        self.tau = np.arange(samples) * self.dt

    def evaluate(self, controller: Controller) -> Evaluation:
        f = controller.two_dof()
        a = self.plant.den
        den = characteristic_polynomial(self.plant, controller)
        if not np.all(np.isfinite(den)) or np.any(np.roots(den).real >= 0.0):
            return Evaluation(np.inf, np.inf, False)
        theta_num = self.plant.b * np.asarray(f.nr, dtype=float)
        delta_num = np.polymul(a, f.nr)
        aa, bb, c_theta, d_theta = companion(theta_num, den)
        if np.trim_zeros(delta_num, "f").size > den.size:  # ideal derivative: an impulse in delta
            y = step_samples(aa, bb, c_theta, d_theta, self.dt, self.samples)
            peak = np.inf
        else:
            _, _, c_delta, d_delta = companion(delta_num, den)
            both = step_samples(aa, bb, np.vstack([c_theta, c_delta]), [d_theta, d_delta], self.dt, self.samples)
            y, peak = both[0], float(np.max(np.abs(both[1])))
        itae = float(np.trapezoid(self.tau * np.abs(1.0 - y), self.tau))
        return Evaluation(itae, peak, True)


@dataclass(frozen=True)
class TuningResult:
    controller: Controller
    itae: float
    peak_deflection: float  # rad per rad of step
    at_bound: tuple[str, ...]
    bounds: Mapping[str, tuple[float, float]]
    paper_itae: float
    paper_peak_deflection: float
    evaluations: int
    notes: tuple[str, ...] = field(default_factory=tuple)
    feasible: bool = True  # False: no candidate met the constraints; ``reason`` says which and why
    reason: str | None = None


def checked_bounds(recipe: Recipe, plant: PitchPlant, overrides: Mapping[str, tuple[float, float]] | None,
                    follow_sign: bool = True):
    bounds = _flip_sign_if_needed(plant, dict(recipe.bounds)) if follow_sign else dict(recipe.bounds)
    for name, (lo, hi) in (overrides or {}).items():
        if name not in recipe.free:
            raise InputError(
                f"{recipe.controller_id} has no tunable parameter {name!r}; "
                f"tunable: {', '.join(recipe.free)}"
            )
        lo = require_finite(f"lower bound of {recipe.controller_id}.{name}", lo)
        hi = require_finite(f"upper bound of {recipe.controller_id}.{name}", hi)
        if not lo < hi:
            raise InputError(f"bound of {recipe.controller_id}.{name} must have lower < upper, got {lo}:{hi}")
        if name in recipe.divides_by and lo <= 0.0 <= hi:
            raise InputError(f"bound of {recipe.controller_id}.{name} = {lo:g}:{hi:g} holds {name} = 0, where the "
                             f"design is undefined ({recipe.divides_by[name]}): give a range of one sign, e.g. "
                             f"{recipe.bounds[name][0]:g}:{recipe.bounds[name][1]:g}")
        bounds[name] = (lo, hi)
    return bounds


def design_refusal(controller_id: str, plant: PitchPlant) -> str | None:
    """Why ``controller_id``'s recipe cannot design for ``plant`` at all (a plant with complex poles
    has no real pole for eq. 5 to cancel), or None. It does not depend on the free gains."""
    recipe, cls = recipe_for(controller_id)
    x = {n: 0.5 * (lo + hi) for n, (lo, hi) in recipe.bounds.items()}
    try:
        recipe.derive(plant, x)
    except InputError as exc:
        return f"cannot tune {controller_id}: {exc}"
    return None


def refused_result(controller_id: str, plant: PitchPlant, reason: str) -> TuningResult:
    """The row of a controller that cannot be designed for ``plant``: infeasible, with ``reason``."""
    recipe, cls = recipe_for(controller_id)
    nothing = math.nan
    return TuningResult(controller=cls(), itae=nothing, peak_deflection=nothing, at_bound=(), bounds=dict(recipe.bounds),
                        paper_itae=nothing, paper_peak_deflection=nothing, evaluations=0, feasible=False, reason=reason)


def tune(
    controller_id: str,
    plant: PitchPlant,
    *,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    max_deflection: float | None = None,
    amplitude: float = 1.0,
    seed: int = DE_SEED,
    maxiter: int = DEFAULT_MAXITER,
    popsize: int = 20,
    objective: Callable[[Controller], Evaluation] | None = None,
) -> TuningResult:
    """Tune one second-generation controller on ``plant``.

    ``max_deflection`` (rad) limits the peak stern-plane command for a step of ``amplitude`` (rad).
    ``objective`` replaces the fast ITAE evaluation (the benchmark passes a python-control one).
    """
    recipe, cls = recipe_for(controller_id)
    # a user's ranges are taken as declared; the built-in ones follow the sign of b
    box = checked_bounds(recipe, plant, bounds, follow_sign=controller_id in RECIPES)
    amplitude = require_finite("amplitude", amplitude)
    if amplitude == 0.0:
        raise InputError("amplitude must be non-zero")
    limit = None
    if max_deflection is not None:
        limit = require_finite("max_deflection", max_deflection)
        if limit <= 0.0:
            raise InputError(f"max_deflection must be positive (rad), got {limit}")
        limit /= abs(amplitude)  # per unit step
    seed = require_seed("seed", seed)
    if isinstance(maxiter, bool) or not isinstance(maxiter, (int, np.integer)) or maxiter < 1:
        raise InputError(f"maxiter must be a whole number >= 1 (generations), got {maxiter!r}")
    plant.require_linear_range()
    evaluate = objective or ItaeObjective(plant).evaluate
    count = 0
    stable_peaks: list[float] = []  # peak deflection (per unit step) of every stable candidate

    def build(x) -> Controller:
        return cls().replace(**recipe.derive(plant, dict(zip(recipe.free, x))))

    def cost(x) -> float:
        nonlocal count
        count += 1
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            gains = recipe.derive(plant, dict(zip(recipe.free, x)))
        if not all(math.isfinite(v) for v in gains.values()):  # a gain beyond a float: no design there
            return _UNSTABLE
        e = evaluate(cls().replace(**gains))
        if not e.stable:
            return _UNSTABLE
        stable_peaks.append(e.peak_deflection)
        if limit is not None and e.peak_deflection > limit:
            return _INFEASIBLE * (2.0 - limit / e.peak_deflection)
        return e.itae

    lows = np.array([box[n][0] for n in recipe.free])
    highs = np.array([box[n][1] for n in recipe.free])
    # The recipe's own refusals (a plant without a real pole to cancel, say) do not depend on the
    # free gains: raise them here, since differential_evolution would hide them in a RuntimeError.
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        recipe.derive(plant, dict(zip(recipe.free, 0.5 * (lows + highs))))
    notes: list[str] = []

    if controller_id == "pd_i":
        # After eq. 5 and 6 the loop depends on K_d K_i only: check that ITAE is flat in K_i.
        probe = np.geomspace(lows[0], highs[0], 5) if lows[0] > 0 else np.linspace(lows[0], highs[0], 5)
        values = [cost([k]) for k in probe]
        start = float(np.clip(cls().K_i, lows[0], highs[0]))
        x_best = np.array([start])
        spread = max(values) - min(values)
        if spread <= 1e-9 * max(1.0, abs(min(values))):
            notes.append(
                "K_i is not identifiable: once eq. 5 and 6 hold the loop depends on K_d K_i only, "
                f"and ITAE varies by {spread:.1e} across K_i in [{lows[0]:g}, {highs[0]:g}]; "
                f"K_i kept at {start:g}"
            )
        else:  # a plant where it matters (should not happen); optimise properly
            res = differential_evolution(cost, list(zip(lows, highs)), seed=seed, maxiter=maxiter,
                                         popsize=popsize, tol=1e-10, polish=True)
            x_best = res.x
    else:
        res = differential_evolution(
            cost, list(zip(lows, highs)), seed=seed, maxiter=maxiter, popsize=popsize, tol=1e-10,
            mutation=(0.5, 1.0), recombination=0.7, polish=True,
        )
        x_best = np.clip(res.x, lows, highs)

    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        gains = recipe.derive(plant, dict(zip(recipe.free, x_best)))
    if not all(math.isfinite(v) for v in gains.values()):  # the whole range derives gains beyond a float
        ranges = ", ".join(f"{n} in [{box[n][0]:g}, {box[n][1]:g}]" for n in recipe.free)
        return refused_result(controller_id, plant, f"cannot tune {controller_id}: within bounds {ranges} the "
                              f"design's gains are beyond a float ({recipe.equations}: "
                              f"{', '.join(f'{k} = {float(v):g}' for k, v in gains.items())})")
    best = build(x_best)
    e = evaluate(best)
    paper = evaluate(cls())
    if not e.stable or (limit is not None and e.peak_deflection > limit * (1 + 1e-9)):
        ranges = ", ".join(f"{n} in [{box[n][0]:g}, {box[n][1]:g}]" for n in recipe.free)
        if not stable_peaks:
            why = f"every candidate within bounds {ranges} gives an unstable loop"
        else:
            low, high = min(stable_peaks), max(stable_peaks)
            why = (
                f"no stable design within bounds {ranges} keeps the peak stern-plane command within "
                f"{max_deflection:g} rad for a {amplitude:g} rad step: the smallest peak found is "
                f"{low * abs(amplitude):.4g} rad"
            )
            if high - low <= 1e-9 * high:
                why += " and it is the same for every candidate (no gain in the search range changes it)"
        return TuningResult(
            controller=best, itae=e.itae, peak_deflection=e.peak_deflection, at_bound=(), bounds=box,
            paper_itae=paper.itae, paper_peak_deflection=paper.peak_deflection, evaluations=count,
            notes=tuple(notes), feasible=False, reason=f"cannot tune {controller_id}: {why}",
        )
    at_bound = tuple(
        n for n, x, lo, hi in zip(recipe.free, x_best, lows, highs)
        if min(x - lo, hi - x) <= 1e-6 * (hi - lo)
    ) if controller_id != "pd_i" else ()
    for n in at_bound:
        notes.append(f"{n} sits on its bound: ITAE keeps falling beyond it, there is no interior optimum")
    return TuningResult(
        controller=best,
        itae=e.itae,
        peak_deflection=e.peak_deflection,
        at_bound=at_bound,
        bounds=box,
        paper_itae=paper.itae,
        paper_peak_deflection=paper.peak_deflection,
        evaluations=count,
        notes=tuple(notes),
    )


def relation_violations(plant: PitchPlant, controller: Controller, rel_tol: float = 1e-3) -> list[str]:
    """The recipe's relations (eq. 5, 6, 10, 13) that the controller's gains break by more than rel_tol."""
    recipe = RECIPES.get(controller.id)
    if recipe is None:
        return []
    given = controller.params()
    try:
        implied = recipe.derive(plant, {n: given[n] for n in recipe.free})
    except InputError:
        return []
    out = []
    for name, value in implied.items():
        if name in recipe.free:
            continue
        have = given[name]
        if abs(have - value) > rel_tol * max(abs(value), 1e-12):
            out.append(f"{name} = {have:.6g} breaks {recipe.equations}, which give {name} = {value:.6g}")
    return out

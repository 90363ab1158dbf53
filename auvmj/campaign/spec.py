"""A campaign: controllers x a grid of scenario values x random samples, read from one TOML file.

The file (every table but [campaign] optional)::

    [campaign]
    name = "servo-sensitivity"
    controllers = ["pd_i", "i_1st", "i_2nd"]   # or a user's: "lead_lag.py:LeadLagI", "pkg.mod:Class"
    samples = 200                 # draws per grid point, for the random axes (default 1)
    seed = 1                      # default 0
    batch_size = 32               # episodes per batch (a part file each; default 32)

    [base]                        # a scenario (auvmj.scenario), or: scenario = "path.toml"
    mode = "realistic"

    [axes]                        # dotted scenario keys
    "servo.lag_s" = { uniform = [0.02, 0.2] }        # [low, high)
    "plant.a0" = { normal = [14.8, 1.5] }            # [mean, standard deviation]
    "servo.rate_deg_s" = { lognormal = [4.5, 0.3] }  # [mu, sigma] of the log (numpy's lognormal)
    "sensors.pitch_noise_deg" = { choice = [0.0, 0.05, 0.1] }
    "reference.amplitude_deg" = [0.5, 1.0, 2.0]     # a list is a grid axis

    [criteria]                    # an episode passes when all hold; a null metric fails
    overshoot_pct = { max = 5.0 }
    steady_state_error = { max_abs = 0.02 }

Episodes are numbered ``((grid point * samples) + sample) * controllers + controller``: the
controllers of one draw are neighbours (and share a batch, and a vehicle). The random values of a
(grid point, sample) pair come from ``SeedSequence(seed, spawn_key=(grid point, sample))`` and that
pair alone, the same for every controller (common random numbers: paired comparisons), and so does
the scenario's own seed (sensor noise, waves): results depend on neither workers, order nor retries.

A controller is any reference of :mod:`controllers.resolve`; a file's path is taken from the
campaign file's directory, and every worker imports the file by that path (a Ray job ships it, see
:mod:`auvmj.campaign.execute`). The rows name each controller as the spec writes it. The contents
of each controller file are part of the fingerprint, so a changed file is refused on ``--resume``.
``tf`` takes its polynomials from ``[base.controller] num, den`` (with ``tf`` the only controller).

A bad spec is one :class:`~auvmj.errors.InputError` line naming the key; a drawn value the vehicle
cannot take is not a spec error but that episode's ``error`` row (:func:`Campaign.scenario`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from auvmj import scenario as scenarios
from auvmj.errors import InputError

DISTRIBUTIONS = ("uniform", "normal", "lognormal", "choice")
CRITERIA = ("max", "min", "max_abs")
CAMPAIGN_KEYS = ("name", "controllers", "samples", "seed", "batch_size")
TABLES = ("campaign", "base", "axes", "criteria")


@dataclass(frozen=True)
class Axis:
    """One dotted scenario key: a grid (``values``) or a distribution (``kind`` and ``params``)."""

    key: str
    kind: str  # "grid" or one of DISTRIBUTIONS
    params: tuple  # grid/choice: the values; uniform/normal/lognormal: two numbers

    @property
    def is_grid(self) -> bool:
        return self.kind == "grid"

    @property
    def numeric(self) -> bool:
        if self.kind in ("grid", "choice"):
            return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in self.params)
        return True

    def draw(self, rng: np.random.Generator):
        a = self.params
        if self.kind == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.kind == "normal":
            return float(rng.normal(a[0], a[1]))
        if self.kind == "lognormal":
            return float(rng.lognormal(a[0], a[1]))
        return a[int(rng.integers(len(a)))]  # choice


@dataclass(frozen=True)
class Criterion:
    metric: str
    bound: str  # max | min | max_abs
    value: float

    def holds(self, x) -> bool:
        if x is None or (isinstance(x, float) and not math.isfinite(x)):
            return False
        if self.bound == "max":
            return x <= self.value
        if self.bound == "min":
            return x >= self.value
        return abs(x) <= self.value


@dataclass(frozen=True)
class Draw:
    """What one episode runs: its number, controller, the axes' values and the scenario seed."""

    episode: int
    controller: str
    grid_point: int
    sample: int
    seed: int
    values: dict[str, Any]


MAX_EPISODES = 10**8  # a campaign larger than this is refused unless the caller raises the limit


@dataclass(frozen=True)
class Campaign:
    name: str
    controllers: tuple[str, ...]  # as the spec names them (the rows' ``controller``)
    samples: int
    seed: int
    batch_size: int
    base: dict[str, Any]  # scenario data (TOML-able), validated
    axes: tuple[Axis, ...]
    criteria: tuple[Criterion, ...]
    fingerprint: str  # of everything that decides the rows
    references: tuple[str, ...] = ()  # per controller, the reference that imports it from anywhere
    sources: tuple[str, ...] = ()  # per controller file, sha256 of its text (part of the fingerprint)

    def reference(self, controller: str) -> str:
        """The reference every worker imports ``controller`` (a name in :attr:`controllers`) by."""
        # a name not in the spec (a campaign whose controllers were replaced) is its own reference
        return dict(zip(self.controllers, self.references)).get(controller, controller)

    @property
    def files(self) -> tuple[str, ...]:
        """The controller files, absolute (each worker imports them; a Ray job ships them)."""
        from controllers import resolve

        out = []
        for ref in self.references:
            parts = resolve.split(ref)
            if parts is not None and resolve.is_file_reference(parts[0]):
                out.append(parts[0])
        return tuple(out)

    @property
    def grid_axes(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if a.is_grid)

    @property
    def grid_points(self) -> int:
        return math.prod(len(a.params) for a in self.grid_axes)

    @property
    def episodes(self) -> int:
        return self.grid_points * self.samples * len(self.controllers)

    @property
    def batch_count(self) -> int:
        return -(-self.episodes // self.batch_size)

    def batch(self, number: int) -> range:
        """The episodes of batch ``number`` (0 .. :attr:`batch_count` - 1)."""
        if not 0 <= number < self.batch_count:
            raise IndexError(f"batch {number} of a campaign of {self.batch_count} batches")
        start = number * self.batch_size
        return range(start, min(start + self.batch_size, self.episodes))

    def batches(self) -> Batches:
        """Every batch, as a sequence computed on demand (memory bounded whatever the campaign's size)."""
        return Batches(self)

    def check_size(self, max_episodes: int = MAX_EPISODES) -> None:
        """Refuse a campaign of more than ``max_episodes`` episodes before any work, with its count."""
        if self.episodes > max_episodes:
            shape = " x ".join([*(f"{len(a.params)} ({a.key})" for a in self.grid_axes), f"{self.samples} samples",
                                f"{len(self.controllers)} controllers"])
            raise InputError(f"campaign: {self.episodes} episodes ({shape}) is more than the limit of "
                             f"{max_episodes}: give --max-episodes N to raise it")

    def draw(self, episode: int) -> Draw:
        """The controller, axis values and scenario seed of ``episode`` (a pure function of it)."""
        nc = len(self.controllers)
        draw_index, c = divmod(episode, nc)
        g, s = divmod(draw_index, self.samples)
        ss = np.random.SeedSequence(self.seed, spawn_key=(g, s))
        rng = np.random.default_rng(ss)
        values: dict[str, Any] = {}
        grid = self.grid_axes
        rest = g
        for axis in reversed(grid):  # the last grid axis varies fastest
            rest, k = divmod(rest, len(axis.params))
            values[axis.key] = axis.params[k]
        for axis in self.axes:  # random axes in the file's order, one stream per pair
            if not axis.is_grid:
                values[axis.key] = axis.draw(rng)
        seed = int(ss.generate_state(2, dtype=np.uint64)[1] >> np.uint64(1))
        return Draw(episode, self.controllers[c], g, s, seed, {a.key: values[a.key] for a in self.axes})

    def scenario(self, d: Draw) -> scenarios.Scenario:
        """The episode's scenario; an :class:`InputError` when a drawn value is out of its range."""
        data = json.loads(json.dumps(self.base))
        data["seed"] = d.seed
        data.setdefault("controller", {})["id"] = self.reference(d.controller)
        for key, value in d.values.items():
            _set_dotted(data, key, value)
        return scenarios.from_dict(data, source=f"episode {d.episode}", base_dir=None)

    def passed(self, metrics: dict[str, Any]) -> bool | None:
        if not self.criteria:
            return None
        return all(c.holds(metrics.get(c.metric)) for c in self.criteria)


class Batches(Sequence):
    """A campaign's batches (each a ``range`` of episode numbers), computed when asked for."""

    def __init__(self, campaign: Campaign) -> None:
        self.campaign = campaign

    def __len__(self) -> int:
        return self.campaign.batch_count

    def __getitem__(self, number):
        if isinstance(number, slice):
            return [self.campaign.batch(i) for i in range(*number.indices(len(self)))]
        if number < 0:
            number += len(self)
        return self.campaign.batch(number)


def _set_dotted(data: dict, key: str, value: Any) -> None:
    *tables, last = key.split(".")
    for t in tables:
        data = data.setdefault(t, {})
    data[last] = value


def _fail(key: str, value: Any, what: str) -> InputError:
    return InputError(f"campaign: {key} = {value!r}: {what}")


def _number(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _fail(key, v, "must be a finite number")
    return float(v)


def _axis(key: str, value: Any, base: scenarios.Scenario) -> Axis:
    where = f"axes.{key!r}"
    if not _known_key(key, base):
        raise _fail(where, value, "is not a scenario key (a dotted key such as \"servo.lag_s\")")
    if isinstance(value, list):
        if not value:
            raise _fail(where, value, "an empty grid axis: give at least one value")
        return Axis(key, "grid", tuple(value))
    if not isinstance(value, dict) or len(value) != 1:
        raise _fail(where, value, f"must be a list (a grid) or one of {{ {' | '.join(DISTRIBUTIONS)} = [...] }}")
    (kind, params), = value.items()
    if kind not in DISTRIBUTIONS:
        raise _fail(where, value, f"unknown distribution {kind!r}; expected one of {', '.join(DISTRIBUTIONS)}")
    if not isinstance(params, list) or not params:
        raise _fail(f"{where}.{kind}", params, "must be a non-empty list")
    if kind == "choice":
        return Axis(key, kind, tuple(params))
    if len(params) != 2:
        raise _fail(f"{where}.{kind}", params, "takes two numbers")
    a, b = (_number(f"{where}.{kind}", p) for p in params)
    if kind == "uniform" and not a < b:
        raise _fail(f"{where}.uniform", params, "needs low < high")
    if kind == "uniform" and not math.isfinite(b - a):  # numpy's uniform draws low + (high - low) u
        raise _fail(f"{where}.uniform", params, "has high - low beyond a float: give a range narrower than 1.8e308")
    if kind in ("normal", "lognormal") and not b > 0:
        raise _fail(f"{where}.{kind}", params, "needs a positive standard deviation (the second number)")
    return Axis(key, kind, (a, b))


def _known_key(key: str, base: scenarios.Scenario) -> bool:
    parts = key.split(".")
    if parts[:2] == ["controller", "params"] and len(parts) == 3:
        return True
    if parts[0] == "reference" and len(parts) == 2:
        from auvmj.scenario.reference import DEPTH_REFERENCE_KEYS

        return parts[1] in {k for table in (scenarios.REFERENCE_KEYS, DEPTH_REFERENCE_KEYS)
                            for keys in table.values() for k in keys}
    if parts in (["cruise_speed_m_s"], ["vehicle"]):  # absent from the base's text while they are the defaults
        return True
    node: Any = base.to_dict()
    for p in parts:
        if not isinstance(node, dict) or p not in node:
            return False
        node = node[p]
    return not isinstance(node, dict) and parts != ["seed"] and parts[:2] != ["controller", "id"]


def _criterion(metric: str, value: Any) -> Criterion:
    from auvmj.campaign.results import METRIC_RANGES, METRICS, TEXT_METRICS

    if metric not in METRICS:
        raise _fail(f"criteria.{metric}", value, f"unknown metric; the metrics are {', '.join(METRICS)}")
    if not isinstance(value, dict) or len(value) != 1 or next(iter(value)) not in CRITERIA:
        raise _fail(f"criteria.{metric}", value, f"must be {{ {' | '.join(CRITERIA)} = NUMBER }}")
    (bound, x), = value.items()
    where = f"criteria.{metric}.{bound}"
    if metric in TEXT_METRICS:
        raise _fail(f"criteria.{metric}", value, "is a text (why a figure is missing), not a number to bound")
    x = _number(where, x)
    # a bound no value of the metric can meet: every episode would fail, which is a typo, not a finding
    low, high = METRIC_RANGES.get(metric, (-math.inf, math.inf))
    if bound == "max_abs" and x < 0:
        raise _fail(where, x, "no absolute value is negative, so the criterion can never hold; give a bound >= 0")
    if bound in ("max", "max_abs") and x < low:
        raise _fail(where, x, f"{metric} is never below {low:g}, so the criterion can never hold")
    if bound == "min" and x > high:
        raise _fail(where, x, f"{metric} is never above {high:g}, so the criterion can never hold")
    return Criterion(metric, bound, x)


def _whole(key: str, v: Any, low: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise _fail(key, v, f"must be a whole number >= {low}")
    return v


def loads(text: str, *, base_dir: Path | None = None) -> Campaign:
    from auvmj.inputs import parse_toml

    data = parse_toml(text, "campaign file")  # invalid TOML, or nested too deeply (RecursionError)
    for name, value in data.items():
        if name not in TABLES or not isinstance(value, dict):
            raise _fail(name, value, f"unknown key or not a table; the tables are {', '.join(TABLES)}")
    head = data.get("campaign")
    if head is None:
        raise InputError("campaign: the [campaign] table is missing (name, controllers, samples, seed)")
    for key in head:
        if key not in CAMPAIGN_KEYS:
            raise _fail(f"campaign.{key}", head[key], f"unknown key; the keys are {', '.join(CAMPAIGN_KEYS)}")
    from controllers import resolve

    ids = head.get("controllers")
    if not isinstance(ids, list) or not ids or not all(isinstance(i, str) for i in ids) or len(set(ids)) < len(ids):
        raise _fail("campaign.controllers", ids, f"must be a list of distinct controllers: {resolve.EXPECTED}")
    references = []
    for i in ids:
        try:
            references.append(resolve.canonical(i, base_dir))
            resolve.controller_class(references[-1])  # imported now: a bad file is refused before any work
        except InputError as exc:
            raise InputError(f"campaign: campaign.controllers: {exc}") from None
    if len(set(references)) < len(references):
        raise _fail("campaign.controllers", ids, "names one controller twice")
    name = head.get("name", "campaign")
    if not isinstance(name, str):
        raise _fail("campaign.name", name, "must be a string")
    base_data = dict(data.get("base", {}))
    if "scenario" in base_data:
        path = base_data.pop("scenario")
        if not isinstance(path, str):
            raise _fail("base.scenario", path, "must be the path of a scenario file")
        p = Path(path) if base_dir is None or Path(path).is_absolute() else base_dir / path
        loaded = scenarios.load(p).to_dict()
        loaded.pop("seed", None)
        base_data = _merged(loaded, base_data)
    if "seed" in base_data:
        raise _fail("base.seed", base_data["seed"], "each episode's seed comes from [campaign] seed; remove it")
    controller = base_data.get("controller", {})
    own = isinstance(controller, dict) and any(controller.get(k) for k in ("params", "num", "den"))
    if isinstance(controller, dict) and ("id" in controller or (own and len(ids) > 1)):
        raise _fail("base.controller", controller, "the controllers come from [campaign] controllers "
                    "(params, num and den only with one controller)")
    base_data.setdefault("controller", {})
    try:
        base = scenarios.from_dict({**base_data, "controller": {**base_data["controller"], "id": references[0]}},
                                   source="campaign [base]", base_dir=base_dir)
    except InputError as exc:
        raise InputError(str(exc)) from None
    axes = tuple(_found_beside(_axis(k, v, base), base_dir) for k, v in data.get("axes", {}).items())
    criteria = tuple(_criterion(k, v) for k, v in data.get("criteria", {}).items())
    resolved = base.to_dict()
    del resolved["controller"]["id"]
    if "seed" in resolved:
        del resolved["seed"]
    camp = Campaign(
        name=name,
        controllers=tuple(ids),
        samples=_whole("campaign.samples", head.get("samples", 1), 1),
        seed=_whole("campaign.seed", head.get("seed", 0), 0),
        batch_size=_whole("campaign.batch_size", head.get("batch_size", 32), 1),
        base=resolved,
        axes=axes,
        criteria=criteria,
        fingerprint="",
        references=tuple(references),
    )
    camp = dataclasses.replace(camp, sources=tuple(_file_hash(f) for f in camp.files))
    return dataclasses.replace(camp, fingerprint=_fingerprint(camp))


def _file_hash(path: str) -> str:
    return hashlib.sha256(scenarios.read_text_file(Path(path), "controller file", "a Python file").encode()).hexdigest()


def _found_beside(axis: Axis, base_dir: Path | None) -> Axis:
    """A ``vehicle`` axis's files found beside the campaign file, as [base]'s are, and made absolute (each episode's
    scenario is made without a folder to find them in)."""
    if axis.key != "vehicle" or base_dir is None:
        return axis
    params = tuple(str((base_dir / v).resolve()) if isinstance(v, str) and v.endswith(".xml") and
                   not Path(v).expanduser().is_absolute() else v for v in axis.params)
    return dataclasses.replace(axis, params=params)


def _merged(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _fingerprint(c: Campaign) -> str:
    """Of what decides the rows: the controllers by name and their files by content (not their
    absolute paths, so a moved campaign directory resumes)."""
    payload = dataclasses.asdict(dataclasses.replace(c, fingerprint=""))
    del payload["references"]
    if not c.sources:
        del payload["sources"]
    ref = c.base.get("reference", {})
    if ref.get("kind") == "file":  # the reference CSV by content: a changed file is another campaign (--resume refuses it)
        try:
            payload["reference_sha256"] = hashlib.sha256(Path(ref["path"]).read_bytes()).hexdigest()
        except OSError:
            pass  # read, and refused if unreadable, where the scenario loads it
    files = [c.base["vehicle"]] if str(c.base.get("vehicle", "")).endswith(".xml") else []
    files += [v for a in c.axes if a.key == "vehicle" for v in a.params if isinstance(v, str) and v.endswith(".xml")]
    for i, path in enumerate(files):  # vehicle files by content, as the reference CSV (none: fingerprints kept)
        try:
            payload[f"vehicle_sha256_{i}"] = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        except OSError:
            pass  # read, and refused if unreadable, where the vehicle is built
    text = json.dumps(payload, sort_keys=True, default=list)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def load(path: str | Path) -> Campaign:
    p = Path(path)
    text = scenarios.read_text_file(p, "campaign file")
    try:
        return loads(text, base_dir=p.resolve().parent)
    except InputError as exc:
        raise InputError(f"{p}: {exc}") from None

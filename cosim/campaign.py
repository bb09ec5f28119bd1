"""Robustness campaigns: Monte Carlo dispersions and parameter sweeps of the closed loop.

A campaign file (TOML, ``scenarios/campaigns/NAME.toml``) names a base
scenario and either

* ``[monte_carlo]``: a number of runs, a seed and ``[[monte_carlo.dispersions]]``,
  each drawing one target parameter from a uniform or normal distribution,
  relative to its nominal value or absolute, optionally truncated; or
* ``[sweep]``: ``[[sweep.axes]]``, one or two, each a list of values for one
  target (or several targets set to the same value), run as a full grid.
* ``[sensitivity]``: uncertain parameters, each uniform over a range, a
  method (``sobol``: Saltelli's design and Sobol indices; ``morris``:
  elementary effects), a seed and the outputs to analyse; the table, the
  design and the indices are :mod:`cosim.sensitivity`'s (the parameters
  are held as uniform :class:`Dispersion` s, so they are checked and
  applied as Monte Carlo dispersions are; run ``i`` is the design's row
  ``i``).

A target is ``component.parameter`` (any FMU's parameter, e.g. ``plant.m``,
``inner.k``), ``vehicle.NAME`` (a vehicle parameter: by default only the
plant, the truth, gets the drawn value while the controllers' nominal models
keep theirs -- model mismatch; ``apply_to = "both"`` gives every FMU that
declares it the same value), ``step.component`` (a communication step,
checked to stay commensurate with the others and with the run's duration)
or ``event.NAME.FIELD``: a field of the base scenario's event named ``NAME``
(:mod:`cosim.events`) -- ``value`` (a connection event's gain, bias, delay
[s], noise standard deviation or override; a parameter event's value or
factor), ``time`` [s] or ``until`` [s].  Each run's events are the base
scenario's with the drawn fields set and checked again by
:func:`cosim.events.changed` (the same rules as in a scenario file), and
criteria whose window starts at a moved event (``after_event``) move with
it.

This module holds the file format and its checks (one-line
:class:`cosim.scenario.ScenarioError` naming the key, exit code 2 in the
CLI; every run passes a scenario file's run limits, and a campaign holds at
most :data:`MAX_RUNS` runs, refused before any value is built), the plan of
the runs (:class:`Plan`: every run's values checked before anything runs,
each run built when it is asked for, so the plan's size costs no memory:
run ``i``'s seed comes from ``numpy.random.SeedSequence(seed,
spawn_key=(i,))``, the ``i``-th child of ``SeedSequence(seed).spawn``, so a
run's values do not depend on how many runs there are or on which worker
runs it), and :func:`run_one`, the plain
function of one run that the Dask driver (:mod:`tooling.campaign`) maps over
the plan and that the tests call directly.  Metrics and criteria are
:mod:`cosim.results`' (one definition of each).
"""

from __future__ import annotations

import hashlib
import itertools
import math
import os
import re
import shutil
import sys
import time as _time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping, Optional

import numpy as np

from cosim import events as _events
from cosim import system
from cosim.timing import ConfigurationError, base_step, to_fraction
from cosim.criteria import criterion
from cosim.reader import Reader
from cosim.signals import TRAJECTORY_SIGNALS, TRAJECTORY_UNITS
from cosim.scenario import (SCENARIO_DIR, Criterion, Scenario, ScenarioError, list_scenarios,
                            load_scenario, read_name_and_description, read_toml_file,
                            resolve_vehicle, scenario_path)
from cosim.scenario_steps import read_steps

CAMPAIGN_DIR = SCENARIO_DIR / "campaigns"

DISTRIBUTIONS = ("uniform", "normal")
KINDS = ("relative", "absolute")
APPLY_TO = ("plant", "both")
SPACINGS = ("linear", "log")
MAX_RUNS = 1_000_000
"""At most this many runs in a campaign: a Monte Carlo's ``runs`` (and ``--runs``),
a sweep's grid (the product of its axes' lengths), refused before any value is
built.  The plan is built one run at a time (:class:`Plan`), so the largest
campaign starts in seconds with bounded memory."""
MIN_TRUNCATED_MASS = 0.01
"""A truncated normal dispersion keeps at least this share of the normal's
probability (``truncate`` >= 0.0125): its draws are redrawn until they fall
inside (the values of every seed stay those of the rejection sampler), at
most 100 draws per value on average."""


STATUSES = ("completed", "failed", "error")


# ---------------------------------------------------------------------------
# The campaign file


@dataclass(frozen=True)
class Target:
    """What one dispersed or swept name sets.

    ``kind`` is ``"parameter"`` (``component.name``), ``"vehicle"``
    (``vehicle.name``), ``"step"`` (``step.component``) or ``"event"``
    (``event.name.event_field``, ``name`` the event's, ``event_field`` one of
    :data:`cosim.events.FIELDS`).
    """

    text: str
    kind: str
    component: Optional[str]
    name: str
    event_field: Optional[str] = None


@dataclass(frozen=True)
class Dispersion:
    """One Monte Carlo dispersion (see the module docstring).

    ``uniform``: x ~ U(-half_width, half_width); ``normal``: x ~ N(0, sigma),
    redrawn while |x| > truncate * sigma when ``truncate`` is given.  The value
    is nominal * (1 + x) (``relative``) or nominal + x (``absolute``, in the
    parameter's unit).
    """

    target: Target
    key: str                     # "monte_carlo.dispersions[i]" for messages
    distribution: str
    kind: str
    half_width: Optional[float]
    sigma: Optional[float]
    truncate: Optional[float]
    apply_to: str

    def draw(self, rng: np.random.Generator, nominal: float) -> float:
        if self.distribution == "uniform":
            x = rng.uniform(-self.half_width, self.half_width)
        else:
            while True:
                x = rng.normal(0.0, self.sigma)
                if self.truncate is None or abs(x) <= self.truncate * self.sigma:
                    break
        return self.at(x, nominal)

    def at(self, x: float, nominal: float) -> float:
        """The value at offset ``x``: nominal * (1 + x) (relative) or nominal + x."""
        return float(nominal * (1.0 + x) if self.kind == "relative" else nominal + x)

    def bounds(self, nominal: float) -> Optional[tuple[float, float]]:
        """The smallest and largest value a draw can take (None: unbounded)."""
        if self.distribution == "uniform":
            w = self.half_width
        elif self.truncate is not None:
            w = self.truncate * self.sigma
        else:
            return None
        lo, hi = ((nominal * (1 - w), nominal * (1 + w)) if self.kind == "relative"
                  else (nominal - w, nominal + w))
        return (min(lo, hi), max(lo, hi))


@dataclass(frozen=True)
class Axis:
    """One sweep axis: every target takes each of ``values`` in turn."""

    targets: tuple[Target, ...]
    key: str
    values: tuple[float, ...]
    apply_to: str


@dataclass(frozen=True)
class Campaign:
    """A checked campaign file."""

    path: Path
    name: str
    description: str
    scenario: Scenario            # the base scenario, stop_time applied
    kind: str                     # "monte_carlo" | "sweep" | "sensitivity"
    runs: int
    seed: Optional[int]
    dispersions: tuple[Dispersion, ...] = ()
    axes: tuple[Axis, ...] = ()
    trajectory_interval: float = 1.0
    dropped_criteria: tuple[str, ...] = ()
    text: str = field(default="", repr=False)
    sensitivity: Optional[object] = None   # cosim.sensitivity.Sensitivity; its parameters
                                           # are the dispersions (uniform)

    @property
    def columns(self) -> list[str]:
        """The parameter columns of ``runs.csv``: every target, in file order."""
        if self.kind != "sweep":
            return [d.target.text for d in self.dispersions]
        return [t.text for a in self.axes for t in a.targets]


def campaign_path(name_or_path: str | Path) -> Path:
    """``scenarios/campaigns/NAME.toml`` for a bare name, else the path itself."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.parent != Path("."):
        return p
    return CAMPAIGN_DIR / f"{p.name}.toml"


def list_campaigns() -> list[Path]:
    return sorted(CAMPAIGN_DIR.glob("*.toml"))


def _target(r: Reader, key: str, text, events=()) -> Target:
    if not isinstance(text, str):
        raise ScenarioError(r.path, key, f"expected a string 'component.parameter', "
                                         f"'vehicle.NAME', 'step.component' or "
                                         f"'event.NAME.FIELD', got {text!r}")
    head, dot, name = text.partition(".")
    if head == "event":
        return _event_target(r, key, text, events)
    components = [c.name for c in system.COMPONENTS]
    if not dot or not name or "." in name:
        raise ScenarioError(r.path, key, f"{text!r}: expected 'component.parameter', "
                                         "'vehicle.NAME' or 'step.component'")
    if head == "step":
        if name not in components:
            raise ScenarioError(r.path, key, f"{text!r}: no FMU {name!r} in the system "
                                             f"(components: {', '.join(components)})")
        return Target(text, "step", name, name)
    if head == "vehicle":
        return Target(text, "vehicle", None, name)
    if head not in components:
        raise ScenarioError(r.path, key, f"{text!r}: no FMU {head!r} in the system "
                                         f"(components: {', '.join(components)}, or 'vehicle', "
                                         "'step', 'event')")
    return Target(text, "parameter", head, name)


def _event_target(r: Reader, key: str, text: str, events) -> Target:
    """``event.NAME.FIELD``: NAME an event of the base scenario (it may hold dots),
    FIELD one it has (:func:`cosim.events.fields`)."""
    name, dot, what = text[len("event."):].rpartition(".")
    fields = " or ".join(f"'event.NAME.{f}'" for f in _events.FIELDS)
    if not dot or not name or what not in _events.FIELDS:
        raise ScenarioError(r.path, key, f"{text!r}: expected {fields} (NAME an event of "
                                         "the base scenario)")
    by_name = {e.name: e for e in events}
    if name not in by_name:
        known = ", ".join(repr(n) for n in by_name)
        known = f"its events: {known}" if known else "it has no [[events]]"
        raise ScenarioError(r.path, key, f"{text!r}: the base scenario has no event {name!r} "
                                         f"({known})")
    e = by_name[name]
    if what not in _events.fields(e):
        why = ("it is a stuck event: it holds the value it finds and has no value"
               if what == "value" else "it has no until: it lasts to the end of the run")
        raise ScenarioError(r.path, key, f"{text!r}: event {name!r} ({e.describe()}) cannot be "
                                         f"changed there, {why} (its fields: "
                                         f"{', '.join(_events.fields(e))})")
    return Target(text, "event", None, name, what)


def _apply_to(r: Reader, targets) -> str:
    apply_to = r.string("apply_to", required=False, default="plant", choices=APPLY_TO)
    if r.has("apply_to") and any(t.kind != "vehicle" for t in targets):
        raise r.error("apply_to", "applies to 'vehicle.NAME' targets only (a "
                                  "'component.parameter' target sets that one FMU)")
    return apply_to


def _dispersion(r: Reader, events=()) -> Dispersion:
    target = _target(r, r.key("target"), r.string("target"), events)
    if target.kind == "step":
        raise r.error("target", f"{target.text!r}: a communication step is swept, not dispersed")
    distribution = r.string("distribution", choices=DISTRIBUTIONS)
    kind = r.string("kind", required=False, default="relative", choices=KINDS)
    half_width = sigma = truncate = None
    if distribution == "uniform":
        half_width = r.number("half_width", positive=True)
        for wrong in ("sigma", "truncate"):
            if r.has(wrong):
                raise r.error(wrong, "applies to distribution 'normal' only (uniform takes "
                                     "half_width)")
    else:
        sigma = r.number("sigma", positive=True)
        truncate = r.number("truncate", required=False, positive=True)
        if truncate is not None and math.erf(truncate / math.sqrt(2.0)) < MIN_TRUNCATED_MASS:
            kept = math.erf(truncate / math.sqrt(2.0))
            least = _least_truncate()
            raise r.error("truncate", f"{truncate:g} keeps {kept:.3g} of the normal's probability "
                                      f"(|x| <= {truncate:g} sigma): each value would be redrawn "
                                      f"about {1 / kept if kept else math.inf:.3g} times; give at "
                                      f"least {least:.4g} ({100 * MIN_TRUNCATED_MASS:g} % kept) "
                                      "or a uniform dispersion")
        if r.has("half_width"):
            raise r.error("half_width", "applies to distribution 'uniform' only (normal "
                                        "takes sigma, truncate)")
    if kind == "relative":
        widest = half_width if half_width is not None else (
            truncate * sigma if truncate is not None else None)
        if widest is not None and widest >= 1.0:
            raise r.error("half_width" if half_width is not None else "truncate",
                          f"a relative dispersion of {widest:g} (x {100 * widest:g} %) can "
                          "reach zero or change the sign of the parameter")
    apply_to = _apply_to(r, [target])
    r.finish()
    return Dispersion(target, r.prefix.rstrip("."), distribution, kind, half_width, sigma,
                      truncate, apply_to)


def _least_truncate() -> float:
    """The smallest ``truncate`` that keeps :data:`MIN_TRUNCATED_MASS` (bisection on erf)."""
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if math.erf(mid / math.sqrt(2.0)) < MIN_TRUNCATED_MASS else (lo, mid)
    return hi


def _axis(r: Reader, events=()) -> Axis:
    if r.has("target") == r.has("targets"):
        raise r.error("target", "give target (one name) or targets (a list set to the same "
                                "value), not both" if r.has("target") else
                                "missing (required): target or targets")
    if r.has("target"):
        targets = (_target(r, r.key("target"), r.string("target"), events),)
    else:
        names = r.list_of("targets", str)
        if not names:
            raise r.error("targets", "empty list")
        targets = tuple(_target(r, f"{r.key('targets')}[{i}]", n, events)
                        for i, n in enumerate(names))
        if len({t.text for t in targets}) != len(targets):
            raise r.error("targets", f"a target is named twice: {names}")
    if r.has("values"):
        for wrong in ("from", "to", "count", "spacing"):
            if r.has(wrong):
                raise r.error(wrong, "give values or from/to/count, not both")
        raw = r.table["values"]
        r.used.add("values")
        if isinstance(raw, list) and len(raw) > MAX_RUNS:
            raise r.error("values", f"{len(raw)} values, above the limit of {MAX_RUNS:.0e} runs "
                                    "of a campaign")
        if not isinstance(raw, list) or not raw or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in raw):
            raise r.error("values", f"expected a non-empty list of numbers, got {raw!r}")
        values = [float(v) for v in raw]
        for v in values:
            if not math.isfinite(v):
                raise r.error("values", f"{v!r} is not a finite number")
    else:
        lo, hi = r.number("from"), r.number("to")
        count = r.table.get("count")
        r.used.add("count")
        if isinstance(count, bool) or not isinstance(count, int) or count < 2:
            raise r.error("count", f"expected an integer >= 2, got {count!r}")
        if count > MAX_RUNS:   # refused before the values are built
            raise r.error("count", f"{count} values, above the limit of {MAX_RUNS:.0e} runs of a "
                                   "campaign")
        spacing = r.string("spacing", required=False, default="linear", choices=SPACINGS)
        if spacing == "log":
            if lo <= 0 or hi <= 0:
                raise r.error("from", "log spacing needs positive from and to")
            values = list(np.geomspace(lo, hi, count))
        else:
            values = list(np.linspace(lo, hi, count))
        values = [float(f"{v:.12g}") for v in values]   # 0.1 stays 0.1, not 0.1000000000004
    if len(set(values)) != len(values):
        raise r.error("values", f"a value appears twice: {values}")
    apply_to = _apply_to(r, targets)
    r.finish()
    return Axis(targets, r.prefix.rstrip("."), tuple(values), apply_to)


def load_campaign(name_or_path: str | Path) -> Campaign:
    """Read and check a campaign file on its own (the FMUs are checked by :func:`plan`).

    Raises
    ------
    ScenarioError
        Naming the file, the key and the reason.
    """
    path = campaign_path(name_or_path)
    text, data = read_toml_file(path, "campaign", list_campaigns)
    r = Reader(path, data)
    name, description = read_name_and_description(r)
    base = r.string("scenario")
    base_path = scenario_path(base)
    if not base_path.is_absolute() and base_path.parent != SCENARIO_DIR and (
            path.parent / base_path).exists():
        base_path = path.parent / base_path
    try:
        scenario = load_scenario(base_path)
    except ScenarioError as exc:
        raise r.error("scenario", f"{base!r}: {exc}") from None
    stop = r.number("stop_time", required=False, unit="s")
    dropped: list[str] = []
    if stop is not None:
        scenario, dropped = _with_stop_time(r, scenario, stop)
    interval = r.number("trajectory_interval", required=False, default=1.0, unit="s",
                        positive=True)
    if (to_fraction(interval) / to_fraction(scenario.output_interval)).denominator != 1:
        raise r.error("trajectory_interval", f"{interval:g} s is not a multiple of the "
                                             f"scenario's output_interval "
                                             f"{scenario.output_interval:g} s")

    if sum(map(r.has, ("monte_carlo", "sweep", "sensitivity"))) != 1:
        raise r.error("monte_carlo", "give exactly one of [monte_carlo], [sweep] and "
                                     "[sensitivity]")
    common = dict(path=path, name=name, description=description, scenario=scenario,
                  trajectory_interval=interval, dropped_criteria=tuple(dropped), text=text)
    if r.has("sensitivity"):   # cosim.sensitivity: the table, the design, the indices
        from cosim import sensitivity as sens
        s, parameters, runs = sens.read(r, scenario, MAX_RUNS)
        r.finish()
        return Campaign(kind="sensitivity", runs=runs, seed=s.seed, dispersions=parameters,
                        sensitivity=s, **common)
    if r.has("monte_carlo"):
        mc = r.sub("monte_carlo")
        runs = mc.table.get("runs")
        mc.used.add("runs")
        if isinstance(runs, bool) or not isinstance(runs, int) or not 1 <= runs <= MAX_RUNS:
            raise mc.error("runs", f"expected an integer in [1, {MAX_RUNS}], got {runs!r}")
        seed = mc.table.get("seed")
        mc.used.add("seed")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise mc.error("seed", f"expected a non-negative integer, got {seed!r}")
        tables = mc.list_of("dispersions", dict, required=True)
        if not tables:
            raise mc.error("dispersions", "empty: give at least one [[monte_carlo.dispersions]]")
        dispersions = tuple(_dispersion(Reader(path, t, f"{mc.key('dispersions')}[{i}]."),
                                        scenario.events)
                            for i, t in enumerate(tables))
        _unique_targets(path, [(d.key, d.target) for d in dispersions])
        mc.finish()
        r.finish()
        return Campaign(kind="monte_carlo", runs=runs, seed=seed, dispersions=dispersions,
                        **common)
    sw = r.sub("sweep")
    tables = sw.list_of("axes", dict, required=True)
    if not 1 <= len(tables) <= 2:
        raise sw.error("axes", f"a sweep has one or two axes, got {len(tables)}")
    axes = tuple(_axis(Reader(path, t, f"{sw.key('axes')}[{i}]."), scenario.events)
                 for i, t in enumerate(tables))
    _unique_targets(path, [(a.key, t) for a in axes for t in a.targets])
    sw.finish()
    r.finish()
    runs = math.prod(len(a.values) for a in axes)
    if runs > MAX_RUNS:   # refused before the grid is built
        sizes = " x ".join(str(len(a.values)) for a in axes)
        raise sw.error("axes", f"the grid of {sizes} = {runs} runs is above the limit of "
                               f"{MAX_RUNS:.0e} runs of a campaign")
    campaign = Campaign(kind="sweep", runs=runs, seed=None, axes=axes, **common)
    raw = _raw_criteria(campaign)
    # every grid point's steps, events and event windows are checked now: they
    # depend on the axes that carry a step or an event target only, so each of
    # their combinations is checked once (the other axes at their first value)
    carrying = [j for j, a in enumerate(axes) if any(t.kind in ("step", "event")
                                                      for t in a.targets)]
    for combo in itertools.product(*(range(len(axes[j].values)) for j in carrying)):
        where = [0] * len(axes)
        for j, k in zip(carrying, combo):
            where[j] = k
        i = _grid_index(campaign, where)
        values = _grid_point(campaign, i)
        steps = _steps_of(campaign, values, f"{axes[0].key}")
        _run_events(campaign, values, steps, f"run {i}: ", raw)
    return campaign


def for_direct_loop(campaign: Campaign) -> Campaign:
    """The campaign with the criteria the direct loop cannot evaluate dropped (and said so):
    :mod:`cosim.direct` records :data:`cosim.direct.COLUMNS` only."""
    from cosim.direct import COLUMNS

    s = campaign.scenario
    kept = tuple(c for c in s.criteria if all(x in COLUMNS for x in c.signals()))
    dropped = tuple(f"{c.name} (not recorded by --direct)" for c in s.criteria if c not in kept)
    return replace(campaign, scenario=replace(s, criteria=kept),
                   dropped_criteria=campaign.dropped_criteria + dropped)


def _unique_targets(path, keyed) -> None:
    seen = {}
    for key, t in keyed:
        if t.text in seen:
            raise ScenarioError(path, key, f"target {t.text!r} is also set by {seen[t.text]}")
        seen[t.text] = key


def _scenario_limits(path, key: str, scenario: Scenario, steps: Mapping[str, float],
                     stop: float, told: str) -> None:
    """A run of ``scenario`` with ``steps`` up to ``stop`` passes the scenario file's
    checks of its steps and of the work it asks for (:func:`cosim.scenario_steps.read_steps`:
    :data:`cosim.scenario.MAX_BASE_STEPS`, :data:`cosim.scenario.MAX_RECORDED_ROWS`).

    Raises
    ------
    ScenarioError
        At ``key`` of the campaign file, the scenario's reason after ``told``.
    """
    table = {"steps": dict(steps), "output_interval": scenario.output_interval}
    try:
        read_steps(Reader(scenario.path, table), scenario.start_time, stop,
                    scenario.output_interval)
    except ScenarioError as exc:
        raise ScenarioError(path, key, f"{told}{exc.reason}") from None


def _with_stop_time(r: Reader, scenario: Scenario, stop: float):
    """The scenario shortened (or lengthened) to ``stop``, criteria outside it dropped."""
    if stop <= scenario.start_time:
        raise r.error("stop_time", f"{stop:g} s must be after the scenario's start_time "
                                   f"{scenario.start_time:g} s")
    duration = to_fraction(stop) - to_fraction(scenario.start_time)
    for comp, step in scenario.steps.items():
        if (duration / to_fraction(step)).denominator != 1:
            raise r.error("stop_time", f"the duration {float(duration):g} s is not a whole "
                                       f"number of {comp}'s steps ({step:g} s)")
    if (duration / to_fraction(scenario.output_interval)).denominator != 1:
        raise r.error("stop_time", f"the duration {float(duration):g} s is not a whole number "
                                   f"of output intervals ({scenario.output_interval:g} s)")
    _scenario_limits(r.path, "stop_time", scenario, scenario.steps, stop,
                     f"stop_time = {stop:g} s: ")
    for e in scenario.events:   # each event again, inside the new time span
        try:
            _events.changed(e, {}, scenario.steps, scenario.start_time, stop)
        except _events.EventError as exc:
            raise r.error("stop_time", f"{stop:g} s: {scenario.path.name}: {exc}") from None
    kept, dropped = [], []
    for c in scenario.criteria:
        if c.after >= stop or (c.before is not None and c.before > stop):
            dropped.append(c.name)
        else:
            kept.append(c)
    return replace(scenario, stop_time=stop, criteria=tuple(kept)), dropped


# ---------------------------------------------------------------------------
# The plan: every run's values, checked against the FMUs before anything runs


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs: plain data, picklable, the same on every worker."""

    index: int
    seed: Optional[int]
    values: Mapping[str, float]                     # target text -> value (runs.csv)
    scenario: Scenario                              # parameters and steps applied
    trajectory_interval: float


def run_seed(campaign_seed: int, index: int) -> int:
    """Run ``index``'s seed: 64 bits of ``SeedSequence(campaign_seed).spawn(...)[index]``."""
    child = np.random.SeedSequence(campaign_seed, spawn_key=(index,))
    return int(child.generate_state(1, dtype=np.uint64)[0])


def _grid_point(campaign: Campaign, i: int) -> dict[str, float]:
    """Grid point ``i`` of a sweep, in the order of ``itertools.product`` over the
    axes (the last axis fastest)."""
    where = []
    for axis in reversed(campaign.axes):
        i, k = divmod(i, len(axis.values))
        where.append(k)
    point = {}
    for axis, k in zip(campaign.axes, reversed(where)):
        for t in axis.targets:
            point[t.text] = axis.values[k]
    return point


def _grid_index(campaign: Campaign, where: list[int]) -> int:
    """The index of the grid point with value ``where[j]`` on axis ``j``."""
    i = 0
    for axis, k in zip(campaign.axes, where):
        i = i * len(axis.values) + k
    return i


def _targets(campaign: Campaign) -> dict[str, tuple[Target, str, str]]:
    """target text -> (target, key for messages, apply_to)."""
    if campaign.kind != "sweep":
        return {d.target.text: (d.target, d.key, d.apply_to) for d in campaign.dispersions}
    return {t.text: (t, a.key, a.apply_to) for a in campaign.axes for t in a.targets}


def _steps_of(campaign: Campaign, values: Mapping[str, float], key: str) -> dict[str, float]:
    s = campaign.scenario
    steps = dict(s.steps)
    changed = False
    for text, (t, k, _) in _targets(campaign).items():
        if t.kind == "step" and text in values:
            steps[t.component] = values[text]
            changed = True
            key = k
    if not changed:
        return steps
    where = ", ".join(f"{n} = {v:g} s" for n, v in steps.items())
    for comp, step in steps.items():
        if step <= 0:
            raise ScenarioError(campaign.path, key, f"step of {comp} = {step:g} s must be positive")
    try:
        base, _ = base_step(steps)
    except ConfigurationError as exc:
        raise ScenarioError(campaign.path, key, str(exc)) from None
    duration = to_fraction(s.stop_time) - to_fraction(s.start_time)
    for comp, step in steps.items():
        if (duration / to_fraction(step)).denominator != 1:
            raise ScenarioError(campaign.path, key, f"{comp} step {step:g} s does not divide the "
                                                    f"run's {float(duration):g} s into whole "
                                                    f"steps ({where})")
    for what, interval in (("output_interval", s.output_interval),
                           ("trajectory_interval", campaign.trajectory_interval)):
        if (to_fraction(interval) / base).denominator != 1:
            raise ScenarioError(campaign.path, key, f"the scenario's {what} {interval:g} s is not "
                                                    f"a multiple of the base step "
                                                    f"{float(base):g} s ({where})")
    _scenario_limits(campaign.path, key, s, steps, s.stop_time, f"{where}: ")
    return steps


def _raw_criteria(campaign: Campaign) -> Optional[list]:
    """The base scenario file's ``[[criteria]]`` tables as written (``after_event``
    unresolved), when an event's time or until is a target; else None."""
    if not any(t.kind == "event" and t.event_field != "value"
               for t, _, _ in _targets(campaign).values()):
        return None
    data = read_toml_file(campaign.scenario.path, "scenario", list_scenarios)[1]
    return list(data.get("criteria", []))


def _run_events(campaign: Campaign, values: Mapping[str, float], steps: Mapping[str, float],
                run: str, raw_criteria: Optional[list]) -> tuple[tuple, tuple[Criterion, ...]]:
    """A run's events and criteria: the base scenario's, with the event targets' values set.

    Each event a target changes is checked again by :func:`cosim.events.changed`
    (the scenario file's own rules: a time inside the run and before
    ``until``, a delay of whole steps of the receiver, a positive noise
    standard deviation...); so is every delay when the run's steps are not
    the scenario's.  A criterion whose window opens at an event
    (``after_event``) that moved is built again from its table
    (``raw_criteria``) with the scenario's own check (the window must hold
    samples inside the run).

    Raises
    ------
    ScenarioError
        Naming the campaign key of the target at fault, the run and the value.
    """
    s = campaign.scenario
    targets = _targets(campaign)
    changes: dict[str, dict[str, float]] = {}
    keys: dict[str, dict[str, str]] = {}
    for text, value in values.items():
        t, key, _ = targets[text]
        if t.kind == "event":
            changes.setdefault(t.name, {})[t.event_field] = value
            keys.setdefault(t.name, {})[t.event_field] = key
    step_key = next((k for t, k, _ in targets.values() if t.kind == "step"), "")
    restepped = dict(steps) != dict(s.steps)
    events, moved = [], {}
    for e in s.events:
        change = changes.get(e.name, {})
        delay = isinstance(e, _events.ConnectionEvent) and e.action == "delay"
        if not change and not (restepped and delay):
            events.append(e)
            continue
        try:
            new = _events.changed(e, change, steps, s.start_time, s.stop_time)
        except _events.EventError as exc:
            what = exc.key[len(e.key) + 1:]
            what = what if what in ("time", "until") else "value"
            mine = keys.get(e.name, {})
            key = mine.get(what) or next(iter(mine.values()), step_key)
            told = ", ".join(f"event.{e.name}.{f} = {v:.6g}{' s' if f != 'value' else ''}"
                             for f, v in change.items()) \
                or "the run's steps"
            raise ScenarioError(campaign.path, key, f"{run}{told}: {s.path.name}: {exc}") from None
        if new.time != e.time:
            moved[e.name] = new.time
        events.append(new)
    events = tuple(events)
    if changes:
        # a moved window may now overlap another event on the same parameter
        try:
            _events.check_overlaps(events)
        except _events.EventError as exc:
            name = next((n for n in changes if n in str(exc)), next(iter(changes)))
            key = next(iter(keys[name].values()))
            told = ", ".join(f"event.{n}.{f} = {v:.6g}{' s' if f != 'value' else ''}"
                             for n, c in changes.items() for f, v in c.items())
            raise ScenarioError(campaign.path, key, f"{run}{told}: {s.path.name}: {exc}") from None
    if not moved:
        return events, s.criteria
    tables = {t.get("name"): (j, t) for j, t in enumerate(raw_criteria or [])
              if isinstance(t, dict)}
    criteria = []
    for c in s.criteria:
        j, table = tables.get(c.name, (None, {}))
        name = table.get("after_event")
        if name not in moved:
            criteria.append(c)
            continue
        try:
            resolved = _events.criteria_windows([table], events)[0]
            criteria.append(criterion(Reader(s.path, resolved, f"criteria[{j}]."),
                                       s.start_time, s.stop_time, s.output_interval))
        except (_events.EventError, ScenarioError) as exc:
            key = keys[name].get("time") or next(iter(keys[name].values()))
            raise ScenarioError(campaign.path, key, f"{run}event.{name}.time = "
                                                    f"{moved[name]:.6g} s moves the window of "
                                                    f"criterion {c.name!r}: {exc}") from None
    return events, tuple(criteria)


def nominal_values(campaign: Campaign, infos: Mapping) -> dict[str, float]:
    """Each target's nominal value: the base scenario's (its event's field for
    ``event.NAME.FIELD``), else the FMU's start value."""
    merged = resolve_vehicle(campaign.scenario, infos)
    events = {e.name: e for e in campaign.scenario.events}
    out = {}
    for text, (t, key, _) in _targets(campaign).items():
        if t.kind == "step":
            out[text] = float(campaign.scenario.steps[t.component])
            continue
        if t.kind == "event":
            out[text] = float(getattr(events[t.name], t.event_field))
            continue
        comp = "plant" if t.kind == "vehicle" else t.component
        v = infos[comp].variables.get(t.name)
        if v is None or v.causality != "parameter":
            what = ("the plant (a vehicle parameter is one the plant declares)"
                    if t.kind == "vehicle" else infos[comp].model_name)
            params = ", ".join(sorted(infos[comp].names("parameter")))
            raise ScenarioError(campaign.path, f"{key}.target",
                                f"{text!r}: {what} has no parameter {t.name!r} "
                                f"(its parameters: {params})")
        if v.type not in ("Real", "Integer"):
            raise ScenarioError(campaign.path, f"{key}.target",
                                f"{text!r} is {v.type}; only Real and Integer parameters "
                                "can be dispersed or swept")
        if campaign.kind != "sweep" and v.type != "Real":
            raise ScenarioError(campaign.path, f"{key}.target",
                                f"{text!r} is {v.type}; only Real parameters are dispersed")
        out[text] = float(merged[comp].get(t.name, v.start))
    return out


def _carriers(name: str, infos: Mapping) -> list[str]:
    return [c for c, info in infos.items()
            if name in info.variables and info.variables[name].causality == "parameter"]


def _check_value(campaign: Campaign, infos, t: Target, key: str, value: float, run: str):
    comp = "plant" if t.kind == "vehicle" else t.component
    v = infos[comp].variables[t.name]
    unit = f" {v.unit}" if v.unit else ""
    if v.type == "Integer" and value != int(value):
        raise ScenarioError(campaign.path, key, f"{run}{t.text} = {value!r} is not an integer "
                                                f"({infos[comp].model_name}.{t.name} is Integer)")
    if v.minimum is not None and value < v.minimum:
        raise ScenarioError(campaign.path, key, f"{run}{t.text} = {value:.6g}{unit} is below the "
                                                f"minimum {v.minimum:g} of "
                                                f"{infos[comp].model_name}.{t.name}")
    if v.maximum is not None and value > v.maximum:
        raise ScenarioError(campaign.path, key, f"{run}{t.text} = {value:.6g}{unit} is above the "
                                                f"maximum {v.maximum:g} of "
                                                f"{infos[comp].model_name}.{t.name}")


def _check_event_values(campaign: Campaign, events, parameters, infos, values, run: str):
    """A parameter event a target changes must set a value inside the parameter's
    declared range (:func:`cosim.events.check_against_models`), with the run's
    parameters (a relative event multiplies the run's starting value)."""
    targets = _targets(campaign)
    mine = {targets[text][0].name: targets[text][1] for text in values
            if targets[text][0].kind == "event"}
    try:
        _events.check_against_models([e for e in events if e.name in mine], parameters, infos)
    except _events.EventError as exc:
        name = next(e.name for e in events if exc.key.startswith(e.key + "."))
        told = ", ".join(f"{text} = {v:.6g}" for text, v in values.items()
                         if text.startswith(f"event.{name}."))
        raise ScenarioError(campaign.path, mine[name], f"{run}{told}: "
                                                       f"{campaign.scenario.path.name}: {exc}") \
            from None


class Plan(Sequence):
    """The runs of a campaign, each built when it is asked for (``plan[i]``).

    A sequence of :class:`RunSpec`: ``len(plan)`` runs, ``plan[i]`` (or a
    slice) draws run ``i``'s values, applies them and checks them, in a few
    tens of microseconds, holding nothing of the runs it built; so the
    driver submits the runs as workers free up and the largest campaign
    (:data:`MAX_RUNS`) starts in seconds with bounded memory.  Made by
    :func:`plan`, which has checked every run before returning it.
    """

    def __init__(self, campaign: Campaign, infos: Mapping, runs: int):
        self.campaign, self.infos, self.runs = campaign, infos, runs
        self.nominal = nominal_values(campaign, infos)
        self.targets = _targets(campaign)
        self.merged = resolve_vehicle(campaign.scenario, infos)
        self.raw = _raw_criteria(campaign)
        self._design = None     # a sensitivity campaign's sample matrix, made when first used

    def __len__(self) -> int:
        return self.runs

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self.spec(j) for j in range(*i.indices(self.runs))]
        if i < 0:
            i += self.runs
        if not 0 <= i < self.runs:
            raise IndexError(f"run {i} of a plan of {self.runs} runs")
        return self.spec(i)

    def __iter__(self):
        return (self.spec(i) for i in range(self.runs))

    def seed(self, i: int) -> Optional[int]:
        return run_seed(self.campaign.seed, i) if self.campaign.kind == "monte_carlo" else None

    def values(self, i: int, seed: Optional[int] = None) -> dict[str, float]:
        """Run ``i``'s target values (Monte Carlo: drawn from its own seed)."""
        c = self.campaign
        if c.kind == "sensitivity":   # row i of the design (cosim.sensitivity.design)
            if self._design is None:
                from cosim import sensitivity as sens
                self._design = sens.design(c.sensitivity, c.dispersions)
            return {d.target.text: d.at(x, self.nominal[d.target.text])
                    for d, x in zip(c.dispersions, self._design[i])}
        if c.kind != "monte_carlo":
            return _grid_point(c, i)
        rng = np.random.default_rng(self.seed(i) if seed is None else seed)
        return {d.target.text: d.draw(rng, self.nominal[d.target.text]) for d in c.dispersions}

    def spec(self, i: int) -> RunSpec:
        """Run ``i``, its values applied and checked (:class:`cosim.scenario.ScenarioError`
        naming the key, the run and the value)."""
        campaign, infos, targets = self.campaign, self.infos, self.targets
        seed = self.seed(i)
        values = self.values(i, seed)
        parameters = {c: dict(p) for c, p in self.merged.items()}
        for text, value in values.items():
            t, key, apply_to = targets[text]
            if t.kind in ("step", "event"):
                continue
            _check_value(campaign, infos, t, key, value, f"run {i}: ")
            comps = ([t.component] if t.kind == "parameter" else
                     ["plant"] if apply_to == "plant" else _carriers(t.name, infos))
            # apply_to = "plant": the controllers keep their nominal value (the
            # scenario's [vehicle] value, merged into them by resolve_vehicle)
            for comp in comps:
                v = infos[comp].variables[t.name]
                parameters[comp][t.name] = int(value) if v.type == "Integer" else value
        steps = _steps_of(campaign, values, targets[next(iter(targets))][1])
        events, criteria = _run_events(campaign, values, steps, f"run {i}: ", self.raw)
        _check_event_values(campaign, events, parameters, infos, values, f"run {i}: ")
        scenario = replace(campaign.scenario, parameters=parameters, vehicle={}, steps=steps,
                           events=events, criteria=criteria)
        return RunSpec(i, seed, dict(values), scenario, campaign.trajectory_interval)

    def check(self) -> None:
        """Check every run before anything runs, each check once.

        What a run's check depends on decides how: a bounded draw (uniform,
        truncated normal) of a parameter is checked on its two bounds, a swept
        parameter on each of its axis's values, a sweep's steps and events on
        each combination of the axes that carry them (:func:`load_campaign`);
        a draw without bounds (a normal without ``truncate``) of a parameter
        that declares a minimum or a maximum is checked run by run on its
        values (about 25 us per run); any event target (whose fields are
        checked together, with the run's parameters) by a pass of every
        run's :meth:`spec` (about 0.2 ms per run).
        """
        campaign, infos, base = self.campaign, self.infos, self.campaign.scenario
        by_run = any(t.kind == "event" for t, _, _ in self.targets.values())
        unbounded = []      # dispersions without bounds on a parameter with a declared range
        if campaign.kind != "sweep":
            for d in campaign.dispersions:
                b = d.bounds(self.nominal[d.target.text])
                if b is None:
                    comp = "plant" if d.target.kind == "vehicle" else d.target.component
                    v = infos[comp].variables[d.target.name] if comp else None
                    if v is None or v.minimum is not None or v.maximum is not None:
                        unbounded.append(d)
                    continue
                for value in b:
                    if d.target.kind == "event":
                        # the event's other fields at their nominal values (dispersions
                        # are symmetric: a bound refused here is reached by some joint
                        # draw); the joint draws are checked run by run below
                        _run_events(campaign, {d.target.text: value}, base.steps,
                                    "the dispersion's bound: ", self.raw)
                    else:
                        _check_value(campaign, infos, d.target, d.key, value,
                                     "the dispersion's bound ")
        elif not by_run:
            for axis in campaign.axes:
                for k, value in enumerate(axis.values):
                    for t in axis.targets:
                        if t.kind not in ("step", "event"):
                            where = [0] * len(campaign.axes)
                            where[campaign.axes.index(axis)] = k
                            _check_value(campaign, infos, t, axis.key, value,
                                         f"run {_grid_index(campaign, where)}: ")
        if by_run:
            for i in range(self.runs):
                self.spec(i)
        elif unbounded:     # the values alone (about 25 us per run)
            for i in range(self.runs):
                values = self.values(i)
                for d in unbounded:
                    _check_value(campaign, infos, d.target, d.key, values[d.target.text],
                                 f"run {i}: ")


def plan(campaign: Campaign, infos: Mapping, runs: Optional[int] = None) -> Plan:
    """Every run of ``campaign``, checked: a :class:`Plan` that builds each run's
    seed, values and resolved scenario when asked for it.

    Parameters
    ----------
    campaign : Campaign
    infos : mapping of component name to :class:`cosim.instance.ModelInfo`
        The built FMUs' modelDescriptions (:func:`cosim.runner.prepare` reads them).
    runs : int, optional
        Monte Carlo only: the number of runs instead of the file's (runs 0..runs-1
        get the same values as in a campaign of any other size), at most
        :data:`MAX_RUNS`.

    Raises
    ------
    ScenarioError
        A target the FMUs do not declare, a value outside a parameter's
        declared range, steps that do not fit together, an event field the
        scenario file would refuse, too many runs.
    """
    if runs is not None and campaign.kind != "monte_carlo":
        raise ScenarioError(campaign.path, campaign.kind,
                            "--runs applies to Monte Carlo campaigns; a sweep runs its whole "
                            "grid, a sensitivity study its whole design")
    if runs is not None and not 1 <= runs <= MAX_RUNS:
        raise ScenarioError(campaign.path, "monte_carlo.runs",
                            f"--runs {runs}: expected an integer in [1, {MAX_RUNS}]")
    p = Plan(campaign, infos, campaign.runs if runs is None else runs)
    if campaign.kind == "sensitivity":
        from cosim import sensitivity as sens
        sens.check_outputs(campaign, infos)
    p.check()
    return p


def fingerprint(campaign: Campaign) -> str:
    """A hash of the campaign file and its base scenario: what every run's values
    and set-up come from (run ``i``'s are the same whatever the number of runs).
    ``--resume`` refuses a journal of another fingerprint."""
    digest = hashlib.sha256()
    digest.update(campaign.text.encode())
    digest.update(campaign.scenario.path.read_bytes())
    return digest.hexdigest()


# ---------------------------------------------------------------------------
# One run: a plain function of its inputs, returning plain data

# The build (hash of the FMU files) whose Python code this process has loaded:
# pythonfmu FMUs share the process's interpreter, which caches their modules
# by name, so a long-lived worker would silently keep running an earlier
# build's code (FIELD-NOTES, Dask).  A process that ran one build refuses
# another (the driver then restarts the workers).
_LOADED_BUILD: dict[str, str] = {}
_HASH_CACHE: dict[tuple, str] = {}


def file_hash(path: Path) -> str:
    """SHA-256 of a file (cached per path, mtime and size)."""
    path = Path(path)
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _HASH_CACHE:
        _HASH_CACHE[key] = hashlib.sha256(path.read_bytes()).hexdigest()
    return _HASH_CACHE[key]


def build_hashes(fmu_dir: Path) -> dict[str, str]:
    """{FMU file name: SHA-256} of the system's FMUs in ``fmu_dir``."""
    return {f"{c.model}.fmu": file_hash(Path(fmu_dir) / f"{c.model}.fmu")
            for c in system.COMPONENTS}


def loaded_build() -> dict[str, str]:
    """The build this process has run FMUs of ({} if none)."""
    return dict(_LOADED_BUILD)


def check_build(fmu_dir: Path, expected: Optional[Mapping[str, str]]) -> None:
    """Refuse FMUs that differ from ``expected`` or from the build this process already ran.

    Raises
    ------
    RuntimeError
        Naming the FMU file and both hashes.
    """
    found = build_hashes(fmu_dir)
    if expected is not None:
        for name, digest in expected.items():
            if found.get(name) != digest:
                raise RuntimeError(f"{Path(fmu_dir) / name} has SHA-256 {found.get(name)}, the "
                                   f"client's build has {digest}: not the same build")
    if _LOADED_BUILD and _LOADED_BUILD != found:
        changed = next(n for n in found if _LOADED_BUILD.get(n) != found[n])
        raise RuntimeError(f"this process already ran another build of {changed} "
                           f"({_LOADED_BUILD.get(changed)}); the FMUs' Python modules stay "
                           "cached in its interpreter: restart the worker (client.restart())")
    _LOADED_BUILD.update(found)


def _failure_time(message: str, result) -> Optional[float]:
    m = re.search(r"at t = ([-+0-9.eE]+) s", message or "")
    if m:
        return float(m.group(1))
    return result.start_time + result.simulated_time if result is not None else None


def downsample(data: np.ndarray, start: float, stop: float, interval: float) -> dict:
    """h - h_d, V - V_d and alpha at every ``interval`` from ``start`` to ``stop``.

    Rows the run did not reach (a failed run) are NaN, so every run's arrays
    have the same length.
    """
    n = int(round((stop - start) / interval)) + 1
    grid = start + interval * np.arange(n)
    out = {"time": grid.tolist()}
    t = data["time"] if len(data) else np.empty(0)
    idx = np.searchsorted(t, grid - 1e-9)
    hit = (idx < len(t)) & (np.abs(t[np.minimum(idx, max(len(t) - 1, 0))] - grid) < 1e-6) \
        if len(t) else np.zeros(n, bool)
    names = set(data.dtype.names or ())
    for key, (signal, reference) in TRAJECTORY_SIGNALS.items():
        values = np.full(n, np.nan)
        if signal in names and (reference is None or reference in names) and len(t):
            x = data[signal] - (data[reference] if reference else 0.0)
            values[hit] = x[idx[hit]]
        out[key] = values.tolist()
    return out


def run_one(spec: RunSpec, fmu_dir: Optional[Path] = None, direct: bool = False,
            expected_build: Optional[Mapping[str, str]] = None) -> dict:
    """Co-simulate one run of a campaign; return its record (plain data).

    Parameters
    ----------
    spec : RunSpec
    fmu_dir : Path, optional
        Where the FMUs are (default ``fmus/``; a Dask worker passes its own
        copy).  ``direct`` runs the loop without FMI (:mod:`cosim.direct`);
        the FMUs still supply the parameter defaults.
    expected_build : mapping, optional
        {FMU file name: SHA-256} of the client's build (:func:`build_hashes`).

    Returns
    -------
    dict
        ``run``, ``seed``, ``status`` (``completed``: ran to the stop time;
        ``failed``: an FMU or the model stopped it, ``message`` says why and
        ``time_of_failure`` when; ``error``: the run could not be made),
        ``values``, ``criteria`` [(name, value, passed)], ``metrics``
        (:func:`cosim.results.summary`), ``trajectory``, ``wall_s``, ``runtime``
        (:func:`runtime_of_process` after the run: which runtime ran it).
    """
    # The runtime (plant, controllers) is not imported here: the first FMU a
    # worker loads supplies it from its resources, compiled (docs/compiled-runtime.md),
    # and every later FMU of the same build joins it (fmu_common/native/bootstrap.py).
    # Importing the source tree first made every campaign run interpreted.
    from cosim import results as res
    from cosim.master import SimulationResult
    from cosim.runner import FMU_DIR, prepare, run

    fmu_dir = Path(fmu_dir) if fmu_dir is not None else FMU_DIR
    s = spec.scenario
    record = {"run": spec.index, "seed": spec.seed, "status": "error", "message": "",
              "time_of_failure": None, "values": dict(spec.values), "criteria": [],
              "metrics": {}, "trajectory": None, "wall_s": 0.0}
    wall0 = _time.perf_counter()
    result = None
    # pythonfmu adds one sys.path entry per FMU instance (4 per run, FIELD-NOTES);
    # in a long-lived worker they would pile up and slow every later import
    path_before = list(sys.path)
    try:
        check_build(fmu_dir, expected_build)
        setup = prepare(s, fmu_dir)
        if direct:
            from cosim import direct as direct_loop
            try:
                data, _ = direct_loop.run_direct(
                    s, {c.name: dict(c.parameters) for c in setup.components})
                complete, error = True, None
            except (ValueError, ArithmeticError) as exc:
                data = np.empty(0, dtype=[("time", float)])
                complete, error = False, f"direct loop: {exc}"
            names = data.dtype.names[1:]
            result = SimulationResult(
                data=data, complete=complete, error=error, units={}, descriptions={},
                steps={}, base_step=float(base_step(s.steps)[0]), ratios={},
                algorithm="gauss-seidel (direct)", init_order=[], wall_time=0.0,
                start_time=s.start_time, stop_time=s.stop_time)
            criteria = [c for c in s.criteria if all(x in names for x in c.signals())]
            s = replace(s, criteria=tuple(criteria))
        else:
            result = run(setup)
        verdicts = res.evaluate(s, result)
        record["criteria"] = [(v.criterion.name, v.value, bool(v.passed)) for v in verdicts]
        record["metrics"] = res.summary(result)
        record["trajectory"] = downsample(result.data, s.start_time, s.stop_time,
                                          spec.trajectory_interval)
        if result.complete:
            record["status"] = "completed"
        else:
            record["status"] = "failed"
            record["message"] = " ".join((result.error or "incomplete").split())  # one line
            record["time_of_failure"] = _failure_time(result.error, None if direct else result)
    except Exception as exc:  # noqa: BLE001 - a run that cannot be made is a result too
        record["status"] = "error"
        record["message"] = " ".join(f"{type(exc).__name__}: {exc}".split())
    finally:
        sys.path[:] = path_before
    record["wall_s"] = _time.perf_counter() - wall0
    record["runtime"] = runtime_of_process()
    return record


def runtime_of_process() -> Optional[str]:
    """``compiled`` when this process's ``plant.model`` is the compiled extension,
    ``python`` when it is the interpreted source, None before any run imported it."""
    import importlib.machinery

    module = sys.modules.get("plant.model")
    if module is None:
        return None
    return ("compiled" if str(getattr(module, "__file__", "")).endswith(
        tuple(importlib.machinery.EXTENSION_SUFFIXES)) else "python")


# The FMU whose resources supply the direct loop's runtime in a worker (every
# FMU bundles the whole runtime, compiled or not, the same files).
RUNTIME_FMU = "HypersonicVehicle.fmu"
_COMPILED_RECORD = "resources/compiled_runtime.json"   # tooling.build.COMPILED_RECORD


def attach_direct_runtime(fmu_dir: Path) -> Optional[Path]:
    """Make ``plant`` and ``controllers`` importable from the runtime the FMUs in
    ``fmu_dir`` bundle, before :mod:`cosim.direct` is first imported in this process.

    A Dask worker would otherwise import the source tree's packages, interpreted
    (1.1 s per paper run against 0.3 s compiled, issue 21).  The compiled
    extension modules of a compiled build (``tooling.compiled``: the tree
    ``fmus/.compiled/<hash>/`` that the build copies into every FMU's
    ``resources/``) are extracted from :data:`RUNTIME_FMU` into
    ``fmu_dir/runtime/`` (once per folder; the worker's own) and imported from
    there: the same extensions the FMUs run, so a later FMU of the same build
    joins them (``fmu_common/native/bootstrap.py``) and the results are the
    FMUs' and the interpreted loop's, bit for bit.

    Returns the folder imported from, or None when nothing was done: the
    runtime is already imported in this process (whichever it is, it stays:
    compiled and interpreted classes cannot mix), or the build is not compiled.
    ``sys.path`` is as before on return.
    """
    import zipfile

    if "plant" in sys.modules or "controllers" in sys.modules:
        return None
    fmu_dir = Path(fmu_dir)
    with zipfile.ZipFile(fmu_dir / RUNTIME_FMU) as zf:
        names = zf.namelist()
        if _COMPILED_RECORD not in names:
            return None
        folder = fmu_dir / "runtime"
        if not (folder / "compiled_runtime.json").is_file():
            staging = fmu_dir / f".runtime-{os.getpid()}"
            shutil.rmtree(staging, ignore_errors=True)
            for name in names:
                parts = name.split("/")
                if parts[0] != "resources" or len(parts) < 2:
                    continue
                if parts[1] in ("plant", "controllers") or (
                        len(parts) == 2 and parts[1].startswith("hsv_runtime_")) or \
                        name == _COMPILED_RECORD:
                    target = staging.joinpath(*parts[1:])
                    target.parent.mkdir(parents=True, exist_ok=True)
                    target.write_bytes(zf.read(name))
            try:
                os.replace(staging, folder)
            except OSError:      # another process of this folder extracted it first
                shutil.rmtree(staging, ignore_errors=True)
    before = list(sys.path)
    sys.path.insert(0, str(folder))
    try:
        import controllers  # noqa: F401  (each package imports all its submodules)
        import plant  # noqa: F401
    finally:
        sys.path[:] = before
    return folder


def error_record(spec: RunSpec, message: str) -> dict:
    """The record of a run whose task never returned (a worker died, ...)."""
    return {"run": spec.index, "seed": spec.seed, "status": "error", "message": message,
            "time_of_failure": None, "values": dict(spec.values), "criteria": [],
            "metrics": {}, "trajectory": None, "wall_s": 0.0}


def build_id(build: Mapping[str, str]) -> str:
    """The name of a build's upload to a Dask cluster: ``hsv-build-`` and 16 hex
    digits of a hash over its {FMU file name: SHA-256} (:func:`build_hashes`)."""
    digest = hashlib.sha256()
    for name in sorted(build):
        digest.update(f"{name}={build[name]}\0".encode())
    return f"hsv-build-{digest.hexdigest()[:16]}"


def journal_line(record: dict) -> bytes:
    """The record's line of ``journal.jsonl`` (JSON, NaN as null, one line)."""
    import json

    from cosim.results import json_safe

    return (json.dumps(json_safe(record)) + "\n").encode()


def run_on_worker(spec: RunSpec, direct: bool,
                  expected_build: Mapping[str, str]) -> tuple[dict, bytes]:
    """:func:`run_one` inside a Dask worker, on the FMUs the client uploaded there
    (``tooling.campaign.ship``: the folder :func:`build_id` in the worker's own
    local directory); (record, its :func:`journal_line`), serialized here so
    that the driver only writes it.  The direct loop runs the runtime those FMUs
    bundle (:func:`attach_direct_runtime`).  The record's ``runtime`` says which
    ran (``compiled`` or ``python``)."""
    from distributed import get_worker

    fmu_dir = Path(get_worker().local_directory) / build_id(expected_build)
    if direct:
        try:
            check_build(fmu_dir, expected_build)
            attach_direct_runtime(fmu_dir)
        except Exception:  # noqa: BLE001 - run_one makes the run's error record
            pass
    record = run_one(spec, fmu_dir, direct, expected_build)
    return record, journal_line(record)


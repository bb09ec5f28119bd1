"""The campaign file's parts (:mod:`campaigns` describes the format): the
limits, the :class:`Campaign` and its targets, dispersions and axes, the
readers of each table's keys and the checks against the base scenario's run
limits; every refusal is a one-line :class:`study.scenario.ScenarioError`
naming the key."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping, Optional

import numpy as np

from study import events as _events
from study import system
from cosim.timing import to_fraction
from study.reader import Reader
from study.scenario import SCENARIO_DIR, Scenario, ScenarioError
from study.scenario_steps import read_steps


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


@dataclass(frozen=True)


class Target:
    """What one dispersed or swept name sets.

    ``kind`` is ``"parameter"`` (``component.name``), ``"vehicle"``
    (``vehicle.name``), ``"step"`` (``step.component``) or ``"event"``
    (``event.name.event_field``, ``name`` the event's, ``event_field`` one of
    :data:`study.events.FIELDS`).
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
    sensitivity: Optional[object] = None   # campaigns.sensitivity.Sensitivity; its parameters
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
    FIELD one it has (:func:`study.events.fields`)."""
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


def _unique_targets(path, keyed) -> None:
    seen = {}
    for key, t in keyed:
        if t.text in seen:
            raise ScenarioError(path, key, f"target {t.text!r} is also set by {seen[t.text]}")
        seen[t.text] = key


def _scenario_limits(path, key: str, scenario: Scenario, steps: Mapping[str, float],
                     stop: float, told: str) -> None:
    """A run of ``scenario`` with ``steps`` up to ``stop`` passes the scenario file's
    checks of its steps and of the work it asks for (:func:`study.scenario_steps.read_steps`:
    :data:`study.scenario.MAX_BASE_STEPS`, :data:`study.scenario.MAX_RECORDED_ROWS`).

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

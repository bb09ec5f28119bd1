"""Pass/fail criteria of a scenario (``[[criteria]]``), checked before the run.

A criterion bounds a metric (:data:`METRICS`) of one recorded signal, or of
its difference to a reference signal, over a time window; the window must
hold a recorded sample (:func:`first_sample`, :data:`WINDOW_TOLERANCE`) and
may open at an event (``after_event``, :func:`study.events.criteria_windows`).
:mod:`study.results` evaluates them on the recorded result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from study import events as _events
from study import system
from study.reader import Reader, ScenarioError

METRICS = {
    "max_abs_error": "max |signal - reference| over the window",
    "rms_error": "root mean square of signal - reference over the window",
    "final_abs_error": "|signal - reference| at the window's last sample",
    "max_abs": "max |signal| over the window",
    "max": "max signal over the window",
    "min": "min signal over the window",
    "mean": "mean of signal over the window (of a Boolean flag: the fraction of samples it is true)",
}
NEEDS_REFERENCE = ("max_abs_error", "rms_error", "final_abs_error")


@dataclass(frozen=True)
class Criterion:
    """One pass/fail criterion, evaluated on the recorded result after the run.

    The metric (``METRICS``) of ``signal`` (minus ``reference``) over the
    window ``after <= t <= before`` must lie in ``[at_least, at_most]``.
    Values are in the signal's unit.
    """

    name: str
    metric: str
    signal: str
    reference: Optional[str]
    after: float
    before: Optional[float]
    at_most: Optional[float]
    at_least: Optional[float]

    def signals(self) -> list[str]:
        return [self.signal] + ([self.reference] if self.reference else [])


# A sample at t belongs to a window [after, before] when after - tol <= t <= before + tol
# (study.results.metric_value uses the same tolerance).
WINDOW_TOLERANCE = 1e-9

CRITERION_KEYS = ("name", "metric", "signal", "reference", "after", "before", "at_most",
                  "at_least", "why")


def read_criteria(r: Reader, start: float, stop: float, output_interval: float,
                  events=()) -> list[Criterion]:
    """``[[criteria]]``, each checked on its own (names unique); a window may be
    taken from an event (``after_event``, :func:`study.events.criteria_windows`)."""
    try:
        tables = _events.criteria_windows(r.list_of("criteria", dict), events)
    except _events.EventError as exc:
        raise ScenarioError(r.path, exc.key, exc.reason) from None
    criteria = [criterion(Reader(r.path, table, f"criteria[{i}]."), start, stop, output_interval)
                for i, table in enumerate(tables)]
    names = [c.name for c in criteria]
    for n in names:
        if names.count(n) > 1:
            raise ScenarioError(r.path, "criteria", f"two criteria are named {n!r}")
    return criteria


def check_column(r: Reader, key: str, column: str) -> None:
    """``column`` names ``component.variable`` of a component of the system
    (the variable is checked against the modelDescription later)."""
    comp, dot, var = column.partition(".")
    if not dot or not var:
        raise ScenarioError(r.path, key, f"{column!r}: expected 'component.variable'")
    if comp not in {c.name for c in system.COMPONENTS}:
        raise ScenarioError(r.path, key, f"{column!r}: no FMU {comp!r} in the system "
                                         f"(components: {', '.join(c.name for c in system.COMPONENTS)})")


def criterion(cr: Reader, start: float, stop: float, output_interval: float) -> Criterion:
    """One ``[[criteria]]`` table (``cr``), checked for the run ``[start, stop]`` [s]
    recorded every ``output_interval`` [s]; its window after ``after_event`` resolved."""
    cr.finish(allowed=set(CRITERION_KEYS))   # a misspelled key first, before "missing" errors
    name = cr.string("name")
    metric = cr.string("metric", choices=tuple(METRICS))
    signal = cr.string("signal")
    check_column(cr, cr.key("signal"), signal)
    reference = cr.string("reference", required=metric in NEEDS_REFERENCE)
    if reference is not None:
        if metric not in NEEDS_REFERENCE:
            raise cr.error("reference", f"metric {metric!r} takes no reference")
        check_column(cr, cr.key("reference"), reference)
    after = cr.number("after", required=False, default=start, unit="s")
    before = cr.number("before", required=False, default=None, unit="s")
    if not start <= after <= stop:
        raise cr.error("after", f"{after:g} s is outside the run [{start:g}, {stop:g}] s")
    if before is not None and not after < before <= stop:
        raise cr.error("before", f"{before:g} s must be in ({after:g}, {stop:g}] s")
    first = first_sample(start, output_interval, after)
    if first > (stop if before is None else before) + WINDOW_TOLERANCE:
        raise cr.error("before" if before is not None else "after",
                       f"the window [{after:g}, {stop if before is None else before:g}] s holds "
                       f"no recorded sample (samples every output_interval = "
                       f"{output_interval:g} s from {start:g} s; the first in it would be at "
                       f"{first:g} s)")
    at_most = cr.number("at_most", required=False)
    at_least = cr.number("at_least", required=False)
    if at_most is None and at_least is None:
        raise cr.error("at_most", "give at_most, at_least or both (the bounds of the metric)")
    if at_most is not None and at_least is not None and at_least > at_most:
        raise cr.error("at_least", f"{at_least:g} is above at_most {at_most:g}")
    cr.string("why", required=False)   # free text for the reader of the file
    return Criterion(name, metric, signal, reference, after, before, at_most, at_least)


def first_sample(start: float, output_interval: float, after: float) -> float:
    """The first recorded time t0 + k output_interval at or after ``after`` [s]."""
    k = math.ceil((after - WINDOW_TOLERANCE - start) / output_interval - 1e-12)
    return start + max(k, 0) * output_interval

"""Faults and disturbances as timed events: ``[[events]]`` in scenario files.

An event has a ``name`` (criteria take their window from it with
``after_event``), a start ``time`` [s], an optional ``until`` [s] (the event
ends there; without it, it lasts to the end of the run) and one action:

* on a **connection** of :data:`study.system.CONNECTIONS`
  (``connection = "inner.delta_e -> plant.delta_e"``), applied by the master
  when it hands the source's output to the receiving FMU, so it works with
  any FMU:

  ``gain = g``        the receiver gets ``g * u``;
  ``bias = b``        ``u + b`` (in the connection's unit);
  ``stuck = true``    the value handed over at the event's first hand-over, held;
  ``delay = d``       [s] the value handed over ``d`` earlier: ``d`` must be a
                      whole number ``n >= 1`` of the receiving FMU's steps,
                      shorter than the event's window (``time`` to ``until``,
                      or to ``stop_time``), and the receiver gets exactly
                      what it would have got ``n`` steps before (before the
                      run's first hand-over: that one);
  ``noise = sigma``   ``u + sigma * N(0, 1)``, one draw per hand-over, from a
                      generator seeded by the scenario's ``seed`` (default 0)
                      and the event's name, so a run repeats exactly;
  ``override = v``    ``v``.

  Several events on one connection act in file order (the first one's
  output is the second one's input).

* on a **parameter** (``set = "plant.ce"``, ``value = v``, optional
  ``relative = true``: ``v`` multiplies the value the run started with):
  set with ``fmi2SetReal`` between base steps, effective from each FMU's
  next ``fmi2DoStep`` at or after ``time``; at ``until`` the starting value
  is set back.  Only parameters whose modelDescription declares
  ``variability="tunable"`` may be named (FMI 2.0.4, section 2.2.7: a fixed
  parameter cannot change after initialization).  Several events on one
  parameter follow each other, never overlap (:func:`check_overlaps`): the
  next one's ``time`` is at or after the previous one's ``until``.

Every event's window ``[time, until)`` must hold at least one step of the
FMU it acts on (the receiver of the connection, the FMU of the parameter);
a window between two of its steps would change nothing and is refused.

An action acts from the first hand-over (or base step) at or after ``time``
to the last one before ``until``; hand-overs during initialization are never
changed (the controllers initialize on the true measurements).  Events are
checked like every other key: :func:`parse` on the file alone (keys, types,
times, the connection, a delay's step multiple and bound, the windows,
overlaps on a parameter), :func:`check_against_models`
against the modelDescriptions (the parameter exists and is tunable, the
resulting value inside its declared range).  Each problem is one
:class:`EventError` naming the key, which :mod:`study.scenario` reports as a
``ScenarioError`` (exit code 2).  The format and its refusals are documented
in ``docs/scenarios.md``.

This module reads the file (:func:`parse`, and :func:`changed` for a
campaign's changed event); the event kinds are in :mod:`cosim.event_types`,
the checks against the modelDescriptions in :mod:`cosim.event_checks`, what
the master applies in :mod:`cosim.event_actions`, the marks on figures in
:mod:`study.event_marks`.  Their names are importable from here too.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Mapping, Sequence

from study import system
from cosim.event_actions import EventPlan, plan_events
from cosim.event_checks import check_against_models, not_tunable, start_value
from study.event_marks import (MARK_LABEL_CHARS, MARK_LINES_UP_TO, event_kind, mark_events,
                               mark_label)
from cosim.event_types import (CONNECTION_ACTIONS, ConnectionEvent, Event, EventError,
                               ParameterEvent, check_overlaps, connection_text, target_value)
from study.system import Connection
from cosim.timing import to_fraction

__all__ = [   # this module's names and those of the event modules, as the callers know them
    "CONNECTION_ACTIONS", "FIELDS", "MARK_LABEL_CHARS", "MARK_LINES_UP_TO", "ConnectionEvent",
    "Event", "EventError", "EventPlan", "ParameterEvent", "as_table", "changed",
    "check_against_models", "check_overlaps", "connection_text", "criteria_windows",
    "event_kind", "field_key", "fields", "mark_events", "mark_label", "not_tunable", "parse",
    "parse_seed", "plan_events", "start_value", "target_value",
]

_COMMON_KEYS = ("name", "time", "until")
_CONNECTION_KEYS = _COMMON_KEYS + ("connection",) + CONNECTION_ACTIONS
_PARAMETER_KEYS = _COMMON_KEYS + ("set", "value", "relative")
_CRITERION_KEYS = ("after_event", "offset")


def _number(table: dict, key: str, name: str, unit: str = "") -> float:
    value = table[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise EventError(f"{key}.{name}", f"expected a number{f' [{unit}]' if unit else ''}, "
                                          f"got {value!r}")
    if not math.isfinite(value):
        raise EventError(f"{key}.{name}", f"{value!r} is not a finite number")
    return float(value)


def _string(table: dict, key: str, name: str) -> str:
    value = table[name]
    if not isinstance(value, str):
        raise EventError(f"{key}.{name}", f"expected a string, got {value!r}")
    return value


def parse_seed(value) -> int:
    """The scenario's ``seed`` (a non-negative integer, default 0) for noise events."""
    if value is None:
        return 0
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise EventError("seed", f"expected a non-negative integer, got {value!r}")
    return value


def parse(tables: Sequence[dict], steps: Mapping[str, float], start_time: float,
          stop_time: float, seed: int = 0,
          connections: Sequence[Connection] = system.CONNECTIONS) -> tuple[Event, ...]:
    """Check the ``[[events]]`` tables of a scenario file on their own.

    Parameters
    ----------
    tables : sequence of dict
        The TOML tables, in file order.
    steps : mapping of component to communication step [s]
        The run's steps (a delay is a whole number of the receiver's steps).
    start_time, stop_time : float
        [s]; an event starts in ``[start, stop)`` and ends in ``(time, stop]``.
    seed : int
        The scenario's seed (noise events).
    connections : sequence of Connection
        The system's connections.

    Returns
    -------
    tuple of ConnectionEvent and ParameterEvent

    Raises
    ------
    EventError
        Naming the key (``events[2].delay``) and the reason.
    """
    events: list[Event] = []
    names: dict[str, str] = {}
    by_text = {connection_text(c): c for c in connections}
    grid = _Grid(steps, start_time, stop_time) if tables else None
    for i, table in enumerate(tables):
        key = f"events[{i}]"
        if not isinstance(table, dict):
            raise EventError(key, f"expected a table, got {table!r}")
        kind = ("connection" if "connection" in table else "set" if "set" in table else None)
        if kind is None or ("connection" in table and "set" in table):
            raise EventError(f"{key}.connection", "give exactly one of connection = "
                                                  "\"a.x -> b.y\" or set = \"fmu.parameter\"")
        allowed = _CONNECTION_KEYS if kind == "connection" else _PARAMETER_KEYS
        for k in table:
            if k not in allowed:
                raise EventError(f"{key}.{k}", "unknown key (expected one of: "
                                               + ", ".join(allowed) + ")")
        for required in ("name", "time"):
            if required not in table:
                raise EventError(f"{key}.{required}", "missing (required)")
        name = _string(table, key, "name")
        if not name.strip():
            raise EventError(f"{key}.name", "must not be empty")
        if name in names:
            raise EventError(f"{key}.name", f"{name!r} is already the name of {names[name]}")
        names[name] = key
        time = _number(table, key, "time", "s")
        if not start_time <= time < stop_time:
            raise EventError(f"{key}.time", f"{time:g} s is outside the run "
                                            f"[{start_time:g}, {stop_time:g}) s")
        until = _number(table, key, "until", "s") if "until" in table else None
        if until is not None and not time < until <= stop_time:
            raise EventError(f"{key}.until", f"{until:g} s must be after time {time:g} s and "
                                             f"not after stop_time {stop_time:g} s")
        if kind == "connection":
            e = _connection_event(table, key, name, time, until, by_text, steps, seed,
                                  stop_time)
        else:
            e = _parameter_event(table, key, name, time, until, steps)
        grid.check_window(e)
        events.append(e)
    check_overlaps(events)
    return tuple(events)


class _Grid:
    """The run's base ticks (as the master counts them), to check an event's window."""

    def __init__(self, steps: Mapping[str, float], start_time: float, stop_time: float):
        from cosim.timing import ConfigurationError, base_step, event_ticks

        try:
            self.base, self.ratios = base_step(steps)
        except ConfigurationError as exc:
            raise EventError("steps", str(exc)) from None
        self.tick = event_ticks(start_time, self.base)
        self.steps, self.start, self.stop = steps, start_time, stop_time
        self.n_ticks = self.tick(stop_time)

    def check_window(self, e: "Event") -> None:
        """The event's window ``[time, until)`` must hold a step of the FMU it acts on
        (the receiver of a connection, the FMU of a parameter): else it does nothing."""
        comp = e.connection.target if isinstance(e, ConnectionEvent) else e.component
        ratio = self.ratios[comp]
        first = self.tick(e.time)
        end = self.tick(e.until) if e.until is not None else self.n_ticks
        due = -(-first // ratio) * ratio        # the FMU's first step at or after time
        if due < end:
            return
        when = float(self.start + due * self.base) if due < self.n_ticks else None
        raise EventError(f"{e.key}.{'until' if e.until is not None else 'time'}",
                         f"the window [{e.time:g}, {e.until if e.until is not None else self.stop:g})"
                         f" s holds no step of {comp} (it steps every {self.steps[comp]:g} s "
                         f"from {self.start:g} s; its first step at or after {e.time:g} s is "
                         + (f"at {when:g} s)" if when is not None else "after the run)")
                         + ": the event would change nothing")


def _connection_event(table, key, name, time, until, by_text, steps, seed,
                      stop_time) -> ConnectionEvent:
    text = _string(table, key, "connection")
    normalized = " -> ".join(part.strip() for part in text.split("->"))
    connection = by_text.get(normalized)
    if connection is None:
        into = sorted(t for t in by_text if t.split(" -> ")[-1] == normalized.split(" -> ")[-1])
        hint = (f" (the input is fed by {into[0]})" if into else
                f" (connections look like {next(iter(by_text))!r}; "
                "see study/system.py)")
        raise EventError(f"{key}.connection", f"{text!r} is not a connection of the "
                                              f"system{hint}")
    actions = [a for a in CONNECTION_ACTIONS if a in table]
    if len(actions) != 1:
        raise EventError(f"{key}.{actions[1] if len(actions) > 1 else 'gain'}",
                         "give exactly one action of: " + ", ".join(CONNECTION_ACTIONS)
                         + (f" (got {', '.join(actions)})" if actions else ""))
    action = actions[0]
    if action == "stuck":
        if table["stuck"] is not True:
            raise EventError(f"{key}.stuck", f"expected true (the value at {time:g} s is "
                                             f"held), got {table['stuck']!r}")
        value = math.nan
    else:
        value = _number(table, key, action, "s" if action == "delay" else "")
    if action == "noise" and value <= 0:
        raise EventError(f"{key}.noise", f"{value:g}: the standard deviation must be positive")
    if action == "delay":
        receiver, step = connection.target, steps[connection.target]
        window = (until if until is not None else stop_time) - time
        if value <= 0:
            raise EventError(f"{key}.delay", f"{value:g} s is not a positive whole number of "
                                             f"{receiver}'s steps ({step:g} s)")
        if value >= window:
            raise EventError(f"{key}.delay", f"{value:g} s is not shorter than the event's "
                                             f"window of {window:g} s (time {time:g} s to "
                             + (f"until {until:g} s" if until is not None else
                                f"stop_time {stop_time:g} s")
                             + "): the receiver would get only values from before the window")
        if value < step:
            raise EventError(f"{key}.delay", f"{value:g} s is not a positive whole number of "
                                             f"{receiver}'s steps ({step:g} s): shorter than "
                                             "one step, it would change nothing")
        n = to_fraction(value) / to_fraction(step)
        if n.denominator != 1:
            raise EventError(f"{key}.delay", f"{value:g} s is not a positive whole number of "
                                             f"{receiver}'s steps ({step:g} s)")
        return ConnectionEvent(key, name, time, until, connection, action, value, seed,
                               int(n))
    return ConnectionEvent(key, name, time, until, connection, action, value, seed)


def _parameter_event(table, key, name, time, until, steps) -> ParameterEvent:
    text = _string(table, key, "set")
    comp, dot, pname = text.partition(".")
    if not dot or not pname:
        raise EventError(f"{key}.set", f"{text!r}: expected 'component.parameter'")
    if comp not in steps:
        raise EventError(f"{key}.set", f"{text!r}: no FMU {comp!r} in the system "
                                       f"(components: {', '.join(steps)})")
    if "value" not in table:
        raise EventError(f"{key}.value", "missing (required with set)")
    value = _number(table, key, "value")
    relative = table.get("relative", False)
    if not isinstance(relative, bool):
        raise EventError(f"{key}.relative", f"expected true or false, got {relative!r}")
    return ParameterEvent(key, name, time, until, comp, pname, value, relative)


# What a campaign may change in an event (``event.NAME.FIELD``, campaigns):
# the action's number (gain, bias [unit], delay [s], noise std [unit],
# override, or a parameter event's value), the start time [s], the end [s].
FIELDS = ("value", "time", "until")


def fields(e: Event) -> tuple[str, ...]:
    """The :data:`FIELDS` event ``e`` has: no ``value`` for ``stuck``, no ``until``
    for an event that lasts to the end of the run."""
    has_value = not (isinstance(e, ConnectionEvent) and e.action == "stuck")
    return tuple(f for f in FIELDS
                 if (f != "value" or has_value) and (f != "until" or e.until is not None))


def field_key(e: Event, name: str) -> str:
    """The scenario-file key of field ``name`` of ``e``: ``events[0].gain`` for the
    value of a gain event, ``events[0].time``."""
    if name == "value" and isinstance(e, ConnectionEvent):
        return f"{e.key}.{e.action}"
    return f"{e.key}.{name}"


def as_table(e: Event) -> dict:
    """The ``[[events]]`` table that :func:`parse` reads back into ``e``."""
    table: dict = {"name": e.name, "time": e.time}
    if e.until is not None:
        table["until"] = e.until
    if isinstance(e, ConnectionEvent):
        table["connection"] = connection_text(e.connection)
        table[e.action] = True if e.action == "stuck" else e.value
    else:
        table.update({"set": f"{e.component}.{e.parameter}", "value": e.value,
                      "relative": e.relative})
    return table


def changed(e: Event, changes: Mapping[str, float], steps: Mapping[str, float],
            start_time: float, stop_time: float,
            connections: Sequence[Connection] = system.CONNECTIONS) -> Event:
    """Event ``e`` with some of its :data:`FIELDS` set, checked by :func:`parse`'s own rules.

    What a campaign run applies (``event.elevator_loss.value = 0.3``): the
    event's table (:func:`as_table`) with the new numbers is parsed again,
    so a time outside ``[start_time, stop_time)``, an ``until`` not after
    ``time``, a delay that is no whole number of the receiver's ``steps``, a
    noise standard deviation that is not positive... are refused exactly as
    in a scenario file.  ``changed(e, {}, ...)`` is ``e`` (with the same steps
    and run).

    Parameters
    ----------
    e : ConnectionEvent or ParameterEvent
        A checked event (its ``seed`` is kept: a noise event draws the same).
    changes : mapping of field (``value``, ``time``, ``until``) to number
        [s] for ``time``, ``until`` and a delay; the connection's unit for a
        bias, noise or override.
    steps : mapping of component to communication step [s]
        The run's steps.
    start_time, stop_time : float
        [s], the run's.

    Raises
    ------
    EventError
        Naming the event's own key (``events[0].gain``, ``events[0].time``),
        or, for a field the event does not have, ``events[0].FIELD``.
    """
    have = fields(e)
    for name in changes:
        if name not in have:
            why = {"value": "a stuck event holds the value it finds, it has no value",
                   "until": "it has no until (it lasts to the end of the run)"}.get(
                       name, f"not a field of an event (fields: {', '.join(FIELDS)})")
            raise EventError(f"{e.key}.{name}", f"event {e.name!r}: {why}")
    table = as_table(e)
    for name, value in changes.items():
        table[field_key(e, name).rpartition(".")[2]] = value
    try:
        (new,) = parse([table], steps, start_time, stop_time, getattr(e, "seed", 0),
                       connections)
    except EventError as exc:
        raise EventError(e.key + exc.key[len("events[0]"):], exc.reason) from None
    return replace(new, key=e.key)


def criteria_windows(tables: Sequence[dict], events: Sequence[Event]) -> list[dict]:
    """Criteria tables with ``after_event`` (+ ``offset`` [s]) turned into ``after``.

    ``after_event = "elevator_loss"`` opens the criterion's window at that
    event's time plus ``offset`` (default 0); the other keys are untouched,
    so the scenario's own criterion check sees an ordinary ``after``.

    Raises
    ------
    EventError
        For an unknown event name, ``after`` given as well, or a bad offset.
    """
    by_name = {e.name: e for e in events}
    out = []
    for i, table in enumerate(tables):
        key = f"criteria[{i}]"
        if not isinstance(table, dict) or not any(k in table for k in _CRITERION_KEYS):
            out.append(table)
            continue
        if "after_event" not in table:
            raise EventError(f"{key}.offset", "applies only with after_event")
        name = table["after_event"]
        if name not in by_name:
            known = ", ".join(repr(n) for n in by_name) or "none"
            raise EventError(f"{key}.after_event", f"{name!r} is not the name of an event "
                                                   f"(events: {known})")
        if "after" in table:
            raise EventError(f"{key}.after", "give after or after_event, not both")
        offset = _number(table, key, "offset", "s") if "offset" in table else 0.0
        resolved = {k: v for k, v in table.items() if k not in _CRITERION_KEYS}
        resolved["after"] = by_name[name].time + offset
        out.append(resolved)
    return out

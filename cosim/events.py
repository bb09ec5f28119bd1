"""Faults and disturbances as timed events: ``[[events]]`` in scenario files.

An event has a ``name`` (criteria take their window from it with
``after_event``), a start ``time`` [s], an optional ``until`` [s] (the event
ends there; without it, it lasts to the end of the run) and one action:

* on a **connection** of :data:`cosim.system.CONNECTIONS`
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
:class:`EventError` naming the key, which :mod:`cosim.scenario` reports as a
``ScenarioError`` (exit code 2).
"""

from __future__ import annotations

import math
import zlib
from collections import deque
from dataclasses import dataclass, field, replace
from fractions import Fraction
from typing import Callable, Mapping, Optional, Sequence

import numpy as np

from cosim import system
from cosim.system import Connection

CONNECTION_ACTIONS = ("gain", "bias", "stuck", "delay", "noise", "override")
_COMMON_KEYS = ("name", "time", "until")
_CONNECTION_KEYS = _COMMON_KEYS + ("connection",) + CONNECTION_ACTIONS
_PARAMETER_KEYS = _COMMON_KEYS + ("set", "value", "relative")
_CRITERION_KEYS = ("after_event", "offset")


class EventError(ValueError):
    """One mistake in an event: the scenario key and the reason."""

    def __init__(self, key: str, reason: str):
        self.key, self.reason = key, reason
        super().__init__(f"{key}: {reason}")


@dataclass(frozen=True)
class ConnectionEvent:
    """An action on the value a connection hands over (see the module docstring)."""

    key: str                        # "events[i]", for messages
    name: str
    time: float                     # [s]
    until: Optional[float]          # [s]
    connection: Connection
    action: str                     # one of CONNECTION_ACTIONS
    value: float                    # gain, bias [unit], delay [s], noise std [unit], override
    seed: int = 0                   # noise: the scenario's seed
    delay_steps: int = 0            # delay: in steps of the receiving FMU

    def describe(self) -> str:
        c = self.connection
        what = {"gain": f"gain {self.value:g}", "bias": f"bias {self.value:+g}",
                "stuck": "stuck", "delay": f"delay {self.value:g} s",
                "noise": f"noise sigma {self.value:g}",
                "override": f"override {self.value:g}"}[self.action]
        return f"{what} on {c.source}.{c.source_variable} -> {c.target}.{c.target_variable}"

    def mark(self) -> dict:
        return {"name": self.name, "time": self.time, "until": self.until,
                "what": self.describe()}


@dataclass(frozen=True)
class ParameterEvent:
    """A tunable parameter set between steps (see the module docstring)."""

    key: str
    name: str
    time: float
    until: Optional[float]
    component: str
    parameter: str
    value: float
    relative: bool = False

    def describe(self) -> str:
        how = f"x {self.value:g}" if self.relative else f"= {self.value:g}"
        return f"{self.component}.{self.parameter} {how}"

    def mark(self) -> dict:
        return {"name": self.name, "time": self.time, "until": self.until,
                "what": self.describe()}


Event = ConnectionEvent | ParameterEvent


# ---------------------------------------------------------------------------
# Parsing and checking on the file alone


def connection_text(c: Connection) -> str:
    return f"{c.source}.{c.source_variable} -> {c.target}.{c.target_variable}"


def _fraction(value: float) -> Fraction:
    # as cosim.master.to_fraction (not imported: the master imports this module)
    return Fraction(repr(float(value))).limit_denominator(10**12)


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
        from cosim.master import ConfigurationError, base_step, event_ticks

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


def check_overlaps(events: Sequence[Event]) -> None:
    """Refuse two parameter events on one parameter whose windows overlap.

    A parameter event sets its value at ``time`` and sets the run's starting
    value back at ``until``; two of them on one parameter are allowed one
    after the other (the second's ``time`` at or after the first's
    ``until``), never at once: which value would hold, and what the end of
    the first would restore, is not defined.  (Events on a connection
    overlap freely: they act in file order.)

    Raises
    ------
    EventError
        Naming the later event's ``time`` key and both events.
    """
    by_target: dict[tuple[str, str], list[ParameterEvent]] = {}
    for e in events:
        if isinstance(e, ParameterEvent):
            by_target.setdefault((e.component, e.parameter), []).append(e)
    for (comp, pname), group in by_target.items():
        holder: Optional[ParameterEvent] = None    # the one ending last so far
        for e in sorted(group, key=lambda e: e.time):     # stable: file order at equal times
            if holder is not None and e.time < _end(holder):
                ends = (f"until {holder.until:g} s" if holder.until is not None
                        else "the end of the run (it has no until)")
                raise EventError(f"{e.key}.time",
                                 f"event {e.name!r} sets {comp}.{pname} at {e.time:g} s while "
                                 f"event {holder.name!r} ({holder.key}) sets it from "
                                 f"{holder.time:g} s to {ends}: events on one parameter must "
                                 "not overlap (end the first at or before the second's time)")
            if holder is None or _end(e) > _end(holder):
                holder = e


def _end(e: Event) -> float:
    return math.inf if e.until is None else e.until


def _connection_event(table, key, name, time, until, by_text, steps, seed,
                      stop_time) -> ConnectionEvent:
    text = _string(table, key, "connection")
    normalized = " -> ".join(part.strip() for part in text.split("->"))
    connection = by_text.get(normalized)
    if connection is None:
        into = sorted(t for t in by_text if t.split(" -> ")[-1] == normalized.split(" -> ")[-1])
        hint = (f" (the input is fed by {into[0]})" if into else
                f" (connections look like {next(iter(by_text))!r}; "
                "see cosim/system.py)")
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
        n = _fraction(value) / _fraction(step)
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


# What a campaign may change in an event (``event.NAME.FIELD``, cosim.campaign):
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


# ---------------------------------------------------------------------------
# Checks against the modelDescriptions


def start_value(component: str, parameter: str, parameters: Mapping[str, Mapping], infos):
    """The value a parameter has when the run starts: the scenario's, else the start value."""
    if parameter in parameters.get(component, {}):
        return float(parameters[component][parameter])
    start = infos[component].variables[parameter].start
    return float(start)


def check_against_models(events: Sequence[Event], parameters: Mapping[str, Mapping],
                         infos: Mapping) -> None:
    """Check parameter events against the modelDescriptions (``cosim.instance.ModelInfo``).

    The parameter must exist, be Real, ``causality="parameter"`` and
    ``variability="tunable"``; the value it is set to (absolute, or the
    relative factor times the starting value) must be inside its declared
    ``[min, max]``.

    Raises
    ------
    EventError
    """
    for e in events:
        if not isinstance(e, ParameterEvent):
            continue
        info = infos[e.component]
        v = info.variables.get(e.parameter)
        if v is None or v.causality != "parameter":
            params = ", ".join(sorted(info.names("parameter")))
            raise EventError(f"{e.key}.set", f"{info.model_name} has no parameter "
                                             f"{e.parameter!r} (its parameters: {params})")
        if v.variability != "tunable":
            tunable = sorted(n for n, x in info.variables.items()
                             if x.causality == "parameter" and x.variability == "tunable")
            raise EventError(f"{e.key}.set", f"{e.component}.{e.parameter} is "
                                             f"{v.variability or 'fixed'} in "
                                             f"{info.model_name}'s modelDescription, not "
                                             "tunable: it cannot change during the run "
                                             f"(tunable: {', '.join(tunable) or 'none'})")
        if v.type != "Real":
            raise EventError(f"{e.key}.set", f"{e.component}.{e.parameter} is {v.type}; "
                                             "events set Real parameters")
        value = target_value(e, start_value(e.component, e.parameter, parameters, infos))
        unit = f" {v.unit}" if v.unit else ""
        if v.minimum is not None and value < v.minimum:
            raise EventError(f"{e.key}.value", f"{value:g}{unit} is below the minimum "
                                               f"{v.minimum:g} of {info.model_name}.{e.parameter}")
        if v.maximum is not None and value > v.maximum:
            raise EventError(f"{e.key}.value", f"{value:g}{unit} is above the maximum "
                                               f"{v.maximum:g} of {info.model_name}.{e.parameter}")


def target_value(e: ParameterEvent, start: float) -> float:
    """What a parameter event sets: ``value``, or ``value`` times the starting value ``start``."""
    return e.value * start if e.relative else e.value


def not_tunable(events: Sequence[Event], infos: Mapping) -> Optional[str]:
    """Why the built FMUs cannot run these events (a parameter not tunable), or None.

    For tests that must skip until the plant's physical parameters become
    tunable: ``"plant.ce is not tunable in this build"``.
    """
    for e in events:
        if isinstance(e, ParameterEvent):
            v = infos[e.component].variables.get(e.parameter)
            if v is not None and v.variability != "tunable":
                return f"{e.component}.{e.parameter} is not tunable in this build"
    return None


# ---------------------------------------------------------------------------
# What the master applies


@dataclass
class EventPlan:
    """The events in the master's terms (:func:`plan_events`).

    Attributes
    ----------
    hand_over : dict
        ``(receiving FMU, input) -> action(k, value) -> value``, called at
        every hand-over to that input at base tick ``k``.
    changes : dict
        Base tick -> list of ``(FMU, parameter, value)`` set before the FMUs
        due at that tick step.
    """

    hand_over: dict[tuple[str, str], Callable[[int, float], float]] = field(default_factory=dict)
    changes: dict[int, list[tuple[str, str, float]]] = field(default_factory=dict)


def plan_events(events: Sequence[Event], links: Sequence[Connection], tick: Callable[[float], int],
                start: Callable[[str, str], float]) -> EventPlan:
    """Turn checked events into the master's hand-over actions and parameter changes.

    ``tick(time)`` is the first base tick at or after ``time``;
    ``start(component, parameter)`` the value a parameter starts the run
    with.  Each call builds fresh actions (a delay's history, a noise
    generator at its seed), so two runs of one plan's events repeat exactly.
    """
    check_overlaps(events)
    plan = EventPlan()
    chains: dict[tuple[str, str], list] = {}
    sets: dict[int, list[tuple[str, str, float]]] = {}
    restores: dict[int, list[tuple[str, str, float]]] = {}
    for e in events:
        first = tick(e.time)
        end = tick(e.until) if e.until is not None else math.inf
        if isinstance(e, ConnectionEvent):
            c = e.connection
            if c not in links:
                raise EventError(f"{e.key}.connection", f"{connection_text(c)} is not a "
                                                        "connection of this run")
            chains.setdefault((c.target, c.target_variable), []).append(
                _ACTIONS[e.action](e, first, end))
        else:
            back = start(e.component, e.parameter)
            sets.setdefault(first, []).append((e.component, e.parameter,
                                               target_value(e, back)))
            if e.until is not None:
                restores.setdefault(end, []).append((e.component, e.parameter, back))
    # at one tick an event's end comes before the next one's start on the same
    # parameter (check_overlaps: they never hold one parameter at once)
    for k in sorted(set(sets) | set(restores)):
        plan.changes[k] = restores.get(k, []) + sets.get(k, [])
    for target, chain in chains.items():
        plan.hand_over[target] = chain[0] if len(chain) == 1 else _chained(chain)
    return plan


def _chained(chain):
    def action(k: int, x: float) -> float:
        for a in chain:
            x = a(k, x)
        return x
    return action


def _gain(e, start, end):
    g = e.value

    def action(k, x):
        return x * g if start <= k < end else x
    return action


def _bias(e, start, end):
    b = e.value

    def action(k, x):
        return x + b if start <= k < end else x
    return action


def _override(e, start, end):
    v = e.value

    def action(k, x):
        return v if start <= k < end else x
    return action


def _stuck(e, start, end):
    held = []

    def action(k, x):
        if start <= k < end:
            if not held:
                held.append(x)
            return held[0]
        return x
    return action


def _delay(e, start, end):
    # one entry per hand-over, i.e. per step of the receiving FMU: the
    # oldest of n + 1 entries is the value handed over n steps ago
    history: deque = deque(maxlen=e.delay_steps + 1)

    def action(k, x):
        history.append(x)
        return history[0] if start <= k < end else x
    return action


def _noise(e, start, end):
    # seeded by the scenario's seed and the event's name: independent of
    # the other events and of their order
    rng = np.random.default_rng([e.seed, zlib.crc32(e.name.encode("utf-8"))])
    sigma = e.value
    normal = rng.standard_normal

    def action(k, x):
        return x + sigma * float(normal()) if start <= k < end else x
    return action


_ACTIONS = {"gain": _gain, "bias": _bias, "override": _override, "stuck": _stuck,
            "delay": _delay, "noise": _noise}


# ---------------------------------------------------------------------------
# Marking results


MARK_LABEL_CHARS = 40
"""The longest legend entry of an event (a longer one is shortened with "...")."""
MARK_LINES_UP_TO = 10
"""A kind with at most this many events also gets a line across each axis."""


def event_kind(mark: dict) -> str:
    """The kind of a marked event: its connection action (``gain``...) or ``parameter``."""
    word = mark.get("what", "").split(" ", 1)[0]
    return word if word in CONNECTION_ACTIONS else "parameter"


def _short(text: str, chars: int) -> str:
    return text if len(text) <= chars else text[:chars - 3] + "..."


def mark_label(group: Sequence[dict]) -> str:
    """The legend entry of one kind's events: ``event NAME: what`` for one event
    (at most :data:`MARK_LABEL_CHARS` characters), ``N bias events`` for more."""
    if len(group) == 1:
        return _short(f"event {group[0]['name']}: {group[0]['what']}", MARK_LABEL_CHARS)
    return f"{len(group)} {event_kind(group[0])} events"


def mark_events(axes, marks: Sequence[dict]) -> None:
    """Mark the events on every axis of a figure: a tick at the top of the axis at
    each one's time, its span shaded, behind the curves.

    ``marks`` are :attr:`cosim.master.SimulationResult.events` entries.  One
    colour and one legend entry (on the first axis, :func:`mark_label`) per
    kind of event (:func:`event_kind`); a kind with at most
    :data:`MARK_LINES_UP_TO` events also gets a dash-dotted line across each
    axis at each time.  Each kind is one collection of ticks, of lines and of
    spans per axis, so drawing does not slow down with the number of events
    (1000 events: measured in docs/cosimulation.md).
    """
    from matplotlib.collections import LineCollection, PolyCollection

    kinds: dict[str, list[dict]] = {}
    for m in marks:
        kinds.setdefault(event_kind(m), []).append(m)
    for n, group in enumerate(kinds.values()):
        color = f"C{(n + 3) % 10}"
        label = mark_label(group)
        times = [m["time"] for m in group]
        spans = [[(m["time"], 0.0), (m["time"], 1.0), (m["until"], 1.0), (m["until"], 0.0)]
                 for m in group if m.get("until") is not None]
        for i, ax in enumerate(axes):
            # x in data, y in the axis' height; autolim off: the curves set the limits
            across = ax.get_xaxis_transform()
            ax.add_collection(LineCollection([[(t, 0.93), (t, 1.0)] for t in times],
                                             transform=across, colors=color, lw=1.2,
                                             zorder=1.6, label=label if i == 0 else None),
                              autolim=False)
            if len(group) <= MARK_LINES_UP_TO:
                ax.add_collection(LineCollection([[(t, 0.0), (t, 0.93)] for t in times],
                                                 transform=across, colors=color, lw=0.9,
                                                 linestyles="-.", zorder=1.5), autolim=False)
            if spans:
                ax.add_collection(PolyCollection(spans, transform=across, facecolors=color,
                                                 alpha=0.08, lw=0, zorder=0.5), autolim=False)

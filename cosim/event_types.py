"""What a timed event is: the two kinds, their error, and which may be together.

:class:`ConnectionEvent` acts on the value a connection hands over,
:class:`ParameterEvent` sets a tunable parameter between steps (the format
of ``[[events]]`` and the meaning of every action: :mod:`study.events`).
:func:`check_overlaps` refuses two parameter events holding one parameter at
once; :mod:`cosim.event_actions` turns checked events into what the master
applies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

from cosim.connection import Connection

CONNECTION_ACTIONS = ("gain", "bias", "stuck", "delay", "noise", "override")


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


def connection_text(c: Connection) -> str:
    return f"{c.source}.{c.source_variable} -> {c.target}.{c.target_variable}"


def target_value(e: ParameterEvent, start: float) -> float:
    """What a parameter event sets: ``value``, or ``value`` times the starting value ``start``."""
    return e.value * start if e.relative else e.value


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

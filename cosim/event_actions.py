"""What the master applies of the events: hand-over actions and parameter changes.

:func:`plan_events` turns checked events (:mod:`cosim.event_types`) into an
:class:`EventPlan`: per receiving input one action ``(k, value) -> value``
called at every hand-over (several events on one input chained in file
order), and per base tick the parameter values to set before the FMUs due
at that tick step.
"""

from __future__ import annotations

import math
import zlib
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from cosim.event_types import ConnectionEvent, Event, EventError, check_overlaps, connection_text, target_value
from cosim.connection import Connection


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

"""Events marked on the figures of a run: one colour and one legend entry per kind."""

from __future__ import annotations

from typing import Sequence

from cosim.event_types import CONNECTION_ACTIONS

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
    (``benchmarks/bench_event_marks.py`` times 1000 and more; docs/scenarios.md).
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

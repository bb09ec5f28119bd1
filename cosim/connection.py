"""What connects the FMUs of a system: one output feeding one input.

The engine's one notion of a system's wiring (the master, its execution,
the event actions); a study describes its system with it
(:mod:`study.system`).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Connection:
    """Output ``source.variable`` feeds input ``target.variable``."""

    source: str
    source_variable: str
    target: str
    target_variable: str

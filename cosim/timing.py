"""Exact time arithmetic: the decimals a user writes, as fractions.

The base step, the schedule and every "does this step divide the run"
check (:mod:`cosim.master`, the scenario and event checks) compare times
as exact fractions of the decimals written in a scenario file, never as
doubles: 0.3 s is three steps of 0.1 s, where ``0.3 / 0.1`` in doubles is
2.9999999999999996.
"""

from __future__ import annotations

from fractions import Fraction


def to_fraction(value: float) -> Fraction:
    """The decimal a user wrote, as an exact fraction (0.01 -> 1/100)."""
    return Fraction(repr(float(value))).limit_denominator(10**12)

"""Exact time arithmetic: the decimals a user writes, as fractions.

The base step, the schedule and every "does this step divide the run"
check (:mod:`cosim.master`, the scenario and event checks) compare times
as exact fractions of the decimals written in a scenario file, never as
doubles: 0.3 s is three steps of 0.1 s, where ``0.3 / 0.1`` in doubles is
2.9999999999999996.
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Callable, Mapping


def to_fraction(value: float) -> Fraction:
    """The decimal a user wrote, as an exact fraction (0.01 -> 1/100)."""
    return Fraction(repr(float(value))).limit_denominator(10**12)


# Steps are refused as incommensurate (e.g. 0.01 s and 0.0333 s) when their
# gcd, the base step, is below a tenth of the smallest step (the schedule
# would idle in most base steps) or a step is more than MAX_BASE_RATIO base
# steps long.
MAX_SUBDIVISION = 10
MAX_BASE_RATIO = 100_000


class ConfigurationError(ValueError):
    """The system or run set-up is inconsistent; raised before anything runs."""


def base_step(steps: Mapping[str, float]) -> tuple[Fraction, dict[str, int]]:
    """Greatest common divisor of the communication steps and each step's ratio to it.

    Parameters
    ----------
    steps : mapping of component name to step [s]

    Returns
    -------
    base : Fraction
        The base step [s].
    ratios : dict
        ``step / base`` per component, integers.

    Raises
    ------
    ConfigurationError
        For a step that is not positive and finite, or steps that share no
        reasonable base step: their gcd is below 1/:data:`MAX_SUBDIVISION`
        of the smallest step, or a step exceeds :data:`MAX_BASE_RATIO` base
        steps.
    """
    fractions = {}
    for name, step in steps.items():
        if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
            raise ConfigurationError(f"step of {name!r} = {step!r} s: must be a positive, finite number")
        fractions[name] = to_fraction(step)
    numerator = 0
    denominator = 1
    for f in fractions.values():
        denominator = math.lcm(denominator, f.denominator)
    for f in fractions.values():
        numerator = math.gcd(numerator, int(f * denominator))
    base = Fraction(numerator, denominator)
    ratios = {name: int(f / base) for name, f in fractions.items()}
    smallest = min(fractions, key=fractions.get)
    worst = max(ratios, key=ratios.get)
    if ratios[smallest] > MAX_SUBDIVISION or ratios[worst] > MAX_BASE_RATIO:
        odd = next((n for n in fractions
                    if (fractions[n] / fractions[smallest]).denominator > MAX_SUBDIVISION), worst)
        raise ConfigurationError(
            f"steps {', '.join(f'{n} = {float(s):g} s' for n, s in fractions.items())} are not "
            f"integer multiples of a common base step: the ratio {odd}/{smallest} = "
            f"{float(fractions[odd] / fractions[smallest]):.6g} is not an integer or a simple "
            f"fraction; their greatest common divisor {float(base):.3g} s is below a "
            f"{MAX_SUBDIVISION}th of the smallest step")
    return base, ratios


def ticks(duration: Fraction, base: Fraction, what: str, unit: str = "the base step") -> int:
    """``duration / base`` as an integer: the one definition of "a step divides the run".

    Used by :func:`check_run` and by the scenario checks (``study.scenario``),
    which name the scenario key; ``what`` and ``unit`` word the message.

    Raises
    ------
    ConfigurationError
        When ``duration`` is not a whole number of ``base``.
    """
    n = duration / base
    if n.denominator != 1:
        raise ConfigurationError(f"{what} = {float(duration):g} s is not an integer multiple of "
                                 f"{unit} {float(base):g} s")
    return int(n)


def check_run(steps: Mapping[str, float], start_time: float, stop_time: float,
              output_interval: float) -> tuple[Fraction, dict[str, int], int, int]:
    """The one check that the steps and the output interval divide the run.

    Returns
    -------
    base : Fraction
        The base step [s] (:func:`base_step`).
    ratios : dict
    n_ticks : int
        Base steps in the run.
    record_every : int
        Base steps per output interval.

    Raises
    ------
    ConfigurationError
    """
    base, ratios = base_step(steps)
    duration = to_fraction(stop_time) - to_fraction(start_time)
    if duration <= 0:
        raise ConfigurationError(f"stop time {stop_time!r} s must be after the start time "
                                 f"{start_time!r} s")
    n_ticks = ticks(duration, base, "the duration stop - start")
    for name, step in steps.items():
        ticks(duration, to_fraction(step), "the duration stop - start", f"{name}'s step")
    record_every = ticks(to_fraction(output_interval), base, "the output interval")
    if record_every == 0:
        raise ConfigurationError("the output interval must be positive")
    return base, ratios, n_ticks, record_every


def event_ticks(start_time: float, base: Fraction) -> Callable[[float], int]:
    """``tick(time)``: the first base tick ``k`` with ``start + k base >= time`` (exact)."""
    t0 = to_fraction(start_time)

    def tick(time: float) -> int:
        return math.ceil((to_fraction(time) - t0) / base)
    return tick

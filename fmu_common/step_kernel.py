"""The per-step work of the stepping protocol on plain values, compiled with mypyc.

:meth:`fmu_common.stepping.SteppingProtocol.binary_step` runs once per
communication step of every FMU.  What it does there besides calling the
FMU's ``step`` is plain data work: store the inputs the binary buffered,
check the call's times, check the held outputs finite.  These functions
do that work on plain values (the inputs go into the instance's attribute
dictionary, ``slave.__dict__``: they are plain instance attributes, checked
where the names are chosen), so mypyc compiles them into C loops on C
doubles (``tooling/compiled.py``); interpreted they compute the same.  Every refusal is worded by the caller: these functions
only say yes or no.

A float ``x`` is finite exactly when ``x - x == 0.0`` (IEEE 754: ``x - x``
is +0 for every finite ``x``, NaN for an infinity or a NaN): the test
``math.isfinite`` makes, without a Python call in compiled code.
"""

from __future__ import annotations

import math
from typing import Optional


def store(attributes: dict, names: tuple, values: tuple) -> None:
    """``attributes[names[i]] = values[i]`` for each input (what ``setattr``
    does for a plain instance attribute)."""
    for i in range(len(names)):
        attributes[names[i]] = values[i]


def step_accepted(t: float, dt: float, now: float, bound: float) -> bool:
    """fmi2DoStep(t, dt) of an FMU at time ``now`` with the step bound ``bound``:
    ``dt`` positive, ``t + dt`` finite, ``dt`` within the bound and ``t`` the
    FMU's time (to 1e-9 relative, 1e-9 s absolute below 1 s)."""
    end = t + dt
    scale = abs(now)
    return (dt > 0.0 and end - end == 0.0 and dt <= bound
            and abs(t - now) <= 1e-9 * (scale if scale > 1.0 else 1.0))


def all_finite(values: tuple) -> bool:
    """Every one of ``values`` finite, as ``math.isfinite`` says (Booleans and
    ints are): their sum is finite (NaN and infinities propagate), or, when
    it is not (also an overflow of large finite values), each one is."""
    total = sum(values)
    if isinstance(total, float):
        x: float = total
        if x - x == 0.0:             # finite (module docstring)
            return True
    elif math.isfinite(total):
        return True
    for value in values:
        if not math.isfinite(value):
            return False
    return True


def held_values(attributes: dict, names: tuple) -> Optional[tuple]:
    """``tuple(attributes[n] for n in names)`` when every one of them is
    there and finite as ``math.isfinite`` says, read and checked in one loop
    (what ``operator.attrgetter(*names)`` and :func:`all_finite` answer for
    plain instance attributes); else None (the caller then asks the getter
    and words the refusal).  A value that is neither a float nor an int
    (a bool is one) is None's case too: the getter's check decides it."""
    values = []
    for i in range(len(names)):
        value = attributes.get(names[i])
        if isinstance(value, float):
            x: float = value
            if x - x != 0.0:             # not finite (module docstring)
                return None
        elif not isinstance(value, int):
            return None                  # absent (None) or of another type
        values.append(value)
    return tuple(values)

"""The per-step work of the stepping protocol, compiled with mypyc.

The binary calls ``binary_step`` once per communication step of every FMU.
For an FMU of the model shape (``fmu_common.adapter``) that is
:meth:`StepKernel.step`: the whole plain step (store the inputs, check the
call, step the model, check the outputs) in compiled code, on the numbers
the kernel holds.  The functions beside it do the same plain data work for
the interpreted protocol (``fmu_common.stepping``: inputs into the
instance's attribute dictionary, the call's times, the held outputs), so
mypyc compiles them into C loops on C doubles (``tooling/compiled.py``);
interpreted they compute the same.  Every refusal is worded by the
interpreted side: these functions only say yes or no.

A float ``x`` is finite exactly when ``x - x == 0.0`` (IEEE 754: ``x - x``
is +0 for every finite ``x``, NaN for an infinity or a NaN): the test
``math.isfinite`` makes, without a Python call in compiled code.
"""

from __future__ import annotations

import math
from typing import Callable, Optional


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
    ints are): one loop, a float tested without a call (module docstring)."""
    for value in values:
        if isinstance(value, float):
            x: float = value
            if x - x != 0.0:
                return False
        elif not isinstance(value, int) and not math.isfinite(value):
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


class StepKernel:
    """The numbers of one FMU of the model shape and its compiled communication step.

    One truth: the FMU's inputs ``u`` (the model's ``Inputs``), state ``x``,
    held outputs ``y`` (its ``Outputs``), parameters ``p`` and time live
    here; the adapter's FMI getters, setters and FMU state read and write
    them (``fmu_common.adapter``).  ``update(t, dt, x, u, p)`` is the model's
    ``update``: the state at ``t + dt`` and the outputs held after the step.

    :meth:`step` is the binary's ``binary_step(t, dt, names, values)``
    (``fmu_common.stepping``): when the step is plain (``ready``: the FMU is
    stepping with nothing pending; the times pass :func:`step_accepted`; the
    model returns finite outputs whose ``watch`` fields did not change) it
    stores the inputs, steps the model and returns the held outputs, all
    compiled; with ``feed`` (the model's ``feedthrough``) it appends the
    tuple of the feedthrough outputs when they are finite, which the binary
    answers reads of until an input is set.  Anything else (a refusal to word, a message to log, an
    exception) goes to ``slow``, the adapter's interpreted ``binary_step``,
    before anything here changed: it computes the same, from the same numbers,
    and words or logs what happened.
    """

    def __init__(self, inputs: type, fields: tuple, u: tuple, y: tuple, update: Callable,
                 watch: tuple) -> None:
        self.inputs = inputs            # the model's Inputs class
        self.fields = fields            # its field names
        self.u = u
        self.y = y
        self.x: object = None
        self.p: object = None
        self.time = 0.0
        self.bound = math.inf           # the FMU's largest communication step
        self.ready = False              # stepping, no tunable parameter pending
        self.update = update
        self.watch = watch              # indices of y whose change the adapter reports
        self.slow: Callable = _no_slow_path
        # The model's feedthrough(t, x, u, p): the outputs computed from the
        # inputs (held by the binary until an input is set), or None.
        self.feed: Optional[Callable] = None
        # The inputs as the plain tuple of values (not an Inputs): for a model
        # compiled by mypyc, which reads a named tuple's field by its index.
        self.plain = False
        self._names: object = None      # the last tuple of input names stored ...
        self._gather: list[int] = []    # ... where each field is in it (-1: not; []: all, in order)

    def take(self, names: tuple, values: tuple) -> tuple:
        """The inputs with ``values`` stored under ``names`` (field names; a new tuple)."""
        if names is not self._names:
            self._gather = self.gather(names)
            self._names = names
        gather = self._gather
        if gather:
            held = self.u
            merged = []
            for i in range(len(gather)):
                j = gather[i]
                merged.append(values[j] if j >= 0 else held[i])
            values = tuple(merged)
        return values if self.plain else tuple.__new__(self.inputs, values)

    def gather(self, names: tuple) -> list[int]:
        """For each field, its position in ``names`` (-1: not there); [] when
        ``names`` are the fields in order."""
        if names == self.fields:
            return []
        return [names.index(f) if f in names else -1 for f in self.fields]

    def step(self, t: float, dt: float, names: Optional[tuple], values: Optional[tuple]) -> object:
        """fmi2DoStep(t, dt) with the inputs ``values`` under ``names`` (None: none
        buffered): the held outputs, or what ``slow`` returns (class docstring)."""
        if not (self.ready and step_accepted(t, dt, self.time, self.bound)):
            return self.slow(t, dt, names, values)
        if names is None or values is None:
            u = self.u
        else:
            u = self.take(names, values)
        try:
            result: tuple = self.update(t, dt, self.x, u, self.p)
        except Exception:               # the interpreted path words the refusal
            return self.slow(t, dt, names, values)
        y: tuple = result[1]
        if not all_finite(y) or self.changed(y):
            return self.slow(t, dt, names, values)
        self.u = u
        self.x = result[0]
        self.y = y
        self.time = t + dt
        feed = self.feed
        if feed is not None:
            try:
                f: tuple = feed(self.time, self.x, u, self.p)
            except Exception:           # their reads go to the getters, which word it
                return y
            if all_finite(f):
                return y + (f,)
        return y

    def changed(self, y: tuple) -> bool:
        """A ``watch`` field of ``y`` differs from the held outputs'."""
        held = self.y
        for i in self.watch:
            if y[i] != held[i]:
                return True
        return False


def _no_slow_path(t: float, dt: float, names: object, values: object) -> object:
    raise RuntimeError("StepKernel.slow is not set: the adapter hands it its interpreted step")

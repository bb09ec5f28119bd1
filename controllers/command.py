"""Pilot commands: altitude square wave or step through the paper's third-order
filter, and the velocity command (Section 4).

Pure functions on floats (``math`` only: this runs inside the FMU on every
step).  Units: feet, seconds.

Altitude.  The raw command ``h_c`` is piecewise constant: a square wave
between the levels ``h_base`` and ``h_base + h_amplitude`` with edges at
``k * h_period / 2`` (k = 1, 2, ...; the first half period is the high level
when ``h_start_high``), or a single step from ``h_base`` to
``h_base + h_amplitude`` at ``h_step_time``.  It drives the filter of
Section 4,

    h_d(s) / h_c(s) = 1 / ((s + 1)^2 (3 s + 1)),

i.e. ``3 h_d''' + 7 h_d'' + 5 h_d' + h_d = h_c``.  The filter state
``(h_d, h_d_dot, h_d_ddot)`` is propagated with the exact solution for a held
input (the closed form of the matrix exponential, :func:`altitude_filter_propagate`),
and every step is split at the command's edges, so the samples do not depend
on the step size.  ``h_d_dddot`` is the filter's third derivative, from its
state and the input now held.

Velocity.  ``V_c = V_base`` plus ``V_step`` from ``V_step_time`` on, through
``V_d(s) / V_c(s) = 1 / (tau_V s + 1)^2`` (exact, like the altitude filter),
so ``V_d_dot`` is the true derivative of ``V_d``.  With ``tau_V = 0`` the step
reaches ``V_d`` unfiltered and ``V_d_dot`` is 0: the impulse of a step's
derivative cannot be represented by a sampled signal, so it is left out
(the FMU logs a warning).  See ``docs/outer-loop.md``.

Annotated precisely for mypyc, which compiles this module for the FMUs
(``tooling/compiled.py``, ``docs/compiled-runtime.md``; bit-identical results).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Final, NamedTuple

from plant.model import CRUISE_H, CRUISE_V, H_MIN, POSITIVE, V_MIN, Parameter

SHAPE_SQUARE: Final = 0
SHAPE_STEP: Final = 1
SHAPES = {SHAPE_SQUARE: "square wave", SHAPE_STEP: "single step"}

# Real parameters: one definition of unit, range and meaning, used by the
# validation, the FMU's registration and the docs.
PARAMETER_INFO: dict[str, Parameter] = {
    "h_base": Parameter("ft", POSITIVE, 3.0e5,  # > H_MIN = 0
                        "low level of the altitude square wave; level before the altitude step"),
    "h_amplitude": Parameter("ft", -1.0e5, 1.0e5,
                             "high level minus low level of the altitude command "
                             "(negative: the wave or step goes down)"),
    "h_period": Parameter("s", 1.0e-2, 1.0e6, "period of the altitude square wave"),
    "h_step_time": Parameter("s", 0.0, 1.0e7, "time of the altitude step (single-step shape)"),
    "h_d0": Parameter("ft", POSITIVE, 3.0e5,  # > H_MIN = 0
                      "initial filter altitude (at rest) when filter_starts_at_command is false"),
    "V_base": Parameter("ft/s", V_MIN, 3.0e4, "velocity command before the velocity step"),
    "V_step": Parameter("ft/s", -1.0e4, 1.0e4, "size of the velocity step (0: no step)"),
    "V_step_time": Parameter("s", 0.0, 1.0e7, "time of the velocity step"),
    "tau_V": Parameter("s", 0.0, 1.0e3,
                       "time constant of the velocity filter 1/(tau_V s + 1)^2; "
                       "0 passes the step unfiltered (V_d_dot = 0)"),
}


@dataclass(frozen=True)
class CommandParameters:
    """Parameters of the command generator (Section 4).

    Defaults: a square wave between the cruise altitude
    (``plant.model.CRUISE_H``, 110,000 ft, the trim altitude) and 2,000 ft
    above it, period 100 s, starting low (first rise at t = 50 s), the filter
    at rest at h_c(0) = CRUISE_H; velocity held at ``CRUISE_V`` (15,060 ft/s).
    ``docs/outer-loop.md`` explains the choice and how to get +-2000 ft around
    110,000 ft instead.

    Attributes
    ----------
    h_base, h_amplitude : float
        Low level [ft] and high-minus-low [ft] of the altitude command.
    h_period : float
        Square-wave period [s].
    h_start_high : bool
        The square wave's first half period is the high level.
    h_shape : int
        ``SHAPE_SQUARE`` (0) or ``SHAPE_STEP`` (1).
    h_step_time : float
        Time of the single step [s].
    filter_starts_at_command : bool
        True: the altitude filter starts at rest at h_c(t0); false: at ``h_d0``.
    h_d0 : float
        Initial filter altitude [ft] (used when ``filter_starts_at_command`` is false).
    V_base, V_step, V_step_time : float
        Velocity command: V_base [ft/s], plus V_step [ft/s] from V_step_time [s].
    tau_V : float
        Velocity filter time constant [s]; 0: unfiltered.
    """

    h_base: float = CRUISE_H
    h_amplitude: float = 2_000.0
    h_period: float = 100.0
    h_start_high: bool = False
    h_shape: int = SHAPE_SQUARE
    h_step_time: float = 10.0
    filter_starts_at_command: bool = True
    h_d0: float = CRUISE_H
    V_base: float = CRUISE_V
    V_step: float = 0.0
    V_step_time: float = 10.0
    tau_V: float = 5.0

    def __post_init__(self):
        check_parameters(self)

    def replace(self, **changes) -> "CommandParameters":
        """Return a copy with ``changes`` applied (validated)."""
        return replace(self, **changes)


def check_parameters(p: CommandParameters) -> None:
    """Raise ``ValueError`` naming the first parameter that is out of range.

    Besides each parameter's own range, both altitude levels must be above
    the ground and both velocity levels above the model's ``V_MIN``.
    """
    for f in fields(p):
        value = getattr(p, f.name)
        info = PARAMETER_INFO.get(f.name)
        if info is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{f.name} = {value!r}: must be a finite number [{info.unit}]")
        if not info.minimum <= value <= info.maximum:
            raise ValueError(f"{f.name} = {value!r} [{info.unit}] is outside its range "
                             f"[{info.minimum:g}, {info.maximum:g}] ({info.description})")
    if p.h_shape not in SHAPES:
        raise ValueError(f"h_shape = {p.h_shape!r}: expected one of "
                         + ", ".join(f"{k} ({v})" for k, v in SHAPES.items()))
    high = p.h_base + p.h_amplitude
    if not high > H_MIN:
        raise ValueError(f"h_base + h_amplitude = {high!r} ft: the high altitude level must be "
                         f"above the ground (> {H_MIN:g} ft)")
    if not p.h_base > H_MIN:
        raise ValueError(f"h_base = {p.h_base!r} ft must be above the ground (> {H_MIN:g} ft)")
    if not p.filter_starts_at_command and not p.h_d0 > H_MIN:
        raise ValueError(f"h_d0 = {p.h_d0!r} ft must be above the ground (> {H_MIN:g} ft)")
    v_after = p.V_base + p.V_step
    if not v_after > V_MIN:
        raise ValueError(f"V_base + V_step = {v_after!r} ft/s is below the model's validity "
                         f"V > {V_MIN:g} ft/s")


# ---------------------------------------------------------------------------
# Raw (piecewise constant) commands and their edges


def _tol(t: float) -> float:
    """Time tolerance [s]: an edge this close to a sample time counts as at it."""
    return 1e-9 * max(1.0, abs(t))


def _square_edge_count(t: float, half: float) -> int:
    """Number of square-wave edges k * half (k >= 1) reached at time ``t``."""
    return math.floor((t + _tol(t)) / half)


def altitude_command(t: float, p: CommandParameters) -> float:
    """Raw altitude command h_c(t) [ft] (square wave or step, Section 4).

    Right-continuous: at an edge the new level applies.
    """
    if p.h_shape == SHAPE_SQUARE:
        n = _square_edge_count(t, 0.5 * p.h_period)
        high = (n % 2 == 0) == p.h_start_high
    else:
        high = t + _tol(t) >= p.h_step_time
    return p.h_base + p.h_amplitude if high else p.h_base


def velocity_command(t: float, p: CommandParameters) -> float:
    """Raw velocity command V_c(t) [ft/s]: V_base, plus V_step from V_step_time on."""
    if p.V_step != 0.0 and t + _tol(t) >= p.V_step_time:
        return p.V_base + p.V_step
    return p.V_base


def edges_inside(t0: float, t1: float, p: CommandParameters) -> list[float]:
    """Sorted times of the raw commands' edges strictly inside (t0, t1).

    An edge within the tolerance of ``t0`` already counts at ``t0``; one within
    the tolerance of ``t1`` counts at the next step's start.
    """
    return sorted(altitude_edges_inside(t0, t1, p) + velocity_edges_inside(t0, t1, p))


def altitude_edges_inside(t0: float, t1: float, p: CommandParameters) -> list[float]:
    """Times of the altitude command's edges strictly inside (t0, t1), sorted
    (tolerances as in :func:`edges_inside`)."""
    lo, hi = t0 + _tol(t0), t1 - _tol(t1)
    edges: list[float] = []
    if p.h_shape == SHAPE_SQUARE:
        half = 0.5 * p.h_period
        k = _square_edge_count(t0, half) + 1
        while k * half < hi:
            if k * half > lo:
                edges.append(k * half)
            k += 1
    elif lo < p.h_step_time < hi:
        edges.append(p.h_step_time)
    return edges


def velocity_edges_inside(t0: float, t1: float, p: CommandParameters) -> list[float]:
    """The velocity step's time if it is strictly inside (t0, t1) (tolerances
    as in :func:`edges_inside`)."""
    lo, hi = t0 + _tol(t0), t1 - _tol(t1)
    return [p.V_step_time] if p.V_step != 0.0 and lo < p.V_step_time < hi else []


# ---------------------------------------------------------------------------
# Exact propagation of the filters for a held input


def altitude_filter_propagate(h_d: float, h_d_dot: float, h_d_ddot: float, h_c: float,
                              dt: float) -> tuple[float, float, float]:
    """Exact state of h_d/h_c = 1/((s + 1)^2 (3 s + 1)) after ``dt`` with ``h_c`` held.

    Parameters
    ----------
    h_d, h_d_dot, h_d_ddot : float
        Filter state at the start [ft, ft/s, ft/s^2].
    h_c : float
        Raw command [ft], held over the interval.
    dt : float
        Interval [s], >= 0.

    Returns
    -------
    (h_d, h_d_dot, h_d_ddot) at the end of the interval.

    Notes
    -----
    The deviation y = h_d - h_c solves 3 y''' + 7 y'' + 5 y' + y = 0, whose
    characteristic roots are -1 (double) and -1/3, so
    y(t) = (a + b t) e^{-t} + c e^{-t/3} with, from y(0), y'(0), y''(0),
    c = 9/4 (y'' + 2 y' + y), a = y - c, b = y' + a + c/3.  This is the
    matrix exponential of the companion form, in closed form.
    """
    z0 = h_d - h_c
    c = 2.25 * (h_d_ddot + 2.0 * h_d_dot + z0)
    a = z0 - c
    b = h_d_dot + a + c / 3.0
    e1 = math.exp(-dt)
    e3 = math.exp(-dt / 3.0)
    bt = b * dt
    return (h_c + (a + bt) * e1 + c * e3,
            (b - a - bt) * e1 - c / 3.0 * e3,
            (a - 2.0 * b + bt) * e1 + c / 9.0 * e3)


def altitude_filter_jerk(h_d: float, h_d_dot: float, h_d_ddot: float, h_c: float) -> float:
    """h_d''' [ft/s^3] of the filter: (h_c - h_d - 5 h_d' - 7 h_d'') / 3 (Section 4)."""
    return (h_c - h_d - 5.0 * h_d_dot - 7.0 * h_d_ddot) / 3.0


def velocity_filter_propagate(V_d: float, V_d_dot: float, V_c: float, dt: float,
                              tau: float) -> tuple[float, float]:
    """Exact state of V_d/V_c = 1/(tau s + 1)^2 after ``dt`` with ``V_c`` held.

    The deviation w = V_d - V_c is (a + b t) e^{-t/tau} with a = w(0),
    b = w'(0) + w(0)/tau.  ``tau = 0``: V_d = V_c, V_d_dot = 0.
    """
    if tau == 0.0:
        return V_c, 0.0
    a = V_d - V_c
    b = V_d_dot + a / tau
    e = math.exp(-dt / tau)
    if e == 0.0:        # dt > ~745 tau: at rest at V_c (and b dt may overflow)
        return V_c, 0.0
    return V_c + (a + b * dt) * e, (b - (a + b * dt) / tau) * e


# ---------------------------------------------------------------------------
# The generator: state, initialization, sampled outputs, advance


class CommandState(NamedTuple):
    """Filter states [ft, ft/s, ft/s^2, ft/s, ft/s^2] at one time.

    A named tuple, like the other per-step results and states that leave
    the mathematics: cheaper to build than a dataclass, whose generated
    ``__init__`` sets each field (``docs/compiled-runtime.md``).
    """

    h_d: float
    h_d_dot: float
    h_d_ddot: float
    V_d: float
    V_d_dot: float


def initial_state(t0: float, p: CommandParameters) -> CommandState:
    """Filters at rest at t0: h_d = h_c(t0) (or h_d0), V_d = V_c(t0), derivatives 0."""
    h0 = altitude_command(t0, p) if p.filter_starts_at_command else p.h_d0
    return CommandState(h0, 0.0, 0.0, velocity_command(t0, p), 0.0)


# ---------------------------------------------------------------------------
# The model shape of the CommandGenerator FMU (fmu_common.adapter)


class Inputs(NamedTuple):
    """The CommandGenerator FMU has no inputs."""


_NO_INPUTS: Final = Inputs()


class Outputs(NamedTuple):
    """The CommandGenerator FMU's outputs: the command at one time (raw h_c,
    V_c and the filtered signals) and the time at which it holds
    (``command_time``, t after doStep(t, dt)).

    The field names are the FMU's output names, in its table's order
    (``controllers/hsv_command_fmu.py``, checked by
    ``tests/fmus/test_command_fmu.py``)."""

    h_c: float
    h_d: float
    h_d_dot: float
    h_d_ddot: float
    h_d_dddot: float
    V_c: float
    V_d: float
    V_d_dot: float
    command_time: float


def initial(t0: float, u: Inputs, p: CommandParameters) -> CommandState:
    """The filters at rest at ``t0`` (:func:`initial_state`)."""
    return initial_state(t0, p)


def sample(t: float, x: CommandState, u: Inputs, p: CommandParameters) -> Outputs:
    """The command at time ``t`` from the filter state ``x`` at ``t``."""
    h_c = altitude_command(t, p)
    V_c = velocity_command(t, p)
    # tuple.__new__: the named tuple without its interpreted __new__ (a Python frame)
    return tuple.__new__(Outputs, (
        h_c, x.h_d, x.h_d_dot, x.h_d_ddot,
        altitude_filter_jerk(x.h_d, x.h_d_dot, x.h_d_ddot, h_c),
        V_c,
        # unfiltered (tau_V = 0): V_d is the raw command itself, its impulse
        # derivative is not representable and left out (module docstring)
        V_c if p.tau_V == 0.0 else x.V_d,
        0.0 if p.tau_V == 0.0 else x.V_d_dot,
        t))


def outputs(state: CommandState, t: float, p: CommandParameters) -> Outputs:
    """The command at time ``t`` from the filter state at ``t`` (:func:`sample`,
    for callers without the model shape's inputs)."""
    return sample(t, state, _NO_INPUTS, p)


def update(t: float, dt: float, x: CommandState, u: Inputs,
           p: CommandParameters) -> tuple[CommandState, Outputs]:
    """doStep(t, dt): the filter state at ``t + dt`` (:func:`advance`) and the
    command at ``t`` (the sampled-data convention)."""
    return advance(x, t, dt, p), sample(t, x, u, p)


# The altitude filter forgets its state within FORGET_TIME [s]: its slowest
# mode decays as exp(-t/3), and exp(-100) = 4e-44 is far below one rounding
# of a double at any altitude.  A step longer than that is propagated exactly
# over its last FORGET_TIME only, from the state it starts with: the same
# result to rounding, in bounded time and memory whatever the step (one
# doStep(0, 1e12) listed every square-wave edge until memory ran out).
FORGET_TIME: Final = 300.0


def advance(state: CommandState, t: float, dt: float, p: CommandParameters) -> CommandState:
    """Filter state at ``t + dt`` from the state at ``t``, exact.

    The interval is split at every edge of the raw commands inside it, and
    each piece is propagated exactly with its held level, so the result does
    not depend on how an interval is cut into steps (up to rounding).  An
    interval longer than :data:`FORGET_TIME` takes :func:`advance_long`.
    """
    if dt > FORGET_TIME:
        return advance_long(state, t, dt, p)
    h_d, h_d_dot, h_d_ddot, V_d, V_d_dot = (state.h_d, state.h_d_dot, state.h_d_ddot,
                                            state.V_d, state.V_d_dot)
    t_end = t + dt
    start = t
    stops = edges_inside(t, t_end, p)     # a new list
    stops.append(t_end)
    for stop in stops:
        piece = stop - start
        h_d, h_d_dot, h_d_ddot = altitude_filter_propagate(
            h_d, h_d_dot, h_d_ddot, altitude_command(start, p), piece)
        V_d, V_d_dot = velocity_filter_propagate(V_d, V_d_dot, velocity_command(start, p),
                                                 piece, p.tau_V)
        start = stop
    # tuple.__new__: the named tuple without its interpreted __new__ (a Python frame)
    return tuple.__new__(CommandState, (h_d, h_d_dot, h_d_ddot, V_d, V_d_dot))


def advance_long(state: CommandState, t: float, dt: float, p: CommandParameters) -> CommandState:
    """:func:`advance` over an interval longer than :data:`FORGET_TIME`, in bounded work.

    The altitude filter is propagated exactly over the last ``FORGET_TIME``
    seconds only (at most ``2 FORGET_TIME / h_period`` edges), starting from
    ``state``: what it held before has decayed below rounding by the end.  The
    velocity filter (time constant up to 1000 s, one edge at most) is
    propagated exactly over the whole interval, split at its edge.
    """
    t_end = t + dt
    start = t_end - FORGET_TIME
    h_d, h_d_dot, h_d_ddot = state.h_d, state.h_d_dot, state.h_d_ddot
    for stop in (*altitude_edges_inside(start, t_end, p), t_end):
        h_d, h_d_dot, h_d_ddot = altitude_filter_propagate(
            h_d, h_d_dot, h_d_ddot, altitude_command(start, p), stop - start)
        start = stop
    V_d, V_d_dot = state.V_d, state.V_d_dot
    start = t
    for stop in (*velocity_edges_inside(t, t_end, p), t_end):
        V_d, V_d_dot = velocity_filter_propagate(V_d, V_d_dot, velocity_command(start, p),
                                                 stop - start, p.tau_V)
        start = stop
    # tuple.__new__: the named tuple without its interpreted __new__ (a Python frame)
    return tuple.__new__(CommandState, (h_d, h_d_dot, h_d_ddot, V_d, V_d_dot))

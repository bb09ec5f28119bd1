"""Integration of the equations of motion with the inputs held: classical
Runge-Kutta in equal substeps (:func:`integrate`, the plant FMU's doStep),
the actuator limits, and the plant's model shape (``fmu_common.adapter``):
:class:`Inputs`, :class:`Outputs`, :func:`sample`, :func:`update`."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

from plant.equations import rates
from plant.parameters import VehicleParameters
from plant.state import ALPHA, GAMMA, State, as_state, state_is_valid, validity_violation

if TYPE_CHECKING:  # the array API's annotations; numpy is imported only by it (below)
    import numpy as np


def apply_actuator_limits(u, p: VehicleParameters) -> tuple[tuple[float, float], bool, bool]:
    """Saturate [delta_e, beta_c] to the actuator limits.

    Returns
    -------
    (delta_e, beta_c), elevator_limited, throttle_limited
    """
    delta_e_in, beta_c_in = float(u[0]), float(u[1])
    delta_e, beta_c = _limited(delta_e_in, beta_c_in, p)
    return (delta_e, beta_c), delta_e != delta_e_in, beta_c != beta_c_in


def _limited(delta_e: float, beta_c: float, p: VehicleParameters) -> tuple[float, float]:
    """[delta_e, beta_c] saturated to the actuator limits (:func:`apply_actuator_limits`
    on two floats: compiled, no object is built)."""
    return (min(max(delta_e, p.delta_e_min), p.delta_e_max),
            min(max(beta_c, p.beta_c_min), p.beta_c_max))


def rk4_step_scalar(x: State, delta_e: float, beta_c: float, h: float,
                    p: VehicleParameters) -> State:
    """One classical Runge-Kutta step of size ``h`` [s] on a tuple of floats.

    The inputs are held over the step.  Scalar arithmetic, unrolled over the
    seven states: this is the FMU's hot path (four :func:`rates` calls).
    """
    x0, x1, x2, x3, x4, x5, x6 = x
    a = 0.5 * h
    k1 = rates(x0, x1, x2, x3, x4, x5, x6, delta_e, beta_c, p)
    k2 = rates(x0 + a * k1[0], x1 + a * k1[1], x2 + a * k1[2], x3 + a * k1[3],
               x4 + a * k1[4], x5 + a * k1[5], x6 + a * k1[6], delta_e, beta_c, p)
    k3 = rates(x0 + a * k2[0], x1 + a * k2[1], x2 + a * k2[2], x3 + a * k2[3],
               x4 + a * k2[4], x5 + a * k2[5], x6 + a * k2[6], delta_e, beta_c, p)
    k4 = rates(x0 + h * k3[0], x1 + h * k3[1], x2 + h * k3[2], x3 + h * k3[3],
               x4 + h * k3[4], x5 + h * k3[5], x6 + h * k3[6], delta_e, beta_c, p)
    b = h / 6.0
    return (x0 + b * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x1 + b * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            x2 + b * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            x3 + b * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
            x4 + b * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
            x5 + b * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
            x6 + b * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]))


def rk4_step(x, u, h: float, p: VehicleParameters) -> np.ndarray:
    """One classical Runge-Kutta step of size ``h`` [s] with ``u`` held (array API;
    numpy is imported here, never on the FMUs' path)."""
    import numpy as np

    return np.array(rk4_step_scalar(as_state(x), float(u[0]), float(u[1]), h, p))


def substeps(duration: float, max_step: float) -> tuple[int, float]:
    """Number and size of equal fixed steps, each at most ``max_step``, covering ``duration``.

    A duration within 1e-9 relative of a whole number of ``max_step`` takes
    that number (0.1 / 0.01 is 10 steps, not 11 because of rounding).
    """
    n = max(1, math.ceil(duration / max_step - 1e-9))
    return n, duration / n


def integrate(x, u, duration: float, max_step: float, p: VehicleParameters) -> State:
    """Integrate over ``duration`` [s] with ``u`` held, in equal RK4 steps <= ``max_step``.

    The same function is the FMU's doStep, so a direct call and an FMU step
    give the same numbers, bit for bit.

    Parameters
    ----------
    x : sequence of 7 floats
        State at the start (see :func:`rates`).
    u : sequence of 2 floats
        [delta_e rad, beta_c 1], held over the whole duration.
    duration, max_step : float
        [s]; the duration is cut into ``substeps(duration, max_step)``.
    p : VehicleParameters

    Returns
    -------
    State
        State at the end (a tuple of 7 floats).

    Raises
    ------
    ValueError
        If a substep ends outside the validity envelope (:func:`validity_violation`,
        so the message names the variable and its value); the trajectory is
        checked at every substep, not only at the end.
    """
    return _integrate_held(as_state(x), float(u[0]), float(u[1]), duration, max_step, p)


def _integrate_held(s: State, delta_e: float, beta_c: float, duration: float, max_step: float,
                   p: VehicleParameters) -> State:
    """:func:`integrate` from the state ``s`` with ``delta_e``, ``beta_c`` held:
    on floats only (compiled, the state unboxed), the same numbers and errors."""
    n, h = substeps(duration, max_step)
    for i in range(n):
        try:
            s = rk4_step_scalar(s, delta_e, beta_c, h, p)
        except (ArithmeticError, ValueError) as exc:  # overflow, math domain
            raise ValueError(f"integration failed {i * h:.6g} s into the step from "
                             f"state {s}: {exc}") from None
        if not state_is_valid(s):
            raise ValueError(f"{(i + 1) * h:.6g} s into the step: {validity_violation(s)}")
    return s


# ---------------------------------------------------------------------------
# The model shape of the plant FMU (fmu_common.adapter)


class Inputs(NamedTuple):
    """The plant FMU's inputs: elevator deflection [rad] and throttle command [1]."""

    delta_e: float
    beta_c: float


class Outputs(NamedTuple):
    """The plant FMU's outputs held after a step: the state [ft/s, ft, rad, rad,
    rad/s, 1, 1/s] and the pitch angle theta = alpha + gamma [rad]."""

    V: float
    h: float
    gamma: float
    alpha: float
    q: float
    beta: float
    beta_dot: float
    theta: float


class Feedthrough(NamedTuple):
    """The plant FMU's outputs computed from its inputs (direct feedthrough):
    the elevator deflection [rad] and throttle command [1] applied after the
    actuator limits, and whether each is on a limit."""

    delta_e_applied: float
    beta_c_applied: float
    elevator_limited: bool
    throttle_limited: bool


class StepSettings(NamedTuple):
    """The plant's ``p``: the vehicle and the largest internal RK4 step [s]."""

    vehicle: VehicleParameters
    max_step: float


def sample(t: float, x: State, u: Inputs, p: StepSettings) -> Outputs:
    """The outputs of the state ``x`` (functions of the state alone)."""
    return _outputs(x)


def feedthrough(t: float, x: State, u: Inputs, p: StepSettings) -> tuple[float, float, bool, bool]:
    """The inputs ``u`` within the actuator limits and the limit flags
    (:func:`apply_actuator_limits`), functions of the inputs alone: the values
    of :class:`Feedthrough`'s fields, as a plain tuple (the binary reads them
    by position; building the named tuple costs compiled code a method call)."""
    delta_e_in, beta_c_in = u.delta_e, u.beta_c
    delta_e, beta_c = _limited(delta_e_in, beta_c_in, p.vehicle)     # compiled: no object
    return delta_e, beta_c, delta_e != delta_e_in, beta_c != beta_c_in


def _outputs(x: tuple) -> Outputs:
    # the state's own float objects, then theta; tuple.__new__: the named
    # tuple without its interpreted __new__ (a Python frame)
    return tuple.__new__(Outputs, x + (x[ALPHA] + x[GAMMA],))


def update(t: float, dt: float, x: State, u: Inputs,
           p: StepSettings) -> tuple[tuple, Outputs]:
    """doStep(t, dt): the state at ``t + dt`` (:func:`integrate`, the inputs
    held within the actuator limits) and its outputs.  Raises ``ValueError``
    as :func:`integrate`.

    Compiled, ``x``, ``u`` and ``p`` arrive unboxed (their annotations) and
    stay so into :func:`_integrate_held`; the new state is boxed once, and its
    float objects are the outputs' (then theta)."""
    vehicle = p.vehicle
    delta_e, beta_c = _limited(u.delta_e, u.beta_c, vehicle)
    s = _integrate_held(x, delta_e, beta_c, dt, p.max_step, vehicle)
    x1: tuple = s                                                   # boxed once
    return x1, tuple.__new__(Outputs, x1 + (s[3] + s[2],))         # theta = alpha + gamma

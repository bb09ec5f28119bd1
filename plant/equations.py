"""Atmosphere, aerodynamic and thrust coefficients, forces and the
equations of motion: the paper's Section 2, eqs. (1)-(5), and the engine's
second-order throttle dynamics, eq. (21), on scalar floats.

:func:`rates` is the one definition of the equations of motion;
:func:`derivatives` is its array API (numpy imported inside it only).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Final, NamedTuple

from plant.parameters import (CD_0, CD_ALPHA, CD_ALPHA2, CL_ALPHA, CM_0, CM_ALPHA, CMQ_0,
                              CMQ_ALPHA, CMQ_ALPHA2, CT_HIGH_OFFSET, CT_HIGH_SLOPE, CT_LOW_SLOPE,
                              VehicleParameters)
from plant.state import ALPHA, BETA, H, Q, V, State

if TYPE_CHECKING:  # the array API's annotations; numpy is imported only by it (below)
    import numpy as np


# ---------------------------------------------------------------------------
# Atmosphere and coefficients


def air_density(h: float, p: VehicleParameters) -> float:
    """Air density rho(h) [slug/ft^3]: constant (the paper's) or exponential.

    Exponential: rho = rho0 exp(-(h - h_atm) / hs) (``docs/plant.md`` derives
    hs = 24,000 ft).  Scalar (``math.exp``): it is on the hot path.
    """
    if p.atmosphere == "constant":
        return p.rho0
    return p.rho0 * math.exp(-(h - p.h_atm) / p.hs)


def air_density_slope(h: float, p: VehicleParameters) -> float:
    """d rho / d h [slug/ft^4]."""
    if p.atmosphere == "constant":
        return 0.0
    return -air_density(h, p) / p.hs


def lift_coefficient(alpha: float) -> float:
    """C_L(alpha) = 0.6203 alpha (Section 2)."""
    return CL_ALPHA * alpha


def drag_coefficient(alpha: float) -> float:
    """C_D(alpha) = 0.6450 alpha^2 + 0.0043378 alpha + 0.003772 (Section 2)."""
    return (CD_ALPHA2 * alpha + CD_ALPHA) * alpha + CD_0


def thrust_coefficient(beta: float) -> float:
    """C_T(beta): 0.02576 beta if beta <= 1, else 0.0224 + 0.00336 beta (Section 2).

    The two branches meet at beta = 1 (both give 0.02576), so the paper's
    open boundary is closed on the first branch.
    """
    if beta <= 1.0:
        return CT_LOW_SLOPE * beta
    return CT_HIGH_OFFSET + CT_HIGH_SLOPE * beta


def thrust_coefficient_affine(high_branch: bool) -> tuple[float, float]:
    """(offset, slope) of the thrust law's branch: C_T = offset + slope * beta."""
    return (CT_HIGH_OFFSET, CT_HIGH_SLOPE) if high_branch else (0.0, CT_LOW_SLOPE)


def moment_coefficient_alpha(alpha: float, p: VehicleParameters) -> float:
    """C_M(alpha) = cm_alpha2 alpha^2 + 0.036617 alpha + 5.3261e-6 (Section 2)."""
    return (p.cm_alpha2 * alpha + CM_ALPHA) * alpha + CM_0


def pitch_damping_polynomial(alpha: float) -> float:
    """-6.796 alpha^2 + 0.3015 alpha - 0.2289, the factor of C_M(q) (Section 2)."""
    return (CMQ_ALPHA2 * alpha + CMQ_ALPHA) * alpha + CMQ_0


def moment_coefficient(V: float, alpha: float, q: float, delta_e: float,
                       p: VehicleParameters) -> float:
    """C_M(alpha) + C_M(delta_e) + C_M(q) (Section 2).

    C_M(q) = (cbar / 2V) q (-6.796 alpha^2 + 0.3015 alpha - 0.2289),
    C_M(delta_e) = ce (delta_e - alpha).
    """
    return (moment_coefficient_alpha(alpha, p)
            + p.ce * (delta_e - alpha)
            + p.cbar / (2.0 * V) * q * pitch_damping_polynomial(alpha))


# ---------------------------------------------------------------------------
# Forces and the equations of motion

# The forces of :func:`forces` as outputs, in the order of
# :func:`forces_linearization`'s rows.
FORCE_NAMES: Final = ("qbar", "lift", "drag", "thrust", "pitching_moment")


class Forces(NamedTuple):
    """Dynamic pressure [lbf/ft^2], lift, drag, thrust [lbf], pitching moment [lbf ft].

    A named tuple whose fields are the plant FMU's force outputs, in the
    order of :data:`FORCE_NAMES` and :func:`forces_linearization`'s rows.
    """

    qbar: float
    lift: float
    drag: float
    thrust: float
    pitching_moment: float


def forces(x, delta_e, p: VehicleParameters) -> Forces:
    """L, D, T, M_yy of Section 2 at state ``x`` and elevator ``delta_e`` [rad]."""
    v, h, alpha, q, beta = x[V], x[H], x[ALPHA], x[Q], x[BETA]
    qbar = 0.5 * air_density(h, p) * v * v
    qs = qbar * p.S
    return Forces(qbar, qs * lift_coefficient(alpha), qs * drag_coefficient(alpha),
                  qs * thrust_coefficient(beta),
                  qs * p.cbar * moment_coefficient(v, alpha, q, delta_e, p))


def rates(v: float, h: float, gamma: float, alpha: float, q: float, beta: float,
          beta_dot: float, delta_e: float, beta_c: float,
          p: VehicleParameters) -> State:
    """Time derivative of the state, eqs. (1)-(5) and (21), on scalar floats.

    The one definition of the equations of motion: :func:`derivatives` (the
    array API) and the integrator (:func:`rk4_step_scalar`, the FMU's hot
    path) both call it.

    Parameters
    ----------
    v, h, gamma, alpha, q, beta, beta_dot : float
        State [ft/s, ft, rad, rad, rad/s, 1, 1/s].
    delta_e, beta_c : float
        Elevator [rad] and throttle command [1], applied as given (limits are
        the caller's, see :func:`apply_actuator_limits`).
    p : VehicleParameters

    Returns
    -------
    State
        (V_dot, h_dot, gamma_dot, alpha_dot, q_dot, beta_dot, beta_ddot).

    Notes
    -----
    (1) V_dot = (T cos alpha - D) / m - mu sin gamma / r^2
        (the paper prints / (m V): ``p.eq1_as_printed``, docs/plant.md)
    (2) h_dot = V sin gamma
    (3) gamma_dot = (L + T sin alpha) / (m V) - (mu - V^2 r) cos gamma / (V r^2)
    (4) alpha_dot = q - gamma_dot
    (5) q_dot = M_yy / Iyy
    (21) beta_ddot = -2 zeta omega_n beta_dot - omega_n^2 beta + omega_n^2 beta_c
    """
    r = h + p.Re
    qs = 0.5 * air_density(h, p) * v * v * p.S
    thrust = qs * thrust_coefficient(beta)
    sa, ca = math.sin(alpha), math.cos(alpha)
    sg, cg = math.sin(gamma), math.cos(gamma)
    mv = p.m * v
    # eq. (1): force / mass; the paper prints force / (m V) (p.eq1_as_printed)
    v_dot = ((thrust * ca - qs * drag_coefficient(alpha)) / (mv if p.eq1_as_printed else p.m)
             - p.mu * sg / (r * r))
    gamma_dot = ((qs * lift_coefficient(alpha) + thrust * sa) / mv
                 - (p.mu - v * v * r) * cg / (v * r * r))
    q_dot = qs * p.cbar * moment_coefficient(v, alpha, q, delta_e, p) / p.Iyy
    wn = p.omega_n
    beta_ddot = -2.0 * p.zeta * wn * beta_dot - wn * wn * (beta - beta_c)
    return (v_dot, v * sg, gamma_dot, q - gamma_dot, q_dot, beta_dot, beta_ddot)


def derivatives(x, u, p: VehicleParameters) -> np.ndarray:
    """Time derivative of the state, eqs. (1)-(5) and (21), as an array.

    Parameters
    ----------
    x : sequence of 7 floats
        [V ft/s, h ft, gamma rad, alpha rad, q rad/s, beta 1, beta_dot 1/s].
    u : sequence of 2 floats
        [delta_e rad, beta_c 1], applied as given.
    p : VehicleParameters

    Returns
    -------
    ndarray, shape (7,)
        dx/dt in the units of ``x`` per second; the equations are those of
        :func:`rates`.  numpy is imported here, never on the FMUs' path.
    """
    import numpy as np

    v, h, gamma, alpha, q, beta, beta_dot = (float(c) for c in x)
    return np.array(rates(v, h, gamma, alpha, q, beta, beta_dot, float(u[0]), float(u[1]), p))

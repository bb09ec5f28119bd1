"""The analytic linearization of the equations of motion and of the forces
(:func:`linearization`, :func:`forces_linearization`; :func:`jacobian` is
the array API, numpy imported inside it only), and the structural
dependencies of each rate (:data:`RATE_DEPENDENCIES`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Final

from plant.equations import (air_density, air_density_slope, drag_coefficient, lift_coefficient,
                             moment_coefficient, pitch_damping_polynomial, thrust_coefficient)
from plant.parameters import (CD_ALPHA, CD_ALPHA2, CL_ALPHA, CM_ALPHA, CMQ_ALPHA, CMQ_ALPHA2,
                              CT_HIGH_SLOPE, CT_LOW_SLOPE, VehicleParameters)
from plant.state import (ALPHA, BETA, BETA_C, BETA_DOT, DELTA_E, GAMMA, H, Q, V, State,
                         as_state)

if TYPE_CHECKING:  # the array API's annotations; numpy is imported only by it (below)
    import numpy as np


# A 7 x 7 (A) or 7 x 2 (B) matrix as rows of floats.
Rows = tuple[tuple[float, ...], ...]


def _moment_partials(v: float, alpha: float, q: float, delta_e: float,
                     p: VehicleParameters) -> tuple[float, float, float, float]:
    """C_M of eq. (5) and its partial derivatives by V [s/ft], alpha [1/rad]
    and q [s/rad] (the moment rows of :func:`linearization` and
    :func:`forces_linearization`)."""
    cm = moment_coefficient(v, alpha, q, delta_e, p)
    damp = pitch_damping_polynomial(alpha)
    cm_v = -p.cbar / (2.0 * v * v) * q * damp
    cm_a = (2.0 * p.cm_alpha2 * alpha + CM_ALPHA - p.ce
            + p.cbar / (2.0 * v) * q * (2.0 * CMQ_ALPHA2 * alpha + CMQ_ALPHA))
    cm_q = p.cbar / (2.0 * v) * damp
    return cm, cm_v, cm_a, cm_q


def linearization(x: State, delta_e: float, p: VehicleParameters) -> tuple[Rows, Rows]:
    """Analytic linearization of :func:`rates`: A = df/dx, B = df/du, as rows of floats.

    The one definition of the Jacobian: :func:`jacobian` (the array API),
    the trim's Newton step and the outer loop's V'' all use it.

    Parameters
    ----------
    x : State
        (V, h, gamma, alpha, q, beta, beta_dot), see :func:`rates`.
    delta_e : float
        Elevator [rad].
    p : VehicleParameters

    Returns
    -------
    A : tuple of 7 rows of 7 floats
    B : tuple of 7 rows of 2 floats (columns delta_e, beta_c)

    Notes
    -----
    At beta = 1 the thrust law's slope is taken from the lower branch.
    Entries no equation fills are 0.0; row alpha is minus row gamma (so
    -0.0 where row gamma is 0.0) plus 1 at q, eq. (4).
    """
    v, h, gamma, alpha, q, beta, _ = x
    r = h + p.Re
    rho = air_density(h, p)
    drho = air_density_slope(h, p)
    S, m = p.S, p.m
    qs = 0.5 * rho * v * v * S
    qs_v = rho * v * S            # d(qbar S)/dV
    qs_h = 0.5 * drho * v * v * S  # d(qbar S)/dh
    ct = thrust_coefficient(beta)
    ct_b = CT_LOW_SLOPE if beta <= 1.0 else CT_HIGH_SLOPE
    cl, cl_a = lift_coefficient(alpha), CL_ALPHA
    cd, cd_a = drag_coefficient(alpha), 2.0 * CD_ALPHA2 * alpha + CD_ALPHA
    sa, ca = math.sin(alpha), math.cos(alpha)
    sg, cg = math.sin(gamma), math.cos(gamma)
    mu = p.mu

    A = [[0.0] * 7 for _ in range(7)]
    B = [[0.0] * 2 for _ in range(7)]

    # (1) V_dot = qs (ct ca - cd) / den - mu sg / r^2, den = m (or m v as printed)
    fv_num = ct * ca - cd
    den = m * v if p.eq1_as_printed else m
    A[V][V] = (qs_v * fv_num) / den - (qs * fv_num / (m * v * v) if p.eq1_as_printed else 0.0)
    A[V][H] = qs_h * fv_num / den + 2.0 * mu * sg / r**3
    A[V][GAMMA] = -mu * cg / (r * r)
    A[V][ALPHA] = qs * (-ct * sa - cd_a) / den
    A[V][BETA] = qs * ct_b * ca / den

    # (2) h_dot = v sg
    A[H][V] = sg
    A[H][GAMMA] = v * cg

    # (3) gamma_dot = qs (cl + ct sa) / (m v) - mu cg / (v r^2) + v cg / r
    fg_num = cl + ct * sa
    A[GAMMA][V] = (qs_v * fg_num / (m * v) - qs * fg_num / (m * v * v)
                   + mu * cg / (v * v * r * r) + cg / r)
    A[GAMMA][H] = qs_h * fg_num / (m * v) + 2.0 * mu * cg / (v * r**3) - v * cg / (r * r)
    A[GAMMA][GAMMA] = mu * sg / (v * r * r) - v * sg / r
    A[GAMMA][ALPHA] = qs * (cl_a + ct * ca) / (m * v)
    A[GAMMA][BETA] = qs * ct_b * sa / (m * v)

    # (4) alpha_dot = q - gamma_dot
    A[ALPHA] = [-a for a in A[GAMMA]]
    A[ALPHA][Q] += 1.0

    # (5) q_dot = qs cbar cm / Iyy
    cm, cm_v, cm_a, cm_q = _moment_partials(v, alpha, q, delta_e, p)
    k = p.cbar / p.Iyy
    A[Q][V] = k * (qs_v * cm + qs * cm_v)
    A[Q][H] = k * qs_h * cm
    A[Q][ALPHA] = k * qs * cm_a
    A[Q][Q] = k * qs * cm_q
    B[Q][DELTA_E] = k * qs * p.ce

    # (21)
    wn = p.omega_n
    A[BETA][BETA_DOT] = 1.0
    A[BETA_DOT][BETA] = -wn * wn
    A[BETA_DOT][BETA_DOT] = -2.0 * p.zeta * wn
    B[BETA_DOT][BETA_C] = wn * wn
    return tuple(tuple(row) for row in A), tuple(tuple(row) for row in B)


# Which states and inputs each rate of :func:`rates` depends on, structurally
# (for any parameters: the exponential atmosphere and eq1_as_printed
# included): the sparsity of :func:`linearization`'s A and B, row by row
# (V_dot, h_dot, gamma_dot, alpha_dot, q_dot, beta_dot, beta_ddot).  The
# Model Exchange FMU declares these as the dependencies of its derivatives.
RATE_DEPENDENCIES: Final = (
    ("V", "h", "gamma", "alpha", "beta"),                   # (1)
    ("V", "gamma"),                                          # (2)
    ("V", "h", "gamma", "alpha", "beta"),                   # (3)
    ("V", "h", "gamma", "alpha", "q", "beta"),              # (4)
    ("V", "h", "alpha", "q", "delta_e"),                     # (5)
    ("beta_dot",),                                           # (21), beta' = beta_dot
    ("beta", "beta_dot", "beta_c"),                          # (21)
)


def forces_linearization(x: State, delta_e: float, p: VehicleParameters) -> Rows:
    """Analytic linearization of :func:`forces` (Section 2): the rows of
    d(qbar, L, D, T, M_yy) / d(V, h, gamma, alpha, q, beta, beta_dot, delta_e).

    Parameters
    ----------
    x : State
    delta_e : float
        Elevator [rad].
    p : VehicleParameters

    Returns
    -------
    tuple of 5 rows of 8 floats
        Units: those of the force per unit of the state or input.  At
        beta = 1 the thrust law's slope is the lower branch's, as in
        :func:`linearization`.
    """
    v, h, gamma, alpha, q, beta, _ = x
    rho = air_density(h, p)
    drho = air_density_slope(h, p)
    qbar = 0.5 * rho * v * v
    qbar_v = rho * v
    qbar_h = 0.5 * drho * v * v
    S = p.S
    qs, qs_v, qs_h = qbar * S, qbar_v * S, qbar_h * S
    cl = lift_coefficient(alpha)
    cd, cd_a = drag_coefficient(alpha), 2.0 * CD_ALPHA2 * alpha + CD_ALPHA
    ct = thrust_coefficient(beta)
    ct_b = CT_LOW_SLOPE if beta <= 1.0 else CT_HIGH_SLOPE
    cm, cm_v, cm_a, cm_q = _moment_partials(v, alpha, q, delta_e, p)
    c = p.cbar
    return (
        (qbar_v, qbar_h, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (qs_v * cl, qs_h * cl, 0.0, qs * CL_ALPHA, 0.0, 0.0, 0.0, 0.0),
        (qs_v * cd, qs_h * cd, 0.0, qs * cd_a, 0.0, 0.0, 0.0, 0.0),
        (qs_v * ct, qs_h * ct, 0.0, 0.0, 0.0, qs * ct_b, 0.0, 0.0),
        (c * (qs_v * cm + qs * cm_v), c * qs_h * cm, 0.0, c * qs * cm_a, c * qs * cm_q,
         0.0, 0.0, c * qs * p.ce),
    )


def jacobian(x, u, p: VehicleParameters) -> tuple[np.ndarray, np.ndarray]:
    """:func:`linearization` as arrays: A = df/dx, B = df/du.

    Parameters
    ----------
    x : sequence of 7 floats
        State (see :func:`derivatives`).
    u : sequence of 2 floats
        [delta_e rad, beta_c 1].
    p : VehicleParameters

    Returns
    -------
    A : ndarray, shape (7, 7)
    B : ndarray, shape (7, 2)
        numpy is imported here, never on the FMUs' path.
    """
    import numpy as np

    A, B = linearization(as_state(x), float(u[0]), p)
    return np.array(A), np.array(B)

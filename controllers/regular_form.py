"""Regular form of the fast dynamics, eqs. (9)-(12).

The fast subsystem (gamma, theta = alpha + gamma, q) is written in the
tracking-error coordinates of eq. (10),

    e1 = gamma - gamma_d,
    e2 = gamma_dot - gamma_d_dot,
    e3 = gamma_ddot - gamma_d_ddot,

where the derivatives of gamma come from the nominal model: eq. (3) without
the thrust term T sin(alpha) (as the paper does in (9)), with the slow states
V and h frozen (the time-scale assumption of Section 3).  Note that the
gravity term of the paper's f1 in (9), ``(mu - V^2 r cos gamma) / (V r^2)``,
misprints eq. (3), ``(mu - V^2 r) cos gamma / (V r^2)``; eq. (3) is used.

With frozen V, h the nominal flight-path dynamics are (``docs/inner-loop-study.md``)

    gamma_dot   = F1 = K_L alpha - G cos(gamma),
    gamma_ddot  = K_L q + F1 P,                     P = G sin(gamma) - K_L,
    gamma'''    = K_L q_dot + gamma_ddot P + G cos(gamma) F1^2,
    q_dot       = K_M [C_M(alpha) - ce alpha + (cbar / 2V) q C_Mq(alpha)] + K_M ce delta_e,

with K_L = qbar S C_L_alpha / (m V) (= d gamma_dot / d alpha, as C_L is
linear in alpha), G = (mu - V^2 r) / (V r^2) and K_M = qbar S cbar / Iyy.
So the map phi1 of eq. (11) from (gamma, alpha, q) to e has a closed-form
inverse (alpha from e2, then q from e3), and eq. (12) is

    e3_dot = a(e) + b u,   a(e) = gamma'''|_(delta_e = 0) - gamma_d''',
                           b = K_L K_M ce  (independent of e).

``gamma_d'''`` is not an input of the inner loop; the caller passes it
(``gamma_d_dddot``; the inner loop neglects it by default,
``docs/inner-loop-study.md``).

Everything is scalar ``math`` (this runs 27 times per controller step).
"""

from __future__ import annotations

import math

from plant import model
from plant.model import CL_ALPHA, CM_ALPHA, CMQ_ALPHA, CMQ_ALPHA2, VehicleParameters


class FastModel:
    """Constants of the nominal fast dynamics at frozen slow states (V, h).

    A plain class with its ``__init__`` written out: mypyc compiles it to a
    native class built in C (a dataclass's or a named tuple's constructor is
    interpreted Python; ``docs/compiled-runtime.md``), and it is built once
    per inner-loop evaluation.

    Attributes
    ----------
    V : float
        Airspeed [ft/s].
    h : float
        Altitude [ft].
    k_lift : float
        K_L = qbar S C_L_alpha / (m V) = d gamma_dot / d alpha [1/s].
    gravity : float
        G = (mu - V^2 r) / (V r^2) [rad/s], r = h + Re: gamma_dot's
        gravity-minus-centrifugal term is -G cos(gamma) (eq. (3)).
    k_moment : float
        K_M = qbar S cbar / Iyy [1/s^2]: q_dot = K_M C_M.
    k_damping : float
        cbar / (2 V) [s], the factor of C_M(q).
    b : float
        b of eq. (12), K_L K_M ce [1/s^3]: d e3_dot / d delta_e.
    params : VehicleParameters
        The vehicle parameters (ce, cm_alpha2 are read from here).
    """

    def __init__(self, V: float, h: float, k_lift: float, gravity: float, k_moment: float,
                 k_damping: float, b: float, params: VehicleParameters) -> None:
        self.V = V
        self.h = h
        self.k_lift = k_lift
        self.gravity = gravity
        self.k_moment = k_moment
        self.k_damping = k_damping
        self.b = b
        self.params = params


def fast_model(V: float, h: float, p: VehicleParameters) -> FastModel:
    """Freeze the slow states: the constants of the nominal fast dynamics (9).

    Parameters
    ----------
    V : float
        Airspeed [ft/s], > 0.
    h : float
        Altitude [ft].
    p : VehicleParameters

    Returns
    -------
    FastModel
    """
    r = h + p.Re
    qs = 0.5 * float(model.air_density(h, p)) * V * V * p.S
    k_lift = qs * CL_ALPHA / (p.m * V)
    k_moment = qs * p.cbar / p.Iyy
    return FastModel(V, h, k_lift, (p.mu - V * V * r) / (V * r * r), k_moment,
                     p.cbar / (2.0 * V), k_lift * k_moment * p.ce, p)


def flight_path_derivatives(fm: FastModel, gamma: float, alpha: float, q: float) -> tuple[float, float]:
    """Nominal gamma_dot and gamma_ddot (eq. (3) without thrust, eq. (4)).

    Returns
    -------
    (gamma_dot [rad/s], gamma_ddot [rad/s^2])
    """
    g = fm.gravity
    f1 = fm.k_lift * alpha - g * math.cos(gamma)
    return f1, fm.k_lift * q + f1 * (g * math.sin(gamma) - fm.k_lift)


def errors(fm: FastModel, gamma: float, alpha: float, q: float, y_fd: tuple[float, float, float]
           ) -> tuple[float, float, float]:
    """phi1 of eq. (11): tracking errors e = (e1, e2, e3) from the states.

    Parameters
    ----------
    fm : FastModel
    gamma, alpha : float
        Flight-path angle and angle of attack [rad].
    q : float
        Pitch rate [rad/s].
    y_fd : sequence of 3 floats
        (gamma_d [rad], gamma_d_dot [rad/s], gamma_d_ddot [rad/s^2]), eq. (10).

    Returns
    -------
    (e1 [rad], e2 [rad/s], e3 [rad/s^2])
    """
    gamma_dot, gamma_ddot = flight_path_derivatives(fm, gamma, alpha, q)
    return gamma - y_fd[0], gamma_dot - y_fd[1], gamma_ddot - y_fd[2]


def states(fm: FastModel, e, y_fd) -> tuple[float, float, float]:
    """phi1^-1 of eq. (11): (gamma, alpha, q) from the errors, in closed form.

    alpha follows from e2 because C_L is linear in alpha; q from e3 because
    gamma_ddot is linear in q (K_L > 0 is required: it is qbar S C_L_alpha / (m V)).

    Returns
    -------
    (gamma [rad], alpha [rad], q [rad/s])
    """
    gamma = e[0] + y_fd[0]
    f1 = e[1] + y_fd[1]
    kl, g = fm.k_lift, fm.gravity
    alpha = (f1 + g * math.cos(gamma)) / kl
    q = (e[2] + y_fd[2] - f1 * (g * math.sin(gamma) - kl)) / kl
    return gamma, alpha, q


def drift(fm: FastModel, e: tuple[float, float, float], y_fd: tuple[float, float, float],
          gamma_d_dddot: float = 0.0) -> float:
    """a(e) of eq. (12) [rad/s^3]: e3_dot at zero elevator.

    Parameters
    ----------
    fm : FastModel
    e : sequence of 3 floats
        (e1 [rad], e2 [rad/s], e3 [rad/s^2]).
    y_fd : sequence of 3 floats
        (gamma_d, gamma_d_dot, gamma_d_ddot).
    gamma_d_dddot : float
        gamma_d''' [rad/s^3] (0 when neglected).
    """
    return drift_and_gradient(fm, e, y_fd, gamma_d_dddot)[0]


def drift_and_gradient(fm: FastModel, e: tuple[float, float, float],
                       y_fd: tuple[float, float, float],
                       gamma_d_dddot: float = 0.0) -> tuple[float, float, float, float]:
    """a(e) of eq. (12) and its gradient da/de, in closed form.

    The linearization of (12) at an operating point e_i (eq. (13)) is
    ``e_dot = A_i e + B_i u + d_i`` with ``A_i = [[0,1,0],[0,0,1], grad a(e_i)]``,
    ``B_i = [0, 0, b]`` and ``d_i = [0, 0, a(e_i) - grad a(e_i) . e_i]``.
    It is :func:`weighted_drift_and_gradient` at the one point e with weight
    1 (exact: 0 + 1 x is x).

    Returns
    -------
    (a [rad/s^3], da/de1 [1/s^3], da/de2 [1/s^2], da/de3 [1/s])
    """
    a, g1, g2, g3, _ = weighted_drift_and_gradient(fm, (e[0],), (1.0,), (e[1],), (1.0,), e[2],
                                                   y_fd, gamma_d_dddot)
    return a, g1, g2, g3


def weighted_drift_and_gradient(fm: FastModel, e1_points: tuple[float, ...],
                                e1_weights: tuple[float, ...], e2_points: tuple[float, ...],
                                e2_weights: tuple[float, ...], e3: float,
                                y_fd: tuple[float, float, float],
                                gamma_d_dddot: float = 0.0
                                ) -> tuple[float, float, float, float, float]:
    """Weighted sums of a(e), grad a(e) and d3 = a - grad a . e over a grid of points.

    The one definition of a(e) of eq. (12) and of its gradient (the chain
    rule through phi1^-1, eq. (11)), evaluated at the points
    e = (e1_points[j], e2_points[k], e3) with weights
    e1_weights[j] * e2_weights[k]: the 9 local models that a T-S model
    (13)-(14) blends at one e3 level (:func:`controllers.ts_fuzzy.ts_model`),
    or one point (:func:`drift_and_gradient`).  What depends on e1 alone
    (gamma, its sine and cosine) is computed once per e1 point; every other
    value is the expression of one point, the same operations in the same
    order, so the sums equal those of a loop over single points bit for bit,
    without a loop's calls and tuples.  Summation order: e1 fastest.

    Parameters
    ----------
    fm : FastModel
    e1_points, e1_weights : tuples of floats
        e1 values [rad] and their weights.
    e2_points, e2_weights : tuples of floats
        e2 values [rad/s] and their weights.
    e3 : float
        e3 [rad/s^2], the same at every point.
    y_fd : (gamma_d [rad], gamma_d_dot [rad/s], gamma_d_ddot [rad/s^2])
    gamma_d_dddot : float
        gamma_d''' [rad/s^3] (0 when neglected).

    Returns
    -------
    (sum w a [rad/s^3], sum w da/de1 [1/s^3], sum w da/de2 [1/s^2],
    sum w da/de3 [1/s], sum w d3 [rad/s^3])
    """
    p = fm.params
    kl, g, km, kd = fm.k_lift, fm.gravity, fm.k_moment, fm.k_damping
    ce, two_cm2, two_cmq2 = p.ce, 2.0 * p.cm_alpha2, 2.0 * CMQ_ALPHA2
    cm_alpha_1, cmq_alpha_1 = CM_ALPHA, CMQ_ALPHA      # module constants as locals
    klkm = kl * km
    gamma_ddot = e3 + y_fd[2]
    # per e1 point: gamma = e1 + gamma_d and what depends on it alone
    rows: list[tuple[float, float, float, float, float, float, float, float, float]] = []
    for e1 in e1_points:
        gamma = e1 + y_fd[0]
        sg, cg = math.sin(gamma), math.cos(gamma)
        gsg, gcg = g * sg, g * cg
        pp = gsg - kl                                   # P = G sin(gamma) - K_L
        rows.append((e1, cg, gsg, gcg, pp,
                     -g * sg / kl,                      # d alpha / d e1
                     gamma_ddot * pp, gamma_ddot * g * cg, 2.0 * g * cg))
    s_a = s1 = s2 = s3 = sd = 0.0
    for e2, wk in zip(e2_points, e2_weights):
        f1 = e2 + y_fd[1]                               # gamma_dot
        minus_f1_g = -f1 * g
        for (e1, cg, gsg, gcg, pp, dalpha_de1, gdd_pp, gdd_gcg, two_gcg), wj in zip(rows,
                                                                                     e1_weights):
            alpha = (f1 + gcg) / kl                     # phi1^-1, alpha from e2
            q = (gamma_ddot - f1 * pp) / kl             # phi1^-1, q from e3
            # q_dot at zero elevator: K_M [C_M(alpha) - ce alpha + (cbar/2V) q C_Mq(alpha)]
            # (the coefficient polynomials also take arrays, so they are not
            # annotated; these two annotations keep the rest unboxed under mypyc)
            damping: float = kd * model.pitch_damping_polynomial(alpha)
            cm: float = model.moment_coefficient_alpha(alpha, p) - ce * alpha + damping * q
            a = klkm * cm + gdd_pp + gcg * f1 * f1 - gamma_d_dddot
            # the chain rule through phi1^-1
            cm_alpha = (two_cm2 * alpha + cm_alpha_1 - ce
                        + kd * q * (two_cmq2 * alpha + cmq_alpha_1))
            dq_de1 = minus_f1_g * cg / kl
            da_de1 = klkm * (cm_alpha * dalpha_de1 + damping * dq_de1) + gdd_gcg - gsg * f1 * f1
            da_de2 = km * (cm_alpha - damping * pp) + two_gcg * f1
            da_de3 = km * damping + pp
            w = wj * wk
            s_a += w * a
            s1 += w * da_de1
            s2 += w * da_de2
            s3 += w * da_de3
            sd += w * (a - da_de1 * e1 - da_de2 * e2 - da_de3 * e3)
    return s_a, s1, s2, s3, sd


def control_gain(fm: FastModel) -> float:
    """b of eq. (12) [1/s^3]: d e3_dot / d delta_e = K_L K_M ce, the same at every e."""
    return fm.b

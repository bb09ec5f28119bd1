"""T-S fuzzy model of the fast dynamics, eqs. (13)-(14) and Section 4.

27 rules, one per operating point e_i in {-g1, 0, g1} x {-g2, 0, g2} x
{-g3, 0, g3} (the paper: g1 = g2 = g3 = 0.01).  Rule i is the linearization
of the regular form (12) at e_i (:func:`controllers.regular_form.drift_and_gradient`),

    e_dot = A_i e + B_i u + d_i,
    A_i = [[0, 1, 0], [0, 0, 1], grad a(e_i)],  B_i = [0, 0, b],
    d_i = [0, 0, a(e_i) - grad a(e_i) . e_i],

rebuilt whenever y_fd or the slow states change (every controller step).
The premise variables are z = e; each variable has the three fuzzy sets of
Section 4 (set 1 "negative", set 2 "zero", set 3 "positive"):

    mu_F1(z) = 1 / (1 + exp( zeta_bar (z + v_bar))),
    mu_F2(z) = exp(-(z / v)^2),
    mu_F3(z) = 1 / (1 + exp(-zeta_bar (z - v_bar))).

Product inference with normalization, eq. (14): the normalized weight of rule
(l1, l2, l3) is the product of the per-variable grades each divided by its
variable's sum (the sum over 27 products factorizes), so the weights sum to
one for every e, inside or outside the box.

Rule order: index i = l1 + 3 l2 + 9 l3 with l = 0, 1, 2 for the levels
-g, 0, +g (e1 varies fastest, as in the paper's listing).

Everything is scalar ``math``: this runs every inner-loop step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from controllers.regular_form import FastModel, drift_and_gradient, weighted_drift_and_gradient

LEVELS = (-1.0, 0.0, 1.0)

# math.exp overflows above ~709.78; 1 / (1 + exp(x)) is 0.0 in double there anyway.
_EXP_LIMIT: Final = 700.0


@dataclass(frozen=True)
class Membership:
    """Parameters of one premise variable's three fuzzy sets (Section 4).

    Attributes
    ----------
    grid : float
        Operating points of the variable's rules: -grid, 0, +grid
        (the paper: 0.01, in the variable's unit).
    v_bar : float
        Centre offset of the two sigmoids (paper's v_bar_j), in the
        variable's unit: the outer sets cross 1/2 at z = -v_bar and z = +v_bar.
    zeta_bar : float
        Slope of the sigmoids (paper's zeta_bar_j), per unit of the variable.
    v : float
        Width of the Gaussian (paper's v_j), in the variable's unit.
    """

    grid: float
    v_bar: float
    zeta_bar: float
    v: float

    @classmethod
    def even(cls, grid: float, sharpness: float = 2.0) -> "Membership":
        """The even partition we ship (``docs/inner-loop-study.md``).

        The sets cross at the midpoints +-grid/2 between operating points,
        where each equals 1/2 before normalization, so each rule dominates
        the points nearer its operating point than any other:
        v_bar = grid/2, v = (grid/2)/sqrt(ln 2).  The sigmoid slope is
        ``sharpness`` times the Gaussian's at the crossing,
        zeta_bar = sharpness 8 ln 2 / grid.  The default ``sharpness`` = 2
        (measured: it removes most of the T-S model's bias at e = 0; the
        study's table): for grid = 0.01, v_bar = 0.005, v = 0.0060056,
        zeta_bar = 1109.04.
        """
        return cls(grid=grid, v_bar=0.5 * grid, zeta_bar=sharpness * 8.0 * math.log(2.0) / grid,
                   v=0.5 * grid / math.sqrt(math.log(2.0)))

    def check(self, name: str) -> None:
        """Raise ValueError naming the first parameter that is not positive and finite."""
        for field in ("grid", "v_bar", "zeta_bar", "v"):
            value = getattr(self, field)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"membership {name}.{field} = {value!r} must be positive and finite")


def sigmoid(x: float) -> float:
    """1 / (1 + exp(x)), without overflow for large x."""
    if x > _EXP_LIMIT:
        return 0.0
    return 1.0 / (1.0 + math.exp(x))


def grades(z: float, m: Membership) -> tuple[float, float, float]:
    """Membership grades (mu_F1, mu_F2, mu_F3)(z) of Section 4, before normalization."""
    x = z / m.v
    # exp(-x^2) is 0.0 in double beyond |x| ~ 27.3; the guard keeps x^2 from overflowing.
    return (sigmoid(m.zeta_bar * (z + m.v_bar)),
            math.exp(-x * x) if -40.0 < x < 40.0 else 0.0,
            sigmoid(-m.zeta_bar * (z - m.v_bar)))


def normalized_grades(z: float, m: Membership, name: str = "z") -> tuple[float, float, float]:
    """Grades of one variable divided by their sum (the factor of eq. (14)'s normalization).

    Raises
    ------
    ValueError
        If no set covers z (all grades underflow to 0), which only
        degenerate membership parameters allow.
    """
    g1, g2, g3 = grades(z, m)
    total = g1 + g2 + g3
    if not total > 0.0:
        raise ValueError(f"no fuzzy set of {name} covers {name} = {z!r} "
                         f"(membership parameters {m})")
    return g1 / total, g2 / total, g3 / total


def rule_weights(e, memberships, names=("e1", "e2", "e3")) -> list[float]:
    """Normalized weights mu_i(z) of the 27 rules, eq. (14), z = e.

    Parameters
    ----------
    e : sequence of 3 floats
    memberships : sequence of 3 Membership

    Returns
    -------
    list of 27 floats, non-negative, summing to one (to rounding).
    """
    w1 = normalized_grades(e[0], memberships[0], names[0])
    w2 = normalized_grades(e[1], memberships[1], names[1])
    w3 = normalized_grades(e[2], memberships[2], names[2])
    return [a * b * c for c in w3 for b in w2 for a in w1]


def levels(grid: float) -> tuple[float, float, float]:
    """The rule levels of one variable: -grid, 0, +grid (:data:`LEVELS` times ``grid``)."""
    low, zero, high = LEVELS
    return low * grid, zero * grid, high * grid


def operating_points(memberships) -> list[tuple[float, float, float]]:
    """The 27 operating points e_i (rule order of this module)."""
    g1, g2, g3 = (m.grid for m in memberships)
    return [(l1 * g1, l2 * g2, l3 * g3) for l3 in LEVELS for l2 in LEVELS for l1 in LEVELS]


@dataclass(frozen=True)
class LocalModel:
    """Third row of rule i's local model (rows 1-2 are e1_dot = e2, e2_dot = e3).

    e3_dot = grad . e + b u + d3, with grad = (grad a)(e_i), d3 = a(e_i) - grad . e_i.
    """

    point: tuple[float, float, float]
    grad: tuple[float, float, float]
    d3: float


def local_model(fm: FastModel, point, y_fd, gamma_d_dddot: float = 0.0):
    """Linearization of (12) at ``point``: (da/de1, da/de2, da/de3, d3) of rule (13).

    d3 = a(e_i) - grad a(e_i) . e_i, so that the rule reads
    e3_dot = grad . e + b u + d3.
    """
    a, g1, g2, g3 = drift_and_gradient(fm, point, y_fd, gamma_d_dddot)
    return g1, g2, g3, a - g1 * point[0] - g2 * point[1] - g3 * point[2]


def local_models(fm: FastModel, y_fd, memberships, gamma_d_dddot: float = 0.0) -> list[LocalModel]:
    """The 27 rules of eq. (13): linearizations of (12) at the operating points."""
    rules = []
    for point in operating_points(memberships):
        g1, g2, g3, d3 = local_model(fm, point, y_fd, gamma_d_dddot)
        rules.append(LocalModel(point, (g1, g2, g3), d3))
    return rules


class BlendedModel:
    """The T-S model (14) at one instant: e_dot = A e + B u + d.

    A = [[0, 1, 0], [0, 0, 1], grad], B = [0, 0, b], d = [0, 0, d3].
    Built once per inner-loop evaluation: a plain class, which mypyc
    compiles to a native class built in C (:class:`controllers.regular_form.FastModel`).
    """

    def __init__(self, grad: tuple[float, float, float], d3: float, b: float) -> None:
        self.grad = grad
        self.d3 = d3
        self.b = b

    def drift(self, e: tuple[float, float, float]) -> float:
        """The T-S model's a(e): the third row of A e + d [rad/s^3]."""
        g = self.grad
        return g[0] * e[0] + g[1] * e[1] + g[2] * e[2] + self.d3


def blend(weights, rules, b: float) -> BlendedModel:
    """A(t), B(t), d(t) of eq. (14): the weighted sums of the 27 rules' matrices.

    The reference implementation, rule by rule; :func:`ts_model` computes the
    same sums faster.
    """
    s1 = s2 = s3 = sd = 0.0
    for w, r in zip(weights, rules):
        g = r.grad
        s1 += w * g[0]
        s2 += w * g[1]
        s3 += w * g[2]
        sd += w * r.d3
    return BlendedModel((s1, s2, s3), sd, b)


def ts_model(fm: FastModel, e: tuple[float, float, float], y_fd: tuple[float, float, float],
             memberships: tuple[Membership, Membership, Membership],
             gamma_d_dddot: float = 0.0) -> BlendedModel:
    """The T-S fuzzy model (14) at errors e: the 27 rules, rebuilt and blended.

    Equal to ``blend(rule_weights(e, ...), local_models(...), b)`` (tested),
    in a third of the work: a(e) is affine in e3 (q enters C_M and
    gamma_ddot linearly, and q is affine in e3), so every entry of a rule's
    (grad a(e_i), d_i) is affine in the rule's e3 level; the weights
    factorize, mu_i = w1[l1] w2[l2] w3[l3] with sum(w3) = 1, so the sum over
    the three e3 levels equals the local model built at the weighted mean
    level sum(w3[l] e3_l).  That leaves 9 local models instead of 27, all
    summed in one call of
    :func:`controllers.regular_form.weighted_drift_and_gradient` (the same
    operations in the same order as 9 calls of :func:`local_model`, without
    their calls and tuples).
    """
    m1, m2, m3 = memberships
    w1 = normalized_grades(e[0], m1, "e1")
    w2 = normalized_grades(e[1], m2, "e2")
    w3 = normalized_grades(e[2], m3, "e3")
    e3_mean = (w3[2] - w3[0]) * m3.grid
    _, s1, s2, s3, sd = weighted_drift_and_gradient(
        fm, levels(m1.grid), w1, levels(m2.grid), w2, e3_mean, y_fd, gamma_d_dddot)
    return BlendedModel((s1, s2, s3), sd, fm.b)

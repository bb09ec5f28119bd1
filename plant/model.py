"""Longitudinal dynamics of the generic hypersonic vehicle (NASA Langley).

Pure functions of the paper's Section 2, eqs. (1)-(5), and of the engine's
second-order throttle dynamics, eq. (21).  Units are those of the paper:
feet, seconds, radians, slugs.

State vector ``x`` (index constants below)::

    x = [V, h, gamma, alpha, q, beta, beta_dot]
         ft/s ft rad  rad  rad/s  1   1/s

Input vector ``u``::

    u = [delta_e, beta_c]
         rad      1

The aerodynamic and thrust coefficients are exactly those printed in the paper
(angles in radians).  The sign of the ``alpha**2`` term of ``C_M(alpha)`` is a
parameter, ``cm_alpha2``: the paper prints ``+0.035``; Wang and Stengel (2000)
and most later papers use ``-0.035``.  Eq. (1) as printed divides
``T cos alpha - D`` by ``m V``, which is not an acceleration; the default is
the dimensionally consistent ``/ m`` and ``eq1_as_printed`` keeps the printed
form reachable.  See ``docs/plant.md``.

Everything here is scalar Python arithmetic on floats (``math``), because the
FMU calls it thousands of times per simulated second, and because what runs
inside an FMU imports only the standard library and what the FMU carries: the
trim's linear solve is :func:`solve_3x3`, not ``numpy.linalg``.  numpy is
imported only inside the array API that tests, docs and the master use
(:func:`derivatives`, :func:`jacobian`, :func:`rk4_step`), which wraps the
scalar functions (one definition of each equation).  The hot path is
annotated precisely (``float``, the 7-float :data:`State` tuple, ``Final``
constants): mypyc compiles this module for the FMUs (``tooling/compiled.py``,
``docs/compiled-runtime.md``) into C on unboxed doubles, with the same
operations in the same order, so the results are bit-identical.  Compiled,
a function annotated ``float`` accepts ``int`` and ``float`` (NumPy's
``float64`` too), not arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Final, NamedTuple

if TYPE_CHECKING:  # the array API's annotations; numpy is imported only by it (below)
    import numpy as np

# Indices into the state vector.
V, H, GAMMA, ALPHA, Q, BETA, BETA_DOT = range(7)
# The state as the integrator carries it: (V, h, gamma, alpha, q, beta,
# beta_dot), a fixed-length tuple of floats (compiled: a C struct of doubles).
State = tuple[float, float, float, float, float, float, float]
STATE_NAMES = ("V", "h", "gamma", "alpha", "q", "beta", "beta_dot")
STATE_UNITS = ("ft/s", "ft", "rad", "rad", "rad/s", "1", "1/s")
# Indices into the input vector.
DELTA_E, BETA_C = range(2)
INPUT_NAMES = ("delta_e", "beta_c")
INPUT_UNITS = ("rad", "1")

ATMOSPHERES = ("constant", "exponential")

# Coefficient fits as printed in Section 2 (angles in rad).
# Final: compiled, each is a C constant rather than a module-dict lookup.
CL_ALPHA: Final = 0.6203
CD_ALPHA2: Final = 0.6450
CD_ALPHA: Final = 0.0043378
CD_0: Final = 0.003772
CT_LOW_SLOPE: Final = 0.02576             # C_T = 0.02576 beta,            beta <= 1
CT_HIGH_OFFSET: Final = 0.0224            # C_T = 0.0224 + 0.00336 beta,   beta > 1
CT_HIGH_SLOPE: Final = 0.00336
CM_ALPHA2_PAPER: Final = 0.035            # as printed; the literature uses -0.035
CM_ALPHA2_LITERATURE: Final = -0.035
CM_ALPHA: Final = 0.036617
CM_0: Final = 5.3261e-6
CMQ_ALPHA2: Final = -6.796
CMQ_ALPHA: Final = 0.3015
CMQ_0: Final = -0.2289


@dataclass(frozen=True)
class Parameter:
    """Metadata of one vehicle parameter: unit, physical range, description, source.

    The range is what the model accepts (a value outside it is refused with
    a message naming it), chosen wide: it rejects the impossible (m <= 0,
    negative density), not the unusual.
    """

    unit: str
    minimum: float
    maximum: float
    description: str
    source: str = ""


# FMI 2.0's min is inclusive: a parameter that must be strictly positive
# declares the smallest positive double as its minimum, so the declared range
# is exactly what the model accepts (and a scenario checker refuses 0).
POSITIVE = math.ulp(0.0)

# The cruise point of the paper's Section 4 (Mach 15 at 110,000 ft): the
# initial condition, the trim point and the command levels every default
# starts from (plant, controllers' start values, command generator, docs).
CRUISE_V = 15060.0     # ft/s
CRUISE_H = 110000.0    # ft

# Where the default values come from (docs/plant.md has the discussion).
_REF5 = "not printed in the paper (Sec. 4 cites its ref. [5]); value of issue 2"
_PAPER = "paper Sec. 2"
_OURS = "our choice, docs/plant.md"


# One definition of every parameter's unit, range and meaning, used by the
# dataclass validation, the FMU's variable registration and the docs.
PARAMETER_INFO: dict[str, Parameter] = {
    "m": Parameter("slug", 1.0, 1e6, "vehicle mass", _REF5),
    "Iyy": Parameter("slug.ft2", 1.0, 1e10, "pitch moment of inertia", _REF5),
    "S": Parameter("ft2", 1e-3, 1e5, "reference area", _REF5),
    "cbar": Parameter("ft", 1e-3, 1e4, "mean aerodynamic chord", _REF5),
    "ce": Parameter("1/rad", -1.0, 1.0, "elevator effectiveness, C_M(delta_e) = ce (delta_e - alpha)", _REF5),
    "mu": Parameter("ft3/s2", 1e15, 1e17, "gravitational constant of the Earth", _REF5),
    "Re": Parameter("ft", 1e6, 1e8, "radius of the Earth, r = h + Re", _REF5),
    "rho0": Parameter("slug/ft3", 1e-9, 1e-2, "air density (constant atmosphere), or density at h_atm (exponential)",
                      "the 110,000 ft value; " + _REF5),
    "h_atm": Parameter("ft", 0.0, 3e5, "reference altitude of the exponential atmosphere",
                       "the cruise altitude, " + _OURS),
    "hs": Parameter("ft", 1e3, 1e5, "scale height of the exponential atmosphere",
                    "fit to sea level and 110,000 ft, " + _OURS),
    "cm_alpha2": Parameter("1/rad2", -1.0, 1.0, "alpha^2 coefficient of C_M(alpha); paper +0.035, literature -0.035",
                           _PAPER + " (as printed)"),
    "zeta": Parameter("1", 1e-3, 10.0, "engine damping ratio, eq. (21)", _REF5),
    "omega_n": Parameter("rad/s", 1e-2, 1e3, "engine natural frequency, eq. (21)", _REF5),
    "delta_e_min": Parameter("rad", -math.pi / 2, 0.0, "lower elevator deflection limit", _OURS),
    "delta_e_max": Parameter("rad", 0.0, math.pi / 2, "upper elevator deflection limit", _OURS),
    "beta_c_min": Parameter("1", 0.0, 10.0, "lower throttle command limit", _OURS),
    "beta_c_max": Parameter("1", 0.0, 10.0, "upper throttle command limit", _OURS),
}


@dataclass(frozen=True)
class VehicleParameters:
    """Parameters of the vehicle, its atmosphere, engine and actuator limits.

    Defaults are the paper's (Section 2 and Section 4, after [5] and [19]).
    The actuator limits are not in the paper: elevator +-20 deg and throttle
    command [0, 2] are our choice, documented in ``docs/plant.md``.

    Attributes
    ----------
    m : float
        Mass [slug].
    Iyy : float
        Pitch moment of inertia [slug ft^2].
    S : float
        Reference area [ft^2].
    cbar : float
        Mean aerodynamic chord [ft].
    ce : float
        Elevator effectiveness [1/rad].
    mu : float
        Gravitational constant [ft^3/s^2].
    Re : float
        Earth radius [ft]; r = h + Re.
    rho0 : float
        Air density [slug/ft^3]: the constant atmosphere's value (that of
        110,000 ft), or the density at ``h_atm`` of the exponential one.
    atmosphere : str
        ``"constant"`` (the paper's) or ``"exponential"``:
        rho = rho0 exp(-(h - h_atm)/hs).
    h_atm, hs : float
        Reference altitude and scale height of the exponential atmosphere [ft].
        hs = 24,000 ft matches the sea-level density 0.002377 slug/ft^3 to
        rho0 at 110,000 ft.
    cm_alpha2 : float
        alpha^2 coefficient of C_M(alpha) [1/rad^2]; the paper prints +0.035.
    eq1_as_printed : bool
        False (default): eq. (1) with (T cos alpha - D) / m, the dimensionally
        consistent form of the literature.  True: as the paper prints it,
        (T cos alpha - D) / (m V), whose units are 1/s, not ft/s^2; kept
        reachable for comparison (docs/plant.md).
    zeta, omega_n : float
        Engine damping ratio [1] and natural frequency [rad/s], eq. (21).
    delta_e_min, delta_e_max : float
        Elevator deflection limits [rad].
    beta_c_min, beta_c_max : float
        Throttle command limits [1].
    """

    m: float = 9375.0
    Iyy: float = 7.0e6
    S: float = 3603.0
    cbar: float = 80.0
    ce: float = 0.0292
    mu: float = 1.39e16
    Re: float = 20_903_500.0
    rho0: float = 0.24325e-4
    atmosphere: str = "constant"
    h_atm: float = CRUISE_H
    hs: float = 24_000.0
    cm_alpha2: float = CM_ALPHA2_PAPER
    eq1_as_printed: bool = False
    zeta: float = 0.7
    omega_n: float = 20.0
    delta_e_min: float = -math.radians(20.0)
    delta_e_max: float = math.radians(20.0)
    beta_c_min: float = 0.0
    beta_c_max: float = 2.0

    def __post_init__(self):
        check_parameters(self)

    def replace(self, **changes) -> "VehicleParameters":
        """Return a copy with ``changes`` applied (validated)."""
        return replace(self, **changes)


def check_parameters(p: VehicleParameters) -> None:
    """Raise ``ValueError`` naming the first parameter outside its physical range."""
    if p.atmosphere not in ATMOSPHERES:
        raise ValueError(f"atmosphere = {p.atmosphere!r}: expected one of {ATMOSPHERES}")
    if not isinstance(p.eq1_as_printed, bool):
        raise ValueError(f"eq1_as_printed = {p.eq1_as_printed!r}: expected True or False")
    for f in fields(p):
        if f.name not in PARAMETER_INFO:
            continue
        value = getattr(p, f.name)
        info = PARAMETER_INFO[f.name]
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{f.name} = {value!r}: must be a finite number [{info.unit}]")
        if not info.minimum <= value <= info.maximum:
            raise ValueError(
                f"{f.name} = {value!r} [{info.unit}] is outside its physical range "
                f"[{info.minimum:g}, {info.maximum:g}] ({info.description})"
            )
    if p.delta_e_min >= p.delta_e_max:
        raise ValueError(f"delta_e_min = {p.delta_e_min!r} must be below delta_e_max = {p.delta_e_max!r}")
    if p.beta_c_min >= p.beta_c_max:
        raise ValueError(f"beta_c_min = {p.beta_c_min!r} must be below beta_c_max = {p.beta_c_max!r}")


# ---------------------------------------------------------------------------
# Validity envelope of the model.  The coefficient fits of [19] were made
# around the Mach 15 / 110,000 ft cruise; outside these bounds a result is an
# extrapolation of a fit, not a model of the vehicle (docs/plant.md).
ALPHA_MAX: Final = math.radians(20.0)   # |alpha| <= 20 deg
GAMMA_MAX: Final = math.radians(60.0)   # |gamma| <= 60 deg
V_MIN: Final = 1000.0                   # ft/s; dynamic pressure and 1/V terms
H_MIN: Final = 0.0                      # ft
_INF: Final = math.inf


def validity_violation(x) -> str | None:
    """Describe the first state component outside the model's validity, or None.

    Parameters
    ----------
    x : sequence of 7 floats
        State [V, h, gamma, alpha, q, beta, beta_dot].

    Returns
    -------
    str or None
        ``"alpha = 0.41 rad is outside |alpha| <= 0.349 rad"``-style message.
    """
    x = tuple(float(c) for c in x)  # plain floats in the message, also from arrays
    for name, value in zip(STATE_NAMES, x):
        if not math.isfinite(value):
            return f"{name} = {value!r} is not finite"
    if x[V] <= V_MIN:
        return f"V = {x[V]!r} ft/s is below the model's validity V > {V_MIN:g} ft/s"
    if x[H] <= H_MIN:
        return f"h = {x[H]!r} ft is not above the ground (h > 0)"
    if abs(x[ALPHA]) > ALPHA_MAX:
        return f"alpha = {x[ALPHA]!r} rad is outside the fits' validity |alpha| <= {ALPHA_MAX:.4f} rad"
    if abs(x[GAMMA]) > GAMMA_MAX:
        return f"gamma = {x[GAMMA]!r} rad is outside |gamma| <= {GAMMA_MAX:.4f} rad"
    return None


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
# The order of magnitude of each state at the cruise point: the nominals
# of the Model Exchange FMU's continuous states (FMI 2.0: a solver's
# absolute tolerance is its relative tolerance times the nominal).
STATE_NOMINALS: Final = (1.0e4, 1.0e5, 0.1, 0.1, 0.1, 1.0, 1.0)
# The forces of :func:`forces` as outputs, in the order of
# :func:`forces_linearization`'s rows.
FORCE_NAMES: Final = ("qbar", "lift", "drag", "thrust", "pitching_moment")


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


# ---------------------------------------------------------------------------
# The trim's linear algebra, on floats

_TWO_POW_53: Final = 1 << 53


def fma(a: float, b: float, c: float) -> float:
    """a * b + c with a single rounding (IEEE 754 fusedMultiplyAdd, to nearest even).

    Exact integer arithmetic on the three doubles (``float.as_integer_ratio``),
    rounded once to 53 bits, subnormal results included, +-inf beyond the
    largest double; ``math.fma`` exists only from Python 3.13.  A non-finite
    operand gives ``a * b + c``.
    """
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        return a * b + c
    na, da = a.as_integer_ratio()
    nb, db = b.as_integer_ratio()
    nc, dc = c.as_integer_ratio()
    # a * b = na nb 2^ep, c = nc 2^ec (the denominators are powers of two)
    ep = 2 - da.bit_length() - db.bit_length()
    ec = 1 - dc.bit_length()
    e = min(ep, ec)
    n = ((na * nb) << (ep - e)) + (nc << (ec - e))
    if n == 0:
        # an exact zero: a * b is then exactly -c, and the rounded sum has
        # the sign IEEE 754 gives it (+0.0, or -0.0 when both are -0.0)
        return a * b + c
    mag = -n if n < 0 else n
    shift = mag.bit_length() - 53
    if e + shift < -1074:           # below the normal range: a subnormal's ulp
        shift = -1074 - e
    if shift > 0:
        low = mag & ((1 << shift) - 1)
        mag >>= shift
        half = 1 << (shift - 1)
        if low > half or (low == half and mag & 1):
            mag += 1
        e += shift
    # mag <= 2^53: float(mag) is exact and so is the scaling, unless beyond
    # the largest double: then infinity, as IEEE 754 (and a float product) gives
    try:
        result = math.ldexp(float(mag), e)
    except OverflowError:
        result = _INF
    return -result if n < 0 else result


def solve_3x3(m: tuple[tuple[float, float, float], tuple[float, float, float],
                       tuple[float, float, float]],
              rhs: tuple[float, float, float]) -> tuple[float, float, float]:
    """Solve m x = rhs by LU factorization with partial pivoting, as numpy does.

    The operations, in their order, of LAPACK's ``dgesv`` as the OpenBLAS of
    numpy's wheels performs it for a 3 x 3 system with one right-hand side
    (``getf2``: left-looking columns, the pivot the first of largest
    magnitude, the multipliers times the pivot's reciprocal; ``getrs``:
    forward substitution with unit L, back substitution with U, column by
    column), including the fused multiply-adds of OpenBLAS's x86-64 FMA
    kernels (``gemv`` for U[2][2], ``axpy`` in both substitutions).  So the
    result is ``numpy.linalg.solve(m, rhs)`` bit for bit there
    (``tests/test_plant_model.py``), without numpy.

    Raises
    ------
    ValueError
        If a pivot is zero (m is singular).
    """
    r0, r1, r2 = list(m[0]), list(m[1]), list(m[2])
    rows = [r0, r1, r2]
    # column 0: pivot, multipliers
    p0 = 0
    if abs(rows[1][0]) > abs(rows[p0][0]):
        p0 = 1
    if abs(rows[2][0]) > abs(rows[p0][0]):
        p0 = 2
    rows[0], rows[p0] = rows[p0], rows[0]
    u00 = rows[0][0]
    if u00 == 0.0:
        raise ValueError("singular 3 x 3 system (zero pivot in column 1)")
    inv = 1.0 / u00
    l10 = rows[1][0] * inv
    l20 = rows[2][0] * inv
    # column 1: update, pivot, multiplier
    u01 = rows[0][1]
    a11 = rows[1][1] - l10 * u01
    a21 = rows[2][1] - l20 * u01
    p1 = 1
    if abs(a21) > abs(a11):
        p1 = 2
        rows[1], rows[2] = rows[2], rows[1]
        l10, l20 = l20, l10
        a11, a21 = a21, a11
    u11 = a11
    if u11 == 0.0:
        raise ValueError("singular 3 x 3 system (zero pivot in column 2)")
    l21 = a21 * (1.0 / u11)
    # column 2: U[0][2], U[1][2], U[2][2] (gemv: one fused multiply-add)
    u02 = rows[0][2]
    u12 = rows[1][2] - l10 * u02
    u22 = rows[2][2] - fma(l21, u12, l20 * u02)
    if u22 == 0.0:
        raise ValueError("singular 3 x 3 system (zero pivot in column 3)")
    # right-hand side: the row interchanges, then L y = b, U x = y (axpy: fused)
    b = [rhs[0], rhs[1], rhs[2]]
    b[0], b[p0] = b[p0], b[0]
    b[1], b[p1] = b[p1], b[1]
    b0, b1, b2 = b
    b1 = fma(-b0, l10, b1)
    b2 = fma(-b0, l20, b2)
    b2 = fma(-b1, l21, b2)
    b2 = b2 / u22
    b0 = fma(-b2, u02, b0)
    b1 = fma(-b2, u12, b1)
    b1 = b1 / u11
    b0 = fma(-b1, u01, b0)
    b0 = b0 / u00
    return (b0, b1, b2)


# ---------------------------------------------------------------------------
# Trim


@dataclass(frozen=True)
class Trim:
    """Trimmed level flight: state, elevator and throttle, and the residual norm."""

    state: State
    delta_e: float
    beta: float
    residual: float

    @property
    def alpha(self) -> float:
        return self.state[ALPHA]


def cruise_trim(p: VehicleParameters | None = None) -> Trim:
    """Trimmed level flight at the cruise point (:data:`CRUISE_V`, :data:`CRUISE_H`).

    The one definition of the default trim: the plant FMU's input start
    values (trim elevator and throttle), the controllers' measured-input start
    values and the tests' reference state are all this.

    Parameters
    ----------
    p : VehicleParameters, optional
        Default: ``VehicleParameters()``.
    """
    return trim(CRUISE_V, CRUISE_H, VehicleParameters() if p is None else p)


def trim(V_trim: float, h_trim: float, p: VehicleParameters, *, tol: float = 1e-12,
         max_iterations: int = 50) -> Trim:
    """Trim at (V, h, gamma = 0, q = 0): solve V_dot = gamma_dot = q_dot = 0.

    Newton's method on (alpha, beta, delta_e) with the analytic Jacobian
    (:func:`linearization`) and :func:`solve_3x3`; the residual is the
    max-norm of (V_dot [ft/s^2], gamma_dot [rad/s], q_dot [rad/s^2]),
    eqs. (1), (3), (5).

    Parameters
    ----------
    V_trim : float
        Airspeed [ft/s].
    h_trim : float
        Altitude [ft].
    p : VehicleParameters
    tol : float
        Target residual (max-norm).

    Returns
    -------
    Trim

    Raises
    ------
    ValueError
        If the trim does not converge, meets a singular Jacobian, or lands
        outside the model's validity.
    """
    if not (math.isfinite(V_trim) and math.isfinite(h_trim)):
        raise ValueError(f"trim point V = {V_trim!r}, h = {h_trim!r} is not finite")
    v, h = float(V_trim), float(h_trim)
    alpha, beta, delta_e = 0.03, 0.2, 0.0
    residual = math.inf
    x: State = (v, h, 0.0, alpha, 0.0, beta, 0.0)
    for _ in range(max_iterations):
        x = (v, h, 0.0, alpha, 0.0, beta, 0.0)
        d = rates(v, h, 0.0, alpha, 0.0, beta, 0.0, delta_e, beta, p)
        f0, f1, f2 = d[V], d[GAMMA], d[Q]
        # the max-norm; NaN if any component is NaN
        if f0 != f0 or f1 != f1 or f2 != f2:
            residual = math.nan
        else:
            residual = max(abs(f0), abs(f1), abs(f2))
        if residual < tol:
            break
        a, b = linearization(x, delta_e, p)
        try:
            step = solve_3x3(((a[V][ALPHA], a[V][BETA], b[V][DELTA_E]),
                              (a[GAMMA][ALPHA], a[GAMMA][BETA], b[GAMMA][DELTA_E]),
                              (a[Q][ALPHA], a[Q][BETA], b[Q][DELTA_E])),
                             (-f0, -f1, -f2))
        except ValueError as exc:
            raise ValueError(f"trim at V = {V_trim} ft/s, h = {h_trim} ft: the Newton step "
                             f"at alpha = {alpha!r}, beta = {beta!r}, delta_e = {delta_e!r} "
                             f"meets a {exc}") from None
        alpha, beta, delta_e = alpha + step[0], beta + step[1], delta_e + step[2]
    else:
        raise ValueError(f"trim at V = {V_trim} ft/s, h = {h_trim} ft did not converge "
                         f"(residual {residual:.3e})")
    violation = validity_violation(x)
    if violation is not None:
        raise ValueError(f"trim at V = {V_trim} ft/s, h = {h_trim} ft: {violation}")
    if beta < 0.0:
        raise ValueError(f"trim at V = {V_trim} ft/s, h = {h_trim} ft needs negative throttle beta = {beta:.4g}")
    return Trim(state=x, delta_e=delta_e, beta=beta, residual=residual)


# ---------------------------------------------------------------------------
# Integration


def apply_actuator_limits(u, p: VehicleParameters) -> tuple[tuple[float, float], bool, bool]:
    """Saturate [delta_e, beta_c] to the actuator limits.

    Returns
    -------
    (delta_e, beta_c), elevator_limited, throttle_limited
    """
    delta_e_in, beta_c_in = float(u[0]), float(u[1])
    delta_e = min(max(delta_e_in, p.delta_e_min), p.delta_e_max)
    beta_c = min(max(beta_c_in, p.beta_c_min), p.beta_c_max)
    return (delta_e, beta_c), delta_e != delta_e_in, beta_c != beta_c_in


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


def as_state(x) -> State:
    """Any sequence of 7 numbers as a :data:`State` of floats (ValueError if not 7)."""
    v, h, gamma, alpha, q, beta, beta_dot = x
    return (float(v), float(h), float(gamma), float(alpha), float(q), float(beta),
            float(beta_dot))


def is_valid(x) -> bool:
    """True when state ``x`` (a sequence of 7 floats) is inside the model's
    validity envelope: :func:`state_is_valid`."""
    return state_is_valid(as_state(x))


def state_is_valid(x: State) -> bool:
    """True when state ``x`` is inside the model's validity envelope.

    The cheap test of the integrator; :func:`validity_violation` says why not.
    Comparisons are False for NaN, so a NaN component is invalid.
    """
    v, h, gamma, alpha, q, beta, beta_dot = x
    return (V_MIN < v < _INF and H_MIN < h < _INF
            and -ALPHA_MAX <= alpha <= ALPHA_MAX and -GAMMA_MAX <= gamma <= GAMMA_MAX
            and -_INF < q < _INF and -_INF < beta < _INF
            and -_INF < beta_dot < _INF)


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
    n, h = substeps(duration, max_step)
    s = as_state(x)
    delta_e, beta_c = float(u[0]), float(u[1])
    for i in range(n):
        try:
            s = rk4_step_scalar(s, delta_e, beta_c, h, p)
        except (ArithmeticError, ValueError) as exc:  # overflow, math domain
            raise ValueError(f"integration failed {i * h:.6g} s into the step from "
                             f"state {s}: {exc}") from None
        if not state_is_valid(s):
            raise ValueError(f"{(i + 1) * h:.6g} s into the step: {validity_violation(s)}")
    return s

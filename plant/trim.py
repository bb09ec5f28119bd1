"""Trimmed level flight (:func:`trim`, :func:`cruise_trim`): Newton's
method on eqs. (1), (3), (5), with its 3 x 3 linear solve on floats
(:func:`solve_3x3`, :func:`fma`), bit for bit ``numpy.linalg.solve``
without numpy."""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant.equations import rates
from plant.linearization import linearization
from plant.parameters import CRUISE_H, CRUISE_V, VehicleParameters
from plant.state import ALPHA, BETA, DELTA_E, GAMMA, Q, V, State, validity_violation


# ---------------------------------------------------------------------------
# The trim's linear algebra, on floats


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
        result = math.inf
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
    (``tests/models/test_plant_model.py``), without numpy.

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

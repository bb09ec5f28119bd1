"""Sliding mode control of the T-S fuzzy model, eqs. (15)-(20) and the Appendix.

The T-S model (14) with the lumped matched perturbation of (15)-(16),

    e_dot = A(t) e + B(t) u + d(t) + Delta f,
    ||Delta f|| <= rho_0 + rho_1 ||e|| + rho_2 ||u||,

is driven onto the surface s = C e (17) by u = u_eq + u_s (19)-(20):

    u_eq = -[CB]^-1 [C A e + C d],
    u_s  = -[CB]^-1 [eta1 + eta2 + ||C|| (rho_0 + rho_1 ||e||)] s / ||s||,
    eta2 = kappa / (1 - kappa) [eta1 + ||C|| (||A e|| + ||d|| + rho_0 + rho_1 ||e||)],
    kappa = k ||[CB]^-1|| ||C||,  with rho_2 <= k <= 1 / (||[CB]^-1|| ||C||).

Here u, s and CB are scalars, so ||[CB]^-1|| = 1 / |CB| and s / ||s|| = sign(s).
The formula for eta2 is finite and positive only for kappa < 1; the printed
condition allows kappa = 1, where eta2 is infinite, so this module requires
kappa < 1 strictly.  When the condition fails, ``policy`` decides
(``docs/inner-loop-study.md``):

* ``POLICY_ZERO`` (0): eta2 = 0 when kappa >= 1 (the printed formula would
  be negative, which flips the sign of the reaching term, or infinite);
  the control keeps eta1 + ||C|| (rho_0 + rho_1 ||e||), without the Appendix's
  guarantee against the input-proportional part rho_2 ||u||;
* ``POLICY_PRINTED`` (1): eta2 exactly as printed, also for kappa > 1
  (kappa = 1 is refused: division by zero);
* ``POLICY_FAIL`` (2): refuse (ValueError) while the condition fails.

The optional boundary layer replaces s / ||s|| by sat(s / phi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from controllers.ts_fuzzy import BlendedModel

# (Final: constants that compiled code (mypyc) inlines)
POLICY_ZERO: Final = 0
POLICY_PRINTED: Final = 1
POLICY_FAIL: Final = 2
POLICY_NAMES = {POLICY_ZERO: "zero", POLICY_PRINTED: "printed", POLICY_FAIL: "fail"}


@dataclass(frozen=True)
class SlidingModeGains:
    """Design constants of eqs. (17)-(20).

    The defaults are the set we ship, measured in ``docs/inner-loop-study.md``:
    the paper's surface, the paper's constants scaled to the elevator's
    authority in these units (the paper's own, ``controllers.inner_loop.PAPER_GAINS``,
    fail the paper's condition and saturate the elevator).

    Attributes
    ----------
    c1, c2, c3 : float
        Sliding surface s = c1 e1 + c2 e2 + c3 e3 (17); the paper: 0.5, 0.5, 1.
    eta1 : float
        Reaching-rate constant eta1 > 0 of (20) [rad/s^3].
    k : float
        Bound k of the condition rho_2 <= k <= 1/(||[CB]^-1|| ||C||) [1/s^3 per rad].
    rho_0, rho_1, rho_2 : float
        Perturbation bound (16): rho_0 [rad/s^3], rho_1 [1/s], rho_2 [1/s^3].
    phi : float
        Boundary-layer width [rad/s^2] (the unit of s).
    boundary_layer : bool
        True: sat(s/phi); False: the printed s/||s||.
    policy : int
        What the controller does when the gain condition fails (module docstring).
    """

    c1: float = 0.5
    c2: float = 0.5
    c3: float = 1.0
    eta1: float = 1e-3
    k: float = 0.015
    rho_0: float = 3e-3
    rho_1: float = 0.5
    rho_2: float = 0.015
    phi: float = 1e-3
    boundary_layer: bool = True
    policy: int = POLICY_ZERO

    def __post_init__(self):
        for name in ("c1", "c2", "c3", "eta1", "k", "rho_0", "rho_1", "rho_2", "phi"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} = {value!r} must be a positive finite number "
                                 "(eqs. (16)-(20) require positive constants)")
        if self.policy not in POLICY_NAMES:
            raise ValueError(f"gain-condition policy = {self.policy!r}: expected one of "
                             + ", ".join(f"{k} ({v})" for k, v in POLICY_NAMES.items()))

    @property
    def norm_c(self) -> float:
        """||C||, the Euclidean norm of the surface's coefficients."""
        return math.sqrt(self.c1 * self.c1 + self.c2 * self.c2 + self.c3 * self.c3)


def sliding_variable(gains: SlidingModeGains, e) -> float:
    """s = C e, eq. (17) [rad/s^2]."""
    return gains.c1 * e[0] + gains.c2 * e[1] + gains.c3 * e[2]


def gain_ratio(gains: SlidingModeGains, cb: float) -> float:
    """kappa = k ||[CB]^-1|| ||C||; the condition of (20) needs kappa <= 1."""
    return gains.k * gains.norm_c / abs(cb)


def gain_condition_holds(gains: SlidingModeGains, kappa: float) -> bool:
    """rho_2 <= k and kappa < 1: the condition of (20), with eta2 finite."""
    return gains.rho_2 <= gains.k and kappa < 1.0


def switching(gains: SlidingModeGains, s: float) -> float:
    """s / ||s|| as printed (0 at s = 0), or sat(s / phi) with the boundary layer."""
    if gains.boundary_layer:
        x = s / gains.phi
        return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
    if s > 0.0:
        return 1.0
    if s < 0.0:
        return -1.0
    return 0.0


class SlidingModeControl:
    """One evaluation of (17)-(20).

    Built once per inner-loop evaluation: a plain class, which mypyc
    compiles to a native class built in C (:class:`controllers.regular_form.FastModel`).

    Attributes
    ----------
    s : float
        Sliding variable [rad/s^2].
    u_eq, u_s : float
        Equivalent and robust control [rad]; u = u_eq + u_s before the limits.
    eta2 : float
        eta2 of (20) as used [rad/s^3].
    kappa : float
        k ||[CB]^-1|| ||C|| [1].
    condition_holds : bool
        rho_2 <= k and kappa < 1.
    """

    def __init__(self, s: float, u_eq: float, u_s: float, eta2: float, kappa: float,
                 condition_holds: bool) -> None:
        self.s = s
        self.u_eq = u_eq
        self.u_s = u_s
        self.eta2 = eta2
        self.kappa = kappa
        self.condition_holds = condition_holds


def sliding_mode_control(gains: SlidingModeGains, ts: BlendedModel,
                         e: tuple[float, float, float]) -> SlidingModeControl:
    """u = u_eq + u_s of eqs. (19)-(20) for the T-S model ``ts`` at errors ``e``.

    Parameters
    ----------
    gains : SlidingModeGains
    ts : BlendedModel
        A(t), B(t) = [0, 0, b], d(t) of eq. (14).
    e : sequence of 3 floats
        (e1 [rad], e2 [rad/s], e3 [rad/s^2]).

    Returns
    -------
    SlidingModeControl

    Raises
    ------
    ValueError
        CB = 0 (no control authority), or, with ``POLICY_FAIL``, the gain
        condition failing; with ``POLICY_PRINTED``, kappa = 1.
    """
    c1, c2, c3 = gains.c1, gains.c2, gains.c3
    e1, e2, e3 = e[0], e[1], e[2]
    cb = c3 * ts.b
    if cb == 0.0:
        raise ValueError("CB = c3 b = 0: the elevator has no authority over s (eq. (20) needs CB nonsingular)")
    ae3 = ts.grad[0] * e1 + ts.grad[1] * e2 + ts.grad[2] * e3   # third row of A e
    s = sliding_variable(gains, e)
    u_eq = -(c1 * e2 + c2 * e3 + c3 * (ae3 + ts.d3)) / cb
    norm_c = gains.norm_c
    norm_e = math.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
    kappa = gain_ratio(gains, cb)
    holds = gain_condition_holds(gains, kappa)
    perturbation = gains.rho_0 + gains.rho_1 * norm_e
    if kappa < 1.0 or gains.policy == POLICY_PRINTED:
        if kappa == 1.0:
            raise ValueError("kappa = k ||[CB]^-1|| ||C|| = 1: eta2 of eq. (20) is infinite")
        norm_ae = math.sqrt(e2 * e2 + e3 * e3 + ae3 * ae3)
        eta2 = kappa / (1.0 - kappa) * (gains.eta1 + norm_c * (norm_ae + abs(ts.d3) + perturbation))
    else:
        eta2 = 0.0
    if not holds and gains.policy == POLICY_FAIL:
        raise ValueError(
            f"the gain condition rho_2 <= k <= 1/(||[CB]^-1|| ||C||) fails: rho_2 = {gains.rho_2:g}, "
            f"k = {gains.k:g}, 1/(||[CB]^-1|| ||C||) = {abs(cb) / norm_c:.6g} (CB = {cb:.6g})")
    u_s = -(gains.eta1 + eta2 + norm_c * perturbation) / cb * switching(gains, s)
    return SlidingModeControl(s, u_eq, u_s, eta2, kappa, holds)

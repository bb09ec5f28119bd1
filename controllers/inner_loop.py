"""The inner loop: T-S fuzzy sliding mode control of the fast dynamics (Section 3.2).

One controller evaluation, from the measured plant outputs and the flight-path
command to the elevator deflection:

1. the command y_fd = (gamma_d, gamma_d_dot, gamma_d_ddot) at the inner loop's
   time t, by Taylor extrapolation from the outer loop's sample at t_c
   (:func:`command_at`);
2. the slow states V, h frozen (:func:`controllers.regular_form.fast_model`),
   the errors e of eq. (10)-(11) (:func:`controllers.regular_form.errors`);
3. the T-S fuzzy model (13)-(14), its 27 rules rebuilt at this y_fd and
   (V, h) (:func:`controllers.ts_fuzzy.ts_model`);
4. sliding mode control (17)-(20) (:func:`controllers.smc.sliding_mode_control`);
5. the elevator deflection limits.

``gamma_d'''`` (the derivative of the command's highest input) is not an
input: by default it is neglected, a matched perturbation that the switching
term covers; optionally it is estimated from successive command samples
(:class:`CommandRateEstimator`).  ``docs/inner-loop-study.md`` measures both.

Everything is scalar ``math`` on the hot path; the FMU adapter
(``controllers/hsv_inner_loop_fmu.py``) calls :func:`inner_loop_control`
once per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final, NamedTuple, Optional

from controllers import regular_form, smc, ts_fuzzy
from controllers.smc import SlidingModeGains
from controllers.ts_fuzzy import Membership
from plant import model
from plant.model import POSITIVE, Parameter, VehicleParameters

# The paper's Section 4 box: operating points at -0.01, 0, 0.01 of each e_j.
PAPER_GRID = 0.01

# The paper's constants (Section 4), with the printed discontinuous switching.
PAPER_GAINS = SlidingModeGains(c1=0.5, c2=0.5, c3=1.0, eta1=1.0, k=0.5,
                               rho_0=2.0, rho_1=2.0, rho_2=0.5,
                               boundary_layer=False, policy=smc.POLICY_ZERO)

# Vehicle parameters the inner loop's nominal model reads (names, units and
# ranges are plant.model's, so they match the plant FMU's).
VEHICLE_PARAMETERS = ("m", "Iyy", "S", "cbar", "ce", "mu", "Re", "rho0", "h_atm", "hs",
                      "cm_alpha2", "delta_e_min", "delta_e_max")

# Largest |t - t_c| the Taylor extrapolation of the command accepts by default:
# 50 outer-loop steps at the system's default 0.02 s (and still 20 at a slow
# 0.05 s outer loop), so a command older than 1 s is stale or unconnected.
DEFAULT_MAX_COMMAND_AGE: Final = 1.0

# The start value of gamma_d_time: no outer loop has set the command.  The
# command inputs are then used as they are held (no extrapolation, no
# staleness check), so the inner loop alone with its start values (gamma_d = 0
# and its derivatives 0: level flight) holds its command.  No outer loop
# produces this time (its gamma_d_time is the time of its sample, updated
# every outer step), so a connected command that stops updating is still
# refused as stale (:func:`command_at`).
COMMAND_NOT_CONNECTED: Final = -1.0e300


# The controller's own parameters (the vehicle's are plant.model.PARAMETER_INFO).
# The SMC's perturbation bounds are rho_0, rho_1, rho_2: the vehicle's air
# density already holds the name rho0 (plant FMU), and a value meant for one
# must not be taken silently for the other.
CONTROLLER_PARAMETER_INFO: dict[str, Parameter] = {
    "c1": Parameter("1/s2", POSITIVE, 1e6, "sliding surface s = c1 e1 + c2 e2 + c3 e3, eq. (17): c1"),
    "c2": Parameter("1/s", POSITIVE, 1e6, "sliding surface s = c1 e1 + c2 e2 + c3 e3, eq. (17): c2"),
    "c3": Parameter("1", POSITIVE, 1e6, "sliding surface s = c1 e1 + c2 e2 + c3 e3, eq. (17): c3"),
    "eta1": Parameter("rad/s3", POSITIVE, 1e6, "reaching constant eta1 > 0 of eq. (20)"),
    "k": Parameter("1/s3", POSITIVE, 1e6,
                   "k of the condition rho_2 <= k <= 1/(||[CB]^-1|| ||C||) and of eta2, eq. (20)"),
    "rho_0": Parameter("rad/s3", POSITIVE, 1e6, "perturbation bound rho_0 of eq. (16)"),
    "rho_1": Parameter("1/s", POSITIVE, 1e6, "perturbation bound rho_1 (factor of ||e||) of eq. (16)"),
    "rho_2": Parameter("1/s3", POSITIVE, 1e6, "perturbation bound rho_2 (factor of ||u||) of eq. (16)"),
    "phi": Parameter("rad/s2", POSITIVE, 1e6, "boundary-layer width: sat(s/phi) replaces s/||s||"),
    "max_command_age": Parameter("s", POSITIVE, 1e6,
                                 "largest |t - gamma_d_time| accepted by the command extrapolation"),
}
for _j, _unit in ((1, "rad"), (2, "rad/s"), (3, "rad/s2")):
    CONTROLLER_PARAMETER_INFO |= {
        f"e{_j}_grid": Parameter(_unit, POSITIVE, 1e3, f"rule operating points of e{_j}: -e{_j}_grid, 0, +e{_j}_grid"),
        f"v_bar{_j}": Parameter(_unit, POSITIVE, 1e3, f"centre offset v_bar of e{_j}'s sigmoid sets (Section 4)"),
        f"zeta_bar{_j}": Parameter(f"1/{_unit}" if _j == 1 else ("s/rad" if _j == 2 else "s2/rad"),
                                   POSITIVE, 1e12, f"slope zeta_bar of e{_j}'s sigmoid sets (Section 4)"),
        f"v{_j}": Parameter(_unit, POSITIVE, 1e3, f"width v of e{_j}'s Gaussian set (Section 4)"),
    }


@dataclass(frozen=True)
class InnerLoopParameters:
    """Everything the inner loop needs besides its inputs.

    Attributes
    ----------
    gains : SlidingModeGains
    memberships : tuple of 3 Membership
        Fuzzy sets and rule operating points of e1, e2, e3.
    vehicle : VehicleParameters
        The nominal model's parameters and the elevator deflection limits.
    extrapolate_command : bool
        Taylor-extrapolate the command from gamma_d_time to t (else use it as held).
    max_command_age : float
        Largest |t - gamma_d_time| [s] the extrapolation accepts.
    estimate_gamma_d_dddot : bool
        Estimate gamma_d''' from successive command samples
        (:class:`CommandRateEstimator`; needs ``extrapolate_command``) instead
        of neglecting it.
    """

    gains: SlidingModeGains = field(default_factory=SlidingModeGains)
    memberships: tuple = field(default_factory=lambda: (Membership.even(PAPER_GRID),) * 3)
    vehicle: VehicleParameters = field(default_factory=VehicleParameters)
    extrapolate_command: bool = True
    max_command_age: float = DEFAULT_MAX_COMMAND_AGE
    estimate_gamma_d_dddot: bool = False

    def __post_init__(self):
        if len(self.memberships) != 3:
            raise ValueError(f"memberships: expected 3 (e1, e2, e3), got {len(self.memberships)}")
        for j, m in enumerate(self.memberships):
            m.check(f"e{j + 1}")
        if not (math.isfinite(self.max_command_age) and self.max_command_age > 0.0):
            raise ValueError(f"max_command_age = {self.max_command_age!r} s must be positive and finite")
        if self.estimate_gamma_d_dddot and not self.extrapolate_command:
            raise ValueError("estimate_gamma_d_dddot needs extrapolate_command: the estimate "
                             "differences the samples at their times gamma_d_time")


def command_at(t: float, gamma_d: float, gamma_d_dot: float, gamma_d_ddot: float,
               gamma_d_time: float, extrapolate: bool = True,
               max_age: float = DEFAULT_MAX_COMMAND_AGE,
               gamma_d_dddot: float = 0.0) -> tuple[float, float, float]:
    """The command y_fd of eq. (10) at the inner loop's time t.

    With ``extrapolate``, the outer loop's sample (evaluated at t_c =
    ``gamma_d_time``) is carried to t by its Taylor polynomial (j = gamma_d'''),

        gamma_d(t)      = gamma_d + gamma_d_dot tau + gamma_d_ddot tau^2 / 2 + j tau^3 / 6,
        gamma_d_dot(t)  = gamma_d_dot + gamma_d_ddot tau + j tau^2 / 2,
        gamma_d_ddot(t) = gamma_d_ddot + j tau,                  tau = t - t_c,

    with j = 0 unless estimated (:class:`CommandRateEstimator`), so that the
    third derivative of the extrapolated command is the j the regular form
    (12) uses.

    Parameters
    ----------
    t : float
        The inner loop's time [s].
    gamma_d, gamma_d_dot, gamma_d_ddot : float
        The outer loop's command and its derivatives [rad, rad/s, rad/s^2].
    gamma_d_time : float
        The time t_c at which they were evaluated [s].
    extrapolate : bool
        False: return the sample as held (``gamma_d_time`` is ignored).  The
        sample is held too while ``gamma_d_time`` is
        :data:`COMMAND_NOT_CONNECTED` (no outer loop connected).
    max_age : float
        Largest |t - t_c| [s] accepted.
    gamma_d_dddot : float
        j = gamma_d''' [rad/s^3] (0: neglected).

    Returns
    -------
    (gamma_d, gamma_d_dot, gamma_d_ddot) at t

    Raises
    ------
    ValueError
        If |t - t_c| exceeds ``max_age``: the command is stale, or its
        ``gamma_d_time`` is not connected.
    """
    if not extrapolate or gamma_d_time == COMMAND_NOT_CONNECTED:
        return gamma_d, gamma_d_dot, gamma_d_ddot
    tau = t - gamma_d_time
    if not abs(tau) <= max_age:
        raise ValueError(
            f"the flight-path command is stale: gamma_d_time = {gamma_d_time!r} s at t = {t!r} s "
            f"(|t - gamma_d_time| = {abs(tau)!r} s > max_command_age = {max_age!r} s); "
            "is gamma_d_time connected to the outer loop?")
    j = gamma_d_dddot
    return (gamma_d + tau * (gamma_d_dot + tau * (0.5 * gamma_d_ddot + tau * j / 6.0)),
            gamma_d_dot + tau * (gamma_d_ddot + 0.5 * tau * j),
            gamma_d_ddot + tau * j)


@dataclass
class CommandRateEstimator:
    """Estimate of gamma_d''' from the outer loop's successive samples.

    The backward difference of gamma_d_ddot between the last two samples
    (distinct ``gamma_d_time``); 0 until two samples were seen.  It lags the
    true gamma_d''' by half an outer-loop step.

    Attributes
    ----------
    time : float or None
        t_c of the last sample [s] (None before the first).
    value : float
        gamma_d_ddot of the last sample [rad/s^2].
    rate : float
        The estimate [rad/s^3].
    """

    time: float | None = None
    value: float = 0.0
    rate: float = 0.0

    def update(self, gamma_d_time: float, gamma_d_ddot: float) -> float:
        """Take the sample now held; return the estimate of gamma_d''' [rad/s^3].

        Raises
        ------
        ValueError
            If ``gamma_d_time`` went backwards.
        """
        x = estimate(EstimatorState(self.time, self.value, self.rate), gamma_d_time, gamma_d_ddot)
        self.time, self.value, self.rate = x.time, x.value, x.rate
        return x.rate


class EstimatorState(NamedTuple):
    """The state of :class:`CommandRateEstimator` (its attributes), as one value."""

    time: Optional[float]
    value: float
    rate: float


def estimate(x: EstimatorState, gamma_d_time: float, gamma_d_ddot: float) -> EstimatorState:
    """The estimator ``x`` after taking the sample now held (its ``rate``: the
    estimate of gamma_d''' [rad/s^3]).

    Raises
    ------
    ValueError
        If ``gamma_d_time`` went backwards.
    """
    if x.time is None:
        return EstimatorState(gamma_d_time, gamma_d_ddot, x.rate)
    if gamma_d_time != x.time:
        if gamma_d_time < x.time:
            raise ValueError(f"gamma_d_time went backwards, from {x.time!r} s to "
                             f"{gamma_d_time!r} s: the command samples are out of order")
        return EstimatorState(gamma_d_time, gamma_d_ddot,
                              (gamma_d_ddot - x.value) / (gamma_d_time - x.time))
    return x


class InnerLoopOutputs(NamedTuple):
    """One evaluation of the inner loop.

    The fields are the ``InnerLoop`` FMU's outputs, named and ordered as its
    tables (``controllers/hsv_inner_loop_fmu.py`` copies them in one
    statement; ``tests/fmus/test_inner_loop_fmu.py`` checks the names).  A named
    tuple: cheaper to build than a dataclass (``docs/compiled-runtime.md``).

    Attributes
    ----------
    delta_e : float
        Elevator deflection within the limits [rad].
    s, u_eq, u_s, eta2, kappa : float
        Of :class:`controllers.smc.SlidingModeControl`, eqs. (17)-(20).
    e1, e2, e3 : float
        The errors of eq. (10) [rad, rad/s, rad/s^2] (also :attr:`e`).
    model_error : float
        T-S model's a(e) minus the nonlinear a(e) [rad/s^3] (the input
        terms are equal: b does not depend on e).
    drift : float
        The nonlinear a(e) of eq. (12) [rad/s^3].
    b : float
        b of eq. (12) [1/s^3].
    gamma_d_dddot_used : float
        The gamma_d''' used in the extrapolation and in a(e) [rad/s^3].
    gamma_c, gamma_c_dot, gamma_c_ddot : float
        y_fd at t [rad, rad/s, rad/s^2] (also :attr:`command`).
    elevator_limited : bool
        u_eq + u_s was outside the deflection limits.
    gain_condition_failed : bool
        The gain condition of eq. (20) fails (``SlidingModeControl.condition_holds`` false).
    """

    delta_e: float
    s: float
    e1: float
    e2: float
    e3: float
    u_eq: float
    u_s: float
    eta2: float
    kappa: float
    model_error: float
    drift: float
    b: float
    gamma_d_dddot_used: float
    gamma_c: float
    gamma_c_dot: float
    gamma_c_ddot: float
    elevator_limited: bool
    gain_condition_failed: bool

    @property
    def e(self) -> tuple[float, float, float]:
        """(e1, e2, e3)."""
        return (self.e1, self.e2, self.e3)

    @property
    def command(self) -> tuple[float, float, float]:
        """y_fd at t: (gamma_c, gamma_c_dot, gamma_c_ddot)."""
        return (self.gamma_c, self.gamma_c_dot, self.gamma_c_ddot)


def measured_state_violation(V: float, h: float, gamma: float, alpha: float, q: float) -> str | None:
    """Describe a measured state outside the model's validity (plant.model), or None."""
    x = (V, h, gamma, alpha, q, 0.0, 0.0)
    return None if model.state_is_valid(x) else model.validity_violation(x)


def inner_loop_control(t: float, V: float, h: float, gamma: float, alpha: float, q: float,
                       gamma_d: float, gamma_d_dot: float, gamma_d_ddot: float,
                       gamma_d_time: float, p: InnerLoopParameters,
                       gamma_d_dddot: float = 0.0) -> InnerLoopOutputs:
    """Elevator deflection of the T-S fuzzy sliding mode controller, eqs. (9)-(20).

    Parameters
    ----------
    t : float
        Time [s] at which the inputs are held.
    V, h, gamma, alpha, q : float
        Measured airspeed [ft/s], altitude [ft], flight-path angle [rad],
        angle of attack [rad], pitch rate [rad/s].
    gamma_d, gamma_d_dot, gamma_d_ddot, gamma_d_time : float
        The outer loop's command sample and its time (:func:`command_at`).
    p : InnerLoopParameters
    gamma_d_dddot : float
        gamma_d''' [rad/s^3] used in the extrapolation and in a(e) of (12);
        0 neglects it (the default); see :class:`CommandRateEstimator`.

    Returns
    -------
    InnerLoopOutputs

    Raises
    ------
    ValueError
        A measured state outside the model's validity, a stale command,
        or the gain condition failing under ``POLICY_FAIL``.
    """
    violation = measured_state_violation(V, h, gamma, alpha, q)
    if violation is not None:
        raise ValueError(f"measured state: {violation}")
    y_fd = command_at(t, gamma_d, gamma_d_dot, gamma_d_ddot, gamma_d_time,
                      p.extrapolate_command, p.max_command_age, gamma_d_dddot)
    fm = regular_form.fast_model(V, h, p.vehicle)
    e = regular_form.errors(fm, gamma, alpha, q, y_fd)
    ts = ts_fuzzy.ts_model(fm, e, y_fd, p.memberships, gamma_d_dddot)
    control = smc.sliding_mode_control(p.gains, ts, e)
    drift = regular_form.drift(fm, e, y_fd, gamma_d_dddot)
    u = control.u_eq + control.u_s
    vp = p.vehicle
    delta_e = min(max(u, vp.delta_e_min), vp.delta_e_max)
    # tuple.__new__: the named tuple without its interpreted __new__ (a Python frame)
    return tuple.__new__(InnerLoopOutputs, (
        delta_e, control.s, e[0], e[1], e[2], control.u_eq, control.u_s, control.eta2,
        control.kappa, ts.drift(e) - drift, drift, ts.b, gamma_d_dddot, y_fd[0], y_fd[1],
        y_fd[2], delta_e != u, not control.condition_holds))


# ---------------------------------------------------------------------------
# The model shape of the InnerLoop FMU (fmu_common.adapter): the state is the
# gamma_d''' estimator (EstimatorState), the outputs InnerLoopOutputs


class Inputs(NamedTuple):
    """The InnerLoop FMU's inputs: the measured state, the outer loop's command
    sample and its time (:func:`inner_loop_control`)."""

    V: float
    h: float
    gamma: float
    alpha: float
    q: float
    gamma_d: float
    gamma_d_dot: float
    gamma_d_ddot: float
    gamma_d_time: float


Outputs = InnerLoopOutputs


def initial(t0: float, u: Inputs, p: InnerLoopParameters) -> EstimatorState:
    """The estimator, having taken the first command sample when it estimates."""
    x = EstimatorState(None, 0.0, 0.0)
    if p.estimate_gamma_d_dddot:
        return estimate(x, u.gamma_d_time, u.gamma_d_ddot)
    return x


def _control(t: float, u: Inputs, p: InnerLoopParameters, x: EstimatorState) -> InnerLoopOutputs:
    return inner_loop_control(t, u.V, u.h, u.gamma, u.alpha, u.q, u.gamma_d, u.gamma_d_dot,
                              u.gamma_d_ddot, u.gamma_d_time, p,
                              x.rate if p.estimate_gamma_d_dddot else 0.0)


def sample(t: float, x: EstimatorState, u: Inputs, p: InnerLoopParameters) -> InnerLoopOutputs:
    """The outputs at ``t`` with the estimator ``x`` (that has taken this sample)."""
    return _control(t, u, p, x)


def update(t: float, dt: float, x: EstimatorState, u: Inputs,
           p: InnerLoopParameters) -> tuple[EstimatorState, InnerLoopOutputs]:
    """doStep(t, dt): the estimator after the sample held at ``t`` and the
    outputs at ``t``, held over [t, t + dt)."""
    if p.estimate_gamma_d_dddot:
        x = estimate(x, u.gamma_d_time, u.gamma_d_ddot)
    return x, _control(t, u, p, x)

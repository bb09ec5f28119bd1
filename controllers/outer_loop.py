"""Slow dynamics: dynamic inversion with PI control, Section 3.1, eqs. (6)-(8).

Pure functions on floats (``math``; the model's scalar ``rates``), one
evaluation per outer-loop sample.  Units: feet, seconds, radians.

* eq. (6): V_dot = f_V(gamma, alpha, V, h) + g_V(alpha, V) beta, on each
  branch of the piecewise-linear thrust law (:func:`velocity_affine_form`);
* eq. (7): the throttle that makes V_dot = V_d_dot - k1V e_V - k2V int(e_V),
  on the branch consistent with the resulting beta (:func:`throttle_demand`);
* eq. (8): gamma_d = arcsin[(h_d_dot - k1h e_h - k2h int(e_h)) / V], and its
  first two time derivatives along the trajectory, for the inner loop's
  y_fd = [gamma_d, gamma_d_dot, gamma_d_ddot] (:func:`evaluate`).

The errors are e_V = V - V_d, e_h = h - h_d.  ``docs/outer-loop.md`` derives
the derivatives and documents the saturation handling and anti-windup.

The hot path is annotated precisely for mypyc, which compiles this module
for the FMUs (``tooling/compiled.py``, ``docs/compiled-runtime.md``) with the
same operations in the same order (bit-identical results).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Final, NamedTuple

from plant import model
from plant.model import Parameter, VehicleParameters

# One definition of each gain's unit, range and meaning (validation, FMU, docs).
GAIN_INFO: dict[str, Parameter] = {
    "k1V": Parameter("1/s", 0.0, 100.0, "proportional gain of the velocity loop, eq. (7)"),
    "k2V": Parameter("1/s2", 0.0, 100.0, "integral gain of the velocity loop, eq. (7)"),
    "k1h": Parameter("1/s", 0.0, 100.0, "proportional gain of the altitude loop, eq. (8)"),
    "k2h": Parameter("1/s2", 0.0, 100.0, "integral gain of the altitude loop, eq. (8)"),
}

# Vehicle parameters that f_V, g_V and gamma_dot use (names and defaults are
# those of plant.model.VehicleParameters / the plant FMU).
VEHICLE_PARAMETERS = ("m", "S", "mu", "Re", "rho0", "h_atm", "hs", "beta_c_min", "beta_c_max")


@dataclass(frozen=True)
class OuterLoopGains:
    """PI gains of eqs. (7) and (8); defaults are the paper's (Section 4)."""

    k1V: float = 0.1
    k2V: float = 0.002
    k1h: float = 0.3
    k2h: float = 0.003

    def __post_init__(self):
        for f in fields(self):
            value, info = getattr(self, f.name), GAIN_INFO[f.name]
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{f.name} = {value!r}: must be a finite number [{info.unit}]")
            if not info.minimum <= value <= info.maximum:
                raise ValueError(f"{f.name} = {value!r} [{info.unit}] is outside "
                                 f"[{info.minimum:g}, {info.maximum:g}] ({info.description})")

    def replace(self, **changes) -> "OuterLoopGains":
        return replace(self, **changes)


# The per-evaluation classes are named tuples, cheaper to build than a
# dataclass, whose generated ``__init__`` sets each field
# (``docs/compiled-runtime.md``); ``_replace`` changes a field.


class Measurement(NamedTuple):
    """Measured plant outputs [ft/s, ft, rad, rad, rad/s] (the plant FMU's names)."""

    V: float
    h: float
    gamma: float
    alpha: float
    q: float


class Reference(NamedTuple):
    """Command from the command generator [ft, ft/s, ft/s^2, ft/s^3, ft/s, ft/s^2]
    (the CommandGenerator FMU's output names)."""

    h_d: float
    h_d_dot: float
    h_d_ddot: float
    h_d_dddot: float
    V_d: float
    V_d_dot: float


class Integrators(NamedTuple):
    """int(V - V_d) dt [ft] and int(h - h_d) dt [ft s]."""

    int_e_V: float = 0.0
    int_e_h: float = 0.0


class OuterLoopOutputs(NamedTuple):
    """Everything one evaluation of the outer loop produces.

    A field named like an ``OuterLoop`` FMU output is that output
    (``controllers/hsv_outer_loop_fmu.py`` copies those in one statement;
    ``tests/fmus/test_outer_loop_fmu.py`` checks the names against its tables).
    ``throttle_limit`` and ``gamma_limit`` are -1 (below the lower limit),
    0 (not limited) or +1 (above the upper limit): the direction the
    anti-windup needs (the FMU outputs whether they are nonzero).
    """

    beta_c: float          # throttle command after the limits [1]
    beta_demand: float     # eq. (7) before the limits [1]
    thrust_high_branch: bool  # thrust-law branch of beta_demand (beta > 1)
    throttle_limit: int
    gamma_d: float         # eq. (8) [rad]
    gamma_d_dot: float     # [rad/s]
    gamma_d_ddot: float    # [rad/s^2]
    arcsin_argument: float  # argument of eq. (8)'s arcsin [1]
    gamma_limit: int
    e_V: float             # V - V_d [ft/s]
    e_h: float             # h - h_d [ft]
    V_dot_model: float     # model V_dot at the commanded throttle [ft/s^2]
    h_dot: float           # V sin gamma [ft/s]


def velocity_affine_form(V: float, h: float, gamma: float, alpha: float, high_branch: bool,
                         p: VehicleParameters) -> tuple[float, float]:
    """f_V and g_V of eq. (6) on one branch of the thrust law.

    Eq. (6) is eq. (1) written as V_dot = f_V + g_V beta, which holds on each
    branch of the piecewise-linear thrust law C_T = c0 + c1 beta
    (``plant.model.thrust_coefficient_affine``).  f_V and g_V are read off the
    model's own eq. (1), ``plant.model.rates``, at two throttle settings on
    the branch (beta = 0, 1 below the break at beta = 1; beta = 2, 3 above
    it): V_dot is affine in beta there, so this is exact up to rounding, and
    eq. (1) keeps a single definition (a change to the model is followed
    here without a copy to update).

    Parameters
    ----------
    V, h, gamma, alpha : float
        [ft/s, ft, rad, rad].
    high_branch : bool
        Branch beta > 1 of the thrust law.
    p : VehicleParameters

    Returns
    -------
    (f_V [ft/s^2], g_V [ft/s^2])
    """
    b0 = 2.0 if high_branch else 0.0
    v_dot_0 = model.rates(V, h, gamma, alpha, 0.0, b0, 0.0, 0.0, b0, p)[0]
    v_dot_1 = model.rates(V, h, gamma, alpha, 0.0, b0 + 1.0, 0.0, 0.0, b0 + 1.0, p)[0]
    g_v = v_dot_1 - v_dot_0
    return v_dot_0 - g_v * b0, g_v


def throttle_demand(meas: Measurement, ref: Reference, int_e_V: float, gains: OuterLoopGains,
                    p: VehicleParameters) -> tuple[float, bool]:
    """Throttle setting of eq. (7), before the limits, and its thrust-law branch.

    beta = -1/g_V [f_V + k1V (V - V_d) + k2V int(V - V_d) dt - V_d_dot]

    The thrust law is continuous and increasing in beta, so exactly one branch
    gives a beta inside its own domain: the lower branch if its beta <= 1,
    otherwise the upper one (whose beta is then > 1).

    Returns
    -------
    (beta [1], high_branch)
    """
    v_dot_wanted = ref.V_d_dot - gains.k1V * (meas.V - ref.V_d) - gains.k2V * int_e_V
    f_v, g_v = velocity_affine_form(meas.V, meas.h, meas.gamma, meas.alpha, False, p)
    beta = (v_dot_wanted - f_v) / g_v
    if beta <= 1.0:
        return beta, False
    f_v, g_v = velocity_affine_form(meas.V, meas.h, meas.gamma, meas.alpha, True, p)
    return (v_dot_wanted - f_v) / g_v, True


_INF: Final = math.inf


def _check_inputs(meas: Measurement, ref: Reference, integ: Integrators) -> None:
    # The cheap tests first: the model's envelope test, then one
    # chain of comparisons (False for an infinite or NaN value); the messages
    # only when one fails.
    state = (meas.V, meas.h, meas.gamma, meas.alpha, meas.q, 0.0, 0.0)
    if not model.state_is_valid(state):
        raise ValueError(f"measured state: {model.validity_violation(state)}")
    if _inputs_finite(ref, integ):
        return
    for obj in (ref, integ):
        for name in _field_names(type(obj)):
            value = getattr(obj, name)
            if not math.isfinite(value):
                raise ValueError(f"{name} = {value!r} is not finite")


def _inputs_finite(ref: Reference, integ: Integrators) -> bool:
    """Every field of ``ref`` and ``integ`` finite (tests/models/test_outer_loop.py checks
    that each field of both classes is listed)."""
    return (-_INF < ref.h_d < _INF and -_INF < ref.h_d_dot < _INF
            and -_INF < ref.h_d_ddot < _INF and -_INF < ref.h_d_dddot < _INF
            and -_INF < ref.V_d < _INF and -_INF < ref.V_d_dot < _INF
            and -_INF < integ.int_e_V < _INF and -_INF < integ.int_e_h < _INF)


def _field_names(cls: type) -> tuple[str, ...]:
    names: tuple[str, ...] = getattr(cls, "_fields")    # a named tuple's field names
    return names


def evaluate(meas: Measurement, ref: Reference, integ: Integrators, gains: OuterLoopGains,
             p: VehicleParameters) -> OuterLoopOutputs:
    """One evaluation of the outer loop: eqs. (7) and (8) and gamma_d's derivatives.

    Parameters
    ----------
    meas : Measurement
    ref : Reference
    integ : Integrators
        The PI integrators at this time.
    gains : OuterLoopGains
    p : VehicleParameters
        Vehicle (f_V, g_V, model rates) and the throttle limits beta_c_min, beta_c_max.

    Returns
    -------
    OuterLoopOutputs

    Raises
    ------
    ValueError
        A measured state outside the model's validity or a non-finite value.

    Notes
    -----
    With N = h_d_dot - k1h e_h - k2h int(e_h) and u = N / V, eq. (8) is
    gamma_d = arcsin(u).  Along the trajectory (d int(e_h)/dt = e_h):

        N'  = h_d''  - k1h (h' - h_d')  - k2h e_h,     h' = V sin gamma,
        N'' = h_d''' - k1h (h'' - h_d'') - k2h (h' - h_d'),
        h'' = V' sin gamma + V cos gamma gamma',
        u'  = (N' - u V') / V,   u'' = (N'' - 2 u' V' - u V'') / V,
        gamma_d'  = u' / sqrt(1 - u^2),
        gamma_d'' = (u'' + u gamma_d'^2) / sqrt(1 - u^2),

    with V' and gamma' from the model, eqs. (1) and (3), at the measured state
    and the commanded throttle.  V'': unsaturated, eq. (7) makes
    V' - V_d' = -k1V e_V - k2V int(e_V), so V'' = -k1V (V' - V_d') - k2V e_V
    (V_d'' is not an input and is taken as 0: exact for a held V_d); with
    the throttle limited (held), V'' is the model's dV'/dx x' (``plant.model.linearization``).

    If |u| > 1 (a climb rate faster than V) gamma_d is +-pi/2 with zero
    derivatives and ``gamma_limit`` = sign(u): the caller logs it.
    """
    _check_inputs(meas, ref, integ)
    e_v = meas.V - ref.V_d
    e_h = meas.h - ref.h_d

    # eq. (7) and the throttle limits
    beta, high = throttle_demand(meas, ref, integ.int_e_V, gains, p)
    if beta > p.beta_c_max:
        beta_c, throttle_limit = p.beta_c_max, 1
    elif beta < p.beta_c_min:
        beta_c, throttle_limit = p.beta_c_min, -1
    else:
        beta_c, throttle_limit = beta, 0

    V, gamma = meas.V, meas.gamma
    sg, cg = math.sin(gamma), math.cos(gamma)
    v_dot, h_dot, gamma_dot, alpha_dot, _, _, _ = model.rates(V, meas.h, gamma, meas.alpha, meas.q,
                                                              beta_c, 0.0, 0.0, beta_c, p)

    # eq. (8)
    n = ref.h_d_dot - gains.k1h * e_h - gains.k2h * integ.int_e_h
    u = n / V
    if abs(u) > 1.0:
        return tuple.__new__(OuterLoopOutputs, (beta_c, beta, high, throttle_limit,
                                                math.copysign(0.5 * math.pi, u), 0.0, 0.0, u,
                                                1 if u > 0 else -1, e_v, e_h, v_dot, h_dot))
    if throttle_limit == 0:
        v_ddot = -gains.k1V * (v_dot - ref.V_d_dot) - gains.k2V * e_v
    else:
        x = (V, meas.h, gamma, meas.alpha, meas.q, beta_c, 0.0)
        a, _ = model.linearization(x, 0.0, p)
        row = a[model.V]
        v_ddot = (row[model.V] * v_dot + row[model.H] * h_dot
                  + row[model.GAMMA] * gamma_dot + row[model.ALPHA] * alpha_dot)
    n_dot = ref.h_d_ddot - gains.k1h * (h_dot - ref.h_d_dot) - gains.k2h * e_h
    h_ddot = v_dot * sg + V * cg * gamma_dot
    n_ddot = ref.h_d_dddot - gains.k1h * (h_ddot - ref.h_d_ddot) - gains.k2h * (h_dot - ref.h_d_dot)
    u_dot = (n_dot - u * v_dot) / V
    u_ddot = (n_ddot - 2.0 * u_dot * v_dot - u * v_ddot) / V
    root = math.sqrt(1.0 - u * u)
    gamma_d_dot = u_dot / root
    gamma_d_ddot = (u_ddot + u * gamma_d_dot * gamma_d_dot) / root
    # tuple.__new__: the named tuple without its interpreted __new__ (a Python frame)
    return tuple.__new__(OuterLoopOutputs, (beta_c, beta, high, throttle_limit, math.asin(u),
                                            gamma_d_dot, gamma_d_ddot, u, 0, e_v, e_h, v_dot,
                                            h_dot))


def advance_integrators(integ: Integrators, out: OuterLoopOutputs, dt: float) -> Integrators:
    """The PI integrators after a sample interval ``dt`` [s] with the errors held.

    Anti-windup (conditional integration): an integrator is frozen while its
    command is limited and its error would drive the command further into the
    limit -- throttle above beta_c_max with e_V < 0 (or below beta_c_min with
    e_V > 0); |arcsin argument| > 1 with e_h pushing it outward.  The signs
    follow from eqs. (7), (8): beta decreases and N decreases as the
    integrals grow.
    """
    int_v, int_h = integ.int_e_V, integ.int_e_h
    if not (out.throttle_limit > 0 and out.e_V < 0.0 or out.throttle_limit < 0 and out.e_V > 0.0):
        int_v += out.e_V * dt
    if not (out.gamma_limit > 0 and out.e_h < 0.0 or out.gamma_limit < 0 and out.e_h > 0.0):
        int_h += out.e_h * dt
    return tuple.__new__(Integrators, (int_v, int_h))   # without the interpreted __new__


# ---------------------------------------------------------------------------
# The model shape of the OuterLoop FMU (fmu_common.adapter)


class Inputs(NamedTuple):
    """The OuterLoop FMU's inputs: :class:`Measurement`, then :class:`Reference`."""

    V: float
    h: float
    gamma: float
    alpha: float
    q: float
    h_d: float
    h_d_dot: float
    h_d_ddot: float
    h_d_dddot: float
    V_d: float
    V_d_dot: float


class Outputs(NamedTuple):
    """The OuterLoop FMU's outputs, Real then Boolean, in its table's order
    (``controllers/hsv_outer_loop_fmu.py``)."""

    beta_c: float
    gamma_d: float
    gamma_d_dot: float
    gamma_d_ddot: float
    gamma_d_time: float     # t of the evaluation
    beta_demand: float
    arcsin_argument: float
    e_V: float
    e_h: float
    int_e_V: float          # the integrators this evaluation used
    int_e_h: float
    V_dot_model: float
    throttle_limited: bool  # throttle_limit != 0
    thrust_high_branch: bool
    gamma_d_limited: bool   # gamma_limit != 0


class OuterLoopParameters(NamedTuple):
    """The outer loop's ``p``: its gains and the vehicle of its model."""

    gains: OuterLoopGains
    vehicle: VehicleParameters


def initial(t0: float, u: Inputs, p: OuterLoopParameters) -> Integrators:
    """The PI integrators start at 0."""
    return Integrators(0.0, 0.0)


def _evaluate(x: Integrators, u: Inputs, p: OuterLoopParameters) -> OuterLoopOutputs:
    # tuple.__new__: the named tuples without their interpreted __new__ (a Python frame)
    return evaluate(tuple.__new__(Measurement, (u.V, u.h, u.gamma, u.alpha, u.q)),
                    tuple.__new__(Reference, (u.h_d, u.h_d_dot, u.h_d_ddot, u.h_d_dddot, u.V_d,
                                              u.V_d_dot)),
                    x, p.gains, p.vehicle)


def _outputs(t: float, x: Integrators, out: OuterLoopOutputs) -> Outputs:
    # tuple.__new__: the named tuple without its interpreted __new__ (a Python frame)
    return tuple.__new__(Outputs, (out.beta_c, out.gamma_d, out.gamma_d_dot, out.gamma_d_ddot, t,
                                   out.beta_demand, out.arcsin_argument, out.e_V, out.e_h,
                                   x.int_e_V, x.int_e_h, out.V_dot_model,
                                   out.throttle_limit != 0, out.thrust_high_branch,
                                   out.gamma_limit != 0))


def sample(t: float, x: Integrators, u: Inputs, p: OuterLoopParameters) -> Outputs:
    """The outputs at ``t`` (:func:`evaluate`) with the integrators ``x``."""
    return _outputs(t, x, _evaluate(x, u, p))


def update(t: float, dt: float, x: Integrators, u: Inputs,
           p: OuterLoopParameters) -> tuple[Integrators, Outputs]:
    """doStep(t, dt): the integrators at ``t + dt`` (:func:`advance_integrators`)
    and the outputs at ``t`` (the sampled-data convention)."""
    out = _evaluate(x, u, p)
    return advance_integrators(x, out, dt), _outputs(t, x, out)

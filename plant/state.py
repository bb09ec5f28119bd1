"""The state and input layout of the vehicle model and its validity envelope.

State vector ``x``::

    x = [V, h, gamma, alpha, q, beta, beta_dot]
         ft/s ft rad  rad  rad/s  1   1/s

Input vector ``u``::

    u = [delta_e, beta_c]
         rad      1

Outside the validity envelope a result is an extrapolation of the
coefficient fits, not a model of the vehicle (``docs/plant.md``).
"""

from __future__ import annotations

import math
from typing import Final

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

# The order of magnitude of each state at the cruise point: the nominals
# of the Model Exchange FMU's continuous states (FMI 2.0: a solver's
# absolute tolerance is its relative tolerance times the nominal).
STATE_NOMINALS: Final = (1.0e4, 1.0e5, 0.1, 0.1, 0.1, 1.0, 1.0)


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

"""The inner loop alone, closed with the plant model (plant.model), gamma_d held.

Sampled-data as in the co-simulation: the controller evaluates at t from the
state at t, the plant integrates [t, t + 0.01 s] with that elevator.  Short
horizons (<= 10 s simulated, about 0.1 s of wall time each).
"""

import math

import numpy as np
from scipy import signal

from controllers import inner_loop, regular_form, smc
from controllers.inner_loop import InnerLoopParameters
from controllers.smc import SlidingModeGains
from plant import model
from plant.model import VehicleParameters

P = VehicleParameters()
TRIM = model.cruise_trim(P)
DT = 0.01
HELD = (0.0, 0.0, 0.0)   # gamma_d, gamma_d_dot, gamma_d_ddot


def perturbed(d_alpha_deg=0.5, d_q=0.01):
    x = list(TRIM.state)
    x[model.ALPHA] += math.radians(d_alpha_deg)
    x[model.Q] += d_q
    return tuple(x)


def rates(x, delta_e, q_dot_disturbance=0.0):
    r = list(model.rates(*x, delta_e, TRIM.beta, P))
    r[model.Q] += q_dot_disturbance
    return r


def rk4(x, delta_e, disturbance, dt):
    """RK4 of the plant with an extra pitch acceleration (a matched perturbation)."""
    def add(a, k, h):
        return tuple(ai + h * ki for ai, ki in zip(a, k))
    k1 = rates(x, delta_e, disturbance)
    k2 = rates(add(x, k1, dt / 2), delta_e, disturbance)
    k3 = rates(add(x, k2, dt / 2), delta_e, disturbance)
    k4 = rates(add(x, k3, dt), delta_e, disturbance)
    return tuple(xi + dt / 6 * (a + 2 * b + 2 * c + d)
                 for xi, a, b, c, d in zip(x, k1, k2, k3, k4))


def sliding_variable_of_state(x, gains):
    fm = regular_form.fast_model(x[model.V], x[model.H], P)
    return smc.sliding_variable(gains, regular_form.errors(fm, x[2], x[3], x[4], HELD))


def simulate(params, x0, seconds, disturbance=None):
    """Rows (t, s, s_dot, e1, e2, e3, delta_e, limited); s_dot is the plant's exact ds/dt at t."""
    x = x0
    rows = []
    for k in range(int(round(seconds / DT))):
        t = k * DT
        out = inner_loop.inner_loop_control(t, *x[:5], *HELD, 0.0, params)
        w = 0.0 if disturbance is None else disturbance(t, out)
        # ds/dt along the plant's vector field with this elevator (V and h move too).
        f = rates(x, out.delta_e, w)
        h = 1e-4
        s_plus = sliding_variable_of_state(tuple(a + h * b for a, b in zip(x, f)), params.gains)
        s_minus = sliding_variable_of_state(tuple(a - h * b for a, b in zip(x, f)), params.gains)
        rows.append((t, out.s, (s_plus - s_minus) / (2 * h), *out.e, out.delta_e,
                     out.elevator_limited))
        x = model.integrate(x, (out.delta_e, TRIM.beta), DT, 0.01, P) if disturbance is None \
            else rk4(x, out.delta_e, w, DT)
    return np.array(rows, dtype=float), x


def test_inner_loop_stabilizes_the_open_loop_unstable_vehicle():
    # Open loop: the short-period mode has a real pole near +0.99 1/s.
    A, _ = model.jacobian(TRIM.state, (TRIM.delta_e, TRIM.beta), P)
    assert max(np.linalg.eigvals(A[2:5, 2:5]).real) > 0.9
    x0 = perturbed()
    rows, x = simulate(InnerLoopParameters(extrapolate_command=False), x0, 10.0)
    e = rows[:, 3:6]
    # On the surface s = 0.5 e1 + 0.5 e2 + e3 = 0 the errors obey
    # e1'' + 0.5 e1' + 0.5 e1 = 0: poles -0.25 +- 0.66j, a decay of exp(-0.25 t).
    start = np.abs(e[:50]).max(axis=0)
    end = np.abs(e[-100:]).max(axis=0)
    assert np.all(end[1:] < 0.3 * start[1:])
    assert abs(x[model.ALPHA] - TRIM.alpha) < 0.2 * math.radians(0.5)
    assert abs(x[model.Q]) < 0.1 * 0.01
    assert not rows[:, 7].any()   # no elevator saturation


def test_s_reaches_the_boundary_layer_in_finite_time_with_s_s_dot_negative_outside():
    gains = SlidingModeGains(phi=1e-4)
    params = InnerLoopParameters(gains=gains, extrapolate_command=False)
    rows, _ = simulate(params, perturbed(1.0, 0.05), 3.0)
    t, s, s_dot = rows[:, 0], rows[:, 1], rows[:, 2]
    assert abs(s[0]) > 20 * gains.phi
    outside = np.abs(s) > gains.phi
    reached = np.argmin(outside)          # first sample inside the layer
    assert reached > 5 and not outside[reached]
    # Reaching law of the Appendix: s s_dot <= -eta1 |s|, so t_reach <= |s0| / eta1.
    assert t[reached] <= abs(s[0]) / gains.eta1
    assert np.all(s[outside] * s_dot[outside] <= -gains.eta1 * np.abs(s[outside]))
    # Once inside, it stays inside.
    assert not outside[reached:].any()


def test_printed_switching_chatters_around_s_zero():
    gains = SlidingModeGains(boundary_layer=False)
    params = InnerLoopParameters(gains=gains, extrapolate_command=False)
    rows, _ = simulate(params, perturbed(1.0, 0.05), 3.0)
    s, delta_e = rows[:, 1], rows[:, 6]
    late = slice(100, None)
    # s stays within one sample's worth of the switching: |s_dot| dt.
    assert np.abs(s[late]).max() < 2 * np.abs(rows[late, 2]).max() * DT
    # The elevator flips by about 2 |u_s| almost every sample (chattering).
    flips = np.abs(np.diff(delta_e[late])) > 0.01
    assert flips.mean() > 0.5


def surface_gain_l1(c1, c2, c3, numerator):
    """L1 norm of the impulse response from s to e_j on the surface dynamics
    c3 e1'' + c2 e1' + c1 e1 = s (numerator [1] for e1, [1, 0] for e2)."""
    t = np.linspace(0.0, 80.0, 80001)
    _, y = signal.impulse(signal.lti(numerator, [c3, c2, c1]), T=t)
    return float(np.sum(np.abs(y)) * (t[1] - t[0]))


def test_a_matched_perturbation_within_bound_16_keeps_e_bounded():
    """Delta f = (0, 0, delta) with |delta| = 0.9 (rho_0 + rho_1 ||e|| + rho_2 |u|), a square
    wave, as a pitch acceleration: s stays in the boundary layer and e stays bounded by
    the surface dynamics' L1 gain times phi."""
    params = InnerLoopParameters(extrapolate_command=False)
    gains = params.gains
    fm = regular_form.fast_model(TRIM.state[0], TRIM.state[1], P)

    def disturbance(t, out):
        bound = (gains.rho_0 + gains.rho_1 * math.sqrt(sum(v * v for v in out.e))
                 + gains.rho_2 * abs(out.delta_e))
        delta = 0.9 * bound * math.copysign(1.0, math.sin(1.3 * t + 0.1))
        return delta / fm.k_lift          # e3_dot = gamma''' gains K_L q_dot

    rows, _ = simulate(params, TRIM.state, 10.0, disturbance)
    s, e1, e2 = rows[:, 1], rows[:, 3], rows[:, 4]
    assert np.abs(s).max() <= gains.phi
    for values, numerator in ((e1, [1.0]), (e2, [1.0, 0.0])):
        bound = surface_gain_l1(gains.c1, gains.c2, gains.c3, numerator) * gains.phi
        assert np.abs(values).max() <= 1.05 * bound + 1e-5
    # The perturbation did act: without it the errors are 100 times smaller.
    quiet, _ = simulate(params, TRIM.state, 10.0)
    assert np.abs(quiet[:, 3]).max() < 0.05 * np.abs(e1).max()

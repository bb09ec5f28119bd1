"""The outer loop's mathematics (controllers.outer_loop), eqs. (6)-(8), against
the plant model (plant.model.rates)."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import place_poles

from controllers import command as cmd
from controllers import outer_loop as ol
from plant import model

GAINS = ol.OuterLoopGains()
P = model.VehicleParameters()
TRIM = model.cruise_trim(P)


def vehicle_variants():
    """The default vehicle, the exponential atmosphere, and every Boolean model option flipped."""
    variants = [P, P.replace(atmosphere="exponential")]
    for f in dataclasses.fields(P):
        if isinstance(getattr(P, f.name), bool):
            variants.append(P.replace(**{f.name: not getattr(P, f.name)}))
    return variants


def v_dot_model(meas, beta, p):
    return model.rates(meas.V, meas.h, meas.gamma, meas.alpha, meas.q, beta, 0.0, 0.0, beta, p)[0]


# (measurement, reference, int_e_V): low-branch and high-branch throttle demands
CASES = [
    (ol.Measurement(15060.0, 110000.0, 0.0, TRIM.alpha, 0.0),
     ol.Reference(110000.0, 0.0, 0.0, 0.0, 15060.0, 0.0), 0.0),
    (ol.Measurement(15000.0, 110300.0, 0.012, 0.05, 0.002),
     ol.Reference(110000.0, 20.0, 0.1, 0.0, 15060.0, 0.3), 35.0),
    (ol.Measurement(14000.0, 109000.0, -0.02, 0.08, -0.01),
     ol.Reference(110000.0, 0.0, 0.0, 0.0, 14050.0, 0.0), -400.0),
    (ol.Measurement(15100.0, 111000.0, 0.03, 0.02, 0.0),
     ol.Reference(110000.0, 0.0, 0.0, 0.0, 15060.0, 20.0), 0.0),
]


@pytest.mark.parametrize("p", vehicle_variants(), ids=lambda p: "variant")
def test_eq7_gives_the_commanded_acceleration_on_both_branches(p):
    seen = set()
    for meas, ref, int_e_v in CASES:
        for v_dot_wanted_extra in (0.0, 5.0, 25.0, 1e3):
            ref_k = ref._replace(V_d_dot=ref.V_d_dot + v_dot_wanted_extra)
            beta, high = ol.throttle_demand(meas, ref_k, int_e_v, GAINS, p)
            wanted = ref_k.V_d_dot - GAINS.k1V * (meas.V - ref_k.V_d) - GAINS.k2V * int_e_v
            assert high == (beta > 1.0)
            got = v_dot_model(meas, beta, p)
            assert got == pytest.approx(wanted, rel=1e-12, abs=1e-12 * max(1.0, abs(beta)))
            if high:
                # the lower branch's formula would give a beta the model maps elsewhere
                f_low, g_low = ol.velocity_affine_form(meas.V, meas.h, meas.gamma, meas.alpha,
                                                       False, p)
                beta_low = (wanted - f_low) / g_low
                assert beta_low > 1.0
                assert abs(v_dot_model(meas, beta_low, p) - wanted) > 1e-3 * abs(wanted - f_low)
            seen.add(high)
    assert seen == {False, True}


@pytest.mark.parametrize("p", vehicle_variants(), ids=lambda p: "variant")
def test_affine_form_matches_the_model(p):
    for meas, _, _ in CASES:
        for high, betas in ((False, (0.0, 0.4, 1.0)), (True, (1.0 + 1e-9, 1.7, 2.0, 4.0))):
            f_v, g_v = ol.velocity_affine_form(meas.V, meas.h, meas.gamma, meas.alpha, high, p)
            assert g_v > 0
            for b in betas:
                assert f_v + g_v * b == pytest.approx(v_dot_model(meas, b, p), rel=1e-12, abs=1e-12)


def test_eq8_gives_the_commanded_climb_rate():
    for meas, ref, _ in CASES:
        for int_e_h in (0.0, 300.0, -2500.0):
            out = ol.evaluate(meas, ref, ol.Integrators(0.0, int_e_h), GAINS, P)
            e_h = meas.h - ref.h_d
            wanted = ref.h_d_dot - GAINS.k1h * e_h - GAINS.k2h * int_e_h
            assert meas.V * math.sin(out.gamma_d) == pytest.approx(wanted, rel=1e-13, abs=1e-12)
            assert out.gamma_limit == 0 and out.e_h == e_h


def test_trim_is_an_equilibrium_of_the_outer_loop():
    meas, ref, _ = CASES[0]
    out = ol.evaluate(meas, ref, ol.Integrators(), GAINS, P)
    assert out.beta_c == pytest.approx(TRIM.beta, rel=1e-10)
    assert (out.gamma_d, out.gamma_d_dot) == (0.0, 0.0)
    assert abs(out.gamma_d_ddot) < 1e-15 and abs(out.V_dot_model) < 1e-12


def test_throttle_limits_and_anti_windup():
    meas = ol.Measurement(14000.0, 110000.0, 0.0, TRIM.alpha, 0.0)
    ref = ol.Reference(110000.0, 0.0, 0.0, 0.0, 15060.0, 0.0)     # far too slow: full throttle
    out = ol.evaluate(meas, ref, ol.Integrators(), GAINS, P)
    assert out.beta_demand > P.beta_c_max and out.beta_c == P.beta_c_max
    assert out.throttle_limit == 1 and out.thrust_high_branch
    assert out.V_dot_model == pytest.approx(v_dot_model(meas, P.beta_c_max, P), rel=1e-15)
    frozen = ol.advance_integrators(ol.Integrators(5.0, 7.0), out, 0.05)
    assert frozen.int_e_V == 5.0                       # e_V < 0 would push further up
    assert frozen.int_e_h == 7.0 + out.e_h * 0.05
    # far too fast: idle; the integrator is held while e_V > 0 pushes further down ...
    out = ol.evaluate(meas._replace(V=16500.0), ref, ol.Integrators(), GAINS, P)
    assert out.beta_c == P.beta_c_min and out.throttle_limit == -1
    assert ol.advance_integrators(ol.Integrators(5.0, 0.0), out, 0.05).int_e_V == 5.0
    # ... but integrates when the error leads out of the limit
    out = ol.evaluate(meas, ref, ol.Integrators(int_e_V=1e5), GAINS, P)
    assert out.throttle_limit == -1 and out.e_V < 0
    assert ol.advance_integrators(ol.Integrators(1e5, 0.0), out, 0.05).int_e_V == 1e5 + out.e_V * 0.05


def test_climb_rate_faster_than_V_saturates_the_arcsin_and_holds_the_integrator():
    meas = ol.Measurement(15060.0, 110000.0, 0.0, TRIM.alpha, 0.0)
    ref = ol.Reference(112000.0, 20000.0, 0.0, 0.0, 15060.0, 0.0)   # 20,000 ft/s > V
    out = ol.evaluate(meas, ref, ol.Integrators(), GAINS, P)
    assert out.gamma_limit == 1 and out.arcsin_argument > 1
    assert (out.gamma_d, out.gamma_d_dot, out.gamma_d_ddot) == (math.pi / 2, 0.0, 0.0)
    assert ol.advance_integrators(ol.Integrators(0.0, 3.0), out, 0.05).int_e_h == 3.0
    down = ol.evaluate(meas, ref._replace(h_d_dot=-20000.0), ol.Integrators(), GAINS, P)
    assert down.gamma_limit == -1 and down.gamma_d == -math.pi / 2


@pytest.mark.parametrize("meas, ref, words", [
    (ol.Measurement(float("nan"), 110000.0, 0.0, 0.03, 0.0), None, "V = nan"),
    (ol.Measurement(500.0, 110000.0, 0.0, 0.03, 0.0), None, "V = 500.0"),
    (ol.Measurement(15060.0, -5.0, 0.0, 0.03, 0.0), None, "h = -5.0"),
    (ol.Measurement(15060.0, 110000.0, 0.0, 0.5, 0.0), None, "alpha = 0.5"),
    (None, ol.Reference(110000.0, float("inf"), 0.0, 0.0, 15060.0, 0.0), "h_d_dot = inf"),
])
def test_bad_inputs_are_refused_by_name(meas, ref, words):
    meas = meas or CASES[0][0]
    ref = ref or CASES[0][1]
    with pytest.raises(ValueError, match=words):
        ol.evaluate(meas, ref, ol.Integrators(), GAINS, P)


@pytest.mark.parametrize("cls", [ol.Reference, ol.Integrators])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_every_non_finite_reference_or_integrator_is_refused_by_name(cls, bad):
    """Each field of both classes, through the fast check and the named refusal."""
    ref, integ = CASES[0][1], ol.Integrators(1.0, 2.0)
    for name in cls._fields:
        changed = (ref if cls is ol.Reference else integ)._replace(**{name: bad})
        args = (changed, integ) if cls is ol.Reference else (ref, changed)
        with pytest.raises(ValueError, match=rf"^{name} = {bad!r} is not finite$"):
            ol.evaluate(CASES[0][0], *args, GAINS, P)


def test_negative_gain_is_refused():
    with pytest.raises(ValueError, match="k2h = -0.003"):
        ol.OuterLoopGains(k2h=-0.003)


# ---------------------------------------------------------------------------
# Derivatives of gamma_d along a closed-loop trajectory

# Stand-in for the inner loop: state feedback on the fast subsystem (gamma,
# alpha, q) of the model linearized at trim, poles at -2, -3, -4 rad/s,
# regulating gamma to gamma_d.  The engine (eq. 21) is bypassed, beta = beta_c,
# which is what eq. (7) assumes.  Integrators are continuous states.
_A, _B = model.jacobian(TRIM.state, (TRIM.delta_e, TRIM.beta), P)
_FAST = [model.GAMMA, model.ALPHA, model.Q]
K_FAST = place_poles(_A[np.ix_(_FAST, _FAST)], _B[_FAST, :1], [-2.0, -3.0, -4.0]).gain_matrix[0]


def closed_loop(cp, V0, t_end, dt=0.01):
    """RK4 on y = [V, h, gamma, alpha, q, int e_V, int e_h] from rest at trim (V0 aside).

    Returns the outer loop's outputs, the commands and y at t = 0, dt, ..., t_end.
    """
    state0 = cmd.initial_state(0.0, cp)

    def evaluate(t, y):
        c = cmd.outputs(cmd.advance(state0, 0.0, t, cp), t, cp)
        ref = ol.Reference(c.h_d, c.h_d_dot, c.h_d_ddot, c.h_d_dddot, c.V_d, c.V_d_dot)
        out = ol.evaluate(ol.Measurement(*y[:5]), ref, ol.Integrators(y[5], y[6]), GAINS, P)
        return out, c

    def f(t, y):
        out, _ = evaluate(t, y)
        delta_e = TRIM.delta_e - K_FAST @ (y[2] - out.gamma_d, y[3] - TRIM.alpha, y[4])
        r = model.rates(*y[:5], out.beta_c, 0.0, delta_e, out.beta_c, P)
        return np.array([*r[:5], out.e_V, out.e_h])

    y = np.array([V0, 110000.0, 0.0, TRIM.alpha, 0.0, 0.0, 0.0])
    outs, refs, states = [], [], []
    n = round(t_end / dt)
    for k in range(n + 1):
        t = k * dt
        out, c = evaluate(t, y)
        outs.append(out)
        refs.append(c)
        states.append(y)
        k1 = f(t, y)
        k2 = f(t + dt / 2, y + dt / 2 * k1)
        k3 = f(t + dt / 2, y + dt / 2 * k2)
        k4 = f(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return outs, refs, np.array(states)


def derivative(x, dt):
    """Fourth-order central difference of samples x (interior points only)."""
    x = np.asarray(x)
    return (x[:-4] - 8 * x[1:-3] + 8 * x[3:-1] - x[4:]) / (12 * dt)


# A 200 ft altitude step at t = 0 through the filter.  (The paper's 2000 ft
# asks |alpha| near 0.33 rad of this crude stand-in, which then saturates the
# throttle with drag: docs/outer-loop.md.)
STEP_AT_0 = dict(h_shape=cmd.SHAPE_STEP, h_step_time=0.0, h_amplitude=200.0,
                 filter_starts_at_command=False, h_d0=110000.0)


def fd_errors(outs, dt, first, last):
    g = [o.gamma_d for o in outs]
    gd = np.array([o.gamma_d_dot for o in outs])
    gdd = np.array([o.gamma_d_ddot for o in outs])
    sl = slice(first + 2, last - 2)
    err1 = derivative(g[first:last], dt) - gd[sl]
    err2 = derivative(gd[first:last], dt) - gdd[sl]
    return err1, err2, gd[sl], gdd[sl]


def test_derivatives_match_finite_differences_along_the_closed_loop():
    # altitude step 110,000 -> 110,200 ft through the filter, V starting 60 ft/s slow
    outs, _, _ = closed_loop(cmd.CommandParameters(**STEP_AT_0), V0=15000.0, t_end=12.0)
    assert not any(o.throttle_limit or o.gamma_limit for o in outs)
    assert max(abs(o.e_V) for o in outs) > 30.0     # the velocity loop is working too
    err1, err2, gd, gdd = fd_errors(outs, 0.01, 5, len(outs))
    assert np.max(np.abs(gd)) > 1e-3 and np.max(np.abs(gdd)) > 1e-3
    assert np.max(np.abs(err1)) < 1e-8 * np.max(np.abs(gd))
    assert np.max(np.abs(err2)) < 1e-6 * np.max(np.abs(gdd))


def test_derivatives_match_finite_differences_with_the_throttle_limited():
    # 300 ft/s slow: full throttle for the first seconds (V'' from the model's Jacobian)
    outs, _, _ = closed_loop(cmd.CommandParameters(**STEP_AT_0), V0=14760.0, t_end=3.0)
    assert all(o.throttle_limit == 1 for o in outs)
    err1, err2, gd, gdd = fd_errors(outs, 0.01, 5, len(outs))
    assert np.max(np.abs(err1)) < 1e-8 * np.max(np.abs(gd))
    assert np.max(np.abs(err2)) < 1e-6 * np.max(np.abs(gdd))


def test_neglected_velocity_command_curvature_stays_within_its_documented_bound():
    # A filtered velocity step: V_d'' is not an input, so gamma_d'' misses
    # u V_d'' / (V sqrt(1 - u^2)) (docs/outer-loop.md); that bound must hold.
    cp = cmd.CommandParameters(**STEP_AT_0, V_step=100.0, V_step_time=0.5)
    outs, refs, y = closed_loop(cp, V0=15060.0, t_end=12.0)
    assert not any(o.throttle_limit or o.gamma_limit for o in outs)
    first = 60                        # from t = 0.6 s, after the kink of V_d'' at the step
    err1, err2, gd, gdd = fd_errors(outs, 0.01, first, len(outs))
    assert np.max(np.abs(err1)) < 1e-8 * np.max(np.abs(gd))
    tau = cp.tau_V
    u = np.array([o.arcsin_argument for o in outs])
    v_d_ddot = np.array([(c.V_c - c.V_d - 2 * tau * c.V_d_dot) / tau**2 for c in refs])
    bound = (np.abs(u * v_d_ddot) / (y[:, 0] * np.sqrt(1 - u**2)))[first + 2:-2]
    assert np.max(bound) > 1e-4 * np.max(np.abs(gdd))     # the case is not trivial
    assert np.all(np.abs(err2) <= 1.01 * bound + 1e-6 * np.max(np.abs(gdd)))
    assert np.all(np.abs(err2) >= 0.99 * bound - 1e-6 * np.max(np.abs(gdd)))  # and it is that term
    assert np.max(np.abs(err2)) < 1e-2 * np.max(np.abs(gdd))   # small

"""Tests of the inner loop's mathematics: regular form (9)-(12), T-S model
(13)-(14), sliding mode control (17)-(20), command extrapolation.

References are independent of the code under test where possible: the plant
model's equations of motion (plant.model.rates) and finite differences.
"""

import itertools
import math

import numpy as np
import pytest

from controllers import inner_loop, regular_form, smc, ts_fuzzy
from controllers.inner_loop import (PAPER_GAINS, CommandRateEstimator, InnerLoopParameters,
                                    command_at)
from controllers.smc import SlidingModeGains
from controllers.ts_fuzzy import Membership
from plant import model
from plant.model import VehicleParameters

P = VehicleParameters()
V0, H0 = 15060.0, 110000.0
TRIM = model.trim(V0, H0, P)
FM = regular_form.fast_model(V0, H0, P)
MEMBERSHIPS = InnerLoopParameters().memberships
COMMANDS = [(0.0, 0.0, 0.0), (0.03, 0.004, -0.001), (-0.04, -0.006, 0.002)]


def fast_rates(gamma, alpha, q, delta_e):
    """(gamma_dot, alpha_dot, q_dot) of the plant with V, h frozen and no thrust (beta = 0)."""
    r = model.rates(V0, H0, gamma, alpha, q, 0.0, 0.0, delta_e, 0.0, P)
    return np.array([r[model.GAMMA], r[model.ALPHA], r[model.Q]])


def random_states(rng, n):
    for _ in range(n):
        yield (rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.15), rng.uniform(-0.1, 0.1))


# ---------------------------------------------------------------------------- regular form


def test_errors_and_inverse_map_round_trip():
    rng = np.random.default_rng(1)
    for (gamma, alpha, q), y_fd in itertools.product(random_states(rng, 20), COMMANDS):
        e = regular_form.errors(FM, gamma, alpha, q, y_fd)
        assert regular_form.states(FM, e, y_fd) == pytest.approx((gamma, alpha, q), abs=1e-13)


def test_regular_form_matches_the_plant_equations():
    """e2, e3 and e3_dot = a(e) + b u against the plant's rates without thrust (eq. (9))."""
    rng = np.random.default_rng(2)
    for (gamma, alpha, q), y_fd in itertools.product(random_states(rng, 10), COMMANDS):
        delta_e = rng.uniform(-0.3, 0.3)
        x = np.array([gamma, alpha, q])
        f = fast_rates(gamma, alpha, q, delta_e)
        e = regular_form.errors(FM, gamma, alpha, q, y_fd)
        assert e[1] + y_fd[1] == pytest.approx(f[0], rel=1e-12, abs=1e-15)   # gamma_dot
        # e3 = d e2 / dt and e3_dot = d e3 / dt along the plant's vector field (y_fd fixed:
        # its derivatives enter separately and are zero here).
        h = 1e-5

        def along(fun):
            plus = regular_form.errors(FM, *(x + h * f), y_fd)
            minus = regular_form.errors(FM, *(x - h * f), y_fd)
            return (plus[fun] - minus[fun]) / (2 * h)
        assert along(1) == pytest.approx(e[2] + y_fd[2], rel=1e-7, abs=1e-10)
        e3_dot = regular_form.drift(FM, e, y_fd) + regular_form.control_gain(FM) * delta_e
        assert along(2) == pytest.approx(e3_dot, rel=1e-6, abs=1e-9)


def test_control_gain_is_the_elevator_derivative_of_gamma_dddot():
    """b = K_L * d(q_dot)/d(delta_e), the same at every state."""
    dq = (fast_rates(0.01, 0.05, 0.01, 0.1)[2] - fast_rates(0.01, 0.05, 0.01, -0.1)[2]) / 0.2
    assert regular_form.control_gain(FM) == pytest.approx(FM.k_lift * dq, rel=1e-10)
    assert FM.k_lift == pytest.approx(
        0.5 * P.rho0 * V0 ** 2 * P.S * model.CL_ALPHA / (P.m * V0), rel=1e-14)


def test_drift_gradient_against_finite_differences():
    rng = np.random.default_rng(3)
    for _ in range(30):
        e = rng.uniform(-0.012, 0.012, 3)
        y_fd = COMMANDS[rng.integers(3)]
        a, *grad = regular_form.drift_and_gradient(FM, e, y_fd, 0.01)
        assert a == regular_form.drift(FM, e, y_fd, 0.01)
        for j in range(3):
            h = 1e-6
            ep, em = e.copy(), e.copy()
            ep[j] += h
            em[j] -= h
            fd = (regular_form.drift(FM, ep, y_fd, 0.01) - regular_form.drift(FM, em, y_fd, 0.01)) / (2 * h)
            assert grad[j] == pytest.approx(fd, rel=1e-6, abs=1e-9)


# ---------------------------------------------------------------------------- T-S model


@pytest.mark.parametrize("y_fd", COMMANDS)
def test_each_rule_is_the_linearization_at_its_operating_point(y_fd):
    rules = ts_fuzzy.local_models(FM, y_fd, MEMBERSHIPS)
    points = ts_fuzzy.operating_points(MEMBERSHIPS)
    assert len(rules) == 27 and len(set(points)) == 27
    assert set(points) == set(itertools.product((-0.01, 0.0, 0.01), repeat=3))
    h = 1e-6
    for rule, point in zip(rules, points):
        assert rule.point == point
        # Third row of A_i: central differences of the nonlinear a(e) at e_i.
        for j in range(3):
            ep, em = list(point), list(point)
            ep[j] += h
            em[j] -= h
            fd = (regular_form.drift(FM, ep, y_fd) - regular_form.drift(FM, em, y_fd)) / (2 * h)
            assert rule.grad[j] == pytest.approx(fd, rel=1e-6, abs=1e-9)
        # The local model reproduces a(e_i) at its operating point.
        local = sum(g * p for g, p in zip(rule.grad, point)) + rule.d3
        assert local == pytest.approx(regular_form.drift(FM, point, y_fd), rel=1e-12, abs=1e-15)


def test_fast_blend_equals_the_27_rule_blend():
    rng = np.random.default_rng(4)
    for _ in range(40):
        e = rng.uniform(-0.03, 0.03, 3) * rng.choice([0.1, 1.0, 3.0])
        y_fd = COMMANDS[rng.integers(3)]
        fast = ts_fuzzy.ts_model(FM, e, y_fd, MEMBERSHIPS, 0.002)
        ref = ts_fuzzy.blend(ts_fuzzy.rule_weights(e, MEMBERSHIPS),
                             ts_fuzzy.local_models(FM, y_fd, MEMBERSHIPS, 0.002), FM.b)
        assert fast.grad == pytest.approx(ref.grad, rel=1e-10, abs=1e-14)
        assert fast.d3 == pytest.approx(ref.d3, rel=1e-10, abs=1e-14)
        assert fast.b == ref.b


def test_weights_sum_to_one_everywhere():
    rng = np.random.default_rng(5)
    samples = [rng.uniform(-0.01, 0.01, 3) for _ in range(200)]
    samples += [rng.uniform(-1.0, 1.0, 3) * 10.0 ** rng.integers(-8, 4) for _ in range(200)]
    samples += [(1e300, -1e300, 0.0), (0.005, -0.005, 0.0)]
    for e in samples:
        w = ts_fuzzy.rule_weights(e, MEMBERSHIPS)
        assert len(w) == 27
        assert min(w) >= 0.0
        assert sum(w) == pytest.approx(1.0, abs=1e-12)


def test_memberships_as_shipped_divide_the_box_evenly():
    m = MEMBERSHIPS[0]
    assert (m.grid, m.v_bar) == (0.01, 0.005)
    low, zero, high = ts_fuzzy.grades(0.005, m)
    assert zero == pytest.approx(0.5) and high == pytest.approx(0.5)   # crossing at the midpoint
    assert ts_fuzzy.grades(-0.005, m)[0] == pytest.approx(0.5)
    # Each operating point's own set dominates it.
    for level, z in enumerate((-0.01, 0.0, 0.01)):
        w = ts_fuzzy.normalized_grades(z, m)
        assert w[level] == max(w) and w[level] > 0.9


def test_degenerate_memberships_are_refused():
    with pytest.raises(ValueError, match="v_bar"):
        Membership(0.01, -0.005, 100.0, 0.006).check("e1")
    # Sets so narrow that none covers z: a clear error, not a division by zero.
    narrow = Membership(grid=0.01, v_bar=0.5, zeta_bar=1e5, v=1e-6)
    with pytest.raises(ValueError, match="no fuzzy set of e2 covers"):
        ts_fuzzy.normalized_grades(0.01, narrow, "e2")


def blended_error_over_box(y_fd, n=9):
    grid = np.linspace(-0.01, 0.01, n)
    worst = 0.0
    for e in itertools.product(grid, grid, grid):
        ts = ts_fuzzy.ts_model(FM, e, y_fd, MEMBERSHIPS)
        worst = max(worst, abs(ts.drift(e) - regular_form.drift(FM, e, y_fd)))
    return worst


@pytest.mark.parametrize("y_fd", COMMANDS)
def test_blended_model_error_over_the_box_is_bounded(y_fd):
    """Measured: max |a_TS(e) - a(e)| over [-0.01, 0.01]^3 is 2.3e-3..2.6e-3 rad/s^3
    (docs/inner-loop-study.md); the shipped rho_0 = 3e-3 covers it."""
    worst = blended_error_over_box(y_fd)
    assert 1e-4 < worst < SlidingModeGains().rho_0
    # At e = 0 the shipped memberships leave a small bias only.
    ts0 = ts_fuzzy.ts_model(FM, (0.0, 0.0, 0.0), y_fd, MEMBERSHIPS)
    assert abs(ts0.drift((0.0, 0.0, 0.0)) - regular_form.drift(FM, (0.0, 0.0, 0.0), y_fd)) < 2e-4


# ---------------------------------------------------------------------------- sliding mode


def model_at(e, y_fd=(0.0, 0.0, 0.0)):
    return ts_fuzzy.ts_model(FM, e, y_fd, MEMBERSHIPS)


def test_equivalent_control_zeroes_s_dot_of_the_ts_model():
    rng = np.random.default_rng(6)
    gains = SlidingModeGains()
    for _ in range(20):
        e = rng.uniform(-0.01, 0.01, 3)
        ts = model_at(e)
        c = smc.sliding_mode_control(gains, ts, e)
        s_dot = gains.c1 * e[1] + gains.c2 * e[2] + gains.c3 * (ts.drift(e) + ts.b * c.u_eq)
        assert abs(s_dot) < 1e-15
        assert c.s == pytest.approx(0.5 * e[0] + 0.5 * e[1] + e[2], rel=1e-15)


def test_shipped_gains_satisfy_the_condition_and_eta2_is_as_printed():
    gains = SlidingModeGains()
    e = (0.002, -0.001, 0.0005)
    ts = model_at(e)
    c = smc.sliding_mode_control(gains, ts, e)
    cb = gains.c3 * FM.b
    norm_c = math.sqrt(0.5 ** 2 + 0.5 ** 2 + 1.0)
    kappa = gains.k * norm_c / cb
    assert c.kappa == pytest.approx(kappa, rel=1e-14) and kappa < 1 and gains.rho_2 <= gains.k
    assert c.condition_holds
    ae = np.array([e[1], e[2], ts.grad @ np.array(e)])
    norm_e = np.linalg.norm(e)
    eta2 = kappa / (1 - kappa) * (gains.eta1 + norm_c * (np.linalg.norm(ae) + abs(ts.d3)
                                                        + gains.rho_0 + gains.rho_1 * norm_e))
    assert c.eta2 == pytest.approx(eta2, rel=1e-12)
    sat = max(-1.0, min(1.0, c.s / gains.phi))
    u_s = -(gains.eta1 + eta2 + norm_c * (gains.rho_0 + gains.rho_1 * norm_e)) / cb * sat
    assert c.u_s == pytest.approx(u_s, rel=1e-12)


def test_paper_constants_fail_the_paper_condition():
    """rho_2 <= k <= 1/(||[CB]^-1|| ||C||): with b = 0.145 1/s^3 the bound is 0.118 < k = 0.5."""
    e = (0.001, 0.0, 0.0)
    ts = model_at(e)
    bound = FM.b / math.sqrt(1.5)
    assert bound == pytest.approx(0.1183, abs=1e-4)
    zero = smc.sliding_mode_control(PAPER_GAINS, ts, e)
    assert not zero.condition_holds and zero.kappa == pytest.approx(0.5 / bound, rel=1e-12)
    assert zero.eta2 == 0.0
    printed = smc.sliding_mode_control(
        SlidingModeGains(**{**PAPER_GAINS.__dict__, "policy": smc.POLICY_PRINTED}), ts, e)
    assert printed.eta2 < 0.0
    # As printed, eta2 outweighs the rest: the switching term pushes s away from 0.
    gain = PAPER_GAINS.eta1 + printed.eta2 + PAPER_GAINS.norm_c * (
        PAPER_GAINS.rho_0 + PAPER_GAINS.rho_1 * np.linalg.norm(e))
    assert gain < 0.0 and printed.s > 0.0 and printed.u_s > 0.0
    with pytest.raises(ValueError, match="gain condition .* fails"):
        smc.sliding_mode_control(
            SlidingModeGains(**{**PAPER_GAINS.__dict__, "policy": smc.POLICY_FAIL}), ts, e)


def test_rho2_above_k_fails_the_condition():
    gains = SlidingModeGains(k=0.01, rho_2=0.02)
    c = smc.sliding_mode_control(gains, model_at((0.0, 0.0, 0.0)), (0.0, 0.0, 0.0))
    assert c.kappa < 1 and not c.condition_holds and c.eta2 > 0.0


def test_reaching_condition_holds_against_the_worst_matched_perturbation():
    """The Appendix: s s_dot <= -eta1 |s| for every Delta f within (16), printed switching."""
    rng = np.random.default_rng(7)
    gains = SlidingModeGains(boundary_layer=False)
    for _ in range(200):
        e = rng.uniform(-0.01, 0.01, 3)
        y_fd = COMMANDS[rng.integers(3)]
        ts = ts_fuzzy.ts_model(FM, e, y_fd, MEMBERSHIPS)
        c = smc.sliding_mode_control(gains, ts, e)
        u = c.u_eq + c.u_s
        bound = gains.rho_0 + gains.rho_1 * np.linalg.norm(e) + gains.rho_2 * abs(u)
        worst = bound * math.copysign(1.0, c.s)    # matched: Delta f = (0, 0, +-bound)
        s_dot = (gains.c1 * e[1] + gains.c2 * e[2]
                 + gains.c3 * (ts.drift(e) + ts.b * u + worst))
        assert c.s * s_dot <= -gains.eta1 * abs(c.s) * (1 - 1e-9)


def test_switching_functions():
    printed = SlidingModeGains(boundary_layer=False)
    assert [smc.switching(printed, s) for s in (-1e-9, 0.0, 1e-9)] == [-1.0, 0.0, 1.0]
    layer = SlidingModeGains(phi=0.01)
    assert [smc.switching(layer, s) for s in (-0.05, -0.005, 0.0, 0.005, 0.05)] == \
        [-1.0, -0.5, 0.0, 0.5, 1.0]


@pytest.mark.parametrize("change, fragment", [
    ({"c1": 0.0}, "c1 = 0.0 must be a positive"),
    ({"phi": float("nan")}, "phi = nan"),
    ({"rho_2": -1.0}, "rho_2"),
    ({"policy": 7}, "gain-condition policy = 7"),
])
def test_bad_gains_are_refused(change, fragment):
    with pytest.raises(ValueError, match=fragment.replace("(", r"\(")):
        SlidingModeGains(**change)


# ---------------------------------------------------------------------------- command


def test_command_extrapolation_is_the_taylor_polynomial():
    g = command_at(10.04, 0.02, 0.003, -0.001, 10.0)
    tau = 0.04
    assert g == pytest.approx((0.02 + 0.003 * tau - 0.0005 * tau ** 2, 0.003 - 0.001 * tau, -0.001),
                              rel=1e-15)
    j = command_at(10.04, 0.02, 0.003, -0.001, 10.0, gamma_d_dddot=0.5)
    assert j[2] == pytest.approx(-0.001 + 0.5 * tau)
    assert j[0] - g[0] == pytest.approx(0.5 * tau ** 3 / 6)
    # Off: held as is, gamma_d_time ignored.
    assert command_at(500.0, 0.02, 0.003, -0.001, 0.0, extrapolate=False) == (0.02, 0.003, -0.001)


def test_stale_command_is_refused():
    with pytest.raises(ValueError, match="stale.*gamma_d_time = 0.0 s at t = 1.5 s"):
        command_at(1.5, 0.0, 0.0, 0.0, 0.0, max_age=1.0)
    assert command_at(0.999, 0.0, 1.0, 0.0, 0.0, max_age=1.0)[0] == pytest.approx(0.999)


def test_command_rate_estimator():
    est = CommandRateEstimator()
    assert est.update(0.0, 0.001) == 0.0
    assert est.update(0.0, 0.001) == 0.0
    assert est.update(0.05, 0.002) == pytest.approx(0.02)
    assert est.update(0.05, 0.002) == pytest.approx(0.02)   # same sample, held
    with pytest.raises(ValueError, match="went backwards"):
        est.update(0.04, 0.0)


# ---------------------------------------------------------------------------- whole loop


def test_inner_loop_at_trim_gives_the_trim_elevator():
    """At trim with gamma_d = 0 the errors are small; the equivalent control is near the trim elevator."""
    params = InnerLoopParameters(extrapolate_command=False)
    x = TRIM.state
    out = inner_loop.inner_loop_control(0.0, *x[:5], 0.0, 0.0, 0.0, 0.0, params)
    assert max(abs(v) for v in out.e) < 1e-5            # the thrust term the nominal model neglects
    assert out.delta_e == pytest.approx(TRIM.delta_e, abs=2e-3)
    assert not out.elevator_limited and not out.gain_condition_failed
    # the flat outputs are the pieces of eqs. (10)-(20), exactly
    fm = regular_form.fast_model(x[0], x[1], params.vehicle)
    e = regular_form.errors(fm, x[2], x[3], x[4], out.command)
    ts = ts_fuzzy.ts_model(fm, e, out.command, params.memberships)
    c = smc.sliding_mode_control(params.gains, ts, e)
    assert out.e == e and (out.s, out.u_eq, out.u_s, out.eta2, out.kappa) == (c.s, c.u_eq, c.u_s,
                                                                    c.eta2, c.kappa)
    assert out.model_error == ts.drift(e) - out.drift and out.b == ts.b


def test_inner_loop_refuses_invalid_measurements():
    params = InnerLoopParameters(extrapolate_command=False)
    with pytest.raises(ValueError, match="measured state: alpha = 0.5"):
        inner_loop.inner_loop_control(0.0, V0, H0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, params)
    with pytest.raises(ValueError, match="measured state: q = nan"):
        inner_loop.inner_loop_control(0.0, V0, H0, 0.0, 0.03, math.nan, 0.0, 0.0, 0.0, 0.0, params)


def test_inner_loop_parameters_are_validated():
    with pytest.raises(ValueError, match="max_command_age"):
        InnerLoopParameters(max_command_age=0.0)
    with pytest.raises(ValueError, match="estimate_gamma_d_dddot needs extrapolate_command"):
        InnerLoopParameters(extrapolate_command=False, estimate_gamma_d_dddot=True)


def test_regular_form_follows_the_slow_states_and_the_atmosphere():
    """Rebuilt at other (V, h) with the exponential atmosphere: e2 is still the plant's gamma_dot."""
    p = VehicleParameters(atmosphere="exponential")
    V, h = 14000.0, 118000.0
    fm = regular_form.fast_model(V, h, p)
    assert fm.k_lift == pytest.approx(0.5 * model.air_density(h, p) * V * p.S * model.CL_ALPHA / p.m,
                                      rel=1e-14)
    gamma, alpha, q = 0.02, 0.04, 0.003
    e = regular_form.errors(fm, gamma, alpha, q, (0.0, 0.0, 0.0))
    r = model.rates(V, h, gamma, alpha, q, 0.0, 0.0, 0.0, 0.0, p)
    assert e[1] == pytest.approx(r[model.GAMMA], rel=1e-12)
    assert fm.b < FM.b          # thinner air, slower: less elevator authority

"""The command generator's mathematics (controllers.command): raw commands,
the exact filter propagation, step-size independence, parameter checks."""


import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from controllers import command as cmd
from helpers import analytic_step

# h_d/h_c = 1/((s+1)^2 (3s+1)) = 1/(3 s^3 + 7 s^2 + 5 s + 1), companion form.
A_FILTER = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1 / 3, -5 / 3, -7 / 3]])
B_FILTER = np.array([0.0, 0.0, 1 / 3])


def test_analytic_step_response_is_that_of_the_transfer_function():
    # guard the reference itself against an independent computation (scipy.signal)
    t = np.linspace(0, 30, 301)
    _, y_ref = scipy.signal.step(([1.0], [3.0, 7.0, 5.0, 1.0]), T=t)
    assert np.max(np.abs(analytic_step(t)[0] - y_ref)) < 1e-9


@pytest.mark.parametrize("dt", [0.0, 0.01, 0.05, 0.37, 5.0, 60.0])
def test_filter_propagation_equals_matrix_exponential(dt):
    rng = np.random.default_rng(int(dt * 100))
    for _ in range(5):
        x = rng.normal(size=3) * [1000.0, 100.0, 10.0] + [110000.0, 0.0, 0.0]
        u = 110000.0 + rng.normal() * 2000.0
        e = scipy.linalg.expm(A_FILTER * dt)
        ref = e @ x + np.linalg.solve(A_FILTER, (e - np.eye(3)) @ B_FILTER) * u
        got = cmd.altitude_filter_propagate(*x, u, dt)
        assert np.allclose(got, ref, rtol=0, atol=1e-9 * max(1.0, np.abs(ref).max()))


def test_filter_jerk_is_the_third_state_derivative():
    x, u = (110500.0, 40.0, -3.0), 112000.0
    jerk = cmd.altitude_filter_jerk(*x, u)
    h = 1e-4
    plus = cmd.altitude_filter_propagate(*x, u, h)
    minus_ = cmd.altitude_filter_propagate(*x, u, -h)  # the closed form also runs backwards
    assert jerk == pytest.approx((plus[2] - minus_[2]) / (2 * h), rel=1e-7)
    assert (A_FILTER @ x + B_FILTER * u)[2] == pytest.approx(jerk, rel=1e-12)


def test_default_square_wave_levels_and_edges():
    p = cmd.CommandParameters()
    assert (p.h_base, p.h_amplitude, p.h_period, p.h_start_high) == (110000.0, 2000.0, 100.0, False)
    assert cmd.altitude_command(0.0, p) == 110000.0
    assert cmd.altitude_command(49.999, p) == 110000.0
    assert cmd.altitude_command(50.0, p) == 112000.0
    assert cmd.altitude_command(99.999, p) == 112000.0
    assert cmd.altitude_command(100.0, p) == 110000.0
    # accumulated floating-point time still lands on the edge
    assert cmd.altitude_command(sum([0.05] * 1000), p) == 112000.0
    high = p.replace(h_start_high=True)
    assert [cmd.altitude_command(t, high) for t in (0.0, 50.0, 100.0)] == [112000.0, 110000.0, 112000.0]
    assert cmd.edges_inside(0.0, 160.0, p) == [50.0, 100.0, 150.0]
    assert cmd.edges_inside(50.0, 100.0, p) == []  # an edge at a step's end counts at the next


def test_step_shape_and_velocity_step():
    p = cmd.CommandParameters(h_shape=cmd.SHAPE_STEP, h_step_time=3.0, h_amplitude=-500.0,
                              V_step=100.0, V_step_time=7.5)
    assert cmd.altitude_command(2.9, p) == 110000.0
    assert cmd.altitude_command(3.0, p) == 109500.0
    assert cmd.altitude_command(1e5, p) == 109500.0
    assert cmd.velocity_command(7.4, p) == 15060.0
    assert cmd.velocity_command(7.5, p) == 15160.0
    assert cmd.edges_inside(0.0, 10.0, p) == [3.0, 7.5]


def _sample(p, dt, t_end, t0=0.0):
    """Outputs at t0, t0 + dt, ... by repeated exact advance (as the FMU does)."""
    state = cmd.initial_state(t0, p)
    rows = []
    n = round((t_end - t0) / dt)
    for k in range(n + 1):
        t = t0 + k * dt
        rows.append(cmd.outputs(state, t, p))
        state = cmd.advance(state, t, dt, p)
    return rows


@pytest.mark.parametrize("dt", [0.01, 0.05, 0.3, 1.25])
def test_step_response_is_exact_at_any_step_size(dt):
    t_step = 1.234  # inside a step for every dt here
    p = cmd.CommandParameters(h_shape=cmd.SHAPE_STEP, h_step_time=t_step, h_amplitude=2000.0)
    rows = _sample(p, dt, 20.0)
    t = np.array([k * dt for k in range(len(rows))])
    tau = np.clip(t - t_step, 0.0, None)
    y, y1, y2, y3 = (2000.0 * c for c in analytic_step(tau))
    y3 = np.where(t >= t_step, y3, 0.0)
    got = np.array([[r.h_d - 110000.0, r.h_d_dot, r.h_d_ddot, r.h_d_dddot] for r in rows])
    assert np.max(np.abs(got[:, 0] - y)) < 1e-8
    assert np.max(np.abs(got[:, 1] - y1)) < 1e-9
    assert np.max(np.abs(got[:, 2] - y2)) < 1e-9
    assert np.max(np.abs(got[:, 3] - y3)) < 1e-9


def test_square_wave_samples_do_not_depend_on_the_step_size():
    p = cmd.CommandParameters(h_period=7.0, h_start_high=True, V_step=100.0, V_step_time=2.2)
    fine = _sample(p, 0.01, 28.0)    # edges at 3.5, 7, ... fall on samples
    coarse = _sample(p, 0.7, 28.0)   # every 70th fine sample; edges at 3.5, 10.5 inside steps
    for k, row in enumerate(coarse):
        ref = fine[70 * k]
        for name in ("h_c", "h_d", "h_d_dot", "h_d_ddot", "h_d_dddot", "V_d", "V_d_dot"):
            assert getattr(row, name) == pytest.approx(getattr(ref, name), rel=1e-11, abs=1e-9), (k, name)
    # one single long step over several edges gives the same state
    state = cmd.advance(cmd.initial_state(0.0, p), 0.0, 28.0, p)
    assert state.h_d == pytest.approx(fine[-1].h_d, rel=1e-12)
    assert state.h_d_ddot == pytest.approx(fine[-1].h_d_ddot, rel=1e-9, abs=1e-10)


def test_velocity_filter_step_response_and_consistent_derivative():
    tau = 5.0
    p = cmd.CommandParameters(V_step=100.0, V_step_time=0.5, tau_V=tau)
    rows = _sample(p, 0.05, 40.0)
    t = np.array([k * 0.05 for k in range(len(rows))]) - 0.5
    tp = np.clip(t, 0.0, None)
    v_ref = 15060.0 + 100.0 * (1 - (1 + tp / tau) * np.exp(-tp / tau))
    vdot_ref = 100.0 * tp / tau**2 * np.exp(-tp / tau)
    v = np.array([r.V_d for r in rows])
    vdot = np.array([r.V_d_dot for r in rows])
    assert np.max(np.abs(v - v_ref)) < 1e-9
    assert np.max(np.abs(vdot - vdot_ref)) < 1e-10  # rounding of V_d - V_c near 15,000
    assert max(r.V_c for r in rows) == 15160.0


def test_unfiltered_velocity_step_has_zero_derivative():
    p = cmd.CommandParameters(V_step=100.0, V_step_time=1.0, tau_V=0.0)
    rows = _sample(p, 0.3, 3.0)
    assert [r.V_d for r in rows[:4]] == [15060.0] * 4
    assert all(r.V_d == 15160.0 for r in rows[4:])
    assert all(r.V_d_dot == 0.0 for r in rows)


def test_initial_state_at_rest():
    p = cmd.CommandParameters(h_start_high=True)
    s = cmd.initial_state(0.0, p)
    assert (s.h_d, s.h_d_dot, s.h_d_ddot, s.V_d, s.V_d_dot) == (112000.0, 0, 0, 15060.0, 0)
    # +-2000 ft around the trim altitude: the filter starts at 110,000 ft, h_c at 112,000 ft
    p = cmd.CommandParameters(h_base=108000.0, h_amplitude=4000.0, h_start_high=True,
                              filter_starts_at_command=False, h_d0=110000.0)
    out = cmd.outputs(cmd.initial_state(0.0, p), 0.0, p)
    assert (out.h_c, out.h_d, out.h_d_dot) == (112000.0, 110000.0, 0.0)
    assert out.h_d_dddot == pytest.approx(2000.0 / 3.0)


@pytest.mark.parametrize("changes, words", [
    (dict(h_period=0.0), "h_period"),
    (dict(h_period=float("nan")), "h_period"),
    (dict(h_amplitude=-120000.0), "h_amplitude"),
    (dict(h_base=1000.0, h_amplitude=-2000.0), "h_base + h_amplitude"),
    (dict(h_base=0.0), "h_base"),
    (dict(V_base=10000.0, V_step=-9500.0), "V_base + V_step"),
    (dict(tau_V=-1.0), "tau_V"),
    (dict(h_shape=2), "h_shape"),
    (dict(filter_starts_at_command=False, h_d0=0.0), "h_d0"),
])
def test_bad_parameters_are_refused_by_name(changes, words):
    with pytest.raises(ValueError, match=words.replace("+", r"\+")):
        cmd.CommandParameters(**changes)

"""Tests of the pure vehicle model, plant/model.py (eqs. (1)-(5), (21), trim, Jacobian, RK4)."""

import math

import numpy as np
import pytest

from plant import model
from plant.model import VehicleParameters
from helpers import ROOT, random_states

V_CRUISE, H_CRUISE = model.CRUISE_V, model.CRUISE_H


@pytest.fixture(scope="module")
def cruise_trim():
    return model.trim(V_CRUISE, H_CRUISE, VehicleParameters())


# ---------------------------------------------------------------------------- trim


def test_trim_residual_and_published_values(cruise_trim):
    t = cruise_trim
    assert t.residual < 1e-10
    # Published (paper Sec. 4 and issue 2): alpha close to 0.0312 rad, beta close to 0.176.
    assert t.alpha == pytest.approx(0.0312, abs=1e-4)
    assert t.beta == pytest.approx(0.176, abs=5e-4)
    # Our own figures (docs/plant.md), to catch any change of the equations.
    assert t.alpha == pytest.approx(0.031227272, abs=1e-8)
    assert t.beta == pytest.approx(0.176189337, abs=1e-8)
    assert t.delta_e == pytest.approx(-0.009283177, abs=1e-8)


def test_trim_is_an_equilibrium_of_the_full_state(cruise_trim):
    """At the trim, with beta_c = beta, every derivative of the 7-state model vanishes."""
    t = cruise_trim
    f = model.derivatives(t.state, (t.delta_e, t.beta), VehicleParameters())
    assert np.all(np.abs(f) < 1e-10), f


@pytest.mark.parametrize("V, h, atmosphere", [(14000.0, 105000.0, "exponential"),
                                              (16500.0, 115000.0, "exponential"),
                                              (13000.0, 110000.0, "constant")])
def test_trim_elsewhere(V, h, atmosphere):
    p = VehicleParameters(atmosphere=atmosphere)
    t = model.trim(V, h, p)
    assert t.residual < 1e-10
    f = model.derivatives(t.state, (t.delta_e, t.beta), p)
    assert np.max(np.abs(f)) < 1e-10


def test_exponential_atmosphere_equals_constant_at_its_reference_altitude(cruise_trim):
    p = VehicleParameters(atmosphere="exponential")
    assert model.air_density(H_CRUISE, p) == p.rho0
    t = model.trim(V_CRUISE, H_CRUISE, p)
    assert t.alpha == pytest.approx(cruise_trim.alpha, abs=1e-14)
    # hs = 24,000 ft is the two-point fit through sea-level density 0.002377 slug/ft^3.
    # (hs = 24,006.5 ft exactly; rounded to 24,000 ft it gives 0.1 % more at sea level)
    assert model.air_density(0.0, p) == pytest.approx(0.002377, rel=2e-3)


def test_trim_refuses_non_finite_point():
    with pytest.raises(ValueError, match="not finite"):
        model.trim(float("nan"), H_CRUISE, VehicleParameters())


# ---------------------------------------------------------------------------- Jacobian


def _finite_difference_jacobian(x, u, p):
    """Central differences with a step scaled per state (ft/s, ft, rad, ...)."""
    x = np.asarray(x, dtype=float)
    typical = np.array([1e4, 1e5, 1e-2, 1e-2, 1e-2, 1e-1, 1e-1])
    A = np.zeros((7, 7))
    for j in range(7):
        step = 1e-5 * max(abs(x[j]), typical[j])
        xp, xm = x.copy(), x.copy()
        xp[j] += step
        xm[j] -= step
        A[:, j] = (model.derivatives(xp, u, p) - model.derivatives(xm, u, p)) / (2 * step)
    B = np.zeros((7, 2))
    for j, typ in enumerate((1e-2, 1e-1)):
        step = 1e-5 * max(abs(u[j]), typ)
        up, um = list(u), list(u)
        up[j] += step
        um[j] -= step
        B[:, j] = (model.derivatives(x, up, p) - model.derivatives(x, um, p)) / (2 * step)
    return A, B


JACOBIAN_POINTS = [
    # (state, input, parameters): both thrust branches, both atmospheres, a
    # climbing/pitching state, both C_M signs and both forms of eq. (1).
    ((15060.0, 110000.0, 0.0, 0.0312, 0.0, 0.176, 0.0), (-0.0093, 0.176), {}),
    ((15060.0, 110000.0, 0.02, 0.05, 0.01, 1.4, 0.3), (0.05, 1.5), {}),
    ((14500.0, 104000.0, -0.03, 0.08, -0.02, 0.6, -0.5), (-0.1, 0.4),
     {"atmosphere": "exponential"}),
    ((16000.0, 118000.0, 0.04, -0.05, 0.03, 1.7, 0.2), (0.2, 2.0),
     {"atmosphere": "exponential", "cm_alpha2": model.CM_ALPHA2_LITERATURE}),
    ((13000.0, 95000.0, 0.1, 0.15, -0.05, 0.3, 0.0), (-0.2, 0.3),
     {"eq1_as_printed": True}),
    ((15500.0, 112000.0, -0.02, 0.02, 0.02, 1.2, 0.1), (0.0, 1.2),
     {"eq1_as_printed": True, "atmosphere": "exponential"}),
]


@pytest.mark.parametrize("x, u, changes", JACOBIAN_POINTS)
def test_jacobian_matches_central_differences(x, u, changes):
    p = VehicleParameters(**changes)
    A, B = model.jacobian(x, u, p)
    A_fd, B_fd = _finite_difference_jacobian(x, u, p)
    for analytic, numeric in ((A, A_fd), (B, B_fd)):
        for i in range(analytic.shape[0]):
            row_scale = max(np.max(np.abs(numeric[i])), 1e-300)
            err = np.abs(analytic[i] - numeric[i])
            assert np.all(err <= 1e-6 * np.abs(numeric[i]) + 1e-7 * row_scale), (
                f"row {model.STATE_NAMES[i]}: analytic {analytic[i]} vs FD {numeric[i]}")


def test_jacobian_would_catch_a_wrong_entry():
    """The comparison above is tight enough: a 1e-4 relative error in A[q, alpha] fails it."""
    x, u, _ = JACOBIAN_POINTS[0]
    p = VehicleParameters()
    A, _ = model.jacobian(x, u, p)
    A_fd, _ = _finite_difference_jacobian(x, u, p)
    wrong = A[model.Q, model.ALPHA] * (1 + 1e-4)
    assert abs(wrong - A_fd[model.Q, model.ALPHA]) > 1e-6 * abs(A_fd[model.Q, model.ALPHA]) \
        + 1e-7 * np.max(np.abs(A_fd[model.Q]))


# ---------------------------------------------------------------------------- poles


@pytest.mark.parametrize("cm_alpha2, unstable", [(model.CM_ALPHA2_PAPER, 0.98837),
                                                  (model.CM_ALPHA2_LITERATURE, 0.71483)])
def test_open_loop_has_one_positive_real_pole(cm_alpha2, unstable):
    p = VehicleParameters(cm_alpha2=cm_alpha2)
    t = model.trim(V_CRUISE, H_CRUISE, p)
    A, _ = model.jacobian(t.state, (t.delta_e, t.beta), p)
    poles = np.linalg.eigvals(A)
    positive = poles[poles.real > 1e-6]
    assert len(positive) == 1
    assert abs(positive[0].imag) < 1e-12
    assert positive[0].real == pytest.approx(unstable, abs=1e-5)
    # the engine of eq. (21): zeta = 0.7, omega_n = 20 rad/s
    engine = poles[np.abs(poles.imag) > 1.0]
    assert np.allclose(np.abs(engine), 20.0) and np.allclose(-engine.real / 20.0, 0.7)


def test_cruise_trim_is_bit_for_bit_the_reference():
    """The cruise trim every FMU starts from, to the last bit (as numpy's solve gave it)."""
    t = model.cruise_trim()
    assert [c.hex() for c in t.state] == [
        "0x1.d6a0000000000p+13", "0x1.adb0000000000p+16", "0x0.0p+0", "0x1.ffa0abfdb8d98p-6",
        "0x0.0p+0", "0x1.68d5f47764420p-3", "0x0.0p+0"]
    assert (t.delta_e.hex(), t.beta.hex(), t.residual.hex()) == (
        "-0x1.3030ee84f2f2ap-7", "0x1.68d5f47764420p-3", "0x1.bf647612f3696p-50")
    assert all(type(c) is float for c in (*t.state, t.delta_e, t.beta, t.residual))


# ---------------------------------------------------------------------------- the trim's solve

def _exact_fma(a, b, c):
    """a * b + c in exact rational arithmetic, rounded once; an exact zero has
    IEEE 754's sign (that of a * b + c, a * b being then exactly -c)."""
    from fractions import Fraction
    exact = Fraction(a) * Fraction(b) + Fraction(c)
    if exact == 0:
        return a * b + c
    try:
        return float(exact)
    except OverflowError:
        return math.inf if exact > 0 else -math.inf


def _bits(values):
    return [float(v).hex() for v in values]


def test_fma_rounds_once():
    rng = np.random.default_rng(7)
    tiny = math.ulp(0.0)
    cases = [(1.0 + 2.0**-52, 1.0 - 2.0**-53, -1.0),      # a*b + c cancels: fused keeps the low bits
             (0.1, 10.0, -1.0), (3.0, 1.0 / 3.0, -1.0),
             (1.0 + 2.0**-30, 1.0 + 2.0**-30, 0.0),       # a tie of a plain product's rounding
             (tiny, 0.5, 0.0), (tiny, 0.5, tiny), (2.0**-1000, 2.0**-70, -2.0**-1070),  # subnormal
             (2.0**-537, 2.0**-537, 0.0), (1.5, 2.0**-1074, 0.0),
             (-0.0, 1.0, -0.0), (0.0, -1.0, 0.0), (2.0, 3.0, -6.0), (-2.0, 3.0, 6.0),
             (1e300, 1e10, -1e300), (-1e300, 1e10, 1.0)]                      # beyond the largest double
    for _ in range(3000):
        a, b, c = rng.standard_normal(3) * 10.0 ** rng.uniform(-150, 150, size=3)
        cases.append((float(a), float(b), float(c)))
        cases.append((float(a), float(b), float(-a * b)))        # near-cancellation
    for a, b, c in cases:
        got = model.fma(a, b, c)
        want = _exact_fma(a, b, c)
        assert got.hex() == want.hex(), (a, b, c)
        if hasattr(math, "fma"):                                  # Python 3.13
            assert got.hex() == math.fma(a, b, c).hex(), (a, b, c)
    assert model.fma(-0.0, 1.0, -0.0).hex() == "-0x0.0p+0"
    assert model.fma(0.0, -1.0, 0.0).hex() == "0x0.0p+0"
    assert math.isnan(model.fma(math.inf, 0.0, 1.0)) and model.fma(1.0, 2.0, math.inf) == math.inf


def _random_systems(n, seed):
    """n well-conditioned systems with rows and columns scaled over 12 decades, then small-integer ones."""
    rng = np.random.default_rng(seed)
    found = 0
    while found < n:
        scale = 10.0 ** rng.uniform(-6, 6, size=(3, 1)) * 10.0 ** rng.uniform(-6, 6, size=(1, 3))
        J = rng.standard_normal((3, 3)) * scale
        if np.linalg.cond(J) < 1e12:
            found += 1
            yield J, rng.standard_normal(3) * 10.0 ** rng.uniform(-8, 8, size=3)
    for _ in range(n // 10):   # small integers: exact ties in the pivot search
        yield rng.integers(-3, 4, size=(3, 3)).astype(float), rng.integers(-5, 6, size=3).astype(float)


def test_solve_3x3_is_numpys_solve_bit_for_bit():
    """numpy.linalg.solve (OpenBLAS dgesv, with its FMA kernels) and the pure solve
    agree to the last bit; a plain LU in textbook order differs in most cases."""
    checked = 0
    for J, b in _random_systems(4000, 11):
        try:
            want = np.linalg.solve(J, b)
        except np.linalg.LinAlgError:
            with pytest.raises(ValueError, match="singular 3 x 3 system"):
                model.solve_3x3(tuple(map(tuple, J.tolist())), tuple(b.tolist()))
            continue
        got = model.solve_3x3(tuple(map(tuple, J.tolist())), tuple(b.tolist()))
        assert _bits(got) == _bits(want), (J.tolist(), b.tolist())
        checked += 1
    assert checked >= 4000


def _numpy_trim(V, h, p, tol=1e-12, max_iterations=50):
    """The trim as it was written with numpy (np.linalg.solve); every Newton
    system is also solved by model.solve_3x3 and compared bit for bit."""
    rows = [model.V, model.GAMMA, model.Q]
    alpha, beta, delta_e = 0.03, 0.2, 0.0
    for _ in range(max_iterations):
        x = np.array([V, h, 0.0, alpha, 0.0, beta, 0.0])
        u = (delta_e, beta)
        f = model.derivatives(x, u, p)[rows]
        residual = float(np.max(np.abs(f)))
        if residual < tol:
            return x, float(delta_e), float(beta), residual
        A, B = model.jacobian(x, u, p)
        J = np.column_stack([A[rows, model.ALPHA], A[rows, model.BETA], B[rows, model.DELTA_E]])
        step = np.linalg.solve(J, -f)
        assert _bits(model.solve_3x3(tuple(map(tuple, J.tolist())), tuple((-f).tolist()))) \
            == _bits(step), (V, h, p)
        alpha, beta, delta_e = alpha + step[0], beta + step[1], delta_e + step[2]
    raise AssertionError(f"no trim at {V}, {h}")


def _trim_points():
    """(V, h, VehicleParameters) of the trims the scenarios, campaigns and tests use."""
    from dataclasses import fields

    import campaigns as cmp
    from study.scenario import list_scenarios, load_scenario

    names = {f.name for f in fields(VehicleParameters)}
    points = [(V_CRUISE, H_CRUISE, VehicleParameters()),
              (14000.0, 110000.0, VehicleParameters()), (13000.0, 110000.0, VehicleParameters()),
              (15000.0, 110000.0, VehicleParameters()), (14760.0, 110000.0, VehicleParameters()),
              (14000.0, 105000.0, VehicleParameters(atmosphere="exponential")),
              (16500.0, 115000.0, VehicleParameters(atmosphere="exponential")),
              (V_CRUISE, H_CRUISE, VehicleParameters(cm_alpha2=-0.035)),
              (V_CRUISE, H_CRUISE, VehicleParameters(eq1_as_printed=True)),
              (V_CRUISE, H_CRUISE, VehicleParameters(eq1_as_printed=True, cm_alpha2=-0.035))]
    for path in list_scenarios():
        s = load_scenario(path)
        plant = dict(s.parameters.get("plant", {}))
        V0, h0 = plant.pop("V0", V_CRUISE), plant.pop("h0", H_CRUISE)
        if plant.pop("exponential_atmosphere", False):
            plant["atmosphere"] = "exponential"
        changes = {**s.vehicle, **{k: v for k, v in plant.items() if k in names}}
        points.append((V0, h0, VehicleParameters(**changes)))
    # the Monte Carlo campaigns' plant dispersions, drawn as campaigns.plan draws them
    nominal = VehicleParameters()
    for path in cmp.list_campaigns():
        c = cmp.load_campaign(path)
        if c.kind != "monte_carlo":
            continue
        plant = [d for d in c.dispersions if d.target.component == "plant" and d.target.name in names]
        for i in range(c.runs):
            rng = np.random.default_rng(cmp.run_seed(c.seed, i))
            values = {d.target.name: d.draw(rng, getattr(nominal, d.target.name)) for d in c.dispersions
                      if d in plant}
            points.append((V_CRUISE, H_CRUISE, nominal.replace(**values)))
    return points


def test_trim_equals_the_numpy_trim_bit_for_bit_at_every_trim_point_used():
    points = _trim_points()
    assert len(points) >= 200 + 10
    for V, h, p in points:
        x, delta_e, beta, residual = _numpy_trim(V, h, p)
        t = model.trim(V, h, p)
        assert _bits(t.state) == _bits(x) and _bits((t.delta_e, t.beta, t.residual)) \
            == _bits((delta_e, beta, residual)), (V, h, p)


def test_trim_refuses_a_singular_jacobian_by_name():
    """A vehicle without elevator (ce = 0) cannot balance the moment: the Newton
    system is singular, refused as a ValueError naming the point."""
    with pytest.raises(ValueError, match=r"trim at V = 15060.0 ft/s, h = 110000.0 ft: the Newton "
                                         r"step .* singular 3 x 3 system"):
        model.trim(V_CRUISE, H_CRUISE, VehicleParameters(ce=0.0))


def test_jacobian_arrays_are_the_linearization():
    x = (15000.0, 108000.0, 0.01, 0.04, 0.002, 0.3, 0.1)
    p = VehicleParameters(atmosphere="exponential")
    A, B = model.jacobian(np.array(x), (-0.01, 0.5), p)
    a, b = model.linearization(x, -0.01, p)
    assert A.shape == (7, 7) and B.shape == (7, 2)
    assert A.tobytes() == np.array(a).tobytes() and B.tobytes() == np.array(b).tobytes()
    assert all(type(v) is float for row in a + b for v in row)


# ---------------------------------------------------------------------------- equations


def test_derivatives_is_rates_as_an_array():
    x = (15000.0, 108000.0, 0.01, 0.04, 0.002, 0.3, 0.1)
    u = (-0.01, 0.5)
    p = VehicleParameters(atmosphere="exponential")
    f = model.derivatives(np.array(x), u, p)
    assert isinstance(f, np.ndarray) and f.shape == (7,)
    assert tuple(f) == model.rates(*x, *u, p)


def test_eq1_divides_by_mass_unless_printed_form_requested():
    x = (15060.0, 110000.0, 0.0, 0.0312, 0.0, 0.5, 0.0)
    u = (0.0, 0.5)
    physical = model.rates(*x, *u, VehicleParameters())[model.V]
    printed = model.rates(*x, *u, VehicleParameters(eq1_as_printed=True))[model.V]
    # gamma = 0: the gravity term vanishes, the rest differs by the factor V.
    assert physical == pytest.approx(printed * x[model.V], rel=1e-12)


def test_thrust_law_is_continuous_at_beta_one():
    assert model.thrust_coefficient(1.0) == pytest.approx(model.thrust_coefficient(1.0 + 1e-12),
                                                          abs=1e-12)


# ---------------------------------------------------------------------------- integration


def test_engine_matches_the_exact_step_response_with_fourth_order_error():
    """Eq. (21) is linear and decoupled: its throttle step response is known exactly.

    The integrated beta must approach it, the error falling by about 2^4 per
    halving of the step (RK4), and be below 1e-6 at the default 0.01 s.
    """
    p = VehicleParameters()
    t = model.trim(V_CRUISE, H_CRUISE, p)
    zeta, wn = p.zeta, p.omega_n
    wd = wn * math.sqrt(1 - zeta * zeta)
    b0, bc = t.beta, t.beta + 0.1

    def exact(time):
        return bc - (bc - b0) * math.exp(-zeta * wn * time) * (
            math.cos(wd * time) + zeta / math.sqrt(1 - zeta * zeta) * math.sin(wd * time))

    errors = []
    for h in (0.04, 0.02, 0.01):
        x, err = tuple(t.state), 0.0
        for k in range(25):
            x = model.integrate(x, (t.delta_e, bc), 0.04, h, p)
            err = max(err, abs(x[model.BETA] - exact(0.04 * (k + 1))))
        errors.append(err)
    assert errors[-1] < 1e-6
    for coarse, fine in zip(errors, errors[1:]):
        assert 14.0 < coarse / fine < 20.0


def test_integrate_is_repeated_rk4_steps():
    p = VehicleParameters()
    x = (15060.0, 110000.0, 0.001, 0.032, 0.001, 0.2, 0.0)
    u = (-0.01, 0.3)
    n, h = model.substeps(0.05, 0.01)
    assert (n, h) == (5, 0.01)
    y = x
    for _ in range(n):
        y = model.rk4_step_scalar(y, u[0], u[1], h, p)
    assert model.integrate(x, u, 0.05, 0.01, p) == y
    assert tuple(model.rk4_step(np.array(x), u, h, p)) == model.rk4_step_scalar(x, *u, h, p)


@pytest.mark.parametrize("duration, max_step, expected", [
    (0.1, 0.01, 10), (0.01, 0.01, 1), (0.015, 0.01, 2), (0.3, 0.1, 3), (1e-4, 0.01, 1)])
def test_substeps_are_equal_and_at_most_max_step(duration, max_step, expected):
    n, h = model.substeps(duration, max_step)
    assert n == expected
    assert h <= max_step * (1 + 1e-9) and n * h == pytest.approx(duration, rel=1e-15)


def test_integrate_refuses_a_state_leaving_validity():
    p = VehicleParameters()
    t = model.trim(V_CRUISE, H_CRUISE, p)
    # full nose-down elevator: alpha diverges past the fits' validity in a few seconds
    with pytest.raises(ValueError, match=r"alpha = -?0\.3\d* rad is outside"):
        model.integrate(t.state, (p.delta_e_min, t.beta), 20.0, 0.01, p)
    # diving at 30 deg from 2000 ft: the ground
    x = (15060.0, 2000.0, -math.radians(30), 0.0312, 0.0, 0.176, 0.0)
    with pytest.raises(ValueError, match=r"h = -?\d.* ft is not above the ground"):
        model.integrate(x, (t.delta_e, t.beta), 1.0, 0.01, p)


def test_validity_violation_names_the_variable():
    ok = (15060.0, 110000.0, 0.0, 0.03, 0.0, 0.2, 0.0)
    assert model.validity_violation(ok) is None and model.is_valid(ok)
    for index, value, text in ((model.V, 500.0, "V = 500.0 ft/s"), (model.H, -1.0, "h = -1.0 ft"),
                               (model.ALPHA, 0.5, "alpha = 0.5 rad"),
                               (model.GAMMA, -1.2, "gamma = -1.2 rad"),
                               (model.Q, float("nan"), "q = nan"),
                               (model.BETA_DOT, float("inf"), "beta_dot = inf")):
        x = list(ok)
        x[index] = value
        assert not model.is_valid(x)
        assert text in model.validity_violation(x)


# ---------------------------------------------------------------------------- parameters


@pytest.mark.parametrize("changes, text", [
    ({"m": 0.0}, "m = 0.0 [slug] is outside"),
    ({"m": -9375.0}, "m = -9375.0"),
    ({"Iyy": float("nan")}, "Iyy = nan: must be a finite number"),
    ({"rho0": -1e-5}, "rho0 = -1e-05"),
    ({"omega_n": 0.0}, "omega_n = 0.0"),
    ({"atmosphere": "isa"}, "atmosphere = 'isa'"),
    ({"eq1_as_printed": 1}, "eq1_as_printed = 1"),
    ({"delta_e_min": 0.0, "delta_e_max": 0.0}, "delta_e_min = 0.0 must be below delta_e_max"),
    ({"beta_c_min": 1.0, "beta_c_max": 0.5}, "beta_c_min = 1.0 must be below beta_c_max"),
])
def test_bad_parameters_are_refused_by_name(changes, text):
    with pytest.raises(ValueError) as info:
        VehicleParameters(**changes)
    assert text in str(info.value)


def test_actuator_limits_saturate_and_flag():
    p = VehicleParameters()
    assert model.apply_actuator_limits((0.1, 0.5), p) == ((0.1, 0.5), False, False)
    assert model.apply_actuator_limits((1.0, 3.0), p) == ((p.delta_e_max, 2.0), True, True)
    assert model.apply_actuator_limits((-1.0, -0.2), p) == ((p.delta_e_min, 0.0), True, True)
    assert model.apply_actuator_limits((p.delta_e_max, 2.0), p)[1:] == (False, False)


def test_every_parameter_has_unit_range_description_and_source():
    defaults = VehicleParameters()
    for name, info in model.PARAMETER_INFO.items():
        assert info.unit and info.description and info.source, name
        assert info.minimum <= getattr(defaults, name) <= info.maximum, name


def test_docs_tables_match_the_definitions():
    """docs/plant.md's parameter and interface tables are generated; they must be current."""
    from tooling import doc_tables

    text = doc_tables.DOC.read_text()
    assert doc_tables.render(text) == text, "run: python build.py docs"


def test_the_cruise_point_is_the_papers_and_defined_once():
    """Section 4: Mach 15 at 110,000 ft; every default derives from plant.model."""
    from controllers.command import CommandParameters
    from plant.fmu_interface import MEASURED

    assert (model.CRUISE_V, model.CRUISE_H) == (15060.0, 110000.0)
    t = model.cruise_trim()
    assert t.alpha == model.trim(15060.0, 110000.0, VehicleParameters()).alpha
    c = CommandParameters()
    assert (c.h_base, c.h_d0, c.V_base) == (model.CRUISE_H, model.CRUISE_H, model.CRUISE_V)
    starts = {m[0]: m[3] for m in MEASURED}
    assert (starts["V"], starts["h"]) == (model.CRUISE_V, model.CRUISE_H)
    assert VehicleParameters().h_atm == model.CRUISE_H


# ---------------------------------------------------------------- the Jacobian's structure, the forces' Jacobian


@pytest.mark.parametrize("changes", [{}, {"atmosphere": "exponential"}, {"eq1_as_printed": True}])
def test_rate_dependencies_are_the_structure_of_the_jacobian(changes):
    p = model.VehicleParameters().replace(**changes)
    knowns = model.STATE_NAMES + model.INPUT_NAMES
    seen = [set() for _ in model.STATE_NAMES]
    for x, delta_e in random_states(50):
        a, b = model.linearization(x, delta_e, p)
        for i, row in enumerate(a):
            for j, value in enumerate(row + b[i]):
                if value != 0.0:
                    assert knowns[j] in model.RATE_DEPENDENCIES[i], (model.STATE_NAMES[i], knowns[j])
                    seen[i].add(knowns[j])
    if changes.get("atmosphere") == "exponential":   # every declared one occurs
        assert [tuple(sorted(s)) for s in seen] == [tuple(sorted(d)) for d in model.RATE_DEPENDENCIES]


def test_forces_linearization_agrees_with_central_differences():
    p = model.VehicleParameters(atmosphere="exponential")
    for x, delta_e in random_states(10):
        exact = np.array(model.forces_linearization(x, delta_e, p))
        z = np.array(x + (delta_e,))

        def f(z):
            f_ = model.forces(tuple(z[:7]), z[7], p)
            return np.array([f_.qbar, f_.lift, f_.drag, f_.thrust, f_.pitching_moment])

        for j in range(8):
            step = 1e-6 * max(1.0, abs(z[j]))
            e = np.zeros(8)
            e[j] = step
            difference = (f(z + e) - f(z - e)) / (2 * step)
            # truncation O(step^2 f''') and rounding eps |f| / step
            scale = np.abs(f(z)) / max(1.0, abs(z[j]))
            assert np.all(np.abs(difference - exact[:, j]) <= 1e-6 * scale + 1e-9 * np.abs(exact[:, j])), j


# ---------------------------------------------------------------------------- the modules

PLANT_MATHEMATICS = ("state", "parameters", "equations", "linearization", "integration", "trim")


@pytest.mark.parametrize("name", PLANT_MATHEMATICS)
def test_model_gathers_every_public_name_of_the_plant_modules(name):
    """``from plant import model; model.X`` reaches every public definition, the same object."""
    import ast
    import importlib

    module = importlib.import_module(f"plant.{name}")
    tree = ast.parse((ROOT / "plant" / f"{name}.py").read_text())
    defined = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            defined.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for target in (node.targets if isinstance(node, ast.Assign) else [node.target]):
                defined |= {n.id for n in ast.walk(target) if isinstance(n, ast.Name)}
    public = sorted(n for n in defined if not n.startswith("_"))
    assert public
    missing = [n for n in public if getattr(model, n, None) is not getattr(module, n)]
    assert not missing, f"plant.model does not re-export {missing} of plant/{name}.py"


def test_every_plant_mathematics_module_is_compiled():
    """What the plant FMU's hot path runs is compiled for the FMUs, module by module
    (compiled and interpreted classes of one runtime cannot mix)."""
    from tooling import compiled

    assert {f"plant/{n}.py" for n in PLANT_MATHEMATICS + ("model",)} <= set(compiled.COMPILED_MODULES)

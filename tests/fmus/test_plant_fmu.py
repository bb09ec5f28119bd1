"""Tests of the FMU HypersonicVehicle through fmpy's FMU2Slave (a real FMI host).

The FMU is compared with direct calls of the pure model (plant/model.py), its
FMU state is saved, serialized and restored, and every documented bad input
is checked for its error status and for the logged message naming it.
"""

import math

import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from plant import model
from plant.hsv_plant_fmu import DEFAULT_MAX_STEP
from plant.model import VehicleParameters
from fmi_host import FMI2_ERROR_OR_FATAL, LoggedInstance

STATE_OUTPUTS = model.STATE_NAMES  # V, h, gamma, alpha, q, beta, beta_dot


class Plant(LoggedInstance):
    """A plant instance, initialized on creation unless told otherwise."""

    def __init__(self, unzipped, parameters=None, booleans=None, initialize=True):
        _, md, unzip = unzipped
        super().__init__(md, unzip)
        if initialize:
            self.initialize(parameters, booleans)

    def state(self):
        return tuple(self.get(*STATE_OUTPUTS))


@pytest.fixture
def plant(unzipped_fmus):
    instances = []

    def make(*args, **kwargs):
        instance = Plant(unzipped_fmus["HypersonicVehicle"], *args, **kwargs)
        instances.append(instance)
        return instance
    yield make
    for instance in instances:
        instance.free()


def expect_error(plant_instance, call, *fragments):
    """``call`` fails with an error status, and the first error it logs holds every fragment.

    (pythonfmu logs its own "Fatal py exception encountered" line after ours.)
    """
    before = len(plant_instance.messages)
    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status in FMI2_ERROR_OR_FATAL
    logged = [m for status, m in plant_instance.messages[before:] if status in FMI2_ERROR_OR_FATAL]
    assert logged, "no error message was logged"
    for fragment in fragments:
        assert fragment in logged[0], f"{fragment!r} not in {logged[0]!r}"
    return logged[0]


def input_sequence(n):
    """A varied but deterministic input history, some of it beyond the limits."""
    for k in range(n):
        delta_e = -0.0093 + 0.004 * math.sin(0.7 * k) + (0.5 if 40 <= k < 42 else 0.0)
        beta_c = 0.176 + 0.05 * math.cos(0.3 * k) + (3.0 if 60 <= k < 63 else 0.0)
        yield delta_e, beta_c


# ---------------------------------------------------------------------------- interface


def test_model_description_validates(unzipped_fmus):
    assert validate_fmu(unzipped_fmus["HypersonicVehicle"][0]) == []


def test_initialization_trims_and_publishes_outputs(plant):
    p = plant()
    trim = model.cruise_trim()
    assert p.state() == tuple(trim.state)
    alpha_trim, beta_trim, delta_e_trim = p.get("alpha_trim", "beta_trim", "delta_e_trim")
    assert (alpha_trim, beta_trim, delta_e_trim) == (trim.alpha, trim.beta, trim.delta_e)
    theta, alpha, gamma = p.get("theta", "alpha", "gamma")
    assert theta == alpha + gamma
    assert p.get("max_step") == [DEFAULT_MAX_STEP]


def test_outputs_are_valid_in_initialization_mode(plant):
    """FmuBase initializes provisionally on read: outputs follow the parameters set so far."""
    p = plant(initialize=False)
    p.slave.setupExperiment(startTime=0.0)
    p.slave.enterInitializationMode()
    p.set({"V0": 14000.0})
    params = VehicleParameters()
    trim = model.trim(14000.0, 110000.0, params)
    assert p.state() == tuple(trim.state)
    assert p.get("qbar", "alpha_trim") == [model.forces(trim.state, 0.0, params).qbar, trim.alpha]
    p.slave.exitInitializationMode()
    assert p.state() == tuple(trim.state)


def test_trim_parameters_follow_V0_h0_and_atmosphere(plant):
    p = plant({"V0": 14000.0, "h0": 105000.0}, {"exponential_atmosphere": True})
    trim = model.trim(14000.0, 105000.0, VehicleParameters(atmosphere="exponential"))
    assert p.get("alpha_trim", "beta_trim", "delta_e_trim") == [trim.alpha, trim.beta,
                                                                 trim.delta_e]
    assert p.state() == tuple(trim.state)


def test_without_trim_at_start_the_initial_state_is_as_given(plant):
    p = plant({"alpha0": 0.05, "beta0": 0.3, "gamma0": 0.01, "q0": 0.002},
              {"trim_at_start": False})
    assert p.state() == (15060.0, 110000.0, 0.01, 0.05, 0.002, 0.3, 0.0)


# ---------------------------------------------------------------------------- FMU == model


def _direct(x0, inputs, dt, max_step, p):
    """The pure model at the FMU's steps: limits, then integrate."""
    x, states = tuple(x0), []
    for command in inputs:
        u, _, _ = model.apply_actuator_limits(command, p)
        x = model.integrate(x, u, dt, max_step, p)
        states.append(x)
    return states


@pytest.mark.parametrize("dt, parameters, booleans, changes", [
    (0.01, {}, {}, {}),
    (0.05, {"max_step": 0.02, "cm_alpha2": -0.035}, {"exponential_atmosphere": True},
     {"cm_alpha2": -0.035, "atmosphere": "exponential"}),
    (0.01, {"m": 9000.0}, {"eq1_as_printed": True}, {"m": 9000.0, "eq1_as_printed": True}),
])
def test_fmu_equals_direct_integration_bitwise(plant, dt, parameters, booleans, changes):
    p = plant(parameters, booleans)
    params = VehicleParameters(**changes)
    x0 = p.state()
    inputs = list(input_sequence(80))
    expected = _direct(x0, inputs, dt, parameters.get("max_step", DEFAULT_MAX_STEP), params)
    for command, x in zip(inputs, expected):
        p.set({"delta_e": command[0], "beta_c": command[1]})
        p.step(dt)
        assert p.state() == x


def test_outputs_computed_from_state_and_held_inputs(plant):
    p = plant()
    params = VehicleParameters()
    for command in input_sequence(50):
        p.set({"delta_e": command[0], "beta_c": command[1]})
        p.step(0.01)
    # after a new setReal, without a step: the direct-feedthrough outputs follow
    p.set({"delta_e": 0.01, "beta_c": 0.25})
    x = p.state()
    f = model.forces(x, 0.01, params)
    assert p.get("qbar", "lift", "drag", "thrust", "pitching_moment") == [
        f.qbar, f.lift, f.drag, f.thrust, f.pitching_moment]
    assert p.get("delta_e_applied", "beta_c_applied") == [0.01, 0.25]


# ---------------------------------------------------------------------------- actuator limits


def test_actuator_limit_flags_and_applied_values(plant):
    p = plant()
    params = VehicleParameters()
    assert p.get_bool("elevator_limited", "throttle_limited") == [False, False]
    p.set({"delta_e": 0.5, "beta_c": 3.0})  # above both limits: flagged at once
    assert p.get_bool("elevator_limited", "throttle_limited") == [True, True]
    assert p.get("delta_e_applied", "beta_c_applied") == [params.delta_e_max, params.beta_c_max]
    x0 = p.state()
    p.step(0.01)
    assert p.state() == model.integrate(x0, (params.delta_e_max, params.beta_c_max), 0.01,
                                        DEFAULT_MAX_STEP, params)
    p.set({"delta_e": -0.5, "beta_c": -1.0})
    assert p.get_bool("elevator_limited", "throttle_limited") == [True, True]
    assert p.get("delta_e_applied", "beta_c_applied") == [params.delta_e_min, 0.0]
    p.set({"delta_e": 0.1, "beta_c": 1.0})
    assert p.get_bool("elevator_limited", "throttle_limited") == [False, False]


def test_actuator_limits_are_parameters(plant):
    p = plant({"delta_e_max": 0.05, "beta_c_max": 1.0})
    p.set({"delta_e": 0.06, "beta_c": 0.9})
    assert p.get_bool("elevator_limited", "throttle_limited") == [True, False]
    assert p.get("delta_e_applied") == [0.05]


# ---------------------------------------------------------------------------- communication step


def _run_held(plant, steps, delta_e, beta_c):
    """States at the end of each step of ``steps`` with the inputs held."""
    p = plant()
    p.set({"delta_e": delta_e, "beta_c": beta_c})
    times, states = [], []
    for dt in steps:
        p.step(dt)
        times.append(p.time)
        states.append(p.state())
    return times, states


# Stated tolerance (docs/plant.md): over 2 s with the default max_step, the
# result does not depend on the communication step by more than this; the
# convergence table puts the integration error at max_step = 0.01 s at
# 1e-6 in beta and 1e-11 rad in alpha for a 0.1 throttle step.
COMM_STEP_TOLERANCE = {"V": 1e-5, "h": 1e-6, "gamma": 1e-10, "alpha": 1e-9, "q": 1e-9,
                       "beta": 3e-6, "beta_dot": 3e-4}


def test_results_do_not_depend_on_the_communication_step(plant):
    trim = model.cruise_trim()
    delta_e, beta_c = trim.delta_e - 0.002, trim.beta + 0.1
    fine_t, fine = _run_held(plant, [0.01] * 200, delta_e, beta_c)
    reference = dict(zip((round(t, 9) for t in fine_t), fine))
    # coarse steps, and variable steps (each sum of steps lands on a multiple of 0.01)
    variable = [0.003, 0.007, 0.05, 0.04, 0.001, 0.009, 0.09] * 10
    for steps in ([0.1] * 20, [0.05] * 40, [0.2] * 10, variable):
        times, states = _run_held(plant, steps, delta_e, beta_c)
        compared = 0
        for t, x in zip(times, states):
            key = round(t, 9)
            if key not in reference or t > 2.0 + 1e-9:
                continue
            compared += 1
            for i, name in enumerate(STATE_OUTPUTS):
                assert abs(x[i] - reference[key][i]) <= COMM_STEP_TOLERANCE[name], (
                    f"{name} at t = {t} with steps {steps[:3]}...: {x[i]} vs {reference[key][i]}")
        assert compared >= 8
    # the comparison is not vacuous: the state did move by far more than the tolerance
    assert abs(fine[-1][model.ALPHA] - trim.alpha) > 1e3 * COMM_STEP_TOLERANCE["alpha"]
    assert abs(fine[-1][model.BETA] - trim.beta) > 1e3 * COMM_STEP_TOLERANCE["beta"]


# ---------------------------------------------------------------------------- FMU state


def _continue(p, inputs, dt=0.01):
    out = []
    for command in inputs:
        p.set({"delta_e": command[0], "beta_c": command[1]})
        p.step(dt)
        out.append(p.state() + tuple(p.get("pitching_moment", "theta", "qbar")))
    return out


def test_state_get_set_gives_an_identical_continuation(plant):
    p = plant()
    inputs = list(input_sequence(100))
    _continue(p, inputs[:50])
    saved = p.slave.getFMUstate()
    time_saved = p.time
    first = _continue(p, inputs[50:])
    p.slave.setFMUstate(saved)
    p.time = time_saved
    assert _continue(p, inputs[50:]) == first
    p.slave.freeFMUstate(saved)


def test_serialized_state_restores_into_another_instance(plant):
    """Parameters travel with the state: a default instance continues a m = 9000 run."""
    a = plant({"m": 9000.0, "cm_alpha2": -0.035, "max_step": 0.005},
              {"exponential_atmosphere": True})
    inputs = list(input_sequence(60))
    _continue(a, inputs[:30])
    blob = a.slave.serializeFMUstate(a.slave.getFMUstate())
    expected = _continue(a, inputs[30:])

    b = plant()  # default parameters, initialized
    b.slave.setFMUstate(b.slave.deSerializeFMUstate(blob))
    b.time = 0.3
    assert b.get("m", "cm_alpha2", "max_step") == [9000.0, -0.035, 0.005]
    assert _continue(b, inputs[30:]) == expected

    c = plant(initialize=False)  # only instantiated
    c.slave.setFMUstate(c.slave.deSerializeFMUstate(blob))
    c.time = 0.3
    assert _continue(c, inputs[30:]) == expected


def test_restoring_a_state_rewinds_time(plant):
    p = plant()
    saved = p.slave.getFMUstate()
    _continue(p, list(input_sequence(10)))
    p.slave.setFMUstate(saved)
    p.time = 0.0
    p.step(0.01)  # accepted at t = 0 again
    assert p.time == 0.01


# ---------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("name, value, text", [
    ("delta_e", float("nan"), "input delta_e = nan is not a finite number"),
    ("beta_c", float("inf"), "input beta_c = inf is not a finite number"),
    ("delta_e", float("-inf"), "input delta_e = -inf is not a finite number"),
])
def test_non_finite_input_is_refused(plant, name, value, text):
    p = plant()
    expect_error(p, lambda: p.set({name: value}), text)
    # the instance is failed: no silent continuation
    expect_error(p, lambda: p.step(0.01), "fmi2DoStep is not allowed in state 'error'")


@pytest.mark.parametrize("name, value, text", [
    ("m", 0.0, "parameter m = 0.0 is below its minimum"),
    ("m", -9375.0, "parameter m = -9375.0 is below its minimum"),
    ("Iyy", float("nan"), "parameter Iyy = nan is not a finite number"),
    ("rho0", -1e-5, "parameter rho0 = -1e-05 is below its minimum"),
    ("omega_n", 1e9, "parameter omega_n = 1000000000.0 is above its maximum"),
    ("max_step", 0.0, "parameter max_step = 0.0 is below its minimum"),
    ("V0", 100.0, "parameter V0 = 100.0 is below its minimum"),
    ("alpha0", 0.5, "parameter alpha0 = 0.5 is above its maximum"),
])
def test_parameter_out_of_range_is_refused(plant, name, value, text):
    p = plant(initialize=False)
    p.slave.setupExperiment(startTime=0.0)
    p.slave.enterInitializationMode()
    expect_error(p, lambda: p.set({name: value}), text)


def test_inconsistent_parameters_are_refused_at_initialization(plant):
    p = plant(initialize=False)
    p.slave.setupExperiment(startTime=0.0)
    p.slave.enterInitializationMode()
    p.set({"delta_e_min": 0.0, "delta_e_max": 0.0})
    expect_error(p, p.slave.exitInitializationMode,
                 "delta_e_min = 0.0 must be below delta_e_max = 0.0")


def test_trim_at_start_refuses_a_non_level_start(plant):
    p = plant(initialize=False)
    p.slave.setupExperiment(startTime=0.0)
    p.slave.enterInitializationMode()
    p.set({"gamma0": 0.01})
    expect_error(p, p.slave.exitInitializationMode, "gamma0 = 0.01 rad")


def test_fixed_parameter_after_initialization_is_refused(plant):
    p = plant()
    expect_error(p, lambda: p.set({"S": 3000.0}),
                 "parameter S cannot be set in state 'stepComplete' (it is fixed once "
                 "initialization ends)", "3000.0")


def test_outputs_cannot_be_set(plant):
    p = plant()
    expect_error(p, lambda: p.set({"V": 1.0}), "output V cannot be set")


def test_do_step_before_initialization_is_refused(plant):
    p = plant(initialize=False)
    expect_error(p, lambda: p.step(0.01), "fmi2DoStep is not allowed in state 'instantiated'",
                 "initialization has not ended")


def test_do_step_at_the_wrong_time_is_refused(plant):
    p = plant()
    p.time = 1.0
    expect_error(p, lambda: p.step(0.01), "doStep at t = 1.0 s, but the FMU is at t = 0.0 s")


def test_state_leaving_validity_alpha(plant):
    """Full nose-down elevator: alpha diverges past 20 deg; the error names it."""
    p = plant()
    p.set({"delta_e": -0.349, "beta_c": 0.176})

    def run():
        for _ in range(2000):
            p.step(0.01)
    message = expect_error(p, run, "alpha = -0.3")
    assert "the state leaves the model's validity" in message
    assert "alpha = -0.3" in message and "rad is outside" in message
    last = p.state()
    assert model.is_valid(last)  # the refused step was not committed
    expect_error(p, lambda: p.step(0.01), "state 'error'")


def test_state_leaving_validity_ground(plant):
    p = plant({"h0": 500.0, "gamma0": -0.5}, {"trim_at_start": False})
    message = expect_error(p, lambda: p.step(0.1), "h = -", "ft is not above the ground")
    assert "at t = 0 s" in message
    assert p.get("h") == [500.0]


def test_no_trim_without_trim_at_start_is_a_logged_warning(plant):
    """V0 = 3000 ft/s at 110,000 ft cannot be trimmed; without trim_at_start that is allowed."""
    p = plant({"V0": 3000.0, "alpha0": 0.1}, {"trim_at_start": False})
    assert p.get("alpha_trim", "beta_trim", "delta_e_trim") == [0.0, 0.0, 0.0]
    warnings = [m for status, m in p.messages if status == 1]
    assert any("no trim at V0 = 3000.0" in m for m in warnings)


def test_no_trim_with_trim_at_start_is_an_error(plant):
    p = plant(initialize=False)
    p.slave.setupExperiment(startTime=0.0)
    p.slave.enterInitializationMode()
    p.set({"V0": 3000.0})
    expect_error(p, p.slave.exitInitializationMode, "no trim at V0 = 3000.0")

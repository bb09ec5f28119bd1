"""Tests of the FMU InnerLoop through fmpy's FMU2Slave (a real FMI host).

The FMU is compared with direct calls of controllers.inner_loop, closed with
the HypersonicVehicle FMU, its FMU state is saved and restored, and every
documented bad input is checked for its error status and logged message.
"""

import math

import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from controllers import inner_loop
from controllers.inner_loop import PAPER_GAINS, InnerLoopParameters
from plant import model
from plant.model import VehicleParameters
from fmi_host import FMI2_ERROR_OR_FATAL, FMI2_WARNING, LoggedInstance

MEASURED = ("V", "h", "gamma", "alpha", "q")
COMMAND = ("gamma_d", "gamma_d_dot", "gamma_d_ddot", "gamma_d_time")
OUTPUTS = ("delta_e", "s", "e1", "e2", "e3", "u_eq", "u_s", "eta2", "kappa", "model_error",
           "drift", "b", "gamma_d_dddot_used", "gamma_c", "gamma_c_dot", "gamma_c_ddot")
TRIM = model.cruise_trim()
DT = 0.01


class Instance(LoggedInstance):
    """An InnerLoop or plant instance; steps default to the inner loop's DT."""

    def __init__(self, path, md, unzip):
        super().__init__(md, unzip)

    def step(self, dt=DT):
        super().step(dt)


@pytest.fixture
def make(unzipped_fmus):
    instances = []

    def factory(name="InnerLoop"):
        instance = Instance(*unzipped_fmus[name])
        instances.append(instance)
        return instance
    yield factory
    for instance in instances:
        instance.slave.freeInstance()


def expect_error(instance, call, *fragments):
    """``call`` fails with an error status and a logged message holding every fragment.

    pythonfmu logs its own "Fatal py exception" line after the FMU's message,
    so the message is searched among the errors logged by the call.
    """
    before = len(instance.errors())
    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status in FMI2_ERROR_OR_FATAL
    errors = instance.errors()[before:]
    assert errors, "no error message was logged"
    matching = [m for m in errors if all(f in m for f in fragments)]
    assert matching, f"no logged error holds all of {fragments}: {errors}"
    return matching[0]


def perturbed_state():
    x = list(TRIM.state)
    x[model.ALPHA] += math.radians(0.5)
    x[model.Q] += 0.01
    return tuple(x)


HELD = {"extrapolate_command": False}


# ---------------------------------------------------------------------------- interface


def test_model_description_validates(unzipped_fmus):
    assert validate_fmu(unzipped_fmus["InnerLoop"][0]) == []
    md = unzipped_fmus["InnerLoop"][1]
    variables = {v.name: v for v in md.modelVariables}
    for name in ("c1", "c2", "c3", "eta1", "k", "rho_0", "rho_1", "rho_2", "phi",
                 "v_bar1", "zeta_bar2", "v3", "e1_grid", "delta_e_min", "rho0"):
        assert variables[name].causality == "parameter"
    assert variables["rho0"].unit == "slug/ft3"          # the vehicle's, as in the plant FMU
    assert all(variables[n].unit for n in (*MEASURED, *COMMAND, *OUTPUTS))


def test_initialization_publishes_the_controller_outputs(make):
    fmu = make()
    x = perturbed_state()
    inputs = dict(zip(MEASURED, x[:5]))
    fmu.initialize(booleans=HELD, inputs=inputs)
    out = inner_loop.inner_loop_control(0.0, *x[:5], 0.0, 0.0, 0.0, 0.0,
                                        InnerLoopParameters(extrapolate_command=False))
    assert fmu.get("delta_e", "s", "e1", "e2", "e3") == [out.delta_e, out.s, *out.e]
    assert fmu.get_bool("elevator_limited", "gain_condition_failed") == [False, False]


def closed_loop_fmus(make, x0, steps, inner_reals=None, inner_booleans=None):
    plant = make("HypersonicVehicle")
    plant.initialize(reals={"alpha0": x0[3], "q0": x0[4], "beta0": x0[5]},
                     booleans={"trim_at_start": False}, inputs={"beta_c": TRIM.beta})
    inner = make()
    inner.initialize(reals=inner_reals, booleans={**HELD, **(inner_booleans or {})},
                     inputs=dict(zip(MEASURED, plant.get(*MEASURED))))
    rows = []
    for _ in range(steps):
        inner.set(dict(zip(MEASURED, plant.get(*MEASURED))))
        inner.step()
        delta_e, s, e1 = inner.get("delta_e", "s", "e1")
        plant.set({"delta_e": delta_e})
        plant.step()
        rows.append((delta_e, s, e1))
    return rows, plant, inner


def test_closed_loop_with_the_plant_fmu_equals_the_pure_functions(make):
    """The FMU pair reproduces controllers.inner_loop + plant.model.integrate bit for bit,
    and stabilizes the open-loop unstable vehicle."""
    x0 = perturbed_state()
    steps = 500
    rows, plant, _ = closed_loop_fmus(make, x0, steps)
    params = InnerLoopParameters(extrapolate_command=False)
    p = VehicleParameters()
    x = x0
    for k in range(steps):
        out = inner_loop.inner_loop_control(k * DT, *x[:5], 0.0, 0.0, 0.0, 0.0, params)
        assert rows[k] == (out.delta_e, out.s, out.e[0])
        x = model.integrate(x, (out.delta_e, TRIM.beta), DT, 0.01, p)
    assert tuple(plant.get(*MEASURED)) == pytest.approx(x[:5], rel=1e-12)
    # Stabilized: s is inside the boundary layer, the pitch rate and the angle of
    # attack's excursion are below the initial perturbation.
    assert abs(rows[-1][1]) < InnerLoopParameters().gains.phi
    assert abs(x[model.Q]) < 0.5 * abs(x0[model.Q])
    assert abs(x[model.ALPHA] - TRIM.alpha) < 0.5 * abs(x0[model.ALPHA] - TRIM.alpha)
    # Open loop (trim elevator held) the same perturbation diverges: alpha grows
    # past 5 deg (or out of the model's validity) within the same time.
    x = x0
    for _ in range(steps):
        x = model.integrate(x, (TRIM.delta_e, TRIM.beta), DT, 0.01, p)
        if abs(x[model.ALPHA] - TRIM.alpha) > math.radians(5.0):
            break
    else:
        pytest.fail("the open-loop vehicle did not diverge")


def test_vehicle_parameters_reach_the_nominal_model(make):
    fmu = make()
    fmu.initialize(reals={"ce": 0.02}, booleans=HELD)
    fm = inner_loop.regular_form.fast_model(15060.0, 110000.0, VehicleParameters(ce=0.02))
    assert fmu.get("b") == [fm.b]
    assert fm.b == pytest.approx(0.02 / 0.0292 * inner_loop.regular_form.fast_model(
        15060.0, 110000.0, VehicleParameters()).b, rel=1e-14)


def test_paper_constants_log_the_failed_gain_condition(make):
    fmu = make()
    gains = {n: getattr(PAPER_GAINS, n) for n in ("eta1", "k", "rho_0", "rho_1", "rho_2")}
    fmu.initialize(reals=gains, booleans={**HELD, "boundary_layer": False})
    assert fmu.get_bool("gain_condition_failed") == [True]
    assert fmu.get("eta2") == [0.0] and fmu.get("kappa")[0] > 4.0
    warnings = [m for status, m in fmu.messages if status == FMI2_WARNING]
    assert any("gain condition" in m and "fails" in m and "eta2 = 0" in m for m in warnings)
    n_before = len(fmu.messages)
    for _ in range(5):
        fmu.step()
    assert len(fmu.messages) == n_before        # logged once, not every step
    # Bang-bang: the elevator sits on a deflection limit.
    assert fmu.get_bool("elevator_limited") == [True]


# ---------------------------------------------------------------------------- state


def test_state_save_restore_continues_identically(make):
    fmu = make()
    fmu.initialize(booleans={"estimate_gamma_d_dddot": True},
                   inputs=dict(zip(MEASURED, TRIM.state[:5])))

    def drive(k):
        tc = 0.05 * (k // 5)      # a 0.05 s outer loop's samples
        fmu.set({"gamma_d": 0.01 * math.sin(tc), "gamma_d_dot": 0.01 * math.cos(tc),
                 "gamma_d_ddot": -0.01 * math.sin(tc), "gamma_d_time": tc,
                 "q": 0.001 * math.sin(0.3 * k)})
        fmu.step()
        return tuple(fmu.get(*OUTPUTS)) + tuple(fmu.get_bool("elevator_limited"))

    for k in range(23):
        drive(k)
    state = fmu.slave.getFMUstate()
    serialized = fmu.slave.serializeFMUstate(state)
    t_saved = fmu.time
    first = [drive(k) for k in range(23, 60)]
    assert any(row[OUTPUTS.index("gamma_d_dddot_used")] != 0.0 for row in first)
    fmu.slave.setFMUstate(state)
    fmu.time = t_saved
    assert [drive(k) for k in range(23, 60)] == first
    fmu.slave.setFMUstate(fmu.slave.deSerializeFMUstate(serialized))
    fmu.time = t_saved
    assert [drive(k) for k in range(23, 60)] == first
    fmu.slave.freeFMUstate(state)


# ---------------------------------------------------------------------------- bad input


def test_nan_input_is_refused(make):
    fmu = make()
    fmu.initialize(booleans=HELD)
    expect_error(fmu, lambda: fmu.set({"q": math.nan}), "input q = nan is not a finite number")


def test_measured_state_outside_validity_is_refused(make):
    fmu = make()
    fmu.initialize(booleans=HELD)
    expect_error(fmu, lambda: fmu.set({"alpha": 0.5}), "input alpha = 0.5 is above its maximum")
    fmu2 = make()
    fmu2.initialize(booleans=HELD)
    fmu2.set({"V": 1000.0})      # the input's minimum, but the model needs V > 1000 ft/s
    expect_error(fmu2, fmu2.step, "V = 1000.0 ft/s is below the model's validity")


def test_out_of_range_parameters_are_refused(make):
    fmu = make()
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    expect_error(fmu, lambda: fmu.set({"c1": -1.0}), "parameter c1 = -1.0 is below its minimum")
    fmu2 = make()
    expect_error(fmu2, lambda: fmu2.initialize(reals={"phi": 0.0}),
                 "phi = 0.0 is below its minimum")
    fmu3 = make()
    expect_error(fmu3, lambda: fmu3.initialize(reals={"v2": 0.0}), "parameter v2 = 0.0 is below its minimum")
    fmu4 = make()
    expect_error(fmu4, lambda: fmu4.initialize(integers={"gain_condition_policy": 5}),
                 "gain_condition_policy = 5 is outside [0, 2]")


def test_parameter_after_initialization_is_refused(make):
    fmu = make()
    fmu.initialize()
    expect_error(fmu, lambda: fmu.set({"eta1": 0.5}), "parameter eta1 cannot be set")


def test_gain_condition_policy_fail_refuses_the_paper_constants(make):
    fmu = make()
    gains = {n: getattr(PAPER_GAINS, n) for n in ("eta1", "k", "rho_0", "rho_1", "rho_2")}
    expect_error(fmu, lambda: fmu.initialize(reals=gains, integers={"gain_condition_policy": 2}),
                 "gain condition", "fails", "k = 0.5")


def test_stale_command_is_refused(make):
    """gamma_d_time connected but no longer updated (stuck at 0 s): after
    max_command_age the FMU refuses to step."""
    fmu = make()
    fmu.initialize(reals={"max_command_age": 0.5}, inputs={"gamma_d_time": 0.0})
    for _ in range(50):
        fmu.step()
    message = expect_error(fmu, fmu.step, "stale", "gamma_d_time = 0.0 s", "max_command_age = 0.5 s")
    assert "connected" in message
    expect_error(fmu, fmu.step, "fmi2DoStep is not allowed in state 'error'")


def test_the_output_tuple_is_named_as_the_fmu_outputs():
    """The model's Outputs (InnerLoopOutputs) are the FMU's outputs, Real then
    Boolean, in its tables' order (the adapter's held outputs, fmu_common.adapter)."""
    from controllers import hsv_inner_loop_fmu as adapter
    table = tuple(o[0] for o in adapter._REAL_OUTPUTS + adapter._BOOLEAN_OUTPUTS)
    assert inner_loop.Outputs._fields == inner_loop.InnerLoopOutputs._fields == table

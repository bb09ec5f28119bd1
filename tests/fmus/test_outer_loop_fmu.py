"""The built OuterLoop FMU, stepped through fmpy (cosim.instance)."""

import ctypes
import math

import numpy as np
import pytest
from fmpy.fmi2 import fmi2FMUstate, fmi2True
from fmpy.validation import validate_fmu

from controllers import outer_loop as ol
from cosim.instance import FmuCallError, FmuInstance
from plant import model

MEASURED = ("V", "h", "gamma", "alpha", "q")
REFERENCE = ("h_d", "h_d_dot", "h_d_ddot", "h_d_dddot", "V_d", "V_d_dot")
FMU = "OuterLoop"   # the FMU of conftest.py's fmu_path
OUTPUTS = ("beta_c", "gamma_d", "gamma_d_dot", "gamma_d_ddot", "gamma_d_time", "beta_demand",
           "int_e_V", "int_e_h", "throttle_limited", "gamma_d_limited")
P = model.VehicleParameters()
TRIM = model.cruise_trim(P)


def inputs_at(t):
    """A smooth, non-trivial input history (a climb with a slow vehicle)."""
    s = math.sin(0.3 * t)
    return {"V": 15000.0 + 5.0 * t, "h": 110000.0 + 40.0 * t, "gamma": 0.004 + 0.002 * s,
            "alpha": TRIM.alpha + 0.01 * s, "q": 0.001 * math.cos(0.3 * t),
            "h_d": 110050.0 + 45.0 * t, "h_d_dot": 45.0 + 10.0 * s, "h_d_ddot": 3.0 * s,
            "h_d_dddot": 0.9 * math.cos(0.3 * t), "V_d": 15060.0, "V_d_dot": 0.0}


def start(path, parameters=None, initial_inputs=None, log=None):
    inst = FmuInstance("outer", path, log=log)
    inst.setup_experiment(0.0)
    inst.set_values(parameters or {})
    inst.enter_initialization()
    inst.set_values(initial_inputs or {})
    inst.exit_initialization(0.0)
    return inst


def expected(values, integ, gains=ol.OuterLoopGains(), p=P):
    meas = ol.Measurement(*(values[n] for n in MEASURED))
    ref = ol.Reference(*(values[n] for n in REFERENCE))
    return ol.evaluate(meas, ref, integ, gains, p)


def test_validates_without_problems(fmu_path):
    assert validate_fmu(str(fmu_path)) == []


def test_initialization_uses_the_inputs_set_during_initialization(fmu_path):
    values = inputs_at(3.0)
    inst = start(fmu_path, initial_inputs=values)
    got = dict(zip(OUTPUTS, inst.get_values(OUTPUTS)))
    inst.terminate_and_free()
    out = expected(values, ol.Integrators())
    assert got["beta_c"] == out.beta_c and got["gamma_d"] == out.gamma_d
    assert got["gamma_d_dot"] == out.gamma_d_dot and got["gamma_d_ddot"] == out.gamma_d_ddot
    assert got["gamma_d_time"] == 0.0


def test_trimmed_start_gives_the_trim_throttle(fmu_path):
    inst = start(fmu_path)   # the inputs' start values: trimmed level flight at 110,000 ft
    beta_c, gamma_d = inst.get_values(["beta_c", "gamma_d"])
    inst.terminate_and_free()
    assert beta_c == pytest.approx(TRIM.beta, rel=1e-10) and gamma_d == 0.0


def test_fmu_equals_the_pure_functions_step_by_step(fmu_path):
    dt = 0.05
    inst = start(fmu_path, initial_inputs=inputs_at(0.0))
    read = inst.reader(OUTPUTS)
    integ = ol.Integrators()
    for k in range(200):
        t = k * dt
        values = inputs_at(t)
        inst.set_values(values)
        inst.call("fmi2DoStep", t, dt, fmi2True)
        got = dict(zip(OUTPUTS, read()))
        out = expected(values, integ)
        assert (got["beta_c"], got["gamma_d"], got["gamma_d_dot"], got["gamma_d_ddot"]) == (
            out.beta_c, out.gamma_d, out.gamma_d_dot, out.gamma_d_ddot), k
        assert got["gamma_d_time"] == t            # evaluated at the step's start
        assert (got["int_e_V"], got["int_e_h"]) == (integ.int_e_V, integ.int_e_h)
        integ = ol.advance_integrators(integ, out, dt)
    inst.terminate_and_free()
    assert integ.int_e_h != 0.0 and integ.int_e_V != 0.0


def test_state_restore_gives_an_identical_continuation(fmu_path):
    dt = 0.05
    inst = start(fmu_path, initial_inputs=inputs_at(0.0))
    read = inst.reader(OUTPUTS)

    def run(k0, n):
        rows = []
        for k in range(k0, k0 + n):
            inst.set_values(inputs_at(k * dt))
            inst.call("fmi2DoStep", k * dt, dt, fmi2True)
            rows.append(list(read()))
        return np.array(rows)

    run(0, 40)
    saved = fmi2FMUstate()
    inst.call("fmi2GetFMUstate", ctypes.byref(saved))
    first = run(40, 40)
    inst.call("fmi2SetFMUstate", saved)
    second = run(40, 40)
    inst.call("fmi2FreeFMUstate", ctypes.byref(saved))
    inst.terminate_and_free()
    assert np.array_equal(first, second)
    assert first[0, 6] != 0.0     # the integrators were part of the state


def test_nan_input_is_refused_by_name(fmu_path):
    inst = start(fmu_path)
    with pytest.raises(FmuCallError, match="input V = nan is not a finite number"):
        inst.set_values({"V": float("nan")})


def test_measured_alpha_outside_the_model_is_refused(fmu_path):
    inst = start(fmu_path)
    with pytest.raises(FmuCallError, match="input alpha = 0.5 is above its maximum"):
        inst.set_values({"alpha": 0.5})


def test_out_of_range_gain_is_refused(fmu_path):
    inst = FmuInstance("outer", fmu_path)
    inst.setup_experiment(0.0)
    with pytest.raises(FmuCallError, match="parameter k1V = -0.1 is below its minimum"):
        inst.set_values({"k1V": -0.1})


def test_inconsistent_throttle_limits_are_refused_at_initialization(fmu_path):
    inst = FmuInstance("outer", fmu_path)
    inst.setup_experiment(0.0)
    inst.set_values({"beta_c_min": 1.5, "beta_c_max": 1.0})
    inst.enter_initialization()
    with pytest.raises(FmuCallError, match="beta_c_min = 1.5 must be below beta_c_max = 1.0"):
        inst.exit_initialization(0.0)


def test_throttle_limits_default_to_the_plants(fmu_path):
    inst = FmuInstance("outer", fmu_path)
    assert float(inst.info.variables["beta_c_min"].start) == P.beta_c_min
    assert float(inst.info.variables["beta_c_max"].start) == P.beta_c_max


def test_impossible_climb_rate_is_saturated_flagged_and_logged(fmu_path):
    messages = []
    inst = start(fmu_path, log=lambda name, status, text: messages.append((status, text)))
    dt = 0.05
    read = inst.reader(["gamma_d", "gamma_d_dot", "gamma_d_limited"])
    for k, climb in enumerate([0.0, 20000.0, 20000.0, 20000.0, 0.0]):
        inst.set_values({"h_d_dot": climb, "h_d": 109000.0})
        inst.call("fmi2DoStep", k * dt, dt, fmi2True)
        gamma_d, gamma_d_dot, limited = read()
        assert bool(limited) == (climb > 0)
        if climb:
            assert (gamma_d, gamma_d_dot) == (math.pi / 2, 0.0)
    warnings = [text for status, text in messages if status == 1]
    assert len(warnings) == 1            # once per episode, not once per step
    assert "arcsin argument of eq. (8)" in warnings[0] and "exceeds V" in warnings[0]
    assert any("back inside [-1, 1]" in text for _, text in messages)
    inst.terminate_and_free()


def test_impossible_climb_rate_at_initialization_is_logged_once(fmu_path):
    messages = []
    inst = FmuInstance("outer", fmu_path, log=lambda name, status, text: messages.append(status))
    inst.setup_experiment(0.0)
    inst.enter_initialization()
    inst.set_values({"h_d_dot": 20000.0})
    assert inst.get_values(["gamma_d_limited"]) == [1.0]   # read in Initialization Mode
    inst.exit_initialization(0.0)
    assert inst.get_values(["gamma_d_limited", "gamma_d"]) == [1.0, math.pi / 2]
    assert messages.count(1) == 1
    inst.terminate_and_free()


def test_the_output_tuple_is_named_as_the_fmu_outputs():
    """The model's Outputs are the FMU's outputs, Real then Boolean, in its
    tables' order (the adapter's held outputs, fmu_common.adapter); the fields
    of OuterLoopOutputs the FMU does not publish are the limit directions and h_dot."""
    from controllers import hsv_outer_loop_fmu as adapter
    names = tuple(n for n, *_ in adapter._REAL_OUTPUTS + adapter._BOOLEAN_OUTPUTS)
    assert ol.Outputs._fields == names
    assert set(ol.OuterLoopOutputs._fields) - set(names) == {"throttle_limit", "gamma_limit",
                                                             "h_dot"}

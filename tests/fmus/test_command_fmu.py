"""The built CommandGenerator FMU, stepped through fmpy (cosim.instance)."""

import ctypes

import numpy as np
import pytest
from fmpy.fmi2 import fmi2FMUstate, fmi2True
from fmpy.validation import validate_fmu

from controllers import command as cmd
from cosim.instance import FmuCallError, FmuInstance
from helpers import analytic_step

FMU = "CommandGenerator"   # the FMU of conftest.py's fmu_path
OUTPUTS = ("command_time", "h_c", "h_d", "h_d_dot", "h_d_ddot", "h_d_dddot", "V_c", "V_d", "V_d_dot")


def start(path, parameters=None, name="command", log=None):
    inst = FmuInstance(name, path, log=log)
    inst.setup_experiment(0.0)
    inst.set_values(parameters or {})
    inst.enter_initialization()
    inst.exit_initialization(0.0)
    return inst


def run(inst, dt, n, t0=0.0):
    """Rows of OUTPUTS: after initialization, then after each of n doSteps."""
    read = inst.reader(OUTPUTS)
    rows = [list(read())]
    for k in range(n):
        inst.call("fmi2DoStep", t0 + k * dt, dt, fmi2True)
        rows.append(list(read()))
    return np.array(rows)


def test_validates_without_problems(fmu_path):
    assert validate_fmu(str(fmu_path)) == []


@pytest.mark.parametrize("dt", [0.01, 0.05, 0.13, 0.5])
def test_filter_step_response_matches_the_transfer_function(fmu_path, dt):
    t_step = 1.234   # inside a communication step for each dt
    inst = start(fmu_path, {"h_shape": cmd.SHAPE_STEP, "h_step_time": t_step,
                            "h_amplitude": 2000.0})
    rows = run(inst, dt, round(25.0 / dt))
    inst.terminate_and_free()
    assert np.array_equal(rows[0], rows[1])  # initialization and doStep(0, dt) publish t = 0
    got = rows[1:]
    t = got[:, 0]                  # the time each row holds for: t after doStep(t, dt)
    assert np.allclose(t, np.arange(len(t)) * dt, rtol=0, atol=1e-9)
    tau = np.clip(t - t_step, 0.0, None)
    y, y1, y2, y3 = (2000.0 * c for c in analytic_step(tau))
    y3 = np.where(t >= t_step, y3, 0.0)
    assert np.max(np.abs(got[:, 2] - 110000.0 - y)) < 1e-8
    assert np.max(np.abs(got[:, 3] - y1)) < 1e-9
    assert np.max(np.abs(got[:, 4] - y2)) < 1e-9
    assert np.max(np.abs(got[:, 5] - y3)) < 1e-9
    assert set(got[:, 1]) == {110000.0, 112000.0}


def test_fmu_equals_the_pure_functions(fmu_path):
    p = cmd.CommandParameters(h_start_high=True, h_period=20.0, V_step=100.0, V_step_time=3.33)
    inst = start(fmu_path, {"h_start_high": True, "h_period": 20.0, "V_step": 100.0,
                            "V_step_time": 3.33})
    dt = 0.05
    rows = run(inst, dt, 800)
    inst.terminate_and_free()
    state = cmd.initial_state(0.0, p)
    for k in range(800):
        t = k * dt
        out = cmd.outputs(state, t, p)
        expected = [t, out.h_c, out.h_d, out.h_d_dot, out.h_d_ddot, out.h_d_dddot,
                    out.V_c, out.V_d, out.V_d_dot]
        assert list(rows[k + 1]) == expected, k   # doStep(t) publishes the command at t
        state = cmd.advance(state, t, dt, p)


def test_state_restore_gives_an_identical_continuation(fmu_path):
    inst = start(fmu_path, {"h_period": 20.0, "V_step": 50.0, "V_step_time": 12.0})
    dt = 0.1
    run(inst, dt, 95)                        # to t = 9.5, just before an edge
    saved = fmi2FMUstate()
    inst.call("fmi2GetFMUstate", ctypes.byref(saved))
    first = run(inst, dt, 60, t0=9.5)
    inst.call("fmi2SetFMUstate", saved)
    second = run(inst, dt, 60, t0=9.5)
    inst.call("fmi2FreeFMUstate", ctypes.byref(saved))
    inst.terminate_and_free()
    assert np.array_equal(first, second)
    assert first[-1, 0] == pytest.approx(15.4)


def test_out_of_range_parameter_is_refused_by_name(fmu_path):
    inst = FmuInstance("command", fmu_path)
    inst.setup_experiment(0.0)
    with pytest.raises(FmuCallError, match="h_period = -1.0 is below its minimum"):
        inst.set_values({"h_period": -1.0})


def test_inconsistent_levels_are_refused_at_initialization(fmu_path):
    inst = FmuInstance("command", fmu_path)
    inst.setup_experiment(0.0)
    inst.set_values({"h_base": 1000.0, "h_amplitude": -2000.0})
    inst.enter_initialization()
    with pytest.raises(FmuCallError, match=r"h_base \+ h_amplitude = -1000.0 ft"):
        inst.exit_initialization(0.0)


def test_parameter_is_fixed_after_initialization(fmu_path):
    inst = start(fmu_path)
    with pytest.raises(FmuCallError, match="parameter h_period cannot be set"):
        inst.set_values({"h_period": 50.0})


def test_unfiltered_velocity_step_is_logged(fmu_path):
    messages = []
    inst = start(fmu_path, {"tau_V": 0.0, "V_step": 100.0},
                 log=lambda name, status, text: messages.append((status, text)))
    inst.terminate_and_free()
    assert any(status == 1 and "tau_V = 0" in text and "not representable" in text
               for status, text in messages)


def test_the_output_tuple_is_named_as_the_fmu_outputs():
    """The model's Outputs are the FMU's outputs, in its table's order (the
    adapter's held outputs, fmu_common.adapter); ``outputs`` is ``sample``
    without the model shape's inputs, the time as ``command_time``."""
    from controllers import hsv_command_fmu
    assert cmd.Outputs._fields == tuple(name for name, _, _ in hsv_command_fmu._OUTPUTS)
    p = cmd.CommandParameters()
    state = cmd.advance(cmd.initial_state(0.0, p), 0.0, 12.3, p)
    out = cmd.outputs(state, 12.3, p)
    assert type(out) is cmd.Outputs and out == cmd.sample(12.3, state, cmd.Inputs(), p)
    assert out.command_time == 12.3

"""The binary's stepping fast path (fmu_common/native/fast_path.c):
buffered fmi2SetReal, held outputs answered from C, one Python call per doStep.

Every check compares with the FMU's Python class called directly (the FMI
methods as they were before the fast path): the values are bit-identical,
refusals have the same messages, and FMI semantics hold where the buffer could
break them (a read after a set, an FMU state, terminate, reset).
"""

import math

import pytest

from helpers import stepping_fmu
from plant.hsv_plant_fmu import HypersonicVehicle
from portable_host import run_host

PLANT_INPUTS = {"delta_e": -0.012, "beta_c": 0.21}
PLANT_HELD = ("V", "h", "alpha", "theta", "beta_dot")


def _vrs(fmu, names):
    by_name = {v.name: vr for vr, v in fmu.vars.items()}
    return tuple(by_name[n] for n in names)


def _python_trace(outputs, steps=20, step=0.01):
    """The host's sequence (tests/c_host/host.c --inputs) on the Python class."""
    fmu = stepping_fmu(HypersonicVehicle, "host")
    inputs = _vrs(fmu, PLANT_INPUTS)
    trace = []
    for i in range(steps):
        fmu.set_real(inputs, [v * (1.0 + i / 1000.0) for v in PLANT_INPUTS.values()])
        fmu.do_step(i * step, step)
        trace.append(fmu.get_real(_vrs(fmu, outputs)))
    return trace


def _host_trace(run):
    lines = [l.split() for l in run.stdout.splitlines() if l.startswith("trace ")]
    return {int(l[1]): [float(v) for v in l[2:]] for l in lines}


@pytest.mark.parametrize("outputs", [PLANT_HELD, PLANT_HELD + ("pitching_moment",)],
                         ids=["held outputs (from C)", "with an output computed on read (Python)"])
def test_c_host_with_inputs_every_step_equals_the_python_class(c_host, extracted, outputs):
    folder, guid, vr = extracted["HypersonicVehicle"]
    inputs = ",".join(f"{vr[n]}={v!r}" for n, v in PLANT_INPUTS.items())
    run = run_host(c_host, extracted["HypersonicVehicle"], "HypersonicVehicle", 20, 0.01, outputs,
                "--inputs", inputs)
    assert run.returncode == 0, run.stdout + run.stderr
    got = _host_trace(run)
    expected = _python_trace(outputs)
    assert sorted(got) == list(range(20))          # steps 10..19 traced after a restored state
    assert [got[i] for i in range(20)] == expected  # bit-identical (%.17g round-trips)


def test_c_host_a_buffered_tuple_with_a_bad_value_is_refused_by_python(c_host, extracted):
    folder, guid, vr = extracted["HypersonicVehicle"]
    inputs = ",".join(f"{vr[n]}={v!r}" for n, v in PLANT_INPUTS.items())
    run = run_host(c_host, extracted["HypersonicVehicle"], "HypersonicVehicle", 6, 0.01, ("V",),
                "--inputs", inputs, "--refuse", f"{vr['beta_c']}=nan")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "refused" in run.stdout.splitlines()
    errors = [l for l in run.stdout.splitlines() if l.startswith("log ") and "status=3" in l]
    assert any("input beta_c = nan is not a finite number" in l for l in errors), run.stdout
    assert any("fmi2DoStep is not allowed in state 'error'" in l for l in errors), run.stdout


# ---------------------------------------------------------------- through fmpy (a Python host)
@pytest.fixture
def plant(built_fmus):
    from cosim.instance import FmuInstance

    inst = FmuInstance("plant", built_fmus["HypersonicVehicle"])
    inst.setup_experiment(0.0)
    inst.enter_initialization()
    inst.exit_initialization(0.0)
    yield inst
    inst.terminate_and_free()


def _fast(inst, outputs=PLANT_HELD):
    fast = inst.fast_path(list(PLANT_INPUTS), list(outputs))
    return fast


def _steps(fast, python, n, t0=0.0, step=0.01, scale=1.0):
    """n steps on the FMU (fast path) and the Python class, inputs set each step."""
    inputs = _vrs(python, PLANT_INPUTS)
    for i in range(n):
        t = t0 + i * step
        values = [v * scale * (1.0 + i / 1000.0) for v in PLANT_INPUTS.values()]
        for j, v in enumerate(values):
            fast.inputs[j] = v
        fast.set_inputs(t)
        fast.do_step(t, step)
        fast.get_outputs(t)
        python.set_real(inputs, values)
        python.do_step(t, step)
    return t0 + n * step


def test_a_read_after_a_buffered_set_sees_the_new_inputs(plant):
    python = stepping_fmu(HypersonicVehicle, "plant")
    fast = _fast(plant)
    t = _steps(fast, python, 3)               # the tuple is buffered from the 2nd set on
    fast.inputs[0], fast.inputs[1] = 0.01, 0.3
    fast.set_inputs(t)                      # buffered in C
    python.set_real(_vrs(python, PLANT_INPUTS), (0.01, 0.3))
    direct = ("pitching_moment", "delta_e_applied", "beta_c_applied", "delta_e", "beta_c")
    assert plant.get_values(list(direct)) == python.get_real(_vrs(python, direct))
    assert plant.get_values(["delta_e"]) == [0.01]
    # the held outputs are those of the last step, before and after the flush
    assert plant.get_values(list(PLANT_HELD)) == python.get_real(_vrs(python, PLANT_HELD))
    fast.do_step(t, 0.01)
    python.do_step(t, 0.01)
    assert plant.get_values(list(PLANT_HELD)) == python.get_real(_vrs(python, PLANT_HELD))


def test_an_fmu_state_taken_after_a_buffered_set_holds_the_inputs(plant):
    from fmpy.fmi2 import fmi2FMUstate
    import ctypes

    python = stepping_fmu(HypersonicVehicle, "plant")
    fast = _fast(plant)
    t = _steps(fast, python, 3)
    fast.inputs[0], fast.inputs[1] = 0.02, 0.25
    fast.set_inputs(t)
    state = fmi2FMUstate()
    plant.check("fmi2GetFMUstate", plant.call("fmi2GetFMUstate", ctypes.byref(state)))
    fast.inputs[0], fast.inputs[1] = -0.02, 0.15
    fast.set_inputs(t)
    fast.do_step(t, 0.01)
    plant.check("fmi2SetFMUstate", plant.call("fmi2SetFMUstate", state))
    assert plant.get_values(["delta_e", "beta_c"]) == [0.02, 0.25]
    fast.do_step(t, 0.01)                   # from the restored state and inputs
    python.set_real(_vrs(python, PLANT_INPUTS), (0.02, 0.25))
    python.do_step(t, 0.01)
    fast.get_outputs(t)
    assert list(fast.outputs) == python.get_real(_vrs(python, PLANT_HELD))
    plant.check("fmi2FreeFMUstate", plant.call("fmi2FreeFMUstate", ctypes.byref(state)))


def test_a_value_the_fmu_refuses_is_refused_by_python_with_its_message(plant):
    from cosim.instance import FmuCallError

    python = stepping_fmu(HypersonicVehicle, "plant")
    fast = _fast(plant)
    t = _steps(fast, python, 3)
    fast.inputs[0], fast.inputs[1] = 0.0, math.inf
    with pytest.raises(FmuCallError) as info:
        fast.set_inputs(t)
    assert info.value.status == 3
    assert "input beta_c = inf is not a finite number" in str(info.value)


def test_after_terminate_and_reset_the_values_are_pythons(plant):
    python = stepping_fmu(HypersonicVehicle, "plant")
    fast = _fast(plant)
    t = _steps(fast, python, 4)
    plant.check("fmi2Terminate", plant.call("fmi2Terminate"))
    assert plant.get_values(list(PLANT_HELD)) == python.get_real(_vrs(python, PLANT_HELD))
    plant.check("fmi2Reset", plant.call("fmi2Reset"))
    plant.setup_experiment(0.0)
    plant.enter_initialization()
    plant.exit_initialization(0.0)
    fresh = stepping_fmu(HypersonicVehicle, "plant")
    _steps(fast, fresh, 5)                  # a new slave: the tuple is learnt again
    fast.get_outputs(0.05)
    assert list(fast.outputs) == fresh.get_real(_vrs(fresh, PLANT_HELD))
    assert t == pytest.approx(0.04)


def _count_slave_calls(monkeypatch, names) -> list:
    """The list that each call of one of the FmuBase methods ``names`` by an FMU's
    slave (not by the reference class called directly) appends its name to; the
    binary binds the slave's methods when it creates it, so reset the FMU after."""
    from fmu_common import base

    calls = []
    for name in names:
        original = getattr(base.FmuBase, name)

        def counted(self, *args, _original=original, _name=name):
            if getattr(self, "_fmi2_native", False):
                calls.append(_name)
            return _original(self, *args)
        monkeypatch.setattr(base.FmuBase, name, counted)
    return calls


def test_one_python_call_per_step_while_stepping(plant, monkeypatch):
    """The master's set/step/get of a step enters Python once: the kernel's
    compiled step (binary_step, an attribute of the instance)."""
    from fmu_common import adapter

    calls = _count_slave_calls(monkeypatch, ("get_real", "set_real", "binary_step", "do_step"))
    init = adapter.ModelFmu.__init__

    def counting_init(self, **kwargs):
        init(self, **kwargs)
        kernel_step = self.binary_step

        def binary_step(*args, _self=self):
            if getattr(_self, "_fmi2_native", False):
                calls.append("kernel")
            return kernel_step(*args)
        self.binary_step = binary_step
    monkeypatch.setattr(adapter.ModelFmu, "__init__", counting_init)
    # a new slave: the binary binds the slave's methods when it creates it
    plant.check("fmi2Reset", plant.call("fmi2Reset"))
    plant.setup_experiment(0.0)
    plant.enter_initialization()
    plant.exit_initialization(0.0)
    fast = _fast(plant)
    _steps(fast, stepping_fmu(HypersonicVehicle, "plant"), 10)
    # set_real: the first step's inputs (not known to be stepping yet) and the
    # second's (the tuple is learnt); then every set is buffered, every read
    # of the held outputs answered from C, every step the kernel's alone
    assert calls == ["set_real", "kernel", "set_real"] + ["kernel"] * 9


def test_the_feedthrough_outputs_come_from_c_until_an_input_is_set(plant, monkeypatch):
    """The plant's outputs computed from its inputs (plant.integration.feedthrough:
    the applied elevator and throttle, the limit flags) are kept by the binary
    after each plain step and read without Python while no input is set; after
    a set (buffered in C, or through Python) Python computes them from the new
    inputs.  The values are the Python class's, bit for bit."""
    calls = _count_slave_calls(monkeypatch, ("get_real", "get_boolean", "set_real"))
    plant.check("fmi2Reset", plant.call("fmi2Reset"))    # a new slave, with the counters
    plant.setup_experiment(0.0)
    plant.enter_initialization()
    plant.exit_initialization(0.0)
    python = stepping_fmu(HypersonicVehicle, "plant")
    fast = _fast(plant)
    t = _steps(fast, python, 3)
    feed = ["delta_e_applied", "beta_c_applied", "elevator_limited", "throttle_limited"]
    reals, flags = _vrs(python, feed[:2]), _vrs(python, feed[2:])

    def expected():
        return [float(v) for v in python.get_real(reals) + python.get_boolean(flags)]
    calls.clear()
    assert plant.get_values(feed) == expected()
    assert calls == []                               # from C: held since the step
    fast.inputs[0] = 1.0                             # beyond the elevator's limit
    fast.set_inputs(t)                               # buffered in C
    python.set_real(_vrs(python, PLANT_INPUTS), list(fast.inputs))
    got = plant.get_values(feed)
    assert got == expected() and got[0] == math.radians(20.0) and got[2] == 1.0
    assert "get_real" in calls and "get_boolean" in calls       # Python, with the new input
    fast.do_step(t, 0.01)
    python.do_step(t, 0.01)
    calls.clear()
    assert plant.get_values(feed) == expected()
    assert calls == []                               # the new step's, from C again
    plant.set_values({"beta_c": 0.5})                # a set through fmpy's own call
    python.set_real(_vrs(python, ["beta_c"]), [0.5])
    assert plant.get_values(feed) == expected() and "get_real" in calls


def test_the_masters_step_with_wrapped_fmi_functions_equals_its_own_calls(built_fmus, monkeypatch):
    """The master's Python step calls FastPath's ``set_call``/``step_call``/``get_call``
    functions; the timed breakdown wraps them: the same table, bit for bit."""
    import dataclasses

    import numpy as np

    from cosim import instance
    from study.runner import prepare, run
    from study.scenario import load_scenario

    setup = prepare(dataclasses.replace(load_scenario("stuck_elevator"), stop_time=20.0))
    own = run(setup, loop="python")
    init, step_call = instance.FastPath.__init__, instance.FastPath.step_call
    wrapped = []

    def wrap(function):
        def call(*args):
            wrapped.append(function)
            return function(*args)
        return call

    def wrapping_init(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self.set_call = (wrap(self.set_call[0]), self.set_call[1])
        self.get_call = (wrap(self.get_call[0]), self.get_call[1])

    def wrapping_step_call(self, h):
        function, args, t = step_call(self, h)
        return wrap(function), args, t
    monkeypatch.setattr(instance.FastPath, "__init__", wrapping_init)
    monkeypatch.setattr(instance.FastPath, "step_call", wrapping_step_call)
    through_wrappers = run(setup, loop="python")
    assert own.complete and through_wrappers.complete and wrapped
    np.testing.assert_array_equal(own.data, through_wrappers.data)


def test_a_class_that_changes_how_values_are_read_gets_no_fast_path():
    from plant.hsv_plant_fmu import HypersonicVehicle

    class Reading(HypersonicVehicle):
        def get_real(self, vrs):
            return super().get_real(vrs)

    plain, reading = stepping_fmu(HypersonicVehicle, "host"), Reading(instance_name="r")
    real, boolean = plain.binary_held_outputs()
    assert [plain.vars[vr].name for vr in real][:8] == ["V", "h", "gamma", "alpha", "q", "beta",
                                                        "beta_dot", "theta"]
    assert boolean == ()              # the plant's flags are computed on read
    assert reading.binary_held_outputs() == ((), ())
    inputs = _vrs(plain, PLANT_INPUTS)
    assert plain.binary_inputs(inputs)[0] == ("delta_e", "beta_c")
    assert plain.binary_inputs(_vrs(plain, ("delta_e", "ce"))) is None     # a tunable parameter
    assert reading.binary_inputs(inputs) is None

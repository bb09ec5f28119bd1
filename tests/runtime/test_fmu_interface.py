"""The FMI boundary every FMU shares (fmu_common.base), on the four built FMUs.

Each FMU alone with its defaults, the call order (one table of allowed
states), time values, non-finite outputs, huge steps, FMU states that are not
this FMU's, the InitialUnknowns' dependencies and the plant's tunable
parameters.
"""

import json
import math

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from controllers import command
from controllers.inner_loop import COMMAND_NOT_CONNECTED
from fmi_host import FMI2_ERROR_OR_FATAL, LoggedInstance, split_serialized_state
from fmu_common import ALLOWED_STATES, FmuError
from plant import model
from plant.fmu_interface import TUNABLE_IN_FLIGHT
from plant.hsv_plant_fmu import MAX_SUBSTEPS
from helpers import FMU_NAMES, ROOT

TRIM = model.cruise_trim()


@pytest.fixture
def make(unzipped_fmus):
    instances = []

    def factory(name):
        _, md, unzip = unzipped_fmus[name]
        instance = LoggedInstance(md, unzip)
        instances.append(instance)
        return instance
    yield factory
    for instance in instances:
        instance.free()


def refused(instance, call, *fragments):
    """``call`` fails with an error status and logs one error holding every fragment."""
    before = len(instance.errors())
    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status in FMI2_ERROR_OR_FATAL
    errors = instance.errors()[before:]
    matching = [m for m in errors if all(f in m for f in fragments)]
    assert matching, f"no logged error holds all of {fragments}: {errors}"
    return matching[0]


# ---------------------------------------------------------------------------- item 2
def test_each_fmu_alone_with_its_defaults_gives_meaningful_outputs(built_fmus):
    """fmpy.simulate_fmu with nothing but the FMU: start values and DefaultExperiment."""
    results = {}
    for name in FMU_NAMES:
        md = read_model_description(str(built_fmus[name]))
        result = simulate_fmu(str(built_fmus[name]))
        assert result["time"][-1] == pytest.approx(float(md.defaultExperiment.stopTime)), name
        for column in result.dtype.names:
            if result[column].dtype.kind == "f":
                assert np.all(np.isfinite(result[column])), (name, column)
        results[name] = result
    plant = results["HypersonicVehicle"]
    # the inputs' start values are the cruise trim: level flight is held
    assert np.max(np.abs(plant["alpha"] - TRIM.alpha)) < 1e-9
    assert np.max(np.abs(plant["alpha"])) < model.ALPHA_MAX
    assert np.max(np.abs(plant["V"] - model.CRUISE_V)) < 1e-6
    assert np.max(np.abs(plant["h"] - model.CRUISE_H)) < 1e-6
    cmd = results["CommandGenerator"]      # the square wave 110,000 <-> 112,000 ft
    assert set(cmd["h_c"]) == {model.CRUISE_H, model.CRUISE_H + 2000.0}
    assert cmd["h_d"].max() > model.CRUISE_H + 1900.0
    outer = results["OuterLoop"]           # at the cruise point: trim throttle, level
    assert np.max(np.abs(outer["beta_c"] - TRIM.beta)) < 1e-6
    assert np.max(np.abs(outer["gamma_d"])) == 0.0
    inner = results["InnerLoop"]           # holds its (level) command: the trim elevator
    assert np.max(np.abs(inner["delta_e"] - TRIM.delta_e)) < 1e-3
    assert not inner["elevator_limited"].any()


def test_inner_loop_alone_holds_but_a_connected_stale_command_is_refused(make):
    alone = make("InnerLoop")
    alone.initialize()
    assert alone.get("gamma_d_time") == [COMMAND_NOT_CONNECTED]
    for _ in range(300):                   # 3 s > max_command_age: still held, no error
        alone.step(0.01)
    connected = make("InnerLoop")
    connected.initialize(inputs={"gamma_d_time": 0.0})
    for _ in range(100):
        connected.step(0.01)
    refused(connected, lambda: connected.step(0.01), "stale", "gamma_d_time = 0.0 s")


# ---------------------------------------------------------------------------- item 7
@pytest.mark.parametrize("name", FMU_NAMES)
def test_call_order_forbidden_by_fmi_is_refused(make, name):
    a = make(name)
    vr = next(iter(a.vr.values()))
    refused(a, lambda: a.slave.getReal([vr]), "fmi2GetReal is not allowed in state 'instantiated'")
    b = make(name)
    refused(b, b.slave.enterInitializationMode,
            "fmi2EnterInitializationMode is not allowed in state 'instantiated'",
            "call fmi2SetupExperiment first")
    c = make(name)
    c.slave.setupExperiment(startTime=0.0)
    refused(c, c.slave.terminate, "fmi2Terminate is not allowed in state 'experimentSetUp'")
    d = make(name)
    d.slave.setupExperiment(startTime=0.0)
    d.slave.enterInitializationMode()
    refused(d, d.slave.terminate, "fmi2Terminate is not allowed in state 'initializationMode'")


def test_after_an_error_only_state_restore_terminate_and_reads_are_accepted(make):
    p = make("HypersonicVehicle")
    p.initialize()
    p.step(0.01)
    saved = p.slave.getFMUstate()
    refused(p, lambda: p.set({"delta_e": math.nan}), "input delta_e = nan is not a finite number",
            "at t = 0.01 s")
    refused(p, lambda: p.step(0.01), "fmi2DoStep is not allowed in state 'error'")
    refused(p, lambda: p.set({"delta_e": 0.0}), "fmi2SetReal is not allowed in state 'error'")
    assert p.get("V") == [TRIM.state[model.V]]          # reads are allowed in error
    p.slave.setFMUstate(saved)                          # back to stepComplete at t = 0.01
    p.step(0.01)
    assert p.get("alpha") == [TRIM.alpha]
    q = make("HypersonicVehicle")
    q.initialize()
    refused(q, lambda: q.set({"beta_c": math.inf}), "not a finite number")
    q.slave.terminate()                                 # allowed in error


def test_the_state_table_is_what_each_method_enforces():
    """Drive one instance into each state and call every FMI function there:
    refused exactly where ALLOWED_STATES says (pure Python, no host)."""
    from plant.hsv_plant_fmu import HypersonicVehicle

    def instance_in(phase):
        fmu = HypersonicVehicle(instance_name="table")
        if phase == "instantiated":
            return fmu
        fmu.setup_experiment(0.0)
        if phase == "experimentSetUp":
            return fmu
        fmu.enter_initialization_mode()
        if phase == "initializationMode":
            return fmu
        fmu.exit_initialization_mode()
        if phase == "stepComplete":
            return fmu
        if phase == "terminated":
            fmu.terminate()
            return fmu
        with pytest.raises(FmuError):
            fmu.do_step(0.0, -1.0)             # a refusal: the error state
        assert fmu.phase == "error"
        return fmu

    donor = instance_in("stepComplete")
    good_state = donor._get_fmu_state()
    vr = {v.name: ref for ref, v in donor.vars.items()}
    calls = {
        "fmi2SetupExperiment": lambda f: f.setup_experiment(0.0),
        "fmi2EnterInitializationMode": lambda f: f.enter_initialization_mode(),
        "fmi2ExitInitializationMode": lambda f: f.exit_initialization_mode(),
        "fmi2DoStep": lambda f: f.do_step(f.time, 0.01),
        "fmi2Terminate": lambda f: f.terminate(),
        "fmi2GetReal": lambda f: f.get_real([vr["V"]]),
        "fmi2GetBoolean": lambda f: f.get_boolean([vr["elevator_limited"]]),
        "fmi2SetReal": lambda f: f.set_real([vr["delta_e"]], [TRIM.delta_e]),
        "fmi2GetFMUstate": lambda f: f._get_fmu_state(),
        "fmi2SetFMUstate": lambda f: f._set_fmu_state(good_state),
    }
    for phase in ("instantiated", "experimentSetUp", "initializationMode", "stepComplete",
                  "terminated", "error"):
        for function, call in calls.items():
            fmu = instance_in(phase)
            if phase in ALLOWED_STATES[function]:
                call(fmu)
            else:
                with pytest.raises(FmuError, match=f"{function} is not allowed in state '{phase}'"):
                    call(fmu)
                assert fmu.phase == "error"


def test_an_unexpected_exception_is_fatal_and_fail_logs_in_one_place():
    from plant.hsv_plant_fmu import HypersonicVehicle

    fmu = HypersonicVehicle(instance_name="bug")
    fmu.setup_experiment(0.0)
    fmu.enter_initialization_mode()
    fmu.exit_initialization_mode()
    fmu.kernel.update = lambda *args: 1 / 0      # the model's update (compiled step and interpreted)
    with pytest.raises(ZeroDivisionError):
        fmu.do_step(0.0, 0.01)
    assert fmu.phase == "fatal"
    assert any("internal error in do_step: ZeroDivisionError" in m.msg for m in fmu.log_queue)
    with pytest.raises(FmuError, match="not allowed in state 'fatal'"):
        fmu._get_fmu_state()
    quiet = HypersonicVehicle(instance_name="quiet")
    quiet.log_failures = False               # a binary that reports the message itself
    with pytest.raises(FmuError) as info:
        quiet.enter_initialization_mode()
    assert str(info.value).startswith("HypersonicVehicle 'quiet': fmi2EnterInitializationMode")
    assert quiet.log_queue == []


# ---------------------------------------------------------------------------- item 3
@pytest.mark.parametrize("name", FMU_NAMES)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_times_are_refused(make, name, bad):
    a = make(name)
    refused(a, lambda: a.slave.setupExperiment(startTime=bad), "startTime", "not a finite time")
    b = make(name)
    refused(b, lambda: b.slave.setupExperiment(startTime=0.0, stopTime=bad), "stopTime")
    c = make(name)
    refused(c, lambda: c.slave.setupExperiment(tolerance=bad, startTime=0.0), "tolerance")
    d = make(name)
    d.initialize()
    refused(d, lambda: d.slave.doStep(currentCommunicationPoint=bad, communicationStepSize=0.01),
            "currentCommunicationPoint", "not a finite time")


def test_a_stop_time_before_the_start_is_refused(make):
    a = make("OuterLoop")
    refused(a, lambda: a.slave.setupExperiment(startTime=10.0, stopTime=5.0),
            "stopTime = 5.0 s must be a finite time not before startTime = 10.0 s")


# ---------------------------------------------------------------------------- item 4
@pytest.mark.parametrize("name, inputs, named", [
    ("InnerLoop", {"gamma_d_dot": 1e150}, "gamma_d_dot = 1e+150"),
    ("OuterLoop", {"V": 1e155}, "V = 1e+155"),
    ("OuterLoop", {"h_d_dot": 10.0, "h_d_ddot": 1e160}, "h_d_ddot = 1e+160"),
])
def test_a_non_finite_output_is_refused_naming_the_inputs(make, name, inputs, named):
    stepped = make(name)
    stepped.initialize()
    stepped.set(inputs)
    message = refused(stepped, lambda: stepped.step(0.01), "fmi2DoStep", "not finite", named)
    assert "computed from the inputs" in message
    initialized = make(name)             # the same inputs at initialization
    message = refused(initialized, lambda: initialized.initialize(inputs=inputs),
                      "fmi2ExitInitializationMode", "not finite", named)


# ---------------------------------------------------------------------------- item 5
def test_a_huge_command_step_is_computed_in_bounded_work(make):
    """doStep(0, 1e12) listed every square-wave edge until memory ran out: now
    the work is bounded, and a step of 1e8 s (2e6 edges, formerly listed one by
    one) gives the wave's periodic steady state."""
    p = command.CommandParameters()
    start = command.initial_state(0.0, p)
    huge = command.advance(start, 0.0, 1e8, p)           # 1e6 whole periods
    state = start
    for k in range(1000):                                 # 1000 s in exact 1 s steps
        state = command.advance(state, float(k), 1.0, p)
    for a, b in zip((huge.h_d, huge.h_d_dot, huge.h_d_ddot, huge.V_d, huge.V_d_dot),
                    (state.h_d, state.h_d_dot, state.h_d_ddot, state.V_d, state.V_d_dot)):
        assert a == pytest.approx(b, rel=1e-12, abs=1e-9)
    assert huge.h_d != start.h_d                          # the wave moved it
    fmu = make("CommandGenerator")
    fmu.initialize()
    fmu.step(1e8)
    fmu.step(0.02)                                        # outputs of t = 1e8 s
    assert fmu.get("h_d") == pytest.approx([state.h_d], rel=1e-12)
    assert fmu.get("command_time") == [1e8]
    far = make("CommandGenerator")
    far.initialize()
    far.step(1e12)                                        # completes, finite
    far.step(0.02)
    assert all(math.isfinite(v) for v in far.get("h_d", "h_d_dot", "V_d"))


def test_a_plant_step_beyond_its_substep_bound_is_refused_at_once(make):
    p = make("HypersonicVehicle")
    p.initialize()
    bound = 0.01 * MAX_SUBSTEPS
    refused(p, lambda: p.step(1e6), "communicationStepSize = 1000000.0 s exceeds the largest step",
            repr(bound), "max_step = 0.01 s")
    q = make("HypersonicVehicle")
    q.initialize(reals={"max_step": 0.1})               # the bound follows max_step
    refused(q, lambda: q.step(10.0 * bound + 1.0), repr(10.0 * bound))


# ---------------------------------------------------------------------------- item 6
def _tampered(blob, change):
    header, payload = split_serialized_state(blob)
    state = json.loads(payload.decode())
    change(state)
    return header + json.dumps(state).encode()           # NaN and Infinity as JSON tokens


@pytest.mark.parametrize("change, fragment", [
    (lambda s: s["internal"]["filters"].__setitem__(0, math.nan),
     "internal state 'filters'[0] = nan is not a finite number"),
    (lambda s: s["variables"].__setitem__("h_d", math.inf), "h_d = inf is not a finite number"),
    (lambda s: s.__setitem__("time", math.nan), "time = nan"),
    (lambda s: s["variables"].pop("h_period"), "missing: ['h_period']"),
    (lambda s: s.__setitem__("phase", "flying"), "phase 'flying'"),
    (lambda s: s["variables"].__setitem__("h_period", -1.0), "h_period = -1.0 is outside"),
    (lambda s: s["internal"].__setitem__("filters", [0.0]), "expected a list of 5 numbers"),
])
def test_a_deserialized_state_that_is_not_this_fmus_is_refused(make, change, fragment):
    fmu = make("CommandGenerator")
    fmu.initialize()
    for _ in range(10):
        fmu.step(0.02)
    blob = fmu.slave.serializeFMUstate(fmu.slave.getFMUstate())
    other = make("CommandGenerator")
    other.initialize()
    state = other.slave.deSerializeFMUstate(_tampered(blob, change))
    refused(other, lambda: other.slave.setFMUstate(state), "fmi2SetFMUstate", fragment)
    good = other.slave.deSerializeFMUstate(blob)       # a good state still restores
    other.slave.setFMUstate(good)
    other.time = fmu.time
    other.step(0.02)


# ---------------------------------------------------------------------------- item 8
def test_initial_unknowns_declare_their_dependencies(unzipped_fmus):
    for name in FMU_NAMES:
        path, md, _ = unzipped_fmus[name]
        assert validate_fmu(path) == []
        parameters = {v.name for v in md.modelVariables if v.causality == "parameter"}
        inputs = {v.name for v in md.modelVariables if v.causality == "input"}
        for unknown in md.initialUnknowns:
            assert unknown.dependencies is not None, (name, unknown.variable.name)
            deps = {d.name for d in unknown.dependencies}
            assert deps <= parameters | inputs and parameters <= deps, (name, unknown.variable.name)
    initial = {name: {u.variable.name: {d.name for d in u.dependencies}
                      for u in unzipped_fmus[name][1].initialUnknowns} for name in FMU_NAMES}
    plant_inputs = {"delta_e", "beta_c"}
    assert not initial["HypersonicVehicle"]["V"] & plant_inputs     # the initial state
    assert initial["HypersonicVehicle"]["pitching_moment"] & plant_inputs == {"delta_e"}
    # the inner loop initializes from every input held (no direct feedthrough in steps)
    assert {"V", "alpha", "q", "gamma_d", "gamma_d_time"} <= initial["InnerLoop"]["delta_e"]
    assert {"V", "V_d"} <= initial["OuterLoop"]["beta_c"]
    assert not initial["OuterLoop"]["int_e_V"] & {"V", "h"}


# ---------------------------------------------------------------------------- tunable
def test_the_plant_declares_its_in_flight_parameters_tunable(unzipped_fmus):
    variables = {name: {v.name: v for v in unzipped_fmus[name][1].modelVariables} for name in FMU_NAMES}
    for p in TUNABLE_IN_FLIGHT:
        assert variables["HypersonicVehicle"][p].variability == "tunable"
    assert variables["HypersonicVehicle"]["S"].variability == "fixed"
    for controller in ("OuterLoop", "InnerLoop"):      # nominal copies stay fixed
        for p in set(TUNABLE_IN_FLIGHT) & set(variables[controller]):
            assert variables[controller][p].variability == "fixed"


def test_a_tunable_change_between_steps_equals_a_run_that_starts_with_it(make):
    """ce set at t = 60 s with the trim inputs held equals a run that starts at
    that (trim) state with the new ce, bit for bit; before the next step nothing
    changes."""
    new_ce, steps = 0.0292 * 0.5, 200
    a = make("HypersonicVehicle")
    a.initialize()
    for _ in range(6000):
        a.step(0.01)
    assert tuple(a.get(*model.STATE_NAMES)) == tuple(TRIM.state)   # trim held exactly
    a.set({"ce": new_ce})
    assert a.get("ce") == [new_ce]
    assert tuple(a.get(*model.STATE_NAMES)) == tuple(TRIM.state)
    after = []
    for _ in range(steps):
        a.step(0.01)
        after.append(tuple(a.get(*model.STATE_NAMES)))
    b = make("HypersonicVehicle")
    b.initialize(reals={"ce": new_ce, "alpha0": TRIM.alpha, "beta0": TRIM.beta},
                 booleans={"trim_at_start": False})
    started = []
    for _ in range(steps):
        b.step(0.01)
        started.append(tuple(b.get(*model.STATE_NAMES)))
    assert after == started
    assert abs(after[-1][model.ALPHA] - TRIM.alpha) > 1e-4      # the change did act


def test_a_tunable_parameter_is_still_range_checked(make):
    a = make("HypersonicVehicle")
    a.initialize()
    a.step(0.01)
    refused(a, lambda: a.set({"ce": 5.0}), "parameter ce = 5.0 is above its maximum",
            "at t = 0.01 s")


def test_tunable_changes_survive_a_state_restore(make):
    a = make("HypersonicVehicle")
    a.initialize()
    a.step(0.01)
    a.set({"m": 9000.0})
    a.step(0.01)
    blob = a.slave.serializeFMUstate(a.slave.getFMUstate())
    expected = []
    for _ in range(20):
        a.step(0.01)
        expected.append(tuple(a.get(*model.STATE_NAMES)))
    b = make("HypersonicVehicle")
    b.initialize()
    b.slave.setFMUstate(b.slave.deSerializeFMUstate(blob))
    b.time = 0.02
    assert b.get("m") == [9000.0]
    got = []
    for _ in range(20):
        b.step(0.01)
        got.append(tuple(b.get(*model.STATE_NAMES)))
    assert got == expected


def test_the_documented_state_table_is_the_code():
    """docs/plant.md's table of allowed states is ALLOWED_STATES, row by row."""
    text = (ROOT / "docs" / "plant.md").read_text()
    order = ["instantiated", "experimentSetUp", "initializationMode", "stepComplete",
             "terminated", "error", "fatal"]
    assert "| FMI function | " + " | ".join(f"`{s}`" for s in order) + " |" in text
    for function, states in ALLOWED_STATES.items():
        row = f"| `{function}` | " + " | ".join("x" if s in states else "" for s in order) + " |"
        assert row in text, f"docs/plant.md: the row of {function} is not {row}"

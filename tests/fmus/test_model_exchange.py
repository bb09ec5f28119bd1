"""The vehicle as FMI 2.0 Model Exchange (issue 19, item 3).

The plant FMU offers Model Exchange beside co-simulation in the same archive
and binary (fmu_common/model_exchange.py, fmu_common/native/model_exchange.c):
fmpy validates it, integrates it with CVODE to the co-simulation's results,
its directional derivatives are plant.model's exact Jacobian, and the C host
integrates it with no Python in the process.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest

import portable_host
from fmi_host import Probe
from plant import model
from plant.hsv_plant_fmu import HypersonicVehicle
from fmu_common.base import FmuError
from helpers import random_states

STATES = model.STATE_NAMES


def doubles(values):
    return (ctypes.c_double * len(values))(*values)
DERIVATIVES = tuple(f"der({n})" for n in STATES)


def _me_plant(**parameters) -> HypersonicVehicle:
    plant = HypersonicVehicle(instance_name="me")
    plant.binary_begin_model_exchange()
    plant.log_failures = False
    plant.setup_experiment(0.0)
    plant.enter_initialization_mode()
    for name, value in parameters.items():
        setattr(plant, name, value)
    plant.exit_initialization_mode()
    return plant


def test_the_model_exchange_state_machine_and_its_refusals():
    plant = _me_plant()
    assert plant.me_state() == "eventMode"
    with pytest.raises(FmuError, match=r"fmi2SetContinuousStates is not allowed in state 'eventMode'"):
        plant.binary_me_set_continuous_states(plant.state)
    plant = _me_plant()
    with pytest.raises(FmuError, match=r"fmi2SetupExperiment is not allowed in state 'eventMode'$"):
        plant.setup_experiment(0.0)
    plant = _me_plant()
    assert plant.binary_me_new_discrete_states() == (False, False, False, False, False, 0.0)
    plant.binary_me_enter_continuous_time_mode()
    assert plant.me_state() == "continuousTimeMode"
    with pytest.raises(FmuError, match=r"fmi2GetDerivatives: nx = 6, but this FMU has 7"):
        plant.binary_me_get_derivatives(6)
    plant = _me_plant()
    plant.binary_me_enter_continuous_time_mode()
    with pytest.raises(FmuError, match=r"fmi2GetEventIndicators: ni = 1, but this FMU has 0"):
        plant.binary_me_get_event_indicators(1)
    plant = _me_plant()
    plant.binary_me_enter_continuous_time_mode()
    assert plant.binary_me_get_event_indicators(0) == ()
    assert plant.binary_me_completed_integrator_step(True) == (False, False)
    plant.binary_me_enter_event_mode()
    assert plant.me_state() == "eventMode"
    with pytest.raises(FmuError, match=r"fmi2CompletedIntegratorStep is not allowed in state 'eventMode'"):
        plant.binary_me_completed_integrator_step(True)


def test_derivatives_are_the_models_rates_at_the_applied_inputs_and_validity_is_refused():
    plant = _me_plant()
    plant.binary_me_enter_continuous_time_mode()
    x, _ = next(random_states(1))
    plant.binary_me_set_time(1.5)
    plant.binary_me_set_continuous_states(x)
    plant.delta_e, plant.beta_c = 1.0, 0.5      # the elevator beyond its limit: the limit applies
    p = model.VehicleParameters()
    assert plant.binary_me_get_continuous_states(7) == x
    assert plant.binary_me_get_derivatives(7) == model.rates(*x, p.delta_e_max, 0.5, p)
    bad = (x[0], x[1], x[2], 0.5, x[4], x[5], x[6])
    plant.binary_me_set_continuous_states(bad)
    with pytest.raises(FmuError, match=r"t = 1\.5 s: fmi2GetDerivatives: the state leaves the model's "
                                       r"validity: alpha = 0\.5 rad is outside"):
        plant.binary_me_get_derivatives(7)
    assert plant.phase == "error"
    plant = _me_plant()
    plant.binary_me_enter_continuous_time_mode()
    with pytest.raises(FmuError, match=r"fmi2SetContinuousStates: h = nan is not finite"):
        plant.binary_me_set_continuous_states((x[0], math.nan) + x[2:])


def test_a_non_finite_derivative_is_refused_naming_it(monkeypatch):
    plant = _me_plant()
    plant.binary_me_enter_continuous_time_mode()
    monkeypatch.setattr(plant, "state_derivatives", lambda: (0.0, math.inf) + (0.0,) * 5)
    with pytest.raises(FmuError, match=r"fmi2GetDerivatives: der\(h\) = inf is not finite; refused"):
        plant.binary_me_get_derivatives(7)


def test_an_fmu_state_restores_the_model_exchange_mode_and_the_states():
    plant = _me_plant()
    plant.binary_me_enter_continuous_time_mode()
    x, _ = next(random_states(1))
    plant.binary_me_set_continuous_states(x)
    saved = plant._fmu_state_from_bytes(plant._fmu_state_to_bytes(plant._get_fmu_state()))
    assert saved["internal"]["model_exchange_mode"] == "continuousTimeMode"
    plant.binary_me_enter_event_mode()
    plant.binary_me_enter_continuous_time_mode()
    plant.binary_me_set_continuous_states(model.cruise_trim().state)
    plant.binary_me_enter_event_mode()
    plant._set_fmu_state(saved)
    assert plant.me_state() == "continuousTimeMode" and plant.binary_me_get_continuous_states(7) == x
    saved["internal"]["model_exchange_mode"] = "stepComplete"
    with pytest.raises(FmuError, match="'model_exchange_mode' = 'stepComplete' is not 'eventMode' or"):
        plant._set_fmu_state(saved)
    # a co-simulation instance's state has no mode (unchanged)
    cs = HypersonicVehicle(instance_name="cs")
    assert "model_exchange_mode" not in cs._snapshot()["internal"]


# ---------------------------------------------------------------- through fmpy
class MEInstance:
    """An fmpy FMU2Model of the plant FMU (Model Exchange), recording its log."""

    def __init__(self, fmu, fmu_type: str = "ModelExchange", name: str = "me"):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Model, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, calloc, free

        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []

        def logger(env, instance, status, category, message):
            self.messages.append((status, message.decode()))

        self._logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks = fmi2CallbackFunctions(logger=self._logger,
                                               allocateMemory=fmi2CallbackAllocateMemoryTYPE(calloc),
                                               freeMemory=fmi2CallbackFreeMemoryTYPE(free))
        self.unzip = extract(str(fmu))
        identifier = (self.md.modelExchange or self.md.coSimulation).modelIdentifier
        self.fmu = FMU2Model(guid=self.md.guid, unzipDirectory=self.unzip, modelIdentifier=identifier,
                             instanceName=name)
        self.fmu_type = fmu_type

    def instantiate(self):
        self.fmu.instantiate(callbacks=self.callbacks)
        if self.fmu_type == "CoSimulation":   # FMU2Model always asks for ModelExchange
            raise AssertionError("use FMU2Slave for co-simulation")
        return self

    def start(self, x=None, u=None):
        f = self.fmu
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        while f.newDiscreteStates()[0]:
            pass
        f.enterContinuousTimeMode()
        if x is not None:
            f.setContinuousStates(doubles(x), len(x))
        if u is not None:
            f.setReal([self.vr[n] for n in model.INPUT_NAMES], list(u))
        return self

    def refs(self, names):
        return [self.vr[n] for n in names]

    def derivatives(self):
        out = doubles([0.0] * len(STATES))
        self.fmu.getDerivatives(out, len(STATES))
        return tuple(out)


@pytest.fixture(scope="module")
def plant_fmu(built_fmus):
    return built_fmus["HypersonicVehicle"]


def test_validate_fmu_finds_no_problem_and_the_description_is_model_exchange(plant_fmu):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(plant_fmu)) == []
    md = read_model_description(str(plant_fmu))
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier == "HypersonicVehicle"
    assert md.modelExchange.providesDirectionalDerivative and not md.coSimulation.providesDirectionalDerivative
    assert md.numberOfEventIndicators == 0
    by_name = {v.name: v for v in md.modelVariables}
    assert [d.variable.name for d in md.derivatives] == list(DERIVATIVES)
    assert [by_name[d].derivative.name for d in DERIVATIVES] == list(STATES)
    assert [by_name[d].unit for d in DERIVATIVES] == ["ft/s2", "ft/s", "rad/s", "rad/s", "rad/s2", "1/s", "1/s2"]
    for d, deps in zip(md.derivatives, model.RATE_DEPENDENCIES):
        assert sorted(v.name for v in d.dependencies) == sorted(deps)


def test_cvode_model_exchange_equals_the_co_simulation_at_the_default_experiment(plant_fmu):
    from fmpy import simulate_fmu

    names = list(STATES)
    me = simulate_fmu(str(plant_fmu), fmi_type="ModelExchange", solver="CVode", output=names,
                      output_interval=1.0)
    cs = simulate_fmu(str(plant_fmu), fmi_type="CoSimulation", output=names, output_interval=1.0)
    assert me["time"][-1] == cs["time"][-1] == 200.0
    for n in names:   # level flight at the trim: both hold it (default tolerance 1e-4 of fmpy's CVODE)
        assert np.max(np.abs(me[n] - cs[n])) <= 1e-6 * max(1.0, np.max(np.abs(cs[n]))), n


def test_cvode_off_trim_equals_the_co_simulation_to_the_solvers_tolerance(plant_fmu):
    """A perturbed, unstable flight (short period +0.99 1/s, throttle step): CVODE at
    relative tolerance 1e-10 against the co-simulation's RK4 at max_step 1e-3 (its
    error ~ h^4, far below).  Measured: largest difference 1.4e-7 of each signal's
    range (q), 1.2e-7 (gamma), 3e-8 (alpha), 4e-9 (beta), < 1e-11 (V, h); at
    tolerance 1e-6 it is 2e-5: the difference is the solver's (its tolerance is
    local, and the unstable mode grows it 20-fold over the 3 s)."""
    from fmpy import simulate_fmu

    trim = model.cruise_trim()
    names = ["V", "h", "gamma", "alpha", "q", "beta"]
    start = {"trim_at_start": False, "alpha0": trim.alpha, "beta0": trim.beta, "q0": 1e-3}
    inputs = np.array([(0.0, trim.delta_e, 0.3)], dtype=[("time", float), ("delta_e", float), ("beta_c", float)])
    runs = {}
    for rtol in (1e-6, 1e-10):
        runs[rtol] = simulate_fmu(str(plant_fmu), fmi_type="ModelExchange", solver="CVode", stop_time=3.0,
                                  output_interval=0.01, relative_tolerance=rtol, start_values=start,
                                  input=inputs, output=names)
    cs = simulate_fmu(str(plant_fmu), fmi_type="CoSimulation", stop_time=3.0, output_interval=0.01,
                      start_values=dict(start, max_step=1e-3), input=inputs, output=names)
    assert abs(cs["q"][-1]) > 5 * 1e-3      # the perturbation grew (measured 9.7e-3): not a trivial run
    for n in names:
        scale = np.max(np.abs(cs[n]))
        fine = np.max(np.abs(runs[1e-10][n] - cs[n])) / scale
        coarse = np.max(np.abs(runs[1e-6][n] - cs[n])) / scale
        assert fine <= 1e-6, (n, fine)
        assert fine <= coarse, n                   # tightening the solver's tolerance closes it


def _fmi_jacobian(inst: MEInstance, unknowns, knowns):
    return np.array([inst.fmu.getDirectionalDerivative(inst.refs(unknowns), [inst.vr[k]], [1.0])
                     for k in knowns]).T


def test_directional_derivatives_are_the_exact_jacobian_and_agree_with_differences(plant_fmu):
    p = model.VehicleParameters()
    inst = MEInstance(plant_fmu).instantiate()
    try:
        for k, (x, delta_e) in enumerate(random_states(5)):
            if k == 0:
                inst.start(x, (delta_e, 0.4))
            else:
                inst.fmu.setContinuousStates(doubles(x), 7)
                inst.fmu.setReal(inst.refs(model.INPUT_NAMES), [delta_e, 0.4])
            A = _fmi_jacobian(inst, DERIVATIVES, STATES)
            B = _fmi_jacobian(inst, DERIVATIVES, model.INPUT_NAMES)
            A0, B0 = model.jacobian(x, (delta_e, 0.4), p)
            assert np.all(np.abs(A - A0) <= 1e-12 * np.abs(A0)) and np.all(np.abs(B - B0) <= 1e-12 * np.abs(B0))
            # C, D of the outputs: forces, theta and the states
            forces = _fmi_jacobian(inst, ("qbar", "lift", "drag", "thrust", "pitching_moment"),
                                   STATES + ("delta_e",))
            exact = np.array(model.forces_linearization(x, delta_e, p))
            assert np.all(np.abs(forces - exact) <= 1e-12 * np.abs(exact))
            assert list(_fmi_jacobian(inst, ("theta",), STATES)[0]) == [0, 0, 1, 1, 0, 0, 0]
            assert np.array_equal(_fmi_jacobian(inst, STATES, STATES), np.eye(7))
            # a seed of several knowns: the sum of the columns, weighted
            seed = [0.5, -2.0, 3.0]
            combined = inst.fmu.getDirectionalDerivative(inst.refs(DERIVATIVES), inst.refs(("V", "alpha", "delta_e")),
                                                         seed)
            expected = 0.5 * A0[:, 0] - 2.0 * A0[:, 3] + 3.0 * B0[:, 0]
            assert np.allclose(combined, expected, rtol=1e-14, atol=0)
            # central differences of fmi2GetDerivatives: agree to their truncation error
            inst.fmu.setContinuousStates(doubles(x), 7)
            f0 = np.array(inst.derivatives())
            for j in range(7):
                step = 1e-6 * max(abs(x[j]), model.STATE_NOMINALS[j] * 1e-3)
                values = []
                for sign in (1, -1):
                    z = list(x)
                    z[j] += sign * step
                    inst.fmu.setContinuousStates(doubles(z), 7)
                    values.append(np.array(inst.derivatives()))
                plus, minus = values
                difference = (plus - minus) / (2 * step)
                # truncation ~ step^2 |f'''|, rounding ~ eps |f| / step
                bound = 1e-6 * np.abs(A0[:, j]) + 1e-15 * (np.abs(f0) + 1.0) / step * 10
                assert np.all(np.abs(difference - A0[:, j]) <= bound), (j, difference - A0[:, j])
            inst.fmu.setContinuousStates(doubles(x), 7)
        # an input beyond its actuator limit does not move the vehicle
        inst.fmu.setReal(inst.refs(model.INPUT_NAMES), [1.0, 0.4])
        assert not np.any(_fmi_jacobian(inst, DERIVATIVES, ("delta_e",)))
        # a known that is no state or input is refused, naming it
        status = _call(inst, "GetDirectionalDerivative", inst.refs(("der(V)",)), inst.refs(("m",)), [1.0])
        assert status == 3
        assert "value reference" in inst.messages[-1][1] and "(m) is not a known" in inst.messages[-1][1]
    finally:
        inst.fmu.freeInstance()


def _call(inst: MEInstance, function: str, unknowns, knowns, seed) -> int:
    fn = getattr(inst.fmu.dll, f"fmi2{function}")
    fn.restype = ctypes.c_int
    n, m = len(unknowns), len(knowns)
    out = (ctypes.c_double * max(n, 1))()
    return fn(ctypes.c_void_p(inst.fmu.component), (ctypes.c_uint * n)(*unknowns), ctypes.c_size_t(n),
              (ctypes.c_uint * m)(*knowns), ctypes.c_size_t(m), (ctypes.c_double * m)(*seed), out)


def test_model_exchange_refusals_through_the_binary(plant_fmu, built_fmus):
    inst = MEInstance(plant_fmu).instantiate().start()
    fn = inst.fmu.dll.fmi2DoStep
    fn.restype = ctypes.c_int
    assert fn(ctypes.c_void_p(inst.fmu.component), ctypes.c_double(0.0), ctypes.c_double(0.01), ctypes.c_int(1)) == 3
    assert inst.messages[-1] == (3, "fmi2DoStep: this instance is Model Exchange (fmuType fmi2ModelExchange): "
                                    "the host integrates it, there is no doStep")
    getter = inst.fmu.dll.fmi2GetDerivatives
    getter.restype = ctypes.c_int
    assert getter(ctypes.c_void_p(inst.fmu.component), (ctypes.c_double * 3)(), ctypes.c_size_t(3)) == 3
    assert inst.messages[-1][1] == "HypersonicVehicle 'me' at t = 0 s: fmi2GetDerivatives: nx = 3, but this FMU has 7"
    inst.fmu.freeInstance()
    # a co-simulation-only FMU keeps refusing fmi2ModelExchange with its message
    other = MEInstance(built_fmus["CommandGenerator"], name="cs")
    with pytest.raises(Exception):
        other.instantiate()
    assert other.messages == [(3, "fmi2Instantiate: this FMU supports co-simulation only "
                                  "(fmuType fmi2ModelExchange refused)")]


def test_model_exchange_functions_on_a_co_simulation_instance_are_refused(plant_fmu):
    p = Probe(plant_fmu, name="cs").start()
    fn = p.slave.dll.fmi2GetDerivatives
    fn.restype = ctypes.c_int
    assert fn(ctypes.c_void_p(p.slave.component), (ctypes.c_double * 7)(), ctypes.c_size_t(7)) == 3
    assert p.messages[-1][2] == ("fmi2GetDerivatives: this instance is co-simulation (fmuType fmi2CoSimulation); "
                                 "Model Exchange functions need fmi2ModelExchange")
    p.slave.freeInstance()


# ---------------------------------------------------------------- a C host, no Python in the process
def test_c_host_integrates_the_model_exchange_fmu_with_a_clean_exit(c_host, extracted):
    """Off trim (elevator and throttle steps): the host's explicit Euler through
    fmi2GetDerivatives equals the same Euler on plant.model.rates bit for bit."""
    vehicle = extracted["HypersonicVehicle"]
    vr = vehicle[2]
    steps, h, delta_e, beta_c = 50, 0.01, -0.02, 0.5
    run = portable_host.run_host(c_host, vehicle, "HypersonicVehicle", steps, h, STATES, "--model-exchange", "7",
                                 "--inputs", f"{vr['delta_e']}={delta_e!r},{vr['beta_c']}={beta_c!r}",
                                 "--reloads", "1")
    assert run.returncode == 0, run.stdout + run.stderr
    p = model.VehicleParameters()
    x = model.cruise_trim().state
    first = model.rates(*x, delta_e, beta_c, p)
    for _ in range(steps):      # the host's explicit Euler, in Python: the same operations
        dx = model.rates(*x, delta_e, beta_c, p)
        x = tuple(a + h * b for a, b in zip(x, dx))
    assert x[model.Q] != 0.0 and x[model.BETA] != model.cruise_trim().beta     # it moved
    lines = run.stdout.splitlines()
    assert [l for l in lines if l.startswith("derivatives ")] == [
        "derivatives " + " ".join(f"{v:.17g}" for v in first)] * 2
    assert portable_host.results(run) == [
        "result " + " ".join(f"{vr[n]}={v:.17g}" for n, v in zip(STATES, x))] * 2


@pytest.mark.parametrize("label", sorted(portable_host.other_pythons()))
def test_c_host_model_exchange_in_every_other_python_gives_the_same_numbers(c_host, extracted, label):
    """CPython 3.9-3.13 (HSV_FMU_PYTHON; the bundled compiled runtime is the
    build's, so the others run the sources): the same derivatives and states."""
    vehicle = extracted["HypersonicVehicle"]
    vr = vehicle[2]
    extra = ("--model-exchange", "7", "--inputs", f"{vr['delta_e']}=-0.02,{vr['beta_c']}=0.5")
    runs = [portable_host.run_host(c_host, vehicle, "HypersonicVehicle", 20, 0.01, STATES, *extra, env=env)
            for env in ({}, {"HSV_FMU_PYTHON": str(portable_host.other_pythons()[label])})]
    assert [r.returncode for r in runs] == [0, 0], runs[1].stdout + runs[1].stderr
    assert portable_host.results(runs[1]) == portable_host.results(runs[0])
    assert [l for l in runs[1].stdout.splitlines() if l.startswith("derivatives ")] == [
        l for l in runs[0].stdout.splitlines() if l.startswith("derivatives ")]

"""The vehicle as FMI 3.0 Model Exchange (issue 19, item 3).

The FMI 3.0 HypersonicVehicle FMU (``fmus/fmi3/``) offers Model Exchange
beside co-simulation in the same archive and binary, as its FMI 2.0 version
does: its description is derived from the FMI 2.0 one
(``tooling.model_description.fmi3_description``), each fmi3 Model Exchange
function of ``fmu_common/native/fmi3_model_exchange.c`` is the FMI 2.0 core's.
Checked here: fmpy's validation, CVODE runs identical to the FMI 2.0 Model
Exchange runs, the directional derivatives are ``plant.model.jacobian``, the
refusals name the fmi3 function.
"""

from __future__ import annotations

import ctypes
import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest

from plant import model
from tooling.build import FMI3_DIR
from helpers import random_states

STATES = model.STATE_NAMES
DERIVATIVES = tuple(f"der({n})" for n in STATES)


@pytest.fixture(scope="module")
def vehicles(built_fmus):
    """(FMI 2.0, FMI 3.0) HypersonicVehicle FMUs."""
    fmi3 = FMI3_DIR / "HypersonicVehicle.fmu"
    assert fmi3.exists()
    return built_fmus["HypersonicVehicle"], fmi3


class ME3:
    """An fmpy FMU3Model of the FMI 3.0 vehicle, recording its log."""

    def __init__(self, fmu, interface: str = "ModelExchange"):
        from fmpy import extract, read_model_description
        from fmpy.fmi3 import FMU3Model, FMU3Slave

        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        self.unzip = extract(str(fmu))
        cls = FMU3Model if interface == "ModelExchange" else FMU3Slave
        self.fmu = cls(guid=self.md.guid, unzipDirectory=self.unzip, modelIdentifier="HypersonicVehicle",
                       instanceName="me3")

        def log(env, status, category, message):
            self.messages.append((status, message.decode()))
        self.fmu.instantiate(logMessage=log)

    def start(self, x=None, u=None):
        f = self.fmu
        f.enterInitializationMode(startTime=0.0)
        f.exitInitializationMode()
        while f.updateDiscreteStates()[0]:
            pass
        f.enterContinuousTimeMode()
        if x is not None:
            f.setContinuousStates((ctypes.c_double * 7)(*x), 7)
        if u is not None:
            f.setFloat64(self.refs(model.INPUT_NAMES), list(u))
        return self

    def refs(self, names):
        return [self.vr[n] for n in names]

    def call(self, function: str, *args) -> int:
        fn = getattr(self.fmu.dll, function)
        fn.restype = ctypes.c_int
        return fn(ctypes.c_void_p(self.fmu.component), *args)

    def errors(self):
        return [m for s, m in self.messages if s >= 3]


def test_fmi3_vehicle_validates_and_states_the_fmi2_model_exchange(vehicles):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    fmi2, fmi3 = vehicles
    assert validate_fmu(str(fmi3)) == []
    md2, md3 = read_model_description(str(fmi2)), read_model_description(str(fmi3))
    assert md3.modelExchange.modelIdentifier == md3.coSimulation.modelIdentifier == "HypersonicVehicle"
    with zipfile.ZipFile(fmi3) as zf:   # fmpy 0.3 reads no FMI 3.0 capability flags: the XML
        root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    assert root.find("ModelExchange").get("providesDirectionalDerivatives") == "true"
    assert root.find("CoSimulation").get("providesDirectionalDerivatives") == "false"
    assert md3.numberOfContinuousStates == 7 and md3.numberOfEventIndicators == 0
    by_name = {v.name: v for v in md3.modelVariables}
    assert [d.variable.name for d in md3.derivatives] == list(DERIVATIVES)
    assert [by_name[d].derivative.name for d in DERIVATIVES] == list(STATES)

    def deps(unknowns):
        return {u.variable.name: sorted(d.name for d in u.dependencies) for u in unknowns}
    assert deps(md3.derivatives) == deps(md2.derivatives)
    assert deps(md3.initialUnknowns) == deps(md2.initialUnknowns)


def _both(vehicles, **kwargs):
    from fmpy import simulate_fmu

    return [simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode", **kwargs) for fmu in vehicles]


def test_cvode_fmi3_model_exchange_is_the_fmi2_run_at_the_default_experiment(vehicles):
    """Identical arrays: the same derivatives, from the same core, to the same CVODE settings."""
    r2, r3 = _both(vehicles, output=list(STATES), output_interval=1.0)
    assert r3.dtype.names == r2.dtype.names and len(r3) == len(r2) == 201
    for n in r2.dtype.names:
        assert np.array_equal(r3[n], r2[n]), n


def test_cvode_fmi3_model_exchange_is_the_fmi2_run_off_trim(vehicles):
    """The perturbed, unstable flight of tests/fmus/test_model_exchange.py, throttle step included."""
    trim = model.cruise_trim()
    names = ["V", "h", "gamma", "alpha", "q", "beta"]
    start = {"trim_at_start": False, "alpha0": trim.alpha, "beta0": trim.beta, "q0": 1e-3}
    inputs = np.array([(0.0, trim.delta_e, 0.3)], dtype=[("time", float), ("delta_e", float), ("beta_c", float)])
    for rtol in (1e-6, 1e-10):
        r2, r3 = _both(vehicles, stop_time=3.0, output_interval=0.01, relative_tolerance=rtol,
                       start_values=start, input=inputs, output=names)
        assert abs(r2["q"][-1]) > 5e-3       # the perturbation grew: not a trivial run
        assert r3.dtype.names == r2.dtype.names and len(r3) == len(r2) == 301
        for n in r2.dtype.names:
            assert np.array_equal(r3[n], r2[n]), (rtol, n)


def _jacobian(inst: ME3, unknowns, knowns):
    return np.array([inst.fmu.getDirectionalDerivative(inst.refs(unknowns), [inst.vr[k]], [1.0])
                     for k in knowns]).T


def test_fmi3_directional_derivatives_are_the_exact_jacobian(vehicles):
    p = model.VehicleParameters()
    inst = ME3(vehicles[1])
    try:
        inst.start()
        n = ctypes.c_size_t(99)
        assert inst.call("fmi3GetNumberOfContinuousStates", ctypes.byref(n)) == 0 and n.value == 7
        assert inst.call("fmi3GetNumberOfEventIndicators", ctypes.byref(n)) == 0 and n.value == 0
        for k, (x, delta_e) in enumerate(random_states(5)):
            inst.fmu.setContinuousStates((ctypes.c_double * 7)(*x), 7)
            inst.fmu.setFloat64(inst.refs(model.INPUT_NAMES), [delta_e, 0.4])
            got = (ctypes.c_double * 7)()
            inst.fmu.getContinuousStates(got, 7)
            assert list(got) == list(x)
            A = _jacobian(inst, DERIVATIVES, STATES)
            B = _jacobian(inst, DERIVATIVES, model.INPUT_NAMES)
            A0, B0 = model.jacobian(x, (delta_e, 0.4), p)
            assert np.all(np.abs(A - A0) <= 1e-12 * np.abs(A0)) and np.all(np.abs(B - B0) <= 1e-12 * np.abs(B0))
            derivatives = (ctypes.c_double * 7)()
            inst.fmu.getContinuousStateDerivatives(derivatives, 7)
            assert list(derivatives) == list(model.rates(*x, delta_e, 0.4, p))
        # the host's time is the independent variable
        inst.fmu.setTime(1.25)
        assert inst.fmu.getFloat64(inst.refs(("time",))) == [1.25]
        enter, terminate = inst.fmu.completedIntegratorStep()
        assert (enter, terminate) == (False, False)
    finally:
        inst.fmu.freeInstance()


def test_fmi3_model_exchange_refusals_name_the_fmi3_function(vehicles):
    inst = ME3(vehicles[1])
    try:
        inst.start()
        vr = ctypes.c_uint * 1
        out = (ctypes.c_double * 1)()
        # no variable is an array: nSeed must be nKnowns
        status = inst.call("fmi3GetDirectionalDerivative", vr(inst.vr["der(V)"]), ctypes.c_size_t(1),
                           vr(inst.vr["V"]), ctypes.c_size_t(1), (ctypes.c_double * 2)(1.0, 1.0),
                           ctypes.c_size_t(2), out, ctypes.c_size_t(1))
        assert status == 3 and inst.errors()[-1].startswith("fmi3GetDirectionalDerivative: nSeed 2")
        # the core's refusal, in the fmi3 function's name
        status = inst.call("fmi3GetDirectionalDerivative", vr(inst.vr["der(V)"]), ctypes.c_size_t(1),
                           vr(inst.vr["m"]), ctypes.c_size_t(1), (ctypes.c_double * 1)(1.0),
                           ctypes.c_size_t(1), out, ctypes.c_size_t(1))
        assert status == 3
        assert "fmi3GetDirectionalDerivative" in inst.errors()[-1] and "(m) is not a known" in inst.errors()[-1]
        assert "fmi2" not in inst.errors()[-1]
        status = inst.call("fmi3GetContinuousStateDerivatives", (ctypes.c_double * 6)(), ctypes.c_size_t(6))
        assert status == 3 and "fmi3GetContinuousStateDerivatives: nx = 6, but this FMU has 7" in inst.errors()[-1]
        assert len(inst.errors()) == 3
    finally:
        inst.fmu.freeInstance()


def test_model_exchange_functions_on_an_fmi3_co_simulation_instance_are_refused(vehicles):
    inst = ME3(vehicles[1], interface="CoSimulation")
    try:
        n = ctypes.c_size_t(0)
        assert inst.call("fmi3GetNumberOfContinuousStates", ctypes.byref(n)) == 3
        assert inst.call("fmi3EnterContinuousTimeMode") == 3
        assert [e.split(":")[0] for e in inst.errors()] == ["fmi3GetNumberOfContinuousStates",
                                                          "fmi3EnterContinuousTimeMode"]
        assert all("not supported" in e for e in inst.errors())
    finally:
        inst.fmu.freeInstance()


@pytest.mark.parametrize("model_name", ("CommandGenerator", "OuterLoop", "InnerLoop"))
def test_fmi3_model_exchange_of_a_controller_is_refused_in_one_line(fmi3_controllers, model_name):
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Model

    fmu = fmi3_controllers[model_name]
    md = read_model_description(str(fmu))
    assert md.modelExchange is None
    model = FMU3Model(guid=md.guid, unzipDirectory=extract(str(fmu)), modelIdentifier=model_name,
                      instanceName="me3")
    messages = []
    with pytest.raises(Exception, match="Failed to instantiate"):
        model.instantiate(logMessage=lambda env, status, category, text: messages.append((status, text.decode())))
    assert messages == [(3, "fmi3InstantiateModelExchange: this FMU supports co-simulation only "
                            "(fmuType fmi2ModelExchange refused)")]


@pytest.fixture(scope="module")
def fmi3_controllers(built_fmus):
    return {m: FMI3_DIR / f"{m}.fmu" for m in ("CommandGenerator", "OuterLoop", "InnerLoop")}

"""FmuBase's per-reference fmi2GetReal/fmi2SetReal tables while stepping (issue 11)
refuse exactly what the generic path refuses, with the same messages, and
return the same values."""

import math

import pytest

from fmu_common.base import FmuError


def _stepping(name="fast"):
    from plant.hsv_plant_fmu import HypersonicVehicle

    fmu = HypersonicVehicle(instance_name=name)
    fmu.setup_experiment(0.0)
    fmu.enter_initialization_mode()
    fmu.exit_initialization_mode()
    return fmu


def _vr(fmu, name):
    return next(vr for vr, v in fmu.vars.items() if v.name == name)


def _refusal(call):
    with pytest.raises(FmuError) as info:
        call()
    return str(info.value)


@pytest.mark.parametrize("name, value", [
    ("delta_e", math.nan), ("delta_e", math.inf), ("beta_c", -math.inf),
    ("ce", -2.0), ("m", 2.0e6),                   # outside the declared range
    ("V0", 15000.0),                              # a fixed parameter: not while stepping
    ("ce", math.nan),                             # a tunable parameter
])
def test_set_real_refuses_as_the_variable_setter(name, value):
    fast, generic = _stepping(), _stepping()
    vrs = (_vr(fast, "delta_e"), _vr(fast, name))      # the first value is fine
    message = _refusal(lambda: fast.set_real(vrs, (0.01, value)))
    assert message == _refusal(lambda: generic.vars[vrs[1]].setter(value))
    assert fast.phase == generic.phase == "error"
    assert fast.delta_e == 0.01                     # set before the refusal, as before


def test_set_and_get_real_by_tuple_and_list_equal_the_generic_path():
    from pythonfmu.fmi2slave import Fmi2Slave

    fast, generic = _stepping(), _stepping()
    inputs = tuple(_vr(fast, n) for n in ("delta_e", "beta_c", "ce"))
    values = (0.02, 0.3, 0.0290)
    fast.set_real(inputs, values)
    Fmi2Slave.set_real(generic, list(inputs), list(values))   # pythonfmu's loop
    generic._tuned = True           # what its setter of the tunable ce does while stepping
    assert fast._tuned
    outputs = [vr for vr, v in fast.vars.items()
               if v.name in ("V", "h", "alpha", "delta_e_applied", "thrust", "theta")]
    for vrs in (tuple(outputs), list(outputs), outputs[:1]):
        got = fast.get_real(vrs)
        assert got == Fmi2Slave.get_real(generic, list(vrs)) and type(got) is list
        assert all(type(v) is float for v in got)


def test_unknown_or_mistyped_references_take_the_generic_refusal():
    fast, generic = _stepping(), _stepping()
    boolean = _vr(fast, "elevator_limited")
    for vrs in ((10_000,), (boolean,)):
        assert _refusal(lambda: fast.get_real(vrs)) == _refusal(lambda: generic._read(
            "fmi2GetReal", super(type(generic), generic).get_real, vrs))
        fast, generic = _stepping(), _stepping()
        assert _refusal(lambda: fast.set_real(vrs, (0.0,))).startswith(
            "HypersonicVehicle 'fast' at t = 0 s: fmi2SetReal: ")


def test_a_non_finite_output_read_while_stepping_is_refused_with_its_name():
    fmu = _stepping()
    fmu.V = math.nan
    vrs = (_vr(fmu, "h"), _vr(fmu, "V"))
    assert "fmi2GetReal: V = nan is not finite" in _refusal(lambda: fmu.get_real(vrs))
    fmu = _stepping()
    fmu.h, fmu.V = math.inf, -math.inf        # a sum of NaN: still refused, both named
    assert "h = inf, V = -inf is not finite" in _refusal(lambda: fmu.get_real(vrs))


def test_bad_references_in_a_tuple_are_refused_as_before():
    fast, generic = _stepping(), _stepping()
    vrs = ([1],)
    assert _refusal(lambda: fast.get_real(vrs)) == _refusal(lambda: generic._read(
        "fmi2GetReal", super(type(generic), generic).get_real, vrs))
    assert fast.phase == "error"
    fast = _stepping()
    assert _refusal(lambda: fast.set_real(vrs, (0.0,))).startswith(
        "HypersonicVehicle 'fast' at t = 0 s: fmi2SetReal: ")


def test_get_boolean_by_tuple_and_list_equals_the_generic_path():
    from pythonfmu.fmi2slave import Fmi2Slave

    fast, generic = _stepping(), _stepping()
    inputs = tuple(_vr(fast, n) for n in ("delta_e", "beta_c"))
    for fmu in (fast, generic):
        fmu.set_real(inputs, (1.0, -0.5))          # both outside their limits: flags true
    flags = [_vr(fast, n) for n in ("elevator_limited", "throttle_limited", "trim_at_start")]
    for vrs in (tuple(flags), flags, flags[:1]):
        got = fast.get_boolean(vrs)
        assert got == Fmi2Slave.get_boolean(generic, list(vrs)) == [True, True, True][:len(vrs)]
        assert all(type(v) is bool for v in got)
    real = _vr(fast, "V")                           # not Boolean: the generic refusal
    assert _refusal(lambda: fast.get_boolean((flags[0], real))) == _refusal(
        lambda: generic._read("fmi2GetBoolean", super(type(generic), generic).get_boolean,
                              (flags[0], real)))

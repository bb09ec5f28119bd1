"""FmuBase's per-reference fmi2GetReal/fmi2SetReal tables while stepping
refuse exactly what the generic path refuses, with the same messages, and
return the same values."""

import math
from functools import partial

import pytest

from fmu_common.base import FmuError
from helpers import stepping_fmu
from plant.hsv_plant_fmu import HypersonicVehicle

_plant = partial(stepping_fmu, HypersonicVehicle, "fast")   # the plant, stepping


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
    fast, generic = _plant(), _plant()
    vrs = (_vr(fast, "delta_e"), _vr(fast, name))      # the first value is fine
    message = _refusal(lambda: fast.set_real(vrs, (0.01, value)))
    assert message == _refusal(lambda: generic.vars[vrs[1]].setter(value))
    assert fast.phase == generic.phase == "error"
    assert fast.delta_e == 0.01                     # set before the refusal, as before


def test_set_and_get_real_by_tuple_and_list_equal_the_generic_path():
    from pythonfmu.fmi2slave import Fmi2Slave

    fast, generic = _plant(), _plant()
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
    fast, generic = _plant(), _plant()
    boolean = _vr(fast, "elevator_limited")
    for vrs in ((10_000,), (boolean,)):
        assert _refusal(lambda: fast.get_real(vrs)) == _refusal(lambda: generic._read(
            "fmi2GetReal", super(type(generic), generic).get_real, vrs))
        fast, generic = _plant(), _plant()
        assert _refusal(lambda: fast.set_real(vrs, (0.0,))).startswith(
            "HypersonicVehicle 'fast' at t = 0 s: fmi2SetReal: ")


def test_a_non_finite_output_read_while_stepping_is_refused_with_its_name():
    fmu = _plant()
    fmu.V = math.nan
    vrs = (_vr(fmu, "h"), _vr(fmu, "V"))
    assert "fmi2GetReal: V = nan is not finite" in _refusal(lambda: fmu.get_real(vrs))
    fmu = _plant()
    fmu.h, fmu.V = math.inf, -math.inf        # a sum of NaN: still refused, both named
    assert "h = inf, V = -inf is not finite" in _refusal(lambda: fmu.get_real(vrs))


def test_bad_references_in_a_tuple_are_refused_as_before():
    fast, generic = _plant(), _plant()
    vrs = ([1],)
    assert _refusal(lambda: fast.get_real(vrs)) == _refusal(lambda: generic._read(
        "fmi2GetReal", super(type(generic), generic).get_real, vrs))
    assert fast.phase == "error"
    fast = _plant()
    assert _refusal(lambda: fast.set_real(vrs, (0.0,))).startswith(
        "HypersonicVehicle 'fast' at t = 0 s: fmi2SetReal: ")


def test_get_boolean_by_tuple_and_list_equals_the_generic_path():
    from pythonfmu.fmi2slave import Fmi2Slave

    fast, generic = _plant(), _plant()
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


# ---------------------------------------------------------------------------- the step kernel
_EDGES = (0.0, -0.0, 1.0, -2.5, 5e-324, 1.7976931348623157e308, -1.7976931348623157e308,
          math.inf, -math.inf, math.nan, True, False, 3)


def test_all_finite_says_what_math_isfinite_says_of_every_value():
    from fmu_common.step_kernel import all_finite

    cases = [(a, b) for a in _EDGES for b in _EDGES] + [(), (1e308, 1e308, -1e308)]
    for values in cases:          # a sum that overflows, of finite values, is still finite
        assert all_finite(values) is all(map(math.isfinite, values)), values


def test_held_values_reads_what_the_getter_reads_when_all_are_finite():
    from fmu_common.step_kernel import held_values

    for a in _EDGES:
        for b in _EDGES:
            attributes = {"x": a, "flag": b, "time": 0.5}
            names = ("x", "flag", "time")
            values = tuple(attributes[n] for n in names)
            expected = values if all(map(math.isfinite, values)) else None
            held = held_values(attributes, names)
            assert held == expected or (held is None and expected is None), (a, b)
            if held is not None:         # the very objects, not copies
                assert all(h is v for h, v in zip(held, values))
    assert held_values({"x": 1.0}, ("x", "time")) is None              # absent
    assert held_values({"x": 1.0, "time": "0"}, ("x", "time")) is None  # not a number


def test_every_fmu_steps_through_its_compiled_kernel():
    """binary_step, the binary's call, is the kernel's step (fmu_common.adapter):
    it returns the held outputs, which the FMI getters read too."""
    from controllers.hsv_command_fmu import CommandGenerator
    from controllers.hsv_inner_loop_fmu import InnerLoop
    from controllers.hsv_outer_loop_fmu import OuterLoop
    from plant.hsv_plant_fmu import HypersonicVehicle

    for cls in (HypersonicVehicle, InnerLoop, OuterLoop, CommandGenerator):
        fmu = cls(instance_name="plain")
        fmu.setup_experiment(0.0)
        fmu.enter_initialization_mode()
        if cls is InnerLoop:
            fmu.V, fmu.h = 15060.0, 110000.0
        if cls is OuterLoop:
            fmu.V, fmu.h, fmu.V_d, fmu.h_d = 15060.0, 110000.0, 15060.0, 110000.0
        fmu.exit_initialization_mode()
        assert fmu.binary_step == fmu.kernel.step, cls
        held = fmu.binary_step(0.0, 0.01 if cls is not OuterLoop else 0.02, None, None)
        y = fmu.kernel.y
        if cls is HypersonicVehicle:      # then the feedthrough outputs, as the getters read them
            assert held[:-1] == y and all(a is b for a, b in zip(held, y))
            real, boolean = fmu.binary_feedthrough_outputs()
            assert [fmu.vars[vr].name for vr in real + boolean] == list(fmu.model.Feedthrough._fields)
            assert held[-1] == tuple(fmu.get_real(real)) + tuple(fmu.get_boolean(boolean))
        else:
            assert held is y
            assert fmu.binary_feedthrough_outputs() == ((), ())
        assert y == fmu._output_values(fmu)[:len(y)]


def test_step_accepted_is_the_step_check():
    from fmu_common.step_kernel import step_accepted

    times = (0.0, 1e-10, 0.01, 1.0, 2.0 + 1e-9, 1e6, -1.0, math.inf, -math.inf, math.nan)
    for t in times:
        for dt in (0.01, 0.0, -0.01, 1e308, math.inf, math.nan):
            for now in (0.0, 1.0, 2.0, 1e6):
                for bound in (0.02, math.inf):
                    scale = max(1.0, abs(now))
                    expected = (dt > 0.0 and math.isfinite(t + dt) and dt <= bound
                                and abs(t - now) <= 1e-9 * scale)
                    assert step_accepted(t, dt, now, bound) is expected, (t, dt, now, bound)


def test_store_sets_each_named_attribute():
    from fmu_common.step_kernel import store

    attributes = {"a": 0.0}
    store(attributes, ("a", "b"), (0.01, 0.2))
    assert attributes == {"a": 0.01, "b": 0.2}


def test_a_class_that_checks_its_outputs_itself_is_asked_every_step():
    from plant.hsv_plant_fmu import HypersonicVehicle

    checks = []

    class Checked(HypersonicVehicle):
        def _check_outputs(self, function):
            checks.append(function)
            return super()._check_outputs(function)

    fmu = Checked(instance_name="checked")
    fmu.setup_experiment(0.0)
    fmu.enter_initialization_mode()
    fmu.exit_initialization_mode()
    for k in range(3):
        fmu.do_step(k * 0.01, 0.01)
    assert checks == ["fmi2ExitInitializationMode"] + ["fmi2DoStep"] * 3


def test_a_non_finite_output_after_a_step_is_refused_with_its_name():
    fmu = _plant()
    fmu.do_step(0.0, 0.01)                         # the held-output getter is built
    fmu.step = lambda t, dt: setattr(fmu, "h", math.inf)
    del fmu.binary_step                            # the interpreted step, which calls it
    message = _refusal(lambda: fmu.do_step(0.01, 0.01))
    assert "fmi2DoStep: h = inf is not finite (computed from" in message and message.endswith(
        "; refused")
    assert fmu.phase == "error"

"""The one model shape and the one adapter (fmu_common/adapter.py).

Each model module exposes Inputs and Outputs named as the FMU's variables,
``sample`` and ``update``; the adapter keeps the numbers in one StepKernel,
whose compiled step the binary calls, and hands anything that is not plain
to the interpreted step, which computes the same and words the refusals.
"""

import pytest

from controllers import command, inner_loop, outer_loop
from controllers.hsv_command_fmu import CommandGenerator
from controllers.hsv_inner_loop_fmu import InnerLoop
from controllers.hsv_outer_loop_fmu import OuterLoop
from fmu_common.base import FmuError
from helpers import stepping_fmu
from plant import integration
from plant.hsv_plant_fmu import HypersonicVehicle

FMUS = ((HypersonicVehicle, integration, 0.01), (InnerLoop, inner_loop, 0.01),
        (OuterLoop, outer_loop, 0.02), (CommandGenerator, command, 0.02))
IDS = [cls.__name__ for cls, _, _ in FMUS]


def _stepping(cls, name="shape"):
    """``cls`` stepping, the controllers measuring the cruise point."""
    cruise = {"V": 15060.0, "h": 110000.0} if cls in (InnerLoop, OuterLoop) else {}
    return stepping_fmu(cls, name, **cruise)


def _interpreted(fmu):
    """The same instance stepping through the interpreted protocol only."""
    del fmu.binary_step
    return fmu


@pytest.mark.parametrize("cls, model, dt", FMUS, ids=IDS)
def test_the_fields_are_the_fmus_variables_in_registration_order(cls, model, dt):
    fmu = cls(instance_name="fields")
    info = fmu.variable_info
    inputs = tuple(n for n, v in info.items() if v.causality == "input")
    assert model.Inputs._fields == inputs
    held = tuple(n for n, v in info.items() if v.causality == "output"
                 and n not in fmu._computed_on_read and not n.startswith("der("))
    assert model.Outputs._fields == held
    types = [info[n].type for n in held]
    assert types == sorted(types, key=lambda t: t != "Real")     # Real first, then Boolean
    real, boolean = fmu.binary_held_outputs()
    assert tuple(fmu.vars[vr].name for vr in real + boolean) == model.Outputs._fields


@pytest.mark.parametrize("cls, model, dt", FMUS, ids=IDS)
def test_the_compiled_step_equals_the_interpreted_step_bit_for_bit(cls, model, dt):
    fast, slow = _stepping(cls, "fast"), _interpreted(_stepping(cls, "slow"))
    assert fast.binary_step == fast.kernel.step
    n = len(model.Outputs._fields)
    real, boolean = fast.binary_feedthrough_outputs()
    for i in range(40):
        a = fast.binary_step(i * dt, dt, None, None)
        b = slow.binary_step(i * dt, dt, None, None)
        assert tuple(a[:n]) == tuple(b[:n])
        assert [repr(v) for v in a[:n]] == [repr(v) for v in b[:n]]
        if real or boolean:     # then the feedthrough outputs, as the getters compute them
            assert len(a) == n + 1
            read = tuple(slow.get_real(real)) + tuple(slow.get_boolean(boolean))
            assert [repr(v) for v in a[n]] == [repr(v) for v in read]
        else:
            assert len(a) == n
    assert fast._snapshot() == slow._snapshot()


def test_the_getters_setters_and_the_fmu_state_read_the_kernel():
    fmu = _stepping(HypersonicVehicle)
    vr = {v.name: r for r, v in fmu.vars.items()}
    fmu.set_real((vr["delta_e"],), (-0.01,))
    assert fmu.kernel.u[0] == -0.01 == fmu.delta_e
    fmu.binary_step(0.0, 0.01, None, None)
    assert fmu.get_real((vr["V"], vr["theta"])) == [fmu.kernel.y[0], fmu.kernel.y[7]]
    saved = fmu._get_fmu_state()
    y, x = fmu.kernel.y, fmu.kernel.x
    fmu.binary_step(0.01, 0.01, ("beta_c",), (0.3,))
    assert fmu.beta_c == 0.3 and fmu.kernel.y != y
    fmu._set_fmu_state(saved)
    assert (fmu.kernel.y, fmu.kernel.x, fmu.time) == (y, x, 0.01)
    assert fmu.kernel.u[1] != 0.3


def test_inputs_buffered_in_another_order_are_stored_by_name():
    fmu = _stepping(OuterLoop)
    names = ("h_d", "V")
    fmu.binary_step(0.0, 0.02, names, (110100.0, 15070.0))
    assert (fmu.h_d, fmu.V, fmu.h) == (110100.0, 15070.0, 110000.0)
    assert fmu.kernel.y.e_h == 110000.0 - 110100.0


def test_a_refusal_in_the_compiled_step_is_worded_by_the_interpreted_one():
    fmu = _stepping(InnerLoop)
    # a measured airspeed the model refuses (the binary buffers only values in range)
    with pytest.raises(FmuError, match=r"InnerLoop 'shape'.*measured state: V = 100\.0"):
        fmu.binary_step(0.0, 0.01, ("V",), (100.0,))
    assert fmu.phase == "error"
    fmu = _stepping(HypersonicVehicle)
    with pytest.raises(FmuError, match="but the FMU is at t = 0.0 s"):
        fmu.binary_step(1.0, 0.01, None, None)


def test_a_watched_output_that_changes_is_logged_by_the_adapter():
    fmu = _stepping(OuterLoop)
    fmu.log_queue.clear()
    # a climb faster than V: |arcsin argument| > 1
    fmu.binary_step(0.0, 0.02, ("h_d_dot",), (2.0e4,))
    assert fmu.gamma_d_limited and fmu.kernel.y.gamma_d_limited
    assert any("arcsin argument of eq. (8)" in m.msg for m in fmu.log_queue)
    fmu.binary_step(0.02, 0.02, ("h_d_dot",), (0.0,))
    assert not fmu.gamma_d_limited
    assert any("back inside [-1, 1]" in m.msg for m in fmu.log_queue)


def test_a_class_that_changes_the_step_keeps_the_interpreted_path():
    class Stepping(HypersonicVehicle):
        def step(self, t, dt):
            super().step(t, dt)

    fmu = Stepping(instance_name="own")
    assert "binary_step" not in fmu.__dict__


@pytest.mark.parametrize("cls, model, dt", FMUS, ids=IDS)
def test_the_inputs_are_a_plain_tuple_exactly_for_a_compiled_model(cls, model, dt):
    """A compiled model reads the fields by index; an interpreted one by name."""
    fmu = _stepping(cls)
    fmu.binary_step(0.0, dt, model.Inputs._fields, tuple(fmu.kernel.u))
    compiled = not model.__file__.endswith(".py")
    assert fmu.kernel.plain is compiled
    assert type(fmu.kernel.u) is (tuple if compiled else model.Inputs)

"""The models' ``update`` (fmu_common/adapter.py's model shape) on its cheap path.

What a step builds besides the mathematics is the FMUs' per-step cost
(docs/cosimulation.md, "The one adapter's compiled step"): no named tuple is
built through its interpreted ``__new__`` (a Python frame per value), and the
plant's ``update`` keeps the state and the inputs on floats (compiled: unboxed)
from its arguments to the new state, without the array API's conversions
(``as_state``, ``apply_actuator_limits``, ``integrate``).  Checked on the
interpreted modules, where every Python call is seen by the profiler.
"""

import sys

import pytest

from controllers import command, inner_loop, outer_loop
from controllers.inner_loop import EstimatorState, InnerLoopParameters
from controllers.outer_loop import OuterLoopGains, OuterLoopParameters
from plant import integration, model

TRIM = model.cruise_trim()
X = tuple(float(c) for c in TRIM.state)


def _calls(fn, *args):
    """fn(*args) and the code object of every Python frame it entered."""
    seen = []

    def profile(frame, event, arg):
        if event == "call":
            seen.append(frame.f_code)

    sys.setprofile(profile)
    try:
        result = fn(*args)
    finally:
        sys.setprofile(None)
    return result, seen


def _updates():
    p_cmd = command.CommandParameters()
    x_cmd = command.initial(0.0, command.Inputs(), p_cmd)
    u_outer = outer_loop.Inputs(*X[:5], *command.sample(0.0, x_cmd, command.Inputs(), p_cmd)[1:5],
                                model.CRUISE_V, 0.0)
    p_outer = OuterLoopParameters(OuterLoopGains(), model.VehicleParameters())
    u_inner = inner_loop.Inputs(*X[:5], 0.001, 0.0, 0.0, 0.0)
    return {
        "plant": (integration, (0.0, 0.01, X, integration.Inputs(TRIM.delta_e, TRIM.beta),
                                integration.StepSettings(model.VehicleParameters(), 0.01))),
        "inner": (inner_loop, (0.0, 0.01, EstimatorState(None, 0.0, 0.0), u_inner,
                               InnerLoopParameters())),
        "outer": (outer_loop, (0.0, 0.02, outer_loop.Integrators(0.0, 0.0), u_outer, p_outer)),
        "command": (command, (0.0, 0.02, x_cmd, command.Inputs(), p_cmd)),
    }


@pytest.mark.parametrize("name", ["plant", "inner", "outer", "command"])
def test_update_builds_no_named_tuple_through_its_interpreted_new(name):
    module, args = _updates()[name]
    (x, y), seen = _calls(module.update, *args)
    assert type(y) is module.Outputs
    # every named tuple's __new__ is one code shape: collections.namedtuple's
    # eval'd lambda (typing.NamedTuple makes one too)
    new = type(module.Outputs.__new__.__code__)
    built = [c for c in seen if isinstance(c, new) and c.co_filename == "<string>"
             and c.co_name == "<lambda>" and c.co_varnames[:1] == ("_cls",)]
    assert not built, f"{name}: update built {len(built)} named tuples through their __new__"


def test_the_plant_update_stays_on_floats_and_equals_the_array_api():
    _, args = _updates()["plant"]
    (x1, y), seen = _calls(integration.update, *args)
    entered = {c.co_name for c in seen}
    assert not entered & {"as_state", "apply_actuator_limits", "integrate"}, entered
    applied, _, _ = model.apply_actuator_limits((TRIM.delta_e, TRIM.beta), model.VehicleParameters())
    assert x1 == model.integrate(X, applied, 0.01, 0.01, model.VehicleParameters())
    assert tuple(y) == x1 + (x1[model.ALPHA] + x1[model.GAMMA],)

"""The closed loop without FMI: the same models, called in one process.

The reference for what the FMI layer costs (``benchmarks/bench_cosim.py``)
and for what the master computes: the same Gauss-Seidel multi-rate schedule
(command -> outer -> inner -> plant at each base step, each component at its
own step, sampled-data controllers) as one loop over the system description
(:data:`study.system.SIGNAL_FLOW_ORDER`, :data:`study.system.CONNECTIONS`),
calling what each FMU's step calls: its model's ``initial`` and ``update``
(the model shape, ``fmu_common/adapter.py``: :mod:`controllers.command`,
:mod:`controllers.outer_loop`, :mod:`controllers.inner_loop`,
:mod:`plant.integration`), each fed the outputs its connections carry.  The
master's result must equal it bit for bit (``tests/study/test_master_direct.py``).

Only the parameters the shipped scenarios set are mapped onto the models'
parameter objects; any other refuses with NotImplementedError rather than
being silently ignored.

Events (``[[events]]``, :mod:`study.events`) are applied here too, with the
same action objects the master uses (:func:`study.events.plan_events`), to
the inputs a component receives when it steps, so the bit-for-bit
comparison covers the master's timing of every event: which step of which
FMU gets the changed value.  Parameter events are mapped for the plant's
:class:`plant.model.VehicleParameters` only (others refuse with
NotImplementedError).  Without events a component's inputs are slices of
its sources' held outputs, nothing more.
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from dataclasses import fields
from importlib.machinery import EXTENSION_SUFFIXES
from math import gcd

import numpy as np

from controllers import command as cmd
from controllers import inner_loop, outer_loop
from controllers.inner_loop import InnerLoopParameters
from controllers.outer_loop import OuterLoopGains
from cosim.timing import base_step, event_ticks, to_fraction
from plant import integration, model
from plant.model import VehicleParameters
from study import system
from study.signals import DIRECT_SIGNALS

COLUMNS = DIRECT_SIGNALS
_VEHICLE = {f.name for f in fields(VehicleParameters)}


def _vehicle(values: dict, allowed) -> dict:
    out = {}
    for name, value in values.items():
        if name == "exponential_atmosphere":
            out["atmosphere"] = "exponential" if value else "constant"
        elif name in _VEHICLE and name in allowed:
            out[name] = value
        else:
            raise NotImplementedError(f"the direct loop does not map parameter {name!r}")
    return out


def parameters(scenario, parameters_by_component: dict | None = None):
    """The pure functions' parameter objects for ``scenario`` (after ``[vehicle]``)."""
    if parameters_by_component is None:
        from study.runner import prepare
        setup = prepare(scenario)
        parameters_by_component = {c.name: dict(c.parameters) for c in setup.components}
    p = {k: dict(v) for k, v in parameters_by_component.items()}
    command_fields = {f.name for f in fields(cmd.CommandParameters)}
    unknown = set(p["command"]) - command_fields
    if unknown:
        raise NotImplementedError(f"the direct loop does not map command parameters {unknown}")
    command_p = cmd.CommandParameters(**p["command"])
    plant = p["plant"]
    max_step = plant.pop("max_step", 0.01)
    V0, h0 = plant.pop("V0", model.CRUISE_V), plant.pop("h0", model.CRUISE_H)
    vehicle_p = VehicleParameters(**_vehicle(plant, _VEHICLE))
    outer = p["outer"]
    gains = OuterLoopGains(**{k: outer.pop(k) for k in list(outer)
                              if k in {f.name for f in fields(OuterLoopGains)}})
    outer_vehicle = VehicleParameters(**_vehicle(outer, outer_loop.VEHICLE_PARAMETERS
                                                 + ("eq1_as_printed",)))
    inner_vehicle = VehicleParameters(**_vehicle(p["inner"], inner_loop.VEHICLE_PARAMETERS))
    inner_p = InnerLoopParameters(vehicle=inner_vehicle)
    return command_p, vehicle_p, (V0, h0, max_step), gains, outer_vehicle, inner_p


def models() -> dict:
    """Each component's model module (its model shape, ``fmu_common/adapter.py``)."""
    return {"command": cmd, "outer": outer_loop, "inner": inner_loop, "plant": integration}


def wiring(modules: dict, names: tuple) -> list:
    """For each component (in ``names`` order), where its inputs come from:
    runs of consecutive outputs of one source, ``(source index, start, stop)``,
    in the order of its ``Inputs`` fields (:data:`study.system.CONNECTIONS`).

    Raises KeyError naming an input no connection feeds."""
    feeds = {(c.target, c.target_variable): (c.source, c.source_variable)
             for c in system.CONNECTIONS}
    result = []
    for name in names:
        spans: list = []
        for field in modules[name].Inputs._fields:
            if (name, field) not in feeds:
                raise KeyError(f"study.system.CONNECTIONS: no connection feeds {name}.{field}")
            source, var = feeds[(name, field)]
            i, j = names.index(source), modules[source].Outputs._fields.index(var)
            if spans and spans[-1][0] == i and spans[-1][2] == j:
                spans[-1] = (i, spans[-1][1], j + 1)
            else:
                spans.append((i, j, j + 1))
        result.append(tuple(spans))
    return result


def _take(spans: tuple):
    """``take(ys, k)``: the inputs, the sources' held outputs ``ys`` sliced by ``spans``."""
    def take(ys, k):
        u: tuple = ()
        for src, lo, hi in spans:
            u += ys[src][lo:hi]
        return u
    return take


def _stepper(i: int, h: float, update, spans: tuple, gather, params: list, xs: list, ys: list):
    """``step(t, k)``: component ``i`` steps its model by ``h`` at tick ``k``
    (time ``t``), from its state ``xs[i]`` and its inputs, into ``xs[i]``,
    ``ys[i]``; with ``params[i]``.

    Its inputs are ``gather(ys, k)``; with ``gather`` None, the held outputs
    ``spans`` names, read one by one into one tuple display: the function is
    written for this component's connections (its source text below: one
    Python frame, no slice, no concatenation per step), as
    ``collections.namedtuple`` writes its ``__new__``."""
    if gather is not None:
        def step(t, k):
            xs[i], ys[i] = update(t, h, xs[i], gather(ys, k), params[i])
        return step
    sources = sorted({src for src, _, _ in spans})
    items = "".join(f"y{src}[{j}], " for src, lo, hi in spans for j in range(lo, hi))
    source = ("def step(t, k):\n"
              + "".join(f"    y{src} = ys[{src}]\n" for src in sources)
              + f"    xs[{i}], ys[{i}] = update(t, h, xs[{i}], ({items}), params[{i}])\n")
    namespace = {"update": update, "h": h, "xs": xs, "ys": ys, "params": params}
    exec(compile(source, f"<study.direct step of component {i}>", "exec"), namespace)
    return namespace["step"]


def _gather(spans: tuple, named, acts: list, names: tuple):
    """``gather(ys, k)``: a component's inputs at tick ``k``, each through its
    event action in ``acts`` (``(input name, action)``) when it has one, as its
    ``Inputs`` when ``named`` (an interpreted model reads them by name; a
    compiled one by index); None when they are the plain values ``spans``
    names (:func:`_stepper` reads them)."""
    if not acts and named is None:
        return None
    take = _take(spans)
    where = [(names.index(name), action) for name, action in acts]

    def gather(ys, k):
        u = take(ys, k)
        if where:
            values = list(u)
            for j, action in where:
                values[j] = action(k, values[j])
            u = tuple(values)
        return u if named is None else tuple.__new__(named, u)
    return gather


def _recorder(names: tuple, modules: dict, ys: list):
    """``row(t)``: ``t`` and the values of :data:`COLUMNS` in the held outputs
    ``ys``, one tuple display written for them (as :func:`_stepper`'s)."""
    where = [(names.index(c), modules[c].Outputs._fields.index(v))
             for c, _, v in (s.partition(".") for s in COLUMNS)]
    source = ("def row(t):\n"
              + "".join(f"    y{i} = ys[{i}]\n" for i in sorted({i for i, _ in where}))
              + "    return (t, " + "".join(f"y{i}[{j}], " for i, j in where) + ")\n")
    namespace = {"ys": ys}
    exec(compile(source, "<study.direct row>", "exec"), namespace)
    return namespace["row"]


def run_direct(scenario, parameters_by_component: dict | None = None):
    """Co-simulate ``scenario`` with direct calls; return (structured array, wall seconds).

    One loop over the system's components (:data:`study.system.SIGNAL_FLOW_ORDER`),
    each stepping its model's ``update`` at its own step with the inputs its
    connections carry, as the master steps the FMUs.  The array has a
    ``time`` column and :data:`COLUMNS`, at the scenario's output interval,
    with the master's sampling convention.
    """
    command_p, vehicle_p, (V0, h0, max_step), gains, outer_vehicle, inner_p = parameters(
        scenario, parameters_by_component)
    names = system.SIGNAL_FLOW_ORDER
    modules = models()
    p = {"command": command_p, "outer": outer_loop.OuterLoopParameters(gains, outer_vehicle),
         "inner": inner_p, "plant": integration.StepSettings(vehicle_p, max_step)}
    steps = dict(scenario.steps)
    base, ratios = base_step(steps)
    acts, changes = _events(scenario, base, vehicle_p)
    base_f, t0 = float(base), scenario.start_time
    n_ticks = int((to_fraction(scenario.stop_time) - to_fraction(t0)) / base)
    every = int(to_fraction(scenario.output_interval) / base)
    spans = wiring(modules, names)
    plant = names.index("plant")

    wall0 = _time.perf_counter()
    trim = model.trim(V0, h0, vehicle_p)
    xs: list = [None] * len(names)
    ys: list = [None] * len(names)
    row = _recorder(names, modules, ys)
    xs[plant] = tuple(float(c) for c in trim.state)
    # the plant's outputs are its state's (study.system: initial_outputs_from_state)
    ys[plant] = integration.sample(t0, xs[plant], integration.Inputs(0.0, 0.0), p["plant"])
    params = [p[name] for name in names]
    steppers = []           # (component, its step) in signal-flow order
    for i, name in enumerate(names):
        m = modules[name]
        # a compiled model reads a named tuple's field by its index (fmu_common.adapter)
        named = None if m.__file__.endswith(tuple(EXTENSION_SUFFIXES)) else m.Inputs
        gather = _gather(spans[i], named, acts[name], m.Inputs._fields)
        steppers.append((name, _stepper(i, ratios[name] * base_f, m.update, spans[i], gather,
                                        params, xs, ys)))
        if i != plant:
            at_start = _gather(spans[i], named, [], ()) or _take(spans[i])   # no event acts here
            u = at_start(ys, 0)
            xs[i] = m.initial(t0, u, params[i])
            ys[i] = m.sample(t0, xs[i], u, params[i])
    # who steps at tick k: schedule[k % period], in signal-flow order
    period = 1
    for name in names:
        period = period * ratios[name] // gcd(period, ratios[name])
    schedule = [tuple(step for name, step in steppers if k % ratios[name] == 0)
                for k in range(period)]
    rows = np.empty((n_ticks // every + 1, len(COLUMNS) + 1))
    rows[0] = row(t0)
    for k in range(n_ticks):
        t = t0 + k * base_f
        if changes and k in changes:
            vehicle_p = dataclasses.replace(vehicle_p, **changes[k])
            params[plant] = integration.StepSettings(vehicle_p, max_step)
        for step in schedule[k % period]:
            step(t, k)
        if (k + 1) % every == 0:
            rows[(k + 1) // every] = row(t0 + (k + 1) * base_f)
    wall = _time.perf_counter() - wall0
    data = np.empty(len(rows), dtype=[("time", float)] + [(c, float) for c in COLUMNS])
    for j, name in enumerate(data.dtype.names):
        data[name] = rows[:, j]
    return data, wall


def _events(scenario, base, vehicle_p):
    """The scenario's events as this loop applies them: actions per receiver, plant changes.

    Returns
    -------
    acts : dict
        Receiving component -> list of ``(input, action)`` (study.events).
    changes : dict
        Base tick -> ``{VehicleParameters field: value}`` for the plant.
    """
    from cosim.event_actions import plan_events
    from cosim.event_types import ParameterEvent

    events = getattr(scenario, "events", ())
    for e in events:
        if isinstance(e, ParameterEvent) and (e.component != "plant"
                                              or e.parameter not in _VEHICLE):
            raise NotImplementedError(f"the direct loop does not map the parameter event on "
                                      f"{e.component}.{e.parameter}")
    acts = {c.name: [] for c in system.COMPONENTS}
    if not events:
        return acts, {}
    plan = plan_events(events, system.CONNECTIONS, event_ticks(scenario.start_time, base),
                       lambda comp, name: float(getattr(vehicle_p, name)))
    for (target, variable), action in plan.hand_over.items():
        acts[target].append((variable, action))
    changes = {k: {name: value for _, name, value in items}
               for k, items in plan.changes.items()}
    return acts, changes


def max_difference(a: np.ndarray, b: np.ndarray, column: str) -> float:
    """max |a - b| of one column over the common rows."""
    n = min(len(a), len(b))
    return float(np.max(np.abs(a[column][:n] - b[column][:n]))) if n else math.nan

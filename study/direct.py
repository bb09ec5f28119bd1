"""The closed loop without FMI: the same pure functions, called in one process.

The reference for what the FMI layer costs (``benchmarks/bench_cosim.py``)
and for what the master computes: the same Gauss-Seidel multi-rate schedule
(command -> outer -> inner -> plant at each base step, each component at its
own step, sampled-data controllers), calling what each FMU's ``step``
calls: :func:`controllers.command.outputs` / ``advance``,
:func:`controllers.outer_loop.evaluate` / ``advance_integrators``,
:func:`controllers.inner_loop.inner_loop_control` and
:func:`plant.model.integrate`.  The master's result must equal it to
rounding (``tests/test_master_direct.py``).

Only the parameters the shipped scenarios set are mapped onto the pure
functions' parameter objects; any other refuses with NotImplementedError
rather than being silently ignored.

Events (``[[events]]``, :mod:`study.events`) are applied here too, with the
same action objects the master uses (:func:`study.events.plan_events`), at
this loop's explicit hand-overs (a controller's measurements and commands
when it steps, the plant's elevator and throttle when it steps), so the
bit-for-bit comparison covers the master's timing of every event: which
step of which FMU gets the changed value.  Parameter events are mapped for
the plant's :class:`plant.model.VehicleParameters` only (others refuse with
NotImplementedError).  Without events the loop pays one test per step.
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from dataclasses import fields

import numpy as np

from controllers import command as cmd
from controllers import inner_loop, outer_loop
from controllers.inner_loop import InnerLoopParameters
from controllers.outer_loop import Integrators, Measurement, OuterLoopGains, Reference
from study import system
from study.signals import DIRECT_SIGNALS
from cosim.timing import base_step, event_ticks, to_fraction
from plant import model
from plant.model import VehicleParameters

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


def run_direct(scenario, parameters_by_component: dict | None = None):
    """Co-simulate ``scenario`` with direct calls; return (structured array, wall seconds).

    The array has a ``time`` column and :data:`COLUMNS`, at the scenario's
    output interval, with the master's sampling convention.
    """
    command_p, vehicle_p, (V0, h0, max_step), gains, outer_vehicle, inner_p = parameters(
        scenario, parameters_by_component)
    steps = dict(scenario.steps)
    base, ratios = base_step(steps)
    acts, changes = _events(scenario, base, vehicle_p)
    base_f, t0 = float(base), scenario.start_time
    n_ticks = int((to_fraction(scenario.stop_time) - to_fraction(t0)) / base)
    every = int(to_fraction(scenario.output_interval) / base)
    nc, no, ni, npl = (ratios[n] for n in ("command", "outer", "inner", "plant"))
    Hc, Ho, Hi, Hp = (r * base_f for r in (nc, no, ni, npl))

    wall0 = _time.perf_counter()
    trim = model.trim(V0, h0, vehicle_p)
    x = tuple(float(c) for c in trim.state)
    state = cmd.initial_state(t0, command_p)
    c_out = cmd.outputs(state, t0, command_p)
    integ = Integrators()

    outer_acts, inner_acts, plant_acts = acts["outer"], acts["inner"], acts["plant"]

    def outer_eval(t, k=None):
        if k is not None and outer_acts:
            v = _handed(k, outer_acts, V=x[0], h=x[1], gamma=x[2], alpha=x[3], q=x[4],
                        h_d=c_out.h_d, h_d_dot=c_out.h_d_dot, h_d_ddot=c_out.h_d_ddot,
                        h_d_dddot=c_out.h_d_dddot, V_d=c_out.V_d, V_d_dot=c_out.V_d_dot)
            meas = Measurement(v["V"], v["h"], v["gamma"], v["alpha"], v["q"])
            ref = Reference(v["h_d"], v["h_d_dot"], v["h_d_ddot"], v["h_d_dddot"], v["V_d"],
                            v["V_d_dot"])
        else:
            meas = Measurement(x[0], x[1], x[2], x[3], x[4])
            ref = Reference(c_out.h_d, c_out.h_d_dot, c_out.h_d_ddot, c_out.h_d_dddot,
                            c_out.V_d, c_out.V_d_dot)
        return outer_loop.evaluate(meas, ref, integ, gains, outer_vehicle)

    o_out = outer_eval(t0)
    gd_time = t0

    def inner_eval(t, k=None):
        if k is not None and inner_acts:
            v = _handed(k, inner_acts, V=x[0], h=x[1], gamma=x[2], alpha=x[3], q=x[4],
                        gamma_d=o_out.gamma_d, gamma_d_dot=o_out.gamma_d_dot,
                        gamma_d_ddot=o_out.gamma_d_ddot, gamma_d_time=gd_time)
            return inner_loop.inner_loop_control(t, v["V"], v["h"], v["gamma"], v["alpha"],
                                                 v["q"], v["gamma_d"], v["gamma_d_dot"],
                                                 v["gamma_d_ddot"], v["gamma_d_time"],
                                                 inner_p).delta_e
        return inner_loop.inner_loop_control(t, x[0], x[1], x[2], x[3], x[4], o_out.gamma_d,
                                             o_out.gamma_d_dot, o_out.gamma_d_ddot, gd_time,
                                             inner_p).delta_e

    delta_e = inner_eval(t0)
    rows = np.empty((n_ticks // every + 1, len(COLUMNS) + 1))

    def record(i, t):
        rows[i] = (t, x[1], x[0], x[2], x[3], x[4], c_out.h_d, c_out.V_d, o_out.gamma_d,
                   o_out.beta_c, delta_e)

    record(0, t0)
    for k in range(n_ticks):
        t = t0 + k * base_f
        if changes and k in changes:
            vehicle_p = dataclasses.replace(vehicle_p, **changes[k])
        if k % nc == 0:
            c_out = cmd.outputs(state, t, command_p)
            state = cmd.advance(state, t, Hc, command_p)
        if k % no == 0:
            o_out = outer_eval(t, k)
            gd_time = t
            integ = outer_loop.advance_integrators(integ, o_out, Ho)
        if k % ni == 0:
            delta_e = inner_eval(t, k)
        if k % npl == 0:
            if plant_acts:
                v = _handed(k, plant_acts, delta_e=delta_e, beta_c=o_out.beta_c)
                u, _, _ = model.apply_actuator_limits((v["delta_e"], v["beta_c"]), vehicle_p)
            else:
                u, _, _ = model.apply_actuator_limits((delta_e, o_out.beta_c), vehicle_p)
            x = model.integrate(x, u, Hp, max_step, vehicle_p)
        if (k + 1) % every == 0:
            record((k + 1) // every, t0 + (k + 1) * base_f)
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


def _handed(k: int, acts, **values) -> dict:
    """The values a component receives at tick ``k``, each through its event action."""
    for name, action in acts:
        values[name] = action(k, values[name])
    return values


def max_difference(a: np.ndarray, b: np.ndarray, column: str) -> float:
    """max |a - b| of one column over the common rows."""
    n = min(len(a), len(b))
    return float(np.max(np.abs(a[column][:n] - b[column][:n]))) if n else math.nan

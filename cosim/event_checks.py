"""Events checked against the built FMUs' modelDescriptions.

A parameter event names a Real parameter its FMU declares tunable, and sets
it inside its declared range (:func:`check_against_models`); the checks of
the file alone are :func:`study.events.parse`'s.
"""

from __future__ import annotations

from typing import Mapping, Optional, Sequence

from cosim.event_types import Event, EventError, ParameterEvent, target_value


def start_value(component: str, parameter: str, parameters: Mapping[str, Mapping], infos):
    """The value a parameter has when the run starts: the scenario's, else the start value."""
    if parameter in parameters.get(component, {}):
        return float(parameters[component][parameter])
    start = infos[component].variables[parameter].start
    return float(start)


def check_against_models(events: Sequence[Event], parameters: Mapping[str, Mapping],
                         infos: Mapping) -> None:
    """Check parameter events against the modelDescriptions (``cosim.instance.ModelInfo``).

    The parameter must exist, be Real, ``causality="parameter"`` and
    ``variability="tunable"``; the value it is set to (absolute, or the
    relative factor times the starting value) must be inside its declared
    ``[min, max]``.

    Raises
    ------
    EventError
    """
    for e in events:
        if not isinstance(e, ParameterEvent):
            continue
        info = infos[e.component]
        v = info.variables.get(e.parameter)
        if v is None or v.causality != "parameter":
            params = ", ".join(sorted(info.names("parameter")))
            raise EventError(f"{e.key}.set", f"{info.model_name} has no parameter "
                                             f"{e.parameter!r} (its parameters: {params})")
        if v.variability != "tunable":
            tunable = sorted(n for n, x in info.variables.items()
                             if x.causality == "parameter" and x.variability == "tunable")
            raise EventError(f"{e.key}.set", f"{e.component}.{e.parameter} is "
                                             f"{v.variability or 'fixed'} in "
                                             f"{info.model_name}'s modelDescription, not "
                                             "tunable: it cannot change during the run "
                                             f"(tunable: {', '.join(tunable) or 'none'})")
        if v.type != "Real":
            raise EventError(f"{e.key}.set", f"{e.component}.{e.parameter} is {v.type}; "
                                             "events set Real parameters")
        value = target_value(e, start_value(e.component, e.parameter, parameters, infos))
        unit = f" {v.unit}" if v.unit else ""
        if v.minimum is not None and value < v.minimum:
            raise EventError(f"{e.key}.value", f"{value:g}{unit} is below the minimum "
                                               f"{v.minimum:g} of {info.model_name}.{e.parameter}")
        if v.maximum is not None and value > v.maximum:
            raise EventError(f"{e.key}.value", f"{value:g}{unit} is above the maximum "
                                               f"{v.maximum:g} of {info.model_name}.{e.parameter}")


def not_tunable(events: Sequence[Event], infos: Mapping) -> Optional[str]:
    """Why the built FMUs cannot run these events (a parameter not tunable), or None.

    For tests that must skip until the plant's physical parameters become
    tunable: ``"plant.ce is not tunable in this build"``.
    """
    for e in events:
        if isinstance(e, ParameterEvent):
            v = infos[e.component].variables.get(e.parameter)
            if v is not None and v.variability != "tunable":
                return f"{e.component}.{e.parameter} is not tunable in this build"
    return None

"""The pilot's commands of a scenario, mapped onto CommandGenerator parameters.

``[altitude_command]`` (a square wave or a step through the third-order
filter) and ``[velocity_command]`` set parameters of the CommandGenerator
FMU; the tables below are the one place that knows their names.
"""

from __future__ import annotations

from typing import Mapping, Optional

from study.reader import Reader, ScenarioError

SHAPES = {"square": 0, "step": 1}       # CommandGenerator.h_shape
START = {"low": False, "high": True}    # CommandGenerator.h_start_high

ALTITUDE_KEYS = {
    # scenario key: (CommandGenerator parameter, unit, shapes it applies to)
    "base": ("h_base", "ft", ("square", "step")),
    "amplitude": ("h_amplitude", "ft", ("square", "step")),
    "period": ("h_period", "s", ("square",)),
    "start": ("h_start_high", None, ("square",)),
    "step_time": ("h_step_time", "s", ("step",)),
    "filter_start_altitude": ("h_d0", "ft", ("square", "step")),
}
VELOCITY_KEYS = {
    "base": ("V_base", "ft/s"),
    "step": ("V_step", "ft/s"),
    "step_time": ("V_step_time", "s"),
    "filter_time_constant": ("tau_V", "s"),
}


def read_commands(r: Reader, parameters: dict[str, dict[str, object]]) -> dict:
    """``[altitude_command]`` and ``[velocity_command]``, mapped onto CommandGenerator parameters.

    Adds them to ``parameters["command"]``; a parameter also set there is refused.
    """
    commands: dict[str, dict[str, object]] = {}
    command_params: dict[str, tuple[str, object]] = {}   # parameter -> (key, value)
    ar = r.sub("altitude_command")
    if ar is not None:
        shape = ar.string("shape", choices=tuple(SHAPES))
        command_params["h_shape"] = (ar.key("shape"), SHAPES[shape])
        for key, (pname, unit, shapes) in ALTITUDE_KEYS.items():
            if not ar.has(key):
                continue
            if shape not in shapes:
                raise ar.error(key, f"does not apply to shape {shape!r} "
                                    f"(it applies to: {', '.join(shapes)})")
            if key == "start":
                value = START[ar.string(key, choices=tuple(START))]
            else:
                value = ar.number(key, unit=unit)
            if key == "filter_start_altitude":
                command_params["filter_starts_at_command"] = (ar.key(key), False)
            command_params[pname] = (ar.key(key), value)
        ar.finish(allowed={"shape"} | set(ALTITUDE_KEYS))
        commands["altitude"] = {k: v for k, v in ar.table.items()}
    vr = r.sub("velocity_command")
    if vr is not None:
        for key, (pname, unit) in VELOCITY_KEYS.items():
            if vr.has(key):
                command_params[pname] = (vr.key(key), vr.number(key, unit=unit))
        vr.finish(allowed=set(VELOCITY_KEYS))
        commands["velocity"] = {k: v for k, v in vr.table.items()}
    for pname, (key, value) in command_params.items():
        if pname in parameters["command"]:
            raise ScenarioError(r.path, f"parameters.command.{pname}",
                                f"also set by {key}; set it in one place")
        parameters["command"][pname] = value
    return commands


def command_key(commands: Mapping[str, Mapping[str, object]], pname: str) -> Optional[str]:
    """The scenario key that set CommandGenerator parameter ``pname`` (None: no command did).

    ``commands`` is :attr:`study.scenario.Scenario.commands`.
    """
    for key, (p, _, _) in ALTITUDE_KEYS.items():
        if p == pname and key in commands.get("altitude", {}):
            return f"altitude_command.{key}"
    if pname == "h_shape" and "altitude" in commands:
        return "altitude_command.shape"
    if pname == "filter_starts_at_command" and "altitude" in commands:
        return "altitude_command.filter_start_altitude"
    for key, (p, _) in VELOCITY_KEYS.items():
        if p == pname and key in commands.get("velocity", {}):
            return f"velocity_command.{key}"
    return None

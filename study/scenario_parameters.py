"""FMU parameters of a scenario: ``[parameters.<component>]`` and ``[vehicle]``.

Parameter names are the FMUs' own, except the few spelled differently in
scenario files so they cannot be confused (:data:`PARAMETER_ALIASES`: the
SMC bounds ``smc_rho0``.. beside the air density ``rho0``).  ``[vehicle]``
sets a value on every FMU that declares the name (:func:`resolve_vehicle`).
:func:`check_parameter_values` checks names, types and ranges against the
built FMUs' modelDescriptions; :func:`model_mismatches` reports a
controller's model that differs from the plant.  ``scenario`` is a
:class:`study.scenario.Scenario` (not imported: the scenario imports this module).
"""

from __future__ import annotations

import math
from typing import Mapping, Optional

from study import system
from study.commands import command_key
from study.reader import Reader, ScenarioError, type_name

# Scenario spellings of FMU parameters whose FMU names are easy to confuse:
# the SMC's perturbation bounds rho_0, rho_1, rho_2 of eq. (16) (InnerLoop)
# beside the air density rho0 (every FMU with a vehicle model).  A scenario
# writes smc_rho0; the FMU's own spelling is refused with a hint.
PARAMETER_ALIASES = {
    "inner": {"smc_rho0": "rho_0", "smc_rho1": "rho_1", "smc_rho2": "rho_2"},
}


def refused_spelling(comp: Optional[str], pname: str) -> Optional[str]:
    """The scenario spelling to use instead of ``pname`` (an FMU name that has an alias)."""
    tables = [PARAMETER_ALIASES.get(comp, {})] if comp else list(PARAMETER_ALIASES.values())
    for table in tables:
        for alias, fmu_name in table.items():
            if pname == fmu_name:
                return alias
    return None


def fmu_parameter_name(comp: str, pname: str) -> str:
    """The FMU's variable name for the scenario spelling ``pname`` of component ``comp``."""
    return PARAMETER_ALIASES.get(comp, {}).get(pname, pname)


def scenario_parameter_name(comp: str, fmu_name: str) -> str:
    """The scenario spelling of the FMU variable ``fmu_name`` of ``comp`` (inverse of the above)."""
    return refused_spelling(comp, fmu_name) or fmu_name


def read_parameters(r: Reader) -> dict[str, dict[str, object]]:
    """``[parameters.<component>]``: FMU names (aliases mapped, see :data:`PARAMETER_ALIASES`)."""
    parameters: dict[str, dict[str, object]] = {c.name: {} for c in system.COMPONENTS}
    pr = r.sub("parameters")
    if pr is None:
        return parameters
    for comp in pr.table:
        if comp not in parameters:
            raise pr.error(comp, f"no FMU {comp!r} in the system (components: "
                                 f"{', '.join(parameters)})")
        table = pr.sub(comp)
        for pname, value in table.table.items():
            instead = refused_spelling(comp, pname)
            if instead is not None:
                raise table.error(pname, f"write {instead} (the FMU's {pname}): {pname} is too "
                                         "easily taken for the air density rho0")
            if isinstance(value, (dict, list)) or not isinstance(value, (bool, int, float)):
                raise table.error(pname, f"expected a number or a boolean, got "
                                         f"{type_name(value)} {value!r}")
            if isinstance(value, float) and not math.isfinite(value):
                raise table.error(pname, f"{value!r} is not a finite number")
            parameters[comp][fmu_parameter_name(comp, pname)] = value
    pr.finish()
    return parameters


def read_vehicle(r: Reader) -> dict[str, object]:
    """``[vehicle]``: values set on every FMU that declares the name."""
    vehicle: dict[str, object] = {}
    vt = r.sub("vehicle")
    if vt is None:
        return vehicle
    for pname, value in vt.table.items():
        instead = refused_spelling(None, pname)
        if instead is not None:
            raise vt.error(pname, f"{pname} is the SMC's perturbation bound, not a vehicle "
                                  f"parameter: write [parameters.inner] {instead}; the air "
                                  "density is rho0")
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise vt.error(pname, f"expected a finite number, got {type_name(value)} {value!r}")
        vehicle[pname] = value
    return vehicle


def check_parameter_values(scenario, infos: Mapping) -> None:
    """Every parameter the scenario sets (``[vehicle]`` applied) exists in its FMU's
    modelDescription, is a parameter, has the declared type and lies in ``[min, max]``.

    Raises
    ------
    ScenarioError
        Naming the key the value was written under (:func:`parameter_key`).
    """
    path = scenario.path
    for comp, values in resolve_vehicle(scenario, infos).items():
        info = infos[comp]
        for pname, value in values.items():
            key = parameter_key(scenario, comp, pname)
            v = info.variables.get(pname)
            if v is None:
                params = ", ".join(sorted(scenario_parameter_name(comp, n)
                                             for n in info.names("parameter")))
                raise ScenarioError(path, key, f"{info.model_name} has no parameter {pname!r} "
                                               f"(its parameters: {params})")
            if v.causality != "parameter":
                raise ScenarioError(path, key, f"{info.model_name}.{pname} is {v.causality}, "
                                               "not a parameter")
            if v.type == "Boolean":
                if not isinstance(value, bool):
                    raise ScenarioError(path, key, f"{info.model_name}.{pname} is Boolean: "
                                                   f"expected true or false, got {value!r}")
            elif v.type in ("Integer", "Enumeration"):
                if isinstance(value, bool) or not isinstance(value, int):
                    raise ScenarioError(path, key, f"{info.model_name}.{pname} is Integer: "
                                                   f"expected an integer, got {value!r}")
            elif v.type == "Real":
                if isinstance(value, bool):
                    raise ScenarioError(path, key, f"{info.model_name}.{pname} is Real "
                                                   f"[{v.unit}]: expected a number, got {value!r}")
            else:
                raise ScenarioError(path, key, f"{info.model_name}.{pname} is {v.type}; "
                                               "only numbers and booleans can be set")
            if not isinstance(value, bool):
                unit = f" {v.unit}" if v.unit else ""
                if v.minimum is not None and value < v.minimum:
                    if 0.0 < v.minimum < 1e-300:   # the FMU's way of saying "> 0"
                        raise ScenarioError(path, key, f"{value!r}{unit}: {info.model_name}."
                                                       f"{pname} must be positive (> 0; its "
                                                       f"declared minimum is {v.minimum:g})")
                    raise ScenarioError(path, key, f"{value!r}{unit} is below the minimum "
                                                   f"{v.minimum:g} of {info.model_name}.{pname}")
                if v.maximum is not None and value > v.maximum:
                    raise ScenarioError(path, key, f"{value!r}{unit} is above the maximum "
                                                   f"{v.maximum:g} of {info.model_name}.{pname}")


def resolve_vehicle(scenario, infos: Mapping) -> dict[str, dict[str, object]]:
    """Per-component parameters with ``[vehicle]`` applied to every FMU that declares the name.

    Raises
    ------
    ScenarioError
        For a ``[vehicle]`` name no FMU declares, or one also set under
        ``[parameters.<component>]``.
    """
    merged = {comp: dict(values) for comp, values in scenario.parameters.items()}
    for pname, value in scenario.vehicle.items():
        carriers = [comp for comp, info in infos.items()
                    if pname in info.variables and info.variables[pname].causality == "parameter"]
        if not carriers:
            raise ScenarioError(scenario.path, f"vehicle.{pname}",
                                "no FMU of the system has a parameter of this name")
        for comp in carriers:
            if pname in merged[comp]:
                raise ScenarioError(scenario.path, f"parameters.{comp}.{pname}",
                                    f"also set by vehicle.{pname}; set it in one place")
            merged[comp][pname] = value
    return merged


def model_mismatches(parameters: Mapping[str, Mapping[str, object]], infos: Mapping) -> list[str]:
    """Parameters the plant and a controller both declare but hold different values of.

    A controller's internal model then differs from the plant it controls: a
    legitimate robustness study, reported so it is never an accident.
    """
    notes = []
    plant = infos["plant"]
    for comp, info in infos.items():
        if comp == "plant":
            continue
        for name, v in info.variables.items():
            pv = plant.variables.get(name)
            if v.causality != "parameter" or pv is None or pv.causality != "parameter":
                continue
            mine = parameters.get(comp, {}).get(name, v.start)
            theirs = parameters.get("plant", {}).get(name, pv.start)
            if _as_float(mine) != _as_float(theirs):
                notes.append(f"model mismatch: {comp}.{name} = {mine} but plant.{name} = {theirs}")
    return notes


def _as_float(value):
    if isinstance(value, str):
        if value in ("true", "false"):
            return float(value == "true")
        return float(value)
    return float(value)


def parameter_key(scenario, comp: str, pname: str) -> str:
    """The scenario key that set FMU parameter ``pname`` of ``comp``."""
    if comp == "command":
        key = command_key(scenario.commands, pname)
        if key is not None:
            return key
    if pname in scenario.vehicle and pname not in scenario.parameters.get(comp, {}):
        return f"vehicle.{pname}"
    return f"parameters.{comp}.{scenario_parameter_name(comp, pname)}"

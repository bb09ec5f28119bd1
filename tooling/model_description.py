"""The modelDescription.xml of an FMU, written from its class's declarations.

:func:`fmi2_description` writes the whole FMI 2.0 description from one
instance of the FMU class: the model's attributes (``modelName``, the GUID,
``description``, ``author``, ``license``, ``version``, ``copyright``,
``log_categories``, ``default_experiment``: the class's, else the
instance's), what the project's binary does (:data:`FMI2_COSIMULATION`,
:data:`FMI2_MODEL_EXCHANGE`), one ``ScalarVariable`` per registered
variable (pythonfmu's ``vars``: name, value reference, causality,
variability, initial, start) and, for a class of the project
(:class:`fmu_common.variables.VariableInfo` in ``variable_info``), units,
ranges, ``UnitDefinitions``, output dependencies and ``InitialUnknowns``, so
that a user who opens the FMU in another tool knows what each signal is.
A slave without ``variable_info`` (a test probe) gets what pythonfmu's own
writer gives it: no units, its outputs without dependencies.

Dependencies (FMI 2.0, ``ModelStructure``): an ``Outputs`` entry lists the
inputs the output depends on directly at a communication point; a
``Derivatives`` entry (Model Exchange) the states and inputs a state
derivative depends on (``VariableInfo.dependencies``, the structure of the
model's Jacobian); an
``InitialUnknowns`` entry lists the knowns of Initialization Mode its value
after initialization depends on: inputs and variables with
``initial="exact"`` (our parameters).  Without the attribute a tool must
assume every known, and OMSimulator then reports an algebraic loop through
the four FMUs and iterates.  We write the inputs each output declares
(``VariableInfo.initial_dependencies``, else ``dependencies``) and every
parameter of the FMU: conservative (initialize() reads the parameters), true,
and without inputs where there are none (the plant's state outputs).

:func:`fmi3_description` derives the FMI 3.0 description from the FMI 2.0
one, element for element.
"""

from __future__ import annotations

import datetime
import re
from enum import Enum
from xml.dom.minidom import parseString
from xml.etree import ElementTree as ET

# Base units of the project's unit strings: SI exponents and the factor to SI.
_BASE = {
    "ft": ({"m": 1}, 0.3048),
    "s": ({"s": 1}, 1.0),
    "rad": ({"rad": 1}, 1.0),
    "slug": ({"kg": 1}, 14.593902937206364),
    "lbf": ({"kg": 1, "m": 1, "s": -2}, 4.4482216152605),
}
_TOKEN = re.compile(r"^([a-z]+)(-?\d+)?$")


def si_definition(unit: str) -> tuple[dict[str, int], float]:
    """SI exponents and factor of a unit string such as ``slug/ft3`` or ``lbf.ft``.

    Grammar: ``numerator[/denominator]``, each a ``.``-separated product of
    base units with optional integer exponents; ``1`` is dimensionless.

    Raises
    ------
    ValueError
        For a unit string that is not of that form or names an unknown unit.
    """
    exponents: dict[str, int] = {}
    factor = 1.0
    parts = unit.split("/")
    if len(parts) > 2 or not unit:
        raise ValueError(f"unit {unit!r}: expected 'a.b/c.d'")
    for sign, part in zip((1, -1), parts):
        if part == "1":
            continue
        for token in part.split("."):
            match = _TOKEN.match(token)
            if not match or match.group(1) not in _BASE:
                raise ValueError(f"unit {unit!r}: unknown factor {token!r} "
                                 f"(known: {', '.join(_BASE)})")
            power = sign * int(match.group(2) or 1)
            base_exponents, base_factor = _BASE[match.group(1)]
            for key, value in base_exponents.items():
                exponents[key] = exponents.get(key, 0) + power * value
            factor *= base_factor ** power
    return {k: v for k, v in exponents.items() if v}, factor


# What the project's FMI 2.0 binary (fmu_common/native/*.c) does, as the
# CoSimulation element states it; the ModelExchange element of a class whose
# ``model_exchange`` is true (fmu_common.model_exchange: exact directional
# derivatives, no event indicators, no discrete states).
FMI2_COSIMULATION = {"needsExecutionTool": "false", "canHandleVariableCommunicationStepSize": "true",
                     "canInterpolateInputs": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
                     "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
                     "canNotUseMemoryManagementFunctions": "true", "canRunAsynchronuously": "false",
                     "providesDirectionalDerivative": "false", "maxOutputDerivativeOrder": "0"}
FMI2_MODEL_EXCHANGE = {"needsExecutionTool": "false", "completedIntegratorStepNotNeeded": "true",
                       "canBeInstantiatedOnlyOncePerProcess": "false",
                       "canNotUseMemoryManagementFunctions": "true", "canGetAndSetFMUstate": "true",
                       "canSerializeFMUstate": "true", "providesDirectionalDerivative": "true"}
MODEL_ATTRIBUTES = ("description", "author", "license", "version", "copyright")


def _declared(slave, name: str):
    """A model attribute as pythonfmu reads it: the class's, else the instance's."""
    return getattr(type(slave), name, getattr(slave, name, None))


def _kind(var) -> str:
    """``Real``, ``Integer``, ``Boolean`` or ``String``: a pythonfmu variable's FMI type."""
    from pythonfmu.variables import Boolean, Integer, Real, String

    for kind in (Real, Integer, Boolean, String):
        if isinstance(var, kind):
            return kind.__name__
    raise ValueError(f"variable {var.name!r}: {type(var).__name__} is not a pythonfmu variable type")


def _start_text(var) -> str | None:
    """The ``start`` attribute of a pythonfmu variable, as pythonfmu writes it:
    the instance's value where FMI 2.0 requires a start (inputs, parameters,
    ``initial`` exact or approx, constants), else the variable's own start;
    a Real as Python's ``repr``, the shortest text that reads back as the
    same double (pythonfmu's 16 significant digits are one unit in the last
    place off for some values: an importer setting the start would change
    the parameter)."""
    from pythonfmu.variables import ScalarVariable

    kind = _kind(var)
    if ScalarVariable.requires_start(var):
        value = {"Real": float, "Integer": int, "Boolean": bool, "String": str}[kind](var.getter())
    else:
        value = getattr(var, "start", None)
    if value is None:
        return None
    if kind == "Real":
        return repr(float(value))
    return str(value).lower() if kind == "Boolean" else str(value)


def fmi2_description(slave, generation_tool: str) -> bytes:
    """The FMI 2.0 modelDescription.xml of ``slave`` (an instance of the FMU
    class; module docstring), pretty-printed UTF-8.

    Raises
    ------
    ValueError
        For a class with ``variable_info`` whose variable has no declaration
        there, no description, or (Real) no unit, or a unit string
        :func:`si_definition` does not know.
    """
    from pythonfmu.enums import Fmi2Causality, Fmi2Initial

    identifier = slave.modelName
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": identifier, "guid": str(slave.guid),
        "generationTool": generation_tool,
        "generationDateAndTime": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "variableNamingConvention": "structured"})
    for name in MODEL_ATTRIBUTES:
        if _declared(slave, name) is not None:
            root.set(name, str(_declared(slave, name)))
    if getattr(type(slave), "model_exchange", False):
        ET.SubElement(root, "ModelExchange", {"modelIdentifier": identifier, **FMI2_MODEL_EXCHANGE})
    ET.SubElement(root, "CoSimulation", {"modelIdentifier": identifier, **FMI2_COSIMULATION})

    variables = list(slave.vars.values())
    declarations = getattr(slave, "variable_info", None)
    info = {}
    if declarations is not None:
        for var in variables:
            if var.name not in declarations:
                raise ValueError(f"variable {var.name!r} has no declaration in the FMU class")
            info[var.name] = declarations[var.name]
            if not var.description:
                raise ValueError(f"variable {var.name!r} has no description")
            if info[var.name].type == "Real" and not info[var.name].unit:
                raise ValueError(f"Real variable {var.name!r} has no unit")
        units = ET.SubElement(root, "UnitDefinitions")
        for unit in sorted({i.unit for i in info.values() if i.type == "Real" and i.unit}):
            exponents, factor = si_definition(unit)
            unit_el = ET.SubElement(units, "Unit", name=unit)
            if exponents or factor != 1.0:
                attrib = {k: str(v) for k, v in exponents.items()}
                if factor != 1.0:
                    attrib["factor"] = repr(factor)
                ET.SubElement(unit_el, "BaseUnit", attrib)
    if slave.log_categories:
        categories = ET.SubElement(root, "LogCategories")
        for name, text in slave.log_categories.items():
            ET.SubElement(categories, "Category", {"name": name, "description": text})
    experiment = _declared(slave, "default_experiment")
    if experiment is not None:
        ET.SubElement(root, "DefaultExperiment", {
            key: str(value) for key, value in (
                ("startTime", experiment.start_time), ("stopTime", experiment.stop_time),
                ("stepSize", experiment.step_size), ("tolerance", experiment.tolerance))
            if value is not None})

    index = {var.name: i for i, var in enumerate(variables, start=1)}
    model_variables = ET.SubElement(root, "ModelVariables")
    for var in variables:
        attrib = {"name": var.name, "valueReference": str(var.value_reference)}
        for key in ("description", "causality", "variability", "initial"):
            value = getattr(var, key)
            if value is not None:
                attrib[key] = value.name if isinstance(value, Enum) else str(value)
        element = ET.SubElement(model_variables, "ScalarVariable", attrib)
        typed = ET.SubElement(element, _kind(var))
        start = _start_text(var)
        if start is not None:
            typed.set("start", start)
        declared = info.get(var.name)
        if declared is None:
            continue
        if declared.type == "Real":
            typed.set("unit", declared.unit)
        for key, bound in (("min", declared.minimum), ("max", declared.maximum)):
            if bound is not None:
                typed.set(key, repr(float(bound)) if declared.type == "Real" else str(bound))
        if declared.derivative is not None:
            typed.set("derivative", str(index[declared.derivative]))

    structure = ET.SubElement(root, "ModelStructure")
    outputs = [var for var in variables if var.causality == Fmi2Causality.output]
    if outputs:
        outputs_el = ET.SubElement(structure, "Outputs")
        for var in outputs:
            attrib = {"index": str(index[var.name])}
            dependencies = info[var.name].dependencies if info else None
            if dependencies is not None:
                attrib["dependencies"] = " ".join(str(index[d]) for d in dependencies)
            ET.SubElement(outputs_el, "Unknown", attrib)
    if not info:
        return _pretty(root)
    # Model Exchange: each state derivative with the states and inputs it
    # depends on (its declared dependencies).
    derivatives = [info[var.name] for var in variables if info[var.name].derivative is not None]
    if derivatives:
        derivatives_el = ET.SubElement(structure, "Derivatives")
        for declared in derivatives:
            ET.SubElement(derivatives_el, "Unknown", {
                "index": str(index[declared.name]),
                "dependencies": " ".join(str(i) for i in sorted(index[d] for d in declared.dependencies or ()))})
    # FMI 2.0: the outputs with initial="calculated", the calculated
    # parameters and the state derivatives, each with the knowns it depends
    # on (module docstring).
    initial = [info[var.name] for var in variables
               if var.causality == Fmi2Causality.calculatedParameter or info[var.name].derivative is not None
               or (var.causality == Fmi2Causality.output and var.initial == Fmi2Initial.calculated)]
    if initial:
        initial_el = ET.SubElement(structure, "InitialUnknowns")
        for declared in initial:
            ET.SubElement(initial_el, "Unknown", {
                "index": str(index[declared.name]),
                "dependencies": " ".join(str(i) for i in initial_dependencies(declared, info, index))})
    return _pretty(root)


def _pretty(root: ET.Element) -> bytes:
    return parseString(ET.tostring(root, "UTF-8")).toprettyxml(indent="  ", encoding="UTF-8")


def initial_dependencies(info, variable_info: dict, index: dict) -> list[int]:
    """Sorted 1-based indices of the knowns the initial unknown ``info`` depends on.

    The inputs of ``info.initial_dependencies`` (else ``info.dependencies``)
    and every parameter (``initial="exact"``).

    Raises
    ------
    ValueError
        If a declared dependency is not an input of the FMU.
    """
    inputs = info.initial_dependencies if info.initial_dependencies is not None else info.dependencies
    names = set()
    for name in inputs or ():
        known = variable_info.get(name)
        if known is None or known.causality != "input":
            raise ValueError(f"{info.name}: initial dependency {name!r} is not an input")
        names.add(name)
    names.update(n for n, v in variable_info.items() if v.causality == "parameter")
    return sorted(index[n] for n in names)


# ---------------------------------------------------------------------------- FMI 3.0
# The FMI 3.0 co-simulation description of an FMU is written from its
# FMI 2.0 one (above: the class's variables and declarations), element for
# element, so both versions state the same
# variables, units, ranges, starts, dependencies and experiment: one
# definition of each, in the FMU class.
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
# Display units offered with a unit (FMI 3.0 <DisplayUnit>): degrees for angles.
DISPLAY_UNITS = {"rad": ("deg", 180.0 / 3.141592653589793), "rad/s": ("deg/s", 180.0 / 3.141592653589793)}
# The co-simulation capabilities of fmu_common/native/fmi3_python.c.
FMI3_COSIMULATION = {"needsExecutionTool": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
                     "canGetAndSetFMUState": "true", "canSerializeFMUState": "true",
                     "providesDirectionalDerivatives": "false", "providesAdjointDerivatives": "false",
                     "canHandleVariableCommunicationStepSize": "true", "maxOutputDerivativeOrder": "0",
                     "providesIntermediateUpdate": "false", "mightReturnEarlyFromDoStep": "false",
                     "canReturnEarlyAfterIntermediateUpdate": "false", "hasEventMode": "false",
                     "providesEvaluateDiscreteStates": "false"}
# The Model Exchange capabilities of the same binary, for an FMU whose FMI 2.0
# description has a ModelExchange element (fmu_common.model_exchange: exact
# directional derivatives, no event indicators, no discrete states).
FMI3_MODEL_EXCHANGE = {"needsExecutionTool": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
                       "canGetAndSetFMUState": "true", "canSerializeFMUState": "true",
                       "providesDirectionalDerivatives": "true", "providesAdjointDerivatives": "false",
                       "providesPerElementDependencies": "false", "needsCompletedIntegratorStep": "false",
                       "providesEvaluateDiscreteStates": "false"}


def fmi3_description(fmi2_xml: bytes, generation_tool: str | None = None) -> bytes:
    """The FMI 3.0 co-simulation modelDescription.xml of the completed FMI 2.0 one.

    The GUID becomes the ``instantiationToken``; each ``ScalarVariable`` a
    typed element (``Float64``, ``Int32``, ``Boolean``, ``String``) with the
    same attributes; the ``ModelStructure`` the same dependencies, named by
    value reference (FMI 3.0) instead of index.  A ``ModelExchange``
    element (the FMU is Model Exchange too) becomes the FMI 3.0 one
    (:data:`FMI3_MODEL_EXCHANGE`), its ``derivative`` attributes name the
    state's value reference, its ``Derivatives`` become
    ``ContinuousStateDerivative`` and the initial unknowns keep the states
    and derivatives; without it those are not carried over (co-simulation
    only).

    Raises
    ------
    ValueError
        For a variable type FMI 3.0 has no counterpart for here (Enumeration).
    """
    old = ET.fromstring(fmi2_xml)
    keep = ("modelName", "description", "author", "version", "copyright", "license",
            "generationTool", "generationDateAndTime", "variableNamingConvention")
    root = ET.Element("fmiModelDescription", {"fmiVersion": "3.0", "modelName": old.get("modelName"),
                                              "instantiationToken": old.get("guid")})
    for key in keep:
        if old.get(key) is not None:
            root.set(key, old.get(key))
    if generation_tool:
        root.set("generationTool", generation_tool)
    cosim = old.find("CoSimulation")
    model_exchange = old.find("ModelExchange")
    if model_exchange is not None:
        ET.SubElement(root, "ModelExchange", {"modelIdentifier": model_exchange.get("modelIdentifier"),
                                              **FMI3_MODEL_EXCHANGE})
    ET.SubElement(root, "CoSimulation", {"modelIdentifier": cosim.get("modelIdentifier"), **FMI3_COSIMULATION})
    units = old.find("UnitDefinitions")
    if units is not None:
        new_units = ET.SubElement(root, "UnitDefinitions")
        for unit in units:
            new_unit = ET.SubElement(new_units, "Unit", dict(unit.attrib))
            for base in unit:
                ET.SubElement(new_unit, "BaseUnit", dict(base.attrib))
            if unit.get("name") in DISPLAY_UNITS:
                name, factor = DISPLAY_UNITS[unit.get("name")]
                ET.SubElement(new_unit, "DisplayUnit", {"name": name, "factor": repr(factor)})
    categories = old.find("LogCategories")
    if categories is not None:
        new_categories = ET.SubElement(root, "LogCategories")
        for category in categories:
            text = (category.get("description") or "").replace("fmi2", "fmi3")
            ET.SubElement(new_categories, "Category", {"name": category.get("name"), "description": text})
    experiment = old.find("DefaultExperiment")
    if experiment is not None:
        ET.SubElement(root, "DefaultExperiment", dict(experiment.attrib))

    variables = ET.SubElement(root, "ModelVariables")
    scalars = list(old.find("ModelVariables"))
    # FMI 3.0 requires the independent variable; its value reference is the
    # first after the slave's 0 .. n-1 (fmu_common/native/fmi3_python.c
    # answers it: read-only, the host's time).
    time_vr = len(scalars)
    if sorted(int(sv.get("valueReference")) for sv in scalars) != list(range(time_vr)):
        raise ValueError("the value references are not 0 .. n-1: the FMI 3.0 binary's 'time' "
                         "would collide")
    ET.SubElement(variables, "Float64", {"name": "time", "valueReference": str(time_vr),
                                         "description": "simulation time", "causality": "independent",
                                         "variability": "continuous", "unit": "s"})
    vr_of = {i: sv.get("valueReference") for i, sv in enumerate(scalars, start=1)}  # FMI 2.0 index -> vr
    causality = {}
    for i, sv in enumerate(scalars, start=1):
        typed = sv[0]
        if typed.tag not in FMI3_TYPES:
            raise ValueError(f"variable {sv.get('name')!r}: type {typed.tag} has no FMI 3.0 form here")
        attrib = {key: sv.get(key) for key in ("name", "valueReference", "description", "causality",
                                               "variability", "initial") if sv.get(key) is not None}
        causality[i] = sv.get("causality", "local")
        for key in ("declaredType", "quantity", "unit", "displayUnit", "min", "max", "nominal"):
            if typed.get(key) is not None:
                attrib[key] = typed.get(key)
        if typed.tag == "Real" and typed.get("unit") in DISPLAY_UNITS and "displayUnit" not in attrib:
            attrib["displayUnit"] = DISPLAY_UNITS[typed.get("unit")][0]
        if typed.tag != "String" and typed.get("start") is not None:
            attrib["start"] = typed.get("start")
        if model_exchange is not None and typed.get("derivative") is not None:
            attrib["derivative"] = vr_of[int(typed.get("derivative"))]
        element = ET.SubElement(variables, FMI3_TYPES[typed.tag], attrib)
        if typed.tag == "String" and typed.get("start") is not None:
            ET.SubElement(element, "Start", {"value": typed.get("start")})

    structure = ET.SubElement(root, "ModelStructure")
    old_structure = old.find("ModelStructure")

    def unknowns(section: str, tag: str, admit) -> None:
        found = old_structure.find(section) if old_structure is not None else None
        for unknown in (found if found is not None else ()):
            index = int(unknown.get("index"))
            if not admit(index):
                continue
            attrib = {"valueReference": vr_of[index]}
            if unknown.get("dependencies") is not None:
                attrib["dependencies"] = " ".join(vr_of[int(d)] for d in unknown.get("dependencies").split())
            ET.SubElement(structure, tag, attrib)
    unknowns("Outputs", "Output", lambda i: True)
    if model_exchange is not None:
        unknowns("Derivatives", "ContinuousStateDerivative", lambda i: True)
    unknowns("InitialUnknowns", "InitialUnknown",
             lambda i: model_exchange is not None or causality[i] in ("output", "calculatedParameter"))
    for element in root.iter():
        element.tail = None
    return parseString(ET.tostring(root, "UTF-8")).toprettyxml(indent="  ", encoding="UTF-8")

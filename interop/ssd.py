"""The closed loop's ``SystemStructure.ssd`` (SSP 1.0), built from :mod:`study.system`.

:func:`build_ssd` writes, from the same description the master uses
(``study.system.COMPONENTS`` and ``CONNECTIONS``):

* one ``ssd:Component`` per FMU instance, with a connector for each of its
  connected outputs and inputs only (``fmpy.ssp.simulation`` wires a
  declared but unconnected input wrongly; see ``docs/interop.md``), typed and
  with the unit of the FMU's variable;
* one ``ssd:Connection`` per connection (the units of both ends must agree:
  :func:`system_problems`);
* each component's parameter values (every ``causality="parameter"``
  variable, at the FMU's start value unless overridden) as an inline
  ``ssv:ParameterSet``;
* step sizes for other masters (:func:`step_plan`): Open Simulation
  Platform's ``osp:StepSizeHint`` per component and ``osp:FixedStepAlgorithm
  baseStepSize`` in the DefaultExperiment (libcosim, ecos), and
  OMSimulator's ``oms:FixedStepMaster`` (one step for all FMUs: the base step).

One SSD cannot serve every tool (:data:`TOOLS`): libcosim takes each FMU's
own step only from an ``osp:StepSizeHint`` inside its ``ssd:Component``
(without one the FMU steps at the base step), while OMSimulator's importer
aborts on any ``ssd:Annotations`` inside an ``ssd:Component`` ("Unexpected
tag ssd:Annotations", valid SSP 1.0 though).  ``tool="libcosim"`` (the
default, the build's SSP) writes the hints; ``tool="omsimulator"`` leaves
every component without annotations, so every FMU steps at the base step
(``oms:FixedStepMaster``).  Both carry the same system, connections,
parameters and DefaultExperiment.

The SSD's root and its system are named after the scenario the SSP carries
(:func:`system_name`; :data:`SYSTEM_NAME` without one): OMSimulator names
its results ``<name>.<name>.plant.h``.

The prefixes are fixed (``ssd``, ``ssc``, ``ssv``, ``osp``, ``oms``) because
libcosim matches element names with their prefix.
"""

from __future__ import annotations

import datetime
import math
import re
from dataclasses import dataclass
from xml.etree import ElementTree as ET

SYSTEM_NAME = "HypersonicClosedLoop"
SYSTEM_DESCRIPTION = ("Closed loop of Fuzzy tracking control design for hypersonic vehicles via "
                      "T-S model: command generator, outer loop (dynamic inversion with PI), inner "
                      "loop (T-S fuzzy sliding mode control), generic hypersonic vehicle")
# The paper scenario's horizon (two periods of the 100 s square wave).
DEFAULT_STOP_TIME = 200.0
TOOLS = ("libcosim", "omsimulator")
"""The tools an SSP is written for (see the module docstring); fmpy.ssp reads
either."""


def system_name(scenario_name: str) -> str:
    """The SSD system's name for a scenario: its name with every character but a
    letter, digit or ``_`` as ``_`` (tools join names with dots), never starting
    with a digit."""
    name = re.sub(r"[^A-Za-z0-9_]", "_", scenario_name)
    return name if re.match(r"[A-Za-z_]", name) else f"_{name}"

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
OSP_ANNOTATION = "com.opensimulationplatform"
OMS_ANNOTATION = "org.openmodelica"
FMU_MIME = "application/x-fmu-sharedlibrary"
_BASE_UNIT_KEYS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


def _q(tag: str) -> str:
    prefix, local = tag.split(":")
    return f"{{{NS[prefix]}}}{local}"


def _el(parent, tag: str, **attrib) -> ET.Element:
    return ET.SubElement(parent, _q(tag), {k: str(v) for k, v in attrib.items() if v is not None})


def _float(value: float) -> str:
    return repr(float(value))


@dataclass(frozen=True)
class StepPlan:
    """Base step and each component's step as an integer multiple of it."""

    base_step: float
    steps: dict[str, float]
    multiples: dict[str, int]


def step_plan(components, step_sizes: dict[str, float] | None = None) -> StepPlan:
    """The base step (the smallest step) and each component's multiple of it.

    Raises
    ------
    ValueError
        A step that is not positive or not an integer multiple of the base
        step (libcosim would silently round it), naming the component.
    """
    steps = {c.name: float((step_sizes or {}).get(c.name, c.step_size)) for c in components}
    for name, step in steps.items():
        if not (math.isfinite(step) and step > 0.0):
            raise ValueError(f"component {name!r}: step size {step!r} s must be positive")
    base = min(steps.values())
    multiples = {}
    for name, step in steps.items():
        ratio = step / base
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(f"component {name!r}: step size {step!r} s is not an integer "
                             f"multiple of the base step {base!r} s (ratio {ratio:.6g})")
        multiples[name] = int(round(ratio))
    return StepPlan(base, steps, multiples)


def system_problems(components, connections, model_descriptions: dict) -> list[str]:
    """What is wrong with the system description against the built FMUs:
    unknown instances or variables, wrong causalities, type or unit mismatches,
    inputs fed twice.  Empty when the SSP can be written."""
    problems = []
    variables = {name: {v.name: v for v in md.modelVariables}
                 for name, (_, md) in model_descriptions.items()}
    fed = {}
    for con in connections:
        ends = []
        for instance, var, causality in ((con.source, con.source_variable, "output"),
                                         (con.target, con.target_variable, "input")):
            if instance not in variables:
                problems.append(f"connection {con}: no component {instance!r}")
                ends.append(None)
                continue
            v = variables[instance].get(var)
            if v is None:
                problems.append(f"connection {con}: {instance} has no variable {var!r}")
            elif v.causality != causality:
                problems.append(f"connection {con}: {instance}.{var} is {v.causality}, "
                                f"expected {causality}")
            ends.append(v)
        if None not in ends:
            src, dst = ends
            if src.type != dst.type:
                problems.append(f"{con.source}.{con.source_variable} ({src.type}) -> "
                                f"{con.target}.{con.target_variable} ({dst.type}): types differ")
            elif src.type == "Real" and src.unit != dst.unit:
                problems.append(f"{con.source}.{con.source_variable} [{src.unit}] -> "
                                f"{con.target}.{con.target_variable} [{dst.unit}]: units differ")
        key = (con.target, con.target_variable)
        if key in fed:
            problems.append(f"input {con.target}.{con.target_variable} is fed twice "
                            f"({fed[key]} and {con.source}.{con.source_variable})")
        fed[key] = f"{con.source}.{con.source_variable}"
    return problems


def build_ssd(components, connections, model_descriptions: dict, plan: StepPlan,
              parameters: dict[str, dict[str, object]] | None = None,
              start_time: float = 0.0, stop_time: float = DEFAULT_STOP_TIME,
              name: str = SYSTEM_NAME, tool: str = "libcosim") -> ET.Element:
    """The ``ssd:SystemStructureDescription`` element of the system.

    Parameters
    ----------
    components, connections
        As in :mod:`study.system`.
    model_descriptions : dict
        ``{instance: (fmu path, fmpy ModelDescription)}``.
    plan : StepPlan
    parameters : dict, optional
        ``{instance: {parameter: value}}`` overriding the FMUs' start values.
    name : str
        The SSD's and its system's name.
    tool : {"libcosim", "omsimulator"}
        ``"omsimulator"``: no ``ssd:Annotations`` inside the components (no
        step hints; see the module docstring).
    """
    if tool not in TOOLS:
        raise ValueError(f"tool {tool!r}: an SSP is written for one of {', '.join(TOOLS)}")
    problems = system_problems(components, connections, model_descriptions)
    parameters = parameters or {}
    for instance, values in parameters.items():
        if instance not in model_descriptions:
            problems.append(f"parameter override for unknown component {instance!r}")
            continue
        md = model_descriptions[instance][1]
        known = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
        for pname, value in values.items():
            v = known.get(pname)
            if v is None:
                problems.append(f"{instance}: no parameter {pname!r}")
            elif v.type in ("Real", "Integer") and (
                    (v.min is not None and float(value) < float(v.min))
                    or (v.max is not None and float(value) > float(v.max))):
                problems.append(f"{instance}.{pname} = {value!r} is outside [{v.min}, {v.max}]")
    if problems:
        raise ValueError("cannot write the SSP:\n  " + "\n  ".join(problems))

    root = ET.Element(_q("ssd:SystemStructureDescription"), {
        "version": "1.0", "name": name,
        "generationTool": f"hypersonic-fmi interop/ssp.py, for {tool}",
        "generationDateAndTime": datetime.datetime.now(datetime.timezone.utc)
        .replace(microsecond=0).isoformat().replace("+00:00", "Z")})
    system = _el(root, "ssd:System", name=name, description=SYSTEM_DESCRIPTION)
    elements = _el(system, "ssd:Elements")
    units: dict[str, object] = {}
    for c in components:
        path, md = model_descriptions[c.name]
        variables = {v.name: v for v in md.modelVariables}
        for u in md.unitDefinitions:
            units.setdefault(u.name, u)
        comp = _el(elements, "ssd:Component", name=c.name, type=FMU_MIME,
                   source=f"resources/{path.name}", description=c.description)
        declared = []
        for con in connections:
            if con.source == c.name and (con.source_variable, "output") not in declared:
                declared.append((con.source_variable, "output"))
        for con in connections:
            if con.target == c.name:
                declared.append((con.target_variable, "input"))
        connectors = _el(comp, "ssd:Connectors") if declared else None
        for var_name, kind in declared:
            v = variables[var_name]
            conn = _el(connectors, "ssd:Connector", name=var_name, kind=kind)
            _el(conn, f"ssc:{v.type}", **({"unit": v.unit} if v.type == "Real" and v.unit else {}))
        overrides = parameters.get(c.name, {})
        own = [v for v in md.modelVariables if v.causality == "parameter"]
        if own:
            bindings = _el(comp, "ssd:ParameterBindings")
            binding = _el(bindings, "ssd:ParameterBinding")
            values = _el(binding, "ssd:ParameterValues")
            pset = _el(values, "ssv:ParameterSet", version="1.0", name="default")
            params = _el(pset, "ssv:Parameters")
        for v in own:
            value = overrides.get(v.name, v.start)
            p = _el(params, "ssv:Parameter", name=v.name)
            if v.type == "Real":
                _el(p, "ssv:Real", value=_float(value), unit=v.unit)
            elif v.type == "Boolean":
                text = str(value).lower()
                if text not in ("true", "false", "1", "0"):
                    raise ValueError(f"{c.name}.{v.name}: Boolean value {value!r}")
                _el(p, "ssv:Boolean", value="true" if text in ("true", "1") else "false")
            elif v.type == "Integer":
                _el(p, "ssv:Integer", value=int(value))
            else:
                raise ValueError(f"{c.name}.{v.name}: parameter type {v.type} is not written")
        if tool == "libcosim":
            annotations = _el(comp, "ssd:Annotations")
            osp = _el(annotations, "ssc:Annotation", type=OSP_ANNOTATION)
            _el(osp, "osp:StepSizeHint", value=_float(plan.steps[c.name]))

    cons = _el(system, "ssd:Connections") if connections else None
    for con in connections:
        _el(cons, "ssd:Connection", startElement=con.source, startConnector=con.source_variable,
            endElement=con.target, endConnector=con.target_variable)
    sys_annotations = _el(system, "ssd:Annotations")
    oms = _el(sys_annotations, "ssc:Annotation", type=OMS_ANNOTATION)
    info = _el(_el(oms, "oms:Annotations"), "oms:SimulationInformation")
    _el(info, "oms:FixedStepMaster", description="oms-ma", stepSize=_float(plan.base_step))

    if units:
        units_el = _el(root, "ssd:Units")
        for unit_name in sorted(units):
            u = units[unit_name]
            unit_el = _el(units_el, "ssc:Unit", name=unit_name)
            base = {}
            if u.baseUnit is not None:
                for key in _BASE_UNIT_KEYS:
                    exponent = getattr(u.baseUnit, key, 0)
                    if exponent:
                        base[key] = int(exponent)
                if u.baseUnit.factor not in (None, 1.0):
                    base["factor"] = _float(u.baseUnit.factor)
                if u.baseUnit.offset not in (None, 0.0):
                    base["offset"] = _float(u.baseUnit.offset)
            _el(unit_el, "ssc:BaseUnit", **base)
    experiment = _el(root, "ssd:DefaultExperiment", startTime=_float(start_time),
                     stopTime=_float(stop_time))
    exp_annotations = _el(experiment, "ssd:Annotations")
    osp = _el(exp_annotations, "ssc:Annotation", type=OSP_ANNOTATION)
    _el(_el(osp, "osp:Algorithm"), "osp:FixedStepAlgorithm", baseStepSize=_float(plan.base_step))
    return root


"""The closed loop as an SSP 1.0 archive, generated from :mod:`study.system`.

``fmus/HypersonicClosedLoop.ssp`` holds ``SystemStructure.ssd`` and the four
FMUs under ``resources/``.  The SSD has, from the same description the
master uses (``study.system.COMPONENTS`` and ``CONNECTIONS``):

* one ``ssd:Component`` per FMU instance, with a connector for each of its
  connected outputs and inputs only (``fmpy.ssp.simulation`` wires a
  declared but unconnected input wrongly; see ``docs/interop.md``), typed and
  with the unit of the FMU's variable;
* one ``ssd:Connection`` per connection (the units of both ends must agree:
  :func:`system_problems`);
* each component's parameter values (every ``causality="parameter"``
  variable, at the FMU's start value unless overridden) as an inline
  ``ssv:ParameterSet``; the build's SSP carries the paper scenario's values
  (:func:`write_scenario_ssp`, ``python build.py ssp SCENARIO`` for any other);
* step sizes for other masters: Open Simulation Platform's
  ``osp:StepSizeHint`` per component and ``osp:FixedStepAlgorithm
  baseStepSize`` in the DefaultExperiment (libcosim, ecos), and
  OMSimulator's ``oms:FixedStepMaster`` (one step for all FMUs: the base step).

One SSP cannot serve every tool (:data:`TOOLS`): libcosim takes each FMU's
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
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.dom.minidom import parseString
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


def _model_descriptions(components, fmu_dir: Path) -> dict:
    from fmpy import read_model_description

    found = {}
    for c in components:
        path = Path(fmu_dir) / f"{c.model}.fmu"
        if not path.exists():
            raise FileNotFoundError(f"component {c.name!r} needs {path} (python build.py build)")
        md = read_model_description(str(path))
        if md.fmiVersion.startswith("3"):
            # SSP 1.0 connectors and values name the FMI 2.0 types; FMI 3.0's
            # time variable is no connector
            md.modelVariables = [v for v in md.modelVariables if v.causality != "independent"]
            for v in md.modelVariables:
                v.type = _SSP_TYPES.get(v.type, v.type)
        found[c.name] = (path, md)
    return found


# The SSP 1.0 type of an FMI 3.0 variable (the same C type as the FMI 2.0 one).
_SSP_TYPES = {"Float64": "Real", "Int32": "Integer"}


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


def write_ssp(dest: Path, fmu_dir: Path, components=None, connections=None,
              step_sizes: dict[str, float] | None = None,
              parameters: dict[str, dict[str, object]] | None = None,
              stop_time: float = DEFAULT_STOP_TIME, start_time: float = 0.0,
              name: str = SYSTEM_NAME, tool: str = "libcosim") -> Path:
    """Write the system (default: :mod:`study.system`) as an SSP 1.0 archive.

    Parameters
    ----------
    dest : Path
        The ``.ssp`` file to write (replaced atomically).
    fmu_dir : Path
        Where the built FMUs are (``fmus/``).
    step_sizes : dict, optional
        [s] per component, overriding ``Component.step_size``.
    parameters : dict, optional
        ``{instance: {parameter: value}}``.
    name : str
        The system's name (:func:`system_name` of a scenario's).
    tool : {"libcosim", "omsimulator"}
        The tool it is written for (:data:`TOOLS`, :func:`build_ssd`).

    Returns
    -------
    Path
        ``dest``.
    """
    from study import system

    components = tuple(system.COMPONENTS if components is None else components)
    connections = tuple(system.CONNECTIONS if connections is None else connections)
    plan = step_plan(components, step_sizes)
    mds = _model_descriptions(components, fmu_dir)
    root = build_ssd(components, connections, mds, plan, parameters, start_time=start_time,
                     stop_time=stop_time, name=name, tool=tool)
    xml = parseString(ET.tostring(root, "UTF-8")).toprettyxml(indent="  ", encoding="UTF-8")
    dest = Path(dest)
    tmp = dest.with_suffix(".ssp.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", xml)
        for path, _ in {str(p): (p, md) for p, md in mds.values()}.values():
            zf.write(path, f"resources/{path.name}")
    tmp.replace(dest)
    return dest


def scenario_settings(scenario="paper_square_wave", fmu_dir: Path | None = None):
    """What an SSP of ``scenario`` carries: parameters, steps, start and stop time.

    Parameters
    ----------
    scenario : str, Path or study.scenario.Scenario
        A scenario name, file or loaded scenario; checked against the FMUs in
        ``fmu_dir`` exactly as ``python build.py run`` checks it.

    Returns
    -------
    parameters : dict
        ``{instance: {FMU parameter: value}}``: the scenario's values (its
        commands mapped onto CommandGenerator parameters, ``[vehicle]`` on
        every FMU declaring the name), every other parameter at its start value.
    steps : dict
        Communication step [s] per instance.
    start_time, stop_time : float
        [s]

    Raises
    ------
    study.scenario.ScenarioError
    """
    from study.runner import FMU_DIR, prepare
    from study.scenario import Scenario, load_scenario

    loaded = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    setup = prepare(loaded, Path(fmu_dir) if fmu_dir is not None else FMU_DIR)
    parameters = {c.name: dict(c.parameters) for c in setup.components}
    return parameters, dict(loaded.steps), loaded.start_time, loaded.stop_time


SYSTEM_SCENARIO = "paper_square_wave"
"""The scenario whose parameter values and steps the build's system SSP carries."""


def write_scenario_ssp(dest: Path, fmu_dir: Path, scenario=SYSTEM_SCENARIO,
                       tool: str = "libcosim") -> Path:
    """Write the system as an SSP that runs ``scenario`` (:func:`scenario_settings`) in
    ``tool`` (:data:`TOOLS`), its system named after the scenario (:func:`system_name`).

    Another FMI tool importing it runs the scenario's commands and parameters
    (not the FMUs' start values), at the scenario's steps (for OMSimulator:
    every FMU at the base step) and time span.
    """
    from study.scenario import Scenario, load_scenario

    loaded = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    parameters, steps, start, stop = scenario_settings(loaded, fmu_dir)
    return write_ssp(dest, fmu_dir, step_sizes=steps, parameters=parameters,
                     start_time=start, stop_time=stop, name=system_name(loaded.name), tool=tool)


def ssp_path(fmu_dir: Path) -> Path:
    """Where the build writes the system's SSP."""
    return Path(fmu_dir) / f"{SYSTEM_NAME}.ssp"


def read_step_sizes(path: Path) -> tuple[float, dict[str, float]]:
    """The base step and each component's ``osp:StepSizeHint`` [s] of an SSP."""
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    steps = {}
    for comp in root.iter(_q("ssd:Component")):
        hint = comp.find(f"{_q('ssd:Annotations')}/{_q('ssc:Annotation')}/{_q('osp:StepSizeHint')}")
        if hint is None:
            raise ValueError(f"{path}: component {comp.get('name')!r} has no osp:StepSizeHint "
                             "(an SSP written for OMSimulator has none: every FMU at the base "
                             "step)")
        steps[comp.get("name")] = float(hint.get("value"))
    algorithm = root.find(f".//{_q('osp:FixedStepAlgorithm')}")
    if algorithm is None:
        raise ValueError(f"{path}: no osp:FixedStepAlgorithm baseStepSize")
    return float(algorithm.get("baseStepSize")), steps


def read_parameters(path: Path) -> dict[str, dict[str, object]]:
    """Each component's parameter values in an SSP (its inline ``ssv:ParameterSet``).

    What another tool applies when it runs the SSP, so a comparison gives our
    master exactly these (``interop.check``).

    Returns
    -------
    dict
        ``{instance: {parameter: value}}``: Real as float, Integer as int,
        Boolean as bool.

    Raises
    ------
    ValueError
        A parameter value of another type, naming the component and parameter.
    """
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    found: dict[str, dict[str, object]] = {}
    for comp in root.iter(_q("ssd:Component")):
        values = found.setdefault(comp.get("name"), {})
        for p in comp.iter(_q("ssv:Parameter")):
            typed = p[0]
            kind, value = typed.tag.rpartition("}")[2], typed.get("value")
            if kind == "Real":
                values[p.get("name")] = float(value)
            elif kind == "Integer":
                values[p.get("name")] = int(value)
            elif kind == "Boolean":
                values[p.get("name")] = value.strip().lower() in ("true", "1")
            else:
                raise ValueError(f"{path}: {comp.get('name')}.{p.get('name')}: parameter type "
                                 f"{kind} is not read")
    return found


def read_system_name(path: Path) -> str:
    """The name of an SSP's ``ssd:System``."""
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    return root.find(_q("ssd:System")).get("name")


def component_annotations(path: Path) -> dict[str, int]:
    """How many ``ssd:Annotations`` each ``ssd:Component`` of an SSP holds
    (an SSP for OMSimulator: none)."""
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    return {comp.get("name"): len(comp.findall(_q("ssd:Annotations")))
            for comp in root.iter(_q("ssd:Component"))}


def read_base_step(path: Path) -> float:
    """[s] An SSP's base step: ``osp:FixedStepAlgorithm baseStepSize`` (both forms)."""
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    algorithm = root.find(f".//{_q('osp:FixedStepAlgorithm')}")
    if algorithm is None:
        raise ValueError(f"{path}: no osp:FixedStepAlgorithm baseStepSize")
    return float(algorithm.get("baseStepSize"))

"""The closed loop as an SSP 1.0 archive: writing it, the scenario it carries, reading it back.

``fmus/HypersonicClosedLoop.ssp`` holds ``SystemStructure.ssd``
(:mod:`interop.ssd`: components, connectors, connections, parameter values,
step sizes, in the form of the tool it is written for) and the four FMUs
under ``resources/``.  :func:`write_ssp` packages a system; the build's SSP
carries the paper scenario's values (:func:`write_scenario_ssp`, ``python
build.py ssp SCENARIO`` for any other; :func:`scenario_settings`).  The
``read_*`` functions give back what another tool applies when it runs the
archive, so a comparison gives our master exactly that (``interop.check``).

The SSD's names are re-exported here (``from interop import ssp;
ssp.step_plan``, ``ssp.build_ssd``, ``ssp.NS`` ...): callers import one module.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree import ElementTree as ET

from interop.ssd import (  # noqa: F401  (re-exported)
    DEFAULT_STOP_TIME,
    FMU_MIME,
    NS,
    OMS_ANNOTATION,
    OSP_ANNOTATION,
    SYSTEM_DESCRIPTION,
    SYSTEM_NAME,
    TOOLS,
    StepPlan,
    _q,
    build_ssd,
    step_plan,
    system_name,
    system_problems)


# The SSP 1.0 type of an FMI 3.0 variable (the same C type as the FMI 2.0 one).
_SSP_TYPES = {"Float64": "Real", "Int32": "Integer"}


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


def _ssd_root(path: Path) -> ET.Element:
    """The root element of an SSP's ``SystemStructure.ssd``."""
    with zipfile.ZipFile(path) as zf:
        return ET.fromstring(zf.read("SystemStructure.ssd"))


def read_step_sizes(path: Path) -> tuple[float, dict[str, float]]:
    """The base step and each component's ``osp:StepSizeHint`` [s] of an SSP."""
    root = _ssd_root(path)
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
    root = _ssd_root(path)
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
    root = _ssd_root(path)
    return root.find(_q("ssd:System")).get("name")


def component_annotations(path: Path) -> dict[str, int]:
    """How many ``ssd:Annotations`` each ``ssd:Component`` of an SSP holds
    (an SSP for OMSimulator: none)."""
    root = _ssd_root(path)
    return {comp.get("name"): len(comp.findall(_q("ssd:Annotations")))
            for comp in root.iter(_q("ssd:Component"))}


def read_base_step(path: Path) -> float:
    """[s] An SSP's base step: ``osp:FixedStepAlgorithm baseStepSize`` (both forms)."""
    root = _ssd_root(path)
    algorithm = root.find(f".//{_q('osp:FixedStepAlgorithm')}")
    if algorithm is None:
        raise ValueError(f"{path}: no osp:FixedStepAlgorithm baseStepSize")
    return float(algorithm.get("baseStepSize"))

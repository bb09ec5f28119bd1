"""Run a scenario on the system of :mod:`study.system` with the built FMUs."""

from __future__ import annotations

import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

from study import system
from cosim.model_info import ModelInfo, model_info
from cosim.master import ComponentSetup, SimulationResult, simulate
from study.signals import FIGURE_SIGNALS, OPTIONAL_SIGNALS
from study.system import Connection
from study.scenario import (Scenario, ScenarioError, check_against_models, model_mismatches,
                            resolve_vehicle)

ROOT = Path(__file__).resolve().parent.parent
FMU_DIR = ROOT / "fmus"
# What a compiled build writes into every FMU's resources/ (the compiled
# runtime's BUILD.json, tooling.build): its presence says the FMU bundles
# the compiled runtime's extension modules.
COMPILED_RECORD = "compiled_runtime.json"


@dataclass
class RunSetup:
    """A scenario resolved against the built FMUs: what :func:`simulate` gets."""

    scenario: Scenario
    components: list[ComponentSetup]
    links: list[Connection]
    order: list[str]
    record: list[str]
    infos: dict[str, ModelInfo]
    notes: list[str]


def system_links() -> list[Connection]:
    return list(system.CONNECTIONS)


def fmu_path(component: system.Component, fmu_dir: Path = FMU_DIR) -> Path:
    return Path(fmu_dir) / f"{component.model}.fmu"


def prepare(scenario: Scenario, fmu_dir: Path = FMU_DIR) -> RunSetup:
    """Check ``scenario`` against the FMUs in ``fmu_dir``; nothing runs yet.

    Raises
    ------
    ScenarioError
        For a missing FMU, an unknown parameter or variable, a value outside
        the declared range, ...
    """
    infos = {}
    for comp in system.COMPONENTS:
        path = fmu_path(comp, fmu_dir)
        if not path.exists():
            raise ScenarioError(scenario.path, f"FMU {comp.name!r}",
                                f"{path} does not exist: run `python build.py build` "
                                f"(its source may not exist yet)")
        infos[comp.name] = model_info(path)
        if infos[comp.name].model_name != comp.model:
            raise ScenarioError(scenario.path, f"FMU {comp.name!r}",
                                f"{path} holds model {infos[comp.name].model_name!r}, "
                                f"expected {comp.model!r}")
    record = list(FIGURE_SIGNALS)
    for column in OPTIONAL_SIGNALS:
        comp, _, var = column.partition(".")
        if var in infos[comp].variables:
            record.append(column)
    for c in scenario.criteria:
        record += c.signals()
    record += scenario.record
    record = list(dict.fromkeys(record))
    check_against_models(scenario, infos, record)
    parameters = resolve_vehicle(scenario, infos)
    components = [ComponentSetup(c.name, fmu_path(c, fmu_dir), scenario.steps[c.name],
                                 parameters.get(c.name, {}), c.initial_outputs_from_state)
                  for c in system.COMPONENTS]
    return RunSetup(scenario, components, system_links(), list(system.SIGNAL_FLOW_ORDER),
                    record, infos, model_mismatches(parameters, infos))


def run(setup: RunSetup, algorithm: Optional[str] = None,
        progress: Optional[Callable[[float, float, float], None]] = None,
        log: Optional[Callable[[str, int, str], None]] = None,
        progress_every: float = 2.0, loop: str = "auto") -> SimulationResult:
    """Co-simulate a prepared scenario (``progress`` about every ``progress_every`` wall s;
    ``loop``: the master's hot loop, :func:`cosim.master.simulate`)."""
    s = setup.scenario
    result = simulate(setup.components, setup.links, setup.order, s.start_time, s.stop_time,
                      s.output_interval, setup.record, algorithm=algorithm or s.algorithm,
                      progress=progress, progress_every=progress_every, log=log,
                      events=s.events, loop=loop)
    result.notes[:0] = setup.notes
    result.runtime = runtime_of_process()
    built = {runtime_kind(c.path) for c in setup.components}
    if built == {"compiled"} and result.runtime == "python":
        result.notes.append(
            "the FMUs bundle the compiled runtime but ran its Python sources (several times "
            "slower, the same results): this process had imported plant or controllers from "
            f"{_origin_of_runtime()} before loading them")
    return result


def runtime_kind(fmu: Path) -> str:
    """``compiled`` when ``fmu`` bundles the compiled runtime's extension modules, else ``python``."""
    with zipfile.ZipFile(fmu) as zf:
        return "compiled" if f"resources/{COMPILED_RECORD}" in zf.namelist() else "python"


def runtime_of_process() -> Optional[str]:
    """Which runtime the FMUs' mathematics run in this process: ``compiled`` when
    its ``plant.model`` is the compiled extension, ``python`` when it is the
    interpreted source, None before anything imported it (an FMU loaded in
    this process brings it: ``fmu_common/native/bootstrap.py``)."""
    import importlib.machinery

    module = sys.modules.get("plant.model")
    if module is None:
        return None
    return ("compiled" if str(getattr(module, "__file__", "")).endswith(
        tuple(importlib.machinery.EXTENSION_SUFFIXES)) else "python")


def _origin_of_runtime() -> str:
    module = sys.modules.get("plant.model")
    return str(Path(getattr(module, "__file__", "?")).parent.parent)

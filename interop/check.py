"""``python build.py check``: do our FMUs and the SSP work in other FMI tools?

Each check returns a list of problems (strings; empty means it passed), in
the style of :func:`fmpy.validation.validate_fmu`, so tests and the command
line use the same functions.  Per FMU:

* :func:`metadata_problems` -- ``validate_fmu`` plus what this project
  promises on top (description, units, ranges, DefaultExperiment, output
  dependencies, outputs ``initial="calculated"``, ``needsExecutionTool="false"``,
  FMU state, ``resources/requirements.txt``);
* :func:`state_problems` -- ``fmi2GetFMUstate``/``SetFMUstate`` and
  serialization round trips continue bit-identically;
* :func:`import_problems` -- what the FMU imports at run time (measured in
  a fresh interpreter) and could import (its bundled sources), against its
  ``requirements.txt``; scipy is flagged (``docs/interop.md``);
* :func:`run_fmpy`, :func:`run_libcosim`, :func:`run_ecos` -- the FMU alone,
  inputs at their start values, in three importers.

For the set: :func:`bundle_problems` (unique module names, identical copies
of shared packages).  For the SSP: :func:`ssp_problems` (fmpy.ssp reads it,
libcosim and ecos run it; the form written for OMSimulator has no
annotation inside a component, and runs in OMSimulator where it is on the
PATH: :func:`omsimulator_vs_master`).
"""

from __future__ import annotations

import ast
import csv
import json
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

# Project packages: importable from the repository, so an import of one is
# not a third-party dependency (it must be bundled to work at run time).
_PROJECT_PACKAGES = {p.name for p in ROOT.iterdir() if (p / "__init__.py").exists()}


def _model_description(fmu: Path):
    from fmpy import read_model_description

    return read_model_description(str(fmu))


def default_step(fmu: Path) -> float:
    """[s] The DefaultExperiment step size of an FMU (0.01 s if it has none)."""
    de = _model_description(fmu).defaultExperiment
    return float(de.stepSize) if de is not None and de.stepSize is not None else 0.01


# --------------------------------------------------------------------------- metadata
def metadata_problems(fmu: Path) -> list[str]:
    """fmpy's validation and the project's metadata promises for one FMU."""
    from fmpy.validation import validate_fmu

    fmu = Path(fmu)
    problems = [f"fmpy validation: {p}" for p in validate_fmu(str(fmu))]
    if problems:
        return problems  # the rest reads the modelDescription that failed
    md = _model_description(fmu)
    cs = md.coSimulation
    if not md.description:
        problems.append("the model has no description")
    if cs is None:
        return problems + ["no CoSimulation element"]
    if cs.needsExecutionTool:
        problems.append('needsExecutionTool is not "false"')
    if not cs.canGetAndSetFMUstate:
        problems.append('canGetAndSetFMUstate is not "true"')
    if not cs.canSerializeFMUstate:
        problems.append('canSerializeFMUstate is not "true"')
    de = md.defaultExperiment
    if de is None or None in (de.startTime, de.stopTime, de.stepSize):
        problems.append("DefaultExperiment lacks startTime, stopTime or stepSize")
    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        if not v.description:
            problems.append(f"variable {v.name} has no description")
        if v.type == "Real":
            if not v.unit:
                problems.append(f"Real variable {v.name} has no unit")
            elif v.unit not in units:
                problems.append(f"unit {v.unit!r} of {v.name} is not in UnitDefinitions")
        if v.causality == "parameter" and v.type in ("Real", "Integer") and (v.min is None or v.max is None):
            problems.append(f"parameter {v.name} lacks min or max")
        if v.causality == "output" and v.initial != "calculated":
            problems.append(f'output {v.name} is initial="{v.initial}": its value after '
                            'initialization is computed, so "calculated"')
    for unknown in md.outputs:
        if unknown.dependencies is None:
            problems.append(f"output {unknown.variable.name} declares no dependencies")
    with zipfile.ZipFile(fmu) as zf:
        if "resources/requirements.txt" not in zf.namelist():
            problems.append("no resources/requirements.txt (pythonfmu deploy needs it)")
    return problems


def _bundled(fmu: Path) -> dict[str, bytes]:
    """``{path under resources/: content}`` of the Python sources inside an FMU."""
    with zipfile.ZipFile(fmu) as zf:
        return {name[len("resources/"):]: zf.read(name) for name in zf.namelist()
                if name.startswith("resources/") and name.endswith(".py")}


def _bundled_extensions(fmu: Path) -> set[str]:
    """Top-level names of the extension modules under ``resources/`` (the compiled
    runtime's, ``docs/compiled-runtime.md``: its shared library is a top-level module)."""
    import sysconfig

    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    with zipfile.ZipFile(fmu) as zf:
        return {name[len("resources/"):].split("/")[0].removesuffix(suffix)
                for name in zf.namelist() if name.startswith("resources/") and name.endswith(suffix)}


def _module_name(fmu: Path) -> str:
    with zipfile.ZipFile(fmu) as zf:
        return zf.read("resources/slavemodule.txt").decode().strip()


def bundle_problems(fmus: list[Path]) -> dict[str, list[str]]:
    """Problems of loading these FMUs into one interpreter, per FMU name.

    pythonfmu imports every FMU's script and packages into one interpreter:
    two scripts with one module name collide, and a package bundled into
    several FMUs is imported once, from whichever FMU comes first, so its
    copies must be identical.
    """
    problems: dict[str, list[str]] = {Path(f).stem: [] for f in fmus}
    modules: dict[str, str] = {}
    copies: dict[str, tuple[str, bytes]] = {}
    for fmu in fmus:
        name = Path(fmu).stem
        module = _module_name(fmu)
        if module in modules:
            problems[name].append(f"module name {module!r} is also {modules[module]}'s")
        modules[module] = name
        for path, data in _bundled(fmu).items():
            if path.count("/") == 0:
                continue  # the script itself
            if path in copies and copies[path][1] != data:
                problems[name].append(f"bundled {path} differs from {copies[path][0]}'s copy")
            copies.setdefault(path, (name, data))
    return problems


# --------------------------------------------------------------------------- imports
def requirements(fmu: Path) -> list[str]:
    """Distribution names listed in the FMU's ``resources/requirements.txt``."""
    import re

    with zipfile.ZipFile(fmu) as zf:
        try:
            text = zf.read("resources/requirements.txt").decode()
        except KeyError:
            return []
    names = []
    for line in text.splitlines():
        line = line.split("#")[0].strip()
        if line:
            names.append(re.split(r"[<>=!~;\[ ]", line, maxsplit=1)[0].lower())
    return names


def static_imports(fmu: Path) -> set[str]:
    """Top-level modules named by the module-level import statements of the
    FMU's bundled sources (inside ``if``/``try`` blocks and class bodies too;
    not under ``if TYPE_CHECKING:``),
    minus the standard library, the bundled packages and the project's own
    packages.

    An import inside a function runs only when that function is called:
    ``plant.model``'s array wrappers import numpy for the tests and the master,
    never on an FMU's path; what an FMU really imports is measured by
    :func:`runtime_imports` (and ``tests/test_numpy_free_runtime.py`` runs
    every FMU with numpy refused).
    """
    sources = _bundled(fmu)
    bundled = {p.split("/")[0].removesuffix(".py") for p in sources}
    found = set()

    def visit(nodes):
        for node in nodes:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                continue
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                visit(node.orelse)  # the body is for type checkers only: it never runs
                continue
            if isinstance(node, ast.Import):
                found.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
            visit(ast.iter_child_nodes(node))

    for path, data in sources.items():
        visit(ast.parse(data, filename=path).body)
    return {m for m in found
            if m not in sys.stdlib_module_names and m not in bundled and m not in _PROJECT_PACKAGES}


_RUNTIME_PROBE = r"""
import json, sys
before = set(sys.modules)
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
log_output_level(CosimLogLevel.ERROR)
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimSlave import CosimLocalSlave
host = set(sys.modules)
execution = CosimExecution.from_step_size(int(sys.argv[2]))
execution.add_local_slave(CosimLocalSlave(sys.argv[1], "probe"))
ok = execution.simulate_until(int(sys.argv[3]))
new = {m.split(".")[0] for m in set(sys.modules) - host}
print(json.dumps({"ok": bool(ok), "modules": sorted(new - set(sys.stdlib_module_names))}))
"""


def runtime_imports(fmu: Path, steps: int = 5) -> tuple[bool, set[str]]:
    """The top-level non-stdlib modules an FMU imports when it runs.

    Measured in a fresh interpreter (no test or project module preloaded)
    hosting the FMU in libcosim, which imports only ctypes: instantiate,
    initialize and ``steps`` DefaultExperiment steps.

    Returns
    -------
    (bool, set of str)
        Whether the run succeeded, and the modules.
    """
    step_ns = int(round(default_step(fmu) * 1e9))
    proc = subprocess.run([sys.executable, "-c", _RUNTIME_PROBE, str(Path(fmu).resolve()),
                           str(step_ns), str(steps * step_ns)],
                          capture_output=True, text=True, cwd=tempfile.gettempdir(), timeout=300)
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith("{"):
            data = json.loads(line)
            return data["ok"], set(data["modules"])
    raise RuntimeError(f"runtime import probe of {fmu} failed (exit {proc.returncode}): "
                       f"{proc.stderr[-2000:]}")


def import_problems(fmu: Path) -> list[str]:
    """Imports that ``requirements.txt`` does not cover, and any scipy."""
    fmu = Path(fmu)
    required = set(requirements(fmu))
    bundled = {p.split("/")[0].removesuffix(".py") for p in _bundled(fmu)} | _bundled_extensions(fmu)
    problems = []
    try:
        ok, modules = runtime_imports(fmu)
    except RuntimeError as exc:
        return [str(exc)]
    if not ok:
        problems.append("the runtime import probe's run failed")
    third_party = modules - bundled
    static = static_imports(fmu)
    for name in sorted(third_party | static):
        where = "imports at run time" if name in third_party else "may import (source)"
        if name == "scipy":
            problems.append(f"{where} scipy: scipy.integrate in a pythonfmu FMU has crashed "
                            "native hosts at unload (docs/interop.md)")
        elif name.lower() not in required:
            problems.append(f"{where} {name!r}, which resources/requirements.txt does not list")
    return problems


# --------------------------------------------------------------------------- FMU state
def _start_inputs(md) -> dict[int, float]:
    return {v.valueReference: float(v.start) for v in md.modelVariables
            if v.causality == "input" and v.type == "Real" and v.start is not None}


def state_problems(fmu: Path, warmup: int = 5, horizon: int = 5) -> list[str]:
    """Get/set and serialize/deserialize FMU state round trips, with fmpy.

    Step ``warmup`` steps (inputs at their start values), save the state,
    step ``horizon`` more and record every Real output; restore the state
    (as saved, and through its serialized bytes) and step again: the
    outputs must be bit-identical.
    """
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave

    md = _model_description(fmu)
    step = default_step(fmu)
    outputs = [v.valueReference for v in md.modelVariables
               if v.causality == "output" and v.type == "Real"]
    unzipdir = extract(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="state_check")
    problems = []
    try:
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        inputs = _start_inputs(md)
        t = 0.0

        def run(t0):
            rows = []
            for k in range(horizon):
                if inputs:
                    slave.setReal(list(inputs), list(inputs.values()))
                slave.doStep(currentCommunicationPoint=t0 + k * step, communicationStepSize=step)
                rows.append(slave.getReal(outputs))
            return rows

        for k in range(warmup):
            slave.doStep(currentCommunicationPoint=t, communicationStepSize=step)
            t += step
        state = slave.getFMUstate()
        serialized = slave.serializeFMUstate(state)
        reference = run(t)
        slave.setFMUstate(state)
        if run(t) != reference:
            problems.append("a continuation from fmi2SetFMUstate differs from the original run")
        restored = slave.deSerializeFMUstate(serialized)
        slave.setFMUstate(restored)
        if run(t) != reference:
            problems.append("a continuation from a deserialized FMU state differs from the original run")
        slave.freeFMUstate(state)
        slave.freeFMUstate(restored)
        slave.terminate()
    except Exception as exc:  # an FMI error status is what this check reports
        problems.append(f"FMU state round trip failed: {type(exc).__name__}: {exc}")
    finally:
        try:
            slave.freeInstance()
        except Exception:
            pass
    return problems


# --------------------------------------------------------------------------- importers
def run_fmpy(fmu: Path, steps: int = 10) -> list[str]:
    """The FMU alone in fmpy (``simulate_fmu``, inputs at start values)."""
    from fmpy import simulate_fmu

    step = default_step(fmu)
    try:
        result = simulate_fmu(str(fmu), stop_time=steps * step, output_interval=step,
                              step_size=step)
    except Exception as exc:
        return [f"fmpy: {type(exc).__name__}: {exc}"]
    if len(result) < steps:
        return [f"fmpy: {len(result)} result rows for {steps} steps"]
    return []


def run_libcosim(fmu: Path, steps: int = 10) -> list[str]:
    """The FMU alone in libcosim (inputs at start values)."""
    from interop import libcosim

    md = _model_description(fmu)
    step = default_step(fmu)
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    try:
        result = libcosim.run_fmu(fmu, step, steps * step, outputs[:1])
    except Exception as exc:
        return [f"libcosim: {type(exc).__name__}: {exc}"]
    if len(result.time) != steps:
        return [f"libcosim: {len(result.time)} steps recorded of {steps}"]
    return []


def run_ecos(path: Path, runs: int = 3, steps: int = 10, step: float | None = None,
             extra_args: tuple[str, ...] = ()) -> list[str]:
    """An FMU or SSP in the native host ``ecos``, ``runs`` times: each run
    must exit 0 and write its CSV (a crash at unload shows as a signal)."""
    from interop import hosts

    if step is None:
        step = default_step(path)
    problems = []
    for i in range(runs):
        with tempfile.TemporaryDirectory() as tmp:
            try:
                run = hosts.run_ecos(path, steps * step, step, Path(tmp), extra_args=extra_args)
            except hosts.HostSetupError as exc:
                return [f"ecos: {exc}"]
            if run.returncode != 0:
                tail = (run.stderr or run.stdout).strip().splitlines()[-3:]
                problems.append(f"ecos run {i + 1}/{runs}: exit code {run.returncode}"
                                + (f" ({' | '.join(tail)})" if tail else ""))
            elif not run.csv_files:
                problems.append(f"ecos run {i + 1}/{runs}: no CSV written")
    return problems


# --------------------------------------------------------------------------- report
@dataclass
class FmuReport:
    """Everything ``check`` found about one FMU (or the SSP)."""

    name: str
    problems: list[str] = field(default_factory=list)
    importers: dict[str, list[str]] = field(default_factory=dict)  # importer -> its problems
    figures: dict[str, dict[str, float]] = field(default_factory=dict)  # measured differences
    notes: list[str] = field(default_factory=list)   # what was not checked, and why

    def cell(self, importer: str) -> str:
        if importer not in self.importers:
            return "-"
        return "yes" if not self.importers[importer] else "NO"

    @property
    def ok(self) -> bool:
        return not self.problems and not any(self.importers.values())


def check_fmu(fmu: Path, ecos_runs: int = 3) -> FmuReport:
    """All single-FMU checks of one FMU."""
    fmu = Path(fmu)
    report = FmuReport(fmu.stem)
    report.problems += metadata_problems(fmu)
    if report.problems:
        return report
    report.problems += state_problems(fmu)
    report.problems += import_problems(fmu)
    report.importers["fmpy"] = run_fmpy(fmu)
    report.importers["libcosim"] = run_libcosim(fmu)
    report.importers["ecos"] = run_ecos(fmu, runs=ecos_runs)
    return report


def format_table(reports: list[FmuReport]) -> str:
    """The check table: FMU, number of problems, runs in fmpy / libcosim / ecos /
    OMSimulator ("-": not run there)."""
    importers = ("fmpy", "libcosim", "ecos", OMSIMULATOR)
    header = ("FMU", "problems", *importers)
    rows = [(r.name, str(len(r.problems)), *(r.cell(i) for i in importers)) for r in reports]
    widths = [max(len(row[i]) for row in (header, *rows)) for i in range(len(header))]
    line = lambda row: "  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip()
    out = [line(header), line(tuple("-" * w for w in widths)), *map(line, rows)]
    details = []
    for r in reports:
        for p in r.problems:
            details.append(f"  {r.name}: {p}")
        for importer, problems in r.importers.items():
            for p in problems:
                details.append(f"  {r.name} [{importer}]: {p}")
    if details:
        out += ["", "Problems:", *details]
    return "\n".join(out)


# --------------------------------------------------------------------------- the SSP
# Plant states compared between libcosim (or ecos) and our master's Jacobi mode.
COMPARED = ("plant.h", "plant.V", "plant.gamma", "plant.alpha", "plant.q")

# |libcosim - master Jacobi| bounds over the check's horizon (2 s), at the
# paper scenario's values (the SSP's), both at equal steps and at each FMU's
# own step with libcosim's hand-over convention given to our master
# (libcosim_hand_over): the same algorithm, so only round-off differs
# (libcosim forms times and step sizes from integer nanoseconds: a step of
# 0.009999999999999998 s).  Measured over 2 s: equal steps h 0 ft, V 0 ft/s,
# gamma 9.4e-17 rad, alpha 2.7e-15 rad, q 1.6e-14 rad/s; own steps h 0, V 0,
# gamma 1.3e-16, alpha 5e-15, q 7.7e-15 (docs/interop.md).  The bounds are
# far above that and far below what one base step of delay anywhere in the
# loop gives (ft within 2 s).
EQUAL_STEP_TOLERANCE = {"plant.h": 1e-6, "plant.V": 1e-7, "plant.gamma": 1e-9,
                        "plant.alpha": 1e-8, "plant.q": 1e-8}

# ecos writes its CSV with 6 decimals; it hands values on as our Jacobi mode
# does, so the bound is the rounding of its CSV (measured 5e-7 at the paper
# scenario's values).
ECOS_TOLERANCE = 2e-6


def libcosim_hand_over(steps: dict[str, float], horizon: float, connections=None) -> tuple:
    """Delay events that give our master's Jacobi mode libcosim's hand-over convention.

    libcosim passes an output on only at base steps that are multiples of the
    least common multiple of both ends' step counts (its
    ``fixed_step_algorithm::transfer_variables``); our Jacobi mode passes it
    on right after the source's step.  For a source whose step ``H_s`` is a
    multiple of the target's ``H_t`` (slow to fast: the outer loop's
    ``gamma_d``, its derivatives and ``beta_c``), libcosim's target steps
    therefore see each sample ``H_s - H_t`` later: exactly a ``delay`` of
    ``H_s - H_t`` on that connection (:mod:`cosim.events`: the receiver gets
    what it got ``(H_s - H_t) / H_t`` of its steps before; before the first
    hand-over, that one).  Fast to slow and equal steps: the two conventions
    agree (the slow FMU reads the fast one's newest output), no event.

    Parameters
    ----------
    steps : dict
        Communication step [s] per component.
    horizon : float
        [s] The run's stop time (start 0).
    connections : sequence of cosim.system.Connection, optional
        Default: the system's.

    Returns
    -------
    tuple of cosim.events.ConnectionEvent

    Raises
    ------
    ValueError
        For a connection whose steps are not multiples one of the other
        (e.g. 0.02 s and 0.03 s): libcosim's hand-over is then not a fixed
        delay.
    """
    from cosim import events, system
    from cosim.master import to_fraction

    connections = tuple(system.CONNECTIONS if connections is None else connections)
    tables = []
    for c in connections:
        source, target = to_fraction(steps[c.source]), to_fraction(steps[c.target])
        ratio = source / target
        if ratio.denominator != 1 and (1 / ratio).denominator != 1:
            raise ValueError(f"connection {events.connection_text(c)}: steps {float(source):g} s "
                             f"and {float(target):g} s are not multiples one of the other; "
                             "libcosim's hand-over is then no fixed delay")
        if source > target:
            tables.append({"name": f"libcosim hand-over {events.connection_text(c)}",
                           "time": 0.0, "connection": events.connection_text(c),
                           "delay": float(source - target)})
    return events.parse(tables, steps, 0.0, horizon, connections=connections)


def master_run(horizon: float, step_sizes: dict[str, float] | None = None,
               algorithm: str = "jacobi", record=COMPARED, fmu_dir: Path | None = None,
               parameters: dict[str, dict[str, object]] | None = None, events=()):
    """The closed loop of :mod:`cosim.system` in our master, as ``python build.py run`` sets it up.

    Parameters
    ----------
    horizon : float
        [s] from t = 0.
    step_sizes : dict, optional
        [s] per component (default: the system's).
    parameters : dict, optional
        ``{instance: {parameter: value}}``; default: the paper scenario's
        (``interop.ssp.SYSTEM_SCENARIO``, what the build's SSP carries).
    events : sequence, optional
        :mod:`cosim.events` events (e.g. :func:`libcosim_hand_over`).

    The components carry the system's ``initial_outputs_from_state`` (the
    plant), so the FMUs leave initialization in the order ``build.py run``
    uses (command, plant, outer, inner; the FMUs' InitialUnknowns give the
    same order).  An order that breaks the loop at the inner loop makes it
    initialize from the start values of its inputs: its first elevator is
    -0.0086 rad instead of its upper limit 0.349 rad, and the plant's
    altitude trails libcosim's by one base step (5.6 ft within 2 s:
    docs/interop.md).  A run whose initialization order needed a fallback
    (a note in ``result.notes``) is refused here.

    Raises
    ------
    RuntimeError
        The run stopped, or its initialization loop was broken by a fallback.
    """
    from cosim import system
    from cosim.master import ComponentSetup, simulate
    from cosim.runner import system_links
    from interop import ssp as ssp_mod

    fmu_dir = Path(fmu_dir or ROOT / "fmus")
    if parameters is None:
        parameters = ssp_mod.scenario_settings(ssp_mod.SYSTEM_SCENARIO, fmu_dir)[0]
    steps = {c.name: float((step_sizes or {}).get(c.name, c.step_size)) for c in system.COMPONENTS}
    components = [ComponentSetup(c.name, fmu_dir / f"{c.model}.fmu", steps[c.name],
                                 dict(parameters.get(c.name, {})), c.initial_outputs_from_state)
                  for c in system.COMPONENTS]
    result = simulate(components, system_links(), list(system.SIGNAL_FLOW_ORDER), 0.0, horizon,
                      min(steps.values()), list(record), algorithm=algorithm, events=events)
    if not result.complete:
        raise RuntimeError(f"our master ({algorithm}) stopped: {result.error}")
    if result.notes:
        raise RuntimeError(f"our master ({algorithm}) initialized in the order "
                           f"{result.init_order} by a fallback: {'; '.join(result.notes)}")
    return result.data


def _max_differences(times, values: dict[str, np.ndarray], reference) -> dict[str, float]:
    """max |value - reference| per signal at the reference's sample times."""
    out = {}
    ref_t = np.asarray(reference["time"])
    index = {round(t, 9): i for i, t in enumerate(ref_t)}
    rows = [(i, index[round(float(t), 9)]) for i, t in enumerate(times) if round(float(t), 9) in index]
    if not rows:
        raise RuntimeError("no common sample times")
    mine, theirs = map(list, zip(*rows))
    for name, series in values.items():
        out[name] = float(np.max(np.abs(np.asarray(series)[mine] - np.asarray(reference[name])[theirs])))
    return out


def libcosim_vs_master(ssp: Path, horizon: float, step_sizes: dict[str, float] | None = None,
                       hand_over: str = "libcosim") -> dict[str, float]:
    """max |libcosim - master Jacobi| of the plant states over ``horizon``.

    Both run the SSP's parameter values (:func:`interop.ssp.read_parameters`:
    the build's SSP carries the paper scenario's) at the SSP's step sizes;
    with ``step_sizes`` an SSP with those steps and the same values is
    written to a temporary folder first (from the FMUs in ``ssp``'s folder).

    Parameters
    ----------
    hand_over : {"libcosim", "jacobi"}
        "libcosim": our master gets libcosim's hand-over convention
        (:func:`libcosim_hand_over`; no event at equal steps), so the two
        must agree to round-off.  "jacobi": our plain Jacobi mode, to measure
        what the convention changes.
    """
    from interop import libcosim, ssp as ssp_mod

    if hand_over not in ("libcosim", "jacobi"):
        raise ValueError(f"hand_over {hand_over!r}: expected 'libcosim' or 'jacobi'")
    ssp = Path(ssp)
    fmu_dir = ssp.parent
    parameters = ssp_mod.read_parameters(ssp)
    with tempfile.TemporaryDirectory() as tmp:
        if step_sizes is not None:
            ssp = ssp_mod.write_ssp(Path(tmp) / ssp.name, fmu_dir, step_sizes=step_sizes,
                                    parameters=parameters, stop_time=horizon)
        base, steps = ssp_mod.read_step_sizes(ssp)
        targets = [tuple(name.split(".")) for name in COMPARED]
        lc = libcosim.run_ssp(ssp, horizon, targets, base)
    events = libcosim_hand_over(steps, horizon) if hand_over == "libcosim" else ()
    reference = master_run(horizon, steps, fmu_dir=fmu_dir, parameters=parameters, events=events)
    return _max_differences(lc.time, {n: lc[n] for n in COMPARED}, reference)


def ecos_vs_master(ssp: Path, horizon: float) -> tuple[list[str], dict[str, float]]:
    """Run the SSP in ecos once (its parameter set applied); max |ecos - master Jacobi|
    of the plant states, our master given the SSP's parameter values and steps."""
    from interop import hosts, ssp as ssp_mod

    ssp = Path(ssp)
    base, steps = ssp_mod.read_step_sizes(ssp)
    with tempfile.TemporaryDirectory() as tmp:
        run = hosts.run_ecos(ssp, horizon, base, Path(tmp), extra_args=("--parameterSet", "default"))
        if run.returncode != 0 or not run.csv_files:
            return [f"ecos: exit code {run.returncode}, CSV files {len(run.csv_files)}"], {}
        columns = run.read_csv()
    values = {n: columns[n.replace(".", "::")] for n in COMPARED}
    reference = master_run(horizon, steps, fmu_dir=ssp.parent,
                           parameters=ssp_mod.read_parameters(ssp))
    return [], _max_differences(columns["time"], values, reference)


def read_back_problems(ssp: Path) -> list[str]:
    """fmpy.ssp reads the SSP (SSP 1.0 schema validation on) and finds the
    system of :mod:`cosim.system` in it."""
    from fmpy.ssp.ssd import read_ssd

    from cosim import system

    try:
        ssd = read_ssd(str(ssp))
    except Exception as exc:
        return [f"fmpy.ssp.read_ssd: {exc}"]
    problems = []
    found = {c.name: c for c in ssd.system.elements}
    for c in system.COMPONENTS:
        if c.name not in found:
            problems.append(f"component {c.name} missing")
        elif found[c.name].source != f"resources/{c.model}.fmu":
            problems.append(f"component {c.name}: source {found[c.name].source}")
    links = {(k.startElement, k.startConnector, k.endElement, k.endConnector)
             for k in ssd.system.connections}
    expected = {(k.source, k.source_variable, k.target, k.target_variable) for k in system.CONNECTIONS}
    if links != expected:
        problems.append(f"connections differ from cosim/system.py: missing "
                        f"{sorted(expected - links)}, extra {sorted(links - expected)}")
    return problems


def check_ssp(ssp: Path, horizon: float = 2.0, ecos_runs: int = 3) -> FmuReport:
    """fmpy.ssp reads the SSP; libcosim runs it at equal steps and at each FMU's
    own step and matches our master's Jacobi mode (with libcosim's hand-over
    convention, :func:`libcosim_hand_over`) to round-off; ecos runs it
    ``ecos_runs`` times and matches our plain Jacobi mode.  All at the SSP's
    parameter values (the build's: the paper scenario's)."""
    from interop import ssp as ssp_mod

    ssp = Path(ssp)
    report = FmuReport(ssp.name)
    report.importers["fmpy"] = read_back_problems(ssp)
    base, steps = ssp_mod.read_step_sizes(ssp)
    try:
        equal = {name: base for name in steps}
        problems = []
        for label, steps_, hand_over, bounds in (
                ("equal steps", equal, "libcosim", EQUAL_STEP_TOLERANCE),
                ("own steps, libcosim's hand-over", None, "libcosim", EQUAL_STEP_TOLERANCE),
                ("own steps, plain Jacobi", None, "jacobi", None)):
            diffs = libcosim_vs_master(ssp, horizon, steps_, hand_over)
            report.figures[f"libcosim vs master Jacobi, {label}"] = diffs
            if bounds is not None:   # the plain-Jacobi figure is what the convention changes
                problems += [f"{label}: max |libcosim - master Jacobi| of {n} = {d:.3g} > "
                             f"{bounds[n]:.3g}" for n, d in diffs.items() if not d <= bounds[n]]
        report.importers["libcosim"] = problems
    except Exception as exc:
        report.importers["libcosim"] = [f"libcosim: {type(exc).__name__}: {exc}"]
    ecos = run_ecos(ssp, runs=max(ecos_runs - 1, 0), steps=int(round(horizon / base)), step=base,
                    extra_args=("--parameterSet", "default"))
    if not ecos:
        problems, diffs = ecos_vs_master(ssp, horizon)
        report.figures["ecos vs master Jacobi, own steps"] = diffs
        ecos = problems + [f"max |ecos - master Jacobi| of {n} = {d:.3g} > {ECOS_TOLERANCE:.3g}"
                           for n, d in diffs.items() if not d <= ECOS_TOLERANCE]
    report.importers["ecos"] = ecos
    _check_omsimulator_form(ssp, horizon, report)
    return report


# --------------------------------------------------------------------------- OMSimulator
OMSIMULATOR = "OMSimulator"
"""The executable looked for on the PATH."""
# OMSimulator steps every FMU at the base step (oms:FixedStepMaster) and hands
# values on as our Jacobi mode does; its CSV rounds.  Measured (issue 23, by
# hand, OMSimulator's CLI on the 200 s paper scenario): |h - master Jacobi at
# equal steps| <= 5e-7 ft.
OMSIMULATOR_TOLERANCE = 1e-5


def omsimulator_form_problems(ssp: Path) -> list[str]:
    """What would stop OMSimulator's importer in an SSP written for it: any
    ``ssd:Annotations`` inside an ``ssd:Component``; and fmpy.ssp reads it."""
    from interop import ssp as ssp_mod

    problems = [f"component {name}: {n} ssd:Annotations (OMSimulator aborts on them)"
                for name, n in ssp_mod.component_annotations(ssp).items() if n]
    return problems + read_back_problems(ssp)


def run_omsimulator(executable: str, ssp: Path, horizon: float, workdir: Path,
                    timeout: float = 600.0) -> tuple[subprocess.CompletedProcess, Path]:
    """Run an SSP in OMSimulator's command line for ``horizon`` seconds.

    OMSimulator simulates 1 s unless given ``--stopTime`` (it ignores the
    SSD's DefaultExperiment), so it is always given.  Returns the finished
    process and the CSV it was asked to write (``--resultFile``).
    """
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    result = workdir / "omsimulator.csv"
    proc = subprocess.run([executable, f"--stopTime={float(horizon)!r}",
                           f"--resultFile={result}", str(Path(ssp).resolve())],
                          cwd=workdir, capture_output=True, text=True, timeout=timeout)
    return proc, result


def read_omsimulator_csv(path: Path) -> dict[str, np.ndarray]:
    """OMSimulator's CSV as ``{"time" or "component.variable": values}`` (its names
    are ``<model>.<system>.<component>.<variable>``)."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    names = [h.strip().strip('"') for h in rows[0]]
    names = [n if n == "time" else ".".join(n.split(".")[-2:]) for n in names]
    values = np.asarray([[float(v) for v in row] for row in rows[1:] if row], float)
    return {n: values[:, i] for i, n in enumerate(names)}


def omsimulator_vs_master(ssp: Path, horizon: float, executable: str,
                          fmu_dir: Path | None = None) -> tuple[list[str], dict[str, float]]:
    """Run an SSP written for OMSimulator there; max |OMSimulator - master Jacobi| of the
    plant states, our master at the SSP's parameter values with every FMU at the base step
    (the FMUs of ``fmu_dir``, default the SSP's folder)."""
    from interop import ssp as ssp_mod

    ssp = Path(ssp)
    fmu_dir = Path(fmu_dir) if fmu_dir is not None else ssp.parent
    base = float(ssp_mod.read_base_step(ssp))
    with tempfile.TemporaryDirectory() as tmp:
        proc, result = run_omsimulator(executable, ssp, horizon, Path(tmp))
        if proc.returncode != 0 or not result.exists():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            return [f"OMSimulator: exit code {proc.returncode}"
                    + (f" ({' | '.join(tail)})" if tail else "")
                    + ("" if result.exists() else ", no result file")], {}
        columns = read_omsimulator_csv(result)
    missing = [n for n in COMPARED if n not in columns]
    if missing:
        return [f"OMSimulator's result has no {', '.join(missing)}"], {}
    equal = {name: base for name in ssp_mod.component_annotations(ssp)}
    reference = master_run(horizon, equal, fmu_dir=fmu_dir,
                           parameters=ssp_mod.read_parameters(ssp))
    diffs = _max_differences(columns["time"], {n: columns[n] for n in COMPARED}, reference)
    return [f"max |OMSimulator - master Jacobi| of {n} = {d:.3g} > {OMSIMULATOR_TOLERANCE:.3g}"
            for n, d in diffs.items() if not d <= OMSIMULATOR_TOLERANCE], diffs


def _check_omsimulator_form(ssp: Path, horizon: float, report: "FmuReport") -> None:
    """Write ``ssp``'s system for OMSimulator (a temporary file), check its form,
    and run it in OMSimulator when the executable is on the PATH."""
    from interop import ssp as ssp_mod

    ssp = Path(ssp)
    with tempfile.TemporaryDirectory() as tmp:
        oms = ssp_mod.write_ssp(Path(tmp) / f"{ssp.stem}.omsimulator.ssp", ssp.parent,
                                step_sizes=ssp_mod.read_step_sizes(ssp)[1],
                                parameters=ssp_mod.read_parameters(ssp), stop_time=horizon,
                                name=ssp_mod.read_system_name(ssp), tool="omsimulator")
        form = omsimulator_form_problems(oms)
        executable = shutil.which(OMSIMULATOR)
        if executable is None:
            report.problems += [f"the SSP for OMSimulator: {p}" for p in form]
            report.notes.append(f"{OMSIMULATOR} is not on the PATH: the SSP written for it "
                                "(python build.py ssp --for omsimulator) was checked for its "
                                "form only, not run")
            return
        problems, diffs = (omsimulator_vs_master(oms, horizon, executable, ssp.parent)
                           if not form else ([], {}))
    report.importers[OMSIMULATOR] = form + problems
    if diffs:
        report.figures["OMSimulator vs master Jacobi, equal steps"] = diffs


def main_check(fmus: list[Path], ssp: Path | None, ecos_runs: int = 3, horizon: float = 2.0,
               out=print) -> int:
    """``python build.py check``: check every FMU and the SSP (both built by
    the caller; ``ssp`` None when it could not be written), print the table.

    Returns
    -------
    int
        0 when every check passed, 1 otherwise.
    """
    reports = [check_fmu(f, ecos_runs=ecos_runs) for f in fmus]
    for report in reports:
        report.problems += bundle_problems(fmus).get(report.name, [])
    if ssp is None:
        missing = FmuReport("system SSP")
        missing.problems.append("not written: not every FMU of cosim/system.py is built yet")
        reports.append(missing)
    else:
        reports.append(check_ssp(ssp, horizon=horizon, ecos_runs=ecos_runs))
    out(format_table(reports))
    for r in reports:
        for note in r.notes:
            out(f"  {r.name}: {note}")
    figures = [(r.name, label, diffs) for r in reports for label, diffs in r.figures.items()]
    if figures:
        out(f"\nClosed loop over {horizon:g} s, max |difference| of the plant states:")
        for name, label, diffs in figures:
            out(f"  {label}: " + ", ".join(f"{n.split('.')[1]} {d:.2g}" for n, d in diffs.items()))
    ok = all(r.ok for r in reports)
    out("\ncheck: " + ("all passed" if ok else "FAILED"))
    return 0 if ok else 1

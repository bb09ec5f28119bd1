"""What is inside an FMU archive: its metadata, its bundled sources, its imports.

Each check returns a list of problems (empty: it passed), as
:func:`fmpy.validation.validate_fmu` does: :func:`metadata_problems` (fmpy's
validation and the project's promises on top), :func:`bundle_problems`
(FMUs loaded into one interpreter), :func:`import_problems` (what an FMU
imports at run time and could import, against its ``requirements.txt``).
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Project packages: importable from the repository, so an import of one is
# not a third-party dependency (it must be bundled to work at run time).
_PROJECT_PACKAGES = {p.name for p in ROOT.iterdir() if (p / "__init__.py").exists()}


def model_description(fmu: Path):
    """The FMU's modelDescription as fmpy reads it."""
    from fmpy import read_model_description

    return read_model_description(str(fmu))


def default_step(fmu: Path) -> float:
    """[s] The DefaultExperiment step size of an FMU (0.01 s if it has none)."""
    de = model_description(fmu).defaultExperiment
    return float(de.stepSize) if de is not None and de.stepSize is not None else 0.01


def metadata_problems(fmu: Path) -> list[str]:
    """fmpy's validation and the project's metadata promises for one FMU."""
    from fmpy.validation import validate_fmu

    fmu = Path(fmu)
    problems = [f"fmpy validation: {p}" for p in validate_fmu(str(fmu))]
    if problems:
        return problems  # the rest reads the modelDescription that failed
    md = model_description(fmu)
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


def bundled_sources(fmu: Path) -> dict[str, bytes]:
    """``{path under resources/: content}`` of the Python sources inside an FMU."""
    with zipfile.ZipFile(fmu) as zf:
        return {name[len("resources/"):]: zf.read(name) for name in zf.namelist()
                if name.startswith("resources/") and name.endswith(".py")}


def bundled_extensions(fmu: Path) -> set[str]:
    """Top-level names of the extension modules under ``resources/`` (the compiled
    runtime's, ``docs/compiled-runtime.md``: its shared library is a top-level module)."""
    import sysconfig

    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    with zipfile.ZipFile(fmu) as zf:
        return {name[len("resources/"):].split("/")[0].removesuffix(suffix)
                for name in zf.namelist() if name.startswith("resources/") and name.endswith(suffix)}


def module_name(fmu: Path) -> str:
    """The name of the FMU's Python module (``module=`` of the binary's record
    ``resources/fmi2_python.txt``, :func:`tooling.native.record_text`)."""
    with zipfile.ZipFile(fmu) as zf:
        record = zf.read("resources/fmi2_python.txt").decode()
    return next(line.partition("=")[2] for line in record.splitlines() if line.startswith("module="))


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
        module = module_name(fmu)
        if module in modules:
            problems[name].append(f"module name {module!r} is also {modules[module]}'s")
        modules[module] = name
        for path, data in bundled_sources(fmu).items():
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
    sources = bundled_sources(fmu)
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
    bundled = ({p.split("/")[0].removesuffix(".py") for p in bundled_sources(fmu)}
               | bundled_extensions(fmu))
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


"""The import direction of docs/architecture.md: run time < cosim < interop < tooling.

What runs inside an FMU (fmu_common, plant, controllers) imports nothing of
the master, the interop code or the build tooling, so each FMU's bundle is a
self-contained runtime.  Checked on the source text (every import statement,
deferred ones included), so a cycle hidden behind a function-level import is
found too.
"""

import ast
from pathlib import Path

import pytest

from helpers import ROOT

LAYERS = (("fmu_common", "plant", "controllers"), ("cosim",), ("study",), ("campaigns", "interop"),
          ("tooling",))
RANK = {package: i for i, layer in enumerate(LAYERS) for package in layer}


def imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return found & set(RANK)


@pytest.mark.parametrize("package", sorted(RANK))
def test_no_import_from_a_higher_layer(package):
    wrong = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for other in imported_packages(path):
            if RANK[other] > RANK[package]:
                wrong.append(f"{path.relative_to(ROOT)} imports {other}")
    assert not wrong, wrong


def test_the_checker_sees_deferred_imports(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text("def f():\n    from interop import ssp\n    import tooling.build\n")
    assert imported_packages(sample) == {"interop", "tooling"}


# Inside a package, the modules split by subject import only modules of a lower
# rank: the scenario file's sections import the reader, never the scenario; the
# event kinds import none of what reads, checks, applies or draws them; the host
# checks gather up to check.py; the plant's equations import its state and
# parameters, and plant.model gathers them all.  Modules not listed here are not ranked.
MODULE_LAYERS = {
    "cosim": (("timing", "connection", "fmi_status", "model_info"),
              ("fast_path",),
              ("instance",),
              ("recorder", "event_types"),
              ("execution", "event_actions", "event_checks"),
              ("master",)),
    "study": (("system", "signals", "reader"),
              ("commands", "event_marks"),
              ("events",),
              ("criteria", "scenario_steps", "scenario_parameters", "plots"),
              ("scenario",),
              ("runner",),
              ("results", "direct"),
              ("convergence",)),
    "campaigns": (("format", "sensitivity"),
                  ("plan", "figures"),
                  ("run", "report"),
                  ("cluster", "driver")),
    "plant": (("state", "parameters"),
              ("equations",),
              ("linearization", "integration"),
              ("trim",),
              ("model",),
              ("fmu_interface",),
              ("hsv_plant_fmu",)),
    "interop": (("fmu_archive", "ssd"),
                ("ssp",),
                ("fmu_runs", "closed_loop"),
                ("omsimulator",),
                ("check",)),
}


def imported_modules(path: Path, package: str) -> set[str]:
    """The modules of ``package`` that ``path`` imports (``from study import events``
    and ``from study.events import parse`` both name ``events``), deferred ones too."""
    tree = ast.parse(path.read_text(), str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[1] for alias in node.names
                      if alias.name.startswith(f"{package}.")}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == package:
                found |= {alias.name for alias in node.names}
            elif node.module.startswith(f"{package}."):
                found.add(node.module.split(".")[1])
    return {m for m in found if (ROOT / package / f"{m}.py").exists()}


@pytest.mark.parametrize("package", sorted(MODULE_LAYERS))
def test_no_import_from_a_higher_module(package):
    rank = {m: i for i, layer in enumerate(MODULE_LAYERS[package]) for m in layer}
    missing = [m for m in rank if not (ROOT / package / f"{m}.py").exists()]
    assert not missing, f"MODULE_LAYERS names modules that do not exist: {missing}"
    wrong = []
    for module, i in rank.items():
        for other in imported_modules(ROOT / package / f"{module}.py", package):
            if rank.get(other, -1) >= i and other != module:
                wrong.append(f"{package}/{module}.py imports {other}")
    assert not wrong, wrong


def test_the_module_checker_sees_every_form_of_import(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text("from study import events, system as s\nimport study.reader\n"
                      "def f():\n    from study.scenario import load_scenario\n"
                      "    from study import not_a_module\n")
    assert imported_modules(sample, "study") == {"events", "system", "reader", "scenario"}


# The tests share code through tests/helpers.py, conftest.py and the other
# modules of tests/ that are not test files (tests/README.md): a test file
# imports no other test file.


def imported_test_files(path: Path, test_files: set[str]) -> set[str]:
    """The test files (by module name) that ``path`` imports, as ``test_x`` or
    ``tests.<folder>.test_x``, deferred imports too."""
    tree = ast.parse(path.read_text(), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return {name.rsplit(".", 1)[-1] for name in names} & test_files


def test_no_test_file_imports_another_test_file():
    paths = sorted((ROOT / "tests").rglob("test_*.py"))
    test_files = {p.stem for p in paths}
    wrong = [f"{p.relative_to(ROOT)} imports {sorted(imported_test_files(p, test_files))}"
             for p in paths if imported_test_files(p, test_files)]
    assert not wrong, wrong


def test_the_test_file_checker_sees_both_forms_and_deferred_imports(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text("from test_native_binary import Probe\nimport helpers\n"
                      "def f():\n    from tests.models.test_plant_model import random_states\n"
                      "    import tests.fmus.test_fmi3\n")
    assert imported_test_files(sample, {"test_native_binary", "test_plant_model", "test_fmi3", "test_cli"}) == {
        "test_native_binary", "test_plant_model", "test_fmi3"}

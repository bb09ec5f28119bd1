"""The packaging (pyproject.toml): the dependencies are requirements.txt's, every
package of the tree is in the distribution, the console script is the CLI, no
entry point patches ``sys.path``, and the markers' fixtures exist."""

from __future__ import annotations

import ast
import importlib
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import conftest
from helpers import ROOT

PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _requirements_txt() -> list[str]:
    lines = (line.split("#", 1)[0].strip() for line in (ROOT / "requirements.txt").read_text().splitlines())
    return [line for line in lines if line]


def test_requirements_txt_lists_exactly_the_dependencies_of_pyproject():
    """requirements.txt (what CI and the README install) = pyproject's dependencies
    + its ``test`` extra, pin for pin."""
    project = PYPROJECT["project"]
    declared = [*project["dependencies"], *project["optional-dependencies"]["test"]]
    spaced = [r for r in declared + _requirements_txt() if " " in r]
    assert spaced == [], f"write requirements without spaces: {spaced}"
    listed = _requirements_txt()
    assert len(set(listed)) == len(listed) and len(set(declared)) == len(declared)
    only_txt, only_toml = set(listed) - set(declared), set(declared) - set(listed)
    assert not only_txt and not only_toml, (f"only in requirements.txt: {sorted(only_txt)}; "
                                            f"only in pyproject.toml: {sorted(only_toml)}")


def test_every_package_of_the_tree_is_in_the_distribution():
    include = PYPROJECT["tool"]["setuptools"]["packages"]["find"]["include"]
    packaged = {pattern.rstrip("*") for pattern in include}
    in_tree = {p.parent.name for p in ROOT.glob("*/__init__.py")}
    assert packaged == in_tree, (f"packages not in pyproject.toml: {sorted(in_tree - packaged)}; "
                                 f"listed but absent: {sorted(packaged - in_tree)}")


def test_the_console_script_is_the_command_line_of_build_py():
    from tooling import cli

    (target,) = PYPROJECT["project"]["scripts"].values()
    module, _, name = target.partition(":")
    assert getattr(importlib.import_module(module), name) is cli.main
    tree = ast.parse((ROOT / "build.py").read_text())
    assert any(isinstance(n, ast.ImportFrom) and n.module == module and [a.name for a in n.names] == [name]
               for n in tree.body)


def _project_root_insertions(path: Path, root: Path = ROOT) -> list[str]:
    """``sys.path.insert``/``append`` calls whose argument is the project root
    (``ROOT``, or a path computed from ``__file__``)."""
    text = path.read_text()
    found = []
    for node in ast.walk(ast.parse(text)):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr in ("insert", "append")
                and ast.unparse(node.func.value) == "sys.path"):
            argument = ast.unparse(node.args[-1]) if node.args else ""
            if re.search(r"\bROOT\b|__file__", argument):
                found.append(f"{path.relative_to(root)}:{node.lineno}: {ast.unparse(node)}")
    return found


def test_no_entry_point_or_package_puts_the_project_root_on_sys_path():
    """build.py runs with its folder first on sys.path, pytest with pyproject's
    ``pythonpath``, an installed project from site-packages: none patches it."""
    include = PYPROJECT["tool"]["setuptools"]["packages"]["find"]["include"]
    files = [ROOT / "build.py", ROOT / "tests" / "conftest.py"]
    for pattern in include:
        files += sorted((ROOT / pattern.rstrip("*")).rglob("*.py"))
    found = [line for path in files for line in _project_root_insertions(path)]
    assert found == []


def test_the_checker_finds_a_root_insertion(tmp_path):
    script = tmp_path / "build.py"
    script.write_text("import sys\nsys.path.insert(0, str(ROOT))\nsys.path.append(folder)\n"
                      "sys.path.append(str(Path(__file__).parent))\n")
    assert _project_root_insertions(script, tmp_path) == [
        "build.py:2: sys.path.insert(0, str(ROOT))",
        "build.py:4: sys.path.append(str(Path(__file__).parent))"]


def _fixtures_defined() -> list[str]:
    names = []
    for path in sorted((ROOT / "tests").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef) and any(
                    "fixture" in ast.unparse(d) for d in node.decorator_list):
                names.append(node.name)
    return names


def test_each_fixture_that_marks_its_tests_is_one_fixture_of_the_suite():
    defined = _fixtures_defined()
    assert {name: defined.count(name) for name in conftest.FIXTURE_MARKERS} == \
        dict.fromkeys(conftest.FIXTURE_MARKERS, 1)


def test_fixture_markers_are_registered():
    registered = {line.split(":", 1)[0] for line in PYPROJECT["tool"]["pytest"]["ini_options"]["markers"]}
    used = {name for names in conftest.FIXTURE_MARKERS.values() for name in names}
    assert used <= registered, used - registered


def test_not_fmu_deselects_every_test_that_uses_built_fmus():
    """A file whose every test uses ``built_fmus`` (through its own fixture):
    nothing of it is collected under ``-m "not fmu"``."""
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "--collect-only", "-m", "not fmu",
                           "tests/fmus/test_plant_fmu.py"], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    deselected = re.search(r"^no tests collected \((\d+) deselected\)", done.stdout, re.M)
    assert deselected and int(deselected[1]) > 0, done.stdout + done.stderr


def test_the_suite_has_one_conftest():
    """tests/conftest.py is the suite's only conftest: a second one (e.g.
    tests/campaigns/conftest.py) is imported under the same module name
    ``conftest``, and whichever pytest loads last is the ``conftest`` the
    tests above import, so they would read the wrong file's FIXTURE_MARKERS."""
    found = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "tests").rglob("conftest.py"))
    assert found == ["tests/conftest.py"], found

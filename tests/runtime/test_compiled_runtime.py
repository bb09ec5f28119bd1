"""The compiled runtime (``tooling/compiled.py``, ``docs/compiled-runtime.md``).

The FMUs bundle the mypyc-compiled extension modules beside their sources
and load them; the compiled code computes exactly what the interpreted
sources do; a machine that cannot compile gets the pure-Python FMUs and
one line saying why.

This test process imports the source tree's packages first (``conftest.py``),
so every FMU loaded *here* runs on the interpreted sources: what the FMUs
load on their own, and what the compiled code computes, is observed in
child processes that import no runtime package before the FMUs (or the
compiled tree) supply it.
"""

import dataclasses
import json
import zipfile

import numpy as np
import pytest

from study.direct import COLUMNS, run_direct
from study.scenario import load_scenario
from cosim.native import first_error
from tooling import build, compiled
from helpers import ROOT, python_json

SUFFIX = compiled.EXTENSION_SUFFIX


def _extension(module_path: str) -> str:
    return module_path[:-3] + SUFFIX


def test_every_fmu_bundles_each_compiled_module_beside_its_source(built_fmus):
    for name, path in built_fmus.items():
        assert build.runtime_kind(path) == "compiled", name
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            record = json.loads(zf.read(f"resources/{build.COMPILED_RECORD}"))
        for module in compiled.COMPILED_MODULES:
            assert f"resources/{module}" in names, (name, module)
            assert f"resources/{_extension(module)}" in names, (name, module)
        shared = f"resources/{record['shared_library']}{SUFFIX}"
        assert shared in names, name
        assert record["mypy"] == compiled.mypy_version()
        assert "-ffp-contract=off" in record["flags"] and "-ffast-math" not in record["flags"]
        # the FMU adapters and FmuBase stay interpreted (of fmu_common, only the
        # stepping protocol's plain functions are compiled)
        assert not any(n.endswith(SUFFIX) for n in names
                       if n.startswith("resources/fmu_common/") and "/step_kernel." not in n
                       or "_fmu" in n), name


_MASTER = r"""
import dataclasses, importlib, json, sys
sys.path.insert(0, sys.argv[1])
for package in filter(None, sys.argv[5].split(",")):   # imported from the source tree first
    importlib.import_module(package)
import numpy as np
from study.runner import prepare, run
from study.scenario import load_scenario
RUNTIME = ("fmu_common", "plant", "controllers")
preloaded = sorted(m for m in sys.modules if m.split(".")[0] in RUNTIME)
scenario = dataclasses.replace(load_scenario(sys.argv[2]), stop_time=float(sys.argv[3]))
result = run(prepare(scenario))
np.save(sys.argv[4], result.data)
files = {m: sys.modules[m].__file__ for m in sys.argv[6:]}
print(json.dumps({"complete": result.complete, "error": str(result.error), "files": files,
                  "preloaded": preloaded, "runtime": result.runtime, "notes": result.notes}))
"""


@pytest.mark.parametrize("name, stop", [("paper_square_wave", 10.0),
                                        ("literature_cm_sign", 5.0)])
def test_master_on_compiled_fmus_equals_the_interpreted_direct_loop(built_fmus, tmp_path, name,
                                                                     stop):
    """The FMUs supply their own runtime in a fresh process: the compiled modules from
    their extraction folders; the run equals the interpreted direct loop bit for bit."""
    modules = [m[:-3].replace("/", ".") for m in compiled.COMPILED_MODULES]
    out = tmp_path / "master.npy"
    child = python_json(_MASTER, str(ROOT), name, str(stop), str(out), "", *modules, cwd=tmp_path)
    assert child["complete"], child["error"]
    assert child["preloaded"] == []    # nothing of the runtime came from the source tree
    for module, file in child["files"].items():
        assert file.endswith(SUFFIX), (module, file)
        assert "/resources/" in file and str(ROOT) not in file, (module, file)
    fmi = np.load(out)
    scenario = dataclasses.replace(load_scenario(name), stop_time=stop)
    direct, _ = run_direct(scenario)
    import plant.model
    assert compiled.runtime_of(plant.model) == "python"     # this process: the sources
    assert len(fmi) == len(direct)
    for column in ("time",) + COLUMNS:
        np.testing.assert_array_equal(fmi[column], direct[column], err_msg=column)


def _runtime_modules() -> list[str]:
    """Every module of the run-time packages in the source tree, by dotted name."""
    names = []
    for package in build.RUNTIME:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


@pytest.fixture(scope="module")
def direct_paper_2s():
    return run_direct(dataclasses.replace(load_scenario("paper_square_wave"), stop_time=2.0))[0]


@pytest.mark.parametrize("first", _runtime_modules())
def test_fmus_run_whatever_runtime_module_the_host_imported_first(built_fmus, tmp_path, first,
                                                                  direct_paper_2s):
    """A host that imported a module of the run-time packages from the source tree
    before loading the FMUs (``build.py docs`` imports ``plant.hsv_plant_fmu``):
    compiled and interpreted classes never mix (mypyc code refuses the other's
    objects: fmi2Fatal "VehicleParameters object expected").  The FMUs run their
    compiled modules while nothing of ``plant`` and ``controllers`` is loaded,
    else every module interpreted; the same bits as the direct loop either way."""
    modules = [m[:-3].replace("/", ".") for m in compiled.COMPILED_MODULES]
    out = tmp_path / "master.npy"
    child = python_json(_MASTER, str(ROOT), "paper_square_wave", "2.0", str(out), first, *modules,
                   cwd=tmp_path)
    assert child["complete"], child["error"]
    assert first in child["preloaded"]
    can_compile = all(m.startswith("fmu_common") for m in child["preloaded"])
    for module, file in child["files"].items():
        from_source = module in child["preloaded"]      # fmu_common's: imported with it
        assert file.endswith(SUFFIX if can_compile and not from_source else ".py"), (
            first, module, file)
    # the run says which runtime ran, and why when it is not the FMUs' own
    assert child["runtime"] == ("compiled" if can_compile else "python"), child
    why = [n for n in child["notes"] if "ran its Python sources" in n]
    assert len(why) == (0 if can_compile else 1), child["notes"]
    if why:
        assert f"imported plant or controllers from {ROOT}" in why[0], why
    fmi = np.load(out)
    assert len(fmi) == len(direct_paper_2s)
    for column in ("time",) + COLUMNS:
        np.testing.assert_array_equal(fmi[column], direct_paper_2s[column], err_msg=column)


_FMPY = r"""
import importlib, json, sys
sys.path.insert(0, sys.argv[1])
for module in filter(None, sys.argv[3].split(",")):
    importlib.import_module(module)
import numpy as np
from fmpy import simulate_fmu
result = simulate_fmu(sys.argv[2], stop_time=2.0, output_interval=0.1,
                      start_values={"delta_e": 0.0, "beta_c": 0.3})
np.save(sys.argv[4], result)
print(json.dumps({"file": sys.modules["plant.model"].__file__}))
"""


def test_one_fmu_through_fmpy_gives_the_same_bits_whatever_the_host_imported(built_fmus,
                                                                             tmp_path):
    """fmpy's simulate_fmu on the plant alone, off its trim (elevator 0, throttle 0.3):
    compiled in a host that imported nothing, interpreted after an adapter's sources."""
    runs = {}
    for first in ("", "fmu_common", "plant.hsv_plant_fmu", "controllers.hsv_inner_loop_fmu"):
        out = tmp_path / f"fmpy-{first or 'none'}.npy"
        child = python_json(_FMPY, str(ROOT), str(built_fmus["HypersonicVehicle"]), first, str(out),
                       cwd=tmp_path)
        compiled_expected = first in ("", "fmu_common")
        assert child["file"].endswith(SUFFIX if compiled_expected else ".py"), (first, child)
        runs[first] = np.load(out)
    reference = runs.pop("")
    assert reference["h"][-1] != reference["h"][0]       # the plant moved
    for first, data in runs.items():
        assert data.dtype == reference.dtype
        for column in reference.dtype.names:
            np.testing.assert_array_equal(data[column], reference[column],
                                          err_msg=f"{first}: {column}")


_MIXED = r"""
import dataclasses, json, sys
sys.path.insert(0, sys.argv[2])            # plant from the compiled tree ...
import plant
sys.path[0] = sys.argv[1]                  # ... controllers from the source tree
import controllers
from study.runner import prepare, run
from study.scenario import load_scenario
result = run(prepare(dataclasses.replace(load_scenario("paper_square_wave"), stop_time=1.0)))
print(json.dumps({"complete": result.complete, "error": str(result.error),
                  "files": [sys.modules[m].__file__ for m in ("plant.model", "controllers.smc")]}))
"""


def test_a_host_holding_compiled_and_interpreted_runtime_modules_is_refused(built_fmus, tmp_path):
    tree = compiled.compiled_tree(log=lambda *_: None)
    child = python_json(_MIXED, str(ROOT), str(tree), cwd=tmp_path)
    assert child["files"][0].endswith(SUFFIX) and child["files"][1].endswith(".py"), child
    assert not child["complete"]
    assert ("module 'plant.equations' is loaded compiled and 'controllers.command' interpreted in "
            "this process") in child["error"], child["error"]
    assert "Traceback" not in child["error"]


_REBUILD_THEN_RUN = r"""
import dataclasses, json, sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from tooling import build
fmus = Path(sys.argv[2])
build.FMU_DIR, build.HASH_FILE = fmus, fmus / ".build-hashes.json"
path_before = list(sys.path)
build.build_all(log=lambda *_: None)          # imports the adapters and the sources
left = sorted(m for m in sys.modules if m.split(".")[0] in ("plant", "controllers"))
from study.runner import prepare, run
from study.scenario import load_scenario
result = run(prepare(dataclasses.replace(load_scenario("paper_square_wave"), stop_time=1.0), fmus))
print(json.dumps({"left": left, "path_restored": sys.path == path_before,
                  "complete": result.complete,
                  "files": [sys.modules[m].__file__ for m in ("plant.model", "controllers.smc")]}))
"""


def test_a_run_right_after_a_build_in_the_same_process_is_compiled(built_fmus, tmp_path):
    """``python build.py run`` after an edit builds, then runs in one process: the build
    forgets the sources it imported, so the FMUs supply their compiled modules."""
    child = python_json(_REBUILD_THEN_RUN, str(ROOT), str(tmp_path / "fmus"), cwd=tmp_path)
    assert child["left"] == [] and child["path_restored"], child
    assert child["complete"]
    assert all(f.endswith(SUFFIX) and str(tmp_path) not in f for f in child["files"]), child


_TREE_DIRECT = r"""
import dataclasses, json, sys
sys.path.insert(0, sys.argv[1])
sys.path.insert(0, sys.argv[2])            # the compiled tree first
import numpy as np
import controllers, plant
from study.direct import run_direct
from study.scenario import load_scenario
scenario = load_scenario(sys.argv[3])
scenario = dataclasses.replace(scenario, stop_time=float(sys.argv[4]))
data, _ = run_direct(scenario)
np.save(sys.argv[5], data)
print(json.dumps({m: sys.modules[m].__file__ for m in sys.argv[6:]}))
"""


@pytest.mark.parametrize("name, stop", [("paper_square_wave", 60.0), ("velocity_step", 20.0),
                                        ("density_step", 20.0)])
def test_compiled_tree_direct_loop_equals_the_interpreted_one(built_fmus, tmp_path, name, stop):
    tree = compiled.compiled_tree(log=lambda *_: None)     # the built FMUs' own (cached)
    # the mathematics' modules (the direct loop runs no FMU protocol)
    modules = [m[:-3].replace("/", ".") for m in compiled.COMPILED_MODULES
               if not m.startswith("fmu_common/")]
    out = tmp_path / "tree.npy"
    files = python_json(_TREE_DIRECT, str(ROOT), str(tree), name, str(stop), str(out), *modules,
                   cwd=tmp_path)
    for module, file in files.items():
        assert file == str(tree / _extension(module.replace(".", "/") + ".py")), module
    fast = np.load(out)
    direct, _ = run_direct(dataclasses.replace(load_scenario(name), stop_time=stop))
    for column in ("time",) + COLUMNS:
        np.testing.assert_array_equal(fast[column], direct[column], err_msg=column)


_STATE = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
from pathlib import Path
from interop import check
problems = {Path(f).stem: check.state_problems(Path(f)) for f in sys.argv[2:]}
files = {m: sys.modules[m].__file__ for m in ("plant.model", "controllers.command",
                                              "controllers.outer_loop", "controllers.inner_loop")}
print(json.dumps({"problems": problems, "files": files}))
"""


def test_fmu_state_round_trips_with_the_compiled_classes(built_fmus, tmp_path):
    """Get/set and serialized FMU states hold the compiled (native) state classes:
    the continuations stay bit-identical (interop.check.state_problems)."""
    child = python_json(_STATE, str(ROOT), *(str(p) for p in built_fmus.values()), cwd=tmp_path)
    assert all(f.endswith(SUFFIX) for f in child["files"].values()), child["files"]
    assert child["problems"] == {name: [] for name in built_fmus}


_INTERFACE = r"""
import importlib, json, sys
sys.path.insert(0, sys.argv[1])              # the compiled tree first
import plant.model
assert plant.model.__file__.endswith(sys.argv[2]), plant.model.__file__
found = {}
for script, name in zip(sys.argv[3::2], sys.argv[4::2]):
    folder, module = script.rsplit("/", 1)
    sys.path.insert(0, sys.argv[1] + "/" + folder)
    cls = getattr(importlib.import_module(module[:-3]), name)
    slave = cls(instance_name="interface")
    found[name] = [[vr, v.name] for vr, v in sorted(slave.vars.items())]
print(json.dumps(found))
"""


def test_compiled_adapters_register_the_variables_of_the_model_description(built_fmus, tmp_path):
    """The adapters on the compiled modules (dataclass fields are then typed
    classes, not strings) declare exactly the variables the build wrote."""
    from fmpy import read_model_description

    tree = compiled.compiled_tree(log=lambda *_: None)
    args = [a for s in build.FMU_SOURCES for a in (s.script, s.name)]
    found = python_json(_INTERFACE, str(tree), SUFFIX, *args, cwd=tmp_path)
    for name, path in built_fmus.items():
        md = read_model_description(str(path))
        assert found[name] == [[v.valueReference, v.name] for v in
                               sorted(md.modelVariables, key=lambda v: v.valueReference)], name


def test_tree_holds_the_sources_extensions_and_its_record(built_fmus):
    tree = compiled.compiled_tree(log=lambda *_: None)
    assert tree.parent == compiled.TREE_DIR
    record = json.loads((tree / "BUILD.json").read_text())
    assert record["modules"] == list(compiled.COMPILED_MODULES)
    for package in compiled.PACKAGES:
        from fmu_common import bundle
        assert bundle.package_hash(tree / package) == bundle.package_hash(ROOT / package)
    extensions = {str(p) for p in compiled.extension_files(tree)}
    assert extensions == {_extension(m) for m in compiled.COMPILED_MODULES} \
        | {record["shared_library"] + SUFFIX}


@pytest.fixture
def scratch_build(tmp_path, monkeypatch):
    """tooling.build writing into tmp_path, for one FMU (fmus/ stays the session's)."""
    monkeypatch.setattr(build, "FMU_DIR", tmp_path / "fmus")
    monkeypatch.setattr(build, "HASH_FILE", tmp_path / "fmus" / ".build-hashes.json")
    monkeypatch.setattr(build, "available_sources", lambda: [build.FMU_SOURCES[1]])
    return tmp_path / "fmus" / f"{build.FMU_SOURCES[1].name}.fmu"


def test_build_without_mypy_gives_pure_fmus_and_one_line(scratch_build, monkeypatch, capsys):
    from tooling import cli

    monkeypatch.setattr(compiled, "mypy_version", lambda: None)
    assert cli.main(["build", "--runtime", "compiled"]) == cli.EXIT_OK
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["warning: compiled runtime unavailable, building the pure-Python FMUs (same "
                   "results, slower): mypy is not installed (python -m pip install -r "
                   "requirements.txt installs the pinned mypy, whose mypyc compiles the runtime)"]
    assert build.runtime_kind(scratch_build) == "python"
    with zipfile.ZipFile(scratch_build) as zf:
        assert not any(n.endswith(".so") for n in zf.namelist() if n.startswith("resources/"))
        assert "resources/controllers/command.py" in zf.namelist()


def test_no_compiler_is_one_line_and_gives_the_pure_runtime(monkeypatch, tmp_path):
    monkeypatch.setattr(compiled, "TREE_DIR", tmp_path / "trees")   # nothing cached
    monkeypatch.setenv("CC", "no-such-cc")
    lines = []
    runtime, tree = build.resolve_runtime("compiled", log=lambda *_: None, warn=lines.append)
    assert (runtime, tree) == ("python", None)
    assert lines == ["warning: compiled runtime unavailable, building the pure-Python FMUs "
                     "(same results, slower): no C compiler: 'no-such-cc' is not on the PATH "
                     "(install gcc, or set CC)"]


def test_python_runtime_is_pure_and_switching_rebuilds(scratch_build):
    logged = []
    build.build_all(log=logged.append, runtime="python")
    assert build.runtime_kind(scratch_build) == "python"
    build.build_all(log=logged.append, runtime="python")
    build.build_all(log=logged.append, runtime="compiled")
    assert build.runtime_kind(scratch_build) == "compiled"
    mine = [line for line in logged if line.startswith(build.FMU_SOURCES[1].name) and "FMI 3.0" not in line]
    assert [line.split(":")[1].split()[0] for line in mine] == ["built", "up", "built"]
    assert mine[-1].endswith("(compiled runtime)")


def test_build_hash_covers_the_runtime_mypy_version_and_flags(monkeypatch):
    source = build.FMU_SOURCES[0]
    pure, fast = build.build_hash(source, "python"), build.build_hash(source, "compiled")
    assert pure != fast
    monkeypatch.setattr(compiled, "mypy_version", lambda: "0.0")
    other_mypy = build.build_hash(source, "compiled")
    monkeypatch.undo()
    monkeypatch.setattr(compiled, "EXTRA_CFLAGS", ("-ffp-contract=off",))
    other_flags = build.build_hash(source, "compiled")
    monkeypatch.undo()
    monkeypatch.setattr(compiled, "COMPILED_MODULES", compiled.COMPILED_MODULES[:-1])
    other_modules = build.build_hash(source, "compiled")
    assert len({fast, other_mypy, other_flags, other_modules}) == 4
    assert build.build_hash(source, "python") == pure   # untouched by all of them


def test_an_extension_module_in_the_source_tree_is_refused(tmp_path, monkeypatch):
    stale = tmp_path / "plant" / f"model{SUFFIX}"
    stale.parent.mkdir()
    stale.write_bytes(b"")
    assert compiled.stale_extensions(tmp_path) == [stale]
    assert compiled.stale_extensions(ROOT) == []
    monkeypatch.setattr(build, "ROOT", tmp_path)
    with pytest.raises(build.BuildError, match=rf"^plant/model{SUFFIX.replace('.', '[.]')} lies "
                                               "in the source tree: an extension module shadows"):
        build.check_source_tree()


@pytest.mark.fmu
def test_a_type_error_in_a_compiled_module_is_one_line_naming_file_and_line(tmp_path,
                                                                          monkeypatch):
    """A copy of the sources with one wrong annotation: mypyc refuses it (mypy's
    first error, file and line), the build falls back to the pure runtime."""
    import shutil

    for package in compiled.PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / "src" / package,
                        ignore=shutil.ignore_patterns("__pycache__"))
    command = tmp_path / "src" / "controllers" / "command.py"
    text = command.read_text()
    line = text.splitlines().index("def _tol(t: float) -> float:") + 1
    command.write_text(text.replace("def _tol(t: float) -> float:", "def _tol(t: float) -> str:"))
    monkeypatch.setattr(compiled, "ROOT", tmp_path / "src")
    monkeypatch.setattr(compiled, "TREE_DIR", tmp_path / "trees")
    lines = []
    assert build.resolve_runtime("compiled", log=lambda *_: None, warn=lines.append) \
        == ("python", None)
    assert len(lines) == 1 and "\n" not in lines[0]
    assert lines[0].startswith("warning: compiled runtime unavailable, building the pure-Python "
                               f"FMUs (same results, slower): mypyc failed: "
                               f"controllers/command.py:{line + 2}: error: Incompatible return "
                               "value type"), lines[0]
    assert not (tmp_path / "trees").exists() or not any((tmp_path / "trees").iterdir())


def test_first_error_line_of_a_failed_compile():
    out = ("controllers/smc.py:12: error: Incompatible types in assignment  [assignment]\n"
           "controllers/smc.py:40: error: Name \"y\" is not defined  [name-defined]\n"
           "Found 2 errors in 1 file (checked 7 source files)\n")
    assert first_error(out) == ("controllers/smc.py:12: error: Incompatible types in "
                                "assignment  [assignment] (and 1 more)")
    gcc = ("fmu_common/native/fast_path.c: In function 'learn_outputs':\n"
           "fmu_common/native/fast_path.c:90:9: error: too many arguments to function "
           "'log_text'\n   90 |         log_text(in, ...);\n")
    assert first_error(gcc) == ("fmu_common/native/fast_path.c:90:9: error: too many "
                                "arguments to function 'log_text'")


_KERNEL = r"""
import itertools, json, math, sys
sys.path.insert(0, sys.argv[1])              # the compiled tree first (or the sources)
from fmu_common import step_kernel as k
edges = [0.0, -0.0, 1.0, 5e-324, 1.7976931348623157e308, -1.7976931348623157e308,
         math.inf, -math.inf, math.nan, True, 3]
finite = [k.all_finite(v) for v in itertools.product(edges, repeat=2)]
steps = [k.step_accepted(t, dt, now, b) for t, dt, now, b in itertools.product(
    [0.0, 0.01, 2.0 + 1e-9, math.nan, math.inf], [0.01, 0.0, 1e308, math.nan], [0.0, 2.0],
    [0.02, math.inf])]
attributes = {}
k.store(attributes, ("a", "b"), (1.5, -0.0))
print(json.dumps({"file": k.__file__, "finite": finite, "steps": steps,
                  "stored": [repr(v) for v in attributes.values()]}))
"""


def test_the_compiled_step_kernel_answers_as_its_source(built_fmus, tmp_path):
    tree = compiled.compiled_tree(log=lambda *_: None)
    fast = python_json(_KERNEL, str(tree), cwd=tmp_path)
    source = python_json(_KERNEL, str(ROOT), cwd=tmp_path)
    assert fast.pop("file").endswith(SUFFIX) and source.pop("file").endswith(".py")
    assert fast == source


_BUILD_THEN_RUN = r"""
import dataclasses, json, sys
sys.path.insert(0, sys.argv[1])
from tooling.build import build_all
build_all(log=lambda *_: None)                 # what `python build.py run` does first
from study.runner import prepare, run
from study.scenario import load_scenario
result = run(prepare(dataclasses.replace(load_scenario("paper_square_wave"), stop_time=0.5)))
print(json.dumps({"complete": result.complete,
                  "files": [sys.modules[m].__file__ for m in ("fmu_common.step_kernel",
                                                              "plant.model")]}))
"""


def test_a_run_after_the_build_runs_the_fmus_own_compiled_modules(built_fmus, tmp_path):
    """The build's hashes import fmu_common from the source tree; it forgets it
    afterwards, so the FMUs loaded next bring their own runtime, compiled."""
    child = python_json(_BUILD_THEN_RUN, str(ROOT), cwd=tmp_path)
    assert child["complete"]
    for file in child["files"]:
        assert file.endswith(SUFFIX) and "/resources/" in file, file

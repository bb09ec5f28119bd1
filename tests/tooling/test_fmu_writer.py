"""The one-pass FMU writer (tooling/fmu_writer.py, tooling/model_description.py)
and the build's up-to-date detection (tooling/build.py).

The modelDescription of every built FMU is compared with the declarations of
its class, read through their public API (pythonfmu's ``vars``,
``variable_info``, the model's attributes), not with the writer's own code.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

from tooling import build, compiled, fmu_writer, native
from helpers import FMU_NAMES, ROOT


def _instance(source):
    return fmu_writer.load_class(source.script_path, source.name)(instance_name="test")


def _description(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


# ---------------------------------------------------------------- the build's bookkeeping
def _fake_build(monkeypatch, tmp_path, resolved: str):
    """build._build_stale over a temporary fmus/ with nothing compiled or written:
    every FMU stale, the compiled runtime resolving to ``resolved``."""
    fmu_dir = tmp_path / "fmus"
    fmu_dir.mkdir()
    for source in build.FMU_SOURCES:
        monkeypatch.setattr(type(source), "fmu_path", property(lambda s: fmu_dir / f"{s.name}.fmu"))
    monkeypatch.setattr(build, "HASH_FILE", fmu_dir / ".build-hashes.json")
    monkeypatch.setattr(build, "require_c_compiler", lambda: None)
    monkeypatch.setattr(build, "_build_fmi3", lambda *args, **kwargs: None)
    monkeypatch.setattr(compiled, "fingerprint", lambda: "mypy here")
    monkeypatch.setattr(build, "build_hash", lambda source, runtime="python": f"{source.name}/{runtime}")
    monkeypatch.setattr(build, "resolve_runtime", lambda runtime, log=print, warn=None:
                        (resolved, None if resolved == "python" else tmp_path))
    built = []

    def fake_build_fmu(source, tree=None):
        built.append((source.name, tree))
        source.fmu_path.write_bytes(b"fmu")
        return source.fmu_path
    monkeypatch.setattr(build, "build_fmu", fake_build_fmu)
    lines = []
    build._build_stale(False, lines.append, "compiled", warn=lines.append)
    return json.loads(build.HASH_FILE.read_text()), built, lines


def test_fmus_built_after_the_compiled_runtime_fell_back_are_recorded_as_python(monkeypatch, tmp_path):
    """A compiled runtime that cannot be compiled gives pure-Python FMUs: each
    of them, not only the first, is recorded under the Python runtime's hash,
    so the next build does not take them for compiled ones."""
    hashes, built, lines = _fake_build(monkeypatch, tmp_path, "python")
    assert hashes == {name: f"{name}/python" for name in FMU_NAMES}
    assert [tree for _, tree in built] == [None] * len(FMU_NAMES)
    assert all("(python runtime)" in line for line in lines if ": built " in line)


def test_fmus_built_with_the_compiled_runtime_are_recorded_as_compiled(monkeypatch, tmp_path):
    hashes, built, _ = _fake_build(monkeypatch, tmp_path, "compiled")
    assert hashes == {name: f"{name}/compiled" for name in FMU_NAMES}
    assert [tree for _, tree in built] == [tmp_path] * len(FMU_NAMES)


def test_build_hash_covers_the_writer_and_pythonfmu(tmp_path, monkeypatch):
    """The writer's code and pythonfmu's bundled files decide what an FMU holds:
    a change to either rebuilds it."""
    source = build.FMU_SOURCES[0]
    before = build.build_hash(source)
    files = fmu_writer.WRITER_FILES
    for i, path in enumerate(files):
        changed = tmp_path / path.name
        changed.write_text(path.read_text() + "\n# changed\n")
        with monkeypatch.context() as patch:
            patch.setattr(fmu_writer, "WRITER_FILES", files[:i] + (changed,) + files[i + 1:])
            assert build.build_hash(source) != before, path.name
    bundled = native.pythonfmu_files()
    with monkeypatch.context() as patch:
        patch.setattr(native, "pythonfmu_files", lambda: {**bundled, "resources/pythonfmu/new.py": b""})
        assert build.build_hash(source) != before
    assert build.build_hash(source) == before


def test_up_to_date_fmus_are_kept(built_fmus):
    """An FMU whose sources did not change is kept: not rewritten, GUID unchanged."""
    stamps = {name: (p.stat().st_mtime_ns, _description(p).get("guid")) for name, p in built_fmus.items()}
    lines = []
    build.build_all(log=lines.append)
    assert [line for line in lines if line.split(":")[0] in FMU_NAMES] == [
        f"{name}: up to date (fmus/{name}.fmu, compiled runtime)" for name in FMU_NAMES]
    assert {name: (p.stat().st_mtime_ns, _description(p).get("guid"))
            for name, p in built_fmus.items()} == stamps


# ---------------------------------------------------------------- what an FMU holds
def test_each_fmu_holds_its_sources_the_binary_and_what_the_bootstrap_reads(built_fmus):
    """The binary, its record and bootstrap, the Python sources as pythonfmu
    places them (the script top-level, left out of its own package), pythonfmu's
    pure-Python part, the manifest and requirements; no C source, no
    pythonfmu loader file (nothing reads them)."""
    from fmu_common import bundle

    binary = native.compile_binary().read_bytes()
    for source in build.FMU_SOURCES:
        with zipfile.ZipFile(built_fmus[source.name]) as zf:
            entries = {name: zf.read(name) for name in zf.namelist()}
        sources = fmu_writer.python_sources(source.script_path, [ROOT / p for p in source.packages])
        assert f"resources/{source.script_path.name}" in sources
        assert f"resources/{source.script}" not in sources          # e.g. plant/hsv_plant_fmu.py
        assert {n: entries[n] for n in sources} == {n: p.read_bytes() for n, p in sources.items()}
        python = {n for n in entries if n.startswith("resources/") and n.endswith(".py")}
        assert python == set(sources) | set(native.pythonfmu_files()) | {"resources/fmi2_python_bootstrap.py"}
        assert entries[f"binaries/linux64/{source.name}.so"] == binary
        assert [n for n in entries if n.startswith("binaries/")] == [f"binaries/linux64/{source.name}.so"]
        assert entries["resources/fmi2_python_bootstrap.py"] == native.BOOTSTRAP.read_bytes()
        assert entries[f"resources/{bundle.MANIFEST}"].decode() == bundle.manifest(ROOT, source.packages)
        assert entries["resources/requirements.txt"].decode() == build.runtime_requirements()
        guid = _description(built_fmus[source.name]).get("guid")
        assert entries[f"resources/{native.RECORD}"].decode() == native.record_text(
            source.script_path.stem, source.name, guid)
        assert not [n for n in entries if n.endswith((".c", ".h")) or n == "resources/slavemodule.txt"]


# ---------------------------------------------------------------- the modelDescription
@pytest.mark.parametrize("source", build.FMU_SOURCES, ids=FMU_NAMES)
def test_the_model_description_states_the_declarations_of_the_class(built_fmus, source):
    """Read with fmpy, every variable, attribute, value reference and the model
    structure of each FMU is what its class declares."""
    from fmpy import read_model_description

    slave = _instance(source)
    info = slave.variable_info
    md = read_model_description(str(built_fmus[source.name]))
    cls = type(slave)
    assert (md.modelName, md.description, md.author, md.license, md.version) == (
        source.name, cls.description, cls.author, cls.license, cls.version)
    assert md.coSimulation.modelIdentifier == source.name
    assert (md.coSimulation.needsExecutionTool, md.coSimulation.canGetAndSetFMUstate,
            md.coSimulation.canSerializeFMUstate) == (False, True, True)
    assert (md.modelExchange is not None) == bool(getattr(cls, "model_exchange", False))
    experiment = cls.default_experiment
    assert (md.defaultExperiment.startTime, md.defaultExperiment.stopTime, md.defaultExperiment.stepSize) == (
        str(experiment.start_time), str(experiment.stop_time), str(experiment.step_size))
    assert [(c.name, c.description) for c in md.logCategories] == list(slave.log_categories.items())
    assert sorted(u.name for u in md.unitDefinitions) == sorted(
        {i.unit for i in info.values() if i.type == "Real"})

    declared = list(slave.vars.items())
    assert [(v.name, v.valueReference) for v in md.modelVariables] == [(var.name, vr) for vr, var in declared]
    for v, (vr, var) in zip(md.modelVariables, declared):
        i = info[var.name]
        assert (v.type, v.causality, v.variability, v.description) == (
            i.type, i.causality, var.variability.name, i.description), var.name
        if var.initial is not None:                  # else fmpy gives FMI 2.0's default
            assert v.initial == var.initial.name, var.name
        assert v.unit == i.unit, var.name
        for bound, value in ((v.min, i.minimum), (v.max, i.maximum)):
            assert (bound is None) == (value is None) and (value is None or float(bound) == value), var.name
        if i.causality in ("input", "parameter"):    # the start is the instance's value
            value = getattr(slave, var.name)
            if i.type == "Real":      # reads back as the same double, exactly
                assert float(v.start) == value and v.start == repr(float(value)), var.name
            else:
                assert v.start == (str(value).lower() if i.type == "Boolean" else str(value)), var.name
        else:
            assert v.start is None, var.name
        assert (v.derivative.name if v.derivative is not None else None) == i.derivative, var.name

    outputs = [n for n, i in info.items() if i.causality == "output"]
    assert [u.variable.name for u in md.outputs] == outputs
    for unknown in md.outputs:
        assert [d.name for d in unknown.dependencies] == list(info[unknown.variable.name].dependencies or ()), \
            unknown.variable.name
    parameters = {n for n, i in info.items() if i.causality == "parameter"}
    initial = {u.variable.name: {d.name for d in u.dependencies} for u in md.initialUnknowns}
    derivatives = {n for n, i in info.items() if i.derivative is not None}
    assert set(initial) == set(outputs) | derivatives | {
        n for n, i in info.items() if i.causality == "calculatedParameter"}
    for name, knowns in initial.items():
        i = info[name]
        inputs = i.initial_dependencies if i.initial_dependencies is not None else i.dependencies
        assert knowns == set(inputs or ()) | parameters, name
    assert {u.variable.name: {d.name for d in u.dependencies} for u in md.derivatives} == {
        n: set(info[n].dependencies or ()) for n in derivatives}


# ---------------------------------------------------------------- the class
def test_load_class_takes_the_one_slave_class_and_leaves_no_module_behind(tmp_path):
    import sys

    script = tmp_path / "two_slaves_fmu.py"
    script.write_text("from pythonfmu import Fmi2Slave\n"
                      "class A(Fmi2Slave):\n    def do_step(self, t, dt):\n        return True\n"
                      "class B(A):\n    pass\n")
    path_before = list(sys.path)
    with pytest.raises(ValueError, match=r"two_slaves_fmu.py: expected one Fmi2Slave class, found A, B"):
        fmu_writer.load_class(script)
    assert fmu_writer.load_class(script, "B").__name__ == "B"
    assert "two_slaves_fmu" not in sys.modules and sys.path == path_before
    with pytest.raises(ValueError, match=r"no Fmi2Slave class 'C'"):
        fmu_writer.load_class(script, "C")


def test_a_plain_pythonfmu_slave_is_described_as_pythonfmu_describes_it():
    """For a slave with no declarations of ours (the binary's probe: every
    variable type), the description is pythonfmu's own ``to_xml`` but the
    GUID, date, tool and the CoSimulation element, which states what the
    project's binary does, and the text of Real starts (the same numbers:
    the probe's read back exactly in pythonfmu's 16 digits too)."""
    from tooling.model_description import FMI2_COSIMULATION, fmi2_description

    cls = fmu_writer.load_class(ROOT / "tests" / "runtime" / "native_fmus" / "probe_native_fmu.py")
    ours = ET.fromstring(fmi2_description(cls(instance_name="a"), "tool"))
    theirs = cls(instance_name="b").to_xml()

    def canon(element):
        attrib = {k: v for k, v in element.attrib.items()
                  if k not in ("guid", "generationDateAndTime", "generationTool")}
        if element.tag == "Real" and "start" in attrib:    # ours: repr; pythonfmu: 16 digits
            attrib["start"] = float(attrib["start"])
        return element.tag, sorted(attrib.items()), [canon(c) for c in element if c.tag != "CoSimulation"]
    assert canon(ours) == canon(theirs)
    assert ours.find("CoSimulation").attrib == {"modelIdentifier": "ProbeNative", **FMI2_COSIMULATION}

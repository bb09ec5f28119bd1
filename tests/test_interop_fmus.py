"""Issue 6: every FMU is one that other FMI tools accept.

Each built FMU passes fmpy's validation and the project's metadata checks,
honours FMU state get/set/serialize, imports at run time only what its
resources/requirements.txt lists (no scipy), loads in fmpy, libcosim and the
native host ecos (several runs, clean exits), and does not collide with the
others in one interpreter.  The checks themselves are shown to fail on FMUs
that are broken on purpose.
"""

from __future__ import annotations

import re
import shutil
import zipfile
from pathlib import Path

import pytest

from tooling.build import FMU_SOURCES, runtime_requirements
from interop import check

MODELS = tuple(s.name for s in FMU_SOURCES)


@pytest.fixture(scope="module")
def fmus(built_fmus):
    missing = [m for m in MODELS if m not in built_fmus]
    assert not missing, f"FMUs not built (no adapter script yet?): {missing}"
    return {m: built_fmus[m] for m in MODELS}


@pytest.mark.parametrize("model", MODELS)
def test_validation_and_metadata(fmus, model):
    assert check.metadata_problems(fmus[model]) == []


@pytest.mark.parametrize("model", MODELS)
def test_fmu_state_round_trips_are_bit_identical(fmus, model):
    assert check.state_problems(fmus[model]) == []


@pytest.mark.parametrize("model", MODELS)
def test_runtime_imports_are_declared_and_numpy_and_scipy_free(fmus, model):
    with zipfile.ZipFile(fmus[model]) as zf:
        assert zf.read("resources/requirements.txt").decode() == runtime_requirements()
    ok, modules = check.runtime_imports(fmus[model])
    assert ok
    assert "numpy" not in modules and "scipy" not in modules, modules   # issue 18 item 3
    assert check.import_problems(fmus[model]) == []


@pytest.mark.hosts
@pytest.mark.parametrize("model", MODELS)
def test_loads_in_fmpy_libcosim_and_ecos(fmus, model):
    assert check.run_fmpy(fmus[model]) == []
    assert check.run_libcosim(fmus[model]) == []
    assert check.run_ecos(fmus[model], runs=1) == []  # repeated runs: the SSP test, the plant test


def test_module_names_are_unique_and_shared_packages_identical(fmus):
    paths = list(fmus.values())
    assert check.bundle_problems(paths) == {m: [] for m in MODELS}
    modules = {check.module_name(p) for p in paths}
    assert modules == {Path(s.script).stem for s in FMU_SOURCES}


# ---------------------------------------------------------------- initialization mode
def _slave(fmu, name="init"):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    return slave, {v.name: v.valueReference for v in md.modelVariables}


def test_outputs_are_valid_in_initialization_mode(fmus):
    """libcosim reads outputs in Initialization Mode: the plant must give its
    initial state from the parameters set so far, not its start values."""
    slave, vr = _slave(fmus["HypersonicVehicle"])
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.setReal([vr["h0"]], [100000.0])
    slave.enterInitializationMode()
    assert slave.getReal([vr["h"], vr["V"], vr["q"]]) == [100000.0, 15060.0, 0.0]
    slave.setReal([vr["V0"]], [14000.0])  # a later change is seen too
    during = slave.getReal([vr["V"], vr["alpha"]])
    slave.exitInitializationMode()
    after = slave.getReal([vr["V"], vr["alpha"]])
    assert during == after and after[0] == 14000.0
    slave.terminate()
    slave.freeInstance()


def test_a_refused_provisional_initialization_is_silent_then_real(fmus):
    """Inconsistent parameters during Initialization Mode: reads keep the
    previous values without an error; exitInitializationMode then refuses them."""
    from fmpy.fmi1 import FMICallException

    slave, vr = _slave(fmus["HypersonicVehicle"], "refused")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.setReal([vr["gamma0"]], [0.01])  # trim_at_start (default) trims level flight only
    slave.enterInitializationMode()
    # status OK, no error: the previous value (the attribute's start, 0) kept.
    # (fmi2GetReal before Initialization Mode is refused: FMI 2.0.)
    assert slave.getReal([vr["V"]]) == [0.0]
    with pytest.raises(FMICallException):
        slave.exitInitializationMode()


# ---------------------------------------------------------------- the checks can fail
def _mutated(fmu: Path, dest: Path, edit=None, drop=()) -> Path:
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if info.filename in drop:
                continue
            data = zin.read(info.filename)
            if info.filename == "modelDescription.xml" and edit:
                text = data.decode()
                changed = edit(text)
                assert changed != text, "the mutation did not apply"
                data = changed.encode()
            zout.writestr(info, data)
    return dest


MUTATIONS = {
    "needsExecutionTool": (lambda t: t.replace('needsExecutionTool="false"', 'needsExecutionTool="true"'),
                           "needsExecutionTool"),
    "unit": (lambda t: re.sub(r'(name="h" [^>]*>\s*<Real)([^/]*?) unit="ft"', r"\1\2", t, count=1),
             "Real variable h has no unit"),
    "description": (lambda t: t.replace('description="airspeed"', "", 1), "variable V has no description"),
    "range": (lambda t: re.sub(r'(name="m" [^>]*>\s*<Real[^/]*?) max="[^"]*"', r"\1", t, count=1),
              "parameter m lacks min or max"),
    "DefaultExperiment": (lambda t: re.sub(r"<DefaultExperiment[^>]*/>", "", t), "DefaultExperiment"),
    "FMU state": (lambda t: t.replace('canGetAndSetFMUstate="true"', 'canGetAndSetFMUstate="false"'),
                  "canGetAndSetFMUstate"),
    "initial": (lambda t: re.sub(r'(name="V" [^>]*)initial="calculated"', r'\1initial="exact"', t),
                'has no start value'),
    "InitialUnknowns": (lambda t: re.sub(r"<InitialUnknowns>.*?</InitialUnknowns>", "", t, flags=re.S),
                        "fmpy validation: ModelStructure/InitialUnknowns"),
}


@pytest.mark.parametrize("mutation", MUTATIONS)
def test_metadata_check_finds(fmus, tmp_path, mutation):
    edit, expected = MUTATIONS[mutation]
    broken = _mutated(fmus["HypersonicVehicle"], tmp_path / "HypersonicVehicle.fmu", edit)
    problems = check.metadata_problems(broken)
    assert any(expected in p for p in problems), problems


def test_metadata_check_finds_a_missing_requirements_file(fmus, tmp_path):
    broken = _mutated(fmus["HypersonicVehicle"], tmp_path / "HypersonicVehicle.fmu",
                      drop=("resources/requirements.txt",))
    assert check.metadata_problems(broken) == [
        "no resources/requirements.txt (pythonfmu deploy needs it)"]


def test_bundle_check_finds_collisions(fmus, tmp_path):
    plant = fmus["HypersonicVehicle"]
    same_module = shutil.copy(plant, tmp_path / "Twin.fmu")
    problems = check.bundle_problems([plant, Path(same_module)])
    assert any("module name 'hsv_plant_fmu'" in p for p in problems["Twin"])

    def edit_resource(zin_name):
        return zin_name == "resources/plant/model.py"

    other = tmp_path / "Other.fmu"
    with zipfile.ZipFile(fmus["CommandGenerator"]) as zin, zipfile.ZipFile(other, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            zout.writestr(info, data + b"\n# changed\n" if edit_resource(info.filename) else data)
    problems = check.bundle_problems([plant, other])
    assert problems["Other"] == ["bundled plant/model.py differs from HypersonicVehicle's copy"]


LEAKY_SCRIPT = '''
"""An FMU that is wrong on purpose: scipy at run time, a counter not in its FMU state."""
import scipy.integrate  # noqa: F401

from fmu_common import FmuBase
from pythonfmu import DefaultExperiment


class LeakyProbe(FmuBase):
    description = "test FMU: state not saved, imports scipy"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=0.1)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.count = 0
        self.add_real("y", "output", "1", "number of steps taken", start=0.0, dependencies=())

    def initialize(self):
        self.count = 0
        self.y = 0.0

    def step(self, t, dt):
        self.count += 1  # internal_state() does not save it
        self.y = float(self.count)
'''


@pytest.fixture(scope="module")
def leaky_fmu(tmp_path_factory):
    from tooling import fmu_writer, native
    from tooling.build import ROOT

    folder = tmp_path_factory.mktemp("leaky")
    script = folder / "leaky_probe_fmu.py"
    script.write_text(LEAKY_SCRIPT)
    return fmu_writer.write_fmu(script, folder, native.compile_binary(), [ROOT / "fmu_common"])


def test_state_check_finds_state_that_is_not_saved(leaky_fmu):
    problems = check.state_problems(leaky_fmu)
    assert problems == ["a continuation from fmi2SetFMUstate differs from the original run",
                        "a continuation from a deserialized FMU state differs from the original run"]


def test_import_check_finds_scipy(leaky_fmu):
    problems = check.import_problems(leaky_fmu)
    assert any(p.startswith("imports at run time scipy") for p in problems), problems
    assert check.metadata_problems(leaky_fmu) == [
        "no resources/requirements.txt (pythonfmu deploy needs it)"]


def test_check_table_lists_problems():
    ok = check.FmuReport("Good", [], {"fmpy": [], "libcosim": [], "ecos": []})
    bad = check.FmuReport("Bad", ["no unit"], {"fmpy": [], "libcosim": ["refused"]})
    table = check.format_table([ok, bad])
    lines = table.splitlines()
    assert lines[0].split() == ["FMU", "problems", "fmpy", "libcosim", "ecos", check.OMSIMULATOR]
    assert lines[2].split() == ["Good", "0", "yes", "yes", "yes", "-"]
    assert lines[3].split() == ["Bad", "1", "yes", "NO", "-", "-"]
    assert "  Bad: no unit" in lines and "  Bad [libcosim]: refused" in lines
    assert ok.ok and not bad.ok

"""The FMI 3.0 co-simulation versions of the four FMUs (issue 19 items 1-2).

``python build.py build`` writes ``fmus/fmi3/<Name>.fmu`` beside each FMI 2.0
FMU: the same Python class and runtime, an FMI 3.0 modelDescription written
from the FMI 2.0 one (``tooling.model_description.fmi3_description``), the
binary ``fmu_common/native/fmi3_*.c`` over the FMI 2.0 core.  Checked
here: fmpy's validation, each FMU alone in ``fmpy.simulate_fmu`` against its
FMI 2.0 version, the master's runs against the FMI 2.0 runs (bytewise), the
C host ``tests/c_host/host3.c`` with an empty environment, the refusals.
"""

from __future__ import annotations

import ctypes
import subprocess
import zipfile
from pathlib import Path

import pytest

from tooling import native
from tooling.build import FMI3_DIR

MODELS = ("HypersonicVehicle", "CommandGenerator", "OuterLoop", "InnerLoop")
HOST3 = Path(__file__).parent / "c_host" / "host3.c"


@pytest.fixture(scope="module")
def fmi3_fmus(built_fmus):
    paths = {m: FMI3_DIR / f"{m}.fmu" for m in MODELS}
    assert all(p.exists() for p in paths.values()), paths
    return paths


# ---------------------------------------------------------------- the binary
def test_fmi3_binary_links_no_python_symbol_exports_only_fmi3_and_loads_on_glibc_2_17():
    so = native.compile_binary(fmi_version=3)
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(so)], capture_output=True,
                               text=True, check=True).stdout
    assert not [l for l in undefined.splitlines() if "Py" in l], undefined
    exported = [line.split()[-1] for line in subprocess.run(
        ["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True).stdout.splitlines()]
    # every function of FMI 3.0 (fmi3Functions.h), nothing else
    header = (native.fmi2_include() / "fmi3Functions.h").read_text()
    import re
    declared = set(re.findall(r"#define (fmi3\w+)\s+fmi3FullName", header))
    assert set(exported) == declared and len(declared) > 60, set(exported) ^ declared
    assert native.glibc_floor(so) <= native.GLIBC_FLOOR


def test_every_fmi3_fmu_carries_the_fmi3_binary_for_x86_64_linux_only(fmi3_fmus):
    so = native.compile_binary(fmi_version=3).read_bytes()
    for model, path in fmi3_fmus.items():
        with zipfile.ZipFile(path) as zf:
            binaries = [n for n in zf.namelist() if n.startswith("binaries/")]
            assert binaries == [f"binaries/x86_64-linux/{model}.so"], binaries
            assert zf.read(binaries[0]) == so
            assert f"resources/{native.RECORD}" in zf.namelist()


# ---------------------------------------------------------------- the modelDescription
@pytest.mark.parametrize("model", MODELS)
def test_fmi3_fmu_validates_with_no_problem(fmi3_fmus, model):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmi3_fmus[model])) == []


@pytest.mark.parametrize("model", MODELS)
def test_fmi3_description_states_the_fmi2_variables(built_fmus, fmi3_fmus, model):
    """One definition: the same variables, units, ranges, starts, dependencies, experiment."""
    from fmpy import read_model_description

    md2 = read_model_description(str(built_fmus[model]))
    md3 = read_model_description(str(fmi3_fmus[model]))
    assert md3.fmiVersion == "3.0" and md3.guid == md2.guid
    # Model Exchange where FMI 2.0 has it (the vehicle: tests/test_fmi3_model_exchange.py)
    assert (md3.modelExchange is None) == (md2.modelExchange is None)
    assert md3.coSimulation.modelIdentifier == model
    assert md3.coSimulation.canGetAndSetFMUstate and md3.coSimulation.canSerializeFMUstate
    types = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String"}

    def row(v, fmi3):
        return (v.name, v.valueReference, types[v.type] if fmi3 else v.type, v.causality, v.variability,
                v.initial, None if v.start is None else str(v.start), v.unit, v.min, v.max, v.description)
    variables3 = [v for v in md3.modelVariables if v.causality != "independent"]
    assert [row(v, True) for v in variables3] == [row(v, False) for v in md2.modelVariables]
    time = [v for v in md3.modelVariables if v.causality == "independent"]
    assert [(v.name, v.type, v.unit) for v in time] == [("time", "Float64", "s")]

    def deps(unknowns):
        return {u.variable.name: None if u.dependencies is None else sorted(d.name for d in u.dependencies)
                for u in unknowns}
    assert deps(md3.outputs) == deps(md2.outputs)
    initial2 = {k: v for k, v in deps(md2.initialUnknowns).items()
                if md2.modelVariables[[x.name for x in md2.modelVariables].index(k)].causality
                in ("output", "calculatedParameter") or md2.modelExchange is not None}
    assert deps(md3.initialUnknowns) == initial2
    experiment = ("startTime", "stopTime", "tolerance", "stepSize")
    assert ([getattr(md3.defaultExperiment, k) for k in experiment]
            == [getattr(md2.defaultExperiment, k) for k in experiment])
    units3 = {u.name: u for u in md3.unitDefinitions}
    assert sorted(units3) == sorted(u.name for u in md2.unitDefinitions)
    if "rad" in units3:
        assert [d.name for d in units3["rad"].displayUnits] == ["deg"]


# ---------------------------------------------------------------- fmpy, each FMU alone
@pytest.mark.parametrize("model", MODELS)
def test_simulate_fmu_runs_each_fmi3_fmu_alone_as_its_fmi2_version(built_fmus, fmi3_fmus, model):
    from fmpy import simulate_fmu

    r2 = simulate_fmu(str(built_fmus[model]), fmi_type="CoSimulation")
    r3 = simulate_fmu(str(fmi3_fmus[model]), fmi_type="CoSimulation")
    assert r3.dtype.names == r2.dtype.names and len(r3) == len(r2) > 100
    assert r3.tobytes() == r2.tobytes()


# ---------------------------------------------------------------- the master
@pytest.mark.parametrize("scenario,algorithm", [("paper_square_wave", "gauss-seidel"),
                                                ("paper_square_wave", "jacobi"),
                                                ("stuck_elevator", None),
                                                ("density_step", "jacobi")])
def test_master_runs_the_fmi3_fmus_bit_identical_to_fmi2(built_fmus, fmi3_fmus, scenario, algorithm):
    from study.runner import FMU_DIR, prepare, run
    from study.scenario import load_scenario

    from cosim.instance import model_info

    s = load_scenario(scenario)
    setup3 = prepare(s, FMI3_DIR)
    assert {model_info(c.path).fmi_version for c in setup3.components} == {"3.0"}
    r2 = run(prepare(s, FMU_DIR), algorithm=algorithm)
    r3 = run(setup3, algorithm=algorithm)
    assert r2.complete and r3.complete, (r2.error, r3.error)
    assert r3.data.dtype.names == r2.data.dtype.names and r3.steps == r2.steps
    assert r3.events == r2.events
    assert r3.data.shape == r2.data.shape and r3.data.tobytes() == r2.data.tobytes()
    if scenario != "paper_square_wave":
        assert s.events


def test_build_run_fmi3_writes_its_own_results_folder(built_fmus, fmi3_fmus, tmp_path):
    import sys

    done = subprocess.run([sys.executable, "build.py", "run", "--fmi", "3", "paper_square_wave",
                           "--no-build", "--no-figures", "--quiet", "--results", str(tmp_path)],
                          cwd=Path(__file__).resolve().parent.parent, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert (tmp_path / "paper_square_wave-fmi3" / "results.csv").exists()


# ---------------------------------------------------------------- refusals, state, the C host
class Slave3:
    """An FMI 3.0 FMU on fmpy's FMU3Slave, its log kept."""

    def __init__(self, path: Path, tmp_path: Path, name="inst"):
        from fmpy import extract, read_model_description
        from fmpy.fmi3 import FMU3Slave

        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages = []
        self.slave = FMU3Slave(guid=self.md.guid, unzipDirectory=extract(str(path), str(tmp_path / name)),
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.slave.instantiate(loggingOn=False, logMessage=self._log)

    def _log(self, env, status, category, message):
        self.messages.append((status, category.decode(), message.decode()))

    def call(self, name, *args):
        return self.slave._functions[name](self.slave.component, *args)

    def errors(self):
        return [m for s, c, m in self.messages if s >= 3]


def test_a_refusal_is_fmi3error_with_its_message_naming_the_fmi3_function(fmi3_fmus, tmp_path):
    from fmpy.fmi3 import fmi3Boolean, fmi3Float64

    p = Slave3(fmi3_fmus["HypersonicVehicle"], tmp_path, "plant")
    flags = [ctypes.byref(fmi3Boolean()) for _ in range(3)] + [ctypes.byref(fmi3Float64())]
    assert p.call("fmi3DoStep", 0.0, 0.01, True, *flags) == 3
    assert p.errors() == ["HypersonicVehicle 'plant': fmi3DoStep is not allowed in state 'instantiated' "
                          "(initialization has not ended)"]
    p.messages.clear()
    vr = (ctypes.c_uint32 * 1)(p.vr["V"])
    assert p.call("fmi3GetFloat64", vr, 1, (fmi3Float64 * 2)(), 2) == 3     # nValues != count
    assert p.errors() == ["fmi3GetFloat64: nValues 2 differs from nValueReferences 1 (no variable of "
                          "this FMU is an array)"]
    p.messages.clear()
    assert p.call("fmi3EnterEventMode") == 3
    assert len(p.errors()) == 1 and p.errors()[0].startswith("fmi3EnterEventMode: not supported")
    p.slave.freeInstance()


def test_instantiation_with_event_mode_is_refused_with_a_message(fmi3_fmus, tmp_path):
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(fmi3_fmus["OuterLoop"]))
    slave = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(fmi3_fmus["OuterLoop"]), str(tmp_path / "o")),
                      modelIdentifier="OuterLoop", instanceName="outer")
    messages = []
    with pytest.raises(Exception):
        slave.instantiate(eventModeUsed=True, logMessage=lambda e, s, c, m: messages.append((s, m.decode())))
    assert messages == [(3, 'fmi3InstantiateCoSimulation: eventModeUsed refused (hasEventMode="false")')]


def test_fmu_state_get_set_serialize_and_reset_through_fmpy(fmi3_fmus, tmp_path):
    """And the independent variable "time": read-only, kept with a state."""
    p = Slave3(fmi3_fmus["HypersonicVehicle"], tmp_path)
    s = p.slave
    time = p.vr["time"]
    s.enterInitializationMode(startTime=1.0)
    s.exitInitializationMode()
    assert s.getFloat64([time]) == [1.0]
    outputs = [p.vr[n] for n in ("V", "h", "alpha")]
    for k in range(5):
        s.doStep(1.0 + k * 0.01, 0.01)
    state = s.getFMUState()
    at_state = s.getFloat64([time, *outputs])
    blob = s.serializeFMUState(state)
    [s.doStep(1.05 + k * 0.01, 0.01) for k in range(3)]
    first = s.getFloat64(outputs)
    assert s.getFloat64([outputs[0], time])[1] == 1.05 + 2 * 0.01 + 0.01
    s.setFMUState(state)
    assert s.getFloat64([time, *outputs]) == at_state
    [s.doStep(1.05 + k * 0.01, 0.01) for k in range(3)]
    assert s.getFloat64(outputs) == first
    restored = s.deserializeFMUState(blob)
    s.setFMUState(restored)
    assert s.getFloat64([time, *outputs]) == at_state
    [s.doStep(1.05 + k * 0.01, 0.01) for k in range(3)]
    assert s.getFloat64(outputs) == first
    from fmpy.fmi3 import fmi3Float64
    assert p.call("fmi3SetFloat64", (ctypes.c_uint32 * 1)(time), 1, (fmi3Float64 * 1)(0.0), 1) == 3
    assert p.errors()[-1].startswith("fmi3SetFloat64: 'time' is the independent variable")
    p.messages.clear()
    s.freeFMUState(state)
    s.freeFMUState(restored)
    s.reset()
    s.enterInitializationMode(startTime=0.0)
    s.exitInitializationMode()
    assert s.getBoolean([p.vr[v.name] for v in p.md.modelVariables if v.type == "Boolean"][:1]) in ([True], [False])
    s.terminate()
    s.freeInstance()
    assert p.errors() == []


@pytest.fixture(scope="module")
def host3(tmp_path_factory):
    exe = tmp_path_factory.mktemp("host3") / "host3"
    subprocess.run([native.compiler(), "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{native.fmi2_include()}", str(HOST3), "-o", str(exe), "-ldl"],
                   check=True, capture_output=True, text=True)
    return exe


HOST_RUNS = {"HypersonicVehicle": (0.01, ("V", "h", "alpha")),
             "CommandGenerator": (0.02, ("h_d", "V_d")),
             "OuterLoop": (0.02, ("beta_c", "gamma_d")),
             "InnerLoop": (0.01, ("delta_e",))}


@pytest.mark.parametrize("model", MODELS)
def test_c_host_runs_each_fmi3_fmu_with_a_clean_exit_and_no_environment(host3, fmi3_fmus, model, tmp_path):
    from fmpy import read_model_description

    with zipfile.ZipFile(fmi3_fmus[model]) as zf:
        zf.extractall(tmp_path)
    md = read_model_description(str(fmi3_fmus[model]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    step, outputs = HOST_RUNS[model]
    done = subprocess.run([str(host3), str(tmp_path), model, md.guid, "10", repr(step),
                           ",".join(str(vr[o]) for o in outputs)], env={}, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.startswith("result ") and len(done.stdout.split()) == 1 + len(outputs)
    # the one logged error is the refused fmi3EnterEventMode
    assert [l for l in done.stderr.splitlines() if l.startswith("[3]")] == [
        l for l in done.stderr.splitlines() if "fmi3EnterEventMode: not supported" in l]


def test_ssp_of_the_fmi3_fmus_is_the_fmi2_system_with_the_fmi3_fmus_inside(built_fmus, fmi3_fmus, tmp_path):
    import re

    from study.runner import FMU_DIR
    from interop.ssp import write_scenario_ssp
    from tooling.cli import main

    assert main(["ssp", "paper_square_wave", "--fmi", "3", "--no-build", "-o", str(tmp_path / "3.ssp")]) == 0
    write_scenario_ssp(tmp_path / "2.ssp", FMU_DIR, "paper_square_wave")

    def ssd(path):
        with zipfile.ZipFile(path) as zf:
            text = zf.read("SystemStructure.ssd").decode()
        return re.sub(r'generationDateAndTime="[^"]*"', "", text)
    assert ssd(tmp_path / "3.ssp") == ssd(tmp_path / "2.ssp")
    with zipfile.ZipFile(tmp_path / "3.ssp") as zf:
        inside = {n: zf.read(n) for n in zf.namelist() if n.endswith(".fmu")}
    assert inside == {f"resources/{m}.fmu": fmi3_fmus[m].read_bytes() for m in MODELS}


def test_build_writes_each_fmi3_version_once_and_again_when_it_is_missing(fmi3_fmus):
    from tooling.build import build_all

    lines = []
    build_all(log=lines.append)
    assert [l for l in lines if "FMI 3.0" in l] == []
    fmi3_fmus["OuterLoop"].unlink()
    lines = []
    build_all(log=lines.append)
    assert [l for l in lines if "FMI 3.0" in l] == ["OuterLoop: FMI 3.0 version fmus/fmi3/OuterLoop.fmu"]
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fmi3_fmus["OuterLoop"])) == []


def test_list_says_where_the_fmus_of_each_fmi_version_are(capsys):
    from tooling.cli import main

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "fmus/fmi3/<Name>.fmu FMI 3.0 co-simulation" in out and "fmus/<Name>.fmu FMI 2.0" in out


def test_a_wrong_instantiation_token_is_refused_in_one_line_naming_fmi3(fmi3_fmus, tmp_path):
    from fmpy import extract
    from fmpy.fmi3 import FMU3Slave

    slave = FMU3Slave(guid="not-the-token", unzipDirectory=extract(str(fmi3_fmus["InnerLoop"]), str(tmp_path / "i")),
                      modelIdentifier="InnerLoop", instanceName="inner")
    messages = []
    with pytest.raises(Exception):
        slave.instantiate(logMessage=lambda e, s, c, m: messages.append((s, m.decode())))
    assert len(messages) == 1 and messages[0][0] == 3
    assert messages[0][1].startswith("fmi3InstantiateCoSimulation: GUID not-the-token is not this FMU's")


def test_c_host_runs_the_fmi3_fmus_with_every_other_cpython_bit_identically(host3, fmi3_fmus, tmp_path):
    """The FMI 3.0 binary starts any CPython 3.9+ as the FMI 2.0 one does
    (HSV_FMU_PYTHON: each other CPython on this machine)."""
    import portable_host as ph
    from fmpy import read_model_description

    others = sorted(ph.other_pythons().items())
    if not others:
        pytest.skip("no other CPython 3.9+ on this machine")
    for model in MODELS:
        folder = tmp_path / model
        with zipfile.ZipFile(fmi3_fmus[model]) as zf:
            zf.extractall(folder)
        md = read_model_description(str(fmi3_fmus[model]))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        step, outputs = HOST_RUNS[model]
        args = [str(host3), str(folder), model, md.guid, "10", repr(step), ",".join(str(vr[o]) for o in outputs)]
        runs = {"loader": subprocess.run(args, env={}, capture_output=True, text=True, timeout=120)}
        for minor, exe in others:
            runs[minor] = subprocess.run(args, env={"HSV_FMU_PYTHON": str(exe)}, capture_output=True,
                                         text=True, timeout=120)
        assert [r.returncode for r in runs.values()] == [0] * len(runs), {
            k: r.stderr[-500:] for k, r in runs.items() if r.returncode}
        assert len({r.stdout for r in runs.values()}) == 1, {k: r.stdout for k, r in runs.items()}


def test_no_path_or_user_of_the_build_machine_in_any_file_of_the_fmi3_fmus(fmi3_fmus):
    import getpass
    import os
    import sys

    import portable_host as ph

    root = Path(__file__).resolve().parent.parent
    needles = {str(root), sys.prefix, sys.base_prefix, str(Path(sys.base_prefix).resolve()),
               str(ph.PYENV_VERSIONS), os.environ.get("VIRTUAL_ENV", ""), str(Path.home()) + "/",
               f"/home/{getpass.getuser()}/"}
    needles = sorted(n.encode() for n in needles if len(n) > 2 and n not in ("/", "/usr", "/usr/local"))
    found = []
    for path in fmi3_fmus.values():
        with zipfile.ZipFile(path) as zf:
            for name in zf.namelist():
                data = zf.read(name)
                found += [f"{path.name}!{name}: {n.decode()}" for n in needles if n in data]
    assert not found, found[:10]

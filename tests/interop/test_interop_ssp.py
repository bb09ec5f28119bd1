"""Issue 6: the closed loop as SSP 1.0, read by fmpy.ssp, run by libcosim and ecos.

The SSP is generated from study/system.py and carries the paper scenario's
parameter values; every comparison runs those values on both sides.  At
equal steps libcosim and our master's Jacobi mode are the same algorithm
(agreement to round-off).  At the default steps libcosim hands a slow FMU's
outputs on one slow step after the sample, our Jacobi mode one base step
after it (probe FMUs below); given libcosim's convention
(interop.check.libcosim_hand_over) our master agrees with libcosim to
round-off again.  ecos hands values on as our Jacobi mode does.  The
hand-overs step by step: tests/interop/test_interop_jacobi.py.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

from study import system
from study.system import Component, Connection
from interop import check, hosts, libcosim, ssp
from helpers import ROOT, build_py

HORIZON = 2.0


@pytest.fixture(scope="module")
def system_ssp(built_fmus):
    path = ssp.ssp_path(ROOT / "fmus")
    assert path.exists(), "python build.py build did not write the SSP"
    return path


@pytest.fixture(scope="module")
def paper_parameters(built_fmus):
    return ssp.scenario_settings("paper_square_wave", ROOT / "fmus")[0]


def _ssd(path: Path) -> ET.Element:
    with zipfile.ZipFile(path) as zf:
        return ET.fromstring(zf.read("SystemStructure.ssd"))


def _q(tag: str) -> str:
    prefix, local = tag.split(":")
    return f"{{{ssp.NS[prefix]}}}{local}"


def test_ssp_holds_the_system_and_its_fmus(system_ssp):
    with zipfile.ZipFile(system_ssp) as zf:
        names = set(zf.namelist())
        for c in system.COMPONENTS:
            assert zf.read(f"resources/{c.model}.fmu") == (ROOT / "fmus" / f"{c.model}.fmu").read_bytes()
    assert names == {"SystemStructure.ssd", *(f"resources/{c.model}.fmu" for c in system.COMPONENTS)}
    assert check.read_back_problems(system_ssp) == []  # fmpy.ssp, SSP 1.0 schema validation on


def test_ssd_connectors_units_parameters_and_step_annotations(system_ssp, paper_parameters):
    from fmpy import read_model_description

    root = _ssd(system_ssp)
    assert root.get("version") == "1.0"
    base = min(c.step_size for c in system.COMPONENTS)
    algo = root.find(f"{_q('ssd:DefaultExperiment')}/{_q('ssd:Annotations')}/{_q('ssc:Annotation')}")
    assert algo.get("type") == "com.opensimulationplatform"
    assert float(algo.find(f"{_q('osp:Algorithm')}/{_q('osp:FixedStepAlgorithm')}").get("baseStepSize")) == base
    oms = root.find(f".//{_q('oms:FixedStepMaster')}")
    assert float(oms.get("stepSize")) == base
    elements = {e.get("name"): e for e in root.iter(_q("ssd:Component"))}
    assert list(elements) == [c.name for c in system.COMPONENTS]
    for c in system.COMPONENTS:
        e = elements[c.name]
        md = read_model_description(str(ROOT / "fmus" / f"{c.model}.fmu"))
        variables = {v.name: v for v in md.modelVariables}
        hint = e.find(f"{_q('ssd:Annotations')}/{_q('ssc:Annotation')}/{_q('osp:StepSizeHint')}")
        assert float(hint.get("value")) == c.step_size
        connectors = {(k.get("name"), k.get("kind")): k for k in e.iter(_q("ssd:Connector"))}
        expected = ({(k.target_variable, "input") for k in system.CONNECTIONS if k.target == c.name}
                    | {(k.source_variable, "output") for k in system.CONNECTIONS if k.source == c.name})
        assert set(connectors) == expected  # only connected connectors are declared
        for (name, _), k in connectors.items():
            assert k.find(_q("ssc:Real")).get("unit") == variables[name].unit
        values = {p.get("name"): p[0] for p in e.iter(_q("ssv:Parameter"))}
        parameters = [v for v in md.modelVariables if v.causality == "parameter"]
        assert set(values) == {v.name for v in parameters}
        scenario = paper_parameters[c.name]   # the paper scenario's values, else the start value
        for v in parameters:
            expected = scenario.get(v.name, v.start)
            if v.type == "Real":
                assert float(values[v.name].get("value")) == float(expected)
            else:
                assert values[v.name].get("value").lower() == str(expected).lower()


def test_system_description_problems_are_found(system_ssp):
    mds = ssp._model_descriptions(system.COMPONENTS, ROOT / "fmus")
    bad = (Connection("plant", "h", "outer", "V"),          # ft into ft/s
           Connection("plant", "V", "outer", "V"),          # V fed twice
           Connection("plant", "elevator_limited", "inner", "q"),  # Boolean into Real
           Connection("plant", "delta_e", "inner", "alpha"),       # an input as a source
           Connection("plant", "nothing", "inner", "h"))
    problems = ssp.system_problems(system.COMPONENTS, bad, mds)
    assert any("[ft] -> outer.V [ft/s]: units differ" in p for p in problems)
    assert any("input outer.V is fed twice" in p for p in problems)
    assert any("types differ" in p for p in problems)
    assert any("plant.delta_e is input, expected output" in p for p in problems)
    assert any("plant has no variable 'nothing'" in p for p in problems)
    assert ssp.system_problems(system.COMPONENTS, system.CONNECTIONS, mds) == []
    with pytest.raises(ValueError, match="units differ"):
        ssp.build_ssd(system.COMPONENTS, bad[:1], mds, ssp.step_plan(system.COMPONENTS))
    with pytest.raises(ValueError, match="no parameter 'wingspan'"):
        ssp.build_ssd(system.COMPONENTS, (), mds, ssp.step_plan(system.COMPONENTS),
                      parameters={"plant": {"wingspan": 60.0}})
    with pytest.raises(ValueError, match=r"plant.m = -1.0 is outside \[1"):
        ssp.build_ssd(system.COMPONENTS, (), mds, ssp.step_plan(system.COMPONENTS),
                      parameters={"plant": {"m": -1.0}})


def test_step_plan_refuses_steps_that_are_not_multiples_of_the_base():
    plan = ssp.step_plan(system.COMPONENTS)
    base = min(c.step_size for c in system.COMPONENTS)
    assert plan.base_step == base
    assert plan.multiples == {c.name: round(c.step_size / base) for c in system.COMPONENTS}
    with pytest.raises(ValueError, match=f"'outer': step size {1.5 * base!r} s is not an integer multiple"):
        ssp.step_plan(system.COMPONENTS, {"outer": 1.5 * base})
    with pytest.raises(ValueError, match="'inner': step size -0.01 s must be positive"):
        ssp.step_plan(system.COMPONENTS, {"inner": -0.01})


@pytest.mark.hosts
def test_parameter_values_in_the_ssp_reach_libcosim_and_ecos(built_fmus, tmp_path):
    plant = (system.component("plant"),)
    path = ssp.write_ssp(tmp_path / "plant.ssp", ROOT / "fmus", plant, (),
                         parameters={"plant": {"h0": 100000.0}}, stop_time=0.1)
    result = libcosim.run_ssp(path, 0.1, [("plant", "h")], 0.01)
    assert abs(result["plant.h"][0] - 100000.0) < 1e-3
    run = hosts.run_ecos(path, 0.1, 0.01, tmp_path / "ecos", extra_args=("--parameterSet", "default"))
    assert run.returncode == 0
    assert run.read_csv()["plant::h"][0] == 100000.0


@pytest.mark.hosts
def test_an_fmu_error_in_libcosim_is_reported_with_the_fmus_message(built_fmus):
    """libcosim aborts its process on an FMU's fatal status: runs are isolated."""
    with pytest.raises(libcosim.LibcosimError, match="SIGABRT.*parameter m = -1.0 is below its minimum"):
        libcosim.run_fmu(built_fmus["HypersonicVehicle"], 0.01, 0.1, ["h"],
                         real_parameters={"m": -1.0})


@pytest.mark.hosts
def test_libcosim_equals_master_jacobi_at_equal_steps(system_ssp):
    base = ssp.step_plan(system.COMPONENTS).base_step
    equal = {c.name: base for c in system.COMPONENTS}
    diffs = check.libcosim_vs_master(system_ssp, HORIZON, equal)
    for name, bound in check.EQUAL_STEP_TOLERANCE.items():
        assert diffs[name] <= bound, (name, diffs[name])


@pytest.mark.hosts
def test_libcosim_at_own_steps_equals_master_jacobi_given_libcosims_hand_over(system_ssp):
    """The paper scenario's values, each FMU at its own step: our Jacobi mode
    with a delay of H - h on the outer loop's outputs is libcosim to
    round-off; without it the altitude differs by feet within 2 s."""
    base, steps = ssp.read_step_sizes(system_ssp)
    lc = libcosim.run_ssp(system_ssp, HORIZON, [tuple(n.split(".")) for n in check.COMPARED], base)
    values = {n: lc[n] for n in check.COMPARED}
    parameters = ssp.read_parameters(system_ssp)
    matched = check.max_differences(lc.time, values, check.master_run(
        HORIZON, steps, parameters=parameters, events=check.libcosim_hand_over(steps, HORIZON)))
    for name, bound in check.EQUAL_STEP_TOLERANCE.items():
        assert matched[name] <= bound, (name, matched[name])
    plain = check.max_differences(lc.time, values,
                                   check.master_run(HORIZON, steps, parameters=parameters))
    assert plain["plant.h"] > 1.0, plain     # measured 4.7 ft: the convention, not round-off


@pytest.mark.hosts
def test_the_comparison_detects_a_miswired_ssp(system_ssp, tmp_path):
    """The throttle wired to the arcsin argument of eq. (8) (about 0) instead of the
    throttle command: the plant decelerates, far outside the bounds.  (An
    unconnected throttle now holds its start value, the trim throttle.)"""
    wrong = tuple(dataclasses.replace(c, source_variable="arcsin_argument")
                  if c.target_variable == "beta_c" else c for c in system.CONNECTIONS)
    parameters = ssp.read_parameters(system_ssp)
    path = ssp.write_ssp(tmp_path / system_ssp.name, ROOT / "fmus", connections=wrong,
                         parameters=parameters, stop_time=HORIZON)
    base, steps = ssp.read_step_sizes(path)
    lc = libcosim.run_ssp(path, HORIZON, [("plant", "V")], base)
    reference = check.master_run(HORIZON, steps, parameters=parameters,
                                 events=check.libcosim_hand_over(steps, HORIZON))
    diffs = check.max_differences(lc.time, {"plant.V": lc["plant.V"]}, reference)
    assert diffs["plant.V"] > 1e6 * check.EQUAL_STEP_TOLERANCE["plant.V"]


@pytest.mark.hosts
def test_ecos_runs_the_ssp_repeatedly_and_equals_master_jacobi(system_ssp):
    base = ssp.step_plan(system.COMPONENTS).base_step
    assert check.run_ecos(system_ssp, runs=3, steps=int(round(HORIZON / base)), step=base,
                          extra_args=("--parameterSet", "default")) == []
    problems, diffs = check.ecos_vs_master(system_ssp, HORIZON)
    assert problems == []
    assert max(diffs.values()) <= check.ECOS_TOLERANCE, diffs


# ------------------------------------------------------------ hand-off timing, measured
CLOCK = '''
from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class ProbeClock(Fmi2Slave):
    """A sampled-data source: its step from t publishes t."""
    description = "test FMU: the time of its last step"
    default_experiment = DefaultExperiment(0.0, 1.0, 0.05)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = -1.0
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact, description="time of the last step"))

    def do_step(self, t, dt):
        self.y = t
        return True
'''
ECHO = '''
from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class ProbeEcho(Fmi2Slave):
    """Publishes the input it held during its last step."""
    description = "test FMU: echo of its input"
    default_experiment = DefaultExperiment(0.0, 1.0, 0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = self.y = -1.0
        self.register_variable(Real("u", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                    description="input"))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact, description="input held in the last step"))

    def do_step(self, t, dt):
        self.y = self.u
        return True
'''


@pytest.fixture(scope="module")
def probes(tmp_path_factory):
    from tooling import fmu_writer, native

    folder = tmp_path_factory.mktemp("probes")
    for name, text in (("probe_clock_fmu", CLOCK), ("probe_echo_fmu", ECHO)):
        (folder / f"{name}.py").write_text(text)
        fmu_writer.write_fmu(folder / f"{name}.py", folder, native.compile_binary())
    comps = (Component("clock", "ProbeClock", 0.05, "slow source"),
             Component("echo", "ProbeEcho", 0.01, "fast consumer"))
    cons = (Connection("clock", "y", "echo", "u"),)
    return folder, ssp.write_ssp(folder / "probe.ssp", folder, comps, cons, stop_time=0.3)


def _first_seen(times, echoed, sample):
    """The end time of the first echo step that held the clock's sample."""
    return next(round(t, 6) for t, y in zip(times, echoed) if math.isclose(y, sample))


@pytest.mark.hosts
def test_slow_outputs_reach_a_fast_fmu_one_slow_step_late_in_libcosim(probes):
    """The clock samples at 0.05 s.  Our Jacobi mode and ecos give the echo
    that sample from its step at 0.06 s (one base step later); libcosim from
    its step at 0.10 s (one clock step later).  A delay of H - h on the
    connection (interop.check.libcosim_hand_over) gives our Jacobi mode
    libcosim's timing."""
    from cosim.master import ComponentSetup, simulate

    folder, path = probes
    lc = libcosim.run_ssp(path, 0.3, [("echo", "y")], 0.01)
    assert _first_seen(lc.time, lc["echo.y"], 0.05) == 0.11   # echo's step [0.10, 0.11)
    assert _first_seen(lc.time, lc["echo.y"], 0.10) == 0.16
    comps = [ComponentSetup("clock", folder / "ProbeClock.fmu", 0.05),
             ComponentSetup("echo", folder / "ProbeEcho.fmu", 0.01)]
    seen = {}
    for algorithm in ("jacobi", "gauss-seidel"):
        data = simulate(comps, [Connection("clock", "y", "echo", "u")], ["clock", "echo"], 0.0, 0.3, 0.01,
                        ["echo.y"], algorithm=algorithm).data
        seen[algorithm] = _first_seen(data["time"], data["echo.y"], 0.05)
    assert seen == {"jacobi": 0.07, "gauss-seidel": 0.06}     # steps [0.06, 0.07) and [0.05, 0.06)
    steps = {"clock": 0.05, "echo": 0.01}
    hand_over = check.libcosim_hand_over(steps, 0.3, connections=(cons := [
        Connection("clock", "y", "echo", "u")]))
    assert [(e.value, e.delay_steps) for e in hand_over] == [(0.04, 4)]   # H - h
    data = simulate(comps, cons, ["clock", "echo"], 0.0, 0.3, 0.01, ["echo.y"],
                    algorithm="jacobi", events=hand_over).data
    assert [_first_seen(data["time"], data["echo.y"], t) for t in (0.05, 0.10)] == [0.11, 0.16]
    run = hosts.run_ecos(path, 0.3, 0.01, folder / "ecos")
    columns = run.read_csv()
    assert _first_seen(columns["time"], columns["echo::y"], 0.05) == 0.07


@pytest.mark.hosts
def test_build_py_check_prints_the_table_and_passes(built_fmus):
    proc = build_py("check", "--ecos-runs", "1", "--horizon", "0.5")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].split() == ["FMU", "problems", "fmpy", "libcosim", "ecos", "OMSimulator"]
    rows = {line.split()[0]: line.split()[1:] for line in lines[2:] if line.strip() and " " in line}
    oms = "yes" if shutil.which("OMSimulator") else "-"
    for name in [c.model for c in system.COMPONENTS]:
        assert rows[name] == ["0", "yes", "yes", "yes", "-"], proc.stdout
    assert rows[ssp.ssp_path(ROOT / "fmus").name] == ["0", "yes", "yes", "yes", oms], proc.stdout
    if oms == "-":
        assert "OMSimulator is not on the PATH: the SSP written for it" in proc.stdout
    assert "check: all passed" in proc.stdout


@pytest.mark.hosts
def test_the_system_ssp_runs_the_paper_scenario_not_the_fmu_defaults(system_ssp, paper_parameters):
    """fmpy.ssp reads the paper's command (square wave starting high) and libcosim flies it."""
    from fmpy.ssp.ssd import read_ssd

    command = paper_parameters["command"]
    assert command["h_start_high"] is True and command["h_amplitude"] == 2000.0
    ssd = read_ssd(str(system_ssp))
    comp = next(c for c in ssd.system.elements if c.name == "command")
    read = {p.name: p.value for b in comp.parameterBindings for pset in b.parameterValues
            for p in pset.parameters}
    assert str(read["h_start_high"]).lower() == "true"
    assert float(read["h_amplitude"]) == 2000.0 and float(read["h_base"]) == 110000.0
    run = libcosim.run_ssp(system_ssp, 0.1, [("command", "h_c")],
                           ssp.step_plan(system.COMPONENTS).base_step)
    assert run["command.h_c"][0] == 112000.0   # the high level first: the paper's Fig. 1


def test_build_py_writes_an_ssp_for_any_scenario(built_fmus, tmp_path):
    out = tmp_path / "velocity_step.ssp"
    done = build_py("ssp", "velocity_step", "-o", str(out))
    assert done.returncode == 0, done.stderr
    parameters, steps, start, stop = ssp.scenario_settings("velocity_step", ROOT / "fmus")
    root = _ssd(out)
    command = next(e for e in root.iter(_q("ssd:Component")) if e.get("name") == "command")
    values = {p.get("name"): p[0].get("value") for p in command.iter(_q("ssv:Parameter"))}
    for name, value in parameters["command"].items():
        assert values[name].lower() == str(value).lower() or float(values[name]) == value
    experiment = root.find(_q("ssd:DefaultExperiment"))
    assert float(experiment.get("stopTime")) == stop
    assert ssp.read_step_sizes(out)[1] == steps
    assert check.read_back_problems(out) == []


# ---------------------------------------------------------------------------
# Issue 23 items 18, 19: the system's name; an SSP for OMSimulator beside the one for libcosim


def test_the_system_is_named_after_the_scenario(system_ssp, built_fmus, tmp_path):
    # the build's SSP carries the paper scenario; build_ssd's parameter loop used to
    # rename it after the last parameter it checked ("V_step", "tau_V")
    root = _ssd(system_ssp)
    assert root.get("name") == "paper_square_wave"
    assert root.find(_q("ssd:System")).get("name") == "paper_square_wave"
    out = ssp.write_scenario_ssp(tmp_path / "v.ssp", ROOT / "fmus", "velocity_step")
    assert ssp.read_system_name(out) == "velocity_step" == _ssd(out).get("name")
    assert ssp.system_name("a.b-c") == "a_b_c" and ssp.system_name("1st") == "_1st"


def _annotations_in_components(path):
    return {c.get("name"): len(list(c.iter(_q("ssd:Annotations"))))
            for c in _ssd(path).iter(_q("ssd:Component"))}


@pytest.fixture(scope="module")
def both_forms(built_fmus, tmp_path_factory):
    folder = tmp_path_factory.mktemp("forms")
    for c in system.COMPONENTS:        # the comparisons run our master on the SSP's folder
        (folder / f"{c.model}.fmu").symlink_to(ROOT / "fmus" / f"{c.model}.fmu")
    return {tool: ssp.write_scenario_ssp(folder / f"{tool}.ssp", ROOT / "fmus",
                                         "paper_square_wave", tool=tool)
            for tool in ssp.TOOLS}


def test_the_ssp_for_omsimulator_has_no_annotation_in_a_component(both_forms):
    oms, lc = both_forms["omsimulator"], both_forms["libcosim"]
    assert set(_annotations_in_components(oms).values()) == {0}
    assert set(_annotations_in_components(lc).values()) == {1}     # the step hints
    assert check.omsimulator_form_problems(oms) == []
    # the same system otherwise: parameters, experiment, OMSimulator's one step
    assert ssp.read_parameters(oms) == ssp.read_parameters(lc)
    for path in (_q("ssd:DefaultExperiment"), f"{_q('ssd:System')}/{_q('ssd:Connections')}"):
        a, b = _ssd(oms).find(path), _ssd(lc).find(path)
        assert a is not None and ET.tostring(a) == ET.tostring(b)
    assert float(_ssd(oms).find(f".//{_q('oms:FixedStepMaster')}").get("stepSize")) == 0.01
    assert ssp.read_base_step(oms) == ssp.read_base_step(lc) == 0.01
    with pytest.raises(ValueError, match="written for OMSimulator has none"):
        ssp.read_step_sizes(oms)
    assert "for omsimulator" in _ssd(oms).get("generationTool")
    with pytest.raises(ValueError, match="tool 'ecos'"):
        ssp.write_scenario_ssp(oms.with_name("x.ssp"), ROOT / "fmus", tool="ecos")


@pytest.mark.hosts
def test_libcosim_runs_the_ssp_for_libcosim_at_its_step_hints(both_forms):
    lc = both_forms["libcosim"]
    steps = ssp.scenario_settings("paper_square_wave", ROOT / "fmus")[1]
    assert ssp.read_step_sizes(lc) == (0.01, steps)
    assert len(set(steps.values())) > 1          # its own step per FMU
    diffs = check.libcosim_vs_master(lc, 0.5, None, "libcosim")
    for name, bound in check.EQUAL_STEP_TOLERANCE.items():
        assert diffs[name] <= bound, (name, diffs[name])


def test_build_py_writes_the_ssp_for_omsimulator(built_fmus, tmp_path):
    out = tmp_path / "velocity_step.omsimulator.ssp"
    done = build_py("ssp", "velocity_step", "--for", "omsimulator", "-o", str(out), "--no-build")
    assert done.returncode == 0, done.stderr
    assert "OMSimulator --stopTime=100 " in done.stdout
    assert set(_annotations_in_components(out).values()) == {0}
    assert ssp.read_system_name(out) == "velocity_step"


FAKE_OMSIMULATOR = """#!{python}
import shutil, sys
with open({argv!r}, "w") as f:
    f.write("\\n".join(sys.argv[1:]))
result = next(a.split("=", 1)[1] for a in sys.argv if a.startswith("--resultFile="))
shutil.copy({csv!r}, result)
"""


def test_omsimulator_is_run_with_its_stop_time_and_compared(both_forms, tmp_path, monkeypatch):
    """OMSimulator itself is not installed here: a stand-in on the PATH records the command
    line and writes, in OMSimulator's naming, what our master computes."""
    oms = both_forms["omsimulator"]
    equal = {c.name: 0.01 for c in system.COMPONENTS}
    reference = check.master_run(0.5, equal, parameters=ssp.read_parameters(oms))
    table = tmp_path / "reference.csv"
    names = ["time"] + [f"paper_square_wave.paper_square_wave.{n}" for n in check.COMPARED]
    rows = [",".join(names)] + [",".join(repr(float(reference[n][i]))
                                         for n in ("time",) + check.COMPARED)
                                for i in range(len(reference))]
    table.write_text("\n".join(rows) + "\n")
    exe = tmp_path / "bin" / "OMSimulator"
    exe.parent.mkdir()
    exe.write_text(FAKE_OMSIMULATOR.format(python=sys.executable, argv=str(tmp_path / "argv"),
                                           csv=str(table)))
    exe.chmod(0o755)
    problems, diffs = check.omsimulator_vs_master(oms, 0.5, str(exe), ROOT / "fmus")
    assert problems == [] and set(diffs) == set(check.COMPARED)
    assert all(d == 0.0 for d in diffs.values())
    argv = (tmp_path / "argv").read_text().splitlines()
    assert argv[0] == "--stopTime=0.5" and argv[-1] == str(oms.resolve())
    # found on the PATH, it is a column of build.py check's table
    monkeypatch.setenv("PATH", f"{exe.parent}:{__import__('os').environ['PATH']}")
    report = check.FmuReport("x.ssp")
    check._check_omsimulator_form(both_forms["libcosim"], 0.5, report)
    assert report.importers["OMSimulator"] == [] and report.notes == []
    assert report.cell("OMSimulator") == "yes"

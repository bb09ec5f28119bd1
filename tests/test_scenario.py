"""Scenario files: every mistake is refused before anything runs, naming file, key and reason."""

import textwrap
from pathlib import Path

import pytest

from study.scenario import ScenarioError, list_scenarios, load_scenario

GOOD = """\
name = "{name}"
description = "test scenario"
stop_time = 2.0
output_interval = 0.1

[steps]
outer = 0.02

[altitude_command]
shape = "square"
base = 110000.0
amplitude = 2000.0
period = 100.0
start = "high"
filter_start_altitude = 110000.0

[velocity_command]
base = 15060.0

[[criteria]]
name = "altitude"
metric = "max_abs_error"
signal = "plant.h"
reference = "command.h_d"
at_most = 100.0
"""


def write(tmp_path, text, name="s"):
    path = tmp_path / f"{name}.toml"
    path.write_text(textwrap.dedent(text).replace("{name}", name))
    return path


def refused(tmp_path, text, key, reason):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text))
    err = info.value
    assert err.key == key, str(err)
    assert reason in err.reason, str(err)
    assert str(tmp_path) in str(err)
    return err


def test_the_good_one_loads_and_maps_commands(tmp_path):
    s = load_scenario(write(tmp_path, GOOD))
    assert s.steps == {"command": 0.02, "outer": 0.02, "inner": 0.01, "plant": 0.01}
    assert s.parameters["command"] == {"h_shape": 0, "h_base": 110000.0, "h_amplitude": 2000.0,
                                       "h_period": 100.0, "h_start_high": True,
                                       "filter_starts_at_command": False, "h_d0": 110000.0,
                                       "V_base": 15060.0}
    assert s.criteria[0].reference == "command.h_d" and s.criteria[0].after == 0.0


@pytest.mark.parametrize("path", list_scenarios(), ids=lambda p: p.stem)
def test_shipped_scenarios_load(path):
    s = load_scenario(path)
    assert s.name == path.stem and s.description


@pytest.mark.parametrize("text, key, reason", [
    (GOOD.replace("[steps]", "colour = 'red'\n[steps]"), "colour", "unknown key"),
    (GOOD.replace("stop_time = 2.0", "stop_time = 'two'"), "stop_time",
     "expected a number [s], got a string"),
    (GOOD.replace("stop_time = 2.0\n", ""), "stop_time", "missing (required)"),
    (GOOD.replace('name = "{name}"', 'name = "other"'), "name", "must equal the file name"),
    (GOOD.replace("outer = 0.02", "outer = 0.0333"), "steps", "not an integer"),
    (GOOD.replace("outer = 0.02", "outre = 0.02"), "steps.outre", "no FMU 'outre'"),
    (GOOD.replace("outer = 0.02", "outer = -0.02"), "steps.outer", "must be positive"),
    (GOOD.replace("outer = 0.02", "outer = 0.3"), "steps.outer", "not an integer multiple of outer's step"),
    (GOOD.replace("output_interval = 0.1", "output_interval = 0.015"), "output_interval",
     "not an integer multiple of the base step"),
    (GOOD.replace('shape = "square"', 'shape = "sine"'), "altitude_command.shape",
     "is not one of"),
    (GOOD.replace('start = "high"', 'step_time = 3.0'), "altitude_command.step_time",
     "does not apply to shape 'square'"),
    (GOOD.replace('start = "high"', 'start = "up"'), "altitude_command.start", "is not one of"),
    (GOOD.replace("base = 15060.0", "base = 15060.0\nramp = 1.0"), "velocity_command.ramp",
     "unknown key"),
    (GOOD.replace('reference = "command.h_d"\n', ""), "criteria[0].reference",
     "missing (required)"),
    (GOOD.replace('metric = "max_abs_error"', 'metric = "median"'), "criteria[0].metric",
     "is not one of"),
    (GOOD.replace("at_most = 100.0", ""), "criteria[0].at_most", "give at_most, at_least"),
    (GOOD.replace('signal = "plant.h"', 'signal = "h"'), "criteria[0].signal",
     "expected 'component.variable'"),
    (GOOD + "[[criteria]]\nname='x'\nmetric='max'\nsignal='plant.h'\nat_most=1.0\nafter=5.0\n",
     "criteria[1].after", "outside the run"),
    (GOOD.replace("[steps]", "record = ['rudder.x']\n[steps]"), "record[0]", "no FMU 'rudder'"),
    (GOOD + "[parameters.command]\nh_base = 1.0\n", "parameters.command.h_base",
     "also set by altitude_command.base"),
    (GOOD + "[parameters.plant]\ncm_alpha2 = 'minus'\n", "parameters.plant.cm_alpha2",
     "expected a number or a boolean"),
    (GOOD + "[parameters.wing]\nx = 1\n", "parameters.wing", "no FMU 'wing'"),
    (GOOD + "[vehicle]\ncm_alpha2 = true\n", "vehicle.cm_alpha2", "expected a finite number"),
    (GOOD.replace("[steps]", "algorithm = 'newton'\n[steps]"), "algorithm", "is not one of"),
    (GOOD + "colour = 'red'\n", "criteria[0].colour", "unknown key"),
])
def test_mistakes_are_named(tmp_path, text, key, reason):
    refused(tmp_path, text, key, reason)


def test_toml_syntax_error_names_the_line(tmp_path):
    err = refused(tmp_path, GOOD + "stop_time = = 3\n", "", "not valid TOML")
    assert "line" in str(err)


def test_missing_file_lists_the_scenarios(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario file.*paper_square_wave"):
        load_scenario("no_such_scenario")


# ---------------------------------------------------------------------------
# Against the built FMUs


def check(tmp_path, text, fmu_dir=None):
    from study.runner import FMU_DIR, prepare
    return prepare(load_scenario(write(tmp_path, text)), fmu_dir or FMU_DIR)


@pytest.mark.parametrize("extra, key, reason", [
    ("[parameters.plant]\ncm_alpha3 = 0.1\n", "parameters.plant.cm_alpha3",
     "HypersonicVehicle has no parameter 'cm_alpha3'"),
    ("[parameters.plant]\ncm_alpha2 = 5.0\n", "parameters.plant.cm_alpha2",
     "above the maximum 1 of HypersonicVehicle.cm_alpha2"),
    ("[parameters.plant]\ntrim_at_start = 1\n", "parameters.plant.trim_at_start",
     "is Boolean: expected true or false"),
    ("[parameters.plant]\nm = true\n", "parameters.plant.m", "is Real [slug]: expected a number"),
    ("[parameters.plant]\nh = 1.0\n", "parameters.plant.h", "is output, not a parameter"),
    ("[parameters.inner]\ngain_condition_policy = 0.5\n",
     "parameters.inner.gain_condition_policy", "is Integer: expected an integer"),
    ("[vehicle]\nwingspan = 3.0\n", "vehicle.wingspan", "no FMU of the system"),
    ("[vehicle]\ncm_alpha2 = -0.035\n[parameters.inner]\ncm_alpha2 = 0.035\n",
     "parameters.inner.cm_alpha2", "also set by vehicle.cm_alpha2"),
])
def test_names_and_values_checked_against_the_model_descriptions(tmp_path, built_fmus, extra,
                                                                 key, reason):
    with pytest.raises(ScenarioError) as info:
        check(tmp_path, GOOD + extra)
    assert info.value.key == key and reason in info.value.reason, str(info.value)


def test_unknown_recorded_variable(tmp_path, built_fmus):
    text = GOOD.replace("[steps]", "record = ['plant.altitude']\n[steps]")
    with pytest.raises(ScenarioError, match=r"record\[0\]: 'plant.altitude': HypersonicVehicle "
                                            "has no variable 'altitude'"):
        check(tmp_path, text)
    text = GOOD.replace('reference = "command.h_d"', 'reference = "command.h_dd"')
    with pytest.raises(ScenarioError, match=r"criteria\[0\].reference"):
        check(tmp_path, text)


def test_missing_fmu_is_named(tmp_path, built_fmus):
    empty = tmp_path / "nofmus"
    empty.mkdir()
    with pytest.raises(ScenarioError, match="CommandGenerator.fmu does not exist"):
        check(tmp_path, GOOD, empty)


def test_vehicle_parameters_reach_every_fmu_that_carries_them(tmp_path, built_fmus):
    setup = check(tmp_path, GOOD + "[vehicle]\ncm_alpha2 = -0.035\n")
    carriers = {c.name for c in setup.components if c.parameters.get("cm_alpha2") == -0.035}
    assert "plant" in carriers and carriers == {
        name for name, info in setup.infos.items() if "cm_alpha2" in info.variables}
    assert setup.notes == []
    # a plant-only override is a model mismatch, reported
    setup = check(tmp_path, GOOD + "[parameters.plant]\ncm_alpha2 = -0.035\n")
    if "cm_alpha2" in setup.infos["inner"].variables:
        assert any("inner.cm_alpha2" in n and "mismatch" in n for n in setup.notes)


def test_metrics_on_a_known_signal():
    """Each metric on a signal whose values are known by hand, inside a window."""
    import numpy as np

    from study.results import metric_value

    data = np.zeros(5, dtype=[("time", float), ("x", float), ("ref", float), ("flag", bool)])
    data["time"] = [0.0, 1.0, 2.0, 3.0, 4.0]
    data["x"] = [1.0, -3.0, 2.0, 0.5, 4.0]
    data["ref"] = [1.0, -1.0, 0.0, 0.5, 0.0]
    data["flag"] = [False, True, False, False, True]
    assert metric_value(data, "max_abs", "x", None, 0.0, 3.0) == 3.0
    assert metric_value(data, "max_abs_error", "x", "ref", 0.0, None) == 4.0
    assert metric_value(data, "final_abs_error", "x", "ref", 0.0, 3.0) == 0.0
    assert metric_value(data, "min", "x", None, 2.0, None) == 0.5
    assert metric_value(data, "max", "x", None, 0.0, 2.0) == 2.0
    assert metric_value(data, "rms_error", "x", "ref", 1.0, 2.0) == 2.0
    assert metric_value(data, "mean", "flag", None, 0.0, None) == 0.4
    assert metric_value(data, "mean", "flag", None, 2.0, 3.0) == 0.0
    assert metric_value(data, "max", "x", None, 5.0, None) is None


# ---------------------------------------------------------------------------
# Files that cannot be read, work that cannot finish, names that can be confused


def test_unreadable_files_are_one_line_errors(tmp_path):
    bad = tmp_path / "latin.toml"
    bad.write_bytes('name = "latin"\ndescription = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(ScenarioError, match="not UTF-8 text"):
        load_scenario(bad)
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    with pytest.raises(ScenarioError, match="is a folder"):
        load_scenario(folder)


def test_a_bare_file_name_is_found_under_scenarios(tmp_path, monkeypatch):
    from study.scenario import SCENARIO_DIR, scenario_path
    monkeypatch.chdir(tmp_path)
    assert scenario_path("paper_square_wave.toml") == SCENARIO_DIR / "paper_square_wave.toml"
    assert load_scenario("paper_square_wave.toml").name == "paper_square_wave"
    (tmp_path / "paper_square_wave.toml").write_text("x = 1\n")   # a local file wins
    assert scenario_path("paper_square_wave.toml") == Path("paper_square_wave.toml")


@pytest.mark.parametrize("change, key, reason", [
    (("stop_time = 2.0", "stop_time = 1e9"), "stop_time", "above the limit of 1e+07"),
    (("outer = 0.02", "command = 1e-9\nouter = 1e-9\ninner = 1e-9\nplant = 1e-9"), "stop_time",
     "base steps"),
    (("stop_time = 2.0\noutput_interval = 0.1", "stop_time = 2e4\noutput_interval = 0.01"),
     "output_interval", "rows, above the limit of 1e+06"),
])
def test_work_that_cannot_finish_is_refused_with_the_limit(tmp_path, change, key, reason):
    refused(tmp_path, GOOD.replace(*change), key, reason)


@pytest.mark.parametrize("start, key", [(1e15, "start_time"), (-1e15, "start_time"),
                                        (6.8e7, "start_time")])
def test_times_doubles_cannot_resolve_to_the_base_step_are_refused(tmp_path, start, key):
    # issue 23 item 15: start_time = 1e15 passed and failed at run time with an alpha error
    text = GOOD.replace("stop_time = 2.0", f"start_time = {start!r}\nstop_time = {start + 2.0!r}")
    err = refused(tmp_path, text, key, "s apart, more than 1e-06 of the base step 0.01 s")
    assert "keep |start_time| and |stop_time| below 6.71e+07 s" in err.reason


def test_a_late_start_the_doubles_resolve_is_accepted(tmp_path):
    s = load_scenario(write(tmp_path, GOOD.replace("stop_time = 2.0",
                                                   "start_time = 6.7e7\nstop_time = 67000002.0")))
    assert s.start_time == 6.7e7


@pytest.mark.parametrize("change, key, limit", [
    (("stop_time = 2.0", "stop_time = 1e9"), "stop_time", "MAX_BASE_STEPS"),
    (("stop_time = 2.0\noutput_interval = 0.1", "stop_time = 2e4\noutput_interval = 0.01"),
     "output_interval", "MAX_RECORDED_ROWS"),
    (("stop_time = 2.0", "start_time = 1e15\nstop_time = 1.000000000000002e15"), "start_time",
     "TIME_RESOLUTION"),
])
def test_a_limit_refusal_points_to_the_doc_that_documents_the_limit(tmp_path, change, key, limit):
    import re

    err = refused(tmp_path, GOOD.replace(*change), key, "")
    docs = re.findall(r"docs/[\w-]+\.md", err.reason)
    assert docs, err.reason
    for doc in docs:
        path = Path(__file__).resolve().parent.parent / doc
        assert path.exists() and limit in path.read_text(), (doc, limit)


def test_the_limits_let_the_shipped_scenarios_through():
    from study.scenario import MAX_BASE_STEPS, MAX_RECORDED_ROWS
    for path in list_scenarios():
        s = load_scenario(path)
        assert s.duration / 0.001 < MAX_BASE_STEPS
        assert s.duration / s.output_interval < MAX_RECORDED_ROWS


@pytest.mark.parametrize("criterion, key, reason", [
    ("name='x'\nmetric='max'\nsignal='plant.h'\nat_mots=1.0\n", "criteria[1].at_mots",
     "unknown key"),
    ("name='x'\nmetric='max'\nsignal='plant.h'\nat_most=1.0\nafter=1.01\nbefore=1.09\n",
     "criteria[1].before", "holds no recorded sample"),
])
def test_criteria_mistakes(tmp_path, criterion, key, reason):
    refused(tmp_path, GOOD + "[[criteria]]\n" + criterion, key, reason)


def test_a_window_with_one_sample_is_accepted(tmp_path):
    text = GOOD + ("[[criteria]]\nname='x'\nmetric='max'\nsignal='plant.h'\nat_most=1.0\n"
                   "after=1.05\nbefore=1.1\n")
    assert load_scenario(write(tmp_path, text)).criteria[1].before == 1.1


def test_smc_bounds_have_names_that_cannot_be_taken_for_the_air_density(tmp_path):
    s = load_scenario(write(tmp_path, GOOD + "[parameters.inner]\nsmc_rho0 = 2.0\nsmc_rho2 = 0.5\n"))
    assert s.parameters["inner"] == {"rho_0": 2.0, "rho_2": 0.5}
    refused(tmp_path, GOOD + "[parameters.inner]\nrho_0 = 2.0\n", "parameters.inner.rho_0",
            "write smc_rho0")
    refused(tmp_path, GOOD + "[vehicle]\nrho_1 = 2.0\n", "vehicle.rho_1", "smc_rho1")


def test_criteria_of_different_units_are_refused(tmp_path, built_fmus):
    text = GOOD.replace('reference = "command.h_d"', 'reference = "command.V_d"')
    with pytest.raises(ScenarioError) as info:
        check(tmp_path, text)
    assert info.value.key == "criteria[0].reference" and "'ft' but" in info.value.reason


@pytest.mark.parametrize("extra, key", [
    ("[parameters.inner]\nc1 = 0.0\n", "parameters.inner.c1"),
    ("[parameters.inner]\nsmc_rho0 = 0.0\n", "parameters.inner.smc_rho0"),
    ("[parameters.inner]\ne2_grid = 0.0\n", "parameters.inner.e2_grid"),
    ("[parameters.inner]\nmax_command_age = 0.0\n", "parameters.inner.max_command_age"),
])
def test_a_parameter_the_fmu_refuses_at_zero_is_refused_at_check_time(tmp_path, built_fmus,
                                                                      extra, key, capsys):
    """The declared minimum is what the FMU accepts: 0 is exit 2 before any FMU runs."""
    from tooling.cli import main
    with pytest.raises(ScenarioError) as info:
        check(tmp_path, GOOD + extra)
    assert info.value.key == key and "must be positive" in info.value.reason
    assert main(["run", "--no-build", "--quiet", str(write(tmp_path, GOOD + extra))]) == 2
    assert key in capsys.readouterr().err


def test_every_parameter_declared_with_minimum_zero_is_accepted_at_zero(built_fmus):
    """Declared minimum 0 means 0 initializes; a strictly positive one declares POSITIVE."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    # beta_c_max at its minimum 0 meets beta_c_min = 0: a relation between two parameters
    relations = {"beta_c_max"}
    for path in built_fmus.values():
        md = read_model_description(str(path))
        folder = extract(str(path))
        for v in md.modelVariables:
            if v.causality != "parameter" or v.type != "Real" or v.min is None \
                    or float(v.min) != 0.0 or v.name in relations:
                continue
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, instanceName="probe",
                            modelIdentifier=md.coSimulation.modelIdentifier)
            fmu.instantiate()
            try:
                fmu.setupExperiment(startTime=0.0)
                fmu.setReal([v.valueReference], [float(v.min)])
                fmu.enterInitializationMode()
                fmu.exitInitializationMode()
            except Exception as exc:   # noqa: BLE001 - the message is the finding
                raise AssertionError(f"{md.modelName}.{v.name} = its minimum {v.min}: {exc}")
            finally:
                fmu.terminate()
                fmu.freeInstance()

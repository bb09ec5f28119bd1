"""Events exported as an OSP scenario file: libcosim applies them as our master does.

At equal steps libcosim and our master's Jacobi mode are the same algorithm
(tests/test_interop_ssp.py: agreement to round-off, interop/check.py's
EQUAL_STEP_TOLERANCE).  With the events that map (bias and override on a
connection: the receiving input's modifier) in both, they still agree to
that tolerance, while the events move the trajectory by far more.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from study import events as ev
from study import system
from interop import check, libcosim, osp_scenario, ssp

ROOT = Path(__file__).resolve().parent.parent
HORIZON = 2.0


def _events(base):
    steps = {c.name: base for c in system.COMPONENTS}
    return ev.parse([
        {"name": "altitude_bias", "time": 0.5, "until": 1.5, "connection": "plant.h -> outer.h",
         "bias": 50.0},
        {"name": "throttle_override", "time": 1.0, "connection": "outer.beta_c -> plant.beta_c",
         "override": 0.3},
        {"name": "elevator_loss", "time": 0.8, "connection": "inner.delta_e -> plant.delta_e",
         "gain": 0.5},
    ], steps, 0.0, HORIZON)


def test_document_maps_bias_and_override_and_lists_the_rest():
    events = _events(0.01)
    doc, left_out = osp_scenario.osp_scenario(events, HORIZON, "test", lambda c, n: 0.0)
    assert doc["end"] == HORIZON
    assert doc["events"] == [
        {"time": 0.5, "model": "outer", "variable": "h", "action": "bias", "value": 50.0},
        {"time": 1.0, "model": "plant", "variable": "beta_c", "action": "override", "value": 0.3},
        {"time": 1.5, "model": "outer", "variable": "h", "action": "reset"}]
    assert len(left_out) == 1 and "'elevator_loss'" in left_out[0] and "no gain" in left_out[0]


def test_parameter_event_maps_to_override_and_back():
    p = ev.ParameterEvent("events[0]", "pocket", 1.0, 1.5, "plant", "rho0", 1.2, relative=True)
    doc, left_out = osp_scenario.osp_scenario([p], HORIZON, "d", lambda c, n: 2.0)
    assert left_out == [] and doc["events"] == [
        {"time": 1.0, "model": "plant", "variable": "rho0", "action": "override", "value": 2.4},
        {"time": 1.5, "model": "plant", "variable": "rho0", "action": "override", "value": 2.0}]


@pytest.mark.hosts
def test_libcosim_applies_the_scenario_file_as_our_master_does(built_fmus, tmp_path):
    fmu_dir = ROOT / "fmus"
    base = ssp.step_plan(system.COMPONENTS).base_step
    steps = {c.name: base for c in system.COMPONENTS}
    # the paper scenario's parameter values on both sides: at the FMUs' start
    # values the loop sits still and the comparison would show little
    parameters = ssp.scenario_settings(ssp.SYSTEM_SCENARIO, fmu_dir)[0]
    path = ssp.write_ssp(tmp_path / "HypersonicClosedLoop.ssp", fmu_dir, step_sizes=steps,
                         parameters=parameters, stop_time=HORIZON)
    events = _events(base)
    scenario_file = osp_scenario.scenario_path(path, "faults")
    left_out = osp_scenario.write_osp_scenario(scenario_file, events, HORIZON, "faults",
                                               lambda c, n: 0.0)
    assert [line.split("'")[1] for line in left_out] == ["elevator_loss"]
    assert json.loads(scenario_file.read_text())["events"][0]["action"] == "bias"
    mapped = [e for e in events if e.name != "elevator_loss"]

    targets = [tuple(name.split(".")) for name in check.COMPARED]
    lc = libcosim.run_ssp(path, HORIZON, targets, base, scenario=scenario_file)
    # our master set up as build.py run sets it up (check.master_run), with the
    # parameter values the SSP carries
    carried = ssp.read_parameters(path)
    ours = check.master_run(HORIZON, steps, fmu_dir=fmu_dir, parameters=carried, events=mapped)
    plain = check.master_run(HORIZON, steps, fmu_dir=fmu_dir, parameters=carried)
    lc_values = {n: lc[n] for n in check.COMPARED}
    diffs = check.max_differences(lc.time, lc_values, ours)
    moved = check.max_differences(lc.time, lc_values, plain)
    for name, bound in check.EQUAL_STEP_TOLERANCE.items():
        assert diffs[name] <= bound, (name, diffs[name])
    # the events matter: without them the difference is far above round-off
    assert moved["plant.V"] > 1000 * check.EQUAL_STEP_TOLERANCE["plant.V"], moved


def test_build_py_says_which_events_are_left_out(built_fmus):
    import subprocess
    import sys

    out = subprocess.run([sys.executable, str(ROOT / "build.py"), "osp-scenario", "stuck_elevator",
                          "altitude_sensor_bias", "--no-build"], capture_output=True, text=True,
                         cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "left out: event 'elevator_stuck'" in out.stdout and "no stuck" in out.stdout
    written = json.loads((ROOT / "fmus" / "altitude_sensor_bias.osp-scenario.json").read_text())
    assert [(e["model"], e["variable"], e["action"]) for e in written["events"]] == [
        ("outer", "h", "bias"), ("inner", "h", "bias")]

"""Every shipped scenario runs on the built FMUs and meets its criteria; the
closed loop's initialization, Jacobi mode, error path and the command line."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from study import results
from study.runner import prepare, run
from study.scenario import list_scenarios, load_scenario

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("path", list_scenarios(), ids=lambda p: p.stem)
def test_scenario_meets_its_criteria(path, built_fmus, tmp_path):
    from fmpy.util import read_csv

    scenario = load_scenario(path)
    _skip_if_not_tunable(scenario)
    result = run(prepare(scenario))
    assert result.complete, result.error
    assert result.data["time"][-1] == pytest.approx(scenario.stop_time)
    verdicts = results.evaluate(scenario, result)
    failed = [f"{v.criterion.name}: {v.value} ({v.reason})" for v in verdicts if not v.passed]
    assert not failed
    folder = results.write(scenario, result, verdicts, tmp_path / scenario.name, figures=False)
    back = read_csv(folder / "results.csv")
    assert back.dtype.names == result.data.dtype.names
    np.testing.assert_array_equal(back["plant.h"], result.data["plant.h"])
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["passed"] and metrics["complete"] and not (folder / "INCOMPLETE").exists()
    n = round((scenario.stop_time - scenario.start_time) / result.base_step)
    for name, info in metrics["components"].items():
        assert info["doStep_calls"] == n // info["ratio_to_base"]


def _skip_if_not_tunable(scenario):
    # density_step sets plant.rho0 between steps: runs once the plant declares it tunable
    from study.events import not_tunable
    from cosim.instance import model_info
    from study.runner import FMU_DIR, fmu_path
    from study import system
    reason = not_tunable(scenario.events, {c.name: model_info(fmu_path(c, FMU_DIR))
                                           for c in system.COMPONENTS})
    if reason:
        pytest.skip(reason)


def short(name, stop, **changes):
    return dataclasses.replace(load_scenario(name), stop_time=stop, **changes)


def test_controllers_initialize_from_valid_measurements(built_fmus):
    from plant import model

    trim = model.trim(15060.0, 110000.0, model.VehicleParameters())
    result = run(prepare(short("velocity_step", 1.0)))
    assert result.init_order == ["command", "plant", "outer", "inner"]
    first = result.data[0]
    # the outer loop saw the trimmed plant, not zeros: eq. (7) gives the trim throttle
    assert first["outer.beta_c"] == pytest.approx(trim.beta, rel=1e-9)
    # the inner loop's initial elevator is near trim (its nominal model neglects T sin alpha)
    assert abs(first["inner.delta_e"] - trim.delta_e) < 2e-3
    # and the plant's input at t0 is the controller's initial output
    assert first["plant.delta_e_applied"] == first["inner.delta_e"]
    assert first["plant.alpha"] == pytest.approx(trim.alpha, rel=1e-12)


def test_jacobi_and_gauss_seidel_converge_to_the_same_trajectory(built_fmus):
    from study.convergence import scaled

    gaps = []
    for factor in (1.0, 0.5):
        setup = prepare(scaled(short("paper_square_wave", 20.0), factor, None, True))
        gs, jac = run(setup, algorithm="gauss-seidel"), run(setup, algorithm="jacobi")
        assert gs.complete and jac.complete and jac.algorithm == "jacobi"
        gaps.append(np.max(np.abs(gs.data["plant.h"] - jac.data["plant.h"])))
    # Jacobi delays every exchanged value by one step of its source: at the
    # default steps that is 82 ft in the first climb (measured), and the gap
    # shrinks faster than the steps as they halve (measured 28 ft)
    assert 10.0 < gaps[0] < 150.0, gaps
    assert gaps[1] < gaps[0] / 2.0, gaps


def test_plant_error_mid_run_keeps_results_marked_incomplete(built_fmus, tmp_path):
    # an outer loop at 0.125 s drives alpha out of the fits' envelope at t = 1.36 s
    s = short("slow_outer_loop", 5.0, steps={"command": 0.125, "outer": 0.125,
                                             "inner": 0.01, "plant": 0.01})
    result = run(prepare(s))
    assert not result.complete
    assert "FMU 'plant'" in result.error and "fmi2DoStep" in result.error
    assert "t = 1.36 s" in result.error and "fmi2Error" in result.error  # a refusal, not fatal
    assert "alpha" in result.error                    # the plant's own logged reason
    assert 1.3 < result.data["time"][-1] <= 1.36
    verdicts = results.evaluate(s, result)
    assert verdicts and not any(v.passed for v in verdicts)
    folder = results.write(s, result, verdicts, tmp_path / "out")
    assert "alpha" in (folder / "INCOMPLETE").read_text()
    assert json.loads((folder / "metrics.json").read_text())["complete"] is False
    assert all((folder / f).stat().st_size > 10_000 for f in
               ("figure1_altitude.png", "figure2_velocity.png", "figure3_attitude.png"))


def build_py(*args, cwd=ROOT):
    return subprocess.run([sys.executable, str(ROOT / "build.py"), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("command", ["run", "list", "docs", "build"])
def test_every_subcommand_has_help(command):
    out = build_py(command, "--help")
    assert out.returncode == 0 and "usage:" in out.stdout


def test_list_shows_every_scenario():
    out = build_py("list")
    assert out.returncode == 0
    for path in list_scenarios():
        assert path.stem in out.stdout


def test_user_mistake_exits_2_without_traceback(tmp_path, built_fmus):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\ndescription = "x"\nstop_time = 1.0\noutput_interval = 0.1\n'
                   '[steps]\nouter = 0.0333\n')
    out = build_py("run", str(bad), "--no-build")
    assert out.returncode == 2
    assert "Traceback" not in out.stderr and "bad.toml: steps:" in out.stderr
    out = build_py("run", "no_such_scenario", "--no-build")
    assert out.returncode == 2 and "no such scenario file" in out.stderr
    assert "Traceback" not in out.stderr
    unknown = tmp_path / "unknown.toml"
    unknown.write_text('name = "unknown"\ndescription = "x"\nstop_time = 1.0\n'
                       'output_interval = 0.1\n[parameters.plant]\nwingspan = 3.0\n')
    out = build_py("run", str(unknown), "--no-build")
    assert out.returncode == 2 and "parameters.plant.wingspan" in out.stderr


def test_failed_criterion_exits_1_and_writes_results(tmp_path, built_fmus):
    text = (ROOT / "scenarios" / "velocity_step.toml").read_text()
    text = text.replace('name = "velocity_step"', 'name = "strict"')
    text = text.replace("stop_time = 100.0", "stop_time = 2.0")
    text = text.replace("after = 60.0", "after = 1.0")  # V cannot have risen yet
    text += ('\n[[criteria]]\nname = "impossible"\nmetric = "max_abs_error"\n'
             'signal = "plant.h"\nreference = "command.h_d"\nat_most = 1e-9\n')
    path = tmp_path / "strict.toml"
    path.write_text(text)
    out = build_py("run", str(path), "--no-build", "--no-figures", "--results", str(tmp_path))
    assert out.returncode == 1, out.stderr
    assert "[FAIL] impossible" in out.stdout and "[pass] velocity within 1 ft/s of V_d" in out.stdout
    metrics = json.loads((tmp_path / "strict" / "metrics.json").read_text())
    assert metrics["complete"] and not metrics["passed"]

"""The one command line (tooling/cli.py): every verb listed, what `run` checks
first, Ctrl-C, the progress bar, where results go, `plot`, `convergence`."""

import json
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tooling.cli import main, make_parser
from helpers import ROOT, build_py, python_json

VERBS = ("build", "check", "run", "list", "plot", "ssp", "osp-scenario", "convergence", "docs",
         "figures")


def short_scenario(tmp_path, name="short", start=0.0, stop=2.5, extra=""):
    path = tmp_path / f"{name}.toml"
    path.write_text(f'name = "{name}"\ndescription = "a short run"\nstart_time = {start}\n'
                    f'stop_time = {stop}\noutput_interval = 0.05\n{extra}')
    return path


def test_help_lists_every_verb_and_each_has_its_own_help(capsys):
    out = build_py("--help")
    assert out.returncode == 0
    listed = make_parser()._subparsers._group_actions[0].choices
    assert set(VERBS) <= set(listed)
    for verb in listed:
        assert f"    {verb}" in out.stdout, verb
        with pytest.raises(SystemExit) as exit_:
            main([verb, "--help"])
        assert exit_.value.code == 0
        assert "usage: build.py " + verb in capsys.readouterr().out


def test_results_pointing_at_a_file_is_refused_before_anything_runs(tmp_path, capsys):
    target = tmp_path / "a_file"
    target.write_text("x")
    assert main(["run", "--no-build", "--results", str(target)]) == 2
    err = capsys.readouterr().err
    assert "--results" in err and "is a file, not a folder" in err and "Traceback" not in err


def test_a_scenario_that_cannot_be_read_is_one_line_and_exit_2(tmp_path, capsys):
    latin = tmp_path / "latin.toml"
    latin.write_bytes('name = "latin"\ndescription = "caf\xe9"\n'.encode("latin-1"))
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    for path, reason in ((latin, "not UTF-8 text"), (folder, "is a folder")):
        assert main(["run", "--no-build", str(path)]) == 2
        err = capsys.readouterr().err
        assert reason in err and str(path) in err and len(err.strip().splitlines()) == 1


def test_results_help_says_where_results_go(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "DIR/<scenario>/" in text and "project folder" in text


def test_progress_bar_ends_at_100_percent_with_a_negative_start_and_jacobi_has_its_folder(
        tmp_path, built_fmus):
    path = short_scenario(tmp_path, start=-1.0, stop=1.5)
    out = build_py("run", str(path), "--no-build", "--no-figures", "--algorithm", "jacobi",
                   "--results", str(tmp_path / "out"))
    assert out.returncode == 0, out.stderr
    percentages = [int(p) for p in re.findall(r"(-?\d+)%\|", out.stderr)]
    assert percentages and all(0 <= p <= 100 for p in percentages), percentages
    assert percentages[-1] == 100 and "2.5/2.5 s simulated" in out.stderr
    assert "complete: 2.5 s of 2.5 s simulated" in out.stdout
    assert (tmp_path / "out" / "short-jacobi" / "results.csv").exists()
    assert not (tmp_path / "out" / "short").exists()   # the scenario's own algorithm's folder
    metrics = json.loads((tmp_path / "out" / "short-jacobi" / "metrics.json").read_text())
    assert metrics["algorithm"] == "jacobi" and metrics["start_time_s"] == -1.0


def test_ctrl_c_stops_everything_keeps_the_results_and_exits_130(tmp_path, built_fmus):
    # a first run of 2000 s (about 15 s of wall time), so the Ctrl-C after
    # 1.5 s falls inside it however fast the machine is (the 200 s paper run
    # takes under 2 s now)
    long = short_scenario(tmp_path, name="long", stop=2000.0)
    proc = subprocess.Popen([sys.executable, str(ROOT / "build.py"), "run", str(long),
                             "velocity_step", "--no-build", "--no-figures", "--results",
                             str(tmp_path)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    first = proc.stdout.readline()      # printed just before the first run starts
    assert first.startswith("long:"), first
    time.sleep(1.5)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (out, err)
    assert "interrupted by the user (Ctrl-C)" in out
    assert "velocity_step" not in out + err           # no next scenario
    assert "fmi2" not in out + err and "Traceback" not in err   # not an FMU failure
    folder = tmp_path / "long"
    assert "interrupted by the user" in (folder / "INCOMPLETE").read_text()
    rows = (folder / "results.csv").read_text().splitlines()
    assert 2 < len(rows) < 40002                      # what was computed, not the whole run
    assert not json.loads((folder / "metrics.json").read_text())["complete"]


_PARSER_IMPORTS = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
from tooling import cli
cli.make_parser()
print(json.dumps(sorted(m for m in sys.modules
                        if m.split(".")[0] in ("plant", "controllers", "fmu_common"))))
"""


def test_building_the_parser_imports_no_runtime_package():
    """A runtime package the CLI process imports from the source tree makes every FMU it
    loads afterwards run its Python sources (fmu_common/native/bootstrap.py): the
    linearize verb's parser importing plant.model made `python build.py run`
    interpreted, five times slower."""
    assert python_json(_PARSER_IMPORTS, str(ROOT)) == []


def test_run_says_which_runtime_ran_and_it_is_the_fmus_own(tmp_path, built_fmus):
    from study.runner import runtime_kind

    expected = runtime_kind(built_fmus["HypersonicVehicle"])
    out = build_py("run", str(short_scenario(tmp_path)), "--no-build", "--no-figures",
                   "--results", str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert f"gauss-seidel, {expected} runtime\n" in out.stdout, out.stdout
    assert "note:" not in out.stdout, out.stdout
    metrics = json.loads((tmp_path / "short" / "metrics.json").read_text())
    assert metrics["runtime"] == expected and metrics["notes"] == []


def test_plot_draws_our_results_and_any_csv(tmp_path, built_fmus, capsys):
    out = build_py("run", str(short_scenario(tmp_path)), "--no-build", "--no-figures",
                   "--quiet", "--results", str(tmp_path))
    assert out.returncode == 0, out.stderr
    csv = tmp_path / "short" / "results.csv"
    assert main(["plot", str(csv), "-o", str(tmp_path / "figs")]) == 0
    assert sorted(p.name for p in (tmp_path / "figs").glob("*.png")) == [
        "figure1_altitude.png", "figure2_velocity.png", "figure3_attitude.png"]
    other = tmp_path / "fmpy.csv"       # what fmpy.util.write_csv writes for one FMU
    other.write_text('"time","h","V"\n0.0,110000.0,15060.0\n0.1,110001.0,15059.0\n')
    assert main(["plot", str(other)]) == 0 and (tmp_path / "fmpy.png").stat().st_size > 1000
    assert main(["plot", str(other), "--columns", "alpha"]) == 2
    assert "no column 'alpha'" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "missing.csv")]) == 2


def test_convergence_reports_the_runs_own_metric_on_the_same_samples(built_fmus):
    """One definition: at factor 1 the study's max |h - h_d| is the run's metrics.json value."""
    import dataclasses

    from study import convergence
    from study.results import summary
    from study.runner import prepare, run
    from study.scenario import load_scenario

    grid, rows = convergence.study("paper_square_wave", [1.0], None, stop=4.0)
    scenario = load_scenario("paper_square_wave")
    assert grid == scenario.output_interval
    mine = run(prepare(dataclasses.replace(scenario, stop_time=4.0)))
    ours = summary(rows[0][4])
    assert ours["max_abs_altitude_error_ft"] == summary(mine)["max_abs_altitude_error_ft"]
    np.testing.assert_array_equal(rows[0][4].data["plant.h"], mine.data["plant.h"])


def test_convergence_grid_is_common_to_every_factor():
    from fractions import Fraction

    from study import convergence
    from study.scenario import load_scenario

    s = load_scenario("paper_square_wave")
    assert convergence.common_grid(s, [1.0, 0.5, 0.25], None) == Fraction(1, 20)
    assert convergence.common_grid(s, [1.0, 4.0], None) == Fraction(1, 5)   # base 0.04 s


# One wrong input per verb, each refused before anything is built or run: exit 2,
# one line on stderr naming what is wrong, no traceback.  A line of argparse's
# ("build.py run: error: ...") comes without the usage before it.
WRONG_INPUTS = [
    (["build", "--runtime", "bogus"], "build.py build: error: argument --runtime: invalid choice"),
    (["check", "--ecos-runs", "0"], "error: --ecos-runs 0: must be at least 1"),
    (["check", "--horizon", "-1"], "error: --horizon -1: must be a positive, finite number"),
    (["run", "--no-build", "no_such_scenario"], "no_such_scenario.toml: no such scenario file"),
    (["run", "--fmi", "4"], "build.py run: error: argument --fmi: invalid choice: 4"),
    (["list", "extra"], "build.py: error: unrecognized arguments: extra"),
    (["plot", "{tmp}/missing.csv"], "missing.csv: no such file"),
    (["ssp", "--no-build", "no_such_scenario"], "no_such_scenario.toml: no such scenario file"),
    (["osp-scenario", "--no-build", "no_such_scenario"], "no_such_scenario.toml: no such scenario"),
    (["convergence", "no_such_scenario"], "no_such_scenario.toml: no such scenario file"),
    (["docs", "--bogus"], "build.py: error: unrecognized arguments: --bogus"),
    (["figures", "extra"], "build.py: error: unrecognized arguments: extra"),
    (["linearize", "--V", "fast"], "build.py linearize: error: argument --V: invalid float value"),
    (["campaign", "no_such_campaign"], "no_such_campaign.toml: no such campaign file"),
    (["campaign", "--workers", "0", "amplitude_sweep"], "error: --workers 0: must be at least 1"),
    ([], "build.py: error: the following arguments are required: COMMAND"),
]


@pytest.mark.parametrize("argv, expected", WRONG_INPUTS, ids=lambda v: " ".join(v)
                         if isinstance(v, list) else "")
def test_a_wrong_input_to_each_verb_is_one_line_and_exit_2(argv, expected, tmp_path, capsys):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    try:
        code = main(argv)
    except SystemExit as exit_:      # argparse's mistakes leave through parse_args
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and expected in err and "Traceback" not in err, err


def test_the_wrong_inputs_cover_every_verb():
    listed = make_parser()._subparsers._group_actions[0].choices
    assert set(listed) == {argv[0] for argv, _ in WRONG_INPUTS if argv}


def test_a_mistake_in_a_subprocess_is_one_line_and_exit_2():
    out = build_py("run", "--algorithm", "newton")
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.splitlines() == [
        "build.py run: error: argument --algorithm: invalid choice: 'newton' "
        "(choose from 'gauss-seidel', 'jacobi')"]

"""Campaigns (issue 12): file checks, draws, the Dask driver against runs made one by one.

The Dask tests start and stop their own local clusters through the CLI
(``python build.py campaign ... --workers N``) and use 10 s runs of the paper
scenario (``stop_time`` override) to stay fast.
"""

import json
from pathlib import Path

import numpy as np
import pytest

import campaigns as cmp
from campaigns import report as report
from study.scenario import ScenarioError

from helpers import (SMALL_CAMPAIGN, campaign_cli, campaign_file, campaign_refused, rows_without_wall,
                     write_campaign)

# Elevator effectiveness 7 % or more below nominal takes alpha out of the
# fits' envelope in the first climb (measured: 0.9 ce stops at t = 1.34 s,
# 0.95 ce completes); seed 4 draws -18 % and -16 % for runs 1 and 2 and +19 %
# for run 0.
FAILING = """\
name = "{name}"
description = "elevator effectiveness dispersed +-20 %: some runs leave the envelope"
scenario = "paper_square_wave"
stop_time = 10.0

[monte_carlo]
runs = 4
seed = 4

[[monte_carlo.dispersions]]
target = "plant.ce"
distribution = "uniform"
half_width = 0.2
"""


# ---------------------------------------------------------------------------
# The file and the plan (no simulation)


BAD = [
    ("runs = 4\n", "runs = 0\n", "monte_carlo.runs"),
    ("runs = 4\n", "runs = 4.5\n", "monte_carlo.runs"),
    ("seed = 11\n", "seed = -1\n", "monte_carlo.seed"),
    ('target = "plant.m"', 'target = "plant"', "monte_carlo.dispersions[0].target"),
    ('target = "plant.m"', 'target = "pilot.m"', "monte_carlo.dispersions[0].target"),
    ('target = "plant.m"', 'target = "step.outer"', "monte_carlo.dispersions[0].target"),
    ('distribution = "uniform"', 'distribution = "beta"', "monte_carlo.dispersions[0].distribution"),
    ('kind = "relative"', 'kind = "percent"', "monte_carlo.dispersions[0].kind"),
    ("half_width = 0.03", "half_width = -0.03", "monte_carlo.dispersions[0].half_width"),
    ("half_width = 0.03", "half_width = 1.5", "monte_carlo.dispersions[0].half_width"),
    ("half_width = 0.03", "sigma = 0.03", "monte_carlo.dispersions[0].half_width"),
    ("truncate = 3.0", "truncate = 0.0", "monte_carlo.dispersions[1].truncate"),
    ('kind = "relative"', 'kind = "relative"\napply_to = "both"',
     "monte_carlo.dispersions[0].apply_to"),
    ('apply_to = "both"', 'apply_to = "controllers"', "monte_carlo.dispersions[1].apply_to"),
    ("sigma = 0.02", "sigma = 0.02\nspread = 1", "monte_carlo.dispersions[1].spread"),
    ("stop_time = 10.0", "stop_time = 10.003", "stop_time"),
    ('scenario = "paper_square_wave"', 'scenario = "no_such_scenario"', "scenario"),
    ("trajectory_interval = 0.5", "trajectory_interval = 0.07", "trajectory_interval"),
    ('name = "small"', 'name = "other"', "name"),
    ("[monte_carlo]", "[monte_carlo]\n[sweep]", "monte_carlo"),
]


@pytest.mark.parametrize("old,new,key", BAD, ids=[b[2] + ":" + b[1].strip()[:20] for b in BAD])
def test_malformed_campaign_refused_naming_the_key(tmp_path, old, new, key):
    campaign_refused(tmp_path, SMALL_CAMPAIGN.format(name="small"), old, new, key)


SWEEP = """\
stop_time = 10.0
[sweep]
[[sweep.axes]]
{axis}
"""


@pytest.mark.parametrize("axis,key,words", [
    ('targets = ["step.command", "step.outer"]\nvalues = [0.02, 0.03]', "sweep.axes[0]",
     "does not divide"),
    ('target = "step.outer"\nvalues = [0.02, 0.0333]', "sweep.axes[0]", "common base step"),
    ('target = "inner.k"\nvalues = []', "sweep.axes[0].values", "non-empty"),
    ('target = "inner.k"\nvalues = [0.1, 0.1]', "sweep.axes[0].values", "twice"),
    ('target = "inner.k"\nfrom = 0.1\nto = 1.0\ncount = 1', "sweep.axes[0].count", ">= 2"),
    ('target = "inner.k"\ntargets = ["inner.k"]\nvalues = [1.0]', "sweep.axes[0].target",
     "not both"),
])
def test_malformed_sweep_refused(tmp_path, axis, key, words):
    path = campaign_file(tmp_path, SWEEP, axis=axis)
    with pytest.raises(ScenarioError) as info:
        cmp.load_campaign(path)
    assert info.value.key == key and words in str(info.value), str(info.value)


def test_targets_and_values_checked_against_the_fmus(tmp_path, infos):
    path = tmp_path / "small.toml"
    path.write_text(SMALL_CAMPAIGN.format(name="small").replace('"plant.m"', '"plant.mass"'))
    with pytest.raises(ScenarioError) as info:
        cmp.plan(cmp.load_campaign(path), infos)
    assert info.value.key == "monte_carlo.dispersions[0].target" and "mass" in str(info.value)
    # a draw that can leave the parameter's declared range is refused before anything runs
    path = campaign_file(tmp_path, SWEEP, name="small",
                         axis='target = "plant.rho0"\nvalues = [2e-5, 0.5]')
    with pytest.raises(ScenarioError) as info:
        cmp.plan(cmp.load_campaign(path), infos)
    assert info.value.key == "sweep.axes[0]" and "above the maximum" in str(info.value)


def test_shipped_campaigns_are_valid(infos):
    shipped = {p.stem: cmp.load_campaign(p) for p in cmp.list_campaigns()}
    assert {"xu_uncertainty", "amplitude_sweep", "outer_step_sweep",
            "smc_gain_sweep"} <= set(shipped)
    for c in shipped.values():
        assert cmp.plan(c, infos)
    xu = shipped["xu_uncertainty"]
    assert xu.runs == 200 and xu.scenario.name == "paper_square_wave"
    widths = {d.target.text: d.half_width for d in xu.dispersions}
    assert widths == {"plant.m": 0.03, "plant.Iyy": 0.02, "plant.S": 0.01, "plant.cbar": 0.01,
                      "plant.ce": 0.03, "plant.rho0": 0.06}


def test_draws_depend_on_the_run_index_only_and_model_mismatch(tmp_path, infos):
    c = cmp.load_campaign(write_campaign(tmp_path, SMALL_CAMPAIGN, "small"))
    three, five = cmp.plan(c, infos, runs=3), cmp.plan(c, infos, runs=5)
    assert [s.values for s in three] == [s.values for s in five[:3]]
    assert len({s.seed for s in five}) == 5
    for s in five:
        rng = np.random.default_rng(s.seed)    # a row of runs.csv reproduces its draw
        m = infos["plant"].variables["m"]
        assert s.values["plant.m"] == pytest.approx(float(m.start) * (1 + rng.uniform(-0.03, 0.03)),
                                                    rel=1e-15)
        p = s.scenario.parameters
        # plant.m: the truth only (controllers nominal); vehicle.rho0 with apply_to both: all
        assert p["plant"]["m"] == s.values["plant.m"] and "m" not in p["outer"]
        assert p["plant"]["rho0"] == p["outer"]["rho0"] == p["inner"]["rho0"] \
            == s.values["vehicle.rho0"]
        assert abs(s.values["vehicle.rho0"] / float(infos["plant"].variables["rho0"].start) - 1) \
            <= 0.06


def test_build_check(tmp_path, built_fmus):
    import shutil
    for p in built_fmus.values():
        shutil.copy(p, tmp_path / p.name)
    good = cmp.build_hashes(tmp_path)
    saved = dict(cmp._LOADED_BUILD)
    try:
        cmp._LOADED_BUILD.clear()
        cmp.check_build(tmp_path, good)
        with pytest.raises(RuntimeError, match="not the same build"):
            cmp.check_build(tmp_path, {**good, "InnerLoop.fmu": "0" * 64})
        with open(tmp_path / "InnerLoop.fmu", "ab") as f:     # another build in the same process
            f.write(b"\0")
        with pytest.raises(RuntimeError, match="restart the worker"):
            cmp.check_build(tmp_path, None)
    finally:
        cmp._LOADED_BUILD.clear()
        cmp._LOADED_BUILD.update(saved)


def test_direct_loop_run(tmp_path, infos):
    c = cmp.load_campaign(write_campaign(tmp_path, SMALL_CAMPAIGN, "small"))
    spec = cmp.plan(c, infos, runs=1)[0]
    import sys
    entries = list(sys.path)
    fmi, direct = cmp.run_one(spec), cmp.run_one(spec, direct=True)
    assert sys.path == entries    # pythonfmu's per-instance entries do not pile up in a worker
    assert fmi["status"] == direct["status"] == "completed", (fmi["message"], direct["message"])
    ours = dict((n, v) for n, v, _ in direct["criteria"])
    assert "altitude within 160 ft of the filtered command" in ours
    for name, value, _ in fmi["criteria"]:
        if name in ours:
            assert ours[name] == pytest.approx(value, rel=1e-6, abs=1e-9), name


# ---------------------------------------------------------------------------
# On Dask


@pytest.fixture(scope="module")
def two_workers(tmp_path_factory, infos):
    """The 4-run campaign on 2 workers, and the same runs made one by one without Dask."""
    folder = tmp_path_factory.mktemp("campaign")
    path = write_campaign(folder, SMALL_CAMPAIGN, "small")
    assert campaign_cli(path, "--workers", 2, "--results", folder / "dask", "--no-figures") == 0
    c = cmp.load_campaign(path)
    records = [cmp.run_one(s) for s in cmp.plan(c, infos)]
    (folder / "one_by_one.csv").write_text(report.csv_text(c, records))
    return folder, path


def test_dask_runs_equal_the_runs_made_one_by_one(two_workers):
    folder, _ = two_workers
    dask_rows = rows_without_wall(folder / "dask" / "small" / "runs.csv")
    plain_rows = rows_without_wall(folder / "one_by_one.csv")
    assert len(dask_rows) == 4
    assert list(dask_rows[0]) == list(plain_rows[0])
    assert list(dask_rows[0])[:7] == ["run", "seed", "status", "message", "time_of_failure",
                                     "plant.m", "vehicle.rho0"]
    for a, b in zip(dask_rows, plain_rows):
        for column in a:
            assert a[column] == b[column], (a["run"], column)   # repr-exact numbers
    assert all(r["status"] == "completed" for r in dask_rows)
    s = json.loads((folder / "dask" / "small" / "summary.json").read_text())
    assert s["runs_done"] == 4 and s["status"]["completed"] == 4
    assert set(s["metrics"]["max_abs_alpha_rad"]) >= {"p5", "p50", "p95", "max"}
    assert s["worst_run"]["run"] in range(4)


def test_same_runs_csv_whatever_the_worker_count(two_workers):
    folder, path = two_workers
    assert campaign_cli(path, "--workers", 1, "--results", folder / "one", "--no-figures") == 0
    assert rows_without_wall(folder / "one" / "small" / "runs.csv") == \
        rows_without_wall(folder / "dask" / "small" / "runs.csv")


@pytest.mark.dask
def test_failed_runs_are_results(tmp_path, built_fmus):
    path = write_campaign(tmp_path, FAILING, "failing")
    assert campaign_cli(path, "--workers", 2, "--results", tmp_path) == 0
    rows = {int(r["run"]): r for r in report.read_runs_csv(tmp_path / "failing" / "runs.csv")}
    assert len(rows) == 4
    assert rows[0]["status"] == "completed"
    for i in (1, 2):
        r = rows[i]
        assert r["status"] == "failed", r
        assert "plant" in r["message"] and "fmi2DoStep" in r["message"]
        assert 0.0 < float(r["time_of_failure"]) < 10.0
        assert float(r["plant.ce"]) < 0.9 * 0.0292
        assert all(r[f"{c} pass"] == "0" for c in ("velocity within 50 ft/s of V_d", "altitude within 160 ft of the filtered command"))
    s = json.loads((tmp_path / "failing" / "summary.json").read_text())
    assert s["status"]["failed"] >= 2 and s["worst_run"]["status"] == "failed"
    assert s["pass_rate"]["all"] <= 0.5
    assert (tmp_path / "failing" / "figure_envelope.png").stat().st_size > 10_000


def test_interrupted_campaign_resumes_with_the_missing_runs(tmp_path, two_workers, monkeypatch):
    from tooling import campaign as driver

    folder, path = two_workers
    update = driver.Progress.update

    def interrupt_after_two(self, record=None, force=False):
        update(self, record, force)
        if record is not None and self.done == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(driver.Progress, "update", interrupt_after_two)
    assert campaign_cli(path, "--workers", 2, "--results", tmp_path, "--no-figures") == 130
    kept = report.read_runs_csv(tmp_path / "small" / "runs.csv")
    assert len(kept) == 2
    monkeypatch.setattr(driver.Progress, "update", update)
    assert campaign_cli(path, "--workers", 2, "--results", tmp_path, "--no-figures", "--resume") == 0
    s = json.loads((tmp_path / "small" / "summary.json").read_text())
    assert s["runs_this_execution"] == 2 and s["runs_done"] == 4
    assert rows_without_wall(tmp_path / "small" / "runs.csv") == \
        rows_without_wall(folder / "dask" / "small" / "runs.csv")
    # a changed campaign file is not resumed
    path2 = tmp_path / "small.toml"
    path2.write_text(path.read_text().replace("seed = 11", "seed = 12"))
    assert campaign_cli(path2, "--workers", 1, "--results", tmp_path, "--resume") == 2


def test_existing_cluster_without_the_project(tmp_path, two_workers):
    """``--scheduler``: a hand-started scheduler and two workers of one nanny
    process each, in a folder without the project and without PYTHONPATH, get the
    code and the FMUs from the client; a second campaign uploads nothing again
    (the scheduler's plugins stay as they are), the workers' profiler is
    stopped, and each nanny extracts the packages into a folder of its own."""
    import os
    import socket
    import subprocess
    import sys

    folder, path = two_workers
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker",
                                       address, "--nworkers", "2", "--nthreads", "1",
                                       "--no-dashboard",
                                       "--local-directory", str(tmp_path / "worker")],
                                      cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        from distributed import Client

        def plugins():
            def names(dask_scheduler=None):
                return [sorted(dask_scheduler.worker_plugins),
                        sorted(dask_scheduler.nanny_plugins), sorted(dask_scheduler.plugins)]
            with Client(address, timeout="30s") as client:
                return client.run_on_scheduler(names)

        def workers():
            def inside(dask_worker=None):
                import cosim
                return (sorted(dask_worker.periodic_callbacks),
                        str(Path(cosim.__file__).parent.parent))
            with Client(address, timeout="30s") as client:
                return list(client.run(inside).values())

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=120)   # two processes to start on a loaded machine
        for results in ("remote", "again"):
            assert campaign_cli(path, "--scheduler", address, "--results", tmp_path / results,
                       "--no-figures") == 0
            assert rows_without_wall(tmp_path / results / "small" / "runs.csv") == \
                rows_without_wall(folder / "dask" / "small" / "runs.csv")
            if results == "remote":
                first = plugins()
        assert plugins() == first
        (a, folder_a), (b, folder_b) = workers()
        assert not {"profile", "profile-cycle"} & set(a + b)
        assert folder_a != folder_b
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_two_axis_sweep_grid_and_report(tmp_path, infos):
    path = campaign_file(tmp_path, SWEEP + '[[sweep.axes]]\ntargets = ["step.command", '
                         '"step.outer"]\nfrom = 0.02\nto = 0.05\ncount = 2\n',
                         axis='target = "inner.k"\nvalues = [0.01, 0.03]')
    c = cmp.load_campaign(path)
    specs = cmp.plan(c, infos)
    assert c.columns == ["inner.k", "step.command", "step.outer"]
    assert [tuple(s.values.values()) for s in specs] == [
        (0.01, 0.02, 0.02), (0.01, 0.05, 0.05), (0.03, 0.02, 0.02), (0.03, 0.05, 0.05)]
    assert specs[3].scenario.parameters["inner"]["k"] == 0.03
    assert specs[3].scenario.steps == {"command": 0.05, "outer": 0.05, "inner": 0.01, "plant": 0.01}
    assert specs[0].seed is None
    records = [cmp.run_one(s) for s in specs]
    assert all(r["status"] == "completed" for r in records), [r["message"] for r in records]
    s = report.write_all(c, records, tmp_path / "out", len(specs), {})
    assert s["kind"] == "sweep" and s["runs_done"] == 4
    for name in ("runs.csv", "summary.json", "figure_sweep.png", "figure_trajectories.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0
    rows = report.read_runs_csv(tmp_path / "out" / "runs.csv")
    assert [r["step.outer"] for r in rows] == ["0.02", "0.05", "0.02", "0.05"]

"""Campaigns never lose results and never run unbounded (issue 23, items 1-6 and
the progress line of 16): a folder that cannot be written, a disk that fills,
a rerun without ``--resume``, two campaigns into one folder, run limits,
grid and plan sizes, truncations that leave no mass, Ctrl-C in a terminal.

The Dask runs are 2 runs of 10 s (the 200 000-run campaign of the Ctrl-C test
is interrupted after its first run).
"""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import campaigns as cmp
from campaigns import report as report
from study.scenario import ScenarioError
from tooling import campaign as driver

from faults import disk_fills, read_only
from helpers import ROOT, campaign_cli, campaign_file, one_error_line, rows_without_wall, write_campaign

TWO = """\
name = "{name}"
description = "2 runs of 10 s"
scenario = "paper_square_wave"
stop_time = 10.0
trajectory_interval = 0.5

[monte_carlo]
runs = 2
seed = 11

[[monte_carlo.dispersions]]
target = "plant.m"
distribution = "uniform"
half_width = 0.03

[[monte_carlo.dispersions]]
target = "vehicle.rho0"
distribution = "normal"
sigma = 0.02
truncate = 3.0
apply_to = "both"
"""


def must_not_start(*args, **kwargs):
    raise AssertionError("a cluster was started")


@pytest.fixture(scope="module")
def finished(tmp_path_factory, built_fmus):
    """A finished 2-run campaign: (campaign file, results root)."""
    folder = tmp_path_factory.mktemp("finished")
    path = write_campaign(folder, TWO, "two")
    assert campaign_cli(path, "--workers", 2, "--results", folder / "results", "--no-figures") == 0
    return path, folder / "results"


def outputs(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


# ---------------------------------------------------------------------------
# 1. A folder that cannot be written, a disk that fills


def test_a_campaign_into_a_read_only_folder_is_refused_before_anything_runs(
        tmp_path, monkeypatch, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    monkeypatch.setattr(driver, "start_cluster", must_not_start)
    read_only(monkeypatch, ro)
    assert campaign_cli(write_campaign(tmp_path, TWO, "two"), "--results", ro) == 2
    line = one_error_line(capsys.readouterr().err)
    assert f"{ro / 'two'}: cannot write results there (Read-only file system)" in line, line


def test_a_disk_full_at_the_outputs_keeps_the_previous_ones_and_the_journal(
        finished, monkeypatch, capsys):
    path, root = finished
    folder = root / "two"
    before = outputs(folder)
    assert len(before["runs.csv"]) > 500
    capsys.readouterr()
    disk_fills(monkeypatch, {"runs.csv"}, room=100)
    # every run is done: --resume only writes the outputs again
    assert campaign_cli(path, "--results", root, "--no-figures", "--resume") == 1
    line = one_error_line(capsys.readouterr().err)
    assert f"cannot write the outputs into {folder} (No space left on device)" in line \
        and "2 of 2 runs are kept in" in line, line
    assert outputs(folder) == before                    # never a truncated or 0-byte runs.csv
    assert [p.name for p in folder.iterdir() if p.name.startswith(".")] == []
    rows = rows_without_wall(folder / "runs.csv")
    monkeypatch.undo()
    assert campaign_cli(path, "--results", root, "--no-figures", "--resume") == 0
    assert rows_without_wall(folder / "runs.csv") == rows


def test_a_disk_full_at_the_journal_stops_with_one_line_and_resumes(tmp_path, finished,
                                                                     monkeypatch, capsys):
    path, root = finished
    disk_fills(monkeypatch, {"journal.jsonl"}, room=0)
    assert campaign_cli(path, "--workers", 1, "--results", tmp_path, "--no-figures") == 1
    err = capsys.readouterr().err
    line = one_error_line(err)
    assert "journal.jsonl (No space left on device)" in line and "--resume" in line, line
    monkeypatch.undo()
    assert campaign_cli(path, "--workers", 1, "--results", tmp_path, "--no-figures", "--resume") == 0
    assert rows_without_wall(tmp_path / "two" / "runs.csv") == \
        rows_without_wall(root / "two" / "runs.csv")


def test_a_campaign_refused_by_its_plan_leaves_no_folder_behind(tmp_path, built_fmus, capsys):
    path = write_campaign(tmp_path, TWO.replace('"plant.m"', '"plant.mass"'), "two")
    assert campaign_cli(path, "--results", tmp_path / "out") == 2
    assert "no parameter 'mass'" in one_error_line(capsys.readouterr().err)
    assert list((tmp_path / "out").iterdir()) == []


# ---------------------------------------------------------------------------
# 2. A rerun without --resume deletes nothing


def test_a_rerun_that_cannot_start_leaves_the_finished_campaign_untouched(finished, monkeypatch,
                                                                          capsys):
    path, root = finished
    before = outputs(root / "two")

    def unreachable(workers=None, scheduler=None):
        raise OSError(f"Timed out trying to connect to {scheduler} after 30 s")

    monkeypatch.setattr(driver, "start_cluster", unreachable)
    assert campaign_cli(path, "--scheduler", "tcp://127.0.0.1:1", "--results", root) == 2
    assert "cannot reach the Dask scheduler" in one_error_line(capsys.readouterr().err)
    assert outputs(root / "two") == before


def test_a_rerun_moves_the_previous_outputs_aside_and_takes_over_a_stale_lock(
        tmp_path, finished, capsys):
    path, root = finished
    import shutil
    shutil.copytree(root / "two", tmp_path / "two")
    before = outputs(tmp_path / "two")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / "two" / driver.LOCK).write_text(json.dumps(
        {"pid": dead.pid, "host": socket.gethostname(), "started": "yesterday"}))
    capsys.readouterr()
    assert campaign_cli(path, "--workers", 2, "--results", tmp_path, "--no-figures") == 0
    captured = capsys.readouterr()
    assert f"taking over the lock of pid {dead.pid} on {socket.gethostname()}" in captured.err
    (previous,) = [p for p in (tmp_path / "two").iterdir() if p.is_dir()]
    assert re.fullmatch(r"previous-\d{8}T\d{6}Z", previous.name)
    assert f"the previous outputs of two/ are in two/{previous.name}/" in captured.out
    assert outputs(previous) == {k: v for k, v in before.items() if k != driver.LOCK}
    assert rows_without_wall(tmp_path / "two" / "runs.csv") == \
        rows_without_wall(previous / "runs.csv")
    assert not (tmp_path / "two" / driver.LOCK).exists()      # released


# ---------------------------------------------------------------------------
# 3. One campaign per folder at a time


def test_a_second_campaign_into_a_locked_folder_is_refused(tmp_path, monkeypatch, capsys):
    path = write_campaign(tmp_path, TWO, "two")
    monkeypatch.setattr(driver, "start_cluster", must_not_start)
    (tmp_path / "two").mkdir()
    with driver.FolderLock(tmp_path / "two"):
        assert campaign_cli(path, "--results", tmp_path) == 2
        line = one_error_line(capsys.readouterr().err)
        assert f"another campaign is writing there (pid {os.getpid()} on " \
               f"{socket.gethostname()}" in line, line
        assert (tmp_path / "two" / driver.LOCK).exists()
    assert not (tmp_path / "two" / driver.LOCK).exists()


def test_without_flock_the_pid_and_host_decide(tmp_path, monkeypatch):
    import errno
    import fcntl

    def no_flock(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_flock)
    folder = tmp_path / "c"
    folder.mkdir()
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    try:
        for owner, refused in (({"pid": alive.pid, "host": socket.gethostname()}, True),
                               ({"pid": 1234, "host": "another-host"}, True),
                               ({"pid": dead.pid, "host": socket.gethostname()}, False)):
            (folder / driver.LOCK).write_text(json.dumps(owner))
            lock = driver.FolderLock(folder)
            if refused:
                with pytest.raises(RuntimeError, match=f"pid {owner['pid']} on {owner['host']}"):
                    lock.acquire()
            else:
                lock.acquire()
                assert lock.taken_over["pid"] == dead.pid
                assert json.loads((folder / driver.LOCK).read_text())["pid"] == os.getpid()
                lock.release()
    finally:
        alive.kill()
        alive.wait()


# ---------------------------------------------------------------------------
# 4. Run limits, sizes, a lazy plan


MC = ('[monte_carlo]\nruns = 2\nseed = 1\n[[monte_carlo.dispersions]]\ntarget = "plant.m"\n'
      'distribution = "uniform"\nhalf_width = 0.01\n')


@pytest.mark.parametrize("body,key,words", [
    ("stop_time = 1e9\n" + MC, "stop_time", "1e+11 base steps of 0.01 s, above the limit"),
    ('stop_time = 10.0\n[sweep]\n[[sweep.axes]]\ntargets = ["step.command", "step.outer", '
     '"step.inner", "step.plant"]\nvalues = [0.01, 1e-7]\n', "sweep.axes[0]",
     "1e+08 base steps of 1e-07 s, above the limit"),
    ('stop_time = 10.0\n[sweep]\n[[sweep.axes]]\ntarget = "inner.k"\nfrom = 0.01\nto = 0.1\n'
     'count = 1000001\n', "sweep.axes[0].count", "1000001 values, above the limit of 1e+06"),
    ('stop_time = 10.0\n[sweep]\n[[sweep.axes]]\ntarget = "inner.k"\nfrom = 0.01\nto = 0.1\n'
     'count = 1001\n[[sweep.axes]]\ntarget = "outer.k_V"\nfrom = 0.01\nto = 0.1\ncount = 1000\n',
     "sweep.axes", "the grid of 1001 x 1000 = 1001000 runs is above the limit of 1e+06"),
], ids=["stop_time", "step", "count", "grid"])
def test_campaign_runs_pass_the_scenario_limits_and_sizes_are_bounded(tmp_path, body, key,
                                                                      words):
    with pytest.raises(ScenarioError) as info:
        cmp.load_campaign(campaign_file(tmp_path, body))
    assert info.value.key == key and words in str(info.value), str(info.value)
    assert "\n" not in str(info.value)


def test_a_shorter_run_must_keep_the_base_scenarios_events_inside_it(tmp_path):
    with pytest.raises(ScenarioError) as info:
        cmp.load_campaign(campaign_file(tmp_path, "stop_time = 50.0\n" + MC,
                                        scenario="elevator_effectiveness_loss"))
    assert info.value.key == "stop_time" and "events[0].time: 60 s is outside the run" \
        in str(info.value), str(info.value)


def test_runs_beyond_the_limit_are_refused(tmp_path, infos):
    c = cmp.load_campaign(campaign_file(tmp_path, "stop_time = 10.0\n" + MC))
    with pytest.raises(ScenarioError, match=r"--runs 1000001: expected an integer in \[1, "):
        cmp.plan(c, infos, runs=cmp.MAX_RUNS + 1)


def test_the_plan_is_lazy_its_runs_the_same(tmp_path, infos):
    c = cmp.load_campaign("xu_uncertainty")
    tracemalloc.start()
    try:
        small = cmp.plan(c, infos, runs=20_000)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2_000_000, peak            # nothing per run is held (20 000 specs: ~60 MB)
    full = cmp.plan(c, infos, runs=cmp.MAX_RUNS)
    assert len(full) == cmp.MAX_RUNS
    assert [s.values for s in full[:3]] == [s.values for s in small[:3]] == \
        [s.values for s in cmp.plan(c, infos, runs=3)]
    last = full[-1]
    assert last.index == cmp.MAX_RUNS - 1 and last.seed == cmp.run_seed(c.seed, last.index)
    with pytest.raises(IndexError):
        full[cmp.MAX_RUNS]
    # a sweep's grid point i is itertools.product's i-th
    sweep = cmp.load_campaign("outer_step_sweep")
    import itertools
    grid = list(itertools.product(*(a.values for a in sweep.axes)))
    specs = cmp.plan(sweep, infos)
    assert [tuple(dict.fromkeys(s.values.values())) for s in specs] == \
        [tuple(dict.fromkeys(g)) for g in grid]


def test_an_unbounded_draw_is_still_checked_run_by_run_before_anything_runs(tmp_path, infos):
    # sigma 0.5 without truncate: about 2 % of the draws take plant.m below its minimum
    c = cmp.load_campaign(campaign_file(tmp_path, "stop_time = 10.0\n" + MC.replace(
        'distribution = "uniform"\nhalf_width = 0.01', 'distribution = "normal"\nsigma = 0.5')
        .replace("runs = 2", "runs = 400")))
    with pytest.raises(ScenarioError) as info:
        cmp.plan(c, infos)
    assert info.value.key == "monte_carlo.dispersions[0]"
    assert re.search(r": run \d+: plant\.m = -?[0-9.e+-]+ slug is below the minimum",
                     str(info.value)), str(info.value)


# ---------------------------------------------------------------------------
# 5. Truncated normal dispersions


@pytest.mark.parametrize("truncate,refused", [(1e-300, True), (0.0125, True), (0.0126, False),
                                              (3.0, False)])
def test_a_truncation_that_keeps_almost_no_mass_is_refused(tmp_path, truncate, refused):
    path = write_campaign(tmp_path, TWO.replace("truncate = 3.0", f"truncate = {truncate!r}"), "two")
    if not refused:
        assert cmp.load_campaign(path).dispersions[1].truncate == truncate
        return
    with pytest.raises(ScenarioError) as info:
        cmp.load_campaign(path)
    assert info.value.key == "monte_carlo.dispersions[1].truncate"
    assert "of the normal's probability" in str(info.value) and "give at least 0.01253" \
        in str(info.value), str(info.value)


def test_truncated_draws_are_the_rejection_samplers(tmp_path, infos):
    c = cmp.load_campaign(write_campaign(tmp_path, TWO.replace("truncate = 3.0", "truncate = 0.5")
                                         .replace("runs = 2", "runs = 50"), "two"))
    nominal = float(infos["plant"].variables["rho0"].start)
    for s in cmp.plan(c, infos):
        rng = np.random.default_rng(s.seed)
        rng.uniform(-0.03, 0.03)                 # plant.m's draw comes first
        while True:
            x = rng.normal(0.0, 0.02)
            if abs(x) <= 0.5 * 0.02:
                break
        assert s.values["vehicle.rho0"] == nominal * (1 + x)


# ---------------------------------------------------------------------------
# 6. Ctrl-C in a terminal; 16. the progress line and --help


@pytest.mark.dask
def test_ctrl_c_in_a_terminal_is_one_line_and_exit_130(tmp_path, built_fmus):
    """SIGINT to the whole process group, as a terminal sends it, during a campaign
    of 200 000 runs (which also shows that it starts at once: the runs are
    submitted as workers free up)."""
    path = write_campaign(tmp_path, TWO, "two")
    proc = subprocess.Popen([sys.executable, str(ROOT / "build.py"), "campaign", str(path),
                             "--runs", "200000", "--workers", "2", "--no-build", "--no-figures",
                             "--results", str(tmp_path)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    journal = tmp_path / "two" / "journal.jsonl"
    try:
        deadline = time.monotonic() + 240
        while not (journal.exists() and journal.read_text().count("\n") >= 1):
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, (out, err)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert all(re.fullmatch(r"  \d+/200000 runs, \d+ not completed, .*", line)
               for line in err.splitlines()), err        # progress lines only
    kept = re.fullmatch(r"  interrupted: (\d+) of 200000 runs kept; continue with --resume",
                        out.splitlines()[-1])
    assert kept, out
    assert 1 <= int(kept.group(1)) == len(report.read_runs_csv(tmp_path / "two" / "runs.csv"))


def test_progress_estimates_from_the_runs_each_worker_completed(capsys):
    p = driver.Progress(total=10, done=0, quiet=False, workers=2)
    assert p.estimate() is None and p.line().endswith("estimating time left")
    p.update({"status": "completed", "wall_s": 3.0})
    assert p.estimate() is None and "1/10 runs" in p.line()
    p.update({"status": "failed", "wall_s": 1.0})
    rate, left = p.estimate()
    assert rate == 2 * 60 / 2.0 and left == 4 * 2.0        # 8 left on 2 workers, 2 s each
    assert p.line() == "  2/10 runs, 1 not completed,  60.0 runs/min, 00:08 left"
    p.update({"status": "error", "wall_s": 0.0})           # a run that never ran: no time
    assert p.estimate() == (60.0, 4 * 2.0)


def test_campaign_help_says_where_results_go(capsys):
    from tooling.cli import main
    with pytest.raises(SystemExit):
        main(["campaign", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "./results" not in text
    assert "results/<campaign>/ in the project folder, which is used whatever the current " \
           "folder" in text
    assert "previous-<UTC time>/" in text and "campaign.lock" in text


def test_the_tornado_record_of_distributeds_cancel_race_is_dropped_and_no_other():
    """A Ctrl-C during a client call can make distributed's sync() cancel callback
    raise NameError on the event loop thread, logged by tornado with a traceback
    (seen once in a CI run of the test above); the filter start_cluster installs
    drops exactly that record."""
    import logging

    from tooling import campaign as tc

    race = logging.LogRecord("tornado.application", logging.ERROR, __file__, 1,
                             "Exception in callback functools.partial(<function sync.<locals>.cancel "
                             "at 0x7f>)", None, None)
    other = logging.LogRecord("tornado.application", logging.ERROR, __file__, 1,
                              "Exception in callback functools.partial(<function other at 0x7f>)",
                              None, None)
    kept = tc._CancelRaceFilter()
    assert not kept.filter(race) and kept.filter(other)

"""The campaign engine around the runs: the runtime the workers run,
Dask's housekeeping, one upload per build, results fetched in batches, --runtime.

The Dask tests use 10 s runs of the paper scenario (``stop_time``), as
``tests/campaigns/test_campaign.py``; the hand-started cluster is in
``tests/campaigns/test_campaign.py::test_existing_cluster_without_the_project``.
"""

import json

import pytest

import campaigns as cmp
from campaigns import report as report

from helpers import SMALL_CAMPAIGN, campaign_cli, rows_without_wall, write_campaign


@pytest.fixture(scope="module")
def direct_campaign(tmp_path_factory, built_fmus):
    """The 4-run campaign with --direct on 2 local workers, counting the driver's
    one-at-a-time result fetches and thread-count requests while it runs."""
    import distributed

    folder = tmp_path_factory.mktemp("engine")
    path = write_campaign(folder, SMALL_CAMPAIGN, "small")
    calls = {"result": 0, "nthreads": 0}
    result, nthreads = distributed.Future.result, distributed.Client.nthreads

    def counted_result(self, *a, **k):
        calls["result"] += 1
        return result(self, *a, **k)

    def counted_nthreads(self, *a, **k):
        calls["nthreads"] += 1
        return nthreads(self, *a, **k)

    mp = pytest.MonkeyPatch()
    mp.setattr(distributed.Future, "result", counted_result)
    mp.setattr(distributed.Client, "nthreads", counted_nthreads)
    try:
        code = campaign_cli(path, "--workers", 2, "--results", folder, "--no-figures", "--direct")
    finally:
        mp.undo()
    assert code == 0
    return folder / "small", path, calls


@pytest.mark.dask
def test_direct_workers_run_the_compiled_runtime_bit_for_bit(direct_campaign, infos):
    from tooling.campaign import fmus_runtime

    out, path, _ = direct_campaign
    build = fmus_runtime()
    journal = [json.loads(line) for line in (out / "journal.jsonl").read_text().splitlines()]
    assert {r["runtime"] for r in journal} == {build}, "the workers ran another runtime"
    s = json.loads((out / "summary.json").read_text())
    assert s["runtime"] == {"build": build, "ran": {build: 4}}
    assert json.loads((out / "campaign.json").read_text())["runtime"] == build
    # this process imported the source tree (conftest): the interpreted direct loop
    c = cmp.for_direct_loop(cmp.load_campaign(path))
    here = [cmp.run_one(spec, direct=True) for spec in cmp.plan(c, infos)]
    assert {r["runtime"] for r in here} == {"python"}
    (out.parent / "here.csv").write_text(report.csv_text(c, here))
    assert rows_without_wall(out / "runs.csv") == \
        rows_without_wall(out.parent / "here.csv")


@pytest.mark.dask
def test_results_are_fetched_in_batches(direct_campaign):
    _, _, calls = direct_campaign
    assert calls["result"] == 0          # no blocking fetch per result in the driver's loop
    assert calls["nthreads"] <= 2        # the window's thread count: not asked per result


@pytest.mark.dask
def test_housekeeping_of_the_local_cluster_and_the_driver(built_fmus):
    from tooling import campaign as driver

    def callbacks(dask_worker=None, dask_scheduler=None):
        server = dask_worker or dask_scheduler
        return {k: pc.callback_time for k, pc in server.periodic_callbacks.items()}

    async def heartbeat_after_one(dask_worker=None, expected=None):
        import asyncio
        import time
        pc = dask_worker.periodic_callbacks["heartbeat"]
        deadline = time.monotonic() + 60       # a loaded machine: the first one can be late
        while pc.callback_time != expected and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        return pc.callback_time

    client, cluster = driver.start_cluster(1)
    try:
        (worker,) = client.run(callbacks).values()
        scheduler = client.run_on_scheduler(callbacks)
        nanny = {k: pc.callback_time for k, pc in
                 next(iter(cluster.workers.values())).periodic_callbacks.items()}
        (heartbeat,) = client.run(heartbeat_after_one,
                                   expected=1000 * driver.HEARTBEAT_S).values()
    finally:
        driver.close_quietly(client, cluster)
    assert "profile" not in worker and "profile-cycle" not in worker
    for where in (worker, scheduler, nanny):
        assert where["tick"] == 1000 and where["monitor"] == 5000, where
    assert worker["memory_monitor"] == 1000 and nanny["memory_monitor"] == 1000
    # the worker heartbeats every HEARTBEAT_S once the scheduler answered one heartbeat
    assert heartbeat == 1000 * driver.HEARTBEAT_S, heartbeat


class FakeScheduler:
    """The part of a Dask scheduler :func:`campaigns.cluster.slow_heartbeats` uses."""

    def __init__(self, interval):
        self.calls = []
        self.handlers = {"heartbeat_worker": self.heartbeat_worker}
        self.interval = interval

    def heartbeat_worker(self, **message):
        self.calls.append(message)
        return {"status": "OK", "heartbeat-interval": self.interval}


def test_slow_heartbeats_raise_the_schedulers_answer_and_keep_a_longer_one():
    from campaigns.cluster import HEARTBEAT_S, slow_heartbeats

    s = FakeScheduler(0.5)
    assert slow_heartbeats(s)
    assert s.handlers["heartbeat_worker"](address="tcp://w:1", metrics={}) == \
        {"status": "OK", "heartbeat-interval": HEARTBEAT_S}
    assert s.calls == [{"address": "tcp://w:1", "metrics": {}}]   # the scheduler still sees it
    s = FakeScheduler(6.0)          # Dask's own answer for 1,000 workers
    slow_heartbeats(s)
    assert s.handlers["heartbeat_worker"](address="a")["heartbeat-interval"] == 6.0
    s.handlers = {}                 # another version of Dask: nothing changed
    assert not slow_heartbeats(s) and s.handlers == {}


def test_tasks_carry_about_two_seconds_of_runs_and_shrink_at_the_end():
    from campaigns.driver import BATCH_CPU_S, BATCH_MAX, batch_size

    assert batch_size(None, 1000, 2) == 1            # the cost of a run is not known yet
    assert batch_size(0.25, 1000, 2) == int(BATCH_CPU_S / 0.25) == 8
    assert batch_size(0.001, 10**6, 2) == BATCH_MAX
    assert batch_size(5.0, 1000, 2) == 1             # a long run goes alone
    assert batch_size(0.25, 12, 2) == 3              # the last runs: shared over the window
    assert batch_size(0.25, 3, 2) == 1
    assert batch_size(0.25, 1, 128) == 1


SHORT = """\
name = "short"
description = "14 runs of 1 s: more runs than the first window"
scenario = "paper_square_wave"
stop_time = 1.0
trajectory_interval = 0.5

[monte_carlo]
runs = 14
seed = 5

[[monte_carlo.dispersions]]
target = "plant.m"
distribution = "uniform"
half_width = 0.03
"""


@pytest.mark.dask
def test_tasks_of_several_runs_give_the_runs_made_one_by_one(tmp_path, infos, monkeypatch):
    """Once a run's cost is known, a task carries several runs: fewer tasks than
    runs, and the same runs.csv as the runs made one by one; every record says
    the CPU its run took."""
    import distributed

    path = tmp_path / "short.toml"
    path.write_text(SHORT)
    sizes = []
    submit = distributed.Client.submit

    def counted(self, func, *args, **kwargs):
        sizes.append(len(args[0]))
        return submit(self, func, *args, **kwargs)

    monkeypatch.setattr(distributed.Client, "submit", counted)
    assert campaign_cli(path, "--workers", 1, "--results", tmp_path, "--no-figures") == 0
    monkeypatch.undo()
    assert sum(sizes) == 14 and len(sizes) < 14 and max(sizes) > 1, sizes
    assert sizes[:2] == [1, 1]           # the first window: one run each
    journal = [json.loads(line) for line in
               (tmp_path / "short" / "journal.jsonl").read_text().splitlines()]
    assert sorted(r["run"] for r in journal) == list(range(14))
    assert all(r["cpu_s"] > 0 for r in journal)
    c = cmp.load_campaign(path)
    here = [cmp.run_one(spec) for spec in cmp.plan(c, infos)]
    (tmp_path / "here.csv").write_text(report.csv_text(c, here))
    assert rows_without_wall(tmp_path / "short" / "runs.csv") == \
        rows_without_wall(tmp_path / "here.csv")


def test_campaign_takes_runtime_and_says_when_it_rebuilds_another(tmp_path, built_fmus,
                                                                  monkeypatch, capsys):
    from study.runner import FMU_DIR
    from study.scenario import ScenarioError
    from tooling import build, campaign as driver

    path = write_campaign(tmp_path, SMALL_CAMPAIGN, "small")
    found = driver.fmus_runtime()
    other = {"compiled": "python", "python": "compiled"}[found]
    assert campaign_cli(path, "--runtime", other, "--results", tmp_path) == 2   # --no-build
    err = capsys.readouterr().err.strip()
    assert err == (f"error: --runtime {other} --no-build: the FMUs in {FMU_DIR} are a "
                   f"{found} build; run without --no-build to rebuild them, or with "
                   f"--runtime {found}")

    # without --no-build: the build is asked for the runtime, and a change is said
    asked = []
    kinds = iter([other, found])
    monkeypatch.setattr(build, "build_all", lambda **k: asked.append(k["runtime"]))
    monkeypatch.setattr(driver, "fmus_runtime", lambda: next(kinds))

    def stop(*a, **k):
        raise ScenarioError(path, "scenario", "stopped here by the test")

    monkeypatch.setattr("study.runner.prepare", stop)
    assert campaign_cli(path, "--runtime", found, "--results", tmp_path, build=True) == 2
    assert asked == [found]
    err = capsys.readouterr().err
    assert f"the {other}-runtime FMUs there were rebuilt with the {found} runtime" in err

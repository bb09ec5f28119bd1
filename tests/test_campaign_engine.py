"""The campaign engine around the runs: the runtime the workers run,
Dask's housekeeping, one upload per build, results fetched in batches, --runtime.

The Dask tests use 10 s runs of the paper scenario (``stop_time``), as
``tests/test_campaign.py``; the hand-started cluster is in
``tests/test_campaign.py::test_existing_cluster_without_the_project``.
"""

import json
from pathlib import Path

import pytest

import campaigns as cmp
from campaigns import report as report

from test_campaign import SMALL  # the 4-run campaign file those tests use


def cli(*args) -> int:
    from tooling.cli import main
    return main(["campaign", *map(str, args), "--quiet"])


def rows_without_wall(rows: list[dict]) -> list[dict]:
    for r in rows:
        for c in report.WALL_COLUMNS:
            r.pop(c)
    return rows


@pytest.fixture(scope="module")
def direct_campaign(tmp_path_factory, built_fmus):
    """The 4-run campaign with --direct on 2 local workers, counting the driver's
    one-at-a-time result fetches and thread-count requests while it runs."""
    import distributed

    folder = tmp_path_factory.mktemp("engine")
    path = folder / "small.toml"
    path.write_text(SMALL.format(name="small"))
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
        code = cli(path, "--workers", 2, "--results", folder, "--no-figures", "--no-build",
                   "--direct")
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
    assert rows_without_wall(report.read_runs_csv(out / "runs.csv")) == \
        rows_without_wall(report.read_runs_csv(out.parent / "here.csv"))


@pytest.mark.dask
def test_results_are_fetched_in_batches(direct_campaign):
    _, _, calls = direct_campaign
    assert calls["result"] == 0          # no blocking fetch per result in the driver's loop
    assert calls["nthreads"] <= 2        # the window's thread count: not asked per result


@pytest.fixture(scope="module")
def infos(built_fmus):
    from study.runner import prepare
    from study.scenario import load_scenario
    return prepare(load_scenario("paper_square_wave")).infos


@pytest.mark.dask
def test_housekeeping_of_the_local_cluster_and_the_driver(built_fmus):
    from tooling import campaign as driver

    def callbacks(dask_worker=None, dask_scheduler=None):
        server = dask_worker or dask_scheduler
        return {k: pc.callback_time for k, pc in server.periodic_callbacks.items()}

    client, cluster = driver.start_cluster(1)
    try:
        (worker,) = client.run(callbacks).values()
        scheduler = client.run_on_scheduler(callbacks)
        nanny = {k: pc.callback_time for k, pc in
                 next(iter(cluster.workers.values())).periodic_callbacks.items()}
    finally:
        driver.close_quietly(client, cluster)
    assert "profile" not in worker and "profile-cycle" not in worker
    for where in (worker, scheduler, nanny):
        assert where["tick"] == 1000 and where["monitor"] == 5000, where
    assert worker["memory_monitor"] == 1000 and nanny["memory_monitor"] == 1000


def test_campaign_takes_runtime_and_says_when_it_rebuilds_another(tmp_path, built_fmus,
                                                                  monkeypatch, capsys):
    from study.runner import FMU_DIR
    from study.scenario import ScenarioError
    from tooling import build, campaign as driver

    path = tmp_path / "small.toml"
    path.write_text(SMALL.format(name="small"))
    found = driver.fmus_runtime()
    other = {"compiled": "python", "python": "compiled"}[found]
    assert cli(path, "--runtime", other, "--no-build", "--results", tmp_path) == 2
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
    assert cli(path, "--runtime", found, "--results", tmp_path) == 2
    assert asked == [found]
    err = capsys.readouterr().err
    assert f"the {other}-runtime FMUs there were rebuilt with the {found} runtime" in err

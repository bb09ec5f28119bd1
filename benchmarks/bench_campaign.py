"""Campaign throughput on Dask: runs per minute on 1 and 2 local workers, and what
the engine costs beside the runs, optionally against another checkout, in one run.

    python benchmarks/bench_campaign.py [--runs N] [--full] [--direct] [--before DIR]

Every measurement runs in a child process on a project checkout (this one, and
with ``--before DIR`` also the checkout in DIR, e.g. ``git archive <commit>``
extracted there with this checkout's ``fmus/`` copied in; the two alternate, so
they are measured under the same load):

* **the run alone**: runs 0..2 of ``xu_uncertainty`` (the paper scenario, 200 s,
  through the FMUs, or ``--direct`` the loop without FMI on the compiled runtime
  tree when the FMUs are compiled) one after the other in one process, after a
  first run: CPU seconds and wall seconds per run;
* **on a fresh local cluster of 1 and of 2 workers** (``tooling.campaign``'s
  ``start_cluster``, ``ship``, ``run_campaign``, ``write_outputs``): the first N
  runs (default 8); cluster start and upload, the runs' wall time (runs/min),
  the CPU of the whole (every worker process, ``time.process_time`` through
  ``client.run``, and the driver process: its main thread, which takes the
  results and writes the journal, and its other threads: the scheduler, the
  nannies and the client's event loop) per run against the run alone, the
  driver's CPU per result, the idle cluster's CPU per second (3 s after the
  upload), the figures' time, which runtime the workers ran;
* **the engine per task**: ``--tasks`` runs (default 200) of 1 s (direct loop,
  1 local worker), where the run is next to nothing: the CPU per task of the
  driver's main thread, of its other threads and of the worker, beyond what the
  idle cluster costs in the same time, and the runs/min this allows;
* ``--full``: the whole 200-run campaign through the command (``build.py
  campaign xu_uncertainty --workers 2 --no-build --quiet``, figures included):
  its wall time from the command's start to its end and the CPU of the command
  and every process it started (``RUSAGE_CHILDREN``) per run, against the run
  alone measured again just before (the machine's speed drifts); with ``--before``
  also whether both checkouts' ``runs.csv`` are the same (but the wall column).
  Where the journal has each run's own CPU (``cpu_s``, measured in its worker,
  under the same load as the rest), also the CPU end to end against it.

The machine is shared: read the figures side by side (they are measured in one
run, under the same load).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# argv: root, runs, workers, direct (0/1).  Prints one JSON line.
ON_CLUSTER = r"""
import json, sys, tempfile, time
root, n_runs, workers, direct = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "1"
sys.path.insert(0, root)
from pathlib import Path
import campaigns as cmp
from study import system
from study.runner import FMU_DIR, prepare
from tooling import campaign as driver

def worker_cpu(client):
    return sum(client.run(time.process_time).values())

if __name__ == "__main__":
    campaign = cmp.load_campaign("xu_uncertainty")
    if direct:
        campaign = cmp.for_direct_loop(campaign)
    infos = prepare(campaign.scenario).infos
    specs = cmp.plan(campaign, infos, runs=n_runs)
    build = cmp.build_hashes(FMU_DIR)
    t0 = time.perf_counter()
    client, cluster = driver.start_cluster(workers)
    try:
        driver.ship(client, [FMU_DIR / f"{c.model}.fmu" for c in system.COMPONENTS], remote=False)
        t1 = time.perf_counter()
        w0, p0 = worker_cpu(client), time.process_time()
        time.sleep(3.0)
        w1, p1 = worker_cpu(client), time.process_time()
        idle, idle_driver = (w1 - w0 + p1 - p0) / 3.0, (p1 - p0) / 3.0
        with tempfile.TemporaryDirectory() as folder:
            w0, p0, m0 = worker_cpu(client), time.process_time(), time.thread_time()
            t2 = time.perf_counter()
            records, _ = driver.run_campaign(campaign, specs, Path(folder), client, build, direct)
            t3 = time.perf_counter()
            w1, p1, m1 = worker_cpu(client), time.process_time(), time.thread_time()
            recs = list(records.values())
            t4 = time.perf_counter()
            driver.write_outputs(campaign, recs, Path(folder), len(specs), {}, figures=False)
            t5 = time.perf_counter()
            driver.write_outputs(campaign, recs, Path(folder), len(specs), {}, figures=True)
            t6 = time.perf_counter()
    finally:
        driver.close_quietly(client, cluster)
    n = len(recs)
    print(json.dumps({
        "start_s": t1 - t0, "run_s": t3 - t2, "runs": n,
        "bad": sum(r["status"] != "completed" for r in recs),
        "inside_s": sum(r["wall_s"] for r in recs) / n,
        "workers_cpu": (w1 - w0) / n, "main_cpu": (m1 - m0) / n,
        "other_cpu": ((p1 - p0) - (m1 - m0)) / n, "idle_cpu_per_s": idle,
        "idle_driver_per_s": idle_driver,
        "outputs_s": t5 - t4, "figures_s": (t6 - t5) - (t5 - t4),
        "runtime": sorted({str(r.get("runtime", "not recorded")) for r in recs})}))
"""

# argv: root, tasks.  The engine's cost per task: `tasks` runs of 1 s of the paper
# scenario, direct loop, on 1 local worker (the run is next to nothing).
PER_TASK = r"""
import json, sys, tempfile, time
root, n = sys.argv[1], int(sys.argv[2])
sys.path.insert(0, root)
from pathlib import Path
import campaigns as cmp
from study import system
from study.runner import FMU_DIR, prepare
from tooling import campaign as driver
TEXT = "\n".join(['name = "tasks"', 'description = "1 s runs"',
                  'scenario = "paper_square_wave"', 'stop_time = 1.0',
                  'trajectory_interval = 0.5', '[monte_carlo]', 'runs = %d', 'seed = 1',
                  '[[monte_carlo.dispersions]]', 'target = "plant.m"',
                  'distribution = "uniform"', 'half_width = 0.03', ''])
if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "tasks.toml"
        path.write_text(TEXT % n)
        campaign = cmp.for_direct_loop(cmp.load_campaign(path))
        specs = cmp.plan(campaign, prepare(campaign.scenario).infos)
        build = cmp.build_hashes(FMU_DIR)
        client, cluster = driver.start_cluster(1)
        try:
            driver.ship(client, [FMU_DIR / f"{c.model}.fmu" for c in system.COMPONENTS],
                        remote=False)
            cpu = lambda: sum(client.run(time.process_time).values())
            w0, p0 = cpu(), time.process_time()
            time.sleep(3.0)
            w1, p1 = cpu(), time.process_time()
            idle_w, idle_d = (w1 - w0) / 3.0, (p1 - p0) / 3.0
            w0, p0, m0, t0 = cpu(), time.process_time(), time.thread_time(), time.perf_counter()
            records, _ = driver.run_campaign(campaign, specs, Path(folder), client, build, True)
            w1, p1, m1, t1 = cpu(), time.process_time(), time.thread_time(), time.perf_counter()
        finally:
            driver.close_quietly(client, cluster)
    wall = t1 - t0
    print(json.dumps({"tasks": len(records), "wall": wall,
                      "main": (m1 - m0) / n,
                      "other": ((p1 - p0) - (m1 - m0) - idle_d * wall) / n,
                      "worker": (w1 - w0 - idle_w * wall) / n,
                      "inside": sum(r["wall_s"] for r in records.values()) / n,
                      "bad": sum(r["status"] != "completed" for r in records.values())}))
"""

# argv: root, direct (0/1), runs.  The run alone: one first run, then `runs` runs.
ALONE = r"""
import json, sys, time
root, direct, k = sys.argv[1], sys.argv[2] == "1", int(sys.argv[3])
sys.path.insert(0, root)
if direct:
    from tooling import build, compiled
    if all(build.runtime_kind(s.fmu_path) == "compiled" for s in build.FMU_SOURCES):
        sys.path.insert(0, str(compiled.compiled_tree(log=lambda *_: None)))
import campaigns as cmp
from study.runner import prepare
campaign = cmp.load_campaign("xu_uncertainty")
if direct:
    campaign = cmp.for_direct_loop(campaign)
specs = cmp.plan(campaign, prepare(campaign.scenario).infos, runs=k + 1)
cmp.run_one(specs[0], direct=direct)
c0, t0 = time.process_time(), time.perf_counter()
records = [cmp.run_one(specs[i], direct=direct) for i in range(1, k + 1)]
c1, t1 = time.process_time(), time.perf_counter()
import plant.model
print(json.dumps({"cpu": (c1 - c0) / k, "wall": (t1 - t0) / k,
                  "runtime": "compiled" if plant.model.__file__.endswith(".so") else "python",
                  "bad": sum(r["status"] != "completed" for r in records)}))
"""


def child(script: str, root: Path, *args) -> dict:
    """Run ``script`` in a child process in the checkout ``root`` (its working folder, so
    that ``python -c``'s first ``sys.path`` entry is that checkout too)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([sys.executable, "-c", script, str(root), *map(str, args)], env=env,
                          cwd=root, capture_output=True, text=True)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        raise SystemExit(f"bench_campaign: child failed:\n{done.stderr[-3000:]}")
    return json.loads(lines[-1])


def full_campaign(root: Path, results: Path, direct: bool) -> dict:
    """The 200-run campaign through the command: wall s, CPU s of it and its children."""
    cmd = [sys.executable, str(root / "build.py"), "campaign", "xu_uncertainty", "--workers", "2",
           "--no-build", "--quiet", "--results", str(results)] + (["--direct"] if direct else [])
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, cwd=root, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"bench_campaign: {' '.join(cmd)} exited {done.returncode}:\n"
                         f"{done.stderr[-3000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    s = json.loads((results / "xu_uncertainty" / "summary.json").read_text())
    journal = [json.loads(line) for line in
               (results / "xu_uncertainty" / "journal.jsonl").read_text().splitlines()]
    own = [r["cpu_s"] for r in journal if "cpu_s" in r]    # each run's thread, in its worker
    return {"wall": wall, "cpu": cpu, "runs": s["runs_done"],
            "completed": s["status"]["completed"],
            "own": sum(own) if len(own) == len(journal) else None}


def runs_csv(path: Path) -> list[dict]:
    import csv
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r.pop("wall_s", None)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8, help="runs per cluster measurement (default 8)")
    ap.add_argument("--full", action="store_true", help="also the 200-run campaign on 2 workers")
    ap.add_argument("--direct", action="store_true", help="the loop without FMI")
    ap.add_argument("--tasks", type=int, default=200, metavar="N",
                    help="the engine's cost per task from N runs of 1 s (default 200; 0: skip)")
    ap.add_argument("--before", type=Path, metavar="DIR",
                    help="also measure the checkout in DIR (with its fmus/ built), side by side")
    args = ap.parse_args()
    subprocess.run([sys.executable, str(ROOT / "build.py"), "build"], check=True,
                   capture_output=True)
    roots = {"after": ROOT} if args.before is None else {"before": args.before.resolve(),
                                                        "after": ROOT}
    loop = "direct loop" if args.direct else "FMUs"
    print(f"xu_uncertainty, 200 s runs through the {loop}; {os.cpu_count()} CPUs, load "
          f"average {os.getloadavg()[0]:.2f} at start; "
          + ", ".join(f"{k} = {v}" for k, v in roots.items()))
    alone = child(ALONE, ROOT, int(args.direct), 3)
    print(f"the run alone (runs 1..3 in one process, {alone['runtime']} runtime): "
          f"{alone['cpu']:.3f} s CPU, {alone['wall']:.3f} s wall per run")
    table: dict[str, dict[str, str]] = {}

    def put(row: str, column: str, text: str) -> None:
        table.setdefault(row, {})[column] = text

    for n in (1, 2):
        for name, root in roots.items():
            m = child(ON_CLUSTER, root, args.runs, n, int(args.direct))
            col = f"{n}w {name}"
            cpu = m["workers_cpu"] + m["main_cpu"] + m["other_cpu"]
            put("runs/min (runs only)", col, f"{m['runs'] / m['run_s'] * 60:.1f}")
            put("wall s per run inside a worker", col, f"{m['inside_s']:.3f}")
            put("CPU s per run, whole cluster", col, f"{cpu:.3f}")
            put("  / the run alone", col, f"{cpu / alone['cpu']:.2f}")
            put("  workers' processes", col, f"{m['workers_cpu']:.3f}")
            put("  driver main thread (per result)", col, f"{1000 * m['main_cpu']:.1f} ms")
            put("  driver other threads (scheduler, nannies, loop)", col,
                f"{1000 * m['other_cpu']:.1f} ms")
            per_task = m["other_cpu"] - m["idle_driver_per_s"] * m["run_s"] / m["runs"]
            put("    of which per task, beyond the idle cost", col, f"{1000 * per_task:.1f} ms")
            put("idle cluster CPU per s", col, f"{1000 * m['idle_cpu_per_s']:.0f} ms")
            put("  of which the driver process", col, f"{1000 * m['idle_driver_per_s']:.0f} ms")
            put("cluster start + upload", col, f"{m['start_s']:.2f} s")
            put("runs.csv + summary.json", col, f"{m['outputs_s']:.2f} s")
            put("figures", col, f"{m['figures_s']:.2f} s")
            put("runtime in the workers", col, "/".join(m["runtime"]))
            put("runs not completed", col, str(m["bad"]))
    columns = [f"{n}w {name}" for n in (1, 2) for name in roots]
    width = max(len(r) for r in table) + 2
    print(f"{args.runs} runs per cluster:")
    print(" " * width + "".join(f"{c:>14}" for c in columns))
    for row, cells in table.items():
        print(f"{row:<{width}}" + "".join(f"{cells.get(c, ''):>14}" for c in columns))
    if args.tasks:
        print(f"the engine per task: {args.tasks} runs of 1 s, direct loop, 1 local worker "
              "(CPU beyond the idle cluster's)")
        for name, root in roots.items():
            m = child(PER_TASK, root, args.tasks)
            print(f"  {name}: {m['tasks'] / m['wall'] * 60:7.0f} runs/min; CPU per task: driver "
                  f"main thread {1000 * m['main']:.2f} ms, driver other threads (scheduler, "
                  f"nanny, client loop) {1000 * m['other']:.2f} ms, worker "
                  f"{1000 * m['worker']:.2f} ms (of which the run {1000 * m['inside']:.2f} ms "
                  f"wall); {m['bad']} not completed")
    if args.full:
        with tempfile.TemporaryDirectory() as tmp:
            full = {}
            for name, root in roots.items():
                # the run alone again, just before: the machine's speed drifts
                here = child(ALONE, ROOT, int(args.direct), 3)
                f = full[name] = full_campaign(root, Path(tmp) / name, args.direct)
                print(f"  {name}: all {f['runs']} runs on 2 workers through the command: "
                      f"{f['wall']:.1f} s wall incl. cluster start and figures "
                      f"({f['runs'] / f['wall'] * 60:.1f} runs/min), {f['cpu'] / f['runs']:.3f} "
                      f"s CPU per run end to end ({f['cpu'] / f['runs'] / here['cpu']:.2f} x the "
                      f"run alone just before: {here['cpu']:.3f} s), {f['completed']} completed")
                if f["own"]:
                    print(f"    against the runs' own CPU in the workers (journal cpu_s, the same "
                          f"load): {f['own'] / f['runs']:.3f} s per run, end to end "
                          f"{f['cpu'] / f['own']:.3f} x, {(f['cpu'] - f['own']) / f['runs'] * 1000:.1f}"
                          f" ms per run beyond the runs")
            if len(full) == 2:
                same = runs_csv(Path(tmp) / "before" / "xu_uncertainty" / "runs.csv") == \
                    runs_csv(Path(tmp) / "after" / "xu_uncertainty" / "runs.csv")
                print(f"  runs.csv before = after (but wall_s): {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

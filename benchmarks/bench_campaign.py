"""Campaign throughput on Dask: runs per minute with 1 and 2 local workers, in one run.

    python benchmarks/bench_campaign.py [--runs N] [--full] [--direct]

Runs the first N runs (default 8) of ``xu_uncertainty`` (the paper scenario,
200 s, through the FMUs) in the main process without Dask, then on a fresh
local cluster of 1 worker and of 2 workers, one after the other, and prints
runs per minute and the speed-up.  Cluster start and FMU upload are timed
apart from the runs.  ``--full`` then runs the whole 200-run campaign on 2
workers and prints its wall time; without it, the time of 200 runs is
printed as an extrapolation from the 2-worker rate, labelled so.

The machine is shared: run it when nothing else runs, and read the figures
side by side (they are measured in one run, under the same load).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

# (No import of plant or controllers here: the Dask workers, started by
# spawning, import this module again, and the FMUs must supply the compiled
# runtime to them, as in python build.py campaign.)
from cosim import campaign as cmp  # noqa: E402
from cosim import system  # noqa: E402
from cosim.runner import FMU_DIR, prepare  # noqa: E402
from tooling import campaign as driver  # noqa: E402
from tooling.build import build_all  # noqa: E402


def on_cluster(campaign, specs, workers: int, direct: bool):
    """(start + upload s, run s, runs not completed, mean run time inside a worker s)
    on a new local cluster."""
    build = cmp.build_hashes(FMU_DIR)
    t0 = time.perf_counter()
    client, cluster = driver.start_cluster(workers)
    try:
        driver.ship(client, [FMU_DIR / f"{c.model}.fmu" for c in system.COMPONENTS],
                    remote=False)
        t1 = time.perf_counter()
        with tempfile.TemporaryDirectory() as folder:
            records, _ = driver.run_campaign(campaign, specs, Path(folder), client, build, direct)
        t2 = time.perf_counter()
    finally:
        client.close()
        cluster.close()
    bad = sum(r["status"] != "completed" for r in records.values())
    inside = sum(r["wall_s"] for r in records.values()) / max(len(records), 1)
    return t1 - t0, t2 - t1, bad, inside


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=8, help="runs per measurement (default 8)")
    ap.add_argument("--full", action="store_true", help="also run all 200 runs on 2 workers")
    ap.add_argument("--direct", action="store_true", help="the loop without FMI")
    args = ap.parse_args()
    build_all(log=lambda m: None)
    campaign = cmp.load_campaign("xu_uncertainty")
    infos = prepare(campaign.scenario).infos
    specs = cmp.plan(campaign, infos, runs=args.runs)
    loop = "direct loop" if args.direct else "FMUs"
    print(f"xu_uncertainty, runs 0..{args.runs - 1}, {campaign.scenario.stop_time:g} s each, "
          f"through the {loop}")

    t0 = time.perf_counter()
    for s in specs[:2]:
        cmp.run_one(s, direct=args.direct)
    plain = (time.perf_counter() - t0) / 2
    print(f"  main process, no Dask:  {plain:6.2f} s per run  ({60 / plain:5.1f} runs/min)")
    rates = {}
    for n in (1, 2):
        setup, wall, bad, inside = on_cluster(campaign, specs, n, args.direct)
        rates[n] = len(specs) / wall * 60
        print(f"  {n} worker{'s' if n > 1 else ' '}:              {wall / len(specs):6.2f} s per "
              f"run  ({rates[n]:5.1f} runs/min; one run inside a worker {inside:.2f} s; "
              f"cluster start + upload {setup:.2f} s; {bad} not completed)")
    print(f"  speed-up 2 workers / 1 worker: {rates[2] / rates[1]:.2f}")
    if args.full:
        full = cmp.plan(campaign, infos)
        setup, wall, bad, _ = on_cluster(campaign, full, 2, args.direct)
        print(f"  all {len(full)} runs on 2 workers: {wall:.1f} s (measured; + {setup:.2f} s "
              f"cluster start), {bad} not completed")
    else:
        print(f"  200 runs on 2 workers: {200 / rates[2] * 60:.0f} s "
              f"(EXTRAPOLATED from the {len(specs)}-run rate, not measured)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

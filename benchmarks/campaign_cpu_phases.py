"""Where a campaign's CPU goes beyond its runs: the command's phases, by CPU time.

    python benchmarks/campaign_cpu_phases.py [--runs N] [--workers W] [--root DIR]

Runs ``build.py campaign xu_uncertainty --workers W --no-build --quiet`` (the
first N runs, default all 200; a temporary results folder) in a child Python
that calls the command's own entry point (``tooling.cli.main``) with its
phases wrapped, and prints the CPU seconds of each (wall time is no measure on
this shared machine; the load average is printed):

* the driver process: its start (the interpreter and the imports), the check of
  the campaign file and the plan, the cluster's start (the scheduler and the
  nannies live in this process), the upload, the runs (its main thread: the
  results and the journal; its other threads: the scheduler, the nannies, the
  client's event loop, matplotlib's import while the runs go), the outputs and
  the figures, the cluster's close;
* the worker processes: all their CPU (``RUSAGE_CHILDREN`` once they ended), of
  which the runs' own (the sum of the journal's ``cpu_s``: each run's thread)
  and the rest (their start, Dask's work per task, their idle housekeeping,
  their exit);
* the whole against the runs' own CPU: ``end to end / runs' own``, the ratio
  the project's target bounds by 1.15 (the runs' own CPU is the run alone: the same
  function on the same build, measured under the same load).

``--root DIR`` measures another checkout (its journal must have ``cpu_s``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, resource, sys, tempfile, time
c_boot = time.process_time()
root, runs, workers = sys.argv[1], sys.argv[2], sys.argv[3]
sys.path.insert(0, root)
T = {}

def kids():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime

def wrap(module, name):
    f = getattr(module, name)
    def timed(*a, **k):
        p, t, w = time.process_time(), time.thread_time(), time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            old = T.get(name, (0.0, 0.0, 0.0))
            T[name] = (old[0] + time.process_time() - p, old[1] + time.thread_time() - t,
                       old[2] + time.perf_counter() - w)
    setattr(module, name, timed)

if __name__ == "__main__":
    from tooling import cli
    import tooling.campaign as tc, study.runner as sr, campaigns as cmp
    c_imports = time.process_time() - c_boot
    for module, name in ((cmp, "load_campaign"), (sr, "prepare"), (cmp, "plan"),
                         (tc, "start_cluster"), (tc, "ship"), (tc, "run_campaign"),
                         (tc, "write_outputs"), (tc, "close_quietly")):
        wrap(module, name)
    with tempfile.TemporaryDirectory() as folder:
        args = ["campaign", "xu_uncertainty", "--workers", workers, "--no-build", "--quiet",
                "--results", folder] + (["--runs", runs] if runs != "0" else [])
        k0, w0 = kids(), time.perf_counter()
        code = cli.main(args)
        wall = time.perf_counter() - w0
        journal = [json.loads(line) for line in
                   open(f"{folder}/xu_uncertainty/journal.jsonl").read().splitlines()]
    print(json.dumps({"code": code, "boot": c_boot, "imports": c_imports, "phases": T,
                      "driver": time.process_time(), "workers": kids() - k0,
                      "own": sum(r["cpu_s"] for r in journal), "runs": len(journal),
                      "wall": wall}))
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=0, help="the first N runs (default: all 200)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--root", type=Path, default=ROOT, help="the checkout to measure")
    args = ap.parse_args()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    load = os.getloadavg()[0]
    done = subprocess.run([sys.executable, "-c", CHILD, str(args.root.resolve()), str(args.runs),
                           str(args.workers)], cwd=args.root, env=env, capture_output=True,
                          text=True)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        raise SystemExit(f"campaign_cpu_phases: the child failed:\n{done.stderr[-3000:]}")
    m = json.loads(lines[-1])
    n, own = m["runs"], m["own"]
    per = lambda s: f"{s:7.2f} s {1000 * s / n:7.1f} ms/run"  # noqa: E731
    print(f"{n} runs of xu_uncertainty on {args.workers} local workers ({args.root}); load "
          f"average {load:.1f} at start, {os.getloadavg()[0]:.1f} at the end; {m['wall']:.1f} s "
          f"wall; exit {m['code']}")
    print(f"  driver: interpreter start             {per(m['boot'])}")
    print(f"  driver: imports                       {per(m['imports'])}")
    phases = m["phases"]
    for name, (process, thread, wall) in phases.items():
        print(f"  driver: {name:30s}{per(process)}  (main thread {thread:.2f} s, "
              f"{wall:.1f} s wall)")
    rest = m["driver"] - m["boot"] - m["imports"] - sum(p for p, _, _ in phases.values())
    print(f"  driver: the rest                      {per(rest)}")
    print(f"  driver process in all                 {per(m['driver'])}")
    print(f"  workers in all                        {per(m['workers'])}")
    print(f"    of which the runs' own (cpu_s)      {per(own)}")
    print(f"    the rest (start, tasks, idle, exit) {per(m['workers'] - own)}")
    total = m["driver"] + m["workers"]
    print(f"  end to end {total:.2f} s: {total - own:.2f} s beyond the runs "
          f"({1000 * (total - own) / n:.1f} ms per run), {total / own:.3f} x the runs' own CPU")
    return 0


if __name__ == "__main__":
    sys.exit(main())

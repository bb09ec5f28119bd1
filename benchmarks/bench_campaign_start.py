"""How fast the largest campaign starts and answers Ctrl-C, and what the client holds.

    python benchmarks/bench_campaign_start.py [--runs N] [--workers W]

Starts ``python build.py campaign xu_uncertainty --runs N`` (default N = 1e6,
the limit ``campaigns.MAX_RUNS``) in its own session, as a terminal
would, into a temporary results folder; prints the wall time until its first
progress line (the cluster is up, the runs are being submitted) and the
client process's peak resident memory then (``VmHWM`` of
``/proc/PID/status``: the workers are other processes); waits 5 s, sends
SIGINT to the whole process group (a Ctrl-C in a terminal) and prints how
long the command took to exit, its exit code, its last line and how many
other lines it wrote on stderr, and the CPU seconds of the command and every
process it started (``RUSAGE_CHILDREN``) against its wall time.  ``--root DIR``
runs the command of another checkout (e.g. the one before a change).  Linux
only (``/proc``).
"""

from __future__ import annotations

import argparse
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1_000_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--root", type=Path, default=ROOT, help="the checkout to run")
    args = ap.parse_args()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, str(args.root / "build.py"), "campaign", "xu_uncertainty",
               "--runs", str(args.runs), "--workers", str(args.workers), "--no-build",
               "--no-figures", "--results", tmp]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
        first = proc.stderr.readline()
        t_first = time.perf_counter() - t0
        with open(f"/proc/{proc.pid}/status") as f:
            hwm = next(line.split(":", 1)[1].strip() for line in f if line.startswith("VmHWM"))
        print(f"{' '.join(cmd[1:])}")
        print(f"first progress line after {t_first:.1f} s: {first.strip()!r}")
        print(f"client peak resident memory then: {hwm}")
        time.sleep(5)
        t1 = time.perf_counter()
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=600)
        print(f"SIGINT to the process group: exit code {proc.returncode} after "
              f"{time.perf_counter() - t1:.1f} s")
        print(f"last line: {out.strip().splitlines()[-1] if out.strip() else ''!r}")
        print(f"other stderr lines: {len(err.splitlines())}")
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        print(f"CPU of the command and its workers: {cpu:.1f} s over "
              f"{time.perf_counter() - t0:.1f} s wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())

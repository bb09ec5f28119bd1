#!/usr/bin/env python3
"""Instructions executed per simulated second: the FMI run and the direct loop.

Wall and CPU times on this shared 2-core machine move by 30 % or more from
one run to the next when other work runs. The number of machine instructions
a run executes moves much less: ``valgrind --tool=callgrind`` counts them
whatever else the machine is doing. With ``PYTHONHASHSEED=0`` in the
children, repeated runs on the same code still scatter (memory addresses
and the garbage collector's timing vary), by a few per cent through the
FMUs and by a larger share for the compiled direct loop, whose count is
small. Compare differences larger than the scatter of repeated runs only.
An instruction count is not a time (cache misses and branch mispredictions
cost cycles that it does not see), so this
complements ``benchmarks/bench_cosim.py``'s wall and CPU times; it does not
replace them.

For the paper scenario shortened to ``--seconds`` (default 5 s simulated)
and to twice that, each side runs in a child Python under callgrind: the
co-simulation through the built FMUs (``study.runner.run``, the master, fmpy's
loading, the project's FMI binary and the FMUs' Python in this interpreter)
and the direct loop (``study.direct.run_direct``: the same mathematics, no
FMI; on the compiled runtime tree when the FMUs are compiled, as in
``bench_cosim.py``). The difference of the two counts is the work of
``--seconds`` simulated seconds alone (from ``--seconds`` to twice it):
imports, FMU loading and initialization cancel. Printed per simulated
second, and scaled to the paper's 200 s.

    python benchmarks/instruction_counts.py [--seconds 5]

Needs valgrind (on every machine of this workplace; ``apt-get install
valgrind`` elsewhere).  Takes about 80 s at the default: callgrind runs
Python some 50 times slower.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CHILD = r"""
import dataclasses, sys
sys.path.insert(0, sys.argv[1])
if sys.argv[4]:                  # the compiled runtime tree first, as bench_cosim.py does
    sys.path.insert(0, sys.argv[4])
from study.scenario import load_scenario
scenario = dataclasses.replace(load_scenario("paper_square_wave"), stop_time=float(sys.argv[3]))
if sys.argv[2] == "fmi":
    from study.runner import prepare, run
    result = run(prepare(scenario))
    assert result.complete, result.error
else:
    from study.direct import run_direct
    run_direct(scenario)
"""


def instructions(side: str, seconds: float, tree: str) -> int:
    """Instructions callgrind counts for one child run of ``side`` to ``seconds``
    (``tree``: the compiled runtime tree put first on the child's path, or "")."""
    out = subprocess.run(
        ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
         sys.executable, "-c", CHILD, str(ROOT), side, repr(seconds), tree],
        capture_output=True, text=True, env={**os.environ, "PYTHONHASHSEED": "0"})
    if out.returncode != 0:
        raise SystemExit(f"instruction_counts: the {side} run to {seconds:g} s failed "
                         f"(exit {out.returncode}):\n{out.stderr[-2000:]}")
    match = re.search(r"Collected : (\d+)", out.stderr)
    if match is None:
        raise SystemExit(f"instruction_counts: no instruction count in callgrind's output:\n"
                         f"{out.stderr[-2000:]}")
    return int(match.group(1))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0,
                        help="simulated seconds of the shorter run (the longer one is twice)")
    args = parser.parse_args(argv)
    if shutil.which("valgrind") is None:
        print("instruction_counts: valgrind is not installed (apt-get install valgrind)")
        return 2
    from tooling import build, compiled

    build.build_all(log=lambda *_: None)
    # The direct loop on the same mathematics as the FMUs: the compiled tree
    # when the FMUs are compiled (bench_cosim.py's rule), else the sources.
    kinds = {build.runtime_kind(s.fmu_path) for s in build.FMU_SOURCES}
    tree = str(compiled.compiled_tree(log=lambda *_: None)) if kinds == {"compiled"} else ""
    per_second = {}
    for side in ("fmi", "direct"):
        short, long = (instructions(side, s, tree) for s in (args.seconds, 2.0 * args.seconds))
        per_second[side] = (long - short) / args.seconds
    fmi, direct = per_second["fmi"], per_second["direct"]
    print(f"paper scenario, instructions per simulated second (callgrind, runs of "
          f"{args.seconds:g} s and {2 * args.seconds:g} s differenced; runtime "
          f"{'compiled, both sides' if tree else 'interpreted, both sides'}):")
    print(f"  FMI run      {fmi / 1e6:9.1f} M   ({fmi * 200 / 1e9:6.2f} G for the 200 s)")
    print(f"  direct loop  {direct / 1e6:9.1f} M   ({direct * 200 / 1e9:6.2f} G for the 200 s)")
    print(f"  FMI / direct {fmi / direct:9.2f}    (the FMI layer: {(fmi - direct) / 1e6:.1f} M "
          "per simulated second)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

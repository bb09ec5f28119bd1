#!/usr/bin/env python3
"""Wall time of each scenario: the FMI co-simulation and the same loop without FMI.

For every scenario (or those named):

* **FMI**: ``study.runner.run`` on the built FMUs (fmpy ``FMU2Slave``, raw
  ``fmi2SetReal``/``fmi2DoStep``/``fmi2GetReal`` calls), initialization,
  stepping and recording, without writing results or figures;
* **direct**: :func:`study.direct.run_direct`, the same Gauss-Seidel schedule
  calling the same pure functions of ``plant/`` and ``controllers/`` in this
  process, on the same mathematics as the FMUs: with compiled FMUs
  (``python build.py build``, ``docs/compiled-runtime.md``) this process
  imports the runtime packages from the compiled runtime tree
  (``fmus/.compiled/<hash>/``, the extension modules the FMUs bundle), so
  the FMUs and the direct loop run the same compiled code;

measured alternately (FMI, direct, FMI, ...; best of ``--repeat`` each), and
prints which runtime each side used, the wall times, the real-time factors
(simulated seconds per wall second), the FMI/direct ratio and the largest
difference between the trajectories (the master computes exactly what the
direct loop does: 0).  The compiled direct loop against the interpreted one
is ``benchmarks/bench_compiled.py``'s.

For the paper scenario it also prints where the time goes
(``benchmarks/cosim_breakdown.py``: mathematics, adapters, the Python side
of get/set, the crossing, recording, the master loop; the mathematics and
the loop of the direct run) and checks the targets: at most 0.3 s through
the FMUs for the 200 s on a quiet machine, FMI/direct at most 1.5, the
direct loop at most 0.6 s (:data:`TARGET_S`, :data:`TARGET_RATIO`,
:data:`TARGET_DIRECT_S`).
``--memory`` runs the paper scenario for 2000 s in a child process and
prints its peak resident memory (``ru_maxrss``).

    python benchmarks/bench_cosim.py [SCENARIO ...] [--repeat 3] [--memory]
    [--algorithm jacobi] [--runtime python] [--loop python]

``--instructions`` counts, instead of timing, the machine instructions the
two sides execute per simulated second.  Wall and CPU times on this shared
2-core machine move by 30 % or more from one run to the next when other work
runs; the number of instructions a run executes moves much less:
``valgrind --tool=callgrind`` counts them whatever else the machine is
doing.  Each child runs with ``PYTHONHASHSEED=0`` and one BLAS thread
(``OPENBLAS_NUM_THREADS=1``: numpy's idle OpenBLAS threads spin, and
callgrind counts them, 1 to 3 M per run at random), and freezes what its
imports and set-up allocated (``gc.collect()``, then ``gc.freeze()``) before
it runs: a full collection of the cyclic garbage collector then walks the
objects the run made only, not the whole heap, so a collection landing in
one of the two runs and not the other no longer weighs millions of
instructions.  Both sides do the same.  Compare differences larger than the
scatter of repeated runs only.  An instruction count is not a time
(cache misses and branch mispredictions cost cycles that it does not see):
it complements the wall and CPU times, it does not replace them.  For the
paper scenario shortened to ``--seconds`` (default 5 s simulated) and to
twice that, each side runs in a child Python under callgrind: the
co-simulation through the built FMUs (``study.runner.run``, the master,
fmpy's loading, the project's FMI binary and the FMUs' Python in this
interpreter) and the direct loop (``study.direct.run_direct``: the same
mathematics, no FMI; on the compiled runtime tree when the FMUs are
compiled, as above).  The difference of the two counts is the work of
``--seconds`` simulated seconds alone (imports, FMU loading and
initialization cancel), printed per simulated second and scaled to the
paper's 200 s.

    python benchmarks/bench_cosim.py --instructions [--seconds 5]

Needs valgrind (``apt-get install valgrind``); about 80 s at the default:
callgrind runs Python some 50 times slower.

The FMUs are built first in a child process (``build.py build --runtime
...``), so that this process imports no runtime package from the source
tree before it chooses the runtime.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

TARGET_S = 0.3          # s through the FMUs for the paper scenario (a quiet machine)
TARGET_RATIO = 1.5      # FMI / direct
TARGET_DIRECT_S = 0.6   # s, the direct loop
# instructions for the paper scenario's 200 s (--instructions)
TARGET_FMI_INSTRUCTIONS = 1.6e9
TARGET_DIRECT_INSTRUCTIONS = 1.1e9

MEMORY_CHILD = r"""
import dataclasses, resource, sys
sys.path.insert(0, sys.argv[1])
from study.runner import prepare, run
from study.scenario import load_scenario
s = dataclasses.replace(load_scenario("paper_square_wave"), stop_time=float(sys.argv[2]))
r = run(prepare(s))
assert r.complete, r.error
print(r.wall_time, len(r.data), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def choose_runtime(runtime: str) -> str:
    """Build the FMUs in a child (``build.py build --runtime``), then put the compiled
    runtime tree first on ``sys.path`` when the FMUs are compiled; a line saying so."""
    done = subprocess.run([sys.executable, str(ROOT / "build.py"), "build", "--runtime", runtime],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"python build.py build failed: {done.stderr.strip()}")
    from tooling import build, compiled

    kinds = {s.name: build.runtime_kind(s.fmu_path) for s in build.FMU_SOURCES}
    if set(kinds.values()) != {"compiled"}:
        warning = [line for line in done.stderr.splitlines() if "warning" in line]
        return (f"FMUs: {', '.join(f'{k} {v}' for k, v in kinds.items())}"
                + (f" ({warning[0]})" if warning else "")
                + "; the direct loop runs the interpreted sources in this process too")
    if any(m.split(".")[0] in compiled.PACKAGES[1:] for m in sys.modules):
        raise SystemExit("bench_cosim: a runtime package was imported before the runtime was "
                         "chosen (it would be the source tree's)")
    tree = compiled.compiled_tree(log=lambda *_: None)     # cached: the FMUs' own build
    sys.path.insert(0, str(tree))
    import controllers.inner_loop
    import plant.model
    for module in (plant.model, controllers.inner_loop):
        if compiled.runtime_of(module) != "compiled":
            raise SystemExit(f"bench_cosim: {module.__name__} loaded from {module.__file__}, "
                             "not from the compiled tree")
    return (f"FMUs: compiled runtime; FMI run and direct loop in this process: compiled, from "
            f"{tree.relative_to(ROOT)} (the extensions the FMUs bundle; plant.model from "
            f"{Path(plant.model.__file__).name})")


def peak_memory(stop_time: float = 2000.0) -> tuple[float, int, float]:
    """(wall s, rows, peak resident MiB) of the paper scenario run to ``stop_time`` in a child."""
    import subprocess

    out = subprocess.run([sys.executable, "-c", MEMORY_CHILD, str(ROOT), str(stop_time)],
                         check=True, capture_output=True, text=True).stdout.split()
    return float(out[0]), int(out[1]), int(out[2]) / 1024


COUNT_CHILD = r"""
import dataclasses, gc, sys
sys.path.insert(0, sys.argv[1])
if sys.argv[4]:                  # the compiled runtime tree first, as choose_runtime does
    sys.path.insert(0, sys.argv[4])
from study.scenario import load_scenario
scenario = dataclasses.replace(load_scenario("paper_square_wave"), stop_time=float(sys.argv[3]))
if sys.argv[2] == "fmi":
    from study.runner import prepare, run
    setup = prepare(scenario)
    gc.collect()
    gc.freeze()                  # the set-up's objects out of the collector's reach (docstring)
    result = run(setup)
    assert result.complete, result.error
else:
    from study.direct import run_direct
    gc.collect()
    gc.freeze()
    run_direct(scenario)
"""

# One BLAS thread in the children: numpy's OpenBLAS threads wait spinning,
# and callgrind counts their instructions too (1 to 3 M per run, at random).
COUNT_ENV = {"PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def count_instructions(side: str, seconds: float, tree: str) -> int:
    """Instructions callgrind counts for one child run of ``side`` to ``seconds``
    (``tree``: the compiled runtime tree put first on the child's path, or "")."""
    out = subprocess.run(
        ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
         sys.executable, "-c", COUNT_CHILD, str(ROOT), side, repr(seconds), tree],
        capture_output=True, text=True, env={**os.environ, **COUNT_ENV})
    if out.returncode != 0:
        raise SystemExit(f"bench_cosim --instructions: the {side} run to {seconds:g} s failed "
                         f"(exit {out.returncode}):\n{out.stderr[-2000:]}")
    match = re.search(r"Collected : (\d+)", out.stderr)
    if match is None:
        raise SystemExit(f"bench_cosim --instructions: no instruction count in callgrind's output:\n"
                         f"{out.stderr[-2000:]}")
    return int(match.group(1))


def instructions(seconds: float) -> int:
    """``--instructions``: callgrind's counts per simulated second, FMI run and direct loop."""
    args = argparse.Namespace(seconds=seconds)
    if shutil.which("valgrind") is None:
        print("bench_cosim --instructions: valgrind is not installed (apt-get install valgrind)")
        return 2
    from tooling import build, compiled

    build.build_all(log=lambda *_: None)
    # The direct loop on the same mathematics as the FMUs: the compiled tree
    # when the FMUs are compiled (choose_runtime's rule), else the sources.
    kinds = {build.runtime_kind(s.fmu_path) for s in build.FMU_SOURCES}
    tree = str(compiled.compiled_tree(log=lambda *_: None)) if kinds == {"compiled"} else ""
    per_second = {}
    for side in ("fmi", "direct"):
        short, long = (count_instructions(side, s, tree) for s in (args.seconds, 2.0 * args.seconds))
        per_second[side] = (long - short) / args.seconds
    fmi, direct = per_second["fmi"], per_second["direct"]
    print(f"paper scenario, instructions per simulated second (callgrind, runs of "
          f"{args.seconds:g} s and {2 * args.seconds:g} s differenced; runtime "
          f"{'compiled, both sides' if tree else 'interpreted, both sides'}):")
    print(f"  FMI run      {fmi / 1e6:9.1f} M   ({fmi * 200 / 1e9:6.2f} G for the 200 s)")
    print(f"  direct loop  {direct / 1e6:9.1f} M   ({direct * 200 / 1e9:6.2f} G for the 200 s)")
    print(f"  FMI / direct {fmi / direct:9.2f}    (the FMI layer: {(fmi - direct) / 1e6:.1f} M "
          "per simulated second)")
    status = 0
    for what, value, target in (("FMI run", fmi * 200, TARGET_FMI_INSTRUCTIONS),
                                ("direct loop", direct * 200, TARGET_DIRECT_INSTRUCTIONS)):
        verdict = "meets" if value <= target else "MISSES"
        print(f"  {what}: {value / 1e9:.2f} G for the 200 s {verdict} the target of "
              f"{target / 1e9:g} G")
        status |= value > target
    return int(status)


def report_paper(setup, scenario, params, wall_fmi: float, wall_direct: float,
                 sim: float) -> int:
    """Print the breakdown and the targets; 1 if a target is missed."""
    from cosim_breakdown import breakdown     # next to this file

    b = breakdown(setup, scenario, params)
    added, inside = b["timer_us"]
    print(f"{'':<20} where the time goes [s], one more run of each with timers "
          f"({added:.2f} us per timed call subtracted):")
    print(f"{'':<22} FMI run {b['fmi_wall']:.3f}: " + ", ".join(
        f"{k} {v:.3f}" for k, v in b["fmi"].items()))
    print(f"{'':<22} direct  {b['direct_wall']:.3f}: " + ", ".join(
        f"{k} {v:.3f}" for k, v in b["direct"].items()))
    fmi_math, direct_math = b["fmi"]["mathematics"], b["direct"]["mathematics"]
    print(f"{'':<22} the same mathematics inside the FMUs / in the direct loop: "
          f"{fmi_math / direct_math:.2f}; FMI layer (all but mathematics) "
          f"{b['fmi_wall'] - fmi_math:.3f} s, the direct loop's own "
          f"{b['direct_wall'] - direct_math:.3f} s")
    ratio = wall_fmi / wall_direct
    status = 0
    for what, value, target, unit in (("FMI run", wall_fmi, TARGET_S, " s"),
                                      ("FMI/direct", ratio, TARGET_RATIO, ""),
                                      ("direct loop", wall_direct, TARGET_DIRECT_S, " s")):
        verdict = "meets" if value <= target else "MISSES"
        print(f"{'':<20} {what}: {value:.2f}{unit} {verdict} the target of {target:g}{unit}")
        status |= value > target
    print(f"{'':<20} real-time factor through the FMUs: {sim / wall_fmi:.0f} (target 200)")
    return int(status)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenarios", nargs="*", metavar="SCENARIO")
    parser.add_argument("--repeat", type=int, default=3, help="runs per measurement (best kept)")
    parser.add_argument("--memory", action="store_true",
                        help="also the peak memory of a 2000 s paper run (child process)")
    parser.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"),
                        help="instead of each scenario's own")
    parser.add_argument("--loop", choices=("auto", "c", "python"), default="auto",
                        help="the master's hot loop (cosim.master.simulate): the C loop where "
                             "it builds, or the Python loop")
    parser.add_argument("--runtime", choices=("compiled", "python"), default="compiled",
                        help="the FMUs' runtime to build and measure (build.py build --runtime)")
    parser.add_argument("--instructions", action="store_true",
                        help="count instructions per simulated second (callgrind) instead")
    parser.add_argument("--seconds", type=float, default=5.0,
                        help="with --instructions: simulated seconds of the shorter run (the "
                             "longer one is twice)")
    args = parser.parse_args(argv)
    if args.instructions:
        return instructions(args.seconds)

    runtime_line = choose_runtime(args.runtime)
    from study.direct import COLUMNS, max_difference, run_direct
    from study.runner import prepare, run
    from study.scenario import ScenarioError, list_scenarios, load_scenario

    names = args.scenarios or [p.stem for p in list_scenarios()]
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start; "
          f"best of {args.repeat} runs each")
    print(runtime_line)
    from cosim.native import stepper_module
    module, why_not = stepper_module() if args.loop != "python" else (None, "--loop python")
    print("master: " + ("the C loop (cosim/native/ticks.c), FMI 2.0 and 3.0 FMUs" if module is not None
                        else f"the Python loop ({why_not})"))
    print(f"{'scenario':<20} {'sim [s]':>7} {'FMI [s]':>8} {'RTF':>6} {'direct [s]':>10} "
          f"{'RTF':>6} {'FMI/direct':>10} {'max |dh| [ft]':>13}")
    status = 0
    for name in names:
        scenario = load_scenario(name)
        try:
            setup = prepare(scenario)
        except ScenarioError as exc:      # e.g. an event on a parameter not tunable yet
            print(f"{name:<20} skipped: {exc.reason}")
            continue
        params = {c.name: dict(c.parameters) for c in setup.components}
        fmis, directs, cpu_fmi, cpu_direct = [], [], [], []
        unmapped = ""
        for _ in range(args.repeat):       # alternately, so all see the same machine
            c0 = time.process_time()
            fmis.append(run(setup, algorithm=args.algorithm, loop=args.loop))
            cpu_fmi.append(time.process_time() - c0)
            c0 = time.process_time()
            try:
                directs.append(run_direct(scenario, params) if args.algorithm != "jacobi"
                               else (None, float("nan")))
            except NotImplementedError as exc:     # a parameter the direct loop does not map
                directs.append((None, float("nan")))
                unmapped = str(exc)
            cpu_direct.append(time.process_time() - c0)
        fmi = min(fmis, key=lambda r: r.wall_time)
        if not fmi.complete:
            print(f"{name:<20} INCOMPLETE: {fmi.error}")
            status = 1
            continue
        direct, wall = min(directs, key=lambda r: r[1])
        sim = scenario.stop_time - scenario.start_time
        if direct is not None:
            diff = max_difference(fmi.data, direct, "plant.h")
            worst = max(max_difference(fmi.data, direct, c) for c in COLUMNS)
        else:          # the direct loop is Gauss-Seidel only, and maps only some parameters
            diff = worst = float("nan")
        print(f"{name:<20} {sim:7g} {fmi.wall_time:8.2f} {sim / fmi.wall_time:6.0f} "
              f"{wall:10.2f} {sim / wall:6.0f} {fmi.wall_time / wall:10.2f} {diff:13.3g}"
              + ("" if worst == 0 or worst != worst
                 else f"  (largest difference of any column: {worst:.3g})"))
        if direct is not None:
            print(f"{'':<20} CPU time of this process, best of {args.repeat}: FMI "
                  f"{min(cpu_fmi):.2f} s, direct {min(cpu_direct):.2f} s, ratio "
                  f"{min(cpu_fmi) / min(cpu_direct):.2f} (comparable across runs when other "
                  "work loads the machine)")
        else:
            print(f"{'':<20} CPU time of this process, best of {args.repeat}: FMI "
                  f"{min(cpu_fmi):.2f} s (no direct run: "
                  f"{unmapped if args.algorithm != 'jacobi' else 'Jacobi'})")
        if name == "paper_square_wave" and direct is not None:
            status |= report_paper(setup, scenario, params, fmi.wall_time, wall, sim)
    if args.memory:
        wall, rows, mib = peak_memory()
        print(f"paper scenario for 2000 s in a child process: {wall:.2f} s wall, {rows} rows, "
              f"peak resident memory {mib:.1f} MiB")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return status


if __name__ == "__main__":
    sys.exit(main())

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
* **pure direct**: the same direct loop on the interpreted sources, in a
  child process (one process cannot hold both), for the compiled/pure ratio;

measured alternately (FMI, direct, pure direct, FMI, ...; best of
``--repeat`` each), and prints which runtime each side used, the wall
times, the real-time factors (simulated seconds per wall second), the
FMI/direct ratio and the largest difference between the trajectories (the
master computes exactly what the direct loop does, and the compiled code
exactly what the interpreted one does: 0).

For the paper scenario it also prints where the time goes
(``benchmarks/cosim_breakdown.py``: mathematics, adapters, the Python side
of get/set, the crossing, recording, the master loop; the mathematics and
the loop of the direct run) and checks the targets: at most 1.0 s through
the FMUs for the 200 s, FMI/direct at most 1.3, the direct loop at most
0.6 s (:data:`TARGET_S`, :data:`TARGET_RATIO`, :data:`TARGET_DIRECT_S`).
``--memory`` runs the paper scenario for 2000 s in a child process and
prints its peak resident memory (``ru_maxrss``).

    python benchmarks/bench_cosim.py [SCENARIO ...] [--repeat 3] [--memory]
    [--algorithm jacobi] [--runtime python] [--loop python]

The FMUs are built first in a child process (``build.py build --runtime
...``), so that this process imports no runtime package from the source
tree before it chooses the runtime.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

TARGET_S = 1.0          # s through the FMUs for the paper scenario
TARGET_RATIO = 1.3      # FMI / direct
TARGET_DIRECT_S = 0.6   # s, the direct loop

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


# The pure-Python direct loop, in a child process on the source tree: one
# request per line on stdin (JSON: scenario, parameters, file for the
# result), one answer per line on stdout (JSON: wall seconds, runtime).
PURE_CHILD = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import plant.model
from study.direct import run_direct
from study.scenario import load_scenario
runtime = "compiled" if plant.model.__file__.endswith(".so") else "python"
for line in sys.stdin:
    request = json.loads(line)
    data, wall = run_direct(load_scenario(request["scenario"]), request["parameters"])
    np.save(request["out"], data)
    print(json.dumps({"wall": wall, "runtime": runtime, "module": plant.model.__file__}),
          flush=True)
"""


class PureDirect:
    """The pure-Python direct loop in a child process that stays up between runs."""

    def __init__(self):
        self.folder = tempfile.TemporaryDirectory(prefix="bench-pure-")
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        self.child = subprocess.Popen([sys.executable, "-c", PURE_CHILD, str(ROOT)], env=env,
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.runtime = self.module = None

    def run(self, scenario_name: str, parameters: dict):
        """(structured array, wall seconds) of the pure direct loop on one scenario."""
        import numpy as np

        out = os.path.join(self.folder.name, "pure.npy")
        self.child.stdin.write(json.dumps({"scenario": scenario_name, "parameters": parameters,
                                           "out": out}) + "\n")
        self.child.stdin.flush()
        line = self.child.stdout.readline()
        if not line:
            raise RuntimeError(f"the pure direct loop's child process ended on {scenario_name}")
        answer = json.loads(line)
        self.runtime, self.module = answer["runtime"], answer["module"]
        return np.load(out), answer["wall"]

    def close(self):
        self.child.stdin.close()
        self.child.wait()
        self.folder.cleanup()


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


def report_paper(setup, scenario, params, wall_fmi: float, wall_direct: float,
                 sim: float, wall_pure: float) -> int:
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
    if wall_pure == wall_pure:
        print(f"{'':<20} direct loop on the interpreted sources: {wall_pure:.2f} s; "
              f"direct loop as run / interpreted: {wall_direct / wall_pure:.2f}; "
              f"FMI run / interpreted direct loop: {wall_fmi / wall_pure:.2f}")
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
    args = parser.parse_args(argv)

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
    print("master: " + ("the C loop (cosim/native/ticks.c) for FMI 2.0 FMUs" if module is not None
                        else f"the Python loop ({why_not})"))
    pure = PureDirect()
    print(f"{'scenario':<20} {'sim [s]':>7} {'FMI [s]':>8} {'RTF':>6} {'direct [s]':>10} "
          f"{'RTF':>6} {'FMI/direct':>10} {'max |dh| [ft]':>13} {'pure direct [s]':>15} "
          f"{'direct/pure':>11}")
    status = 0
    for name in names:
        scenario = load_scenario(name)
        try:
            setup = prepare(scenario)
        except ScenarioError as exc:      # e.g. an event on a parameter not tunable yet
            print(f"{name:<20} skipped: {exc.reason}")
            continue
        params = {c.name: dict(c.parameters) for c in setup.components}
        fmis, directs, pures, cpu_fmi, cpu_direct = [], [], [], [], []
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
            if directs[-1][0] is not None:
                pures.append(pure.run(name, params))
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
        if pures:
            pure_data, wall_pure = min(pures, key=lambda r: r[1])
            pure_worst = max(max_difference(pure_data, direct, c) for c in COLUMNS)
        else:
            wall_pure = pure_worst = float("nan")
        print(f"{name:<20} {sim:7g} {fmi.wall_time:8.2f} {sim / fmi.wall_time:6.0f} "
              f"{wall:10.2f} {sim / wall:6.0f} {fmi.wall_time / wall:10.2f} {diff:13.3g} "
              f"{wall_pure:15.2f} {wall / wall_pure:11.2f}"
              + ("" if worst == 0 or worst != worst
                 else f"  (largest difference of any column: {worst:.3g})")
              + ("" if pure_worst == 0 or pure_worst != pure_worst
                 else f"  (direct vs pure direct, largest difference: {pure_worst:.3g})"))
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
            status |= report_paper(setup, scenario, params, fmi.wall_time, wall, sim, wall_pure)
    if pure.runtime is not None:
        print(f"pure direct loop: {pure.runtime} runtime in a child process "
              f"(plant.model from {_shown(pure.module)})")
    pure.close()
    if args.memory:
        wall, rows, mib = peak_memory()
        print(f"paper scenario for 2000 s in a child process: {wall:.2f} s wall, {rows} rows, "
              f"peak resident memory {mib:.1f} MiB")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return status


def _shown(path: str) -> str:
    try:
        return str(Path(path).relative_to(ROOT))
    except ValueError:
        return path


if __name__ == "__main__":
    sys.exit(main())

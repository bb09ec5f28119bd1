#!/usr/bin/env python3
"""The hot functions and the direct loop: interpreted sources against the compiled runtime.

Each runtime runs in its own child process (one process cannot hold both):
``python``, the source tree; ``compiled``, the compiled runtime tree of the
current sources (``tooling/compiled.py``, built if needed, cached), first on
``sys.path``.  The children run alternately (python, compiled, python, ...;
best of ``--repeat`` each) and time, at the cruise trim with default
parameters, each function as often as one 200 s paper run calls it
(command 0.02 s, outer 0.02 s, inner 0.01 s, plant 0.01 s steps), then the
direct loop itself (``study.direct.run_direct``, paper scenario), whose
results must be bit-identical (their SHA-256 is compared).

    python benchmarks/bench_compiled.py [--repeat 3] [--tree DIR]

``--tree`` times another compiled tree (e.g. one built from older sources,
kept in ``fmus/.compiled/``) in place of the current one.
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
import hashlib, json, sys, time
sys.path.insert(0, sys.argv[1])
if sys.argv[2]:
    sys.path.insert(0, sys.argv[2])
from plant import model
from controllers import command as cmd, inner_loop, outer_loop
from controllers.outer_loop import Integrators, Measurement, OuterLoopGains, Reference
from study.direct import run_direct
from study.scenario import load_scenario

p = model.VehicleParameters()
trim = model.cruise_trim(p)
x = tuple(float(c) for c in trim.state)
u = (trim.delta_e, trim.beta)
cp = cmd.CommandParameters()
state = cmd.initial_state(0.0, cp)
meas = Measurement(x[0], x[1], x[2], x[3], x[4])
ref = Reference(110000.0, 1.0, 0.01, 0.001, 15060.0, 0.0)
integ, gains = Integrators(), OuterLoopGains()
out = outer_loop.evaluate(meas, ref, integ, gains, p)
ip = inner_loop.InnerLoopParameters(vehicle=p)

def timed(f, n):
    t0 = time.perf_counter()
    for _ in range(n):
        f()
    return time.perf_counter() - t0

rows = {
    "plant.model.integrate": timed(lambda: model.integrate(x, u, 0.01, 0.01, p), 20000),
    "plant.model.apply_actuator_limits": timed(lambda: model.apply_actuator_limits(u, p), 20000),
    "controllers.outer_loop.evaluate": timed(lambda: outer_loop.evaluate(meas, ref, integ, gains, p), 10000),
    "controllers.outer_loop.advance_integrators": timed(lambda: outer_loop.advance_integrators(integ, out, 0.02), 10000),
    "controllers.command.outputs": timed(lambda: cmd.outputs(state, 12.3, cp), 10000),
    "controllers.command.advance": timed(lambda: cmd.advance(state, 12.3, 0.02, cp), 10000),
    "controllers.inner_loop.inner_loop_control": timed(
        lambda: inner_loop.inner_loop_control(1.0, x[0], x[1], x[2], x[3], x[4], 0.0, 0.0, 0.0,
                                              1.0, ip), 20000),
}
data, wall = run_direct(load_scenario("paper_square_wave"))
rows["direct loop, paper scenario 200 s"] = wall
import numpy as np
np.save(sys.argv[3], data)
print(json.dumps({"rows": rows, "module": model.__file__,
                  "digest": hashlib.sha256(data.tobytes()).hexdigest()}))
"""


def run_child(tree: str, out: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([sys.executable, "-c", CHILD, str(ROOT), tree, out], env=env,
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"child ({tree or 'python'}) failed: {done.stderr.strip()[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs per runtime (best kept)")
    parser.add_argument("--tree", type=Path, help="a compiled runtime tree to time instead")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import tempfile

    import numpy as np

    from tooling import compiled

    folder = tempfile.TemporaryDirectory(prefix="bench-compiled-")

    tree = args.tree.resolve() if args.tree else compiled.compiled_tree()
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start; best of "
          f"{args.repeat} runs each, alternately; compiled: {tree}")
    best: dict[str, dict[str, float]] = {"python": {}, "compiled": {}}
    digests, modules = {}, {}
    for _ in range(args.repeat):
        for runtime, where in (("python", ""), ("compiled", str(tree))):
            result = run_child(where, os.path.join(folder.name, f"{runtime}.npy"))
            modules[runtime] = result["module"]
            digests.setdefault(runtime, set()).add(result["digest"])
            for name, value in result["rows"].items():
                best[runtime][name] = min(best[runtime].get(name, value), value)
    print(f"{'[s]':<44} {'python':>8} {'compiled':>9} {'compiled/python':>16}")
    for name, pure in best["python"].items():
        fast = best["compiled"][name]
        print(f"{name:<44} {pure:8.4f} {fast:9.4f} {fast / pure:16.2f}")
    for runtime, module in modules.items():
        print(f"{runtime}: plant.model from {module}")
    same = len(digests["python"] | digests["compiled"]) == 1
    if same:
        print("direct loop results: bit-identical (one SHA-256 over every run)")
    else:
        pure, fast = (np.load(os.path.join(folder.name, f"{r}.npy")) for r in ("python", "compiled"))
        worst = ", ".join(f"{c} {np.max(np.abs(pure[c] - fast[c])):.2g}" for c in pure.dtype.names
                          if np.any(pure[c] != fast[c]))
        print(f"direct loop results: DIFFER, largest |compiled - python| per column: {worst}")
    folder.cleanup()
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

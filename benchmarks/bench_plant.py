#!/usr/bin/env python3
"""Wall time per simulated second of the plant: the FMU in an fmpy host, and the pure model.

Both at the FMU's default steps: communication step = the DefaultExperiment's
step size, internal step = the default ``max_step``.  Each run starts from the
trim at 15060 ft/s, 110,000 ft with the trim inputs held; the open-loop
vehicle is unstable (pole +0.99 1/s) and leaves trim after about 30 s, so the
figure is taken over ``--runs`` runs of ``--horizon`` s (the cost of a step
does not depend on where the state is).

* FMU: an ``fmpy.fmi2.FMU2Slave`` loop per communication step: setReal of the
  two inputs, doStep, getReal of the seven interface outputs
  (V, h, gamma, alpha, q, theta, beta).  Instantiation and initialization
  are not timed.
* model: the same work called directly: ``model.apply_actuator_limits`` and
  ``model.integrate`` per communication step.

    python benchmarks/bench_plant.py        (builds the FMU if needed)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

OUTPUTS = ("V", "h", "gamma", "alpha", "q", "theta", "beta")


def bench_fmu(fmu_path: Path, dt: float, n_steps: int, runs: int) -> float:
    """Best wall time [s] of ``n_steps`` FMU step cycles, over ``runs`` fresh instances,
    with the trim inputs held."""
    from fmi_cycle import best_cycle_time
    from plant import model

    trim = model.trim(15060.0, 110000.0, model.VehicleParameters())
    rows = [(trim.delta_e, trim.beta)] * n_steps
    return best_cycle_time(fmu_path, dt, ("delta_e", "beta_c"), rows, OUTPUTS, runs)


def bench_model(dt: float, max_step: float, n_steps: int, runs: int) -> float:
    """Best wall time [s] of ``n_steps`` direct model steps, over ``runs`` runs."""
    from plant import model

    p = model.VehicleParameters()
    trim = model.trim(15060.0, 110000.0, p)
    best = float("inf")
    for _ in range(runs):
        x = trim.state
        command = (trim.delta_e, trim.beta)
        start = time.perf_counter()
        for _ in range(n_steps):
            u, _, _ = model.apply_actuator_limits(command, p)
            x = model.integrate(x, u, dt, max_step, p)
        best = min(best, time.perf_counter() - start)
    return best


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--horizon", type=float, default=20.0, help="simulated s per run (default 20)")
    parser.add_argument("--runs", type=int, default=5, help="runs; the best is reported (default 5)")
    args = parser.parse_args(argv)

    from tooling.build import build_all
    from plant.hsv_plant_fmu import DEFAULT_MAX_STEP, HypersonicVehicle

    paths = {p.stem: p for p in build_all(log=lambda *_: None)}
    dt = HypersonicVehicle.default_experiment.step_size
    n_steps = round(args.horizon / dt)
    simulated = n_steps * dt
    fmu = bench_fmu(paths["HypersonicVehicle"], dt, n_steps, args.runs)
    direct = bench_model(dt, DEFAULT_MAX_STEP, n_steps, args.runs)
    print(f"plant at communication step {dt:g} s, max_step {DEFAULT_MAX_STEP:g} s; "
          f"best of {args.runs} runs of {simulated:g} s simulated")
    print(f"{'':>28} {'ms wall / simulated s':>22} {'us / step':>10}")
    for name, wall in (("FMU in fmpy (set,step,get)", fmu), ("pure model, direct", direct)):
        print(f"{name:>28} {wall / simulated * 1e3:>22.3f} {wall / n_steps * 1e6:>10.2f}")
    print(f"200 s simulated would take {fmu / simulated * 200:.3f} s wall for the plant FMU")
    return 0


if __name__ == "__main__":
    sys.exit(main())

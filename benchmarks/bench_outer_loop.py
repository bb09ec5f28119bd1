#!/usr/bin/env python3
"""Wall time of the CommandGenerator and OuterLoop: FMUs in an fmpy host, and the pure functions.

Both at their default communication step (0.05 s, ``study/system.py``), over
the paper's 200 s horizon (4000 steps each), with the default parameters
(2000 ft square wave, period 100 s; the paper's gains).

* FMU: per step, the master's fast path (``cosim.instance.FmuInstance``):
  fmi2SetReal of the inputs (the outer loop's eleven), fmi2DoStep, fmi2GetReal
  of the outputs the system connects.  The outer loop is fed the command
  generator's outputs and a fixed, trimmed measurement.
* pure: ``command.outputs`` + ``command.advance`` and ``outer_loop.evaluate`` +
  ``outer_loop.advance_integrators`` per step.

    python benchmarks/bench_outer_loop.py        (builds the FMUs if needed)
    python benchmarks/bench_outer_loop.py --figures

``--figures`` prints, instead, the figures quoted in ``docs/outer-loop.md``:
what the paper's 2000 ft command asks of the vehicle, and the throttle a
+100 ft/s velocity step needs for several ``tau_V`` (on the stand-in closed
loop of ``tests/test_outer_loop.py``).
"""

from __future__ import annotations

import argparse
import ctypes
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

COMMAND_OUT = ("h_d", "h_d_dot", "h_d_ddot", "h_d_dddot", "V_d", "V_d_dot")
MEASURED = ("V", "h", "gamma", "alpha", "q")
OUTER_OUT = ("beta_c", "gamma_d", "gamma_d_dot", "gamma_d_ddot", "gamma_d_time")


def bench_pure(dt: float, n: int) -> tuple[float, float]:
    from controllers import command, outer_loop
    from plant import model

    cp = command.CommandParameters()
    p = model.VehicleParameters()
    gains = outer_loop.OuterLoopGains()
    trim = model.trim(model.CRUISE_V, model.CRUISE_H, p)
    meas = outer_loop.Measurement(model.CRUISE_V, model.CRUISE_H, 0.0, trim.alpha, 0.0)
    state = command.initial_state(0.0, cp)
    refs = []
    start = time.perf_counter()
    for k in range(n):
        t = k * dt
        out = command.outputs(state, t, cp)
        state = command.advance(state, t, dt, cp)
        refs.append(outer_loop.Reference(out.h_d, out.h_d_dot, out.h_d_ddot, out.h_d_dddot,
                                         out.V_d, out.V_d_dot))
    t_command = time.perf_counter() - start
    integ = outer_loop.Integrators()
    start = time.perf_counter()
    for ref in refs:
        out = outer_loop.evaluate(meas, ref, integ, gains, p)
        integ = outer_loop.advance_integrators(integ, out, dt)
    return t_command, time.perf_counter() - start


def bench_fmus(paths: dict, dt: float, n: int) -> tuple[float, float]:
    from cosim.instance import FmuInstance
    from fmpy.fmi2 import fmi2True
    from plant import model

    trim = model.trim(model.CRUISE_V, model.CRUISE_H, model.VehicleParameters())
    instances = {}
    for name in ("CommandGenerator", "OuterLoop"):
        inst = FmuInstance(name, paths[name])
        inst.setup_experiment(0.0)
        inst.enter_initialization()
        inst.exit_initialization(0.0)
        instances[name] = inst
    command, outer = instances["CommandGenerator"], instances["OuterLoop"]
    c_vr, c_buf = command.real_buffers(list(COMMAND_OUT))
    o_in_vr, o_in_buf = outer.real_buffers(list(COMMAND_OUT) + list(MEASURED))
    o_out_vr, o_out_buf = outer.real_buffers(list(OUTER_OUT))
    for i, value in enumerate((model.CRUISE_V, model.CRUISE_H, 0.0, trim.alpha, 0.0)):
        o_in_buf[len(COMMAND_OUT) + i] = value
    c_comp, _, c_step, c_get = command.raw
    o_comp, o_set, o_step, o_get = outer.raw
    nc, ni, no = len(COMMAND_OUT), len(COMMAND_OUT) + len(MEASURED), len(OUTER_OUT)
    t_command = t_outer = 0.0
    for k in range(n):
        t = k * dt
        t0 = time.perf_counter()
        c_step(c_comp, t, dt, fmi2True)
        c_get(c_comp, c_vr, nc, c_buf)
        t1 = time.perf_counter()
        ctypes.memmove(o_in_buf, c_buf, ctypes.sizeof(c_buf))
        o_set(o_comp, o_in_vr, ni, o_in_buf)
        o_step(o_comp, t, dt, fmi2True)
        o_get(o_comp, o_out_vr, no, o_out_buf)
        t2 = time.perf_counter()
        t_command += t1 - t0
        t_outer += t2 - t1
    if abs(o_out_buf[4] - (n - 1) * dt) > 1e-9:
        raise RuntimeError("the OuterLoop did not step as expected")
    for inst in instances.values():
        inst.terminate_and_free()
    return t_command, t_outer


def figures() -> None:
    import math

    import numpy as np

    from controllers import command
    from plant import model

    # Peaks of the filtered 2000 ft step (exact propagation, 1 ms grid).
    cp = command.CommandParameters(h_shape=command.SHAPE_STEP, h_step_time=0.0,
                                   filter_starts_at_command=False, h_d0=model.CRUISE_H)
    state, rows = command.initial_state(0.0, cp), []
    for k in range(20001):
        t = k * 1e-3
        out = command.outputs(state, t, cp)
        rows.append((t, out.h_d_dot, out.h_d_ddot, out.h_d_dddot))
        state = command.advance(state, t, 1e-3, cp)
    rows = np.array(rows)
    print("2000 ft step through 1/((s+1)^2 (3s+1)):")
    for j, (name, unit) in enumerate((("h_d_dot", "ft/s"), ("h_d_ddot", "ft/s2"),
                                      ("h_d_dddot", "ft/s3")), start=1):
        i = int(np.argmax(np.abs(rows[:, j])))
        print(f"  max |{name}| = {abs(rows[i, j]):.1f} {unit} at t = {rows[i, 0]:.2f} s")
    p = model.VehicleParameters()
    trim = model.trim(model.CRUISE_V, model.CRUISE_H, p)
    a, _ = model.jacobian(trim.state, (trim.delta_e, trim.beta), p)
    gamma_dot = np.max(np.abs(rows[:, 2])) / model.CRUISE_V
    print(f"  exact tracking: gamma_d up to {math.asin(np.max(rows[:, 1]) / model.CRUISE_V):.4f} rad, "
          f"gamma_dot = h_ddot / V up to {gamma_dot:.4f} rad/s")
    print(f"  d gamma_dot / d alpha at trim = {a[model.GAMMA, model.ALPHA]:.5f} 1/s, so alpha "
          f"rises by about {gamma_dot / a[model.GAMMA, model.ALPHA]:.3f} rad above the trim "
          f"{trim.alpha:.4f} rad (model validity |alpha| <= {model.ALPHA_MAX:.3f} rad)")

    sys.path.insert(0, str(ROOT / "tests"))
    from test_outer_loop import closed_loop   # the derivative tests' stand-in closed loop

    print("+100 ft/s velocity step at t = 1 s, altitude held, 60 s (stand-in closed loop):")
    for tau in (5.0, 2.0, 1.0, 0.0):
        cp = command.CommandParameters(h_amplitude=0.0, h_shape=command.SHAPE_STEP,
                                       V_step=100.0, V_step_time=1.0, tau_V=tau)
        outs, refs, _ = closed_loop(cp, V0=15060.0, t_end=60.0, dt=0.02)
        print(f"  tau_V = {tau:g} s: max V_d_dot = {max(c.V_d_dot for c in refs):.2f} ft/s2, "
              f"max beta demand = {max(o.beta_demand for o in outs):.3f}, throttle limited "
              f"{sum(o.throttle_limit != 0 for o in outs) * 0.02:.2f} s, "
              f"max |e_V| = {max(abs(o.e_V) for o in outs):.2f} ft/s, "
              f"|e_V(60 s)| = {abs(outs[-1].e_V):.2f} ft/s")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--horizon", type=float, default=200.0, help="simulated time [s]")
    parser.add_argument("--dt", type=float, default=0.05, help="communication step [s]")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    parser.add_argument("--figures", action="store_true",
                        help="print the figures of docs/outer-loop.md instead")
    args = parser.parse_args(argv)
    if args.figures:
        figures()
        return 0
    from tooling.build import build_all

    paths = {p.stem: p for p in build_all(log=lambda *_: None)}
    n = round(args.horizon / args.dt)
    pure = min(bench_pure(args.dt, n) for _ in range(args.repeat))
    fmu = min(bench_fmus(paths, args.dt, n) for _ in range(args.repeat))
    print(f"{n} steps of {args.dt:g} s ({args.horizon:g} s simulated), best of {args.repeat}:")
    for label, (tc, to) in (("pure functions", pure), ("FMUs in fmpy  ", fmu)):
        print(f"  {label}: CommandGenerator {tc:.3f} s ({tc / n * 1e6:.1f} us/step), "
              f"OuterLoop {to:.3f} s ({to / n * 1e6:.1f} us/step), together {tc + to:.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

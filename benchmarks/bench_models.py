#!/usr/bin/env python3
"""Cost of a step of each FMU in an fmpy host against its pure functions, side by side in one run.

Each FMU at its default communication step (but :data:`OUTER_DT`) and default
parameters; FMU and pure functions measured one after the other in one process
per model (an FMU loaded into a Python host shares its interpreter and its
modules), best of ``--runs``.  Instantiation and initialization are not timed.

* **plant** (``HypersonicVehicle``), ``--horizon`` 20 s, 5 runs: the internal
  step is the default ``max_step``; each run starts from the trim at 15060
  ft/s, 110,000 ft with the trim inputs held (the open-loop vehicle is
  unstable, pole +0.99 1/s, and leaves trim after about 30 s, so the figure
  is taken over short runs: the cost of a step does not depend on where the
  state is).  FMU: an ``fmpy.fmi2.FMU2Slave`` loop per communication step
  (:func:`best_cycle_time`: setReal of the two inputs, doStep, getReal of the
  seven interface outputs V, h, gamma, alpha, q, theta, beta); model: the
  same work called directly, ``model.apply_actuator_limits`` and
  ``model.integrate`` per step.
* **inner** (``InnerLoop``), 20 s, 5 runs: the inputs follow a varied
  trajectory near the Mach 15 trim (pitch rate and angle of attack
  oscillating, a flight-path command sampled every 0.05 s as by the outer
  loop, with ``gamma_d_time``), command extrapolation on, 27 rules rebuilt
  every step.  FMU: the same FMU2Slave loop, setReal of the nine inputs,
  doStep, getReal of ``delta_e`` (``--all-outputs``: of every Real output);
  pure: :func:`controllers.inner_loop.inner_loop_control` and its main parts
  (the T-S model (13)-(14) alone, the SMC (17)-(20) alone).
* **outer** (``CommandGenerator`` and ``OuterLoop``), 200 s (4000 steps of
  0.05 s, :data:`OUTER_DT`), 3 runs, the paper's 2000 ft square wave and gains.  FMU: per step
  the master's calls (``cosim.instance.FmuInstance.raw``: fmi2SetReal of the
  outer loop's eleven inputs, fmi2DoStep, fmi2GetReal of the outputs the
  system connects), the outer loop fed the command generator's outputs and a
  fixed, trimmed measurement; pure: ``command.outputs`` + ``command.advance``
  and ``outer_loop.evaluate`` + ``outer_loop.advance_integrators`` per step.

    python benchmarks/bench_models.py [plant inner outer] [--runs N] [--horizon S] [--all-outputs]
    python benchmarks/bench_models.py --outer-loop-figures

(builds the FMUs if needed).  ``--outer-loop-figures`` prints, instead, the
figures quoted in ``docs/outer-loop.md``: what the paper's 2000 ft command
asks of the vehicle, and the throttle a +100 ft/s velocity step needs for
several ``tau_V`` (on the stand-in closed loop of ``tests/test_outer_loop.py``).
"""

from __future__ import annotations

import argparse
import ctypes
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

PLANT_OUTPUTS = ("V", "h", "gamma", "alpha", "q", "theta", "beta")
INNER_INPUTS = ("V", "h", "gamma", "alpha", "q", "gamma_d", "gamma_d_dot", "gamma_d_ddot",
                "gamma_d_time")
INNER_OUTPUTS = ("delta_e", "s", "e1", "e2", "e3", "u_eq", "u_s", "eta2", "kappa",
                 "model_error", "drift", "b", "gamma_d_dddot_used", "gamma_c", "gamma_c_dot",
                 "gamma_c_ddot")
COMMAND_OUT = ("h_d", "h_d_dot", "h_d_ddot", "h_d_dddot", "V_d", "V_d_dot")
MEASURED = ("V", "h", "gamma", "alpha", "q")
OUTER_OUT = ("beta_c", "gamma_d", "gamma_d_dot", "gamma_d_ddot", "gamma_d_time")
# [s] the command generator's and outer loop's step here: the one docs/outer-loop.md's
# cost was measured at (the system steps them at 0.02 s, study/system.py)
OUTER_DT = 0.05
# (horizon [s], runs) of each model when --horizon / --runs are not given
DEFAULTS = {"plant": (20.0, 5), "inner": (20.0, 5), "outer": (200.0, 3)}


def best_cycle_time(fmu_path: Path, dt: float, input_names, rows, output_names,
                    runs: int, initial_inputs=None) -> float:
    """Best wall time [s] of ``len(rows)`` step cycles over ``runs`` fresh instances, the
    way a simple fmpy master pays them (FMU2Slave builds ctypes arrays per call; the
    project's master avoids that, ``cosim/fast_path.py``).

    Parameters
    ----------
    fmu_path : Path
    dt : float
        Communication step [s].
    input_names, output_names : sequence of str
        Variables set before and read after each doStep.
    rows : sequence of sequences of float
        The input values of each step, in ``input_names`` order.
    runs : int
    initial_inputs : sequence of float, optional
        Values of ``input_names`` set in Initialization Mode (default: none set).
    """
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(fmu_path))
    inputs = [vr[name] for name in input_names]
    outputs = [vr[name] for name in output_names]
    best = float("inf")
    try:
        for run in range(runs):
            slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                              modelIdentifier=md.coSimulation.modelIdentifier,
                              instanceName=f"{md.modelName}{run}")
            slave.instantiate()
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            if initial_inputs is not None:
                slave.setReal(inputs, list(initial_inputs))
            slave.exitInitializationMode()
            set_real, do_step, get_real = slave.setReal, slave.doStep, slave.getReal
            t = 0.0
            start = time.perf_counter()
            for values in rows:
                set_real(inputs, values)
                do_step(t, dt)
                get_real(outputs)
                t += dt
            best = min(best, time.perf_counter() - start)
            slave.terminate()
            slave.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    return best


def plant_fmu(fmu_path: Path, dt: float, n_steps: int, runs: int) -> float:
    """Best wall time [s] of ``n_steps`` FMU step cycles, over ``runs`` fresh instances,
    with the trim inputs held."""
    from plant import model

    trim = model.trim(15060.0, 110000.0, model.VehicleParameters())
    rows = [(trim.delta_e, trim.beta)] * n_steps
    return best_cycle_time(fmu_path, dt, ("delta_e", "beta_c"), rows, PLANT_OUTPUTS, runs)


def plant_model(dt: float, max_step: float, n_steps: int, runs: int) -> float:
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


def inner_inputs(n_steps: int, dt: float, outer_step: float = 0.05):
    """Input values per step: a varied flight near trim, command samples every outer_step."""
    from plant import model

    trim = model.trim(15060.0, 110000.0, model.VehicleParameters())
    ratio = round(outer_step / dt)
    rows = []
    for k in range(n_steps):
        t = k * dt
        tc = (k // ratio) * outer_step
        w = 0.3
        rows.append([15060.0 - 0.5 * t, 110000.0 + 20.0 * t,
                     0.005 * math.sin(w * t), trim.alpha + 0.002 * math.sin(1.1 * t),
                     0.003 * math.cos(1.7 * t),
                     0.005 * math.sin(w * tc), 0.005 * w * math.cos(w * tc),
                     -0.005 * w * w * math.sin(w * tc), tc])
    return rows


def inner_fmu(fmu_path: Path, dt: float, rows, runs: int, all_outputs: bool) -> float:
    """Best wall time [s] of len(rows) FMU step cycles, over ``runs`` fresh instances."""
    outputs = INNER_OUTPUTS if all_outputs else ("delta_e",)
    return best_cycle_time(fmu_path, dt, INNER_INPUTS, rows, outputs, runs, initial_inputs=rows[0])


def inner_pure(dt: float, rows, runs: int) -> dict[str, float]:
    """Best wall time [s] of the pure functions over the same inputs."""
    from controllers import inner_loop, regular_form, smc, ts_fuzzy

    p = inner_loop.InnerLoopParameters()
    control = inner_loop.inner_loop_control
    # The parts, on the operating points the whole loop sees.
    prepared = []
    for k, r in enumerate(rows):
        y_fd = inner_loop.command_at(k * dt, r[5], r[6], r[7], r[8])
        fm = regular_form.fast_model(r[0], r[1], p.vehicle)
        e = regular_form.errors(fm, r[2], r[3], r[4], y_fd)
        prepared.append((fm, e, y_fd, ts_fuzzy.ts_model(fm, e, y_fd, p.memberships)))
    times = {}
    for name in ("inner_loop_control", "ts_model", "sliding_mode_control"):
        best = float("inf")
        for _ in range(runs):
            start = time.perf_counter()
            if name == "inner_loop_control":
                for k, r in enumerate(rows):
                    control(k * dt, *r, p)
            elif name == "ts_model":
                for fm, e, y_fd, _ in prepared:
                    ts_fuzzy.ts_model(fm, e, y_fd, p.memberships)
            else:
                for _, e, _, ts in prepared:
                    smc.sliding_mode_control(p.gains, ts, e)
            best = min(best, time.perf_counter() - start)
        times[name] = best
    return times


def outer_pure(dt: float, n: int) -> tuple[float, float]:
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


def outer_fmus(paths: dict, dt: float, n: int) -> tuple[float, float]:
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


def outer_loop_figures() -> None:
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


def report_plant(paths: dict, horizon: float, runs: int) -> None:
    from plant.hsv_plant_fmu import DEFAULT_MAX_STEP, HypersonicVehicle

    dt = HypersonicVehicle.default_experiment.step_size
    n_steps = round(horizon / dt)
    simulated = n_steps * dt
    fmu = plant_fmu(paths["HypersonicVehicle"], dt, n_steps, runs)
    direct = plant_model(dt, DEFAULT_MAX_STEP, n_steps, runs)
    print(f"plant at communication step {dt:g} s, max_step {DEFAULT_MAX_STEP:g} s; "
          f"best of {runs} runs of {simulated:g} s simulated")
    print(f"{'':>28} {'ms wall / simulated s':>22} {'us / step':>10}")
    for name, wall in (("FMU in fmpy (set,step,get)", fmu), ("pure model, direct", direct)):
        print(f"{name:>28} {wall / simulated * 1e3:>22.3f} {wall / n_steps * 1e6:>10.2f}")
    print(f"200 s simulated would take {fmu / simulated * 200:.3f} s wall for the plant FMU")


def report_inner(paths: dict, horizon: float, runs: int, all_outputs: bool) -> None:
    from controllers.hsv_inner_loop_fmu import InnerLoop

    dt = InnerLoop.default_experiment.step_size
    n_steps = round(horizon / dt)
    rows = inner_inputs(n_steps, dt)
    fmu = inner_fmu(paths["InnerLoop"], dt, rows, runs, all_outputs)
    pure = inner_pure(dt, rows, runs)
    read = "every Real output" if all_outputs else "delta_e"
    print(f"InnerLoop at step {dt:g} s, default parameters; best of {runs} runs of "
          f"{n_steps} steps ({n_steps * dt:g} s simulated)")
    print(f"{'':>44} {'us / step':>10}")
    print(f"{'FMU in fmpy (set 9 inputs, step, get ' + read + ')':>44} "
          f"{fmu / n_steps * 1e6:>10.2f}")
    print(f"{'pure inner_loop_control':>44} {pure['inner_loop_control'] / n_steps * 1e6:>10.2f}")
    print(f"{'  of which T-S model (27 rules, blended)':>44} {pure['ts_model'] / n_steps * 1e6:>10.2f}")
    print(f"{'  of which sliding mode control':>44} "
          f"{pure['sliding_mode_control'] / n_steps * 1e6:>10.2f}")
    print(f"200 s at {dt:g} s would take {fmu / n_steps * round(200 / dt):.3f} s wall "
          "for the InnerLoop FMU")


def report_outer(paths: dict, horizon: float, runs: int) -> None:
    dt = OUTER_DT
    n = round(horizon / dt)
    pure = min(outer_pure(dt, n) for _ in range(runs))
    fmu = min(outer_fmus(paths, dt, n) for _ in range(runs))
    print(f"{n} steps of {dt:g} s ({horizon:g} s simulated), best of {runs}:")
    for label, (tc, to) in (("pure functions", pure), ("FMUs in fmpy  ", fmu)):
        print(f"  {label}: CommandGenerator {tc:.3f} s ({tc / n * 1e6:.1f} us/step), "
              f"OuterLoop {to:.3f} s ({to / n * 1e6:.1f} us/step), together {tc + to:.3f} s")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="*", metavar="MODEL",
                        help="plant, inner, outer (default: all three)")
    parser.add_argument("--horizon", type=float,
                        help="simulated s per run (default: plant 20, inner 20, outer 200)")
    parser.add_argument("--runs", type=int, help="runs, the best reported (default: 5, 5, 3)")
    parser.add_argument("--all-outputs", action="store_true",
                        help="inner: read every Real output each step, not only delta_e")
    parser.add_argument("--outer-loop-figures", action="store_true",
                        help="print the figures of docs/outer-loop.md instead")
    args = parser.parse_args(argv)
    unknown = [m for m in args.models if m not in DEFAULTS]
    if unknown:
        parser.error(f"unknown MODEL {', '.join(unknown)} (choose from {', '.join(DEFAULTS)})")
    if args.outer_loop_figures:
        outer_loop_figures()
        return 0
    models = args.models or list(DEFAULTS)
    if len(models) > 1:
        # One process per model: an FMU loaded here shares this interpreter and its
        # modules, so each model's measurement gets the process it would have alone.
        passed = [f"--{k.replace('_', '-')}={v}" for k, v in (("horizon", args.horizon),
                                                           ("runs", args.runs)) if v]
        passed += ["--all-outputs"] if args.all_outputs else []
        for model in models:
            subprocess.run([sys.executable, __file__, model, *passed], check=True)
        return 0
    from tooling.build import build_all

    paths = {p.stem: p for p in build_all(log=lambda *_: None)}
    for model in models:
        horizon, runs = DEFAULTS[model]
        horizon, runs = args.horizon or horizon, args.runs or runs
        if model == "plant":
            report_plant(paths, horizon, runs)
        elif model == "inner":
            report_inner(paths, horizon, runs, args.all_outputs)
        else:
            report_outer(paths, horizon, runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())

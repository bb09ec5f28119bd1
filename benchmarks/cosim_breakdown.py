"""Where the wall time of a co-simulation goes, measured by timers.

One extra run of the scenario through the FMUs with calibrated timers
(``time.perf_counter``) around each layer, in this process (a Python host
runs the FMUs' Python in its own interpreter, so the layers can be timed
from here), and one extra run of the direct loop with the same timers
around the mathematics:

* **mathematics**: the model functions each FMU's step calls (its model's
  ``update``) and those the direct loop calls (:data:`MATH`), summed;
* **adapters**: ``binary_step`` (the binary's one Python call per
  communication step: the kernel's compiled step, ``fmu_common.adapter``,
  or the interpreted ``FmuBase.binary_step``: the inputs stored, the checks,
  the model's ``update``, the output finiteness check) or ``FmuBase.do_step``
  minus the mathematics inside it;
* **get/set (Python)**: ``FmuBase.get_real`` / ``set_real`` called by the
  master's hot loop (recording excluded): with the project's binary only the
  first calls of each tuple, before it is known to be stepping (the rest is
  answered in C, ``docs/fmi-notes.md``);
* **crossing**: the master's ``FastPath`` calls (``fmi2SetReal``,
  ``fmi2DoStep``, ``fmi2GetReal`` through ctypes and the binary) minus the
  Python work inside them (the functions of ``FastPath.set_call``,
  ``step_call`` and ``get_call`` wrapped by timers);
* **recording**: ``Recorder.sample`` (its copies and its FMI reads);
* **master loop**: the timed run's wall time (without the timers' cost)
  minus all of the above.

The parts add up to the timed runs' wall times, which on a quiet machine
are within a few per cent of the untimed runs' (both are printed).  The
timed FMI run uses the master's Python loop (``loop="python"``: timers are
Python calls, the C loop, ``cosim/native/ticks.c``, would not call them);
:func:`layer_alone` times the loop a run uses by default (the C loop where
it builds) and, with ``--loop python``, the Python loop.

Each timer's own cost is measured on a no-op (:func:`_calibrate`) and
subtracted per call, from the layer it is counted in and from the layer
around it.

The breakdown is printed by ``benchmarks/bench_cosim.py`` (paper scenario),
beside the untimed runs.  Run as a script this module prints
:func:`layer_alone`: the FMI run and the direct loop with the mathematics
replayed from recorded answers, i.e. what everything but the mathematics
costs, untimed::

    python benchmarks/cosim_breakdown.py [SCENARIO] [--repeat 3] [--algorithm jacobi]
        [--loop python]
"""

from __future__ import annotations

import sys
import time
from collections import defaultdict

MATH = (("controllers.command", "outputs"), ("controllers.command", "advance"),
        ("controllers.outer_loop", "evaluate"), ("controllers.outer_loop", "advance_integrators"),
        ("controllers.inner_loop", "inner_loop_control"), ("plant.model", "integrate"),
        ("plant.model", "apply_actuator_limits"),
        # the FMUs' model shape (fmu_common.adapter): what their kernels call
        ("controllers.command", "update"), ("controllers.outer_loop", "update"),
        ("controllers.inner_loop", "update"), ("plant.integration", "update"))


class _Timers:
    def __init__(self):
        self.total = defaultdict(float)
        self.calls = defaultdict(int)
        self.stack: list[str] = []       # layers being timed, innermost last

    def wrap(self, layer: str, function):
        total, calls, stack, clock = self.total, self.calls, self.stack, time.perf_counter

        def timed(*args, **kwargs):
            if stack and (stack[-1] in ("recording",) and layer != "recording"
                          or stack[-1] == layer):
                return function(*args, **kwargs)     # counted in recording, or already
            stack.append(layer)
            t0 = clock()
            try:
                return function(*args, **kwargs)
            finally:
                total[layer] += clock() - t0
                calls[layer] += 1
                stack.pop()
        return timed


def _calibrate(n: int = 200000) -> tuple[float, float]:
    """(seconds a timer adds around a call, seconds it counts inside) per call."""
    timers = _Timers()

    def noop():
        return None
    wrapped = timers.wrap("noop", noop)
    best_plain = best_wrapped = 1e9
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            noop()
        best_plain = min(best_plain, time.perf_counter() - t0)
        timers.total.clear()
        t0 = time.perf_counter()
        for _ in range(n):
            wrapped()
        if time.perf_counter() - t0 < best_wrapped:
            best_wrapped = time.perf_counter() - t0
            inside = timers.total["noop"] / n
    return (best_wrapped - best_plain) / n, inside


def _patch(obj, name, replacement, undo):
    undo.append((obj, name, obj.__dict__.get(name, getattr(obj, name)) if isinstance(obj, type)
                 else getattr(obj, name)))
    setattr(obj, name, replacement)


def breakdown(setup, scenario, params) -> dict:
    """Seconds per layer (see the module docstring) for one run of ``setup``."""
    from study import direct
    from cosim import instance, master
    from study.runner import run

    added, inside = _calibrate()
    # the FMUs' modules: the first copy loaded in this process serves all FMUs
    base = sys.modules["fmu_common.base"]
    undo: list = []
    timers = _Timers()
    try:
        for module, name in MATH:
            mod = sys.modules[module]
            _patch(mod, name, timers.wrap("math", getattr(mod, name)), undo)
        # the direct loop first: only the mathematics is timed there
        t0 = time.perf_counter()
        direct.run_direct(scenario, params)
        direct_wall_timed = time.perf_counter() - t0
        direct_math, direct_calls = timers.total["math"], timers.calls["math"]
        timers.total.clear()
        timers.calls.clear()
        for name, layer in (("do_step", "python_step"), ("binary_step", "python_step"),
                            ("get_real", "python_get_set"), ("set_real", "python_get_set")):
            _patch(base.FmuBase, name, timers.wrap(layer, getattr(base.FmuBase, name)), undo)
        # an FMU of the model shape steps through its kernel: the instance's binary_step
        adapter = sys.modules["fmu_common.adapter"]
        model_init = adapter.ModelFmu.__dict__["__init__"]

        def timed_init(self, **kwargs):
            model_init(self, **kwargs)
            if "binary_step" in self.__dict__:
                self.binary_step = timers.wrap("python_step", self.binary_step)
        _patch(adapter.ModelFmu, "__init__", timed_init, undo)
        _patch(master.Recorder, "sample",
               timers.wrap("recording", master.Recorder.__dict__["sample"]), undo)
        init, step_call = instance.FastPath.__init__, instance.FastPath.__dict__["step_call"]

        def fast_init(self, *args, **kwargs):
            init(self, *args, **kwargs)
            self.set_call = (timers.wrap("fmi_call", self.set_call[0]), self.set_call[1])
            self.get_call = (timers.wrap("fmi_call", self.get_call[0]), self.get_call[1])

        def timed_step_call(self, h):
            function, args, t = step_call(self, h)
            return timers.wrap("fmi_call", function), args, t
        _patch(instance.FastPath, "__init__", fast_init, undo)
        _patch(instance.FastPath, "step_call", timed_step_call, undo)
        t0 = time.perf_counter()
        result = run(setup, loop="python")     # the timers are Python: the master's Python loop
        fmi_wall_timed = time.perf_counter() - t0
        if not result.complete:
            raise RuntimeError(result.error)
    finally:
        for obj, name, value in reversed(undo):
            setattr(obj, name, value)
    T, C = timers.total, timers.calls
    # a timer's cost: ``inside`` counted in its own layer, the rest in the layer around
    math = T["math"] - C["math"] * inside
    step = T["python_step"] - C["python_step"] * inside - C["math"] * added
    get_set = T["python_get_set"] - C["python_get_set"] * inside
    python_in_calls = C["python_step"] + C["python_get_set"]
    crossing = (T["fmi_call"] - C["fmi_call"] * inside - T["python_step"] - T["python_get_set"]
                - python_in_calls * (added - inside))
    recording = T["recording"] - C["recording"] * inside
    parts = {"mathematics": math, "adapters": step - math, "get/set (Python)": get_set,
             "crossing": crossing, "recording": recording}
    # the timed runs' walls without the timers' own cost: the parts add up to them
    fmi_wall = fmi_wall_timed - sum(C.values()) * added
    parts["master loop"] = fmi_wall - sum(parts.values())
    direct_wall = direct_wall_timed - direct_calls * added
    direct_math = direct_math - direct_calls * inside
    return {"fmi": parts, "fmi_wall": fmi_wall,
            "direct": {"mathematics": direct_math, "direct loop": direct_wall - direct_math},
            "direct_wall": direct_wall, "calls": dict(C), "timer_us": (added * 1e6, inside * 1e6)}


# ---------------------------------------------------------------------- the layer alone
def layer_alone(setup, scenario, params, repeat: int = 3, algorithm=None, loop="auto") -> dict:
    """Wall seconds of the FMI run and of the direct loop with the mathematics
    replaced by its recorded answers: what the FMI layer costs alone.

    One run of each records, in call order, what every function of
    :data:`MATH` returns; the timed runs (best of ``repeat``, alternately)
    replay those answers in the same order, so every layer around the
    mathematics does exactly the work of a real run (the trajectory is the
    real one) while the mathematics costs one list pop per call.  The pops'
    own cost is measured (``replay_us``) and subtracted.  Wall and CPU time
    of this process (``fmi_cpu``, ``direct_cpu``: steadier when other work
    loads the machine).
    """
    from study import direct
    from study.runner import run

    def run_fmi():
        result = run(setup, algorithm=algorithm, loop=loop)
        if not result.complete:
            raise RuntimeError(result.error)

    def run_direct():
        direct.run_direct(scenario, params)

    walls = {}
    for label, job in (("fmi", run_fmi), ("direct", run_direct)):
        answers = {key: [] for key in MATH}
        undo: list = []
        try:
            for key in MATH:
                mod = sys.modules[key[0]]
                original, log = getattr(mod, key[1]), answers[key]

                def recording(*args, _original=original, _log=log, **kwargs):
                    value = _original(*args, **kwargs)
                    _log.append(value)
                    return value
                _patch(mod, key[1], recording, undo)
            job()
        finally:
            for obj, name, value in reversed(undo):
                setattr(obj, name, value)
        walls[label] = (job, answers)

    def replaying(answers, undo):
        calls = 0
        for key, log in answers.items():
            mod = sys.modules[key[0]]
            pop = iter(log).__next__      # the answers in call order
            calls += len(log)

            def replay(*args, _pop=pop, **kwargs):
                return _pop()
            _patch(mod, key[1], replay, undo)
        return calls

    # the cost of one replayed call (a Python call of the stub)
    def stub(*args, _pop=iter(range(10**6)).__next__, **kwargs):
        return _pop()
    best = 1e9
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(100000):
            stub(1, 2, 3)
        best = min(best, (time.perf_counter() - t0) / 100000)
    out = {"replay_us": best * 1e6}
    best_walls = {"fmi": 1e9, "direct": 1e9, "fmi_cpu": 1e9, "direct_cpu": 1e9}
    for _ in range(repeat):
        for label, (job, answers) in walls.items():
            undo = []
            try:
                calls = replaying(answers, undo)
                t0, c0 = time.perf_counter(), time.process_time()
                job()
                wall = time.perf_counter() - t0 - calls * best
                cpu = time.process_time() - c0 - calls * best
            finally:
                for obj, name, value in reversed(undo):
                    setattr(obj, name, value)
            best_walls[label] = min(best_walls[label], wall)
            best_walls[f"{label}_cpu"] = min(best_walls[f"{label}_cpu"], cpu)
            out[f"{label}_calls"] = calls
    out.update(best_walls)
    return out


def main(argv=None) -> int:
    """``python benchmarks/cosim_breakdown.py [SCENARIO] [--repeat N] [--algorithm A]``:
    the layer alone (:func:`layer_alone`; the timed breakdown is bench_cosim.py's)."""
    import argparse
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from study.runner import prepare
    from study.scenario import load_scenario
    from tooling.build import build_all

    parser = argparse.ArgumentParser(description=main.__doc__.split("\n")[0])
    parser.add_argument("scenario", nargs="?", default="paper_square_wave")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"))
    parser.add_argument("--loop", choices=("auto", "c", "python"), default="auto",
                        help="the master's hot loop of the untimed runs (cosim.master.simulate)")
    args = parser.parse_args(argv)
    build_all(log=lambda *_: None)
    scenario = load_scenario(args.scenario)
    setup = prepare(scenario)
    params = {c.name: dict(c.parameters) for c in setup.components}
    import os
    print(f"{args.scenario}: load average {os.getloadavg()[0]:.2f}")
    alone = layer_alone(setup, scenario, params, args.repeat, args.algorithm, args.loop)
    print(f"  mathematics replayed ({alone['fmi_calls']} calls, {alone['replay_us']:.3f} us each "
          f"subtracted), best of {args.repeat}: FMI layer {alone['fmi']:.3f} s, "
          f"direct loop {alone['direct']:.3f} s (CPU time: {alone['fmi_cpu']:.3f} s, "
          f"{alone['direct_cpu']:.3f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

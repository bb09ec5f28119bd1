"""The steps of a scenario and the work it asks for (``[steps]``, the limits).

Every component's communication step (``[steps]`` over the defaults of
:mod:`study.system`) must share a base step and divide the run, as the master
checks (:func:`cosim.timing.base_step`, :func:`cosim.timing.ticks`); the run
must stay within :data:`MAX_BASE_STEPS` and :data:`MAX_RECORDED_ROWS` and
inside the times doubles resolve (:data:`TIME_RESOLUTION`).  The limits are
documented in ``docs/scenarios.md``; campaigns check a changed step or stop
time with :func:`read_steps` too.
"""

from __future__ import annotations

import math

from study import system
from cosim.timing import ConfigurationError, base_step, ticks
from study.reader import Reader, ScenarioError
from cosim.timing import to_fraction

# Limits on the work a scenario may ask for, refused before anything runs.
# Measured (benchmarks/bench_cosim.py, the paper scenario on this 2-core
# machine): about 0.1 ms of wall time per base step with the four FMUs, and
# 8 bytes per recorded value (a row of the paper scenario holds time and 22
# signals: 0.18 kB in memory and 0.35 kB of CSV).
MAX_BASE_STEPS = 10_000_000
"""At most this many base steps per run: about 20 minutes of wall time."""
MAX_RECORDED_ROWS = 1_000_000
"""At most this many recorded rows: about 0.2 GB in memory and 0.35 GB of CSV."""
TIME_RESOLUTION = 1e-6
"""The run's times must be resolved to this fraction of the base step: the
spacing of doubles (``math.ulp``) at ``start_time`` and ``stop_time`` at most
``TIME_RESOLUTION`` base steps.  Measured (the paper scenario over 2 s,
shifted to start at t0): h moves from the t0 = 0 run by 3e-6 ft at 1e7 s,
1e-4 ft at 1e9 s, 0.12 ft at 1e12 s; at 1e15 s doubles are 0.125 s apart and
a 0.01 s step cannot be told from no step (the plant then left its alpha
envelope).  With a base step of 0.01 s the bound is 2**26 s = 6.7e7 s."""


def read_steps(r: Reader, start: float, stop: float, output_interval: float):
    """Every component's communication step [s] (``[steps]`` over the system's defaults).

    The steps must share a base step (:func:`cosim.timing.base_step`) and
    divide the run (the master's own check), the output interval must be a
    multiple of the base step dividing the run, and the run must stay within
    :data:`MAX_BASE_STEPS` and :data:`MAX_RECORDED_ROWS`.
    """
    path = r.path
    steps = {c.name: c.step_size for c in system.COMPONENTS}
    reasons = {c.name: "default of study/system.py" for c in system.COMPONENTS}
    sr = r.sub("steps")
    if sr is not None:
        for comp in sr.table:
            if comp not in steps:
                raise sr.error(comp, f"no FMU {comp!r} in the system (components: "
                                     f"{', '.join(steps)})")
            steps[comp] = sr.number(comp, unit="s", positive=True)
            reasons[comp] = "set in the scenario"
        sr.finish()
    try:
        base, _ = base_step(steps)
    except ConfigurationError as exc:
        raise ScenarioError(path, "steps", str(exc)) from None
    duration = to_fraction(stop) - to_fraction(start)
    for comp, step in steps.items():
        try:   # the master's definition of "the step divides the run"
            ticks(duration, to_fraction(step), "the duration stop_time - start_time",
                   f"{comp}'s step")
        except ConfigurationError as exc:
            raise ScenarioError(path, f"steps.{comp}", f"{exc} (it must divide the run "
                                                       "into whole steps)") from None
    try:
        ticks(to_fraction(output_interval), base, "output_interval",
               "the base step (gcd of the steps)")
    except ConfigurationError as exc:
        raise r.error("output_interval", str(exc)) from None
    if (duration / to_fraction(output_interval)).denominator != 1:
        raise r.error("output_interval", f"{output_interval:g} s does not divide the duration "
                                         f"{float(duration):g} s")
    n_base = duration / base
    if n_base > MAX_BASE_STEPS:
        raise r.error("stop_time", f"the run from {start:g} s to {stop:g} s is {float(n_base):.3g} "
                                   f"base steps of {float(base):g} s, above the limit of "
                                   f"{MAX_BASE_STEPS:.0e} (about 0.1 ms each, the limit is "
                                   "about 20 minutes of wall time; docs/scenarios.md): "
                                   "shorten the run or lengthen the steps")
    check_time_resolution(r, start, stop, float(base))
    n_rows = duration / to_fraction(output_interval) + 1
    if n_rows > MAX_RECORDED_ROWS:
        raise r.error("output_interval", f"{output_interval:g} s over {float(duration):g} s "
                                         f"records {float(n_rows):.3g} rows, above the limit of "
                                         f"{MAX_RECORDED_ROWS:.0e} (about 0.2 GB in memory, "
                                         "0.35 GB of CSV; docs/scenarios.md): lengthen it")
    return steps, reasons


def check_time_resolution(r: Reader, start: float, stop: float, base: float) -> None:
    """Refuse a run whose times doubles cannot resolve to :data:`TIME_RESOLUTION` of
    the base step (the FMUs would step with wrong step lengths)."""
    fine = base * TIME_RESOLUTION
    limit = 2.0 ** (math.floor(math.log2(fine)) + 53)   # |t| below it: ulp(t) <= fine
    for key, value in (("start_time", start), ("stop_time", stop)):
        spacing = math.ulp(value)
        if spacing > fine:
            raise r.error(key, f"{value:g} s: doubles near it are {spacing:.3g} s apart, more "
                               f"than {TIME_RESOLUTION:g} of the base step {base:g} s, so the "
                               "steps' times and lengths cannot be represented: keep "
                               f"|start_time| and |stop_time| below {limit:.3g} s "
                               "(docs/scenarios.md)")

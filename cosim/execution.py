"""One run being stepped (libcosim's execution): the per-FMU records the
master steps (:class:`Simulator`), the schedule of base ticks, the clock,
the progress report and the hand-off between the Python loop and the C loop
(``cosim/native/ticks.c``) in :class:`Run`.

Set-up and initialization are :mod:`cosim.master`'s; the sampled table is
:class:`cosim.recorder.Recorder`'s.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass
from typing import Callable, Mapping, Optional, Sequence

from cosim.fast_path import FastPath
from cosim.fmi_status import FMI2_WARNING, OUTPUT_READS, FmuCallError
from cosim.instance import FmuInstance
from cosim.recorder import Recorder
from cosim.connection import Connection
from cosim.timing import ConfigurationError


@dataclass
class Simulator:
    """One FMU as the master steps it (libcosim's per-simulator record).

    ``gather`` lists, per connected input, ``(source outputs, index, input
    index)``: the hand-over copies ``source outputs[index]`` into
    ``fast.inputs[input index]``.  ``hand_over`` lists ``(input index,
    action)`` for the inputs an event acts on (:mod:`study.events`); empty
    without events, and then the step is the plain one.
    """

    name: str
    instance: FmuInstance
    ratio: int                 # communication step / base step
    step: float                # communication step [s]
    fast: FastPath
    inputs_from: list[Connection]
    gather: tuple = ()
    hand_over: tuple = ()

    def connect(self, simulators: Mapping[str, "Simulator"]) -> None:
        """Point each connected input at its source's output buffer."""
        self.gather = tuple(
            (simulators[c.source].fast.outputs,
             simulators[c.source].fast.output_names.index(c.source_variable), j)
            for j, c in enumerate(self.inputs_from))

    def set_inputs(self, t: float) -> None:
        """Hand the sources' current outputs over (no event applied): before the first step."""
        inputs = self.fast.inputs
        for src, i, j in self.gather:
            inputs[j] = src[i]
        self.fast.set_inputs(t)

    def copies(self) -> tuple:
        """``gather`` as runs ``(source outputs, i0, i1, j0, j1)``: inputs
        ``[j0, j1)`` take the source's outputs ``[i0, i1)``, one slice
        assignment per run of consecutive values (the same doubles, bit for
        bit, as element by element; a slice of 5 values costs about half)."""
        runs: list[list] = []
        for src, i, j in self.gather:
            last = runs[-1] if runs else None
            if last is not None and last[0] is src and last[2] == i and last[4] == j:
                last[2], last[4] = i + 1, j + 1
            else:
                runs.append([src, i, i + 1, j, j + 1])
        return tuple(tuple(r) for r in runs)

    def stepper(self, exchange_outputs: bool) -> Callable[[int, float], None]:
        """One communication step at base tick ``k``, time ``t``: hand-over, set, doStep, outputs.

        The one step of the Python loop: a closure over the FMI calls of
        :class:`cosim.fast_path.FastPath` (``set_call``, ``step_call``,
        ``get_call``), one Python frame per step.  ``exchange_outputs``
        False (Jacobi): the outputs are read after every FMU due has
        stepped (:func:`schedule`).
        """
        fast, hand_over = self.fast, self.hand_over
        inputs = fast.inputs
        set_real, set_args = fast.set_call
        get_real, get_args = fast.get_call
        do_step, step_args, t_c = fast.step_call(self.step)
        set_name, step_name, get_name = fast.names
        fail, warning = self.instance.fail, FMI2_WARNING
        runs = tuple(r for r in self.copies() if r[2] - r[1] > 1)
        singles = tuple((r[0], r[1], r[3]) for r in self.copies() if r[2] - r[1] == 1)
        sets = len(self.gather) > 0
        reads = exchange_outputs and len(fast.outputs) > 0

        def step(k: int, t: float) -> None:
            for src, i0, i1, j0, j1 in runs:
                inputs[j0:j1] = src[i0:i1]
            for src, i, j in singles:
                inputs[j] = src[i]
            for j, action in hand_over:          # events on connections (empty: none)
                inputs[j] = action(k, inputs[j])
            if sets:
                s = set_real(*set_args)
                if s > warning:
                    fail(set_name, s, t)
            t_c.value = t
            s = do_step(*step_args)
            if s > warning:
                fail(step_name, s, t)
            if reads:
                s = get_real(*get_args)
                if s > warning:
                    fail(get_name, s, t)
        return step


def schedule(simulators: Sequence[Simulator], jacobi: bool, n_ticks: int):
    """What happens at each base tick: ``(steps, output reads)`` for tick ``k % period``.

    Gauss-Seidel: each FMU due steps and publishes its outputs at once, in
    ``simulators`` order.  Jacobi: all FMUs due step, then their outputs are
    read.  The pattern repeats with the least common multiple of the ratios;
    beyond 10,000 base steps it is computed at each tick instead.
    """
    steppers = {s.name: s.stepper(not jacobi) for s in simulators}

    def due(k: int):
        now = [s for s in simulators if k % s.ratio == 0]
        return (tuple(steppers[s.name] for s in now),
                tuple(s.fast.get_outputs for s in now) if jacobi else ())

    period = math.lcm(*(s.ratio for s in simulators))
    if period <= 10_000:
        return [due(k) for k in range(period)], period

    class _Due:
        def __getitem__(self, k):
            return due(k)
    return _Due(), n_ticks + 1


LOOPS = ("auto", "c", "python")


def tick_loop(loop: str):
    """``(the C loop's module or None, why not or None)`` for ``loop`` (:data:`LOOPS`)."""
    if loop not in LOOPS:
        raise ConfigurationError(f"loop {loop!r}: expected one of {LOOPS}")
    if loop == "python":
        return None, None
    from cosim.native import stepper_module

    module, why_not = stepper_module()
    if module is None and loop == "c":
        raise ConfigurationError(f"loop 'c': the master's C loop is not available ({why_not})")
    return module, why_not


class Clock:
    """Where the run is: the time reached and the base ticks completed."""

    def __init__(self, t: float):
        self.t = t
        self.ticks_done = 0
        self.mid_tick = False      # stopped while the FMUs of a tick were stepping


def step_counts(order: Sequence[str], ratios: Mapping[str, int], clock: Clock,
                 failed: Optional[FmuCallError], jacobi: bool) -> dict[str, int]:
    """``fmi2DoStep`` calls that returned, per FMU, after ``clock.ticks_done`` whole base ticks.

    In a tick that failed, the FMUs due before the failing one (stepping
    order) stepped, and the failing one too if what failed was reading its
    outputs (Jacobi: then every FMU due had stepped).  Counted afterwards, so
    the hot loop counts nothing.
    """
    ticks = clock.ticks_done
    steps = {name: -(-ticks // ratios[name]) for name in order}
    if failed is not None and clock.mid_tick and failed.component in steps:
        due = [name for name in order if ticks % ratios[name] == 0]
        if jacobi and failed.function in OUTPUT_READS:
            stepped = due
        else:
            stepped = due[:due.index(failed.component)] if failed.component in due else []
            if failed.function in OUTPUT_READS:
                stepped.append(failed.component)
        for name in stepped:
            steps[name] += 1
    return steps


class Progress:
    """The progress report: ``report(t, stop_time, wall seconds)`` about every ``every`` wall seconds."""

    def __init__(self, report, every: float, stop: float, wall0: float):
        self.report, self.every, self.stop, self.wall0 = report, every, stop, wall0
        self.next = _time.perf_counter() + every

    def __call__(self, t: float) -> None:
        """At a sample at time ``t`` [s]."""
        if self.report is not None and _time.perf_counter() >= self.next:
            self.report(t, self.stop, _time.perf_counter() - self.wall0)
            self.next = _time.perf_counter() + self.every


# Rows the C loop records per call: it returns to Python about every
# ROWS_PER_CALL output intervals, for the progress report (every interval
# when a report is asked for at every sample, progress_every <= 0).
ROWS_PER_CALL = 256


class Run:
    """One run being stepped (libcosim's execution): the simulators, the
    schedule, the clock, the recorder and the progress report.

    :meth:`advance` steps base ticks through the C loop
    (``cosim/native/ticks.c``) when ``native`` is its module and every FMU's
    fast path has a C form (``FastPath.native``: FMI 2.0 and 3.0), else
    through the Python loop (:meth:`_python_ticks`, the
    oracle the C loop is tested against).  The C loop hands the ticks at
    which an FMU with event actions on its inputs is due back to the Python
    loop, lets Python sample one row every :data:`ROWS_PER_CALL` (a new
    chunk, the progress report), and reports a refused call for Python to
    raise through :meth:`FmuInstance.fail` as the Python loop does.
    """

    def __init__(self, simulators: Sequence[Simulator], jacobi: bool, n_ticks: int,
                 start: float, base: float, record_every: int, recorder: Recorder,
                 progress: Progress, native=None):
        self.simulators, self.jacobi = list(simulators), jacobi
        self.start, self.base, self.record_every = start, base, record_every
        self.recorder, self.progress, self.native = recorder, progress, native
        self.clock = Clock(start)
        self.schedule, self.period = schedule(simulators, jacobi, n_ticks)
        self.native_ran = False

    def advance(self, k_from: int, k_to: int) -> None:
        """Base ticks ``k_from`` .. ``k_to - 1``: the FMUs due step, rows recorded."""
        stepper = self._stepper()
        if stepper is None:
            self._python_ticks(k_from, k_to)
        else:
            self._native_ticks(stepper, k_from, k_to)

    def _python_ticks(self, k_from: int, k_to: int) -> None:
        """The Python loop: per tick one schedule lookup, the due FMUs' steps (each a
        closure over ctypes objects, :meth:`Simulator.stepper`) and, for Jacobi,
        their output reads."""
        schedule, period, start, base = self.schedule, self.period, self.start, self.base
        record_every, sample = self.record_every, self.recorder.sample
        progress = self.progress if self.progress.report is not None else None
        k, t = k_from, start + k_from * base
        try:
            for k in range(k_from, k_to):
                t = start + k * base
                steps, reads = schedule[k % period]
                for step in steps:
                    step(k, t)
                for read in reads:
                    read(t)
                if (k + 1) % record_every == 0:
                    t = start + (k + 1) * base
                    sample(t)
                    if progress is not None:
                        progress(t)
        except BaseException:
            self._stopped(k, t)
            raise
        self.clock.t, self.clock.ticks_done = start + k_to * base, k_to

    def _stopped(self, k: int, t: float) -> None:
        """Where the run stopped, at tick ``k``: ``t`` is the tick's time, or its
        end once the tick's row is being recorded."""
        clock = self.clock
        clock.t = t
        clock.mid_tick = t == self.start + k * self.base
        clock.ticks_done = k + (not clock.mid_tick)

    def _stepper(self):
        """The C loop's ``Stepper`` for the recorder as it is now, or None (Python loop)."""
        if self.native is None or any(s.fast.native is None for s in self.simulators):
            return None
        spec = self.recorder.native()
        if spec is None:
            return None
        row_copies, reads, self._read_origins = spec
        index = {s.name: i for i, s in enumerate(self.simulators)}
        fmus = tuple((*s.fast.native, s.step, s.ratio, bool(s.hand_over),
                      tuple((index[c.source], i, j) for (_, i, j), c in zip(s.gather, s.inputs_from)))
                     for s in self.simulators)
        return self.native.Stepper(
            fmus, tuple((col, index[name], i) for col, name, i in row_copies), reads,
            self.jacobi, self.start, self.base, self.record_every,
            len(self.recorder.columns) + 1, (self.simulators, self.recorder))

    def _native_ticks(self, stepper, k_from: int, k_to: int) -> None:
        """The C loop over ``k_from`` .. ``k_to - 1`` (:class:`Run`)."""
        native, recorder, start, base = self.native, self.recorder, self.start, self.base
        # a report asked for at every sample: every row in Python
        per_call = 0 if self.progress.report is not None and self.progress.every <= 0 else ROWS_PER_CALL
        self.native_ran = True
        k = k_from
        while k < k_to:
            chunk, row = recorder.buffer()
            try:
                reason, k, row, which, call, status = stepper.run(
                    k, k_to, chunk, row, min(len(chunk), row + per_call))
            except BaseException:         # a signal (KeyboardInterrupt) at a tick's start
                recorder.filled(stepper.row)
                self._stopped(stepper.k, start + stepper.k * base)
                raise
            recorder.filled(row)
            if reason == native.DONE:
                break
            if reason == native.PYTHON_TICK:
                self._python_ticks(k, k + 1)
            elif reason == native.SAMPLE:
                t = start + (k + 1) * base
                try:
                    recorder.sample(t)
                    self.progress(t)
                except BaseException:
                    self._stopped(k, t)
                    raise
            elif reason == native.STEP_FAILED:
                s, t = self.simulators[which], start + k * base
                self._stopped(k, t)
                s.instance.fail(s.fast.names[call], status, t)
            else:                             # READ_FAILED in the sample after tick k
                name, getter = self._read_origins[which]
                self._stopped(k, start + (k + 1) * base)
                recorder.instance(name).check(getter, status)
            k += 1
        self.clock.t, self.clock.ticks_done = start + k_to * base, k_to

"""Multi-rate co-simulation master on fmpy's ``FMU2Slave``.

Algorithm (``docs/cosimulation.md`` has the reasoning and the measurements):

* **Base step.**  Each FMU has its own communication step ``H_i``; the base
  step ``h`` is their greatest common divisor, so every ``H_i = n_i h`` with an
  integer ``n_i``.  Steps that share no reasonable base step (a ratio that is
  not a simple fraction) are refused with :class:`ConfigurationError`.
* **Schedule.**  Time advances in base steps ``t_k = t0 + k h``; FMU ``i``
  steps at ``t_k`` when ``k`` is a multiple of ``n_i``, from ``t_k`` to
  ``t_k + H_i``.  Between its steps its outputs are held (the master re-sends
  the last values it read).
* **Gauss-Seidel** (default): at ``t_k`` the FMUs due step one after the other
  in signal-flow order; each is given the newest outputs of the FMUs before
  it.  With command -> outer -> inner -> plant, the plant integrates
  ``[t_k, t_k + H)`` with the control computed from its state at ``t_k``.
  **Jacobi**: every FMU due at ``t_k`` is given the outputs as they were
  before any of them stepped at ``t_k``; outputs are exchanged after all have
  stepped.  This is what most parallel masters (libcosim) do.
* **Initialization.**  All FMUs enter initialization mode with their
  parameters set.  They then exit it one at a time, in an order computed from
  the data flow: next is an FMU whose connected inputs all come from FMUs
  already initialized; when only a loop is left, the FMU whose outputs after
  initialization are its state whatever its inputs (the plant,
  ``initial_outputs_from_state``) is initialized first
  (:func:`initialization_order`).  Before each exit the FMU is given the valid
  outputs of the FMUs already initialized, so a controller computes its
  initial outputs from real measurements (``FmuBase.initialize``), never from
  zeros.  The plant's inputs at ``t0`` are the controllers' initial outputs,
  set after every FMU has left initialization and before the first step.
* **Recording.**  At every output interval (a multiple of the base step, and
  at ``t0``) the chosen variables are read into a row of a NumPy structured
  array with a ``time`` column; each holds the value its FMU publishes at that
  communication point (the plant's state at ``t``; a controller's output of
  its last step).
* **Errors.**  A status worse than ``fmi2Warning`` from any call stops the
  run: the result keeps the rows recorded so far, ``complete = False`` and an
  error message naming the FMU, the function, the time, the status and the
  FMU's own logged messages.

The hot loop calls the shared libraries' ``fmi2SetReal`` / ``fmi2DoStep`` /
``fmi2GetReal`` on pre-built buffers (:mod:`cosim.instance`): in C
(``cosim/native/ticks.c``, :class:`_Run`) when the extension builds and
every FMU is FMI 2.0, else in Python through ctypes; the results are the
same bit for bit.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Callable, Mapping, Optional, Sequence

import numpy as np

from cosim.instance import (FMI2_WARNING, OUTPUT_READS, READ_GETTERS, FastPath, FmuCallError, FmuInstance, ModelInfo,
                            model_info, open_instance)
from cosim.system import Connection
from cosim.timing import ConfigurationError, check_run, event_ticks

GAUSS_SEIDEL = "gauss-seidel"
JACOBI = "jacobi"
ALGORITHMS = (GAUSS_SEIDEL, JACOBI)

@dataclass(frozen=True)
class ComponentSetup:
    """One FMU instance as the master runs it: the FMU file, the step and the
    parameter values of one run.

    Not a second name for :class:`cosim.system.Component` (the system
    description's default for a component: model name, default step): a
    scenario resolves each ``Component`` into one ``ComponentSetup``
    (:func:`cosim.runner.prepare`), and the master also runs FMUs that are no
    part of the system (the tests' Ticker FMUs).
    """

    name: str
    path: Path
    step: float                                   # communication step [s]
    parameters: Mapping[str, object] = field(default_factory=dict)
    # outputs after initialization depend on parameters and state only:
    # initialized first when a loop must be broken (see initialization_order)
    initial_outputs_from_state: bool = False


@dataclass
class SimulationResult:
    """What a run produced.

    Attributes
    ----------
    data : ndarray
        Structured array, a ``time`` column [s] then one column per recorded
        variable, named ``component.variable``.
    complete : bool
        False if an FMU error stopped the run before the stop time.
    error : str or None
        The error message when not complete.
    units, descriptions : dict
        Per column, from the modelDescriptions.
    steps : dict
        Number of ``fmi2DoStep`` calls per component.
    base_step : float
        [s]
    ratios : dict
        Communication step / base step per component.
    algorithm : str
    init_order : list of str
        The order in which the FMUs left initialization mode.
    wall_time : float
        Wall-clock time of initialization plus stepping [s].
    notes : list of str
        Things the user should know (e.g. an initialization loop that could
        not be broken by declared dependencies).
    events : list of dict
        The scenario's events (``name``, ``time``, ``until`` [s], ``what``),
        for marking results and figures (:mod:`cosim.events`).
    """

    data: np.ndarray
    complete: bool
    error: Optional[str]
    units: dict[str, str]
    descriptions: dict[str, str]
    steps: dict[str, int]
    base_step: float
    ratios: dict[str, int]
    algorithm: str
    init_order: list[str]
    wall_time: float
    start_time: float
    stop_time: float
    notes: list[str] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)

    @property
    def simulated_time(self) -> float:
        """Simulated time actually covered [s]."""
        if len(self.data) == 0:
            return 0.0
        return float(self.data["time"][-1] - self.start_time)


# ---------------------------------------------------------------------------
# The master


def _check_system(components: Sequence[ComponentSetup], links: Sequence[Connection],
                  order: Sequence[str], record: Sequence[str],
                  infos: Mapping[str, ModelInfo]) -> None:
    names = [c.name for c in components]
    if len(set(names)) != len(names):
        raise ConfigurationError(f"component names are not unique: {names}")
    if sorted(order) != sorted(names):
        raise ConfigurationError(f"the stepping order {list(order)} must name every component "
                                 f"exactly once: {names}")
    seen_targets = {}
    for link in links:
        for comp, var, causality in ((link.source, link.source_variable, "output"),
                                     (link.target, link.target_variable, "input")):
            if comp not in infos:
                raise ConfigurationError(f"connection {_link_text(link)}: no component {comp!r} "
                                         f"(components: {', '.join(names)})")
            v = infos[comp].variables.get(var)
            if v is None:
                raise ConfigurationError(f"connection {_link_text(link)}: {infos[comp].model_name} "
                                         f"has no variable {var!r}")
            if v.causality != causality:
                raise ConfigurationError(f"connection {_link_text(link)}: {comp}.{var} is "
                                         f"{v.causality}, expected {causality}")
            if v.type != "Real":
                raise ConfigurationError(f"connection {_link_text(link)}: {comp}.{var} is "
                                         f"{v.type}; connections carry Real values")
        key = (link.target, link.target_variable)
        if key in seen_targets:
            raise ConfigurationError(f"input {link.target}.{link.target_variable} is fed twice: "
                                     f"{_link_text(seen_targets[key])} and {_link_text(link)}")
        seen_targets[key] = link
        src_unit = infos[link.source].variables[link.source_variable].unit
        dst_unit = infos[link.target].variables[link.target_variable].unit
        if src_unit != dst_unit:
            raise ConfigurationError(f"connection {_link_text(link)}: unit {src_unit!r} feeds "
                                     f"unit {dst_unit!r}")
    for column in record:
        comp, _, var = column.partition(".")
        if comp not in infos or var not in infos[comp].variables:
            raise ConfigurationError(f"recorded variable {column!r}: "
                                     + (f"no component {comp!r}" if comp not in infos else
                                        f"{infos[comp].model_name} has no variable {var!r}"))
        if infos[comp].variables[var].type not in ("Real", "Integer", "Boolean", "Enumeration"):
            raise ConfigurationError(f"recorded variable {column!r} is not numeric")
    for c in components:
        for pname in c.parameters:
            v = infos[c.name].variables.get(pname)
            if v is None:
                raise ConfigurationError(f"parameter {c.name}.{pname}: {infos[c.name].model_name} "
                                         "has no such variable")
            if v.causality not in ("parameter", "input"):
                raise ConfigurationError(f"{c.name}.{pname} is {v.causality}; only parameters "
                                         "(and input start values) can be set")


def _link_text(link: Connection) -> str:
    return f"{link.source}.{link.source_variable} -> {link.target}.{link.target_variable}"


def initialization_order(order: Sequence[str], links: Sequence[Connection],
                         infos: Mapping[str, ModelInfo],
                         from_state: Sequence[str] = ()) -> tuple[list[str], list[str]]:
    """The order in which the FMUs leave initialization mode.

    Next is the first FMU (in ``order``) whose connected inputs all come from
    FMUs already initialized.  When only loops remain, the loop is broken at

    1. an FMU named in ``from_state`` (its outputs after initialization are
       its initial state, whatever its inputs: the plant), else
    2. an FMU whose connected outputs' ``InitialUnknowns`` dependencies (what
       FMI 2.0 says the values after initialization depend on) name none of
       its unset inputs: exact, not noted, else
    3. an FMU whose connected outputs declare no dependency on its unset
       inputs in ``Outputs`` (only a hint: those describe stepping; a
       co-simulation FMU that changes its outputs only in doStep rightly
       declares none, yet may compute its initial outputs from its inputs),
       noted, else
    4. the first remaining FMU, noted.

    Returns
    -------
    order : list of str
    notes : list of str
        One per loop broken by rule 3 or 4: that FMU initialized with the
        start values of some inputs.
    """
    inputs_from = {name: [l for l in links if l.target == name] for name in order}
    done: list[str] = []
    notes: list[str] = []
    remaining = list(order)

    def pending(c: str) -> set[str]:
        return {l.target_variable for l in inputs_from[c] if l.source not in done}

    def independent(c: str, kind: str) -> bool:
        """Every connected output of ``c`` declares (``kind``: ``initial_dependencies``
        or ``dependencies``) no dependency on its unset inputs."""
        waiting = pending(c)
        deps = [getattr(infos[c].variables[l.source_variable], kind)
                for l in links if l.source == c]
        return all(d is not None and not (set(d) & waiting) for d in deps)

    while remaining:
        pick = next((c for c in remaining
                     if all(l.source in done for l in inputs_from[c])), None)
        if pick is None:
            pick = next((c for c in remaining if c in from_state), None)
        if pick is None:
            pick = next((c for c in remaining if independent(c, "initial_dependencies")), None)
        if pick is None:
            pick = next((c for c in remaining if independent(c, "dependencies")), None)
            if pick is not None:
                notes.append(f"initialization loop through {', '.join(remaining)} broken at "
                             f"{pick} (its outputs declare no dependency on its inputs); {pick} "
                             f"initialized with the start values of {', '.join(sorted(pending(pick)))}")
        if pick is None:
            pick = remaining[0]
            notes.append(f"initialization loop through {', '.join(remaining)}: no FMU is known to "
                         f"have outputs independent of its inputs; {pick} initialized first with "
                         "the start values of its inputs")
        done.append(pick)
        remaining.remove(pick)
    return done, notes


# ---------------------------------------------------------------------------
# The run in parts, as libcosim splits it: set-up (validation, the per-FMU
# records, initialization), a schedule, one step, a recorder.


@dataclass
class _Simulator:
    """One FMU as the master steps it (libcosim's per-simulator record).

    ``gather`` lists, per connected input, ``(source outputs, index, input
    index)``: the hand-over copies ``source outputs[index]`` into
    ``fast.inputs[input index]``.  ``hand_over`` lists ``(input index,
    action)`` for the inputs an event acts on (:mod:`cosim.events`); empty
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

    def connect(self, simulators: Mapping[str, "_Simulator"]) -> None:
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
        :class:`cosim.instance.FastPath` (``set_call``, ``step_call``,
        ``get_call``), one Python frame per step.  ``exchange_outputs``
        False (Jacobi): the outputs are read after every FMU due has
        stepped (:func:`_schedule`).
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


def _schedule(simulators: Sequence[_Simulator], jacobi: bool, n_ticks: int):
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


class Recorder:
    """Samples chosen variables into a NumPy table, growing in chunks (as FMPy's ``Recorder``).

    Nothing is allocated for the whole run up front: a run of 10^6 s at a
    0.05 s interval would need 2*10^7 rows; the table grows by
    ``chunk_rows`` rows at a time and only what was sampled is kept.

    Values the master already holds are taken, not read again (issue 11):
    a column that is a connected output of its FMU is copied from that FMU's
    :class:`cosim.instance.FastPath` output buffer, filled by the
    ``fmi2GetReal`` after its last step; only the other columns cost FMI
    calls (one per FMU and type).  The copy is the value a fresh read would
    return, because between an FMU's output read and a sample the master
    makes no call on that FMU (a step is set inputs, doStep, get outputs),
    with two exceptions, both read through FMI instead: the first row
    (after initialization the master sets every FMU's inputs after reading
    its outputs; :meth:`sample` with ``through_fmi``) and, for the rest of
    the run, an FMU whose parameters an event set between steps
    (:meth:`read_through_fmi`).

    Parameters
    ----------
    instances : mapping of component name to FmuInstance
    columns : sequence of str
        ``component.variable`` names; the result adds a ``time`` column first.
    chunk_rows : int
    held : mapping of component name to FastPath, optional
        The buffers of the outputs the master reads at each step.
    """

    def __init__(self, instances: Mapping[str, FmuInstance], columns: Sequence[str],
                 chunk_rows: int = 4096, held: Optional[Mapping[str, FastPath]] = None):
        self.columns = list(columns)
        self.chunk_rows = int(chunk_rows)
        self._chunks: list[np.ndarray] = []
        self._chunk = np.empty((0, len(self.columns) + 1))
        self._row = 0
        self._held = dict(held or {})
        self._instances = dict(instances)
        self._through_fmi: set[str] = set()
        # every column through FMI: (read, row indices) per instance
        self._readers = [self._reader(name, self._names(name)) for name in instances
                         if self._names(name)]
        self._build()

    def _names(self, name: str) -> list[str]:
        return [c.partition(".")[2] for c in self.columns if c.partition(".")[0] == name]

    def _reader(self, name: str, names: Sequence[str]):
        positions = [self.columns.index(f"{name}.{n}") + 1 for n in names]
        return self._instances[name].row_reader(names, positions)

    def _build(self) -> None:
        """The per-row work: copies from the held buffers, FMI reads for the rest."""
        self._copies = []           # (row indices, buffer view, indices in the buffer)
        self._held_readers = []
        self._held_copies = []      # (column, component, index in its outputs), for the C loop
        for name in self._instances:
            names = self._names(name)
            fast = self._held.get(name) if name not in self._through_fmi else None
            held = [n for n in names if fast is not None and n in fast.output_names]
            self._held_copies += [(self.columns.index(f"{name}.{n}") + 1, name,
                                   fast.output_names.index(n)) for n in held]
            if held:
                # one NumPy assignment per FMU: row[rows] = outputs[indices]
                self._copies.append((
                    np.array([self.columns.index(f"{name}.{n}") + 1 for n in held], dtype=np.intp),
                    np.ctypeslib.as_array(fast.outputs),
                    np.array([fast.output_names.index(n) for n in held], dtype=np.intp)))
            rest = [n for n in names if n not in held]
            if rest:
                self._held_readers.append(self._reader(name, rest))
                self._held_readers[-1].component = name
        self._copies = tuple(self._copies)
        self._held_readers = tuple(self._held_readers)

    def native(self) -> Optional[tuple]:
        """What :meth:`sample` does (without ``through_fmi``) for the C loop:
        ``(copies, reads, origins)`` with ``copies`` as ``(column, component,
        output index)``, ``reads`` as ``cosim/native/ticks.c`` takes them and
        ``origins`` ``(component, getter)`` per read; None when a read has no
        C form (FMI 3.0).  Valid until :meth:`read_through_fmi`."""
        reads, origins = [], []
        for reader in self._held_readers:
            if getattr(reader, "native", None) is None:      # a reader without a C form
                return None
            reads += reader.native
            origins += [(reader.component, READ_GETTERS[r[0]]) for r in reader.native]
        return tuple(self._held_copies), tuple(reads), tuple(origins)

    def instance(self, name: str) -> FmuInstance:
        return self._instances[name]

    def buffer(self) -> tuple[np.ndarray, int]:
        """``(chunk, row)``: the chunk :meth:`sample` fills and its next row
        (a full or empty chunk when :meth:`sample` would start a new one)."""
        return self._chunk, self._row

    def filled(self, row: int) -> None:
        """Rows of the current chunk up to ``row`` were written (by the C loop)."""
        self._row = row

    def read_through_fmi(self, name: str) -> None:
        """From now on read ``name``'s columns through FMI (its held outputs may be stale)."""
        if name in self._held and name not in self._through_fmi:
            self._through_fmi.add(name)
            self._build()

    def sample(self, t: float, through_fmi: bool = False) -> None:
        """Store the row at time ``t`` [s]: held values and the other columns read now
        (``through_fmi``: every column read now)."""
        if self._row == len(self._chunk):
            self._chunk = np.full((self.chunk_rows, len(self.columns) + 1), np.nan)
            self._chunks.append(self._chunk)
            self._row = 0
        row = self._chunk[self._row]
        row[0] = t
        if through_fmi:
            readers = self._readers
        else:
            readers = self._held_readers
            for where, buffer, index in self._copies:
                row[where] = buffer[index]
        for read_into in readers:
            read_into(row)
        self._row += 1

    @property
    def rows(self) -> int:
        return (len(self._chunks) - 1) * self.chunk_rows + self._row if self._chunks else 0

    def result(self, release: bool = False) -> np.ndarray:
        """The rows sampled so far as a structured array (``time`` then the columns).

        ``release``: free each chunk as soon as it is copied, and leave the
        recorder empty (the master, once at the end of a run): the table is
        then held about once at the moment of the copy, not twice (issue 11:
        peak memory of a long run).
        """
        dtype = np.dtype([("time", np.float64)] + [(c, np.float64) for c in self.columns])
        # chunk by chunk into the result: no concatenated copy of the whole
        # table (a third less peak memory for a long run, issue 11)
        data = np.empty(self.rows, dtype=dtype)
        chunks, last, last_rows = self._chunks, self._chunk, self._row
        if release:
            self._chunks, self._chunk, self._row = [], np.empty((0, len(self.columns) + 1)), 0
        start = 0
        for n in range(len(chunks)):
            rows = chunks[n][:last_rows] if chunks[n] is last else chunks[n]
            for i, name in enumerate(dtype.names):
                data[name][start:start + len(rows)] = rows[:, i]
            start += len(rows)
            if release:
                chunks[n] = rows = None     # the chunk's memory goes back now
        return data


def _initialize(components: Sequence[ComponentSetup], links: Sequence[Connection],
                order: Sequence[str], init_order: Sequence[str], ratios: Mapping[str, int],
                base_f: float, start_f: float, stop_f: float, log,
                instances: dict[str, FmuInstance]) -> list[_Simulator]:
    """Instantiate, set parameters, initialize in ``init_order``; the simulators in ``order``.

    ``instances`` is filled as the FMUs are instantiated, so the caller can
    free them whatever fails.
    """
    by_name = {c.name: c for c in components}
    for name in order:
        inst = open_instance(name, by_name[name].path, log=log)
        instances[name] = inst
        inst.setup_experiment(start_f, stop_f)
        inst.set_values(dict(by_name[name].parameters))
    for name in order:
        instances[name].enter_initialization()

    simulators = {}
    for name in order:
        outputs = list(dict.fromkeys(l.source_variable for l in links if l.source == name))
        inputs_from = [l for l in links if l.target == name]
        fast = instances[name].fast_path([l.target_variable for l in inputs_from], outputs)
        simulators[name] = _Simulator(name, instances[name], ratios[name], ratios[name] * base_f,
                                      fast, inputs_from)
    for s in simulators.values():
        s.connect(simulators)

    initialized = set()
    for name in init_order:
        s = simulators[name]
        # the valid outputs of the FMUs already initialized (FmuBase.initialize)
        s.instance.set_values({c.target_variable: src[i] for (src, i, _), c
                               in zip(s.gather, s.inputs_from) if c.source in initialized})
        s.instance.exit_initialization(start_f)
        initialized.add(name)
        s.fast.get_outputs(start_f)
    for name in order:      # the plant's inputs: the controllers' initial outputs
        simulators[name].set_inputs(start_f)
    return [simulators[name] for name in order]


def simulate(components: Sequence[ComponentSetup], links: Sequence[Connection], order: Sequence[str],
             start_time: float, stop_time: float, output_interval: float,
             record: Sequence[str], algorithm: str = GAUSS_SEIDEL,
             progress: Optional[Callable[[float, float, float], None]] = None,
             progress_every: float = 1.0,
             log: Optional[Callable[[str, int, str], None]] = None,
             events: Sequence = (), chunk_rows: int = 4096, loop: str = "auto") -> SimulationResult:
    """Co-simulate ``components`` from ``start_time`` to ``stop_time``.

    Parameters
    ----------
    components : sequence of ComponentSetup
        FMU path, communication step [s] and parameter values per instance.
    links : sequence of Connection
        Output-to-input connections (Real variables).
    order : sequence of str
        Gauss-Seidel stepping order (every component once).
    start_time, stop_time : float
        [s]; the duration must be an integer multiple of every step.
    output_interval : float
        [s]; an integer multiple of the base step.
    record : sequence of str
        ``component.variable`` names to record.
    algorithm : {"gauss-seidel", "jacobi"}
    progress : callable(t, stop_time, wall_seconds), optional
        Called about every ``progress_every`` wall seconds.
    log : callable(instance, status, message), optional
        Receives every message the FMUs log.
    events : sequence of cosim.events.ConnectionEvent / ParameterEvent
        Checked timed actions (:mod:`cosim.events`): applied on the
        connections when the master hands values over, and to tunable
        parameters (``fmi2SetReal``) between steps.
    chunk_rows : int
        Rows the result table grows by (:class:`Recorder`).
    loop : {"auto", "c", "python"}
        The hot loop: ``"auto"`` the C loop (``cosim/native/ticks.c``)
        where it builds and every FMU is FMI 2.0, else the Python loop (a
        note says why); ``"c"`` refuses to run without the C loop;
        ``"python"`` the Python loop.  The results are the same, bit for
        bit.  ``COSIM_LOOP=python`` in the environment makes ``"auto"``
        the Python loop.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ConfigurationError
        For an inconsistent set-up, before any FMU is loaded.
    """
    if algorithm not in ALGORITHMS:
        raise ConfigurationError(f"algorithm {algorithm!r}: expected one of {ALGORITHMS}")
    infos = {c.name: model_info(c.path) for c in components}
    _check_system(components, links, order, record, infos)
    base, ratios, n_ticks, record_every = check_run(
        {c.name: c.step for c in components}, start_time, stop_time, output_interval)
    base_f, start_f, stop_f = float(base), float(start_time), float(stop_time)
    plan = None
    if events:
        from cosim.event_actions import plan_events
        from cosim.event_checks import start_value
        parameters = {c.name: dict(c.parameters) for c in components}
        plan = plan_events(events, links, event_ticks(start_time, base),
                           lambda comp, name: start_value(comp, name, parameters, infos))

    columns = list(record)
    units = {"time": "s"}
    descriptions = {"time": "simulation time"}
    for column in columns:
        comp, _, var = column.partition(".")
        v = infos[comp].variables[var]
        units[column] = v.unit or "1"
        descriptions[column] = v.description
    instances: dict[str, FmuInstance] = {}
    run: Optional[_Run] = None
    error: Optional[str] = None
    init_order, notes = initialization_order(
        order, links, infos, [c.name for c in components if c.initial_outputs_from_state])
    native, why_not = _tick_loop(loop)
    wall0 = _time.perf_counter()
    clock = _Clock(start_f)
    failed: Optional[FmuCallError] = None
    try:
        simulators = _initialize(components, links, order, init_order, ratios, base_f,
                                 start_f, stop_f, log, instances)
        if plan is not None:
            for s in simulators:
                s.hand_over = tuple((j, plan.hand_over[(s.name, c.target_variable)])
                                    for j, c in enumerate(s.inputs_from)
                                    if (s.name, c.target_variable) in plan.hand_over)
        recorder = Recorder(instances, columns, chunk_rows,
                            held={s.name: s.fast for s in simulators})
        recorder.sample(start_f, through_fmi=True)
        run = _Run(simulators, algorithm == JACOBI, n_ticks, start_f, base_f, record_every,
                   recorder, _Progress(progress, progress_every, stop_f, wall0), native)
        clock = run.clock
        changes = plan.changes if plan is not None else {}
        k = 0
        # parameter events split the run into segments; the loop itself is
        # the same with or without events
        for k_change in sorted(kc for kc in changes if kc < n_ticks) + [n_ticks]:
            run.advance(k, k_change)
            k = k_change
            for comp, pname, value in (changes[k_change] if k_change < n_ticks else ()):
                instances[comp].time = clock.t = start_f + k_change * base_f
                instances[comp].set_values({pname: value})
                recorder.read_through_fmi(comp)
    except FmuCallError as exc:
        error, failed = str(exc), exc
    except KeyboardInterrupt:
        error = f"interrupted by the user at t = {clock.t:.6g} s"
    finally:
        for inst in instances.values():
            try:
                inst.terminate_and_free()
            except Exception:  # noqa: BLE001 - the run's own error matters more
                pass
    wall = _time.perf_counter() - wall0
    data = (run.recorder.result(release=True) if run is not None
            else Recorder({}, columns).result())
    if run is not None and why_not is not None and not run.native_ran:
        notes.append(f"the master's C loop is not available ({why_not}): its Python loop ran "
                     "(the same results, slower)")
    return SimulationResult(data=data, complete=error is None, error=error, units=units,
                            descriptions=descriptions,
                            steps=_step_counts(order, ratios, clock, failed,
                                               algorithm == JACOBI),
                            base_step=base_f, ratios=dict(ratios), algorithm=algorithm,
                            init_order=init_order, wall_time=wall, start_time=start_f,
                            stop_time=stop_f, notes=notes,
                            events=[e.mark() for e in events])


LOOPS = ("auto", "c", "python")


def _tick_loop(loop: str):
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


class _Clock:
    """Where the run is: the time reached and the base ticks completed."""

    def __init__(self, t: float):
        self.t = t
        self.ticks_done = 0
        self.mid_tick = False      # stopped while the FMUs of a tick were stepping


def _step_counts(order: Sequence[str], ratios: Mapping[str, int], clock: _Clock,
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


class _Progress:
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


class _Run:
    """One run being stepped (libcosim's execution): the simulators, the
    schedule, the clock, the recorder and the progress report.

    :meth:`advance` steps base ticks through the C loop
    (``cosim/native/ticks.c``) when ``native`` is its module and every FMU
    is FMI 2.0, else through the Python loop (:meth:`_python_ticks`, the
    oracle the C loop is tested against).  The C loop hands the ticks at
    which an FMU with event actions on its inputs is due back to the Python
    loop, lets Python sample one row every :data:`ROWS_PER_CALL` (a new
    chunk, the progress report), and reports a refused call for Python to
    raise through :meth:`FmuInstance.fail` as the Python loop does.
    """

    def __init__(self, simulators: Sequence[_Simulator], jacobi: bool, n_ticks: int,
                 start: float, base: float, record_every: int, recorder: "Recorder",
                 progress: _Progress, native=None):
        self.simulators, self.jacobi = list(simulators), jacobi
        self.start, self.base, self.record_every = start, base, record_every
        self.recorder, self.progress, self.native = recorder, progress, native
        self.clock = _Clock(start)
        self.schedule, self.period = _schedule(simulators, jacobi, n_ticks)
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
        closure over ctypes objects, :meth:`_Simulator.stepper`) and, for Jacobi,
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
        """The C loop over ``k_from`` .. ``k_to - 1`` (:class:`_Run`)."""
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



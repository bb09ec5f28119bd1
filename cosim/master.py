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
``fmi2GetReal`` (FMI 3.0: ``fmi3SetFloat64`` / ``fmi3DoStep`` /
``fmi3GetFloat64``) on pre-built buffers (:mod:`cosim.fast_path`): in C
(``cosim/native/ticks.c``, :class:`cosim.execution.Run`) when the extension
builds, else in Python through ctypes; the results are the same bit for bit.

This module holds the set-up (validation, initialization order,
initialization) and :func:`simulate`; the stepping is :mod:`cosim.execution`'s,
the recording :mod:`cosim.recorder`'s (:class:`Recorder` importable from here too).
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Optional, Sequence

import numpy as np

from cosim.execution import Clock, Progress, Run, Simulator, step_counts, tick_loop
from cosim.fmi_status import FmuCallError
from cosim.instance import FmuInstance, open_instance
from cosim.model_info import ModelInfo, model_info
from cosim.recorder import Recorder
from cosim.connection import Connection
from cosim.timing import ConfigurationError, check_run, event_ticks

GAUSS_SEIDEL = "gauss-seidel"
JACOBI = "jacobi"
ALGORITHMS = (GAUSS_SEIDEL, JACOBI)


@dataclass(frozen=True)
class ComponentSetup:
    """One FMU instance as the master runs it: the FMU file, the step and the
    parameter values of one run.

    Not a second name for :class:`study.system.Component` (the system
    description's default for a component: model name, default step): a
    scenario resolves each ``Component`` into one ``ComponentSetup``
    (:func:`study.runner.prepare`), and the master also runs FMUs that are no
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
        for marking results and figures (:mod:`study.events`).
    runtime : str or None
        Which runtime the FMUs' mathematics ran, when the caller knows it
        (``compiled`` or ``python``: :func:`study.runner.run` says).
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
    runtime: Optional[str] = None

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


def _initialize(components: Sequence[ComponentSetup], links: Sequence[Connection],
                order: Sequence[str], init_order: Sequence[str], ratios: Mapping[str, int],
                base_f: float, start_f: float, stop_f: float, log,
                instances: dict[str, FmuInstance]) -> list[Simulator]:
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
        simulators[name] = Simulator(name, instances[name], ratios[name], ratios[name] * base_f,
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
    events : sequence of study.events.ConnectionEvent / ParameterEvent
        Checked timed actions (:mod:`study.events`): applied on the
        connections when the master hands values over, and to tunable
        parameters (``fmi2SetReal``) between steps.
    chunk_rows : int
        Rows the result table grows by (:class:`Recorder`).
    loop : {"auto", "c", "python"}
        The hot loop: ``"auto"`` the C loop (``cosim/native/ticks.c``)
        where it builds (FMI 2.0 and 3.0 FMUs alike), else the Python loop (a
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
    run: Optional[Run] = None
    error: Optional[str] = None
    init_order, notes = initialization_order(
        order, links, infos, [c.name for c in components if c.initial_outputs_from_state])
    native, why_not = tick_loop(loop)
    wall0 = _time.perf_counter()
    clock = Clock(start_f)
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
        run = Run(simulators, algorithm == JACOBI, n_ticks, start_f, base_f, record_every,
                   recorder, Progress(progress, progress_every, stop_f, wall0), native)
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
                            steps=step_counts(order, ratios, clock, failed,
                                               algorithm == JACOBI),
                            base_step=base_f, ratios=dict(ratios), algorithm=algorithm,
                            init_order=init_order, wall_time=wall, start_time=start_f,
                            stop_time=stop_f, notes=notes,
                            events=[e.mark() for e in events])

"""Base class of the project's pythonfmu FMUs, assembled from one part per job.

pythonfmu's ``Fmi2Slave`` (the authoring API: variables and their types)
registers variables without units or ranges, accepts any call in any order,
lets any variable be set at any time, and saves only registered variables
in an FMU state.  Every FMU here needs the same fixes, one module each:

* :mod:`fmu_common.states` -- the FMI 2.0 co-simulation state machine (one
  table, :data:`ALLOWED_STATES`, checked in one place, ``_begin``), the
  refusals (:class:`FmuError`, ``fail``) and the fatal state;
* :mod:`fmu_common.variables` -- registration with units and ranges
  (:class:`VariableInfo`), guarded setters, fmi2Get/fmi2Set with their
  per-tuple tables while stepping;
* :mod:`fmu_common.fmu_state` -- the complete FMU state, saved, restored,
  serialized, refused unless complete, finite and of this FMU;
* :mod:`fmu_common.stepping` -- the project's binary's stepping protocol (one
  Python call per communication step) and the check of every output;
* this module -- :class:`FmuBase`, which assembles them: the lifecycle
  (setup, initialization, step, terminate) and the hooks an FMU implements.

Every value that crosses the interface is checked: inputs and parameters
finite and in range, times finite, outputs finite before a call returns, a
restored FMU state complete, a communication step within what the FMU can
compute in bounded time (:meth:`FmuBase.max_communication_step`).
``docs/plant.md`` lists the messages.
"""

from __future__ import annotations

import math
from typing import Callable

from fmu_common import bundle
from fmu_common.fmu_state import FmuState
from fmu_common.states import (ALLOWED_STATES, BEFORE_INITIALIZATION_END,  # noqa: F401 (re-exported)
                               PHASE_ERROR, PHASE_FATAL, PHASE_INITIALIZATION, PHASE_INSTANTIATED,
                               PHASE_SET_UP, PHASE_STEPPING, PHASE_TERMINATED, SETTABLE_STATES,
                               FmiStates, FmuError, guard_callbacks)
from fmu_common.stepping import SteppingProtocol
from fmu_common.variables import VariableInfo, Variables
# pythonfmu ships no type information (no py.typed): its names are Any to mypy.
from pythonfmu import Fmi2Slave  # type: ignore[import-untyped]


class FmuBase(Variables, FmuState, SteppingProtocol, FmiStates, Fmi2Slave):
    """Common FMI machinery: registration, the state machine, checks, state.

    Subclasses set ``author``, ``description`` and implement

    * :meth:`initialize` -- called in ``exit_initialization_mode``: validate
      parameters, set the initial internal state, compute the outputs so the
      FMU publishes valid values before its first step;
    * :meth:`step` -- advance from ``t`` by ``dt`` with the inputs held, then
      update the outputs;
    * :meth:`internal_state` / :meth:`restore_internal_state` -- the part of
      the state that is not a registered variable (integrators, filter states,
      flags), as JSON-serializable values;
    * optionally :meth:`max_communication_step` (a bound on one step's work)
      and :meth:`apply_tuned_parameters` (tunable parameters changed).
    """

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        guard_callbacks(cls, base=False)   # a subclass's own callbacks: fatal on a bug

    author = "hypersonic-fmi project"
    license = "MIT"
    version = "0.1.0"
    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.variable_info: dict[str, VariableInfo] = {}
        self.phase = PHASE_INSTANTIATED
        self.time = 0.0
        self.stop_time: float | None = None
        # Initialization Mode: outputs are computed on read (see get_real).
        self._provisional = False
        self._initial_outputs_stale = True
        self._tuned = False            # a tunable parameter changed since the last step
        self._checked_outputs: tuple[str, ...] | None = None
        self._held_booleans: tuple[str, ...] = ()
        self._output_values: Callable | None = None   # built by _held_output_getter
        self._held_getter: Callable | None = None     # _held_output_getter
        self._held_names: tuple[str, ...] | None = None   # _held_output_getter
        self._step_bound = math.inf                   # _step_bound_update
        self._computed_on_read: set[str] = set()   # outputs registered with a getter
        # Per-reference tables of fmi2GetReal / fmi2SetReal while stepping,
        # built once per tuple of value references (get_real, set_real).
        self._stepping_real: dict[str, tuple] = {}
        self._real_readers: dict[tuple, Callable] = {}
        self._real_writers: dict[tuple, tuple] = {}
        self._boolean_readers: dict[tuple, Callable] = {}
        # Refused at the first FMI call after instantiation, where the message
        # reaches the host's logger (an exception here would only say
        # "Failed to instantiate model").
        self._bundle_problem = bundle.loaded_package_problem(self.resources)


    # ------------------------------------------------------------------ FMI calls
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._begin("fmi2SetupExperiment")
        start = float(start_time)
        if not math.isfinite(start):
            self.fail(f"fmi2SetupExperiment: startTime = {start!r} s is not a finite time")
        if stop_time is not None:
            stop = float(stop_time)
            if not (math.isfinite(stop) and stop >= start):
                self.fail(f"fmi2SetupExperiment: stopTime = {stop!r} s must be a finite time "
                          f"not before startTime = {start!r} s")
            self.stop_time = stop
        if tolerance is not None:
            tol = float(tolerance)
            if not (math.isfinite(tol) and tol >= 0.0):
                self.fail(f"fmi2SetupExperiment: tolerance = {tol!r} must be finite and >= 0")
        self.time = start
        self.phase = PHASE_SET_UP

    def enter_initialization_mode(self):
        self._begin("fmi2EnterInitializationMode")
        self.phase = PHASE_INITIALIZATION
        self._initial_outputs_stale = True

    # In Initialization Mode FMI 2.0 lets a host read outputs and calculated
    # parameters, computed from the parameters and inputs set so far; masters
    # such as libcosim iterate get/set there until the values settle, then
    # exit initialization in parallel.  pythonfmu would return the start
    # values (V = 0 from the plant refused by a controller's input range), so
    # a read in Initialization Mode first runs initialize() provisionally:
    # nothing is logged and a refusal (inputs not settled yet) keeps the
    # previous values.  exit_initialization_mode runs it for real.
    def _provisional_initialize(self) -> None:
        self._provisional = True
        try:
            self.initialize()
        except (FmuError, ValueError, ArithmeticError):
            pass
        finally:
            self._provisional = False
            self._initial_outputs_stale = False

    def log(self, msg, *args, **kwargs):
        if not getattr(self, "_provisional", False):
            super().log(msg, *args, **kwargs)

    def exit_initialization_mode(self):
        self._begin("fmi2ExitInitializationMode")
        try:
            self.initialize()
        except FmuError:
            raise
        except ValueError as exc:  # a model function refused a value
            self.fail(str(exc))
        self._check_outputs("fmi2ExitInitializationMode")
        self._step_bound_update()
        self.phase = PHASE_STEPPING

    def do_step(self, current_time, step_size):
        self.binary_step(current_time, step_size, None, None)
        return True

    def terminate(self):
        self._begin("fmi2Terminate")
        self.phase = PHASE_TERMINATED

    # ------------------------------------------------------------------ hooks
    def initialize(self) -> None:  # pragma: no cover - every FMU overrides
        raise NotImplementedError

    def step(self, t: float, dt: float) -> None:  # pragma: no cover - every FMU overrides
        raise NotImplementedError

    def max_communication_step(self) -> float | None:
        """The largest communication step [s] one doStep computes; None: any.

        An FMU whose work grows with the step (the plant's fixed internal
        substeps) bounds it, so a huge step is refused at once instead of
        hanging the host; :meth:`max_communication_step_reason` says why.
        """
        return None

    def max_communication_step_reason(self) -> str:
        """Why :meth:`max_communication_step` is the bound (for the error message)."""
        return "the FMU's bound on one step's work"

    def apply_tuned_parameters(self) -> None:
        """Tunable parameters were set since the last step: rebuild what derives
        from them (called at the start of the next doStep; a ``ValueError``
        naming the parameter refuses the step)."""

    def internal_state(self) -> dict:
        """JSON-serializable internal state beyond the registered variables."""
        return {}

    def restore_internal_state(self, state: dict) -> None:
        """Restore :meth:`internal_state`; raise ``ValueError`` naming what is wrong."""


guard_callbacks(FmuBase, base=True)

"""Base class of the project's pythonfmu FMUs.

Why a base class: pythonfmu's ``Fmi2Slave`` registers variables without units
or ranges, accepts any call in any order, lets any variable be set at any
time, and saves only registered variables in an FMU state.  Every FMU here
needs the same fixes, so they live once, in this file:

* **one table of the FMI 2.0 co-simulation state machine**
  (:data:`ALLOWED_STATES`: the states in which each FMI function may be
  called, after Reference-FMUs' ``MASK_fmi2*``), checked in one place,
  :meth:`FmuBase._begin`, at the top of every FMI call (their
  ``BEGIN_FUNCTION``); which variable may be set in which state is the second
  table, :data:`SETTABLE_STATES`;
* every value that crosses the interface is checked: inputs and parameters
  finite and in range, times finite, outputs finite before a call returns
  (:meth:`FmuBase._check_outputs`), a restored FMU state complete, finite and
  of this FMU (:meth:`FmuBase._state_problem`), a communication step within
  what the FMU can compute in bounded time (:meth:`FmuBase.max_communication_step`);
* the complete FMU state (variables, state, time, internal state) is saved
  and restored;
* the project's binary steps the FMU with one Python call per communication
  step (:meth:`FmuBase._fmi2_step`, :meth:`FmuBase._fmi2_inputs`,
  :meth:`FmuBase._fmi2_held_outputs`; ``docs/fmi-notes.md``, "The stepping
  fast path"): what it does in C is only what these methods accept.

States (FMI 2.0, section 4.2.4, co-simulation): ``instantiated`` (with the
sub-state ``experimentSetUp`` once fmi2SetupExperiment was called, which
FMI 2.0 requires before fmi2EnterInitializationMode), ``initializationMode``,
``stepComplete``, ``terminated``, ``error`` (after a refusal: an
:class:`FmuError`; the instance then accepts only fmi2GetXXX, fmi2GetFMUstate,
fmi2SetFMUstate, which restores the saved state's phase, fmi2Terminate,
fmi2Reset and fmi2FreeInstance, the last two handled by the binary), and
``fatal`` (after an unexpected exception: nothing but fmi2FreeInstance).

Errors: :meth:`FmuBase.fail` raises :class:`FmuError` whose message names the
model, the instance, the time and what was refused (variable and value).
pythonfmu 0.7.0's C layer turns every exception into ``fmi2Fatal`` without
its text ("unknown error"), so ``fail`` also logs the message at error level
first (it reaches a host that instantiated with logging on); a binary that
reports the exception's message itself turns that off with
:attr:`FmuBase.log_failures` (one line per error).  ``docs/plant.md`` lists
the messages.
"""

from __future__ import annotations

import functools
import json
import math
import operator
import weakref
from dataclasses import dataclass
from typing import Callable, NoReturn, Optional

from fmu_common import bundle
# pythonfmu ships no type information (no py.typed): its names are Any to mypy.
from pythonfmu import Fmi2Slave  # type: ignore[import-untyped]
from pythonfmu.enums import Fmi2Status  # type: ignore[import-untyped]
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Variability  # type: ignore[import-untyped]
from pythonfmu.variables import Boolean, Integer, Real  # type: ignore[import-untyped]

# ---------------------------------------------------------------------- the state machine
PHASE_INSTANTIATED = "instantiated"
PHASE_SET_UP = "experimentSetUp"          # instantiated, after fmi2SetupExperiment
PHASE_INITIALIZATION = "initializationMode"
PHASE_STEPPING = "stepComplete"
PHASE_TERMINATED = "terminated"
PHASE_ERROR = "error"
PHASE_FATAL = "fatal"

# Before the end of initialization: parameters may still be inconsistent.
BEFORE_INITIALIZATION_END = frozenset({PHASE_INSTANTIATED, PHASE_SET_UP, PHASE_INITIALIZATION})
_ANY_BUT_FATAL = frozenset({PHASE_INSTANTIATED, PHASE_SET_UP, PHASE_INITIALIZATION,
                            PHASE_STEPPING, PHASE_TERMINATED, PHASE_ERROR})
_READABLE = frozenset({PHASE_INITIALIZATION, PHASE_STEPPING, PHASE_TERMINATED, PHASE_ERROR})
_WRITABLE = frozenset({PHASE_INSTANTIATED, PHASE_SET_UP, PHASE_INITIALIZATION, PHASE_STEPPING})

# The states in which each FMI function may be called (FMI 2.0 co-simulation;
# Reference-FMUs' MASK_fmi2*).  fmi2Instantiate, fmi2FreeInstance and fmi2Reset
# are the binary's (any state but a freed one).
ALLOWED_STATES: dict[str, frozenset[str]] = {
    "fmi2SetupExperiment": frozenset({PHASE_INSTANTIATED, PHASE_SET_UP}),
    "fmi2EnterInitializationMode": frozenset({PHASE_SET_UP}),
    "fmi2ExitInitializationMode": frozenset({PHASE_INITIALIZATION}),
    "fmi2DoStep": frozenset({PHASE_STEPPING}),
    "fmi2Terminate": frozenset({PHASE_STEPPING, PHASE_ERROR}),
    "fmi2GetReal": _READABLE,
    "fmi2GetInteger": _READABLE,
    "fmi2GetBoolean": _READABLE,
    "fmi2GetString": _READABLE,
    "fmi2SetReal": _WRITABLE,
    "fmi2SetInteger": _WRITABLE,
    "fmi2SetBoolean": _WRITABLE,
    "fmi2SetString": _WRITABLE,
    "fmi2GetFMUstate": _ANY_BUT_FATAL,
    "fmi2SetFMUstate": _ANY_BUT_FATAL,
}

# Why a call is refused, where the state alone does not say it.
_HINTS = {
    ("fmi2EnterInitializationMode", PHASE_INSTANTIATED): "call fmi2SetupExperiment first",
    ("fmi2DoStep", PHASE_INSTANTIATED): "initialization has not ended",
    ("fmi2DoStep", PHASE_SET_UP): "initialization has not ended",
    ("fmi2DoStep", PHASE_INITIALIZATION): "initialization has not ended",
    ("fmi2Terminate", PHASE_INSTANTIATED): "an instance that was never initialized is freed, "
                                           "not terminated",
    ("fmi2Terminate", PHASE_SET_UP): "an instance that was never initialized is freed, "
                                     "not terminated",
    ("fmi2Terminate", PHASE_INITIALIZATION): "initialization has not ended",
    **{(f"fmi2Get{t}", p): "values can be read from fmi2EnterInitializationMode on"
       for t in ("Real", "Integer", "Boolean", "String")
       for p in (PHASE_INSTANTIATED, PHASE_SET_UP)},
}

# The states in which a variable may be set, by (causality, variability)
# (FMI 2.0, section 4.2.4); a pair not listed is never set by a host.
SETTABLE_STATES: dict[tuple[str, str], frozenset[str]] = {
    ("parameter", "fixed"): frozenset({PHASE_INSTANTIATED, PHASE_SET_UP, PHASE_INITIALIZATION}),
    ("parameter", "tunable"): _WRITABLE,
    ("input", "continuous"): _WRITABLE,
    ("input", "discrete"): _WRITABLE,
}

_CAUSALITY = {
    "parameter": Fmi2Causality.parameter,
    "calculatedParameter": Fmi2Causality.calculatedParameter,
    "input": Fmi2Causality.input,
    "output": Fmi2Causality.output,
    "local": Fmi2Causality.local,
}
_STATE_KEYS = frozenset({"variables", "phase", "time", "internal"})


def _key(vrs):
    """``vrs`` as a tuple (a table key), or None if it is not a sequence of ints."""
    try:
        key = tuple(vrs)
        hash(key)
    except TypeError:
        return None
    return key


_isfinite = math.isfinite


class FmuError(ValueError):
    """A user's mistake the FMU refuses: bad value, wrong call order, invalid state."""


@dataclass
class VariableInfo:
    """Metadata of one FMU variable, beyond what pythonfmu writes.

    Kept per class so that the build can complete the modelDescription
    (units, ranges, dependencies) from the same declaration the FMU uses.
    """

    name: str
    causality: str
    type: str              # "Real" | "Boolean" | "Integer"
    unit: Optional[str]
    description: str
    start: object = None
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    variability: Optional[str] = None
    dependencies: Optional[tuple[str, ...]] = None  # outputs: inputs they depend on directly
    # Outputs: the inputs their value after initialization depends on (None:
    # ``dependencies``).  A sampled-data controller's outputs follow no input
    # within a step (``dependencies == ()``), but its initialization computes
    # them from the inputs then held.
    initial_dependencies: Optional[tuple[str, ...]] = None
    # A state derivative (Model Exchange): the name of the continuous state it
    # is the derivative of (FMI 2.0 ``derivative=``); its ``dependencies``
    # then name the states and inputs it depends on.
    derivative: Optional[str] = None


class FmuBase(Fmi2Slave):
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
        _guard_callbacks(cls)  # see the pythonfmu 0.7.0 workaround at the end of this file

    author = "hypersonic-fmi project"
    license = "MIT"
    version = "0.1.0"
    # fail() logs its message before raising: pythonfmu 0.7.0's binary does
    # not pass an exception's text to the host.  A binary that logs the
    # FmuError's message itself sets this False (the one switch).
    log_failures = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.variable_info: dict[str, VariableInfo] = {}
        self.phase = PHASE_INSTANTIATED
        self.time = 0.0
        self.stop_time: float | None = None
        _LIVE_INSTANCES.add(self)
        # Initialization Mode: outputs are computed on read (see get_real).
        self._provisional = False
        self._initial_outputs_stale = True
        self._describing = False       # pythonfmu's to_xml reads start values
        self._tuned = False            # a tunable parameter changed since the last step
        self._checked_outputs: tuple[str, ...] | None = None
        self._held_booleans: tuple[str, ...] = ()
        self._output_values: Callable | None = None   # built by _held_output_getter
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

    # ------------------------------------------------------------------ registration
    def add_real(self, name: str, causality: str, unit: Optional[str], description: str,
                 start: float | None = None, minimum: float | None = None,
                 maximum: float | None = None, variability: str | None = None,
                 dependencies: tuple[str, ...] | None = None,
                 getter: Callable[[], float] | None = None,
                 initial_dependencies: tuple[str, ...] | None = None,
                 derivative: str | None = None) -> None:
        """Register a Real variable held in attribute ``name``.

        Parameters and inputs get a guarded setter: finite values only, inside
        [minimum, maximum], in the states :data:`SETTABLE_STATES` allows
        (parameters are ``fixed`` unless ``variability="tunable"``).  An
        output that depends directly on an input can pass ``getter``: the
        host's fmi2GetReal then calls it, so the value follows an fmi2SetReal
        of the input without a step.  ``initial_dependencies``,
        ``derivative``: see :class:`VariableInfo`.
        """
        setattr(self, name, float(start) if start is not None else 0.0)
        if getter is not None:
            self._computed_on_read.add(name)
        var_kwargs = self._causality_kwargs(causality, variability)
        fmi_variability = var_kwargs.get("variability")
        setter = self._guarded_setter(name, causality, fmi_variability,
                                      minimum, maximum, cast=float)
        self.register_variable(Real(name, description=description, setter=setter,
                                    getter=getter, **var_kwargs))
        self.variable_info[name] = VariableInfo(name, causality, "Real", unit, description,
                                                start, minimum, maximum,
                                                fmi_variability.name
                                                if fmi_variability else None,
                                                dependencies, initial_dependencies, derivative)

    def add_boolean(self, name: str, causality: str, description: str,
                    start: bool = False, dependencies: tuple[str, ...] | None = None,
                    getter: Callable[[], bool] | None = None,
                    initial_dependencies: tuple[str, ...] | None = None) -> None:
        """Register a Boolean variable (discrete, as fmpy requires); ``getter`` as in add_real."""
        setattr(self, name, bool(start))
        if getter is not None:
            self._computed_on_read.add(name)
        var_kwargs = self._causality_kwargs(causality, "discrete" if causality != "parameter" else "fixed")
        setter = self._guarded_setter(name, causality, var_kwargs["variability"], None, None,
                                      cast=bool)
        self.register_variable(Boolean(name, description=description, setter=setter,
                                       getter=getter, **var_kwargs))
        self.variable_info[name] = VariableInfo(name, causality, "Boolean", None, description,
                                                bool(start), None, None,
                                                var_kwargs["variability"].name, dependencies,
                                                initial_dependencies)

    def add_integer(self, name: str, causality: str, description: str, start: int = 0,
                    minimum: int | None = None, maximum: int | None = None,
                    dependencies: tuple[str, ...] | None = None) -> None:
        """Register an Integer variable (discrete, as fmpy requires)."""
        setattr(self, name, int(start))
        var_kwargs = self._causality_kwargs(causality, "discrete" if causality != "parameter" else "fixed")
        setter = self._guarded_setter(name, causality, var_kwargs["variability"], minimum,
                                      maximum, cast=int)
        self.register_variable(Integer(name, description=description, setter=setter, **var_kwargs))
        self.variable_info[name] = VariableInfo(name, causality, "Integer", None, description,
                                                int(start), minimum, maximum,
                                                var_kwargs["variability"].name, dependencies)

    @staticmethod
    def _causality_kwargs(causality: str, variability: str | None) -> dict:
        if causality not in _CAUSALITY:
            raise ValueError(f"unknown causality {causality!r}")
        kwargs: dict[str, Fmi2Causality | Fmi2Variability | Fmi2Initial] = {
            "causality": _CAUSALITY[causality]}
        if causality == "parameter":
            kwargs["variability"] = Fmi2Variability[variability or "fixed"]
        elif causality == "input":
            kwargs["variability"] = Fmi2Variability[variability or "continuous"]
        elif causality == "calculatedParameter":
            kwargs["variability"] = Fmi2Variability[variability or "fixed"]
            kwargs["initial"] = Fmi2Initial.calculated
        elif causality in ("output", "local"):
            kwargs["variability"] = Fmi2Variability[variability or "continuous"]
            # Outputs are computed at initialization (initialize(), and on read
            # in Initialization Mode: get_real), from the parameters and the
            # inputs: "calculated", listed in InitialUnknowns by the build.
            # ("exact" would declare the start value, e.g. V = 0, to be the
            # value after initialization.)
            if causality == "output":
                kwargs["initial"] = Fmi2Initial.calculated
        return kwargs

    def _guarded_setter(self, name: str, causality: str, variability, minimum, maximum,
                        cast: Callable) -> Callable:
        variability_name = variability.name if variability is not None else None
        settable = (SETTABLE_STATES.get((causality, variability_name))
                    if variability_name is not None else None)
        tunable = causality == "parameter" and variability_name == "tunable"
        if causality == "parameter" and not tunable:
            fixed_hint = " (it is fixed once initialization ends)"
        else:
            fixed_hint = ""

        def setter(value):
            if settable is None:
                self.fail(f"{causality} {name} cannot be set (value {value!r})")
            if self.phase not in settable:
                self.fail(f"{causality} {name} cannot be set in state '{self.phase}'{fixed_hint}; "
                          f"value {value!r} refused")
            checked(value)

        def checked(value):
            # The value's checks and the store, in a state already allowed.
            if cast is float:
                value = float(value)
                if not math.isfinite(value):
                    self.fail(f"{causality} {name} = {value!r} is not a finite number")
                if minimum is not None and value < minimum:
                    self.fail(f"{causality} {name} = {value!r} is below its minimum {minimum!r}")
                if maximum is not None and value > maximum:
                    self.fail(f"{causality} {name} = {value!r} is above its maximum {maximum!r}")
            else:
                value = cast(value)
                if minimum is not None and value < minimum or maximum is not None and value > maximum:
                    self.fail(f"{causality} {name} = {value!r} is outside [{minimum}, {maximum}]")
            setattr(self, name, value)
            self._initial_outputs_stale = True
            if tunable and self.phase == PHASE_STEPPING:
                self._tuned = True

        if cast is float and settable is not None and PHASE_STEPPING in settable:
            # a row of fmi2SetReal's per-reference tables while stepping (set_real)
            self._stepping_real[name] = (
                name, -math.inf if minimum is None else float(minimum),
                math.inf if maximum is None else float(maximum), tunable, checked)
        return setter

    # ------------------------------------------------------------------ errors
    def fail(self, message: str) -> NoReturn:
        """Refuse: raise :class:`FmuError` with ``message`` and where it happened.

        The message gets the model, the instance and (from the end of
        fmi2SetupExperiment on) the time.  The instance enters the ``error``
        state (FMI 2.0: after fmi2Error only a restored FMU state, terminate,
        reset or free), so no host steps on silently.  Nothing is logged
        here: the binary logs the raised message once (fmi2Error).  In a
        provisional initialization the state is kept.
        """
        where = f"{self.modelName} '{self.instance_name}'"
        if self.phase != PHASE_INSTANTIATED:
            where += f" at t = {self.time:.6g} s"
        full = f"{where}: {message}"
        if not self._provisional and self.phase != PHASE_FATAL:
            self.phase = PHASE_ERROR
        raise FmuError(full)

    def _begin(self, function: str) -> None:
        """Refuse ``function`` unless :data:`ALLOWED_STATES` allows it now."""
        if self.phase not in ALLOWED_STATES[function]:
            if self._describing:       # pythonfmu's to_xml reads the start values
                return
            hint = _HINTS.get((function, self.phase))
            self.fail(f"{function} is not allowed in state '{self.phase}'"
                      + (f" ({hint})" if hint else ""))
        if self._bundle_problem and self.phase in (PHASE_INSTANTIATED, PHASE_SET_UP):
            self.fail(self._bundle_problem)

    # ------------------------------------------------------------------ FMI calls
    def to_xml(self, *args, **kwargs):
        # pythonfmu's build reads every start value through get_real & co.
        # before any FMI call: allowed there only.
        self._describing = True
        try:
            return super().to_xml(*args, **kwargs)
        finally:
            self._describing = False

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

    def _read(self, function: str, read, vrs):
        self._begin(function)
        if self.phase == PHASE_INITIALIZATION and self._initial_outputs_stale:
            self._provisional_initialize()
        try:
            return read(vrs)
        except (KeyError, TypeError) as exc:    # unknown or mistyped value reference
            self.fail(f"{function}: {exc}")

    # fmi2GetReal and fmi2SetReal while stepping: the master's hot loop calls
    # them some 10^5 times per run with the same few tuples of value
    # references.  For each tuple, a table built once (the names, bounds and
    # getters of its variables) replaces pythonfmu's generic per-value path
    # (dict lookup, isinstance, a lambda per value) and FmuBase's per-value
    # state check; the state is checked once per call, every value still is
    # converted, checked finite and in range, with the same messages (any
    # refusal goes through the variable's own checked setter).  A tuple
    # whose variables are not all Real, or not all settable while stepping,
    # never gets a table: it takes the generic path and its refusal.
    def get_real(self, vrs):
        try:
            if self.phase == PHASE_STEPPING:
                try:
                    read = self._real_readers.get(vrs)   # the project's binary: a tuple
                except TypeError:    # unhashable: pythonfmu's list, or bad references
                    read = self._real_readers.get(_key(vrs))
                if read is None:
                    read = self._real_reader(vrs)
                if read is not None:
                    try:
                        values = read()
                    except (KeyError, TypeError) as exc:   # as _read: a getter's lookup failed
                        self.fail(f"fmi2GetReal: {exc}")
                    # A finite sum means every value is finite (NaN and inf
                    # propagate, inf + -inf is NaN); a non-finite sum (or an
                    # overflow of large finite values) takes the full check.
                    if math.isfinite(sum(values)) or all(map(math.isfinite, values)):
                        return values
                    return self._check_read(vrs, values)
            values = self._read("fmi2GetReal", super().get_real, vrs)
            return self._check_read(vrs, values)
        except BaseException as exc:    # see _SELF_GUARDED
            _callback_failed(self, "get_real", exc)
            raise

    def _real_reader(self, vrs) -> Callable | None:
        """``read()`` for the Real variables ``vrs`` (None: not all Real, or unknown)."""
        key = _key(vrs)
        try:
            variables = [self.vars[vr] for vr in key]
        except (KeyError, TypeError):
            return None
        if not variables or not all(isinstance(v, Real) for v in variables):
            return None
        getters = [v.getter for v in variables]
        names = [v.name for v in variables]
        plain = all(n not in self._computed_on_read and not n.count(".") for n in names)
        if plain and len(names) > 1:
            values = operator.attrgetter(*names)

            def read():
                return list(map(float, values(self)))
        elif plain:
            name = names[0]

            def read():
                return [float(getattr(self, name))]
        else:
            def read():
                return [float(g()) for g in getters]
        self._real_readers[key] = read
        return read

    def _check_read(self, vrs, values):
        if not all(map(math.isfinite, values)) and not self._describing:
            # Outputs computed on read (FmuBase.add_real's getter) are checked here.
            bad = [f"{self.vars[vr].name} = {v!r}" for vr, v in zip(vrs, values)
                   if not math.isfinite(v)]
            self.fail(f"fmi2GetReal: {', '.join(bad)} is not finite "
                      f"({self._inputs_text(None)})")
        return values

    def get_boolean(self, vrs):
        if self.phase == PHASE_STEPPING:     # as get_real: a reader per tuple
            try:
                read = self._boolean_readers.get(vrs)
            except TypeError:
                read = self._boolean_readers.get(_key(vrs))
            if read is None:
                read = self._boolean_reader(vrs)
            if read is not None:
                try:
                    return read()
                except (KeyError, TypeError) as exc:    # as _read: a getter's lookup failed
                    self.fail(f"fmi2GetBoolean: {exc}")
        return self._read("fmi2GetBoolean", super().get_boolean, vrs)

    def _boolean_reader(self, vrs) -> Callable | None:
        """``read()`` for the Boolean variables ``vrs``: pythonfmu's ``bool(getter())``
        of each (None: not all Boolean, or unknown: the generic path refuses)."""
        key = _key(vrs)
        try:
            variables = [self.vars[vr] for vr in key]
        except (KeyError, TypeError):
            return None
        if not variables or not all(isinstance(v, Boolean) for v in variables):
            return None
        getters = tuple(v.getter for v in variables)

        def read():
            return [bool(g()) for g in getters]
        self._boolean_readers[key] = read
        return read

    def get_integer(self, vrs):
        return self._read("fmi2GetInteger", super().get_integer, vrs)

    def get_string(self, vrs):
        return self._read("fmi2GetString", super().get_string, vrs)

    def _write(self, function: str, write, vrs, values) -> None:
        self._begin(function)
        try:
            write(vrs, values)
        except (KeyError, TypeError) as exc:    # unknown or mistyped value reference
            self.fail(f"{function}: {exc}")

    def set_real(self, vrs, values):
        try:
            if self.phase == PHASE_STEPPING:
                try:
                    table = self._real_writers.get(vrs)
                except TypeError:    # as in get_real
                    table = self._real_writers.get(_key(vrs))
                if table is None:
                    table = self._real_writer(vrs)
                if table:
                    isfinite = math.isfinite
                    try:
                        for (name, low, high, tunable, checked), value in zip(table, values):
                            value = float(value)
                            if not (isfinite(value) and low <= value <= high):
                                checked(value)      # refuses with the variable's message
                            setattr(self, name, value)
                            self._initial_outputs_stale = True
                            if tunable:
                                self._tuned = True
                    except (KeyError, TypeError) as exc:    # as _write: a mistyped value
                        self.fail(f"fmi2SetReal: {exc}")
                    return
            self._write("fmi2SetReal", super().set_real, vrs, values)
        except BaseException as exc:    # see _SELF_GUARDED
            _callback_failed(self, "set_real", exc)
            raise

    def _real_writer(self, vrs) -> tuple:
        """The table of :meth:`set_real` for ``vrs`` (empty: the generic path)."""
        key = _key(vrs)
        try:
            variables = [self.vars[vr] for vr in key]
        except (KeyError, TypeError):
            return ()
        table = tuple(self._stepping_real.get(v.name) if isinstance(v, Real) else None
                      for v in variables)
        if not table or None in table or any(v.setter is None or v.name.count(".")
                                             for v in variables):
            return ()
        self._real_writers[key] = table
        return table

    def set_integer(self, vrs, values):
        self._write("fmi2SetInteger", super().set_integer, vrs, values)

    def set_boolean(self, vrs, values):
        self._write("fmi2SetBoolean", super().set_boolean, vrs, values)

    def set_string(self, vrs, values):
        self._write("fmi2SetString", super().set_string, vrs, values)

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
        self._fmi2_step(current_time, step_size, None, None)
        return True

    # ------------------------------------------------------------------ the project's binary
    # fmu_common/native/fmi2_python.c answers the master's hot loop with one
    # Python call per communication step (issue 11; docs/fmi-notes.md): while
    # stepping it checks and buffers an fmi2SetReal of a tuple of inputs that
    # _fmi2_inputs accepted, hands the values to _fmi2_step with the doStep,
    # and keeps the held outputs _fmi2_step returns, so an fmi2GetReal or
    # fmi2GetBoolean of held outputs is answered from C memory.  Everything
    # else (any refusal, any other variable, any other state) reaches the
    # methods of this class exactly as before.
    def _fmi2_step(self, current_time, step_size, names, values) -> tuple:
        """fmi2DoStep: store the inputs the binary buffered (``names`` from
        :meth:`_fmi2_inputs`; ``values`` checked by the binary against the
        same bounds while stepping; None: none), check the call, step, check
        the outputs.  Returns the held outputs' values
        (:meth:`_fmi2_held_outputs` order, then the time).  ``do_step``
        (pythonfmu's binary, direct calls) is this without inputs."""
        try:
            if names is not None:
                if self.phase != PHASE_STEPPING:    # never from the binary: as set_real
                    by_name = {v.name: vr for vr, v in self.vars.items()}
                    self.set_real(tuple(by_name[n] for n in names), values)
                else:
                    # plain instance attributes (_fmi2_inputs checked): the
                    # setattr of each, in one call
                    self.__dict__.update(zip(names, values))
                    self._initial_outputs_stale = True
            if self.phase != PHASE_STEPPING:    # the one state allowing it: as _begin
                self._begin("fmi2DoStep")
            t, dt = float(current_time), float(step_size)
            now = self.time
            # every check of the call in one test; a refusal is worded by
            # _refuse_step (t, dt finite, dt > 0, t + dt finite, t the FMU's
            # time, dt within the bound)
            scale = abs(now)
            if not (dt > 0.0 and _isfinite(t + dt) and dt <= self._step_bound
                    and abs(t - now) <= 1e-9 * (scale if scale > 1.0 else 1.0)):
                self._refuse_step(t, dt)
            if self._tuned:
                try:
                    self.apply_tuned_parameters()
                except FmuError:
                    raise
                except ValueError as exc:
                    self.fail(f"a tunable parameter changed at t = {t!r} s: {exc}")
                self._tuned = False
                self._step_bound_update()      # for the next step, as before
            try:
                self.step(t, dt)
            except FmuError:
                raise
            except ValueError as exc:
                self.fail(str(exc))
            held = self._check_outputs("fmi2DoStep")
            self.time = t + dt
            return held
        except BaseException as exc:    # see _SELF_GUARDED
            _callback_failed(self, "do_step", exc)
            raise

    def _refuse_step(self, t: float, dt: float) -> NoReturn:
        """Refuse fmi2DoStep(t, dt) with the message of its first failed check."""
        if not math.isfinite(t):
            self.fail(f"fmi2DoStep: currentCommunicationPoint = {t!r} s is not a finite time")
        if not (math.isfinite(dt) and dt > 0.0 and math.isfinite(t + dt)):
            self.fail(f"fmi2DoStep: communicationStepSize = {dt!r} s must be positive, finite "
                      f"and end at a finite time (from t = {t!r} s)")
        if not abs(t - self.time) <= 1e-9 * max(1.0, abs(self.time)):
            self.fail(f"fmi2DoStep: doStep at t = {t!r} s, but the FMU is at "
                      f"t = {self.time!r} s (restore an FMU state to go back in time)")
        bound = self.max_communication_step()
        self.fail(f"fmi2DoStep: communicationStepSize = {dt!r} s exceeds the largest step "
                  f"this FMU computes in one call, {bound!r} s "
                  f"({self.max_communication_step_reason()}); take several steps")

    def _step_bound_update(self) -> None:
        """``_step_bound``: :meth:`max_communication_step` (inf: none), evaluated when
        initialization ends, after tuned parameters and after a restored state."""
        bound = self.max_communication_step()
        self._step_bound = math.inf if bound is None else float(bound)

    def _fmi2_held_outputs(self) -> tuple[tuple, tuple]:
        """Value references of the held Real and Boolean outputs, in the order of
        the values :meth:`_fmi2_step` returns; ((), ()) when the class changes how
        values are read, set or stepped (then the binary calls the FMI methods only)."""
        cls = type(self)
        if any(getattr(cls, name) is not getattr(FmuBase, name)
               for name in ("get_real", "set_real", "get_boolean", "do_step", "_fmi2_step",
                            "_check_outputs")):
            return (), ()
        names = self._held_output_getter()
        by_name = {v.name: vr for vr, v in self.vars.items()}
        return (tuple(by_name[n] for n in names),
                tuple(by_name[n] for n in self._held_booleans))

    def _fmi2_inputs(self, vrs) -> tuple | None:
        """``(names, minima, maxima)`` of the Real inputs ``vrs`` when an
        fmi2SetReal of them while stepping needs nothing but the finite,
        [minimum, maximum] check and the store (no tunable parameter, no
        fixed one, no other type); else None (the binary calls set_real)."""
        if not any(self._fmi2_held_outputs()):
            return None
        table = self._real_writers.get(vrs) or self._real_writer(vrs)
        if not table or any(tunable for _, _, _, tunable, _ in table):
            return None
        cls = type(self)
        if any(hasattr(cls, name) or name not in self.__dict__ for name, *_ in table):
            return None     # not a plain instance attribute (_fmi2_step stores into __dict__)
        return (tuple(row[0] for row in table), tuple(row[1] for row in table),
                tuple(row[2] for row in table))

    def terminate(self):
        self._begin("fmi2Terminate")
        self.phase = PHASE_TERMINATED

    # ------------------------------------------------------------------ output check
    def _held_output_getter(self) -> tuple[str, ...]:
        """The held Real outputs (and calculated parameters): every one not
        computed on read.  Builds ``_output_values``, the getter of their
        values, then the held Boolean outputs', then the time."""
        names = self._checked_outputs = tuple(
            n for n, info in self.variable_info.items()
            if info.type == "Real" and info.causality in ("output", "calculatedParameter")
            and n not in self._computed_on_read and not n.count("."))
        self._held_booleans = tuple(
            n for n, info in self.variable_info.items()
            if info.type == "Boolean" and info.causality == "output"
            and n not in self._computed_on_read and not n.count("."))
        self._output_values = operator.attrgetter(*names, *self._held_booleans, "time")
        return names

    def _check_outputs(self, function: str) -> tuple:
        """Refuse to return from ``function`` with a non-finite Real output;
        return the held outputs' values (:meth:`_held_output_getter`), then the time.

        The outputs held in attributes are checked here, after initialize()
        and step(); those computed on read are checked by get_real.  The
        message names each non-finite output and the inputs it was computed
        from (its declared dependencies, or every input) with their values.
        """
        names = self._checked_outputs
        if names is None:                   # the first check: build the getter
            names = self._held_output_getter()
        getter = self._output_values
        assert getter is not None           # _held_output_getter built it with names
        values = getter(self)
        # A finite sum means every value is finite (NaN and inf propagate);
        # only a non-finite sum (or an overflow of large finite values)
        # needs the value-by-value look.
        if math.isfinite(sum(values)) or all(map(math.isfinite, values)):
            return values
        bad = [n for n in names if not math.isfinite(getattr(self, n))]
        deps: set[str] = set()
        for n in bad:
            info = self.variable_info[n]
            deps.update(info.initial_dependencies if info.initial_dependencies is not None
                        else (info.dependencies or ()))
        values = ", ".join(f"{n} = {getattr(self, n)!r}" for n in bad)
        self.fail(f"{function}: {values} {'is' if len(bad) == 1 else 'are'} not finite "
                  f"({self._inputs_text(deps or None)}); refused")

    def _inputs_text(self, names) -> str:
        """``computed from the inputs V = 1.5e4, ...`` for ``names`` (None: every input)."""
        inputs = [n for n, info in self.variable_info.items() if info.causality == "input"
                  and (names is None or n in names)]
        if not inputs:
            return "computed from the parameters and the state"
        return "computed from the inputs " + ", ".join(
            f"{n} = {getattr(self, n):.6g}" for n in inputs)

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

    @staticmethod
    def state_numbers(state: dict, key: str, count: int, *, allow_none: tuple[int, ...] = ()
                      ) -> list:
        """``state[key]``: a list of ``count`` finite numbers (None allowed at
        ``allow_none`` positions), for :meth:`restore_internal_state`.

        Raises ``ValueError`` naming the key and the bad entry.
        """
        values = state.get(key) if isinstance(state, dict) else None
        if not isinstance(values, list) or len(values) != count:
            raise ValueError(f"internal state '{key}': expected a list of {count} numbers, "
                             f"got {values!r}")
        out: list[float | None] = []
        for i, v in enumerate(values):
            if v is None and i in allow_none:
                out.append(None)
            elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"internal state '{key}'[{i}] = {v!r} is not a finite number")
            else:
                out.append(float(v))
        return out

    # ------------------------------------------------------------------ FMU state
    def _snapshot(self) -> dict:
        # The complete state: every registered variable (bypassing the
        # guarded setters on restore), the phase, the time and the internal
        # state, so a continuation from a restored state is bit-identical.
        return {
            "variables": {name: getattr(self, name) for name in self.variable_info},
            "phase": self.phase,
            "time": self.time,
            "internal": self.internal_state(),
        }

    def _apply(self, state: dict) -> None:
        for name, value in state["variables"].items():
            setattr(self, name, value)
        self.phase, self.time = state["phase"], float(state["time"])
        self._computed_outputs_reset()
        self.restore_internal_state(state["internal"])
        self._step_bound_update()

    def _computed_outputs_reset(self) -> None:
        self._initial_outputs_stale = True
        self._tuned = False

    def _get_fmu_state(self) -> dict:
        self._begin("fmi2GetFMUstate")
        return self._snapshot()

    def _set_fmu_state(self, state: dict) -> None:
        self._begin("fmi2SetFMUstate")
        problem = self._state_problem(state)
        if problem:
            self.fail(f"fmi2SetFMUstate: the FMU state is refused: {problem}")
        backup = self._snapshot()
        try:
            self._apply(state)
        except (ValueError, TypeError, KeyError) as exc:
            self._apply(backup)
            self.fail(f"fmi2SetFMUstate: the FMU state is refused: {exc}")

    def _state_problem(self, state) -> str | None:
        """Why ``state`` is not a complete, finite FMU state of this FMU, or None."""
        if not isinstance(state, dict) or set(state) != _STATE_KEYS:
            keys = sorted(state) if isinstance(state, dict) else type(state).__name__
            return f"expected the keys {sorted(_STATE_KEYS)}, got {keys}"
        phase, time, variables = state["phase"], state["time"], state["variables"]
        if phase not in _ANY_BUT_FATAL:
            return f"phase {phase!r} is not one of {sorted(_ANY_BUT_FATAL)}"
        if isinstance(time, bool) or not isinstance(time, (int, float)) or not math.isfinite(time):
            return f"time = {time!r} is not a finite number"
        if not isinstance(variables, dict) or set(variables) != set(self.variable_info):
            got = set(variables) if isinstance(variables, dict) else set()
            return (f"its variables are not this FMU's (unknown: {sorted(got - set(self.variable_info))}, "
                    f"missing: {sorted(set(self.variable_info) - got)})")
        for name, value in variables.items():
            info = self.variable_info[name]
            if info.type == "Boolean":
                if not isinstance(value, bool):
                    return f"{name} = {value!r} is not a Boolean"
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return f"{name} = {value!r} is not a number"
            if info.type == "Integer" and not isinstance(value, int):
                return f"{name} = {value!r} is not an integer"
            if not math.isfinite(value):
                return f"{name} = {value!r} is not a finite number"
            if (info.minimum is not None and value < info.minimum
                    or info.maximum is not None and value > info.maximum):
                return f"{name} = {value!r} is outside [{info.minimum}, {info.maximum}]"
        if not isinstance(state["internal"], dict):
            return f"internal state {state['internal']!r} is not a mapping"
        return None

    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        # repr-exact floats: json writes the shortest repr that round-trips.
        return json.dumps(state, allow_nan=False).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict:
        # NaN and Infinity are decoded as such and refused, with a logged
        # message, by fmi2SetFMUstate (_state_problem): here, called on the
        # class, there is no instance to log through.
        try:
            state = json.loads(bytes(data).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise FmuError(f"fmi2DeSerializeFMUstate: the bytes are not an FMU state of this "
                           f"project ({exc})") from None
        if not isinstance(state, dict):
            raise FmuError(f"fmi2DeSerializeFMUstate: the bytes hold a {type(state).__name__}, "
                           "not an FMU state of this project")
        return state


# ---------------------------------------------------------------------- pythonfmu 0.7.0 workaround
# When a callback raises, pythonfmu 0.7.0's C layer (PySlaveInstance::
# handle_py_exception -> cleanPyObject) releases its references to the class,
# the instance and the log queue without forgetting them, and releases them a
# second time when the host frees the instance.  Measured: a failed setReal or
# doStep followed by fmi2FreeInstance ended in a segmentation fault (in
# freeInstance or at interpreter exit, GC visiting the freed log queue) in
# about half the runs.  Each exception that reaches the C layer therefore
# gives it one extra reference to each of the three, kept here for the life of
# the process: a failed instance is leaked (a few kB) instead of freed twice.
_RELEASED_TWICE_BY_PYTHONFMU: list = []
_LIVE_INSTANCES: "weakref.WeakSet[FmuBase]" = weakref.WeakSet()

# The methods pythonfmu's C layer calls on an instance.
_PYTHONFMU_CALLBACKS = ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode",
                        "do_step", "terminate", "set_real", "set_integer", "set_boolean",
                        "set_string", "get_real", "get_integer", "get_boolean", "get_string",
                        "_get_fmu_state", "_set_fmu_state")


def _keep_referenced(instance) -> None:
    # The project's own binary (fmu_common/native/fmi2_python.c) releases
    # each reference once: its instances (``_fmi2_native``, set by its
    # bootstrap) are freed normally.
    if not getattr(instance, "_fmi2_native", False):
        _RELEASED_TWICE_BY_PYTHONFMU.append((type(instance), instance, instance.log_queue))


def _callback_failed(self, name: str, exc: BaseException) -> None:
    """What every callback does when ``exc`` leaves it (the caller re-raises):
    a refusal (FmuError, fail() set the error state) or not (the instance
    cannot be trusted: fatal, logged), then the pythonfmu workaround."""
    if not isinstance(exc, FmuError) and getattr(self, "phase", None) != PHASE_FATAL:
        self.phase = PHASE_FATAL
        if self.log_failures:
            self.log(f"{self.modelName} '{self.instance_name}': internal error in "
                     f"{name}: {type(exc).__name__}: {exc}", status=Fmi2Status.fatal)
    _keep_referenced(self)


def _balance_release_on_error(method):
    @functools.wraps(method)
    def guarded(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except BaseException as exc:
            _callback_failed(self, method.__name__, exc)
            raise
    return guarded


# The callbacks of the hot loop (some 10^5 calls per run) handle their
# errors in their own body (try/except ... _callback_failed), which costs
# nothing until something is raised, instead of through the wrapper above:
# a wrapper's extra Python frame measured 0.28 us per call (issue 11).
# (do_step is _fmi2_step, which the project's binary calls directly.)
_SELF_GUARDED = ("do_step", "get_real", "set_real")


def _balance_release_on_error_static(function):
    # Called on the class (state serialization): the instance is unknown, so
    # every live one is kept (over-keeping only leaks; under-keeping crashes).
    @functools.wraps(function)
    def guarded(*args, **kwargs):
        try:
            return function(*args, **kwargs)
        except BaseException:
            for instance in list(_LIVE_INSTANCES):
                _keep_referenced(instance)
            raise
    return staticmethod(guarded)


def _guard_callbacks(cls) -> None:
    for name in _PYTHONFMU_CALLBACKS:
        if cls is FmuBase and name in _SELF_GUARDED:
            continue
        if name in cls.__dict__ or cls is FmuBase:
            setattr(cls, name, _balance_release_on_error(getattr(cls, name)))
    for name in ("_fmu_state_to_bytes", "_fmu_state_from_bytes"):
        if name in cls.__dict__:
            setattr(cls, name, _balance_release_on_error_static(cls.__dict__[name].__func__))


_guard_callbacks(FmuBase)

# mypy: disable-error-code="attr-defined"
"""The FMI 2.0 co-simulation state machine of every FMU, and its refusals.

States (FMI 2.0, section 4.2.4, co-simulation): ``instantiated`` (with the
sub-state ``experimentSetUp`` once fmi2SetupExperiment was called, which
FMI 2.0 requires before fmi2EnterInitializationMode), ``initializationMode``,
``stepComplete``, ``terminated``, ``error`` (after a refusal: an
:class:`FmuError`; the instance then accepts only fmi2GetXXX, fmi2GetFMUstate,
fmi2SetFMUstate, which restores the saved state's phase, fmi2Terminate,
fmi2Reset and fmi2FreeInstance, the last two handled by the binary), and
``fatal`` (after an unexpected exception: nothing but fmi2FreeInstance).

* :data:`ALLOWED_STATES`: the states in which each FMI function may be
  called (after Reference-FMUs' ``MASK_fmi2*``), checked in one place,
  :meth:`FmiStates._begin`, at the top of every FMI call (their
  ``BEGIN_FUNCTION``); :data:`SETTABLE_STATES`: which variable may be set in
  which state.
* :meth:`FmiStates.fail` raises :class:`FmuError`, whose message names the
  model, the instance, the time and what was refused (variable and value);
  it logs nothing: the binary logs the raised message once (one logger:
  Python raises, C logs).  ``docs/plant.md`` lists the messages.
* :func:`guard_callbacks`: an exception other than a refusal leaving an FMI
  callback makes the instance ``fatal`` (:func:`callback_failed`).
"""

from __future__ import annotations

import functools
from typing import NoReturn

from pythonfmu.enums import Fmi2Status  # type: ignore[import-untyped]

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


class FmuError(ValueError):
    """A user's mistake the FMU refuses: bad value, wrong call order, invalid state."""


class FmiStates:
    """The state machine's part of :class:`fmu_common.base.FmuBase`: the
    current ``phase``, :meth:`_begin` and :meth:`fail` (FmuBase sets the
    attributes they read: ``phase``, ``time``, ``_provisional``,
    ``_bundle_problem``)."""

    phase: str
    time: float
    _provisional: bool
    _bundle_problem: str | None
    # callback_failed() logs the fatal "internal error" line while this is
    # set; a host that reports the exception itself sets it False.
    log_failures = True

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
            hint = _HINTS.get((function, self.phase))
            self.fail(f"{function} is not allowed in state '{self.phase}'"
                      + (f" ({hint})" if hint else ""))
        if self._bundle_problem and self.phase in (PHASE_INSTANTIATED, PHASE_SET_UP):
            self.fail(self._bundle_problem)


# The FMI callbacks the binary calls on an instance by these names.
FMI_CALLBACKS = ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode",
                 "do_step", "terminate", "set_real", "set_integer", "set_boolean",
                 "set_string", "get_real", "get_integer", "get_boolean", "get_string",
                 "_get_fmu_state", "_set_fmu_state")

# The callbacks of the hot loop handle their errors in their own body
# (try/except ... callback_failed), which costs nothing until something is
# raised, instead of through the wrapper of guard_callbacks, whose extra
# Python frame costs on every call.  (binary_step is self-guarded too.)
SELF_GUARDED = ("do_step", "get_real", "set_real")


def callback_failed(slave, name: str, exc: BaseException) -> None:
    """What every callback does when ``exc`` leaves it (the caller re-raises):
    a refusal (FmuError: fail() set the error state) stays one; anything else
    means the instance cannot be trusted: ``fatal``, logged while
    :attr:`FmiStates.log_failures` is set."""
    if not isinstance(exc, FmuError) and getattr(slave, "phase", None) != PHASE_FATAL:
        slave.phase = PHASE_FATAL
        if slave.log_failures:
            slave.log(f"{slave.modelName} '{slave.instance_name}': internal error in "
                      f"{name}: {type(exc).__name__}: {exc}", status=Fmi2Status.fatal)


def guarded(method):
    """``method`` (an FMI callback) with :func:`callback_failed` on any exception."""
    @functools.wraps(method)
    def call(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except BaseException as exc:
            callback_failed(self, method.__name__, exc)
            raise
    return call


def guard_callbacks(cls, base: bool) -> None:
    """Guard the FMI callbacks of ``cls``: every one (``base``: the class that
    defines them, but the :data:`SELF_GUARDED`), else those ``cls`` overrides."""
    for name in FMI_CALLBACKS:
        if base and name in SELF_GUARDED:
            continue
        if base or name in cls.__dict__:
            setattr(cls, name, guarded(getattr(cls, name)))

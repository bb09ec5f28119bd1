"""FMI 2.0 Model Exchange for an :class:`~fmu_common.base.FmuBase` FMU.

The same class serves both interfaces of one archive (as the Reference-FMUs
do): instantiated as ``fmi2CoSimulation`` it steps itself, exactly as an
``FmuBase``; instantiated as ``fmi2ModelExchange`` (the project's binary
passes the type to ``bootstrap.instantiate``, which calls
:meth:`ModelExchangeFmu.binary_begin_model_exchange`) the host integrates its
continuous states and asks for their derivatives.  What the binary calls
(``fmu_common/native/model_exchange.c``, ``fmi3_model_exchange.c``;
``docs/fmi-notes.md``) is :meth:`ModelExchangeFmu.binary_begin_model_exchange`
and the ``binary_me_*`` methods below: public names, because they are a
cross-language contract (the C calls them by these names; rename both
together), not private helpers.  Every state check and every message is here.

States (FMI 2.0, section 3.2.3, Model Exchange): ``instantiated``,
``experimentSetUp``, ``initializationMode`` as in co-simulation; after
fmi2ExitInitializationMode the instance is ``eventMode``, and
fmi2EnterContinuousTimeMode / fmi2EnterEventMode switch between that and
``continuousTimeMode``.  Both are FmuBase's stepping phase (inputs and
tunable parameters are set as while stepping, outputs read the same way);
:attr:`ModelExchangeFmu._me_mode` says which.  No event indicators, no time
events, no discrete states: the only events are the validity refusals,
which are fmi2Error (:meth:`FmuBase.fail`).

A subclass provides, all as pure functions of its attributes:

* :attr:`state_names` -- the names of its continuous states (registered
  Real variables), in the order of the state vector;
* :meth:`continuous_states`, :meth:`set_continuous_states`;
* :meth:`state_derivatives` -- dx/dt at the state, the inputs and the
  parameters now (a ``ValueError`` refuses);
* :meth:`nominal_states`;
* :meth:`jacobian` -- the exact partial derivatives of the derivatives and
  the Real outputs with respect to the states and the inputs.
"""

from __future__ import annotations

import functools
import math

from fmu_common.base import FmuBase
from fmu_common.states import (ALLOWED_STATES, PHASE_ERROR, PHASE_INITIALIZATION, PHASE_INSTANTIATED,
                               PHASE_SET_UP, PHASE_STEPPING, PHASE_TERMINATED, FmuError, callback_failed)

_isfinite = math.isfinite

MODE_EVENT = "eventMode"
MODE_CONTINUOUS = "continuousTimeMode"

# The states (FMI 2.0 Model Exchange) in which each function may be called
# (Reference-FMUs' MASK_fmi2*); eventMode and continuousTimeMode are
# FmuBase's stepping phase with _me_mode.
_AFTER_SETUP = frozenset({PHASE_INITIALIZATION, MODE_EVENT, MODE_CONTINUOUS, PHASE_TERMINATED, PHASE_ERROR})
ME_ALLOWED_STATES: dict[str, frozenset[str]] = {
    "fmi2SetTime": frozenset({MODE_EVENT, MODE_CONTINUOUS}),
    "fmi2SetContinuousStates": frozenset({MODE_CONTINUOUS}),
    "fmi2GetContinuousStates": _AFTER_SETUP,
    "fmi2GetDerivatives": _AFTER_SETUP,
    "fmi2GetEventIndicators": _AFTER_SETUP,
    "fmi2GetNominalsOfContinuousStates": _AFTER_SETUP | {PHASE_INSTANTIATED, PHASE_SET_UP},
    "fmi2GetDirectionalDerivative": _AFTER_SETUP,
    "fmi2EnterEventMode": frozenset({MODE_EVENT, MODE_CONTINUOUS}),
    "fmi2NewDiscreteStates": frozenset({MODE_EVENT}),
    "fmi2EnterContinuousTimeMode": frozenset({MODE_EVENT}),
    "fmi2CompletedIntegratorStep": frozenset({MODE_CONTINUOUS}),
}


# No events: the validity refusals are errors, not state events.
N_EVENT_INDICATORS = 0


def _guarded(method):
    """An FMI entry point: an unexpected exception makes the instance fatal
    (as every FmuBase callback), a refusal (FmuError) leaves it in error."""
    @functools.wraps(method)
    def guarded(self, *args):
        try:
            return method(self, *args)
        except BaseException as exc:
            callback_failed(self, method.__name__, exc)
            raise
    return guarded


class ModelExchangeFmu(FmuBase):
    """An FmuBase that also offers FMI 2.0 Model Exchange (module docstring)."""

    # The bootstrap accepts fmi2ModelExchange for a class that says so.
    model_exchange = True
    state_names: tuple[str, ...] = ()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._me_instance = False          # instantiated as fmi2ModelExchange
        self._me_mode = MODE_EVENT

    # ------------------------------------------------------------------ subclass hooks
    def continuous_states(self) -> tuple[float, ...]:  # pragma: no cover - overridden
        raise NotImplementedError

    def set_continuous_states(self, x: tuple[float, ...]) -> None:  # pragma: no cover
        raise NotImplementedError

    def state_derivatives(self) -> tuple[float, ...]:  # pragma: no cover - overridden
        raise NotImplementedError

    def nominal_states(self) -> tuple[float, ...]:
        return (1.0,) * len(self.state_names)

    def jacobian(self) -> tuple[tuple[str, ...], tuple[str, ...], tuple[tuple[float, ...], ...]]:
        """(unknowns, knowns, rows): d unknown / d known, exact; the unknowns are
        derivative variables and Real outputs, the knowns states and inputs."""
        raise NotImplementedError  # pragma: no cover - overridden

    # ------------------------------------------------------------------ the state machine
    def binary_begin_model_exchange(self) -> None:
        """Called by the bootstrap for an instance of fmuType fmi2ModelExchange."""
        self._me_instance = True

    def me_state(self) -> str:
        """The FMI 2.0 Model Exchange state of the instance."""
        return self._me_mode if self.phase == PHASE_STEPPING else self.phase

    def _me_begin(self, function: str) -> None:
        state = self.me_state()
        if state not in ME_ALLOWED_STATES[function]:
            self.fail(f"{function} is not allowed in state '{state}'")
        if self.phase == PHASE_INITIALIZATION and self._initial_outputs_stale:
            self._provisional_initialize()     # values as get_real gives them there
        if self._tuned and self.phase == PHASE_STEPPING:
            try:
                self.apply_tuned_parameters()
            except FmuError:
                raise
            except ValueError as exc:
                self.fail(f"{function}: a tunable parameter changed: {exc}")
            self._tuned = False

    def _begin(self, function: str) -> None:
        # FmuBase's functions (fmi2SetupExperiment, fmi2GetReal ...): refused in
        # the Model Exchange state's own name, not in FmuBase's stepping phase's.
        if (self._me_instance and self.phase == PHASE_STEPPING
                and PHASE_STEPPING not in ALLOWED_STATES[function]):
            self.fail(f"{function} is not allowed in state '{self._me_mode}'")
        super()._begin(function)

    def exit_initialization_mode(self):
        super().exit_initialization_mode()
        self._me_mode = MODE_EVENT

    # An FMU state of a Model Exchange instance holds its mode too (in
    # "internal", under _MODE_KEY), so fmi2SetFMUstate restores eventMode or
    # continuousTimeMode with the values; a co-simulation state is unchanged.
    _MODE_KEY = "model_exchange_mode"

    def _snapshot(self) -> dict:
        snapshot = super()._snapshot()
        if self._me_instance:
            snapshot["internal"] = dict(snapshot["internal"], **{self._MODE_KEY: self._me_mode})
        return snapshot

    def _apply(self, state: dict) -> None:
        internal = state["internal"]
        mode = internal.get(self._MODE_KEY) if isinstance(internal, dict) else None
        if mode is not None:
            if mode not in (MODE_EVENT, MODE_CONTINUOUS):
                raise ValueError(f"internal state '{self._MODE_KEY}' = {mode!r} is not "
                                 f"'{MODE_EVENT}' or '{MODE_CONTINUOUS}'")
            state = dict(state, internal={k: v for k, v in internal.items() if k != self._MODE_KEY})
        super()._apply(state)
        if mode is not None:
            self._me_mode = mode

    def _count(self, function: str, what: str, n: int, expected: int) -> None:
        if n != expected:
            self.fail(f"{function}: {what} = {n}, but this FMU has {expected}")

    def _finite(self, function: str, names, values) -> tuple[float, ...]:
        values = tuple(float(v) for v in values)
        for name, value in zip(names, values):
            if not math.isfinite(value):
                self.fail(f"{function}: {name} = {value!r} is not finite; refused")
        return values

    # ------------------------------------------------------------------ what the binary calls
    @_guarded
    def binary_me_set_time(self, t):
        self._me_begin("fmi2SetTime")
        t = float(t)
        if not math.isfinite(t):
            self.fail(f"fmi2SetTime: time = {t!r} s is not finite")
        self.time = t

    @_guarded
    def binary_me_set_continuous_states(self, values):
        self._me_begin("fmi2SetContinuousStates")
        self._count("fmi2SetContinuousStates", "nx", len(values), len(self.state_names))
        self.set_continuous_states(self._finite("fmi2SetContinuousStates", self.state_names, values))

    @_guarded
    def binary_me_get_continuous_states(self, n):
        self._me_begin("fmi2GetContinuousStates")
        self._count("fmi2GetContinuousStates", "nx", n, len(self.state_names))
        return self.continuous_states()

    @_guarded
    def binary_me_get_derivatives(self, n):
        self._me_begin("fmi2GetDerivatives")
        self._count("fmi2GetDerivatives", "nx", n, len(self.state_names))
        try:
            dx = self.state_derivatives()
        except FmuError:
            raise
        except (ValueError, ArithmeticError) as exc:
            self.fail(f"fmi2GetDerivatives: {exc}")
        if len(dx) == len(self.state_names) and _isfinite(sum(dx)):   # a finite sum: all finite
            return dx
        return self._finite("fmi2GetDerivatives", [f"der({s})" for s in self.state_names], dx)

    @_guarded
    def binary_me_get_nominals(self, n):
        self._me_begin("fmi2GetNominalsOfContinuousStates")
        self._count("fmi2GetNominalsOfContinuousStates", "nx", n, len(self.state_names))
        return self.nominal_states()

    @_guarded
    def binary_me_get_event_indicators(self, n):
        self._me_begin("fmi2GetEventIndicators")
        self._count("fmi2GetEventIndicators", "ni", n, N_EVENT_INDICATORS)
        return ()

    def binary_me_counts(self):
        """(nx, ni): the numbers of continuous states and event indicators
        (fmi3GetNumberOfContinuousStates, fmi3GetNumberOfEventIndicators; any state)."""
        return (len(self.state_names), N_EVENT_INDICATORS)

    @_guarded
    def binary_me_enter_event_mode(self):
        self._me_begin("fmi2EnterEventMode")
        self._me_mode = MODE_EVENT

    @_guarded
    def binary_me_new_discrete_states(self):
        """(newDiscreteStatesNeeded, terminateSimulation, nominalsOfContinuousStatesChanged,
        valuesOfContinuousStatesChanged, nextEventTimeDefined, nextEventTime): no events."""
        self._me_begin("fmi2NewDiscreteStates")
        return (False, False, False, False, False, 0.0)

    @_guarded
    def binary_me_enter_continuous_time_mode(self):
        self._me_begin("fmi2EnterContinuousTimeMode")
        self._me_mode = MODE_CONTINUOUS

    @_guarded
    def binary_me_completed_integrator_step(self, no_set_prior):
        """(enterEventMode, terminateSimulation): never."""
        self._me_begin("fmi2CompletedIntegratorStep")
        return (False, False)

    @_guarded
    def binary_me_directional_derivative(self, unknown_vrs, known_vrs, dv_known):
        """fmi2GetDirectionalDerivative: sum_j d unknown_i / d known_j * dv_known_j,
        from :meth:`jacobian` (exact: a unit seed returns the entry itself)."""
        function = "fmi2GetDirectionalDerivative"
        self._me_begin(function)
        if len(known_vrs) != len(dv_known):
            self.fail(f"{function}: {len(known_vrs)} knowns but {len(dv_known)} seed values")
        seed = self._finite(function, [f"dvKnown[{j}]" for j in range(len(dv_known))], dv_known)
        try:
            unknowns, knowns, rows = self.jacobian()
        except FmuError:
            raise
        except (ValueError, ArithmeticError) as exc:
            self.fail(f"{function}: {exc}")
        row_of = {name: i for i, name in enumerate(unknowns)}
        column_of = {name: j for j, name in enumerate(knowns)}
        cols = []
        for vr in known_vrs:
            name = self.vars[vr].name
            if name not in column_of:
                self.fail(f"{function}: value reference {vr} ({name}) is not a known "
                          f"(a continuous state or a Real input: {', '.join(knowns)})")
            cols.append(column_of[name])
        result = []
        for vr in unknown_vrs:
            name = self.vars[vr].name
            if name not in row_of:
                self.fail(f"{function}: value reference {vr} ({name}) is not an unknown "
                          "(a state derivative or a Real output)")
            row = rows[row_of[name]]
            total = 0.0
            for j, s in zip(cols, seed):
                if s != 0.0:
                    total += row[j] * s
            result.append(total)
        return tuple(result)

# mypy: disable-error-code="attr-defined"
"""The complete FMU state of every FMU: fmi2GetFMUstate, fmi2SetFMUstate and
their serialization.

pythonfmu's ``Fmi2Slave`` saves only the registered variables.  An FMU state
here is the complete state: every registered variable, the phase, the time
and the FMU's internal state (integrators, filter states, flags: its
``internal_state``), so a continuation from a restored state is
bit-identical.  A state to restore is refused unless it is complete, finite
and of this FMU (:meth:`FmuState._state_problem`); serialized, it is JSON
with repr-exact floats.
"""

from __future__ import annotations

import json
import math

from fmu_common.states import _ANY_BUT_FATAL, FmuError

_STATE_KEYS = frozenset({"variables", "phase", "time", "internal"})


class FmuState:
    """The FMU state's part of :class:`fmu_common.base.FmuBase` (module docstring)."""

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

# mypy: disable-error-code="attr-defined"
"""The project's binary's stepping protocol: one Python call per communication step.

``fmu_common/native/fmi2_python.c`` answers the master's hot loop with one
Python call per communication step (``docs/fmi-notes.md``, "The stepping
fast path"): while stepping it checks and buffers an fmi2SetReal of a tuple
of inputs that :meth:`SteppingProtocol.binary_inputs` accepted, hands the
values to :meth:`SteppingProtocol.binary_step` with the doStep, and keeps the
held outputs ``binary_step`` returns (:meth:`SteppingProtocol.binary_held_outputs`),
so an fmi2GetReal or fmi2GetBoolean of held outputs is answered from C
memory.  What the binary does in C is only what these methods accept; every
refusal, any other variable, any other state reaches the FMI methods.

Every output held in an attribute is checked finite before a step (or the
end of initialization) returns (:meth:`SteppingProtocol._check_outputs`); a
communication step is refused beyond what the FMU computes in bounded time
(``max_communication_step``).
"""

from __future__ import annotations

import math
import operator
from typing import Callable, NoReturn

from fmu_common.states import PHASE_STEPPING, FmuError, callback_failed
from fmu_common.step_kernel import all_finite, held_values, step_accepted, store


class SteppingProtocol:
    """The stepping protocol's part of :class:`fmu_common.base.FmuBase` (module docstring)."""

    # set by FmuBase.__init__, read here (declared for mypy)
    time: float
    _tuned: bool
    _step_bound: float
    _checked_outputs: tuple[str, ...] | None
    _held_booleans: tuple[str, ...]
    _output_values: Callable | None
    _held_getter: Callable | None
    _held_names: tuple[str, ...] | None
    fail: Callable[[str], NoReturn]

    def binary_step(self, current_time, step_size, names, values) -> tuple:
        """fmi2DoStep: store the inputs the binary buffered (``names`` from
        :meth:`binary_inputs`; ``values`` checked by the binary against the
        same bounds while stepping; None: none), check the call, step, check
        the outputs.  Returns the held outputs' values
        (:meth:`binary_held_outputs` order, then the time).  ``do_step``
        (a direct call) is this without inputs."""
        try:
            if names is not None:
                if self.phase != PHASE_STEPPING:    # never from the binary: as set_real
                    by_name = {v.name: vr for vr, v in self.vars.items()}
                    self.set_real(tuple(by_name[n] for n in names), values)
                else:
                    self._store_inputs(names, values)
                    self._initial_outputs_stale = True
            if self.phase != PHASE_STEPPING:    # the one state allowing it: as _begin
                self._begin("fmi2DoStep")
            t, dt = float(current_time), float(step_size)
            # every check of the call in one test; a refusal is worded by
            # _refuse_step (t, dt finite, dt > 0, t + dt finite, t the FMU's
            # time, dt within the bound)
            if not step_accepted(t, dt, self.time, self._step_bound):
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
            held = self._held_after_step()
            self.time = t + dt
            return held
        except BaseException as exc:    # see states.SELF_GUARDED
            callback_failed(self, "do_step", exc)
            raise

    def _store_inputs(self, names: tuple, values: tuple) -> None:
        """Store the inputs the binary buffered (``names`` from :meth:`binary_inputs`):
        plain instance attributes, the setattr of each."""
        store(self.__dict__, names, values)

    def _held_after_step(self) -> tuple:
        """The held outputs' values after a step, then the time, all finite (else,
        or before the first check, :meth:`_check_outputs` refuses or builds the getter)."""
        plain = self._held_names
        if plain is not None:       # plain instance attributes: read and checked at once
            held = held_values(self.__dict__, plain)
        else:
            getter = self._held_getter
            held = getter(self) if getter is not None else None
            if held is not None and not all_finite(held):
                held = None
        if held is None:
            held = self._check_outputs("fmi2DoStep")
        return held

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

    def binary_held_outputs(self) -> tuple[tuple, tuple]:
        """Value references of the held Real and Boolean outputs, in the order of
        the values :meth:`binary_step` returns; ((), ()) when the class changes how
        values are read, set or stepped (then the binary calls the FMI methods only)."""
        from fmu_common.base import FmuBase     # the class assembling this one

        cls = type(self)
        if any(getattr(cls, name) is not getattr(FmuBase, name)
               for name in ("get_real", "set_real", "get_boolean", "do_step", "binary_step",
                            "_check_outputs")):
            return (), ()
        names, booleans = self.binary_outputs()
        by_name = {v.name: vr for vr, v in self.vars.items()}
        return tuple(by_name[n] for n in names), tuple(by_name[n] for n in booleans)

    def binary_feedthrough_outputs(self) -> tuple[tuple, tuple]:
        """Value references of the Real and Boolean outputs computed from the
        inputs whose values :meth:`binary_step` may append to the held ones (a
        tuple after them): the binary answers their reads until an input is
        set.  None here: they are read through the getters."""
        return (), ()

    def binary_outputs(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """The names of the held Real and Boolean outputs, in the order of the
        values :meth:`binary_step` returns (:meth:`_held_output_getter`)."""
        return self._held_output_getter(), self._held_booleans

    def binary_inputs(self, vrs) -> tuple | None:
        """``(names, minima, maxima)`` of the Real inputs ``vrs`` when an
        fmi2SetReal of them while stepping needs nothing but the finite,
        [minimum, maximum] check and the store (no tunable parameter, no
        fixed one, no other type); else None (the binary calls set_real)."""
        if not any(self.binary_held_outputs()):
            return None
        table = self._real_writers.get(vrs) or self._real_writer(vrs)
        if not table or any(tunable for _, _, _, tunable, _ in table):
            return None
        cls = type(self)
        if any(hasattr(cls, name) or name not in self.__dict__ for name, *_ in table):
            return None     # not a plain instance attribute (binary_step stores into __dict__)
        return (tuple(row[0] for row in table), tuple(row[1] for row in table),
                tuple(row[2] for row in table))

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
        # binary_step reads and checks them itself unless a class changes the
        # check: from the attribute dictionary when each is a plain instance
        # attribute (no class attribute, no property: what the getter reads)
        cls = type(self)
        if getattr(cls, "_check_outputs") is SteppingProtocol._check_outputs:
            self._held_getter = self._output_values
            held = (*names, *self._held_booleans, "time")
            if not any(hasattr(cls, n) or n not in self.__dict__ for n in held):
                self._held_names = held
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
        if all_finite(values):
            return values
        bad = [n for n in names if not math.isfinite(getattr(self, n))]
        deps: set[str] = set()
        for n in bad:
            info = self.variable_info[n]
            deps.update(info.initial_dependencies if info.initial_dependencies is not None
                        else (info.dependencies or ()))
        text = ", ".join(f"{n} = {getattr(self, n)!r}" for n in bad)
        self.fail(f"{function}: {text} {'is' if len(bad) == 1 else 'are'} not finite "
                  f"({self._inputs_text(deps or None)}); refused")

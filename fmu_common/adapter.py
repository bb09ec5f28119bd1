# mypy: disable-error-code="attr-defined"
"""The one adapter of every FMU: a model of the model shape behind the FMI interface.

A model module (``controllers.command``, ``controllers.outer_loop``,
``controllers.inner_loop``, ``plant.integration``) exposes, after
python-control's ``updfcn``/``outfcn``:

* ``Inputs`` and ``Outputs``: named tuples whose field names are the FMU's
  input and held output variables (the Real outputs first, then the Boolean
  ones, in the order the adapter registers them);
* ``initial(t0, u, p)``: the state at the start time (the plant's adapter
  computes its own: the trim);
* ``sample(t, x, u, p)``: the outputs at ``t`` of the state and the inputs
  held (what initialization publishes);
* ``update(t, dt, x, u, p)``: ``(x, y)``, the state at ``t + dt`` and the
  outputs held after doStep(t, dt) (a sampled-data controller's are those at
  ``t``, the plant's those of the new state);
* optionally ``Feedthrough`` and ``feedthrough(t, x, u, p)``: the names and
  the values (a tuple in the fields' order) of outputs computed from the
  inputs (direct feedthrough; the FMU registers them with a getter computing
  the same), which the binary answers from the last plain step's values
  until an input is set.

:class:`ModelFmu` registers nothing itself (each FMU's table does, every
name written once) but keeps the inputs, the state, the held outputs, the
parameters and the time in one :class:`fmu_common.step_kernel.StepKernel`:
each input and held output variable is a property of the class reading and
writing the kernel, so fmi2Get/fmi2Set, the FMU state and the messages see
the numbers the compiled step computes with.  It implements initialize,
step and the internal FMU state once; an FMU adds only its hooks
(:meth:`ModelFmu.parameters`, :meth:`ModelFmu.initial_state`,
:meth:`ModelFmu.outputs_changed` for the fields of :attr:`ModelFmu.watched`,
:meth:`ModelFmu.step_refusal`).

The binary calls ``binary_step`` (``fmu_common.stepping``); here that is the
kernel's compiled :meth:`~fmu_common.step_kernel.StepKernel.step`, an
attribute of the instance, which hands every step that is not plain to
:meth:`fmu_common.stepping.SteppingProtocol.binary_step`, the interpreted
path (state checks, tuned parameters, refusals, logging).  A subclass that
changes how values are read, set or stepped keeps the interpreted path only.
"""

from __future__ import annotations

from importlib.machinery import EXTENSION_SUFFIXES
from typing import Any

from fmu_common.base import FmuBase
from fmu_common.states import BEFORE_INITIALIZATION_END, PHASE_STEPPING
from fmu_common.step_kernel import StepKernel, all_finite
from fmu_common.stepping import SteppingProtocol

# The methods whose override by a subclass keeps the interpreted step only.
_PROTOCOL = ("get_real", "set_real", "get_boolean", "do_step", "binary_step", "_check_outputs",
             "step", "initialize")


def _input_property(name: str, i: int) -> property:
    def get(self):
        return self.kernel.u[i]

    def put(self, value):
        k = self.kernel
        values = list(k.u)
        values[i] = value
        k.u = tuple.__new__(k.inputs, values)
    return property(get, put, doc=f"input {name} (the kernel's inputs)")


def _output_property(name: str, i: int) -> property:
    def get(self):
        return self.kernel.y[i]

    def put(self, value):
        k = self.kernel
        values = list(k.y)
        values[i] = value
        k.y = tuple.__new__(type(k.y), values)
    return property(get, put, doc=f"output {name} (the kernel's held outputs)")


class ModelFmu(FmuBase):
    """An FMU of the model shape (module docstring).

    Subclasses set :attr:`model` (the model module), :attr:`state_key` (the
    internal FMU state's key) and implement :meth:`parameters`.
    """

    model: Any = None
    # The internal FMU state: {state_key: list(x)} (None allowed at state_none).
    state_key = "state"
    state_none: tuple[int, ...] = ()
    # Output fields whose change is reported to outputs_changed (logged).
    watched: tuple[str, ...] = ()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        model = cls.__dict__.get("model")
        if model is None:
            return
        for i, name in enumerate(model.Inputs._fields):
            setattr(cls, name, _input_property(name, i))
        for i, name in enumerate(model.Outputs._fields):
            setattr(cls, name, _output_property(name, i))

    def __init__(self, **kwargs) -> None:
        model = self.model
        inputs, outputs = model.Inputs, model.Outputs
        self.kernel = StepKernel(
            inputs, inputs._fields, tuple.__new__(inputs, (0.0,) * len(inputs._fields)),
            tuple.__new__(outputs, (0.0,) * len(outputs._fields)), model.update,
            tuple(outputs._fields.index(n) for n in self.watched))
        # a model compiled by mypyc reads a field of a named tuple by its
        # index: the inputs need not be built as Inputs
        self.kernel.plain = model.__file__.endswith(tuple(EXTENSION_SUFFIXES))
        self._tuned_pending = False
        super().__init__(**kwargs)
        self.kernel.slow = type(self).binary_step.__get__(self)
        cls = type(self)
        if not any(getattr(cls, name) is not getattr(ModelFmu, name) for name in _PROTOCOL):
            self.binary_step = self.kernel.step     # the binary's call: compiled
            # the outputs computed from the inputs, with each plain step
            self.kernel.feed = getattr(model, "feedthrough", None)

    # ------------------------------------------------------------------ the kernel's truth
    @property
    def time(self) -> float:
        return self.kernel.time

    @time.setter
    def time(self, value: float) -> None:
        self.kernel.time = value

    @property
    def phase(self) -> str:
        return self._phase

    @phase.setter
    def phase(self, value: str) -> None:
        self._phase = value
        self._kernel_ready()

    @property
    def _tuned(self) -> bool:
        return self._tuned_pending

    @_tuned.setter
    def _tuned(self, value: bool) -> None:
        self._tuned_pending = value
        self._kernel_ready()

    def _kernel_ready(self) -> None:
        # an instance of Model Exchange never steps (its binary refuses doStep)
        self.kernel.ready = (self._phase == PHASE_STEPPING and not self._tuned_pending
                             and not self.__dict__.get("_me_instance", False))

    def _step_bound_update(self) -> None:
        super()._step_bound_update()
        self.kernel.bound = self._step_bound

    def _store_inputs(self, names, values) -> None:
        k = self.kernel
        k.u = k.take(tuple(names), tuple(values))

    def _held_after_step(self) -> tuple:
        y = self.kernel.y
        if not all_finite(y) or type(self)._check_outputs is not SteppingProtocol._check_outputs:
            self._check_outputs("fmi2DoStep")       # refuses a non-finite one, naming each
        return y

    def binary_outputs(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        booleans = tuple(n for n in self.model.Outputs._fields
                         if self.variable_info[n].type == "Boolean")
        return tuple(n for n in self.model.Outputs._fields if n not in booleans), booleans

    def binary_feedthrough_outputs(self) -> tuple[tuple, tuple]:
        """The model's ``Feedthrough`` fields (Real, then Boolean) when the compiled
        kernel steps with its ``feedthrough`` (:class:`~fmu_common.step_kernel.StepKernel`)."""
        if self.kernel.feed is None or not any(self.binary_held_outputs()):
            return (), ()
        by_name = {v.name: vr for vr, v in self.vars.items()}
        fields = self.model.Feedthrough._fields
        booleans = tuple(n for n in fields if self.variable_info[n].type == "Boolean")
        return (tuple(by_name[n] for n in fields if n not in booleans),
                tuple(by_name[n] for n in booleans))

    def binary_inputs(self, vrs) -> tuple | None:
        if not any(self.binary_held_outputs()):
            return None
        table = self._real_writers.get(vrs) or self._real_writer(vrs)
        fields = self.model.Inputs._fields
        if not table or any(tunable or name not in fields for name, _, _, tunable, _ in table):
            return None
        return (tuple(row[0] for row in table), tuple(row[1] for row in table),
                tuple(row[2] for row in table))

    # ------------------------------------------------------------------ hooks
    def parameters(self) -> Any:  # pragma: no cover - every FMU overrides
        """The model's ``p`` from the parameter variables (``ValueError`` names a bad one)."""
        raise NotImplementedError

    def initial_state(self, p) -> Any:
        """The state at initialization: the model's ``initial``."""
        return self.model.initial(self.time, self.kernel.u, p)

    def outputs_changed(self, t: float, y) -> None:
        """A field of :attr:`watched` changed in ``y`` (the outputs at ``t``, not yet
        held): log it."""

    def step_refusal(self, t: float, dt: float, exc: ValueError) -> str:
        """The message refusing doStep(t, dt) when the model raised ``exc``."""
        return str(exc)

    # ------------------------------------------------------------------ FmuBase's hooks
    def initialize(self) -> None:
        k = self.kernel
        k.p = self.parameters()
        x = self.initial_state(k.p)
        y = self.model.sample(self.time, x, k.u, k.p)
        # an episode of a watched output starts afresh at initialization
        # (a provisional initialization, FmuBase, logs nothing)
        self._publish(self.time, y, (0.0,) * len(y))
        k.x = x

    def step(self, t: float, dt: float) -> None:
        k = self.kernel
        try:
            x, y = k.update(t, dt, k.x, k.u, k.p)
        except ValueError as exc:
            self.fail(self.step_refusal(t, dt, exc))
        self._publish(t, y, k.y)
        k.x = x

    def _publish(self, t: float, y, before) -> None:
        if any(y[i] != before[i] for i in self.kernel.watch):
            self.outputs_changed(t, y)
        self.kernel.y = y

    def internal_state(self) -> dict:
        return {self.state_key: list(self.kernel.x)}

    def restore_internal_state(self, state: dict) -> None:
        # The registered variables (parameters included) are restored: the
        # parameters were validated when initialization ended (before, the
        # next initialization computes them).
        k = self.kernel
        numbers = self.state_numbers(state, self.state_key, len(k.x), allow_none=self.state_none)
        x = k.x._make(numbers) if hasattr(k.x, "_make") else tuple(numbers)
        if self.phase not in BEFORE_INITIALIZATION_END:
            k.p = self.parameters()
        k.x = x

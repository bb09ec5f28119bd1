# mypy: disable-error-code="attr-defined"
"""The variables of every FMU: registration with units and ranges, guarded
setters, and fmi2Get/fmi2Set of each type.

pythonfmu's ``Fmi2Slave`` registers variables without units or ranges and
lets any variable be set at any time.  :class:`Variables` registers each one
with its :class:`VariableInfo` (the build completes the modelDescription from
it: units, ranges, dependencies) and a guarded setter: finite values only,
inside [minimum, maximum], in the states :data:`~fmu_common.states.SETTABLE_STATES`
allows.  While stepping, fmi2GetReal, fmi2SetReal and fmi2GetBoolean of a
tuple of value references use a table built once per tuple (the reader and
writer tables below) with the same checks and messages.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Callable, Optional

# pythonfmu ships no type information (no py.typed): its names are Any to mypy.
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Variability  # type: ignore[import-untyped]
from pythonfmu.variables import Boolean, Integer, Real  # type: ignore[import-untyped]

from fmu_common.states import PHASE_INITIALIZATION, PHASE_STEPPING, SETTABLE_STATES, callback_failed

_CAUSALITY = {
    "parameter": Fmi2Causality.parameter,
    "calculatedParameter": Fmi2Causality.calculatedParameter,
    "input": Fmi2Causality.input,
    "output": Fmi2Causality.output,
    "local": Fmi2Causality.local,
}


def _key(vrs):
    """``vrs`` as a tuple (a table key), or None if it is not a sequence of ints."""
    try:
        key = tuple(vrs)
        hash(key)
    except TypeError:
        return None
    return key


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


class Variables:
    """The variables' part of :class:`fmu_common.base.FmuBase` (module docstring);
    ``super()`` is pythonfmu's ``Fmi2Slave`` (the generic per-value path).

    FmuBase's ``__init__`` creates the tables (``variable_info``,
    ``_stepping_real``, ``_real_readers``, ``_real_writers``,
    ``_boolean_readers``, ``_computed_on_read``)."""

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
        except BaseException as exc:    # see states.SELF_GUARDED
            callback_failed(self, "get_real", exc)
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
        if not all(map(math.isfinite, values)):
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
        except BaseException as exc:    # see states.SELF_GUARDED
            callback_failed(self, "set_real", exc)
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

    def _inputs_text(self, names) -> str:
        """``computed from the inputs V = 1.5e4, ...`` for ``names`` (None: every input)."""
        inputs = [n for n, info in self.variable_info.items() if info.causality == "input"
                  and (names is None or n in names)]
        if not inputs:
            return "computed from the parameters and the state"
        return "computed from the inputs " + ", ".join(
            f"{n} = {getattr(self, n):.6g}" for n in inputs)

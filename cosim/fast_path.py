"""The master's hot-loop calls of one FMU instance over pre-built buffers:
:class:`FastPath` (FMI 2.0) and :class:`FastPath3` (FMI 3.0).

The functions are the library's function pointers called without ctypes
argument conversion (:func:`unconverted`); a status above ``fmi2Warning``
raises through the instance's ``fail`` (:meth:`cosim.instance.FmuInstance.fail`).
"""

from __future__ import annotations

import ctypes
from typing import Sequence

from cosim.fmi_status import FMI2_WARNING


def unconverted(function):
    """``function`` (a ctypes function of a loaded library) without ``argtypes``:
    returns the C ``int`` status; the caller passes ctypes objects only."""
    return ctypes.CFUNCTYPE(ctypes.c_int)(ctypes.cast(function, ctypes.c_void_p).value)


def _bind_buffers(path, instance, inputs: Sequence[str], outputs: Sequence[str]):
    """Set a fast path's instance, names and value buffers (:class:`FastPath`,
    :class:`FastPath3`); return the input and output value-reference arrays."""
    path.instance = instance
    path.input_names, path.output_names = list(inputs), list(outputs)
    in_vrs, path.inputs = instance.real_buffers(path.input_names)
    out_vrs, path.outputs = instance.real_buffers(path.output_names)
    return in_vrs, out_vrs


class FastPath:
    """``fmi2SetReal`` / ``fmi2DoStep`` / ``fmi2GetReal`` of one instance with pre-built buffers.

    Attributes
    ----------
    inputs : ctypes array of fmi2Real
        Values :meth:`set_inputs` sends, one per name of ``input_names``: the
        master writes them, then calls ``set_inputs``.
    outputs : ctypes array of fmi2Real
        Values :meth:`get_outputs` fills, one per name of ``output_names``.
    set_inputs(t), do_step(t, h), get_outputs(t) : callables
        One FMI call each; a status above ``fmi2Warning`` raises
        :class:`FmuCallError` at time ``t`` [s] through
        :meth:`FmuInstance.fail`.  With no inputs (outputs) ``set_inputs``
        (``get_outputs``) does nothing.
    set_call, get_call : ``(function, arguments)``
        The same calls as ``function(*arguments)`` (the inputs and outputs
        buffers among the arguments), for a caller that makes them in its
        own closure (the master's step: one Python frame per step); a
        timing tool may replace ``function`` by a wrapper.
    names : ``(set, step, get)``
        The FMI functions' names, for :meth:`FmuInstance.fail`.
    native : tuple
        ``(component, set, step, get, input references, inputs, input
        count, output references, outputs, output count, FMI version)`` as
        addresses, counts and 2: what the master's C loop
        (``cosim/native/ticks.c``) calls, set, step and get being
        ``fmi2SetReal``, ``fmi2DoStep`` and ``fmi2GetReal`` (FMI version 3,
        :class:`FastPath3`: ``fmi3SetFloat64``, ``fmi3DoStep`` and
        ``fmi3GetFloat64``); valid while this object and its instance live.

    The functions are the library's function pointers called without
    ctypes argument conversion: no ``argtypes``, every argument an object
    of the C type already (the instance, the counts as size_t, the times as
    doubles updated in place).  Still CFUNCTYPE, as fmpy's: the GIL is
    released around the call (the binary takes it back), so other Python
    threads run as before.
    """

    __slots__ = ("instance", "input_names", "output_names", "inputs", "outputs",
                 "set_inputs", "do_step", "get_outputs", "set_call", "get_call", "names",
                 "native", "_do_step", "_component")

    def __init__(self, instance: FmuInstance, inputs: Sequence[str], outputs: Sequence[str]):
        in_vrs, out_vrs = _bind_buffers(self, instance, inputs, outputs)
        functions = (instance._set_real, instance._do_step, instance._get_real)
        set_real, do_step_f, get_real = (unconverted(f) for f in functions)
        component = self._component = ctypes.c_void_p(instance.component)
        n_in, n_out = len(self.inputs), len(self.outputs)
        n_in_c, n_out_c = ctypes.c_size_t(n_in), ctypes.c_size_t(n_out)
        self.set_call = (set_real, (component, in_vrs, n_in_c, self.inputs))
        self.get_call = (get_real, (component, out_vrs, n_out_c, self.outputs))
        self._do_step = do_step_f
        self.names = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
        self.native = _native(self, instance.component, functions, in_vrs, out_vrs, 2)
        _closures(self, n_in, n_out, instance.fail)

    def step_call(self, h: float) -> tuple:
        """``(function, arguments, t)``: ``fmi2DoStep`` of step ``h`` [s] as
        ``function(*arguments)`` after ``t.value`` is set to the step's start."""
        t_c = ctypes.c_double()
        return self._do_step, (self._component, t_c, ctypes.c_double(h), ctypes.c_int(1)), t_c


def _native(path, component: int, functions, in_vrs, out_vrs, version: int) -> tuple:
    """A fast path's ``native`` (:class:`FastPath`) from its component, its
    ``(set, step, get)`` ctypes functions and its buffers."""
    return (component, *(ctypes.cast(f, ctypes.c_void_p).value for f in functions),
            ctypes.addressof(in_vrs), ctypes.addressof(path.inputs), len(path.inputs),
            ctypes.addressof(out_vrs), ctypes.addressof(path.outputs), len(path.outputs), version)


def _closures(path, n_in: int, n_out: int, fail) -> None:
    """``set_inputs``, ``do_step`` and ``get_outputs`` of a fast path, from its
    ``set_call``, ``step_call`` and ``get_call`` (:class:`FastPath`)."""
    set_real, set_args = path.set_call
    get_real, get_args = path.get_call
    set_name, step_name, get_name = path.names
    warning = FMI2_WARNING
    steps: dict[float, tuple] = {}

    def set_inputs(t: float) -> None:
        if n_in:
            s = set_real(*set_args)
            if s > warning:
                fail(set_name, s, t)

    def do_step(t: float, h: float) -> None:
        if h not in steps:
            steps[h] = path.step_call(h)
        do_step_f, args, t_c = steps[h]
        t_c.value = t
        s = do_step_f(*args)
        if s > warning:
            fail(step_name, s, t)

    def get_outputs(t: float) -> None:
        if n_out:
            s = get_real(*get_args)
            if s > warning:
                fail(get_name, s, t)

    path.set_inputs, path.do_step, path.get_outputs = set_inputs, do_step, get_outputs


class FastPath3:
    """:class:`FastPath` for a :class:`Fmu3Instance`: ``fmi3SetFloat64`` /
    ``fmi3DoStep`` / ``fmi3GetFloat64`` over pre-built buffers (``nValues``
    the count: no variable is an array).  ``fmi3DoStep``'s four results
    (``eventHandlingNeeded``, ``terminateSimulation``, ``earlyReturn``,
    ``lastSuccessfulTime``) are written into objects nobody reads: the
    master acts on the status only, in either loop."""

    __slots__ = FastPath.__slots__ + ("_flags",)

    def __init__(self, instance: Fmu3Instance, inputs: Sequence[str], outputs: Sequence[str]):
        from fmpy.fmi3 import fmi3Boolean, fmi3Float64

        in_vrs, out_vrs = _bind_buffers(self, instance, inputs, outputs)
        n_in, n_out = len(self.inputs), len(self.outputs)
        component = self._component = instance.component
        self.set_call = (instance._set_real, (component, in_vrs, n_in, self.inputs, n_in))
        self.get_call = (instance._get_real, (component, out_vrs, n_out, self.outputs, n_out))
        self._do_step = instance._do_step
        event, terminate, early, last = fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64()
        self._flags = (ctypes.byref(event), ctypes.byref(terminate), ctypes.byref(early),
                       ctypes.byref(last))
        self.names = ("fmi3SetFloat64", "fmi3DoStep", "fmi3GetFloat64")
        self.native = _native(self, instance.component,
                              (instance._set_real, instance._do_step, instance._get_real),
                              in_vrs, out_vrs, 3)
        _closures(self, n_in, n_out, instance.fail)

    def step_call(self, h: float) -> tuple:
        """As :meth:`FastPath.step_call`: ``fmi3DoStep(instance, t, h, True, flags...)``."""
        t_c = ctypes.c_double()
        return self._do_step, (self._component, t_c, ctypes.c_double(h), True, *self._flags), t_c

"""One FMU instance on fmpy's ``FMU2Slave`` (or ``FMU3Slave``), with a fast path for the master.

fmpy's ``FMU2Slave.setReal`` / ``getReal`` build fresh ctypes arrays and go
through a logging wrapper on every call (``docs/cosimulation.md``).  The
master calls them tens of thousands of times per run, so :class:`FmuInstance`
pre-builds the value-reference arrays and value buffers once and calls the
shared library's ``fmi2SetReal`` / ``fmi2DoStep`` / ``fmi2GetReal`` directly,
checking the returned status itself: :meth:`FmuInstance.fast_path` gives the
master's hot-loop calls (:mod:`cosim.fast_path`).  The modelDescription is
read by :mod:`cosim.model_info`, statuses and :class:`FmuCallError` are
:mod:`cosim.fmi_status`'s (all importable from here too).

An FMI 3.0 co-simulation FMU gets a :class:`Fmu3Instance` (:func:`open_instance`
decides by the modelDescription's ``fmiVersion``): the same methods on
``fmi3InstantiateCoSimulation``, ``fmi3SetFloat64``, ``fmi3DoStep``,
``fmi3GetFloat64`` ..., so the master runs either version the same way.

Logging: pythonfmu FMUs forward their messages (an error names the variable
and its value before the status reaches the host) only when the instance is
created with ``loggingOn``.  Every instance here is, and keeps the last
messages it logged, so an error status is reported with the FMU's own words.
"""

from __future__ import annotations

import atexit
import ctypes
import shutil
import tempfile
from collections import deque
from pathlib import Path
from typing import Callable, NoReturn, Sequence

from fmpy import extract
from fmpy.fmi2 import (FMU2Slave, fmi2Boolean, fmi2CallbackAllocateMemoryTYPE,
                       fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE, fmi2Integer, fmi2Real, fmi2ValueReference)
import fmpy.fmi2 as _fmi2

from cosim.fast_path import FastPath, FastPath3, unconverted
from cosim.fmi_status import (FMI2_DISCARD, FMI2_ERROR, FMI2_FATAL, FMI2_OK,  # noqa: F401
                              FMI2_PENDING, FMI2_WARNING, OUTPUT_READS, STATUS_NAMES,
                              FmuCallError, status_name)
from cosim.model_info import ModelInfo, Variable, file_key, model_info  # noqa: F401

_EXTRACT_CACHE: dict[tuple, str] = {}


def _extracted(path: Path) -> str:
    """Unzip each FMU file version once per process (removed at exit)."""
    key = file_key(path)
    if key not in _EXTRACT_CACHE:
        folder = tempfile.mkdtemp(prefix=f"cosim-{path.stem}-")
        atexit.register(shutil.rmtree, folder, True)
        _EXTRACT_CACHE[key] = extract(str(path), unzipdir=folder)
    return _EXTRACT_CACHE[key]


class LibraryFunctions:
    """The FMI functions of an fmpy slave's loaded library by name: ``functions["fmi2DoStep"]``.

    ``slave.dll`` is fmpy's public handle of the loaded shared library; an
    attribute of it is the ctypes function fmpy typed when it loaded the
    library (``argtypes``, ``restype``; ctypes keeps one object per name),
    called without fmpy's logging wrapper.  The one way this package
    reaches an FMU's functions (fmpy's ``FMU2Slave.fmi2DoStep`` and peers
    raise their own exception and log every call).
    """

    __slots__ = ("_dll",)

    def __init__(self, slave):
        self._dll = slave.dll

    def __getitem__(self, name: str):
        return getattr(self._dll, name)


# The getters of the read kinds of cosim/native/ticks.c (READ_REAL, READ_INTEGER, READ_BOOLEAN,
# READ_FLOAT64, READ_INT32, READ_BOOLEAN3).
READ_GETTERS = ("fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean",
                "fmi3GetFloat64", "fmi3GetInt32", "fmi3GetBoolean")
_READ_KINDS = {getter: kind for kind, getter in enumerate(READ_GETTERS)}

_CTYPE = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean,
          "Enumeration": fmi2Integer}


class FmuInstance:
    """One instantiated co-simulation FMU with pre-built fast transfer paths.

    Parameters
    ----------
    name : str
        Instance name, used in every message.
    path : path
        The ``.fmu`` file.
    log : callable(str, int, str), optional
        Receives ``(instance, status, message)`` for every message the FMU
        logs; the last ``keep_messages`` are kept in :attr:`messages` anyway.
    """

    def __init__(self, name: str, path: str | Path, log: Callable | None = None,
                 keep_messages: int = 20):
        self.name = name
        self.path = Path(path)
        self.info = model_info(self.path)
        self.messages: deque[str] = deque(maxlen=keep_messages)
        self._log = log
        self.time: float | None = None
        self.failed = False      # after fmi2Error/fmi2Fatal no further call is made
        self.initialized = False  # Initialization Mode ended (fmi2Terminate is allowed)
        self._slave = FMU2Slave(guid=self.info.guid, unzipDirectory=_extracted(self.path),
                                modelIdentifier=self.info.model_identifier,
                                instanceName=name)
        f = self._functions = LibraryFunctions(self._slave)
        self._set_real, self._get_real = f["fmi2SetReal"], f["fmi2GetReal"]
        self._get_integer, self._get_boolean = f["fmi2GetInteger"], f["fmi2GetBoolean"]
        self._set_integer, self._set_boolean = f["fmi2SetInteger"], f["fmi2SetBoolean"]
        self._do_step = f["fmi2DoStep"]
        # The callbacks must outlive the instance: keep references on self.
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._on_log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_fmi2.calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(_fmi2.free)
        self._slave.callbacks = self._callbacks
        self.component = self._call_raw(
            "fmi2Instantiate", name.encode(), _fmi2.fmi2CoSimulation, self.info.guid.encode(),
            (Path(self._slave.unzipDirectory) / "resources").as_uri().encode(),
            ctypes.byref(self._callbacks), _fmi2.fmi2False, _fmi2.fmi2True, check=False)
        if not self.component:
            self.failed = True
            self.component = None
            self._unload()
            raise FmuCallError(name, "fmi2Instantiate", FMI2_FATAL, None, self.messages)

    # ------------------------------------------------------------------ logging
    def _on_log(self, component, instance, status, category, message):
        text = message.decode("utf-8", "replace") if message else ""
        self.messages.append(f"[{status_name(status)}] {text}")
        if self._log is not None:
            self._log(self.name, status, text)

    # ------------------------------------------------------------------ calls
    def _call_raw(self, function: str, *args, check: bool = True):
        if self.failed:
            raise RuntimeError(f"FMU '{self.name}' failed earlier; {function} not called")
        result = self._functions[function](*args)
        if check:
            self.check(function, result)
        return result

    def check(self, function: str, status: int, t: float | None = None) -> None:
        """Raise :class:`FmuCallError` if ``status`` is worse than ``fmi2Warning``."""
        if status > FMI2_WARNING:
            self.fail(function, status, self.time if t is None else t)

    def fail(self, function: str, status: int, t: float | None) -> NoReturn:
        """Record the failed call (time; no further call after fmi2Error) and raise.

        The one place that turns a bad status into :class:`FmuCallError`,
        naming the instance, the function, the time, the status and the FMU's
        last logged messages.
        """
        self.time = t
        if status >= FMI2_ERROR:
            self.failed = True
        raise FmuCallError(self.name, function, status, t, self.messages)

    def call(self, function: str, *args) -> int:
        """Call an FMI 2 function on this instance (component argument implied)."""
        return self._call_raw(function, self.component, *args)

    def setup_experiment(self, start: float, stop: float | None = None) -> None:
        self.call("fmi2SetupExperiment", _fmi2.fmi2False, 0.0, start,
                  _fmi2.fmi2True if stop is not None else _fmi2.fmi2False,
                  stop if stop is not None else 0.0)
        self.time = None

    def enter_initialization(self) -> None:
        self.call("fmi2EnterInitializationMode")

    def exit_initialization(self, start: float) -> None:
        self.call("fmi2ExitInitializationMode")
        self.time = start
        self.initialized = True

    def set_values(self, values: dict[str, object]) -> None:
        """Set variables by name (parameters, start values; slow path)."""
        for name, value in values.items():
            v = self.info.variables[name]
            vr = (fmi2ValueReference * 1)(v.value_reference)
            if v.type == "Real":
                self.call("fmi2SetReal", vr, 1, (fmi2Real * 1)(float(value)))
            elif v.type in ("Integer", "Enumeration"):
                self.call("fmi2SetInteger", vr, 1, (fmi2Integer * 1)(int(value)))
            elif v.type == "Boolean":
                self.call("fmi2SetBoolean", vr, 1, (fmi2Boolean * 1)(bool(value)))
            else:
                raise TypeError(f"{self.name}.{name}: {v.type} variables cannot be set")

    def get_values(self, names: Sequence[str]) -> list[float]:
        """Read variables by name as floats (slow path)."""
        return self.reader(names)()

    def _typed_groups(self, names: Sequence[str]) -> list[tuple]:
        """``(getter, C type, value references, indices into names)`` per FMI type of
        ``names`` that occurs (Real, Integer with Enumeration, Boolean)."""
        groups = []
        for type_name, getter, ctype in self._getters():
            idx = [i for i, n in enumerate(names)
                   if self.info.variables[n].type == type_name
                   or (type_name == "Integer" and self.info.variables[n].type == "Enumeration")]
            if idx:
                groups.append((getter, ctype, (fmi2ValueReference * len(idx))(
                    *[self.info.variables[names[i]].value_reference for i in idx]), idx))
        return groups

    # the get functions take nValues after the values (FMI 3.0)
    _n_values = False

    def _getters(self) -> tuple:
        """``(variable type, get function, C type)`` per type :meth:`reader` reads."""
        return (("Real", "fmi2GetReal", fmi2Real), ("Integer", "fmi2GetInteger", fmi2Integer),
                ("Boolean", "fmi2GetBoolean", fmi2Boolean))

    def _get_arguments(self, component, vrs, n, buffer) -> tuple:
        """The arguments of a get function reading ``n`` values of ``vrs`` into
        ``buffer`` (FMI 3.0: ``nValues`` after them, :attr:`_n_values`)."""
        return (component, vrs, n, buffer) + ((n,) if self._n_values else ())

    def reader(self, names: Sequence[str]) -> Callable[[], list[float]]:
        """A function that reads ``names`` (any numeric type) as a list of floats.

        Real variables are read with one get call (``fmi2GetReal``,
        ``fmi3GetFloat64``) into a pre-built buffer, Integer and Boolean ones
        with one call each per type.
        """
        groups = []
        for getter, ctype, vrs, idx in self._typed_groups(names):
            buffer = (ctype * len(idx))()
            groups.append((self._functions[getter],
                           self._get_arguments(self.component, vrs, len(idx), buffer),
                           buffer, idx, getter))
        out = [0.0] * len(names)
        check = self.check

        def read() -> list[float]:
            for function, arguments, buffer, idx, getter in groups:
                status = function(*arguments)
                if status:
                    check(getter, status)
                for j, i in enumerate(idx):
                    out[i] = float(buffer[j])
            return out
        return read

    def row_reader(self, names: Sequence[str], positions: Sequence[int]
                   ) -> Callable[["np.ndarray"], None]:
        """``read_into(row)``: reads ``names`` (any numeric type) and stores them
        as floats at ``positions`` of the NumPy array ``row`` (the recorder's).

        As :meth:`reader`, one FMI call per type into pre-built buffers, but
        called as :class:`FastPath` calls (the function pointer without ctypes
        argument conversion) and stored with one NumPy assignment per type,
        not value by value (Integer and Boolean values, few, one by one).
        The stored values are those
        :meth:`reader` returns: ``float`` of each buffer element, exactly.
        FMI 3.0 (:class:`Fmu3Instance`): the getters take ``nValues`` too.
        """
        import numpy as np

        groups, native = [], []
        component = ctypes.c_void_p(self.component)
        for getter, ctype, vrs, idx in self._typed_groups(names):
            buffer = (ctype * len(idx))()
            n = ctypes.c_size_t(len(idx))
            native.append((_READ_KINDS[getter], ctypes.cast(self._functions[getter], ctypes.c_void_p).value,
                           self.component, ctypes.addressof(vrs), ctypes.addressof(buffer),
                           tuple(positions[i] for i in idx)))
            # Reals: one NumPy assignment from a view of the buffer; the
            # few integers and flags: element by element (a NumPy
            # assignment that converts int to float costs 4x more)
            if ctype is fmi2Real:
                store = (np.array([positions[i] for i in idx], dtype=np.intp),
                         np.ctypeslib.as_array(buffer), ())
            else:
                store = (None, None, tuple((positions[i], j) for j, i in enumerate(idx)))
            groups.append((unconverted(self._functions[getter]),
                           self._get_arguments(component, vrs, n, buffer), buffer, *store, getter))
        check, warning = self.check, FMI2_WARNING

        def read_into(row) -> None:
            for function, arguments, buffer, where, values, pairs, getter in groups:
                status = function(*arguments)
                if status > warning:
                    check(getter, status)
                if where is not None:
                    row[where] = values
                for i, j in pairs:
                    row[i] = buffer[j]
        # the same reads for the master's C loop (ticks.c: kind, getter,
        # component, references, buffer, positions), valid while read_into lives
        read_into.native = tuple(native)
        return read_into

    def real_buffers(self, names: Sequence[str]):
        """Pre-built ``(value references, values)`` ctypes arrays for Real ``names``."""
        for n in names:
            if self.info.variables[n].type != "Real":
                raise TypeError(f"{self.name}.{n} is {self.info.variables[n].type}, "
                                "connections carry Real values only")
        vrs = (fmi2ValueReference * len(names))(
            *[self.info.variables[n].value_reference for n in names])
        return vrs, (fmi2Real * len(names))()

    def fast_path(self, inputs: Sequence[str], outputs: Sequence[str]) -> "FastPath":
        """The master's hot-loop calls for fixed Real ``inputs`` and ``outputs``.

        See :class:`FastPath`.  Built once after instantiation; valid until
        :meth:`terminate_and_free`.
        """
        return FastPath(self, inputs, outputs)

    @property
    def raw(self):
        """``(component, fmi2SetReal, fmi2DoStep, fmi2GetReal)``: the unchecked
        function pointers, for measuring the cost of one call
        (``benchmarks/bench_fmi_binary.py``); the master uses
        :meth:`fast_path`."""
        return self.component, self._set_real, self._do_step, self._get_real

    def terminate_and_free(self) -> None:
        """Terminate and free the instance, unload.

        ``fmi2Terminate`` only after initialization ended (FMI 2.0), and not
        after ``fmi2Error`` or ``fmi2Fatal``; ``fmi2FreeInstance`` always
        (FMI 2.0 allows it after an error; the project's binary accepts it),
        so a failed run leaks nothing.
        """
        try:
            if self.component is not None:
                try:
                    if self.initialized and not self.failed:   # FMI 2.0: not before, not after an error
                        self._functions["fmi2Terminate"](self.component)
                finally:
                    self._functions["fmi2FreeInstance"](self.component)
        finally:
            self.component = None
            self._unload()

    def _unload(self) -> None:
        slave = getattr(self, "_slave", None)
        if slave is None or slave.dll is None:
            return
        from fmpy import freeLibrary

        freeLibrary(slave.dll._handle)
        slave.dll = None
        self._functions = {}


def open_instance(name: str, path: str | Path, log: Callable | None = None) -> FmuInstance:
    """:class:`FmuInstance` for an FMI 2.0 FMU, :class:`Fmu3Instance` for an FMI 3.0 one."""
    if model_info(path).fmi_version.startswith("3"):
        return Fmu3Instance(name, path, log=log)
    return FmuInstance(name, path, log=log)


class Fmu3Instance(FmuInstance):
    """One instantiated FMI 3.0 co-simulation FMU (fmpy's ``FMU3Slave``), with
    :class:`FmuInstance`'s methods.

    The FMI 3.0 calls take ``nValues`` after the values (equal to the count:
    no variable here is an array), ``fmi3DoStep`` four result pointers, and
    ``fmi3EnterInitializationMode`` the experiment that FMI 2.0 sets with
    ``fmi2SetupExperiment`` (kept by :meth:`setup_experiment` until then).
    The master steps FMI 3.0 FMUs through :class:`FastPath3`, in its C loop
    as FMI 2.0 ones.
    """

    def __init__(self, name: str, path: str | Path, log: Callable | None = None,
                 keep_messages: int = 20):
        from fmpy.fmi3 import (FMU3Slave, fmi3Boolean, fmi3Float64, fmi3Int32,
                               fmi3IntermediateUpdateCallback, fmi3LogMessageCallback)

        self.name = name
        self.path = Path(path)
        self.info = model_info(self.path)
        self.messages = deque(maxlen=keep_messages)
        self._log = log
        self.time = None
        self.failed = False
        self.initialized = False
        self._experiment = (0.0, None)
        self._ctypes = {"Real": fmi3Float64, "Integer": fmi3Int32, "Enumeration": fmi3Int32,
                        "Boolean": fmi3Boolean}
        self._slave = FMU3Slave(guid=self.info.guid, unzipDirectory=_extracted(self.path),
                                modelIdentifier=self.info.model_identifier, instanceName=name)
        f = self._functions = LibraryFunctions(self._slave)
        self._set_real, self._get_real, self._do_step = f["fmi3SetFloat64"], f["fmi3GetFloat64"], f["fmi3DoStep"]
        # The callbacks must outlive the instance: kept on self.
        self._logger = fmi3LogMessageCallback(self._on_log3)
        self._intermediate = fmi3IntermediateUpdateCallback()
        self.component = self._call_raw(
            "fmi3InstantiateCoSimulation", name.encode(), self.info.guid.encode(),
            (str(Path(self._slave.unzipDirectory) / "resources") + "/").encode(),
            False, True, False, False, None, 0, None, self._logger, self._intermediate, check=False)
        if not self.component:
            self.failed = True
            self.component = None
            self._unload()
            raise FmuCallError(name, "fmi3InstantiateCoSimulation", FMI2_FATAL, None, self.messages)

    def _on_log3(self, environment, status, category, message):
        self._on_log(None, None, status, category, message)

    def setup_experiment(self, start: float, stop: float | None = None) -> None:
        self._experiment = (start, stop)
        self.time = None

    def enter_initialization(self) -> None:
        start, stop = self._experiment
        self.call("fmi3EnterInitializationMode", False, 0.0, start, stop is not None,
                  stop if stop is not None else 0.0)

    def exit_initialization(self, start: float) -> None:
        self.call("fmi3ExitInitializationMode")
        self.time = start
        self.initialized = True

    def set_values(self, values: dict[str, object]) -> None:
        """Set variables by name (parameters, start values; slow path)."""
        setters = {"Real": ("fmi3SetFloat64", float), "Integer": ("fmi3SetInt32", int),
                   "Enumeration": ("fmi3SetInt32", int), "Boolean": ("fmi3SetBoolean", bool)}
        for name, value in values.items():
            v = self.info.variables[name]
            if v.type not in setters:
                raise TypeError(f"{self.name}.{name}: {v.type} variables cannot be set")
            function, convert = setters[v.type]
            vr = (fmi2ValueReference * 1)(v.value_reference)
            self.call(function, vr, 1, (self._ctypes[v.type] * 1)(convert(value)), 1)

    def _getters(self) -> tuple:
        return tuple((type_name, getter, self._ctypes[type_name]) for type_name, getter in
                     (("Real", "fmi3GetFloat64"), ("Integer", "fmi3GetInt32"),
                      ("Boolean", "fmi3GetBoolean")))

    _n_values = True          # fmi3Get*: nValues after the values

    def fast_path(self, inputs: Sequence[str], outputs: Sequence[str]) -> "FastPath3":
        return FastPath3(self, inputs, outputs)

    @property
    def raw(self):
        raise NotImplementedError("the call-cost benchmark measures FMI 2.0 calls only")

    def terminate_and_free(self) -> None:
        """Terminate (after initialization, unless failed) and free the instance, unload."""
        try:
            if self.component is not None:
                try:
                    if self.initialized and not self.failed:
                        self._functions["fmi3Terminate"](self.component)
                finally:
                    self._functions["fmi3FreeInstance"](self.component)
        finally:
            self.component = None
            self._unload()

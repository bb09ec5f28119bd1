"""A minimal FMI host for the FMU tests: one FMU2Slave with its log collected
(``LoggedInstance``; ``Probe``: the same with the FMI calls' statuses).

pythonfmu forwards an FMU's messages only with logging on (docs/fmi-notes.md),
so every instance is created with loggingOn and a logger that keeps
(status, message) pairs for the tests to read.
"""

from __future__ import annotations

import ctypes
from ctypes import byref
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE,
                       fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE, free)
from fmpy.logging import addLoggerProxy

FMI2_WARNING = 1
FMI2_ERROR_OR_FATAL = (3, 4)
# The header of a state serialized by the project's binary (fmu_common/native/fmi2_python.c).
STATE_MAGIC = b"fmi2_python FMU state 1\n"


def split_serialized_state(blob) -> tuple[bytes, bytes]:
    """A state serialized by the project's binary: (its header naming the
    FMU's GUID and build, the slave's own bytes)."""
    data = bytes(blob)
    assert data.startswith(STATE_MAGIC), data[:60]
    end = data.index(b"\n\n") + 2
    return data[:end], data[end:]


class LoggedInstance:
    """One FMU instance in fmpy, addressed by variable name, with every logged message kept."""

    count = 0

    def __init__(self, md, unzip, instance_name=None):
        LoggedInstance.count += 1
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages = []
        self._callbacks = fmi2CallbackFunctions()
        self._logger = fmi2CallbackLoggerTYPE(self._log)  # kept alive with the instance
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(self._callbacks))
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                               modelIdentifier=md.coSimulation.modelIdentifier,
                               instanceName=instance_name or f"{md.modelName}{LoggedInstance.count}")
        self.slave.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.time = 0.0

    def _log(self, env, name, status, category, message):
        self.messages.append((status, (message or b"").decode()))

    def initialize(self, reals=None, booleans=None, integers=None, inputs=None):
        """setupExperiment(0), then the given start values (parameters and
        inputs alike) in Initialization Mode, then exit it."""
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        self.set({**(reals or {}), **(inputs or {})})
        for name, value in (booleans or {}).items():
            self.slave.setBoolean([self.vr[name]], [value])
        for name, value in (integers or {}).items():
            self.slave.setInteger([self.vr[name]], [value])
        self.slave.exitInitializationMode()

    def set(self, values: dict):
        if values:
            self.slave.setReal([self.vr[n] for n in values], list(values.values()))

    def get(self, *names):
        return self.slave.getReal([self.vr[n] for n in names])

    def get_bool(self, *names):
        return self.slave.getBoolean([self.vr[n] for n in names])

    def step(self, dt):
        self.slave.doStep(currentCommunicationPoint=self.time, communicationStepSize=dt)
        self.time += dt

    def errors(self):
        return [m for status, m in self.messages if status in FMI2_ERROR_OR_FATAL]

    def free(self):
        self.slave.freeInstance()


class Probe:
    """An fmpy FMU2Slave (of the probe FMU, tests/runtime/native_fmus/, or any
    other), with callbacks of its own (no fmpy logger proxy: messages arrive as
    passed) that record (status, category, message); FMI functions callable
    directly for their status."""

    def __init__(self, fmu: Path, logging_on: bool = True, name: str = "probe", unzip: str | None = None):
        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages: list[tuple[int, str, str]] = []

        def logger(env, instance, status, category, message):
            self.messages.append((status, category.decode() if category else None, message.decode()))

        # our own callbacks (not fmpy's logger proxy): messages arrive as passed
        self._logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks = fmi2CallbackFunctions(logger=self._logger,
                                               allocateMemory=fmi2CallbackAllocateMemoryTYPE(calloc),
                                               freeMemory=fmi2CallbackFreeMemoryTYPE(free))
        self.unzip = unzip or extract(str(fmu))     # the same folder: the same loaded library
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=self.unzip,
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.slave.instantiate(callbacks=self.callbacks, loggingOn=logging_on)

    def start(self):
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()
        return self

    def status(self, function: str, *args) -> int:
        """Call ``fmi2<function>`` directly; its status (no exception)."""
        fn = getattr(self.slave.dll, f"fmi2{function}")
        fn.restype = ctypes.c_int
        return fn(self.slave.component, *args)

    def step(self, t: float, dt: float = 0.1) -> int:
        return self.status("DoStep", ctypes.c_double(t), ctypes.c_double(dt), ctypes.c_int(1))

    def set_int(self, name: str, value: int) -> int:
        vr = (ctypes.c_uint * 1)(self.vr[name])
        return self.status("SetInteger", vr, ctypes.c_size_t(1), (ctypes.c_int * 1)(value))

    def x(self) -> float:
        return self.slave.getReal([self.vr["x"]])[0]

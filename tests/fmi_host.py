"""A minimal FMI host for the FMU tests: one FMU2Slave with its log collected.

pythonfmu forwards an FMU's messages only with logging on (docs/fmi-notes.md),
so every instance is created with loggingOn and a logger that keeps
(status, message) pairs for the tests to read.
"""

from ctypes import byref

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

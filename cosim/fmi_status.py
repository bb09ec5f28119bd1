"""FMI status codes and the error a refused FMI call raises (:class:`FmuCallError`)."""

from __future__ import annotations

from typing import Sequence

STATUS_NAMES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
# fmi2Status (FMI 2.0.4, section 2.1.3).  A status above FMI2_WARNING stops
# the run; from FMI2_ERROR on the instance may not be called again.
FMI2_OK, FMI2_WARNING, FMI2_DISCARD, FMI2_ERROR, FMI2_FATAL, FMI2_PENDING = range(6)


def status_name(status: int) -> str:
    """``fmi2Error`` style name of an FMI 2 status code."""
    if 0 <= status < len(STATUS_NAMES):
        return "fmi2" + STATUS_NAMES[status]
    return f"status {status}"


class FmuCallError(RuntimeError):
    """An FMU returned a status worse than warning.

    Attributes
    ----------
    component : str
        Instance name (``plant``, ``inner``, ...).
    function : str
        The FMI function that failed (``fmi2DoStep``, ...).
    status : int
        The FMI status code (2 discard, 3 error, 4 fatal).
    time : float or None
        Simulation time of the call [s], None outside stepping.
    messages : list of str
        The FMU's last logged messages, oldest first.
    """

    def __init__(self, component: str, function: str, status: int, time: float | None,
                 messages: Sequence[str]):
        self.component, self.function, self.status = component, function, status
        self.time, self.messages = time, list(messages)
        when = f" at t = {time:.6g} s" if time is not None else ""
        text = f"FMU '{component}': {function}{when} returned {status_name(status)}"
        if self.messages:
            text += ": " + " | ".join(self.messages)
        super().__init__(text)


# The calls that read an FMU's outputs after its step (cosim.execution.step_counts).
OUTPUT_READS = ("fmi2GetReal", "fmi3GetFloat64")

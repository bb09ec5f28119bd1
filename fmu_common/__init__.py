"""What every FMU of this project shares: variable registration with units
(``variables``), the FMI 2.0 state machine (one table, checked in one place:
``states``), checks of every value crossing the interface, complete
FMU-state save/restore (``fmu_state``) and the binary's stepping protocol
(``stepping``), assembled in ``base.FmuBase``.

Each FMU class (``plant/hsv_plant_fmu.py``, ``controllers/*_fmu.py``) is a thin
adapter over the pure model functions: it declares its variables with
:meth:`FmuBase.add_real` / :meth:`FmuBase.add_boolean` and implements
:meth:`FmuBase.initialize` and :meth:`FmuBase.step`.
"""

from fmu_common.base import (ALLOWED_STATES, BEFORE_INITIALIZATION_END, PHASE_ERROR,
                             PHASE_FATAL, PHASE_INITIALIZATION, PHASE_INSTANTIATED,
                             PHASE_SET_UP, PHASE_STEPPING, PHASE_TERMINATED, SETTABLE_STATES,
                             FmuBase, FmuError, VariableInfo)

__all__ = ["ALLOWED_STATES", "BEFORE_INITIALIZATION_END", "FmuBase", "FmuError",
           "PHASE_ERROR", "PHASE_FATAL", "PHASE_INITIALIZATION", "PHASE_INSTANTIATED",
           "PHASE_SET_UP", "PHASE_STEPPING", "PHASE_TERMINATED", "SETTABLE_STATES",
           "VariableInfo"]

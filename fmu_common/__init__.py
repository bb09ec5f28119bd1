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

# The names of fmu_common.base, imported when first asked for (PEP 562): a host
# that needs only the bundle check (``from fmu_common import bundle``, the
# build) loads no stepping code, so an FMU loaded next brings its compiled
# step kernel (native/bootstrap.py: CLASS_FREE).
__all__ = ["ALLOWED_STATES", "BEFORE_INITIALIZATION_END", "FmuBase", "FmuError",
           "PHASE_ERROR", "PHASE_FATAL", "PHASE_INITIALIZATION", "PHASE_INSTANTIATED",
           "PHASE_SET_UP", "PHASE_STEPPING", "PHASE_TERMINATED", "SETTABLE_STATES",
           "VariableInfo"]


def __getattr__(name):
    if name in __all__:
        from fmu_common import base

        return getattr(base, name)
    raise AttributeError(f"module 'fmu_common' has no attribute {name!r}")

"""The closed loop, described once, in data.

Run by the master (:mod:`cosim.master`, through :mod:`study.runner`), and
read by the documentation and the SSP export: components (FMUs, each with
its default communication step) and connections (output -> input, the
engine's :class:`cosim.connection.Connection`).  Step sizes here are
defaults; a scenario may override them (each must be an integer multiple of
the base step).
"""

from __future__ import annotations

from dataclasses import dataclass

from cosim.connection import Connection

__all__ = ["COMPONENTS", "CONNECTIONS", "SIGNAL_FLOW_ORDER", "Component", "Connection", "component"]


@dataclass(frozen=True)
class Component:
    """One FMU instance of the system."""

    name: str          # instance name
    model: str         # FMU model name: fmus/<model>.fmu
    step_size: float   # default communication step [s]
    description: str
    # True when the FMU's outputs right after initialization are functions of
    # its parameters and state only, whatever its inputs (the plant: its
    # outputs are its initial state).  The master initializes such an FMU
    # first to break the loop, so the controllers initialize from valid
    # measurements.  A controller computes its initial outputs from its
    # inputs (FmuBase.initialize), which the modelDescription's output
    # dependencies (direct feedthrough while stepping) do not say.
    initial_outputs_from_state: bool = False


COMPONENTS: tuple[Component, ...] = (
    # Default steps measured (docs/cosimulation.md, `python build.py convergence`):
    # the outer loop's step dominates the error; the command generator is
    # exact at any step and runs at the outer loop's rate.
    Component("command", "CommandGenerator", 0.02,
              "altitude command (square wave through the third-order filter) and velocity command"),
    Component("outer", "OuterLoop", 0.02,
              "slow dynamics: dynamic inversion with PI, eqs. (6)-(8)"),
    Component("inner", "InnerLoop", 0.01,
              "fast dynamics: T-S fuzzy model with sliding mode control, eqs. (9)-(20)"),
    Component("plant", "HypersonicVehicle", 0.01,
              "generic hypersonic vehicle, eqs. (1)-(5) and (21)",
              initial_outputs_from_state=True),
)

# Gauss-Seidel order along the signal flow.
SIGNAL_FLOW_ORDER: tuple[str, ...] = ("command", "outer", "inner", "plant")

_MEASURED = ("V", "h", "gamma", "alpha", "q")

CONNECTIONS: tuple[Connection, ...] = (
    *(Connection("command", v, "outer", v)
      for v in ("h_d", "h_d_dot", "h_d_ddot", "h_d_dddot", "V_d", "V_d_dot")),
    *(Connection("plant", v, "outer", v) for v in _MEASURED),
    *(Connection("outer", v, "inner", v)
      for v in ("gamma_d", "gamma_d_dot", "gamma_d_ddot", "gamma_d_time")),
    *(Connection("plant", v, "inner", v) for v in _MEASURED),
    Connection("inner", "delta_e", "plant", "delta_e"),
    Connection("outer", "beta_c", "plant", "beta_c"),
)


def component(name: str) -> Component:
    """The component called ``name``; KeyError names the known ones."""
    for c in COMPONENTS:
        if c.name == name:
            return c
    raise KeyError(f"no component {name!r}; known: {', '.join(c.name for c in COMPONENTS)}")

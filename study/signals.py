"""The signals of the closed loop that the study records, compares and plots.

One definition of each list of ``component.variable`` columns, named by what
it is for; :mod:`study.system` is the loop itself.  The units are the FMUs'
(``tests/test_system.py`` checks them against the built modelDescriptions).
"""

from __future__ import annotations

PLANT_STATE = ("plant.h", "plant.V", "plant.gamma", "plant.alpha", "plant.q")
"""The vehicle's state of eqs. (1)-(5) (the engine's of eq. (21) aside): what two
runs of the loop are compared on (the host checks of ``interop``, the step
convergence)."""

UNITS = {"plant.h": "ft", "plant.V": "ft/s", "plant.gamma": "rad", "plant.alpha": "rad",
         "plant.q": "rad/s", "command.h_d": "ft", "command.V_d": "ft/s"}
"""The unit of each signal of :data:`PLANT_STATE` and :data:`TRAJECTORY_SIGNALS`."""

FIGURE_SIGNALS = (
    "plant.h", "command.h_d", "plant.gamma", "outer.gamma_d",
    "inner.delta_e", "plant.delta_e_applied",
    "plant.V", "command.V_d", "plant.beta", "outer.beta_c",
    "plant.theta", "plant.q", "plant.alpha",
)
"""What the figures and the summary metrics of a run need: always recorded,
in this order (the columns of ``result.csv``)."""

OPTIONAL_SIGNALS = ("command.h_c", "command.V_c", "plant.elevator_limited",
                    "plant.throttle_limited", "inner.elevator_limited", "inner.gamma_c",
                    "inner.s", "outer.throttle_limited", "outer.gamma_d_limited")
"""Recorded after :data:`FIGURE_SIGNALS` when the built FMU has them."""

DIRECT_SIGNALS = PLANT_STATE + ("command.h_d", "command.V_d", "outer.gamma_d", "outer.beta_c",
                                "inner.delta_e")
"""What the direct loop (the models called without FMUs) records, in this order:
the plant's state, the filtered commands and the controllers' outputs."""

TRAJECTORY_SIGNALS = {
    "h_error": ("plant.h", "command.h_d"),       # ft
    "V_error": ("plant.V", "command.V_d"),       # ft/s
    "alpha": ("plant.alpha", None),              # rad
}
"""The downsampled trajectory every campaign run returns for the envelope
figures: name -> (signal, reference subtracted from it, or None)."""

TRAJECTORY_UNITS = {name: UNITS[signal] for name, (signal, _) in TRAJECTORY_SIGNALS.items()}
"""The unit of each :data:`TRAJECTORY_SIGNALS` entry."""

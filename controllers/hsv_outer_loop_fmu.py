"""FMU ``OuterLoop``: the adapter (``fmu_common.adapter``) of :mod:`controllers.outer_loop`.

Dynamic inversion with PI control of the slow dynamics, Section 3.1,
eqs. (6)-(8).  Sampled-data (``docs/architecture.md``): doStep(t, dt)
computes the outputs from the inputs held at t, then advances the PI
integrators to t + dt; ``gamma_d_time`` = t says when the flight-path command
and its derivatives were evaluated, so the faster inner loop can extrapolate.

The module name is unique across the project's FMUs (pythonfmu loads every
FMU into one interpreter).
"""

from __future__ import annotations

from pythonfmu import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from controllers import outer_loop
from controllers.outer_loop import GAIN_INFO, VEHICLE_PARAMETERS, OuterLoopGains, OuterLoopParameters
from fmu_common.adapter import ModelFmu
from plant.fmu_interface import (MEASURED, add_measured_inputs, add_vehicle_parameters,
                                 vehicle_parameters)
from plant.model import CRUISE_H, CRUISE_V, VehicleParameters

# Start values: hold the cruise point (plant.model.CRUISE_V, CRUISE_H).
_REFERENCE = (
    ("h_d", "ft", "altitude command (filtered)", CRUISE_H),
    ("h_d_dot", "ft/s", "first derivative of h_d", 0.0),
    ("h_d_ddot", "ft/s2", "second derivative of h_d", 0.0),
    ("h_d_dddot", "ft/s3", "third derivative of h_d", 0.0),
    ("V_d", "ft/s", "velocity command", CRUISE_V),
    ("V_d_dot", "ft/s2", "derivative of the velocity command", 0.0),
)
# Inputs each output depends on directly (within one sample: the outputs of
# doStep(t, dt) and of initialization are functions of the inputs held at t).
_ALL = tuple(v[0] for v in MEASURED + _REFERENCE)
_THROTTLE = ("V", "h", "gamma", "alpha", "V_d", "V_d_dot")
_ALTITUDE = ("V", "h", "h_d", "h_d_dot")
_REAL_OUTPUTS = (
    ("beta_c", "1", "throttle setting command, eq. (7), after the throttle limits", _THROTTLE),
    ("gamma_d", "rad", "flight-path angle command, eq. (8)", _ALTITUDE),
    ("gamma_d_dot", "rad/s", "time derivative of gamma_d along the trajectory", _ALL),
    ("gamma_d_ddot", "rad/s2", "second time derivative of gamma_d along the trajectory", _ALL),
    ("gamma_d_time", "s", "time at which gamma_d and its derivatives were evaluated", ()),
    ("beta_demand", "1", "throttle setting of eq. (7) before the throttle limits", _THROTTLE),
    ("arcsin_argument", "1",
     "argument of eq. (8)'s arcsin, (h_d_dot - k1h e_h - k2h int e_h) / V", _ALTITUDE),
    ("e_V", "ft/s", "velocity error V - V_d", ("V", "V_d")),
    ("e_h", "ft", "altitude error h - h_d", ("h", "h_d")),
    ("int_e_V", "ft", "integral of V - V_d used in this evaluation", ()),
    ("int_e_h", "ft.s", "integral of h - h_d used in this evaluation", ()),
    ("V_dot_model", "ft/s2", "model V_dot (eq. (1)) at the measured state and beta_c",
     _THROTTLE),
)
_BOOLEAN_OUTPUTS = (
    ("throttle_limited", "true while eq. (7)'s throttle is outside [beta_c_min, beta_c_max] "
                         "(beta_c is the limit; the velocity integrator is held if the error "
                         "pushes further out)", _THROTTLE),
    ("thrust_high_branch", "true when eq. (7) used the thrust law's upper branch (beta > 1)",
     _THROTTLE),
    ("gamma_d_limited", "true while |arcsin argument| > 1 (a climb rate faster than V): "
                        "gamma_d = +-pi/2, derivatives 0, altitude integrator held (logged)",
     _ALTITUDE),
)
# outer_loop.Outputs' fields are these outputs, Real then Boolean, in this
# order (tests/fmus/test_outer_loop_fmu.py).


class OuterLoop(ModelFmu):
    """Dynamic inversion with PI of the velocity and altitude subsystems, eqs. (6)-(8)."""

    description = ("Slow dynamics of the hypersonic vehicle: dynamic inversion with PI, "
                   "throttle command eq. (7) and flight-path angle command eq. (8) with its "
                   "derivatives; sampled-data; units ft, s, rad, slug")
    # stepSize: the measured default of study/system.py (docs/cosimulation.md)
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=200.0, step_size=0.02)
    model = outer_loop
    state_key = "integrators"
    watched = ("gamma_d_limited",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        add_measured_inputs(self)
        for name, unit, text, start in _REFERENCE:
            self.add_real(name, "input", unit, text, start=start)
        for name, unit, text, deps in _REAL_OUTPUTS:
            self.add_real(name, "output", unit, text, start=0.0, dependencies=deps)
        for name, text, deps in _BOOLEAN_OUTPUTS:
            self.add_boolean(name, "output", text, dependencies=deps)
        gains = OuterLoopGains()
        for name, info in GAIN_INFO.items():
            self.add_real(name, "parameter", info.unit, info.description,
                          start=getattr(gains, name), minimum=info.minimum, maximum=info.maximum)
        add_vehicle_parameters(self, VEHICLE_PARAMETERS, note=" (set equal to the plant's)")
        k = self.kernel
        k.p = OuterLoopParameters(gains, VehicleParameters())
        k.x = outer_loop.Integrators(0.0, 0.0)

    def parameters(self) -> OuterLoopParameters:
        gains = OuterLoopGains(**{name: getattr(self, name) for name in GAIN_INFO})
        return OuterLoopParameters(gains, vehicle_parameters(self, VEHICLE_PARAMETERS))

    def outputs_changed(self, t: float, y: outer_loop.Outputs) -> None:
        if y.gamma_d_limited:
            self.log(f"{self.modelName} '{self.instance_name}': at t = {t:.6g} s the arcsin "
                     f"argument of eq. (8) is {y.arcsin_argument:.6g} (|.| > 1: commanded "
                     f"climb rate {y.arcsin_argument * self.V:.6g} ft/s exceeds V = "
                     f"{self.V:.6g} ft/s); gamma_d is held at {y.gamma_d:+.6g} rad with zero "
                     "derivatives and gamma_d_limited = true until it returns inside [-1, 1]",
                     status=Fmi2Status.warning)
        else:
            self.log(f"{self.modelName} '{self.instance_name}': at t = {t:.6g} s the arcsin "
                     f"argument of eq. (8) is back inside [-1, 1] ({y.arcsin_argument:.6g})")

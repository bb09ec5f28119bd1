"""FMU ``InnerLoop``: the adapter (``fmu_common.adapter``) of :mod:`controllers.inner_loop`.

T-S fuzzy sliding mode control of the fast dynamics, Section 3.2,
eqs. (9)-(20).  Sampled-data (``docs/architecture.md``): doStep(t, dt)
computes delta_e from the inputs held at t, by Taylor extrapolation of the
outer loop's command sample (``gamma_d_time``) to t; the outputs then hold
over [t, t + dt).  ``docs/inner-loop-study.md`` documents the interface,
the parameters we ship and why, and the errors.

The module name is unique across the project's FMUs (pythonfmu loads every
FMU into one interpreter).
"""

from __future__ import annotations


from pythonfmu import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from controllers import inner_loop, smc
from controllers.inner_loop import (COMMAND_NOT_CONNECTED, CONTROLLER_PARAMETER_INFO,
                                    VEHICLE_PARAMETERS, InnerLoopParameters)
from controllers.smc import SlidingModeGains
from controllers.ts_fuzzy import Membership
from fmu_common.adapter import ModelFmu
from plant.fmu_interface import (MEASURED, add_measured_inputs, add_vehicle_parameters,
                                 vehicle_parameters)

_COMMAND = (
    ("gamma_d", "rad", "flight-path angle command (outer loop, eq. (8))"),
    ("gamma_d_dot", "rad/s", "first time derivative of gamma_d"),
    ("gamma_d_ddot", "rad/s2", "second time derivative of gamma_d"),
    ("gamma_d_time", "s", "time at which the outer loop evaluated gamma_d and its derivatives; "
                          f"the start value {COMMAND_NOT_CONNECTED:g} means not connected: the "
                          "command inputs are then used as held (no extrapolation, no staleness "
                          "check)"),
)
_COMMAND_START = {"gamma_d_time": COMMAND_NOT_CONNECTED}
_REAL_OUTPUTS = (
    ("delta_e", "rad", "elevator deflection command u = u_eq + u_s, eq. (19), within the limits"),
    ("s", "rad/s2", "sliding variable s = c1 e1 + c2 e2 + c3 e3, eq. (17)"),
    ("e1", "rad", "tracking error gamma - gamma_d, eq. (10)"),
    ("e2", "rad/s", "tracking error gamma_dot - gamma_d_dot (nominal model), eq. (10)"),
    ("e3", "rad/s2", "tracking error gamma_ddot - gamma_d_ddot (nominal model), eq. (10)"),
    ("u_eq", "rad", "equivalent control of eq. (20)"),
    ("u_s", "rad", "switching (robust) control of eq. (20)"),
    ("eta2", "rad/s3", "eta2 of eq. (20) as used (0 when the gain condition fails, "
                       "gain_condition_policy = 0)"),
    ("kappa", "1", "k ||[CB]^-1|| ||C||: the gain condition of eq. (20) needs kappa < 1"),
    ("model_error", "rad/s3",
     "T-S model (14) minus the nonlinear regular form (12): a_TS(e) - a(e)"),
    ("drift", "rad/s3", "a(e) of the nonlinear regular form (12)"),
    ("b", "1/s3", "b of eq. (12): d e3_dot / d delta_e"),
    ("gamma_d_dddot_used", "rad/s3",
     "gamma_d''' used in the extrapolation and in a(e) (0 unless estimated)"),
    ("gamma_c", "rad", "flight-path command at t (extrapolated from gamma_d_time)"),
    ("gamma_c_dot", "rad/s", "derivative of the command at t"),
    ("gamma_c_ddot", "rad/s2", "second derivative of the command at t"),
)
_BOOLEAN_OUTPUTS = (
    ("elevator_limited", "true while u_eq + u_s is outside [delta_e_min, delta_e_max] "
                         "(delta_e is the limit)"),
    ("gain_condition_failed", "true while rho_2 <= k <= 1/(||[CB]^-1|| ||C||) fails "
                              "(logged when it starts and ends to fail)"),
)
# inner_loop.Outputs' fields are these outputs, Real then Boolean, in this
# order (tests/fmus/test_inner_loop_fmu.py).
_MEMBERSHIP_FIELDS = ("grid", "v_bar", "zeta_bar", "v")


def _membership_name(field: str, j: int) -> str:
    return f"e{j}_grid" if field == "grid" else f"{field}{j}"


class InnerLoop(ModelFmu):
    """T-S fuzzy model (27 rules) of the fast dynamics with sliding mode control,
    eqs. (9)-(20)."""

    description = ("Fast dynamics of the hypersonic vehicle: regular form (9)-(12), 27-rule "
                   "T-S fuzzy model (13)-(14), sliding mode control (17)-(20) of the elevator; "
                   "sampled-data; units ft, s, rad, slug")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=200.0, step_size=0.01)
    model = inner_loop
    state_key = "estimator"
    state_none = (0,)          # no sample taken yet
    watched = ("gain_condition_failed",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        defaults = InnerLoopParameters()
        add_measured_inputs(self)
        for name, unit, text in _COMMAND:
            self.add_real(name, "input", unit, text, start=_COMMAND_START.get(name, 0.0))
        # Sampled-data: the outputs change only in doStep (and at the end of
        # initialization), so none depends directly on an input within a
        # step; initialization computes them from every input then held.
        inputs = tuple(m[0] for m in MEASURED) + tuple(c[0] for c in _COMMAND)
        for name, unit, text in _REAL_OUTPUTS:
            self.add_real(name, "output", unit, text, start=0.0, dependencies=(),
                          initial_dependencies=inputs)
        for name, text in _BOOLEAN_OUTPUTS:
            self.add_boolean(name, "output", text, dependencies=(), initial_dependencies=inputs)

        gains = defaults.gains
        for name in ("c1", "c2", "c3", "eta1", "k", "rho_0", "rho_1", "rho_2", "phi"):
            self._add_parameter(name, getattr(gains, name))
        self.add_boolean("boundary_layer", "parameter",
                         "true: sat(s/phi) against chattering; false: s/||s|| as printed in (20)",
                         start=gains.boundary_layer)
        self.add_integer("gain_condition_policy", "parameter",
                         "when rho_2 <= k <= 1/(||[CB]^-1|| ||C||) fails: 0 eta2 = 0 (while "
                         "kappa >= 1), 1 eta2 exactly as printed, 2 refuse (error)",
                         start=gains.policy, minimum=min(smc.POLICY_NAMES),
                         maximum=max(smc.POLICY_NAMES))
        for j, m in enumerate(defaults.memberships, start=1):
            for f in _MEMBERSHIP_FIELDS:
                self._add_parameter(_membership_name(f, j), getattr(m, f))
        self._add_parameter("max_command_age", defaults.max_command_age)
        self.add_boolean("extrapolate_command", "parameter",
                         "true: Taylor-extrapolate gamma_d.. from gamma_d_time to t; "
                         "false: use them as held (gamma_d_time ignored)",
                         start=defaults.extrapolate_command)
        self.add_boolean("estimate_gamma_d_dddot", "parameter",
                         "true: estimate gamma_d''' by differencing successive gamma_d_ddot "
                         "samples; false: neglect it", start=defaults.estimate_gamma_d_dddot)
        add_vehicle_parameters(self, VEHICLE_PARAMETERS, flags=(), note=" (nominal model)")
        k = self.kernel
        k.p, k.x = defaults, inner_loop.EstimatorState(None, 0.0, 0.0)

    def _add_parameter(self, name: str, start: float) -> None:
        info = CONTROLLER_PARAMETER_INFO[name]
        self.add_real(name, "parameter", info.unit, info.description, start=start,
                      minimum=info.minimum, maximum=info.maximum)

    # ------------------------------------------------------------------ parameters
    def parameters(self) -> InnerLoopParameters:
        """InnerLoopParameters from the parameter variables (ValueError names a bad one)."""
        gains = SlidingModeGains(
            **{name: getattr(self, name) for name in
               ("c1", "c2", "c3", "eta1", "k", "rho_0", "rho_1", "rho_2", "phi")},
            boundary_layer=bool(self.boundary_layer), policy=int(self.gain_condition_policy))
        memberships = tuple(
            Membership(**{f: getattr(self, _membership_name(f, j)) for f in _MEMBERSHIP_FIELDS})
            for j in (1, 2, 3))
        return InnerLoopParameters(gains=gains, memberships=memberships,
                                   vehicle=vehicle_parameters(self, VEHICLE_PARAMETERS, flags=()),
                                   extrapolate_command=bool(self.extrapolate_command),
                                   max_command_age=self.max_command_age,
                                   estimate_gamma_d_dddot=bool(self.estimate_gamma_d_dddot))

    def outputs_changed(self, t: float, y: inner_loop.InnerLoopOutputs) -> None:
        g = self.kernel.p.gains
        if y.gain_condition_failed:
            action = {smc.POLICY_ZERO: "eta2 = 0 while kappa >= 1",
                      smc.POLICY_PRINTED: "eta2 as printed"}[g.policy]
            self.log(f"{self.instance_name}: at t = {t:.6g} s the gain condition "
                     f"rho_2 <= k <= 1/(||[CB]^-1|| ||C||) fails: rho_2 = {g.rho_2:g}, "
                     f"k = {g.k:g}, 1/(||[CB]^-1|| ||C||) = {g.k / y.kappa:.6g} "
                     f"(kappa = {y.kappa:.6g}); the controller continues with {action}",
                     status=Fmi2Status.warning)
        else:
            self.log(f"{self.instance_name}: at t = {t:.6g} s the gain condition holds "
                     f"again (kappa = {y.kappa:.6g})")

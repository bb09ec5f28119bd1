"""FMU ``HypersonicVehicle``: the adapter (``fmu_common.adapter``) of :mod:`plant.model`.

The module name is unique across the project's FMUs because pythonfmu loads
every FMU into one interpreter, where equal module names collide.

Its model shape is :mod:`plant.integration` (``Inputs``, ``Outputs``,
``sample``, ``update``).  What the adapter adds to the model, and nothing more: variables with units,
the actuator limits applied to the inputs (flagged by ``elevator_limited``,
``throttle_limited``), the trim at initialization, the FMU state, and for
FMI 2.0 Model Exchange (:mod:`fmu_common.model_exchange`) the states, their
derivatives (:func:`plant.model.rates`) and the exact Jacobian
(:func:`plant.model.linearization`, :func:`plant.model.forces_linearization`).
``docs/plant.md`` documents the interface, the limits and the errors.
"""

from __future__ import annotations


from pythonfmu import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from fmu_common import PHASE_INSTANTIATED, PHASE_SET_UP
from fmu_common.adapter import ModelFmu
from fmu_common.model_exchange import ModelExchangeFmu
from plant import integration, model
from plant.fmu_interface import TUNABLE_IN_FLIGHT, add_vehicle_parameters, vehicle_parameters
from plant.model import VehicleParameters

# Default internal step [s]: chosen by measurement, the convergence table in
# docs/plant.md (benchmarks/plant_step_convergence.py prints it).
DEFAULT_MAX_STEP = 0.01

# Largest number of internal RK4 substeps of one doStep: a longer
# communication step is refused at once (max_step * MAX_SUBSTEPS, 1000 s at
# the default max_step, about 3 s of wall time) instead of keeping the host
# waiting for hours (1e6 s took 50 min); docs/plant.md.
MAX_SUBSTEPS = 100_000

# Outputs that are functions of the state alone, held after each step (with
# theta: plant.integration.Outputs).
_STATE_OUTPUTS = (
    ("V", "ft/s", "airspeed"),
    ("h", "ft", "altitude"),
    ("gamma", "rad", "flight-path angle"),
    ("alpha", "rad", "angle of attack"),
    ("q", "rad/s", "pitch rate"),
    ("beta", "1", "throttle setting (engine state of eq. (21))"),
    ("beta_dot", "1/s", "throttle setting rate (engine state of eq. (21))"),
)
assert tuple(name for name, _, _ in _STATE_OUTPUTS) == model.STATE_NAMES

# Outputs computed when the host reads them (from the state, the inputs held
# now and the parameters): (name, unit, description, inputs it depends on).
# Those that depend on an input follow an fmi2SetReal without a step.
_COMPUTED_OUTPUTS = (
    ("qbar", "lbf/ft2", "dynamic pressure rho V^2 / 2", ()),
    ("lift", "lbf", "lift force L", ()),
    ("drag", "lbf", "drag force D", ()),
    ("thrust", "lbf", "thrust T", ()),
    ("pitching_moment", "lbf.ft", "pitching moment M_yy at the applied elevator", ("delta_e",)),
    ("delta_e_applied", "rad", "elevator deflection applied after the deflection limits",
     ("delta_e",)),
    ("beta_c_applied", "1", "throttle command applied after the throttle limits", ("beta_c",)),
)
_FLAG_OUTPUTS = (
    ("elevator_limited", "true while the elevator command is outside [delta_e_min, delta_e_max] "
                         "(the applied deflection is the limit)", ("delta_e",)),
    ("throttle_limited", "true while the throttle command is outside [beta_c_min, beta_c_max] "
                         "(the applied command is the limit)", ("beta_c",)),
)
# Index of each computed output in HypersonicVehicle._computed(); from
# _FIRST_APPLIED on, those of _applied() (no forces needed): the model's
# feedthrough outputs, which the binary also holds after each plain step
# until an input is set (fmu_common.adapter).
_COMPUTED_INDEX = {name: i for i, name in enumerate(
    [o[0] for o in _COMPUTED_OUTPUTS] + [f[0] for f in _FLAG_OUTPUTS])}
_FIRST_APPLIED = _COMPUTED_INDEX["delta_e_applied"]
assert tuple(n for n, i in sorted(_COMPUTED_INDEX.items(), key=lambda kv: kv[1]))[
    _FIRST_APPLIED:] == integration.Feedthrough._fields
# The unit of each state's derivative (Model Exchange: der(V) ...).
_RATE_UNITS = ("ft/s2", "ft/s", "rad/s", "rad/s", "rad/s2", "1/s", "1/s2")
# Model Exchange: the Jacobian's unknowns (the derivatives, then the Real
# outputs in registration order) and knowns (the states, then the inputs).
_DERIVATIVES = tuple(f"der({name})" for name in model.STATE_NAMES)
_REAL_OUTPUTS = model.STATE_NAMES + ("theta",) + tuple(o[0] for o in _COMPUTED_OUTPUTS)
_KNOWNS = model.STATE_NAMES + model.INPUT_NAMES
# The first five computed outputs are plant.model.Forces, by field name.
assert tuple(o[0] for o in _COMPUTED_OUTPUTS[:5]) == model.Forces._fields == model.FORCE_NAMES


class HypersonicVehicle(ModelExchangeFmu, ModelFmu):
    """Longitudinal dynamics of NASA Langley's generic hypersonic vehicle,
    eqs. (1)-(5), with the engine's second-order throttle dynamics, eq. (21)."""

    description = ("Longitudinal dynamics of the generic hypersonic vehicle (eqs. (1)-(5)) "
                   "with second-order engine dynamics (eq. (21)); units ft, s, rad, slug")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=200.0, step_size=0.01)
    state_names = model.STATE_NAMES
    model = integration

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        defaults = VehicleParameters()
        # Start values of the inputs: the trim at the default cruise point, so
        # the FMU alone with its defaults (a tool's first run) holds level flight.
        trim = model.cruise_trim(defaults)
        self.add_real("delta_e", "input", "rad", "elevator deflection command "
                      "(start value: the trim elevator at the default V0, h0)",
                      start=trim.delta_e)
        self.add_real("beta_c", "input", "1", "throttle setting command (input of eq. (21); "
                      "start value: the trim throttle at the default V0, h0)", start=trim.beta)
        for name, unit, text in _STATE_OUTPUTS:
            self.add_real(name, "output", unit, text, start=0.0, dependencies=())
        self.add_real("theta", "output", "rad", "pitch angle, theta = alpha + gamma", start=0.0,
                      dependencies=())
        for name, unit, text, deps in _COMPUTED_OUTPUTS:
            self.add_real(name, "output", unit, text, start=0.0, dependencies=deps,
                          getter=self._computed_getter(name))
        for name, text, deps in _FLAG_OUTPUTS:
            self.add_boolean(name, "output", text, dependencies=deps,
                             getter=self._computed_getter(name))
        add_vehicle_parameters(self, tunable=TUNABLE_IN_FLIGHT)
        self.add_real("V0", "parameter", "ft/s", "initial airspeed", start=model.CRUISE_V,
                      minimum=model.V_MIN, maximum=3.0e4)
        self.add_real("h0", "parameter", "ft", "initial altitude", start=model.CRUISE_H,
                      minimum=1.0, maximum=3.0e5)
        self.add_real("gamma0", "parameter", "rad", "initial flight-path angle", start=0.0,
                      minimum=-model.GAMMA_MAX, maximum=model.GAMMA_MAX)
        self.add_real("alpha0", "parameter", "rad",
                      "initial angle of attack (ignored when trim_at_start)",
                      start=trim.alpha, minimum=-model.ALPHA_MAX, maximum=model.ALPHA_MAX)
        self.add_real("q0", "parameter", "rad/s", "initial pitch rate", start=0.0,
                      minimum=-10.0, maximum=10.0)
        self.add_real("beta0", "parameter", "1",
                      "initial throttle setting (ignored when trim_at_start)",
                      start=trim.beta, minimum=0.0, maximum=10.0)
        self.add_boolean("trim_at_start", "parameter",
                         "compute alpha0, beta0 and the trim elevator from V0, h0 "
                         "(gamma = 0, q = 0) at initialization", start=True)
        self.add_real("max_step", "parameter", "s",
                      "largest internal RK4 step; each communication step is cut into "
                      "equal substeps no longer than this", start=DEFAULT_MAX_STEP,
                      minimum=1e-6, maximum=1.0)
        for name, unit, text, value in (
                ("alpha_trim", "rad", "trim angle of attack at V0, h0 (at initialization)",
                 trim.alpha),
                ("beta_trim", "1", "trim throttle setting at V0, h0 (at initialization)",
                 trim.beta),
                ("delta_e_trim", "rad", "trim elevator deflection at V0, h0 (at initialization)",
                 trim.delta_e)):
            self.add_real(name, "calculatedParameter", unit, text, start=value)
        # Model Exchange: the derivative of each state, registered last (the
        # co-simulation value references stay as they were).
        for i, (name, _, text) in enumerate(_STATE_OUTPUTS):
            deps = model.RATE_DEPENDENCIES[i]
            self.add_real(f"der({name})", "local", _RATE_UNITS[i],
                          f"time derivative of the {text} (Model Exchange; eqs. (1)-(5), (21))",
                          start=0.0, derivative=name, dependencies=deps,
                          initial_dependencies=tuple(d for d in deps if d in model.INPUT_NAMES),
                          getter=self._derivative_getter(i))
        self.kernel.x = trim.state
        self.kernel.p = integration.StepSettings(defaults, DEFAULT_MAX_STEP)
        self._computed_key = self._applied_key = None
        self._computed_values = self._applied_values = ()

    # ------------------------------------------------------------------ the kernel's numbers
    @property
    def state(self) -> tuple[float, ...]:
        return self.kernel.x

    @property
    def params(self) -> VehicleParameters:
        return self.kernel.p.vehicle

    # ------------------------------------------------------------------ FMI hooks
    def parameters(self) -> integration.StepSettings:
        # raises ValueError naming the parameter
        return integration.StepSettings(vehicle_parameters(self), float(self.max_step))

    def initial_state(self, p: integration.StepSettings) -> tuple[float, ...]:
        if self.trim_at_start and (self.gamma0 != 0.0 or self.q0 != 0.0):
            self.fail(f"trim_at_start trims level flight, but gamma0 = {self.gamma0!r} rad "
                      f"and q0 = {self.q0!r} rad/s; set them to 0 or trim_at_start = false")
        try:
            trim = model.trim(self.V0, self.h0, p.vehicle)
        except ValueError as exc:
            if self.trim_at_start:
                self.fail(f"trim_at_start: no trim at V0 = {self.V0!r} ft/s, "
                          f"h0 = {self.h0!r} ft: {exc}")
            trim = None
            self.log(f"{self.modelName} '{self.instance_name}': no trim at V0 = {self.V0!r} ft/s, "
                     f"h0 = {self.h0!r} ft ({exc}); alpha_trim, beta_trim, delta_e_trim "
                     "are set to 0", status=Fmi2Status.warning)
        if trim is not None:
            self.alpha_trim, self.beta_trim, self.delta_e_trim = trim.alpha, trim.beta, trim.delta_e
        else:
            self.alpha_trim = self.beta_trim = self.delta_e_trim = 0.0
        if self.trim_at_start:
            alpha0, beta0 = trim.alpha, trim.beta
        else:
            alpha0, beta0 = self.alpha0, self.beta0
        x = (float(self.V0), float(self.h0), float(self.gamma0), float(alpha0), float(self.q0),
             float(beta0), 0.0)
        violation = model.validity_violation(x)
        if violation:
            self.fail(f"initial state: {violation}")
        self._computed_key = self._applied_key = None
        return x

    def step_refusal(self, t: float, dt: float, exc: ValueError) -> str:
        return f"in the step of {dt:.6g} s, the state leaves the model's validity: {exc}"

    def max_communication_step(self) -> float:
        return self.max_step * MAX_SUBSTEPS

    def max_communication_step_reason(self) -> str:
        return f"{MAX_SUBSTEPS} internal substeps of max_step = {self.max_step!r} s"

    def apply_tuned_parameters(self) -> None:
        # m, Iyy, ce, rho0 changed between steps: the next step uses them.
        self.kernel.p = self.parameters()
        self._computed_key = self._applied_key = None

    # ------------------------------------------------------------------ computed outputs
    def _computed(self) -> tuple:
        """Forces, applied inputs and limit flags at the state and the inputs held now.

        Cached on (state, inputs): one evaluation serves every output read at
        one communication point.
        """
        key = (self.state, self.delta_e, self.beta_c)
        if key != self._computed_key:
            applied = self._applied()
            f = model.forces(self.state, applied[0], self.params)
            # the first five computed outputs are the Forces fields (asserted above)
            self._computed_values = tuple(f) + applied
            self._computed_key = key
        return self._computed_values

    def _applied(self) -> tuple:
        """Applied elevator and throttle command and the limit flags at the inputs
        held now (the last four of :meth:`_computed`): a read of those alone
        (a recorder's) computes no forces.  Cached on the inputs."""
        key = (self.delta_e, self.beta_c)
        if key != self._applied_key:
            k = self.kernel
            self._applied_values = tuple(integration.feedthrough(self.time, k.x, k.u, k.p))
            self._applied_key = key
        return self._applied_values

    def _computed_getter(self, name: str):
        index = _COMPUTED_INDEX[name]

        def getter():
            # Instantiated: no state yet, the start value.  In Initialization
            # Mode FmuBase has just run initialize() provisionally (on read),
            # so the state and parameters are those set so far.
            if self.phase in (PHASE_INSTANTIATED, PHASE_SET_UP):
                return getattr(self, name)
            if index >= _FIRST_APPLIED:
                return self._applied()[index - _FIRST_APPLIED]
            return self._computed()[index]
        return getter

    # ------------------------------------------------------------------ Model Exchange
    def continuous_states(self) -> tuple[float, ...]:
        return self.state

    def set_continuous_states(self, x: tuple[float, ...]) -> None:
        k = self.kernel
        k.x = x
        k.y = integration.sample(self.time, x, k.u, k.p)

    def _valid_state(self) -> None:
        violation = model.validity_violation(self.state)
        if violation:
            raise ValueError(f"the state leaves the model's validity: {violation}")

    def state_derivatives(self) -> tuple[float, ...]:
        """eqs. (1)-(5), (21) at the state and the applied inputs (:func:`plant.model.rates`)."""
        self._valid_state()
        delta_e, beta_c = self._applied()[:2]
        return model.rates(*self.state, delta_e, beta_c, self.params)

    def nominal_states(self) -> tuple[float, ...]:
        return model.STATE_NOMINALS

    def jacobian(self):
        """d(derivatives, Real outputs) / d(states, inputs) at the state and the inputs
        held now: :func:`plant.model.linearization` and
        :func:`plant.model.forces_linearization`; an input beyond its actuator
        limit (``elevator_limited``, ``throttle_limited``) has derivative 0."""
        self._valid_state()
        delta_e, _, elevator_limited, throttle_limited = self._applied()
        se = 0.0 if elevator_limited else 1.0
        sb = 0.0 if throttle_limited else 1.0
        a, b = model.linearization(self.state, delta_e, self.params)
        rows = [a[i] + (b[i][0] * se, b[i][1] * sb) for i in range(len(a))]
        n = len(_KNOWNS)
        for i in range(len(model.STATE_NAMES)):
            rows.append(tuple(1.0 if j == i else 0.0 for j in range(n)))
        rows.append(tuple(1.0 if j in (model.GAMMA, model.ALPHA) else 0.0 for j in range(n)))
        for row in model.forces_linearization(self.state, delta_e, self.params):
            rows.append(row[:7] + (row[7] * se, 0.0))
        rows.append((0.0,) * 7 + (se, 0.0))
        rows.append((0.0,) * 7 + (0.0, sb))
        return _DERIVATIVES + _REAL_OUTPUTS, _KNOWNS, tuple(rows)

    def _derivative_getter(self, index: int):
        name = _DERIVATIVES[index]

        def getter():
            if self.phase in (PHASE_INSTANTIATED, PHASE_SET_UP):
                return getattr(self, name)
            return self.state_derivatives()[index]
        return getter

    # ------------------------------------------------------------------ FMU state
    def restore_internal_state(self, state: dict) -> None:
        super().restore_internal_state(state)
        self._computed_key = self._applied_key = None

"""FMU ``CommandGenerator``: the adapter (``fmu_common.adapter``) of :mod:`controllers.command`.

Altitude command (square wave or step) through the paper's third-order filter
1/((s + 1)^2 (3 s + 1)) and the velocity command (Section 4).  Sampled-data
convention of ``docs/architecture.md``: after doStep(t, dt) the outputs are
the command at t (so the outer loop pairs them with the plant's measurements
at t), and the filter states have advanced, exactly, to t + dt.

The module name is unique across the project's FMUs (pythonfmu loads every
FMU into one interpreter).
"""

from __future__ import annotations

from dataclasses import fields

from pythonfmu import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from controllers import command
from controllers.command import PARAMETER_INFO, CommandParameters
from fmu_common.adapter import ModelFmu

# The outputs: command.Outputs' fields, in this order (tests/fmus/test_command_fmu.py).
_OUTPUTS = (
    ("h_c", "ft", "raw altitude command (square wave or step), before the filter"),
    ("h_d", "ft", "filtered altitude command, h_d/h_c = 1/((s+1)^2 (3s+1))"),
    ("h_d_dot", "ft/s", "first derivative of h_d (filter state)"),
    ("h_d_ddot", "ft/s2", "second derivative of h_d (filter state)"),
    ("h_d_dddot", "ft/s3", "third derivative of h_d, (h_c - h_d - 5 h_d' - 7 h_d'')/3"),
    ("V_c", "ft/s", "raw velocity command (V_base, plus V_step from V_step_time on)"),
    ("V_d", "ft/s", "velocity command, V_c through 1/(tau_V s + 1)^2 (V_c itself if tau_V = 0)"),
    ("V_d_dot", "ft/s2", "derivative of V_d (filter state; 0 if tau_V = 0)"),
    # After doStep(t, dt) the outputs hold for t (sampled-data convention).
    ("command_time", "s", "time at which the outputs hold (t after doStep(t, dt))"),
)


class CommandGenerator(ModelFmu):
    """Pilot commands of Section 4: filtered altitude square wave or step, velocity."""

    description = ("Altitude command (square wave or step) through the third-order filter "
                   "1/((s+1)^2 (3s+1)), discretized exactly, and the velocity command; "
                   "units ft, s")
    # stepSize: the measured default of study/system.py (docs/cosimulation.md)
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=200.0, step_size=0.02)
    model = command
    state_key = "filters"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        defaults = CommandParameters()
        for name, unit, text in _OUTPUTS:
            self.add_real(name, "output", unit, text, start=0.0, dependencies=())
        for f in fields(CommandParameters):
            if f.name in PARAMETER_INFO:
                info = PARAMETER_INFO[f.name]
                self.add_real(f.name, "parameter", info.unit, info.description,
                              start=getattr(defaults, f.name),
                              minimum=info.minimum, maximum=info.maximum)
        self.add_integer("h_shape", "parameter",
                         "altitude command shape: 0 square wave, 1 single step at h_step_time",
                         start=defaults.h_shape, minimum=min(command.SHAPES),
                         maximum=max(command.SHAPES))
        self.add_boolean("h_start_high", "parameter",
                         "the square wave's first half period is the high level "
                         "h_base + h_amplitude (false: h_base)", start=defaults.h_start_high)
        self.add_boolean("filter_starts_at_command", "parameter",
                         "true: the altitude filter starts at rest at h_c(start time); "
                         "false: at rest at h_d0", start=defaults.filter_starts_at_command)
        k = self.kernel
        k.p, k.x = defaults, command.initial_state(0.0, defaults)
        k.y = command.sample(0.0, k.x, k.u, defaults)

    def parameters(self) -> CommandParameters:
        values = {f.name: getattr(self, f.name) for f in fields(CommandParameters)}
        return CommandParameters(**values)  # raises ValueError naming the parameter

    def initial_state(self, p: CommandParameters) -> command.CommandState:
        if p.tau_V == 0.0 and p.V_step != 0.0:
            self.log(f"{self.modelName} '{self.instance_name}': tau_V = 0: the velocity step of "
                     f"{p.V_step:g} ft/s at t = {p.V_step_time:g} s reaches V_d "
                     "unfiltered and V_d_dot stays 0 (its impulse is not representable)",
                     status=Fmi2Status.warning)
        return super().initial_state(p)

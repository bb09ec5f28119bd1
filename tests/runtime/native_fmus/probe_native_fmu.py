"""A small FMU for the binary's tests: every variable type, a declining step,
an unexpected exception, a refusal of the project's own (FmuError) and a log
line with a '%', each switched by a parameter."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real, String

from fmu_common.base import FmuError


class ProbeNative(Fmi2Slave):
    description = "test FMU for fmi2_python.c: all types, Discard, Error, Fatal"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x = 0.0          # integrated input
        self.u = 1.0
        self.n = 0            # steps taken
        self.flag = False
        self.label = "start"
        self.mode = 0         # 0 normal, 1 decline, 2 FmuError, 3 KeyError, 4 log a '%' line,
                              # 5 KeyboardInterrupt (Ctrl-C while the FMU's Python runs)
        self.register_variable(Real("x", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Integer("n", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(Boolean("flag", causality=Fmi2Causality.input,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(String("label", causality=Fmi2Causality.input,
                                      variability=Fmi2Variability.discrete))
        self.register_variable(Integer("mode", causality=Fmi2Causality.input,
                                       variability=Fmi2Variability.discrete))

    def do_step(self, current_time, step_size):
        if self.mode == 1:
            return False
        if self.mode == 2:
            raise FmuError(f"ProbeNative '{self.instance_name}': at t = {current_time} s mode 2 refuses")
        if self.mode == 3:
            raise KeyError("an unexpected bug")
        if self.mode == 5:
            raise KeyboardInterrupt
        if self.mode == 4:
            self.log("100% of the step, label %s", status=Fmi2Status.ok)
        self.x += self.u * step_size
        self.n += 1
        return True

"""FMU ``Ticker``: a controllable component for the master's tests.

It counts its doStep calls and reports, as outputs that change only when it
steps, the time its last step ended (``clock``), the input it saw then
(``u_seen``) and the communication point of that step (``t_last``).  With
``fail_at`` it fails (logged error, then ``fmi2Fatal``) at the first step that
starts at or after that time.  Module name unique across the system
(pythonfmu loads every FMU into one interpreter).
"""

from fmu_common import FmuBase


class Ticker(FmuBase):
    description = "Test component: counts steps, reports the input it saw, fails on request"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.add_real("u", "input", "s", "any input (tests feed a clock)", start=-1.0)
        self.add_real("clock", "output", "s", "end time of the last step (start time at init)",
                      dependencies=())
        self.add_real("u_seen", "output", "s", "input u held during the last step "
                      "(at initialization: u when initialization ended)", dependencies=())
        self.add_real("t_last", "output", "s", "communication point of the last step "
                      "(-1 before the first)", start=-1.0, dependencies=())
        self.add_real("n_steps", "output", "1", "number of doStep calls", dependencies=())
        self.add_integer("count", "output", "number of doStep calls, as an Integer",
                         dependencies=())
        self.add_real("fail_at", "parameter", "s", "fail at the first step starting at or "
                      "after this time", start=1e9, minimum=-1e9, maximum=1e9)
        self.add_real("offset", "parameter", "s", "added to u in u_seen; tunable: a change "
                      "between steps acts from the next step", start=0.0, minimum=-1e9,
                      maximum=1e9, variability="tunable")
        self._allow_set_between_steps("offset")

    def _allow_set_between_steps(self, name):
        # FmuBase refuses every parameter once initialization ends; a tunable
        # one may change between steps (FMI 2.0.4, 2.2.7).  Until FmuBase
        # makes that distinction itself, this test FMU lifts the refusal for
        # its tunable parameter (finite values only, as FmuBase checks).
        import math
        variable = next(v for v in self.vars.values() if v.name == name)

        def setter(value):
            value = float(value)
            if not math.isfinite(value):
                self.fail(f"parameter {name} = {value!r} is not a finite number")
            setattr(self, name, value)
        variable.setter = setter

    def initialize(self):
        self.clock = self.time
        self.u_seen = self.u
        self.t_last = -1.0

    def step(self, t, dt):
        if t >= self.fail_at - 1e-12:
            self.fail(f"fail_at = {self.fail_at} s reached at t = {t} s (requested failure)")
        self.u_seen = self.u + self.offset
        self.t_last = t
        self.clock = t + dt
        self.n_steps += 1.0
        self.count += 1

"""Why libcosim and our master's Jacobi mode agree, or differ, step by step.

Each FMU's inputs are recorded as variables (fmi2GetReal of an input after a
step reads the value it held during that step) in libcosim and in our
master, at the paper scenario's values (the build's SSP), over the first
base steps.  A row at ``t`` is the input held during the step ending at
``t``; our master's row at t0 is the input set before the first step.

* At equal steps (0.01 s) the hand-overs are identical from the first step:
  libcosim iterates get/set in Initialization Mode (as many rounds as FMUs),
  which carries command -> outer -> inner -> plant before the FMUs exit, so
  its plant gets the inner loop's initial elevator at its upper limit, as
  ours does (plant first, then outer, then inner: the system's
  ``initial_outputs_from_state``).
* Without that flag our master breaks the initialization loop at the inner
  loop (no declared output dependency), which initializes from the start
  values of its inputs: the plant's first elevator is -0.0086 rad, one base
  step behind libcosim's (what a comparison once measured as "libcosim
  leads by one base step": 5.6 ft within 2 s).
* At each FMU's own step libcosim hands the outer loop's sample on
  H - h = 0.01 s later than our Jacobi mode; a delay of H - h on the slow
  to fast connections (``interop.check.libcosim_hand_over``) gives our
  master the same hand-overs.

docs/interop.md has the tables.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from study import system
from cosim.master import ComponentSetup, simulate
from study.runner import system_links
from interop import check, libcosim, ssp

ROOT = Path(__file__).resolve().parent.parent
HORIZON = 0.06
SIGNALS = ("outer.h_d_dddot", "inner.gamma_d_ddot", "inner.gamma_d_time", "plant.delta_e",
           "plant.beta_c")
DELTA_E_MAX = 0.3490658503988659     # rad, 20 deg: the elevator's upper limit


@pytest.fixture(scope="module")
def paper(built_fmus):
    path = ssp.ssp_path(ROOT / "fmus")
    return path, ssp.read_parameters(path)


def _libcosim(path, parameters, steps, tmp):
    written = ssp.write_ssp(tmp / "loop.ssp", ROOT / "fmus", step_sizes=steps,
                            parameters=parameters, stop_time=HORIZON)
    run = libcosim.run_ssp(written, HORIZON, [tuple(s.split(".")) for s in SIGNALS],
                           min(steps.values()))
    return {round(t, 9): {s: run[s][i] for s in SIGNALS} for i, t in enumerate(run.time)}


def _master(parameters, steps, plant_first=True, events=()):
    components = [ComponentSetup(c.name, ROOT / "fmus" / f"{c.model}.fmu", steps[c.name],
                                 parameters[c.name], c.initial_outputs_from_state and plant_first)
                  for c in system.COMPONENTS]
    result = simulate(components, system_links(), list(system.SIGNAL_FLOW_ORDER), 0.0, HORIZON,
                      0.01, list(SIGNALS), algorithm="jacobi", events=events)
    assert result.complete, result.error
    rows = {round(float(r["time"]), 9): {s: float(r[s]) for s in SIGNALS} for r in result.data}
    return result, rows


def _column(rows, signal, times):
    return [rows[round(t, 9)][signal] for t in times]


@pytest.fixture(scope="module")
def equal_steps(paper, tmp_path_factory):
    path, parameters = paper
    steps = {c.name: 0.01 for c in system.COMPONENTS}
    return parameters, steps, _libcosim(path, parameters, steps, tmp_path_factory.mktemp("equal"))


@pytest.fixture(scope="module")
def own_steps(paper, tmp_path_factory):
    path, parameters = paper
    steps = {c.name: c.step_size for c in system.COMPONENTS}
    return parameters, steps, _libcosim(path, parameters, steps, tmp_path_factory.mktemp("own"))


@pytest.mark.hosts
def test_at_equal_steps_every_hand_over_is_libcosims_from_the_first_step(equal_steps):
    parameters, steps, lc = equal_steps
    result, ours = _master(parameters, steps)
    assert result.init_order == ["command", "plant", "outer", "inner"] and result.notes == []
    times = sorted(lc)
    assert times == [0.01, 0.02, 0.03, 0.04, 0.05, 0.06]
    for s in SIGNALS:
        np.testing.assert_allclose(_column(ours, s, times), _column(lc, s, times),
                                   rtol=1e-12, atol=1e-15, err_msg=s)
    # the first step: the plant flies the inner loop's initial elevator, at its
    # upper limit, computed from the outer loop's initial gamma_d_ddot
    assert lc[0.01]["plant.delta_e"] == pytest.approx(DELTA_E_MAX, abs=1e-12)
    assert ours[0.0]["plant.delta_e"] == ours[0.01]["plant.delta_e"]
    assert lc[0.01]["inner.gamma_d_ddot"] == pytest.approx(0.0442674, rel=1e-5)
    # the command generator's sample at 0.01 s reaches the outer loop's step at 0.02 s
    assert _column(lc, "outer.h_d_dddot", times[:3]) == pytest.approx([666.6667, 666.6667, 651.2365],
                                                                      rel=1e-6)


@pytest.mark.hosts
def test_without_the_plant_first_our_master_lags_libcosim_by_one_base_step(equal_steps, monkeypatch):
    """The order the comparison once ran (its components lacked the plant's
    initial_outputs_from_state, and the master's fallback broke the loop at
    the inner loop): the inner loop exits first, on its inputs' start values."""
    from cosim import master

    parameters, steps, lc = equal_steps
    with monkeypatch.context() as m:
        m.setattr(master, "initialization_order",
                  lambda *args, **kwargs: (["command", "inner", "plant", "outer"], []))
        result, ours = _master(parameters, steps)
    assert result.init_order == ["command", "inner", "plant", "outer"]
    # gamma_d_ddot's start value (0) gives a near-trim elevator for the first
    # step; the upper limit only from the second
    assert ours[0.01]["plant.delta_e"] == pytest.approx(-0.008589, abs=1e-6)
    assert lc[0.01]["plant.delta_e"] == pytest.approx(DELTA_E_MAX, abs=1e-12)
    assert ours[0.02]["plant.delta_e"] == pytest.approx(DELTA_E_MAX, abs=1e-12)
    # the throttle then follows the plant about one base step late
    assert ours[0.04]["plant.beta_c"] == pytest.approx(lc[0.03]["plant.beta_c"], rel=1e-5)
    assert abs(ours[0.03]["plant.beta_c"] - lc[0.03]["plant.beta_c"]) > 5e-5
    # without the flag the FMUs' own InitialUnknowns decide the order now
    # (the plant's initial outputs depend on no input, the inner loop's on
    # all of them): the right order, with no fallback and no note
    plant = system.component("plant")
    monkeypatch.setattr(system, "COMPONENTS", tuple(
        dataclasses.replace(c, initial_outputs_from_state=False) if c is plant else c
        for c in system.COMPONENTS))
    data = check.master_run(0.02, steps, parameters=parameters, record=("plant.delta_e",))
    assert data["plant.delta_e"][1] == pytest.approx(DELTA_E_MAX, abs=1e-12)


@pytest.mark.hosts
def test_at_own_steps_libcosim_hands_the_outer_loops_sample_on_one_base_step_later(own_steps):
    parameters, steps, lc = own_steps
    times = sorted(lc)
    # gamma_d_time: the time of the outer loop's sample the inner loop holds
    assert _column(lc, "inner.gamma_d_time", times) == [0, 0, 0, 0, 0.02, 0.02]
    _, plain = _master(parameters, steps)
    assert _column(plain, "inner.gamma_d_time", times) == [0, 0, 0, 0.02, 0.02, 0.04]
    _, matched = _master(parameters, steps, events=check.libcosim_hand_over(steps, HORIZON))
    for s in SIGNALS:
        # libcosim's observer updates a slow FMU's variables at the end of its
        # own step; ours reads them at every row: compare at its step ends
        step = steps[s.partition(".")[0]]
        ends = [t for t in times if abs(t / step - round(t / step)) < 1e-9]
        np.testing.assert_allclose(_column(matched, s, ends), _column(lc, s, ends),
                                   rtol=1e-12, atol=1e-15, err_msg=s)


def test_libcosims_hand_over_is_a_delay_on_the_slow_to_fast_connections():
    steps = {c.name: c.step_size for c in system.COMPONENTS}
    events = check.libcosim_hand_over(steps, 2.0)
    assert sorted((e.connection.source_variable, e.connection.target, e.value, e.delay_steps)
                  for e in events) == sorted(
        [(v, "inner", 0.01, 1) for v in ("gamma_d", "gamma_d_dot", "gamma_d_ddot", "gamma_d_time")]
        + [("beta_c", "plant", 0.01, 1)])
    assert check.libcosim_hand_over({c.name: 0.01 for c in system.COMPONENTS}, 2.0) == ()
    with pytest.raises(ValueError, match="plant.V -> outer.V: steps 0.03 s and 0.02 s are not "
                                         "multiples one of the other"):
        check.libcosim_hand_over({**steps, "plant": 0.03}, 2.0)


# libcosim's initialization, call by call: a child interpreter imports the
# project's runtime packages first (the FMUs then run these very modules:
# same bundle hash, fmu_common/bundle.py), wraps FmuBase's fmi2SetReal and
# fmi2ExitInitializationMode, and runs the SSP in libcosim for one step.
_TRACER = r'''
import json, sys
sys.path.insert(0, sys.argv[1])
import controllers, plant  # noqa: F401
from fmu_common import base
from interop import libcosim
calls = []
set_real, exit_init = base.FmuBase.set_real, base.FmuBase.exit_initialization_mode

def traced_set(self, vrs, values):
    set_real(self, vrs, values)
    if self.phase == base.PHASE_INITIALIZATION:
        inputs = {self.vars[vr].name: float(v) for vr, v in zip(vrs, values)
                  if self.variable_info[self.vars[vr].name].causality == "input"}
        if inputs:
            calls.append([self.instance_name, "set", inputs])

def traced_exit(self):
    exit_init(self)
    calls.append([self.instance_name, "exit", {}])

base.FmuBase.set_real, base.FmuBase.exit_initialization_mode = traced_set, traced_exit
libcosim.run_ssp(sys.argv[2], 0.01, [("plant", "h")], 0.01, isolated=False)
print("@@trace@@" + json.dumps(calls))
'''


@pytest.mark.hosts
def test_libcosim_iterates_initialization_until_the_plant_has_the_inner_loops_elevator(paper,
                                                                                       tmp_path):
    import json
    import subprocess
    import sys

    path, parameters = paper
    steps = {c.name: 0.01 for c in system.COMPONENTS}
    written = ssp.write_ssp(tmp_path / "loop.ssp", ROOT / "fmus", step_sizes=steps,
                            parameters=parameters, stop_time=0.01)
    proc = subprocess.run([sys.executable, "-c", _TRACER, str(ROOT), str(written)],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    line = next((x for x in proc.stdout.splitlines() if x.startswith("@@trace@@")), None)
    assert line is not None, proc.stdout[-2000:] + proc.stderr[-2000:]
    calls = json.loads(line[len("@@trace@@"):])
    exits = [i for i, (_, what, _) in enumerate(calls) if what == "exit"]
    assert sorted(calls[i][0] for i in exits) == sorted(steps)
    # every FMU's inputs are set once more right before it exits (libcosim's
    # start_simulation, in parallel), none after
    for name in steps:
        own = [i for i, (n, _, _) in enumerate(calls) if n == name]
        assert calls[own[-1]][1] == "exit", (name, calls[own[-1]])
    held = {name: [values[key] for n, what, values in calls if n == name and key in values]
            for name, key in (("plant", "delta_e"), ("inner", "gamma_d_ddot"),
                              ("outer", "h_d_dddot"))}
    # rounds 2, 3, 4 of (set inputs, get outputs) and the inputs set before
    # the exit: command -> outer -> inner -> plant takes three hand-overs
    assert held["outer"] == pytest.approx([666.6667] * 4, rel=1e-6)
    assert held["inner"] == pytest.approx([0.0, 0.0442674, 0.0442674, 0.0442674], rel=1e-5)
    assert held["plant"] == pytest.approx([-0.008589, -0.008589, DELTA_E_MAX, DELTA_E_MAX],
                                          abs=1e-6)

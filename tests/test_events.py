"""Timed events (study/events.py): each action changes exactly what it should, from its time on.

Two levels:

* the master on two Ticker FMUs (tests/master_fmus/cosim_ticker.py): B's
  ``u_seen`` is exactly the value the master handed over at each of B's steps
  (``t_last``), so every action is checked value by value against the run
  without the event, bit for bit;
* the closed loop: events in scenario files, checked like every other key,
  applied by the master exactly as the direct loop applies them
  (study/direct.py uses the same action objects at its explicit hand-overs).
"""

import dataclasses
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from study import events as ev
from cosim.master import ComponentSetup, simulate
from study.scenario import ScenarioError, load_scenario

from test_master import LINKS, RECORD, ticker  # noqa: F401  (the Ticker fixture)

ROOT = Path(__file__).resolve().parent.parent
STEPS = {"A": 0.01, "B": 0.1}
INTO_B = "A.clock -> B.u"          # A's clock handed to B every 0.1 s
INTO_A = "B.clock -> A.u"          # B's clock handed to A every 0.01 s


def pair_events(*tables, seed=0):
    full = [{"name": f"e{i}", **t} for i, t in enumerate(tables)]
    return ev.parse(full, STEPS, 2.0, 3.0, seed, connections=LINKS)


def run_pair(ticker, events=(), algorithm="gauss-seidel", b_params=None):
    components = [ComponentSetup("A", ticker, 0.01, {}, True),
                  ComponentSetup("B", ticker, 0.1, b_params or {})]
    r = simulate(components, LINKS, ["A", "B"], 2.0, 3.0, 0.01, RECORD, algorithm=algorithm,
                 events=events)
    assert r.complete, r.error
    return r


@pytest.fixture(scope="module")
def plain(ticker):  # noqa: F811
    return {a: run_pair(ticker, algorithm=a) for a in ("gauss-seidel", "jacobi")}


def in_window(r, column, start, until=np.inf):
    """Rows whose last step (t_last of the receiving FMU) lies in [start, until)."""
    t = r.data[column]
    return (t >= start - 1e-9) & (t < until - 1e-9)


def assert_only_b_changed(r, r0, changed):
    """Every column but B.u_seen bit for bit equal; B.u_seen equal outside ``changed``."""
    for c in r0.data.dtype.names:
        if c != "B.u_seen":
            np.testing.assert_array_equal(r.data[c], r0.data[c], err_msg=c)
    np.testing.assert_array_equal(r.data["B.u_seen"][~changed], r0.data["B.u_seen"][~changed])


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("action, value, expect", [
    ("gain", 0.5, lambda u, first: 0.5 * u),
    ("bias", 3.0, lambda u, first: u + 3.0),
    ("override", 7.0, lambda u, first: np.full_like(u, 7.0)),
    ("stuck", True, lambda u, first: np.full_like(u, first)),
])
def test_connection_action_acts_exactly_in_its_window(ticker, plain, algorithm, action, value,  # noqa: F811
                                                      expect):
    r0 = plain[algorithm]
    events = pair_events({"time": 2.45, "until": 2.8, "connection": INTO_B, action: value})
    r = run_pair(ticker, events, algorithm)
    # B steps at 2.5, 2.6, 2.7 in the window (the first step at or after 2.45)
    window = in_window(r0, "B.t_last", 2.45, 2.8)
    assert sorted(set(np.round(r0.data["B.t_last"][window], 9))) == [2.5, 2.6, 2.7]
    assert_only_b_changed(r, r0, window)
    u0 = r0.data["B.u_seen"][window]
    first = r0.data["B.u_seen"][in_window(r0, "B.t_last", 2.5, 2.6)][0]
    np.testing.assert_array_equal(r.data["B.u_seen"][window], expect(u0, first))
    assert not np.array_equal(r.data["B.u_seen"], r0.data["B.u_seen"])


@pytest.mark.parametrize("n", [1, 2, 3])
def test_a_delay_of_n_steps_is_exactly_n_steps(ticker, plain, n):  # noqa: F811
    r0 = plain["gauss-seidel"]
    r = run_pair(ticker, pair_events({"time": 2.5, "connection": INTO_B, "delay": 0.1 * n}))
    window = in_window(r0, "B.t_last", 2.5)
    assert_only_b_changed(r, r0, window)
    # the value B got at step t is the one it got without the delay at step t - n * 0.1
    seen0 = {round(t, 9): u for t, u in zip(r0.data["B.t_last"], r0.data["B.u_seen"])}
    for t, u in zip(r.data["B.t_last"][window], r.data["B.u_seen"][window]):
        assert u == seen0[round(t - 0.1 * n, 9)], (t, u)


def test_delay_on_the_fast_receiver_counts_its_own_steps(ticker, plain):  # noqa: F811
    r0 = plain["gauss-seidel"]
    r = run_pair(ticker, pair_events({"time": 2.3, "connection": INTO_A, "delay": 0.04}))
    window = in_window(r0, "A.t_last", 2.3)
    np.testing.assert_array_equal(r.data["A.u_seen"][~window], r0.data["A.u_seen"][~window])
    seen0 = dict(zip(np.round(r0.data["A.t_last"], 9), r0.data["A.u_seen"]))
    for t, u in zip(r.data["A.t_last"][window], r.data["A.u_seen"][window]):
        assert u == seen0[round(t - 0.04, 9)]


def test_noise_repeats_with_its_seed_and_changes_with_another(ticker, plain):  # noqa: F811
    r0 = plain["gauss-seidel"]
    table = {"time": 2.2, "until": 2.9, "connection": INTO_A, "noise": 0.25}
    a = run_pair(ticker, pair_events(table, seed=1))
    b = run_pair(ticker, pair_events(table, seed=1))
    c = run_pair(ticker, pair_events(table, seed=2))
    np.testing.assert_array_equal(a.data, b.data)
    window = in_window(r0, "A.t_last", 2.2, 2.9)
    assert window.sum() == 70
    np.testing.assert_array_equal(a.data["A.u_seen"][~window], r0.data["A.u_seen"][~window])
    noise = a.data["A.u_seen"][window] - r0.data["A.u_seen"][window]
    assert np.all(noise != 0) and 0.7 * 0.25 < np.std(noise) < 1.3 * 0.25
    assert abs(np.mean(noise)) < 3 * 0.25 / np.sqrt(70)
    assert not np.array_equal(c.data["A.u_seen"][window], a.data["A.u_seen"][window])


def test_actions_on_one_connection_chain_in_file_order(ticker, plain):  # noqa: F811
    r0 = plain["gauss-seidel"]
    r = run_pair(ticker, pair_events({"time": 2.5, "connection": INTO_B, "gain": 2.0},
                                     {"time": 2.7, "connection": INTO_B, "bias": 1.0}))
    late = in_window(r0, "B.t_last", 2.7)
    mid = in_window(r0, "B.t_last", 2.5, 2.7)
    np.testing.assert_array_equal(r.data["B.u_seen"][mid], 2.0 * r0.data["B.u_seen"][mid])
    np.testing.assert_array_equal(r.data["B.u_seen"][late],
                                  2.0 * r0.data["B.u_seen"][late] + 1.0)


def test_tunable_parameter_change_equals_a_run_started_with_it(ticker, plain):  # noqa: F811
    from cosim.instance import model_info

    assert model_info(ticker).variables["offset"].variability == "tunable"
    r0 = plain["gauss-seidel"]
    events = pair_events({"time": 2.5, "until": 2.8, "set": "B.offset", "value": 5.0})
    ev.check_against_models(events, {}, {"A": model_info(ticker), "B": model_info(ticker)})
    r = run_pair(ticker, events)
    started = run_pair(ticker, b_params={"offset": 5.0})
    window = in_window(r0, "B.t_last", 2.5, 2.8)
    assert_only_b_changed(r, r0, window)
    np.testing.assert_array_equal(r.data["B.u_seen"][window], started.data["B.u_seen"][window])
    # relative: a factor on the value the run started with
    rel = pair_events({"time": 2.5, "set": "B.offset", "value": 2.0, "relative": True})
    r2 = run_pair(ticker, rel, b_params={"offset": 1.5})
    late = in_window(r0, "B.t_last", 2.5)
    np.testing.assert_array_equal(r2.data["B.u_seen"][late], r0.data["B.u_seen"][late] + 3.0)


def test_overlapping_parameter_events_are_refused_naming_both():
    # issue 23 item 10: the inner event's end restored the start value and cut the outer short
    with pytest.raises(ev.EventError) as info:
        pair_events({"name": "outer", "time": 2.2, "until": 2.9, "set": "B.offset", "value": 5.0},
                    {"name": "inner", "time": 2.4, "until": 2.6, "set": "B.offset", "value": 7.0})
    assert info.value.key == "events[1].time"
    assert "'inner'" in info.value.reason and "'outer' (events[0])" in info.value.reason
    assert "must not overlap" in info.value.reason
    # an event without until holds the parameter to the end of the run; file order does not matter
    with pytest.raises(ev.EventError, match=r"events\[0\].time: event 'late' .* 'early' "
                                            r"\(events\[1\]\) .* end of the run"):
        pair_events({"name": "late", "time": 2.5, "set": "B.offset", "value": 1.0},
                    {"name": "early", "time": 2.1, "set": "B.offset", "value": 2.0})
    # other parameters, and connections, may overlap
    pair_events({"time": 2.2, "until": 2.9, "set": "B.offset", "value": 5.0},
                {"time": 2.4, "until": 2.6, "set": "A.offset", "value": 7.0},
                {"time": 2.3, "connection": INTO_B, "gain": 2.0},
                {"time": 2.4, "connection": INTO_B, "bias": 1.0})


def test_parameter_events_one_after_the_other_each_hold_their_value(ticker, plain):  # noqa: F811
    # the later one first in the file, the earlier one ending where the later one starts:
    # at that tick the end (back to the starting value) comes before the new value
    r0 = plain["gauss-seidel"]
    r = run_pair(ticker, pair_events(
        {"time": 2.6, "until": 2.8, "set": "B.offset", "value": 7.0},
        {"time": 2.3, "until": 2.6, "set": "B.offset", "value": 5.0}))
    u, u0 = r.data["B.u_seen"], r0.data["B.u_seen"]
    for start, until, offset in ((2.3, 2.6, 5.0), (2.6, 2.8, 7.0)):
        window = in_window(r0, "B.t_last", start, until)
        assert window.any()
        started = run_pair(ticker, b_params={"offset": offset}).data["B.u_seen"]
        np.testing.assert_array_equal(u[window], started[window])
    rest = ~in_window(r0, "B.t_last", 2.3, 2.8)
    np.testing.assert_array_equal(u[rest], u0[rest])


def test_fixed_parameter_is_refused_before_the_run(ticker):  # noqa: F811
    from cosim.instance import model_info

    events = pair_events({"time": 2.5, "set": "B.fail_at", "value": 2.7})
    infos = {"A": model_info(ticker), "B": model_info(ticker)}
    with pytest.raises(ev.EventError) as info:
        ev.check_against_models(events, {}, infos)
    assert info.value.key == "events[0].set"
    assert "B.fail_at is fixed" in info.value.reason and "tunable: offset" in info.value.reason
    out_of_range = pair_events({"time": 2.5, "set": "B.offset", "value": 2e9})
    with pytest.raises(ev.EventError, match="above the maximum"):
        ev.check_against_models(out_of_range, {}, infos)


def test_result_lists_the_events(ticker):  # noqa: F811
    r = run_pair(ticker, pair_events({"name": "cut", "time": 2.5, "connection": INTO_B,
                                      "override": 0.0}))
    assert r.events == [{"name": "cut", "time": 2.5, "until": None,
                         "what": "override 0 on A.clock -> B.u"}]


def test_events_cost_nothing_when_there_are_none(ticker, plain):  # noqa: F811
    # without events no hand-over action is installed: the plain step runs
    from cosim import master

    built = []
    original = master.Simulator.stepper

    def spy(self, exchange):
        built.append(self.hand_over)
        return original(self, exchange)
    master.Simulator.stepper = spy
    try:
        run_pair(ticker)
        assert built and all(h == () for h in built)
        built.clear()
        run_pair(ticker, pair_events({"time": 2.5, "connection": INTO_B, "gain": 2.0}))
        assert [len(h) for h in built] == [0, 1]
    finally:
        master.Simulator.stepper = original


# ---------------------------------------------------------------------------
# Scenario files

BASE = """\
name = "{name}"
description = "events test"
stop_time = 2.0
output_interval = 0.01
seed = 7

[altitude_command]
shape = "square"
base = 110000.0
amplitude = 2000.0
period = 100.0
start = "high"
filter_start_altitude = 110000.0
"""

ELEVATOR = """
[[events]]
name = "elevator_loss"
time = 1.0
connection = "inner.delta_e -> plant.delta_e"
gain = 0.5
"""


def write(tmp_path, text, name="ev"):
    path = tmp_path / f"{name}.toml"
    path.write_text(textwrap.dedent(text).replace("{name}", name))
    return path


def refused(tmp_path, text, key, reason):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, BASE + text))
    err = info.value
    assert err.key == key, str(err)
    assert reason in err.reason, str(err)
    assert "\n" not in str(err)
    return err


@pytest.mark.parametrize("text, key, reason", [
    (ELEVATOR.replace("inner.delta_e -> plant.delta_e", "inner.delta_e -> plant.beta_c"),
     "events[0].connection", "is not a connection of the system"),
    (ELEVATOR.replace("inner.delta_e -> plant.delta_e", "outer.delta_e -> plant.delta_e"),
     "events[0].connection", "fed by inner.delta_e -> plant.delta_e"),
    (ELEVATOR.replace("gain = 0.5", "delay = 0.015"), "events[0].delay",
     "not a positive whole number of plant's steps (0.01 s)"),
    (ELEVATOR.replace("gain = 0.5", "delay = -0.01"), "events[0].delay", "positive whole"),
    (ELEVATOR + "until = 0.5\n", "events[0].until", "must be after time 1 s"),
    (ELEVATOR + "until = 5.0\n", "events[0].until", "not after stop_time 2 s"),
    (ELEVATOR.replace("gain = 0.5", "noise = -0.1"), "events[0].noise",
     "standard deviation must be positive"),
    (ELEVATOR + "colour = 'red'\n", "events[0].colour", "unknown key"),
    (ELEVATOR + "bias = 0.1\n", "events[0].bias", "exactly one action"),
    (ELEVATOR.replace("gain = 0.5", ""), "events[0].gain", "exactly one action"),
    (ELEVATOR.replace("gain = 0.5", "stuck = 1.0"), "events[0].stuck", "expected true"),
    (ELEVATOR.replace("gain = 0.5", "gain = 'half'"), "events[0].gain", "expected a number"),
    (ELEVATOR.replace('name = "elevator_loss"\n', ""), "events[0].name", "missing (required)"),
    (ELEVATOR + ELEVATOR, "events[1].name", "already the name of events[0]"),
    (ELEVATOR.replace("time = 1.0", "time = 2.0"), "events[0].time", "outside the run"),
    (ELEVATOR.replace("time = 1.0", "time = -1.0"), "events[0].time", "outside the run"),
    (ELEVATOR.replace('connection = "inner.delta_e -> plant.delta_e"\ngain = 0.5',
                      'set = "plant"\nvalue = 1.0'),
     "events[0].set", "expected 'component.parameter'"),
    (ELEVATOR.replace('connection = "inner.delta_e -> plant.delta_e"\ngain = 0.5',
                      'set = "wing.ce"\nvalue = 1.0'), "events[0].set", "no FMU 'wing'"),
    (ELEVATOR.replace('connection = "inner.delta_e -> plant.delta_e"\ngain = 0.5',
                      'set = "plant.ce"'), "events[0].value", "missing"),
    (ELEVATOR.replace('connection = "inner.delta_e -> plant.delta_e"\ngain = 0.5',
                      'set = "plant.ce"\nvalue = 1.0\nrelative = "yes"'),
     "events[0].relative", "expected true or false"),
    (ELEVATOR.replace('gain = 0.5', 'gain = 0.5\nset = "plant.ce"'), "events[0].connection",
     "exactly one of connection"),
    # issue 23 item 11: delays the run cannot hold, delays that do nothing, empty windows
    (ELEVATOR.replace("gain = 0.5", "delay = 1e17"), "events[0].delay",
     "1e+17 s is not shorter than the event's window of 1 s (time 1 s to stop_time 2 s)"),
    (ELEVATOR.replace("gain = 0.5", "delay = 1.0"), "events[0].delay",
     "not shorter than the event's window of 1 s"),
    (ELEVATOR.replace("gain = 0.5", "delay = 0.3") + "until = 1.2\n", "events[0].delay",
     "not shorter than the event's window of 0.2 s (time 1 s to until 1.2 s)"),
    (ELEVATOR.replace("gain = 0.5", "delay = 1e-13"), "events[0].delay",
     "1e-13 s is not a positive whole number of plant's steps (0.01 s): shorter than one step"),
    (ELEVATOR.replace("time = 1.0", "time = 1.001") + "until = 1.005\n", "events[0].until",
     "the window [1.001, 1.005) s holds no step of plant (it steps every 0.01 s from 0 s; its "
     "first step at or after 1.001 s is at 1.01 s)"),
    (ELEVATOR.replace("time = 1.0", "time = 1.995"), "events[0].time",
     "the window [1.995, 2) s holds no step of plant (it steps every 0.01 s from 0 s; its "
     "first step at or after 1.995 s is after the run)"),
    (ELEVATOR.replace("time = 1.0", "time = 1.001").replace(
        'connection = "inner.delta_e -> plant.delta_e"\ngain = 0.5',
        'set = "outer.k_h"\nvalue = 1.0') + "until = 1.015\n", "events[0].until",
     "holds no step of outer (it steps every 0.02 s"),
    (ELEVATOR.replace('connection = "inner.delta_e -> plant.delta_e"\ngain = 0.5',
                      'set = "plant.ce"\nvalue = 1.0') + "until = 1.5\n" + ELEVATOR.replace(
        "elevator_loss", "second").replace(
        'connection = "inner.delta_e -> plant.delta_e"\ngain = 0.5',
        'set = "plant.ce"\nvalue = 2.0').replace("time = 1.0", "time = 1.2"),
     "events[1].time", "event 'second' sets plant.ce at 1.2 s while event 'elevator_loss' "
     "(events[0]) sets it from 1 s to until 1.5 s"),
    (ELEVATOR + "\n[[criteria]]\nname = 'c'\nmetric = 'max_abs'\nsignal = 'plant.q'\n"
     "after_event = 'elevator_lost'\nat_most = 1.0\n", "criteria[0].after_event",
     "'elevator_lost' is not the name of an event (events: 'elevator_loss')"),
    (ELEVATOR + "\n[[criteria]]\nname = 'c'\nmetric = 'max_abs'\nsignal = 'plant.q'\n"
     "after_event = 'elevator_loss'\nafter = 0.5\nat_most = 1.0\n", "criteria[0].after",
     "not both"),
    (ELEVATOR + "\n[[criteria]]\nname = 'c'\nmetric = 'max_abs'\nsignal = 'plant.q'\n"
     "offset = 0.5\nat_most = 1.0\n", "criteria[0].offset", "only with after_event"),
    (ELEVATOR + "\n[[criteria]]\nname = 'c'\nmetric = 'max_abs'\nsignal = 'plant.q'\n"
     "after_event = 'elevator_loss'\noffset = 5.0\nat_most = 1.0\n", "criteria[0].after",
     "outside the run"),
])
def test_malformed_events_are_refused_naming_the_key(tmp_path, text, key, reason):
    refused(tmp_path, text, key, reason)


@pytest.mark.parametrize("seed", ["1.5", "-1", "'seven'"])
def test_bad_seed_is_refused(tmp_path, seed):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, BASE.replace("seed = 7", f"seed = {seed}") + ELEVATOR))
    assert info.value.key == "seed" and "non-negative integer" in info.value.reason


def test_criterion_window_from_an_event(tmp_path):
    s = load_scenario(write(tmp_path, BASE + ELEVATOR + """
[[criteria]]
name = "after the loss"
metric = "max_abs"
signal = "plant.q"
after_event = "elevator_loss"
offset = 0.25
at_most = 1.0
"""))
    assert s.criteria[0].after == 1.25
    assert [e.name for e in s.events] == ["elevator_loss"] and s.seed == 7


@pytest.mark.parametrize("parameter", ["plant.max_step", "inner.c1", "outer.k_h"])
def test_fixed_parameter_of_the_system_is_refused_at_check_time(tmp_path, built_fmus,
                                                                parameter):
    from cosim.instance import model_info
    from study.runner import FMU_DIR, prepare
    from study import system

    comp, _, name = parameter.partition(".")
    info = model_info(FMU_DIR / f"{system.component(comp).model}.fmu")
    if name not in info.variables:
        name = sorted(n for n in info.names("parameter")
                      if info.variables[n].variability != "tunable")[0]
    assert info.variables[name].variability != "tunable"
    path = write(tmp_path, BASE + f"""
[[events]]
name = "retune"
time = 1.0
set = "{comp}.{name}"
value = 1.0
""")
    with pytest.raises(ScenarioError) as err:
        prepare(load_scenario(path))
    assert err.value.key == "events[0].set"
    assert f"{comp}.{name} is fixed" in err.value.reason and "not tunable" in err.value.reason


def test_malformed_event_exits_2_with_one_line(tmp_path, built_fmus):
    path = write(tmp_path, BASE + ELEVATOR.replace("gain = 0.5", "delay = 0.015"), "bad_ev")
    out = subprocess.run([sys.executable, str(ROOT / "build.py"), "run", str(path),
                          "--no-build"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    lines = [l for l in out.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and "events[0].delay" in lines[0], out.stderr


def test_huge_delay_exits_2_with_one_line(tmp_path, built_fmus):
    # issue 23 item 11: was an OverflowError traceback, exit 1
    path = write(tmp_path, BASE + ELEVATOR.replace("gain = 0.5", "delay = 1e17"), "huge_delay")
    out = subprocess.run([sys.executable, str(ROOT / "build.py"), "run", str(path),
                          "--no-build"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    lines = [l for l in out.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and "events[0].delay" in lines[0] and "window" in lines[0], out.stderr


# ---------------------------------------------------------------------------
# The closed loop


def closed_loop(path, events=None):
    from study.runner import prepare, run

    scenario = load_scenario(path)
    if events is not None:
        scenario = dataclasses.replace(scenario, events=events)
    setup = prepare(scenario)
    setup.record = list(dict.fromkeys(setup.record + ["plant.delta_e", "plant.beta_c",
                                                      "plant.beta", "plant.beta_dot"]))
    result = run(setup)
    assert result.complete, result.error
    return scenario, setup, result


def test_elevator_gain_on_the_closed_loop(tmp_path, built_fmus):
    # half the elevator in the first pull-up makes alpha leave the fits'
    # validity 0.38 s later (measured): the loss lasts 0.2 s here
    path = write(tmp_path, BASE.replace("stop_time = 2.0", "stop_time = 1.5")
                 + ELEVATOR + "until = 1.2\n")
    _, _, r = closed_loop(path)
    _, _, r0 = closed_loop(path, events=())
    t = r.data["time"]
    before = t <= 1.0 + 1e-9   # row 1.0: the state after the last step before the event
    for c in r0.data.dtype.names:
        np.testing.assert_array_equal(r.data[c][before], r0.data[c][before], err_msg=c)
    # from the event on, the plant receives half of what the inner loop commands
    # (Gauss-Seidel: the plant steps after the inner loop at each base step)
    after = (t > 1.0 + 1e-9) & (t <= 1.2 + 1e-9)
    np.testing.assert_array_equal(r.data["plant.delta_e"][t > 1.2 + 1e-9],
                                  r.data["inner.delta_e"][t > 1.2 + 1e-9])
    np.testing.assert_array_equal(r.data["plant.delta_e"][after],
                                  0.5 * r.data["inner.delta_e"][after])
    np.testing.assert_array_equal(r0.data["plant.delta_e"][after], r0.data["inner.delta_e"][after])
    assert not np.array_equal(r.data["plant.q"][after], r0.data["plant.q"][after])


def test_master_applies_events_as_the_direct_loop_does(tmp_path, built_fmus):
    from study.direct import COLUMNS, run_direct

    path = write(tmp_path, BASE.replace("stop_time = 2.0", "stop_time = 1.3") + """
[[events]]
name = "loss"
time = 1.0
connection = "inner.delta_e -> plant.delta_e"
gain = 0.5
[[events]]
name = "bias"
time = 0.5
until = 1.1
connection = "plant.h -> outer.h"
bias = 50.0
[[events]]
name = "noise"
time = 0.3
connection = "plant.alpha -> inner.alpha"
noise = 1e-4
[[events]]
name = "delay"
time = 0.7
connection = "outer.beta_c -> plant.beta_c"
delay = 0.05
[[events]]
name = "stuck"
time = 1.0
until = 1.2
connection = "outer.gamma_d -> inner.gamma_d"
stuck = true
[[events]]
name = "override"
time = 0.9
until = 1.0
connection = "command.V_d -> outer.V_d"
override = 15061.0
""")
    scenario, setup, r = closed_loop(path)
    direct, _ = run_direct(scenario, {c.name: dict(c.parameters) for c in setup.components})
    for column in ("time",) + COLUMNS:
        np.testing.assert_array_equal(r.data[column], direct[column], err_msg=column)
    _, _, r0 = closed_loop(path, events=())
    first = np.argmax(r.data["inner.delta_e"] != r0.data["inner.delta_e"])
    assert r.data["time"][first] == pytest.approx(0.31)   # the noise, from the step at 0.3 s


def test_air_density_change_acts_from_the_next_plant_step(tmp_path, built_fmus):
    """A tunable parameter set between steps: the next plant step integrates with it.

    The plant's step after the event must equal eq. (1)-(5) integrated from
    the recorded state with the new density (a plant started with that
    value at that state), and not the step with the old one.
    """
    from cosim.instance import model_info
    from study.runner import FMU_DIR
    from plant import model

    info = model_info(FMU_DIR / "HypersonicVehicle.fmu")
    if info.variables["rho0"].variability != "tunable":
        pytest.skip("plant.rho0 is not tunable in this build")
    path = write(tmp_path, BASE + """
[[events]]
name = "density"
time = 1.0
set = "plant.rho0"
value = 1.2
relative = true
""")
    scenario, setup, r = closed_loop(path)
    _, _, r0 = closed_loop(path, events=())
    from study.direct import parameters
    vehicle = parameters(scenario, {c.name: dict(c.parameters) for c in setup.components})[1]
    t = r.data["time"]
    i = int(np.argmin(np.abs(t - 1.0)))
    for c in r0.data.dtype.names:
        np.testing.assert_array_equal(r.data[c][:i + 1], r0.data[c][:i + 1], err_msg=c)
    state = tuple(float(r.data[f"plant.{v}"][i]) for v in model.STATE_NAMES)
    u_in = (float(r.data["plant.delta_e"][i + 1]), float(r.data["plant.beta_c"][i + 1]))
    max_step = dict(setup.components[3].parameters).get("max_step", 0.01)

    def step(p):
        u, _, _ = model.apply_actuator_limits(u_in, p)
        return model.integrate(state, u, 0.01, max_step, p)
    new = step(dataclasses.replace(vehicle, rho0=1.2 * vehicle.rho0))
    old = step(vehicle)
    got = tuple(float(r.data[f"plant.{v}"][i + 1]) for v in model.STATE_NAMES)
    assert got == tuple(new) and got != tuple(old)


# ---------------------------------------------------------------------------
# Marking figures


def many_marks(n, kind="bias", name="altitude_sensor_glitch_number_"):
    return [{"name": f"{name}{k:04d}", "time": 0.5 + 0.19 * k, "until": 0.6 + 0.19 * k,
             "what": f"{kind} +1 on plant.h -> outer.h"} for k in range(n)]


def test_events_are_marked_per_kind_with_one_legend_entry_each():
    # issue 23 item 12: one line and one legend entry per event made 1000 events take
    # minutes to draw and a long name squeezed the plot to half its width
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1)
    for ax in axes:
        ax.plot([0.0, 200.0], [110000.0, 112000.0])
    limits = [ax.get_ylim() for ax in axes]
    one = {"name": "a_very_long_event_name_that_would_squeeze_the_plot", "time": 60.0,
           "until": None, "what": "gain 0.5 on inner.delta_e -> plant.delta_e"}
    ev.mark_events(axes, many_marks(1000) + [one])
    handles, labels = axes[0].get_legend_handles_labels()
    assert labels == ["1000 bias events", "event a_very_long_event_name_that_wou..."]
    assert all(len(label) <= ev.MARK_LABEL_CHARS for label in labels)
    assert axes[1].get_legend_handles_labels()[1] == []
    for ax, ylim in zip(axes, limits):
        # per kind: the ticks, the spans (bias), the lines across (gain: one event)
        assert len(ax.collections) == 4 and len(ax.lines) == 1
        assert ax.get_ylim() == ylim            # the marks do not move the curves' limits
    ticks = axes[0].collections[0]
    assert len(ticks.get_segments()) == 1000
    plt.close(fig)


def test_event_kinds():
    marks = [e.mark() for e in pair_events(
        {"time": 2.5, "connection": INTO_B, "gain": 2.0},
        {"time": 2.5, "connection": INTO_B, "stuck": True},
        {"time": 2.5, "connection": INTO_A, "delay": 0.02},
        {"time": 2.5, "connection": INTO_A, "noise": 0.1},
        {"time": 2.5, "connection": INTO_A, "override": 1.0},
        {"time": 2.5, "connection": INTO_A, "bias": 1.0},
        {"time": 2.5, "set": "B.offset", "value": 1.0})]
    assert [ev.event_kind(m) for m in marks] == ["gain", "stuck", "delay", "noise",
                                                 "override", "bias", "parameter"]

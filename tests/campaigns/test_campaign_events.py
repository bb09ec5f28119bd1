"""Campaigns over timed events (issue 13, last bullet): ``event.NAME.value``,
``event.NAME.time`` and ``event.NAME.until`` as dispersion and sweep targets.

Refusals are checked on the file and the plan alone; the runs are 6 s
through the FMUs, compared with the same scenarios written by hand.
"""

import re
from pathlib import Path

import numpy as np
import pytest

import campaigns as cmp
from study import events as ev
from study.scenario import SCENARIO_DIR, ScenarioError, list_scenarios, load_scenario

from helpers import campaign_cli, campaign_file, rows_without_wall

INFOS_SCENARIO = "density_step"      # the infos fixture (conftest.py): its FMUs' information

# Campaign bodies (helpers.campaign_file): a sweep of one axis, 5 runs of one dispersion.
SWEEP = """\
[sweep]
[[sweep.axes]]
{axis}
"""

MC = """\
[monte_carlo]
runs = 5
seed = 3
[[monte_carlo.dispersions]]
{dispersion}
"""


def scenario_copy(tmp_path: Path, name: str, *replacements) -> str:
    """A shipped scenario with text replaced, beside the campaign (its name: ``name``)."""
    text = (SCENARIO_DIR / "elevator_effectiveness_loss.toml").read_text()
    text = text.replace('name = "elevator_effectiveness_loss"', f'name = "{name}"')
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new, 1)
    (tmp_path / f"{name}.toml").write_text(text)
    return str(tmp_path / f"{name}.toml")


# ---------------------------------------------------------------------------
# study.events: the changed event goes through parse's own rules


def test_every_shipped_event_reads_back_unchanged():
    found = 0
    for p in list_scenarios():
        s = load_scenario(p)
        for e in s.events:
            assert ev.changed(e, {}, s.steps, s.start_time, s.stop_time) == e
            found += 1
    assert found >= 5


def test_changed_event_is_checked_by_the_scenario_rules():
    s = load_scenario("elevator_effectiveness_loss")
    e = s.events[0]
    new = ev.changed(e, {"value": 0.3, "time": 40.0}, s.steps, 0.0, 100.0)
    assert (new.value, new.time, new.action, new.key) == (0.3, 40.0, "gain", "events[0]")
    for change, key, words in [({"time": 100.0}, "events[0].time", "outside the run"),
                               ({"value": float("inf")}, "events[0].gain", "finite"),
                               ({"until": 80.0}, "events[0].until", "has no until")]:
        with pytest.raises(ev.EventError) as info:
            ev.changed(e, change, s.steps, 0.0, 100.0)
        assert info.value.key == key and words in str(info.value), str(info.value)
    stuck = load_scenario("stuck_elevator").events[0]
    assert ev.fields(stuck) == ("time", "until")
    with pytest.raises(ev.EventError, match="until: .* must be after time"):
        ev.changed(stuck, {"until": stuck.time}, s.steps, 0.0, 100.0)


# ---------------------------------------------------------------------------
# The campaign file: targets and refusals, each naming its key


def test_event_targets_parse(tmp_path):
    # an event's name may hold dots: the field is what follows the last one
    base = scenario_copy(tmp_path, "dotted", *[('"elevator_loss"', '"loss.at.60"')] * 5)
    c = cmp.load_campaign(campaign_file(tmp_path, SWEEP, base, axis='targets = '
                                        '["event.loss.at.60.value", "inner.k"]\nvalues = [0.5]'))
    t = c.axes[0].targets
    assert (t[0].kind, t[0].name, t[0].event_field, t[0].component) == \
        ("event", "loss.at.60", "value", None)
    assert (t[1].kind, t[1].component, t[1].name) == ("parameter", "inner", "k")
    assert c.columns == ["event.loss.at.60.value", "inner.k"]


@pytest.mark.parametrize("scenario,axis,key,words", [
    ("elevator_effectiveness_loss", 'target = "event.no_such.value"\nvalues = [0.5]',
     "sweep.axes[0].target", "no event 'no_such' (its events: 'elevator_loss')"),
    ("paper_square_wave", 'target = "event.elevator_loss.value"\nvalues = [0.5]',
     "sweep.axes[0].target", "it has no [[events]]"),
    ("elevator_effectiveness_loss", 'target = "event.elevator_loss.gain"\nvalues = [0.5]',
     "sweep.axes[0].target", "expected 'event.NAME.value' or 'event.NAME.time' or"),
    ("elevator_effectiveness_loss", 'target = "event.elevator_loss"\nvalues = [0.5]',
     "sweep.axes[0].target", "expected 'event.NAME.value'"),
    ("stuck_elevator", 'target = "event.elevator_stuck.value"\nvalues = [0.5]',
     "sweep.axes[0].target", "stuck event"),
    ("elevator_effectiveness_loss", 'target = "event.elevator_loss.until"\nvalues = [80.0]',
     "sweep.axes[0].target", "has no until"),
    ("elevator_effectiveness_loss", 'targets = ["inner.k", "event.elevator_loss.time"]\n'
                                    'values = [0.5]\napply_to = "both"',
     "sweep.axes[0].apply_to", "vehicle"),
    # values the scenario file would refuse, checked for every grid point at load
    ("elevator_effectiveness_loss", 'target = "event.elevator_loss.time"\nvalues = [60.0, 100.0]',
     "sweep.axes[0]", "run 1: event.elevator_loss.time = 100 s: elevator_effectiveness_loss.toml: "
                      "events[0].time: 100 s is outside the run [0, 100) s"),
    ("elevator_effectiveness_loss", 'target = "event.elevator_loss.time"\nvalues = [-1.0]',
     "sweep.axes[0]", "outside the run"),
    ("stuck_elevator", 'target = "event.elevator_stuck.time"\nvalues = [6.0]',
     "sweep.axes[0]", "event.elevator_stuck.time = 6 s: stuck_elevator.toml: events[0].until: "
                      "5 s must be after time 6 s"),
    ("alpha_sensor_noise", 'target = "event.alpha_noise.value"\nvalues = [0.001, -0.001]',
     "sweep.axes[0]", "run 1: event.alpha_noise.value = -0.001: alpha_sensor_noise.toml: "
                      "events[0].noise: -0.001: the standard deviation must be positive"),
    # a criterion's window opens 0.5 s after the loss: a loss at 99.8 s leaves it no sample
    ("elevator_effectiveness_loss", 'target = "event.elevator_loss.time"\nvalues = [99.8]',
     "sweep.axes[0]", "moves the window of criterion 'flight-path angle follows gamma_d after "
                      "the loss'"),
])
def test_malformed_event_target_refused_naming_the_key(tmp_path, scenario, axis, key, words):
    with pytest.raises(ScenarioError) as info:
        cmp.load_campaign(campaign_file(tmp_path, SWEEP, scenario, axis=axis))
    assert info.value.key == key, str(info.value)
    assert words in str(info.value), str(info.value)
    assert "\n" not in str(info.value)


def test_delay_must_stay_a_whole_number_of_the_receivers_steps(tmp_path):
    base = scenario_copy(tmp_path, "delayed", ("gain = 0.5", "delay = 0.02"))
    c = cmp.load_campaign(campaign_file(tmp_path, SWEEP, base, axis='target = '
                                        '"event.elevator_loss.value"\nvalues = [0.01, 0.03]'))
    assert [e.delay_steps for e in cmp._run_events(c, {"event.elevator_loss.value": 0.03},
                                                   c.scenario.steps, "", None)[0]] == [3]
    with pytest.raises(ScenarioError) as info:
        cmp.load_campaign(campaign_file(tmp_path, SWEEP, base, axis='target = '
                                        '"event.elevator_loss.value"\nvalues = [0.02, 0.015]'))
    assert info.value.key == "sweep.axes[0]"
    assert "events[0].delay: 0.015 s is not a positive whole number of plant's steps (0.01 s)" \
        in str(info.value)
    # a swept plant step re-checks the scenario's own delay (0.02 s: no whole number of 0.05 s)
    with pytest.raises(ScenarioError) as info:
        cmp.load_campaign(campaign_file(tmp_path, SWEEP, base, axis='targets = ["step.plant", '
                                        '"step.inner"]\nvalues = [0.01, 0.05]'))
    assert info.value.key == "sweep.axes[0]" and "0.02 s is not a positive whole number of " \
        "plant's steps (0.05 s)" in str(info.value), str(info.value)


def test_dispersion_refusals_naming_the_key(tmp_path, infos):
    # a draw that can leave the run is refused on the dispersion's bound, before any run
    path = campaign_file(tmp_path, MC, "elevator_effectiveness_loss",
                         dispersion='target = "event.elevator_loss.time"\n'
                         'distribution = "uniform"\nkind = "absolute"\nhalf_width = 50.0')
    with pytest.raises(ScenarioError) as info:
        cmp.plan(cmp.load_campaign(path), infos)
    assert info.value.key == "monte_carlo.dispersions[0]"
    assert "the dispersion's bound: event.elevator_loss.time = 110 s: " in str(info.value)
    # a noise std that can be drawn negative
    path = campaign_file(tmp_path, MC, "alpha_sensor_noise", dispersion='target = '
                         '"event.alpha_noise.value"\ndistribution = "normal"\nkind = "absolute"\n'
                         'sigma = 0.01\ntruncate = 3.0')
    with pytest.raises(ScenarioError) as info:
        cmp.plan(cmp.load_campaign(path), infos)
    assert info.value.key == "monte_carlo.dispersions[0]" and "events[0].noise" in str(info.value)
    # an unbounded draw is checked run by run: the message names the run
    path = campaign_file(tmp_path, MC, "elevator_effectiveness_loss",
                         dispersion='target = "event.elevator_loss.time"\n'
                         'distribution = "normal"\nkind = "absolute"\nsigma = 30.0')
    with pytest.raises(ScenarioError) as info:
        cmp.plan(cmp.load_campaign(path), infos)
    assert info.value.key == "monte_carlo.dispersions[0]"
    assert re.search(r": run \d: event.elevator_loss.time = ", str(info.value)), str(info.value)
    # a parameter event's value must stay inside the parameter's declared range
    path = campaign_file(tmp_path, SWEEP, "density_step", axis='target = '
                         '"event.density_pocket.value"\nvalues = [1.2, 1e6]')
    with pytest.raises(ScenarioError) as info:
        cmp.plan(cmp.load_campaign(path), infos)
    assert info.value.key == "sweep.axes[0]"
    assert "run 1: event.density_pocket.value = 1e+06: density_step.toml: events[0].value: " \
        in str(info.value) and "above the maximum" in str(info.value), str(info.value)


# ---------------------------------------------------------------------------
# The plan: each run's events and windows


def test_each_run_gets_its_drawn_event_and_window(tmp_path, infos):
    path = campaign_file(tmp_path, MC, "elevator_effectiveness_loss", "ev",
                         dispersion='target = "event.elevator_loss.time"\n'
                         'distribution = "uniform"\nkind = "absolute"\nhalf_width = 10.0') \
        .read_text() + ('[[monte_carlo.dispersions]]\ntarget = "event.elevator_loss.value"\n'
                        'distribution = "normal"\nsigma = 0.2\ntruncate = 2.0\n')
    (tmp_path / "ev.toml").write_text(path)
    c = cmp.load_campaign(tmp_path / "ev.toml")
    assert c.columns == ["event.elevator_loss.time", "event.elevator_loss.value"]
    three, five = cmp.plan(c, infos, runs=3), cmp.plan(c, infos, runs=5)
    again = cmp.plan(cmp.load_campaign(tmp_path / "ev.toml"), infos)
    # reproducible: the same values and events whatever the number of runs, plan after plan
    assert [s.values for s in three] == [s.values for s in five[:3]] == \
        [s.values for s in again[:3]]
    assert [s.scenario.events for s in five] == [s.scenario.events for s in again]
    base = {k.name: k for k in c.scenario.criteria}
    for s in five:
        rng = np.random.default_rng(s.seed)     # a row of runs.csv reproduces its draw
        t = 60.0 + rng.uniform(-10.0, 10.0)
        assert s.values["event.elevator_loss.time"] == t
        (e,) = s.scenario.events
        assert (e.time, e.value, e.action) == (t, s.values["event.elevator_loss.value"], "gain")
        assert 0.5 * 0.6 <= e.value <= 0.5 * 1.4
        # the windows that open at the loss moved with it; the others did not
        after = {k.name: k.after for k in s.scenario.criteria}
        assert after["altitude held after the loss"] == t
        assert after["flight-path angle follows gamma_d after the loss"] == t + 0.5
        assert s.scenario.criteria[0] == base["unchanged before the loss"]
    assert len({s.scenario.events[0].time for s in five}) == 5


def test_shipped_event_campaign_is_valid(infos):
    c = cmp.load_campaign("elevator_loss_sweep")
    assert c.scenario.name == "elevator_effectiveness_loss"
    specs = cmp.plan(c, infos)
    gains = [s.scenario.events[0].value for s in specs]
    assert gains == [s.values["event.elevator_loss.value"] for s in specs]
    assert min(gains) <= 0.5 <= max(gains) == 1.0


# ---------------------------------------------------------------------------
# Runs through the FMUs equal the same scenarios written by hand


def test_event_campaign_runs_equal_hand_written_scenarios(tmp_path, built_fmus):
    from study import results as res
    from study.runner import prepare, run

    # the elevator loss of elevator_effectiveness_loss early and short: 6 s runs
    shorter = [("stop_time = 100.0", "stop_time = 6.0"), ("time = 60.0", "time = 2.0"),
               ("before = 60.0", "before = 2.0")]
    base = scenario_copy(tmp_path, "early_loss", *shorter)
    path = campaign_file(tmp_path, SWEEP, base, axis='target = "event.elevator_loss.value"\n'
                         'values = [0.4, 0.9]')
    path.write_text(path.read_text() + '[[sweep.axes]]\ntarget = "event.elevator_loss.time"\n'
                                       'values = [3.0]\n')
    c = cmp.load_campaign(path)
    specs = cmp.plan(c, prepare(c.scenario).infos)
    assert [tuple(s.values.values()) for s in specs] == [(0.4, 3.0), (0.9, 3.0)]
    records = []
    for spec in specs:
        record = cmp.run_one(spec)
        records.append(record)
        assert record["status"] == "completed", record["message"]
        gain, time = spec.values.values()
        scenario_copy(tmp_path, "by_hand", *shorter[:1], ("time = 60.0", f"time = {time!r}"),
                      ("before = 60.0", "before = 2.0"), ("gain = 0.5", f"gain = {gain!r}"))
        by_hand = load_scenario(tmp_path / "by_hand.toml")
        result = run(prepare(by_hand))
        assert result.events[0]["time"] == time and f"gain {gain:g}" in result.events[0]["what"]
        verdicts = [(v.criterion.name, v.value, bool(v.passed)) for v in res.evaluate(by_hand,
                                                                                      result)]
        assert record["criteria"] == verdicts      # windows from after_event: moved alike
        assert record["metrics"] == res.summary(result)
        assert record["trajectory"] == cmp.downsample(result.data, 0.0, 6.0, 1.0)
    # the two gains differ after the loss (the event acts) and not before
    a, b = (r["trajectory"] for r in records)
    assert a["alpha"][:4] == b["alpha"][:4] and a["alpha"][4:] != b["alpha"][4:]


@pytest.mark.dask
def test_event_time_dispersion_same_runs_csv_on_1_and_2_workers(tmp_path, built_fmus):
    base = scenario_copy(tmp_path, "early_loss", ("stop_time = 100.0", "stop_time = 6.0"),
                         ("time = 60.0", "time = 3.0"), ("before = 60.0", "before = 2.0"))
    path = campaign_file(tmp_path, MC, base, "ev", dispersion='target = "event.elevator_loss.time"\n'
                         'distribution = "uniform"\nkind = "absolute"\nhalf_width = 1.0')
    path.write_text(path.read_text().replace("runs = 5", "runs = 3"))
    rows = []
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        assert campaign_cli(path, "--direct", "--workers", workers, "--results", out,
                            "--no-figures") == 0
        rows.append(rows_without_wall(out / "ev" / "runs.csv"))
    assert rows[0] == rows[1] and len(rows[0]) == 3
    times = [float(r["event.elevator_loss.time"]) for r in rows[0]]
    assert len(set(times)) == 3 and all(2.0 <= t <= 4.0 for t in times)
    assert all(r["status"] == "completed" for r in rows[0])
    # each run's loss acts at its own time: the criterion after it differs run to run
    held = [r["altitude held after the loss"] for r in rows[0]]
    assert len(set(held)) == 3


def test_time_and_until_dispersed_together_are_checked_jointly(tmp_path, infos):
    # stuck from 3 s to 5 s: time in [2.5, 3.5] and until in [4.5, 5.5] never cross
    text = campaign_file(tmp_path, MC, "stuck_elevator", "ev",
                         dispersion='target = "event.elevator_stuck.time"\n'
                         'distribution = "uniform"\nkind = "absolute"\nhalf_width = 0.5') \
        .read_text() + \
        ('[[monte_carlo.dispersions]]\ntarget = "event.elevator_stuck.until"\n'
         'distribution = "uniform"\nkind = "absolute"\nhalf_width = 0.5\n')
    (tmp_path / "ev.toml").write_text(text)
    specs = cmp.plan(cmp.load_campaign(tmp_path / "ev.toml"), infos)
    for s in specs:
        (e,) = s.scenario.events
        assert (e.time, e.until) == (s.values["event.elevator_stuck.time"],
                                     s.values["event.elevator_stuck.until"])
        assert e.action == "stuck" and 2.5 <= e.time < e.until <= 5.5
    # widened to 2 s each, some joint draws cross: refused on the bound, naming time's key
    (tmp_path / "ev.toml").write_text(text.replace("half_width = 0.5", "half_width = 2.0"))
    with pytest.raises(ScenarioError) as info:
        cmp.plan(cmp.load_campaign(tmp_path / "ev.toml"), infos)
    assert info.value.key == "monte_carlo.dispersions[0]"
    assert "the dispersion's bound: event.elevator_stuck.time = 5 s: stuck_elevator.toml: " \
        "events[0].until: 5 s must be after time 5 s" in str(info.value), str(info.value)


def test_a_sweep_that_makes_two_parameter_events_overlap_is_refused_at_check_time(tmp_path):
    """Each changed event is checked alone by the scenario's rules; the set is
    checked too: moving one parameter event into another's window on the same
    parameter is refused when the campaign file loads, naming the key."""
    base = scenario_copy(tmp_path, "two_pockets", ("[[events]]", '''[[events]]
name = "pocket_a"
time = 10.0
until = 20.0
set = "plant.rho0"
value = 1.1
relative = true

[[events]]
name = "pocket_b"
time = 30.0
until = 40.0
set = "plant.rho0"
value = 1.2
relative = true

[[events]]'''))
    # one after the other (b from 20 s, where a ends): accepted
    cmp.load_campaign(campaign_file(tmp_path, SWEEP, base, axis='target = "event.pocket_b.time"\n'
                                    'values = [20.0, 35.0]'))
    with pytest.raises(ScenarioError) as info:
        cmp.load_campaign(campaign_file(tmp_path, SWEEP, base, axis='target = "event.pocket_b.time"\n'
                                        'values = [15.0, 35.0]'))
    assert info.value.key == "sweep.axes[0]", str(info.value)
    assert "event.pocket_b.time = 15 s" in str(info.value) and "must not overlap" in str(info.value)
    assert "\n" not in str(info.value)

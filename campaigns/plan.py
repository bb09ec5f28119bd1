"""The plan of a campaign's runs: every run's values (dispersions drawn, sweep
grid points, sensitivity design rows), steps and events, checked against the
FMUs before anything runs, and each run's :class:`RunSpec` built when it is
asked for (:mod:`campaigns` describes the seeds)."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Mapping, Optional

import numpy as np

from study import events as _events
from cosim.timing import ConfigurationError, base_step, to_fraction
from study.criteria import criterion
from study.reader import Reader
from study.scenario import (Criterion, Scenario, ScenarioError, list_scenarios, read_toml_file,
                            resolve_vehicle)
from campaigns.format import Campaign, MAX_RUNS, Target, _scenario_limits


@dataclass(frozen=True)


class RunSpec:
    """Everything one run needs: plain data, picklable, the same on every worker."""

    index: int
    seed: Optional[int]
    values: Mapping[str, float]                     # target text -> value (runs.csv)
    scenario: Scenario                              # parameters and steps applied
    trajectory_interval: float


def run_seed(campaign_seed: int, index: int) -> int:
    """Run ``index``'s seed: 64 bits of ``SeedSequence(campaign_seed).spawn(...)[index]``."""
    child = np.random.SeedSequence(campaign_seed, spawn_key=(index,))
    return int(child.generate_state(1, dtype=np.uint64)[0])


def _grid_point(campaign: Campaign, i: int) -> dict[str, float]:
    """Grid point ``i`` of a sweep, in the order of ``itertools.product`` over the
    axes (the last axis fastest)."""
    where = []
    for axis in reversed(campaign.axes):
        i, k = divmod(i, len(axis.values))
        where.append(k)
    point = {}
    for axis, k in zip(campaign.axes, reversed(where)):
        for t in axis.targets:
            point[t.text] = axis.values[k]
    return point


def _grid_index(campaign: Campaign, where: list[int]) -> int:
    """The index of the grid point with value ``where[j]`` on axis ``j``."""
    i = 0
    for axis, k in zip(campaign.axes, where):
        i = i * len(axis.values) + k
    return i


def _targets(campaign: Campaign) -> dict[str, tuple[Target, str, str]]:
    """target text -> (target, key for messages, apply_to)."""
    if campaign.kind != "sweep":
        return {d.target.text: (d.target, d.key, d.apply_to) for d in campaign.dispersions}
    return {t.text: (t, a.key, a.apply_to) for a in campaign.axes for t in a.targets}


def _steps_of(campaign: Campaign, values: Mapping[str, float], key: str) -> dict[str, float]:
    s = campaign.scenario
    steps = dict(s.steps)
    changed = False
    for text, (t, k, _) in _targets(campaign).items():
        if t.kind == "step" and text in values:
            steps[t.component] = values[text]
            changed = True
            key = k
    if not changed:
        return steps
    where = ", ".join(f"{n} = {v:g} s" for n, v in steps.items())
    for comp, step in steps.items():
        if step <= 0:
            raise ScenarioError(campaign.path, key, f"step of {comp} = {step:g} s must be positive")
    try:
        base, _ = base_step(steps)
    except ConfigurationError as exc:
        raise ScenarioError(campaign.path, key, str(exc)) from None
    duration = to_fraction(s.stop_time) - to_fraction(s.start_time)
    for comp, step in steps.items():
        if (duration / to_fraction(step)).denominator != 1:
            raise ScenarioError(campaign.path, key, f"{comp} step {step:g} s does not divide the "
                                                    f"run's {float(duration):g} s into whole "
                                                    f"steps ({where})")
    for what, interval in (("output_interval", s.output_interval),
                           ("trajectory_interval", campaign.trajectory_interval)):
        if (to_fraction(interval) / base).denominator != 1:
            raise ScenarioError(campaign.path, key, f"the scenario's {what} {interval:g} s is not "
                                                    f"a multiple of the base step "
                                                    f"{float(base):g} s ({where})")
    _scenario_limits(campaign.path, key, s, steps, s.stop_time, f"{where}: ")
    return steps


def _raw_criteria(campaign: Campaign) -> Optional[list]:
    """The base scenario file's ``[[criteria]]`` tables as written (``after_event``
    unresolved), when an event's time or until is a target; else None."""
    if not any(t.kind == "event" and t.event_field != "value"
               for t, _, _ in _targets(campaign).values()):
        return None
    data = read_toml_file(campaign.scenario.path, "scenario", list_scenarios)[1]
    return list(data.get("criteria", []))


def _run_events(campaign: Campaign, values: Mapping[str, float], steps: Mapping[str, float],
                run: str, raw_criteria: Optional[list]) -> tuple[tuple, tuple[Criterion, ...]]:
    """A run's events and criteria: the base scenario's, with the event targets' values set.

    Each event a target changes is checked again by :func:`study.events.changed`
    (the scenario file's own rules: a time inside the run and before
    ``until``, a delay of whole steps of the receiver, a positive noise
    standard deviation...); so is every delay when the run's steps are not
    the scenario's.  A criterion whose window opens at an event
    (``after_event``) that moved is built again from its table
    (``raw_criteria``) with the scenario's own check (the window must hold
    samples inside the run).

    Raises
    ------
    ScenarioError
        Naming the campaign key of the target at fault, the run and the value.
    """
    s = campaign.scenario
    targets = _targets(campaign)
    changes: dict[str, dict[str, float]] = {}
    keys: dict[str, dict[str, str]] = {}
    for text, value in values.items():
        t, key, _ = targets[text]
        if t.kind == "event":
            changes.setdefault(t.name, {})[t.event_field] = value
            keys.setdefault(t.name, {})[t.event_field] = key
    step_key = next((k for t, k, _ in targets.values() if t.kind == "step"), "")
    restepped = dict(steps) != dict(s.steps)
    events, moved = [], {}
    for e in s.events:
        change = changes.get(e.name, {})
        delay = isinstance(e, _events.ConnectionEvent) and e.action == "delay"
        if not change and not (restepped and delay):
            events.append(e)
            continue
        try:
            new = _events.changed(e, change, steps, s.start_time, s.stop_time)
        except _events.EventError as exc:
            what = exc.key[len(e.key) + 1:]
            what = what if what in ("time", "until") else "value"
            mine = keys.get(e.name, {})
            key = mine.get(what) or next(iter(mine.values()), step_key)
            told = ", ".join(f"event.{e.name}.{f} = {v:.6g}{' s' if f != 'value' else ''}"
                             for f, v in change.items()) \
                or "the run's steps"
            raise ScenarioError(campaign.path, key, f"{run}{told}: {s.path.name}: {exc}") from None
        if new.time != e.time:
            moved[e.name] = new.time
        events.append(new)
    events = tuple(events)
    if changes:
        # a moved window may now overlap another event on the same parameter
        try:
            _events.check_overlaps(events)
        except _events.EventError as exc:
            name = next((n for n in changes if n in str(exc)), next(iter(changes)))
            key = next(iter(keys[name].values()))
            told = ", ".join(f"event.{n}.{f} = {v:.6g}{' s' if f != 'value' else ''}"
                             for n, c in changes.items() for f, v in c.items())
            raise ScenarioError(campaign.path, key, f"{run}{told}: {s.path.name}: {exc}") from None
    if not moved:
        return events, s.criteria
    tables = {t.get("name"): (j, t) for j, t in enumerate(raw_criteria or [])
              if isinstance(t, dict)}
    criteria = []
    for c in s.criteria:
        j, table = tables.get(c.name, (None, {}))
        name = table.get("after_event")
        if name not in moved:
            criteria.append(c)
            continue
        try:
            resolved = _events.criteria_windows([table], events)[0]
            criteria.append(criterion(Reader(s.path, resolved, f"criteria[{j}]."),
                                       s.start_time, s.stop_time, s.output_interval))
        except (_events.EventError, ScenarioError) as exc:
            key = keys[name].get("time") or next(iter(keys[name].values()))
            raise ScenarioError(campaign.path, key, f"{run}event.{name}.time = "
                                                    f"{moved[name]:.6g} s moves the window of "
                                                    f"criterion {c.name!r}: {exc}") from None
    return events, tuple(criteria)


def nominal_values(campaign: Campaign, infos: Mapping) -> dict[str, float]:
    """Each target's nominal value: the base scenario's (its event's field for
    ``event.NAME.FIELD``), else the FMU's start value."""
    merged = resolve_vehicle(campaign.scenario, infos)
    events = {e.name: e for e in campaign.scenario.events}
    out = {}
    for text, (t, key, _) in _targets(campaign).items():
        if t.kind == "step":
            out[text] = float(campaign.scenario.steps[t.component])
            continue
        if t.kind == "event":
            out[text] = float(getattr(events[t.name], t.event_field))
            continue
        comp = "plant" if t.kind == "vehicle" else t.component
        v = infos[comp].variables.get(t.name)
        if v is None or v.causality != "parameter":
            what = ("the plant (a vehicle parameter is one the plant declares)"
                    if t.kind == "vehicle" else infos[comp].model_name)
            params = ", ".join(sorted(infos[comp].names("parameter")))
            raise ScenarioError(campaign.path, f"{key}.target",
                                f"{text!r}: {what} has no parameter {t.name!r} "
                                f"(its parameters: {params})")
        if v.type not in ("Real", "Integer"):
            raise ScenarioError(campaign.path, f"{key}.target",
                                f"{text!r} is {v.type}; only Real and Integer parameters "
                                "can be dispersed or swept")
        if campaign.kind != "sweep" and v.type != "Real":
            raise ScenarioError(campaign.path, f"{key}.target",
                                f"{text!r} is {v.type}; only Real parameters are dispersed")
        out[text] = float(merged[comp].get(t.name, v.start))
    return out


def _carriers(name: str, infos: Mapping) -> list[str]:
    return [c for c, info in infos.items()
            if name in info.variables and info.variables[name].causality == "parameter"]


def _check_value(campaign: Campaign, infos, t: Target, key: str, value: float, run: str):
    comp = "plant" if t.kind == "vehicle" else t.component
    v = infos[comp].variables[t.name]
    unit = f" {v.unit}" if v.unit else ""
    if v.type == "Integer" and value != int(value):
        raise ScenarioError(campaign.path, key, f"{run}{t.text} = {value!r} is not an integer "
                                                f"({infos[comp].model_name}.{t.name} is Integer)")
    if v.minimum is not None and value < v.minimum:
        raise ScenarioError(campaign.path, key, f"{run}{t.text} = {value:.6g}{unit} is below the "
                                                f"minimum {v.minimum:g} of "
                                                f"{infos[comp].model_name}.{t.name}")
    if v.maximum is not None and value > v.maximum:
        raise ScenarioError(campaign.path, key, f"{run}{t.text} = {value:.6g}{unit} is above the "
                                                f"maximum {v.maximum:g} of "
                                                f"{infos[comp].model_name}.{t.name}")


def _check_event_values(campaign: Campaign, events, parameters, infos, values, run: str):
    """A parameter event a target changes must set a value inside the parameter's
    declared range (:func:`study.events.check_against_models`), with the run's
    parameters (a relative event multiplies the run's starting value)."""
    targets = _targets(campaign)
    mine = {targets[text][0].name: targets[text][1] for text in values
            if targets[text][0].kind == "event"}
    try:
        _events.check_against_models([e for e in events if e.name in mine], parameters, infos)
    except _events.EventError as exc:
        name = next(e.name for e in events if exc.key.startswith(e.key + "."))
        told = ", ".join(f"{text} = {v:.6g}" for text, v in values.items()
                         if text.startswith(f"event.{name}."))
        raise ScenarioError(campaign.path, mine[name], f"{run}{told}: "
                                                       f"{campaign.scenario.path.name}: {exc}") \
            from None


class Plan(Sequence):
    """The runs of a campaign, each built when it is asked for (``plan[i]``).

    A sequence of :class:`RunSpec`: ``len(plan)`` runs, ``plan[i]`` (or a
    slice) draws run ``i``'s values, applies them and checks them, in a few
    tens of microseconds, holding nothing of the runs it built; so the
    driver submits the runs as workers free up and the largest campaign
    (:data:`MAX_RUNS`) starts in seconds with bounded memory.  Made by
    :func:`plan`, which has checked every run before returning it.
    """

    def __init__(self, campaign: Campaign, infos: Mapping, runs: int):
        self.campaign, self.infos, self.runs = campaign, infos, runs
        self.nominal = nominal_values(campaign, infos)
        self.targets = _targets(campaign)
        self.merged = resolve_vehicle(campaign.scenario, infos)
        self.raw = _raw_criteria(campaign)
        self._design = None     # a sensitivity campaign's sample matrix, made when first used

    def __len__(self) -> int:
        return self.runs

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self.spec(j) for j in range(*i.indices(self.runs))]
        if i < 0:
            i += self.runs
        if not 0 <= i < self.runs:
            raise IndexError(f"run {i} of a plan of {self.runs} runs")
        return self.spec(i)

    def __iter__(self):
        return (self.spec(i) for i in range(self.runs))

    def seed(self, i: int) -> Optional[int]:
        return run_seed(self.campaign.seed, i) if self.campaign.kind == "monte_carlo" else None

    def values(self, i: int, seed: Optional[int] = None) -> dict[str, float]:
        """Run ``i``'s target values (Monte Carlo: drawn from its own seed)."""
        c = self.campaign
        if c.kind == "sensitivity":   # row i of the design (campaigns.sensitivity.design)
            if self._design is None:
                from campaigns import sensitivity as sens
                self._design = sens.design(c.sensitivity, c.dispersions)
            return {d.target.text: d.at(x, self.nominal[d.target.text])
                    for d, x in zip(c.dispersions, self._design[i])}
        if c.kind != "monte_carlo":
            return _grid_point(c, i)
        rng = np.random.default_rng(self.seed(i) if seed is None else seed)
        return {d.target.text: d.draw(rng, self.nominal[d.target.text]) for d in c.dispersions}

    def spec(self, i: int) -> RunSpec:
        """Run ``i``, its values applied and checked (:class:`study.scenario.ScenarioError`
        naming the key, the run and the value)."""
        campaign, infos, targets = self.campaign, self.infos, self.targets
        seed = self.seed(i)
        values = self.values(i, seed)
        parameters = {c: dict(p) for c, p in self.merged.items()}
        for text, value in values.items():
            t, key, apply_to = targets[text]
            if t.kind in ("step", "event"):
                continue
            _check_value(campaign, infos, t, key, value, f"run {i}: ")
            comps = ([t.component] if t.kind == "parameter" else
                     ["plant"] if apply_to == "plant" else _carriers(t.name, infos))
            # apply_to = "plant": the controllers keep their nominal value (the
            # scenario's [vehicle] value, merged into them by resolve_vehicle)
            for comp in comps:
                v = infos[comp].variables[t.name]
                parameters[comp][t.name] = int(value) if v.type == "Integer" else value
        steps = _steps_of(campaign, values, targets[next(iter(targets))][1])
        events, criteria = _run_events(campaign, values, steps, f"run {i}: ", self.raw)
        _check_event_values(campaign, events, parameters, infos, values, f"run {i}: ")
        scenario = replace(campaign.scenario, parameters=parameters, vehicle={}, steps=steps,
                           events=events, criteria=criteria)
        return RunSpec(i, seed, dict(values), scenario, campaign.trajectory_interval)

    def check(self) -> None:
        """Check every run before anything runs, each check once.

        What a run's check depends on decides how: a bounded draw (uniform,
        truncated normal) of a parameter is checked on its two bounds, a swept
        parameter on each of its axis's values, a sweep's steps and events on
        each combination of the axes that carry them (:func:`load_campaign`);
        a draw without bounds (a normal without ``truncate``) of a parameter
        that declares a minimum or a maximum is checked run by run on its
        values (about 25 us per run); any event target (whose fields are
        checked together, with the run's parameters) by a pass of every
        run's :meth:`spec` (about 0.2 ms per run).
        """
        campaign, infos, base = self.campaign, self.infos, self.campaign.scenario
        by_run = any(t.kind == "event" for t, _, _ in self.targets.values())
        unbounded = []      # dispersions without bounds on a parameter with a declared range
        if campaign.kind != "sweep":
            for d in campaign.dispersions:
                b = d.bounds(self.nominal[d.target.text])
                if b is None:
                    comp = "plant" if d.target.kind == "vehicle" else d.target.component
                    v = infos[comp].variables[d.target.name] if comp else None
                    if v is None or v.minimum is not None or v.maximum is not None:
                        unbounded.append(d)
                    continue
                for value in b:
                    if d.target.kind == "event":
                        # the event's other fields at their nominal values (dispersions
                        # are symmetric: a bound refused here is reached by some joint
                        # draw); the joint draws are checked run by run below
                        _run_events(campaign, {d.target.text: value}, base.steps,
                                    "the dispersion's bound: ", self.raw)
                    else:
                        _check_value(campaign, infos, d.target, d.key, value,
                                     "the dispersion's bound ")
        elif not by_run:
            for axis in campaign.axes:
                for k, value in enumerate(axis.values):
                    for t in axis.targets:
                        if t.kind not in ("step", "event"):
                            where = [0] * len(campaign.axes)
                            where[campaign.axes.index(axis)] = k
                            _check_value(campaign, infos, t, axis.key, value,
                                         f"run {_grid_index(campaign, where)}: ")
        if by_run:
            for i in range(self.runs):
                self.spec(i)
        elif unbounded:     # the values alone (about 25 us per run)
            for i in range(self.runs):
                values = self.values(i)
                for d in unbounded:
                    _check_value(campaign, infos, d.target, d.key, values[d.target.text],
                                 f"run {i}: ")


def plan(campaign: Campaign, infos: Mapping, runs: Optional[int] = None) -> Plan:
    """Every run of ``campaign``, checked: a :class:`Plan` that builds each run's
    seed, values and resolved scenario when asked for it.

    Parameters
    ----------
    campaign : Campaign
    infos : mapping of component name to :class:`cosim.instance.ModelInfo`
        The built FMUs' modelDescriptions (:func:`study.runner.prepare` reads them).
    runs : int, optional
        Monte Carlo only: the number of runs instead of the file's (runs 0..runs-1
        get the same values as in a campaign of any other size), at most
        :data:`MAX_RUNS`.

    Raises
    ------
    ScenarioError
        A target the FMUs do not declare, a value outside a parameter's
        declared range, steps that do not fit together, an event field the
        scenario file would refuse, too many runs.
    """
    if runs is not None and campaign.kind != "monte_carlo":
        raise ScenarioError(campaign.path, campaign.kind,
                            "--runs applies to Monte Carlo campaigns; a sweep runs its whole "
                            "grid, a sensitivity study its whole design")
    if runs is not None and not 1 <= runs <= MAX_RUNS:
        raise ScenarioError(campaign.path, "monte_carlo.runs",
                            f"--runs {runs}: expected an integer in [1, {MAX_RUNS}]")
    p = Plan(campaign, infos, campaign.runs if runs is None else runs)
    if campaign.kind == "sensitivity":
        from campaigns import sensitivity as sens
        sens.check_outputs(campaign, infos)
    p.check()
    return p


def fingerprint(campaign: Campaign) -> str:
    """A hash of the campaign file and its base scenario: what every run's values
    and set-up come from (run ``i``'s are the same whatever the number of runs).
    ``--resume`` refuses a journal of another fingerprint."""
    digest = hashlib.sha256()
    digest.update(campaign.text.encode())
    digest.update(campaign.scenario.path.read_bytes())
    return digest.hexdigest()

"""Robustness campaigns: Monte Carlo dispersions and parameter sweeps of the closed loop.

A campaign file (TOML, ``scenarios/campaigns/NAME.toml``) names a base
scenario and either

* ``[monte_carlo]``: a number of runs, a seed and ``[[monte_carlo.dispersions]]``,
  each drawing one target parameter from a uniform or normal distribution,
  relative to its nominal value or absolute, optionally truncated; or
* ``[sweep]``: ``[[sweep.axes]]``, one or two, each a list of values for one
  target (or several targets set to the same value), run as a full grid.
* ``[sensitivity]``: uncertain parameters, each uniform over a range, a
  method (``sobol``: Saltelli's design and Sobol indices; ``morris``:
  elementary effects), a seed and the outputs to analyse; the table, the
  design and the indices are :mod:`campaigns.sensitivity`'s (the parameters
  are held as uniform :class:`Dispersion` s, so they are checked and
  applied as Monte Carlo dispersions are; run ``i`` is the design's row
  ``i``).

A target is ``component.parameter`` (any FMU's parameter, e.g. ``plant.m``,
``inner.k``), ``vehicle.NAME`` (a vehicle parameter: by default only the
plant, the truth, gets the drawn value while the controllers' nominal models
keep theirs -- model mismatch; ``apply_to = "both"`` gives every FMU that
declares it the same value), ``step.component`` (a communication step,
checked to stay commensurate with the others and with the run's duration)
or ``event.NAME.FIELD``: a field of the base scenario's event named ``NAME``
(:mod:`study.events`) -- ``value`` (a connection event's gain, bias, delay
[s], noise standard deviation or override; a parameter event's value or
factor), ``time`` [s] or ``until`` [s].  Each run's events are the base
scenario's with the drawn fields set and checked again by
:func:`study.events.changed` (the same rules as in a scenario file), and
criteria whose window starts at a moved event (``after_event``) move with
it.

This module reads the file (:func:`load_campaign`; every refusal is a one-line
:class:`study.scenario.ScenarioError` naming the key, exit code 2 in the CLI;
every run passes a scenario file's run limits, and a campaign holds at most
:data:`MAX_RUNS` runs, refused before any value is built) and re-exports its
modules' names, so ``import campaigns as cmp; cmp.X`` is the one
import: :mod:`campaigns.format` (the file's parts and the checks of their
keys), :mod:`campaigns.plan` (:class:`Plan`: every run's values checked
before anything runs, each run built when it is asked for, so the plan's size
costs no memory: run ``i``'s seed comes from ``numpy.random.SeedSequence(seed,
spawn_key=(i,))``, the ``i``-th child of ``SeedSequence(seed).spawn``, so a
run's values do not depend on how many runs there are or on which worker runs
it) and :mod:`campaigns.run` (:func:`run_one`, the plain function of one
run that the Dask driver (:mod:`tooling.campaign`) maps over the plan and that
the tests call directly).  Metrics and criteria are :mod:`study.results`' (one
definition of each).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path

from cosim.timing import to_fraction
from study.reader import Reader
from study.scenario import (SCENARIO_DIR, ScenarioError, load_scenario, read_name_and_description,
                            read_toml_file, scenario_path)
from study.signals import TRAJECTORY_UNITS  # noqa: F401
# The parts' names, re-exported: ``from cosim import campaign as cmp; cmp.X`` is the one import.
from campaigns.format import (  # noqa: F401
    APPLY_TO,
    Axis,
    CAMPAIGN_DIR,
    Campaign,
    DISTRIBUTIONS,
    Dispersion,
    KINDS,
    MAX_RUNS,
    MIN_TRUNCATED_MASS,
    SPACINGS,
    STATUSES,
    Target,
    _apply_to,
    _axis,
    _dispersion,
    _event_target,
    _least_truncate,
    _scenario_limits,
    _target,
    _unique_targets,
    _with_stop_time,
    campaign_path,
    list_campaigns)
from campaigns.plan import (  # noqa: F401
    Plan,
    RunSpec,
    _carriers,
    _check_event_values,
    _check_value,
    _grid_index,
    _grid_point,
    _raw_criteria,
    _run_events,
    _steps_of,
    _targets,
    fingerprint,
    nominal_values,
    plan,
    run_seed)
from campaigns.run import (  # noqa: F401
    RUNTIME_FMU,
    _HASH_CACHE,
    _LOADED_BUILD,
    _failure_time,
    attach_direct_runtime,
    build_hashes,
    build_id,
    check_build,
    downsample,
    error_record,
    file_hash,
    journal_line,
    loaded_build,
    run_batch_on_worker,
    run_on_worker,
    run_one,
    runtime_of_process)


def load_campaign(name_or_path: str | Path) -> Campaign:
    """Read and check a campaign file on its own (the FMUs are checked by :func:`plan`).

    Raises
    ------
    ScenarioError
        Naming the file, the key and the reason.
    """
    path = campaign_path(name_or_path)
    text, data = read_toml_file(path, "campaign", list_campaigns)
    r = Reader(path, data)
    name, description = read_name_and_description(r)
    base = r.string("scenario")
    base_path = scenario_path(base)
    if not base_path.is_absolute() and base_path.parent != SCENARIO_DIR and (
            path.parent / base_path).exists():
        base_path = path.parent / base_path
    try:
        scenario = load_scenario(base_path)
    except ScenarioError as exc:
        raise r.error("scenario", f"{base!r}: {exc}") from None
    stop = r.number("stop_time", required=False, unit="s")
    dropped: list[str] = []
    if stop is not None:
        scenario, dropped = _with_stop_time(r, scenario, stop)
    interval = r.number("trajectory_interval", required=False, default=1.0, unit="s",
                        positive=True)
    if (to_fraction(interval) / to_fraction(scenario.output_interval)).denominator != 1:
        raise r.error("trajectory_interval", f"{interval:g} s is not a multiple of the "
                                             f"scenario's output_interval "
                                             f"{scenario.output_interval:g} s")

    if sum(map(r.has, ("monte_carlo", "sweep", "sensitivity"))) != 1:
        raise r.error("monte_carlo", "give exactly one of [monte_carlo], [sweep] and "
                                     "[sensitivity]")
    common = dict(path=path, name=name, description=description, scenario=scenario,
                  trajectory_interval=interval, dropped_criteria=tuple(dropped), text=text)
    if r.has("sensitivity"):   # campaigns.sensitivity: the table, the design, the indices
        from campaigns import sensitivity as sens
        s, parameters, runs = sens.read(r, scenario, MAX_RUNS)
        r.finish()
        return Campaign(kind="sensitivity", runs=runs, seed=s.seed, dispersions=parameters,
                        sensitivity=s, **common)
    if r.has("monte_carlo"):
        mc = r.sub("monte_carlo")
        runs = mc.table.get("runs")
        mc.used.add("runs")
        if isinstance(runs, bool) or not isinstance(runs, int) or not 1 <= runs <= MAX_RUNS:
            raise mc.error("runs", f"expected an integer in [1, {MAX_RUNS}], got {runs!r}")
        seed = mc.table.get("seed")
        mc.used.add("seed")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise mc.error("seed", f"expected a non-negative integer, got {seed!r}")
        tables = mc.list_of("dispersions", dict, required=True)
        if not tables:
            raise mc.error("dispersions", "empty: give at least one [[monte_carlo.dispersions]]")
        dispersions = tuple(_dispersion(Reader(path, t, f"{mc.key('dispersions')}[{i}]."),
                                        scenario.events)
                            for i, t in enumerate(tables))
        _unique_targets(path, [(d.key, d.target) for d in dispersions])
        mc.finish()
        r.finish()
        return Campaign(kind="monte_carlo", runs=runs, seed=seed, dispersions=dispersions,
                        **common)
    sw = r.sub("sweep")
    tables = sw.list_of("axes", dict, required=True)
    if not 1 <= len(tables) <= 2:
        raise sw.error("axes", f"a sweep has one or two axes, got {len(tables)}")
    axes = tuple(_axis(Reader(path, t, f"{sw.key('axes')}[{i}]."), scenario.events)
                 for i, t in enumerate(tables))
    _unique_targets(path, [(a.key, t) for a in axes for t in a.targets])
    sw.finish()
    r.finish()
    runs = math.prod(len(a.values) for a in axes)
    if runs > MAX_RUNS:   # refused before the grid is built
        sizes = " x ".join(str(len(a.values)) for a in axes)
        raise sw.error("axes", f"the grid of {sizes} = {runs} runs is above the limit of "
                               f"{MAX_RUNS:.0e} runs of a campaign")
    campaign = Campaign(kind="sweep", runs=runs, seed=None, axes=axes, **common)
    raw = _raw_criteria(campaign)
    # every grid point's steps, events and event windows are checked now: they
    # depend on the axes that carry a step or an event target only, so each of
    # their combinations is checked once (the other axes at their first value)
    carrying = [j for j, a in enumerate(axes) if any(t.kind in ("step", "event")
                                                      for t in a.targets)]
    for combo in itertools.product(*(range(len(axes[j].values)) for j in carrying)):
        where = [0] * len(axes)
        for j, k in zip(carrying, combo):
            where[j] = k
        i = _grid_index(campaign, where)
        values = _grid_point(campaign, i)
        steps = _steps_of(campaign, values, f"{axes[0].key}")
        _run_events(campaign, values, steps, f"run {i}: ", raw)
    return campaign


def for_direct_loop(campaign: Campaign) -> Campaign:
    """The campaign with the criteria the direct loop cannot evaluate dropped (and said so):
    :mod:`study.direct` records :data:`study.direct.COLUMNS` only."""
    from study.direct import COLUMNS

    s = campaign.scenario
    kept = tuple(c for c in s.criteria if all(x in COLUMNS for x in c.signals()))
    dropped = tuple(f"{c.name} (not recorded by --direct)" for c in s.criteria if c not in kept)
    return replace(campaign, scenario=replace(s, criteria=kept),
                   dropped_criteria=campaign.dropped_criteria + dropped)



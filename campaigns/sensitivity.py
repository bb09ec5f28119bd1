"""Global sensitivity campaigns: variance-based (Sobol) and elementary-effect (Morris) indices.

A campaign file with a ``[sensitivity]`` table (instead of ``[monte_carlo]``
or ``[sweep]``) names the uncertain parameters, each uniform over a range,
and how to sample them::

    [sensitivity]
    method = "sobol"          # or "morris"
    seed = 2004
    samples = 256             # sobol: N, a power of 2 -> N (D + 2) runs
                              #        (N (2 D + 2) with second_order = true)
    second_order = false      # sobol only: the S2 indices of every pair
    trajectories = 20         # morris: r trajectories -> r (D + 1) runs
    levels = 4                # morris only: the grid's levels, even
    outputs = ["..."]         # criteria of the base scenario (their values) or
                              # run metrics (study.results.summary); default:
                              # every criterion

    [[sensitivity.parameters]]
    target = "plant.m"        # the targets of Monte Carlo dispersions
    kind = "relative"         # value = nominal (1 + x) or nominal + x
    half_width = 0.03         # x uniform in [-half_width, half_width]

SALib does the sampling (:func:`SALib.sample.sobol.sample`, Saltelli's
scheme on a scrambled Sobol' sequence; :func:`SALib.sample.morris.sample`)
and the estimation (:func:`SALib.analyze.sobol.analyze`: first-order S1 and
total ST with Jansen's and Saltelli's estimators, bootstrap confidence
intervals; :func:`SALib.analyze.morris.analyze`: mu, mu* and sigma of the
elementary effects).  The design (the sample matrix) depends on the seed,
the method, its sizes and the parameters' ranges only; run ``i`` is its row
``i``; the bootstrap of the confidence intervals is seeded with the
campaign's seed.  So the indices are a function of the runs' outputs, which
are bit-identical whatever the workers, and identical after ``--resume``.

**Failed runs** (status ``failed`` or ``error``: the run did not reach its
stop time, so its criterion values are those of a shorter flight) have no
output value.  An estimator over the design needs every row, and setting a
failed run to some value would attribute to the parameters whatever that
value is; so an output's indices are *refused* when any run lacks a finite
value of it, and the refusal gives the count and the run ids (and the runs
stay in ``runs.csv``).  An output that takes one value over every run has
no variance to attribute and is refused too.

This module holds the ``[sensitivity]`` table's checks (one-line
:class:`study.scenario.ScenarioError` naming the key, as every campaign
file), the design and the analysis; :mod:`campaigns.sensitivity_report` writes
``indices.csv`` and the figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Optional, Sequence

import numpy as np

from study.reader import Reader
from study.scenario import ScenarioError

METHODS = ("sobol", "morris")
CONFIDENCE = 0.95
"""The confidence level of every interval (SALib's ``conf_level``)."""
RESAMPLES = 1000
"""Bootstrap resamples of the confidence intervals (SALib's ``num_resamples``)."""


@dataclass(frozen=True)
class Sensitivity:
    """A checked ``[sensitivity]`` table; the parameters are the campaign's ``dispersions``
    (uniform, :class:`campaigns.Dispersion`)."""

    method: str
    seed: int
    samples: Optional[int]          # sobol: N
    second_order: bool
    trajectories: Optional[int]     # morris: r
    levels: Optional[int]
    outputs: tuple[str, ...]


def runs_of(s: Sensitivity, d: int) -> int:
    """The number of runs of the design with ``d`` parameters."""
    if s.method == "sobol":
        return s.samples * ((2 * d + 2) if s.second_order else (d + 2))
    return s.trajectories * (d + 1)


def _integer(r: Reader, name: str, least: int, default=None, required=True):
    if not r.has(name):
        if required:
            raise r.error(name, "missing (required)")
        return default
    value = r.table[name]
    r.used.add(name)
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise r.error(name, f"expected an integer >= {least}, got {value!r}")
    return value


def _parameter(r: Reader, events):
    import campaigns as cmp

    target = cmp._target(r, r.key("target"), r.string("target"), events)
    if target.kind == "step":
        raise r.error("target", f"{target.text!r}: a communication step is swept, not an "
                                "uncertain parameter")
    kind = r.string("kind", required=False, default="relative", choices=cmp.KINDS)
    half_width = r.number("half_width", positive=True)
    if kind == "relative" and half_width >= 1.0:
        raise r.error("half_width", f"a relative range of {half_width:g} (x {100 * half_width:g} "
                                    "%) can reach zero or change the sign of the parameter")
    apply_to = cmp._apply_to(r, [target])
    r.finish()
    return cmp.Dispersion(target, r.prefix.rstrip("."), "uniform", kind, half_width, None, None,
                          apply_to)


def read(r: Reader, scenario, max_runs: int):
    """The ``[sensitivity]`` table of the campaign file read by ``r``:
    (:class:`Sensitivity`, parameters, number of runs).

    Raises
    ------
    ScenarioError
        One line naming the key, the value and the reason.
    """
    import campaigns as cmp

    se = r.sub("sensitivity")
    method = se.string("method", choices=METHODS)
    seed = _integer(se, "seed", 0)
    own = {"sobol": ("samples", "second_order"), "morris": ("trajectories", "levels")}
    for other, keys in own.items():
        for key in keys:
            if other != method and se.has(key):
                raise se.error(key, f"applies to method {other!r} only (method {method!r} "
                                    f"takes {', '.join(own[method])})")
    samples = trajectories = levels = None
    second_order = False
    if method == "sobol":
        samples = _integer(se, "samples", 2)
        if samples & (samples - 1):
            below = 1 << (samples.bit_length() - 1)
            raise se.error("samples", f"{samples} is not a power of 2 (the Sobol' sequence's "
                                      f"balance holds for 2^k points): give {below} or "
                                      f"{2 * below}")
        if se.has("second_order"):
            second_order = se.table["second_order"]
            se.used.add("second_order")
            if not isinstance(second_order, bool):
                raise se.error("second_order", f"expected true or false, got {second_order!r}")
    else:
        trajectories = _integer(se, "trajectories", 2)
        levels = _integer(se, "levels", 2, default=4, required=False)
        if levels % 2:
            raise se.error("levels", f"{levels} is odd: Morris' steps of levels / (2 (levels - "
                                     "1)) need an even number of levels")
    criteria = [c.name for c in scenario.criteria]
    if se.has("outputs"):
        outputs = se.list_of("outputs", str)
        if not outputs:
            raise se.error("outputs", "empty list (omit it for every criterion)")
        if len(set(outputs)) != len(outputs):
            raise se.error("outputs", f"an output is named twice: {outputs}")
        for name in outputs:
            if name not in criteria and not _looks_like_metric(name):
                known = "; ".join(criteria) or "none"
                raise se.error("outputs", f"{name!r} is no criterion of the base scenario "
                                          f"(its criteria: {known}) and no run metric")
    else:
        outputs = criteria
        if not outputs:
            raise se.error("outputs", "the base scenario has no criteria: name the run "
                                      "metrics to analyse")
    tables = se.list_of("parameters", dict, required=True)
    if len(tables) < 2:
        raise se.error("parameters", f"{len(tables)} parameter(s): a ranking needs at least "
                                     "two [[sensitivity.parameters]]")
    parameters = tuple(_parameter(Reader(r.path, t, f"{se.key('parameters')}[{i}]."),
                                  scenario.events)
                       for i, t in enumerate(tables))
    cmp._unique_targets(r.path, [(p.key, p.target) for p in parameters])
    s = Sensitivity(method, seed, samples, second_order, trajectories, levels, tuple(outputs))
    runs = runs_of(s, len(parameters))
    if runs > max_runs:   # refused before anything is sampled
        size = "samples" if method == "sobol" else "trajectories"
        raise se.error(size, f"{getattr(s, size)} {size} x {len(parameters)} parameters = "
                             f"{runs} runs, above the limit of {max_runs:.0e} runs of a "
                             "campaign")
    se.finish()
    return s, parameters, runs


def _looks_like_metric(name: str) -> bool:
    """A metric's name as :func:`study.results.summary` writes them (checked against
    the metrics the FMUs can give by :func:`check_outputs`)."""
    return bool(name) and all(ch.isalnum() or ch == "_" for ch in name)


def check_outputs(campaign, infos: Mapping) -> None:
    """Every output that is not a criterion is a metric :func:`study.results.summary`
    gives for a run that records the FMUs' outputs.

    Raises
    ------
    ScenarioError
        At ``sensitivity.outputs``, naming the output and the metrics there are.
    """
    from study import results as res
    from cosim.master import SimulationResult

    criteria = {c.name for c in campaign.scenario.criteria}
    columns = [f"{comp}.{name}" for comp, info in infos.items()
               for name in info.names("output")]
    data = np.zeros(2, dtype=[("time", float)] + [(c, float) for c in columns])
    data["time"] = [campaign.scenario.start_time, campaign.scenario.stop_time]
    fake = SimulationResult(data=data, complete=True, error=None, units={}, descriptions={},
                            steps={}, base_step=1.0, ratios={}, algorithm="", init_order=[],
                            wall_time=0.0, start_time=campaign.scenario.start_time,
                            stop_time=campaign.scenario.stop_time)
    metrics = list(res.summary(fake))
    for name in campaign.sensitivity.outputs:
        dropped = next((d for d in campaign.dropped_criteria if d.startswith(name)), None)
        if dropped is not None:
            raise ScenarioError(campaign.path, "sensitivity.outputs",
                                f"{name!r}: the criterion is not evaluated in this campaign "
                                f"({dropped}; outside the run's stop time otherwise)")
        if name not in criteria and name not in metrics:
            raise ScenarioError(campaign.path, "sensitivity.outputs",
                                f"{name!r} is no criterion of the base scenario and no run "
                                f"metric (the metrics: {', '.join(metrics)})")


def problem(parameters) -> dict:
    """SALib's problem: each parameter's offset x in [-half_width, half_width]."""
    return {"num_vars": len(parameters), "names": [p.target.text for p in parameters],
            "bounds": [[-p.half_width, p.half_width] for p in parameters]}


def design(s: Sensitivity, parameters) -> np.ndarray:
    """The sample matrix (runs x parameters) of offsets x: row ``i`` is run ``i``'s.

    A function of the seed, the method, its sizes and the ranges only.
    """
    import warnings

    from SALib.sample import morris, sobol

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # SALib's notes on N and on the legacy API
        if s.method == "sobol":
            x = sobol.sample(problem(parameters), s.samples, calc_second_order=s.second_order,
                             seed=s.seed)
        else:
            x = morris.sample(problem(parameters), s.trajectories, num_levels=s.levels,
                              seed=s.seed)
    return np.asarray(x, dtype=float)


def output_value(record: dict, name: str) -> Optional[float]:
    """Run ``record``'s value of output ``name`` (a criterion's value, else a metric);
    None for a run that did not complete or has no finite value."""
    if record.get("status") != "completed":
        return None
    for n, value, _ in record.get("criteria") or []:
        if n == name:
            break
    else:
        value = (record.get("metrics") or {}).get(name)
    if value is None or not math.isfinite(value):
        return None
    return float(value)


def analyse(campaign, records: Sequence[dict]) -> dict:
    """The indices of every output (the ``sensitivity`` entry of ``summary.json``).

    Per output: ``status`` (``computed``, or ``refused`` with ``reason``),
    ``runs_without_value`` (the count) and ``runs_without_value_ids`` (the
    first 50), ``ranking`` (the parameters, most influential first: by ST for
    Sobol, mu* for Morris) and ``separated`` (for each neighbour pair of the
    ranking, whether their confidence intervals are disjoint), and per
    parameter S1, S1_conf, ST, ST_conf (and S2, S2_conf over the pairs) or mu,
    mu_star, mu_star_conf, sigma.  The intervals are +- ``*_conf`` at
    :data:`CONFIDENCE` (bootstrap, :data:`RESAMPLES` resamples).  Sobol:
    ``convergence``, S1 and ST of the first half of the design (the design
    of N / 2) and their largest change to those of N.
    """
    import warnings

    from SALib.analyze import morris, sobol

    s: Sensitivity = campaign.sensitivity
    params = campaign.dispersions
    names = [p.target.text for p in params]
    runs = runs_of(s, len(params))
    by_run = {r["run"]: r for r in records}
    x = design(s, params)
    out = {"method": s.method, "seed": s.seed, "parameters": names,
           "runs": runs, "confidence": CONFIDENCE, "resamples": RESAMPLES,
           "samples": s.samples, "second_order": s.second_order,
           "trajectories": s.trajectories, "levels": s.levels,
           "failed_runs": sum(1 for i in range(runs)
                              if by_run.get(i, {}).get("status") not in (None, "completed")),
           "missing_runs": sum(1 for i in range(runs) if i not in by_run),
           "outputs": {}}
    for name in s.outputs:
        y = [output_value(by_run[i], name) if i in by_run else None for i in range(runs)]
        missing = [i for i, v in enumerate(y) if v is None]
        entry = {"status": "refused", "runs_without_value": len(missing),
                 "runs_without_value_ids": missing[:50]}
        out["outputs"][name] = entry
        if missing:
            not_run = sum(1 for i in missing if i not in by_run)
            parts = []
            if len(missing) - not_run:
                parts.append(f"{len(missing) - not_run} runs did not complete or have no value")
            if not_run:
                parts.append(f"{not_run} runs were not run")
            shown = ", ".join(map(str, missing[:10])) + (", ..." if len(missing) > 10 else "")
            entry["reason"] = (f"{' and '.join(parts)} (runs {shown}): an index over the design "
                               "needs every run")
            continue
        y = np.asarray(y, float)
        if np.all(y == y[0]):
            entry["reason"] = f"the same value {y[0]:.6g} in every run: no variance to attribute"
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if s.method == "sobol":
                si = sobol.analyze(problem(params), y, calc_second_order=s.second_order,
                                   num_resamples=RESAMPLES, conf_level=CONFIDENCE, seed=s.seed)
            else:
                si = morris.analyze(problem(params), x, y, num_resamples=RESAMPLES,
                                    conf_level=CONFIDENCE, num_levels=s.levels, seed=s.seed)
        entry["status"] = "computed"
        entry["variance"] = float(np.var(y))
        if s.method == "sobol":
            keys = ("S1", "S1_conf", "ST", "ST_conf")
            rank_by, conf_of = "ST", "ST_conf"
        else:
            keys = ("mu", "mu_star", "mu_star_conf", "sigma")
            rank_by, conf_of = "mu_star", "mu_star_conf"
        entry["indices"] = {n: {k: float(si[k][j]) for k in keys} for j, n in enumerate(names)}
        if s.method == "sobol" and s.second_order:
            entry["S2"] = {f"{names[a]} x {names[b]}": {"S2": float(si["S2"][a, b]),
                                                        "S2_conf": float(si["S2_conf"][a, b])}
                           for a in range(len(names)) for b in range(a + 1, len(names))}
        if s.method == "sobol" and s.samples >= 4:
            entry["convergence"] = _half_design(s, params, y, entry["indices"])
        ranking = sorted(names, key=lambda n: (-entry["indices"][n][rank_by], names.index(n)))
        entry["ranking"] = ranking
        entry["separated"] = [separated(entry["indices"][a], entry["indices"][b], rank_by, conf_of)
                              for a, b in zip(ranking, ranking[1:])]
    return out


def _half_design(s: Sensitivity, params, y: np.ndarray, full: dict) -> dict:
    """The convergence check: S1 and ST from the first half of the design, which is the
    design of N / 2 (Saltelli's rows come in blocks per base point of a Sobol' sequence,
    whose first N / 2 points are those of the shorter sequence), and the largest change
    to the indices of N."""
    import warnings

    from dataclasses import replace

    from SALib.analyze import sobol

    half = replace(s, samples=s.samples // 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        si = sobol.analyze(problem(params), y[:runs_of(half, len(params))],
                           calc_second_order=s.second_order, num_resamples=RESAMPLES,
                           conf_level=CONFIDENCE, seed=s.seed)
    names = [p.target.text for p in params]
    indices = {n: {k: float(si[k][j]) for k in ("S1", "ST")} for j, n in enumerate(names)}
    return {"samples": half.samples, "indices": indices,
            **{f"max_abs_change_{k}": max(abs(full[n][k] - indices[n][k]) for n in names)
               for k in ("S1", "ST")}}


def separated(a: dict, b: dict, value: str, conf: str) -> bool:
    """The confidence intervals of ``a`` (ranked above) and ``b`` are disjoint."""
    return a[value] - a[conf] > b[value] + b[conf]

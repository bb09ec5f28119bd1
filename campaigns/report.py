"""A campaign's outputs: ``runs.csv``, ``summary.json`` and the figures (drawn by
:mod:`campaigns.figures`, whose names this module re-exports).

``results/<campaign>/`` holds

* ``runs.csv`` -- one row per run, sorted by run index: ``run``, ``seed``,
  ``status`` (completed / failed / error), ``message``, ``time_of_failure``
  [s], one column per dispersed or swept target named as the target
  (``plant.m``, ``step.outer``), then per criterion of the base scenario its
  value (column named as the criterion) and ``<criterion> pass`` (1/0), then
  the summary metrics of :func:`study.results.summary`, then ``wall_s`` (the
  only column that changes from one execution to the next);
* ``summary.json`` -- the targets' nominal values, pass rate of each criterion and of all, percentiles
  5/50/95 and the maximum of every metric and criterion value (completed runs),
  each criterion's use of its bound (value / bound), the worst run;
* sensitivity campaigns: the ``sensitivity`` entry of ``summary.json``
  (:func:`campaigns.sensitivity.analyse`), ``indices.csv`` and
  ``figure_indices_<k>.png`` (:mod:`campaigns.sensitivity_report`);
* ``figure_envelope.png`` (Monte Carlo and sensitivity: percentile bands of
  h - h_d, V - V_d and alpha over time), ``figure_histograms.png`` (Monte
  Carlo and sensitivity: the criterion values), ``figure_sweep.png`` (sweeps: each criterion against the swept
  parameter; a run that stopped has no value and is marked above the panel)
  and ``figure_trajectories.png`` (sweeps: the trajectories, a distinct colour
  per swept value up to 10 of them); axes carry the FMUs' units, angles in
  degrees unless a criterion's name gives its bound in rad, legends beside
  the axes;
* ``journal.jsonl`` and ``campaign.json`` -- every finished run as it came
  back, and what the runs were planned from (``--resume`` reads both).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from campaigns.format import Campaign
from study.results import json_safe
from campaigns.figures import (  # noqa: F401  (re-exported)
    ENVELOPE_PERCENTILES,
    TITLE_CHARS,
    _LABELS,
    _SHOWN_IN,
    _STRIP_PT,
    _criterion_axis,
    _label,
    _run_colors,
    _scaled,
    _values,
    _variable_unit,
    histograms_figure,
    percentile_bands,
    plot_envelope,
    plot_histograms,
    plot_sweep,
    plot_sweep_trajectories,
    shown,
    sweep_figure,
    target_unit,
    trajectories,
    trajectories_figure)


PERCENTILES = (5, 50, 95)
WALL_COLUMNS = ("wall_s",)


def _num(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def metric_names(records: Sequence[dict]) -> list[str]:
    """Every summary metric any run reported, in first-seen order."""
    names: dict[str, None] = {}
    for r in sorted(records, key=lambda r: r["run"]):
        for k in r.get("metrics") or {}:
            names.setdefault(k)
    return list(names)


def csv_text(campaign: Campaign, records: Sequence[dict]) -> str:
    """The text of ``runs.csv`` (see the module docstring)."""
    criteria = [c.name for c in campaign.scenario.criteria]
    metrics = metric_names(records)
    header = (["run", "seed", "status", "message", "time_of_failure"] + campaign.columns
              + [x for name in criteria for x in (name, f"{name} pass")] + metrics
              + list(WALL_COLUMNS))
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(header)
    for r in sorted(records, key=lambda r: r["run"]):
        verdicts = {name: (value, passed) for name, value, passed in r.get("criteria") or []}
        row = [r["run"], _num(r["seed"]), r["status"], r["message"], _num(r["time_of_failure"])]
        row += [_num(r["values"].get(c)) for c in campaign.columns]
        for name in criteria:
            value, passed = verdicts.get(name, (None, False))
            row += [_num(value), "1" if passed else "0"]
        row += [_num((r.get("metrics") or {}).get(m)) for m in metrics]
        row += [f"{r.get('wall_s', 0.0):.3f}"]
        w.writerow(row)
    return out.getvalue()


def read_runs_csv(path: Path) -> list[dict]:
    """``runs.csv`` back as a list of {column: text}."""
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _bound_use(criterion, value: Optional[float]) -> Optional[float]:
    """value / at_most (or at_least / value): 1 at the bound, above 1 beyond it."""
    if value is None or not math.isfinite(value):
        return None
    uses = []
    if criterion.at_most is not None and criterion.at_most > 0:
        uses.append(value / criterion.at_most)
    if criterion.at_least is not None and criterion.at_least > 0 and value > 0:
        uses.append(criterion.at_least / value)
    return max(uses) if uses else None


def _stats(values: list[float]) -> dict:
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    if not len(a):
        return {"n": 0}
    out = {f"p{p}": float(np.percentile(a, p)) for p in PERCENTILES}
    out["max"] = float(a.max())
    out["min"] = float(a.min())
    out["n"] = int(len(a))
    return out


def worst_run(campaign: Campaign, records: Sequence[dict]) -> Optional[dict]:
    """The worst run: a run that did not complete (earliest failure first), else the
    completed run that comes closest to (or goes furthest beyond) a criterion's bound."""
    if not records:
        return None
    crit = {c.name: c for c in campaign.scenario.criteria}
    broken = [r for r in records if r["status"] != "completed"]
    if broken:
        r = min(broken, key=lambda r: (r["time_of_failure"] if r["time_of_failure"] is not None
                                       else math.inf, r["run"]))
        why = f"{r['status']}: {r['message']}"
        use, name = None, None
    else:
        def key(r):
            uses = [(_bound_use(crit[n], v) or 0.0, n) for n, v, _ in r["criteria"] if n in crit]
            return max(uses) if uses else (0.0, "")
        r = max(records, key=lambda r: (key(r)[0], -r["run"]))
        use, name = key(r)
        why = f"criterion {name!r} at {100 * use:.1f} % of its bound" if name else "no criteria"
    return {"run": r["run"], "seed": r["seed"], "status": r["status"], "values": r["values"],
            "why": why, "time_of_failure": r["time_of_failure"], "criterion": name,
            "bound_use": use}


def summary(campaign: Campaign, records: Sequence[dict], planned: int, extra: dict) -> dict:
    """The content of ``summary.json``."""
    done = len(records)
    statuses = {s: sum(r["status"] == s for r in records) for s in ("completed", "failed", "error")}
    completed = [r for r in records if r["status"] == "completed"]
    crits = campaign.scenario.criteria
    pass_rate, criteria = {}, {}
    for c in crits:
        passed = [any(n == c.name and p for n, _, p in r["criteria"]) for r in records]
        values = [next((v for n, v, _ in r["criteria"] if n == c.name), None) for r in completed]
        pass_rate[c.name] = sum(passed) / done if done else None
        criteria[c.name] = {"metric": c.metric, "signal": c.signal, "reference": c.reference,
                            "at_most": c.at_most, "at_least": c.at_least,
                            "pass_rate": pass_rate[c.name], "value": _stats(values),
                            "bound_use": _stats([_bound_use(c, v) for v in values])}
    all_pass = [r["status"] == "completed" and all(p for _, _, p in r["criteria"])
                for r in records]
    metrics = {m: _stats([(r["metrics"] or {}).get(m) for r in completed])
               for m in metric_names(records)}
    first = min(crits, key=lambda c: (pass_rate[c.name], -(criteria[c.name]["bound_use"]
                                                           .get("p50") or 0.0)),
                default=None)
    out = {
        "campaign": campaign.name,
        "description": campaign.description,
        "kind": campaign.kind,
        "scenario": campaign.scenario.name,
        "stop_time_s": campaign.scenario.stop_time,
        "runs_planned": planned,
        "runs_done": done,
        "complete": done == planned,
        "status": statuses,
        "pass_rate": {**pass_rate, "all": (sum(all_pass) / done) if done else None},
        "first_to_break": (None if first is None else
                           {"criterion": first.name, "pass_rate": pass_rate[first.name],
                            "median_bound_use": criteria[first.name]["bound_use"].get("p50")}),
        "criteria": criteria,
        "metrics": metrics,
        "worst_run": worst_run(campaign, records),
        "dropped_criteria": list(campaign.dropped_criteria),
        "failures": [{"run": r["run"], "values": r["values"], "status": r["status"],
                      "time_of_failure": r["time_of_failure"], "message": r["message"]}
                     for r in sorted(records, key=lambda r: r["run"])
                     if r["status"] != "completed"][:50],
        **extra,
    }
    if campaign.kind == "sensitivity":   # the indices (campaigns.sensitivity)
        from campaigns import sensitivity as sens
        out["sensitivity"] = sens.analyse(campaign, records)
    return json_safe(out)


def write_all(campaign: Campaign, records: Sequence[dict], folder: Path, planned: int,
              extra: dict, figures: bool = True) -> dict:
    """Write ``runs.csv``, ``summary.json`` and the figures; return the summary."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "runs.csv").write_text(csv_text(campaign, records), encoding="utf-8")
    s = summary(campaign, records, planned, extra)
    (folder / "summary.json").write_text(json.dumps(s, indent=2, allow_nan=False) + "\n")
    if campaign.kind == "sensitivity":   # indices.csv, figure_indices_<k>.png
        from campaigns import sensitivity_report
        sensitivity_report.write(campaign, s["sensitivity"], folder,
                                 figures=bool(figures and records))
    if figures and records:
        from plant.model import ALPHA_MAX
        if campaign.kind != "sweep":
            plot_envelope(campaign, records, folder / "figure_envelope.png", ALPHA_MAX)
            plot_histograms(campaign, records, folder / "figure_histograms.png")
        else:
            plot_sweep(campaign, records, folder / "figure_sweep.png")
            plot_sweep_trajectories(campaign, records, folder / "figure_trajectories.png",
                                    ALPHA_MAX)
    return s

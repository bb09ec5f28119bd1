"""A sensitivity campaign's own outputs: ``indices.csv``, one bar chart per output, the ranking.

Written next to the campaign's ``runs.csv`` and ``summary.json``
(:func:`campaigns.report.write_all`) from the ``sensitivity`` entry of
``summary.json`` (:func:`campaigns.sensitivity.analyse`):

* ``indices.csv`` -- one row per output and parameter, in ranking order:
  ``output``, ``rank`` (1 the most influential), ``parameter``, then ``S1``,
  ``S1_conf``, ``ST``, ``ST_conf`` (Sobol) or ``mu``, ``mu_star``,
  ``mu_star_conf``, ``sigma`` (Morris); a refused output has one row with
  its ``status`` and ``reason`` and no indices;
* ``figure_indices_<k>.png`` -- output ``k`` (1-based, in the file's order):
  S1 and ST (Sobol) or mu* (Morris, with sigma beside it; a criterion's in
  the unit of its histogram, angles in degrees) per parameter, sorted, the
  bootstrap confidence interval as an error bar.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

FIGURE = "figure_indices_{k}.png"
SOBOL_COLUMNS = ("S1", "S1_conf", "ST", "ST_conf")
MORRIS_COLUMNS = ("mu", "mu_star", "mu_star_conf", "sigma")


def _columns(analysis: dict) -> tuple[str, ...]:
    return SOBOL_COLUMNS if analysis["method"] == "sobol" else MORRIS_COLUMNS


def _num(value) -> str:
    return repr(float(value)) if value is not None and math.isfinite(value) else ""


def indices_csv(analysis: dict) -> str:
    """The text of ``indices.csv`` (see the module docstring)."""
    cols = _columns(analysis)
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["output", "status", "rank", "parameter", *cols, "reason"])
    for name, entry in analysis["outputs"].items():
        if entry["status"] != "computed":
            w.writerow([name, entry["status"], "", "", *[""] * len(cols), entry["reason"]])
            continue
        for rank, p in enumerate(entry["ranking"], 1):
            idx = entry["indices"][p]
            w.writerow([name, "computed", rank, p, *[_num(idx[c]) for c in cols], ""])
    return out.getvalue()


def figure(campaign, analysis: dict, name: str):
    """The bar chart of output ``name``'s indices, parameters sorted (a Matplotlib figure)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from campaigns import report as report

    entry = analysis["outputs"][name]
    ranking = entry["ranking"]
    idx = entry["indices"]
    y = np.arange(len(ranking))
    fig, ax = plt.subplots(figsize=(7.5, 0.5 * len(ranking) + 1.8), layout="constrained")
    level = f"{100 * analysis['confidence']:g} %"
    if analysis["method"] == "sobol":
        h = 0.38
        for off, key, colour, label in ((-h / 2, "S1", "C0", "first order S1"),
                                        (h / 2, "ST", "C1", "total ST")):
            ax.barh(y + off, [idx[p][key] for p in ranking], height=h, color=colour,
                    xerr=[idx[p][f"{key}_conf"] for p in ranking], capsize=3,
                    error_kw={"lw": 0.9}, label=label)
        ax.axvline(0.0, color="k", lw=0.6)
        ax.set_xlabel(f"share of the output's variance (bars: {level} bootstrap interval)")
        size = (f"N = {analysis['samples']}, {analysis['runs']} runs"
                + (", second order" if analysis["second_order"] else ""))
    else:
        # a criterion's value in the unit its histogram shows (angles in degrees); a
        # metric in its own unit (its name ends with it)
        criterion = next((c for c in campaign.scenario.criteria if c.name == name), None)
        label, scale = (report._criterion_axis(criterion)[:2] if criterion is not None
                        else (name, 1.0))
        h = 0.38
        ax.barh(y - h / 2, [scale * idx[p]["mu_star"] for p in ranking], height=h, color="C0",
                xerr=[scale * idx[p]["mu_star_conf"] for p in ranking], capsize=3,
                error_kw={"lw": 0.9}, label=f"mu* ({level} bootstrap interval)")
        ax.barh(y + h / 2, [scale * idx[p]["sigma"] for p in ranking], height=h, color="C2",
                label="sigma (interactions, non-linearity)")
        ax.set_xlabel(f"elementary effect over the parameter's whole range:\n{label}")
        size = (f"r = {analysis['trajectories']} trajectories, {analysis['levels']} levels, "
                f"{analysis['runs']} runs")
    ax.set_yticks(y, ranking)
    ax.invert_yaxis()   # the most influential on top
    ax.grid(axis="x", alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.suptitle(f"{campaign.name} ({analysis['method']}, {size})\n{name}", fontsize=9)
    return fig


def write(campaign, analysis: dict, folder: Path, figures: bool = True) -> None:
    """Write ``indices.csv`` and (``figures``) a ``figure_indices_<k>.png`` per computed output."""
    folder = Path(folder)
    (folder / "indices.csv").write_text(indices_csv(analysis), encoding="utf-8")
    if not figures:
        return
    import matplotlib.pyplot as plt

    for k, (name, entry) in enumerate(analysis["outputs"].items(), 1):
        if entry["status"] == "computed":
            fig = figure(campaign, analysis, name)
            fig.savefig(folder / FIGURE.format(k=k), dpi=110)
            plt.close(fig)


def ranking_lines(analysis: dict) -> list[str]:
    """The ranking of every output, for the terminal (``build.py campaign``)."""
    sobol = analysis["method"] == "sobol"
    lines = [f"{analysis['method']} indices over {analysis['runs']} runs "
             f"({analysis['failed_runs']} did not complete, {analysis['missing_runs']} not run; "
             f"+- {100 * analysis['confidence']:g} % interval):"]
    for name, entry in analysis["outputs"].items():
        if entry["status"] != "computed":
            lines.append(f"  {name}: refused: {entry['reason']}")
            continue
        lines.append(f"  {name}:")
        for j, p in enumerate(entry["ranking"]):
            i = entry["indices"][p]
            text = (f"ST {i['ST']:6.3f} +- {i['ST_conf']:.3f}  S1 {i['S1']:6.3f} +- "
                    f"{i['S1_conf']:.3f}" if sobol else
                    f"mu* {i['mu_star']:.4g} +- {i['mu_star_conf']:.2g}  sigma {i['sigma']:.3g}")
            sep = ""
            if j < len(entry["separated"]):
                sep = "  >" if entry["separated"][j] else "  ~ (intervals overlap the next)"
            lines.append(f"    {j + 1}. {p:<14} {text}{sep}")
        c = entry.get("convergence")
        if c:
            lines.append(f"    with N = {c['samples']} (the design's first half): largest "
                         f"change of ST {c['max_abs_change_ST']:.3f}, of S1 "
                         f"{c['max_abs_change_S1']:.3f}")
    return lines

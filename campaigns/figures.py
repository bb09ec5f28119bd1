"""The campaign's figures (matplotlib, imported when drawn): the envelope of the
trajectories (percentile bands), the criteria's histograms, the sweep's
criteria against the swept values and the sweep's trajectories coloured by
value, on the FMUs' units (:mod:`campaigns.report` describes each figure;
its :func:`~campaigns.report.write_all` writes them)."""

from __future__ import annotations

import math
import re
import textwrap
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from campaigns.format import Campaign
from study.signals import TRAJECTORY_UNITS


def trajectories(records: Sequence[dict]) -> tuple[np.ndarray, dict[str, np.ndarray], list[int]]:
    """(time, {signal: array runs x time}, run indices) of the runs that returned one."""
    with_t = [r for r in sorted(records, key=lambda r: r["run"]) if r.get("trajectory")]
    if not with_t:
        return np.empty(0), {}, []
    time = np.asarray(with_t[0]["trajectory"]["time"])
    arrays = {k: np.asarray([r["trajectory"][k] for r in with_t], float) for k in TRAJECTORY_UNITS}
    return time, arrays, [r["run"] for r in with_t]


ENVELOPE_PERCENTILES = (0, 5, 25, 50, 75, 95, 100)


def percentile_bands(a: np.ndarray, qs: Sequence[float] = ENVELOPE_PERCENTILES
                     ) -> dict[float, np.ndarray]:
    """``{q: np.nanpercentile(a, q, axis=0)}`` (runs x time), the same numbers in
    bounded time.

    ``np.nanpercentile`` takes a Python call per column once any value is NaN
    (a run that stopped leaves NaN to the end), 21 x 201 calls for the envelope
    of a 200 s campaign.  Here the columns are grouped by which runs have a value
    there (a few groups: one per distinct stop), and each group is one
    ``np.percentile`` over those runs and all the group's columns, which is what
    ``np.nanpercentile`` computes column by column (NaN removed, the same
    quantiles).  A column without any value is NaN.
    """
    a = np.asarray(a, float)
    out = np.full((len(qs), a.shape[1] if a.ndim == 2 else 0), np.nan)
    if a.ndim == 2 and a.size:
        valid = ~np.isnan(a)
        masks, group = np.unique(valid.T, axis=0, return_inverse=True)
        for g, rows in enumerate(masks):
            if rows.any():
                cols = np.flatnonzero(group.reshape(-1) == g)
                out[:, cols] = np.percentile(a[rows][:, cols], qs, axis=0)
    return {q: out[i] for i, q in enumerate(qs)}


_LABELS = {"h_error": "h - h_d [ft]", "V_error": "V - V_d [ft/s]", "alpha": "alpha [deg]"}
_STRIP_PT = 9.0     # height of a row of stopped-run marks above a sweep panel [pt]
TITLE_CHARS = 44
"""Panel titles (criterion names) are wrapped at this many characters."""
_SHOWN_IN = {"rad": ("deg", math.degrees(1.0)), "rad/s": ("deg/s", math.degrees(1.0))}


def _scaled(key, a):
    return np.degrees(a) if key == "alpha" else a


def shown(unit: Optional[str]) -> tuple[str, float]:
    """(unit shown, factor from the FMU's unit): angles in degrees, as the criteria's
    names and the run figures (study/plots.py) give them; ``-`` for no unit."""
    if not unit or unit == "1":
        return "-", 1.0
    return _SHOWN_IN.get(unit, (unit, 1.0))


def _variable_unit(column: str) -> Optional[str]:
    """The unit of ``component.variable`` in the built FMU's modelDescription (None when
    the FMU or the variable cannot be read: the label then has no unit)."""
    from study import system
    from cosim.instance import model_info
    from study.runner import FMU_DIR

    comp, _, var = column.partition(".")
    try:
        v = model_info(FMU_DIR / f"{system.component(comp).model}.fmu").variables.get(var)
    except (KeyError, OSError, ValueError):
        return None
    return None if v is None else (v.unit or "1")


def target_unit(campaign: Campaign, text: str) -> Optional[str]:
    """The unit of a swept or dispersed target (``command.h_amplitude``: ft,
    ``step.outer``: s, ``event.loss.value`` of a gain: 1)."""
    from study import events

    t = next((t for a in campaign.axes for t in a.targets if t.text == text), None) or next(
        (d.target for d in campaign.dispersions if d.target.text == text), None)
    if t is None:
        return None
    if t.kind == "step" or (t.kind == "event" and t.event_field in ("time", "until")):
        return "s"
    if t.kind == "event":
        e = next((e for e in campaign.scenario.events if e.name == t.name), None)
        if isinstance(e, events.ConnectionEvent):
            return {"gain": "1", "delay": "s"}.get(
                e.action, _variable_unit(f"{e.connection.target}.{e.connection.target_variable}"))
        if isinstance(e, events.ParameterEvent):
            return "1" if e.relative else _variable_unit(f"{e.component}.{e.parameter}")
        return None
    return _variable_unit(f"{'plant' if t.kind == 'vehicle' else t.component}.{t.name}")


def _label(name: str, unit: Optional[str]) -> str:
    return name if unit is None else f"{name} [{shown(unit)[0]}]"


def _criterion_axis(c) -> tuple[str, float, str]:
    """(axis label with unit, factor to the unit shown, wrapped title) of a criterion.

    An angle is shown in degrees (:func:`shown`) unless the criterion's name
    states its bound in rad ("within 0.01 rad of gamma_d"): the axis then
    speaks the title's unit.
    """
    unit = _variable_unit(c.signal)
    what = f"{c.metric} of {c.signal}" + (f" - {c.reference}" if c.reference else "")
    title = textwrap.fill(c.name, TITLE_CHARS)
    if unit in _SHOWN_IN and re.search(r"\brad\b", c.name):
        return f"{what} [{unit}]", 1.0, title
    return _label(what, unit), shown(unit)[1], title


def _values(c, records) -> list[tuple[dict, Optional[float]]]:
    return [(r, next((v for n, v, _ in r["criteria"] if n == c.name), None)) for r in records]


def plot_envelope(campaign: Campaign, records, path: Path, alpha_max: Optional[float]) -> None:
    """Percentile bands (5-95, 25-75, median) of h - h_d, V - V_d and alpha over time."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    time, arrays, runs = trajectories(records)
    fig, axes = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True)
    for ax, key in zip(axes, TRAJECTORY_UNITS):
        p = percentile_bands(_scaled(key, arrays[key]))
        ax.fill_between(time, p[0], p[100], color="C0", alpha=0.12, label="min-max")
        ax.fill_between(time, p[5], p[95], color="C0", alpha=0.25, label="5-95 %")
        ax.fill_between(time, p[25], p[75], color="C0", alpha=0.45, label="25-75 %")
        ax.plot(time, p[50], color="C0", lw=1.0, label="median")
        if key == "alpha" and alpha_max is not None:
            for sign in (1, -1):
                ax.axhline(sign * math.degrees(alpha_max), color="r", ls="--", lw=0.8)
            ax.text(time[0], math.degrees(alpha_max), " fits' envelope", color="r",
                    va="bottom", fontsize=8)
        ax.set_ylabel(_LABELS[key])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=4)
    axes[-1].set_xlabel("time [s]")
    failed = sum(r["status"] != "completed" for r in records)
    fig.suptitle(f"{campaign.name}: {len(runs)} runs ({failed} did not complete)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def histograms_figure(campaign: Campaign, records):
    """One histogram per criterion value (completed runs), with its bound; angles in deg."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    crits = campaign.scenario.criteria
    n = max(len(crits), 1)
    cols = 3 if n > 4 else 2
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.4 * cols, 3.3 * rows), squeeze=False,
                             layout="constrained")
    completed = [r for r in records if r["status"] == "completed"]
    for ax, c in zip(axes.flat, crits):
        label, scale, title = _criterion_axis(c)
        values = [v * scale for _, v in _values(c, completed)
                  if v is not None and math.isfinite(v)]
        if values:
            ax.hist(values, bins=min(30, max(5, len(values) // 5)), color="C0", alpha=0.8)
        for bound in (c.at_most, c.at_least):
            if bound is not None:
                ax.axvline(bound * scale, color="r", ls="--", lw=1.0)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(label, fontsize=8)
        ax.set_ylabel("runs", fontsize=8)
        ax.tick_params(labelsize=8)
    for ax in list(axes.flat)[len(crits):]:
        ax.set_visible(False)
    fig.suptitle(f"{campaign.name}: criterion values over {len(completed)} completed runs "
                 "(red: the bound)", fontsize=10)
    return fig


def plot_histograms(campaign: Campaign, records, path: Path) -> None:
    """Write :func:`histograms_figure` to ``path``."""
    import matplotlib.pyplot as plt

    fig = histograms_figure(campaign, records)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def sweep_figure(campaign: Campaign, records):
    """Each criterion's value against the (first) swept parameter, one line per value of
    the second axis; a run that stopped has no value: a dotted line across the panel
    at its x and a cross at the top, never a point on the curve."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.transforms import ScaledTranslation

    crits = campaign.scenario.criteria
    axis0 = campaign.axes[0]
    x_name = axis0.targets[0].text
    x_label = _label(", ".join(t.text for t in axis0.targets), target_unit(campaign, x_name))
    x_scale = shown(target_unit(campaign, x_name))[1]
    group_name = campaign.axes[1].targets[0].text if len(campaign.axes) > 1 else None
    group_unit = shown(target_unit(campaign, group_name))[0] if group_name else None
    groups = sorted({r["values"].get(group_name) for r in records}) if group_name else [None]
    n = max(len(crits), 1)
    cols = 3 if n > 4 else 2
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.4 * cols, 3.4 * rows), squeeze=False,
                             layout="constrained")
    log_x = all(v > 0 for v in axis0.values) and max(axis0.values) / min(axis0.values) > 20
    handles: dict[str, object] = {}
    for ax, c in zip(axes.flat, crits):
        y_label, scale, title = _criterion_axis(c)
        stopped_x = set()
        for gi, g in enumerate(groups):
            rs = sorted((r for r in records if group_name is None or r["values"].get(group_name) == g),
                        key=lambda r: r["values"][x_name])
            done = [(r["values"][x_name] * x_scale, v) for r, v in _values(c, rs)
                    if r["status"] == "completed"]
            label = (c.name if g is None else
                     f"{', '.join(t.text for t in campaign.axes[1].targets)} = {g:g}"
                     + ("" if group_unit in (None, "-") else f" {group_unit}"))
            line, = ax.plot([x for x, _ in done],
                            [v * scale if v is not None else np.nan for _, v in done],
                            "o-", color=f"C{gi}", ms=4)
            if g is not None:
                handles.setdefault(label, line)
            bad = [r["values"][x_name] * x_scale for r in rs if r["status"] != "completed"]
            if bad:
                # apart from the values: in a strip above the panel, one row per group
                above = ax.get_xaxis_transform() + ScaledTranslation(
                    0.0, (_STRIP_PT * (gi + 0.7)) / 72.0, fig.dpi_scale_trans)
                ax.plot(bad, [1.0] * len(bad), "x", color=f"C{gi}", ms=6, mew=1.8,
                        transform=above, clip_on=False)
                stopped_x.update(bad)
        for x in sorted(stopped_x):
            ax.axvline(x, color="0.55", ls=":", lw=0.9, zorder=0.5)
        strip = _STRIP_PT * len(groups) + 4 if stopped_x else 6
        for bound in (c.at_most, c.at_least):
            if bound is not None:
                ax.axhline(bound * scale, color="r", ls="--", lw=1.0)
        if log_x:
            ax.set_xscale("log")
        ax.set_title(title, fontsize=9, pad=strip)
        ax.set_xlabel(x_label, fontsize=8)
        ax.set_ylabel(y_label, fontsize=8)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
        if stopped_x:
            handles.setdefault("run stopped: no value (x above the panel, dotted line)",
                               Line2D([], [], color="0.3", marker="x", ls=":", mew=2, ms=7))
    handles.setdefault("bound of the criterion", Line2D([], [], color="r", ls="--", lw=1.0))
    for ax in list(axes.flat)[len(crits):]:
        ax.set_visible(False)
    fig.legend(list(handles.values()), list(handles), loc="outside lower center",
               ncol=min(len(handles), 3), fontsize=8, frameon=False)
    fig.suptitle(f"{campaign.name}: criteria against {x_name}", fontsize=10)
    return fig


def plot_sweep(campaign: Campaign, records, path: Path) -> None:
    """Write :func:`sweep_figure` to ``path``."""
    import matplotlib.pyplot as plt

    fig = sweep_figure(campaign, records)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _run_colors(values: Sequence[float], plt) -> tuple[list, Optional[object]]:
    """A colour per swept value: distinct ones (tab10) up to 10 values, else a colour
    map (logarithmic for positive values spanning more than a factor 20, as the
    sweep figure's axis), returned for a colour bar."""
    distinct = sorted(set(values))
    if len(distinct) <= 10:
        index = {v: i for i, v in enumerate(distinct)}
        return [plt.get_cmap("tab10")(index[v]) for v in values], None
    from matplotlib.colors import ListedColormap, LogNorm, Normalize

    log = distinct[0] > 0 and distinct[-1] / distinct[0] > 20
    # turbo without its two dark ends, which look alike
    cmap = ListedColormap(plt.get_cmap("turbo")(np.linspace(0.08, 0.92, 256)))
    norm = (LogNorm if log else Normalize)(distinct[0], distinct[-1])
    return [cmap(norm(v)) for v in values], (cmap, norm)


def trajectories_figure(campaign: Campaign, records, alpha_max: Optional[float]):
    """h - h_d, V - V_d and alpha of every run of a sweep, a colour per swept value
    (distinct up to 10 values, else a colour map and its bar); the legend beside the
    axes, never over a curve; a run that stopped is dotted up to its stop."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    time, arrays, runs = trajectories(records)
    by_run = {r["run"]: r for r in records}
    x_name = campaign.axes[0].targets[0].text
    unit = target_unit(campaign, x_name)
    x_scale = shown(unit)[1]
    fig, axes = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True, layout="constrained")
    values = [by_run[i]["values"][x_name] * x_scale for i in runs]
    colors, scale = _run_colors(values, plt)
    for ax, key in zip(axes, TRAJECTORY_UNITS):
        a = _scaled(key, arrays[key]) if arrays else []
        for row, i, color in zip(a, runs, colors):
            stopped = by_run[i]["status"] != "completed"
            ax.plot(time, row, color=color, lw=1.0, ls=":" if stopped else "-")
        if key == "alpha" and alpha_max is not None:
            for sign in (1, -1):
                ax.axhline(sign * math.degrees(alpha_max), color="r", ls="--", lw=0.8)
        ax.set_ylabel(_LABELS[key])
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    title = _label(x_name, unit)
    stopped = {v for v, i in zip(values, runs) if by_run[i]["status"] != "completed"}
    extra = [Line2D([], [], color="0.3", ls=":", lw=1.0)] if stopped else []
    extra_labels = ["stopped before the end"] if stopped else []
    if alpha_max is not None:
        extra.append(Line2D([], [], color="r", ls="--", lw=0.8))
        extra_labels.append("the fits' alpha envelope")
    if scale is None:
        shown_values = list(dict.fromkeys(values))
        handles = [Line2D([], [], color=colors[values.index(v)], lw=1.5) for v in shown_values]
        labels = [f"{v:g}" + (" (stopped)" if v in stopped else "") for v in shown_values]
        fig.legend(handles + extra, labels + extra_labels, title=title, loc="outside right upper",
                   fontsize=8, title_fontsize=8)
    else:
        cmap, norm = scale
        fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=list(axes), label=title)
        if extra:
            fig.legend(extra, extra_labels, loc="outside lower center", fontsize=8,
                       ncol=len(extra), frameon=False)
    fig.suptitle(f"{campaign.name}: every run")
    return fig


def plot_sweep_trajectories(campaign: Campaign, records, path: Path,
                            alpha_max: Optional[float]) -> None:
    """Write :func:`trajectories_figure` to ``path``."""
    import matplotlib.pyplot as plt

    fig = trajectories_figure(campaign, records, alpha_max)
    fig.savefig(path, dpi=110)
    plt.close(fig)



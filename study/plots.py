"""Figures laid out like the paper's Figures 1-3 (Section 4).

* ``figure1_altitude.png``: (a) altitude h and its command h_d (and the raw
  square wave h_c); (b) flight-path angle gamma against gamma_d; (c) elevator
  deflection (controller command and applied after the limits);
* ``figure2_velocity.png``: (a) velocity V against V_d; (b) throttle setting
  beta and its command beta_c;
* ``figure3_attitude.png``: (a) pitch angle theta, (b) pitch rate q,
  (c) angle of attack alpha.

Angles are plotted in degrees (the FMUs' variables are in radians).
Legends sit outside the axes (never over a curve), axes show plain values
(no "+1.1e5" offset), and an incomplete run's error is printed under the
time axis, wrapped, inside the saved image.

:func:`plot_csv` draws the same figures from a ``results.csv`` (or one panel
per column of any CSV with a ``time`` column): ``python build.py plot``.
"""

from __future__ import annotations

import math
from pathlib import Path

DEG = 180.0 / math.pi
FIGURES = ("figure1_altitude.png", "figure2_velocity.png", "figure3_attitude.png")


def _axes(n: int, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(n, 1, figsize=(7.5, 2.6 * n), sharex=True,
                             constrained_layout=True)
    fig.suptitle(title)
    return plt, fig, axes


def _line(ax, data, column, scale=1.0, **style):
    if column in data.dtype.names:
        ax.plot(data["time"], data[column] * scale, **style)


def _finish(plt, fig, axes, path: Path, note: str | None, events=()):
    import textwrap

    from study.events import mark_events

    mark_events(axes, events)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False, style="plain")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8,
                      borderaxespad=0.0)
    axes[-1].set_xlabel("time [s]")
    if note:
        # under the time label, as part of the image (bbox_inches="tight" keeps it whole)
        axes[-1].annotate(textwrap.fill(note, 110), xy=(0.0, 0.0), xycoords="axes fraction",
                          xytext=(0.0, -34.0), textcoords="offset points", va="top",
                          ha="left", fontsize=8, color="crimson")
    fig.savefig(path, dpi=110, bbox_inches="tight", pad_inches=0.1)
    plt.close(fig)


def plot_all(result, folder: Path, title: str = "") -> list[Path]:
    """Write the three figures of ``result`` into ``folder``; return their paths."""
    d = result.data
    folder = Path(folder)
    note = None if result.complete else f"INCOMPLETE: {result.error}"[:400]
    paths = []

    plt, fig, ax = _axes(3, f"{title}: altitude, flight-path angle, elevator (cf. paper Fig. 1)")
    _line(ax[0], d, "command.h_c", color="0.6", lw=0.8, ls=":", label="h_c (raw command)")
    _line(ax[0], d, "plant.h", color="C0", label="h")
    _line(ax[0], d, "command.h_d", color="C1", ls="--", label="h_d (filtered command)")
    ax[0].set_ylabel("altitude [ft]")
    ax[0].set_title("(a) altitude", fontsize=9, loc="left")
    _line(ax[1], d, "plant.gamma", DEG, color="C0", label="gamma")
    _line(ax[1], d, "outer.gamma_d", DEG, color="C1", ls="--", label="gamma_d")
    ax[1].set_ylabel("flight-path angle [deg]")
    ax[1].set_title("(b) flight-path angle tracking", fontsize=9, loc="left")
    _line(ax[2], d, "inner.delta_e", DEG, color="C2", lw=0.8, label="delta_e command")
    _line(ax[2], d, "plant.delta_e_applied", DEG, color="C0", lw=0.8, ls="--",
          label="delta_e applied")
    ax[2].set_ylabel("elevator [deg]")
    ax[2].set_title("(c) elevator deflection", fontsize=9, loc="left")
    paths.append(folder / FIGURES[0])
    _finish(plt, fig, ax, paths[-1], note, getattr(result, "events", ()))

    plt, fig, ax = _axes(2, f"{title}: velocity and throttle (cf. paper Fig. 2)")
    _line(ax[0], d, "plant.V", color="C0", label="V")
    _line(ax[0], d, "command.V_d", color="C1", ls="--", label="V_d")
    ax[0].set_ylabel("velocity [ft/s]")
    ax[0].set_title("(a) velocity tracking", fontsize=9, loc="left")
    _line(ax[1], d, "plant.beta", color="C0", label="beta")
    _line(ax[1], d, "outer.beta_c", color="C1", lw=0.9, ls="--", label="beta_c (command)")
    ax[1].set_ylabel("throttle setting beta (-)")
    ax[1].set_title("(b) throttle setting", fontsize=9, loc="left")
    paths.append(folder / FIGURES[1])
    _finish(plt, fig, ax, paths[-1], note, getattr(result, "events", ()))

    plt, fig, ax = _axes(3, f"{title}: pitch angle, pitch rate, angle of attack (cf. paper Fig. 3)")
    _line(ax[0], d, "plant.theta", DEG, color="C0", label="theta")
    ax[0].set_ylabel("theta [deg]")
    ax[0].set_title("(a) pitch angle", fontsize=9, loc="left")
    _line(ax[1], d, "plant.q", DEG, color="C0", label="q")
    ax[1].set_ylabel("q [deg/s]")
    ax[1].set_title("(b) pitch rate", fontsize=9, loc="left")
    _line(ax[2], d, "plant.alpha", DEG, color="C0", label="alpha")
    ax[2].set_ylabel("alpha [deg]")
    ax[2].set_title("(c) angle of attack", fontsize=9, loc="left")
    paths.append(folder / FIGURES[2])
    _finish(plt, fig, ax, paths[-1], note, getattr(result, "events", ()))
    return paths


class PlotError(ValueError):
    """A CSV that cannot be plotted: names the file and the reason."""


def read_results_csv(path: Path):
    """A CSV with a ``time`` column as a structured array (``fmpy.util.read_csv``'s format)."""
    import numpy as np

    path = Path(path)
    if not path.is_file():
        raise PlotError(f"{path}: no such file")
    try:
        data = np.genfromtxt(path, delimiter=",", names=True, deletechars="", dtype=float,
                             encoding="utf-8")
    except (ValueError, UnicodeDecodeError) as exc:
        raise PlotError(f"{path}: not a numeric CSV with a header line ({exc})") from None
    names = data.dtype.names or ()
    names = tuple(n.strip('"') for n in names)
    data.dtype.names = names
    if "time" not in names:
        raise PlotError(f"{path}: no 'time' column (columns: {', '.join(names) or 'none'})")
    return np.atleast_1d(data)


def plot_csv(path: Path, output: Path | None = None, columns=None) -> list[Path]:
    """Plot a results CSV; return the written PNGs.

    A CSV of ``python build.py run`` (it has ``plant.h``) gives the three
    figures of :func:`plot_all` in ``output`` (default: the CSV's folder),
    marked INCOMPLETE when an ``INCOMPLETE`` file lies beside it.  Any other
    CSV, or ``columns``, gives one figure with a panel per column
    (``output``: the PNG, default ``<csv stem>.png`` beside it).
    """
    from types import SimpleNamespace

    path = Path(path)
    data = read_results_csv(path)
    names = [n for n in data.dtype.names if n != "time"]
    if columns:
        unknown = [c for c in columns if c not in names]
        if unknown:
            raise PlotError(f"{path}: no column {unknown[0]!r} (columns: {', '.join(names)})")
    if not columns and "plant.h" in names:
        folder = Path(output) if output is not None else path.parent
        folder.mkdir(parents=True, exist_ok=True)
        marker = path.parent / "INCOMPLETE"
        error = marker.read_text(encoding="utf-8").strip() if marker.exists() else None
        result = SimpleNamespace(data=data, complete=error is None, error=error)
        return plot_all(result, folder, title=path.parent.name)
    columns = list(columns or names)
    if not columns:
        raise PlotError(f"{path}: only a time column")
    target = Path(output) if output is not None else path.with_suffix(".png")
    plt, fig, axes = _axes(len(columns), path.name)
    axes = [axes] if len(columns) == 1 else list(axes)
    for ax, column in zip(axes, columns):
        ax.plot(data["time"], data[column], color="C0", lw=0.9)
        ax.set_ylabel(column, fontsize=8)
    _finish(plt, fig, axes, target, None)
    return [target]

"""Issue 23 item 17: campaign figures that read right.

Units on every axis (the FMUs' own, angles in degrees unless the
criterion's name gives its bound in rad), titles wrapped, a run that
stopped drawn apart from the values (never as a point at y = 0), legends
beside the axes, a distinct colour per swept value.  Drawn from made-up
records of the shipped amplitude sweep (no run needed).
"""

import math

import numpy as np
import pytest
from matplotlib.colors import to_hex

import campaigns as cmp
from campaigns import report as report

AMPLITUDES = [500.0, 1000.0, 1500.0, 2000.0, 2250.0, 2500.0, 3000.0, 3500.0, 4000.0]
STOPPED = {2500.0, 3000.0, 3500.0, 4000.0}


@pytest.fixture(scope="module")
def sweep(built_fmus):
    return cmp.load_campaign("amplitude_sweep")


def records(campaign, values=AMPLITUDES, stopped=STOPPED):
    time = np.linspace(0.0, 200.0, 5)
    out = []
    for i, a in enumerate(values):
        done = a not in stopped
        crit = [(c.name, 1e-3 * a, True) for c in campaign.scenario.criteria] if done else []
        out.append({"run": i, "seed": None, "status": "completed" if done else "failed",
                    "message": "" if done else "alpha left the envelope",
                    "time_of_failure": None if done else 1.5,
                    "values": {"command.h_amplitude": a}, "criteria": crit, "metrics": {},
                    "trajectory": {"time": list(time), "h_error": list(1e-2 * a * time),
                                   "V_error": list(time), "alpha": list(0.001 * a + 0 * time)},
                    "wall_s": 0.1})
    return out


def test_angles_are_shown_in_the_unit_the_criterion_names(sweep):
    by_name = {c.name: c for c in sweep.scenario.criteria}
    alpha = next(c for n, c in by_name.items() if "18.5 deg" in n)
    label, scale, _ = report._criterion_axis(alpha)
    assert label == "max_abs of plant.alpha [deg]" and scale == pytest.approx(180 / math.pi)
    gamma = next(c for n, c in by_name.items() if "0.01 rad" in n)
    label, scale, _ = report._criterion_axis(gamma)
    assert label.endswith("[rad]") and scale == 1.0
    assert report.target_unit(sweep, "command.h_amplitude") == "ft"
    assert report.shown("1") == ("-", 1.0) and report.shown("rad/s")[0] == "deg/s"


def test_sweep_figure_units_titles_and_stopped_runs_apart(sweep):
    import matplotlib.pyplot as plt

    fig = report.sweep_figure(sweep, records(sweep))
    shown_axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(shown_axes) == len(sweep.scenario.criteria)
    for ax, c in zip(shown_axes, sweep.scenario.criteria):
        assert ax.get_xlabel() == "command.h_amplitude [ft]"
        assert ax.get_ylabel().endswith("]"), ax.get_ylabel()
        assert all(len(line) <= report.TITLE_CHARS for line in ax.get_title().splitlines())
        assert ax.get_legend() is None                # the legend is the figure's, below
        for line in ax.get_lines():
            x = np.asarray(line.get_xdata(), float)
            if line.get_transform() == ax.transData:
                # no value drawn at a stopped run's x (it used to be a red x at y = 0)
                assert not STOPPED & set(x[np.isfinite(np.asarray(line.get_ydata(), float))]) \
                    or line.get_linestyle() == ":", (c.name, x)
        marks = [line for line in ax.get_lines() if line.get_marker() == "x"]
        assert len(marks) == 1 and set(marks[0].get_xdata()) == STOPPED
        assert marks[0].get_transform() != ax.transData    # placed above the panel
        alpha_scale = report._criterion_axis(c)[1]
        bounds = [line.get_ydata()[0] for line in ax.get_lines()
                  if line.get_linestyle() == "--"]
        assert bounds == [pytest.approx(c.at_most * alpha_scale)]
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any(label.startswith("run stopped: no value") for label in labels)
    plt.close(fig)


def test_trajectories_have_distinct_colours_and_the_legend_beside(sweep):
    import matplotlib.pyplot as plt

    fig = report.trajectories_figure(sweep, records(sweep), alpha_max=0.349)
    axes = fig.axes[:3]
    assert all(ax.get_legend() is None for ax in axes)
    colours = [to_hex(line.get_color()) for line in axes[2].get_lines()
               if line.get_transform() == axes[2].transData and len(line.get_xdata()) == 5]
    assert len(colours) == len(AMPLITUDES) == len(set(colours))
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels[:len(AMPLITUDES)] == [f"{a:g}" + (" (stopped)" if a in STOPPED else "")
                                        for a in AMPLITUDES]
    assert fig.legends[0].get_title().get_text() == "command.h_amplitude [ft]"
    plt.close(fig)
    many = [500.0 + 100 * k for k in range(12)]
    fig = report.trajectories_figure(sweep, records(sweep, many, set()), alpha_max=None)
    assert len(fig.axes) == 4 and fig.axes[3].get_ylabel() == "command.h_amplitude [ft]"
    plt.close(fig)


def test_histograms_in_the_criteria_units(sweep):
    import matplotlib.pyplot as plt

    fig = report.histograms_figure(sweep, records(sweep))
    shown_axes = [ax for ax in fig.axes if ax.get_visible()]
    for ax, c in zip(shown_axes, sweep.scenario.criteria):
        label, scale, title = report._criterion_axis(c)
        assert ax.get_xlabel() == label and ax.get_ylabel() == "runs"
        assert ax.get_title() == title
    plt.close(fig)


def test_envelope_bands_are_nanpercentiles_without_a_call_per_column(tmp_path, monkeypatch):
    """The envelope's percentile bands: ``np.nanpercentile`` value for value, computed
    per group of columns with the same runs present (issue 21: the Python call per
    column made the figures' cost grow with the time grid and the stopped runs)."""
    import warnings

    rng = np.random.default_rng(3)
    a = rng.normal(size=(40, 201))
    for row, stop in zip(range(0, 40, 3), rng.integers(0, 201, 14)):
        a[row, stop:] = np.nan          # runs that stopped at various times
    a[:, 7] = np.nan                    # a column no run reached
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        expected = {q: np.nanpercentile(a, q, axis=0) for q in report.ENVELOPE_PERCENTILES}
    got = report.percentile_bands(a)
    for q in report.ENVELOPE_PERCENTILES:
        assert np.array_equal(got[q], expected[q], equal_nan=True), q

    def per_column(*args, **kwargs):
        raise AssertionError("np.nanpercentile called")

    monkeypatch.setattr(np, "nanpercentile", per_column)
    campaign = cmp.load_campaign("xu_uncertainty")
    made = records(campaign, values=[1.0, 2.0, 3.0], stopped={3.0})
    for r in made:
        r["values"] = {d.target.text: 1.0 for d in campaign.dispersions}
        r["trajectory"]["h_error"][3:] = [math.nan] * 2 if r["status"] == "failed" else \
            r["trajectory"]["h_error"][3:]
    report.plot_envelope(campaign, made, tmp_path / "envelope.png", 0.35)
    assert (tmp_path / "envelope.png").stat().st_size > 10_000

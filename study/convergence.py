"""Step-size convergence of a scenario: how the result moves as the steps change.

``python build.py convergence`` (:mod:`tooling.cli`) is the command line;
:data:`DESCRIPTION` is its help text.  The figures quoted in the scenario
files come from it.
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np

from study.signals import PLANT_STATE, UNITS
from cosim.timing import to_fraction

DESCRIPTION = """\
Run SCENARIO once per factor, with the communication steps of the chosen
components (--only; default all four) multiplied by that factor, e.g.
--factors 1 0.5 0.25 runs the scenario's steps, half and a quarter of them.
The plant's internal RK4 step max_step follows the plant's step when that
goes below 0.01 s (--no-plant-max-step keeps it).

For each run it prints max |x - x_ref| over the run of altitude, velocity,
flight-path angle, angle of attack and pitch rate, x_ref being the run at the
smallest factor, all sampled on one grid: the scenario's output_interval when
it is a multiple of every run's base step (else the least common multiple,
printed); then the run's own max |alpha|, max |h - h_d| and max |V - V_d|,
computed by the same functions as `run`'s metrics.json on the same samples,
so at factor 1 they equal the run's.

    python build.py convergence paper_square_wave
    python build.py convergence paper_square_wave --only command outer --factors 1 2 4 10
    python build.py convergence paper_square_wave --compare-algorithms --stop 20
"""

DEG = 180.0 / math.pi
_SHOWN = {"rad": ("deg", DEG), "rad/s": ("deg/s", DEG)}   # the unit printed, the scale to it
# The signals compared between the runs: (column, unit printed, scale from the FMU's unit).
SIGNALS = tuple((c, *_SHOWN.get(UNITS[c], (UNITS[c], 1.0))) for c in PLANT_STATE)
# The run's own metrics (study.results.summary keys), with their unit and scale.
OWN = (("max_abs_alpha_rad", "peak alpha [deg]", DEG),
       ("max_abs_altitude_error_ft", "max|h-h_d| [ft]", 1.0),
       ("max_abs_velocity_error_ft_s", "max|V-V_d| [ft/s]", 1.0))


def scaled_steps(scenario, factor: float, only: list[str] | None) -> dict[str, float]:
    """The scenario's steps [s], those of ``only`` (default: all) times ``factor``."""
    steps = dict(scenario.steps)
    for name in steps:
        if only is None or name in only:
            steps[name] = float(to_fraction(steps[name]) * to_fraction(factor))
    return steps


def common_grid(scenario, factors: list[float], only: list[str] | None) -> Fraction:
    """The output interval [s] all runs share: the scenario's, or its least common
    multiple with every run's base step."""
    from cosim.timing import base_step

    grid = to_fraction(scenario.output_interval)
    for f in factors:
        base, _ = base_step(scaled_steps(scenario, f, only))
        grid = _lcm(grid, base)
    return grid


def _lcm(a: Fraction, b: Fraction) -> Fraction:
    return Fraction(math.lcm(a.numerator, b.numerator), math.gcd(a.denominator, b.denominator))


def scaled(scenario, factor: float, only: list[str] | None, plant_max_step: bool,
           output_interval: float | None = None):
    """``scenario`` with scaled steps (:func:`scaled_steps`) and the given output interval."""
    steps = scaled_steps(scenario, factor, only)
    params = {k: dict(v) for k, v in scenario.parameters.items()}
    if plant_max_step and (only is None or "plant" in only):
        params["plant"]["max_step"] = min(steps["plant"], 0.01)
    return dataclasses.replace(scenario, steps=steps, parameters=params,
                               output_interval=output_interval or scenario.output_interval)


def _load(name: str, stop: float | None):
    from study.scenario import load_scenario

    base = load_scenario(name)
    if stop is not None:
        base = dataclasses.replace(base, stop_time=stop)
    return base


def study(name: str, factors: list[float], only: list[str] | None, plant_max_step: bool = True,
          algorithm: str | None = None, stop: float | None = None):
    """Run the scenario at each factor on one grid.

    Returns
    -------
    grid : float
        The common output interval [s].
    rows : list of (factor, steps, wall [s], diffs, result)
        ``diffs``: max |x - x(smallest factor)| per signal of :data:`SIGNALS`,
        in the unit printed (degrees for angles).
    """
    from study.runner import prepare, run

    base = _load(name, stop)
    grid = float(common_grid(base, factors, only))
    runs = []
    for f in factors:
        s = scaled(base, f, only, plant_max_step, grid)
        runs.append((f, s.steps, run(prepare(s), algorithm=algorithm)))
    reference = min(runs, key=lambda r: r[0])[2]
    rows = []
    for f, steps, result in runs:
        diffs = {}
        if result.complete and reference.complete:
            n = min(len(result.data), len(reference.data))
            for column, unit, scale in SIGNALS:
                diffs[column] = float(np.max(np.abs(result.data[column][:n]
                                                    - reference.data[column][:n])) * scale)
        rows.append((f, steps, result.wall_time, diffs, result))
    return grid, rows


def report(name: str, factors: list[float], only, plant_max_step: bool = True,
           algorithm: str | None = None, stop: float | None = None) -> int:
    """Print :func:`study`'s table; 0, or 1 if a run was incomplete."""
    from study.results import summary

    grid, rows = study(name, factors, only, plant_max_step, algorithm, stop)
    ref = min(factors)
    print(f"{name}: max |x - x(factor {ref:g})| over the run, sampled every {grid:g} s")
    head = "factor  steps [s] (command, outer, inner, plant)  wall [s]  " + "  ".join(
        f"{c.split('.')[1]} [{u}]" for c, u, _ in SIGNALS)
    print(head + "  | " + "  ".join(label for _, label, _ in OWN))
    code = 0
    for f, steps, wall, diffs, result in rows:
        st = ", ".join(f"{steps[n]:g}" for n in ("command", "outer", "inner", "plant"))
        if not result.complete:
            print(f"{f:6g}  {st:<40}  {wall:7.2f}  INCOMPLETE: {result.error[:160]}")
            code = 1
            continue
        own = summary(result)
        print(f"{f:6g}  {st:<40}  {wall:7.2f}  " + "  ".join(
            f"{diffs.get(c, float('nan')):10.4g}" for c, _, _ in SIGNALS)
            + "  | " + "  ".join(f"{own[key] * k:10.4g}" for key, _, k in OWN))
    return code


def compare_algorithms(name: str, factors: list[float], only, plant_max_step: bool,
                       stop: float | None) -> int:
    """Print max |Gauss-Seidel - Jacobi| per signal at each step factor."""
    from study.runner import prepare, run

    base = _load(name, stop)
    grid = float(common_grid(base, factors, only))
    print(f"{name} to {base.stop_time:g} s: max |Gauss-Seidel - Jacobi|, sampled every {grid:g} s")
    print("factor  steps [s] (command, outer, inner, plant)  " + "  ".join(
        f"{c.split('.')[1]} [{u}]" for c, u, _ in SIGNALS))
    code = 0
    for f in factors:
        s = scaled(base, f, only, plant_max_step, grid)
        setup = prepare(s)
        gs, jac = run(setup, algorithm="gauss-seidel"), run(setup, algorithm="jacobi")
        st = ", ".join(f"{s.steps[n]:g}" for n in ("command", "outer", "inner", "plant"))
        if not (gs.complete and jac.complete):
            print(f"{f:6g}  {st:<40}  INCOMPLETE: {(gs.error or jac.error)[:160]}")
            code = 1
            continue
        print(f"{f:6g}  {st:<40}  " + "  ".join(
            f"{np.max(np.abs(gs.data[c] - jac.data[c])) * k:10.4g}" for c, _, k in SIGNALS))
    return code

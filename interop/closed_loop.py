"""The closed loop of the SSP in other hosts against our master's Jacobi mode.

libcosim runs the SSP and matches our master given libcosim's hand-over
convention (:func:`libcosim_hand_over`) to round-off
(:data:`EQUAL_STEP_TOLERANCE`); ecos matches our plain Jacobi mode to its
CSV's rounding (:data:`ECOS_TOLERANCE`); fmpy.ssp reads the SSP back
(:func:`read_back_problems`).  Compared on :data:`study.signals.PLANT_STATE`.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from study.signals import PLANT_STATE

ROOT = Path(__file__).resolve().parent.parent

# Plant states compared between libcosim (or ecos) and our master's Jacobi mode.
COMPARED = PLANT_STATE

# |libcosim - master Jacobi| bounds over the check's horizon (2 s), at the
# paper scenario's values (the SSP's), both at equal steps and at each FMU's
# own step with libcosim's hand-over convention given to our master
# (libcosim_hand_over): the same algorithm, so only round-off differs
# (libcosim forms times and step sizes from integer nanoseconds: a step of
# 0.009999999999999998 s).  Measured over 2 s: equal steps h 0 ft, V 0 ft/s,
# gamma 9.4e-17 rad, alpha 2.7e-15 rad, q 1.6e-14 rad/s; own steps h 0, V 0,
# gamma 1.3e-16, alpha 5e-15, q 7.7e-15 (docs/interop.md).  The bounds are
# far above that and far below what one base step of delay anywhere in the
# loop gives (ft within 2 s).
EQUAL_STEP_TOLERANCE = {"plant.h": 1e-6, "plant.V": 1e-7, "plant.gamma": 1e-9,
                        "plant.alpha": 1e-8, "plant.q": 1e-8}

# ecos writes its CSV with 6 decimals; it hands values on as our Jacobi mode
# does, so the bound is the rounding of its CSV (measured 5e-7 at the paper
# scenario's values).
ECOS_TOLERANCE = 2e-6


def libcosim_hand_over(steps: dict[str, float], horizon: float, connections=None) -> tuple:
    """Delay events that give our master's Jacobi mode libcosim's hand-over convention.

    libcosim passes an output on only at base steps that are multiples of the
    least common multiple of both ends' step counts (its
    ``fixed_step_algorithm::transfer_variables``); our Jacobi mode passes it
    on right after the source's step.  For a source whose step ``H_s`` is a
    multiple of the target's ``H_t`` (slow to fast: the outer loop's
    ``gamma_d``, its derivatives and ``beta_c``), libcosim's target steps
    therefore see each sample ``H_s - H_t`` later: exactly a ``delay`` of
    ``H_s - H_t`` on that connection (:mod:`study.events`: the receiver gets
    what it got ``(H_s - H_t) / H_t`` of its steps before; before the first
    hand-over, that one).  Fast to slow and equal steps: the two conventions
    agree (the slow FMU reads the fast one's newest output), no event.

    Parameters
    ----------
    steps : dict
        Communication step [s] per component.
    horizon : float
        [s] The run's stop time (start 0).
    connections : sequence of study.system.Connection, optional
        Default: the system's.

    Returns
    -------
    tuple of study.events.ConnectionEvent

    Raises
    ------
    ValueError
        For a connection whose steps are not multiples one of the other
        (e.g. 0.02 s and 0.03 s): libcosim's hand-over is then not a fixed
        delay.
    """
    from study import events, system
    from cosim.timing import to_fraction

    connections = tuple(system.CONNECTIONS if connections is None else connections)
    tables = []
    for c in connections:
        source, target = to_fraction(steps[c.source]), to_fraction(steps[c.target])
        ratio = source / target
        if ratio.denominator != 1 and (1 / ratio).denominator != 1:
            raise ValueError(f"connection {events.connection_text(c)}: steps {float(source):g} s "
                             f"and {float(target):g} s are not multiples one of the other; "
                             "libcosim's hand-over is then no fixed delay")
        if source > target:
            tables.append({"name": f"libcosim hand-over {events.connection_text(c)}",
                           "time": 0.0, "connection": events.connection_text(c),
                           "delay": float(source - target)})
    return events.parse(tables, steps, 0.0, horizon, connections=connections)


def master_run(horizon: float, step_sizes: dict[str, float] | None = None,
               algorithm: str = "jacobi", record=COMPARED, fmu_dir: Path | None = None,
               parameters: dict[str, dict[str, object]] | None = None, events=()):
    """The closed loop of :mod:`study.system` in our master, as ``python build.py run`` sets it up.

    Parameters
    ----------
    horizon : float
        [s] from t = 0.
    step_sizes : dict, optional
        [s] per component (default: the system's).
    parameters : dict, optional
        ``{instance: {parameter: value}}``; default: the paper scenario's
        (``interop.ssp.SYSTEM_SCENARIO``, what the build's SSP carries).
    events : sequence, optional
        :mod:`study.events` events (e.g. :func:`libcosim_hand_over`).

    The components carry the system's ``initial_outputs_from_state`` (the
    plant), so the FMUs leave initialization in the order ``build.py run``
    uses (command, plant, outer, inner; the FMUs' InitialUnknowns give the
    same order).  An order that breaks the loop at the inner loop makes it
    initialize from the start values of its inputs: its first elevator is
    -0.0086 rad instead of its upper limit 0.349 rad, and the plant's
    altitude trails libcosim's by one base step (5.6 ft within 2 s:
    docs/interop.md).  A run whose initialization order needed a fallback
    (a note in ``result.notes``) is refused here.

    Raises
    ------
    RuntimeError
        The run stopped, or its initialization loop was broken by a fallback.
    """
    from study import system
    from cosim.master import ComponentSetup, simulate
    from study.runner import system_links
    from interop import ssp as ssp_mod

    fmu_dir = Path(fmu_dir or ROOT / "fmus")
    if parameters is None:
        parameters = ssp_mod.scenario_settings(ssp_mod.SYSTEM_SCENARIO, fmu_dir)[0]
    steps = {c.name: float((step_sizes or {}).get(c.name, c.step_size)) for c in system.COMPONENTS}
    components = [ComponentSetup(c.name, fmu_dir / f"{c.model}.fmu", steps[c.name],
                                 dict(parameters.get(c.name, {})), c.initial_outputs_from_state)
                  for c in system.COMPONENTS]
    result = simulate(components, system_links(), list(system.SIGNAL_FLOW_ORDER), 0.0, horizon,
                      min(steps.values()), list(record), algorithm=algorithm, events=events)
    if not result.complete:
        raise RuntimeError(f"our master ({algorithm}) stopped: {result.error}")
    if result.notes:
        raise RuntimeError(f"our master ({algorithm}) initialized in the order "
                           f"{result.init_order} by a fallback: {'; '.join(result.notes)}")
    return result.data


def max_differences(times, values: dict[str, np.ndarray], reference) -> dict[str, float]:
    """max |value - reference| per signal at the reference's sample times."""
    out = {}
    ref_t = np.asarray(reference["time"])
    index = {round(t, 9): i for i, t in enumerate(ref_t)}
    rows = [(i, index[round(float(t), 9)]) for i, t in enumerate(times) if round(float(t), 9) in index]
    if not rows:
        raise RuntimeError("no common sample times")
    mine, theirs = map(list, zip(*rows))
    for name, series in values.items():
        out[name] = float(np.max(np.abs(np.asarray(series)[mine] - np.asarray(reference[name])[theirs])))
    return out


def libcosim_vs_master(ssp: Path, horizon: float, step_sizes: dict[str, float] | None = None,
                       hand_over: str = "libcosim") -> dict[str, float]:
    """max |libcosim - master Jacobi| of the plant states over ``horizon``.

    Both run the SSP's parameter values (:func:`interop.ssp.read_parameters`:
    the build's SSP carries the paper scenario's) at the SSP's step sizes;
    with ``step_sizes`` an SSP with those steps and the same values is
    written to a temporary folder first (from the FMUs in ``ssp``'s folder).

    Parameters
    ----------
    hand_over : {"libcosim", "jacobi"}
        "libcosim": our master gets libcosim's hand-over convention
        (:func:`libcosim_hand_over`; no event at equal steps), so the two
        must agree to round-off.  "jacobi": our plain Jacobi mode, to measure
        what the convention changes.
    """
    from interop import libcosim, ssp as ssp_mod

    if hand_over not in ("libcosim", "jacobi"):
        raise ValueError(f"hand_over {hand_over!r}: expected 'libcosim' or 'jacobi'")
    ssp = Path(ssp)
    fmu_dir = ssp.parent
    parameters = ssp_mod.read_parameters(ssp)
    with tempfile.TemporaryDirectory() as tmp:
        if step_sizes is not None:
            ssp = ssp_mod.write_ssp(Path(tmp) / ssp.name, fmu_dir, step_sizes=step_sizes,
                                    parameters=parameters, stop_time=horizon)
        base, steps = ssp_mod.read_step_sizes(ssp)
        targets = [tuple(name.split(".")) for name in COMPARED]
        lc = libcosim.run_ssp(ssp, horizon, targets, base)
    events = libcosim_hand_over(steps, horizon) if hand_over == "libcosim" else ()
    reference = master_run(horizon, steps, fmu_dir=fmu_dir, parameters=parameters, events=events)
    return max_differences(lc.time, {n: lc[n] for n in COMPARED}, reference)


def ecos_vs_master(ssp: Path, horizon: float) -> tuple[list[str], dict[str, float]]:
    """Run the SSP in ecos once (its parameter set applied); max |ecos - master Jacobi|
    of the plant states, our master given the SSP's parameter values and steps."""
    from interop import hosts, ssp as ssp_mod

    ssp = Path(ssp)
    base, steps = ssp_mod.read_step_sizes(ssp)
    with tempfile.TemporaryDirectory() as tmp:
        run = hosts.run_ecos(ssp, horizon, base, Path(tmp), extra_args=("--parameterSet", "default"))
        if run.returncode != 0 or not run.csv_files:
            return [f"ecos: exit code {run.returncode}, CSV files {len(run.csv_files)}"], {}
        columns = run.read_csv()
    values = {n: columns[n.replace(".", "::")] for n in COMPARED}
    reference = master_run(horizon, steps, fmu_dir=ssp.parent,
                           parameters=ssp_mod.read_parameters(ssp))
    return [], max_differences(columns["time"], values, reference)


def read_back_problems(ssp: Path) -> list[str]:
    """fmpy.ssp reads the SSP (SSP 1.0 schema validation on) and finds the
    system of :mod:`study.system` in it."""
    from fmpy.ssp.ssd import read_ssd

    from study import system

    try:
        ssd = read_ssd(str(ssp))
    except Exception as exc:
        return [f"fmpy.ssp.read_ssd: {exc}"]
    problems = []
    found = {c.name: c for c in ssd.system.elements}
    for c in system.COMPONENTS:
        if c.name not in found:
            problems.append(f"component {c.name} missing")
        elif found[c.name].source != f"resources/{c.model}.fmu":
            problems.append(f"component {c.name}: source {found[c.name].source}")
    links = {(k.startElement, k.startConnector, k.endElement, k.endConnector)
             for k in ssd.system.connections}
    expected = {(k.source, k.source_variable, k.target, k.target_variable) for k in system.CONNECTIONS}
    if links != expected:
        problems.append(f"connections differ from study/system.py: missing "
                        f"{sorted(expected - links)}, extra {sorted(links - expected)}")
    return problems



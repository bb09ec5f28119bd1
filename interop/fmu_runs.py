"""One FMU run alone, inputs at their start values: FMU state round trips in
fmpy (:func:`state_problems`), and runs in fmpy, libcosim and ecos."""

from __future__ import annotations

import tempfile
from pathlib import Path

from interop.fmu_archive import default_step, model_description

def _start_inputs(md) -> dict[int, float]:
    return {v.valueReference: float(v.start) for v in md.modelVariables
            if v.causality == "input" and v.type == "Real" and v.start is not None}


def state_problems(fmu: Path, warmup: int = 5, horizon: int = 5) -> list[str]:
    """Get/set and serialize/deserialize FMU state round trips, with fmpy.

    Step ``warmup`` steps (inputs at their start values), save the state,
    step ``horizon`` more and record every Real output; restore the state
    (as saved, and through its serialized bytes) and step again: the
    outputs must be bit-identical.
    """
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave

    md = model_description(fmu)
    step = default_step(fmu)
    outputs = [v.valueReference for v in md.modelVariables
               if v.causality == "output" and v.type == "Real"]
    unzipdir = extract(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="state_check")
    problems = []
    try:
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        inputs = _start_inputs(md)
        t = 0.0

        def run(t0):
            rows = []
            for k in range(horizon):
                if inputs:
                    slave.setReal(list(inputs), list(inputs.values()))
                slave.doStep(currentCommunicationPoint=t0 + k * step, communicationStepSize=step)
                rows.append(slave.getReal(outputs))
            return rows

        for k in range(warmup):
            slave.doStep(currentCommunicationPoint=t, communicationStepSize=step)
            t += step
        state = slave.getFMUstate()
        serialized = slave.serializeFMUstate(state)
        reference = run(t)
        slave.setFMUstate(state)
        if run(t) != reference:
            problems.append("a continuation from fmi2SetFMUstate differs from the original run")
        restored = slave.deSerializeFMUstate(serialized)
        slave.setFMUstate(restored)
        if run(t) != reference:
            problems.append("a continuation from a deserialized FMU state differs from the original run")
        slave.freeFMUstate(state)
        slave.freeFMUstate(restored)
        slave.terminate()
    except Exception as exc:  # an FMI error status is what this check reports
        problems.append(f"FMU state round trip failed: {type(exc).__name__}: {exc}")
    finally:
        try:
            slave.freeInstance()
        except Exception:
            pass
    return problems


# --------------------------------------------------------------------------- importers
def run_fmpy(fmu: Path, steps: int = 10) -> list[str]:
    """The FMU alone in fmpy (``simulate_fmu``, inputs at start values)."""
    from fmpy import simulate_fmu

    step = default_step(fmu)
    try:
        result = simulate_fmu(str(fmu), stop_time=steps * step, output_interval=step,
                              step_size=step)
    except Exception as exc:
        return [f"fmpy: {type(exc).__name__}: {exc}"]
    if len(result) < steps:
        return [f"fmpy: {len(result)} result rows for {steps} steps"]
    return []


def run_libcosim(fmu: Path, steps: int = 10) -> list[str]:
    """The FMU alone in libcosim (inputs at start values)."""
    from interop import libcosim

    md = model_description(fmu)
    step = default_step(fmu)
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    try:
        result = libcosim.run_fmu(fmu, step, steps * step, outputs[:1])
    except Exception as exc:
        return [f"libcosim: {type(exc).__name__}: {exc}"]
    if len(result.time) != steps:
        return [f"libcosim: {len(result.time)} steps recorded of {steps}"]
    return []


def run_ecos(path: Path, runs: int = 3, steps: int = 10, step: float | None = None,
             extra_args: tuple[str, ...] = ()) -> list[str]:
    """An FMU or SSP in the native host ``ecos``, ``runs`` times: each run
    must exit 0 and write its CSV (a crash at unload shows as a signal)."""
    from interop import hosts

    if step is None:
        step = default_step(path)
    problems = []
    for i in range(runs):
        with tempfile.TemporaryDirectory() as tmp:
            try:
                run = hosts.run_ecos(path, steps * step, step, Path(tmp), extra_args=extra_args)
            except hosts.HostSetupError as exc:
                return [f"ecos: {exc}"]
            if run.returncode != 0:
                tail = (run.stderr or run.stdout).strip().splitlines()[-3:]
                problems.append(f"ecos run {i + 1}/{runs}: exit code {run.returncode}"
                                + (f" ({' | '.join(tail)})" if tail else ""))
            elif not run.csv_files:
                problems.append(f"ecos run {i + 1}/{runs}: no CSV written")
    return problems


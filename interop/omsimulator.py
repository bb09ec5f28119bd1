"""OMSimulator: the form of an SSP written for it, and its run against our master."""

from __future__ import annotations

import csv
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from interop.closed_loop import COMPARED, master_run, max_differences, read_back_problems

OMSIMULATOR = "OMSimulator"
"""The executable looked for on the PATH."""
# OMSimulator steps every FMU at the base step (oms:FixedStepMaster) and hands
# values on as our Jacobi mode does; its CSV rounds.  Measured by hand with
# OMSimulator's CLI on the 200 s paper scenario: |h - master Jacobi at equal
# steps| <= 5e-7 ft.
OMSIMULATOR_TOLERANCE = 1e-5


def omsimulator_form_problems(ssp: Path) -> list[str]:
    """What would stop OMSimulator's importer in an SSP written for it: any
    ``ssd:Annotations`` inside an ``ssd:Component``; and fmpy.ssp reads it."""
    from interop import ssp as ssp_mod

    problems = [f"component {name}: {n} ssd:Annotations (OMSimulator aborts on them)"
                for name, n in ssp_mod.component_annotations(ssp).items() if n]
    return problems + read_back_problems(ssp)


def run_omsimulator(executable: str, ssp: Path, horizon: float, workdir: Path,
                    timeout: float = 600.0) -> tuple[subprocess.CompletedProcess, Path]:
    """Run an SSP in OMSimulator's command line for ``horizon`` seconds.

    OMSimulator simulates 1 s unless given ``--stopTime`` (it ignores the
    SSD's DefaultExperiment), so it is always given.  Returns the finished
    process and the CSV it was asked to write (``--resultFile``).
    """
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    result = workdir / "omsimulator.csv"
    proc = subprocess.run([executable, f"--stopTime={float(horizon)!r}",
                           f"--resultFile={result}", str(Path(ssp).resolve())],
                          cwd=workdir, capture_output=True, text=True, timeout=timeout)
    return proc, result


def read_omsimulator_csv(path: Path) -> dict[str, np.ndarray]:
    """OMSimulator's CSV as ``{"time" or "component.variable": values}`` (its names
    are ``<model>.<system>.<component>.<variable>``)."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    names = [h.strip().strip('"') for h in rows[0]]
    names = [n if n == "time" else ".".join(n.split(".")[-2:]) for n in names]
    values = np.asarray([[float(v) for v in row] for row in rows[1:] if row], float)
    return {n: values[:, i] for i, n in enumerate(names)}


def omsimulator_vs_master(ssp: Path, horizon: float, executable: str,
                          fmu_dir: Path | None = None) -> tuple[list[str], dict[str, float]]:
    """Run an SSP written for OMSimulator there; max |OMSimulator - master Jacobi| of the
    plant states, our master at the SSP's parameter values with every FMU at the base step
    (the FMUs of ``fmu_dir``, default the SSP's folder)."""
    from interop import ssp as ssp_mod

    ssp = Path(ssp)
    fmu_dir = Path(fmu_dir) if fmu_dir is not None else ssp.parent
    base = float(ssp_mod.read_base_step(ssp))
    with tempfile.TemporaryDirectory() as tmp:
        proc, result = run_omsimulator(executable, ssp, horizon, Path(tmp))
        if proc.returncode != 0 or not result.exists():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            return [f"OMSimulator: exit code {proc.returncode}"
                    + (f" ({' | '.join(tail)})" if tail else "")
                    + ("" if result.exists() else ", no result file")], {}
        columns = read_omsimulator_csv(result)
    missing = [n for n in COMPARED if n not in columns]
    if missing:
        return [f"OMSimulator's result has no {', '.join(missing)}"], {}
    equal = {name: base for name in ssp_mod.component_annotations(ssp)}
    reference = master_run(horizon, equal, fmu_dir=fmu_dir,
                           parameters=ssp_mod.read_parameters(ssp))
    diffs = max_differences(columns["time"], {n: columns[n] for n in COMPARED}, reference)
    return [f"max |OMSimulator - master Jacobi| of {n} = {d:.3g} > {OMSIMULATOR_TOLERANCE:.3g}"
            for n, d in diffs.items() if not d <= OMSIMULATOR_TOLERANCE], diffs


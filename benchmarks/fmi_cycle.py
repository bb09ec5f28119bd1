"""The timed loop the per-FMU benchmarks share: setReal, doStep, getReal in fmpy.

A host's cost of one communication step of one FMU, measured the way a
simple fmpy master pays it (fmpy's FMU2Slave, which builds ctypes arrays per
call; the project's master avoids that, see cosim/fast_path.py).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path


def best_cycle_time(fmu_path: Path, dt: float, input_names, rows, output_names,
                    runs: int, initial_inputs=None) -> float:
    """Best wall time [s] of ``len(rows)`` step cycles over ``runs`` fresh instances.

    Parameters
    ----------
    fmu_path : Path
    dt : float
        Communication step [s].
    input_names, output_names : sequence of str
        Variables set before and read after each doStep.
    rows : sequence of sequences of float
        The input values of each step, in ``input_names`` order.
    runs : int
    initial_inputs : sequence of float, optional
        Values of ``input_names`` set in Initialization Mode (default: none set).
    """
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(fmu_path))
    inputs = [vr[name] for name in input_names]
    outputs = [vr[name] for name in output_names]
    best = float("inf")
    try:
        for run in range(runs):
            slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                              modelIdentifier=md.coSimulation.modelIdentifier,
                              instanceName=f"{md.modelName}{run}")
            slave.instantiate()
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            if initial_inputs is not None:
                slave.setReal(inputs, list(initial_inputs))
            slave.exitInitializationMode()
            set_real, do_step, get_real = slave.setReal, slave.doStep, slave.getReal
            t = 0.0
            start = time.perf_counter()
            for values in rows:
                set_real(inputs, values)
                do_step(t, dt)
                get_real(outputs)
                t += dt
            best = min(best, time.perf_counter() - start)
            slave.terminate()
            slave.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    return best

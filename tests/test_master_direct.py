"""The master computes exactly what the same loop computes without FMI.

:func:`study.direct.run_direct` calls the pure functions of ``plant/`` and
``controllers/`` in the master's Gauss-Seidel multi-rate schedule; the FMU
co-simulation must reproduce it bit for bit (the FMUs are thin adapters and
the master exchanges doubles unchanged).
"""

import dataclasses

import numpy as np
import pytest

from study.direct import COLUMNS, run_direct
from study.runner import prepare, run
from study.scenario import load_scenario


@pytest.mark.parametrize("name, stop, steps", [
    ("paper_square_wave", 10.0, None),
    ("literature_cm_sign", 5.0, None),
    ("slow_outer_loop", 5.0, None),
    ("velocity_step", 15.0, {"command": 0.03, "outer": 0.06, "inner": 0.01, "plant": 0.02}),
])
def test_master_equals_direct_calls(built_fmus, name, stop, steps):
    scenario = dataclasses.replace(load_scenario(name), stop_time=stop)
    if steps:
        scenario = dataclasses.replace(scenario, steps=steps, output_interval=0.06)
    setup = prepare(scenario)
    result = run(setup)
    assert result.complete, result.error
    direct, _ = run_direct(scenario, {c.name: dict(c.parameters) for c in setup.components})
    assert len(direct) == len(result.data)
    for column in ("time",) + COLUMNS:
        np.testing.assert_array_equal(result.data[column], direct[column], err_msg=column)

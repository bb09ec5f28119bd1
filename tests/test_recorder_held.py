"""The recorder copies the values the master holds (issue 11): the same table as reading
every column through FMI at every row, without the FMI calls for the held columns."""

import dataclasses

import numpy as np
import pytest

from cosim import master
from study.runner import prepare, run
from study.scenario import load_scenario


def _run_reading_everything_through_fmi(setup, monkeypatch, algorithm=None):
    sample = master.Recorder.sample
    monkeypatch.setattr(master.Recorder, "sample",
                        lambda self, t, through_fmi=False: sample(self, t, True))
    try:
        return run(setup, algorithm=algorithm, loop="python")   # the Python recorder
    finally:
        monkeypatch.setattr(master.Recorder, "sample", sample)


@pytest.mark.parametrize("name, algorithm", [
    ("paper_square_wave", "gauss-seidel"),
    ("paper_square_wave", "jacobi"),
    ("density_step", None),               # a parameter event between steps (at 30 s)
    ("stuck_elevator", None),             # an event on a connection
])
def test_held_values_equal_fresh_reads(built_fmus, monkeypatch, name, algorithm):
    scenario = load_scenario(name)
    scenario = dataclasses.replace(scenario, stop_time=min(scenario.stop_time, 40.0))
    setup = prepare(scenario)
    held = run(setup, algorithm=algorithm)
    fresh = _run_reading_everything_through_fmi(setup, monkeypatch, algorithm)
    assert held.complete and fresh.complete, (held.error, fresh.error)
    np.testing.assert_array_equal(held.data, fresh.data)


def test_held_columns_cost_no_fmi_call(built_fmus, monkeypatch):
    """Per row, FMI reads only for the FMUs with recorded columns that are not
    connected outputs, and only for those columns (all Real in this scenario's
    FMUs but the plant's and controllers' Boolean flags, read by the same
    reader)."""
    setup = prepare(dataclasses.replace(load_scenario("paper_square_wave"), stop_time=1.0))
    asked = []
    reader = master.FmuInstance.row_reader

    def counting_reader(self, names, positions):
        read_into = reader(self, names, positions)

        def counted(row):
            asked.append((self.name, tuple(names)))
            return read_into(row)
        return counted
    monkeypatch.setattr(master.FmuInstance, "row_reader", counting_reader)
    result = run(setup)
    assert result.complete, result.error
    rows = len(result.data)
    connected = {(l.source, l.source_variable) for l in setup.links}
    recorded = [tuple(c.split(".", 1)) for c in setup.record]
    held = [c for c in recorded if c in connected]
    assert held, "the paper scenario records connected outputs (plant.h, ...)"
    # the held columns are read through FMI in the first row only
    held_reads = [(comp, n) for comp, names in asked for n in names if (comp, n) in connected]
    assert sorted(held_reads) == sorted(held)
    # the other columns: one read per FMU and row
    others = {comp for comp, n in recorded if (comp, n) not in connected}
    components = {comp for comp, _ in recorded}
    assert len(asked) == len(components) + (rows - 1) * len(others)

"""Today's paper results are reproduced (issue 11): the speed work changes no number.

``tests/reference/paper_square_wave.csv`` holds the paper scenario's key
columns every second, written by ``tests/reference/generate.py`` from the
build before the speed work, each value as ``repr`` (read back to the same
double).  The FMI run and the direct loop must reproduce it: bit-identical
is what a speed change that keeps the same floating-point operations in the
same order gives; the tolerance allows only one unit in the last place
(``math.ulp``), the rounding of a 17-digit text that a different CSV writer
or reader could introduce, nothing a changed operation would hide (a
reassociated sum moves the plant's altitude by far more over 200 s).
"""

import csv
import importlib.util
import math
from pathlib import Path

import pytest

from study.direct import run_direct
from study.runner import prepare, run
from study.scenario import load_scenario

REFERENCE = Path(__file__).resolve().parent / "reference" / "paper_square_wave.csv"
_spec = importlib.util.spec_from_file_location("paper_reference_generate",
                                               REFERENCE.with_name("generate.py"))
generate = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(generate)


def _reference():
    with REFERENCE.open() as f:
        rows = list(csv.reader(f))
    header, values = rows[0], [[float(x) for x in r] for r in rows[1:]]
    return header, values


def _compare(data, header, values, what):
    index = generate.reference_rows(data)
    assert len(index) == len(values), f"{what}: {len(index)} rows every 1 s, reference {len(values)}"
    worst = []
    for i, row in zip(index, values):
        for name, expected in zip(header, row):
            if name not in data.dtype.names:    # the direct loop keeps fewer columns
                continue
            got = float(data[name][i])
            if abs(got - expected) > math.ulp(expected):
                worst.append(f"{name} at t={row[0]:g} s: {got!r}, reference {expected!r}")
    assert not worst, f"{what} differs from {REFERENCE.name} in {len(worst)} values: " \
        + "; ".join(worst[:5])


@pytest.fixture(scope="module")
def setup(built_fmus):
    return prepare(load_scenario("paper_square_wave"))


def test_fmi_run_reproduces_reference(setup):
    header, values = _reference()
    result = run(setup)
    assert result.complete, result.error
    _compare(result.data, header, values, "FMI run")


def test_direct_loop_reproduces_reference(setup):
    header, values = _reference()
    direct, _ = run_direct(setup.scenario, {c.name: dict(c.parameters) for c in setup.components})
    _compare(direct, header, values, "direct loop")

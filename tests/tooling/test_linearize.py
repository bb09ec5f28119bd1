"""``python build.py linearize``: the vehicle's modes through FMI (issue 19, item 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import model


def test_linearize_prints_the_modes_with_numpys_eigenvalues_of_the_jacobian(built_fmus, capsys):
    from tooling import cli, linearize

    trim = model.cruise_trim()
    A0, _ = model.jacobian(trim.state, (trim.delta_e, trim.beta), model.VehicleParameters())
    A, _ = linearize.fmu_jacobian(built_fmus["HypersonicVehicle"], trim)
    assert np.array_equal(A, A0)
    found = linearize.modes(A)
    key = lambda z: (z.real, z.imag)
    assert sorted((m.eigenvalue for m in found), key=key) == sorted(map(complex, np.linalg.eigvals(A0)), key=key)
    names = [m.name for m in found]
    assert names == ["short period"] * 2 + ["phugoid"] * 2 + ["height mode"] + ["engine"] * 2
    assert found[0].eigenvalue.real > 0 and found[0].time_to_double == pytest.approx(math.log(2) / found[0].eigenvalue.real)
    assert found[-1].damping == pytest.approx(0.7) and found[-1].natural_frequency == pytest.approx(20.0)

    assert cli.main(["linearize"]) == 0
    out = capsys.readouterr().out
    for name in ("short period", "phugoid", "height mode", "engine", "time to double"):
        assert name in out
    assert f"{found[0].eigenvalue.real:.6g}" in out and f"{found[0].time_to_double:.4g}" in out


def test_linearize_at_another_point_and_without_a_trim(built_fmus, capsys):
    from tooling import cli

    assert cli.main(["linearize", "--V", "12000", "--h", "100000"]) == 0
    assert "trim at V = 12000 ft/s, h = 100000 ft" in capsys.readouterr().out
    assert cli.main(["linearize", "--V", "500"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("linearize: trim at V = 500") and len(err.strip().splitlines()) == 1

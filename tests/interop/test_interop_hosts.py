"""Native hosts run our FMUs with no environment: ecos 20/20 clean exits.

Before the project's own binary (issue 9), ecos needed LD_PRELOAD of
libpython, PYTHONPATH to numpy and PYTHONHOME unset; now the environment is
empty.  ecos itself still needs libtbb, given to the dynamic loader as
``--library-path`` (interop.hosts.ecos_command), not through the environment.
"""

from __future__ import annotations

import os
import subprocess

import pytest

from interop import hosts
from helpers import build_py


def test_ecos_command_needs_no_environment():
    command = hosts.ecos_command()
    assert os.access(command[-1], os.X_OK)
    version = subprocess.run([*command, "-v"], env={}, capture_output=True, text=True, timeout=60)
    assert version.returncode == 0 and version.stdout.strip() == "v0.7.2"
    # without tbb's folder ecos itself cannot start: the argument is needed
    bare = subprocess.run([command[-1], "-v"], env={}, capture_output=True, text=True, timeout=60)
    assert bare.returncode != 0 and "libtbb.so.12" in bare.stderr


@pytest.mark.hosts
def test_ecos_runs_the_plant_fmu_20_times_with_clean_exits_and_no_environment(built_fmus, tmp_path):
    plant = built_fmus["HypersonicVehicle"]
    for i in range(20):
        run = hosts.run_ecos(plant, 0.1, 0.01, tmp_path / str(i))
        assert run.returncode == 0, (i, run.stdout[-2000:], run.stderr[-2000:])
        columns = run.read_csv()
        # trimmed level flight at the default V0, h0; inputs at their start values
        # ecos writes the start row and, depending on rounding, the last step's
        assert columns["time"][0] == 0.0 and 0.09 - 1e-9 <= columns["time"][-1] <= 0.1 + 1e-9
        assert columns["instance::h"][0] == 110000.0 and columns["instance::V"][0] == 15060.0
        assert abs(columns["instance::h"][-1] - 110000.0) < 10.0


def test_host_env_verb_is_gone():
    done = build_py("host-env")
    assert done.returncode == 2 and "invalid choice" in done.stderr

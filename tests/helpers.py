"""What several test files share, defined once: where the project is, its FMUs'
names, scenario files and their one-line refusals, ``python build.py`` and fresh
interpreters run as the tests run them, the Ticker pair of the master's tests,
the references that tests of the mathematics and of the FMUs both use, the
campaign files and the campaign command of tests/campaigns/.

Imported as ``helpers``: pytest puts ``tests/`` (the folder of
``tests/conftest.py``) on ``sys.path``, as for ``fmi_host`` and
``portable_host``.  Fixtures are in ``tests/conftest.py``.
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from plant import model
from study.scenario import ScenarioError, load_scenario
from study.system import Connection
from tooling.build import FMU_SOURCES

ROOT = Path(__file__).resolve().parent.parent        # the project (the folder of build.py)
FMU_NAMES = tuple(s.name for s in FMU_SOURCES)        # the four FMUs, in the build's order


# ---------------------------------------------------------------- scenario files, refusals

def write_scenario(folder: Path, text: str, name: str = "s") -> Path:
    """``text`` (dedented, ``{name}`` replaced by ``name``) as ``folder/<name>.toml``."""
    path = folder / f"{name}.toml"
    path.write_text(textwrap.dedent(text).replace("{name}", name))
    return path


def scenario_refused(folder: Path, text: str, key: str, reason: str) -> ScenarioError:
    """Write ``text`` as a scenario file, load it and expect the refusal the
    developers' guide asks for: one line naming the file, ``key`` and a reason
    containing ``reason``."""
    path = write_scenario(folder, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert err.key == key, str(err)
    assert reason in err.reason, str(err)
    assert str(path) in str(err), str(err)
    assert "\n" not in str(err), str(err)
    return err


def campaign_refused(folder: Path, text: str, old: str, new: str, key: str) -> ScenarioError:
    """Write the campaign ``text`` with ``old`` replaced by ``new`` (``old`` must
    be in it) as ``small.toml``, load it and expect the one-line refusal naming
    the file and ``key``."""
    import campaigns

    assert old in text
    path = folder / "small.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ScenarioError) as info:
        campaigns.load_campaign(path)
    err = info.value
    assert err.key == key, str(err)
    assert str(path) in str(err), str(err)
    assert "\n" not in str(err), str(err)
    return err


def one_error_line(stderr: str) -> str:
    """The command's error output is one line, ``error: ...``, and no traceback: that line."""
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    assert "Traceback" not in stderr
    return lines[0]


# ---------------------------------------------------------------- campaign files, the campaign command

# The 4-run campaign of 10 s runs of the paper scenario (``{name}``: its name,
# see :func:`write_campaign`) that the Dask tests of tests/campaigns/ run.
SMALL_CAMPAIGN = """\
name = "{name}"
description = "4 runs of 10 s, plant mass and (both models') density dispersed"
scenario = "paper_square_wave"
stop_time = 10.0
trajectory_interval = 0.5

[monte_carlo]
runs = 4
seed = 11

[[monte_carlo.dispersions]]
target = "plant.m"
distribution = "uniform"
kind = "relative"
half_width = 0.03

[[monte_carlo.dispersions]]
target = "vehicle.rho0"
distribution = "normal"
sigma = 0.02
truncate = 3.0
apply_to = "both"
"""


def write_campaign(folder: Path, text: str, name: str) -> Path:
    """``text`` (``str.format``-ed with ``name``) as ``folder/<name>.toml``."""
    path = folder / f"{name}.toml"
    path.write_text(text.format(name=name))
    return path


def campaign_file(folder: Path, body: str, scenario: str = "paper_square_wave", name: str = "c",
                  **fields) -> Path:
    """``folder/<name>.toml``: a campaign of ``scenario`` (its name, a
    description, the scenario) followed by ``body``; ``fields`` given, the
    body is ``str.format``-ed with them first (``{axis}``, ``{dispersion}``)."""
    if fields:
        body = body.format(**fields)
    path = folder / f"{name}.toml"
    path.write_text(f'name = "{name}"\ndescription = "x"\nscenario = "{scenario}"\n{body}')
    return path


def campaign_cli(*args, build: bool = False) -> int:
    """``python build.py campaign ARGS --quiet`` in this process, its exit code;
    with ``--no-build`` unless ``build`` (the test sees the build or its refusal)."""
    from tooling.cli import main

    return main(["campaign", *map(str, args), *(() if build else ("--no-build",)), "--quiet"])


def rows_without_wall(path: Path) -> list[dict]:
    """The rows of a campaign's runs.csv without the wall-clock columns: the
    columns that are the same whatever the workers and the order of the runs."""
    from campaigns import report

    rows = report.read_runs_csv(path)
    for r in rows:
        for c in report.WALL_COLUMNS:
            r.pop(c)
    return rows


# ---------------------------------------------------------------- child processes

def stepping_fmu(cls, name: str = "stepping", **during_initialization):
    """An instance of the FMU class ``cls`` called directly (no binary), out of
    initialization at t = 0 and stepping; ``during_initialization`` set as its
    attributes in Initialization Mode (a controller's V and h, ...)."""
    fmu = cls(instance_name=name)
    fmu.setup_experiment(0.0)
    fmu.enter_initialization_mode()
    for key, value in during_initialization.items():
        setattr(fmu, key, value)
    fmu.exit_initialization_mode()
    return fmu


def build_py(*args: str, cwd: Path | None = None, env: dict | None = None, timeout: float = 300,
             root: Path = ROOT, python: str = sys.executable) -> subprocess.CompletedProcess:
    """``python <root>/build.py ARGS`` in ``cwd`` (default: ``root``), its output
    captured as text.

    ``root`` is another copy of the project (a clone), ``python`` another
    interpreter (``"python"``: the one ``env``'s PATH finds)."""
    return subprocess.run([python, str(root / "build.py"), *args], cwd=cwd or root, env=env,
                          capture_output=True, text=True, timeout=timeout)


def without_pythonpath() -> dict:
    """This process's environment without PYTHONPATH: a child interpreter sees
    the project only where it is told to look."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def python_json(code: str, *args: str, flags: tuple[str, ...] = (), cwd: Path = ROOT,
                timeout: float = 300):
    """Run ``code`` in a fresh interpreter (``python FLAGS -c code ARGS``,
    no PYTHONPATH); it must exit 0; its last line of output, read as JSON."""
    done = subprocess.run([sys.executable, *flags, "-c", code, *args], cwd=cwd,
                          env=without_pythonpath(), capture_output=True, text=True,
                          timeout=timeout)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------- the Ticker pair

TICKER_SOURCE = ROOT / "tests" / "engine" / "master_fmus" / "cosim_ticker.py"

# Two Ticker instances feed each other their clocks; the columns every test records.
TICKER_LINKS = [Connection("A", "clock", "B", "u"), Connection("B", "clock", "A", "u")]
TICKER_RECORD = ["A.n_steps", "B.n_steps", "A.u_seen", "B.u_seen", "A.t_last", "B.t_last", "B.count"]


def build_ticker(dest: Path) -> Path:
    """Build the Ticker test FMU into ``dest`` (with the project's
    modelDescription and binary); its path."""
    from tooling import fmu_writer, native

    return fmu_writer.write_fmu(TICKER_SOURCE, dest, native.compile_binary(), [ROOT / "fmu_common"])


# ---------------------------------------------------------------- references of the mathematics

def analytic_step(t):
    """Unit-step response of the command filter 1/((s+1)^2 (3s+1)) by partial
    fractions, and its first three derivatives (tests/models/test_command.py
    checks it against scipy.signal)."""
    t = np.asarray(t, dtype=float)
    e1, e3 = np.exp(-t), np.exp(-t / 3)
    y = 1 - 9 / 4 * e3 + (5 / 4 + t / 2) * e1
    y1 = 3 / 4 * e3 - (3 / 4 + t / 2) * e1
    y2 = -1 / 4 * e3 + (1 / 4 + t / 2) * e1
    y3 = 1 / 12 * e3 + (1 / 4 - t / 2) * e1
    return y, y1, y2, y3


def random_states(n: int, seed: int = 19):
    """``n`` pairs (valid vehicle state around the cruise point, off trim; delta_e),
    the same for a given ``seed``."""
    rng = random.Random(seed)
    trim = model.cruise_trim()
    for _ in range(n):
        v, h, _, alpha, _, beta, _ = trim.state
        yield ((v * rng.uniform(0.8, 1.2), h * rng.uniform(0.8, 1.2), rng.uniform(-0.2, 0.2),
                alpha + rng.uniform(-0.1, 0.1), rng.uniform(-0.2, 0.2), beta * rng.uniform(0.2, 8.0),
                rng.uniform(-1.0, 1.0)), rng.uniform(-0.2, 0.2))

"""What several test files share, defined once: where the project is, its FMUs'
names, scenario files and their one-line refusals.

Imported as ``helpers``: pytest puts ``tests/`` (the folder of
``tests/conftest.py``) on ``sys.path``, as for ``fmi_host`` and
``portable_host``.  Fixtures are in ``tests/conftest.py``.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from study.scenario import ScenarioError, load_scenario
from tooling.build import FMU_SOURCES

ROOT = Path(__file__).resolve().parent.parent        # the project (the folder of build.py)
FMU_NAMES = tuple(s.name for s in FMU_SOURCES)        # the four FMUs, in the build's order


# ---------------------------------------------------------------- scenario files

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

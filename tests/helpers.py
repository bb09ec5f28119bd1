"""What several test files share, defined once.

Imported as ``helpers``: pytest puts ``tests/`` (the folder of
``tests/conftest.py``) on ``sys.path``, as for ``fmi_host`` and
``portable_host``.  Fixtures are in ``tests/conftest.py``.
"""

from __future__ import annotations

from pathlib import Path

from tooling.build import FMU_SOURCES

ROOT = Path(__file__).resolve().parent.parent        # the project (the folder of build.py)
FMU_NAMES = tuple(s.name for s in FMU_SOURCES)        # the four FMUs, in the build's order

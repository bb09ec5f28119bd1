"""The packages an FMU bundles, and the check that the ones in use are those.

Every FMU loaded in one process shares one Python interpreter (``docs/fmi-notes.md``):
a package bundled into several FMUs (``plant``, ``controllers``,
``fmu_common``) is imported once, from whichever FMU comes first, and stays in
``sys.modules`` after that FMU's folder is gone (fmpy's ``simulate_fmu``
deletes its extraction).  Two consequences, both handled here:

* a later FMU that needs a submodule the first did not import would fail to
  instantiate ("Failed to instantiate model"): every package's ``__init__``
  therefore imports all of its run-time submodules, so a loaded package is
  complete;
* FMUs from two different builds would silently run the first one's code:
  the build writes ``resources/bundle.json`` (a hash of each bundled
  package), and each FMU compares it with the packages actually loaded, and
  refuses to initialize, naming the package, when they differ.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

MANIFEST = "bundle.json"
# FMU adapter scripts live in the package folders of the source tree but are
# top-level modules inside an FMU (pythonfmu leaves an FMU's own script out of
# its copy of the folder): they are not part of a package's identity.
ADAPTER_SCRIPT = "hsv_*_fmu.py"


def package_hash(folder: Path) -> str:
    """SHA-256 over a package folder's ``*.py`` files (relative names and bytes),
    the FMU adapter scripts excepted."""
    folder = Path(folder)
    digest = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*.py")
                       if "__pycache__" not in p.parts and not p.match(ADAPTER_SCRIPT)):
        digest.update(path.relative_to(folder).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def manifest(root: Path, packages) -> str:
    """The JSON text of ``resources/bundle.json`` for ``packages`` under ``root``."""
    return json.dumps({p: package_hash(Path(root) / p) for p in packages}, indent=1, sort_keys=True)


def loaded_package_problem(resources) -> str | None:
    """Describe a bundled package loaded in this process from other sources, or None.

    Parameters
    ----------
    resources : str or Path or None
        The FMU's resources folder (None when the class is instantiated
        outside an FMU, as the build does).
    """
    if not resources:
        return None
    path = Path(resources) / MANIFEST
    if not path.exists():
        return None
    wanted = json.loads(path.read_text())
    for package, digest in wanted.items():
        module = sys.modules.get(package)
        if module is None:
            continue
        loaded = getattr(module, "__bundle_hash__", None)
        origin = Path(list(getattr(module, "__path__", []) or [""])[0])
        if loaded is None:
            if not origin.is_dir():
                return (f"package '{package}' is loaded from {origin}, which no longer exists, "
                        "so it cannot be compared with the one bundled in this FMU")
            loaded = package_hash(origin)
            module.__bundle_hash__ = loaded  # type: ignore[attr-defined]  # our tag on a module
        if loaded != digest:
            return (f"package '{package}' already loaded in this process (from {origin}) differs "
                    f"from the one bundled in this FMU ({Path(resources) / package}): pythonfmu "
                    "FMUs share one interpreter, so FMUs from different builds of this project "
                    "cannot run in one process; rebuild them together (python build.py build)")
    return None

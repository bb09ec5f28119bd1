"""Write an FMU in one pass: a pythonfmu slave class with the project's binary.

pythonfmu is the authoring API of the FMUs (the ``Fmi2Slave`` classes and
their variable types); the archive is written here, from one instance of
the class and the files it bundles, in one ``zip`` (:func:`write_fmu`):

=======================================  ==========================================================
``modelDescription.xml``                 :func:`tooling.model_description.fmi2_description`
``binaries/linux64/<identifier>.so``     the project's FMI 2.0 binary (:func:`tooling.native.compile_binary`)
``resources/<script>.py``                the adapter script (a top-level module in the FMU)
``resources/<package>/...py``            every ``.py`` of each bundled package folder, but
                                         ``__pycache__`` and, in the script's own folder, the script
``resources/pythonfmu/*.py``             pythonfmu's pure-Python part (:func:`tooling.native.pythonfmu_files`)
``resources/fmi2_python.txt``            the record the binary and the bootstrap read (:func:`tooling.native.record_text`)
``resources/fmi2_python_bootstrap.py``   ``fmu_common/native/bootstrap.py``, which the binary executes
=======================================  ==========================================================

and the caller's further resources (:func:`tooling.build.build_fmu`: the
requirements, the bundle manifest, the compiled runtime's extension modules).
The Python files are placed as pythonfmu's builder places them; only Python
sources are bundled (the C sources under ``fmu_common/native/`` are compiled
into the binary, nothing in an FMU reads them).
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import sys
from pathlib import Path

from tooling import native

ROOT = Path(__file__).resolve().parent.parent
# The modules whose code decides what an FMU holds (with pythonfmu's bundled
# files: :func:`fingerprint`).
WRITER_FILES = tuple(Path(__file__).parent / name
                     for name in ("fmu_writer.py", "model_description.py", "native.py"))


def load_class(script: Path, class_name: str | None = None):
    """The FMU class of ``script``, imported under the script's module name.

    ``class_name`` None: the one non-abstract ``Fmi2Slave`` subclass the
    script defines.  ``sys.modules`` and ``sys.path`` keep no trace of the
    script (the packages it imports stay loaded).

    Raises
    ------
    ValueError
        No such class, or (``class_name`` None) not exactly one.
    """
    from pythonfmu import Fmi2Slave

    script = Path(script)
    name = script.stem
    previous, path_before = sys.modules.get(name), list(sys.path)
    spec = importlib.util.spec_from_file_location(name, script)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    sys.path.insert(0, str(script.parent))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path[:] = path_before
        if previous is None:
            sys.modules.pop(name, None)
        else:
            sys.modules[name] = previous
    if class_name is not None:
        cls = getattr(module, class_name, None)
        if not (inspect.isclass(cls) and issubclass(cls, Fmi2Slave)):
            raise ValueError(f"{script}: no Fmi2Slave class {class_name!r}")
        return cls
    found = [c for c in vars(module).values() if inspect.isclass(c) and issubclass(c, Fmi2Slave)
             and c.__module__ == name and not inspect.isabstract(c)]
    if len(found) != 1:
        raise ValueError(f"{script}: expected one Fmi2Slave class, found "
                         f"{', '.join(c.__name__ for c in found) or 'none'}")
    return found[0]


def python_sources(script: Path, packages=()) -> dict[str, Path]:
    """``{archive name: file}`` of the Python sources an FMU bundles (module docstring)."""
    script = Path(script).resolve()
    files = {f"resources/{script.name}": script}
    for folder in map(Path, packages):
        folder = folder.resolve()
        for path in sorted(folder.rglob("*.py")):
            relative = path.relative_to(folder)
            if "__pycache__" in relative.parts or (path == script and folder == script.parent):
                continue
            files[f"resources/{folder.name}/{relative.as_posix()}"] = path
    return files


def fingerprint() -> str:
    """What the writer adds to an FMU's build hash: its own code and pythonfmu's bundled files."""
    import pythonfmu

    digest = hashlib.sha256(pythonfmu.__version__.encode())
    for path in WRITER_FILES:
        digest.update(path.read_bytes())
    for name, data in native.pythonfmu_files().items():
        digest.update(name.encode())
        digest.update(data)
    return digest.hexdigest()


def write_fmu(script: Path, dest: Path, binary: Path, packages=(), class_name: str | None = None,
              resources: dict[str, bytes] | None = None) -> Path:
    """Write the FMU of ``script``'s class (:func:`load_class`) and return its path.

    Parameters
    ----------
    dest : Path
        The ``.fmu`` file, or a folder for ``<modelIdentifier>.fmu``.
    binary : Path
        The project's FMI 2.0 binary.
    packages : iterable of Path
        Package folders bundled under ``resources/`` (:func:`python_sources`).
    resources : dict, optional
        Further archive entries (name: bytes).

    Raises
    ------
    ValueError
        From :func:`load_class` or :func:`tooling.model_description.fmi2_description`.
    """
    import pythonfmu

    from tooling.model_description import fmi2_description

    script = Path(script)
    slave = load_class(script, class_name)(instance_name="build")
    identifier = slave.modelName
    entries = {"modelDescription.xml": fmi2_description(
        slave, f"hypersonic-fmi tooling/fmu_writer.py (pythonfmu {pythonfmu.__version__} classes)"),
        f"binaries/linux64/{identifier}.so": Path(binary).read_bytes()}
    entries.update((name, path.read_bytes()) for name, path in python_sources(script, packages).items())
    entries.update(native.pythonfmu_files())
    error_class = native.ERROR_CLASS if "resources/fmu_common/base.py" in entries else None
    entries[f"resources/{native.RECORD}"] = native.record_text(
        script.stem, type(slave).__name__, str(slave.guid), error_class).encode()
    entries["resources/fmi2_python_bootstrap.py"] = native.BOOTSTRAP.read_bytes()
    entries.update(resources or {})
    dest = Path(dest)
    target = dest if dest.suffix == ".fmu" else dest / f"{identifier}.fmu"
    target.parent.mkdir(parents=True, exist_ok=True)
    native.write_archive(target, entries)
    return target

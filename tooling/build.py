"""Build the project's FMUs into ``fmus/``.

Each FMU is written in one pass by :mod:`tooling.fmu_writer` from its
pythonfmu class (the authoring API: variables and their types) and the
declarations of :class:`fmu_common.base.FmuBase`: the modelDescription, the
project's own binary (``tooling/native.py``, ``fmu_common/native/``) and the
resources; :func:`build_fmu` adds the project's resources (requirements,
bundle manifest, compiled runtime).  The FMI 3.0 versions
(``fmus/fmi3/``) are derived from the FMI 2.0 FMUs
(:func:`tooling.native.derive_fmi3`), the self-contained ones by
:mod:`tooling.self_contained`.

The runtime (``runtime="compiled"``, the default) bundles, beside the
sources in each FMU's ``resources/``, the extension modules that mypyc
compiled from them (:mod:`tooling.compiled`, ``docs/compiled-runtime.md``):
the same mathematics, bit for bit, faster.  Without mypy, or when the
compile fails, the build says why in one line and builds the pure-Python
FMUs (``runtime="python"``), which compute the same results.  The binary is
C too: without a C compiler no FMU with it can be built (:data:`NO_COMPILER`).

Idempotent: an FMU is rebuilt only when a source it bundles, the binary's
sources, the writer's code, pythonfmu's bundled files, or the runtime
(compiled or not, and then mypy's version and the compiler flags) changed
(:func:`build_hash`; the hashes are kept in ``fmus/.build-hashes.json``).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from study.runner import COMPILED_RECORD, runtime_kind  # noqa: F401  (build.runtime_kind ...)

ROOT = Path(__file__).resolve().parent.parent
FMU_DIR = ROOT / "fmus"
HASH_FILE = FMU_DIR / ".build-hashes.json"
# The FMI 3.0 co-simulation versions of the FMUs (tooling.native.derive_fmi3).
FMI3_DIR = FMU_DIR / "fmi3"


@dataclass(frozen=True)
class FmuSource:
    """One FMU: its model name, adapter script and the packages bundled with it."""

    name: str
    script: str              # path relative to ROOT
    packages: tuple[str, ...]  # top-level packages bundled under resources/

    @property
    def script_path(self) -> Path:
        return ROOT / self.script

    @property
    def fmu_path(self) -> Path:
        return FMU_DIR / f"{self.name}.fmu"

    @property
    def fmi3_path(self) -> Path:
        """The FMI 3.0 co-simulation version (the same Python class and runtime),
        in ``fmi3/`` of wherever the FMI 2.0 FMUs are built."""
        return FMU_DIR / FMI3_DIR.name / f"{self.name}.fmu"

    def bundled_files(self) -> list[Path]:
        """The Python sources the FMU bundles (:func:`tooling.fmu_writer.python_sources`)."""
        from tooling import fmu_writer

        return sorted(set(fmu_writer.python_sources(self.script_path,
                                                    [ROOT / p for p in self.packages]).values()))

    def source_hash(self) -> str:
        digest = hashlib.sha256()
        for f in self.bundled_files():
            digest.update(str(f.relative_to(ROOT)).encode())
            digest.update(f.read_bytes())
        digest.update(runtime_requirements().encode())
        return digest.hexdigest()


# The run-time packages: what an FMU needs at run time and nothing else.
# Every FMU bundles all of them, whole, so that whichever FMU a process loads
# first supplies a complete runtime to the others (they share one
# interpreter); nothing in them imports cosim, interop or tooling
# (tests/tooling/test_architecture.py).
RUNTIME: tuple[str, ...] = ("fmu_common", "plant", "controllers")

# Every FMU of the system.  Scripts have module names unique across the
# system: pythonfmu imports every FMU's script into one interpreter.
FMU_SOURCES: tuple[FmuSource, ...] = (
    FmuSource("HypersonicVehicle", "plant/hsv_plant_fmu.py", RUNTIME),
    FmuSource("CommandGenerator", "controllers/hsv_command_fmu.py", RUNTIME),
    FmuSource("OuterLoop", "controllers/hsv_outer_loop_fmu.py", RUNTIME),
    FmuSource("InnerLoop", "controllers/hsv_inner_loop_fmu.py", RUNTIME),
)


# What the FMUs import at run time beyond the standard library and what they
# bundle (measured: interop.check.import_problems): nothing.  Each
# FMU carries these lines of the project's requirements.txt as
# resources/requirements.txt, for `pythonfmu deploy` on a target machine.
RUNTIME_PACKAGES: tuple[str, ...] = ()


def runtime_requirements() -> str:
    """The ``requirements.txt`` lines of :data:`RUNTIME_PACKAGES` (one
    definition of each version range: the project's ``requirements.txt``)."""
    lines = (ROOT / "requirements.txt").read_text().splitlines()
    found = []
    for package in RUNTIME_PACKAGES:
        match = [l.strip() for l in lines
                 if re.match(rf"{re.escape(package)}\s*([<>=!~;\[]|$)", l.strip(), re.IGNORECASE)]
        if not match:
            raise ValueError(f"runtime package {package!r} is not in {ROOT / 'requirements.txt'}")
        found.append(match[0])
    if not found:
        return "# nothing to install: this FMU needs a CPython 3.9+ and its standard library only\n"
    return "\n".join(found) + "\n"


def available_sources() -> list[FmuSource]:
    """Every FMU of the system (each adapter script must exist)."""
    return list(FMU_SOURCES)


def _load_hashes() -> dict:
    try:
        return json.loads(HASH_FILE.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


class BuildError(RuntimeError):
    """The FMUs cannot be built from this source tree (the message names the file)."""


def check_source_tree() -> None:
    """Refuse a source tree with extension modules inside the run-time packages.

    The build imports each FMU class from the source tree to write its
    modelDescription, and an extension module beside a ``.py`` (``mypyc``
    run in place) is imported instead of it: the FMUs would declare what
    stale compiled code declares, not the edited sources.
    """
    from tooling import compiled

    stale = compiled.stale_extensions(ROOT)
    if stale:
        raise BuildError(f"{stale[0].relative_to(ROOT)} lies in the source tree: an extension "
                         "module shadows the .py beside it (a compile in place?); delete it "
                         "(the build compiles into fmus/.compiled/, docs/compiled-runtime.md)")


def build_fmu(source: FmuSource, compiled_tree: Path | None = None) -> Path:
    """Write one FMU into ``fmus/`` (:func:`tooling.fmu_writer.write_fmu`, with
    the project's binary, :func:`tooling.native.compile_binary`, compiled once
    per build) and return its path.

    Parameters
    ----------
    compiled_tree : Path, optional
        A compiled runtime tree of these sources (:func:`tooling.compiled.compiled_tree`):
        its extension modules go into ``resources/`` beside the sources.
        None: the pure-Python FMU.
    """
    from fmu_common import bundle
    from tooling import fmu_writer, native

    check_source_tree()
    resources = {"resources/requirements.txt": runtime_requirements().encode(),
                 f"resources/{bundle.MANIFEST}": bundle.manifest(ROOT, source.packages).encode()}
    if compiled_tree is not None:
        resources.update(_extensions(Path(compiled_tree), source.packages))
    return fmu_writer.write_fmu(source.script_path, source.fmu_path, native.compile_binary(),
                                [ROOT / p for p in source.packages], class_name=source.name,
                                resources=resources)


def _extensions(tree: Path, packages) -> dict[str, bytes]:
    """A compiled tree's extension modules as ``resources/`` entries beside the sources.

    The tree must hold exactly the bundled sources (its fingerprint covers
    them; checked again here, package by package), so each extension is the
    compiled form of the ``.py`` next to it in the FMU.
    """
    from fmu_common import bundle
    from tooling import compiled

    for package in packages:
        if bundle.package_hash(tree / package) != bundle.package_hash(ROOT / package):
            raise BuildError(f"compiled runtime {tree} holds other sources of package "
                             f"'{package}' than {ROOT / package}")
    entries = {f"resources/{relative.as_posix()}": (tree / relative).read_bytes()
               for relative in compiled.extension_files(tree)
               if len(relative.parts) == 1 or relative.parts[0] in packages}
    entries[f"resources/{COMPILED_RECORD}"] = (tree / "BUILD.json").read_bytes()
    return entries


def build_hash(source: FmuSource, runtime: str = "python") -> str:
    """What an FMU is rebuilt for: its bundled sources and requirements, the
    binary's C sources, flags and interpreter (:func:`tooling.native.fingerprint`),
    the writer's code and pythonfmu's bundled files
    (:func:`tooling.fmu_writer.fingerprint`); the runtime and, compiled,
    :func:`tooling.compiled.fingerprint` (mypy's version, the compiler, every
    flag, the compiled modules)."""
    from tooling import compiled, fmu_writer, native

    if runtime not in compiled.RUNTIME_CHOICES:
        raise ValueError(f"runtime {runtime!r}: expected one of "
                         f"{', '.join(compiled.RUNTIME_CHOICES)}")
    extra = native.fingerprint() + fmu_writer.fingerprint()
    if runtime == "compiled":
        extra += "compiled" + compiled.fingerprint()
    return hashlib.sha256((source.source_hash() + "native" + extra).encode()).hexdigest()


def _shown(path: Path) -> Path:
    try:
        return path.relative_to(ROOT)
    except ValueError:      # a build into another folder
        return path


def _warn(message: str) -> None:
    print(message, file=sys.stderr)


def _unavailable(warn, exc) -> None:
    warn(f"warning: compiled runtime unavailable, building the pure-Python FMUs (same "
         f"results, slower): {exc}")


def resolve_runtime(runtime: str, log=print, warn=_warn) -> tuple[str, Path | None]:
    """The runtime a build gets and its compiled tree: ``("compiled", tree)``,
    or ``("python", None)`` when asked for, or (with one ``warn`` line saying
    why) when the runtime cannot be compiled here."""
    from tooling import compiled

    if runtime not in compiled.RUNTIME_CHOICES:
        raise ValueError(f"runtime {runtime!r}: expected one of "
                         f"{', '.join(compiled.RUNTIME_CHOICES)}")
    if runtime == "python":
        return "python", None
    try:
        return "compiled", compiled.compiled_tree(log=log)
    except compiled.CompileUnavailable as exc:
        _unavailable(warn, exc)
        return "python", None


def build_all(force: bool = False, log=print, runtime: str = "compiled",
              warn=_warn) -> list[Path]:
    """Build every FMU whose sources changed (or all, with ``force``).

    ``runtime`` ``"compiled"`` (the
    math modules compiled with mypyc, :mod:`tooling.compiled`) or
    ``"python"``, part of the build hash, so switching rebuilds.
    The compiled tree is made (or taken from its cache) only when an FMU is
    built: up-to-date FMUs need neither mypyc nor a compiler.  A compiled
    runtime that cannot be built here (no mypy, a compile error) gives the
    pure-Python FMUs and one line to
    ``warn`` (default: stderr, also when ``log`` is silenced): they compute
    the same results, so every command that builds on the way (``run``,
    ``check``) still works; ``tests/runtime/test_compiled_runtime.py`` fails instead.
    The project's binary is C: without a compiler, an FMU that needs
    building is refused before anything is built or announced.  The
    master's C loop (:mod:`cosim.native`) is compiled here too when a
    compiler is present, so a run or a campaign's workers find it built;
    without one the master runs its Python loop and says so.

    Raises
    ------
    BuildError
        No C compiler and an FMU to build
        (:func:`require_c_compiler`), or an extension module inside the
        source tree's packages (:func:`check_source_tree`).
    tooling.native.NativeBuildError
        The project's binary cannot be compiled here (one line naming what
        is missing: Python headers, shared libpython, a compile error).
    """
    modules_before, path_before = set(sys.modules), list(sys.path)
    try:
        paths = _build_stale(force, log, runtime, warn)
    finally:
        _forget_build_imports(modules_before, path_before)
    write_system_ssp(log=log)
    _compile_master_loop(log)
    return paths


def _compile_master_loop(log) -> None:
    """Compile the master's C loop if a compiler and headers are here (else one line)."""
    from cosim import native as master_native

    target = master_native.ticks_target()
    if target.exists():
        return
    try:
        master_native.compile_ticks()
    except master_native.NativeBuildError as exc:
        log(f"master's C loop: not built ({exc}); runs use its Python loop (the same results)")
        return
    log(f"master's C loop: built {target}")


def _build_stale(force: bool, log, runtime: str, warn) -> list[Path]:
    """:func:`build_all` but the import bookkeeping and the SSP."""
    from tooling import compiled

    check_source_tree()
    if runtime not in compiled.RUNTIME_CHOICES:
        raise ValueError(f"runtime {runtime!r}: expected one of "
                         f"{', '.join(compiled.RUNTIME_CHOICES)}")
    no_mypy = None
    if runtime == "compiled":
        try:
            compiled.fingerprint()             # mypy installed? (the hash needs its version)
        except compiled.CompileUnavailable as exc:
            no_mypy, runtime = exc, "python"
    hashes = _load_hashes()
    digests = {s.name: build_hash(s, runtime) for s in available_sources()}
    stale = {s.name for s in available_sources()
             if force or not s.fmu_path.exists() or hashes.get(s.name) != digests[s.name]}
    if stale:
        require_c_compiler()                   # before any line promising FMUs
    if no_mypy is not None:
        _unavailable(warn, no_mypy)
    tree = None
    paths = []
    requested = runtime
    for source in available_sources():
        digest = digests[source.name]
        if source.name not in stale:
            log(f"{source.name}: up to date ({_shown(source.fmu_path)}, {requested} runtime)")
        else:
            if runtime == "compiled" and tree is None:
                runtime, tree = resolve_runtime(runtime, log=log, warn=warn)
            if runtime != requested:           # the compiled runtime fell back: every FMU built
                digest = build_hash(source, runtime)   # from here on is a pure-Python one
            build_fmu(source, tree)
            hashes[source.name] = digest
            HASH_FILE.write_text(json.dumps(hashes, indent=1, sort_keys=True))
            log(f"{source.name}: built {_shown(source.fmu_path)} ({runtime} runtime)")
        paths.append(source.fmu_path)
        _build_fmi3(source, hashes, digest, log, warn)
    return paths


def _build_fmi3(source: FmuSource, hashes: dict, digest: str, log, warn=_warn) -> None:
    """Write ``fmus/fmi3/<name>.fmu`` from the FMI 2.0 FMU just built or up to
    date, unless it is already made from that build (same hash, newer file).
    Where the FMI 3.0 binary cannot be compiled (an up-to-date FMI 2.0 FMU on
    a machine without a compiler): one ``warn`` line, and the FMI 2.0 FMU stands."""
    from tooling import native

    key = f"fmi3/{source.name}"
    target = source.fmi3_path
    # digest: the FMI 2.0 FMU's build hash, which covers the FMI 3.0 binary and
    # derivation (tooling.native.fingerprint, tooling.fmu_writer.fingerprint)
    if (hashes.get(key) == digest and target.exists()
            and target.stat().st_mtime_ns >= source.fmu_path.stat().st_mtime_ns):
        return
    try:
        binary3 = native.compile_binary(fmi_version=3)
    except native.NativeBuildError as exc:
        warn(f"warning: {source.name}: no FMI 3.0 version written: {exc}")
        return
    native.derive_fmi3(source.fmu_path, binary3, target)
    hashes[key] = digest
    HASH_FILE.write_text(json.dumps(hashes, indent=1, sort_keys=True))
    log(f"{source.name}: FMI 3.0 version {_shown(target)}")


# What a machine without a C compiler gets (README.md, "Build"); the one line
# of every verb that would have to build an FMU there.
NO_COMPILER = ("the FMUs' FMI binary is C and is compiled by the build, so no FMU can be built "
               "here; FMUs in fmus/ that are up to date need no compiler (run uses them), and "
               "list, plot and figures use no FMU")


def require_c_compiler() -> None:
    """Refuse to build the project's binary without a C compiler, in one line.

    Raises
    ------
    BuildError
        ``$CC`` (else ``cc``) is not on the PATH.
    """
    from tooling import native

    try:
        native.compiler()
    except native.NativeBuildError:
        name = (os.environ.get("CC") or "cc").split()[0]
        raise BuildError(f"no C compiler: '{name}' is not on the PATH (install gcc, or set CC); "
                         f"{NO_COMPILER}") from None


def _forget_build_imports(modules_before: set, path_before: list) -> None:
    """Undo what building imported: the run-time packages that the FMU
    classes (:func:`tooling.fmu_writer.load_class`, which leaves no adapter
    script behind) imported from the source tree, and ``sys.path``.

    Left loaded, they would stay in charge of this process: an FMU loaded next
    (``python build.py run`` right after a rebuild) would run the source tree's
    interpreted modules instead of its own compiled ones (``fmu_common/bundle.py``:
    a package already loaded with the same hash is kept).  What was loaded
    before the build stays.
    """
    for name in set(sys.modules) - modules_before:
        if name.split(".")[0] in RUNTIME:
            del sys.modules[name]
    sys.path[:] = path_before


def write_system_ssp(log=print) -> Path | None:
    """Write ``fmus/<system>.ssp`` (:mod:`interop.ssp`) once every FMU of the
    system is built; rewritten when an FMU or the system description is newer."""
    from study import system
    from interop import ssp

    target = ssp.ssp_path(FMU_DIR)
    fmus = [FMU_DIR / f"{c.model}.fmu" for c in system.COMPONENTS]
    missing = [p.stem for p in fmus if not p.exists()]
    if missing:
        log(f"SSP: not written until every FMU of the system is built (missing {', '.join(missing)})")
        return None
    from study.scenario import scenario_path
    inputs = [*fmus, Path(system.__file__), Path(ssp.__file__),
              scenario_path(ssp.SYSTEM_SCENARIO)]
    if target.exists() and target.stat().st_mtime >= max(p.stat().st_mtime for p in inputs):
        log(f"SSP: up to date ({_shown(target)})")
        return target
    ssp.write_scenario_ssp(target, FMU_DIR)   # the paper scenario's values
    log(f"SSP: wrote {_shown(target)}")
    return target

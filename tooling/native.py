"""Compile the project's FMI binary, and what an FMU carries beside it.

The binary (``fmu_common/native/*.c``: :data:`SOURCES`; ``docs/fmi-notes.md``) is
compiled with the machine's C compiler against the running interpreter's
headers (``sysconfig``) and fmpy's shipped FMI 2.0 headers
(``fmpy/c-code``), warning-free with ``-Wall -Wextra -Werror``.  It links no
libpython: it finds any CPython 3.9+ at run time (the host's, or one it
loads: ``docs/fmi-notes.md``).

It loads on glibc 2.17 and newer: the only symbols a current glibc versions
later than that are ``dlopen``, ``dlsym``, ``dladdr``, ``dlclose`` and
``dlerror`` (moved into libc at 2.34), so the binary is linked against a stub
``libdl.so.2`` (:func:`dl_stub`) that defines them at their first version,
GLIBC_2.2.5, as every binary linked before 2.34 does (glibc keeps those
versions).  :func:`glibc_floor` reads the result back from the binary.

The FMU writer (:mod:`tooling.fmu_writer`) puts it into each FMU as
``binaries/linux64/<modelIdentifier>.so``, with ``resources/fmi2_python.txt``
(:func:`record_text`: the adapter module and class, the GUID, the refusal
class; no path of the build machine), the bootstrap, and pythonfmu's
pure-Python part (``resources/pythonfmu/``, its authoring API:
:func:`pythonfmu_files`): what runs in the FMU needs nothing but a CPython
and the standard library.  :func:`derive_fmi3` writes the FMI 3.0 FMU from
the FMI 2.0 one.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

ROOT = Path(__file__).resolve().parent.parent
NATIVE = ROOT / "fmu_common" / "native"
# The FMI 2.0 binary's files, one job each (fmu_common/native/fmi2_python.h
# says which), compiled together into one library.
SOURCES = tuple(NATIVE / name for name in (
    "python_host.c", "instance.c", "fmi2_functions.c", "fast_path.c", "fmu_state.c", "model_exchange.c",
    "unsupported.c"))
# The FMI 3.0 binary: these, the FMI 3.0 face of the FMI 2.0 implementation,
# compiled with SOURCES and exporting only the fmi3 functions.
SOURCES3 = tuple(NATIVE / name for name in ("fmi3_python.c", "fmi3_model_exchange.c", "fmi3_unsupported.c"))
HEADERS = (NATIVE / "fmi2_python.h", NATIVE / "fmi3_python.h")
PLATFORM3 = "x86_64-linux"
BOOTSTRAP = ROOT / "fmu_common" / "native" / "bootstrap.py"
BUILD_DIR = ROOT / "fmus" / ".native"
RECORD = "fmi2_python.txt"
CFLAGS = ("-std=c99", "-D_GNU_SOURCE", "-DNDEBUG", "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
          "-Wall", "-Wextra", "-Werror")
LIBS = ("-Wl,--no-as-needed", "-l:libdl.so.2", "-lpthread")
# The functions glibc 2.34 moved from libdl into libc (new versions there).
DL_FUNCTIONS = ("dlopen", "dlsym", "dladdr", "dlclose", "dlerror")
DL_STUB_VERSION = "GLIBC_2.2.5"
# Oldest glibc the binary needs at most (checked on every build).
GLIBC_FLOOR = (2, 17)
# fmi2Error means a refusal of the project's own (fmu_common.base.FmuError).
ERROR_CLASS = "fmu_common.base:FmuError"


# The one compiler and header look-up of the project (the master's C loop builds with it too).
from cosim.native import (NativeBuildError, compile_to, compiler, fmi2_include,  # noqa: E402,F401
                          python_include)


def fingerprint() -> str:
    """What the compiled binary depends on: source, flags, interpreter (for the build hash)."""
    digest = hashlib.sha256()
    for path in (*SOURCES, *SOURCES3, *HEADERS):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    digest.update(BOOTSTRAP.read_bytes())
    digest.update(" ".join(CFLAGS + LIBS + DL_FUNCTIONS).encode())
    digest.update(sys.version.encode())
    digest.update(str(Path(sysconfig.get_paths()["include"])).encode())
    return digest.hexdigest()


def dl_stub(dest_dir: Path) -> Path:
    """A link-time stand-in for ``libdl.so.2`` defining :data:`DL_FUNCTIONS` at
    :data:`DL_STUB_VERSION` (never loaded: at run time the system's libdl or
    libc answers)."""
    folder = Path(dest_dir) / "dl-stub"
    target = folder / "libdl.so.2"
    if target.exists():
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    source, script = folder / "stub.c", folder / "stub.map"
    source.write_text("".join(f"void {name}(void) {{}}\n" for name in DL_FUNCTIONS))
    script.write_text(f"{DL_STUB_VERSION} {{ global: {'; '.join(DL_FUNCTIONS)}; local: *; }};\n")
    compile_to(target, [compiler(), "-shared", "-fPIC", "-nostdlib", "-Wl,-soname,libdl.so.2",
                        f"-Wl,--version-script={script}", str(source)],
               "building the libdl link stub")
    return folder


def glibc_floor(binary: Path) -> tuple[int, int]:
    """The newest ``GLIBC_x.y`` symbol version ``binary`` needs (``objdump -T``)."""
    import re

    done = subprocess.run(["objdump", "-T", str(binary)], capture_output=True, text=True)
    if done.returncode != 0:
        raise NativeBuildError(f"objdump -T {binary} failed: {done.stderr.strip()[:200]}")
    versions = {tuple(int(x) for x in m.groups())
                for m in re.finditer(r"GLIBC_(\d+)\.(\d+)(?:\.\d+)?", done.stdout)}
    return max(versions) if versions else (0, 0)


def compile_binary(dest_dir: Path = BUILD_DIR, fmi_version: int = 2) -> Path:
    """Compile the binary (cached by :func:`fingerprint`) and return its path.

    ``fmi_version`` 3: the FMI 3.0 co-simulation binary, :data:`SOURCES3`
    compiled with :data:`SOURCES` and linked with a version script that
    exports the fmi3 functions only (the same build hash: a serialized FMU state of one is
    accepted by the other).

    Raises
    ------
    NativeBuildError
        No compiler, no Python headers, no FMI headers, a compiler error
        (its first line), or a binary that needs a glibc newer than
        :data:`GLIBC_FLOOR`.
    """
    cc, include, fmi = compiler(), python_include(), fmi2_include()
    dest_dir = Path(dest_dir)
    build = fingerprint()[:16]
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version {fmi_version!r}: expected 2 or 3")
    target = dest_dir / f"fmi{fmi_version}_python-{build}.so"
    if target.exists():
        return target
    dest_dir.mkdir(parents=True, exist_ok=True)
    stub = dl_stub(dest_dir)
    sources, link = [str(path) for path in SOURCES], []
    if fmi_version == 3:
        if not (fmi / "fmi3Functions.h").is_file():
            raise NativeBuildError(f"no FMI 3.0 headers: {fmi / 'fmi3Functions.h'} is missing "
                                   "(fmpy 0.3.x ships them; upgrade fmpy)")
        script = dest_dir / "fmi3-exports.map"
        script.write_text("{ global: fmi3*; local: *; };\n")
        sources += [str(path) for path in SOURCES3]
        link.append(f"-Wl,--version-script={script}")
    # the build hash goes into every serialized FMU state (refused by another build)
    def floor_check(binary: Path) -> None:
        floor = glibc_floor(binary)
        if floor > GLIBC_FLOOR:
            raise NativeBuildError(f"the binary needs glibc {floor[0]}.{floor[1]}, newer than the "
                                   f"{GLIBC_FLOOR[0]}.{GLIBC_FLOOR[1]} it must load on (objdump -T)")

    command = [cc, *CFLAGS, f'-DFMI2_PYTHON_BUILD="{build}"', f"-I{fmi}", f"-I{include}", *sources]
    what = (f"compiling {NATIVE.relative_to(ROOT).as_posix()}/"
            f"{{{','.join(Path(f).name for f in sources)}}}")
    return compile_to(target, command, what, after=[*link, f"-L{stub}", *LIBS],
                      check=floor_check if shutil.which("objdump") else None)


def record_text(module: str, class_name: str, guid: str, error_class: str | None = ERROR_CLASS,
                python: str | None = None) -> str:
    """The text of ``resources/fmi2_python.txt`` (``key=value`` lines).

    ``error_class`` (``module:name``) is the exception that means fmi2Error;
    None for a slave without one (every exception is then fmi2Fatal).
    ``python``: the libpython a self-contained FMU carries, relative to
    ``resources/``.  No path of the build machine is recorded.
    """
    lines = [f"module={module}",
             f"class={class_name}",
             f"guid={guid}",
             *([f"error_class={error_class}"] if error_class else []),
             *([f"python={python}"] if python else [])]
    return "\n".join(lines) + "\n"


def pythonfmu_files() -> dict[str, bytes]:
    """pythonfmu's pure-Python part, as ``resources/`` entries: the authoring
    API the adapters import (its tests, prebuilt binaries and C++ sources stay
    out)."""
    import pythonfmu

    folder = Path(pythonfmu.__file__).parent
    return {f"resources/pythonfmu/{path.relative_to(folder).as_posix()}": path.read_bytes()
            for path in sorted(folder.rglob("*.py"))
            if path.relative_to(folder).parts[0] not in ("tests", "resources")}


def write_archive(path: Path, entries: dict[str, bytes]) -> None:
    """Write a zip archive atomically (temporary name, then rename), readable
    by every user as any build output (0666 less the umask: 0644)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, data in entries.items():
                zf.writestr(name, data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def record_guid(text: str) -> str:
    """The ``guid=`` of a record's text (:func:`record_text`)."""
    for line in text.splitlines():
        key, _, value = line.partition("=")
        if key == "guid":
            return value
    raise ValueError("the record names no guid")


def derive_fmi3(fmu: Path, binary3: Path, target: Path) -> Path:
    """Write the FMI 3.0 co-simulation FMU ``target`` from the built FMI 2.0 ``fmu``.

    The same resources (runtime, record, bootstrap, compiled extensions),
    the FMI 3.0 description of the same variables
    (:func:`tooling.model_description.fmi3_description`) and the FMI 3.0
    binary ``binary3`` as ``binaries/x86_64-linux/<modelIdentifier>.so``.
    """
    from tooling.model_description import fmi3_description

    fmu, target = Path(fmu), Path(target)
    with zipfile.ZipFile(fmu) as zf:
        entries = {info.filename: zf.read(info) for info in zf.infolist()}
    if f"resources/{RECORD}" not in entries:
        raise NativeBuildError(f"{fmu.name}: an FMI 3.0 version needs the project's binary "
                               "(this FMU has none: not built by tooling.build)")
    identifier = ET.fromstring(entries["modelDescription.xml"]).find("CoSimulation").get("modelIdentifier")
    entries["modelDescription.xml"] = fmi3_description(entries["modelDescription.xml"])
    for name in [n for n in entries if n.startswith("binaries/")]:
        del entries[name]
    entries[f"binaries/{PLATFORM3}/{identifier}.so"] = Path(binary3).read_bytes()
    target.parent.mkdir(parents=True, exist_ok=True)
    write_archive(target, entries)
    return target

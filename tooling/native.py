"""Compile the project's FMI 2.0 binary and put it into the FMUs.

The binary (``fmu_common/native/fmi2_python.c``, ``docs/fmi-notes.md``) is
compiled with the machine's C compiler against the running interpreter's
headers (``sysconfig``) and fmpy's shipped FMI 2.0 headers
(``fmpy/c-code``), warning-free with ``-Wall -Wextra -Werror``.  It links no
libpython: it finds Python in the process or loads the one recorded here.

Each FMU gets ``binaries/linux64/<modelIdentifier>.so`` (replacing
pythonfmu's) and ``resources/fmi2_python.txt``, the record of what the binary
needs on a machine with no environment at all: the libpython to load, the
standard library's home (``sys.base_prefix``), the site-packages holding
numpy and pythonfmu, the Python version, the adapter module and class.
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
SOURCE = ROOT / "fmu_common" / "native" / "fmi2_python.c"
BOOTSTRAP = ROOT / "fmu_common" / "native" / "bootstrap.py"
BUILD_DIR = ROOT / "fmus" / ".native"
RECORD = "fmi2_python.txt"
BINARY_CHOICES = ("native", "pythonfmu")
CFLAGS = ("-std=c99", "-D_GNU_SOURCE", "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
          "-Wall", "-Wextra", "-Werror")
LIBS = ("-ldl", "-lpthread")
# fmi2Error means a refusal of the project's own (fmu_common.base.FmuError).
ERROR_CLASS = "fmu_common.base:FmuError"


class NativeBuildError(RuntimeError):
    """The binary cannot be built here; the message names what is missing (one line)."""


def compiler() -> str:
    """The C compiler: ``$CC`` or ``cc`` on the PATH."""
    name = os.environ.get("CC", "cc").split()[0]
    found = shutil.which(name)
    if not found:
        raise NativeBuildError(
            f"no C compiler: '{name}' is not on the PATH (install gcc, or set CC); "
            "or build with pythonfmu's binary: python build.py build --binary pythonfmu")
    return found


def python_include() -> Path:
    """The folder holding this interpreter's ``Python.h``."""
    include = Path(sysconfig.get_paths()["include"])
    if not (include / "Python.h").is_file():
        raise NativeBuildError(
            f"no Python headers: {include / 'Python.h'} is missing (install the python3-dev "
            "package of this interpreter); or build with: python build.py build --binary pythonfmu")
    return include


def fmi2_include() -> Path:
    """fmpy's copy of the standard FMI 2.0 headers (``fmi2Functions.h`` ...)."""
    import fmpy

    folder = Path(fmpy.__file__).parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise NativeBuildError(f"no FMI 2.0 headers: {folder / 'fmi2Functions.h'} is missing "
                               "(reinstall fmpy)")
    return folder


def fingerprint() -> str:
    """What the compiled binary depends on: source, flags, interpreter (for the build hash)."""
    digest = hashlib.sha256()
    digest.update(SOURCE.read_bytes())
    digest.update(BOOTSTRAP.read_bytes())
    digest.update(" ".join(CFLAGS + LIBS).encode())
    digest.update(sys.version.encode())
    digest.update(str(Path(sysconfig.get_paths()["include"])).encode())
    return digest.hexdigest()


def compile_binary(dest_dir: Path = BUILD_DIR) -> Path:
    """Compile the binary (cached by :func:`fingerprint`) and return its path.

    Raises
    ------
    NativeBuildError
        No compiler, no Python headers, no FMI headers, or a compiler error
        (its first line).
    """
    cc, include, fmi = compiler(), python_include(), fmi2_include()
    dest_dir = Path(dest_dir)
    build = fingerprint()[:16]
    target = dest_dir / f"fmi2_python-{build}.so"
    if target.exists():
        return target
    dest_dir.mkdir(parents=True, exist_ok=True)
    tmp = dest_dir / f".{target.name}.{os.getpid()}"
    # the build hash goes into every serialized FMU state (refused by another build)
    command = [cc, *CFLAGS, f'-DFMI2_PYTHON_BUILD="{build}"', f"-I{fmi}", f"-I{include}", str(SOURCE),
               "-o", str(tmp), *LIBS]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        tmp.unlink(missing_ok=True)
        first = (done.stderr.strip().splitlines() or ["(no output)"])[0]
        raise NativeBuildError(f"compiling {SOURCE.relative_to(ROOT)} failed: {first}")
    os.replace(tmp, target)
    return target


def libpython() -> Path:
    """The shared libpython of this interpreter (what a non-Python host loads)."""
    libdir, soname = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME")
    candidates = [Path(libdir) / soname] if libdir and soname else []
    for path in candidates:
        if path.is_file() and path.suffix != ".a" and ".so" in path.name:
            return path.resolve()
    raise NativeBuildError(
        f"no shared libpython for this interpreter ({', '.join(map(str, candidates)) or 'INSTSONAME unset'}): "
        "non-Python hosts need one; use a Python built with --enable-shared "
        "(pyenv: PYTHON_CONFIGURE_OPTS=--enable-shared)")


def site_folders() -> list[Path]:
    """The site-packages folders holding the FMUs' run-time imports (numpy, pythonfmu)."""
    import importlib.metadata

    folders = []
    for dist in ("numpy", "pythonfmu"):
        try:
            folder = Path(importlib.metadata.distribution(dist).locate_file("")).resolve()
        except importlib.metadata.PackageNotFoundError as exc:
            raise NativeBuildError(f"{dist} is not installed: pip install -r requirements.txt") from exc
        if folder not in folders:
            folders.append(folder)
    return folders


def record_text(module: str, class_name: str, guid: str, error_class: str | None = ERROR_CLASS) -> str:
    """The text of ``resources/fmi2_python.txt`` (``key=value`` lines).

    ``error_class`` (``module:name``) is the exception that means fmi2Error;
    None for a slave without one (every exception is then fmi2Fatal).
    """
    lines = [f"libpython={libpython()}",
             f"home={sys.base_prefix}",
             f"python_version={sys.version_info.major}.{sys.version_info.minor}",
             *(f"site={folder}" for folder in site_folders()),
             f"module={module}",
             f"class={class_name}",
             f"guid={guid}",
             *([f"error_class={error_class}"] if error_class else [])]
    return "\n".join(lines) + "\n"


def install(fmu: Path, binary: Path) -> None:
    """Replace pythonfmu's Linux binary in ``fmu`` by ``binary``; add the record
    and the bootstrap (``resources/fmi2_python_bootstrap.py``).

    Works for any pythonfmu FMU; in one that bundles ``fmu_common``,
    :class:`fmu_common.base.FmuError` means fmi2Error.

    The modelDescription's CoSimulation element then states what the binary
    does not support (directional derivatives, asynchronous steps, input
    interpolation, output derivatives).
    """
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as zf:
        entries = {info.filename: zf.read(info) for info in zf.infolist()}
    root = ET.fromstring(entries["modelDescription.xml"])
    cosim = root.find("CoSimulation")
    identifier = cosim.get("modelIdentifier")
    for flag, value in (("canRunAsynchronuously", "false"), ("providesDirectionalDerivative", "false"),
                        ("canInterpolateInputs", "false"), ("maxOutputDerivativeOrder", "0")):
        cosim.set(flag, value)
    module = entries["resources/slavemodule.txt"].decode().strip()
    text = entries["modelDescription.xml"].decode("utf-8")
    start = text.index("<CoSimulation")
    end = text.index(">", start)
    attributes = " ".join(f'{k}="{v}"' for k, v in cosim.attrib.items())
    closing = "/>" if text[end - 1] == "/" else ">"
    entries["modelDescription.xml"] = (text[:start] + f"<CoSimulation {attributes}" + closing
                                       + text[end + 1:]).encode("utf-8")
    entries[f"binaries/linux64/{identifier}.so"] = Path(binary).read_bytes()
    error_class = ERROR_CLASS if "resources/fmu_common/base.py" in entries else None
    entries[f"resources/{RECORD}"] = record_text(module, root.get("modelName"), root.get("guid"),
                                                 error_class).encode()
    entries["resources/fmi2_python_bootstrap.py"] = BOOTSTRAP.read_bytes()
    fd, tmp = tempfile.mkstemp(suffix=".fmu", dir=fmu.parent)
    os.close(fd)
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
    os.replace(tmp, fmu)


def binary_kind(fmu: Path) -> str:
    """``native`` when ``fmu`` carries this project's binary, else ``pythonfmu``."""
    with zipfile.ZipFile(fmu) as zf:
        return "native" if f"resources/{RECORD}" in zf.namelist() else "pythonfmu"

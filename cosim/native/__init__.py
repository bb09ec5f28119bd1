"""The master's hot loop in C (``cosim/native/ticks.c``): its build and its loading.

The extension is a build output, never committed: compiled on first use
with the machine's C compiler against the running interpreter's headers
(``sysconfig``) and fmpy's FMI 2.0 and 3.0 headers, warning-free with ``-Wall
-Wextra -Werror``, into ``fmus/.native/`` under a name that carries the
hash of its source, flags and interpreter (a new source or interpreter
builds a new file; an existing one is reused).  ``python build.py build``
compiles it too.

:func:`stepper_module` returns the loaded module, or None and the reason
(one line: no compiler, no headers, a compiler error, or ``COSIM_LOOP=python``
in the environment); the master then runs its Python loop, which gives the
same results bit for bit, and says so once in the run's notes.

The compiler and header look-ups here are the project's only ones (the FMI
binary's build, :mod:`tooling.native`, uses them too).
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path
from typing import Callable, Optional, Sequence

ROOT = Path(__file__).resolve().parent.parent.parent
SOURCE = Path(__file__).resolve().parent / "ticks.c"
BUILD_DIR = ROOT / "fmus" / ".native"
# -ffp-contract=off: no fused multiply-add in the tick times (the Python
# loop's start + k * base is two roundings)
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-ffp-contract=off",
          "-Wall", "-Wextra", "-Werror")
# COSIM_LOOP=python: the master's Python loop even when the extension builds
LOOP_VARIABLE = "COSIM_LOOP"


class NativeBuildError(RuntimeError):
    """A C build cannot be done here; the message names what is missing (one line)."""


def compiler() -> str:
    """The C compiler: ``$CC`` or ``cc`` on the PATH."""
    name = os.environ.get("CC", "cc").split()[0]
    found = shutil.which(name)
    if not found:
        raise NativeBuildError(
            f"no C compiler: '{name}' is not on the PATH (install gcc, or set CC)")
    return found


def python_include() -> Path:
    """The folder holding this interpreter's ``Python.h``."""
    include = Path(sysconfig.get_paths()["include"])
    if not (include / "Python.h").is_file():
        raise NativeBuildError(
            f"no Python headers: {include / 'Python.h'} is missing (install the python3-dev "
            "package of this interpreter)")
    return include


def fmi2_include() -> Path:
    """fmpy's copy of the standard FMI 2.0 headers (``fmi2Functions.h`` ...), and
    of the FMI 3.0 ones beside them (:func:`fmi3_include`)."""
    import fmpy

    folder = Path(fmpy.__file__).parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise NativeBuildError(f"no FMI 2.0 headers: {folder / 'fmi2Functions.h'} is missing "
                               "(reinstall fmpy)")
    return folder


def fmi3_include() -> Path:
    """The folder of fmpy's FMI 3.0 headers (``fmi3FunctionTypes.h`` ...): :func:`fmi2_include`'s."""
    folder = fmi2_include()
    if not (folder / "fmi3FunctionTypes.h").is_file():
        raise NativeBuildError(f"no FMI 3.0 headers: {folder / 'fmi3FunctionTypes.h'} is missing "
                               "(reinstall fmpy)")
    return folder


def ticks_target(dest_dir: Path = BUILD_DIR) -> Path:
    """Where the extension of this source, these flags and this interpreter goes."""
    digest = hashlib.sha256(SOURCE.read_bytes())
    digest.update(" ".join(CFLAGS).encode())
    digest.update(sys.version.encode())
    digest.update(sysconfig.get_paths()["include"].encode())
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    return Path(dest_dir) / f"_ticks-{digest.hexdigest()[:16]}{suffix}"


def compile_ticks(dest_dir: Path = BUILD_DIR) -> Path:
    """Compile ``ticks.c`` (once per :func:`ticks_target`) and return the extension's path.

    Raises
    ------
    NativeBuildError
        No compiler, no Python or FMI headers, or a compiler error (its first line).
    """
    target = ticks_target(dest_dir)
    if target.exists():
        return target
    cc, include, fmi = compiler(), python_include(), fmi3_include()
    target.parent.mkdir(parents=True, exist_ok=True)
    return compile_to(target, [cc, *CFLAGS, f"-I{fmi}", f"-I{include}", str(SOURCE)],
                      "compiling cosim/native/ticks.c")


def first_error(output: str) -> str:
    """A compiler's first error line (gcc's ``file:line:col: error: ...``, mypyc's
    ``file:line: error: ...``) and how many more; else its last line."""
    lines = [line.strip() for line in output.splitlines() if line.strip()]
    errors = [line for line in lines if "error:" in line.lower()]
    if errors:
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        return errors[0] + more
    return lines[-1] if lines else "(no output)"


def compile_to(target: Path, command: Sequence[str], what: str, after: Sequence[str] = (),
               check: Optional[Callable[[Path], None]] = None) -> Path:
    """Run ``command -o TMP after`` and move TMP to ``target`` (atomic: a
    concurrent build never sees half a file); ``check(TMP)`` may refuse it.

    Raises
    ------
    NativeBuildError
        ``"{what} failed: "`` and the compiler's first error (:func:`first_error`),
        or what ``check`` raised.
    """
    tmp = target.parent / f".{target.name}.{os.getpid()}"
    done = subprocess.run([*command, "-o", str(tmp), *after], capture_output=True, text=True)
    if done.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise NativeBuildError(f"{what} failed: {first_error(done.stdout + done.stderr)}")
    if check is not None:
        try:
            check(tmp)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    os.replace(tmp, target)
    return target


_LOADED: dict[str, object] = {}


def stepper_module() -> tuple[Optional[object], Optional[str]]:
    """``(module, None)``: the compiled ``_ticks`` (built if needed); ``(None, reason)``
    when the Python loop must run instead (the reason in one line)."""
    if os.environ.get(LOOP_VARIABLE, "").strip().lower() == "python":
        return None, f"{LOOP_VARIABLE}=python"
    if "module" not in _LOADED:
        try:
            path = compile_ticks()
            spec = importlib.util.spec_from_file_location("cosim.native._ticks", path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            _LOADED["module"], _LOADED["reason"] = module, None
        except (NativeBuildError, OSError, ImportError) as exc:
            _LOADED["module"], _LOADED["reason"] = None, str(exc).splitlines()[0]
    return _LOADED["module"], _LOADED["reason"]

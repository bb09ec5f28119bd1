"""Running FMUs as a receiver would: the C test host, other Pythons, hidden Pythons.

Shared by the portability tests (tests/runtime/test_portable.py): a mount namespace
(``unshare -m``, root) in which folders and files of this machine's Pythons
are covered by empty ones, so an FMU sees a machine without them.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

from helpers import ROOT

HOST_SOURCE = ROOT / "tests" / "c_host" / "host.c"
PYENV_VERSIONS = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
# Each FMU's communication step and the outputs a C host run of it prints.
HOST_RUNS = {"HypersonicVehicle": (0.01, ("V", "h", "alpha")),
             "CommandGenerator": (0.02, ("h_d", "V_d")),
             "OuterLoop": (0.02, ("beta_c", "gamma_d")),
             "InnerLoop": (0.01, ("delta_e",))}
# What the build's interpreter lives in (hidden to play "another machine").
BUILD_PYTHON = Path(sys.base_prefix).resolve()


def compile_c_host(dest: Path) -> Path:
    from tooling import native

    exe = Path(dest) / "host"
    subprocess.run([native.compiler(), "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{native.fmi2_include()}", str(HOST_SOURCE), "-o", str(exe), "-ldl", "-lpthread"],
                   check=True, capture_output=True, text=True)
    return exe


def extract(fmu: Path, dest: Path) -> tuple[Path, str, dict[str, int]]:
    """``(folder, guid, {name: value reference})`` of ``fmu`` unzipped into ``dest``."""
    from fmpy import read_model_description

    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(dest)
    md = read_model_description(str(fmu))
    return Path(dest), md.guid, {v.name: v.valueReference for v in md.modelVariables}


def can_unshare() -> str | None:
    """None when mount namespaces work here, else the reason."""
    if not shutil.which("unshare"):
        return "no unshare command"
    done = subprocess.run(["unshare", "-m", "true"], capture_output=True, text=True)
    return None if done.returncode == 0 else f"unshare -m refused: {done.stderr.strip()[:200]}"


def every_python() -> list[Path]:
    """Folders and library files that make up this machine's Pythons."""
    hidden = [PYENV_VERSIONS.parent] if PYENV_VERSIONS.is_dir() else []
    hidden.append(BUILD_PYTHON)
    for pattern in ("/usr/lib/python3*", "/usr/local/lib/python3*", "/usr/lib/x86_64-linux-gnu/libpython3*",
                    "/usr/local/lib/libpython3*", "/usr/lib64/libpython3*"):
        hidden += sorted(Path("/").glob(pattern.lstrip("/")))
    # a link needs no mount: its target is hidden (or it dangles once the target's folder is)
    return [p for p in dict.fromkeys(hidden) if p.exists() and not p.is_symlink()]


def hidden_command(command: list[str], hide: list[Path], empty: Path) -> list[str]:
    """``command`` in a new mount namespace where every path of ``hide`` is empty."""
    empty_dir, empty_file = Path(empty) / "dir", Path(empty) / "file"
    empty_dir.mkdir(parents=True, exist_ok=True)
    empty_file.touch()
    hide = [p for p in hide if not any(p != q and p.is_relative_to(q) for q in hide)]  # nested: gone anyway
    mounts = " && ".join(f"mount --bind {empty_dir if p.is_dir() else empty_file} {p}" for p in hide)
    script = (mounts + " && " if mounts else "") + 'exec "$@"'
    return ["unshare", "-m", "sh", "-c", script, "sh", *command]


def run_host(host: Path, extracted_fmu, model: str, steps: int, step: float, outputs, *extra,
             env=None, hide=None, empty=None):
    folder, guid, vr = extracted_fmu
    refs = ",".join(str(vr[o]) for o in outputs)
    command = [str(host), str(folder), model, guid, str(steps), repr(step), refs, *extra]
    if hide:
        command = hidden_command(command, hide, empty)
    return subprocess.run(command, env={} if env is None else env, capture_output=True, text=True,
                          timeout=300)


def results(run) -> list[str]:
    """The ``result ...`` lines of a host run (one per load of the library)."""
    return [line for line in run.stdout.splitlines() if line.startswith("result ")]


def logged(run) -> list[str]:
    return [line for line in run.stdout.splitlines() if line.startswith("log ")]


def other_pythons() -> dict[str, Path]:
    """``{label: executable}`` for this machine's CPython 3.9+ other than the
    build's: pyenv's versions (label ``3.X``, newest patch per minor) and the
    system's ``/usr/bin/python3.X`` (label ``3.X-system``: Debian's, with its
    shared libpython and no numpy)."""
    found: dict[str, Path] = {}
    if PYENV_VERSIONS.is_dir():
        for folder in sorted(PYENV_VERSIONS.iterdir(), key=lambda p: p.name):
            parts = folder.name.split(".")
            if len(parts) == 3 and parts[0] == "3" and parts[1].isdigit() and int(parts[1]) >= 9:
                exe = folder / "bin" / f"python{parts[0]}.{parts[1]}"
                if exe.is_file() and folder.resolve() != BUILD_PYTHON:
                    found[f"3.{parts[1]}"] = exe
    for exe in sorted(Path("/usr/bin").glob("python3.*")):
        minor = exe.name[len("python3."):]
        if minor.isdigit() and int(minor) >= 9 and Path(sys.base_prefix).resolve() != Path("/usr"):
            found[f"3.{minor}-system"] = exe
    return found


def build_minor() -> str:
    return sysconfig.get_python_version()

"""Native FMI hosts: ``ecos`` (PyPI ``ecospy``).

Our FMUs carry the project's own binary (``fmu_common/native/fmi2_python.c``):
it loads the libpython and finds the standard library and numpy from what the
build recorded in ``resources/fmi2_python.txt``, so a native host runs them
with no environment at all (``tests/runtime/test_native_binary.py``,
``docs/fmi-notes.md``).

What remains here is about the hosts themselves:

* ``ecos`` from PyPI ``ecospy`` is installed without the run bit and needs
  ``libtbb.so.12`` (PyPI ``tbb``), which it finds through no RPATH;
  :func:`ecos_command` runs an executable copy under ``fmus/.hosts/``
  through the dynamic loader with ``--library-path`` to tbb, so even ecos
  runs with an empty environment.
"""

from __future__ import annotations

import csv
import importlib.metadata
import os
import shutil
import stat
import subprocess
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HOSTS_DIR = ROOT / "fmus" / ".hosts"


class HostSetupError(RuntimeError):
    """Something a native host needs is missing; the message says what and how to get it."""


def _distribution_file(dist_name: str, file_name: str) -> Path:
    try:
        dist = importlib.metadata.distribution(dist_name)
    except importlib.metadata.PackageNotFoundError as exc:
        raise HostSetupError(f"PyPI package {dist_name!r} is not installed "
                             "(it is in requirements.txt: pip install -r requirements.txt)") from exc
    for entry in dist.files or ():
        if Path(str(entry)).name == file_name:
            path = Path(dist.locate_file(entry)).resolve()
            if path.exists():
                return path
    raise HostSetupError(f"{file_name} not found in the installed PyPI package {dist_name!r}")


def tbb_library_dir() -> Path:
    """The folder holding ``libtbb.so.12`` from PyPI ``tbb`` (needed by ``ecos``)."""
    return _distribution_file("tbb", "libtbb.so.12").parent


def ecos_executable(dest_dir: Path = HOSTS_DIR) -> Path:
    """An executable copy of the ``ecos`` binary of PyPI ``ecospy``.

    The wheel installs ``ecospy/binaries/ecos`` without the run bit; the copy
    under ``dest_dir`` has it (refreshed when the installed one changes).
    """
    source = _distribution_file("ecospy", "ecos")
    dest_dir.mkdir(parents=True, exist_ok=True)
    target = dest_dir / "ecos"
    if (not target.exists() or target.stat().st_size != source.stat().st_size
            or target.stat().st_mtime < source.stat().st_mtime):
        # via a temporary name: replacing a binary another process runs is refused
        tmp = dest_dir / f".ecos.{os.getpid()}"
        shutil.copy2(source, tmp)
        tmp.chmod(tmp.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
        os.replace(tmp, target)
    return target


def dynamic_loader() -> Path:
    """The ELF interpreter of the ``ecos`` binary (``/lib64/ld-linux-x86-64.so.2``)."""
    for candidate in ("/lib64/ld-linux-x86-64.so.2", "/lib/ld-linux-x86-64.so.2"):
        if Path(candidate).exists():
            return Path(candidate)
    raise HostSetupError("no x86-64 dynamic loader (/lib64/ld-linux-x86-64.so.2) to start ecos with")


def ecos_command() -> list[str]:
    """The command that starts ``ecos`` with no environment variable.

    ecos needs ``libtbb.so.12`` (PyPI ``tbb``) and has no RPATH; the dynamic
    loader's ``--library-path`` gives it tbb's folder, where an
    ``LD_LIBRARY_PATH`` would otherwise be needed.
    """
    return [str(dynamic_loader()), "--library-path", str(tbb_library_dir()), str(ecos_executable())]


@dataclass
class EcosRun:
    """One ``ecos simulate`` run: exit code, output and the CSV files it wrote."""

    command: list[str]
    returncode: int
    stdout: str
    stderr: str
    csv_files: list[Path]

    def read_csv(self, path: Path | None = None) -> dict[str, list[float]]:
        """Columns of an ecos CSV as ``{name: values}``; names are ``instance::variable``
        without the ``[REAL]`` type suffix, plus ``time``."""
        path = path or self.csv_files[0]
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
        header = [h.strip().split("[")[0] for h in rows[0]]
        columns: dict[str, list[float]] = {h: [] for h in header}
        for row in rows[1:]:
            for name, value in zip(header, row):
                value = value.strip()
                columns[name].append(float({"true": 1, "false": 0}.get(value, value)))
        return columns


def run_ecos(path: Path, stop_time: float, step_size: float, workdir: Path,
             timeout: float = 300.0, extra_args: tuple[str, ...] = ()) -> EcosRun:
    """Simulate an FMU or SSP with ``ecos simulate`` in a subprocess.

    Parameters
    ----------
    path : Path
        An ``.fmu`` or ``.ssp``.
    stop_time, step_size : float
        [s] ``--stopTime`` and ``--stepSize`` (the base step).
    workdir : Path
        The subprocess's working folder, where ecos writes its CSV (use a
        fresh one per run: every CSV in it is reported).

    Returns
    -------
    EcosRun
        The exit code is returned, not checked: a crash at unload is one of
        the things the checks look for.
    """
    if stop_time / step_size < 10 - 1e-9:
        # ecos 0.7.2 reports progress every tenth of the steps: with fewer
        # than ten it divides by zero and dies of SIGFPE (measured).
        raise ValueError(f"ecos needs at least 10 steps (stop time {stop_time} s, "
                         f"step {step_size} s): it crashes with SIGFPE below that")
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    command = [*ecos_command(), "simulate", "--path", str(Path(path).resolve()),
               "--stopTime", repr(float(stop_time)), "--stepSize", repr(float(step_size)),
               *extra_args]
    # An empty environment: what a user's host gives at the least; the FMUs
    # need nothing from it.
    proc = subprocess.run(command, cwd=workdir, env={},
                          capture_output=True, text=True, timeout=timeout)
    return EcosRun(command, proc.returncode, proc.stdout, proc.stderr,
                   sorted(workdir.glob("*.csv")))

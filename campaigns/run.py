"""One run of a campaign on a worker: a plain function of its inputs
(:func:`run_one`) returning plain data (the record), the build checks that keep
a long-lived worker from running another build's code, and the journal line."""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import sys
import time as _time
from dataclasses import replace
from pathlib import Path
from typing import Mapping, Optional

import numpy as np

from study import system
from cosim.timing import base_step
from study.signals import TRAJECTORY_SIGNALS
from campaigns.plan import RunSpec
from study.runner import COMPILED_RECORD, runtime_of_process


# The build (hash of the FMU files) whose Python code this process has loaded:
# pythonfmu FMUs share the process's interpreter, which caches their modules
# by name, so a long-lived worker would silently keep running an earlier
# build's code (FIELD-NOTES, Dask).  A process that ran one build refuses
# another (the driver then restarts the workers).
_LOADED_BUILD: dict[str, str] = {}
_HASH_CACHE: dict[tuple, str] = {}


def file_hash(path: Path) -> str:
    """SHA-256 of a file (cached per path, mtime and size)."""
    path = Path(path)
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _HASH_CACHE:
        _HASH_CACHE[key] = hashlib.sha256(path.read_bytes()).hexdigest()
    return _HASH_CACHE[key]


def build_hashes(fmu_dir: Path) -> dict[str, str]:
    """{FMU file name: SHA-256} of the system's FMUs in ``fmu_dir``."""
    return {f"{c.model}.fmu": file_hash(Path(fmu_dir) / f"{c.model}.fmu")
            for c in system.COMPONENTS}


def loaded_build() -> dict[str, str]:
    """The build this process has run FMUs of ({} if none)."""
    return dict(_LOADED_BUILD)


def check_build(fmu_dir: Path, expected: Optional[Mapping[str, str]]) -> None:
    """Refuse FMUs that differ from ``expected`` or from the build this process already ran.

    Raises
    ------
    RuntimeError
        Naming the FMU file and both hashes.
    """
    found = build_hashes(fmu_dir)
    if expected is not None:
        for name, digest in expected.items():
            if found.get(name) != digest:
                raise RuntimeError(f"{Path(fmu_dir) / name} has SHA-256 {found.get(name)}, the "
                                   f"client's build has {digest}: not the same build")
    if _LOADED_BUILD and _LOADED_BUILD != found:
        changed = next(n for n in found if _LOADED_BUILD.get(n) != found[n])
        raise RuntimeError(f"this process already ran another build of {changed} "
                           f"({_LOADED_BUILD.get(changed)}); the FMUs' Python modules stay "
                           "cached in its interpreter: restart the worker (client.restart())")
    _LOADED_BUILD.update(found)


def _failure_time(message: str, result) -> Optional[float]:
    m = re.search(r"at t = ([-+0-9.eE]+) s", message or "")
    if m:
        return float(m.group(1))
    return result.start_time + result.simulated_time if result is not None else None


def downsample(data: np.ndarray, start: float, stop: float, interval: float) -> dict:
    """h - h_d, V - V_d and alpha at every ``interval`` from ``start`` to ``stop``.

    Rows the run did not reach (a failed run) are NaN, so every run's arrays
    have the same length.
    """
    n = int(round((stop - start) / interval)) + 1
    grid = start + interval * np.arange(n)
    out = {"time": grid.tolist()}
    t = data["time"] if len(data) else np.empty(0)
    idx = np.searchsorted(t, grid - 1e-9)
    hit = (idx < len(t)) & (np.abs(t[np.minimum(idx, max(len(t) - 1, 0))] - grid) < 1e-6) \
        if len(t) else np.zeros(n, bool)
    names = set(data.dtype.names or ())
    for key, (signal, reference) in TRAJECTORY_SIGNALS.items():
        values = np.full(n, np.nan)
        if signal in names and (reference is None or reference in names) and len(t):
            x = data[signal] - (data[reference] if reference else 0.0)
            values[hit] = x[idx[hit]]
        out[key] = values.tolist()
    return out


def run_one(spec: RunSpec, fmu_dir: Optional[Path] = None, direct: bool = False,
            expected_build: Optional[Mapping[str, str]] = None) -> dict:
    """Co-simulate one run of a campaign; return its record (plain data).

    Parameters
    ----------
    spec : RunSpec
    fmu_dir : Path, optional
        Where the FMUs are (default ``fmus/``; a Dask worker passes its own
        copy).  ``direct`` runs the loop without FMI (:mod:`study.direct`);
        the FMUs still supply the parameter defaults.
    expected_build : mapping, optional
        {FMU file name: SHA-256} of the client's build (:func:`build_hashes`).

    Returns
    -------
    dict
        ``run``, ``seed``, ``status`` (``completed``: ran to the stop time;
        ``failed``: an FMU or the model stopped it, ``message`` says why and
        ``time_of_failure`` when; ``error``: the run could not be made),
        ``values``, ``criteria`` [(name, value, passed)], ``metrics``
        (:func:`study.results.summary`), ``trajectory``, ``wall_s``, ``cpu_s``
        (the CPU seconds of the thread that made the run: the run's own cost,
        whatever else its process does), ``runtime`` (:func:`runtime_of_process`
        after the run: which runtime ran it).
    """
    # The runtime (plant, controllers) is not imported here: the first FMU a
    # worker loads supplies it from its resources, compiled (docs/compiled-runtime.md),
    # and every later FMU of the same build joins it (fmu_common/native/bootstrap.py).
    # Importing the source tree first made every campaign run interpreted.
    from study import results as res
    from cosim.master import SimulationResult
    from study.runner import FMU_DIR, prepare, run

    fmu_dir = Path(fmu_dir) if fmu_dir is not None else FMU_DIR
    s = spec.scenario
    record = {"run": spec.index, "seed": spec.seed, "status": "error", "message": "",
              "time_of_failure": None, "values": dict(spec.values), "criteria": [],
              "metrics": {}, "trajectory": None, "wall_s": 0.0, "cpu_s": 0.0}
    wall0, cpu0 = _time.perf_counter(), _time.thread_time()
    result = None
    # pythonfmu adds one sys.path entry per FMU instance (4 per run, FIELD-NOTES);
    # in a long-lived worker they would pile up and slow every later import
    path_before = list(sys.path)
    try:
        check_build(fmu_dir, expected_build)
        setup = prepare(s, fmu_dir)
        if direct:
            from study import direct as direct_loop
            try:
                data, _ = direct_loop.run_direct(
                    s, {c.name: dict(c.parameters) for c in setup.components})
                complete, error = True, None
            except (ValueError, ArithmeticError) as exc:
                data = np.empty(0, dtype=[("time", float)])
                complete, error = False, f"direct loop: {exc}"
            names = data.dtype.names[1:]
            result = SimulationResult(
                data=data, complete=complete, error=error, units={}, descriptions={},
                steps={}, base_step=float(base_step(s.steps)[0]), ratios={},
                algorithm="gauss-seidel (direct)", init_order=[], wall_time=0.0,
                start_time=s.start_time, stop_time=s.stop_time)
            criteria = [c for c in s.criteria if all(x in names for x in c.signals())]
            s = replace(s, criteria=tuple(criteria))
        else:
            result = run(setup)
        verdicts = res.evaluate(s, result)
        record["criteria"] = [(v.criterion.name, v.value, bool(v.passed)) for v in verdicts]
        record["metrics"] = res.summary(result)
        record["trajectory"] = downsample(result.data, s.start_time, s.stop_time,
                                          spec.trajectory_interval)
        if result.complete:
            record["status"] = "completed"
        else:
            record["status"] = "failed"
            record["message"] = " ".join((result.error or "incomplete").split())  # one line
            record["time_of_failure"] = _failure_time(result.error, None if direct else result)
    except Exception as exc:  # noqa: BLE001 - a run that cannot be made is a result too
        record["status"] = "error"
        record["message"] = " ".join(f"{type(exc).__name__}: {exc}".split())
    finally:
        sys.path[:] = path_before
    record["wall_s"] = _time.perf_counter() - wall0
    record["cpu_s"] = _time.thread_time() - cpu0
    record["runtime"] = runtime_of_process()
    return record


# The FMU whose resources supply the direct loop's runtime in a worker (every
# FMU bundles the whole runtime, compiled or not, the same files).
RUNTIME_FMU = "HypersonicVehicle.fmu"


def attach_direct_runtime(fmu_dir: Path) -> Optional[Path]:
    """Make ``plant`` and ``controllers`` importable from the runtime the FMUs in
    ``fmu_dir`` bundle, before :mod:`study.direct` is first imported in this process.

    A Dask worker would otherwise import the source tree's packages, interpreted
    (several times slower than compiled: docs/compiled-runtime.md).  The compiled
    extension modules of a compiled build (``tooling.compiled``: the tree
    ``fmus/.compiled/<hash>/`` that the build copies into every FMU's
    ``resources/``) are extracted from :data:`RUNTIME_FMU` into
    ``fmu_dir/runtime/`` (once per folder; the worker's own) and imported from
    there: the same extensions the FMUs run, so a later FMU of the same build
    joins them (``fmu_common/native/bootstrap.py``) and the results are the
    FMUs' and the interpreted loop's, bit for bit.

    Returns the folder imported from, or None when nothing was done: the
    runtime is already imported in this process (whichever it is, it stays:
    compiled and interpreted classes cannot mix), or the build is not compiled.
    ``sys.path`` is as before on return.
    """
    import zipfile

    if "plant" in sys.modules or "controllers" in sys.modules:
        return None
    fmu_dir = Path(fmu_dir)
    with zipfile.ZipFile(fmu_dir / RUNTIME_FMU) as zf:
        names = zf.namelist()
        if f"resources/{COMPILED_RECORD}" not in names:
            return None
        folder = fmu_dir / "runtime"
        if not (folder / "compiled_runtime.json").is_file():
            staging = fmu_dir / f".runtime-{os.getpid()}"
            shutil.rmtree(staging, ignore_errors=True)
            for name in names:
                parts = name.split("/")
                if parts[0] != "resources" or len(parts) < 2:
                    continue
                if parts[1] in ("plant", "controllers") or (
                        len(parts) == 2 and parts[1].startswith("hsv_runtime_")) or \
                        name == f"resources/{COMPILED_RECORD}":
                    target = staging.joinpath(*parts[1:])
                    target.parent.mkdir(parents=True, exist_ok=True)
                    target.write_bytes(zf.read(name))
            try:
                os.replace(staging, folder)
            except OSError:      # another process of this folder extracted it first
                shutil.rmtree(staging, ignore_errors=True)
    before = list(sys.path)
    sys.path.insert(0, str(folder))
    try:
        import controllers  # noqa: F401  (each package imports all its submodules)
        import plant  # noqa: F401
    finally:
        sys.path[:] = before
    return folder


def error_record(spec: RunSpec, message: str) -> dict:
    """The record of a run whose task never returned (a worker died, ...)."""
    return {"run": spec.index, "seed": spec.seed, "status": "error", "message": message,
            "time_of_failure": None, "values": dict(spec.values), "criteria": [],
            "metrics": {}, "trajectory": None, "wall_s": 0.0, "cpu_s": 0.0}


def build_id(build: Mapping[str, str]) -> str:
    """The name of a build's upload to a Dask cluster: ``hsv-build-`` and 16 hex
    digits of a hash over its {FMU file name: SHA-256} (:func:`build_hashes`)."""
    digest = hashlib.sha256()
    for name in sorted(build):
        digest.update(f"{name}={build[name]}\0".encode())
    return f"hsv-build-{digest.hexdigest()[:16]}"


def journal_line(record: dict) -> bytes:
    """The record's line of ``journal.jsonl`` (JSON, NaN as null, one line)."""
    import json

    from study.results import json_safe

    return (json.dumps(json_safe(record)) + "\n").encode()


def run_on_worker(spec: RunSpec, direct: bool,
                  expected_build: Mapping[str, str]) -> tuple[dict, bytes]:
    """:func:`run_one` inside a Dask worker, on the FMUs the client uploaded there
    (``tooling.campaign.ship``: the folder :func:`build_id` in the worker's own
    local directory); (record, its :func:`journal_line`), serialized here so
    that the driver only writes it.  The direct loop runs the runtime those FMUs
    bundle (:func:`attach_direct_runtime`).  The record's ``runtime`` says which
    ran (``compiled`` or ``python``)."""
    from distributed import get_worker

    fmu_dir = Path(get_worker().local_directory) / build_id(expected_build)
    if direct:
        try:
            check_build(fmu_dir, expected_build)
            attach_direct_runtime(fmu_dir)
        except Exception:  # noqa: BLE001 - run_one makes the run's error record
            pass
    record = run_one(spec, fmu_dir, direct, expected_build)
    return record, journal_line(record)


def run_batch_on_worker(specs, direct: bool,
                        expected_build: Mapping[str, str]) -> list[tuple[dict, bytes]]:
    """:func:`run_on_worker` for each of ``specs`` in turn, in one Dask task:
    [(record, journal line)] in the order of ``specs``.  A task costs the
    scheduler, the driver and the worker a few milliseconds of CPU whatever it
    carries; several runs per task share that cost
    (:func:`campaigns.driver.batch_size`).  Each run is :func:`run_one`, on
    fresh FMU instances, as if it were alone in its task."""
    return [run_on_worker(spec, direct, expected_build) for spec in specs]


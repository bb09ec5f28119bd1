"""Results of a run: CSV, metrics (JSON), pass/fail criteria.

``results/<scenario>/`` (``results/<scenario>-<algorithm>/`` for a run with
another coupling algorithm than the scenario's, :func:`results_folder`) holds

* ``results.csv`` -- the recorded signals, one column per ``component.variable``
  with a ``time`` column first, in the FMI cross-check format that
  ``fmpy.util.read_csv`` reads (quoted header, ``repr``-exact numbers);
* ``metrics.json`` -- run facts (complete or not, wall time, real-time
  factor, steps per FMU), summary metrics and every criterion's value and
  verdict;
* ``INCOMPLETE`` -- present only when an FMU error stopped the run; it holds
  the error message (the CSV then ends at the last recorded row);
* the figures (:mod:`study.plots`).

Every file is written under a temporary name in the same folder and renamed
over the old one (:func:`write_atomic`): a disk that fills or a process that
dies mid-write leaves the previous complete file (or none), never a
truncated one.  :func:`write` replaces ``results.csv`` and ``metrics.json``
only once both are written, so the folder holds one run's set; a set it
cannot write raises :class:`ResultsError` (one line) and leaves the
previous set as it was.  :func:`check_writable` finds an unwritable folder
before anything runs.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from cosim.master import SimulationResult
from study.scenario import WINDOW_TOLERANCE, Criterion, Scenario

ROOT = Path(__file__).resolve().parent.parent
RESULTS_DIR = ROOT / "results"


def results_folder(root: Path, scenario: Scenario, algorithm: Optional[str] = None,
                   fmi_version: int = 2) -> Path:
    """Where a run's results go: ``root/<scenario>/`` for the scenario's own
    coupling algorithm, ``root/<scenario>-<algorithm>/`` for another one (so a
    Jacobi run never overwrites the Gauss-Seidel results it is compared with);
    a run of the FMI 3.0 FMUs adds ``-fmi3``."""
    suffix = "-fmi3" if fmi_version == 3 else ""
    if algorithm is None or algorithm == scenario.algorithm:
        return Path(root) / f"{scenario.name}{suffix}"
    return Path(root) / f"{scenario.name}-{algorithm}{suffix}"


class ResultsError(OSError):
    """A results folder or file that cannot be written; ``str()`` is one line
    naming the path and the reason."""


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def check_writable(folder: Path) -> Path:
    """Create ``folder`` (and its parents) and write and remove a probe file in it.

    Raises
    ------
    ResultsError
        ``"<folder>: cannot write results there (<reason>)"``: a read-only
        folder or file system, a full disk, a path through a file.
    """
    folder = Path(folder)
    try:
        if folder.exists() and not folder.is_dir():
            raise NotADirectoryError(20, "is a file, not a folder")
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-probe-", dir=folder)
        try:
            os.write(fd, b"probe\n")
            os.fsync(fd)
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        raise ResultsError(f"{folder}: cannot write results there ({_reason(exc)})") from None
    return folder


def temporary_name(path: Path) -> Path:
    """The name :func:`write_atomic` writes ``path`` under before renaming it
    (hidden, beside it: the rename stays on one file system)."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def _write_file(path: Path, write, mode: str, shown: Path) -> None:
    """``write(file)`` into ``path``; on failure remove it and raise :class:`ResultsError`
    naming ``shown``."""
    try:
        with open(path, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as f:
            write(f)
    except OSError as exc:
        try:
            Path(path).unlink(missing_ok=True)
        except OSError:
            pass
        raise ResultsError(f"cannot write {shown} ({_reason(exc)})") from None


def write_atomic(path: Path, write, mode: str = "w") -> None:
    """``write(file)`` into a temporary file beside ``path``, then rename it to ``path``.

    On any failure (a full disk, ...) the temporary file is removed and
    ``path`` keeps its previous content (or stays absent).

    Raises
    ------
    ResultsError
        ``"cannot write <path> (<reason>)"``.
    """
    path = Path(path)
    tmp = temporary_name(path)
    _write_file(tmp, write, mode, path)
    try:
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ResultsError(f"cannot write {path} ({_reason(exc)})") from None


def write_text_atomic(path: Path, text: str) -> None:
    """:func:`write_atomic` of a string."""
    write_atomic(path, lambda f: f.write(text))


def _csv_rows(f, data: np.ndarray) -> None:
    names = data.dtype.names
    f.write(",".join(f'"{n}"' for n in names) + "\n")
    columns = [data[n].tolist() for n in names]
    for row in zip(*columns):
        f.write(",".join(map(repr, row)) + "\n")


def write_csv(path: Path, data: np.ndarray) -> None:
    """Write a structured array as CSV that ``fmpy.util.read_csv`` reads back exactly
    (:func:`write_atomic`: all of it or, on failure, the previous file)."""
    write_atomic(path, lambda f: _csv_rows(f, data))


@dataclass(frozen=True)
class Verdict:
    """A criterion's measured value and whether it holds."""

    criterion: Criterion
    value: Optional[float]
    passed: bool
    reason: str
    unit: str

    def as_dict(self) -> dict:
        c = self.criterion
        return {"name": c.name, "metric": c.metric, "signal": c.signal,
                "reference": c.reference, "after": c.after, "before": c.before,
                "at_least": c.at_least, "at_most": c.at_most, "value": self.value,
                "unit": self.unit, "passed": self.passed, "reason": self.reason}


def metric_value(data: np.ndarray, metric: str, signal: str, reference: Optional[str],
                 after: float, before: Optional[float]) -> Optional[float]:
    """A metric (see :data:`study.scenario.METRICS`) over ``after <= t <= before``; None if no sample."""
    t = data["time"]
    window = (t >= after - WINDOW_TOLERANCE) & ((t <= before + WINDOW_TOLERANCE)
                                              if before is not None else True)
    if not np.any(window):
        return None
    x = data[signal][window].astype(float)
    if reference is not None:
        x = x - data[reference][window]
    if metric == "max_abs_error" or metric == "max_abs":
        return float(np.max(np.abs(x)))
    if metric == "rms_error":
        return float(np.sqrt(np.mean(x * x)))
    if metric == "final_abs_error":
        return float(abs(x[-1]))
    if metric == "max":
        return float(np.max(x))
    if metric == "min":
        return float(np.min(x))
    if metric == "mean":
        return float(np.mean(x))
    raise ValueError(f"unknown metric {metric!r}")


def evaluate(scenario: Scenario, result: SimulationResult) -> list[Verdict]:
    """Every criterion of ``scenario`` on ``result``; an incomplete run fails them all."""
    verdicts = []
    for c in scenario.criteria:
        unit = result.units.get(c.signal, "")
        value = metric_value(result.data, c.metric, c.signal, c.reference, c.after, c.before) \
            if len(result.data) else None
        if not result.complete:
            verdicts.append(Verdict(c, value, False, "the run is incomplete", unit))
            continue
        if value is None or not math.isfinite(value):
            verdicts.append(Verdict(c, value, False, "no finite sample in the window", unit))
            continue
        problems = []
        if c.at_most is not None and value > c.at_most:
            problems.append(f"{value:.6g} > at_most {c.at_most:g}")
        if c.at_least is not None and value < c.at_least:
            problems.append(f"{value:.6g} < at_least {c.at_least:g}")
        verdicts.append(Verdict(c, value, not problems, "; ".join(problems) or "holds", unit))
    return verdicts


def summary(result: SimulationResult, settle: float = 20.0) -> dict:
    """Standard tracking metrics from the figure signals (whichever were recorded).

    ``settle`` [s] after the start opens the "after settling" window.
    """
    d = result.data
    out = {}
    if len(d) == 0:
        return out
    names = set(d.dtype.names)
    after = d["time"] >= result.start_time + settle

    def put(key, value):
        out[key] = float(value)

    def pair(a, b):
        return a in names and b in names

    if pair("plant.h", "command.h_d"):
        e = d["plant.h"] - d["command.h_d"]
        put("max_abs_altitude_error_ft", np.max(np.abs(e)))
        put("rms_altitude_error_ft", np.sqrt(np.mean(e * e)))
        if np.any(after):
            put(f"max_abs_altitude_error_after_{settle:g}s_ft", np.max(np.abs(e[after])))
    if pair("plant.V", "command.V_d"):
        e = d["plant.V"] - d["command.V_d"]
        put("max_abs_velocity_error_ft_s", np.max(np.abs(e)))
        put("rms_velocity_error_ft_s", np.sqrt(np.mean(e * e)))
    if pair("plant.gamma", "outer.gamma_d"):
        e = d["plant.gamma"] - d["outer.gamma_d"]
        put("max_abs_flight_path_error_rad", np.max(np.abs(e)))
    if "inner.delta_e" in names:
        put("max_abs_elevator_command_rad", np.max(np.abs(d["inner.delta_e"])))
    if "plant.delta_e_applied" in names:
        put("max_abs_elevator_applied_rad", np.max(np.abs(d["plant.delta_e_applied"])))
    for column, key in (("inner.elevator_limited", "elevator_command_limited_fraction"),
                        ("plant.elevator_limited", "elevator_input_limited_fraction"),
                        ("outer.throttle_limited", "throttle_command_limited_fraction")):
        if column in names:   # share of the recorded samples with the flag set
            put(key, np.mean(d[column] > 0.5))
    if "plant.beta" in names:
        put("min_throttle", np.min(d["plant.beta"]))
        put("max_throttle", np.max(d["plant.beta"]))
    if "plant.alpha" in names:
        put("max_abs_alpha_rad", np.max(np.abs(d["plant.alpha"])))
    return out


def metrics(scenario: Scenario, result: SimulationResult, verdicts: list[Verdict]) -> dict:
    """The content of ``metrics.json``."""
    simulated = result.simulated_time
    return {
        "scenario": scenario.name,
        "description": scenario.description,
        "complete": result.complete,
        "error": result.error,
        "passed": result.complete and all(v.passed for v in verdicts),
        "start_time_s": result.start_time,
        "stop_time_s": result.stop_time,
        "simulated_time_s": simulated,
        "wall_time_s": result.wall_time,
        "real_time_factor": simulated / result.wall_time if result.wall_time > 0 else None,
        "algorithm": result.algorithm,
        "runtime": result.runtime,
        "base_step_s": result.base_step,
        "components": {name: {"step_s": result.ratios[name] * result.base_step,
                              "ratio_to_base": result.ratios[name],
                              "doStep_calls": result.steps[name]}
                       for name in result.steps},
        "initialization_order": result.init_order,
        "notes": result.notes,
        "events": getattr(result, "events", []),
        "summary": summary(result),
        "criteria": [v.as_dict() for v in verdicts],
    }


def json_safe(value):
    """JSON has no NaN: a non-finite number becomes null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def write(scenario: Scenario, result: SimulationResult, verdicts: list[Verdict],
          folder: Optional[Path] = None, figures: bool = True) -> Path:
    """Write CSV, metrics, the INCOMPLETE marker and the figures into ``folder``.

    ``results.csv`` and ``metrics.json`` are written under temporary names
    first and renamed only when both are complete; an incomplete run's
    ``INCOMPLETE`` marker is in place before its CSV, a complete run's is
    removed after its CSV (an interruption in between errs on the side of
    the marker).

    Raises
    ------
    ResultsError
        One line naming the file and the reason (a full disk, a read-only
        folder); the folder then holds the previous run's files unchanged.
    """
    folder = Path(folder) if folder is not None else RESULTS_DIR / scenario.name
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ResultsError(f"{folder}: cannot write results there ({_reason(exc)})") from None
    text = json.dumps(json_safe(metrics(scenario, result, verdicts)), indent=2,
                      allow_nan=False) + "\n"
    csv_path, json_path = folder / "results.csv", folder / "metrics.json"
    staged = [(csv_path, temporary_name(csv_path)), (json_path, temporary_name(json_path))]
    marker = folder / "INCOMPLETE"
    try:
        for (final, tmp), writer in zip(staged, (lambda f: _csv_rows(f, result.data),
                                                 lambda f: f.write(text))):
            _write_file(tmp, writer, "w", final)
        if not result.complete:
            write_text_atomic(marker, f"{result.error}\n")
        for final, tmp in staged:
            try:
                os.replace(tmp, final)
            except OSError as exc:
                raise ResultsError(f"cannot write {final} ({_reason(exc)})") from None
    finally:
        for _, tmp in staged:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass
    if result.complete:
        marker.unlink(missing_ok=True)
    if figures:
        from study.plots import plot_all
        plot_all(result, folder, title=scenario.name)
    return folder

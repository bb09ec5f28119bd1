"""Scenario files: TOML, read with :mod:`tomllib`, checked before anything runs.

A scenario names the run (``name`` equals the file's stem), its time span,
each FMU's communication step, the pilot's altitude and velocity commands,
parameter overrides per FMU, the variables to record and optional pass/fail
criteria.  The format and its limits are documented in ``docs/scenarios.md``;
``scenarios/paper_square_wave.toml`` is the annotated example.

Checking happens in two stages, both before any FMU runs:

* :func:`load_scenario` checks the file on its own: readable UTF-8 TOML,
  unknown or missing keys, types, ranges, the step ratios, criteria windows
  that hold a sample, and the work it asks for (:data:`MAX_BASE_STEPS`,
  :data:`MAX_RECORDED_ROWS`); one function per section of the file, each in
  the module of its section: :mod:`study.scenario_steps` (``[steps]`` and
  the limits), :mod:`study.scenario_parameters` (``[parameters]``,
  ``[vehicle]``), :mod:`study.commands` (``[altitude_command]``,
  ``[velocity_command]``), :mod:`study.events` (``[[events]]``),
  :mod:`study.criteria` (``[[criteria]]``), all read with
  :class:`study.reader.Reader`;
* :func:`check_against_models` checks every FMU, parameter and variable name
  against the built FMUs' modelDescriptions (parameter values against
  their declared min/max, criteria's signal and reference of one unit).

Parameter names are the FMUs' own, except the few spelled differently in
scenario files so they cannot be confused (:data:`PARAMETER_ALIASES`: the
SMC bounds ``smc_rho0``.. beside the air density ``rho0``).

Every problem raises :class:`ScenarioError` naming the file, the key and the
reason; ``build.py`` prints it without a traceback and exits with code 2.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Optional

from study import events as _events
from study.commands import read_commands
from study.criteria import METRICS, WINDOW_TOLERANCE, Criterion, check_column, read_criteria
from cosim.master import ALGORITHMS, GAUSS_SEIDEL
from study.reader import Reader, ScenarioError, read_name_and_description, read_toml_file
from study.scenario_parameters import (PARAMETER_ALIASES, check_parameter_values,
                                       model_mismatches, read_parameters, read_vehicle,
                                       resolve_vehicle)
from study.scenario_steps import MAX_BASE_STEPS, MAX_RECORDED_ROWS, TIME_RESOLUTION, read_steps

__all__ = [   # this module's names and those of its sections the other modules take from here
    "MAX_BASE_STEPS", "MAX_RECORDED_ROWS", "METRICS", "PARAMETER_ALIASES", "SCENARIO_DIR",
    "TIME_RESOLUTION", "WINDOW_TOLERANCE", "Criterion", "Scenario", "ScenarioError",
    "check_against_models", "list_scenarios", "load_scenario", "model_mismatches",
    "read_name_and_description", "read_toml_file", "resolve_vehicle", "scenario_path",
]

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"


@dataclass(frozen=True)
class Scenario:
    """A checked scenario (see the module docstring)."""

    path: Path
    name: str
    description: str
    start_time: float
    stop_time: float
    output_interval: float
    algorithm: str
    steps: Mapping[str, float]                    # every component
    step_reasons: Mapping[str, str]
    parameters: Mapping[str, Mapping[str, object]]  # component -> name -> value
    record: tuple[str, ...]
    criteria: tuple[Criterion, ...]
    commands: Mapping[str, Mapping[str, object]] = field(default_factory=dict)
    vehicle: Mapping[str, object] = field(default_factory=dict)  # on every FMU declaring it
    events: tuple = ()                          # study.events: [[events]], checked
    seed: int = 0                               # seeds the noise events

    @property
    def duration(self) -> float:
        return self.stop_time - self.start_time


def scenario_path(name_or_path: str | Path) -> Path:
    """Where a scenario named on the command line lives.

    A bare name (``paper_square_wave``) is ``scenarios/NAME.toml``; a bare
    file name (``paper_square_wave.toml``) is that file in the current folder
    if it exists, else in ``scenarios/``; anything with a folder is the path
    itself.
    """
    p = Path(name_or_path)
    if p.parent != Path("."):
        return p
    if p.suffix == ".toml":
        return p if p.exists() else SCENARIO_DIR / p.name
    return SCENARIO_DIR / f"{p.name}.toml"


def list_scenarios() -> list[Path]:
    """Every scenario file under ``scenarios/``, sorted."""
    return sorted(SCENARIO_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read and check a scenario file on its own (no FMU needed).

    Raises
    ------
    ScenarioError
        Naming the file, the key and the reason.
    """
    path = scenario_path(name_or_path)
    r = Reader(path, _read_toml(path))
    name, description, start, stop, output_interval, algorithm = _read_header(r)
    steps, reasons = read_steps(r, start, stop, output_interval)
    parameters = read_parameters(r)
    vehicle = read_vehicle(r)
    commands = read_commands(r, parameters)
    events, seed = _read_events(r, steps, start, stop)
    record = _read_record(r)
    criteria = read_criteria(r, start, stop, output_interval, events)
    r.finish()
    return Scenario(path=path, name=name, description=description, start_time=start,
                    stop_time=stop, output_interval=output_interval, algorithm=algorithm,
                    steps=steps, step_reasons=reasons, parameters=parameters, vehicle=vehicle,
                    record=tuple(dict.fromkeys(record)), criteria=tuple(criteria),
                    commands=commands, events=events, seed=seed)


def _read_toml(path: Path) -> dict:
    """The scenario file's TOML table (:func:`read_toml_file`)."""
    return read_toml_file(path, "scenario", list_scenarios)[1]


def _read_header(r: Reader):
    """name, description, start_time, stop_time, output_interval, algorithm."""
    name, description = read_name_and_description(r)
    start = r.number("start_time", required=False, default=0.0, unit="s")
    stop = r.number("stop_time", unit="s")
    if stop <= start:
        raise r.error("stop_time", f"{stop:g} s must be after start_time {start:g} s")
    output_interval = r.number("output_interval", unit="s", positive=True)
    algorithm = r.string("algorithm", required=False, default=GAUSS_SEIDEL, choices=ALGORITHMS)
    return name, description, start, stop, output_interval, algorithm


def _read_record(r: Reader) -> list[str]:
    """``record``: extra ``component.variable`` columns."""
    record = r.list_of("record", str)
    for i, column in enumerate(record):
        check_column(r, f"record[{i}]", column)
    return record


def _read_events(r: Reader, steps: dict, start: float, stop: float):
    """``seed`` and ``[[events]]`` (:mod:`study.events`); (events, seed)."""
    try:
        seed = _events.parse_seed(r.raw("seed"))
        return _events.parse(r.list_of("events", dict), steps, start, stop, seed), seed
    except _events.EventError as exc:
        raise ScenarioError(r.path, exc.key, exc.reason) from None


def check_against_models(scenario: Scenario, infos: Mapping, record: list[str]) -> None:
    """Check FMUs, parameter names, types and ranges, and variables against the modelDescriptions.

    Parameters
    ----------
    scenario : Scenario
    infos : mapping of component name to :class:`cosim.instance.ModelInfo`
        Every component's modelDescription (a missing FMU is reported by the caller).
    record : list of str
        Every column the run will record (the scenario's, the figures', the criteria's).

    Raises
    ------
    ScenarioError
    """
    path = scenario.path
    check_parameter_values(scenario, infos)
    for i, column in enumerate(record):
        comp, _, var = column.partition(".")
        key = (f"record[{scenario.record.index(column)}]" if column in scenario.record
               else _criterion_key(scenario, column) or "record")
        v = infos[comp].variables.get(var)
        if v is None:
            raise ScenarioError(path, key, f"{column!r}: {infos[comp].model_name} has no "
                                           f"variable {var!r}")
        if v.type not in ("Real", "Integer", "Boolean", "Enumeration"):
            raise ScenarioError(path, key, f"{column!r} is {v.type}; only numbers are recorded")
    for i, c in enumerate(scenario.criteria):
        if c.reference is None:
            continue
        units = [infos[col.partition(".")[0]].variables[col.partition(".")[2]].unit or "1"
                 for col in (c.signal, c.reference)]
        if units[0] != units[1]:
            raise ScenarioError(path, f"criteria[{i}].reference",
                                f"{c.signal!r} is in {units[0]!r} but {c.reference!r} is in "
                                f"{units[1]!r}: a difference of signals needs one unit")
    try:
        _events.check_against_models(scenario.events, resolve_vehicle(scenario, infos), infos)
    except _events.EventError as exc:
        raise ScenarioError(path, exc.key, exc.reason) from None


def _criterion_key(scenario: Scenario, column: str) -> Optional[str]:
    for i, c in enumerate(scenario.criteria):
        if c.signal == column:
            return f"criteria[{i}].signal"
        if c.reference == column:
            return f"criteria[{i}].reference"
    return None

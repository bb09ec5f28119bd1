"""Scenario files: TOML, read with :mod:`tomllib`, checked before anything runs.

A scenario names the run (``name`` equals the file's stem), its time span,
each FMU's communication step, the pilot's altitude and velocity commands,
parameter overrides per FMU, the variables to record and optional pass/fail
criteria.  The format is documented in ``docs/cosimulation.md`` and the
README; ``scenarios/paper_square_wave.toml`` is the annotated example.

Checking happens in two stages, both before any FMU runs:

* :func:`load_scenario` checks the file on its own: readable UTF-8 TOML,
  unknown or missing keys, types, ranges, the step ratios, criteria windows
  that hold a sample, and the work it asks for (:data:`MAX_BASE_STEPS`,
  :data:`MAX_RECORDED_ROWS`); one function per section of the file;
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

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Optional

from cosim import events as _events
from cosim import system
from cosim.master import (ALGORITHMS, GAUSS_SEIDEL, ConfigurationError, ticks, base_step,
                          to_fraction)

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class ScenarioError(ValueError):
    """A mistake in a scenario file: names the file, the key and the reason."""

    def __init__(self, path, key: str, reason: str):
        self.path, self.key, self.reason = Path(path) if path else None, key, reason
        where = f"{self.path}: " if self.path else ""
        super().__init__(f"{where}{key}: {reason}" if key else f"{where}{reason}")


# ---------------------------------------------------------------------------
# The pilot's commands, mapped onto CommandGenerator parameters.  The table is
# the one place that knows the CommandGenerator's parameter names.

SHAPES = {"square": 0, "step": 1}       # CommandGenerator.h_shape
START = {"low": False, "high": True}    # CommandGenerator.h_start_high

ALTITUDE_KEYS = {
    # scenario key: (CommandGenerator parameter, unit, shapes it applies to)
    "base": ("h_base", "ft", ("square", "step")),
    "amplitude": ("h_amplitude", "ft", ("square", "step")),
    "period": ("h_period", "s", ("square",)),
    "start": ("h_start_high", None, ("square",)),
    "step_time": ("h_step_time", "s", ("step",)),
    "filter_start_altitude": ("h_d0", "ft", ("square", "step")),
}
VELOCITY_KEYS = {
    "base": ("V_base", "ft/s"),
    "step": ("V_step", "ft/s"),
    "step_time": ("V_step_time", "s"),
    "filter_time_constant": ("tau_V", "s"),
}

METRICS = {
    "max_abs_error": "max |signal - reference| over the window",
    "rms_error": "root mean square of signal - reference over the window",
    "final_abs_error": "|signal - reference| at the window's last sample",
    "max_abs": "max |signal| over the window",
    "max": "max signal over the window",
    "min": "min signal over the window",
    "mean": "mean of signal over the window (of a Boolean flag: the fraction of samples it is true)",
}
_NEEDS_REFERENCE = ("max_abs_error", "rms_error", "final_abs_error")


@dataclass(frozen=True)
class Criterion:
    """One pass/fail criterion, evaluated on the recorded result after the run.

    The metric (``METRICS``) of ``signal`` (minus ``reference``) over the
    window ``after <= t <= before`` must lie in ``[at_least, at_most]``.
    Values are in the signal's unit.
    """

    name: str
    metric: str
    signal: str
    reference: Optional[str]
    after: float
    before: Optional[float]
    at_most: Optional[float]
    at_least: Optional[float]

    def signals(self) -> list[str]:
        return [self.signal] + ([self.reference] if self.reference else [])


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
    events: tuple = ()                          # cosim.events: [[events]], checked
    seed: int = 0                               # seeds the noise events

    @property
    def duration(self) -> float:
        return self.stop_time - self.start_time


# ---------------------------------------------------------------------------
# Structural checks


class _Reader:
    """Typed access to a TOML table, with errors that name the file and key."""

    def __init__(self, path: Path, table: dict, prefix: str = ""):
        self.path, self.table, self.prefix = path, table, prefix
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}{name}"

    def error(self, name: str, reason: str) -> ScenarioError:
        return ScenarioError(self.path, self.key(name), reason)

    def has(self, name: str) -> bool:
        return name in self.table

    def _get(self, name, required):
        self.used.add(name)
        if name not in self.table:
            if required:
                raise self.error(name, "missing (required)")
            return None
        return self.table[name]

    def string(self, name, required=True, default=None, choices=None) -> Optional[str]:
        value = self._get(name, required)
        if value is None:
            return default
        if not isinstance(value, str):
            raise self.error(name, f"expected a string, got {_type(value)} {value!r}")
        if choices is not None and value not in choices:
            raise self.error(name, f"{value!r} is not one of {', '.join(map(repr, choices))}")
        return value

    def number(self, name, required=True, default=None, unit="", positive=False,
               non_negative=False) -> Optional[float]:
        value = self._get(name, required)
        if value is None:
            return default
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(name, f"expected a number{f' [{unit}]' if unit else ''}, "
                                   f"got {_type(value)} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(name, f"{value!r} is not a finite number")
        if positive and value <= 0:
            raise self.error(name, f"{value!r}{f' {unit}' if unit else ''} must be positive")
        if non_negative and value < 0:
            raise self.error(name, f"{value!r}{f' {unit}' if unit else ''} must not be negative")
        return value

    def sub(self, name, required=False) -> Optional["_Reader"]:
        value = self._get(name, required)
        if value is None:
            return None
        if not isinstance(value, dict):
            raise self.error(name, f"expected a table, got {_type(value)} {value!r}")
        return _Reader(self.path, value, f"{self.key(name)}.")

    def list_of(self, name, kind, required=False) -> list:
        value = self._get(name, required)
        if value is None:
            return []
        if not isinstance(value, list) or not all(isinstance(v, kind) for v in value):
            raise self.error(name, f"expected a list of {kind.__name__}"
                                   + ("s" if kind is not dict else " tables")
                                   + f", got {value!r}")
        return value

    def finish(self, allowed: Optional[set] = None) -> None:
        """Refuse every key that was not read (or not in ``allowed``)."""
        allowed = self.used if allowed is None else allowed
        unknown = [k for k in self.table if k not in allowed]
        if unknown:
            raise self.error(unknown[0], "unknown key (expected one of: "
                             + ", ".join(sorted(allowed)) + ")")


def _type(value) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a table"}.get(type(value), type(value).__name__)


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


# ---------------------------------------------------------------------------
# Limits on the work a scenario may ask for, refused before anything runs.
# Measured (benchmarks/bench_cosim.py, the paper scenario on this 2-core
# machine): about 0.1 ms of wall time per base step with the four FMUs, and
# 8 bytes per recorded value (a row of the paper scenario holds time and 22
# signals: 0.18 kB in memory and 0.35 kB of CSV).
MAX_BASE_STEPS = 10_000_000
"""At most this many base steps per run: about 20 minutes of wall time."""
MAX_RECORDED_ROWS = 1_000_000
"""At most this many recorded rows: about 0.2 GB in memory and 0.35 GB of CSV."""
TIME_RESOLUTION = 1e-6
"""The run's times must be resolved to this fraction of the base step: the
spacing of doubles (``math.ulp``) at ``start_time`` and ``stop_time`` at most
``TIME_RESOLUTION`` base steps.  Measured (the paper scenario over 2 s,
shifted to start at t0): h moves from the t0 = 0 run by 3e-6 ft at 1e7 s,
1e-4 ft at 1e9 s, 0.12 ft at 1e12 s; at 1e15 s doubles are 0.125 s apart and
a 0.01 s step cannot be told from no step (the plant then left its alpha
envelope).  With a base step of 0.01 s the bound is 2**26 s = 6.7e7 s."""

# Scenario spellings of FMU parameters whose FMU names are easy to confuse:
# the SMC's perturbation bounds rho_0, rho_1, rho_2 of eq. (16) (InnerLoop)
# beside the air density rho0 (every FMU with a vehicle model).  A scenario
# writes smc_rho0; the FMU's own spelling is refused with a hint.
PARAMETER_ALIASES = {
    "inner": {"smc_rho0": "rho_0", "smc_rho1": "rho_1", "smc_rho2": "rho_2"},
}


def _refused_spelling(comp: Optional[str], pname: str) -> Optional[str]:
    """The scenario spelling to use instead of ``pname`` (an FMU name that has an alias)."""
    tables = [PARAMETER_ALIASES.get(comp, {})] if comp else list(PARAMETER_ALIASES.values())
    for table in tables:
        for alias, fmu_name in table.items():
            if pname == fmu_name:
                return alias
    return None


def fmu_parameter_name(comp: str, pname: str) -> str:
    """The FMU's variable name for the scenario spelling ``pname`` of component ``comp``."""
    return PARAMETER_ALIASES.get(comp, {}).get(pname, pname)


def scenario_parameter_name(comp: str, fmu_name: str) -> str:
    """The scenario spelling of the FMU variable ``fmu_name`` of ``comp`` (inverse of the above)."""
    return _refused_spelling(comp, fmu_name) or fmu_name


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read and check a scenario file on its own (no FMU needed).

    Raises
    ------
    ScenarioError
        Naming the file, the key and the reason.
    """
    path = scenario_path(name_or_path)
    r = _Reader(path, _read_toml(path))
    name, description, start, stop, output_interval, algorithm = _read_header(r)
    steps, reasons = _read_steps(r, start, stop, output_interval)
    parameters = _read_parameters(r)
    vehicle = _read_vehicle(r)
    commands = _read_commands(r, parameters)
    events, seed = _read_events(r, steps, start, stop)
    record = _read_record(r)
    criteria = _read_criteria(r, start, stop, output_interval, events)
    r.finish()
    return Scenario(path=path, name=name, description=description, start_time=start,
                    stop_time=stop, output_interval=output_interval, algorithm=algorithm,
                    steps=steps, step_reasons=reasons, parameters=parameters, vehicle=vehicle,
                    record=tuple(dict.fromkeys(record)), criteria=tuple(criteria),
                    commands=commands, events=events, seed=seed)


def _read_toml(path: Path) -> dict:
    """The scenario file's TOML table (:func:`read_toml_file`)."""
    return read_toml_file(path, "scenario", list_scenarios)[1]


def read_toml_file(path: Path, kind: str, known) -> tuple[str, dict]:
    """(text, TOML table) of a scenario or campaign file.

    A missing, unreadable, non-UTF-8 or invalid file, or a folder, is refused
    with one :class:`ScenarioError`; a missing one lists the known files
    (``known()``: their paths) of that ``kind``.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        names = ", ".join(p.stem for p in known()) or "none"
        raise ScenarioError(path, "", f"no such {kind} file ({kind}s: {names})") from None
    except IsADirectoryError:
        raise ScenarioError(path, "", f"is a folder, not a {kind} file") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(path, "", f"not UTF-8 text (byte {exc.start}: "
                                      f"{exc.object[exc.start:exc.start + 1]!r}); TOML files "
                                      "are UTF-8") from None
    except OSError as exc:
        raise ScenarioError(path, "", f"cannot be read: {exc.strerror or exc}") from None
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, "", f"not valid TOML: {exc}") from None


def read_name_and_description(r: "_Reader") -> tuple[str, str]:
    """``name`` (it names the results folder, so it must equal the file name) and
    ``description`` of a scenario or campaign file."""
    name = r.string("name")
    if not _NAME.match(name):
        raise r.error("name", f"{name!r}: use letters, digits, '_', '-', '.' (it names the "
                              "results folder)")
    if name != r.path.stem:
        raise r.error("name", f"{name!r} must equal the file name {r.path.stem!r}")
    return name, r.string("description")


def _read_header(r: "_Reader"):
    """name, description, start_time, stop_time, output_interval, algorithm."""
    name, description = read_name_and_description(r)
    start = r.number("start_time", required=False, default=0.0, unit="s")
    stop = r.number("stop_time", unit="s")
    if stop <= start:
        raise r.error("stop_time", f"{stop:g} s must be after start_time {start:g} s")
    output_interval = r.number("output_interval", unit="s", positive=True)
    algorithm = r.string("algorithm", required=False, default=GAUSS_SEIDEL, choices=ALGORITHMS)
    return name, description, start, stop, output_interval, algorithm


def _read_steps(r: "_Reader", start: float, stop: float, output_interval: float):
    """Every component's communication step [s] (``[steps]`` over the system's defaults).

    The steps must share a base step (:func:`cosim.master.base_step`) and
    divide the run (the master's own check), the output interval must be a
    multiple of the base step dividing the run, and the run must stay within
    :data:`MAX_BASE_STEPS` and :data:`MAX_RECORDED_ROWS`.
    """
    path = r.path
    steps = {c.name: c.step_size for c in system.COMPONENTS}
    reasons = {c.name: "default of cosim/system.py" for c in system.COMPONENTS}
    sr = r.sub("steps")
    if sr is not None:
        for comp in sr.table:
            if comp not in steps:
                raise sr.error(comp, f"no FMU {comp!r} in the system (components: "
                                     f"{', '.join(steps)})")
            steps[comp] = sr.number(comp, unit="s", positive=True)
            reasons[comp] = "set in the scenario"
        sr.finish()
    try:
        base, _ = base_step(steps)
    except ConfigurationError as exc:
        raise ScenarioError(path, "steps", str(exc)) from None
    duration = to_fraction(stop) - to_fraction(start)
    for comp, step in steps.items():
        try:   # the master's definition of "the step divides the run"
            ticks(duration, to_fraction(step), "the duration stop_time - start_time",
                   f"{comp}'s step")
        except ConfigurationError as exc:
            raise ScenarioError(path, f"steps.{comp}", f"{exc} (it must divide the run "
                                                       "into whole steps)") from None
    try:
        ticks(to_fraction(output_interval), base, "output_interval",
               "the base step (gcd of the steps)")
    except ConfigurationError as exc:
        raise r.error("output_interval", str(exc)) from None
    if (duration / to_fraction(output_interval)).denominator != 1:
        raise r.error("output_interval", f"{output_interval:g} s does not divide the duration "
                                         f"{float(duration):g} s")
    n_base = duration / base
    if n_base > MAX_BASE_STEPS:
        raise r.error("stop_time", f"the run from {start:g} s to {stop:g} s is {float(n_base):.3g} "
                                   f"base steps of {float(base):g} s, above the limit of "
                                   f"{MAX_BASE_STEPS:.0e} (about 0.1 ms each, the limit is "
                                   "about 20 minutes of wall time; docs/cosimulation.md): "
                                   "shorten the run or lengthen the steps")
    _check_time_resolution(r, start, stop, float(base))
    n_rows = duration / to_fraction(output_interval) + 1
    if n_rows > MAX_RECORDED_ROWS:
        raise r.error("output_interval", f"{output_interval:g} s over {float(duration):g} s "
                                         f"records {float(n_rows):.3g} rows, above the limit of "
                                         f"{MAX_RECORDED_ROWS:.0e} (about 0.2 GB in memory, "
                                         "0.35 GB of CSV; docs/cosimulation.md): lengthen it")
    return steps, reasons


def _check_time_resolution(r: "_Reader", start: float, stop: float, base: float) -> None:
    """Refuse a run whose times doubles cannot resolve to :data:`TIME_RESOLUTION` of
    the base step (the FMUs would step with wrong step lengths)."""
    fine = base * TIME_RESOLUTION
    limit = 2.0 ** (math.floor(math.log2(fine)) + 53)   # |t| below it: ulp(t) <= fine
    for key, value in (("start_time", start), ("stop_time", stop)):
        spacing = math.ulp(value)
        if spacing > fine:
            raise r.error(key, f"{value:g} s: doubles near it are {spacing:.3g} s apart, more "
                               f"than {TIME_RESOLUTION:g} of the base step {base:g} s, so the "
                               "steps' times and lengths cannot be represented: keep "
                               f"|start_time| and |stop_time| below {limit:.3g} s "
                               "(docs/cosimulation.md)")


def _read_parameters(r: "_Reader") -> dict[str, dict[str, object]]:
    """``[parameters.<component>]``: FMU names (aliases mapped, see :data:`PARAMETER_ALIASES`)."""
    parameters: dict[str, dict[str, object]] = {c.name: {} for c in system.COMPONENTS}
    pr = r.sub("parameters")
    if pr is None:
        return parameters
    for comp in pr.table:
        if comp not in parameters:
            raise pr.error(comp, f"no FMU {comp!r} in the system (components: "
                                 f"{', '.join(parameters)})")
        table = pr.sub(comp)
        for pname, value in table.table.items():
            instead = _refused_spelling(comp, pname)
            if instead is not None:
                raise table.error(pname, f"write {instead} (the FMU's {pname}): {pname} is too "
                                         "easily taken for the air density rho0")
            if isinstance(value, (dict, list)) or not isinstance(value, (bool, int, float)):
                raise table.error(pname, f"expected a number or a boolean, got "
                                         f"{_type(value)} {value!r}")
            if isinstance(value, float) and not math.isfinite(value):
                raise table.error(pname, f"{value!r} is not a finite number")
            parameters[comp][fmu_parameter_name(comp, pname)] = value
    pr.finish()
    return parameters


def _read_vehicle(r: "_Reader") -> dict[str, object]:
    """``[vehicle]``: values set on every FMU that declares the name."""
    vehicle: dict[str, object] = {}
    vt = r.sub("vehicle")
    if vt is None:
        return vehicle
    for pname, value in vt.table.items():
        instead = _refused_spelling(None, pname)
        if instead is not None:
            raise vt.error(pname, f"{pname} is the SMC's perturbation bound, not a vehicle "
                                  f"parameter: write [parameters.inner] {instead}; the air "
                                  "density is rho0")
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise vt.error(pname, f"expected a finite number, got {_type(value)} {value!r}")
        vehicle[pname] = value
    return vehicle


def _read_commands(r: "_Reader", parameters: dict[str, dict[str, object]]) -> dict:
    """``[altitude_command]`` and ``[velocity_command]``, mapped onto CommandGenerator parameters.

    Adds them to ``parameters["command"]``; a parameter also set there is refused.
    """
    commands: dict[str, dict[str, object]] = {}
    command_params: dict[str, tuple[str, object]] = {}   # parameter -> (key, value)
    ar = r.sub("altitude_command")
    if ar is not None:
        shape = ar.string("shape", choices=tuple(SHAPES))
        command_params["h_shape"] = (ar.key("shape"), SHAPES[shape])
        for key, (pname, unit, shapes) in ALTITUDE_KEYS.items():
            if not ar.has(key):
                continue
            if shape not in shapes:
                raise ar.error(key, f"does not apply to shape {shape!r} "
                                    f"(it applies to: {', '.join(shapes)})")
            if key == "start":
                value = START[ar.string(key, choices=tuple(START))]
            else:
                value = ar.number(key, unit=unit)
            if key == "filter_start_altitude":
                command_params["filter_starts_at_command"] = (ar.key(key), False)
            command_params[pname] = (ar.key(key), value)
        ar.finish(allowed={"shape"} | set(ALTITUDE_KEYS))
        commands["altitude"] = {k: v for k, v in ar.table.items()}
    vr = r.sub("velocity_command")
    if vr is not None:
        for key, (pname, unit) in VELOCITY_KEYS.items():
            if vr.has(key):
                command_params[pname] = (vr.key(key), vr.number(key, unit=unit))
        vr.finish(allowed=set(VELOCITY_KEYS))
        commands["velocity"] = {k: v for k, v in vr.table.items()}
    for pname, (key, value) in command_params.items():
        if pname in parameters["command"]:
            raise ScenarioError(r.path, f"parameters.command.{pname}",
                                f"also set by {key}; set it in one place")
        parameters["command"][pname] = value
    return commands


def _read_record(r: "_Reader") -> list[str]:
    """``record``: extra ``component.variable`` columns."""
    record = r.list_of("record", str)
    for i, column in enumerate(record):
        _check_column(r, f"record[{i}]", column)
    return record


def _read_events(r: "_Reader", steps: dict, start: float, stop: float):
    """``seed`` and ``[[events]]`` (:mod:`cosim.events`); (events, seed)."""
    try:
        seed = _events.parse_seed(r._get("seed", False))
        return _events.parse(r.list_of("events", dict), steps, start, stop, seed), seed
    except _events.EventError as exc:
        raise ScenarioError(r.path, exc.key, exc.reason) from None


def _read_criteria(r: "_Reader", start: float, stop: float, output_interval: float,
                   events=()) -> list[Criterion]:
    """``[[criteria]]``, each checked on its own (names unique); a window may be
    taken from an event (``after_event``, :func:`cosim.events.criteria_windows`)."""
    try:
        tables = _events.criteria_windows(r.list_of("criteria", dict), events)
    except _events.EventError as exc:
        raise ScenarioError(r.path, exc.key, exc.reason) from None
    criteria = [_criterion(_Reader(r.path, table, f"criteria[{i}]."), start, stop, output_interval)
                for i, table in enumerate(tables)]
    names = [c.name for c in criteria]
    for n in names:
        if names.count(n) > 1:
            raise ScenarioError(r.path, "criteria", f"two criteria are named {n!r}")
    return criteria


def _check_column(r: _Reader, key: str, column: str) -> None:
    comp, dot, var = column.partition(".")
    if not dot or not var:
        raise ScenarioError(r.path, key, f"{column!r}: expected 'component.variable'")
    if comp not in {c.name for c in system.COMPONENTS}:
        raise ScenarioError(r.path, key, f"{column!r}: no FMU {comp!r} in the system "
                                         f"(components: {', '.join(c.name for c in system.COMPONENTS)})")


CRITERION_KEYS = ("name", "metric", "signal", "reference", "after", "before", "at_most",
                  "at_least", "why")


def _criterion(cr: _Reader, start: float, stop: float, output_interval: float) -> Criterion:
    cr.finish(allowed=set(CRITERION_KEYS))   # a misspelled key first, before "missing" errors
    name = cr.string("name")
    metric = cr.string("metric", choices=tuple(METRICS))
    signal = cr.string("signal")
    _check_column(cr, cr.key("signal"), signal)
    reference = cr.string("reference", required=metric in _NEEDS_REFERENCE)
    if reference is not None:
        if metric not in _NEEDS_REFERENCE:
            raise cr.error("reference", f"metric {metric!r} takes no reference")
        _check_column(cr, cr.key("reference"), reference)
    after = cr.number("after", required=False, default=start, unit="s")
    before = cr.number("before", required=False, default=None, unit="s")
    if not start <= after <= stop:
        raise cr.error("after", f"{after:g} s is outside the run [{start:g}, {stop:g}] s")
    if before is not None and not after < before <= stop:
        raise cr.error("before", f"{before:g} s must be in ({after:g}, {stop:g}] s")
    first = _first_sample(start, output_interval, after)
    if first > (stop if before is None else before) + WINDOW_TOLERANCE:
        raise cr.error("before" if before is not None else "after",
                       f"the window [{after:g}, {stop if before is None else before:g}] s holds "
                       f"no recorded sample (samples every output_interval = "
                       f"{output_interval:g} s from {start:g} s; the first in it would be at "
                       f"{first:g} s)")
    at_most = cr.number("at_most", required=False)
    at_least = cr.number("at_least", required=False)
    if at_most is None and at_least is None:
        raise cr.error("at_most", "give at_most, at_least or both (the bounds of the metric)")
    if at_most is not None and at_least is not None and at_least > at_most:
        raise cr.error("at_least", f"{at_least:g} is above at_most {at_most:g}")
    cr.string("why", required=False)   # free text for the reader of the file
    return Criterion(name, metric, signal, reference, after, before, at_most, at_least)


# A sample at t belongs to a window [after, before] when after - tol <= t <= before + tol
# (cosim.results.metric_value uses the same tolerance).
WINDOW_TOLERANCE = 1e-9


def _first_sample(start: float, output_interval: float, after: float) -> float:
    """The first recorded time t0 + k output_interval at or after ``after`` [s]."""
    k = math.ceil((after - WINDOW_TOLERANCE - start) / output_interval - 1e-12)
    return start + max(k, 0) * output_interval


# ---------------------------------------------------------------------------
# Checks against the built FMUs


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
    for comp, values in resolve_vehicle(scenario, infos).items():
        info = infos[comp]
        for pname, value in values.items():
            key = _parameter_key(scenario, comp, pname)
            v = info.variables.get(pname)
            if v is None:
                params = ", ".join(sorted(scenario_parameter_name(comp, n)
                                             for n in info.names("parameter")))
                raise ScenarioError(path, key, f"{info.model_name} has no parameter {pname!r} "
                                               f"(its parameters: {params})")
            if v.causality != "parameter":
                raise ScenarioError(path, key, f"{info.model_name}.{pname} is {v.causality}, "
                                               "not a parameter")
            if v.type == "Boolean":
                if not isinstance(value, bool):
                    raise ScenarioError(path, key, f"{info.model_name}.{pname} is Boolean: "
                                                   f"expected true or false, got {value!r}")
            elif v.type in ("Integer", "Enumeration"):
                if isinstance(value, bool) or not isinstance(value, int):
                    raise ScenarioError(path, key, f"{info.model_name}.{pname} is Integer: "
                                                   f"expected an integer, got {value!r}")
            elif v.type == "Real":
                if isinstance(value, bool):
                    raise ScenarioError(path, key, f"{info.model_name}.{pname} is Real "
                                                   f"[{v.unit}]: expected a number, got {value!r}")
            else:
                raise ScenarioError(path, key, f"{info.model_name}.{pname} is {v.type}; "
                                               "only numbers and booleans can be set")
            if not isinstance(value, bool):
                unit = f" {v.unit}" if v.unit else ""
                if v.minimum is not None and value < v.minimum:
                    if 0.0 < v.minimum < 1e-300:   # the FMU's way of saying "> 0"
                        raise ScenarioError(path, key, f"{value!r}{unit}: {info.model_name}."
                                                       f"{pname} must be positive (> 0; its "
                                                       f"declared minimum is {v.minimum:g})")
                    raise ScenarioError(path, key, f"{value!r}{unit} is below the minimum "
                                                   f"{v.minimum:g} of {info.model_name}.{pname}")
                if v.maximum is not None and value > v.maximum:
                    raise ScenarioError(path, key, f"{value!r}{unit} is above the maximum "
                                                   f"{v.maximum:g} of {info.model_name}.{pname}")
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


def resolve_vehicle(scenario: Scenario, infos: Mapping) -> dict[str, dict[str, object]]:
    """Per-component parameters with ``[vehicle]`` applied to every FMU that declares the name.

    Raises
    ------
    ScenarioError
        For a ``[vehicle]`` name no FMU declares, or one also set under
        ``[parameters.<component>]``.
    """
    merged = {comp: dict(values) for comp, values in scenario.parameters.items()}
    for pname, value in scenario.vehicle.items():
        carriers = [comp for comp, info in infos.items()
                    if pname in info.variables and info.variables[pname].causality == "parameter"]
        if not carriers:
            raise ScenarioError(scenario.path, f"vehicle.{pname}",
                                "no FMU of the system has a parameter of this name")
        for comp in carriers:
            if pname in merged[comp]:
                raise ScenarioError(scenario.path, f"parameters.{comp}.{pname}",
                                    f"also set by vehicle.{pname}; set it in one place")
            merged[comp][pname] = value
    return merged


def model_mismatches(parameters: Mapping[str, Mapping[str, object]], infos: Mapping) -> list[str]:
    """Parameters the plant and a controller both declare but hold different values of.

    A controller's internal model then differs from the plant it controls: a
    legitimate robustness study, reported so it is never an accident.
    """
    notes = []
    plant = infos["plant"]
    for comp, info in infos.items():
        if comp == "plant":
            continue
        for name, v in info.variables.items():
            pv = plant.variables.get(name)
            if v.causality != "parameter" or pv is None or pv.causality != "parameter":
                continue
            mine = parameters.get(comp, {}).get(name, v.start)
            theirs = parameters.get("plant", {}).get(name, pv.start)
            if _as_float(mine) != _as_float(theirs):
                notes.append(f"model mismatch: {comp}.{name} = {mine} but plant.{name} = {theirs}")
    return notes


def _as_float(value):
    if isinstance(value, str):
        if value in ("true", "false"):
            return float(value == "true")
        return float(value)
    return float(value)


def _parameter_key(scenario: Scenario, comp: str, pname: str) -> str:
    if comp == "command":
        for key, (p, _, _) in ALTITUDE_KEYS.items():
            if p == pname and key in scenario.commands.get("altitude", {}):
                return f"altitude_command.{key}"
        if pname == "h_shape" and "altitude" in scenario.commands:
            return "altitude_command.shape"
        if pname == "filter_starts_at_command" and "altitude" in scenario.commands:
            return "altitude_command.filter_start_altitude"
        for key, (p, _) in VELOCITY_KEYS.items():
            if p == pname and key in scenario.commands.get("velocity", {}):
                return f"velocity_command.{key}"
    if pname in scenario.vehicle and pname not in scenario.parameters.get(comp, {}):
        return f"vehicle.{pname}"
    return f"parameters.{comp}.{scenario_parameter_name(comp, pname)}"


def _criterion_key(scenario: Scenario, column: str) -> Optional[str]:
    for i, c in enumerate(scenario.criteria):
        if c.signal == column:
            return f"criteria[{i}].signal"
        if c.reference == column:
            return f"criteria[{i}].reference"
    return None

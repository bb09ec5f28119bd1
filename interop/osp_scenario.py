"""A scenario's events as an OSP scenario file, for libcosim beside the SSP.

libcosim (Open Simulation Platform) reads scenario files in JSON or YAML
(``cosim_execution_load_scenario``; format: ``open-simulation-platform.github.io``,
``cse-core/scenario``; parser: libcosim ``src/cosim/scenario_parser.cpp``)::

    {"description": "...",
     "events": [{"time": 60.0, "model": "plant", "variable": "delta_e",
                 "action": "bias", "value": 0.1}, ...],
     "end": 100.0}

Its actions are ``override`` (a fixed value), ``bias`` (added) and
``reset`` (the modifier removed), on an input or parameter (the value the
FMU is given) or an output (the value every connection reads).  Times are
seconds after the scenario is loaded, here before the first step.

Our events (:mod:`study.events`) map as follows:

* ``bias`` and ``override`` on a connection: the same action on the
  receiving FMU's input (an input modifier acts on this one connection, as
  ours does), and ``reset`` at ``until``;
* a parameter event: ``override`` with the value it sets (a relative one
  resolved against the starting value), and at ``until`` ``override`` with
  the starting value (``reset`` would only stop libcosim setting it);
* ``gain``, ``stuck``, ``delay`` and ``noise`` have no libcosim action and
  are left out, as is every event after the first on one variable (libcosim
  keeps one modifier per variable): :func:`osp_scenario` lists each one left
  out with the reason, and ``python build.py osp-scenario`` prints them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, Sequence

from study.events import ConnectionEvent, Event, target_value

MAPPED = ("bias", "override")


def osp_scenario(events: Sequence[Event], stop_time: float, description: str,
                 start: Callable[[str, str], float]) -> tuple[dict, list[str]]:
    """The OSP scenario document of ``events`` and the events left out.

    Parameters
    ----------
    events : sequence of study.events events
    stop_time : float
        [s] the scenario's ``end``.
    description : str
    start : callable(component, parameter) -> float
        The value a parameter starts the run with (relative events, ``until``).

    Returns
    -------
    document : dict
        JSON-serializable; events sorted by time (file order among equal times).
    left_out : list of str
        One line per event that libcosim cannot apply: name and reason.
    """
    out, left_out = [], []
    modified: dict[tuple[str, str], str] = {}
    for e in events:
        if isinstance(e, ConnectionEvent):
            model, variable = e.connection.target, e.connection.target_variable
            if e.action not in MAPPED:
                left_out.append(f"event {e.name!r} ({e.describe()}): libcosim's scenario "
                                f"actions are override, bias and reset; it has no {e.action}")
                continue
        else:
            model, variable = e.component, e.parameter
        if (model, variable) in modified:
            left_out.append(f"event {e.name!r} ({e.describe()}): {model}.{variable} is already "
                            f"modified by event {modified[(model, variable)]!r} (libcosim keeps "
                            "one modifier per variable)")
            continue
        modified[(model, variable)] = e.name
        where = {"model": model, "variable": variable}
        if isinstance(e, ConnectionEvent):
            out.append({"time": e.time, **where, "action": e.action, "value": e.value})
            if e.until is not None:
                out.append({"time": e.until, **where, "action": "reset"})
        else:
            base = start(e.component, e.parameter)
            out.append({"time": e.time, **where, "action": "override",
                        "value": target_value(e, base)})
            if e.until is not None:
                out.append({"time": e.until, **where, "action": "override", "value": base})
    out.sort(key=lambda event: event["time"])
    return {"description": description, "events": out, "end": stop_time}, left_out


def write_osp_scenario(path: Path, events: Sequence[Event], stop_time: float, description: str,
                       start: Callable[[str, str], float]) -> list[str]:
    """Write :func:`osp_scenario` as JSON to ``path``; return the events left out."""
    document, left_out = osp_scenario(events, stop_time, description, start)
    Path(path).write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    return left_out


def scenario_path(ssp: Path, scenario_name: str) -> Path:
    """``<ssp folder>/<scenario>.osp-scenario.json``: beside the SSP it is run with."""
    return Path(ssp).parent / f"{scenario_name}.osp-scenario.json"


def for_scenario(scenario, infos, ssp: Path) -> tuple[Path, list[str]]:
    """Write the OSP scenario file of a checked :class:`study.scenario.Scenario` beside ``ssp``.

    ``infos``: the components' :class:`cosim.instance.ModelInfo` (starting
    values of parameters).  Returns the file and the events left out.
    """
    from study.events import start_value
    from study.scenario import resolve_vehicle

    parameters = resolve_vehicle(scenario, infos)
    path = scenario_path(ssp, scenario.name)
    left_out = write_osp_scenario(path, scenario.events, scenario.stop_time,
                                  scenario.description,
                                  lambda comp, name: start_value(comp, name, parameters, infos))
    return path, left_out

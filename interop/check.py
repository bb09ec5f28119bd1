"""``python build.py check``: do our FMUs and the SSP work in other FMI tools?

Each check returns a list of problems (strings; empty means it passed), in
the style of :func:`fmpy.validation.validate_fmu`, so tests and the command
line use the same functions.  Per FMU:

* :func:`metadata_problems` -- ``validate_fmu`` plus what this project
  promises on top (description, units, ranges, DefaultExperiment, output
  dependencies, outputs ``initial="calculated"``, ``needsExecutionTool="false"``,
  FMU state, ``resources/requirements.txt``);
* :func:`state_problems` -- ``fmi2GetFMUstate``/``SetFMUstate`` and
  serialization round trips continue bit-identically;
* :func:`import_problems` -- what the FMU imports at run time (measured in
  a fresh interpreter) and could import (its bundled sources), against its
  ``requirements.txt``; scipy is flagged (``docs/interop.md``);
* :func:`run_fmpy`, :func:`run_libcosim`, :func:`run_ecos` -- the FMU alone,
  inputs at their start values, in three importers.

For the set: :func:`bundle_problems` (unique module names, identical copies
of shared packages).  For the SSP: :func:`check_ssp` (fmpy.ssp reads it,
libcosim and ecos run it; the form written for OMSimulator has no
annotation inside a component, and runs in OMSimulator where it is on the
PATH: :func:`omsimulator_vs_master`).

The checks live in one module per subject: :mod:`interop.fmu_archive` (what
an FMU holds and imports), :mod:`interop.fmu_runs` (an FMU run alone),
:mod:`interop.closed_loop` (the SSP in libcosim and ecos against our
master), :mod:`interop.omsimulator`; this module gathers them into the
table of ``python build.py check``, and their names are importable from here.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from interop.closed_loop import (COMPARED, ECOS_TOLERANCE, EQUAL_STEP_TOLERANCE,
                                 ecos_vs_master, libcosim_hand_over, libcosim_vs_master,
                                 master_run, max_differences, read_back_problems)
from interop.fmu_archive import (bundle_problems, default_step, import_problems,
                                 metadata_problems, module_name, requirements, runtime_imports,
                                 static_imports)
from interop.fmu_runs import run_ecos, run_fmpy, run_libcosim, state_problems
from interop.omsimulator import (OMSIMULATOR, OMSIMULATOR_TOLERANCE, omsimulator_form_problems,
                                 omsimulator_vs_master, read_omsimulator_csv, run_omsimulator)

__all__ = [   # this module's names and the checks it gathers, as the callers know them
    "COMPARED", "ECOS_TOLERANCE", "EQUAL_STEP_TOLERANCE", "OMSIMULATOR", "OMSIMULATOR_TOLERANCE",
    "FmuReport", "bundle_problems", "check_fmu", "check_ssp", "default_step", "ecos_vs_master",
    "format_table", "import_problems", "libcosim_hand_over", "libcosim_vs_master", "main_check",
    "master_run", "max_differences", "metadata_problems", "module_name",
    "omsimulator_form_problems", "omsimulator_vs_master", "read_back_problems",
    "read_omsimulator_csv", "requirements", "run_ecos", "run_fmpy", "run_libcosim",
    "run_omsimulator", "runtime_imports", "state_problems", "static_imports",
]


@dataclass
class FmuReport:
    """Everything ``check`` found about one FMU (or the SSP)."""

    name: str
    problems: list[str] = field(default_factory=list)
    importers: dict[str, list[str]] = field(default_factory=dict)  # importer -> its problems
    figures: dict[str, dict[str, float]] = field(default_factory=dict)  # measured differences
    notes: list[str] = field(default_factory=list)   # what was not checked, and why

    def cell(self, importer: str) -> str:
        if importer not in self.importers:
            return "-"
        return "yes" if not self.importers[importer] else "NO"

    @property
    def ok(self) -> bool:
        return not self.problems and not any(self.importers.values())


def check_fmu(fmu: Path, ecos_runs: int = 3) -> FmuReport:
    """All single-FMU checks of one FMU."""
    fmu = Path(fmu)
    report = FmuReport(fmu.stem)
    report.problems += metadata_problems(fmu)
    if report.problems:
        return report
    report.problems += state_problems(fmu)
    report.problems += import_problems(fmu)
    report.importers["fmpy"] = run_fmpy(fmu)
    report.importers["libcosim"] = run_libcosim(fmu)
    report.importers["ecos"] = run_ecos(fmu, runs=ecos_runs)
    return report


def format_table(reports: list[FmuReport]) -> str:
    """The check table: FMU, number of problems, runs in fmpy / libcosim / ecos /
    OMSimulator ("-": not run there)."""
    importers = ("fmpy", "libcosim", "ecos", OMSIMULATOR)
    header = ("FMU", "problems", *importers)
    rows = [(r.name, str(len(r.problems)), *(r.cell(i) for i in importers)) for r in reports]
    widths = [max(len(row[i]) for row in (header, *rows)) for i in range(len(header))]
    line = lambda row: "  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip()
    out = [line(header), line(tuple("-" * w for w in widths)), *map(line, rows)]
    details = []
    for r in reports:
        for p in r.problems:
            details.append(f"  {r.name}: {p}")
        for importer, problems in r.importers.items():
            for p in problems:
                details.append(f"  {r.name} [{importer}]: {p}")
    if details:
        out += ["", "Problems:", *details]
    return "\n".join(out)



def check_ssp(ssp: Path, horizon: float = 2.0, ecos_runs: int = 3) -> FmuReport:
    """fmpy.ssp reads the SSP; libcosim runs it at equal steps and at each FMU's
    own step and matches our master's Jacobi mode (with libcosim's hand-over
    convention, :func:`libcosim_hand_over`) to round-off; ecos runs it
    ``ecos_runs`` times and matches our plain Jacobi mode.  All at the SSP's
    parameter values (the build's: the paper scenario's)."""
    from interop import ssp as ssp_mod

    ssp = Path(ssp)
    report = FmuReport(ssp.name)
    report.importers["fmpy"] = read_back_problems(ssp)
    base, steps = ssp_mod.read_step_sizes(ssp)
    try:
        equal = {name: base for name in steps}
        problems = []
        for label, steps_, hand_over, bounds in (
                ("equal steps", equal, "libcosim", EQUAL_STEP_TOLERANCE),
                ("own steps, libcosim's hand-over", None, "libcosim", EQUAL_STEP_TOLERANCE),
                ("own steps, plain Jacobi", None, "jacobi", None)):
            diffs = libcosim_vs_master(ssp, horizon, steps_, hand_over)
            report.figures[f"libcosim vs master Jacobi, {label}"] = diffs
            if bounds is not None:   # the plain-Jacobi figure is what the convention changes
                problems += [f"{label}: max |libcosim - master Jacobi| of {n} = {d:.3g} > "
                             f"{bounds[n]:.3g}" for n, d in diffs.items() if not d <= bounds[n]]
        report.importers["libcosim"] = problems
    except Exception as exc:
        report.importers["libcosim"] = [f"libcosim: {type(exc).__name__}: {exc}"]
    ecos = run_ecos(ssp, runs=max(ecos_runs - 1, 0), steps=int(round(horizon / base)), step=base,
                    extra_args=("--parameterSet", "default"))
    if not ecos:
        problems, diffs = ecos_vs_master(ssp, horizon)
        report.figures["ecos vs master Jacobi, own steps"] = diffs
        ecos = problems + [f"max |ecos - master Jacobi| of {n} = {d:.3g} > {ECOS_TOLERANCE:.3g}"
                           for n, d in diffs.items() if not d <= ECOS_TOLERANCE]
    report.importers["ecos"] = ecos
    _check_omsimulator_form(ssp, horizon, report)
    return report



def _check_omsimulator_form(ssp: Path, horizon: float, report: "FmuReport") -> None:
    """Write ``ssp``'s system for OMSimulator (a temporary file), check its form,
    and run it in OMSimulator when the executable is on the PATH."""
    from interop import ssp as ssp_mod

    ssp = Path(ssp)
    with tempfile.TemporaryDirectory() as tmp:
        oms = ssp_mod.write_ssp(Path(tmp) / f"{ssp.stem}.omsimulator.ssp", ssp.parent,
                                step_sizes=ssp_mod.read_step_sizes(ssp)[1],
                                parameters=ssp_mod.read_parameters(ssp), stop_time=horizon,
                                name=ssp_mod.read_system_name(ssp), tool="omsimulator")
        form = omsimulator_form_problems(oms)
        executable = shutil.which(OMSIMULATOR)
        if executable is None:
            report.problems += [f"the SSP for OMSimulator: {p}" for p in form]
            report.notes.append(f"{OMSIMULATOR} is not on the PATH: the SSP written for it "
                                "(python build.py ssp --for omsimulator) was checked for its "
                                "form only, not run")
            return
        problems, diffs = (omsimulator_vs_master(oms, horizon, executable, ssp.parent)
                           if not form else ([], {}))
    report.importers[OMSIMULATOR] = form + problems
    if diffs:
        report.figures["OMSimulator vs master Jacobi, equal steps"] = diffs


def main_check(fmus: list[Path], ssp: Path | None, ecos_runs: int = 3, horizon: float = 2.0,
               out=print) -> bool:
    """``python build.py check``: check every FMU and the SSP (both built by
    the caller; ``ssp`` None when it could not be written), print the table.

    Returns
    -------
    bool
        Every check passed (the CLI's exit code is 0 then, 1 otherwise).
    """
    reports = [check_fmu(f, ecos_runs=ecos_runs) for f in fmus]
    for report in reports:
        report.problems += bundle_problems(fmus).get(report.name, [])
    if ssp is None:
        missing = FmuReport("system SSP")
        missing.problems.append("not written: not every FMU of study/system.py is built yet")
        reports.append(missing)
    else:
        reports.append(check_ssp(ssp, horizon=horizon, ecos_runs=ecos_runs))
    out(format_table(reports))
    for r in reports:
        for note in r.notes:
            out(f"  {r.name}: {note}")
    figures = [(r.name, label, diffs) for r in reports for label, diffs in r.figures.items()]
    if figures:
        out(f"\nClosed loop over {horizon:g} s, max |difference| of the plant states:")
        for name, label, diffs in figures:
            out(f"  {label}: " + ", ".join(f"{n.split('.')[1]} {d:.2g}" for n, d in diffs.items()))
    ok = all(r.ok for r in reports)
    out("\ncheck: " + ("all passed" if ok else "FAILED"))
    return ok

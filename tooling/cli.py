"""The project's one command line: every verb of ``python build.py``.

``python build.py --help`` lists the verbs (each registered below by one
``add_*_parser`` function), ``python build.py VERB --help`` explains one;
``build.py`` is a thin entry point over :func:`main`.

Exit codes: 0 success (``run``: every scenario ran to its stop time and met
its criteria); 1 a criterion failed, an FMU error stopped a run or a check
failed (results are written either way); 2 a user's mistake (bad scenario
file, unknown name, missing FMU, a ``--results`` that is not a folder),
reported as one message without a traceback; 130 interrupted with Ctrl-C
(what was computed so far is written).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

DEFAULT_SCENARIO = "paper_square_wave"
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def _err(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)


def _shown(path: Path) -> Path:
    try:
        return Path(path).resolve().relative_to(Path.cwd())
    except ValueError:
        return Path(path)


# ---------------------------------------------------------------------------
# build, check


def add_build_parser(sub) -> None:
    p = sub.add_parser("build", help="build every FMU (and the system SSP) into fmus/",
                       description="Build every FMU into fmus/ with pythonfmu; an FMU whose "
                                   "sources did not change is kept.  Then write "
                                   "fmus/HypersonicClosedLoop.ssp with the paper scenario's "
                                   "parameter values and steps.")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.add_argument("--runtime", choices=("compiled", "python"), default="compiled",
                   help="the FMUs' mathematics: compiled with mypyc from the same Python sources "
                        "and bundled beside them (default; bit-identical results, faster; "
                        "docs/compiled-runtime.md), or the sources interpreted.  Without mypy, "
                        "or when the compile fails, the build says why in one line and builds "
                        "the pure-Python FMUs (exit code 0: they are correct).  Without a C "
                        "compiler the FMUs' binary (C) cannot be built, so "
                        "nothing is: one line, exit code 2; up-to-date FMUs need no compiler")
    p.add_argument("--self-contained", action="store_true",
                   help="also write fmus/self-contained/: each FMU with the CPython that runs it "
                        "(its libpython and the standard-library modules it imports), for machines "
                        "with no Python at all (docs/fmi-notes.md), and their system SSP")
    p.set_defaults(func=cmd_build)


def cmd_build(args) -> int:
    from tooling.build import build_all

    paths = build_all(force=args.force, runtime=args.runtime)
    if args.self_contained:
        from tooling import self_contained

        try:
            self_contained.build_system(paths)
        except self_contained.SelfContainedError as exc:
            _err(f"self-contained FMUs not built: {exc}")
            return EXIT_USAGE
    return EXIT_OK


def add_check_parser(sub) -> None:
    p = sub.add_parser("check", help="validate every FMU and the SSP in fmpy, libcosim and ecos",
                       description="Build if needed, then check every FMU (fmpy validation, "
                                   "metadata, FMU state, runtime imports) and load it in fmpy, "
                                   "libcosim and the native host ecos; read the SSP with "
                                   "fmpy.ssp and run it in libcosim and ecos.  Prints a table; "
                                   "exits 1 when anything fails.")
    p.add_argument("--ecos-runs", type=int, default=3, metavar="N",
                   help="run each FMU N times in ecos: every exit must be clean (default 3)")
    p.add_argument("--horizon", type=float, default=2.0, metavar="SECONDS",
                   help="simulated time of the SSP runs (default 2 s)")
    p.set_defaults(func=cmd_check)


def cmd_check(args) -> int:
    from interop.check import main_check
    from tooling.build import build_all, write_system_ssp

    fmus = build_all(log=lambda *_: None)
    ssp = write_system_ssp(log=lambda *_: None)
    return main_check(fmus, ssp, ecos_runs=args.ecos_runs, horizon=args.horizon)


# ---------------------------------------------------------------------------
# run, list


def add_run_parser(sub) -> None:
    p = sub.add_parser(
        "run", help="co-simulate scenarios and write results/<scenario>/",
        description="Build the FMUs if needed, check every scenario (file, names, ranges, "
                    "limits) before any runs, then co-simulate each and write "
                    "results/<scenario>/ (results.csv, metrics.json, figure*.png, and "
                    "INCOMPLETE when an FMU error stopped it). "
                    f"Without SCENARIO, runs {DEFAULT_SCENARIO}. Exit code 0: all criteria "
                    "hold; 1: a criterion failed or an FMU error stopped a run; 2: a mistake "
                    "in the command or a scenario file; 130: Ctrl-C (stops at once, keeps what "
                    "was computed, runs no further scenario).")
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                   help="scenario name (scenarios/NAME.toml), file name (NAME.toml: in the "
                        "current folder, else in scenarios/) or path to a .toml file")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"),
                   help="override the scenarios' coupling algorithm; results of an "
                        "algorithm other than the scenario's own go to "
                        "<scenario>-<algorithm>/ so they never overwrite its results")
    p.add_argument("--results", type=Path, metavar="DIR",
                   help="write each scenario's results into DIR/<scenario>/ (created if "
                        "needed) instead of results/<scenario>/ in the project folder, which "
                        "is used whatever the current folder")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                   help="run the FMI 2.0 FMUs (fmus/, the default) or their FMI 3.0 "
                        "co-simulation versions (fmus/fmi3/, through fmpy's FMU3Slave); "
                        "FMI 3 results go to <scenario>-fmi3/")
    p.add_argument("--no-build", action="store_true",
                   help="use the FMUs in fmus/ as they are")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)


def add_list_parser(sub) -> None:
    p = sub.add_parser("list", help="list the scenarios with their descriptions",
                       description="List scenarios/*.toml: name, duration, steps, description; "
                                   "then where the build writes the FMUs of each FMI version.")
    p.set_defaults(func=cmd_list)


def cmd_list(args) -> int:
    from study.scenario import ScenarioError, list_scenarios, load_scenario

    paths = list_scenarios()
    if not paths:
        print("no scenarios under scenarios/")
        return EXIT_OK
    width = max(len(p.stem) for p in paths)
    for path in paths:
        try:
            s = load_scenario(path)
        except ScenarioError as exc:
            print(f"{path.stem:<{width}}  (invalid: {exc.reason})")
            continue
        steps = ", ".join(f"{k} {v:g}" for k, v in s.steps.items())
        print(f"{s.name:<{width}}  {s.duration:g} s; steps [s]: {steps}")
        print(f"{'':<{width}}  {s.description}")
    print(f"\nFMUs (python build.py build): {FMU_LOCATIONS}")
    return EXIT_OK


# Where the build writes which FMUs (README.md, "Build").
FMU_LOCATIONS = ("fmus/<Name>.fmu FMI 2.0 co-simulation (HypersonicVehicle also Model Exchange); "
                 "fmus/fmi3/<Name>.fmu FMI 3.0 co-simulation, the same classes "
                 "(run --fmi 3, ssp --fmi 3)")


class _Interrupt:
    """Ctrl-C during a run: the first stops the master at its next progress check
    (about 0.1 s of wall time, outside any FMU call, so it is never reported as an
    FMU failure); a second one interrupts at once."""

    def __init__(self):
        self.requested = False
        self._previous = None

    def __enter__(self):
        self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc):
        signal.signal(signal.SIGINT, self._previous)
        return False

    def _handle(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def check(self) -> None:
        if self.requested:
            raise KeyboardInterrupt


def _results_root(args) -> Path:
    """The folder the results go under, created and checked writable
    (:func:`study.results.check_writable`); a path that is not (and cannot be)
    a writable folder raises NotADirectoryError with one line."""
    from study import results as res

    root = args.results if args.results else res.RESULTS_DIR
    if root.exists() and not root.is_dir():
        raise NotADirectoryError(f"--results {root}: is a file, not a folder")
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise NotADirectoryError(f"--results {root}: cannot create the folder "
                                 f"({exc.strerror or exc})") from None
    try:
        res.check_writable(root)
    except res.ResultsError as exc:
        raise NotADirectoryError(str(exc)) from None
    return root


def cmd_run(args) -> int:
    from study import results as res
    from cosim.timing import ConfigurationError
    from study.runner import FMU_DIR, prepare, run
    from study.scenario import ScenarioError, load_scenario
    from tooling.build import FMI3_DIR

    names = args.scenarios or [DEFAULT_SCENARIO]
    fmu_dir = FMI3_DIR if args.fmi == 3 else FMU_DIR
    try:
        root = _results_root(args)
        scenarios = [load_scenario(n) for n in names]
    except (ScenarioError, NotADirectoryError) as exc:
        _err(str(exc))
        return EXIT_USAGE
    if not args.no_build:
        from tooling.build import build_all
        build_all(log=lambda m: print(m, file=sys.stderr) if not args.quiet else None)
    try:
        setups = [prepare(s, fmu_dir) for s in scenarios]
        for s in scenarios:   # every folder a result goes to, before anything runs
            res.check_writable(res.results_folder(root, s, args.algorithm or s.algorithm, args.fmi))
    except (ScenarioError, res.ResultsError) as exc:
        _err(str(exc))
        return EXIT_USAGE
    code = EXIT_OK
    for setup in setups:
        s = setup.scenario
        algorithm = args.algorithm or s.algorithm

        def log(instance, status, message):
            if status >= 1:  # warnings and worse; the rest stays in the FMU's buffer
                print(f"  [{instance}] {message}", file=sys.stderr)

        print(f"{s.name}: {s.description}", flush=True)
        bar = None if args.quiet else _progress_bar(s)
        with _Interrupt() as interrupt:
            def progress(t, stop, wall):
                interrupt.check()
                if bar is not None:
                    bar.update(min(t, s.stop_time) - s.start_time - bar.n)
            result = None
            try:
                result = run(setup, algorithm=algorithm, progress=progress, log=log,
                             progress_every=0.1)
            except ConfigurationError as exc:   # the scenario checks should have caught it
                _err(f"{s.path}: {exc}")
                return EXIT_USAGE
            finally:
                if bar is not None:
                    if result is not None:   # the rows after the last progress call
                        bar.update(result.simulated_time - bar.n)
                    bar.close()
        interrupted = interrupt.requested
        if interrupted:
            result.complete = False
            result.error = (f"interrupted by the user (Ctrl-C) at t = "
                            f"{s.start_time + result.simulated_time:.6g} s")
        verdicts = res.evaluate(s, result)
        try:
            folder = res.write(s, result, verdicts, res.results_folder(root, s, algorithm, args.fmi),
                               figures=not args.no_figures)
        except res.ResultsError as exc:   # a disk that filled during the run, ...
            _err(f"{exc}: this run's results are not saved (the folder keeps the previous "
                 "run's files, unchanged)")
            return EXIT_FAILED
        except OSError as exc:             # ... or while drawing the figures
            _err(f"{res.results_folder(root, s, algorithm, args.fmi)}: the figures could not be written "
                 f"({exc.strerror or exc}); results.csv and metrics.json are")
            return EXIT_FAILED
        rtf = result.simulated_time / result.wall_time if result.wall_time else float("nan")
        state = "complete" if result.complete else "INCOMPLETE"
        print(f"  {state}: {result.simulated_time:g} s of {s.duration:g} s simulated in "
              f"{result.wall_time:.2f} s wall ({rtf:.0f}x real time), {result.algorithm}")
        if interrupted:
            print(f"  {result.error}; partial results: {_shown(folder)}/")
            return EXIT_INTERRUPTED
        if not result.complete:
            print(f"  error: {result.error}")
            code = EXIT_FAILED
        for v in verdicts:
            unit = "" if v.unit in ("1", "") else f" {v.unit}"
            value = "n/a" if v.value is None else f"{v.value:.6g}{unit}"
            print(f"  [{'pass' if v.passed else 'FAIL'}] {v.criterion.name}: {value}"
                  + ("" if v.passed else f" ({v.reason})"))
            if not v.passed:
                code = EXIT_FAILED
        print(f"  results: {_shown(folder)}/")
    return code


def _progress_bar(scenario):
    """A tqdm bar over the scenario's simulated time [s], on stderr."""
    from tqdm import tqdm

    return tqdm(total=scenario.duration, unit="s", file=sys.stderr, leave=True,
                desc=f"  {scenario.name}", dynamic_ncols=True, mininterval=0.5,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:g} s simulated "
                           "[{elapsed} wall, {rate_fmt}]")


# ---------------------------------------------------------------------------
# docs, figures, convergence, ssp, plot


def add_docs_parser(sub) -> None:
    p = sub.add_parser("docs", help="write the FMU tables and the paper scenario's results "
                                    "into docs/fmus.md, docs/plant.md and README.md",
                       description="Build the FMUs if needed, rewrite the FMU interface "
                                   "tables of docs/fmus.md from the built modelDescriptions and "
                                   "the generated tables of docs/plant.md, run "
                                   "the paper scenario and write its criteria into README.md "
                                   "and its figures into docs/figures/.  Everything is computed "
                                   "before anything is written: a run that stops writes "
                                   "nothing (exit 1).")
    p.add_argument("--check", action="store_true",
                   help="only report whether the generated tables are up to date "
                        "(exit 1 if not); runs nothing")
    p.set_defaults(func=cmd_docs)


def cmd_docs(args) -> int:
    from tooling import doc_tables
    from tooling.build import build_all
    from tooling.docs import (FIGURE_DIR, FMUS, README, DocsError, fmus_text, paper_figures,
                              readme_text, replace_files)

    build_all(log=lambda m: print(m, file=sys.stderr))
    plant_doc = doc_tables.DOC.read_text(encoding="utf-8")
    plant_new = doc_tables.render(plant_doc)
    fmus_old, fmus_new = fmus_text()
    if args.check:
        changed = fmus_new != fmus_old
        print(f"{FMUS.name} FMU tables are " + ("out of date" if changed else "up to date"))
        print(f"{doc_tables.DOC.name} tables are "
              + ("out of date" if plant_new != plant_doc else "up to date"))
        return EXIT_FAILED if changed or plant_new != plant_doc else EXIT_OK
    # Everything is computed before anything is written (a run that stops writes nothing).
    try:
        metrics, figures = paper_figures()
    except DocsError as exc:
        _err(f"docs: {exc}; nothing written")
        return EXIT_FAILED
    readme_old, readme_new = readme_text(metrics)
    contents = {path: data for path, data in figures.items()
                if not path.exists() or path.read_bytes() != data}
    if fmus_new != fmus_old:
        contents[FMUS] = fmus_new.encode("utf-8")
    if plant_new != plant_doc:
        contents[doc_tables.DOC] = plant_new.encode("utf-8")
    if readme_new != readme_old:
        contents[README] = readme_new.encode("utf-8")
    replace_files(contents)
    print(f"paper scenario figures: {len([p for p in contents if p in figures])} of "
          f"{len(figures)} rewritten in {_shown(FIGURE_DIR)}/")
    print(f"{FMUS.name} " + ("rewritten" if FMUS in contents else "already up to date"))
    print(f"{doc_tables.DOC.name} " + ("rewritten" if doc_tables.DOC in contents
                                        else "already up to date"))
    print("README.md " + ("rewritten" if README in contents else "already up to date"))
    return EXIT_OK if metrics["passed"] else EXIT_FAILED


def add_figures_parser(sub) -> None:
    p = sub.add_parser("figures", help="measure the inner-loop study: its figures and tables",
                       description="Recompute every table and figure of "
                                   "docs/inner-loop-study.md from the project's pure functions "
                                   "(no FMU): writes docs/figures/inner_loop_*.png and prints "
                                   "the tables (Markdown) on stdout.  About half a minute.")
    p.set_defaults(func=cmd_figures)


def cmd_figures(args) -> int:
    from tooling import inner_loop_figures

    return inner_loop_figures.main()


def add_convergence_parser(sub) -> None:
    from study.convergence import DESCRIPTION

    p = sub.add_parser("convergence", help="step-size study of a scenario: how the result "
                                           "moves as the communication steps change",
                       description=DESCRIPTION,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", metavar="SCENARIO")
    p.add_argument("--factors", type=float, nargs="+", default=[1.0, 0.5, 0.25],
                   help="multiply the steps by each factor, one run per factor "
                        "(default: 1 0.5 0.25)")
    p.add_argument("--only", nargs="+", metavar="COMPONENT",
                   help="scale only these components' steps (default: all)")
    p.add_argument("--no-plant-max-step", dest="plant_max_step", action="store_false",
                   help="keep the plant's internal RK4 step as the scenario sets it")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"))
    p.add_argument("--stop", type=float, metavar="SECONDS",
                   help="end the runs at this time instead of the scenario's stop time")
    p.add_argument("--compare-algorithms", action="store_true",
                   help="at each factor, print max |Gauss-Seidel - Jacobi| instead")
    p.set_defaults(func=cmd_convergence)


def cmd_convergence(args) -> int:
    from study import convergence
    from cosim.timing import ConfigurationError
    from study.scenario import ScenarioError

    try:
        if args.compare_algorithms:
            return convergence.compare_algorithms(args.scenario, args.factors, args.only,
                                                  args.plant_max_step, args.stop)
        return convergence.report(args.scenario, args.factors, args.only, args.plant_max_step,
                                  args.algorithm, args.stop)
    except (ScenarioError, ConfigurationError) as exc:   # e.g. a --stop the steps do not divide
        _err(str(exc))
        return EXIT_USAGE


def add_ssp_parser(sub) -> None:
    p = sub.add_parser("ssp", help="write an SSP that runs a scenario in other FMI tools",
                       description="Write the closed loop as an SSP 1.0 archive carrying the "
                                   "scenario's parameter values (its commands and overrides, "
                                   "every other parameter at the FMU's start value), its steps "
                                   "(osp:StepSizeHint) and time span (DefaultExperiment), with "
                                   "the built FMUs inside, its system named after the "
                                   "scenario.  The build's "
                                   "fmus/HypersonicClosedLoop.ssp is this for "
                                   f"{DEFAULT_SCENARIO}, for libcosim.  OMSimulator refuses "
                                   "annotations inside a component: --for omsimulator leaves "
                                   "out the step hints (every FMU then steps at the base step) "
                                   "and OMSimulator needs --stopTime (it ignores the "
                                   "DefaultExperiment; docs/interop.md).")
    p.add_argument("scenario", metavar="SCENARIO", nargs="?", default=DEFAULT_SCENARIO)
    p.add_argument("--for", dest="tool", choices=("libcosim", "omsimulator"),
                   default="libcosim",
                   help="the tool it is written for (default libcosim, which ecos reads too)")
    p.add_argument("-o", "--output", type=Path, metavar="FILE",
                   help="the .ssp to write (default: fmus/<scenario>.ssp, "
                        "fmus/<scenario>.omsimulator.ssp with --for omsimulator)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                   help="carry the FMI 2.0 FMUs (default) or their FMI 3.0 co-simulation "
                        "versions (fmus/fmi3/; default output fmus/fmi3/<scenario>.ssp)")
    p.add_argument("--no-build", action="store_true", help="use the FMUs in fmus/ as they are")
    p.set_defaults(func=cmd_ssp)


def cmd_ssp(args) -> int:
    from study.runner import FMU_DIR
    from study.scenario import ScenarioError, load_scenario
    from interop.ssp import write_scenario_ssp
    from tooling.build import FMI3_DIR

    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        _err(str(exc))
        return EXIT_USAGE
    suffix = ".omsimulator.ssp" if args.tool == "omsimulator" else ".ssp"
    fmu_dir = FMI3_DIR if args.fmi == 3 else FMU_DIR
    out = args.output or fmu_dir / f"{scenario.name}{suffix}"
    if out.is_dir():
        _err(f"-o {out}: is a folder; give the .ssp file to write")
        return EXIT_USAGE
    if not args.no_build:
        from tooling.build import build_all
        build_all(log=lambda m: print(m, file=sys.stderr))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        write_scenario_ssp(out, fmu_dir, scenario, tool=args.tool)
    except (ScenarioError, ValueError) as exc:
        _err(str(exc))
        return EXIT_USAGE
    print(f"{scenario.name}: wrote {_shown(out)} for {args.tool}")
    if args.tool == "omsimulator":
        print(f"  run it: OMSimulator --stopTime={scenario.stop_time:g} {_shown(out)}")
    return EXIT_OK


def add_plot_parser(sub) -> None:
    p = sub.add_parser("plot", help="plot a results.csv (ours or any FMI-format CSV)",
                       description="Plot a CSV with a time column (ours, or any that "
                                   "fmpy.util.read_csv reads, e.g. from fmpy.simulate_fmu): a "
                                   "results.csv of `run` gives the three paper-style figures "
                                   "again; any other CSV, or --columns, one figure with a panel "
                                   "per column.  Needs matplotlib only (fmpy.util.plot_result "
                                   "needs plotly).")
    p.add_argument("csv", type=Path, metavar="CSV")
    p.add_argument("--columns", nargs="+", metavar="NAME", help="plot only these columns")
    p.add_argument("-o", "--output", type=Path, metavar="PATH",
                   help="folder for the figures (default: the CSV's folder), or the .png "
                        "file for --columns")
    p.set_defaults(func=cmd_plot)


def cmd_plot(args) -> int:
    from study.plots import PlotError, plot_csv

    try:
        paths = plot_csv(args.csv, args.output, args.columns)
    except PlotError as exc:
        _err(str(exc))
        return EXIT_USAGE
    for path in paths:
        print(f"wrote {_shown(path)}")
    return EXIT_OK


# ---------------------------------------------------------------------------


def add_osp_scenario_parser(sub) -> None:
    p = sub.add_parser("osp-scenario", help="write scenarios' events as OSP scenario files "
                                            "for libcosim, beside the SSP",
                       description="For each scenario, write fmus/<scenario>.osp-scenario.json "
                                   "beside the system SSP: its [[events]] as libcosim scenario "
                                   "events (override, bias, reset).  Prints every event libcosim "
                                   "cannot apply (gain, stuck, delay, noise) as left out.")
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO")
    p.add_argument("--no-build", action="store_true", help="use the FMUs in fmus/ as they are")
    p.set_defaults(func=cmd_osp_scenario)


def cmd_osp_scenario(args) -> int:
    """Write each scenario's events beside the SSP (interop/osp_scenario.py); say what is left out."""
    from study.runner import prepare
    from study.scenario import ScenarioError, load_scenario
    from interop import osp_scenario
    from tooling.build import build_all, write_system_ssp

    if not args.no_build:
        build_all(log=lambda *_: None)
    ssp = write_system_ssp(log=lambda *_: None)
    if ssp is None:
        print("osp-scenario: the SSP could not be written (python build.py build)", file=sys.stderr)
        return EXIT_FAILED
    for name in args.scenarios:
        try:
            setup = prepare(load_scenario(name))
        except ScenarioError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        path, left_out = osp_scenario.for_scenario(setup.scenario, setup.infos, ssp)
        print(f"{setup.scenario.name}: wrote {path} beside {ssp.name}")
        for line in left_out:
            print(f"  left out: {line}")
    return EXIT_OK


def make_parser() -> argparse.ArgumentParser:
    from tooling.campaign import add_campaign_parser
    from tooling.linearize import add_linearize_parser

    parser = argparse.ArgumentParser(
        prog="build.py",
        description="FMI co-simulation of a hypersonic vehicle and its T-S fuzzy sliding-mode "
                    "control: build the FMUs, check them in other tools, run scenarios, study "
                    "steps and write the docs.  `python build.py COMMAND --help` explains one "
                    "command.",
        epilog="Exit codes: 0 success; 1 a criterion or check failed; 2 a mistake in the "
               "command or a scenario file; 130 Ctrl-C.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    # One registration per verb (its own add_*_parser function), in --help's order.
    add_build_parser(sub)
    add_check_parser(sub)
    add_run_parser(sub)
    add_list_parser(sub)
    add_plot_parser(sub)
    add_ssp_parser(sub)
    add_osp_scenario_parser(sub)
    add_convergence_parser(sub)
    add_docs_parser(sub)
    add_figures_parser(sub)
    add_linearize_parser(sub)
    add_campaign_parser(sub)
    return parser


def main(argv=None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``) and run the verb; its exit code."""
    from tooling.build import BuildError
    from tooling.native import NativeBuildError

    args = make_parser().parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("\ninterrupted (Ctrl-C)", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:   # the reader went away (`build.py list | head`): no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED
    except (NativeBuildError, BuildError) as exc:  # every verb that builds: no compiler,
        print(f"{args.command}: {exc}", file=sys.stderr)  # no Python headers, a stale .so
        return EXIT_USAGE

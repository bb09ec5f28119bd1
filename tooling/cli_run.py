"""The verbs that run scenarios: ``run`` and ``list`` (registered by
:func:`tooling.cli.make_parser`)."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

from tooling.cli_common import (DEFAULT_SCENARIO, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK,
                                EXIT_USAGE, err, shown)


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
        err(str(exc))
        return EXIT_USAGE
    if not args.no_build:
        from tooling.build import build_all
        build_all(log=lambda m: print(m, file=sys.stderr) if not args.quiet else None)
    try:
        setups = [prepare(s, fmu_dir) for s in scenarios]
        for s in scenarios:   # every folder a result goes to, before anything runs
            res.check_writable(res.results_folder(root, s, args.algorithm or s.algorithm, args.fmi))
    except (ScenarioError, res.ResultsError) as exc:
        err(str(exc))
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
                err(f"{s.path}: {exc}")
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
            err(f"{exc}: this run's results are not saved (the folder keeps the previous "
                 "run's files, unchanged)")
            return EXIT_FAILED
        except OSError as exc:             # ... or while drawing the figures
            err(f"{res.results_folder(root, s, algorithm, args.fmi)}: the figures could not be written "
                 f"({exc.strerror or exc}); results.csv and metrics.json are")
            return EXIT_FAILED
        rtf = result.simulated_time / result.wall_time if result.wall_time else float("nan")
        state = "complete" if result.complete else "INCOMPLETE"
        print(f"  {state}: {result.simulated_time:g} s of {s.duration:g} s simulated in "
              f"{result.wall_time:.2f} s wall ({rtf:.0f}x real time), {result.algorithm}"
              + (f", {result.runtime} runtime" if result.runtime else ""))
        for note in result.notes:
            print(f"  note: {note}")
        if interrupted:
            print(f"  {result.error}; partial results: {shown(folder)}/")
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
        print(f"  results: {shown(folder)}/")
    return code


def _progress_bar(scenario):
    """A tqdm bar over the scenario's simulated time [s], on stderr."""
    from tqdm import tqdm

    return tqdm(total=scenario.duration, unit="s", file=sys.stderr, leave=True,
                desc=f"  {scenario.name}", dynamic_ncols=True, mininterval=0.5,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:g} s simulated "
                           "[{elapsed} wall, {rate_fmt}]")

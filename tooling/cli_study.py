"""The verbs that study a scenario or carry it to other tools: ``convergence``,
``ssp``, ``plot``, ``osp-scenario`` (registered by :func:`tooling.cli.make_parser`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tooling.cli_common import DEFAULT_SCENARIO, EXIT_FAILED, EXIT_OK, EXIT_USAGE, err, shown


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
        err(str(exc))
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
        err(str(exc))
        return EXIT_USAGE
    suffix = ".omsimulator.ssp" if args.tool == "omsimulator" else ".ssp"
    fmu_dir = FMI3_DIR if args.fmi == 3 else FMU_DIR
    out = args.output or fmu_dir / f"{scenario.name}{suffix}"
    if out.is_dir():
        err(f"-o {out}: is a folder; give the .ssp file to write")
        return EXIT_USAGE
    if not args.no_build:
        from tooling.build import build_all
        build_all(log=lambda m: print(m, file=sys.stderr))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        write_scenario_ssp(out, fmu_dir, scenario, tool=args.tool)
    except (ScenarioError, ValueError) as exc:
        err(str(exc))
        return EXIT_USAGE
    print(f"{scenario.name}: wrote {shown(out)} for {args.tool}")
    if args.tool == "omsimulator":
        print(f"  run it: OMSimulator --stopTime={scenario.stop_time:g} {shown(out)}")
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
        err(str(exc))
        return EXIT_USAGE
    for path in paths:
        print(f"wrote {shown(path)}")
    return EXIT_OK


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

    try:   # every scenario file read before anything is built
        scenarios = [load_scenario(name) for name in args.scenarios]
    except ScenarioError as exc:
        err(str(exc))
        return EXIT_USAGE
    if not args.no_build:
        build_all(log=lambda *_: None)
    ssp = write_system_ssp(log=lambda *_: None)
    if ssp is None:
        err("the SSP could not be written (python build.py build)", prefix="osp-scenario")
        return EXIT_FAILED
    for scenario in scenarios:
        try:
            setup = prepare(scenario)
        except ScenarioError as exc:
            err(str(exc))
            return EXIT_USAGE
        path, left_out = osp_scenario.for_scenario(setup.scenario, setup.infos, ssp)
        print(f"{setup.scenario.name}: wrote {path} beside {ssp.name}")
        for line in left_out:
            print(f"  left out: {line}")
    return EXIT_OK

"""The project's one command line: every verb of ``python build.py``.

``python build.py --help`` lists the verbs (each registered by one
``add_*_parser`` function, beside its ``cmd_*``, in a module per job:
``cli_build`` build, check, docs, figures; ``cli_run`` run, list;
``cli_study`` plot, ssp, osp-scenario, convergence; ``linearize`` and
``campaign`` their own), ``python build.py VERB --help`` explains one;
``build.py`` is a thin entry point over :func:`main`.  Every verb reports a
problem through :func:`tooling.cli_common.err` and returns one of its exit
codes.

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
import sys

from tooling.cli_build import add_build_parser, add_check_parser, add_docs_parser, add_figures_parser
from tooling.cli_common import (  # noqa: F401  (the exit codes, re-exported: cli.EXIT_OK ...)
    EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, Parser, err)
from tooling.cli_run import add_list_parser, add_run_parser
from tooling.cli_study import (add_convergence_parser, add_osp_scenario_parser, add_plot_parser,
                               add_ssp_parser)


def make_parser() -> argparse.ArgumentParser:
    from tooling.campaign import add_campaign_parser
    from tooling.linearize import add_linearize_parser

    parser = Parser(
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
        err("\ninterrupted (Ctrl-C)", prefix=None)
        return EXIT_INTERRUPTED
    except BrokenPipeError:   # the reader went away (`build.py list | head`): no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED
    except (NativeBuildError, BuildError) as exc:  # every verb that builds: no compiler,
        err(str(exc), prefix=args.command)             # no Python headers, a stale .so
        return EXIT_USAGE

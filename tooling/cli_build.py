"""The verbs that make and check the project's artefacts: ``build``, ``check``,
``docs``, ``figures`` (registered by :func:`tooling.cli.make_parser`)."""

from __future__ import annotations

import math
import sys

from tooling.cli_common import EXIT_FAILED, EXIT_OK, EXIT_USAGE, err, shown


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
            err(f"self-contained FMUs not built: {exc}")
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

    if args.ecos_runs < 1:   # before anything is built or run
        err(f"--ecos-runs {args.ecos_runs}: must be at least 1")
        return EXIT_USAGE
    if not (math.isfinite(args.horizon) and args.horizon > 0):
        err(f"--horizon {args.horizon:g}: must be a positive, finite number of seconds")
        return EXIT_USAGE
    fmus = build_all(log=lambda *_: None)
    ssp = write_system_ssp(log=lambda *_: None)
    passed = main_check(fmus, ssp, ecos_runs=args.ecos_runs, horizon=args.horizon)
    return EXIT_OK if passed else EXIT_FAILED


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
        err(f"docs: {exc}; nothing written")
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
          f"{len(figures)} rewritten in {shown(FIGURE_DIR)}/")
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

    inner_loop_figures.main()
    return EXIT_OK

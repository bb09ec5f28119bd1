"""``python build.py campaign``: run a campaign's co-simulations on Dask distributed.

The runs are :func:`campaigns.run_one`, a plain function of its inputs;
Dask only schedules them.  By default a local cluster with one worker
process per core and one thread each (pythonfmu FMUs share their process's
interpreter: never two simulations in one process at once); ``--scheduler
ADDRESS`` uses an existing cluster (the same code path).

* **FMUs**: the client uploads its FMU files once per build, whatever the
  number of campaigns (:func:`ship`: one worker plugin named by the build's
  hash, skipped when the scheduler holds it already), into a folder of each
  worker's own, with the SHA-256 of each; a worker refuses FMUs that differ
  from the client's, or a build other than the one its interpreter already
  ran (its modules stay cached by name).  On an existing cluster the
  project's Python packages are uploaded too, once per version (a worker
  plugin named by their content; each worker extracts them into its own
  folder; a new version restarts the workers: fresh interpreters).
* **The runtime**: ``--runtime`` as for ``build`` (a rebuild over FMUs of
  the other runtime is said in one line); the FMU runs take the runtime
  their FMUs bundle, and so do ``--direct`` runs in the workers
  (:func:`campaigns.attach_direct_runtime`); each record says which ran,
  ``summary.json`` counts them (``runtime``).
* **Runs are submitted as workers free up** (a window of twice the
  workers' threads of tasks, :func:`run_campaign`), each built by the lazy
  plan (:class:`campaigns.Plan`) when it is submitted: the largest campaign
  starts in seconds and holds a few runs in flight, whatever its size.  A
  task carries one run until the runs' CPU cost is known, then about
  :data:`BATCH_CPU_S` of runs (:func:`batch_size`, one run per task again
  towards the end): Dask's cost per task is shared.
* **Results stream back** in batches (``as_completed(with_results=True)``:
  fetched on the client's event loop as they finish, taken together) into
  ``journal.jsonl``; Ctrl-C cancels what is running and writes the outputs of what
  finished (exit 130, one line: the worker processes ignore the terminal's
  SIGINT, the client stops them); ``--resume`` runs only the runs the
  journal lacks.
* **Nothing finished is lost.** The results folder is checked writable
  before anything runs; a lock file (``campaign.lock``: pid, host) refuses a
  second campaign into the same folder while one runs (a lock left by a
  process that died is taken over); a campaign run again without
  ``--resume`` moves the previous outputs into ``previous-<UTC time>/``
  inside the folder once its cluster is up (never deletes them); the
  outputs are written into a hidden staging folder and renamed into place,
  so a disk that fills leaves the previous complete files and the journal.
* Dask's sampling profiler is switched off in every worker, hand-started
  ones included: it competes for the GIL with the simulation (FIELD-NOTES);
  the housekeeping of the driver and the local cluster runs at longer
  intervals (:data:`HOUSEKEEPING`, and the local workers' heartbeats every
  :data:`HEARTBEAT_S`); the figures' matplotlib is imported while the runs go
  (:func:`preload_figures`).

Exit codes: 0 every run has a result (failed runs are results); 1 some runs
could not be made (status ``error``: a worker died, a wrong build) or the
outputs could not be written (the journal keeps every finished run); 2 a
mistake in the command or the campaign file, a results folder that cannot
be written, another campaign running into the same folder; 130 interrupted.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

# The parts' names, re-exported: ``from tooling import campaign; campaign.X`` is the one import.
from campaigns.cluster import (  # noqa: F401
    HEARTBEAT_S,
    HOUSEKEEPING,
    PROJECT_PACKAGES,
    ROOT,
    _CancelRaceFilter,
    _IgnoreSigint,
    _plugins,
    _silence_logs,
    close_quietly,
    plugin_names,
    project_archive,
    register_once,
    ship,
    slow_heartbeats,
    start_cluster)
from campaigns.driver import (  # noqa: F401
    BATCH_CPU_S,
    BATCH_MAX,
    FolderLock,
    JournalError,
    LOCK,
    OUTPUTS,
    PREVIOUS,
    Progress,
    THREADS_REFRESH_S,
    batch_size,
    move_aside,
    open_journal,
    read_journal,
    run_campaign,
    write_outputs)

from tooling.cli_common import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, err


def add_campaign_parser(sub) -> None:
    """Register ``campaign`` on the CLI's subparsers (``tooling/cli.py``)."""
    p = sub.add_parser(
        "campaign", help="run a Monte Carlo, sweep or sensitivity campaign on Dask, write "
                         "results/<campaign>/",
        description="Check the campaign file (scenarios/campaigns/NAME.toml), build the FMUs "
                    "if needed, run every co-simulation on a Dask cluster (default: a local "
                    "one, one worker process per core) and write results/<campaign>/ in the "
                    "project folder (whatever the current folder): runs.csv, summary.json, "
                    "figures (a sensitivity campaign: also indices.csv and its ranking).  Run "
                    "again without --resume, a campaign moves the previous outputs of its "
                    "folder into results/<campaign>/previous-<UTC time>/ (once its cluster is "
                    "up; nothing is deleted); with --resume it keeps them and "
                    "runs only the missing runs.  One campaign at a time per folder "
                    "(campaign.lock).  Exit code 0: every run has a result (failed runs "
                    "included); 1: some runs could not be made, or the outputs could not be "
                    "written (the journal keeps the finished runs: --resume writes them); 2: "
                    "a mistake in the command or the campaign file, a results folder that "
                    "cannot be written, another campaign running into the same folder; 130: "
                    "interrupted (what finished is kept: --resume runs the rest).")
    p.add_argument("campaign", metavar="NAME_OR_FILE",
                   help="campaign name (scenarios/campaigns/NAME.toml) or path to a .toml file")
    p.add_argument("--workers", type=int, metavar="N",
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="use the Dask cluster at ADDRESS (e.g. tcp://host:8786) instead of a "
                        "local one")
    p.add_argument("--runs", type=int, metavar="N",
                   help="Monte Carlo: run N runs instead of the file's (runs 0..N-1 are the same "
                        "whatever N)")
    p.add_argument("--resume", action="store_true",
                   help="keep the finished runs in results/<campaign>/ and run only the missing "
                        "(without it, the folder's previous outputs are moved into "
                        "previous-<UTC time>/ inside it)")
    p.add_argument("--direct", action="store_true",
                   help="run the closed loop without FMI (study.direct), on the same workers")
    p.add_argument("--results", type=Path, metavar="DIR",
                   help="write DIR/<campaign>/ (created if needed) instead of "
                        "results/<campaign>/ in the project folder, which is used whatever "
                        "the current folder")
    p.add_argument("--runtime", choices=("compiled", "python"),
                   help="the FMUs' mathematics, as for build (default compiled): the build of "
                        "fmus/ is kept when it has this runtime, else rebuilt, and said so; "
                        "with --no-build the FMUs must already have it.  --direct runs the "
                        "runtime the FMUs bundle, in the workers too")
    p.add_argument("--no-build", action="store_true", help="use the FMUs in fmus/ as they are")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=cmd_campaign)


def cmd_campaign(args) -> int:
    # imported here: `build.py --help` and the other verbs do not pay for numpy and fmpy
    import campaigns as cmp
    from study import results as res
    from study.scenario import ScenarioError

    try:
        campaign = cmp.load_campaign(args.campaign)
    except ScenarioError as exc:
        err(str(exc))
        return EXIT_USAGE
    if args.direct:
        campaign = cmp.for_direct_loop(campaign)
    if args.workers is not None and args.workers < 1:
        err(f"--workers {args.workers}: must be at least 1")
        return EXIT_USAGE
    if args.workers is not None and args.scheduler:
        err("--workers sizes the local cluster; with --scheduler the cluster has its own")
        return EXIT_USAGE
    if args.runs is not None and args.runs < 1:
        err(f"--runs {args.runs}: must be at least 1")
        return EXIT_USAGE
    root = args.results if args.results else res.RESULTS_DIR
    folder = root / campaign.name
    made = not folder.exists()
    try:   # before anything is built or run
        res.check_writable(folder)
    except res.ResultsError as exc:
        err(f"{'--results ' if args.results else ''}{exc}")
        return EXIT_USAGE
    lock = FolderLock(folder)
    try:
        lock.acquire()
    except RuntimeError as exc:
        err(str(exc))
        return EXIT_USAGE
    try:
        if lock.taken_over:
            print(f"  {folder / LOCK}: taking over the lock of "
                  f"{FolderLock._owner_text(lock.taken_over)}, which no longer runs",
                  file=sys.stderr)
        return _campaign(args, campaign, folder)
    finally:
        lock.release()
        if made and not any(folder.iterdir()):   # refused before it wrote anything
            folder.rmdir()


def _campaign(args, campaign, folder: Path) -> int:
    """:func:`cmd_campaign` once the folder is checked and locked."""
    import campaigns as cmp
    from study import results as res
    from study.runner import FMU_DIR, prepare
    from study.scenario import ScenarioError

    from tooling import build as builder

    found = fmus_runtime()
    if args.no_build:
        if args.runtime and found not in (None, args.runtime):
            err(f"--runtime {args.runtime} --no-build: the FMUs in {FMU_DIR} are a {found} "
                 f"build; run without --no-build to rebuild them, or with --runtime {found}")
            return EXIT_USAGE
    else:
        builder.build_all(log=lambda m: None, runtime=args.runtime or "compiled")
    runtime = fmus_runtime()
    if found is not None and runtime != found:
        print(f"  {FMU_DIR}: the {found}-runtime FMUs there were rebuilt with the {runtime} "
              f"runtime (--runtime {found} keeps such a build)", file=sys.stderr, flush=True)
    try:
        setup = prepare(campaign.scenario)
        specs = cmp.plan(campaign, setup.infos, runs=args.runs)
    except ScenarioError as exc:
        err(str(exc))
        return EXIT_USAGE
    fmu_paths = [c.path for c in setup.components]
    build = cmp.build_hashes(FMU_DIR)
    header = {"campaign": campaign.name, "fingerprint": cmp.fingerprint(campaign),
              "direct": bool(args.direct), "build": build, "runtime": runtime,
              "runs": len(specs)}
    done: dict = {}
    resume = args.resume and (folder / "campaign.json").exists()
    if resume:
        old = json.loads((folder / "campaign.json").read_text())
        for what, text in (("fingerprint", "campaign file or base scenario"),
                           ("direct", "loop (--direct differs)"), ("build", "build of the FMUs")):
            if old.get(what) != header[what]:
                err(f"--resume: {folder} holds runs of another {text}; run without --resume "
                     "to start again (the previous outputs are then moved into "
                     f"{PREVIOUS}<UTC time>/)")
                return EXIT_USAGE
        done = {i: r for i, r in read_journal(folder / "journal.jsonl").items()
                if i < len(specs)}

    print(f"{campaign.name}: {campaign.description}", flush=True)
    if campaign.dropped_criteria:
        print(f"  criteria not evaluated (outside the run's stop time, or not recorded): "
              f"{', '.join(campaign.dropped_criteria)}")
    todo = len(specs) - len(done)
    progress = Progress(len(specs), len(done), args.quiet)
    interrupted = False
    stopped = None     # the one line of a journal that could not be written
    wall0 = time.perf_counter()
    workers = 0
    client = cluster = None
    previous_handler = None
    records = done
    try:
        if todo:
            try:
                try:
                    client, cluster = start_cluster(args.workers, args.scheduler)
                except OSError as exc:   # nothing in the folder was touched
                    err(f"cannot reach the Dask scheduler {args.scheduler}: {exc}")
                    return EXIT_USAGE
                if not resume:   # the new campaign can run: the old outputs go aside
                    moved = move_aside(folder)
                    if moved is not None:
                        print(f"  the previous outputs of {folder.name}/ are in "
                              f"{moved.relative_to(folder.parent)}/", flush=True)
                res.write_text_atomic(folder / "campaign.json",
                                      json.dumps(header, indent=1) + "\n")
                ship(client, fmu_paths, remote=bool(args.scheduler),
                     log=lambda m: print(f"  {m}", file=sys.stderr))
                threads = client.nthreads()
                workers = len(threads)
                progress.workers = max(1, sum(threads.values()))
                print(f"  {todo} of {len(specs)} runs on {workers} workers"
                      + (f" at {args.scheduler}" if args.scheduler else " (local cluster)")
                      + (", direct loop" if args.direct else ", through the FMUs")
                      + f" ({runtime} runtime)", flush=True)
                progress.update(force=True)
                if not args.no_figures:
                    preload_figures()
                records, interrupted = run_campaign(campaign, specs, folder, client, build,
                                                    args.direct, progress, done)
            except KeyboardInterrupt:
                interrupted = True
                records = {**done, **read_journal(folder / "journal.jsonl")}
            except (JournalError, res.ResultsError) as exc:
                stopped = str(exc)
                records = {**done, **read_journal(folder / "journal.jsonl")}
            progress.close()
        else:
            print(f"  all {len(specs)} runs already done ({folder / 'journal.jsonl'})")
        if interrupted:   # a second Ctrl-C while the outputs are written is ignored
            previous_handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
        wall = time.perf_counter() - wall0
        extra = {"nominal": cmp.nominal_values(campaign, setup.infos),
                 "direct": bool(args.direct), "workers": workers, "wall_time_s": wall,
                 "runs_this_execution": len(records) - len(done), "build": build,
                 "runtime": {"build": runtime, "ran": ran_runtimes(records.values())}}
        try:
            s = write_outputs(campaign, list(records.values()), folder, len(specs), extra,
                              figures=not args.no_figures)
        except res.ResultsError as exc:
            err(f"{stopped or exc}: {len(records)} of {len(specs)} runs are kept in "
                 f"{folder / 'journal.jsonl'}; free space and run again with --resume "
                 "to write the outputs")
            return EXIT_FAILED
        _print_summary(s, folder)
        if stopped:
            err(f"{stopped}: stopped with {s['runs_done']} of {len(specs)} runs kept; free "
                 "space and continue with --resume")
            return EXIT_FAILED
        if interrupted:
            print(f"  interrupted: {s['runs_done']} of {len(specs)} runs kept; "
                  f"continue with --resume", flush=True)
            return EXIT_INTERRUPTED
        return EXIT_FAILED if s["status"]["error"] else EXIT_OK
    finally:
        if client is not None or cluster is not None:
            close_quietly(client, cluster)
        if previous_handler is not None:
            signal.signal(signal.SIGINT, previous_handler)


def _import_matplotlib() -> None:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot  # noqa: F401
    except Exception:  # noqa: BLE001 - the figures' own import says what is wrong
        pass


def preload_figures():
    """Import matplotlib (about 0.6 s of CPU) in a thread while the runs go, so the
    end of the campaign pays for drawing the figures only; the thread."""
    import threading

    thread = threading.Thread(target=_import_matplotlib, name="preload-matplotlib",
                              daemon=True)
    thread.start()
    return thread


def fmus_runtime() -> str | None:
    """``compiled`` or ``python``: the runtime the FMUs in ``fmus/`` bundle
    (``mixed`` when they differ), None when some are missing."""
    from study import system
    from study.runner import FMU_DIR
    from tooling.build import runtime_kind

    paths = [FMU_DIR / f"{c.model}.fmu" for c in system.COMPONENTS]
    if not all(p.is_file() for p in paths):
        return None
    kinds = {runtime_kind(p) for p in paths}
    return kinds.pop() if len(kinds) == 1 else "mixed"


def ran_runtimes(records) -> dict[str, int]:
    """{runtime: number of runs} over the records' ``runtime`` (which runtime each
    run's process had loaded; ``unknown`` for a run that never reached a worker
    or a journal written before runs said so)."""
    counts: dict[str, int] = {}
    for r in records:
        key = r.get("runtime") or "unknown"
        counts[key] = counts.get(key, 0) + 1
    return dict(sorted(counts.items()))


def _print_summary(s: dict, folder: Path) -> None:
    st = s["status"]
    print(f"  {s['runs_done']}/{s['runs_planned']} runs: {st['completed']} completed, "
          f"{st['failed']} failed, {st['error']} could not be made; "
          f"{s['wall_time_s']:.1f} s wall")
    for name, rate in s["pass_rate"].items():
        if rate is not None:
            print(f"  pass rate {100 * rate:5.1f} %  {name}")
    w = s.get("worst_run")
    if w:
        nominal = s.get("nominal", {})
        values = ", ".join(f"{k} = {v:.6g}" + (f" ({100 * (v / nominal[k] - 1):+.1f} %)"
                                                 if nominal.get(k) else "")
                           for k, v in w["values"].items())
        print(f"  worst: run {w['run']} ({w['why']}); {values}")
    if s.get("sensitivity"):
        from campaigns.sensitivity_report import ranking_lines
        for line in ranking_lines(s["sensitivity"]):
            print(f"  {line}")
    try:
        shown = folder.relative_to(Path.cwd())
    except ValueError:
        shown = folder
    print(f"  results: {shown}/")

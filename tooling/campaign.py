"""``python build.py campaign``: run a campaign's co-simulations on Dask distributed.

The runs are :func:`cosim.campaign.run_one`, a plain function of its inputs;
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
  (:func:`cosim.campaign.attach_direct_runtime`); each record says which ran,
  ``summary.json`` counts them (``runtime``).
* **Runs are submitted as workers free up** (a window of twice the
  workers' threads, :func:`run_campaign`), each built by the lazy plan
  (:class:`cosim.campaign.Plan`) when it is submitted: the largest campaign
  starts in seconds and holds a few runs in flight, whatever its size.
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
  intervals (:data:`HOUSEKEEPING`); the figures' matplotlib is imported while
  the runs go (:func:`preload_figures`).

Exit codes: 0 every run has a result (failed runs are results); 1 some runs
could not be made (status ``error``: a worker died, a wrong build) or the
outputs could not be written (the journal keeps every finished run); 2 a
mistake in the command or the campaign file, a results folder that cannot
be written, another campaign running into the same folder; 130 interrupted.
"""

from __future__ import annotations

import datetime
import errno
import functools
import json
import math
import os
import shutil
import signal
import socket
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXIT_OK, EXIT_ERRORS, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
# What a worker of an existing cluster needs of the project: the packages a run imports.
PROJECT_PACKAGES = ("cosim", "plant", "controllers", "fmu_common")
OUTPUTS = ("runs.csv", "summary.json", "journal.jsonl", "campaign.json", "figure_envelope.png",
           "figure_histograms.png", "figure_sweep.png", "figure_trajectories.png",
           "indices.csv")   # and a sensitivity campaign's figure_indices_<k>.png
LOCK = "campaign.lock"
PREVIOUS = "previous-"   # + UTC time: the outputs a run without --resume moved aside
THREADS_REFRESH_S = 5.0  # how often run_campaign asks the scheduler for the cluster's threads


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
                   help="run the closed loop without FMI (cosim.direct), on the same workers")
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


def _err(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)


class Progress:
    """One status line: done/total, failures, rate and time left (stderr).

    The rate and the time left come from the wall time of the runs this
    execution completed (``wall_s`` of their records, measured on the
    workers) and the number of workers: ``left = ceil(remaining / workers) x
    mean wall time per run``.  Until every worker has returned a run the line
    says ``estimating`` (the cluster's start and the first runs' imports
    would make any earlier figure far off).
    """

    def __init__(self, total: int, done: int, quiet: bool, workers: int = 1):
        self.total, self.done, self.failed, self.quiet = total, done, 0, quiet
        self.workers = max(1, workers)
        self.timed, self.wall_sum, self.last = 0, 0.0, 0.0
        self.tty = sys.stderr.isatty()

    def estimate(self) -> tuple[float, float] | None:
        """(runs per minute, seconds left), or None while estimating."""
        if self.timed < self.workers or self.wall_sum <= 0:
            return None
        mean = self.wall_sum / self.timed
        remaining = self.total - self.done
        return self.workers * 60.0 / mean, -(-remaining // self.workers) * mean

    def line(self) -> str:
        e = self.estimate()
        if e is None:
            tail = "estimating time left" if self.done < self.total else "00:00 left"
        else:
            rate, left = e
            tail = f"{rate:5.1f} runs/min, {int(left // 60):02d}:{int(left % 60):02d} left"
        return f"  {self.done}/{self.total} runs, {self.failed} not completed, {tail}"

    def update(self, record: dict | None = None, force: bool = False) -> None:
        if record is not None:
            self.done += 1
            self.failed += record["status"] != "completed"
            if (record.get("wall_s") or 0) > 0:
                self.timed += 1
                self.wall_sum += record["wall_s"]
        if self.quiet:
            return
        now = time.perf_counter()
        if not (force or self.tty or now - self.last >= 5.0 or self.done == self.total):
            return
        self.last = now
        line = self.line()
        print(("\r" + line + "\033[K") if self.tty else line, end="" if self.tty else "\n",
              file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.tty and not self.quiet:
            print(file=sys.stderr)


class FolderLock:
    """``campaign.lock`` in a campaign's folder: one campaign writes there at a time.

    The file holds the owner's pid, host and start time; it is locked with
    ``flock`` while the campaign runs, so the lock of a process that died
    (``kill -9``, a crash) is released by the kernel and the next campaign
    takes it over (saying whose it was).  Where ``flock`` is not available
    (some network file systems), the file's pid and host decide: a pid of
    this host that no longer runs is a stale lock; a live one, or one of
    another host, refuses.

    Raises (``acquire``)
    --------------------
    RuntimeError
        One line naming the folder and the owner.
    """

    def __init__(self, folder: Path):
        self.path = Path(folder) / LOCK
        self.fd: int | None = None
        self.taken_over: dict | None = None

    @staticmethod
    def _owner_text(owner: dict) -> str:
        return (f"pid {owner.get('pid')} on {owner.get('host')}, started "
                f"{owner.get('started', '?')}")

    def _read_owner(self) -> dict:
        try:
            return json.loads(self.path.read_text(encoding="utf-8") or "{}")
        except (OSError, ValueError):
            return {}

    def _refuse(self, owner: dict) -> RuntimeError:
        return RuntimeError(f"{self.path.parent}: another campaign is writing there "
                            f"({self._owner_text(owner)}); wait for it to end or stop it "
                            f"(a lock left by a process that no longer runs is taken over)")

    @staticmethod
    def _alive(pid) -> bool:
        try:
            os.kill(int(pid), 0)
        except (ProcessLookupError, ValueError, TypeError):
            return False
        except PermissionError:
            return True
        return True

    def acquire(self) -> "FolderLock":
        import fcntl

        me = {"pid": os.getpid(), "host": socket.gethostname(),
              "started": datetime.datetime.now(datetime.timezone.utc).strftime(
                  "%Y-%m-%d %H:%M:%S UTC")}
        for _ in range(10):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    os.close(fd)
                    raise self._refuse(self._read_owner()) from None
                # no flock here: the pid and host in the file decide
                owner = self._read_owner()
                if owner and (owner.get("host") != me["host"] or self._alive(owner.get("pid"))) \
                        and owner.get("pid") != me["pid"]:
                    os.close(fd)
                    raise self._refuse(owner) from None
            try:   # the file may have been removed and made again by its last owner meanwhile
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            owner = self._read_owner()
            if owner.get("pid") is not None:
                self.taken_over = owner
            os.ftruncate(fd, 0)
            os.write(fd, (json.dumps(me) + "\n").encode())
            self.fd = fd
            return self
        raise RuntimeError(f"{self.path}: could not be locked (it keeps being replaced)")

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)   # still locked: nobody else holds this inode
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False


def move_aside(folder: Path) -> Path | None:
    """Move the campaign outputs in ``folder`` into ``folder/previous-<UTC time>/``
    (nothing is deleted); the new folder, or None if there was nothing to move."""
    present = [name for name in OUTPUTS if (folder / name).exists()]
    present += sorted(p.name for p in folder.glob("figure_indices_*.png"))
    if not present:
        return None
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    target = folder / f"{PREVIOUS}{stamp}"
    n = 1
    while target.exists():
        n += 1
        target = folder / f"{PREVIOUS}{stamp}-{n}"
    target.mkdir()
    for name in present:
        os.replace(folder / name, target / name)
    return target


def read_journal(path: Path) -> dict[int, dict]:
    """The finished runs in ``journal.jsonl`` (a truncated last line is ignored)."""
    out = {}
    if not path.exists():
        return out
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue        # the line being written when the process was killed
        out[int(r["run"])] = r
    return out


def open_journal(path: Path):
    """``journal.jsonl`` opened for appending, on a fresh line (the last line of a
    process that was killed while writing it is left as it is: :func:`read_journal`
    skips it)."""
    f = open(path, "a+b")
    f.seek(0, os.SEEK_END)
    if f.tell() > 0:
        f.seek(f.tell() - 1)
        if f.read(1) != b"\n":
            f.write(b"\n")
    return f


class _IgnoreSigint:
    """A Dask worker process ignores SIGINT: a Ctrl-C in the terminal reaches the
    whole foreground process group, and the client, not the workers, decides
    what it means (cancel, write what finished, close the cluster).  Set when a
    worker starts (and again after a restart)."""

    name = "ignore-sigint"

    def setup(self, worker=None):
        try:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        except ValueError:      # not the worker process's main thread
            pass


# Dask's housekeeping in this process (the client; the scheduler and the nannies
# of a local cluster) and in the local cluster's workers, which get this
# process's configuration: the event loop's health tick (default every 20 ms),
# the memory monitors (100 ms) and the system monitor (500 ms) cost an idle
# 2-worker cluster 90-116 ms of CPU per second, 17 ms at these intervals (issue
# 21); the sampling profiler (every 10 ms) competes for the GIL with the
# simulation (FIELD-NOTES).  Hand-started workers keep their own configuration:
# the NoProfiler plugin (:func:`_plugins`) stops their profiler.
HOUSEKEEPING = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.tick.limit": "60s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
}


@functools.cache
def _plugins():
    """The Dask plugins of a campaign, defined here so that they pickle by value
    (cloudpickle: a class local to a function): a worker, nanny or scheduler
    started by hand, without the project, can load them.

    * ``NoProfiler`` (worker): stops and drops the worker's ``profile`` and
      ``profile-cycle`` periodic callbacks (Dask's sampling profiler; a worker
      started with ``distributed.worker.profile.enabled`` false has none).
    * ``BuildUpload(build_id, {file name: bytes})`` (worker): writes the FMUs into
      ``<worker's local directory>/<build_id>/`` (each worker its own folder),
      staged and renamed, once; a worker that joins later gets them too.
    * ``ProjectUpload(name, zip bytes)`` (worker): extracts the project's packages
      into a folder of its own in the worker's local directory (two workers of
      one host, even of one nanny process, never share one: a nanny's
      ``sys.path`` is its worker processes' and is shared by every nanny of a
      ``dask worker --nworkers N`` process) and puts it first on the worker's
      ``sys.path``; removed again by ``teardown``.
    """
    import types

    from distributed.diagnostics.plugin import WorkerPlugin

    class NoProfiler(WorkerPlugin):
        name = "hsv-no-profiler"

        def setup(self, worker=None):
            for key in ("profile", "profile-cycle"):
                pc = worker.periodic_callbacks.pop(key, None)
                if pc is not None:
                    pc.stop()

    class BuildUpload(WorkerPlugin):
        def __init__(self, name, files):
            self.name, self.files = name, files

        def setup(self, worker=None):
            import os
            import shutil
            from pathlib import Path

            folder = Path(worker.local_directory) / self.name
            if folder.is_dir():
                return
            staging = folder.with_name(f".{self.name}-{os.getpid()}")
            shutil.rmtree(staging, ignore_errors=True)
            staging.mkdir(parents=True)
            for filename, data in self.files.items():
                (staging / filename).write_bytes(data)
            os.replace(staging, folder)

    class ProjectUpload(WorkerPlugin):
        def __init__(self, name, data):
            self.name, self.data, self.folder = name, data, None

        def setup(self, worker=None):
            self.folder = extract_private(worker.local_directory, self.name, self.data)

        def teardown(self, worker=None):
            import shutil
            import sys

            if self.folder is not None:
                if self.folder in sys.path:
                    sys.path.remove(self.folder)
                shutil.rmtree(self.folder, ignore_errors=True)

    def extract_private(base, name, data):
        """``data`` (a zip) extracted into a new folder ``<base>/<name>-XXXX``, first on
        ``sys.path``; the folder."""
        import io
        import os
        import sys
        import tempfile
        import zipfile

        os.makedirs(base, exist_ok=True)
        folder = tempfile.mkdtemp(prefix=f"{name}-", dir=base)
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            z.extractall(folder)
        sys.path.insert(0, folder)
        return folder

    def on_scheduler(dask_scheduler=None, name=None, data=None):
        """The project's packages for the scheduler, which unpickles the tasks, once."""
        import sys

        if not any(f"{name}-" in p for p in sys.path):
            extract_private(dask_scheduler.local_directory, name, data)

    def plugin_names(dask_scheduler=None):
        return {"worker": sorted(dask_scheduler.worker_plugins),
                "nanny": sorted(dask_scheduler.nanny_plugins),
                "scheduler": sorted(dask_scheduler.plugins)}

    return types.SimpleNamespace(NoProfiler=NoProfiler, BuildUpload=BuildUpload,
                                 ProjectUpload=ProjectUpload, on_scheduler=on_scheduler,
                                 plugin_names=plugin_names)


def plugin_names(client) -> dict[str, list[str]]:
    """The scheduler's registered plugins: {"worker", "nanny", "scheduler": [names]}."""
    return client.run_on_scheduler(_plugins().plugin_names)


def register_once(client, plugin, names: dict | None = None,
                  stale_prefix: str | None = None) -> bool:
    """Register the worker plugin ``plugin`` under its name unless the scheduler holds it;
    then unregister the plugins named ``stale_prefix...`` but for this one (older
    builds' uploads).  True when it was registered."""
    names = names if names is not None else plugin_names(client)
    new = plugin.name not in names["worker"]
    if new:
        client.register_plugin(plugin, name=plugin.name)
    if stale_prefix:
        for old in names["worker"]:
            if old.startswith(stale_prefix) and old != plugin.name:
                client.unregister_worker_plugin(old)
    return new


class _CancelRaceFilter:
    """Drops the one tornado log record that a Ctrl-C during a client call can
    produce: distributed's ``sync`` schedules its ``cancel`` callback, which
    (distributed 2026.11) reads a variable not yet bound when the interrupt
    came first and raises NameError, logged with a traceback by
    ``tornado.application`` on the client's event loop thread, concurrently
    with the interrupt's own handling (so silencing loggers there is too late).
    Every other record passes."""

    def filter(self, record) -> bool:
        return "sync.<locals>.cancel" not in record.getMessage()


def start_cluster(workers: int | None = None, scheduler: str | None = None):
    """A Dask client: on the cluster at ``scheduler`` or on a new local cluster.

    Returns (client, cluster or None); close both when done.
    """
    import logging

    import dask
    from distributed import Client, LocalCluster

    tornado_log = logging.getLogger("tornado.application")
    if not any(isinstance(f, _CancelRaceFilter) for f in tornado_log.filters):
        tornado_log.addFilter(_CancelRaceFilter())

    dask.config.set(HOUSEKEEPING)
    if scheduler:
        return Client(scheduler, timeout="30s"), None
    n = workers or os.cpu_count() or 1
    from distributed.diagnostics.plugin import WorkerPlugin

    # The worker processes inherit an ignored SIGINT (a caught one is reset to
    # the default when they start); a Ctrl-C while they start is dropped.
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR)
        client = Client(cluster)
    finally:
        signal.signal(signal.SIGINT, previous)
    plugin = type("IgnoreSigint", (_IgnoreSigint, WorkerPlugin), {})()
    client.register_plugin(plugin)     # also in a worker its nanny restarts
    return client, cluster


def _silence_logs() -> None:
    """Dask's loggers off in this process (the client's, or a worker's)."""
    import logging

    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def close_quietly(client, cluster) -> None:
    """Close the client and the local cluster without Dask's log lines and
    tracebacks about the runs being cancelled or the connections closing
    (in this process and in the local workers, whose stderr is the
    terminal's)."""
    if cluster is not None and client is not None:
        try:
            client.run(_silence_logs, wait=True)
        except Exception:  # noqa: BLE001 - a worker that is gone has nothing to say
            pass
    _silence_logs()
    try:
        if client is not None:
            client.close(timeout=10)
    except Exception:  # noqa: BLE001 - closing: nothing left to report
        pass
    try:
        if cluster is not None:
            cluster.close(timeout=20)
    except Exception:  # noqa: BLE001
        pass


def project_archive() -> tuple[str, bytes]:
    """(name, zip bytes) of the project's packages (:data:`PROJECT_PACKAGES`, their
    ``*.py`` files) for a cluster without the project: the name is
    ``hsv-project-`` and 16 hex digits of a hash over the files' names and bytes."""
    import hashlib
    import io
    import zipfile

    files = sorted(p for package in PROJECT_PACKAGES for p in (ROOT / package).rglob("*.py")
                   if "__pycache__" not in p.parts)
    digest = hashlib.sha256()
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
        for path in files:
            name = path.relative_to(ROOT).as_posix()
            data = path.read_bytes()
            digest.update(name.encode() + b"\0" + data + b"\0")
            z.writestr(name, data)
    return f"hsv-project-{digest.hexdigest()[:16]}", buffer.getvalue()


def ship(client, fmu_paths, remote: bool, log=lambda m: None) -> None:
    """Give every worker (also those that join later) the FMUs, and on a remote
    cluster the project's packages (fresh worker interpreters).

    One upload per build, whatever the number of campaigns: the FMUs go as one
    worker plugin named by the build (:func:`cosim.campaign.build_id`), the
    packages as one worker plugin named by their content (:func:`project_archive`);
    either is skipped when the scheduler already holds it, and replaces the
    upload of another build or version (which is unregistered).  Each worker
    writes the FMUs and extracts the packages into its own local directory; a
    new version of the packages restarts the workers (``client.restart``).
    """
    from cosim import campaign as cmp

    kit = _plugins()
    names = plugin_names(client)
    register_once(client, kit.NoProfiler(), names)
    if remote:
        name, data = project_archive()
        if name not in names["worker"]:
            log(f"uploading {', '.join(PROJECT_PACKAGES)} to the scheduler and the workers "
                "(they restart)")
            client.run_on_scheduler(kit.on_scheduler, name=name, data=data)
        if register_once(client, kit.ProjectUpload(name, data), names, "hsv-project-"):
            client.restart()     # fresh interpreters: no module of another version cached
    build = {Path(p).name: cmp.file_hash(Path(p)) for p in fmu_paths}
    files = {Path(p).name: Path(p).read_bytes() for p in fmu_paths}
    register_once(client, kit.BuildUpload(cmp.build_id(build), files), names, "hsv-build-")


class JournalError(OSError):
    """``journal.jsonl`` could not be written (a full disk): the campaign stops."""


def run_campaign(campaign, specs, folder: Path, client, build: dict,
                 direct: bool = False, progress: Progress | None = None,
                 done: dict | None = None) -> tuple[dict, bool]:
    """Submit the runs of ``specs`` (a :class:`cosim.campaign.Plan`) not in ``done``,
    a window of twice the cluster's threads at a time, and stream their records
    into the journal.

    The results come back in batches: ``as_completed(..., with_results=True)``
    fetches each result on the client's event loop as its run finishes, and the
    loop here takes every result that has arrived at once (``batches``), writes
    their journal lines and refills the window; the cluster's thread count is
    asked for at most every :data:`THREADS_REFRESH_S` (workers may join or
    leave), not once per result.

    Returns ({run: record}, interrupted).

    Raises
    ------
    JournalError
        The journal could not be written: the runs in flight are cancelled;
        the records returned so far are in the journal, but for the last.
    """
    from distributed import as_completed

    from cosim import campaign as cmp

    records = dict(done or {})
    todo = (i for i in range(len(specs)) if i not in records)
    journal = open_journal(folder / "journal.jsonl")
    futures: dict = {}
    pending = as_completed(with_results=True, raise_errors=False)
    interrupted = False
    threads = [0, -math.inf]      # the cluster's threads, when they were asked for

    def window() -> int:
        now = time.monotonic()
        if now - threads[1] >= THREADS_REFRESH_S:
            threads[:] = [max(1, sum(client.nthreads().values())), now]
        return 2 * threads[0]

    def submit(n: int) -> None:
        for _ in range(n):
            i = next(todo, None)
            if i is None:
                return
            spec = specs[i]
            f = client.submit(cmp.run_on_worker, spec, direct, build, pure=False)
            futures[f] = spec
            pending.add(f)

    try:
        submit(window())
        for batch in pending.batches():
            for f, result in batch:
                spec = futures.pop(f)
                if f.status == "finished":
                    r, line = result     # the journal line made on the worker
                else:   # "error": (type, exception, traceback); cancelled: the exception
                    exc = result[1] if isinstance(result, tuple) else result
                    r = cmp.error_record(spec, " ".join(f"{type(exc).__name__}: {exc}".split()))
                    line = cmp.journal_line(r)
                records[spec.index] = r
                try:
                    journal.write(line)
                    journal.flush()
                except OSError as exc:
                    client.cancel(list(futures))
                    raise JournalError(f"cannot write {folder / 'journal.jsonl'} "
                                       f"({exc.strerror or exc})") from None
                if progress:
                    progress.update(r)
            submit(window() - len(futures))
    except KeyboardInterrupt:
        interrupted = True
        client.cancel(list(futures))
    finally:
        try:
            journal.close()
        except OSError:
            pass
    return records, interrupted


def write_outputs(campaign, records, folder: Path, planned: int, extra: dict,
                  figures: bool) -> dict:
    """``runs.csv``, ``summary.json`` and the figures (:func:`cosim.campaign_report.write_all`),
    written into a hidden staging folder and then renamed into ``folder``: a
    failure (a full disk) leaves the previous files as they were.

    Raises
    ------
    cosim.results.ResultsError
        One line naming the file and the reason.
    """
    from cosim import campaign_report as report
    from cosim.results import ResultsError

    staging = folder / f".writing-{os.getpid()}"
    try:
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir()
        s = report.write_all(campaign, records, staging, planned, extra, figures=figures)
        for path in sorted(staging.iterdir()):
            os.replace(path, folder / path.name)
    except OSError as exc:
        raise ResultsError(f"cannot write the outputs into {folder} "
                           f"({exc.strerror or exc})") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return s


def cmd_campaign(args) -> int:
    # imported here: `build.py --help` and the other verbs do not pay for numpy and fmpy
    from cosim import campaign as cmp
    from cosim import results as res
    from cosim.scenario import ScenarioError

    try:
        campaign = cmp.load_campaign(args.campaign)
    except ScenarioError as exc:
        _err(str(exc))
        return EXIT_USAGE
    if args.direct:
        campaign = cmp.for_direct_loop(campaign)
    if args.workers is not None and args.workers < 1:
        _err(f"--workers {args.workers}: must be at least 1")
        return EXIT_USAGE
    if args.workers is not None and args.scheduler:
        _err("--workers sizes the local cluster; with --scheduler the cluster has its own")
        return EXIT_USAGE
    if args.runs is not None and args.runs < 1:
        _err(f"--runs {args.runs}: must be at least 1")
        return EXIT_USAGE
    root = args.results if args.results else res.RESULTS_DIR
    folder = root / campaign.name
    made = not folder.exists()
    try:   # before anything is built or run
        res.check_writable(folder)
    except res.ResultsError as exc:
        _err(f"{'--results ' if args.results else ''}{exc}")
        return EXIT_USAGE
    lock = FolderLock(folder)
    try:
        lock.acquire()
    except RuntimeError as exc:
        _err(str(exc))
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
    from cosim import campaign as cmp
    from cosim import results as res
    from cosim.runner import FMU_DIR, prepare
    from cosim.scenario import ScenarioError

    from tooling import build as builder

    found = fmus_runtime()
    if args.no_build:
        if args.runtime and found not in (None, args.runtime):
            _err(f"--runtime {args.runtime} --no-build: the FMUs in {FMU_DIR} are a {found} "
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
        _err(str(exc))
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
                _err(f"--resume: {folder} holds runs of another {text}; run without --resume "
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
                    _err(f"cannot reach the Dask scheduler {args.scheduler}: {exc}")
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
            _err(f"{stopped or exc}: {len(records)} of {len(specs)} runs are kept in "
                 f"{folder / 'journal.jsonl'}; free space and run again with --resume "
                 "to write the outputs")
            return EXIT_ERRORS
        _print_summary(s, folder)
        if stopped:
            _err(f"{stopped}: stopped with {s['runs_done']} of {len(specs)} runs kept; free "
                 "space and continue with --resume")
            return EXIT_ERRORS
        if interrupted:
            print(f"  interrupted: {s['runs_done']} of {len(specs)} runs kept; "
                  f"continue with --resume", flush=True)
            return EXIT_INTERRUPTED
        return EXIT_ERRORS if s["status"]["error"] else EXIT_OK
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
    from cosim import system
    from cosim.runner import FMU_DIR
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
        from cosim.sensitivity_report import ranking_lines
        for line in ranking_lines(s["sensitivity"]):
            print(f"  {line}")
    try:
        shown = folder.relative_to(Path.cwd())
    except ValueError:
        shown = folder
    print(f"  results: {shown}/")

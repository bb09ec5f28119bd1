"""The campaign's driver loop and its folder: the progress line, the lock on
the results folder, the previous outputs moved aside, the journal (read,
appended), the submission of the runs in a window and the batches of their
results (:func:`run_campaign`), and the outputs written through a staging
folder (:mod:`tooling.campaign` describes the whole)."""

from __future__ import annotations

import datetime
import errno
import itertools
import json
import math
import os
import shutil
import socket
import sys
import time
from pathlib import Path


OUTPUTS = ("runs.csv", "summary.json", "journal.jsonl", "campaign.json", "figure_envelope.png",
           "figure_histograms.png", "figure_sweep.png", "figure_trajectories.png",
           "indices.csv")   # and a sensitivity campaign's figure_indices_<k>.png
LOCK = "campaign.lock"
PREVIOUS = "previous-"   # + UTC time: the outputs a run without --resume moved aside
THREADS_REFRESH_S = 5.0  # how often run_campaign asks the scheduler for the cluster's threads
BATCH_CPU_S = 2.0        # the CPU seconds of runs a task carries, once the runs' cost is known
BATCH_MAX = 64           # and at most this many runs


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


class JournalError(OSError):
    """``journal.jsonl`` could not be written (a full disk): the campaign stops."""


def batch_size(mean_cpu_s: float | None, unsubmitted: int, threads: int) -> int:
    """How many runs the next task carries.

    A task costs the scheduler, the driver and its worker some 7-10 ms of CPU
    whatever it carries (``benchmarks/bench_campaign.py``: the engine per task),
    3-4 % of a 200 s paper run; a task of several runs
    (:func:`campaigns.run_batch_on_worker`) shares that cost.  One run per task
    until a run's cost is known (``mean_cpu_s``: the mean ``cpu_s`` of the runs
    returned so far, None before), then about :data:`BATCH_CPU_S` of CPU (at
    most :data:`BATCH_MAX` runs), and never more than ``unsubmitted`` shared
    over twice the ``threads``: towards the end the tasks shrink to one run, so
    no worker waits long for another's last task.
    """
    if mean_cpu_s is None or mean_cpu_s <= 0:
        return 1
    by_cost = int(BATCH_CPU_S / mean_cpu_s)
    return max(1, min(BATCH_MAX, by_cost, unsubmitted // (2 * max(1, threads))))


def run_campaign(campaign, specs, folder: Path, client, build: dict,
                 direct: bool = False, progress: Progress | None = None,
                 done: dict | None = None) -> tuple[dict, bool]:
    """Submit the runs of ``specs`` (a :class:`campaigns.Plan`) not in ``done``,
    a window of twice the cluster's threads of tasks at a time, each task of
    :func:`batch_size` runs (:func:`campaigns.run_batch_on_worker`), and stream
    their records into the journal.

    The results come back in batches: ``as_completed(..., with_results=True)``
    fetches each task's result on the client's event loop as it finishes, and
    the loop here takes every result that has arrived at once (``batches``),
    writes their journal lines and refills the window; the cluster's thread
    count is asked for at most every :data:`THREADS_REFRESH_S` (workers may
    join or leave), not once per result.  A run is in the journal once its
    task has returned: an interruption or a worker that dies loses the runs of
    the tasks in flight (``--resume`` makes them).

    Returns ({run: record}, interrupted).

    Raises
    ------
    JournalError
        The journal could not be written: the runs in flight are cancelled;
        the records returned so far are in the journal, but for the last.
    """
    from distributed import as_completed

    import campaigns as cmp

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

    unsubmitted = [len(specs) - len(records)]
    cost = [0.0, 0]            # the CPU seconds and number of the runs returned

    def submit(n: int) -> None:
        for _ in range(n):
            mean = cost[0] / cost[1] if cost[1] else None
            size = batch_size(mean, unsubmitted[0], threads[0])
            batch = [specs[i] for i in itertools.islice(todo, size)]
            if not batch:
                return
            unsubmitted[0] -= len(batch)
            f = client.submit(cmp.run_batch_on_worker, batch, direct, build, pure=False)
            futures[f] = batch
            pending.add(f)

    def outcomes(f, result, batch):
        if f.status == "finished":
            return result        # [(record, the journal line made on the worker)]
        # "error": (type, exception, traceback); cancelled: the exception
        exc = result[1] if isinstance(result, tuple) else result
        message = " ".join(f"{type(exc).__name__}: {exc}".split())
        return [(r, cmp.journal_line(r)) for r in
                (cmp.error_record(spec, message) for spec in batch)]

    try:
        submit(window())
        for arrived in pending.batches():
            for f, result in arrived:
                batch = futures.pop(f)
                for r, line in outcomes(f, result, batch):
                    records[r["run"]] = r
                    if r.get("cpu_s"):
                        cost[0] += r["cpu_s"]
                        cost[1] += 1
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
    """``runs.csv``, ``summary.json`` and the figures (:func:`campaigns.report.write_all`),
    written into a hidden staging folder and then renamed into ``folder``: a
    failure (a full disk) leaves the previous files as they were.

    Raises
    ------
    study.results.ResultsError
        One line naming the file and the reason.
    """
    from campaigns import report as report
    from study.results import ResultsError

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



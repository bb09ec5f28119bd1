"""The campaign's Dask cluster: a local one started (or an existing one reached)
with the driver's housekeeping (:data:`HOUSEKEEPING`), the worker plugins
(no profiler, SIGINT ignored, the FMUs and the project's packages uploaded once
per build and version: :func:`ship`) and a quiet close
(:mod:`tooling.campaign` describes the whole)."""

from __future__ import annotations

import functools
import os
import shutil
import signal
import sys
from pathlib import Path


ROOT = Path(__file__).resolve().parent.parent
# What a worker of an existing cluster needs of the project: the packages a run imports.
PROJECT_PACKAGES = ("cosim", "study", "campaigns", "plant", "controllers", "fmu_common")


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


# How often the local cluster's workers report to its scheduler [s]: Dask asks
# every 0.5 s of a cluster of up to 10 workers, which was 60 % of an idle
# 2-worker cluster's CPU (docs/campaigns.md, Throughput).  Nothing of
# a campaign waits on a heartbeat: tasks, results and a worker's death travel
# on their own connections, and the scheduler's worker time-out is minutes.
HEARTBEAT_S = 5.0


def slow_heartbeats(scheduler, interval: float = HEARTBEAT_S) -> bool:
    """Make the workers of ``scheduler`` (a local cluster's, in this process)
    heartbeat every ``interval`` seconds, or as Dask says when it says longer
    (a cluster of over 1,000 workers): the interval is the scheduler's answer
    to each heartbeat, so its handler's answer is raised.  False when this
    scheduler has no such handler (another version of Dask): nothing changed."""
    handler = scheduler.handlers.get("heartbeat_worker")
    if handler is None:
        return False

    def heartbeat_worker(**message):
        reply = handler(**message)
        if isinstance(reply, dict) and "heartbeat-interval" in reply:
            reply["heartbeat-interval"] = max(reply["heartbeat-interval"], interval)
        return reply

    scheduler.handlers["heartbeat_worker"] = heartbeat_worker
    return True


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
    slow_heartbeats(cluster.scheduler)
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
    worker plugin named by the build (:func:`campaigns.build_id`), the
    packages as one worker plugin named by their content (:func:`project_archive`);
    either is skipped when the scheduler already holds it, and replaces the
    upload of another build or version (which is unregistered).  Each worker
    writes the FMUs and extracts the packages into its own local directory; a
    new version of the packages restarts the workers (``client.restart``).
    """
    import campaigns as cmp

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



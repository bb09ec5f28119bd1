"""A read-only folder and a disk that fills, simulated for the tests of what
must never lose results (tests/study/test_results_safety.py,
tests/campaigns/test_campaign_safety.py).

Each replaces ``open`` (:func:`read_only` also ``os.open`` and ``os.mkdir``)
through pytest's ``monkeypatch``, for the test that asks: the tests run as
root, which no file mode stops.
"""

import builtins
import errno
import io
import os
from pathlib import Path

WRITE_MODES = set("wax+")


def _under(path, folder: Path) -> bool:
    try:
        Path(os.fspath(path)).resolve().relative_to(folder.resolve())
        return True
    except (TypeError, ValueError):
        return False


def read_only(monkeypatch, folder: Path) -> None:
    """Everything under ``folder`` is on a read-only file system (EROFS), as the
    kernel answers it: creating an existing folder is EEXIST, anything else written EROFS."""
    real_open, real_os_open, real_mkdir = builtins.open, os.open, os.mkdir

    def erofs(path):
        return OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))

    def fake_open(file, mode="r", *args, **kwargs):
        if WRITE_MODES & set(mode) and _under(file, folder):
            raise erofs(file)
        return real_open(file, mode, *args, **kwargs)

    def fake_os_open(path, flags, *args, **kwargs):
        if flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT) and _under(path, folder):
            raise erofs(path)
        return real_os_open(path, flags, *args, **kwargs)

    def fake_mkdir(path, *args, **kwargs):
        if _under(path, folder):
            if Path(path).exists():
                raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), str(path))
            raise erofs(path)
        return real_mkdir(path, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", fake_open)
    monkeypatch.setattr(io, "open", fake_open)
    monkeypatch.setattr(os, "open", fake_os_open)
    monkeypatch.setattr(os, "mkdir", fake_mkdir)


class _Filling:
    """A file that takes ``room`` more characters, writes part of the next write and
    then raises ENOSPC, as a disk that fills."""

    def __init__(self, f, room: int):
        self._f, self._room = f, room

    def write(self, data):
        if len(data) > self._room:
            self._f.write(data[:self._room])
            self._f.flush()
            self._room = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._room -= len(data)
        return self._f.write(data)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._f.close()
        return False

    def __getattr__(self, name):
        return getattr(self._f, name)


def disk_fills(monkeypatch, names, room: int = 1000) -> None:
    """Each file named in ``names`` opened for writing takes ``room`` characters
    and then fails with ENOSPC."""
    real_open = builtins.open

    def fake_open(file, mode="r", *args, **kwargs):
        f = real_open(file, mode, *args, **kwargs)
        if WRITE_MODES & set(mode) and isinstance(file, (str, os.PathLike)) \
                and Path(os.fspath(file)).name in names:
            return _Filling(f, room)
        return f

    monkeypatch.setattr(builtins, "open", fake_open)
    monkeypatch.setattr(io, "open", fake_open)

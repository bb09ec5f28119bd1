"""Results are never lost or silently truncated (issue 23, item 1): a results
folder that cannot be written is refused before anything runs, a disk that
fills while results are written leaves the previous complete files, and the
command says so in one line.

A read-only folder and a full disk are simulated by wrapping ``open``,
``os.open`` and ``os.mkdir`` (the tests run as root, which no file mode
stops): :func:`read_only` and :func:`disk_fills`, shared with
``tests/test_campaign_safety.py``.
"""

import builtins
import errno
import io
import os
from pathlib import Path

import pytest

from study import results as res
from tooling.cli import main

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


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


# ---------------------------------------------------------------------------


def test_write_atomic_keeps_the_previous_file_when_the_disk_fills(tmp_path, monkeypatch):
    path = tmp_path / "results.csv"
    path.write_text("the previous complete file\n")
    disk_fills(monkeypatch, {res.temporary_name(path).name}, room=10)
    with pytest.raises(res.ResultsError) as info:
        res.write_text_atomic(path, "a new and much longer file\n" * 100)
    assert str(info.value) == f"cannot write {path} (No space left on device)"
    assert path.read_text() == "the previous complete file\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv"]   # no leftover
    new = tmp_path / "new.csv"                 # none before: none after, never a part of one
    disk_fills(monkeypatch, {res.temporary_name(new).name}, room=10)
    with pytest.raises(res.ResultsError):
        res.write_text_atomic(new, "x" * 100)
    assert not new.exists()


def test_check_writable_names_the_folder_and_the_reason(tmp_path, monkeypatch):
    assert res.check_writable(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert list((tmp_path / "a" / "b").iterdir()) == []      # the probe is gone
    (tmp_path / "file").write_text("x")
    with pytest.raises(res.ResultsError, match="file: cannot write results there"):
        res.check_writable(tmp_path / "file")
    ro = tmp_path / "ro"
    ro.mkdir()
    read_only(monkeypatch, ro)
    for folder in (ro, ro / "sub"):
        with pytest.raises(res.ResultsError) as info:
            res.check_writable(folder)
        assert str(info.value) == f"{folder}: cannot write results there (Read-only file system)"


def test_run_into_a_read_only_folder_is_refused_before_anything_runs(tmp_path, monkeypatch,
                                                                      capsys, built_fmus):
    import study.runner

    def must_not_run(*args, **kwargs):
        raise AssertionError("a run started")

    ro = tmp_path / "ro"
    ro.mkdir()
    monkeypatch.setattr(study.runner, "run", must_not_run)
    read_only(monkeypatch, ro)
    assert main(["run", "--no-build", "--no-figures", "--quiet", "--results", str(ro)]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "cannot write results there (Read-only file system)" in line and str(ro) in line


def test_disk_full_while_writing_keeps_the_previous_results_and_says_so(tmp_path, monkeypatch,
                                                                         capsys, built_fmus):
    args = ["run", "--no-build", "--no-figures", "--quiet", "--results", str(tmp_path)]
    main(args)
    folder = tmp_path / "paper_square_wave"
    before = {name: (folder / name).read_bytes() for name in ("results.csv", "metrics.json")}
    assert len(before["results.csv"]) > 100_000
    capsys.readouterr()
    disk_fills(monkeypatch, {"results.csv", res.temporary_name(folder / "results.csv").name},
               room=5000)
    assert main(args) == 1
    line = one_error_line(capsys.readouterr().err)
    assert "results.csv (No space left on device)" in line and "not saved" in line, line
    for name, content in before.items():   # the previous complete set, not a truncated file
        assert (folder / name).read_bytes() == content, name
    assert sorted(p.name for p in folder.iterdir()) == ["metrics.json", "results.csv"]

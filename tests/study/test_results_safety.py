"""Results are never lost or silently truncated (issue 23, item 1): a results
folder that cannot be written is refused before anything runs, a disk that
fills while results are written leaves the previous complete files, and the
command says so in one line.

A read-only folder and a full disk are simulated (``tests/faults.py``).
"""

import pytest

from study import results as res
from tooling.cli import main
from faults import disk_fills, read_only
from helpers import one_error_line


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

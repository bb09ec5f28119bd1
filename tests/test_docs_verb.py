"""``python build.py docs`` (``tooling/docs.py``, ``tooling/cli.py``): it works on a
fresh clone, and it writes nothing until everything it writes is computed."""

import os
import subprocess
import sys
import types
from pathlib import Path

import pytest

from tooling import cli, doc_tables, docs

ROOT = Path(__file__).resolve().parent.parent
PAPER_FIGURES = sorted((ROOT / "docs" / "figures").glob("paper_square_wave_*.png"))
WRITTEN = [docs.README, docs.FMUS, doc_tables.DOC, *PAPER_FIGURES]


@pytest.mark.fmu
def test_docs_in_a_fresh_clone_runs_and_touches_only_its_own_files(tmp_path):
    """A clone of this worktree's HEAD: the verb builds the FMUs (compiled), runs the
    paper scenario after importing the adapters' sources for docs/plant.md, and
    exits 0 with every criterion met; only the files it owns may change."""
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", "--no-checkout", str(ROOT), str(clone)], check=True)
    subprocess.run(["git", "-C", str(clone), "checkout", "-q", "--detach", head], check=True)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([sys.executable, "build.py", "docs"], cwd=clone, env=env,
                          capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    assert done.stdout.splitlines()[-1].startswith("README.md ")
    status = subprocess.run(["git", "-C", str(clone), "status", "--porcelain"],
                            capture_output=True, text=True, check=True).stdout.splitlines()
    owned = {str(p.relative_to(ROOT)) for p in WRITTEN}
    assert {line[3:] for line in status} <= owned, status
    readme = (clone / "README.md").read_text()
    begin, end = docs.markers("paper-results")
    block = readme.split(begin)[1].split(end)[0]
    assert "| pass |" in block and "FAIL" not in block and "n/a" not in block, block
    for figure in PAPER_FIGURES:
        assert (clone / figure.relative_to(ROOT)).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.fmu   # the run is stubbed, the FMUs it prepares are the built ones
def test_a_paper_run_that_stops_writes_nothing_and_is_one_line(monkeypatch, capsys):
    """An FMU error mid-run (as item 7 of issue 23 caused): exit 1, one line naming the
    run and the first line of its error; README.md, docs/fmus.md, docs/plant.md and the
    figures keep their bytes (they were overwritten with INCOMPLETE figures, then a traceback)."""
    import study.runner
    import tooling.build

    before = {path: path.read_bytes() for path in WRITTEN}
    monkeypatch.setattr(tooling.build, "build_all", lambda **_: [])
    stopped = types.SimpleNamespace(complete=False, simulated_time=12.5,
                                    error="FMU 'plant': fmi2DoStep returned fmi2Fatal\n"
                                          "Traceback (most recent call last): ...")
    monkeypatch.setattr(study.runner, "run", lambda *a, **k: stopped)
    monkeypatch.setattr(doc_tables, "render", lambda text: text + "changed\n")
    assert cli.main(["docs"]) == cli.EXIT_FAILED
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: docs: the paper_square_wave run stopped at t = 12.5 s: FMU 'plant': "
                   "fmi2DoStep returned fmi2Fatal; nothing written"]
    assert {path: path.read_bytes() for path in WRITTEN} == before


def test_replace_files_leaves_every_target_as_it_was_when_one_cannot_be_written(tmp_path):
    first, second = tmp_path / "a.md", tmp_path / "b.md"
    first.write_text("old a")
    second.write_text("old b")
    blocked = tmp_path / "file" / "c.png"          # its folder is a file: cannot be written
    (tmp_path / "file").write_text("")
    with pytest.raises(OSError):
        docs.replace_files({first: b"new a", second: b"new b", blocked: b"png"})
    assert (first.read_text(), second.read_text()) == ("old a", "old b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.md", "b.md", "file"]
    docs.replace_files({first: b"new a", second: b"new b"})
    assert (first.read_text(), second.read_text()) == ("new a", "new b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.md", "b.md", "file"]

"""A machine without a C compiler (README.md, "Two commands"): the FMUs' FMI binary is C, so
a build that has an FMU to make stops with one line (exit 2) before it announces or
builds anything; FMUs that are up to date run without a compiler.

Observed in child processes whose PATH is a folder holding only ``python`` (and
no ``CC``)."""

import os
import subprocess
import sys

import pytest

from tooling import build
from helpers import ROOT, build_py


@pytest.fixture
def no_compiler_env(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python").symlink_to(os.path.realpath(sys.executable))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "CC")}
    env["PATH"] = str(bin_dir)
    return env


_BUILD_INTO = r"""
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from tooling import build, cli
fmus = Path(sys.argv[2])
build.FMU_DIR, build.HASH_FILE = fmus, fmus / ".build-hashes.json"
sys.exit(cli.main(sys.argv[3:]))
"""


@pytest.mark.parametrize("verb", [["build"], ["build", "--runtime", "python"],
                                  ["run", "--no-figures", "--quiet"]])
def test_without_a_compiler_a_build_is_one_line_and_exit_2(no_compiler_env, tmp_path, verb):
    fmus = tmp_path / "fmus"
    done = subprocess.run(["python", "-c", _BUILD_INTO, str(ROOT), str(fmus), *verb],
                          cwd=tmp_path, env=no_compiler_env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 2, done.stdout + done.stderr
    assert done.stderr.splitlines() == [
        f"{verb[0]}: no C compiler: 'cc' is not on the PATH (install gcc, or set CC); "
        + build.NO_COMPILER]
    assert "pythonfmu" not in done.stderr and "pure-Python" not in done.stderr
    assert not fmus.exists() or not any(fmus.glob("*.fmu"))


def test_without_a_compiler_up_to_date_fmus_run(built_fmus, no_compiler_env, tmp_path):
    """``python build.py run`` (which builds on the way) with the built FMUs up to date."""
    text = (ROOT / "scenarios" / "paper_square_wave.toml").read_text().split("[[criteria]]")[0]
    scenario = tmp_path / "short.toml"
    scenario.write_text(text.replace('name = "paper_square_wave"', 'name = "short"')
                        .replace("stop_time = 200.0", "stop_time = 1.0"))
    done = build_py("run", str(scenario), "--results", str(tmp_path / "results"), "--no-figures",
                    cwd=tmp_path, env=no_compiler_env, python="python")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "HypersonicVehicle: up to date" in done.stderr and ": built" not in done.stderr
    assert (tmp_path / "results" / "short" / "results.csv").is_file()
    assert not (tmp_path / "results" / "short" / "INCOMPLETE").exists()


def test_the_build_compiles_the_masters_c_loop_or_says_in_one_line_why_not(tmp_path, monkeypatch):
    """``build`` leaves the master's C loop built for runs and campaign workers;
    without a compiler it says so in one line and the build goes on."""
    from cosim import native as master_native
    from tooling import build

    target = tmp_path / "_ticks-test.so"
    monkeypatch.setattr(master_native, "ticks_target", lambda dest_dir=None: target)
    compiled = []
    monkeypatch.setattr(master_native, "compile_ticks",
                        lambda dest_dir=None: compiled.append(target) or target)
    lines: list[str] = []
    build._compile_master_loop(lines.append)
    assert compiled == [target] and len(lines) == 1 and lines[0].startswith("master's C loop: built")

    def no_compiler(dest_dir=None):
        raise master_native.NativeBuildError("no C compiler: 'cc' is not on the PATH")
    monkeypatch.setattr(master_native, "compile_ticks", no_compiler)
    lines.clear()
    build._compile_master_loop(lines.append)
    assert lines == ["master's C loop: not built (no C compiler: 'cc' is not on the PATH); "
                     "runs use its Python loop (the same results)"]
    target.write_bytes(b"")
    lines.clear()
    build._compile_master_loop(lines.append)
    assert lines == []

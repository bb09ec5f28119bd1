"""An FMU handed to anyone runs (issue 18): nothing of the build machine in
it, any CPython 3.9+ found at run time, self-contained FMUs with no Python on
the machine, one line when it cannot run, glibc 2.17, 0644.

"Another machine" is this one with the build's Python hidden: a mount
namespace (``unshare -m``, root) binds empty folders over it
(tests/portable_host.py).  Results are compared bit for bit with the build
Python's own run (same machine, same libm).
"""

from __future__ import annotations

import getpass
import hashlib
import json
import os
import re
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import portable_host as ph
from tooling import native, self_contained
from helpers import FMU_NAMES, ROOT

STEPS = 50
NO_UNSHARE = ph.can_unshare()
needs_unshare = pytest.mark.skipif(NO_UNSHARE is not None, reason=str(NO_UNSHARE))


# ---------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def contained(built_fmus):
    """The self-contained FMUs and SSP (``build.py build --self-contained``)."""
    fmus = [built_fmus[m] for m in FMU_NAMES]
    written = self_contained.build_system(fmus, log=lambda *_: None)
    return {p.stem: p for p in written}


@pytest.fixture(scope="module")
def unzipped(built_fmus, contained, tmp_path_factory):
    root = tmp_path_factory.mktemp("portable")
    return {(kind, m): ph.extract(fmus[m], root / kind / m)
            for kind, fmus in (("default", built_fmus), ("contained", contained)) for m in FMU_NAMES}


@pytest.fixture(scope="module")
def reference(c_host, unzipped):
    """Each FMU's results in the C host, run by the build's own Python."""
    env = {"HSV_FMU_PYTHON": str(self_contained.libpython())}
    out = {}
    for m in FMU_NAMES:
        step, outputs = ph.HOST_RUNS[m]
        run = ph.run_host(c_host, unzipped["default", m], m, STEPS, step, outputs, env=env)
        assert run.returncode == 0, run.stdout + run.stderr
        out[m] = ph.results(run)
    return out


def _archives(built_fmus, contained):
    from interop import ssp

    default_ssp = ssp.ssp_path(Path(built_fmus[FMU_NAMES[0]]).parent)
    contained_ssp = ssp.ssp_path(Path(contained[FMU_NAMES[0]]).parent)
    return [*built_fmus.values(), default_ssp, *contained.values(), contained_ssp]


# ---------------------------------------------------------------- what the archives hold
def test_no_path_or_user_of_the_build_machine_in_any_file_of_any_fmu_or_ssp(built_fmus, contained):
    needles = {str(ROOT), sys.prefix, sys.base_prefix, str(Path(sys.base_prefix).resolve()),
               str(ph.PYENV_VERSIONS), os.environ.get("VIRTUAL_ENV", ""), str(Path.home()) + "/",
               f"/home/{getpass.getuser()}/"}
    needles = sorted(n.encode() for n in needles if len(n) > 2 and n not in ("/", "/usr", "/usr/local"))
    found = []
    for archive in _archives(built_fmus, contained):
        stack = [(archive.name, zipfile.ZipFile(archive))]
        while stack:
            where, zf = stack.pop()
            for name in zf.namelist():
                data = zf.read(name)
                if name.endswith((".fmu", ".zip")):
                    import io
                    stack.append((f"{where}!{name}", zipfile.ZipFile(io.BytesIO(data))))
                    continue
                found += [f"{where}!{name}: {n.decode()}" for n in needles if n in data]
    assert not found, found[:10]


def test_fmus_and_ssps_are_readable_by_every_user(built_fmus, contained):
    modes = {p.name if p.parent.name == "fmus" else f"{p.parent.name}/{p.name}": stat.S_IMODE(p.stat().st_mode)
             for p in _archives(built_fmus, contained)}
    assert all(mode & 0o444 == 0o444 and not mode & 0o022 for mode in modes.values()), modes


def test_fmus_carry_only_the_binary_the_project_builds_and_tests(built_fmus, contained):
    for fmu in [*built_fmus.values(), *contained.values()]:
        with zipfile.ZipFile(fmu) as zf:
            binaries = [n for n in zf.namelist() if n.startswith("binaries/") and not n.endswith("/")]
            record = zf.read("resources/fmi2_python.txt").decode()
        identifier = fmu.stem
        assert binaries == [f"binaries/linux64/{identifier}.so"], (fmu, binaries)
        keys = {line.partition("=")[0] for line in record.splitlines()}
        assert keys <= {"module", "class", "guid", "error_class", "python"}, (fmu, record)


@pytest.mark.fmu
def test_binary_needs_glibc_2_17_at_most_and_takes_dlopen_at_its_first_version():
    binary = native.compile_binary()
    assert native.glibc_floor(binary) <= (2, 17)
    table = subprocess.run(["objdump", "-T", str(binary)], capture_output=True, text=True, check=True).stdout
    for name in native.DL_FUNCTIONS:
        assert re.search(rf"GLIBC_2\.2\.5\)?\s+{name}$", table, re.M), (name, table)
    needed = subprocess.run(["objdump", "-p", str(binary)], capture_output=True, text=True).stdout
    assert "NEEDED               libdl.so.2" in needed
    assert "RPATH" not in needed and "RUNPATH" not in needed


@pytest.mark.hosts
def test_pyconfig_layout_table_matches_the_headers_of_every_python_here(tmp_path):
    """The binary sets four PyConfig fields by offset (they move between minor
    versions); each Python with headers on this machine is measured."""
    source = (ROOT / "fmu_common" / "native" / "python_host.c").read_text()
    table = {int(m[0]): tuple(int(x) for x in m[1:]) for m in
             re.findall(r"\{(\d+), (\d+), (\d+), (\d+), (\d+), (\d+)\}", source)}
    probe = tmp_path / "probe.c"
    probe.write_text('#include <Python.h>\n#include <stddef.h>\n#include <stdio.h>\nint main(void){'
                     'printf("%d %zu %zu %zu %zu %zu", PY_MINOR_VERSION, sizeof(PyConfig), '
                     'offsetof(PyConfig, home), offsetof(PyConfig, install_signal_handlers), '
                     'offsetof(PyConfig, parse_argv), offsetof(PyConfig, user_site_directory));}\n')
    includes = sorted(ph.PYENV_VERSIONS.glob("3.*/include/python3.*")) + sorted(Path("/usr/include").glob("python3.*"))
    measured = {}
    for include in includes:
        version = re.fullmatch(r"python3\.(\d+)", include.name)
        if not (include / "Python.h").is_file() or not version or int(version[1]) < 9:
            continue
        exe = tmp_path / include.parent.parent.name
        subprocess.run([native.compiler(), f"-I{include}", str(probe), "-o", str(exe)], check=True,
                       capture_output=True)
        minor, *layout = (int(x) for x in subprocess.run([str(exe)], capture_output=True, text=True,
                                                           check=True).stdout.split())
        if minor >= 9:
            measured[str(include)] = (minor, tuple(layout))
    assert measured, "no Python headers on this machine"
    wrong = {k: v for k, v in measured.items() if v[0] in table and table[v[0]] != v[1]}
    assert not wrong, wrong
    assert {v[0] for v in measured.values()} <= set(table), "a minor version without a layout row"


# ---------------------------------------------------------------- another machine: the build's Python hidden
def _others():
    return sorted(ph.other_pythons().items())


@pytest.mark.hosts
@needs_unshare
@pytest.mark.parametrize("model", FMU_NAMES)
def test_with_the_build_python_hidden_the_c_host_runs_each_fmu_with_every_other_python(
        c_host, unzipped, reference, model, tmp_path):
    """No setting: the loader's libpython (Debian's 3.11); then each other
    CPython through HSV_FMU_PYTHON (its executable): bit-identical results."""
    step, outputs = ph.HOST_RUNS[model]
    hide = [ph.BUILD_PYTHON]
    runs = {"found by the loader": {}}
    runs.update({f"HSV_FMU_PYTHON={exe}": {"HSV_FMU_PYTHON": str(exe)} for _, exe in _others()})
    for label, env in runs.items():
        run = ph.run_host(c_host, unzipped["default", model], model, STEPS, step, outputs, env=env,
                          hide=hide, empty=tmp_path)
        if label == "found by the loader" and "no Python 3.9 or newer found" in run.stdout:
            continue  # a machine with no system libpython: the pyenv ones below still run
        assert run.returncode == 0, (label, run.stdout[-2000:], run.stderr[-2000:])
        assert ph.results(run) == reference[model], label


_FMPY_RUN = r"""
import hashlib, json, sys
from fmpy import read_model_description, simulate_fmu
out = {}
for path in sys.argv[1:]:
    messages = []
    def logger(env, name, status, category, message):
        messages.append(message.decode() if isinstance(message, bytes) else message)
    md = read_model_description(path)
    result = simulate_fmu(path, debug_logging=True, logger=logger)
    # per column (fmpy versions differ in the columns they record, not in their values)
    out[md.modelName] = {"hash": {n: hashlib.sha256(result[n].astype("f8").tobytes()).hexdigest()
                                  for n in result.dtype.names},
                         "rows": len(result),
                         "runtime": [m for m in messages if m.startswith("runtime:")]}
import fmpy
out["fmpy"] = fmpy.__version__
print("@@" + json.dumps(out))
"""


def _fmpy_venv(python: Path) -> Path:
    """A venv of ``python`` with fmpy and what ``simulate_fmu`` imports, kept in fmus/.hosts/."""
    folder = ROOT / "fmus" / ".hosts" / f"fmpy-{python.name}{'-system' if python.parent == Path('/usr/bin') else ''}"
    exe = folder / "bin" / "python"
    if exe.is_file() and subprocess.run([str(exe), "-c", "import fmpy.simulation"],
                                        capture_output=True).returncode == 0:
        return exe
    subprocess.run([str(python), "-m", "venv", "--clear", str(folder)], check=True, capture_output=True)
    pip = [str(exe), "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    fmpy_version = next(l.split("==")[1].strip() for l in (ROOT / "requirements.txt").read_text().splitlines()
                        if l.startswith("fmpy=="))
    # The project's fmpy where it supports that Python, else the newest that does
    # (fmpy 0.3.32 needs 3.10; 3.9 gets 0.3.21).
    attempts = (["--no-deps", f"fmpy=={fmpy_version}"], ["--no-deps", "fmpy"])
    for args in attempts:
        done = subprocess.run(pip + args, capture_output=True, text=True, timeout=600)
        if done.returncode == 0:
            break
    else:
        pytest.skip(f"cannot install fmpy for {python}: {done.stderr.strip()[-300:]}")
    done = subprocess.run(pip + ["numpy", "lxml", "attrs", "msgpack"], capture_output=True, text=True,
                          timeout=600)
    if done.returncode != 0:
        pytest.skip(f"cannot install fmpy's dependencies for {python}: {done.stderr.strip()[-300:]}")
    return exe


def _fmpy_results(python: Path, fmus, hide=None, empty=None) -> dict:
    command = [str(python), "-c", _FMPY_RUN, *map(str, fmus)]
    if hide:
        command = ph.hidden_command(command, hide, empty)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    done = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env, cwd=empty or None)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    return json.loads(done.stdout[done.stdout.rindex("@@") + 2:])


@pytest.fixture(scope="module")
def fmpy_reference(built_fmus):
    return _fmpy_results(Path(sys.executable), [built_fmus[m] for m in FMU_NAMES])


def test_fmpy_in_the_build_python_says_it_runs_the_compiled_runtime(fmpy_reference):
    for model in FMU_NAMES:
        got = fmpy_reference[model]
        assert got["runtime"] and got["runtime"][0].startswith("runtime: compiled"), (model, got)


@pytest.mark.hosts
@needs_unshare
@pytest.mark.parametrize("label", [m for m, _ in _others()] or ["none"])
def test_fmpy_under_every_other_cpython_runs_each_fmu_bit_identically_with_the_build_python_hidden(
        label, built_fmus, fmpy_reference, tmp_path):
    if label == "none":
        pytest.skip("no CPython 3.9+ other than the build's on this machine")
    minor = label.split("-")[0]
    python = _fmpy_venv(ph.other_pythons()[label])
    got = _fmpy_results(python, [built_fmus[m] for m in FMU_NAMES], hide=[ph.BUILD_PYTHON], empty=tmp_path)
    for model in FMU_NAMES:
        line = got[model]["runtime"]
        if minor == ph.build_minor():  # the compiled runtime's own minor: it loads there too
            assert line and line[0].startswith(f"runtime: compiled (mypyc extensions) in Python {minor}."), \
                (label, model, line)
        else:
            assert line and line[0].startswith(f"runtime: Python sources in Python {minor}.") and \
                "compiled runtime is for cpython-3" in line[0], (label, model, line)
        if got["fmpy"] != fmpy_reference["fmpy"]:
            continue  # another fmpy drives the FMU otherwise (3.9: 0.3.21); the C host test compares
        mine, theirs = got[model]["hash"], fmpy_reference[model]["hash"]
        common = sorted(set(mine) & set(theirs))
        assert got[model]["rows"] == fmpy_reference[model]["rows"] and len(common) > 1, (minor, model)
        assert {n: mine[n] for n in common} == {n: theirs[n] for n in common}, (minor, model)


# ---------------------------------------------------------------- no Python at all
@needs_unshare
@pytest.mark.parametrize("model", FMU_NAMES)
def test_self_contained_fmus_run_20_times_on_a_machine_with_no_python(c_host, unzipped, reference, model, tmp_path):
    step, outputs = ph.HOST_RUNS[model]
    hide = ph.every_python()
    for i in range(20):
        run = ph.run_host(c_host, unzipped["contained", model], model, STEPS, step, outputs, hide=hide,
                          empty=tmp_path)
        assert run.returncode == 0, (i, run.stdout[-2000:], run.stderr[-2000:])
        assert ph.results(run) == reference[model], i


@needs_unshare
def test_no_python_findable_is_one_fmi2error_line_naming_the_setting(c_host, unzipped, tmp_path):
    step, outputs = ph.HOST_RUNS["OuterLoop"]
    run = ph.run_host(c_host, unzipped["default", "OuterLoop"], "OuterLoop", 2, step, outputs,
                      hide=ph.every_python(), empty=tmp_path)
    assert run.returncode != 0
    lines = ph.logged(run)
    assert len(lines) == 1 and "status=3 category=logStatusError" in lines[0], (run.stdout, run.stderr)
    assert "fmi2Instantiate: no Python 3.9 or newer found" in lines[0] and "HSV_FMU_PYTHON" in lines[0], lines
    assert "tried:" in lines[0]


def test_a_setting_that_names_no_usable_python_is_one_line_naming_it(c_host, unzipped, tmp_path):
    step, outputs = ph.HOST_RUNS["CommandGenerator"]
    old = ph.PYENV_VERSIONS / "3.8.18" / "bin" / "python3.8"
    cases = {"/nowhere/libpython3.12.so.1.0": "HSV_FMU_PYTHON=/nowhere/libpython3.12.so.1.0 is not a usable Python",
             "/nowhere/python3": "HSV_FMU_PYTHON=/nowhere/python3 is not a usable Python: /nowhere/python3: "
                                 "No such file or directory"}
    if old.is_file():
        cases[str(old)] = "Python 3.8 (3.9 or newer needed)"
    for setting, expected in cases.items():
        run = ph.run_host(c_host, unzipped["default", "CommandGenerator"], "CommandGenerator", 2, step, outputs,
                          env={"HSV_FMU_PYTHON": setting})
        lines = ph.logged(run)
        assert run.returncode != 0 and len(lines) == 1, (setting, run.stdout)
        assert expected in lines[0] and "status=3" in lines[0], (setting, lines)


@pytest.mark.hosts
def test_a_python_host_older_than_3_9_gets_one_line(unzipped):
    old = ph.PYENV_VERSIONS / "3.8.18" / "bin" / "python3.8"
    if not old.is_file():
        pytest.skip("no Python 3.8 on this machine")
    folder, guid, _ = unzipped["default", "OuterLoop"]
    script = r"""
import ctypes, sys
lib = ctypes.CDLL(sys.argv[1], mode=ctypes.RTLD_GLOBAL)
LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
lines = []
@LOGGER
def log(env, name, status, category, message):
    lines.append((status, message.decode()))
class Callbacks(ctypes.Structure):
    _fields_ = [("logger", LOGGER), ("allocate", ctypes.c_void_p), ("free", ctypes.c_void_p),
                ("step", ctypes.c_void_p), ("env", ctypes.c_void_p)]
lib.fmi2Instantiate.restype = ctypes.c_void_p
cb = Callbacks(log, None, None, None, None)
c = lib.fmi2Instantiate(b"old", 1, sys.argv[2].encode(), ("file://" + sys.argv[3]).encode(),
                        ctypes.byref(cb), 0, 0)
print(repr((c, lines)))
"""
    done = subprocess.run([str(old), "-c", script, str(folder / "binaries" / "linux64" / "OuterLoop.so"), guid,
                           str(folder / "resources")], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    handle, lines = eval(done.stdout)
    assert handle is None and len(lines) == 1 and lines[0][0] == 3, lines
    assert "the process runs Python 3.8" in lines[0][1] and "needs CPython 3.9 or newer" in lines[0][1], lines


def test_a_missing_module_is_one_line_naming_it(c_host, unzipped, tmp_path):
    others = _others()
    if not others:
        pytest.skip("no CPython other than the build's (the build's has pythonfmu installed)")
    folder, guid, vr = unzipped["default", "OuterLoop"]
    broken = tmp_path / "OuterLoop"
    subprocess.run(["cp", "-r", str(folder), str(broken)], check=True)
    subprocess.run(["rm", "-r", str(broken / "resources" / "pythonfmu")], check=True)
    minor, exe = others[-1]
    step, outputs = ph.HOST_RUNS["OuterLoop"]
    run = ph.run_host(c_host, (broken, guid, vr), "OuterLoop", 2, step, outputs, env={"HSV_FMU_PYTHON": str(exe)})
    lines = ph.logged(run)
    assert run.returncode != 0 and len(lines) == 1, run.stdout
    assert "status=3" in lines[0] and f"module 'pythonfmu' not found in Python {minor}." in lines[0], lines


# ---------------------------------------------------------------- the self-contained system in the master
def test_self_contained_ssp_runs_in_the_master_equal_to_the_default_build(built_fmus, contained, tmp_path):
    from study.runner import prepare, run
    from study.scenario import load_scenario
    from interop import ssp

    with zipfile.ZipFile(ssp.ssp_path(Path(contained[FMU_NAMES[0]]).parent)) as zf:
        for name in zf.namelist():
            if name.endswith(".fmu"):
                (tmp_path / Path(name).name).write_bytes(zf.read(name))
    scenario = load_scenario("paper_square_wave")
    default = run(prepare(scenario))
    mine = run(prepare(scenario, tmp_path))
    assert default.data.dtype == mine.data.dtype
    assert hashlib.sha256(default.data.tobytes()).digest() == hashlib.sha256(mine.data.tobytes()).digest()

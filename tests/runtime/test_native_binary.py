"""The project's own FMI 2.0 binary (fmu_common/native/fmi2_python.c, issue 9).

Through fmpy (the test process's own interpreter) and through a small C host
(tests/c_host/host.c, compiled here) run with an empty environment: statuses
(fmi2Error, fmi2Discard, fmi2Fatal), reset, FMU state, logging, threads,
lifetime (free and instantiate again, dlclose and dlopen, 1000 cycles), and
every load order of the four FMUs (issue 10 item 1).
"""

from __future__ import annotations

import ctypes
import itertools
import json
import os
import subprocess
import sys
import threading
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import portable_host
from fmi_host import Probe, split_serialized_state
from tooling import native
from helpers import FMU_NAMES, ROOT, build_py


# ---------------------------------------------------------------- fixtures
def build_probe(folder: Path) -> Path:
    """tests/runtime/native_fmus/probe_native_fmu.py as an FMU (bundling fmu_common for FmuError)."""
    from tooling import fmu_writer

    return fmu_writer.write_fmu(ROOT / "tests" / "runtime" / "native_fmus" / "probe_native_fmu.py", folder,
                                native.compile_binary(), [ROOT / "fmu_common"])


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    return build_probe(tmp_path_factory.mktemp("probe"))


# ---------------------------------------------------------------- the binary itself
@pytest.mark.fmu
def test_binary_links_no_python_symbol_and_exports_only_fmi2():
    so = native.compile_binary()
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(so)], capture_output=True,
                               text=True, check=True).stdout
    assert not [l for l in undefined.splitlines() if "Py" in l], undefined
    exported = [line.split()[-1] for line in subprocess.run(
        ["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True).stdout.splitlines()]
    # the 25 common, 9 co-simulation and 10 Model Exchange functions of FMI 2.0, nothing else
    assert len(exported) == 44 and all(s.startswith("fmi2") for s in exported), exported
    assert {"fmi2SetTime", "fmi2GetDerivatives", "fmi2CompletedIntegratorStep"} <= set(exported)


def test_every_fmu_carries_the_binary_and_the_record(built_fmus):
    so = native.compile_binary().read_bytes()
    for name, fmu in built_fmus.items():
        with zipfile.ZipFile(fmu) as zf:
            assert [n for n in zf.namelist() if n.startswith("binaries/")] == [
                f"binaries/linux64/{name}.so"]
            assert zf.read(f"binaries/linux64/{name}.so") == so
            record = zf.read("resources/fmi2_python.txt").decode()
            md = zf.read("modelDescription.xml").decode()
        assert f"class={name}\n" in record and f"module=" in record and "home=" not in record
        assert 'providesDirectionalDerivative="false"' in md and 'canRunAsynchronuously="false"' in md


def test_build_hash_covers_every_c_file(tmp_path, monkeypatch):
    from tooling import build

    source = build.FMU_SOURCES[0]
    before = build.build_hash(source)
    for group in ("SOURCES", "SOURCES3", "HEADERS"):
        files = getattr(native, group)
        for i, path in enumerate(files):
            changed = tmp_path / path.name
            changed.write_text(path.read_text() + "\n/* changed */\n")
            with monkeypatch.context() as patch:
                patch.setattr(native, group, files[:i] + (changed,) + files[i + 1:])
                assert build.build_hash(source) != before, path.name


def test_the_build_compiles_every_c_file_of_the_binary():
    """A file added to fmu_common/native is compiled and hashed, or the build names it."""
    listed = {p.name for p in (*native.SOURCES, *native.SOURCES3, *native.HEADERS)}
    present = {p.name for p in native.NATIVE.iterdir() if p.suffix in (".c", ".h")}
    assert listed == present
    assert all(p.name.startswith("fmi3_") for p in (*native.SOURCES3, native.HEADERS[1]))
    assert not any(p.name.startswith("fmi3_") for p in native.SOURCES)


def test_a_refusal_is_raised_not_logged_by_python():
    """One logger: the slave raises FmuError and the binary logs its message
    once; the Python side queues nothing for it (a queued copy would reach the
    host a second time)."""
    from fmu_common.base import FmuError
    from plant.hsv_plant_fmu import HypersonicVehicle

    fmu = HypersonicVehicle(instance_name="one")
    with pytest.raises(FmuError, match="^HypersonicVehicle 'one': fmi2EnterInitializationMode"):
        fmu.enter_initialization_mode()
    assert fmu.phase == "error" and fmu.log_queue == []


@pytest.mark.fmu
def test_missing_compiler_and_headers_are_one_line(monkeypatch, tmp_path):
    from tooling import build

    monkeypatch.setenv("CC", "no-such-cc")
    with pytest.raises(native.NativeBuildError, match=r"^no C compiler: 'no-such-cc' is not on the PATH"):
        native.compile_binary(tmp_path)
    monkeypatch.delenv("CC")
    monkeypatch.setattr(native.sysconfig, "get_paths", lambda: {"include": str(tmp_path)})
    with pytest.raises(native.NativeBuildError) as info:
        native.compile_binary(tmp_path)
    assert str(info.value).startswith(f"no Python headers: {tmp_path / 'Python.h'} is missing")
    assert "\n" not in str(info.value)
    done = build_py("build", env={**os.environ, "CC": "no-such-cc"})
    # up to date: no compiler needed; with --force the one line and exit 2
    forced = build_py("build", "--force", env={**os.environ, "CC": "no-such-cc"})
    assert done.returncode == 0, done.stderr
    assert forced.returncode == 2 and forced.stderr.strip().splitlines() == [
        "build: no C compiler: 'no-such-cc' is not on the PATH (install gcc, or set CC); "
        + build.NO_COMPILER]


# ---------------------------------------------------------------- statuses through fmpy
def test_fmu_error_is_fmi2error_logged_once_then_reset_equals_a_fresh_run(probe):
    p = Probe(probe).start()
    assert p.step(0.0) == 0 and p.x() == pytest.approx(0.1)
    assert p.set_int("mode", 2) == 0
    assert p.step(0.1) == 3                                   # fmi2Error
    errors = [m for m in p.messages if m[0] >= 3]
    assert errors == [(3, "logStatusError", "ProbeNative 'probe': at t = 0.1 s mode 2 refuses")]
    assert p.status("Reset") == 0                             # a fresh Python object
    p.start()
    for i in range(3):
        assert p.step(0.1 * i) == 0
    fresh = Probe(probe, name="fresh").start()
    for i in range(3):
        fresh.step(0.1 * i)
    assert p.x() == fresh.x() and p.slave.getInteger([p.vr["n"]]) == [3]
    assert p.status("Terminate") == 0
    p.slave.freeInstance()
    fresh.slave.terminate()
    fresh.slave.freeInstance()


def test_after_fmi2error_a_saved_state_is_restored(probe):
    p = Probe(probe).start()
    p.step(0.0)
    state = p.slave.getFMUstate()
    p.set_int("mode", 2)
    assert p.step(0.1) == 3
    p.slave.setFMUstate(state)                                # mode 0 again, x = 0.1
    assert p.step(0.1) == 0 and p.x() == pytest.approx(0.2)
    p.slave.freeFMUstate(state)
    p.slave.terminate()
    p.slave.freeInstance()


def test_the_fmus_refusal_is_one_clean_line(built_fmus):
    """issue 10 item 10: no second copy, no "Fatal py exception ... unknown error"."""
    p = Probe(built_fmus["HypersonicVehicle"], name="plant")
    assert p.status("DoStep", ctypes.c_double(0.0), ctypes.c_double(0.01), ctypes.c_int(1)) == 3
    assert [m[1:] for m in p.messages if m[0] >= 3] == [
        ("logStatusError", "HypersonicVehicle 'plant': fmi2DoStep is not allowed in state "
                           "'instantiated' (initialization has not ended)")]
    p.slave.freeInstance()


def test_errors_are_logged_with_logging_off_and_debug_messages_are_not(probe):
    p = Probe(probe, logging_on=False).start()
    p.set_int("mode", 4)
    assert p.step(0.0) == 0 and p.messages == []              # debug logging off
    p.slave.setDebugLogging(True, ["logAll"])
    assert p.step(0.1) == 0
    # '%' escaped: the host may pass the message to printf as a format
    assert p.messages == [(0, "logAll", "100%% of the step, label %%s")]
    p.messages.clear()
    p.slave.setDebugLogging(False, [])
    p.set_int("mode", 2)
    assert p.step(0.2) == 3 and [m[:2] for m in p.messages] == [(3, "logStatusError")]
    bad = (ctypes.c_char_p * 1)(b"noSuchCategory")
    assert p.status("SetDebugLogging", ctypes.c_int(1), ctypes.c_size_t(1), bad) == 3
    assert "unknown log category 'noSuchCategory'" in p.messages[-1][2]
    p.slave.freeInstance()


def test_do_step_declining_is_discard(probe):
    p = Probe(probe).start()
    p.set_int("mode", 1)
    assert p.step(0.0) == 2                                   # fmi2Discard
    status = ctypes.c_int(-1)
    assert p.status("GetStatus", ctypes.c_int(0), ctypes.byref(status)) == 0 and status.value == 2
    terminated = ctypes.c_int(-1)
    assert p.status("GetBooleanStatus", ctypes.c_int(3), ctypes.byref(terminated)) == 0
    assert terminated.value == 0
    p.set_int("mode", 0)
    assert p.step(0.0) == 0
    last = ctypes.c_double(-1)
    assert p.status("GetRealStatus", ctypes.c_int(2), ctypes.byref(last)) == 0
    assert last.value == pytest.approx(0.1)
    p.slave.freeInstance()


def test_an_unexpected_exception_is_fatal_with_its_traceback_then_only_free(probe):
    p = Probe(probe).start()
    p.set_int("mode", 3)
    assert p.step(0.0) == 4                                   # fmi2Fatal
    status, category, message = p.messages[-1]
    assert (status, category) == (4, "logStatusFatal")
    assert "Traceback (most recent call last)" in message and "KeyError: 'an unexpected bug'" in message
    assert "probe_native_fmu.py" in message
    assert p.status("Reset") == 3 and p.status("Terminate") == 3
    assert "only fmi2FreeInstance is allowed" in p.messages[-1][2]
    p.slave.freeInstance()


def test_ctrl_c_inside_the_fmu_reaches_the_python_host(probe):
    import gc

    p = Probe(probe).start()
    p.set_int("mode", 5)
    # The interrupt is handed back as a pending signal, raised at the host's
    # next check.  This test failed in 2 of about 5 full-suite runs on one
    # branch ("DID NOT RAISE"), never alone.  The likely cause, not proven: a
    # finalizer run in between (by a release or a garbage collection) takes
    # the pending signal and loses it ("Exception ignored").  So the binary
    # now sets the interrupt after its own releases, and the collector is
    # kept off here.
    gc.disable()
    try:
        with pytest.raises(KeyboardInterrupt):
            p.step(0.0)
            for _ in range(100_000):  # the interrupt is raised at the host's next check
                pass
    finally:
        gc.enable()
    assert p.messages[-1][0] == 4 and "KeyboardInterrupt" in p.messages[-1][2]
    p.slave.freeInstance()


def test_all_types_state_serialization_and_unsupported_functions(probe):
    p = Probe(probe).start()
    s = p.slave
    s.setReal([p.vr["u"]], [2.0])
    s.setBoolean([p.vr["flag"]], [True])
    s.setString([p.vr["label"]], ["hello %d"])
    p.step(0.0)
    assert s.getReal([p.vr["x"], p.vr["u"]]) == [0.2, 2.0]
    assert s.getBoolean([p.vr["flag"]]) == [True] and s.getString([p.vr["label"]]) == [b"hello %d"]
    assert s.getInteger([p.vr["n"]]) == [1]
    state = s.getFMUstate()
    data = s.serializeFMUstate(state)
    assert json.loads(split_serialized_state(data)[1])["x"] == 0.2
    p.step(0.1)
    restored = s.deSerializeFMUstate(data)
    s.setFMUstate(restored)
    assert s.getReal([p.vr["x"]]) == [0.2] and s.getInteger([p.vr["n"]]) == [1]
    s.freeFMUstate(state)
    s.freeFMUstate(restored)
    # a wrong value reference or type is fmi2Error with a message, not a crash
    assert p.status("GetReal", (ctypes.c_uint * 1)(p.vr["n"]), ctypes.c_size_t(1),
                    (ctypes.c_double * 1)()) == 3
    assert "value reference 2 is not a Real variable" in p.messages[-1][2]
    assert p.status("GetReal", (ctypes.c_uint * 1)(999), ctypes.c_size_t(1), (ctypes.c_double * 1)()) == 3
    for function, args in (("GetDirectionalDerivative", [None, 0, None, 0, None, None]),
                           ("SetRealInputDerivatives", [None, 0, None, None]),
                           ("GetRealOutputDerivatives", [None, 0, None, None]),
                           ("CancelStep", [])):
        assert p.status(function, *args) == 3
        assert "not supported" in p.messages[-1][2] and p.messages[-1][1] == "logStatusError"
    s.terminate()
    s.freeInstance()


def test_reset_keeps_the_log_categories_and_their_switches(probe):
    p = Probe(probe, logging_on=False).start()
    p.slave.setDebugLogging(True, ["logAll"])
    for _ in range(3):
        assert p.status("Reset") == 0
    p.start()
    p.set_int("mode", 4)
    assert p.step(0.0) == 0 and [m[1] for m in p.messages] == ["logAll"]
    p.slave.freeInstance()


def test_many_instances_at_once_and_freed_instances_are_gone(probe):
    import gc

    slaves = [Probe(probe, name=f"i{i}").start() for i in range(10)]
    for k in range(5):
        for i, p in enumerate(slaves):
            p.slave.setReal([p.vr["u"]], [float(i)])
            assert p.step(0.1 * k) == 0
    assert [p.x() for p in slaves] == pytest.approx([0.5 * i for i in range(10)])
    slaves[0].set_int("mode", 2)
    assert slaves[0].step(0.5) == 3                           # an error, then freed like the others
    for p in slaves:
        p.slave.freeInstance()
    gc.collect()
    assert [o for o in gc.get_objects() if type(o).__name__ == "ProbeNative"] == []


def test_get_fmu_state_into_a_used_pointer_replaces_it(probe):
    p = Probe(probe).start()
    state, size = ctypes.c_void_p(), ctypes.c_size_t()

    def serialized():
        assert p.status("SerializedFMUstateSize", state, ctypes.byref(size)) == 0
        buffer = (ctypes.c_char * size.value)()
        assert p.status("SerializeFMUstate", state, buffer, size) == 0
        return json.loads(split_serialized_state(buffer)[1])

    assert p.status("GetFMUstate", ctypes.byref(state)) == 0
    assert serialized()["n"] == 0
    p.step(0.0)
    assert p.status("GetFMUstate", ctypes.byref(state)) == 0   # FMI: overwrites the given state
    assert serialized()["n"] == 1                               # not the bytes cached for the old one
    assert p.status("FreeFMUstate", ctypes.byref(state)) == 0 and state.value is None
    p.slave.freeInstance()


# ---------------------------------------------------------------- FMU states of other builds (issue 23 item 13)
@pytest.fixture(scope="module")
def other_probe(tmp_path_factory):
    """A second build of the probe: the same sources, another GUID."""
    return build_probe(tmp_path_factory.mktemp("other_probe"))


def _serialized(p: Probe, state) -> bytes:
    size = ctypes.c_size_t()
    assert p.status("SerializedFMUstateSize", state, ctypes.byref(size)) == 0
    buffer = (ctypes.c_char * size.value)()
    assert p.status("SerializeFMUstate", state, buffer, size) == 0
    return bytes(buffer)


def _deserialize(p: Probe, data: bytes) -> tuple[int, ctypes.c_void_p]:
    state = ctypes.c_void_p()
    buffer = (ctypes.c_char * len(data)).from_buffer_copy(data)
    return p.status("DeSerializeFMUstate", buffer, ctypes.c_size_t(len(data)), ctypes.byref(state)), state


def test_a_state_of_another_build_or_fmu_is_refused_naming_both(probe, other_probe, built_fmus):
    from fmpy import read_model_description

    guids = {fmu: read_model_description(str(fmu)).guid for fmu in (probe, other_probe,
                                                                    built_fmus["CommandGenerator"])}
    p = Probe(probe).start()
    p.step(0.0)
    state = p.slave.getFMUstate()
    data = _serialized(p, state)
    header, payload = split_serialized_state(data)
    build = [l for l in header.decode().splitlines() if l.startswith("build=")][0][len("build="):]
    assert f"guid={guids[probe]}\n".encode() in header and len(build) == 16
    for fmu, name in ((other_probe, "another build"), (built_fmus["CommandGenerator"], "another FMU")):
        other = Probe(fmu, name=name).start()
        status, into = _deserialize(other, data)
        assert status == 3 and into.value is None, name
        assert other.messages[-1][:2] == (3, "logStatusError")
        assert other.messages[-1][2] == (
            f"fmi2DeSerializeFMUstate: the state was saved by the FMU with GUID {guids[probe]} (binary build "
            f"{build}), this is the FMU with GUID {guids[fmu]} (binary build {build}): a state is restored "
            "only by the FMU and build that saved it")
        # the in-memory state is another library's pointer: refused, never read
        assert other.status("SetFMUstate", state) == 3
        assert "is not a live FMU state of this FMU's binary" in other.messages[-1][2]
        assert other.step(0.0) == 0                           # refusals leave the instance working
        other.slave.freeInstance()
    # the same FMU, another binary build; bytes without the header
    status, _ = _deserialize(p, data.replace(f"build={build}".encode(), b"build=0123456789abcdef"))
    assert status == 3 and f"(binary build 0123456789abcdef), this is the FMU with GUID {guids[probe]} " \
                               f"(binary build {build})" in p.messages[-1][2]
    status, _ = _deserialize(p, payload)
    assert status == 3 and p.messages[-1][2].startswith(
        f"fmi2DeSerializeFMUstate: the {len(payload)} bytes are not an FMU state serialized by this "
        "project's binary (no 'fmi2_python FMU state 1' header")
    status, restored = _deserialize(p, data)                  # its own FMU and build: restored
    assert status == 0 and p.status("SetFMUstate", restored) == 0
    for s in (state, restored):
        assert p.status("FreeFMUstate", ctypes.byref(s)) == 0
    p.slave.freeInstance()


def test_an_fmu_state_survives_only_as_long_as_its_instance(probe):
    """fmi2FreeInstance frees the instance's states (FMI 2.0: all its memory):
    a state kept after it is unknown to another instance (no crash)."""
    p = Probe(probe, name="p").start()
    q = Probe(probe, name="q", unzip=p.unzip).start()
    state = p.slave.getFMUstate()
    assert q.status("SetFMUstate", state) == 0                # another instance of the same loaded FMU
    p.slave.freeInstance()
    assert q.status("SetFMUstate", state) == 3
    assert "is not a live FMU state of this FMU's binary" in q.messages[-1][2]
    q.slave.freeInstance()


# ---------------------------------------------------------------- threads
def test_calls_from_python_threads(probe):
    """One instance stepped from a worker thread, and two instances in two threads at once."""
    p = Probe(probe).start()
    with ThreadPoolExecutor(1) as pool:
        assert pool.submit(lambda: [p.step(0.1 * i) for i in range(50)]).result() == [0] * 50
    assert p.x() == pytest.approx(5.0)
    p.slave.freeInstance()

    def run(name):
        q = Probe(probe, name=name).start()
        statuses = [q.step(0.1 * i) for i in range(200)]
        x = q.x()
        q.slave.freeInstance()
        return statuses, x

    threads_out = []
    workers = [threading.Thread(target=lambda n=n: threads_out.append(run(n))) for n in ("a", "b")]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert [out[0] == [0] * 200 and out[1] == pytest.approx(20.0) for out in threads_out] == [True, True]


# ---------------------------------------------------------------- the C host, no environment


@pytest.mark.parametrize("model", FMU_NAMES)
def test_c_host_runs_each_fmu_20_times_with_clean_exits_and_no_environment(c_host, extracted, model):
    step, outputs = portable_host.HOST_RUNS[model]

    def one(_):
        return portable_host.run_host(c_host, extracted[model], model, 20, step, outputs)

    with ThreadPoolExecutor(2) as pool:
        runs = list(pool.map(one, range(20)))
    assert [r.returncode for r in runs] == [0] * 20, runs[0].stdout + runs[0].stderr
    results = {r.stdout.strip().splitlines()[-1] for r in runs}
    assert len(results) == 1 and results.pop().startswith("result ")


def test_c_host_reloads_the_library_and_calls_from_new_threads(c_host, extracted):
    run = portable_host.run_host(c_host, extracted["HypersonicVehicle"], "HypersonicVehicle", 20, 0.01, ("V", "h"),
                "--reloads", "3", "--thread")
    assert run.returncode == 0, run.stdout + run.stderr
    lines = [l for l in run.stdout.splitlines() if l.startswith("result")]
    assert len(lines) == 4 and len(set(lines)) == 1


def test_resources_found_without_a_uri_and_from_a_percent_encoded_one(c_host, extracted, probe, tmp_path):
    run = portable_host.run_host(c_host, extracted["OuterLoop"], "OuterLoop", 4, 0.02, ("beta_c",), "--no-uri")
    assert run.returncode == 0, run.stdout + run.stderr
    from fmpy import extract

    folder = tmp_path / "a folder with spaces & 100%"
    extract(str(probe), unzipdir=str(folder))
    p = Probe(probe)  # for its logger and value references
    p.slave.freeInstance()
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(probe))
    s = FMU2Slave(guid=md.guid, unzipDirectory=str(folder), modelIdentifier="ProbeNative", instanceName="sp")
    s.instantiate(callbacks=p.callbacks)   # fmpy passes file:///...a%20folder%20with%20spaces%20%26%20100%25/resources
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, 0.5)
    assert s.getReal([p.vr["x"]]) == [0.5]
    s.terminate()
    s.freeInstance()


def test_c_host_foreign_freed_and_stale_pointers_are_refused_not_a_crash(c_host, extracted):
    """Issue 23 item 14: foreign pointers as FMU states and instances, a freed
    state, calls after fmi2FreeInstance and a second fmi2FreeInstance."""
    run = portable_host.run_host(c_host, extracted["HypersonicVehicle"], "HypersonicVehicle", 10, 0.01, ("V", "h"), "--misuse")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "misuse refused" in run.stdout.splitlines()
    logged = [l for l in run.stdout.splitlines() if l.startswith("log ")]
    # the states are refused with a line (the instance is known); the unknown
    # instances have no logger to say so
    assert len(logged) == 8 and all("status=3 category=logStatusError" in l and
                                    "is not a live FMU state of this FMU's binary" in l for l in logged), logged


def test_c_host_another_build_of_the_fmu_refuses_the_state_in_memory_and_serialized(
        c_host, probe, other_probe, tmp_path):
    """One library copy, instances of two builds of the probe (the same
    variables, other GUIDs): neither the state pointer nor its bytes pass."""
    a = portable_host.extract(probe, tmp_path / "a")
    b = portable_host.extract(other_probe, tmp_path / "b")
    run = portable_host.run_host(c_host, a, "ProbeNative", 4, 0.1, ("x",), "--other", str(b[0]), b[1])
    assert run.returncode == 0, run.stdout + run.stderr
    assert "other refused" in run.stdout.splitlines()
    logged = [l for l in run.stdout.splitlines() if l.startswith("log other status=3")]
    in_memory = (f"the FMU state is of the FMU with GUID {a[1]}, this instance is of the FMU with GUID "
                 f"{b[1]}: refused")
    assert [l.split(": ", 1)[1] for l in logged[:2]] == [f"fmi2SetFMUstate: {in_memory}",
                                                       f"fmi2SerializedFMUstateSize: {in_memory}"], logged
    assert len(logged) == 3 and f"the state was saved by the FMU with GUID {a[1]} (binary build " in logged[2]
    assert f"this is the FMU with GUID {b[1]} (binary build " in logged[2]


@pytest.mark.parametrize("key, wrong, expected", [
    ("module", "no_such_adapter", "fmi2Instantiate: the FMU's code did not load in Python 3."),
    ("class", "NoSuchClass", "AttributeError: module 'hsv_command_fmu' has no attribute 'NoSuchClass'"),
    ("guid", "{not-this-one}", "is not this FMU's ({not-this-one})"),
])
def test_c_host_reports_a_wrong_record_in_one_line(c_host, extracted, tmp_path, key, wrong, expected):
    import re

    folder, guid, vr = extracted["CommandGenerator"]
    broken = tmp_path / "CommandGenerator"
    subprocess.run(["cp", "-r", str(folder), str(broken)], check=True)
    record = broken / "resources" / "fmi2_python.txt"
    record.write_text(re.sub(rf"^{key}=.*$", f"{key}={wrong}", record.read_text(), flags=re.M))
    run = portable_host.run_host(c_host, (broken, guid, vr), "CommandGenerator", 2, 0.02, ("h_d",))
    assert run.returncode != 0
    logged = [l for l in run.stdout.splitlines() if l.startswith("log ")]
    assert len(logged) == 1 and "status=3 category=logStatusError" in logged[0], run.stdout
    assert expected in logged[0], logged


# ---------------------------------------------------------------- lifetime
_CYCLES = r"""
import resource, sys
from fmpy import read_model_description, extract
from fmpy.fmi2 import FMU2Slave
fmu, cycles = sys.argv[1], int(sys.argv[2])
md = read_model_description(fmu)
folder = extract(fmu)
vr = [v.valueReference for v in md.modelVariables if v.causality == "output"][:3]

def rss_kb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() // 1024

def cycle():
    s = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="cycle")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, 0.02)
    s.getReal(vr)
    s.terminate()
    s.freeInstance()

for _ in range(100):
    cycle()
before, path_before, modules_before = rss_kb(), len(sys.path), len(sys.modules)
for _ in range(cycles):
    cycle()
print(rss_kb() - before, len(sys.path) - path_before, len(sys.modules) - modules_before)
"""


def test_1000_instantiate_free_cycles_grow_memory_by_less_than_1_mb(built_fmus, tmp_path):
    script = tmp_path / "cycles.py"
    script.write_text(_CYCLES)
    done = subprocess.run([sys.executable, str(script), str(built_fmus["CommandGenerator"]), "1000"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    grown_kb, path_growth, module_growth = map(int, done.stdout.split())
    assert grown_kb < 1024 and path_growth == 0 and module_growth == 0, done.stdout


# ---------------------------------------------------------------- load order (issue 10 item 1)
_ORDER = r"""
import sys
from fmpy import simulate_fmu
for path in sys.argv[1:]:
    name = path.rsplit("/", 1)[-1][:-4]
    try:
        # simulate_fmu extracts into a temporary folder and deletes it afterwards
        simulate_fmu(path, stop_time=0.04, step_size=0.02)
        print(name, "ok")
    except Exception as exc:
        print(name, "failed", exc)
"""


def test_every_order_of_the_four_fmus_in_one_process_with_folders_deleted(built_fmus, tmp_path):
    script = tmp_path / "order.py"
    script.write_text(_ORDER)
    orders = list(itertools.permutations(FMU_NAMES))
    assert len(orders) == 24

    def run(order):
        done = subprocess.run([sys.executable, str(script), *(str(built_fmus[m]) for m in order)],
                              cwd=tmp_path, capture_output=True, text=True, timeout=120)
        return order, done.returncode, done.stdout

    with ThreadPoolExecutor(2) as pool:
        outcomes = list(pool.map(run, orders))
    wrong = [(o, rc, out) for o, rc, out in outcomes
             if rc != 0 or out.split() != [w for m in o for w in (m, "ok")]]
    assert not wrong, wrong[:2]

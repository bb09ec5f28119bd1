#!/usr/bin/env python3
"""Crossing cost per FMI call of the project's binary.

Builds one trivial FMU (a pythonfmu ``Fmi2Slave`` with 12 Real inputs whose
``do_step`` does nothing) with the project's binary and measures in one run,
best of ``--repeat``:

* **fmpy host**: raw ctypes calls of ``fmi2DoStep``, ``fmi2SetReal`` and
  ``fmi2GetReal`` with 1 and 12 values on preallocated arrays (the way
  ``cosim/fast_path.py`` calls them), each in a fresh Python process;
* **C host**: ``tests/c_host/host.c --bench`` (dlopen, no Python in the
  process), with an empty environment;
* **Python work**: the same slave methods called directly in Python
  (``do_step``, ``set_real``, ``get_real``): what every binary has to pay.

Prints us per call and the crossing cost = call - Python work (the target:
at most 0.5 us from a C host for doStep and get/setReal of up to 12
values).  The comparison with pythonfmu 0.7.0's binary is in
``docs/fmi-notes.md``.

Then the binary's stepping fast path on the built
``HypersonicVehicle`` FMU, after a doStep: fmi2SetReal of its 2 inputs
(checked and buffered in C), fmi2GetReal of 1 and 12 held outputs (answered
from C), and for comparison 1 output computed on read (a Python call), from
the C host (``--inputs --bench``) and through fmpy the way the master calls
(function pointers without argument conversion), and beside the master's
calls fmpy's own ``FMU2Slave.getReal`` of 5 outputs and ``setReal`` of the 2
inputs (lists converted to ctypes arrays per call).

    python benchmarks/bench_fmi_binary.py [--calls 20000] [--repeat 5]

``--instructions``: instead of wall time (some 10 ns for an fmi2GetReal
answered from the binary's cache, below what this shared machine times
reliably), machine instructions per call, counted by ``valgrind
--tool=callgrind`` whatever else runs, of the binary compiled from this
tree's ``fmu_common/native/`` and of the one compiled from ``--against`` (a
git revision), side by side.  The C host runs the built
``HypersonicVehicle`` (``--inputs --bench N``, after a doStep) with each
binary, with ``--bench`` N and 2N; the difference of the two runs' inclusive
counts of ``fmi2DoStep``, ``fmi2SetReal`` and ``fmi2GetReal``, divided by N,
is the cost of one call (start-up and the fixed calls cancel; the host's
environment holds only ``PYTHONHASHSEED=0``, so the Python in doStep takes
the same paths in every run): ``doStep`` one fmi2DoStep (a Python call: the
plant's step); ``setReal`` fmi2SetReal of the plant's 2 inputs (buffered in
C); ``getReal`` fmi2GetReal of 1 and of 12 held outputs (answered in C), the
mean.  Needs valgrind; about a minute.

    python benchmarks/bench_fmi_binary.py --instructions [--against HEAD] [--calls 2000]
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

TRIVIAL = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.variables import Real


class BenchTrivial(Fmi2Slave):
    description = "benchmark FMU: 12 Real inputs, a step that does nothing"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for i in range(12):
            setattr(self, f"u{i}", 0.0)
            self.register_variable(Real(f"u{i}", causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous))

    def do_step(self, current_time, step_size):
        return True
'''

# One process per host: the FMU is loaded into a clean interpreter.
FMPY_PROBE = r'''
import ctypes, json, sys, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
fmu, calls, repeat = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
md = read_model_description(fmu)
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu), modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName="bench")
s.instantiate()
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
dll, c = s.dll, s.component
vr = (ctypes.c_uint * 12)(*range(12))
values = (ctypes.c_double * 12)(*([1.0] * 12))
do_step, set_real, get_real = dll.fmi2DoStep, dll.fmi2SetReal, dll.fmi2GetReal
do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
for f in (set_real, get_real):
    f.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p]
best = {}
def timed(name, call):
    t0 = time.perf_counter()
    for _ in range(calls):
        call()
    best[name] = min(best.get(name, 1e9), (time.perf_counter() - t0) / calls * 1e6)
for _ in range(repeat):
    t = [0.0]
    def step():
        assert do_step(c, t[0], 0.01, 1) == 0
        t[0] += 0.01
    timed("doStep", step)
    for n in (1, 12):
        timed(f"setReal{n}", lambda: set_real(c, vr, n, values))
        timed(f"getReal{n}", lambda: get_real(c, vr, n, values))
print(json.dumps(best))
'''

PYTHON_WORK = r'''
import json, sys, time
sys.path.insert(0, sys.argv[1])
from bench_trivial_fmu import BenchTrivial
calls, repeat = int(sys.argv[2]), int(sys.argv[3])
s = BenchTrivial(instance_name="direct")
best = {}
def timed(name, call):
    t0 = time.perf_counter()
    for _ in range(calls):
        call()
    best[name] = min(best.get(name, 1e9), (time.perf_counter() - t0) / calls * 1e6)
for _ in range(repeat):
    timed("doStep", lambda: s.do_step(0.0, 0.01))
    for n in (1, 12):
        vrs, vals = tuple(range(n)), (1.0,) * n
        timed(f"setReal{n}", lambda: s.set_real(vrs, vals))
        timed(f"getReal{n}", lambda: s.get_real(vrs))
print(json.dumps(best))
'''

NAMES = ("doStep", "setReal1", "getReal1", "setReal12", "getReal12")

# The stepping fast path through fmpy, as cosim/fast_path.py's FastPath calls.
FAST_PROBE = r'''
import ctypes, json, sys, time
sys.path.insert(0, sys.argv[1])
from cosim.fast_path import unconverted
from cosim.instance import FmuInstance
calls, repeat = int(sys.argv[3]), int(sys.argv[4])
inst = FmuInstance("bench", sys.argv[2])
inst.setup_experiment(0.0)
inst.enter_initialization()
inst.exit_initialization(0.0)
trim = inst.get_values(["delta_e_trim", "beta_trim"])
fast = inst.fast_path(["delta_e", "beta_c"], ["V"])
fast.inputs[0], fast.inputs[1] = trim
for k in range(3):                  # the tuple is learnt, the state known to be stepping
    fast.set_inputs(k * 0.01)
    fast.do_step(k * 0.01, 0.01)
held = ["V", "h", "gamma", "alpha", "q", "theta", "beta", "beta_dot", "alpha_trim", "beta_trim",
        "delta_e_trim", "V"]
component, set_real, _, get_real = inst.raw
c = ctypes.c_void_p(component)
get_real, set_real = unconverted(get_real), unconverted(set_real)
def buffers(names):
    vrs, values = inst.real_buffers(names)
    return vrs, ctypes.c_size_t(len(names)), values
in_vrs, n_in, _ = buffers(["delta_e", "beta_c"])
cases = {"setInputs2": (set_real, (c, in_vrs, n_in, fast.inputs)),
         "getReal1": (get_real, (c, *buffers(held[:1]))),
         "getReal12": (get_real, (c, *buffers(held))),
         "computed1": (get_real, (c, *buffers(["pitching_moment"]))),
         "getReal5": (get_real, (c, *buffers(held[:5])))}
# fmpy's own FMU2Slave methods (value lists converted per call), another instance
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
md = read_model_description(sys.argv[2])
slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(sys.argv[2]),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fmpy")
slave.instantiate()
slave.setupExperiment(startTime=0.0)
slave.enterInitializationMode()
slave.exitInitializationMode()
vr_of = {v.name: v.valueReference for v in md.modelVariables}
out5, in2 = [vr_of[n] for n in held[:5]], [vr_of[n] for n in ("delta_e", "beta_c")]
slave.doStep(0.0, 0.01)
methods = {"fmpyGetReal5": lambda: slave.getReal(out5), "fmpySetReal2": lambda: slave.setReal(in2, trim)}
best = {}
for _ in range(repeat):
    for name, (f, args) in cases.items():
        t0 = time.perf_counter()
        for _ in range(calls):
            f(*args)
        best[name] = min(best.get(name, 1e9), (time.perf_counter() - t0) / calls * 1e6)
    assert all(f(*args) == 0 for f, args in cases.values())
    for name, f in methods.items():
        t0 = time.perf_counter()
        for _ in range(calls):
            f()
        best[name] = min(best.get(name, 1e9), (time.perf_counter() - t0) / calls * 1e6)
slave.terminate()
slave.freeInstance()
inst.terminate_and_free()
print(json.dumps(best))
'''
FAST_NAMES = ("setInputs2", "getReal1", "getReal12")
HELD = ("V", "h", "gamma", "alpha", "q", "theta", "beta", "beta_dot", "alpha_trim", "beta_trim",
        "delta_e_trim")


def plant_host_args(fmu: Path) -> tuple[str, list[str]]:
    """(GUID, the C host's arguments after the folder) for the built HypersonicVehicle:
    4 steps of 0.01 s, the held outputs, its 2 inputs at the cruise trim."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    trim = json.loads(subprocess.run(
        [sys.executable, "-c", "import json, sys; sys.path.insert(0, sys.argv[1]); "
         "from plant import model; t = model.cruise_trim(model.VehicleParameters()); "
         "print(json.dumps([t.delta_e, t.beta]))", str(ROOT)],
        capture_output=True, text=True, check=True).stdout)
    inputs = f"{vr['delta_e']}={trim[0]!r},{vr['beta_c']}={trim[1]!r}"
    return md.guid, ["HypersonicVehicle", md.guid, "4", "0.01", ",".join(str(vr[n]) for n in HELD),
                     "--inputs", inputs]


def fast_path_costs(calls: int, repeat: int, exe: Path) -> dict[str, dict[str, float]]:
    """us per call of the stepping fast path on the built HypersonicVehicle FMU:
    {"C": ..., "fmpy": ...}."""
    from tooling.build import build_all

    fmu = next(p for p in build_all(log=lambda *_: None) if p.stem == "HypersonicVehicle")
    out = {"fmpy": json.loads(subprocess.run(
        [sys.executable, "-c", FAST_PROBE, str(ROOT), str(fmu), str(calls), str(repeat)],
        capture_output=True, text=True, check=True).stdout)}
    _, host_args = plant_host_args(fmu)
    with tempfile.TemporaryDirectory() as tmp:
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(tmp)
        best: dict[str, float] = {}
        for _ in range(repeat):
            # 2000 doSteps of 0.01 s: the open-loop plant stays valid for 20 s at trim
            done = subprocess.run([str(exe), tmp, *host_args, "--bench", str(min(calls, 2000))],
                                  env={}, capture_output=True, text=True, timeout=600)
            if done.returncode != 0:
                raise RuntimeError(f"C host failed: {done.stdout[-1000:]} {done.stderr[-1000:]}")
            for line in done.stdout.splitlines():
                if line.startswith("bench "):
                    _, name, value = line.split()
                    best[name] = min(best.get(name, 1e9), float(value))
        out["C"] = best
    return out


FUNCTIONS = {"doStep": "fmi2DoStep", "setReal": "fmi2SetReal", "getReal": "fmi2GetReal"}
CALLS_PER_BENCH = {"doStep": 1, "setReal": 1, "getReal": 2}   # --bench N: N calls each (getReal: 1 and 12)


def compile_source(sources: list[Path], dest: Path) -> Path:
    """The FMI 2.0 binary's ``sources`` compiled as tooling/native.py compiles them (same flags)."""
    from tooling import native

    out = dest / "fmi2_python.so"
    subprocess.run([native.compiler(), *native.CFLAGS, f"-I{native.fmi2_include()}",
                    f"-I{native.python_include()}", *map(str, sources), "-o", str(out), *native.LIBS],
                   check=True, capture_output=True, text=True)
    return out


def revision_sources(revision: str, dest: Path) -> list[Path]:
    """The FMI 2.0 binary's C files at ``revision`` (``fmu_common/native/*.c`` but the
    FMI 3.0 ones, headers beside them), written into ``dest``."""
    dest.mkdir()
    names = subprocess.run(["git", "ls-tree", "--name-only", revision, "fmu_common/native/"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    sources = []
    for name in names:
        path = dest / Path(name).name
        if path.suffix not in (".c", ".h"):
            continue
        path.write_text(subprocess.run(["git", "show", f"{revision}:{name}"], cwd=ROOT, capture_output=True,
                                       text=True, check=True).stdout)
        if path.suffix == ".c" and not path.name.startswith("fmi3_"):
            sources.append(path)
    return sources


def inclusive_counts(out_file: Path) -> dict[str, int]:
    """Inclusive instruction counts of the FMI functions in a callgrind output."""
    text = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out_file)],
                          capture_output=True, text=True, check=True).stdout
    counts = {}
    for name, symbol in FUNCTIONS.items():
        match = re.search(rf"^\s*([\d,]+)\s.*\b{symbol}\b", text, flags=re.M)
        counts[name] = int(match.group(1).replace(",", "")) if match else 0
    return counts


def measure_instructions(folder: Path, host: Path, host_args: list[str], calls: int,
                         work: Path) -> dict[str, float]:
    """Instructions per call of the binary in ``folder`` (``--instructions``)."""
    runs = {}
    for n in (calls, 2 * calls):
        out = work / f"callgrind.{n}"
        done = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(host),
                               str(folder), *host_args, "--bench", str(n)],
                              env={"PYTHONHASHSEED": "0"}, capture_output=True, text=True, timeout=1800)
        if done.returncode != 0:
            raise RuntimeError(f"C host failed: {done.stdout[-1000:]} {done.stderr[-1000:]}")
        runs[n] = inclusive_counts(out)
    return {name: (runs[2 * calls][name] - runs[calls][name]) / (calls * CALLS_PER_BENCH[name])
            for name in FUNCTIONS}


def instructions(against: str, calls: int) -> int:
    """``--instructions``: this tree's binary against ``against``'s, side by side."""
    from tooling import native
    from tooling.build import FMU_DIR

    fmu = FMU_DIR / "HypersonicVehicle.fmu"
    if not fmu.exists():
        print(f"{fmu} is missing: python build.py build", file=sys.stderr)
        return 2
    if shutil.which("valgrind") is None:
        print("valgrind is not installed (apt-get install valgrind)", file=sys.stderr)
        return 2
    _, host_args = plant_host_args(fmu)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        host = c_host(work)
        old_sources = revision_sources(against, work / "old")
        for label, sources in ((against, old_sources), ("this tree", list(native.SOURCES))):
            folder = work / label.replace("/", "_").replace(" ", "_")
            with zipfile.ZipFile(fmu) as zf:
                zf.extractall(folder)
            binary = compile_source(sources, work)
            shutil.copyfile(binary, folder / "binaries" / "linux64" / "HypersonicVehicle.so")
            results[label] = measure_instructions(folder, host, host_args, calls, work)
    print(f"instructions per call (callgrind, --bench {calls} and {2 * calls}), "
          "HypersonicVehicle from the C host, after a doStep:")
    labels = list(results)
    print(f"{'call':<10}" + "".join(f"{label:>14}" for label in labels) + f"{'difference':>12}")
    for name in FUNCTIONS:
        a, b = (results[label][name] for label in labels)
        print(f"{name:<10}{a:14.1f}{b:14.1f}{b - a:+12.1f}")
    return 0


def build(folder: Path) -> Path:
    """The trivial FMU with the project's binary."""
    from tooling import fmu_writer, native

    script = folder / "bench_trivial_fmu.py"
    script.write_text(TRIVIAL)
    return fmu_writer.write_fmu(script, folder / "native", native.compile_binary())


def c_host(folder: Path) -> Path:
    from tooling import native

    exe = folder / "host"
    subprocess.run([native.compiler(), "-std=c99", "-O2", f"-I{native.fmi2_include()}",
                    str(ROOT / "tests" / "c_host" / "host.c"), "-o", str(exe), "-ldl", "-lpthread"],
                   check=True)
    return exe


def run_c_host(exe: Path, fmu: Path, calls: int, repeat: int) -> dict[str, float]:
    from fmpy import read_model_description

    with tempfile.TemporaryDirectory() as tmp:
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(tmp)
        md = read_model_description(str(fmu))
        best: dict[str, float] = {}
        for _ in range(repeat):
            done = subprocess.run([str(exe), tmp, md.coSimulation.modelIdentifier, md.guid, "2", "0.01",
                                   ",".join(map(str, range(12))), "--bench", str(calls)],
                                  env={}, capture_output=True, text=True, timeout=600)
            if done.returncode != 0:
                raise RuntimeError(f"C host failed on {fmu}: {done.stdout[-1000:]} {done.stderr[-1000:]}")
            for line in done.stdout.splitlines():
                if line.startswith("bench "):
                    _, name, value = line.split()
                    best[name] = min(best.get(name, 1e9), float(value))
    return best


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int,
                        help="calls per timing (default 20000); with --instructions N of --bench N "
                             "and 2N (default 2000)")
    parser.add_argument("--repeat", type=int, default=5, help="best of N (default 5)")
    parser.add_argument("--instructions", action="store_true",
                        help="count instructions per call with callgrind instead of timing")
    parser.add_argument("--against", default="HEAD",
                        help="with --instructions: the git revision to compare with (default HEAD)")
    args = parser.parse_args(argv)
    if args.instructions:
        return instructions(args.against, args.calls or 2000)
    args.calls = args.calls or 20000
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        fmu = build(folder)
        exe = c_host(folder)
        work = json.loads(subprocess.run([sys.executable, "-c", PYTHON_WORK, str(folder), str(args.calls),
                                          str(args.repeat)], capture_output=True, text=True,
                                         check=True).stdout)
        results = {"fmpy": json.loads(subprocess.run(
            [sys.executable, "-c", FMPY_PROBE, str(fmu), str(args.calls), str(args.repeat)],
            capture_output=True, text=True, check=True, cwd=tmp).stdout),
            "C": run_c_host(exe, fmu, args.calls, args.repeat)}
    print(f"us per call, best of {args.repeat} x {args.calls} calls; trivial FMU (12 Real inputs)")
    print(f"{'call':<10} {'python':>7}   " + "   ".join(f"{h:>18}" for h in ("fmpy", "C")))
    for name in NAMES:
        cells = []
        for host in ("fmpy", "C"):
            value = results[host][name]
            cells.append(f"{value:7.3f} ({value - work[name]:+6.3f})")
        print(f"{name:<10} {work[name]:7.3f}   " + "   ".join(f"{c:>18}" for c in cells))
    print("(in brackets: crossing cost = call - python work; 'python' = the slave method called directly)")
    with tempfile.TemporaryDirectory() as tmp:
        fast = fast_path_costs(args.calls, args.repeat, c_host(Path(tmp)))
    print(f"stepping fast path on HypersonicVehicle (after a doStep), us per call, best of "
          f"{args.repeat}:")
    print(f"{'call':<26} {'C host':>8} {'fmpy (master)':>14}")
    for name, what in (("setInputs2", "setReal, its 2 inputs"),
                       ("getReal1", "getReal, 1 held output"),
                       ("getReal12", "getReal, 12 held outputs"),
                       ("computed1", "getReal, 1 computed output")):
        c_value = fast["C"].get(name)
        print(f"{what:<26} {c_value if c_value is not None else float('nan'):8.3f} "
              f"{fast['fmpy'][name]:14.3f}")
    print("(the inputs' setReal and the held outputs' getReal make no Python call; a computed "
          "output is FmuBase.get_real's; no computed output from the C host)")
    print("the same calls through fmpy's FMU2Slave methods (value lists converted per call) "
          "against the master's (function pointers, buffers built once), us per call:")
    for what, method, raw in (("getReal, 5 outputs", "fmpyGetReal5", "getReal5"),
                              ("setReal, 2 inputs", "fmpySetReal2", "setInputs2")):
        print(f"  {what:<20} fmpy {fast['fmpy'][method]:6.2f}   raw {fast['fmpy'][raw]:6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Machine instructions per FMI call of the project's binary, this tree's against a revision's.

Wall time of one fmi2GetReal answered from the binary's cache is some 10 ns,
below what this shared machine can time reliably; ``valgrind
--tool=callgrind`` counts the instructions it executes whatever else runs.
The C host (``tests/c_host/host.c``) runs the built ``HypersonicVehicle``
FMU (``--inputs --bench N``: after a doStep, the stepping fast path) once
with the FMI 2.0 binary compiled from this tree's ``fmu_common/native/``
and once with the one compiled from ``--against`` (a git revision), each
with ``--bench`` N and 2N; the difference of the two runs' inclusive
instruction counts of ``fmi2DoStep``, ``fmi2SetReal`` and ``fmi2GetReal``,
divided by N, is the cost of one call (start-up and the fixed calls cancel;
the host's environment holds only ``PYTHONHASHSEED=0``, so the Python in
doStep takes the same paths in every run):

* ``doStep``: one fmi2DoStep (a Python call: the plant's step);
* ``setReal``: fmi2SetReal of the plant's 2 inputs (buffered in C);
* ``getReal``: fmi2GetReal of 1 and of 12 held outputs (answered in C), the mean.

    python benchmarks/binary_call_instructions.py [--against HEAD] [--calls 2000]

Needs valgrind and the built FMUs (``python build.py build``); takes about a
minute.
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


def measure(folder: Path, host: Path, guid: str, vr: dict, inputs: str, calls: int, work: Path) -> dict:
    held = ("V", "h", "gamma", "alpha", "q", "theta", "beta", "beta_dot", "alpha_trim", "beta_trim",
            "delta_e_trim")
    runs = {}
    for n in (calls, 2 * calls):
        out = work / f"callgrind.{n}"
        done = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(host),
                               str(folder), "HypersonicVehicle", guid, "4", "0.01",
                               ",".join(str(vr[h]) for h in held), "--inputs", inputs, "--bench", str(n)],
                              env={"PYTHONHASHSEED": "0"}, capture_output=True, text=True, timeout=1800)
        if done.returncode != 0:
            raise RuntimeError(f"C host failed: {done.stdout[-1000:]} {done.stderr[-1000:]}")
        runs[n] = inclusive_counts(out)
    return {name: (runs[2 * calls][name] - runs[calls][name]) / (calls * CALLS_PER_BENCH[name])
            for name in FUNCTIONS}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--against", default="HEAD", help="git revision to compare with (default HEAD)")
    parser.add_argument("--calls", type=int, default=2000, help="N of --bench N and 2N (default 2000)")
    args = parser.parse_args(argv)
    from fmpy import read_model_description
    from tooling import native
    from tooling.build import FMU_DIR

    fmu = FMU_DIR / "HypersonicVehicle.fmu"
    if not fmu.exists():
        print(f"{fmu} is missing: python build.py build", file=sys.stderr)
        return 2
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    trim = json.loads(subprocess.run(
        [sys.executable, "-c", "import json, sys; sys.path.insert(0, sys.argv[1]); "
         "from plant import model; t = model.cruise_trim(model.VehicleParameters()); "
         "print(json.dumps([t.delta_e, t.beta]))", str(ROOT)],
        capture_output=True, text=True, check=True).stdout)
    inputs = f"{vr['delta_e']}={trim[0]!r},{vr['beta_c']}={trim[1]!r}"
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        host = work / "host"
        subprocess.run([native.compiler(), "-std=c99", "-O2", f"-I{native.fmi2_include()}",
                        str(ROOT / "tests" / "c_host" / "host.c"), "-o", str(host), "-ldl", "-lpthread"],
                       check=True)
        old_sources = revision_sources(args.against, work / "old")
        for label, sources in ((args.against, old_sources), ("this tree", list(native.SOURCES))):
            folder = work / label.replace("/", "_").replace(" ", "_")
            with zipfile.ZipFile(fmu) as zf:
                zf.extractall(folder)
            binary = compile_source(sources, work)
            shutil.copyfile(binary, folder / "binaries" / "linux64" / "HypersonicVehicle.so")
            results[label] = measure(folder, host, md.guid, vr, inputs, args.calls, work)
    print(f"instructions per call (callgrind, --bench {args.calls} and {2 * args.calls}), "
          "HypersonicVehicle from the C host, after a doStep:")
    labels = list(results)
    print(f"{'call':<10}" + "".join(f"{label:>14}" for label in labels) + f"{'difference':>12}")
    for name in FUNCTIONS:
        a, b = (results[label][name] for label in labels)
        print(f"{name:<10}{a:14.1f}{b:14.1f}{b - a:+12.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

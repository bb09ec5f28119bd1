#!/usr/bin/env python3
"""Size and start-up of the default FMUs against the self-contained ones.

For each FMU of ``fmus/`` and ``fmus/self-contained/`` (``python build.py
build --self-contained`` first): the archive's size, and the wall time of
one process of the C test host (``tests/c_host/host.c``: load the library,
fmi2Instantiate, initialize, one doStep, FMU state round trip, free, exit)
with an empty environment, measured alternately in one run, median and best
of ``--repeat``:

* default FMU, the Python the loader finds (Debian's libpython3.11 here);
* default FMU, the build's Python (``HSV_FMU_PYTHON``);
* self-contained FMU, its own Python;
* self-contained FMU with every Python of the machine hidden (``unshare -m``,
  root only).

    python benchmarks/bench_portable.py [--repeat 7]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import portable_host as ph  # noqa: E402
from tooling import self_contained  # noqa: E402

MODELS = {"HypersonicVehicle": (0.01, "h"), "CommandGenerator": (0.02, "h_d"),
          "OuterLoop": (0.02, "beta_c"), "InnerLoop": (0.01, "delta_e")}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    default_dir, contained_dir = ROOT / "fmus", ROOT / "fmus" / self_contained.SUBDIR
    missing = [p for m in MODELS for p in (default_dir / f"{m}.fmu", contained_dir / f"{m}.fmu")
               if not p.is_file()]
    if missing:
        print(f"missing {missing[0]}: run python build.py build --self-contained", file=sys.stderr)
        return 2
    unshare = ph.can_unshare() is None
    with tempfile.TemporaryDirectory(prefix="bench-portable-") as tmp:
        tmp = Path(tmp)
        host = ph.compile_c_host(tmp)
        build_python = {"HSV_FMU_PYTHON": str(self_contained.libpython())}
        print(f"{'FMU':18} {'default MB':>10} {'self-cont. MB':>13}   start-up s, median (best) of {args.repeat}")
        print(f"{'':18} {'':>10} {'':>13}   {'loader Python':>16} {'build Python':>16} "
              f"{'own Python':>16} {'no Python here':>16}")
        for model, (step, output) in MODELS.items():
            default = ph.extract(default_dir / f"{model}.fmu", tmp / "d" / model)
            contained = ph.extract(contained_dir / f"{model}.fmu", tmp / "c" / model)
            cases = {"loader": (default, {}, None), "build": (default, build_python, None),
                     "own": (contained, {}, None)}
            if unshare:
                cases["none"] = (contained, {}, ph.every_python())
            times: dict[str, list[float]] = {k: [] for k in cases}
            for _ in range(args.repeat):
                for name, (fmu, env, hide) in cases.items():
                    t0 = time.perf_counter()
                    run = ph.run_host(host, fmu, model, 1, step, (output,), env=env, hide=hide, empty=tmp)
                    times[name].append(time.perf_counter() - t0)
                    if run.returncode != 0:
                        print(f"{model} {name}: failed: {run.stdout[-500:]}", file=sys.stderr)
                        return 1
            cells = [f"{statistics.median(v):7.3f} ({min(v):.3f})" for v in times.values()]
            if not unshare:
                cells.append(f"{'(no unshare)':>16}")
            print(f"{model:18} {(default_dir / f'{model}.fmu').stat().st_size / 1e6:10.2f} "
                  f"{(contained_dir / f'{model}.fmu').stat().st_size / 1e6:13.2f}   " + " ".join(
                      f"{c:>16}" for c in cells))
    from interop import ssp

    print(f"{'SSP':18} {ssp.ssp_path(default_dir).stat().st_size / 1e6:10.2f} "
          f"{ssp.ssp_path(contained_dir).stat().st_size / 1e6:13.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

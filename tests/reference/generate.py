#!/usr/bin/env python3
"""Write ``paper_square_wave.csv``: today's paper results, the reference that
``tests/test_paper_reference.py`` compares every later build against.

Run it only to accept a deliberate change of the results (a changed equation,
parameter or schedule), never to make a speed change pass: speed work must
reproduce this file (issue 11).  The rows are the FMI run's samples every
``EVERY`` s of the paper scenario (``build.py run paper_square_wave``), the
columns the figures' and criteria's key signals, each value written with
``repr`` (17 significant digits at most, read back to the same double).

    python tests/reference/generate.py
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
sys.path.insert(0, str(ROOT))

SCENARIO = "paper_square_wave"
EVERY = 1.0   # s between reference rows (the run records every 0.05 s)
COLUMNS = ("plant.h", "plant.V", "plant.gamma", "plant.alpha", "plant.q", "plant.theta",
           "plant.delta_e_applied", "command.h_d", "outer.gamma_d", "outer.beta_c",
           "inner.delta_e", "inner.s")


def reference_rows(data, every: float = EVERY):
    """Indices of ``data`` (structured array with ``time``) every ``every`` s."""
    import numpy as np

    t = data["time"]
    k = np.rint((t - t[0]) / every)
    return np.flatnonzero(np.abs(t - t[0] - k * every) < 1e-9)


def main() -> int:
    from study.runner import prepare, run
    from study.scenario import load_scenario
    from tooling.build import build_all

    build_all(log=lambda *_: None)
    result = run(prepare(load_scenario(SCENARIO)))
    if not result.complete:
        print(result.error)
        return 1
    lines = [",".join(("time",) + COLUMNS)]
    for i in reference_rows(result.data):
        lines.append(",".join(repr(float(result.data[c][i])) for c in ("time",) + COLUMNS))
    (HERE / f"{SCENARIO}.csv").write_text("\n".join(lines) + "\n")
    print(f"wrote {HERE / f'{SCENARIO}.csv'}: {len(lines) - 1} rows")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Drawing time of a run's figures against the number of events they mark.

    python benchmarks/bench_event_marks.py [--events 1000 10000] [--before]

Writes a scenario (the paper's square wave, 200 s, no criteria) with N gain
events (0.999, for 0.01 s: one plant step each) on ``inner.delta_e ->
plant.delta_e``, spread evenly from 0.5 s to 199.5 s (names
``elevator_glitch_number_NNNNN``), into a temporary folder, runs it
through the FMUs and times :func:`study.plots.plot_all` on the result.
``--before`` draws with the marking of git revision 5d91354 (one line, one
span and one legend entry per event) instead of
:func:`study.events.mark_events`.  The machine is shared: compare figures
measured in one sitting.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Sequence

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def scenario_text(name: str, n: int) -> str:
    text = (ROOT / "scenarios" / "paper_square_wave.toml").read_text(encoding="utf-8")
    text = text.replace('name = "paper_square_wave"', f'name = "{name}"')
    text = text[:text.index("[[criteria]]")]
    spacing = 199.0 / n
    for k in range(n):
        t = round(0.5 + spacing * k, 3)
        text += (f'\n[[events]]\nname = "elevator_glitch_number_{k:05d}"\n'
                 f'time = {t!r}\nuntil = {round(t + 0.01, 3)!r}\n'
                 'connection = "inner.delta_e -> plant.delta_e"\ngain = 0.999\n')
    return text


def old_mark_events():
    source = subprocess.run(["git", "show", "5d91354:study/events.py"], cwd=ROOT,
                            capture_output=True, text=True, check=True).stdout
    namespace = {"Sequence": Sequence}
    exec(source[source.index("def mark_events"):], namespace)
    return namespace["mark_events"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--events", type=int, nargs="+", default=[1000])
    parser.add_argument("--before", action="store_true")
    args = parser.parse_args()
    from study import events, plots
    from study.runner import prepare, run
    from study.scenario import load_scenario

    if args.before:
        events.mark_events = old_mark_events()
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.events:
            path = Path(tmp) / f"marks_{n}.toml"
            path.write_text(scenario_text(path.stem, n), encoding="utf-8")
            scenario = load_scenario(path)
            result = run(prepare(scenario))
            t0 = time.perf_counter()
            plots.plot_all(result, Path(tmp), title=scenario.name)
            print(f"{n} events{' (before)' if args.before else ''}: simulation "
                  f"{result.wall_time:.2f} s, figures {time.perf_counter() - t0:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

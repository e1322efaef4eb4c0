"""Cost of ``ellipca run --plots`` (issue 14; BENCHMARKS §6): a 60-slice skull, 2 workers.

Writes a synthetic Skull-like stack of 60 slices (``ellipca synth skull --slices 60``),
then times ``ellipca run`` on it with 2 workers, without and with ``--plots``, each in
its own process (as a user runs it), alternating, ``--repeat`` times; reports the
medians, their ratio (goal ≤ 1.5×) and report.json's time per stage, and the CPU
seconds each run used (with its workers and render process): on a machine shared with
other work the wall-clock ratio drifts with the load, the CPU seconds much less.

    python bench/plots_cost.py [--repeat 1] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--slices", type=int, default=60)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--keep", type=Path, default=None, help="keep the outputs here")
    a = ap.parse_args()
    exe = str(Path(sys.executable).with_name("ellipca"))
    with tempfile.TemporaryDirectory() as t:
        root = a.keep or Path(t)
        stack = root / "skull"
        subprocess.run(
            [
                exe,
                "synth",
                "skull",
                "-o",
                str(stack),
                "--slices",
                str(a.slices),
                "--no-mesh",
                "--force",
            ],
            check=True,
        )
        times: dict[str, list[float]] = {"no plots": [], "plots": []}
        cpu: dict[str, list[float]] = {"no plots": [], "plots": []}
        stages: dict[str, dict] = {}
        for _ in range(a.repeat):
            for label, extra in (("no plots", []), ("plots", ["--plots"])):
                out = root / ("out_plots" if extra else "out")
                t0 = time.perf_counter()
                r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                subprocess.run(
                    [
                        exe,
                        "run",
                        str(stack),
                        "-o",
                        str(out),
                        "--workers",
                        str(a.workers),
                        "--force",
                        "-q",
                        *extra,
                    ],
                    check=False,
                )
                times[label].append(time.perf_counter() - t0)
                r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu[label].append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
                stages[label] = json.loads((out / "report.json").read_text())["seconds"]
    med = {k: statistics.median(v) for k, v in times.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    print(f"{a.slices}-slice skull, {a.workers} workers, median of {a.repeat}:")
    for k in times:
        print(f"  {k:9s} {med[k]:6.2f} s wall, {med_cpu[k]:6.2f} CPU s; stages {stages[k]}")
    print(f"  --plots uses {med_cpu['plots'] - med_cpu['no plots']:.2f} CPU s more")
    print(f"  --plots costs {med['plots'] / med['no plots']:.2f}x a run without (goal <= 1.5x)")


if __name__ == "__main__":
    main()

"""Cost of ``ellipca run --plots`` (issue 14; BENCHMARKS §6): a 60-slice skull, 2 workers.

Writes a synthetic Skull-like stack of 60 slices (``ellipca synth skull --slices 60``),
then times ``ellipca run`` on it with 2 workers, without plots and with ``--plots`` (the
basic level; ``--levels basic,full`` adds ``--plots=full``, the supports drawn too),
each in its own process (as a user runs it), alternating, ``--repeat`` times; reports
the medians, their ratio (goal ≤ 1.5× for ``--plots``) and report.json's time per
stage, and the CPU seconds each run used (with its workers and render process): on a
machine shared with other work the wall-clock ratio drifts with the load, the CPU
seconds much less.

    python bench/plots_cost.py [--repeat 1] [--levels basic[,full]] [--keep DIR]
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
    ap.add_argument("--levels", default="basic", help="plot levels to time: basic[,full]")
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
        runs = [("no plots", [])]
        runs += [(f"--plots={lv}", [f"--plots={lv}"]) for lv in a.levels.split(",")]
        times: dict[str, list[float]] = {label: [] for label, _ in runs}
        cpu: dict[str, list[float]] = {label: [] for label, _ in runs}
        stages: dict[str, dict] = {}
        for _ in range(a.repeat):
            for label, extra in runs:
                out = root / ("out_" + label.strip("-").replace("=", "_") if extra else "out")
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
        print(f"  {k:14s} {med[k]:6.2f} s wall, {med_cpu[k]:6.2f} CPU s; stages {stages[k]}")
    base, base_cpu = med["no plots"], med_cpu["no plots"]
    for k in list(times)[1:]:
        goal = " (goal <= 1.5x)" if k == "--plots=basic" else ""
        print(
            f"  {k} costs {med[k] / base:.2f}x a run without{goal}, "
            f"{med_cpu[k] / base_cpu:.2f}x its CPU ({med_cpu[k] - base_cpu:.2f} CPU s more)"
        )


if __name__ == "__main__":
    main()

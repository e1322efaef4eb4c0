"""Cost of ``ellipca run --plots`` (issue 14; BENCHMARKS §6): a 60-slice skull, 2 workers.

Writes a synthetic Skull-like stack of 60 slices (``ellipca synth skull --slices 60``),
then times ``ellipca run`` on it with 2 workers, without plots and with ``--plots`` (the
basic level; ``--levels basic,full`` adds ``--plots=full``, the supports drawn too),
each in its own process (as a user runs it, ``python -m ellipca_cli``), alternating,
``--repeat`` times; reports the medians, their ratio (goal ≤ 1.5× for ``--plots``) and
report.json's time per stage, and the CPU seconds each run used (with its workers and
render process): on a machine shared with other work the wall-clock ratio drifts with
the load, the CPU seconds much less.

    python bench/plots_cost.py [--repeat 1] [--levels basic[,full]] [--keep DIR]

``bench/run_all.py`` (section 6) calls :func:`measure`.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# the goal for --plots (the basic level)
GOAL = 1.5


def _cli() -> list[str]:
    # this interpreter and the package it imports (PYTHONPATH is passed on), not
    # whichever package an installed console script points at
    return [sys.executable, "-m", "ellipca_cli"]


def measure(
    *,
    repeat: int = 1,
    slices: int = 60,
    workers: int = 2,
    levels: tuple[str, ...] = ("basic",),
    keep: Path | None = None,
) -> dict:
    """Time runs without and with ``--plots=LEVEL``; return medians and ratios.

    Returns a dict: ``slices``, ``workers``, ``repeat``, ``labels`` (in run order,
    ``"no plots"`` first), ``load`` (the 1-minute load average before and after: the
    machine's other work), and per label ``wall`` and ``cpu`` (median seconds),
    ``walls`` (every run's), ``stages`` (report.json's seconds of the last run) and, for
    the plot levels, ``ratio`` and ``cpu_ratio`` against the run without plots (of the
    medians) and ``pair_ratio`` (the median of each repeat's ratio to the run without
    plots just before it: less moved by load that changes between repeats).
    """
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as t:
        root = keep or Path(t)
        stack = root / "skull"
        subprocess.run(
            [
                *_cli(),
                "synth",
                "skull",
                "-o",
                str(stack),
                "--slices",
                str(slices),
                "--no-mesh",
                "--force",
            ],
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        runs = [("no plots", [])]
        runs += [(f"--plots={lv}", [f"--plots={lv}"]) for lv in levels]
        times: dict[str, list[float]] = {label: [] for label, _ in runs}
        cpu: dict[str, list[float]] = {label: [] for label, _ in runs}
        stages: dict[str, dict] = {}
        for _ in range(repeat):
            for label, extra in runs:
                out = root / ("out_" + label.strip("-").replace("=", "_") if extra else "out")
                t0 = time.perf_counter()
                r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                proc = subprocess.run(
                    [
                        *_cli(),
                        "run",
                        str(stack),
                        "-o",
                        str(out),
                        "--workers",
                        str(workers),
                        "--force",
                        "-q",
                        *extra,
                    ],
                    check=False,
                )
                # 3: a slice failed, the rest written (as a user's run can end)
                if proc.returncode not in (0, 3):
                    raise RuntimeError(f"ellipca run {label} exited {proc.returncode}")
                times[label].append(time.perf_counter() - t0)
                r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu[label].append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
                stages[label] = json.loads((out / "report.json").read_text())["seconds"]
    res: dict = {"slices": slices, "workers": workers, "repeat": repeat}
    res["load"] = (load0, os.getloadavg()[0])
    res["labels"] = [label for label, _ in runs]
    for label in res["labels"]:
        res[label] = {
            "wall": statistics.median(times[label]),
            "cpu": statistics.median(cpu[label]),
            "walls": times[label],
            "stages": stages[label],
        }
    base = res["no plots"]
    for label in res["labels"][1:]:
        r = res[label]
        r["ratio"] = r["wall"] / base["wall"]
        r["cpu_ratio"] = r["cpu"] / base["cpu"]
        r["pair_ratio"] = statistics.median(
            w / w0 for w, w0 in zip(times[label], times["no plots"], strict=True)
        )
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--slices", type=int, default=60)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--keep", type=Path, default=None, help="keep the outputs here")
    ap.add_argument("--levels", default="basic", help="plot levels to time: basic[,full]")
    a = ap.parse_args()
    res = measure(
        repeat=a.repeat,
        slices=a.slices,
        workers=a.workers,
        levels=tuple(a.levels.split(",")),
        keep=a.keep,
    )
    load = res["load"]
    print(
        f"{a.slices}-slice skull, {a.workers} workers, median of {a.repeat} "
        f"(load average {load[0]:.2f} before, {load[1]:.2f} after):"
    )
    for k in res["labels"]:
        r = res[k]
        walls = ", ".join(f"{w:.2f}" for w in r["walls"])
        print(f"  {k:14s} {r['wall']:6.2f} s wall ({walls}), {r['cpu']:6.2f} CPU s")
        print(f"  {'':14s} stages {r['stages']}")
    base = res["no plots"]
    for k in res["labels"][1:]:
        r = res[k]
        goal = f" (goal <= {GOAL}x)" if k == "--plots=basic" else ""
        print(
            f"  {k} costs {r['ratio']:.2f}x a run without{goal} (median of the repeats' "
            f"ratios {r['pair_ratio']:.2f}x), {r['cpu_ratio']:.2f}x its CPU "
            f"({r['cpu'] - base['cpu']:.2f} CPU s more)"
        )


if __name__ == "__main__":
    main()

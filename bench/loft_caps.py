"""Dome against flat caps: lofting time on stacks where every contour is capped.

20 slices of rings that move between slices (no ring overlaps its neighbour slice's
rings, so every ring gets two caps): the worst case for caps. Run as
``python bench/loft_caps.py [--max-vertices N] [--repeat K] [--cpu]``; prints a markdown table.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from ellipca_cli.contour import Contour
from ellipca_cli.loft import loft


def moving_rings(total: int, *, slices: int = 20, per_ring: int = 400):
    """``slices`` slices of rings of ``per_ring`` vertices, ``total`` vertices in all."""
    rings = max(total // (slices * per_ring), 1)
    t = np.linspace(0, 2 * np.pi, per_ring, endpoint=False)
    unit = np.column_stack([np.cos(t), np.sin(t)])
    side = int(np.ceil(np.sqrt(rings)))
    cs = []
    for k in range(slices):
        shift = 25.0 * (k % 2)  # every other slice half a pitch over: no overlap
        row = []
        for i in range(rings):
            c = np.array([50.0 * (i % side) + shift, 50.0 * (i // side) + shift])
            row.append(Contour(c + 10.0 * unit, closed=True))
        cs.append(row)
    return cs, np.arange(slices, dtype=float)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--max-vertices", type=int, default=160_000)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument(
        "--cpu",
        action="store_true",
        help="time in process CPU seconds instead of wall seconds (steadier on a shared machine)",
    )
    a = ap.parse_args(argv)
    clock = time.process_time if a.cpu else time.perf_counter

    def timed(fn, *, repeat):
        # the median of ``repeat`` calls, on the chosen clock
        ts = []
        for _ in range(repeat):
            t0 = clock()
            fn()
            ts.append(clock() - t0)
        return statistics.median(ts), None

    sizes = [n for n in (20_000, 40_000, 80_000, 160_000, 320_000, 640_000, 1_000_000)]
    sizes = [n for n in sizes if n <= a.max_vertices]
    cs, z = moving_rings(16_000)
    loft(cs, z, caps="dome")  # warm up: imports, first calls
    print("| contour vertices | flat (s) | dome (s) | dome / flat |")
    print("|---|---|---|---|")
    for n in sizes:
        cs, z = moving_rings(n)
        nv = sum(len(c.points) for s in cs for c in s)
        tf, _ = timed(lambda cs=cs, z=z: loft(cs, z, caps="flat").mesh, repeat=a.repeat)
        td, _ = timed(lambda cs=cs, z=z: loft(cs, z, caps="dome").mesh, repeat=a.repeat)
        print(f"| {nv:,} | {tf:.2f} | {td:.2f} | {td / tf:.2f} |", flush=True)


if __name__ == "__main__":
    main()

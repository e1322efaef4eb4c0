"""Refinement cost against the number of contours in a slice (the touching check).

K circles of radius 10, 25 apart on a grid, each sampled by 600 points with noise ±0.5
and traced 0.4 inside; :func:`ellipca_cli.refine.refine_contours` moves them back. The
refinement is linear in the points and O(K log K) in the contours (each refined
contour's touching check looks at the contours an STRtree puts near it), so the time
per contour should stay flat as K grows: the table's last column is each K's time per
contour over the smallest K's, in the same run.

    python bench/refine_scaling.py [--sizes 50 200 800] [--repeat 3]

``--pipeline N`` times instead the refinement of the first N slices of BENCHMARKS.md
section 6's stack (four tubes of radius about 200 δn, noise 3 δn, ~4,900 points each;
the same generator as bench/run_all.py), each traced and integrated once beforehand, and
``--levels`` repeats it with other numbers of nested windows (``refine_levels``), so
the cost of the windows is measured in one run:

    python bench/refine_scaling.py --pipeline 5 --levels 1 4 6
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from common import pipeline_tubes_slice

from ellipca_cli.contour import Contour
from ellipca_cli.refine import refine_contours


def rings(k: int, seed: int = 0) -> tuple[list[Contour], np.ndarray]:
    """K traced circles on a grid and their noisy samples."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(k)))
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    unit = np.column_stack([np.cos(t), np.sin(t)])
    cs, pts = [], []
    for i in range(k):
        c = np.array([i % side, i // side]) * 25.0
        cs.append(Contour(c + 9.6 * unit, True))
        a = rng.uniform(0, 2 * np.pi, 600)
        r = 10 + rng.uniform(-0.5, 0.5, 600)
        pts.append(c + np.column_stack([r * np.cos(a), r * np.sin(a)]))
    return cs, np.vstack(pts)


def pipeline_slices(n: int) -> list[tuple]:
    """The first n slices of the pipeline benchmark, traced and integrated (refine's input)."""
    from ellipca_cli.params import TopologyParams
    from ellipca_cli.reconstruction import reconstruct_slice

    rng = np.random.default_rng(0)
    jobs = []
    for k in range(n):
        p = pipeline_tubes_slice(k, rng)
        sr = reconstruct_slice(p, topology_params=TopologyParams(refine=False))
        sc = sr.trace.scale
        band = max(2.0 * sc.noise, sc.delta)
        jobs.append((sr.contours, p, sc.radius, band, sr.integration.fitted))
    return jobs


def time_pipeline(n: int, levels: list[int], repeat: int) -> None:
    from ellipca_cli.params import Tuning

    jobs = pipeline_slices(n)
    print("| refine_levels | s per slice (best of repeats) | vertices in → out |")
    print("|---:|---:|---:|")
    for lv in levels:
        tn = Tuning(refine_levels=lv)
        best, res = np.inf, []
        for _ in range(repeat):
            t0 = time.perf_counter()
            res = [
                refine_contours(c, p, radius=R, band=b, fixed=f, tuning=tn)
                for c, p, R, b, f in jobs
            ]
            best = min(best, time.perf_counter() - t0)
        vin = sum(r.vertices_in for r in res)
        vout = sum(r.vertices_out for r in res)
        print(f"| {lv} | {best / n:.4f} | {vin} → {vout} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 200, 800])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--pipeline", type=int, default=0, help="time N pipeline-bench slices")
    ap.add_argument("--levels", type=int, nargs="+", default=[4])
    a = ap.parse_args()
    if a.pipeline:
        time_pipeline(a.pipeline, a.levels, a.repeat)
        return
    rows = []
    for k in a.sizes:
        cs, pts = rings(k)
        best = np.inf
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            refine_contours(cs, pts, radius=3.0, band=1.0)
            best = min(best, time.perf_counter() - t0)
        rows.append((k, best, best / k))
    base = rows[0][2]
    print("| contours | seconds (best) | ms per contour | per contour vs smallest |")
    print("|---:|---:|---:|---:|")
    for k, s, per in rows:
        print(f"| {k} | {s:.3f} | {1e3 * per:.2f} | {per / base:.2f}× |")


if __name__ == "__main__":
    main()

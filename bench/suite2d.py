"""The 2D test-curve suite: topology pass rate and Hausdorff/δn per noise level."""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict

import numpy as np

from ellipca_cli.metrics import curve_hausdorff, topology_counts
from ellipca_cli.synth import CURVES, sample_contours
from ellipca_cli.topology import check_manifold, reconstruct


def run_case(name, noise, model, seed, fn=reconstruct):
    cv = CURVES[name]
    rng = np.random.default_rng(seed)
    pts = sample_contours(cv.curves, spacing=1.0, noise=noise, noise_model=model, rng=rng)
    pts = pts[rng.permutation(len(pts))]
    t0 = time.perf_counter()
    cs = fn(pts)
    dt = time.perf_counter() - t0
    counts = topology_counts(cs)
    manifold = not check_manifold(cs)
    ok = counts in cv.accept and manifold
    hd = curve_hausdorff(cs, cv.curves, step=0.25)
    return {
        "case": name,
        "noise": noise,
        "model": model,
        "seed": seed,
        "ok": ok,
        "counts": counts,
        "manifold": manifold,
        "hausdorff": hd,
        "seconds": dt,
        "n": len(pts),
    }


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--noise", type=float, nargs="*", default=[1, 2, 3, 4, 5, 6])
    ap.add_argument("--models", nargs="*", default=["uniform", "gaussian"])
    ap.add_argument("--cases", nargs="*", default=list(CURVES))
    ap.add_argument("-v", action="store_true")
    a = ap.parse_args(argv)
    by_noise = defaultdict(list)
    for k in a.noise:
        for m in a.models:
            for name in a.cases:
                for s in range(a.seeds):
                    r = run_case(name, k, m, s)
                    by_noise[k].append(r)
                    if a.v and not r["ok"]:
                        print("FAIL", r, file=sys.stderr)
    for k, rs in by_noise.items():
        ok = np.mean([r["ok"] for r in rs])
        hd = np.median([r["hausdorff"] for r in rs if r["ok"]] or [np.nan])
        print(f"noise {k}: pass {ok:.2%}  median H {hd:.2f}")
        fails = defaultdict(int)
        for r in rs:
            if not r["ok"]:
                fails[r["case"]] += 1
        print("   fails:", dict(fails))


if __name__ == "__main__":
    main()

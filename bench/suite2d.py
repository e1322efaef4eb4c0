"""The 2D test-curve suite: topology pass rate and Hausdorff/δn per noise level.

Two pass rates per noise level K: the topology criterion (right closed/open counts and a
1-manifold) and issue 11's geometric one (the topology right AND the two-sided Hausdorff
distance to the true curves ≤ (K + 3) δn).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict

import numpy as np

from ellipca_cli.metrics import curve_hausdorff, topology_counts
from ellipca_cli.reconstruction import reconstruct
from ellipca_cli.synth import CURVES, sample_contours
from ellipca_cli.topology import check_manifold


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
    # issue 11: right topology AND two-sided Hausdorff ≤ (noise + 3) δn (δn = 1 here), so a
    # "right count" of one curve made of a few chords does not pass
    geo_ok = ok and hd <= noise + 3.0
    return {
        "case": name,
        "noise": noise,
        "model": model,
        "seed": seed,
        "ok": ok,
        "geo_ok": geo_ok,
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
        geo = np.mean([r["geo_ok"] for r in rs])
        hd = np.median([r["hausdorff"] for r in rs if r["ok"]] or [np.nan])
        print(
            f"noise {k}: pass {ok:.2%} (topology)  {geo:.2%} (topology and H ≤ {k + 3:g} δn)"
            f"  median H {hd:.2f}"
        )
        fails = defaultdict(int)
        geo_fails = defaultdict(int)
        for r in rs:
            if not r["ok"]:
                fails[r["case"]] += 1
            elif not r["geo_ok"]:
                geo_fails[r["case"]] += 1
        print("   fails:", dict(fails))
        print("   right topology, Hausdorff too large:", dict(geo_fails))


if __name__ == "__main__":
    main()

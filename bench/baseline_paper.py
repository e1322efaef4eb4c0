"""Algorithm 1 as published: the baseline every benchmark table compares against.

Deliberately plain (paper Sect. 3.4): every inclusion test scans the whole sample
(O(N) per test, no spatial index), α = 5δ fixed, r = noise + δ, Lower_Bound = 0.9,
λ = α/2, Max_Trials = 10, ellipse d = 2α(1 − ρ²) recomputed from the last ρ (no
monotone schedule), seeds = first unused point whose disk has ρ ≥ 0.9 (in input order),
decimation of the points inside the supports of a finished fragment. The paper does not
say how a fragment stops on a closed curve; we stop it when it comes back within λ of its
own start after at least 2α of arc, or after N steps. Integration: ends closer than
δ_s = 2α are joined (paper Fig. 4(c)), then crossings are split with the left rule
(the paper's convention), using the same splitting code as ours.

δ and the noise are given (the paper takes them from the device); the benchmarks pass the
true nominal δn and the true noise amplitude.
"""

from __future__ import annotations

import numpy as np

from ellipca_cli.contour import nest, polyline_length
from ellipca_cli.params import SplitMode
from ellipca_cli.topology import resolve_crossings
from ellipca_cli.topology.cleanup import _guard


def _pca(Q):
    c = Q.mean(axis=0)
    D = Q - c
    sxx, syy, sxy = D[:, 0] @ D[:, 0], D[:, 1] @ D[:, 1], D[:, 0] @ D[:, 1]
    tr = sxx + syy
    if tr <= 0:
        return 0.0, c, np.array([1.0, 0.0])
    th = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    return float(np.hypot(sxx - syy, 2 * sxy) / tr), c, np.array([np.cos(th), np.sin(th)])


def trace_paper(S, *, delta, noise, lower_bound=0.9, max_trials=10):
    S = np.asarray(S, dtype=float)
    n = len(S)
    alpha = 5.0 * delta
    r = noise + delta
    lam = 0.5 * alpha
    unused = np.ones(n, dtype=bool)
    acc_incl = acc_dec = 0
    frags = []

    def disk(p, rad):
        nonlocal acc_incl
        acc_incl += n
        return S[np.hypot(*(S - p).T) <= rad]

    def find_seed():
        nonlocal acc_incl
        for i in np.flatnonzero(unused):
            acc_incl += n
            m = np.hypot(*(S - S[i]).T) <= r
            unused[i] = False  # considered (a seed point leaves the search space too)
            if m.sum() >= 3:
                rho, pt, vt = _pca(S[m])
                if rho >= 0.9:
                    return pt, vt
        return None

    steps = 0
    while True:
        s = find_seed()
        if s is None:
            break
        p0, v0 = s
        used_here = np.zeros(n, dtype=bool)
        Q = [(p0, v0), (p0, -v0)]
        pieces = []
        for p, v in Q:
            local = [p.copy()]
            start = p.copy()
            arc = 0.0
            while steps < 4 * n:  # the paper gives no bound; ours: 4N steps in all
                steps += 1
                pt = p + lam * v
                m = np.hypot(*(S - pt).T) <= r  # local_S = S ∩ B(p_t, r), line 16
                acc_incl += n
                if m.sum() < 3:
                    break
                rho, ct, vt = _pca(S[m])
                trials = 1
                sel = m
                while trials < max_trials and rho < lower_bound:
                    d = 2 * alpha * (1 - rho * rho)
                    f1, f2 = pt + 0.5 * d * v, pt - 0.5 * d * v
                    sel = (np.hypot(*(S - f1).T) + np.hypot(*(S - f2).T)) <= 2 * alpha
                    acc_incl += n
                    trials += 1
                    if sel.sum() < 3:
                        rho = 0.0
                        continue
                    rho, ct, vt = _pca(S[sel])
                if trials >= max_trials and rho < lower_bound:
                    break
                if vt @ v < 0:
                    vt = -vt
                used_here |= sel
                p, v = ct, vt
                arc += lam
                local.append(p.copy())
                if arc > 2 * alpha and np.hypot(*(p - start)) < lam:
                    break
            pieces.append(np.asarray(local))
        acc_dec += int(used_here.sum())
        unused &= ~used_here
        frag = np.vstack([pieces[1][::-1], pieces[0][1:]])
        if len(frag) >= 2:
            frags.append(frag)
    return frags, {
        "point_accesses_inclusion": acc_incl,
        "point_accesses_decimation": acc_dec,
        "fragments": len(frags),
    }


def join_paper(frags, ds):
    """Join fragments whose end points are closer than ds (no tangent test), greedily."""
    curves = [f.copy() for f in frags]
    changed = True
    while changed:
        changed = False
        for i in range(len(curves)):
            a = curves[i]
            if np.hypot(*(a[0] - a[-1])) < ds and len(a) > 3:
                continue
            for j in range(len(curves)):
                if i == j:
                    continue
                b = curves[j]
                for aa, bb in ((a, b), (a, b[::-1]), (a[::-1], b), (a[::-1], b[::-1])):
                    if np.hypot(*(aa[-1] - bb[0])) < ds:
                        curves[i] = np.vstack([aa, bb])
                        del curves[j]
                        changed = True
                        break
                if changed:
                    break
            if changed:
                break
    out = []
    for c in curves:
        closed = len(c) > 3 and np.hypot(*(c[0] - c[-1])) < ds
        out.append((c, closed))
    return out


def reconstruct_paper(S, *, delta, noise):
    frags, stats = trace_paper(S, delta=delta, noise=noise)
    alpha = 5.0 * delta
    curves = join_paper(frags, 2 * alpha)
    curves, _ = resolve_crossings(curves, split=SplitMode.LEFT, R=alpha)
    kept = [
        (p, c)
        for p, c in curves
        if len(p) >= (3 if c else 2) and polyline_length(p, closed=c) >= (2 * alpha)
    ]
    kept, _ = _guard(kept)
    contours = nest([p for p, c in kept if c], open_curves=[p for p, c in kept if not c])
    stats["contours"] = len(contours)
    return contours, frags, stats

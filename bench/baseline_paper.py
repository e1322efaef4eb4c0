"""Algorithm 1 of the paper at its best: the baseline every "ours vs the paper" figure uses.

This module is a self-contained reading of the paper's Algorithm 1 (Sect. 3.4) and of its
"Integration of PL fragments" (Sect. 3.5, Fig. 4). It uses numpy only (no spatial index,
no import from ellipca_cli), so that it measures the paper and not our library. Where
the paper fixes a value we use it; where it leaves a choice open we make the choice that
helps the paper, and say so below.

Fixed by the paper
------------------
* α = 5δ, δ the effective sampling interval δ = δn + ε (Sect. 1: "nominal plus
  stochastic components"; Sect. 3.2). We take ε = the noise amplitude, so α grows with
  the noise: with α = 5δn a support holds ~10 points along the curve but, at 4δn, a
  band as wide as it is long (ρ ≈ 0.2), and Algorithm 1 cannot see a trend at all.
  (``alpha_of_noise=False`` gives the other reading, α = 5δn, for comparison.)
* r = noise + δn, the disk of lines 3, 16 and 31 (the comment of Algorithm 1).
* Max_Trials = 10 supports per step (Sect. 3.1: "limited to 10").
* ρ: the linear-regression correlation coefficient of the local set rotated so that its
  trend has slope 1 (Sect. 3.1 steps (a)–(c)). With the trend taken as the principal
  axis (the fixed point of steps (a)–(d)) this is exactly (λ1 − λ2) / (λ1 + λ2) of the
  2×2 covariance, which is what ``_pca`` returns.
* The ellipse mutation of lines 18–24 as listed: d = 2α(1 − ρ²) from the last ρ, foci
  p_t ± (d/2)·v along the last reliable tangent v, p_t the centre of mass of the last
  support (line 17/22 overwrite p_t), no other schedule.
* Decimation (Sect. 4.4): the points that took part in a finished PL curve's supports
  leave the search space; every inclusion test scans the whole current search space
  (O(N) per test, the paper's cost model), and point accesses are counted as in Fig. 18.

Left open by the paper, chosen in its favour
--------------------------------------------
* Lower_Bound: not given. 0.6 (``LOWER_BOUND``), the best of {0.5, 0.6, 0.7, 0.8, 0.9}
  on the acceptance cases (a circle, the Cassini oval of ``common.cassini_oval`` and the
  pelvis-like slice of BENCHMARKS §1, at 1–4 δn, 3 seeds each: 27, 27, 25, 27 and 20 of
  36 right; 0.6 has the smallest Hausdorff distance of the three that tie). A straight
  band of half-width K δn in a support of semi-axis α = 5(1 + K) δn has ρ ≥ 0.92, the
  star-shaped set at a right-angle crossing ρ ≈ 0; the lower bound also has to pass
  curved stretches, where the support is large against the radius of curvature.
* λ, the step of line 15: α / 2 (``STEP``), so that consecutive supports overlap by half
  and no stretch of curve is skipped.
* A support of fewer than 3 points has no trend (ρ = 0, and the next ellipse is the disk
  of radius α rather than the degenerate d = 2α segment, which holds no point).
* The success test after the inner loop: ρ ≥ Lower_Bound (the listing's
  ``Num_Trials < Max_Trials`` would reject a support that reached Lower_Bound at its
  10th trial).
* The sign of v_t (PCA gives an axis) is taken along v.
* Stop rules of a fragment (the listing has only "no clear tangent"): it also ends where
  the centre of mass does not advance by λ/4 along v (the sample ends ahead: an open
  end, or the decimated part of an earlier curve); where it comes back within λ of its
  own path heading the same way (within 60°): a closed loop, closed there when that is
  its start, left open for step (1) otherwise; where the second half from a seed comes
  within λ of the first half (their ends are then joined); and after N steps.
* Seeds ("a point whose disk B(p, r) has ρ ≈ 1", lines 3 and 30): candidates in
  decreasing order of their disk's ρ on the whole sample (best tangents first, the order
  independent of the input order); a candidate is accepted when its support, mutated as
  in lines 18–24 with the disk's own axis for v, reaches Lower_Bound. A candidate that
  any support has covered, or that was refused, is not tried again. New seeds are looked
  for after both halves of a seed are traced (the listing looks after each half; looking
  between the halves could seed on the stretch the second half is about to trace).
  Points of a seed's support are decimated with its curve. Ranking the candidates costs
  N inclusion tests of N points once; they are counted with the inclusion tests (and
  alone in ``point_accesses_seed_ranking``): on a slice of a few hundred points they
  are most of them.
* The stop of the whole run (Sect. 4: "when most of the points (near 100%) have been
  considered"): when no candidate is left, which can only find more curves.
* Integration (Sect. 3.5, Fig. 4): (1) ends closer than δ_s are joined, closest pair
  first (a curve's own two ends close it when it is at least 2δ_s long); δ_s = 2α
  (``JOIN``), the gap decimation leaves between two fragments of one curve; (2) every
  crossing is split with the left rule (the paper's convention, Fig. 4(d)): the incoming
  branch continues along the other branch's outgoing one, which keeps directions and
  never makes a new crossing at the node; then curves shorter than 2α (shorter than one
  support: noise) are dropped.

δn and the noise amplitude are given (the paper takes them from the device): the
benchmarks pass the true nominal δn and the true noise amplitude.

What this reading cannot do
---------------------------
With these choices it reconstructs a circle (clean to 4δn) and the nearly
self-intersecting Cassini oval at 1–4 δn (tests/test_baseline_paper.py). It fails the
pelvis-like slice of BENCHMARKS §1 from 2δn on, and no open choice above changes that:
the holes there are 12.5 δn from the outer contour, and α = 5δ = 5(1 + K) δn is 15 δn at
2δn, so a support centred on one boundary takes in the other (although δ = 3δn meets the
paper's Nyquist condition, δ below half the smallest detail). The other reading of
δ (α = 5δn, ``alpha_of_noise=False``) keeps the supports small but then holds a band as
wide as it is long from 3δn on (ρ ≈ 0.2 at 4δn) and fails the circle. The figure is
docs/bench/pelvis_noise.png (right column) from ``make bench``.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

LOWER_BOUND = 0.6
MAX_TRIALS = 10
STEP = 0.5  # λ in units of α
JOIN = 2.0  # δ_s in units of α
MIN_LENGTH = 2.0  # shortest kept curve, in units of α
PROGRESS = 0.25  # least advance of a step, in units of λ


def _pca(Q):
    """ρ, centre of mass and unit trend of a point set (Sect. 3.1); ρ = 0 below 3 points."""
    if len(Q) < 3:
        c = Q.mean(axis=0) if len(Q) else None
        return 0.0, c, None
    c = Q.mean(axis=0)
    D = Q - c
    sxx, syy, sxy = D[:, 0] @ D[:, 0], D[:, 1] @ D[:, 1], D[:, 0] @ D[:, 1]
    tr = sxx + syy
    if tr <= 0:
        return 0.0, c, None
    th = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    return float(np.hypot(sxx - syy, 2 * sxy) / tr), c, np.array([np.cos(th), np.sin(th)])


class _Tracer:
    """Algorithm 1 on one sample; counts point accesses as the paper's Fig. 18 does."""

    def __init__(self, S, *, delta, noise, lower_bound, max_trials, alpha_of_noise):
        self.S = S
        self.n = len(S)
        eff = delta * (1.0 + noise) if alpha_of_noise else delta
        self.alpha = 5.0 * eff
        self.r = delta * (1.0 + noise)
        self.lam = STEP * self.alpha
        self.lb = lower_bound
        self.max_trials = max_trials
        self.alive = np.ones(self.n, dtype=bool)  # the search space (decimation)
        self.covered = np.zeros(self.n, dtype=bool)  # inside some support
        self.acc_incl = 0
        self.acc_dec = 0
        self.acc_rank = 0
        self.why = []  # why each half stopped (stats["stops"])

    def _in_disk(self, idx, c, rad):
        self.acc_incl += len(idx)
        P = self.S[idx]
        return idx[((P - c) ** 2).sum(axis=1) <= rad * rad]

    def _in_ellipse(self, idx, f1, f2):
        self.acc_incl += len(idx)
        P = self.S[idx]
        s = np.sqrt(((P - f1) ** 2).sum(axis=1)) + np.sqrt(((P - f2) ** 2).sum(axis=1))
        return idx[s <= 2 * self.alpha]

    def support(self, pt, v):
        """Lines 16–24: disk B(p_t, r), then ellipses along v until ρ ≥ Lower_Bound.

        Returns (ok, centre, tangent, indices of the last support).
        """
        idx = np.flatnonzero(self.alive)
        sel = self._in_disk(idx, pt, self.r)
        self.covered[sel] = True
        rho, c, vt = _pca(self.S[sel])
        c = pt if c is None else c
        trials = 1
        while trials < self.max_trials and rho < self.lb:
            d = 2 * self.alpha * (1 - rho * rho) if vt is not None else 0.0
            sel = self._in_ellipse(idx, c + 0.5 * d * v, c - 0.5 * d * v)
            self.covered[sel] = True
            rho, c2, vt = _pca(self.S[sel])
            c = c if c2 is None else c2
            trials += 1
        if rho < self.lb or vt is None:
            return False, c, None, sel
        if vt @ v < 0:
            vt = -vt
        return True, c, vt, sel

    def half(self, p, v, other, used):
        """Lines 12–29 from one queue element: (vertices, closed)."""
        local = [p.copy()]
        heads = [v.copy()]
        back = max(3, int(np.ceil(2 * self.alpha / self.lam)) + 1)
        for _ in range(self.n):
            ok, c, vt, sel = self.support(p + self.lam * v, v)
            if not ok:
                self.why.append("no_tangent")
                break
            if (c - p) @ v < PROGRESS * self.lam:
                self.why.append("progress")
                break
            used[sel] = True
            p, v = c, vt
            local.append(p.copy())
            heads.append(v.copy())
            if len(local) > back:
                Q = np.asarray(local[:-back])
                H = np.asarray(heads[:-back])
                dist = np.hypot(*(Q - p).T)
                near = (dist < self.lam) & (H @ v > 0.5)
                if near.any():
                    j = int(np.flatnonzero(near)[0])
                    self.why.append("loop")
                    return np.asarray(local[:-1]), j <= 1
            if len(other) > 2:
                dist = np.hypot(*(other[2:] - p).T)
                if (dist < self.lam).any():
                    self.why.append("met")
                    break
        return np.asarray(local), False

    def seeds(self):
        """Candidates for lines 3 and 30: disk ρ on the whole sample, best first."""
        self.acc_rank = self.n * self.n
        rho = np.zeros(self.n)
        for i in range(self.n):
            m = self._in_disk(np.arange(self.n), self.S[i], self.r)
            rho[i] = _pca(self.S[m])[0]
        return np.argsort(-rho, kind="stable")

    def find_seed(self, order, pos, tried):
        while pos < len(order):
            i = order[pos]
            pos += 1
            if tried[i] or self.covered[i] or not self.alive[i]:
                continue
            tried[i] = True
            idx = np.flatnonzero(self.alive)
            m = self._in_disk(idx, self.S[i], self.r)
            _, c, v = _pca(self.S[m])
            if v is None:
                continue
            ok, c, vt, sel = self.support(c, v)
            if ok:
                return pos, c, vt, sel
        return pos, None, None, None


def trace_paper(
    S, *, delta, noise, lower_bound=LOWER_BOUND, max_trials=MAX_TRIALS, alpha_of_noise=True
):
    """Algorithm 1: PL fragments of a noisy sample.

    Parameters
    ----------
    S : ndarray of shape (N, 2)
    delta : float
        Nominal sampling interval δn.
    noise : float
        Noise amplitude in units of δn.

    Returns
    -------
    fragments : list of (ndarray of shape (M, 2), bool)
        Vertices and whether the fragment closed on itself.
    stats : dict
        Point accesses (inclusion tests, decimation) and counts.
    """
    S = np.ascontiguousarray(S, dtype=float)
    T = _Tracer(
        S,
        delta=delta,
        noise=noise,
        lower_bound=lower_bound,
        max_trials=max_trials,
        alpha_of_noise=alpha_of_noise,
    )
    frags = []
    if len(S) >= 3:
        order = T.seeds()
        tried = np.zeros(len(S), dtype=bool)
        pos = 0
        while True:
            pos, p0, v0, sel = T.find_seed(order, pos, tried)
            if p0 is None:
                break
            used = np.zeros(len(S), dtype=bool)
            used[sel] = True
            fwd, closed = T.half(p0, v0, np.zeros((0, 2)), used)
            if closed:
                frag = fwd
            else:
                bwd, _ = T.half(p0, -v0, fwd, used)
                frag = np.vstack([bwd[::-1], fwd[1:]])
            T.acc_dec += int(T.alive.sum())  # one pass over the search space
            T.alive &= ~used
            if len(frag) >= 2:
                frags.append((frag, closed))
    return frags, {
        "point_accesses_inclusion": T.acc_incl,
        "point_accesses_decimation": T.acc_dec,
        "point_accesses_seed_ranking": T.acc_rank,
        "fragments": len(frags),
        "alpha": T.alpha,
        "stops": dict(Counter(T.why)),
    }


# ---------------------------------------------------------------- integration (Fig. 4)


def _length(p, closed):
    q = np.vstack([p, p[:1]]) if closed else p
    return float(np.hypot(*np.diff(q, axis=0).T).sum()) if len(q) > 1 else 0.0


def join_paper(frags, ds):
    """Step (1): join ends closer than ``ds``, closest pair first; a curve's own ends close it."""
    curves = [[np.asarray(p, dtype=float), bool(c)] for p, c in frags]
    while True:
        ends = [(k, e) for k, (p, c) in enumerate(curves) if not c for e in (0, -1)]
        best = None
        for a in range(len(ends)):
            for b in range(a + 1, len(ends)):
                (ka, ea), (kb, eb) = ends[a], ends[b]
                pa, pb = curves[ka][0], curves[kb][0]
                if ka == kb and (len(pa) < 3 or _length(pa, False) < 2 * ds):
                    continue
                d = float(np.hypot(*(pa[ea] - pb[eb])))
                if d < ds and (best is None or d < best[0]):
                    best = (d, ka, ea, kb, eb)
        if best is None:
            break
        _, ka, ea, kb, eb = best
        if ka == kb:
            curves[ka][1] = True
            continue
        pa = curves[ka][0] if ea == -1 else curves[ka][0][::-1]
        pb = curves[kb][0] if eb == 0 else curves[kb][0][::-1]
        curves[ka] = [np.vstack([pa, pb]), False]
        del curves[kb]
    return [(p, c) for p, c in curves]


def _segments(curves):
    A, B, cid, sid = [], [], [], []
    for k, (p, c) in enumerate(curves):
        q = np.vstack([p, p[:1]]) if c else p
        A.append(q[:-1])
        B.append(q[1:])
        cid.append(np.full(len(q) - 1, k))
        sid.append(np.arange(len(q) - 1))
    if not A:
        return (np.zeros((0, 2)),) * 2 + (np.zeros(0, int),) * 2
    return np.vstack(A), np.vstack(B), np.concatenate(cid), np.concatenate(sid)


def _first_crossing(curves):
    """The first proper crossing (curve a, segment i, curve b, segment j), or None."""
    A, B, cid, sid = _segments(curves)
    m = len(A)
    nseg = {k: (len(p) if c else len(p) - 1) for k, (p, c) in enumerate(curves)}
    for i in range(m - 1):
        a, b = A[i], B[i]
        P, Q = A[i + 1 :], B[i + 1 :]
        r = b - a
        s = Q - P
        den = r[0] * s[:, 1] - r[1] * s[:, 0]
        ok = np.abs(den) > 1e-12
        den = np.where(ok, den, 1.0)
        qp = P - a
        t = (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / den
        u = (qp[:, 0] * r[1] - qp[:, 1] * r[0]) / den
        hit = ok & (t > 0) & (t < 1) & (u > 0) & (u < 1)
        same = cid[i + 1 :] == cid[i]
        gap = np.abs(sid[i + 1 :] - sid[i])
        n = nseg[cid[i]]
        adjacent = same & ((gap <= 1) | (gap == n - 1))
        hit &= ~adjacent
        if hit.any():
            j = i + 1 + int(np.flatnonzero(hit)[0])
            return int(cid[i]), int(sid[i]), int(cid[j]), int(sid[j])
    return None


def _open_at(p, i):
    """A closed curve opened between vertices i and i+1: from p[i+1] round to p[i]."""
    return np.vstack([p[i + 1 :], p[: i + 1]])


def split_crossings(curves, max_splits=None):
    """Step (2): reconnect every crossing with the left rule (directions kept)."""
    curves = [(np.asarray(p, dtype=float), bool(c)) for p, c in curves]
    budget = max_splits if max_splits is not None else 50 + 4 * sum(len(p) for p, _ in curves)
    splits = 0
    while splits < budget:
        x = _first_crossing(curves)
        if x is None:
            break
        splits += 1
        ka, i, kb, j = x
        (pa, ca), (pb, cb) = curves[ka], curves[kb]
        if ka == kb:
            i, j = min(i, j), max(i, j)
            loop = pa[i + 1 : j + 1]
            rest = (
                np.vstack([pa[j + 1 :], pa[: i + 1]])
                if ca
                else np.vstack([pa[: i + 1], pa[j + 1 :]])
            )
            new = [(loop, True), (rest, ca)]
            others = [cv for k, cv in enumerate(curves) if k != ka]
        else:
            if ca and cb:
                new = [(np.vstack([_open_at(pa, i), _open_at(pb, j)]), True)]
            elif ca:
                new = [(np.vstack([pb[: j + 1], _open_at(pa, i), pb[j + 1 :]]), False)]
            elif cb:
                new = [(np.vstack([pa[: i + 1], _open_at(pb, j), pa[i + 1 :]]), False)]
            else:
                new = [
                    (np.vstack([pa[: i + 1], pb[j + 1 :]]), False),
                    (np.vstack([pb[: j + 1], pa[i + 1 :]]), False),
                ]
            others = [cv for k, cv in enumerate(curves) if k not in (ka, kb)]
        curves = others + [(p, c) for p, c in new if len(p) >= (3 if c else 2)]
    return curves, splits


def reconstruct_paper(S, *, delta, noise, alpha_of_noise=True):
    """Algorithm 1 and the integration of Fig. 4: simple curves of one slice.

    Returns
    -------
    curves : list of (ndarray of shape (M, 2), bool)
        Vertices and closed flag of every output curve.
    fragments : list of ndarray of shape (M, 2)
        Algorithm 1's PL fragments (before integration).
    stats : dict
    """
    frags, stats = trace_paper(S, delta=delta, noise=noise, alpha_of_noise=alpha_of_noise)
    alpha = stats["alpha"]
    curves = join_paper(frags, JOIN * alpha)
    curves, splits = split_crossings(curves)
    curves = [
        (p, c)
        for p, c in curves
        if len(p) >= (3 if c else 2) and _length(p, c) >= MIN_LENGTH * alpha
    ]
    stats["crossings_split"] = splits
    stats["contours"] = len(curves)
    return curves, [f for f, _ in frags], stats

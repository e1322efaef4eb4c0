"""Tiling: the band of triangles between two loops of consecutive slices.

Vertices are matched by normalised arc length from a common start (the closest vertex
pair), advancing on whichever loop is behind; O(m + n) and every triangle uses contour
vertices only, so cutting the mesh at a slice returns the slice's contours exactly.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..contour import Contour
from ..params import LoftParams
from .branching import _composite, _siblings
from .correspondence import _components, _match

#: heights (fractions of a band) at which a band's section is checked to be simple: a
#: band between two loops is free of self-intersections exactly when its section at every
#: height is a simple polygon (each triangle cuts a height in one segment between two
#: spans), and a fold shows over a range of heights; denser near the ends, where a fold
#: against a branching's thin corridor shows only close to its level
_CHECK_HEIGHTS = (
    0.001,
    0.004,
    0.015,
    0.05,
    1 / 6,
    2 / 6,
    3 / 6,
    4 / 6,
    5 / 6,
    0.95,
    0.985,
    0.996,
    0.999,
)

#: the heights a plain 1:1 band is checked at
_QUICK_HEIGHTS = (0.25, 0.5, 0.75)

#: a band that folded once is a hard one: its retilings are checked at many more heights
#: (a fold seen only between 0.21 and 0.25 of a branching band: blobs seed 16)
_DENSE_HEIGHTS = tuple(sorted(set(_CHECK_HEIGHTS) | {k / 65 for k in range(1, 65)}))

#: the optimal (shortest spans) tiling costs O(m·n); above this many cells a band keeps
#: the arc-length tiling even when it folds
_MAX_DP_CELLS = 4_000_000

#: how many start pairs a folding band tries for its shortest-span tiling
_RESTARTS = 8


def _start_pair(la: np.ndarray, lb: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll both loops to start at their closest vertex pair once centred.

    An oblique tube's sections do not overlap; the raw closest pair would twist it.
    """
    A, B = V[la, :2], V[lb, :2]
    A = A - A.mean(axis=0)
    B = B - B.mean(axis=0)
    d, j = cKDTree(B).query(A)
    i0 = int(np.argmin(d))
    return np.roll(la, -i0), np.roll(lb, -int(j[i0]))


def _arc_length_steps(la: np.ndarray, lb: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Match vertices by normalised arc length: the steps (True: advance on la)."""
    m = len(la)

    def cum(P):
        q = np.vstack([P, P[:1]])
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(q, axis=0).T))])
        return s / s[-1] if s[-1] > 0 else np.linspace(0, 1, len(q))

    sa, sb = cum(V[la, :2]), cum(V[lb, :2])
    # merge the two parameter sequences: advance on whichever loop's next vertex comes
    # first (a stable sort of both; on a tie the lower loop advances first)
    order = np.argsort(np.concatenate([sa[1:], sb[1:]]), kind="stable")
    return order < m


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped into [−π, π)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def _limit_folds(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Which edges of loop Q fold the band when fanned to a vertex of loop P: (len P, len Q).

    Close to P the band's section is P with the spans' ends moved a little toward Q: an
    edge q_j → q_j+1 of Q fanned to p_i (the triangle (p_i, q_j, q_j+1)) puts a tiny copy
    of that edge into the section at p_i, between P's edges in and out of p_i. The section
    stays simple there exactly when the turns in → edge → out add up to P's own turn at
    p_i; they add up to it ± 2π when the edge points back across the corner (a cusp's
    tip fanned to an edge pointing the other way, or a straight stretch to an edge
    pointing back), and the section crosses itself at every height near P.
    """
    dp = np.roll(P, -1, axis=0) - P
    a_out = np.arctan2(dp[:, 1], dp[:, 0])
    a_in = np.roll(a_out, 1)
    dq = np.roll(Q, -1, axis=0) - Q
    a_e = np.arctan2(dq[:, 1], dq[:, 0])
    theta = _wrap(a_out - a_in)[:, None]
    total = _wrap(a_e[None] - a_in[:, None]) + _wrap(a_out[:, None] - a_e[None])
    return np.abs(total - theta) > np.pi


def _shortest_span_steps(
    la: np.ndarray, lb: np.ndarray, V: np.ndarray, *, unfold: bool = False
) -> np.ndarray:
    """Tile with the least total span length (Fuchs–Kedem–Uselton style): the steps.

    A shortest path through the (m + 1) × (n + 1) grid of spans (a_i, b_j), each row
    relaxed at once: D[i, j] = C[j] + min_{k ≤ j}(D[i−1, k] + s[i, k] + p[i−1, k] − C[k])
    with C the running sum of the row's step costs s[i, ·] + q[i, ·]. The penalties p (an
    edge of la fanned to a vertex of lb) and q (an edge of lb fanned to a vertex of la)
    are 0, or with ``unfold`` more than any whole tiling's spans for a fan that folds
    the band next to its loops (:func:`_limit_folds`): the shortest tiling with the
    fewest such fans.
    """
    from scipy.spatial.distance import cdist

    m, n = len(la), len(lb)
    A = V[np.append(la, la[0])]
    B = V[np.append(lb, lb[0])]
    S = cdist(A, B)  # S[i, j]: the span (a_i, b_j)
    # pa[i, j]: the penalty of edge a_i → a_i+1 at b_j; pb[i, j]: of edge b_j−1 → b_j at a_i
    pa = pb = np.zeros((1, 1))
    if unfold:
        big = float((m + n) * np.linalg.norm(np.ptp(np.vstack([A, B]), axis=0)) + 1.0)
        pa = np.zeros((m + 1, n + 1))
        pb = np.zeros((m + 1, n + 1))
        pa[:m, :n] = big * _limit_folds(B[:-1, :2], A[:-1, :2]).T
        pa[:m, n] = pa[:m, 0]
        pb[:m, 1:] = big * _limit_folds(A[:-1, :2], B[:-1, :2])
        pb[m] = pb[0]
    # C: the running sums of each row's step costs; S becomes the cost of arriving from
    # the row below, less C (in place: the grid is up to _MAX_DP_CELLS)
    C = S + pb
    C[:, 0] = 0.0
    np.cumsum(C, axis=1, out=C)
    if unfold:
        S[1:] += pa[:-1]
    S -= C
    D = np.empty((m + 1, n + 1))
    D[0] = C[0]
    for i in range(1, m + 1):
        D[i] = C[i] + np.minimum.accumulate(D[i - 1] + S[i])
    steps = np.empty(m + n, dtype=bool)
    i, j = m, n
    for t in range(m + n - 1, -1, -1):
        if unfold:
            up = i > 0 and (j == 0 or D[i - 1, j] + pa[i - 1, j] <= D[i, j - 1] + pb[i, j])
        else:
            up = i > 0 and (j == 0 or D[i - 1, j] <= D[i, j - 1])
        steps[t] = up
        if up:
            i -= 1
        else:
            j -= 1
    return steps


#: a fold left after the retilings is retiled by trying every order of the steps in a
#: window around it, of at most this many steps (C(12, 6) = 924 orders) ...
_WINDOW = 12

#: ... widened by this many steps on each side of the crossing triangles, and checked on
#: this many steps of fixed tiling around it
_WINDOW_PAD = 3
_WINDOW_CONTEXT = 40


def _spans(la: np.ndarray, lb: np.ndarray, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each step's starting span: indices into la and lb (mod their lengths)."""
    ca = np.concatenate([[0], np.cumsum(steps)])[:-1] % len(la)
    cb = np.concatenate([[0], np.cumsum(~steps)])[:-1] % len(lb)
    return ca, cb


def _crossings(
    la: np.ndarray, lb: np.ndarray, steps: np.ndarray, V: np.ndarray, heights: tuple[float, ...]
) -> list[tuple[int, int]]:
    """Pairs of steps whose triangles' sections cross at one of the heights."""
    import shapely

    ca, cb = _spans(la, lb, steps)
    A, B = V[la[ca], :2], V[lb[cb], :2]
    N = len(A)
    out: set[tuple[int, int]] = set()
    for t in heights:
        P = (1 - t) * A + t * B
        segs = shapely.linestrings(np.stack([P, np.roll(P, -1, axis=0)], axis=1))
        i, j = shapely.STRtree(segs).query(segs, predicate="intersects")
        k = (i < j) & ((j - i) % N > 1) & ((i - j) % N > 1)
        out |= set(zip(i[k].tolist(), j[k].tolist(), strict=True))
    return sorted(out)


def _roll_steps(
    la: np.ndarray, lb: np.ndarray, steps: np.ndarray, p: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start the same tiling at step p: both loops rolled to that step's span."""
    ca, cb = _spans(la, lb, steps)
    return np.roll(la, -int(ca[p])), np.roll(lb, -int(cb[p])), np.roll(steps, -p)


def _chains_simple(A: np.ndarray, B: np.ndarray, heights: tuple[float, ...]) -> np.ndarray:
    """Whether the open chains between A and B (K, L, 2) are simple at all the heights."""
    import shapely

    t = np.asarray(heights)[:, None, None, None]
    P = ((1 - t) * A[None] + t * B[None]).reshape(-1, A.shape[1], 2)
    ok = shapely.is_simple(shapely.linestrings(P)).reshape(len(heights), -1)
    return ok.all(axis=0)


def _unfold_windows(
    la: np.ndarray, lb: np.ndarray, steps: np.ndarray, V: np.ndarray, heights: tuple[float, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Retile each short run of steps where the band still folds, by trying every order.

    A fold the shortest tilings cannot avoid is local (a cusp of one loop, its two sides
    closer than the band's spans move them apart, fanned to an edge of the other loop
    that turns back): in a window around the crossing triangles every order of the
    window's steps (the same vertices of each loop, so the tiling outside is unchanged)
    is tried, and the first whose sections at all heights are simple near the window
    is kept.
    """
    import itertools

    N = len(steps)
    if N < _WINDOW + 2 * _WINDOW_CONTEXT:
        return la, lb, steps
    # the crossing pairs as runs of steps (i to j going forward), near runs merged
    runs: list[list[int]] = []
    for i, j in _crossings(la, lb, steps, V, heights):
        if (j - i) % N > _WINDOW:
            i, j = j, i  # the pair wraps around the start
        if (j - i) % N + 1 > _WINDOW:
            continue
        for r in runs:
            if (i - r[0]) % N <= _WINDOW and (j - r[0]) % N <= _WINDOW:
                if (j - r[0]) % N > (r[1] - r[0]) % N:
                    r[1] = j
                break
            if (r[0] - i) % N <= _WINDOW and (r[1] - i) % N <= _WINDOW:
                r[0] = i
                break
        else:
            runs.append([i, j])
    coarse = heights[:: max(len(heights) // 8, 1)]
    for i, j in runs:
        for pad in (1, _WINDOW_PAD):
            w = (j - i) % N + 1 + 2 * pad
            if w > _WINDOW:
                break
            p0 = (i - pad - _WINDOW_CONTEXT) % N
            a, b, st = _roll_steps(la, lb, steps, p0)
            k = int(st[_WINDOW_CONTEXT : _WINDOW_CONTEXT + w].sum())
            pos = np.array(list(itertools.combinations(range(w), k)), dtype=np.int64)
            cand = np.repeat(st[None, : 2 * _WINDOW_CONTEXT + w], len(pos), axis=0)
            order = np.zeros((len(pos), w), dtype=bool)
            order[np.arange(len(pos))[:, None], pos] = True
            cand[:, _WINDOW_CONTEXT : _WINDOW_CONTEXT + w] = order
            # the open chain of the section through the window and its context, per
            # order: simple at a few heights first, then at all
            L = cand.shape[1]
            ca = np.concatenate([np.zeros((len(pos), 1), np.int64), np.cumsum(cand, 1)], 1)
            ca = ca[:, :L]
            A, B = V[a[ca % len(a)], :2], V[b[(np.arange(L)[None] - ca) % len(b)], :2]
            idx = np.arange(len(pos))
            idx = idx[_chains_simple(A[idx], B[idx], coarse)]
            idx = idx[_chains_simple(A[idx], B[idx], heights)] if len(idx) else idx
            if len(idx):
                st[_WINDOW_CONTEXT : _WINDOW_CONTEXT + w] = order[idx[0]]
                # back to the original start, so the other runs' step indices hold
                steps = np.roll(st, p0)
                break
    return la, lb, steps


def _triangles(la: np.ndarray, lb: np.ndarray, adv_a: np.ndarray) -> np.ndarray:
    m, n = len(la), len(lb)
    ia = np.arange(m + 1) % m
    ib = np.arange(n + 1) % n
    ca = np.concatenate([[0], np.cumsum(adv_a)])[:-1]
    cb = np.concatenate([[0], np.cumsum(~adv_a)])[:-1]
    ai, ai1 = la[ia[ca]], la[ia[np.minimum(ca + 1, m)]]
    bj, bj1 = lb[ib[cb]], lb[ib[np.minimum(cb + 1, n)]]
    tri_a = np.column_stack([ai, ai1, bj])
    tri_b = np.column_stack([ai, bj1, bj])
    return np.where(adv_a[:, None], tri_a, tri_b)


def _folds(
    la: np.ndarray,
    lb: np.ndarray,
    adv_a: np.ndarray,
    V: np.ndarray,
    heights: tuple[float, ...] = _CHECK_HEIGHTS,
) -> int:
    """At how many of the heights the band's section is not a simple polygon."""
    import shapely

    m, n = len(la), len(lb)
    ca = np.concatenate([[0], np.cumsum(adv_a)])[:-1] % m
    cb = np.concatenate([[0], np.cumsum(~adv_a)])[:-1] % n
    A, B = V[la[ca], :2], V[lb[cb], :2]
    t = np.asarray(heights)[:, None, None]
    P = ((1 - t) * A[None] + t * B[None]).reshape(-1, 2)
    rings = shapely.linearrings(P, indices=np.repeat(np.arange(len(heights)), len(A)))
    return int(np.count_nonzero(~shapely.is_simple(rings)))


def _tile(
    la: np.ndarray,
    lb: np.ndarray,
    V: np.ndarray,
    *,
    check: bool = True,
    heights: tuple[float, ...] = _CHECK_HEIGHTS,
) -> np.ndarray:
    """Triangles between loop la (lower slice) and loop lb (upper), both like-oriented.

    The arc-length tiling first; where its section folds at some height (two loops of
    different shape: a branching's composite against one contour with a deep notch),
    the tiling with the shortest spans, if that one does not fold, or folds less.
    ``check=False`` for loops known to be alike (a ring and its own copy).
    """
    return _tile_folds(la, lb, V, check=check, heights=heights)[0]


def _tile_folds(
    la: np.ndarray,
    lb: np.ndarray,
    V: np.ndarray,
    *,
    check: bool = True,
    heights: tuple[float, ...] = _CHECK_HEIGHTS,
) -> tuple[np.ndarray, int]:
    """:func:`_tile`, and at how many of the dense heights its result still folds."""
    la, lb = _start_pair(la, lb, V)
    steps = _arc_length_steps(la, lb, V)
    if not check or len(la) * len(lb) > _MAX_DP_CELLS:
        return _triangles(la, lb, steps), 0
    bad = _folds(la, lb, steps, V, heights)
    if not bad:
        return _triangles(la, lb, steps), 0
    best = (_folds(la, lb, steps, V, _DENSE_HEIGHTS), la, lb, steps)
    # the shortest-span tiling from the same start, then from other starts spread along
    # la (each with its nearest vertex on lb): the start pair is fixed in the tiling, and
    # a start inside a fold forces one
    tree = cKDTree(V[lb, :2])
    # the shortest tilings, else the shortest without a fan that folds the band next to
    # a loop (a cusp's tip fanned to an edge turning back: blobs seeds 28 and 70, folded
    # at every height whatever the start)
    for unfold in (False, True):
        for shift in range(0, len(la), max(len(la) // _RESTARTS, 1)):
            a = np.roll(la, -shift)
            b = lb if shift == 0 else np.roll(lb, -int(tree.query(V[a[0], :2])[1]))
            alt = _shortest_span_steps(a, b, V, unfold=unfold)
            f = _folds(a, b, alt, V, _DENSE_HEIGHTS)
            if f < best[0]:
                best = (f, a, b, alt)
            if f == 0:
                break
        if best[0] == 0:
            break
    f, la, lb, steps = best
    if f:
        la2, lb2, st2 = _unfold_windows(la, lb, steps, V, _DENSE_HEIGHTS)
        f2 = _folds(la2, lb2, st2, V, _DENSE_HEIGHTS)
        if f2 < f:
            f, la, lb, steps = f2, la2, lb2, st2
    return _triangles(la, lb, steps), f


def _band(
    lo: list[Contour],
    lo_loops: list[np.ndarray],
    hi: list[Contour],
    hi_loops: list[np.ndarray],
    V: np.ndarray,
    prm: LoftParams,
    dz: float,
) -> tuple[list[np.ndarray], set[int], set[int], dict, np.ndarray]:
    """Faces between two levels of contours (lower ``lo``, upper ``hi``).

    A side with several contours in one component is merged into a composite loop a
    little inside the slab (``prm.branch_offset`` of the spacing): the side's rings are
    first carried straight to that level by walls of quads, and the composite's crotch
    corridor lies there, off the slice plane. So the section of the mesh at a slice is
    the slice's rings alone (no corridor), and the corridor never lies in the plane of a
    cap.

    Returns the faces, the indices of the contours of each level that got a partner,
    counts for the report, and the new vertices of the composites' levels (faces index
    them from ``len(V)`` on).
    """
    faces: list[np.ndarray] = []
    pairs = _match(lo, hi, prm, dz)
    info = {"pairs": len(pairs), "branchings": 0}
    ma: set[int] = set()
    mb: set[int] = set()
    extra: list[np.ndarray] = []
    n_v = len(V)
    Vx = V

    def lifted(loops: list[np.ndarray], dzs: float) -> list[np.ndarray]:
        # copies of the loops' vertices shifted by dzs, and the walls up (or down) to them
        nonlocal n_v, Vx
        out = []
        for lp in loops:
            p = V[lp].copy()
            p[:, 2] += dzs
            extra.append(p)
            out.append(np.arange(n_v, n_v + len(lp)))
            n_v += len(lp)
        Vx = np.vstack([V, *extra])
        for lp, cp in zip(loops, out, strict=True):
            faces.append(
                _tile(lp, cp, Vx, check=False) if dzs > 0 else _tile(cp, lp, Vx, check=False)
            )
        return out

    step = prm.branch_offset * dz
    bands: list[np.ndarray] = []
    for ga, gb in _components(len(lo), len(hi), pairs):
        if not ga or not gb:
            continue
        # a composite joins rings of one face of the slice's nesting (siblings): rings
        # with different parents (an island in a hole beside an outer ring) cannot be
        # bridged without crossing the rings between them. Keep the siblings of the
        # largest ring on each side; the rest stay unmatched and are capped.
        ga, gb = _siblings(ga, lo), _siblings(gb, hi)
        branching = len(ga) > 1 or len(gb) > 1
        if branching:
            info["branchings"] += 1
        lo_copies = lifted([lo_loops[i] for i in ga], step) if len(ga) > 1 else None
        hi_copies = lifted([hi_loops[j] for j in gb], -step) if len(gb) > 1 else None
        sides = (lo, hi, ga, gb, lo_loops, hi_loops, lo_copies, hi_copies)
        tri, corr, f = _merged_band(sides, Vx, branching=branching, guided=False)
        if branching and f:
            # a band that folds whatever its tiling, against a contour whose lobes are
            # joined by a thin neck where the composite has none: the neck's side of the
            # slab says where the bridge goes (blobs seed 69: 14 faces; seed 28: 26 -> 5)
            alt = _merged_band(sides, Vx, branching=True, guided=True)
            if alt[2] < f:
                tri, corr, f = alt
        faces += corr
        faces.append(tri)
        bands.append(tri)
        ma.update(ga)
        mb.update(gb)
        info.setdefault("tiled", []).append((ga, gb))
    # the bands' sections bound the domes (and the flat caps' slabs) that rise into this
    # slab: only kept when some contour of the slab has no partner across it
    if bands and (len(ma) < len(lo) or len(mb) < len(hi)):
        info["swept"] = [p for tri in bands for p in _swept(tri, Vx)]
    new_v = np.vstack(extra) if extra else np.zeros((0, 3))
    return faces, ma, mb, info, new_v


def _merged_band(
    sides: tuple, V: np.ndarray, *, branching: bool, guided: bool
) -> tuple[np.ndarray, list[np.ndarray], int]:
    """Tile one component of a slab: its composites (if any), then the band between.

    ``sides`` holds the slab's contours and loops below and above, the component's
    members on each side and, for a side with several, the loops carried into the slab
    (else None). The composites are bridged at their closest vertices, or (``guided``)
    inside the other side's region. Returns the band, the composites' corridors and at
    how many heights the band still folds.
    """
    lo, hi, ga, gb, lo_loops, hi_loops, lo_copies, hi_copies = sides
    corr = []
    if lo_copies is None:
        la = lo_loops[ga[0]]
    else:
        g = _region([hi[j] for j in gb]) if guided else None
        la, c = _composite(lo_copies, V, top=False, guide=g)
        corr.append(c)
    if hi_copies is None:
        lb = hi_loops[gb[0]]
    else:
        g = _region([lo[i] for i in ga]) if guided else None
        lb, c = _composite(hi_copies, V, top=True, guide=g)
        corr.append(c)
    # a plain 1:1 band between two sections of one tube is checked at a few heights; a
    # band with a branching's composite, where every fold seen so far was, at all
    h = _CHECK_HEIGHTS if branching else _QUICK_HEIGHTS
    tri, f = _tile_folds(la, lb, V, heights=h)
    return tri, corr, f


def _region(cs: list[Contour]) -> object:
    """Return the union of the contours' filled regions (shapely): a composite's guide."""
    import shapely

    polys = [shapely.Polygon(c.points) for c in cs]
    return shapely.union_all([p if p.is_valid else shapely.make_valid(p) for p in polys])


#: heights (fractions of a band) at which its section is kept for the domes beside it,
#: and at most how many of its spans make that section (every k-th)
_SWEPT_HEIGHTS = (0.05, 0.15, 0.3, 0.5, 0.75)
_SWEPT_SPANS = 2000


def _swept(tri: np.ndarray, V: np.ndarray) -> list[tuple[float, np.ndarray]]:
    """Sample a band's sections at a few heights: (z, ring points), for the domes beside it.

    A dome over a region without a partner rises into the slab; a neighbouring tube that
    leans over the region there must bound it (see the loft's dome ceiling). The spans
    are read off the triangles: each triangle (a, ·, b) starts at span (a, b).
    """
    S = tri[:: max(len(tri) // _SWEPT_SPANS, 1), [0, 2]]
    A, B = V[S[:, 0]], V[S[:, 1]]
    return [
        (float((1 - t) * A[0, 2] + t * B[0, 2]), (1 - t) * A[:, :2] + t * B[:, :2])
        for t in _SWEPT_HEIGHTS
    ]


def _band_job(args: tuple) -> tuple[list[np.ndarray], set[int], set[int], dict, np.ndarray]:
    """One slab's :func:`_band` on its own vertices (offset ``s0`` in the global array).

    Faces index the slab's vertices below ``len(V)`` and its new vertices from
    ``len(V)`` on; the caller maps both once it knows where the new vertices go (see
    :func:`_to_global`).
    """
    lo, lo_loops, hi, hi_loops, V, prm, dz, _s0 = args
    return _band(lo, lo_loops, hi, hi_loops, V, prm, dz)


def _to_global(f: np.ndarray, n_local: int, s0: int, base: int) -> np.ndarray:
    """Slab-local vertex indices to global: old vertices shift by s0, new ones to base."""
    return np.where(f < n_local, f + s0, f - n_local + base)


def _drop_cancelling(F: np.ndarray) -> np.ndarray:
    """Remove pairs of identical faces of opposite winding.

    Applied to the flat caps: a ring without a partner on either side gets the same cap
    facing up and facing down, a sheet of zero thickness that belongs to no surface.
    """
    key = np.sort(F, axis=1)
    if len(F) and int(key.max()) < (1 << 21):
        # one int64 per face: a 1-D unique is several times faster than a row unique
        key = (key[:, 0] << 42) | (key[:, 1] << 21) | key[:, 2]
        _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    else:
        _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    dup = cnt[inv.reshape(-1)] == 2
    return F[~dup]

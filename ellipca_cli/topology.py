"""Integration of traced fragments into a 1-manifold (paper, "Integration of PL fragments").

Stages, each O(M log M) in the number M of fragment vertices:

1. **Join** (Fig. 4(c)): fragment ends closer than δ_s whose outward tangents point at
   each other are joined, greedily by distance; a fragment whose two ends meet is closed.
   Vertices of the joined end that double back over the other fragment are trimmed, so a
   stretch traced twice is kept once.
2. **Stretches traced twice**: a curve lying (80 %) within half the noise band of a
   longer curve is dropped; shorter doubled runs (over 3 R) are cut out, and the pieces
   are joined again.
3. **Crossings** (Fig. 4(d)): every proper intersection of the polylines, within one curve
   and between curves, is found from candidate segment pairs of a cKDTree over segment
   midpoints. At each crossing the four half-branches are reconnected pairwise into two
   non-crossing passes (``left``: keep the branches' directions, ``right``: reverse one;
   ``auto``: agree with a reference region from the neighbouring slices, else the smaller
   turn). Each pass's copy of the crossing point moves a hair (10⁻³ R) into its own
   sector, so the resulting curves are simple and disjoint.
4. **Clean-up**: open curves shorter than ``min_open_length`` R and closed curves with a
   perimeter under ``min_closed_length`` R are dropped (counted in the stats with the
   points they covered).
5. **Orientation and nesting** by even-odd depth (:func:`ellipca_cli.contour.nest`).

A final guard checks simplicity and disjointness with shapely; anything that still
violates them (only ever seen on adversarial input) is dropped and counted.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .contour import Contour, nest, polyline_length, signed_area
from .errors import InvariantError
from .metrics import densify, near_curves
from .params import SplitMode, TopologyParams, TraceParams, is_strict, split_kwargs
from .pca import Scale
from .trace import TraceResult, trace, validate_points

__all__ = [
    "Crossing",
    "IntegrationResult",
    "SliceResult",
    "check_manifold",
    "find_crossings",
    "integrate",
    "reconstruct",
    "reconstruct_slice",
    "reconstruct_with_prior",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Crossing:
    """A crossing that was split: where, which rule, and why."""

    point: tuple[float, float]
    rule: str
    reason: str


@dataclass(frozen=True, eq=False)
class IntegrationResult:
    """Contours of one slice and the integration statistics."""

    contours: list[Contour]
    crossings: list[Crossing]
    stats: dict = field(default_factory=dict)


Curve = tuple[np.ndarray, bool]  # (vertices (M, 2), closed)


# ---------------------------------------------------------------- 1. joining


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.hypot(v[0], v[1]))
    return v / n if n > 0 else np.array([1.0, 0.0])


def _end_tangent(p: np.ndarray, at_start: bool, R: float) -> np.ndarray:
    """Outward unit tangent at an end, from the vertex about R/2 inside."""
    if at_start:
        q = p[: max(2, min(len(p), 3))]
        return _unit(q[0] - q[-1])
    q = p[-max(2, min(len(p), 3)) :]
    return _unit(q[-1] - q[0])


def _trim_overlap(p: np.ndarray, anchor: np.ndarray, t: np.ndarray, R: float) -> np.ndarray:
    """Drop the head of ``p`` that lies behind ``anchor`` along ``t`` (a doubled stretch).

    Only the first 3R of arc length of ``p`` is examined; the last vertex behind the
    anchor in that window and everything before it go.
    """
    if len(p) < 3:
        return p
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    win = np.flatnonzero(arc <= 3.0 * R)
    behind = win[(p[win] - anchor) @ t <= 0.0]
    if len(behind) == 0:
        return p
    k = min(int(behind.max()) + 1, len(p) - 2)
    return p[k:]


def _point_polyline_distance(x: np.ndarray, p: np.ndarray) -> tuple[float, int]:
    """Distance from point x to polyline p and the index of the nearest segment."""
    a, b = p[:-1], p[1:]
    ab = b - a
    L2 = np.einsum("ij,ij->i", ab, ab)
    t = np.clip(np.einsum("ij,ij->i", x - a, ab) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    d = np.hypot(*(a + t[:, None] * ab - x).T)
    k = int(np.argmin(d))
    return float(d[k]), k


def _runs_onto_itself(p: np.ndarray, R: float) -> bool:
    """Whether one end of an open fragment runs along its other end (a closed loop).

    The tracer stops a loop two steps after it runs onto its own start, and the two
    directions from a seed may both overshoot, so the ends of a traced loop lie up to a
    few R along each other rather than end to end. True when the long fragment's end
    lies within R/2 of its first 4 R (or its start within R/2 of its last 4 R), heading
    the same way: the ends then overlap, and the join trims the doubled stretch.
    """
    if len(p) < 6:
        return False
    seg = np.hypot(*np.diff(p, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    if arc[-1] < 6.0 * R:
        return False
    for q, x, dx in ((p, p[-1], p[-1] - p[-2]), (p[::-1], p[0], p[0] - p[1])):
        a = arc if q is p else arc[-1] - arc[::-1]
        n = max(2, int(np.searchsorted(a, 4.0 * R)) + 1)
        head = q[:n]
        d, k = _point_polyline_distance(x, head)
        if d <= 0.5 * R and float(_unit(dx) @ _unit(head[k + 1] - head[k])) > 0.7:
            return True
    return False


def join_fragments(frags: list[np.ndarray], R: float, prm: TopologyParams) -> list[Curve]:
    """Join fragment ends that meet (paper Fig. 4(c)); close fragments whose ends meet.

    Parameters
    ----------
    frags : list of ndarray of shape (M, 2)
    R : float
        Support radius (the unit of the thresholds).
    prm : TopologyParams

    Returns
    -------
    list of (ndarray, bool)
        Joined curves and their closed flags.

    Examples
    --------
    >>> a = np.array([[0.0, 0], [1, 0], [2, 0]])
    >>> b = np.array([[2.5, 0.0], [3.5, 0], [4.5, 0]])
    >>> [(len(p), c) for p, c in join_fragments([a, b], 1.0, TopologyParams())]
    [(6, False)]
    """
    frags = [np.asarray(f, dtype=np.float64) for f in frags if len(f) >= 2]
    F = len(frags)
    if F == 0:
        return []
    ends = np.array([f[0] for f in frags] + [f[-1] for f in frags]).reshape(2, F, 2)
    ends = np.concatenate([ends[0], ends[1]])  # end e: fragment e % F, at start if e < F
    tang = np.array([_end_tangent(frags[e % F], e < F, R) for e in range(2 * F)])
    cos_ok = math.cos(math.radians(prm.join_angle_deg))
    dmax = prm.join_distance * R
    pairs = cKDTree(ends).query_pairs(dmax, output_type="ndarray")
    cand = []
    for e, f in pairs.tolist():
        i, j = e % F, f % F
        if i == j:
            if len(frags[i]) < 4 or polyline_length(frags[i], closed=False) < 3 * R:
                continue
        g = ends[f] - ends[e]
        dist = float(np.hypot(*g))
        if tang[e] @ tang[f] > -cos_ok:
            continue
        # the ends may leave a gap or overlap (the same stretch traced by both); either
        # way the other end must lie near the line of this end's tangent
        lateral = abs(g[0] * tang[e][1] - g[1] * tang[e][0])
        if dist > 0.25 * R and lateral > max(0.75 * R, dist * math.sin(math.acos(cos_ok))):
            continue
        cand.append((dist, e, f))
    # a loop whose two ends run along each other closes on itself first
    cand += [(0.0, i, i + F) for i in range(F) if _runs_onto_itself(frags[i], R)]
    cand.sort()
    partner = np.full(2 * F, -1, dtype=np.int64)
    for _, e, f in cand:
        if partner[e] < 0 and partner[f] < 0:
            partner[e], partner[f] = f, e
    # walk chains: fragment i is entered at one end and left at the other
    seen = np.zeros(F, dtype=bool)
    out: list[Curve] = []

    def walk(start_end: int) -> tuple[np.ndarray, bool]:
        pieces = []
        e = start_end
        closed = False
        while True:
            i = e % F
            seen[i] = True
            p = frags[i] if e < F else frags[i][::-1]
            if pieces:
                prev = pieces[-1]
                p = _trim_overlap(p, prev[-1], _unit(prev[-1] - prev[-2]), R)
            pieces.append(p)
            other = (e + F) % (2 * F)  # the far end of fragment i
            nxt = partner[other]
            if nxt < 0:
                break
            if nxt % F == start_end % F and nxt == start_end:
                closed = True
                break
            if seen[nxt % F]:
                break
            e = nxt
        pts = np.vstack(pieces)
        if closed:
            pts = _trim_overlap(pts, pts[-1], _unit(pts[-1] - pts[-3 if len(pts) > 2 else -2]), R)
            pts = _drop_close_duplicates(pts, closed=True)
        return pts, closed

    for i in range(F):  # open chains first: start at an end without a partner
        for e in (i, i + F):
            if not seen[i] and partner[e] < 0:
                out.append(walk(e))
    for i in range(F):  # what is left are cycles
        if not seen[i]:
            out.append(walk(i))
    return [(_drop_close_duplicates(p, closed=c), c) for p, c in out]


def _drop_close_duplicates(p: np.ndarray, *, closed: bool) -> np.ndarray:
    if len(p) < 2:
        return p
    q = np.vstack([p, p[:1]]) if closed else p
    seg = np.hypot(*np.diff(q, axis=0).T)
    scale = max(float(np.median(seg)), 1e-300)
    keep = np.ones(len(p), dtype=bool)
    keep[1:] = seg[: len(p) - 1] > 1e-6 * scale
    if closed and len(p) > 1 and seg[-1] <= 1e-6 * scale:
        keep[-1] = False
    return p[keep]


# ---------------------------------------------------------------- 2. redundant pieces


def drop_redundant(curves: list[Curve], band: float, R: float) -> tuple[list[Curve], int]:
    """Remove stretches traced twice: parts of a curve lying along a longer curve.

    Curves are visited from the shortest. A vertex is redundant when a longer curve that
    is kept passes within ``band``; a curve that is redundant for 80 % of its vertices is
    dropped, and runs of redundant vertices longer than 3 R are cut out of the others
    (a closed curve cut open becomes open pieces). Without this, two noisy traces of one
    stretch would cross each other again and again.

    Returns the curves and the number of curves dropped or cut.
    """
    if len(curves) < 2:
        return curves, 0
    lens = np.array([polyline_length(p, closed=c) for p, c in curves])
    order = np.argsort(lens, kind="stable")
    rank = np.empty(len(curves), dtype=np.int64)
    rank[order] = np.arange(len(curves))
    dense = [densify(p, closed=c, step=band * 0.5) for p, c in curves]
    owner = np.concatenate([np.full(len(d), k) for k, d in enumerate(dense)])
    tree = cKDTree(np.vstack(dense))
    alive = np.ones(len(curves), dtype=bool)
    out: list[Curve] = []
    changed = 0
    for k in order:
        p, closed = curves[k]
        near = tree.query_ball_point(p, band)
        red = np.array(
            [bool(np.any(alive[owner[lst]] & (rank[owner[lst]] > rank[k]))) for lst in near]
        )
        if not red.any():
            out.append((p, closed))
            continue
        if red.mean() >= 0.8:
            alive[k] = False
            changed += 1
            continue
        pieces = _split_runs(p, closed, red, 3.0 * R)
        if pieces is None:
            out.append((p, closed))
            continue
        changed += 1
        out.extend((q, False) for q in pieces if len(q) >= 2)
    return out, changed


def _split_runs(
    p: np.ndarray, closed: bool, red: np.ndarray, min_run: float
) -> list[np.ndarray] | None:
    """Pieces of p outside the redundant runs longer than min_run (None: nothing cut)."""
    if closed:
        # rotate so that the curve starts at a non-redundant vertex
        start = int(np.flatnonzero(~red)[0])
        p, red = np.roll(p, -start, axis=0), np.roll(red, -start)
        p, red = np.vstack([p, p[:1]]), np.append(red, red[0])
    seg = np.r_[0.0, np.cumsum(np.hypot(*np.diff(p, axis=0).T))]
    cut = np.zeros(len(p), dtype=bool)
    i = 0
    while i < len(p):
        if red[i]:
            j = i
            while j + 1 < len(p) and red[j + 1]:
                j += 1
            if seg[j] - seg[i] >= min_run:
                cut[i : j + 1] = True
            i = j + 1
        else:
            i += 1
    if not cut.any():
        return None
    pieces, cur = [], []
    for v, c in zip(p, cut, strict=True):
        if c:
            if len(cur) >= 2:
                pieces.append(np.asarray(cur))
            cur = []
        else:
            cur.append(v)
    if len(cur) >= 2:
        pieces.append(np.asarray(cur))
    return pieces


# ---------------------------------------------------------------- 3. crossings


def find_crossings(curves: list[Curve]) -> np.ndarray:
    """All proper crossings between segments of the curves (indexed, not all-pairs).

    Parameters
    ----------
    curves : list of (ndarray of shape (M, 2), bool)

    Returns
    -------
    ndarray of shape (K, 6)
        Rows ``(curve_a, seg_a, t_a, curve_b, seg_b, t_b)``: the crossing is at parameter
        ``t_a`` of segment ``seg_a`` of ``curve_a``, and likewise for b.

    Examples
    --------
    >>> a = (np.array([[-1.0, 0], [1, 0]]), False)
    >>> b = (np.array([[0.0, -1], [0, 1]]), False)
    >>> find_crossings([a, b]).round(2).tolist()
    [[0.0, 0.0, 0.5, 1.0, 0.0, 0.5]]
    """
    starts, ends, cid, sid, nseg = [], [], [], [], []
    for k, (p, c) in enumerate(curves):
        q = np.vstack([p, p[:1]]) if c else p
        m = len(q) - 1
        if m < 1:
            nseg.append(0)
            continue
        starts.append(q[:-1])
        ends.append(q[1:])
        cid.append(np.full(m, k))
        sid.append(np.arange(m))
        nseg.append(m)
    if not starts:
        return np.zeros((0, 6))
    A, B = np.vstack(starts), np.vstack(ends)
    C, S = np.concatenate(cid), np.concatenate(sid)
    # candidate pairs: segments whose bounding boxes meet (GEOS STRtree; robust to a
    # mix of short and long segments, unlike a fixed-radius query)
    import shapely

    segs = shapely.linestrings(np.stack([A, B], axis=1))
    tree = shapely.STRtree(segs)
    i, j = tree.query(segs)
    keep = i < j
    i, j = i[keep], j[keep]
    if len(i) == 0:
        return np.zeros((0, 6))
    # adjacent segments of one curve share a vertex: not a crossing
    same = C[i] == C[j]
    n_of = np.asarray(nseg)[C[i]]
    closed_of = np.array([c for _, c in curves])[C[i]]
    adj = same & ((np.abs(S[i] - S[j]) == 1) | (closed_of & (np.abs(S[i] - S[j]) == n_of - 1)))
    i, j = i[~adj], j[~adj]
    p, rr = A[i], B[i] - A[i]
    q, ss = A[j], B[j] - A[j]
    den = rr[:, 0] * ss[:, 1] - rr[:, 1] * ss[:, 0]
    qp = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[:, 0] * ss[:, 1] - qp[:, 1] * ss[:, 0]) / den
        u = (qp[:, 0] * rr[:, 1] - qp[:, 1] * rr[:, 0]) / den
    # half-open parameter ranges [0, 1), with parameters within 1e-9 of an end snapped to
    # it, so a crossing through a shared vertex is counted once
    eps = 1e-9
    t = np.where(np.abs(t) < eps, 0.0, np.where(np.abs(t - 1) < eps, 1.0, t))
    u = np.where(np.abs(u) < eps, 0.0, np.where(np.abs(u - 1) < eps, 1.0, u))
    ok = (den != 0) & (t >= 0) & (t < 1) & (u >= 0) & (u < 1)
    out = np.column_stack([C[i], S[i], t, C[j], S[j], u])[ok]
    return out[np.lexsort((out[:, 2], out[:, 1], out[:, 0]))] if len(out) else out


def _orient_positive(curves: list[Curve]) -> list[Curve]:
    out = []
    for p, c in curves:
        if c and signed_area(p) < 0:
            p = p[::-1].copy()
        out.append((p, c))
    return out


def _ang(v: np.ndarray) -> float:
    return math.atan2(v[1], v[0])


def resolve_crossings(
    curves: list[Curve],
    *,
    split: SplitMode,
    R: float,
    reference: object | None = None,
) -> tuple[list[Curve], list[Crossing]]:
    """Reconnect the half-branches at every crossing so that no two curves cross.

    Parameters
    ----------
    curves : list of (ndarray, bool)
    split : SplitMode
    R : float
        Support radius: the pull-apart distance is 10⁻³ R, probes for ``reference`` lie
        at 0.75 R.
    reference : shapely geometry, optional
        Material region of the neighbouring slices, consulted by ``auto``.

    Returns
    -------
    curves : list of (ndarray, bool)
    crossings : list of Crossing
    """
    curves = _orient_positive(curves)
    X = find_crossings(curves)
    if len(X) == 0:
        return curves, []
    # events per curve: (segment, t, crossing id, which branch)
    events: dict[int, list[tuple[int, float, int, int]]] = {}
    pts = []
    for k, (ca, sa, ta, cb, sb, tb) in enumerate(X.tolist()):
        ca, sa, cb, sb = int(ca), int(sa), int(cb), int(sb)
        pa, _ = curves[ca]
        qa = np.vstack([pa, pa[:1]]) if curves[ca][1] else pa
        pts.append(qa[sa] + ta * (qa[sa + 1] - qa[sa]))
        events.setdefault(ca, []).append((sa, ta, k, 0))
        events.setdefault(cb, []).append((sb, tb, k, 1))
    P = np.asarray(pts)
    # arcs: pieces of curves between events; arc = (vertices, start node, end node)
    # node: (k, branch) for a crossing, or None for an open end
    arcs: list[tuple[np.ndarray, tuple | None, tuple | None]] = []
    untouched: list[Curve] = []
    for c_id, (p, closed) in enumerate(curves):
        ev = sorted(events.get(c_id, []))
        if not ev:
            untouched.append((p, closed))
            continue
        q = np.vstack([p, p[:1]]) if closed else p
        cuts = [(s, t, k, b) for s, t, k, b in ev]

        def piece(a, b_, q=q):
            (s0, t0, k0, b0), (s1, t1, k1, b1) = a, b_
            if s1 > s0 or (s1 == s0 and t1 > t0):
                inner = q[s0 + 1 : s1 + 1]
            else:  # wraps around a closed curve
                inner = np.vstack([q[s0 + 1 : -1], q[: s1 + 1]])
            return np.vstack([P[k0], inner, P[k1]]), (k0, b0), (k1, b1)

        if closed:
            for m in range(len(cuts)):
                arcs.append(piece(cuts[m], cuts[(m + 1) % len(cuts)]))
        else:
            s0, _t0, k0, b0 = cuts[0]
            arcs.append((np.vstack([q[: s0 + 1], P[k0]]), None, (k0, b0)))
            for m in range(len(cuts) - 1):
                arcs.append(piece(cuts[m], cuts[m + 1]))
            s1, _t1, k1, b1 = cuts[-1]
            arcs.append((np.vstack([P[k1], q[s1 + 1 :]]), (k1, b1), None))
    # half-edges at a node: for crossing k, branch b: 'in' = arc ending there, 'out' = starting
    inc: dict[tuple, int] = {}
    out_: dict[tuple, int] = {}
    for a_id, (_, s, e) in enumerate(arcs):
        if e is not None:
            inc[e] = a_id
        if s is not None:
            out_[s] = a_id

    def direction(a_id: int, at_end: bool) -> np.ndarray:
        v = arcs[a_id][0]
        if at_end:
            w = v[-2] - v[-1]
        else:
            w = v[1] - v[0]
        if np.hypot(*w) == 0 and len(v) > 2:
            w = (v[-3] - v[-1]) if at_end else (v[2] - v[0])
        return _unit(w)

    # pairing: nxt[(arc, end)] = (arc', end', pulled point) meaning: arriving at the
    # 'end' side of arc, continue into arc' entering from its end' side
    link: dict[tuple[int, int], tuple[int, int, np.ndarray]] = {}
    crossings: list[Crossing] = []
    eps = 1e-3 * R
    for k in range(len(X)):
        ai, ao = inc[(k, 0)], out_[(k, 0)]
        bi, bo = inc[(k, 1)], out_[(k, 1)]
        # outgoing directions of the four half-edges
        d = {
            ("ai"): direction(ai, True),
            "ao": direction(ao, False),
            "bi": direction(bi, True),
            "bo": direction(bo, False),
        }
        ta, tb = -d["ai"], -d["bi"]  # travel directions of branches a and b at the node
        rule, reason = _choose(split, ta, tb, d, P[k], R, reference)
        if rule == "left":
            pairs = (("ai", "bo"), ("bi", "ao"))
        else:
            pairs = (("ai", "bi"), ("ao", "bo"))
        ids = {"ai": (ai, 1), "ao": (ao, 0), "bi": (bi, 1), "bo": (bo, 0)}
        for h1, h2 in pairs:
            others = [d[h] for h in d if h not in (h1, h2)]
            pulled = P[k] + eps * _sector_bisector(d[h1], d[h2], others)
            (a1, e1), (a2, e2) = ids[h1], ids[h2]
            link[(a1, e1)] = (a2, e2, pulled)
            link[(a2, e2)] = (a1, e1, pulled)
        crossings.append(Crossing((float(P[k][0]), float(P[k][1])), rule, reason))
    # walk the passes
    used = np.zeros(len(arcs), dtype=bool)
    result: list[Curve] = list(untouched)

    def walk(a0: int, from_end: int) -> tuple[np.ndarray, bool]:
        """Traverse arcs starting with arc a0 entered at side from_end (0=start)."""
        seq = []
        a, enter = a0, from_end
        closed = False
        while True:
            used[a] = True
            v = arcs[a][0]
            v = v if enter == 0 else v[::-1]
            seq.append(v[1:-1] if len(seq) else v[:-1])
            exit_side = 1 - enter
            node = arcs[a][2] if exit_side == 1 else arcs[a][1]
            if node is None:
                seq.append(v[-1:])
                break
            a2, e2, pulled = link[(a, exit_side)]
            seq.append(pulled[None, :])
            if a2 == a0 and e2 == from_end:
                closed = True
                break
            if used[a2]:
                break
            a, enter = a2, e2
        pts = np.vstack(seq)
        start_node = arcs[a0][1] if from_end == 0 else arcs[a0][2]
        if closed and start_node is not None:
            pts = pts[1:]  # the raw crossing point; its pulled copy closes the loop
        return pts, closed

    for a_id, (_, s, e) in enumerate(arcs):  # open passes start at an open end
        if used[a_id]:
            continue
        if s is None:
            result.append(walk(a_id, 0))
        elif e is None:
            result.append(walk(a_id, 1))
    for a_id in range(len(arcs)):
        if not used[a_id]:
            result.append(walk(a_id, 0))
    return result, crossings


def _sector_bisector(d1: np.ndarray, d2: np.ndarray, others: list[np.ndarray]) -> np.ndarray:
    """Return the bisector of the sector between d1 and d2 that holds no other edge."""
    a1, a2 = _ang(d1), _ang(d2)
    span = (a2 - a1) % (2 * math.pi)  # CCW from d1 to d2
    inside = any(((_ang(o) - a1) % (2 * math.pi)) < span for o in others)
    if inside:  # use the sector CCW from d2 to d1
        mid = a2 + 0.5 * ((a1 - a2) % (2 * math.pi))
    else:
        mid = a1 + 0.5 * span
    return np.array([math.cos(mid), math.sin(mid)])


def _choose(
    split: SplitMode,
    ta: np.ndarray,
    tb: np.ndarray,
    d: dict,
    x: np.ndarray,
    R: float,
    reference: object | None,
) -> tuple[str, str]:
    if split is SplitMode.LEFT:
        return "left", "requested"
    if split is SplitMode.RIGHT:
        return "right", "requested"
    # a shallow crossing (branches within 30° of parallel) is two curves nearly touching,
    # which the tracer's noise made cross: they bounce, whatever the neighbours say
    shallow = abs(float(ta @ tb)) >= math.cos(math.radians(30.0))
    if reference is not None and not shallow:
        import shapely

        # sector probes around the node, in angular order
        hs = sorted(["ao", "bo", "ai", "bi"], key=lambda h: _ang(d[h]))
        probes, secs = [], []
        for m in range(4):
            h1, h2 = hs[m], hs[(m + 1) % 4]
            b = _sector_bisector(d[h1], d[h2], [d[h] for h in hs if h not in (h1, h2)])
            probes.append(shapely.Point(x + 0.75 * R * b))
            secs.append({h1, h2})
        disk = shapely.Point(x).buffer(1.5 * R, 16)
        refs = reference if isinstance(reference, list | tuple) else [reference]

        def same_part(g, p, q) -> bool:
            parts = list(getattr(g, "geoms", [g]))
            return any(pt.covers(p) and pt.covers(q) for pt in parts if not pt.is_empty)

        def connects(ref, i: int, j: int) -> bool:
            """Sectors i and j lie in one piece of ref's material (or of its empty space)."""
            inner = shapely.intersection(ref, disk)
            pi, pj = probes[i], probes[j]
            ii, ij = inner.covers(pi), inner.covers(pj)
            if ii != ij:
                return False
            return same_part(inner if ii else shapely.difference(disk, ref), pi, pj)

        # a pairing's passes each bound one sector; the two other (opposite) sectors
        # become connected through the node. It is chosen when every neighbouring slice
        # connects those sectors, and none connects the other pair.
        def free(pairs):
            return [i for i, sc in enumerate(secs) if sc not in pairs]

        fl = free([{"ai", "bo"}, {"bi", "ao"}])
        fr = free([{"ai", "bi"}, {"ao", "bo"}])
        ok_l = len(fl) == 2 and all(connects(r, *fl) for r in refs)
        ok_r = len(fr) == 2 and all(connects(r, *fr) for r in refs)
        if ok_l != ok_r:
            return ("left" if ok_l else "right"), "neighbours"
    if shallow:
        return ("left" if float(ta @ tb) >= 0.0 else "right"), "bounce"
    return ("left" if float(ta @ tb) >= 0.0 else "right"), "smaller_turn"


# ---------------------------------------------------------------- 5. checks


def check_manifold(contours: list[Contour]) -> list[str]:
    """Problems that keep a contour set from being a 1-manifold (empty when fine).

    Parameters
    ----------
    contours : list of Contour

    Returns
    -------
    list of str

    Examples
    --------
    >>> sq = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    >>> check_manifold([Contour(sq, closed=True)])
    []
    >>> bow = np.array([[0.0, 0], [1, 1], [1, 0], [0, 1]])
    >>> check_manifold([Contour(bow, closed=True)])
    ['contour 0 is not simple']
    """
    import shapely

    geoms = []
    bad = []
    for k, c in enumerate(contours):
        if c.closed and len(c.points) < 3:
            bad.append(f"contour {k} is closed with {len(c.points)} vertices")
            geoms.append(None)
            continue
        g = shapely.LinearRing(c.points) if c.closed else shapely.LineString(c.points)
        if not g.is_simple:
            bad.append(f"contour {k} is not simple")
        geoms.append(g)
    valid = [g for g in geoms if g is not None]
    idx = [k for k, g in enumerate(geoms) if g is not None]
    if len(valid) > 1:
        tree = shapely.STRtree(valid)
        a, b = tree.query(valid, predicate="intersects")
        for i, j in zip(a.tolist(), b.tolist(), strict=True):
            if i < j:
                bad.append(f"contours {idx[i]} and {idx[j]} intersect")
    return bad


def close_gaps(curves: list[Curve], R: float) -> tuple[list[Curve], int]:
    """Bridge the short gaps left between free ends of open curves.

    The join of :func:`join_fragments` needs the end tangents to agree; at a sharp notch
    (a saddle of the sectioned surface, where the curve turns by more than the join angle
    within one support) the tracer stops on both sides with tangents far apart, and the
    curve is left open with a gap shorter than one support radius. Here free ends within
    R of each other are bridged, the closest pair first, when the bridge crosses no curve;
    a curve's own two ends (within 1.5 R: a tight loop's last steps may be cut) only when
    it is at least 4 R long and the gap at most 15 % of its length (a short or widely open
    arc is not bent into a loop), and the loop is simple.

    Returns the curves and the number of bridges.
    """
    import shapely

    closed = [cv for cv in curves if cv[1]]
    opened = [p for p, c in curves if not c and len(p) >= 2]
    n = 0
    while opened:
        # end e is the start (e < m) or the end of curve e % m; pairs from a KD-tree
        m_ = len(opened)
        ends = np.array([p[0] for p in opened] + [p[-1] for p in opened])
        cand = []
        for e, f in cKDTree(ends).query_pairs(1.5 * R, output_type="ndarray").tolist():
            i, j = sorted((e % m_, f % m_))
            ei, ej = (0 if e < m_ else -1), (0 if f < m_ else -1)
            if (e % m_) != i:
                ei, ej = ej, ei
            if i == j and len(opened[i]) < 4:
                continue
            d = float(np.hypot(*(ends[e] - ends[f])))
            # a curve's own ends: up to 1.5 R (a tight loop whose last doubled steps
            # were cut off ends about one step short); two curves' ends: up to R
            if i == j or d <= R:
                cand.append((d, i, ei, j, ej))
        if not cand:
            break
        others = [
            shapely.LinearRing(p) if len(p) >= 3 else shapely.LineString(p) for p, _ in closed
        ] + [shapely.LineString(p) for p in opened]
        done = False
        for gap, i, ei, j, ej in sorted(cand):
            p, q = opened[i], opened[j]
            if i == j:
                length = polyline_length(p, closed=False)
                if length < 4.0 * R or gap > 0.15 * length:
                    continue
            seg = shapely.LineString([p[ei], q[ej]])
            # the bridge may touch only the two curves it joins, at its ends
            hit = False
            for k, g in enumerate(others):
                if not seg.intersects(g):
                    continue
                m = k - len(closed)
                if m in (i, j):
                    inner = p[1:-1] if m == i else q[1:-1]
                    if len(inner) >= 2 and seg.intersects(shapely.LineString(inner)):
                        hit = True
                        break
                    continue
                hit = True
                break
            if hit:
                continue
            if i == j:
                if not shapely.LinearRing(p).is_simple:
                    continue
                closed.append((_drop_close_duplicates(p, closed=True), True))
                del opened[i]
            else:
                a_ = p if ei == -1 else p[::-1]
                b_ = q if ej == 0 else q[::-1]
                merged = np.vstack([a_, b_])
                opened = [o for k, o in enumerate(opened) if k not in (i, j)] + [merged]
            n += 1
            done = True
            break
        if not done:
            break
    return closed + [(p, False) for p in opened], n


def _drop_spurs(
    curves: list[Curve], points: np.ndarray, band: float, R: float
) -> tuple[list[Curve], int]:
    """Drop open pieces that explain no point the other curves do not explain.

    Where two branches cross at a shallow angle their noise bands overlap over several
    radii, and a trace may run down the middle of the overlap: after the crossing is
    split it is left as a short open piece beside the two true branches. A piece is
    dropped, the shortest first, when at least 90 % of the points within ``band`` of it
    are also within ``band`` of another curve that stays. Only open pieces shorter than
    6 R are considered; closed contours are never dropped here.
    """
    if len(curves) < 2:
        return curves, 0
    tree = cKDTree(points)
    covers = []
    for p, c in curves:
        d = densify(p, closed=c, step=0.5 * band)
        idx = tree.query_ball_point(d, band)
        covers.append(np.unique(np.concatenate([np.asarray(i, dtype=np.int64) for i in idx])))
    count = np.zeros(len(points), dtype=np.int64)
    for cov in covers:
        count[cov] += 1
    lens = [polyline_length(p, closed=c) for p, c in curves]
    alive = [True] * len(curves)
    dropped = 0
    for k in sorted(range(len(curves)), key=lambda k: (lens[k], k)):
        p, c = curves[k]
        if c or lens[k] >= 6.0 * R or not len(covers[k]):
            continue
        if np.mean(count[covers[k]] >= 2) >= 0.9:
            alive[k] = False
            count[covers[k]] -= 1
            dropped += 1
    return [cv for cv, a in zip(curves, alive, strict=True) if a], dropped


def _guard(curves: list[Curve]) -> tuple[list[Curve], int]:
    """Drop curves until the set is simple and pairwise disjoint (last resort)."""
    import shapely

    def geom(p, c):
        if len(p) < (3 if c else 2):
            return None
        return shapely.LinearRing(p) if c else shapely.LineString(p)

    geoms = [geom(p, c) for p, c in curves]
    keep = [g is not None and g.is_valid and g.is_simple for g in geoms]
    dropped = keep.count(False)
    live = [k for k in range(len(curves)) if keep[k]]
    if len(live) > 1:
        tree = shapely.STRtree([geoms[k] for k in live])
        a, b = tree.query([geoms[k] for k in live], predicate="intersects")
        lens = [polyline_length(curves[k][0], closed=curves[k][1]) for k in live]
        for i, j in sorted(zip(a.tolist(), b.tolist(), strict=True)):
            if i >= j or not (keep[live[i]] and keep[live[j]]):
                continue
            drop = live[i] if lens[i] < lens[j] else live[j]
            keep[drop] = False
            dropped += 1
    return [cv for cv, k in zip(curves, keep, strict=True) if k], dropped


# ---------------------------------------------------------------- the whole integration


def integrate(
    fragments: list[np.ndarray],
    *,
    radius: float,
    band: float,
    params: TopologyParams | None = None,
    reference: object | None = None,
    points: np.ndarray | None = None,
) -> IntegrationResult:
    """Turn traced fragments into pairwise disjoint simple contours (a 1-manifold).

    Parameters
    ----------
    fragments : list of ndarray of shape (M, 2)
    radius : float
        Support radius R of the tracer (input units): the unit of every threshold.
    band : float
        Half-width of the noise band (input units): redundancy tolerance.
    params : TopologyParams, optional
    reference : shapely geometry, optional
        Material region of the neighbouring slices for ``split=auto``.
    points : ndarray of shape (N, 2), optional
        The slice's points, to count how many a dropped piece covered.

    Returns
    -------
    IntegrationResult

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    >>> ring = np.column_stack([np.cos(t), np.sin(t)]) * 10
    >>> res = integrate([ring[:25], ring[24:]], radius=1.0, band=0.5)
    >>> [(c.closed, c.depth) for c in res.contours]
    [(True, 0)]
    """
    prm = params or TopologyParams()
    R = float(radius)
    curves = join_fragments(fragments, R, prm)
    n_joined = len(curves)
    curves, n_redundant = drop_redundant(curves, max(0.5 * band, 0.25 * R), R)
    if n_redundant:
        # trimmed pieces may now meet end to end
        closed_first = [p for p, c in curves if c]
        rejoined = join_fragments([p for p, c in curves if not c], R, prm)
        curves = [(p, True) for p in closed_first] + rejoined
    curves, crossings = resolve_crossings(curves, split=prm.split, R=R, reference=reference)
    curves, n_gap = close_gaps(curves, R)
    n_spur = 0
    if points is not None and len(points):
        curves, n_spur = _drop_spurs(curves, np.asarray(points, dtype=np.float64), band, R)
    kept: list[Curve] = []
    dropped_len: list[np.ndarray] = []
    for p, c in curves:
        p = _drop_close_duplicates(p, closed=c)
        length = polyline_length(p, closed=c)
        if c and (len(p) < 3 or length < prm.min_closed_length * R or abs(signed_area(p)) == 0):
            dropped_len.append(p)
            continue
        if not c and (len(p) < 2 or length < prm.min_open_length * R):
            dropped_len.append(p)
            continue
        kept.append((p, c))
    kept, n_guard = _guard(kept)
    closed = [p for p, c in kept if c]
    opened = [p for p, c in kept if not c]
    contours = nest(closed, open_curves=opened)
    covered = 0
    if points is not None and dropped_len and len(points):
        covered = int(
            near_curves(
                points, [(p, False) for p in dropped_len], within=max(band, 0.25 * R), step=0.25 * R
            ).sum()
        )
    stats = {
        "fragments": len(fragments),
        "joined_curves": n_joined,
        "redundant_dropped": n_redundant,
        "crossings_split": len(crossings),
        "gaps_closed": n_gap,
        "spurs_dropped": n_spur,
        "short_dropped": len(dropped_len),
        "short_dropped_points": covered,
        "guard_dropped": n_guard,
        "contours_closed": len(closed),
        "contours_open": len(opened),
    }
    if is_strict():
        problems = check_manifold(contours)
        if problems:
            raise InvariantError("integration produced a non-manifold: " + "; ".join(problems))
    return IntegrationResult(contours, crossings, stats)


# ---------------------------------------------------------------- public entry point


@dataclass(frozen=True, eq=False)
class SliceResult:
    """Everything known about one reconstructed slice.

    Attributes
    ----------
    contours : list of Contour
    trace : TraceResult
        Fragments (with the support used at every vertex) and tracer statistics.
    integration : IntegrationResult
    """

    contours: list[Contour]
    trace: TraceResult
    integration: IntegrationResult

    @property
    def stats(self) -> dict:
        """Tracer and integration statistics merged, plus the scale estimate."""
        s = dict(self.trace.stats)
        s.update(self.integration.stats)
        sc = self.trace.scale
        s.update(
            delta=sc.delta, noise=sc.noise, radius=sc.radius, lower_bound=self.trace.lower_bound
        )
        return s


def reconstruct_slice(
    points: np.ndarray,
    *,
    reference: object | None = None,
    trace_params: TraceParams | None = None,
    topology_params: TopologyParams | None = None,
    trace_result: TraceResult | None = None,
) -> SliceResult:
    """Trace and integrate one slice, keeping every intermediate result.

    Parameters
    ----------
    points : ndarray of shape (N, 2)
    reference : shapely geometry, optional
        Material region of neighbouring slices, for ``split=auto``.
    trace_params, topology_params : optional
    trace_result : TraceResult, optional
        Reuse fragments already traced (the pipeline's second, neighbour-aware pass).

    Returns
    -------
    SliceResult
    """
    tr = trace_result if trace_result is not None else trace(points, params=trace_params)
    sc = tr.scale
    pts = validate_points(points)
    ig = integrate(
        [f.points for f in tr.fragments],
        radius=sc.radius,
        band=max(2.0 * sc.noise, sc.delta),
        params=topology_params,
        reference=reference,
        points=pts,
    )
    return SliceResult(ig.contours, tr, ig)


def reconstruct_with_prior(
    points: np.ndarray,
    prior: list[Contour],
    scale: Scale,
    *,
    trace_params: TraceParams | None = None,
    topology_params: TopologyParams | None = None,
) -> list[Contour] | None:
    """Reconstruct a slice one contour of a neighbouring slice at a time.

    Where two curves of a slice come closer than the support can resolve (fingers a few
    noise widths apart), the tracer may cross from one to the other; the neighbouring
    slice, where the same curves were resolved, says which points belong together. Each
    point goes to its nearest prior contour, each group is traced and integrated on its
    own with the slice's scale; points are then reassigned to the nearest of the groups'
    traces and the groups traced again (at most 3 rounds: a neighbour's contour may be
    smaller or shifted). The result is accepted only if every group yields exactly one
    closed contour (open leftovers are dropped) and the contours together are a
    1-manifold. Groups whose
    points make no single closed curve (a genuine change of topology between the slices)
    return None, and the caller keeps its own reconstruction.

    Parameters
    ----------
    points : ndarray of shape (N, 2)
    prior : list of Contour
        The neighbouring slice's contours (closed ones are used; at least two).
    scale : Scale
        The slice's own scale estimate (groups are too small to estimate it).
    trace_params, topology_params : optional

    Returns
    -------
    list of Contour, or None when the prior does not fit
    """
    import dataclasses

    pts = validate_points(points)
    rings_prior = [c for c in prior if c.closed and len(c.points) >= 3]
    if len(rings_prior) < 2 or len(pts) < 3:
        return None
    step = 0.5 * scale.delta
    tp = dataclasses.replace(
        trace_params or TraceParams(), delta=scale.delta, noise=scale.noise, radius=scale.radius
    )
    band = max(2.0 * scale.noise, scale.delta)
    guides: list[tuple[np.ndarray, bool]] = [(c.points, True) for c in rings_prior]
    label = None
    for _ in range(3):
        # assign every point to the nearest guide curve: the prior first, then what each
        # group traced (a neighbour's contour may be smaller or shifted; the traces of
        # the groups are where the curves of this slice are)
        dense = [densify(p, closed=c, step=step) for p, c in guides]
        owner = np.concatenate([np.full(len(d), g) for g, d in enumerate(dense)])
        _, near = cKDTree(np.vstack(dense)).query(pts)
        new_label = owner[near]
        if label is not None and np.array_equal(new_label, label):
            break
        label = new_label
        rings, ok = [], True
        for g in range(len(rings_prior)):
            sub = pts[label == g]
            if len(sub) < 3:
                ok = False
                continue
            tr = trace(sub, params=tp)
            ig = integrate(
                [f.points for f in tr.fragments],
                radius=scale.radius,
                band=band,
                params=topology_params,
                points=sub,
            )
            # one closed contour per group; open leftovers (a few points of the other
            # curve where the bands overlap) are dropped, the caller checks that the
            # points stay explained
            closed = [c for c in ig.contours if c.closed]
            if len(closed) == 1:
                rings.append(closed[0].points)
            else:
                ok = False
            if ig.contours:  # the longest trace guides the next assignment
                c = max(ig.contours, key=lambda c: polyline_length(c.points, closed=c.closed))
                guides[g] = (c.points, c.closed)
        if ok:
            contours = nest(rings)
            return None if check_manifold(contours) else contours
    return None


def reconstruct(points: np.ndarray, **params: object) -> list[Contour]:
    """Reconstruct the curves of one noisy planar slice sample as a 1-manifold.

    Parameters
    ----------
    points : ndarray of shape (N, 2)
        Unorganised noisy sample (any order).
    **params
        Fields of :class:`~ellipca_cli.params.TraceParams` and
        :class:`~ellipca_cli.params.TopologyParams` (``radius``, ``split``, ...), each
        with an automatic default.

    Returns
    -------
    list of Contour
        Simple, pairwise disjoint curves; closed ones oriented by nesting depth.

    Raises
    ------
    InputError
        For malformed points or an unknown or invalid parameter.

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    >>> rings = [np.column_stack([np.cos(t), np.sin(t)]) * r for r in (60.0, 30.0)]
    >>> cs = reconstruct(np.vstack(rings))
    >>> [(c.closed, c.depth, c.area > 0) for c in cs]
    [(True, 0, True), (True, 1, False)]
    """
    tp, gp = split_kwargs(dict(params))
    return reconstruct_slice(points, trace_params=tp, topology_params=gp).contours

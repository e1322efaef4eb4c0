"""Pinches: crossings the tracer passed through by switching strands.

Where a curve crosses itself (or another) at a shallow angle under heavy noise, the two
bands overlap for a support or more, and the tracer can leave the crossing on the other
strand: it turns by the crossing angle instead of going straight on. Each pass through
the crossing then bends and the two passes touch there without crossing, so
:func:`~ellipca_cli.topology.crossings.find_crossings` finds nothing and a self-crossing
curve comes out as one ring pinched at every crossing (a three-loop curve as one ring
round its three petals and its middle).

:func:`split_pinches` finds such pinches and splits them as the crossing they are. A
pinch is where two passes of closed curves come within ``pinch_gap`` noise bands of
each other, far apart along the curve. Its four branches are fitted as lines away from
it, from ``pinch_window[0]`` to ``pinch_window[1]`` R along the curve (near the pinch
the switched trace runs down the middle of both bands), read along the polyline every
eighth of that span, not at its vertices (under heavy noise a trace has a vertex every
support or so: one or none in a window). It is a crossing when

* each pass turns there by ``pinch_min_deg`` or more (two passes running straight on
  are a straight thin wall's two sides, a neck, a slot's walls);
* each branch of one pass runs straight on into a branch of the *other*: the two
  branches' points lie within ``pinch_residual`` noise bands (RMS) of one line, the
  strand, and the two strands meet near the pinch (within b / sin(θ/2) of it for
  strands crossing at θ, where the bands overlap, at least ``pinch_window[0]`` R and at
  most ``pinch_window[1]`` R);
* the strands part: each branch and the other pass's branch beside it draw apart going
  out, at least half as fast as strands crossing at θ do (a thin wall's two sides bent
  by θ turn and run on into each other's far arm as well, but keep their distance);
* the sector between each pass's own branches is outside by the even-odd parity of the
  two curves (where it is material, the crossing is already split the even-odd way:
  two rings touching, as a crossing of two nearly touching curves is resolved).

The branches are then cut back to the window's start (and by X's distance from the
pinch further) and joined at the strands' intersection, the crossing point, reconnected
the even-odd way
(:func:`~ellipca_cli.topology.crossings.resolve_crossings` does the same for crossings
the tracer did go through): each lobe becomes a ring of its own, sharp at the crossing.
Pinches are split one at a time, each checked: one whose new branches would cross
anything is left as it is. O(M log M) in the vertices.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import densify, pca
from ..params import Tuning
from .crossings import PULL, ArcGraph, _sector_bisector, find_crossings
from .curves import Curve, _drop_close_duplicates

__all__ = ["split_pinches"]


def _arc(p: np.ndarray) -> tuple[np.ndarray, float]:
    """Arc length at each vertex of the closed polyline ``p``, and its perimeter."""
    seg = np.hypot(*np.diff(np.vstack([p, p[:1]]), axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return s[:-1], float(s[-1])


#: a closed curve with fewer vertices has no four branches of a pinch to fit
_MIN_RING = 8
#: neighbours of each vertex searched for the other pass of a pinch
_NEIGHBOURS = 16
#: the polyline is read every this much of the branch window (pinch_window's span)
_DENSE = 1.0 / 8.0
#: where the sectors are probed for material, from the crossing point: at the start
#: and the middle of the branch windows (in units of pinch_window's bounds)
_PROBES = (0.0, 0.5)


def _window(s: np.ndarray, length: float, at: float, lo: float, hi: float, sign: int) -> np.ndarray:
    """Return the vertices lo to hi along the closed curve from arc position ``at``.

    ``s`` is the arc length at each vertex (increasing from 0); ``sign`` says which way
    along the curve. O(log M) plus the window's size.
    """
    x0 = (at + lo) if sign > 0 else (at - hi)
    start = x0 % length
    end = start + (hi - lo)
    i0 = int(np.searchsorted(s, start, "left"))
    if end <= length:
        return np.arange(i0, int(np.searchsorted(s, end, "right")))
    i1 = int(np.searchsorted(s, end - length, "right"))
    return np.concatenate([np.arange(i0, len(s)), np.arange(0, i1)])


def _ray(p: np.ndarray, idx: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Return the unit direction of branch ``p[idx]`` leaving ``x``, and its points."""
    if len(idx) < 2:
        return None
    q = p[idx]
    _, c, v = pca(q)
    if float((c - x) @ v) < 0.0:
        v = -v
    return v, q


def _line_rms(q: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """RMS distance of ``q`` from its principal line, the line's centroid and direction."""
    _, c, v = pca(q)
    n = np.array([-v[1], v[0]])
    return float(np.sqrt(np.mean(((q - c) @ n) ** 2))), c, v


def _part(r1: tuple, r2: tuple, x0: np.ndarray, sin_half: float) -> bool:
    """Whether two branches beside each other draw apart as crossing strands do.

    Each branch's points are split at the median of their distance out along it from
    the pinch x0; the distance between the two branches' outer halves (centroids) must
    exceed that between their inner halves by at least half of 2 sin(θ/2) times how
    much farther out the outer halves are (θ the strands' crossing angle).
    """
    halves = []
    for v, q in (r1, r2):
        t = (q - x0) @ v
        cut = np.median(t)
        inner, outer = q[t <= cut], q[t > cut]
        if not len(inner) or not len(outer):
            return False
        halves.append(
            (inner.mean(axis=0), outer.mean(axis=0), float(t[t > cut].mean() - t[t <= cut].mean()))
        )
    (i1, o1, d1), (i2, o2, d2) = halves
    grow = float(np.hypot(*(o1 - o2)) - np.hypot(*(i1 - i2)))
    # half of 2 sin(θ/2) times the mean distance between the halves
    return grow >= sin_half * 0.5 * (d1 + d2)


def _intersect(c1, v1, c2, v2) -> np.ndarray | None:
    """Where the lines c1 + t v1 and c2 + s v2 meet (None: parallel)."""
    den = v1[0] * v2[1] - v1[1] * v2[0]
    if den == 0.0:
        return None
    w = c2 - c1
    t = (w[0] * v2[1] - w[1] * v2[0]) / den
    return c1 + t * v1


def _cross(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


class _Pinch(NamedTuple):
    """A pinch that is a crossing: its two passes, the crossing point, the strands."""

    kp: int  # curve of pass P, and the vertex of its closest approach
    a: int
    kq: int  # curve of pass Q (kp itself when one curve passes twice)
    b: int
    X: np.ndarray  # where the strands' lines meet
    x: str  # the branch of Q that continues P's incoming branch: "Qb" or "Qa"


def _evaluate(
    curves: list[Curve],
    kp: int,
    a: int,
    kq: int,
    b: int,
    r0: float,
    r1: float,
    band: float,
    tn: Tuning,
    arcs: dict[int, tuple[np.ndarray, float]],
    dense: dict[int, tuple[np.ndarray, np.ndarray]],
) -> _Pinch | None:
    """Return the pinch at vertex a of curve kp and b of curve kq if it is a crossing."""
    import shapely

    P, Q = curves[kp][0], curves[kq][0]
    for k in (kp, kq):
        if k not in arcs:
            arcs[k] = _arc(curves[k][0])
        if k not in dense:
            # the branches are read along the polyline, not at its vertices: a trace
            # under heavy noise puts a vertex every support or so, one or none in a window
            d = densify(curves[k][0], closed=True, step=_DENSE * (r1 - r0))[:-1]
            dense[k] = (d, _arc(d)[0])
    sp_, Lp = arcs[kp]
    sq_, Lq = arcs[kq]
    x0 = 0.5 * (P[a] + Q[b])
    rays = {}
    for name, (k, L, at, sign) in {
        "Pb": (kp, Lp, sp_[a], -1),
        "Pa": (kp, Lp, sp_[a], 1),
        "Qb": (kq, Lq, sq_[b], -1),
        "Qa": (kq, Lq, sq_[b], 1),
    }.items():
        d, s = dense[k]
        r = _ray(d, _window(s, L, at, r0, r1, sign), x0)
        if r is None:
            return None
        rays[name] = r
    d = {k: v[0] for k, v in rays.items()}
    sin_min = math.sin(math.radians(tn.pinch_min_deg))
    # each pass turns at the pinch, as a trace that left a crossing on the other strand
    # does; two passes running straight on (a thin wall's two sides, a neck) do not
    if abs(_cross(d["Pb"], d["Pa"])) < sin_min or abs(_cross(d["Qb"], d["Qa"])) < sin_min:
        return None
    # the strand through Pb goes on along the Q branch most opposite to it
    x = "Qb" if d["Pb"] @ d["Qb"] < d["Pb"] @ d["Qa"] else "Qa"
    y = "Qa" if x == "Qb" else "Qb"
    rms_a, ca, va = _line_rms(np.vstack([rays["Pb"][1], rays[x][1]]))
    rms_b, cb, vb = _line_rms(np.vstack([rays["Pa"][1], rays[y][1]]))
    if max(rms_a, rms_b) > tn.pinch_residual * band:
        return None  # no straight strand runs through (within a band of one line)
    X = _intersect(ca, va, cb, vb)
    # a safety net: straight strands through passes this close, turning as much, meet
    # at the pinch; lines meeting elsewhere are a degenerate fit. Two bands a band wide
    # crossing at θ overlap along b / sin(θ/2) either side of the crossing, and the
    # passes' closest approach may lie anywhere on it: a shallow crossing's point is
    # farther from it than a support (within the branch windows still)
    half = 0.5 * math.asin(min(abs(_cross(va, vb)), 1.0))
    reach = min(r1, max(r0, band / max(math.sin(half), 1e-12)))
    if X is None or np.hypot(*(X - x0)) > reach:
        return None
    # the strands part: each branch of P and the branch of Q beside it (on the same
    # side of the pinch) draw apart as 2 sin(θ/2) of the way out, as crossing strands
    # do, at least half that; a thin wall's two sides bent by θ turn and run straight on
    # into each other's far arm just as well, but keep their distance
    for h1, h2 in (("Pb", y), ("Pa", x)):
        if not _part(rays[h1], rays[h2], x0, math.sin(half)):
            return None
    # already split the even-odd way (two rings touching, as a crossing of two curves
    # nearly touching is resolved): the sector between a pass's branches is material
    # then, not the outside connected through the pinch. Both passes' sectors must be
    # outside, by the parity of these two curves alone
    rings = [shapely.Polygon(P)] if kq == kp else [shapely.Polygon(P), shapely.Polygon(Q)]
    for h1, h2, o1, o2 in (("Pb", "Pa", "Qb", "Qa"), ("Qb", "Qa", "Pb", "Pa")):
        bis = _sector_bisector(d[h1], d[h2], [d[o1], d[o2]])
        for t in _PROBES:
            z = X + (r0 + t * (r1 - r0)) * bis
            if sum(bool(g.contains(shapely.Point(z))) for g in rings) % 2:
                return None
    return _Pinch(kp, a, kq, b, X, x)


def _apply(curves: list[Curve], pin: _Pinch, r0: float, radius: float) -> list[Curve]:
    """Cut the pinch's passes back from it and join them at X the even-odd way.

    Each pass is cut back along the curve, either way, r0 beyond X's distance from the
    passes' closest approach: at a shallow crossing X lies along the strands from it,
    and the switched passes run down the middle of both bands on both sides of it (a
    pass cut back r0 only would run on past X beside its own new branch; cut back
    that far on X's side only, it kept a wedge on the other: a three-loop curve's
    petal at IoU 0.89).
    """
    x0 = 0.5 * (curves[pin.kp][0][pin.a] + curves[pin.kq][0][pin.b])
    back = r0 + float(np.hypot(*(pin.X - x0)))
    cut: dict[int, tuple[np.ndarray, dict[int, int]]] = {}
    for br, (k, v) in enumerate(((pin.kp, pin.a), (pin.kq, pin.b))):
        p = curves[k][0]
        s, L = _arc(p)
        drop, put = cut.setdefault(k, (np.zeros(len(p), dtype=bool), {}))
        drop |= ((s - s[v] + 0.5 * L) % L - 0.5 * L) ** 2 < back * back
        put[v] = br
    new = list(curves)
    at: dict[int, int] = {}
    for k, (drop, put) in cut.items():
        p = curves[k][0].copy()
        for v in put:
            drop[v] = False
            p[v] = pin.X
        kept = np.flatnonzero(~drop)
        for v, br in put.items():
            at[br] = int(np.searchsorted(kept, v))
        new[k] = (p[kept], True)
    row = np.array([[pin.kp, at[0], 0.0, pin.kq, at[1], 0.0]], dtype=np.float64)
    graph = ArcGraph.from_crossings(new, row)
    h = graph.half_edges(0)
    dirs = {name: graph.direction(e) for name, e in h.items()}
    # the even-odd reconnection: the other adjacent pairing than the traced one (ai-ao,
    # bi-bo), which leaves the strands (Pb with x, Pa with the other) apart
    names = (("ai", "bo"), ("ao", "bi")) if pin.x == "Qb" else (("ai", "bi"), ("ao", "bo"))
    pairs = []
    for h1, h2 in names:
        others = [dirs[n] for n in dirs if n not in (h1, h2)]
        q = graph.points[0] + PULL * radius * _sector_bisector(dirs[h1], dirs[h2], others)
        pairs.append((h[h1], h[h2], q))
    return [(_drop_close_duplicates(p, closed=c), c) for p, c in graph.linked(pairs).passes()]


def split_pinches(
    curves: list[Curve],
    *,
    radius: float,
    band: float,
    tuning: Tuning | None = None,
    resolved: np.ndarray | None = None,
) -> tuple[list[Curve], int]:
    """Split the pinches of closed curves that are crossings traced by switching strands.

    Parameters
    ----------
    curves : list of (ndarray of shape (M, 2), bool)
        Simple, mutually disjoint curves (after the crossings are resolved).
    radius : float
        Support radius R (input units).
    band : float
        The integration's noise band (input units): ``max(2 w, δ)`` for a noise
        half-width w.
    tuning : Tuning, optional
        ``pinch_gap``, ``pinch_window``, ``pinch_residual`` and ``pinch_min_deg`` are
        read from it.
    resolved : ndarray of shape (K, 2), optional
        Crossings the tracer went through, already split as crossings
        (:func:`~ellipca_cli.topology.crossings.resolve_crossings`, not those it
        bounced as two curves nearly touching): their passes touch there, and are not
        split again (within ``pinch_window[0]`` R of one).

    Returns
    -------
    curves : list of (ndarray, bool)
        Still simple and mutually disjoint: each split is checked, and one whose new
        branches would cross anything is not made.
    n : int
        Pinches split.

    Examples
    --------
    One ring round two lobes, through their crossing twice, turning onto the other
    strand each time (as a trace does that left the crossing on the other strand):

    >>> t = np.linspace(0.0, 1.0, 40, endpoint=False)[:, None]
    >>> a, b = np.array([40.0, 10.0]), np.array([40.0, -10.0])
    >>> arc = lambda p, q: (p + q) / 2 + np.cos(np.pi * (1 - t)) * (q - p) / 2 + np.sin(
    ...     np.pi * (1 - t)) * np.array([(q - p)[1], -(q - p)[0]]) / 2
    >>> lo, hi = np.array([0.0, -0.3]), np.array([0.0, 0.3])
    >>> ring = np.vstack([-a + t * (lo + a), lo + t * (b - lo), arc(b, a),
    ...                   a + t * (hi - a), hi + t * (-b - hi), arc(-b, -a)])
    >>> out, n = split_pinches([(ring, True)], radius=2.0, band=1.0)
    >>> n, [c for _, c in out]
    (1, [True, True])
    """
    tn = tuning or Tuning()
    closed = [k for k, (p, c) in enumerate(curves) if c and len(p) >= _MIN_RING]
    if not closed:
        return curves, 0
    if len(find_crossings(curves)):
        # not a 1-manifold (a slice under heavy noise whose curves the clean-up left
        # crossing): every split's check below would fail, each costing a search of
        # all the curves' crossings (a skull slice at 3 δn: 100 pinches, 77 s)
        return curves, 0
    r0, r1 = tn.pinch_window[0] * radius, tn.pinch_window[1] * radius
    owner = np.concatenate([np.full(len(curves[k][0]), k) for k in closed])
    index = np.concatenate([np.arange(len(curves[k][0])) for k in closed])
    arcs = {k: _arc(curves[k][0]) for k in closed}
    dense: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    s_all = np.concatenate([arcs[k][0] for k in closed])
    L_all = np.concatenate([np.full(len(curves[k][0]), arcs[k][1]) for k in closed])
    V = np.vstack([curves[k][0] for k in closed])
    # each vertex's nearest few within the gap (not every pair: where curves crowd, a
    # slice's resolved crossings leave tens of thousands of vertices in a small area);
    # its own pass takes about 2 gap / step of them, the rest are other passes
    k = min(_NEIGHBOURS, len(V))
    dq, nb = cKDTree(V).query(V, k=k, distance_upper_bound=tn.pinch_gap * band)
    i = np.repeat(np.arange(len(V)), k)
    j = nb.ravel()
    ok = np.isfinite(dq.ravel()) & (j < len(V))
    i, j = i[ok], j[ok]
    i, j = np.minimum(i, j)[i != j], np.maximum(i, j)[i != j]
    if len(i) == 0:
        return curves, 0
    ij = np.unique(np.column_stack([i, j]), axis=0)
    i, j = ij[:, 0], ij[:, 1]
    # two passes: of two curves, or of one curve far enough apart along it that the
    # branch windows on either side of each do not overlap
    dd = np.abs(s_all[i] - s_all[j])
    sep = np.where(owner[i] == owner[j], np.minimum(dd, L_all[i] - dd), np.inf)
    keep = sep > 2.0 * r1
    i, j = i[keep], j[keep]
    dist = np.hypot(*(V[i] - V[j]).T)
    # a pinch's closest approach is each of its two vertices' nearest partner: only
    # those pairs are candidates (at most two per vertex, however many lie within the
    # gap where curves crowd)
    order = np.argsort(dist, kind="stable")
    first = np.zeros(len(order), dtype=bool)
    for side in (i, j):
        _, at = np.unique(side[order], return_index=True)
        first[at] = True
    order = order[first]
    i, j, dist = i[order], j[order], dist[order]
    if resolved is not None and len(resolved):
        # the pinches at a crossing already split are that crossing's own
        near = cKDTree(np.asarray(resolved, dtype=np.float64).reshape(-1, 2))
        mid = 0.5 * (V[i] + V[j])
        far = ~np.isfinite(near.query(mid, distance_upper_bound=r0)[0])
        i, j, dist = i[far], j[far], dist[far]
    blocked = {k: np.zeros(len(curves[k][0]), dtype=bool) for k in closed}
    cell = 2.0 * r1
    tried: set[tuple[int, int, int, int]] = set()
    found: list[_Pinch] = []
    for m in np.argsort(dist, kind="stable").tolist():
        kp, kq = int(owner[i[m]]), int(owner[j[m]])
        a, b = int(index[i[m]]), int(index[j[m]])
        if blocked[kp][a] or blocked[kq][b]:
            continue
        # the closest approach of two passes stands for their pinch: nearby pairs of
        # the same two passes are not tried again (a pinch accepted blocks its passes
        # for every other pass)
        ca, cb = int(s_all[i[m]] // cell), int(s_all[j[m]] // cell)
        if any((kp, ca + u, kq, cb + w) in tried for u in (-1, 0, 1) for w in (-1, 0, 1)):
            continue
        tried.add((kp, ca, kq, cb))
        pin = _evaluate(curves, kp, a, kq, b, r0, r1, band, tn, arcs, dense)
        if pin is None:
            continue
        found.append(pin)
        for k, v in ((kp, a), (kq, b)):
            s, L = arcs[k]
            blocked[k] |= ((s - s[v] + 0.5 * L) % L - 0.5 * L) ** 2 <= cell * cell
    # split one at a time, each checked: one whose new branches would cross anything
    # (a stray vertex near the pinch) is not made, and the others still are. A split
    # renumbers the curves but keeps the vertices beyond its windows, where the other
    # pinches are: they are found again by position
    out, n = curves, 0
    for pin in found:
        where = {
            (float(x), float(y)): (k, v)
            for k, (p, c) in enumerate(out)
            if c
            for v, (x, y) in enumerate(p)
        }
        pa = where.get(tuple(map(float, curves[pin.kp][0][pin.a])))
        pb = where.get(tuple(map(float, curves[pin.kq][0][pin.b])))
        if pa is None or pb is None:
            continue
        again = _evaluate(out, pa[0], pa[1], pb[0], pb[1], r0, r1, band, tn, {}, {})
        if again is None:
            continue
        res = _apply(out, again, r0, radius)
        if len(find_crossings(res)) or any(c and len(p) < 3 for p, c in res):
            continue
        out, n = res, n + 1
    return out, n

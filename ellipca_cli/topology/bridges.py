"""Bridges between free ends: their shapes, their support by the sample, their cost.

Three shapes join two ends (:func:`candidates`): a **corner** through the intersection of
the two end tangents (sharp corners stay sharp; a trace that overshot the corner is cut
back to it), a **smooth** cubic Hermite curve leaving each end along its tangent (a gap
on a smooth stretch), and a **chord**. :func:`best_bridge` keeps the cheapest feasible
one: it turns no more at its ends than a continuing curve can, crosses no curve but the
two it joins, and is supported by the sample (:class:`BridgeSupport`: no stretch longer
than ``max_gap`` local spacings lies beyond the noise band of every point that no
curve explains). Constants in :class:`~ellipca_cli.params.Tuning`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ..contour import polyline_length
from ..geometry import near_curves
from ..params import Tuning
from .curves import Curve, _unit

__all__ = ["BridgeSupport", "best_bridge", "end_frame"]


def end_frame(p: np.ndarray, at_start: bool, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """End point and outward unit tangent, from the vertex about ``reach`` inside.

    A chord over ``reach`` of arc length averages the vertex noise of the last steps.
    """
    q = p if not at_start else p[::-1]
    seg = np.hypot(*np.diff(q[::-1], axis=0).T)  # from the end inwards
    arc = np.cumsum(seg)
    k = int(np.searchsorted(arc, reach)) + 1
    k = min(max(k, 1), len(q) - 1)
    return q[-1].copy(), _unit(q[-1] - q[-1 - k])


def _hermite(a: np.ndarray, ta: np.ndarray, b: np.ndarray, tb: np.ndarray, n: int) -> np.ndarray:
    """Cubic Hermite curve from a (leaving along ta) to b (arriving along -tb)."""
    L = float(np.hypot(*(b - a)))
    s = np.linspace(0.0, 1.0, n + 2)[1:-1, None]
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    return h00 * a + h10 * L * ta + h01 * b + h11 * L * (-tb)


def _corner(
    a: np.ndarray, ta: np.ndarray, b: np.ndarray, tb: np.ndarray, *, overshoot: float, meet: float
) -> tuple[np.ndarray, float, float] | None:
    """Intersection of the lines a + s ta and b + u tb, with s and u (≥ −overshoot).

    Not both may lie behind the ends (the ends have run past each other), unless both
    by no more than ``meet`` (the noise band): two sides traced up to a corner, each
    stopping a little past it.
    """
    den = ta[0] * (-tb[1]) - ta[1] * (-tb[0])
    if abs(den) < 1e-9:
        return None
    g = b - a
    s = (g[0] * (-tb[1]) - g[1] * (-tb[0])) / den
    u = (ta[0] * g[1] - ta[1] * g[0]) / den
    if s < -overshoot or u < -overshoot or (s <= 0 and u <= 0 and min(s, u) < -meet):
        return None
    return a + s * ta, float(s), float(u)


def _turn(u: np.ndarray, v: np.ndarray) -> float:
    """Angle (radians) between unit vectors u and v."""
    return math.acos(max(-1.0, min(1.0, float(u @ v))))


class BridgeSupport:
    """Local spacing and point support of bridges, from a cKDTree over the sample."""

    def __init__(
        self,
        points: np.ndarray,
        band: float,
        delta: float,
        curves: list[Curve],
        radius: float = np.inf,
    ) -> None:
        self.points = points
        self.radius = float(radius)  # the tracer's support radius R
        self.tree = cKDTree(points) if len(points) else None
        self.band = band
        self.delta = delta
        free = points
        if len(points) and curves:
            free = points[~near_curves(points, curves, within=band, step=0.5 * band)]
        self.free = free
        self.free_tree = cKDTree(free) if len(free) else None

    def spacing(self, x: np.ndarray, t: np.ndarray, R: float) -> float:
        """Local spacing along the curve behind an end: R / (points within R, behind)."""
        if self.tree is None:
            return self.delta
        idx = self.tree.query_ball_point(x, R)
        if not idx:
            return self.delta
        behind = (self.points[idx] - x) @ t <= 0.0
        n = int(np.count_nonzero(behind))
        return max(R / max(n, 1), 0.25 * self.delta)

    def path(self, a: np.ndarray, b: np.ndarray, hop: float, R: float) -> np.ndarray | None:
        """Return the path from a to b through the free points, following the sample (or None).

        Free points are those no curve explains: a stretch the tracer left untraced
        between two of its ends (a side shorter than a support between two corners, the
        bottom of a slot) is made of them. The path is the shortest one in the graph of
        hops no longer than ``hop`` between a, b and the free points near the pair
        (within R of the disk on a-b), each hop weighted by its squared length, so that
        it runs through the points rather than past them (a hop from a or b may be as
        long as R); it exists only when it visits at least one free point.
        """
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        if self.free_tree is None:
            return None
        c = 0.5 * (a + b)
        idx = self.free_tree.query_ball_point(c, 0.5 * float(np.hypot(*(b - a))) + R)
        if not idx:
            return None
        P = np.vstack([a, b, self.free[np.sort(idx)]])
        tree = cKDTree(P)
        ij = tree.query_pairs(hop, output_type="ndarray")
        # the points within a support of an end are the curve's own (not free): the
        # first free point may lie up to R from the end vertex (a support's centre)
        ends = tree.query_ball_point(P[:2], max(hop, R))
        extra = [(k, int(q)) for k in (0, 1) for q in ends[k] if q >= 2]
        ij = np.vstack([ij.reshape(-1, 2), np.array(extra, dtype=np.int64).reshape(-1, 2)])
        ij = np.unique(ij, axis=0)  # (coo_matrix would sum a duplicate edge's weights)
        if not len(ij):
            return None
        w = np.einsum("ij,ij->i", P[ij[:, 0]] - P[ij[:, 1]], P[ij[:, 0]] - P[ij[:, 1]])
        w = np.maximum(w, 1e-12 * hop * hop)
        g = coo_matrix((w, (ij[:, 0], ij[:, 1])), shape=(len(P), len(P))).tocsr()
        dist, pred = dijkstra(g, directed=False, indices=0, return_predecessors=True)
        if not np.isfinite(dist[1]):
            return None
        walk = [1]
        while walk[-1] != 0:
            walk.append(int(pred[walk[-1]]))
        if len(walk) < 3:
            return None  # the direct hop: the chord
        return P[walk[::-1]]

    def continues(self, x: np.ndarray, t: np.ndarray, R: float, share: float = 0.5) -> bool:
        """Whether the sample runs on ahead of x along t: past a crossing, not a corner.

        Ahead: from one band to R beyond x, ``share`` of it or more within the band of
        some point (any point: a strand traced past a crossing has the other half of
        its own line ahead, a side traced past a corner has empty space).
        """
        if self.tree is None or R <= self.band:
            return False
        s = x + np.linspace(self.band, R, max(3, int(np.ceil(R / (0.5 * self.band)))))[
            :, None
        ] * np.asarray(t)
        d, _ = self.tree.query(s, distance_upper_bound=self.band)
        return bool(np.mean(np.isfinite(d)) >= share)

    def unsupported(self, bridge: np.ndarray, h: float, tol: float, R: float) -> float:
        """Longest stretch (arc length) of the bridge farther than tol from every free point.

        Free points are those no curve explains; within R of the bridge's own ends the
        points belong to the two curves it joins, and every point counts as support
        there. A bridge along a stretch another curve already explains is thereby
        unsupported.
        """
        if self.tree is None:
            return float(polyline_length(bridge, closed=False))
        seg = np.hypot(*np.diff(bridge, axis=0).T)
        n = np.maximum(np.ceil(seg / h).astype(np.int64), 1)
        t = np.concatenate([np.arange(k) / k for k in n])
        i = np.repeat(np.arange(len(seg)), n)
        s = bridge[i] + (bridge[i + 1] - bridge[i]) * t[:, None]
        arc = np.concatenate([[0.0], np.cumsum(seg)])[i] + seg[i] * t
        if self.free_tree is None:  # every point is explained: only the ends can support
            far = np.ones(len(s), dtype=bool)
        else:
            d, _ = self.free_tree.query(s, distance_upper_bound=tol)
            far = ~np.isfinite(d)
        near_end = (np.hypot(*(s - bridge[0]).T) <= R) | (np.hypot(*(s - bridge[-1]).T) <= R)
        if near_end.any():
            d_all, _ = self.tree.query(s[near_end], distance_upper_bound=tol)
            far[near_end] = ~np.isfinite(d_all)
        if not far.any():
            return 0.0
        # longest run of consecutive far samples, measured in arc length
        best, start = 0.0, None
        for k in range(len(far)):
            if far[k] and start is None:
                start = k
            if start is not None and (not far[k] or k == len(far) - 1):
                stop = k if far[k] else k - 1
                best = max(best, arc[stop] - arc[start] + h)
                start = None
        return float(best)


def _cut_back(q: np.ndarray, x: np.ndarray, t: np.ndarray, limit: float) -> int:
    """How many end vertices of q (ordered towards its end) lie beyond x along t.

    A trace may overshoot a corner by up to about half a support before it stops; those
    vertices go, so that the corner vertex replaces them. None may lie more than
    ``limit`` beyond x (-1 when one does), and two vertices always stay.
    """
    k = 0
    while k < len(q) - 2:
        beyond = float((q[-1 - k] - x) @ t)
        if beyond <= 0.0:
            break
        if beyond > limit:
            return -1
        k += 1
    return k


def _bridges(
    qa: np.ndarray,
    ta: np.ndarray,
    qb: np.ndarray,
    tb: np.ndarray,
    R: float,
    band: float,
    tn: Tuning,
) -> list[tuple[str, np.ndarray, int, int]]:
    """Candidate bridges between the ends of qa and qb (each ordered towards its end).

    Returns (kind, vertices from end to end, vertices cut from qa's end, from qb's end).
    """
    a, b = qa[-1], qb[-1]
    out: list[tuple[str, np.ndarray, int, int]] = []
    gap = float(np.hypot(*(b - a)))
    c = _corner(a, ta, b, tb, overshoot=tn.corner_overshoot * R, meet=band)
    if c is not None:
        x, s, u = c
        inner = _turn(-ta, -tb)  # interior angle at the corner between the two sides
        lo, hi = math.radians(tn.corner_min_deg), math.radians(tn.corner_max_deg)
        if lo <= inner <= hi and max(s, u) <= tn.corner_reach * R:
            ka = _cut_back(qa, x, ta, tn.corner_overshoot * R + band) if s < 0 else 0
            kb = _cut_back(qb, x, tb, tn.corner_overshoot * R + band) if u < 0 else 0
            if ka >= 0 and kb >= 0:
                a2, b2 = qa[len(qa) - 1 - ka], qb[len(qb) - 1 - kb]
                out.append(("corner", np.vstack([a2, x, b2]), ka, kb))
    n = max(2, math.ceil(gap / (0.25 * R)))
    out.append(("smooth", np.vstack([a, _hermite(a, ta, b, tb, n), b]), 0, 0))
    out.append(("chord", np.vstack([a, b]), 0, 0))
    return out


def _shrink(br: np.ndarray) -> np.ndarray:
    """Return the bridge less a hair at each end (its end points touch the joined curves)."""
    d = br[-1] - br[0]
    return np.vstack([br[0] + 1e-6 * d, br[-1] - 1e-6 * d])


def best_bridge(e, f, X, T, spacing, lens, R, sup, tn, opened, index, *, last_resort=False):
    """Cheapest feasible bridge between ends e and f: (cost, kind, vertices, cuts) or None.

    With ``last_resort`` (the closure every curve of a closed stack needs) two ends
    closer than a support may also be joined by a chord that turns like a corner.
    """
    i, j = e // 2, f // 2
    a, b = X[e], X[f]
    ta, tb = T[e], T[f]
    gap = float(np.hypot(*(b - a)))
    sp = max(spacing[e], spacing[f])
    if gap > tn.max_gap * sp + tn.corner_reach * R:
        return None
    if i == j and gap > tn.self_gap_fraction * lens[i]:
        return None
    if gap <= 1e-6 * R:
        # the ends meet (two sides traced up to the same corner vertex): a join
        return 0.0, "chord", np.vstack([a, b]), 0, 0
    tol = max(sup.band, tn.support_spacings * sp)
    qa = opened[i] if e % 2 else opened[i][::-1]  # ordered towards end e
    qb = opened[j] if f % 2 else opened[j][::-1]

    def cost(kind: str, br: np.ndarray, ka: int, kb: int, sharp: bool = False) -> float | None:
        seg = np.diff(br, axis=0)
        L = float(np.hypot(*seg.T).sum())
        if L <= 0:
            return None
        # where the sample runs on beyond an end the corner cuts back, the end may be a
        # strand traced a little past a crossing: both ends so (each cut back) are a
        # crossing's two strands, not a corner; one so is a corner at full length
        on_a = kind == "corner" and bool(ka) and sup.continues(a, ta, R, tn.corner_run_on)
        on_b = kind == "corner" and bool(kb) and sup.continues(b, tb, R, tn.corner_run_on)
        if on_a and on_b:
            return None
        runs_on = on_a or on_b
        # a corner that replaces the stretches the traces ran past it invents only the
        # length it adds to them
        cut = polyline_length(qa[len(qa) - 1 - ka :], closed=False) if ka else 0.0
        cut += polyline_length(qb[len(qb) - 1 - kb :], closed=False) if kb else 0.0
        added = L if runs_on else max(L - cut, 0.0)
        # turning where the bridge leaves and enters: a corner bridge leaves along the
        # tangents by construction; a sharp one (the fall-backs below) may turn at an
        # end as a corner does; the others must not turn more than a curve can
        t0, t1 = _unit(seg[0]), _unit(seg[-1])
        turn_a, turn_b = _turn(ta, t0), _turn(-tb, t1)
        limit = 180.0 - tn.corner_min_deg if sharp else tn.max_end_turn_deg
        if kind != "corner" and max(turn_a, turn_b) > math.radians(limit):
            return None
        if kind == "smooth" and L < tn.smooth_min_radius * R * _total_turn(seg):
            # bending tighter than a support (which the tracer would have followed): a
            # U-turn within one gap, two corners round a side shorter than a support
            return None
        # (within the tracer's own R of the ends, the joined curves' points support it)
        gap_len = sup.unsupported(br, 0.5 * min(sp, tol), tol, min(R, sup.radius))
        if gap_len > tn.max_gap * sp:
            return None
        if kind not in ("corner", "path") and gap_len > tn.free_gap * sp:
            # across empty space only where the continuation is evident: the other end
            # lies ahead along both tangents (a Hermite leaves along them whatever)
            chord = _unit(b - a)
            if max(_turn(ta, chord), _turn(-tb, chord)) > math.radians(tn.gap_cone_deg):
                return None
        if _hits(br, i, j, ka, kb, e, f, opened, index):
            return None
        return added / sp + tn.turn_cost * (turn_a + turn_b) + tn.gap_cost * gap_len / sp

    best = None
    for kind, br, ka, kb in _bridges(qa, ta, qb, tb, R, sup.band, tn):
        c = cost(kind, br, ka, kb)
        if c is not None and (best is None or c < best[0]):
            best = (c, kind, br, ka, kb)
    if best is None:
        # no corner, Hermite or chord fits: follow the untraced points between the
        # ends (two corners closer than a support, a side the tracer skipped); the
        # points say where the curve goes, so the path may turn at its ends
        path = sup.path(a, b, tn.max_gap * sp, R)
        c = None if path is None else cost("path", path, 0, 0, sharp=True)
        if c is not None:
            best = (c, "path", path, 0, 0)
    if best is None and last_resort and gap <= R:
        # ends closer than a support: the tracer resolves no direction within R (two
        # traces stopped either side of a sharp tip), so the chord may turn too
        br = np.vstack([a, b])
        c = cost("chord", br, 0, 0, sharp=True)
        if c is not None:
            best = (c, "chord", br, 0, 0)
    return best


def _total_turn(seg: np.ndarray) -> float:
    """Total absolute turning (radians) along a polyline given by its segments."""
    u = seg / np.maximum(np.hypot(*seg.T), 1e-300)[:, None]
    cos = np.clip(np.einsum("ij,ij->i", u[1:], u[:-1]), -1.0, 1.0)
    return float(np.arccos(cos).sum())


def _hits(br, i, j, ka, kb, e, f, opened, index) -> bool:
    """Whether the bridge touches any curve except the two it joins, at their ends."""
    import shapely

    inner = _open_line(br)
    for k in index.query(inner, predicate="intersects").tolist():
        if k < len(opened) and k in (i, j):
            q = opened[k]
            # the joined curve without its end vertex (and what the bridge cuts off)
            # (the bridge's own interior stops short of its end points, so the
            # segments at the joined ends count: a bridge that doubles back over one
            # of them hits it)
            lo, hi = 0, len(q)
            for end, cut in ((e, ka), (f, kb)):
                if end // 2 == k:
                    if end % 2:
                        hi = min(hi, len(q) - cut)
                    else:
                        lo = max(lo, cut)
            own = q[lo:hi]
            if len(own) >= 2 and inner.intersects(shapely.LineString(own)):
                return True
            continue
        return True
    return False


def _open_line(br: np.ndarray):
    """Return the open interior of a bridge as a shapely geometry (end points excluded)."""
    import shapely

    if len(br) > 2:
        d0 = br[1] - br[0]
        d1 = br[-2] - br[-1]
        q = np.vstack([br[0] + 1e-6 * d0, br[1:-1], br[-1] + 1e-6 * d1])
        return shapely.LineString(q)
    return shapely.LineString(_shrink(br))

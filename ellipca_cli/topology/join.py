"""Joining fragments into curves (paper, "Integration of PL fragments", Fig. 4(c)).

Fragment ends closer than δ_s whose outward tangents point at each other are joined,
greedily by distance; a fragment whose two ends meet is closed. Vertices of the joined
end that double back over the other fragment are trimmed, so a stretch traced twice is
kept once (:func:`join_fragments`, O(M log M) in the number M of fragment vertices).

Gaps the join leaves (sharp corners, sampling gaps, ends whose tangents disagree) are
paired and bridged by :mod:`~ellipca_cli.topology.closure`, with the sample's support.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ..contour import polyline_length
from ..params import TopologyParams
from .curves import Curve, _drop_close_duplicates, _unit

__all__ = ["join_fragments"]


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

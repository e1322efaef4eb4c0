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
the switched trace runs down the middle of both bands). It is a crossing when each
branch continues straight (within ``pinch_straight_deg``, and within
``pinch_residual`` bands of one line) into a branch of the *other* pass, and the two
strands so found cross at ``pinch_min_deg`` or more; two passes that merely come close
(a neck, a slot's walls, two curves nearly touching) continue straight into their own
branches, or run parallel. The branches are then cut back to the window's start and
joined at the strands' intersection, the crossing point, reconnected the even-odd way
(:func:`~ellipca_cli.topology.crossings.resolve_crossings` does the same for crossings
the tracer did go through): each lobe becomes a ring of its own, sharp at the crossing.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import pca
from ..params import Tuning
from .crossings import ArcGraph, _sector_bisector, find_crossings
from .curves import Curve, _drop_close_duplicates

__all__ = ["split_pinches"]


def _arc(p: np.ndarray) -> tuple[np.ndarray, float]:
    """Arc length at each vertex of the closed polyline ``p``, and its perimeter."""
    seg = np.hypot(*np.diff(np.vstack([p, p[:1]]), axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return s[:-1], float(s[-1])


def _window(s: np.ndarray, length: float, at: float, lo: float, hi: float, sign: int) -> np.ndarray:
    """Return the vertices lo to hi along the closed curve from arc position ``at``."""
    d = ((s - at) * sign) % length
    return np.flatnonzero((d >= lo) & (d <= hi))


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


def _parity(rings, x: np.ndarray) -> bool:
    """Whether ``x`` lies inside an odd number of the polygons ``rings`` (shapely)."""
    import shapely

    return bool(np.count_nonzero(shapely.contains_xy(rings, x[0], x[1])) % 2)


def _intersect(c1, v1, c2, v2) -> np.ndarray | None:
    den = v1[0] * v2[1] - v1[1] * v2[0]
    if abs(den) < 1e-12:
        return None
    w = c2 - c1
    t = (w[0] * v2[1] - w[1] * v2[0]) / den
    return c1 + t * v1


def split_pinches(
    curves: list[Curve], *, radius: float, band: float, tuning: Tuning | None = None
) -> tuple[list[Curve], int]:
    """Split the pinches of closed curves that are crossings traced by switching strands.

    Parameters
    ----------
    curves : list of (ndarray, bool)
        Simple, mutually disjoint curves (after the crossings are resolved).
    radius : float
        Support radius R.
    band : float
        Noise band width.
    tuning : Tuning, optional
        ``pinch_gap``, ``pinch_window``, ``pinch_straight_deg``, ``pinch_residual`` and
        ``pinch_min_deg`` are read from it.

    Returns
    -------
    curves : list of (ndarray, bool)
    n : int
        Pinches split.

    """
    tn = tuning or Tuning()
    closed = [k for k, (p, c) in enumerate(curves) if c and len(p) >= 8]
    if not closed:
        return curves, 0
    r0, r1 = tn.pinch_window[0] * radius, tn.pinch_window[1] * radius
    gap = tn.pinch_gap * band
    arcs = {k: _arc(curves[k][0]) for k in closed}
    owner = np.concatenate([np.full(len(curves[k][0]), k) for k in closed])
    index = np.concatenate([np.arange(len(curves[k][0])) for k in closed])
    V = np.vstack([curves[k][0] for k in closed])
    pairs = cKDTree(V).query_pairs(gap, output_type="ndarray")
    if len(pairs) == 0:
        return curves, 0
    i, j = pairs[:, 0], pairs[:, 1]
    d = np.hypot(*(V[i] - V[j]).T)
    # two passes: of two curves, or of one curve far apart along it (both windows on
    # each side fit between them)
    same = owner[i] == owner[j]
    sep = np.full(len(i), np.inf)
    for k in closed:
        m = same & (owner[i] == k)
        if m.any():
            s, L = arcs[k]
            dd = np.abs(s[index[i[m]]] - s[index[j[m]]])
            sep[m] = np.minimum(dd, L - dd)
    ok = sep > 2.0 * (r1 + r0)
    i, j, d = i[ok], j[ok], d[ok]
    import shapely

    rings = np.array([shapely.Polygon(curves[k][0]) for k in closed], dtype=object)
    cos_straight = math.cos(math.radians(tn.pinch_straight_deg))
    sin_min = math.sin(math.radians(tn.pinch_min_deg))
    taken: list[tuple[int, float]] = []  # (curve, arc position) of the pinches seen

    def near_taken(k: int, at: float) -> bool:
        L = arcs[k][1]
        for kk, a in taken:
            if kk == k:
                dd = abs(a - at)
                if min(dd, L - dd) <= 2.0 * r1:
                    return True
        return False

    found = []  # (curve P, vertex, curve Q, vertex, X, strand pairing)
    for m in np.argsort(d, kind="stable"):
        kp, kq = int(owner[i[m]]), int(owner[j[m]])
        a, b = int(index[i[m]]), int(index[j[m]])
        sp_, Lp = arcs[kp]
        sq_, Lq = arcs[kq]
        if near_taken(kp, sp_[a]) or near_taken(kq, sq_[b]):
            continue
        # the passes' closest approach stands for its pinch: nearer pairs come first
        taken.append((kp, float(sp_[a])))
        taken.append((kq, float(sq_[b])))
        P, Q = curves[kp][0], curves[kq][0]
        x0 = 0.5 * (P[a] + Q[b])
        rays = {}
        for name, (pp, s, L, at, sign) in {
            "Pb": (P, sp_, Lp, sp_[a], -1),
            "Pa": (P, sp_, Lp, sp_[a], 1),
            "Qb": (Q, sq_, Lq, sq_[b], -1),
            "Qa": (Q, sq_, Lq, sq_[b], 1),
        }.items():
            r = _ray(pp, _window(s, L, at, r0, r1, sign), x0)
            if r is None:
                break
            rays[name] = r
        if len(rays) < 4:
            continue
        # the strand through Pb goes on along the Q branch most opposite to it
        x = "Qb" if rays["Pb"][0] @ rays["Qb"][0] < rays["Pb"][0] @ rays["Qa"][0] else "Qa"
        y = "Qa" if x == "Qb" else "Qb"
        if not (
            rays["Pb"][0] @ rays[x][0] <= -cos_straight
            and rays["Pa"][0] @ rays[y][0] <= -cos_straight
        ):
            continue
        rms_a, ca, va = _line_rms(np.vstack([rays["Pb"][1], rays[x][1]]))
        rms_b, cb, vb = _line_rms(np.vstack([rays["Pa"][1], rays[y][1]]))
        if max(rms_a, rms_b) > tn.pinch_residual * band:
            continue
        if abs(va[0] * vb[1] - va[1] * vb[0]) < sin_min:
            continue  # the strands run parallel: a neck or a slot, not a crossing
        X = _intersect(ca, va, cb, vb)
        if X is None or np.hypot(*(X - x0)) > r0:
            continue
        # already split the even-odd way (two rings touching, as a crossing of two
        # curves nearly touching is resolved): the sector between P's branches is
        # material then, not the outside connected through the pinch
        mid = 0.5 * (r0 + r1)
        bis = _sector_bisector(rays["Pb"][0], rays["Pa"][0], [rays["Qb"][0], rays["Qa"][0]])
        inside = {_parity(rings, X + t * bis) for t in (r0, mid)}
        if inside != {False}:
            continue
        found.append((kp, a, kq, b, X, x))
    if not found:
        return curves, 0
    # cut each pass back to the window's start and put the crossing point in its place
    cuts: dict[int, list[tuple[int, int, np.ndarray, int]]] = {}
    for f_id, (kp, a, kq, b, X, _) in enumerate(found):
        cuts.setdefault(kp, []).append((a, f_id, X, 0))
        cuts.setdefault(kq, []).append((b, f_id, X, 1))
    new = list(curves)
    at_vertex: dict[tuple[int, int], int] = {}  # (pinch, branch) -> vertex index of X
    for k, cs in cuts.items():
        p = curves[k][0]
        s, L = arcs[k]
        drop = np.zeros(len(p), dtype=bool)
        put: dict[int, tuple[np.ndarray, int, int]] = {}
        for v, f_id, X, br in cs:
            w = np.flatnonzero(((s - s[v] + 0.5 * L) % L - 0.5 * L) ** 2 < r0 * r0)
            drop[w] = True
            drop[v] = False
            put[v] = (X, f_id, br)
        out = []
        for v in range(len(p)):
            if v in put:
                X, f_id, br = put[v]
                at_vertex[(f_id, br)] = len(out)
                out.append(X)
            elif not drop[v]:
                out.append(p[v])
        new[k] = (np.asarray(out, dtype=np.float64), True)
    X_rows = np.array(
        [
            (kp, at_vertex[(f, 0)], 0.0, kq, at_vertex[(f, 1)], 0.0)
            for f, (kp, _, kq, _, _, _) in enumerate(found)
        ],
        dtype=np.float64,
    )
    graph = ArcGraph.from_crossings(new, X_rows)
    eps = 1e-3 * radius
    pairs_l = []
    for f, (_, _, _, _, _, x) in enumerate(found):
        h = graph.half_edges(f)
        dirs = {name: graph.direction(e) for name, e in h.items()}
        # the even-odd reconnection: the other adjacent pairing than the traced one
        # (ai-ao, bi-bo), which leaves the strands (Pb with x, Pa with the other) apart
        names = (("ai", "bo"), ("ao", "bi")) if x == "Qb" else (("ai", "bi"), ("ao", "bo"))
        for h1, h2 in names:
            others = [dirs[n] for n in dirs if n not in (h1, h2)]
            q = graph.points[f] + eps * _sector_bisector(dirs[h1], dirs[h2], others)
            pairs_l.append((h[h1], h[h2], q))
    out = graph.linked(pairs_l).passes()
    result = [(_drop_close_duplicates(p, closed=c), c) for p, c in out]
    # the cut-back branches meet at the crossing point in their own sectors; should a
    # stray vertex near the pinch make a new branch cross anything, nothing is split
    if len(find_crossings(result)) or any(c and len(p) < 3 for p, c in result):
        return curves, 0
    return result, len(found)

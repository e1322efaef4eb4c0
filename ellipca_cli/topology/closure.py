"""Closure: pair the free ends of open curves and bridge them where the sample says so.

The tracer stops where the sample stops looking like one clear curve: at a sampling gap
wider than its look-ahead, at a sharp corner (the tangent turns by more than the support
can follow), at a change of density, or at the bottom of a narrow slot. Each such stop
leaves two free ends facing each other across a short stretch. This stage pairs free ends
globally and bridges each pair with the bridge the evidence supports best:

* a **corner bridge** through the intersection of the two ends' tangent lines, when both
  lines run ahead of their ends and meet at an angle a corner can have: the corner vertex
  lands where the two sides meet, so the corner stays sharp;
* a **smooth bridge**, the cubic Hermite curve leaving each end along its tangent (a gap
  on a smooth stretch continues the tangent and the curvature);
* a **chord**, the straight segment (what remains when neither fits better).

A bridge is feasible only when it crosses no curve and no other bridge, turns at its ends
no more than a continuing curve can, and is **supported by the sample**: along the
bridge, no stretch longer than ``max_gap`` local spacings lies farther than the noise
band from every sample point. So a bridge is never drawn across empty space to an
unrelated curve. The cost of a bridge is its length in local spacings, plus the
unsupported length and the turning at its ends, each in the units of
:class:`~ellipca_cli.params.Tuning`. Feasible pairs are taken cheapest first
(a pair whose ends are already taken waits for the next pass), which for the handful of
ends a slice has is the minimum-cost matching in all but contrived cases.

When the slice belongs to a stack of closed sections (``closed=True``) every curve must
close: an open curve whose ends found no partner is closed on itself by a chord when
the resulting ring is simple and crosses nothing; one that still cannot close is
reported with where its ends are and why (:class:`OpenEnd`).

Finally, compact clusters of points that no curve explains and that are too small for a
support to trace (the tip of a finger, the end of a bone) get the ellipse of their PCA
as a small closed contour (:func:`fit_small_sections`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..contour import polyline_length
from ..geometry import near_curves
from ..params import Tuning

__all__ = ["ClosureResult", "OpenEnd", "close_curves", "fit_small_sections"]

Curve = tuple[np.ndarray, bool]


@dataclass(frozen=True)
class OpenEnd:
    """A curve that could not be closed: its two ends and the reason.

    Attributes
    ----------
    start, end : tuple of float
        The curve's end points (input units).
    reason : str
        Why no bridge was drawn: ``not_simple`` (the chord between its ends would make
        the ring cross itself), ``crosses`` (the chord would cross another curve),
        ``sliver`` (the ring would be thinner than the noise band: a stretch traced
        there and back) or ``too_short`` (the curve is too short to be a closed
        section).
    """

    start: tuple[float, float]
    end: tuple[float, float]
    reason: str


@dataclass(frozen=True, eq=False)
class ClosureResult:
    """Curves after closure, and what was done.

    Attributes
    ----------
    curves : list of (ndarray, bool)
    bridges : list of ndarray of shape (K, 2)
        Every bridge drawn, from one end to the other (end points included).
    kinds : dict of str to int
        How many bridges of each kind (``corner``, ``smooth``, ``chord``, ``self``).
    unclosed : list of OpenEnd
        Curves left open although closure was requested.
    """

    curves: list[Curve]
    bridges: list[np.ndarray]
    kinds: dict[str, int]
    unclosed: list[OpenEnd]


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.hypot(v[0], v[1]))
    return v / n if n > 0 else np.array([1.0, 0.0])


def _end_frame(p: np.ndarray, at_start: bool, reach: float) -> tuple[np.ndarray, np.ndarray]:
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
    a: np.ndarray, ta: np.ndarray, b: np.ndarray, tb: np.ndarray, *, overshoot: float
) -> tuple[np.ndarray, float, float] | None:
    """Intersection of the lines a + s ta and b + u tb, with s and u (≥ −overshoot)."""
    den = ta[0] * (-tb[1]) - ta[1] * (-tb[0])
    if abs(den) < 1e-9:
        return None
    g = b - a
    s = (g[0] * (-tb[1]) - g[1] * (-tb[0])) / den
    u = (ta[0] * g[1] - ta[1] * g[0]) / den
    if s < -overshoot or u < -overshoot or (s <= 0 and u <= 0):
        return None
    return a + s * ta, float(s), float(u)


def _turn(u: np.ndarray, v: np.ndarray) -> float:
    """Angle (radians) between unit vectors u and v."""
    return math.acos(max(-1.0, min(1.0, float(u @ v))))


class _Support:
    """Local spacing and point support of bridges, from a cKDTree over the sample."""

    def __init__(self, points: np.ndarray, band: float, delta: float, curves: list[Curve]) -> None:
        self.points = points
        self.tree = cKDTree(points) if len(points) else None
        self.band = band
        self.delta = delta
        free = points
        if len(points) and curves:
            free = points[~near_curves(points, curves, within=band, step=0.5 * band)]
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

    def unsupported(self, bridge: np.ndarray, h: float, tol: float, R: float) -> float:
        """Longest stretch (arc length) of the bridge farther than tol from every free point.

        Free points are those no curve explains; within R of the bridge's own ends the
        points belong to the two curves it joins, and every point counts as support
        there. A bridge along a stretch another curve already explains is thereby
        unsupported.
        """
        if self.free_tree is None:
            return float(polyline_length(bridge, closed=False))
        seg = np.hypot(*np.diff(bridge, axis=0).T)
        n = np.maximum(np.ceil(seg / h).astype(np.int64), 1)
        t = np.concatenate([np.arange(k) / k for k in n])
        i = np.repeat(np.arange(len(seg)), n)
        s = bridge[i] + (bridge[i + 1] - bridge[i]) * t[:, None]
        arc = np.concatenate([[0.0], np.cumsum(seg)])[i] + seg[i] * t
        d, _ = self.free_tree.query(s, distance_upper_bound=tol)
        near_end = (np.hypot(*(s - bridge[0]).T) <= R) | (np.hypot(*(s - bridge[-1]).T) <= R)
        far = ~np.isfinite(d)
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
    c = _corner(a, ta, b, tb, overshoot=tn.corner_overshoot * R)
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


def close_curves(
    curves: list[Curve],
    points: np.ndarray,
    *,
    radius: float,
    band: float,
    delta: float,
    closed: bool,
    tuning: Tuning | None = None,
) -> ClosureResult:
    """Pair free ends and bridge them where the sample supports it (module docstring).

    Parameters
    ----------
    curves : list of (ndarray of shape (M, 2), bool)
        Simple, pairwise disjoint curves and their closed flags.
    points : ndarray of shape (N, 2)
        The slice's sample (bridges must be supported by it).
    radius : float
        Support radius R of the tracer (input units).
    band : float
        Half-width of the noise band (input units).
    delta : float
        Sampling interval δ of the slice (input units).
    closed : bool
        Every curve must close: open curves left without a partner are closed on
        themselves where that makes a simple ring, or reported.
    tuning : Tuning, optional

    Returns
    -------
    ClosureResult

    Examples
    --------
    A square sampled with its corners missing, traced as four sides, closes with four
    sharp corners:

    >>> sides = [np.array([[2.0, 0], [8, 0]]), np.array([[10.0, 2], [10, 8]]),
    ...          np.array([[8.0, 10], [2, 10]]), np.array([[0.0, 8], [0, 2]])]
    >>> pts = np.vstack([np.linspace(*s, 13) for s in sides]
    ...                 + [[[0.0, 0], [10, 0], [10, 10], [0, 10]]])
    >>> res = close_curves([(s, False) for s in sides], pts, radius=1.0, band=0.3,
    ...                    delta=0.5, closed=True)
    >>> [(len(p), c) for p, c in res.curves], res.kinds["corner"]
    ([(12, True)], 4)
    """
    import shapely

    tn = tuning or Tuning()
    R = float(radius)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    sup = _Support(pts, band, delta, curves)
    done: list[Curve] = []
    opened = [np.asarray(p, dtype=np.float64) for p, c in curves if not c and len(p) >= 2]
    for p, c in curves:
        if c:
            if _is_sliver(p, band):
                # a stretch traced out and back, closed on itself: it is the stretch
                opened.append(_sliver_side(p))
            else:
                done.append((p, c))
    bridges: list[np.ndarray] = []
    kinds = {"overlap": 0, "corner": 0, "smooth": 0, "chord": 0, "self": 0}
    opened = _overlaps(opened, done, band, R, kinds)
    m = len(opened)
    if m:
        # end e: curve e // 2, its start (e even) or its end (e odd)
        frames = [
            _end_frame(opened[e // 2], e % 2 == 0, tn.tangent_reach * R) for e in range(2 * m)
        ]
        X = np.array([f[0] for f in frames])
        T = np.array([f[1] for f in frames])
        lens = np.array([polyline_length(p, closed=False) for p in opened])
        spacing = np.array([sup.spacing(X[e], T[e], R) for e in range(2 * m)])
        reach = float(np.max(tn.max_gap * spacing + tn.corner_reach * R))
        geoms = [shapely.LineString(p) for p in opened] + [
            shapely.LinearRing(p) if len(p) >= 3 else shapely.LineString(p) for p, _ in done
        ]
        index = shapely.STRtree(geoms)
        cand = []
        for e, f in cKDTree(X).query_pairs(reach, output_type="ndarray").tolist():
            i, j = e // 2, f // 2
            if i == j and len(opened[i]) < 3:
                continue
            best = _best_bridge(e, f, X, T, spacing, lens, R, sup, tn, opened, index)
            if best is not None:
                cand.append((best[0], e, f, *best[1:]))
        cand.sort(key=lambda c: (c[0], c[1], c[2]))
        cuts = np.zeros(2 * m, dtype=np.int64)
        partner = np.full(2 * m, -1, dtype=np.int64)
        bridge_of: dict[tuple[int, int], np.ndarray] = {}
        chain = list(range(m))  # union-find over curves: which chain a curve is in

        def find(k: int) -> int:
            while chain[k] != k:
                chain[k] = chain[chain[k]]
                k = chain[k]
            return k

        chain_len = lens.copy()
        taken: list = []
        for _cost, e, f, kind, br, ka, kb in cand:
            if partner[e] >= 0 or partner[f] >= 0:
                continue
            if e // 2 == f // 2 and len(opened[e // 2]) - ka - kb < 3:
                continue
            ci, cj = find(e // 2), find(f // 2)
            if ci == cj:
                # closing a chain into a loop: it must be long against its bridge
                if chain_len[ci] < tn.loop_length_ratio * polyline_length(br, closed=False):
                    continue
            g = shapely.LineString(br[1:-1] if len(br) > 3 else _shrink(br))
            if any(g.intersects(t) for t in taken):
                continue
            partner[e], partner[f] = f, e
            cuts[e], cuts[f] = ka, kb
            bridge_of[(e, f)] = br
            bridge_of[(f, e)] = br[::-1]
            taken.append(shapely.LineString(br))
            kinds[kind] += 1
            bridges.append(br)
            if ci != cj:
                chain[cj] = ci
                chain_len[ci] += chain_len[cj] + polyline_length(br, closed=False)
        # the vertices a corner bridge replaces go (ends taken by a bridge only)
        opened = [p[cuts[2 * i] : len(p) - cuts[2 * i + 1]] for i, p in enumerate(opened)]
        opened = _assemble(opened, partner, bridge_of, done)
        opened = _overlaps(opened, done, band, R, kinds)
    unclosed: list[OpenEnd] = []
    if closed and opened:
        geoms = [
            shapely.LinearRing(p) if c else shapely.LineString(p)
            for p, c in done
            if len(p) >= (3 if c else 2)
        ]
        n0 = len(geoms)
        geoms += [shapely.LineString(p) for p in opened]
        still: list[np.ndarray] = []
        for k, p in enumerate(opened):
            reason = _self_close_reason(p, n0 + k, geoms, R, band, tn)
            if reason == "not_simple":
                # the ends may hook past each other: cut up to one support of each
                q = _trim_hooks(p, R)
                if q is not None:
                    p, reason = q, _self_close_reason(q, n0 + k, geoms, R, band, tn)
            if reason is None:
                done.append((p, True))
                kinds["self"] += 1
                bridges.append(np.vstack([p[-1], p[0]]))
                geoms[n0 + k] = shapely.LinearRing(p)
            else:
                still.append(p)
                unclosed.append(
                    OpenEnd(
                        (float(p[0, 0]), float(p[0, 1])), (float(p[-1, 0]), float(p[-1, 1])), reason
                    )
                )
        opened = still
    return ClosureResult([*done, *((p, False) for p in opened)], bridges, kinds, unclosed)


def _overlaps(opened, done, band, R, kinds) -> list[np.ndarray]:
    """Close the curves whose ends overlap (into ``done``); return the others."""
    rest = []
    for p in opened:
        ring = _close_overlap(p, band, R)
        if ring is None:
            rest.append(p)
        else:
            done.append((ring, True))
            kinds["overlap"] += 1
    return rest


def _close_overlap(p: np.ndarray, band: float, R: float) -> np.ndarray | None:
    """Cut a loop whose end runs on along its own start to a simple ring (None: not so).

    Two directions traced from one seed on a closed curve can both run past each other
    before they stop, and a chain of joined pieces can end alongside its own start: the
    end then lies within the noise band of the curve's first stretch, heading the same
    way. The doubled head (up to the point beside the end) goes and the rest closes.
    Tried for both ends.
    """
    import shapely

    if len(p) < 6:
        return None
    seg = np.hypot(*np.diff(p, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    L = float(arc[-1])
    if L < 6.0 * R:
        return None
    for q in (p, p[::-1]):
        a = arc if q is p else L - arc[::-1]
        head = int(np.searchsorted(a, L - 3.0 * R))  # the end's own last 3 R excluded
        if head < 2:
            continue
        x, dx = q[-1], q[-1] - q[-2]
        h = q[: head + 1]
        ab = h[1:] - h[:-1]
        L2 = np.einsum("ij,ij->i", ab, ab)
        t = np.clip(np.einsum("ij,ij->i", x - h[:-1], ab) / np.where(L2 > 0, L2, 1.0), 0, 1)
        d = np.hypot(*(h[:-1] + t[:, None] * ab - x).T)
        k = int(np.argmin(d))
        if d[k] > band or float(_unit(dx) @ _unit(ab[k])) < 0.7:
            continue
        ring = q[k + 1 :]
        if len(ring) >= 3 and shapely.LinearRing(ring).is_simple:
            return ring
    return None


def _shrink(br: np.ndarray) -> np.ndarray:
    """Return the bridge less a hair at each end (its end points touch the joined curves)."""
    d = br[-1] - br[0]
    return np.vstack([br[0] + 1e-6 * d, br[-1] - 1e-6 * d])


def _best_bridge(e, f, X, T, spacing, lens, R, sup, tn, opened, index):
    """Cheapest feasible bridge between ends e and f: (cost, kind, vertices, cuts) or None."""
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
    best = None
    for kind, br, ka, kb in _bridges(qa, ta, qb, tb, R, sup.band, tn):
        seg = np.diff(br, axis=0)
        L = float(np.hypot(*seg.T).sum())
        if L <= 0:
            continue
        # turning where the bridge leaves and enters: a corner bridge leaves along the
        # tangents by construction; the others must not turn more than a curve can
        t0, t1 = _unit(seg[0]), _unit(seg[-1])
        turn_a, turn_b = _turn(ta, t0), _turn(-tb, t1)
        if kind != "corner" and max(turn_a, turn_b) > math.radians(tn.max_end_turn_deg):
            continue
        gap_len = sup.unsupported(br, 0.5 * min(sp, tol), tol, R)
        if gap_len > tn.max_gap * sp:
            continue
        if _hits(br, i, j, ka, kb, e, f, opened, index):
            continue
        cost = L / sp + tn.turn_cost * (turn_a + turn_b) + tn.gap_cost * gap_len / sp
        if best is None or cost < best[0]:
            best = (cost, kind, br, ka, kb)
    return best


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


def _assemble(
    opened: list[np.ndarray],
    partner: np.ndarray,
    bridge_of: dict[tuple[int, int], np.ndarray],
    done: list[Curve],
) -> list[np.ndarray]:
    """Walk the chains of curves and bridges; closed chains go to ``done``."""
    m = len(opened)
    seen = np.zeros(m, dtype=bool)
    out: list[np.ndarray] = []

    def walk(e0: int) -> tuple[np.ndarray, bool]:
        pieces: list[np.ndarray] = []
        e = e0
        while True:
            i = e // 2
            seen[i] = True
            p = opened[i] if e % 2 == 0 else opened[i][::-1]
            pieces.append(p)
            far = e ^ 1  # the other end of curve i
            nxt = int(partner[far])
            if nxt < 0:
                return np.vstack(pieces), False
            pieces.append(bridge_of[(far, nxt)][1:-1])
            if nxt == e0:
                return np.vstack(pieces), True
            e = nxt

    for i in range(m):  # open chains start at an end without a partner
        for e in (2 * i, 2 * i + 1):
            if not seen[i] and partner[e] < 0:
                p, _ = walk(e)
                out.append(p)
    for i in range(m):  # the rest are loops
        if not seen[i]:
            p, _ = walk(2 * i)
            done.append((p, True))
    return out


def _trim_hooks(p: np.ndarray, R: float) -> np.ndarray | None:
    """Cut the fewest end vertices (within R of arc each) that let the curve close simply.

    A trace's last steps can curl past the other end (a dead end's vertex placed at the
    support's far point, a tangent turned by the last support), so the chord between
    the ends crosses the curve near them; cutting the curl makes the ring simple.
    """
    import shapely

    seg = np.hypot(*np.diff(p, axis=0).T)
    head = int(np.searchsorted(np.cumsum(seg), R)) + 1
    tail = int(np.searchsorted(np.cumsum(seg[::-1]), R)) + 1
    for total in range(1, head + tail + 1):
        for a in range(max(0, total - tail), min(head, total) + 1):
            b = total - a
            q = p[a : len(p) - b]
            if len(q) >= 4 and shapely.LinearRing(q).is_simple:
                return q
    return None


def _is_sliver(p: np.ndarray, band: float) -> bool:
    """Whether a closed ring is thinner than the noise band or its own steps.

    Its mean width 2A/L (the radius, for a circle) is compared with the noise band and
    with its median edge: a loop of the sample is wider than both (the tracer steps
    half a support, and loops tighter than a support are fitted, not traced); a
    thinner ring is one stretch traced there and back (two directions from a seed, a
    retrace closed on itself).
    """
    import shapely

    from ..contour import signed_area

    L = polyline_length(p, closed=True)
    if L <= 0 or len(p) < 3 or not shapely.LinearRing(p).is_simple:
        return False  # a self-crossing ring's signed area says nothing of its width
    step = float(np.median(np.hypot(*np.diff(np.vstack([p, p[:1]]), axis=0).T)))
    return 2.0 * abs(signed_area(p)) / L < max(band, step)


def _sliver_side(p: np.ndarray) -> np.ndarray:
    """One side of a sliver ring, from one tip to the other (the stretch it doubles)."""
    from scipy.spatial.distance import pdist, squareform

    q = p[:: max(1, len(p) // 200)] if len(p) > 200 else p
    d = squareform(pdist(q))
    i, j = np.unravel_index(int(np.argmax(d)), d.shape)
    a = int(np.argmin(np.hypot(*(p - q[i]).T)))
    b = int(np.argmin(np.hypot(*(p - q[j]).T)))
    a, b = min(a, b), max(a, b)
    one, other = p[a : b + 1], np.vstack([p[b:], p[: a + 1]])
    return (
        one if polyline_length(one, closed=False) >= polyline_length(other, closed=False) else other
    )


def _self_close_reason(
    p: np.ndarray, k: int, geoms: list, R: float, band: float, tn: Tuning
) -> str | None:
    """Why curve p cannot be closed by a chord between its ends (None: it can)."""
    import shapely

    if len(p) < 3 or polyline_length(p, closed=False) < tn.min_loop_length * R:
        return "too_short"
    ring = shapely.LinearRing(p)
    if not ring.is_simple:
        return "not_simple"
    if _is_sliver(p, band):
        return "sliver"
    chord = shapely.LineString(_shrink(np.vstack([p[-1], p[0]])))
    for m, g in enumerate(geoms):
        if m != k and g.intersects(chord):
            return "crosses"
    return None


def _ellipse(sub: np.ndarray, noise: float, tn: Tuning) -> np.ndarray | None:
    """Fit a closed 24-gon on the ellipse through a small cluster (None: a stroke, not a loop).

    Three candidates, and the one nearest the points (median distance) wins: the direct
    least-squares ellipse of scikit-image's EllipseModel (Halir and Flusser), the
    least-squares circle of its CircleModel (steadier on a few noisy points of a round
    section), and the ellipse of the cluster's moments (an ellipse of semi-axes a ≥ b
    sampled evenly, with noise of half-width w, has covariance eigenvalues a²/2 + w²/3
    and b²/2 + w²/3). The fits use where the points are, the moments also how they are
    spread along the loop, which random positions make uneven. The cluster is centred
    and scaled first, so the fits are scale-invariant.
    """
    import shapely

    ctr = sub.mean(axis=0)
    d = sub - ctr
    lam, vec = np.linalg.eigh(d.T @ d / len(sub))  # ascending: minor axis first
    ab = np.sqrt(np.maximum(2.0 * (lam - noise * noise / 3.0), 0.0))
    if ab[1] <= 0 or ab[0] < tn.small_min_aspect * ab[1]:
        return None
    th = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    scale = float(ab[1])
    x = d / scale
    ref = ab / scale
    cands = [np.cos(th)[:, None] * ref[1] * vec[:, 1] + np.sin(th)[:, None] * ref[0] * vec[:, 0]]
    for fit in (_fit_ellipse, _fit_circle):
        c = fit(x, th)
        # a fit far from the moments' size or centre is a degenerate conic, not a loop
        if c is not None:
            r = np.hypot(*(c - c.mean(axis=0)).T)
            if (
                np.hypot(*c.mean(axis=0)) <= 0.5
                and 0.5 * ref[0] <= r.min()
                and r.max() <= 2.0 * ref[1]
            ):
                cands.append(c)
    pts = shapely.points(x)
    err = [float(np.median(shapely.distance(pts, shapely.LinearRing(c)))) for c in cands]
    return ctr + scale * cands[int(np.argmin(err))]


def _fit_ellipse(x: np.ndarray, th: np.ndarray) -> np.ndarray | None:
    """Direct least-squares ellipse through x, as a polygon at angles th (None: failed)."""
    from skimage.measure import EllipseModel

    if hasattr(EllipseModel, "from_estimate"):
        model = EllipseModel.from_estimate(x)
        if not model:
            return None
        (xc, yc), (a, b), theta = model.center, model.axis_lengths, model.theta
    else:  # scikit-image < 0.26
        model = EllipseModel()
        if not model.estimate(x):
            return None
        xc, yc, a, b, theta = model.params
    vals = np.array([xc, yc, a, b, theta], dtype=np.float64)
    if not np.all(np.isfinite(vals)):
        return None
    c, s = np.cos(vals[4]), np.sin(vals[4])
    loc = np.column_stack([vals[2] * np.cos(th), vals[3] * np.sin(th)])
    return vals[:2] + loc @ np.array([[c, s], [-s, c]])


def _fit_circle(x: np.ndarray, th: np.ndarray) -> np.ndarray | None:
    """Least-squares circle through x, as a polygon at angles th (None: failed)."""
    from skimage.measure import CircleModel

    if hasattr(CircleModel, "from_estimate"):
        model = CircleModel.from_estimate(x)
        if not model:
            return None
        (xc, yc), r = model.center, model.radius
    else:  # scikit-image < 0.26
        model = CircleModel()
        if not model.estimate(x):
            return None
        xc, yc, r = model.params
    vals = np.array([xc, yc, r], dtype=np.float64)
    if not np.all(np.isfinite(vals)) or vals[2] <= 0:
        return None
    return vals[:2] + vals[2] * np.column_stack([np.cos(th), np.sin(th)])


def fit_small_sections(
    curves: list[Curve],
    points: np.ndarray,
    *,
    radius: float,
    noise: float,
    band: float | None = None,
    tuning: Tuning | None = None,
) -> tuple[list[Curve], int]:
    """Give each compact cluster of points a small closed contour: the ellipse of its PCA.

    A cluster is a connected component of the points at linking distance R. One whose
    extent (largest distance from its centroid) is at most ``small_extent`` R is too
    small for a support to trace well: a support of radius R on a loop of radius r ≲ 2R
    cuts its bends by R²/(6r) and may not close at all. Its points' covariance has
    eigenvalues λ1 ≥ λ2, and points spread evenly over an ellipse of semi-axes a ≥ b
    with noise of half-width w have λ1 = a²/2 + w²/3 (likewise b), so the contour is the
    ellipse with a = √(2 (λ1 − w²/3)), sampled by 24 vertices. It replaces whatever
    curves the trace made of the cluster. A cluster thinner than ``small_min_aspect`` (a
    short stroke of points, not a section) or with fewer than ``small_min_points``
    points is left as it is.

    With ``band`` given, compact rings of the points that no curve explains (loops
    tighter than the support) also get their ellipse, clear of the other curves.

    Parameters
    ----------
    curves : list of (ndarray, bool)
    points : ndarray of shape (N, 2)
    radius, noise : float
        Support radius and noise half-width (input units).
    band : float, optional
        Half-width of the noise band (input units); enables the unexplained rings.
    tuning : Tuning, optional

    Returns
    -------
    curves : list of (ndarray, bool)
    added : int
        Number of ellipses fitted.

    Examples
    --------
    >>> t = np.random.default_rng(0).uniform(0, 2 * np.pi, 30)
    >>> dot = np.column_stack([np.cos(t), np.sin(t)]) * 2.0
    >>> out, n = fit_small_sections([], dot, radius=2.0, noise=0.0)
    >>> n, out[0][1], bool(np.abs(np.hypot(*out[0][0].T) - 2).max() < 0.25)
    (1, True, True)
    """
    import shapely
    from scipy.sparse.csgraph import connected_components

    tn = tuning or Tuning()
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) < tn.small_min_points:
        return curves, 0
    R = float(radius)
    tree = cKDTree(pts)
    # linked at one support: the gaps of a few dozen points at random positions (under
    # heavy noise too) do not split a section; sections closer than R are beyond what
    # the support can tell apart anyway
    graph = tree.sparse_distance_matrix(tree, R, output_type="coo_matrix")
    ncomp, lab = connected_components(graph, directed=False)
    sizes = np.bincount(lab, minlength=ncomp)
    out = list(curves)
    added = 0
    for c in np.flatnonzero(sizes >= tn.small_min_points).tolist():
        sub = pts[lab == c]
        ctr = sub.mean(axis=0)
        d = sub - ctr
        if float(np.hypot(*d.T).max()) > tn.small_extent * R:
            continue
        ell = _ellipse(sub, noise, tn)
        if ell is None:
            continue
        hull = shapely.MultiPoint(sub).convex_hull.buffer(R)
        keep, clash = [], False
        for p, cl in out:
            g = shapely.LinearRing(p) if cl and len(p) >= 3 else shapely.LineString(p)
            if hull.covers(g):
                continue  # the trace's own attempt at this cluster
            if g.intersects(shapely.Polygon(ell)):
                clash = True  # another curve runs through: not an isolated section
                break
            keep.append((p, cl))
        if clash:
            continue
        out = [*keep, (ell, True)]
        added += 1
    if band is not None and out:
        out, n_loops = _unexplained_loops(out, pts, R, band, noise, tn)
        added += n_loops
    return out, added


def _unexplained_loops(
    curves: list[Curve], pts: np.ndarray, R: float, band: float, noise: float, tn: Tuning
) -> tuple[list[Curve], int]:
    """Fit a loop to each compact ring of points that no curve explains.

    A loop tighter than the support (the inner loop of a limaçon under heavy noise: the
    support must be wider than the noise band, and the band nearly fills the loop) is
    never seeded, so its points stay unexplained beside the curve it touches. A compact
    cluster of them (extent ≤ ``small_extent`` R, at least ``small_min_points``) that
    lies on an ellipse (median residual within the band, points all round it:
    ``small_min_sectors`` of 12 sectors) gets that ellipse, kept clear of the other
    curves by a quarter of the band; it must keep most of its area (``small_keep``).
    """
    import shapely
    from scipy.sparse.csgraph import connected_components

    free = ~near_curves(pts, curves, within=band, step=0.5 * band)
    q = pts[free]
    if len(q) < tn.small_min_points:
        return curves, 0
    tree = cKDTree(q)
    graph = tree.sparse_distance_matrix(tree, 0.5 * R, output_type="coo_matrix")
    ncomp, lab = connected_components(graph, directed=False)
    sizes = np.bincount(lab, minlength=ncomp)
    out = list(curves)
    added = 0
    for c in np.flatnonzero(sizes >= tn.small_min_points).tolist():
        sub = q[lab == c]
        ctr = sub.mean(axis=0)
        if float(np.hypot(*(sub - ctr).T).max()) > tn.small_extent * R:
            continue
        ell = _ellipse(sub, noise, tn)
        if ell is None:
            continue
        poly = shapely.Polygon(ell)
        # a ring, not a scatter: points near the ellipse, all round it
        ring = shapely.LinearRing(ell)
        resid = shapely.distance(shapely.points(sub), ring)
        ang = np.arctan2(*(sub - np.asarray(poly.centroid.coords[0])).T[::-1])
        sectors = np.unique(np.floor((ang + np.pi) / (2 * np.pi) * 12).astype(int) % 12)
        if float(np.median(resid)) > band or len(sectors) < tn.small_min_sectors:
            continue
        others = [
            shapely.LinearRing(p) if cl and len(p) >= 3 else shapely.LineString(p) for p, cl in out
        ]
        clear = poly.difference(shapely.union_all(others).buffer(0.25 * band))
        parts = [g for g in getattr(clear, "geoms", [clear]) if g.geom_type == "Polygon"]
        if not parts:
            continue
        big = max(parts, key=lambda g: g.area)
        if big.area < tn.small_keep * poly.area:
            continue
        rim = np.asarray(big.exterior.coords)[:-1]
        out.append((rim, True))
        added += 1
    return out, added

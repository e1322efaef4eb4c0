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
:class:`~ellipca_cli.params.Tuning`. The pairing is greedy over all ends of the slice:
feasible pairs are taken cheapest first, each end once, and a pair that would cross a
bridge already taken is skipped. That is not an exact minimum-cost matching; the
bridges' feasibility rules do most of the work of keeping wrong pairs out.

When the slice belongs to a stack of closed sections (``closed=True``) every curve must
close: an open curve whose ends found no partner is closed on itself by a chord when
the resulting ring is simple and crosses nothing; one that still cannot close is
reported with where its ends are and why (:class:`OpenEnd`).

The bridges themselves (shapes, support, cost) are in
:mod:`~ellipca_cli.topology.bridges`; sections too small to trace in
:mod:`~ellipca_cli.topology.sections`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..contour import polyline_length
from ..params import Tuning
from .bridges import BridgeSupport, _open_line, _shrink, best_bridge, end_frame
from .curves import Curve, _unit

__all__ = ["ClosureResult", "OpenEnd", "close_curves", "force_close"]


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
    forced : bool
        The curve was then closed by force (:func:`force_close`, the last resort of a
        slice that must close): its contour is the largest simple region the curve
        and its chord bound, not a bridge the sample supports.
    """

    start: tuple[float, float]
    end: tuple[float, float]
    reason: str
    forced: bool = False


@dataclass(frozen=True, eq=False)
class ClosureResult:
    """Curves after closure, and what was done.

    Attributes
    ----------
    curves : list of (ndarray, bool)
    bridges : list of ndarray of shape (K, 2)
        Every bridge drawn, from one end to the other (end points included).
    kinds : dict of str to int
        How many bridges of each kind (``overlap``: loop ends trimmed where they run
        along each other; ``corner``, ``smooth``, ``chord``; ``self``: a forced chord).
    unclosed : list of OpenEnd
        Curves left open although closure was requested.
    """

    curves: list[Curve]
    bridges: list[np.ndarray]
    kinds: dict[str, int]
    unclosed: list[OpenEnd]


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
    sup = BridgeSupport(pts, band, delta, curves, radius=R)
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
    kinds = {"overlap": 0, "corner": 0, "smooth": 0, "chord": 0, "path": 0, "self": 0}
    opened = _overlaps(opened, done, band, R, kinds, tn)
    m = len(opened)
    if m:
        # end e: curve e // 2, its start (e even) or its end (e odd)
        frames = [end_frame(opened[e // 2], e % 2 == 0, tn.tangent_reach * R) for e in range(2 * m)]
        X = np.array([f[0] for f in frames])
        T = np.array([f[1] for f in frames])
        lens = np.array([polyline_length(p, closed=False) for p in opened])
        # the support at each end: the tracer's own there, read off its step (λ = R/2
        # per vertex), where that is at least twice the slice's R (set by the densest
        # part of the slice: near-duplicate clusters of a mesh's vertices beside sparse
        # edges); the spacing there is then at least that support's share (R = 5 δ)
        own = np.array([_end_step(opened[e // 2], e % 2 == 0) / tn.end_step for e in range(2 * m)])
        Rend = np.where(own >= tn.end_support_ratio * R, own, R)
        spacing = np.array([sup.spacing(X[e], T[e], Rend[e]) for e in range(2 * m)])
        spacing = np.maximum(spacing, np.where(Rend > R, Rend / tn.end_radius, 0.0))
        reach = float(np.max(tn.max_gap * spacing + tn.corner_reach * Rend))
        geoms = [shapely.LineString(p) for p in opened] + [
            shapely.LinearRing(p) if len(p) >= 3 else shapely.LineString(p) for p, _ in done
        ]
        index = shapely.STRtree(geoms)
        cand = []
        for e, f in cKDTree(X).query_pairs(reach, output_type="ndarray").tolist():
            i, j = e // 2, f // 2
            if i == j and len(opened[i]) < 3:
                continue
            Rp = float(max(Rend[e], Rend[f]))
            best = best_bridge(
                e, f, X, T, spacing, lens, Rp, sup, tn, opened, index, last_resort=closed
            )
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
            g = _open_line(br)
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
        opened = _overlaps(opened, done, band, R, kinds, tn)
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
                if q is None:
                    # the ends may run along each other for more than one support (a
                    # sparse stretch traced past where the loop began, with steps of
                    # the support there): cut a doubled stretch of up to the overlap
                    # reach, each cut vertex within the end's own support of the rest
                    Rloc = max(R, *(_end_step(p, s) / tn.end_step for s in (True, False)))
                    q = _trim_hooks(p, tn.overlap_reach * Rloc, near=Rloc)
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


def _end_step(p: np.ndarray, at_start: bool, k: int = 4) -> float:
    """Median length of the last k segments of p towards one end (the tracer's step).

    0 for a curve of fewer than k segments: too few steps to say what its support was.
    """
    if len(p) < k + 1:
        return 0.0
    q = p[: k + 1] if at_start else p[-(k + 1) :]
    return float(np.median(np.hypot(*np.diff(q, axis=0).T)))


def _overlaps(opened, done, band, R, kinds, tn: Tuning) -> list[np.ndarray]:
    """Close the curves whose ends overlap (into ``done``); return the others."""
    import shapely

    rest = []
    lines = [shapely.LineString(q) if len(q) >= 2 else None for q in opened]
    lines += [
        shapely.LinearRing(q) if c and len(q) >= 3 else shapely.LineString(q)
        for q, c in done
        if len(q) >= 2
    ]
    for i, p in enumerate(opened):
        others = [g for j, g in enumerate(lines) if j != i and g is not None]
        ring = _close_overlap(p, band, R, others, tn.overlap_twin)
        if ring is None:
            rest.append(p)
        else:
            done.append((ring, True))
            kinds["overlap"] += 1
    return rest


def _close_overlap(
    p: np.ndarray, band: float, R: float, others: list | None = None, twin: float = 2.0
) -> np.ndarray | None:
    """Cut a loop whose end runs on along its own start to a simple ring (None: not so).

    Two directions traced from one seed on a closed curve can both run past each other
    before they stop, and a chain of joined pieces can end alongside its own start: the
    end then lies within the noise band of the curve's first stretch, heading the same
    way. The doubled head (up to the point beside the end) goes and the rest closes,
    provided every vertex of the head lies within R of that ring, or within ``twin``
    noise bands of ``others`` (the other curves, shapely geometries): it was traced
    twice. A head that
    leaves them is part of the boundary, such as the walls of a slot whose mouth the
    end ran across. Tried for both ends.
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
        if len(ring) < 3 or not shapely.LinearRing(ring).is_simple:
            continue
        # the head cut is a stretch traced twice: every vertex of it lies beside the
        # ring (within a support) or along another curve (within its noise), not the
        # walls of a slot the end ran across, which no other curve traces
        cut = shapely.points(q[: k + 1])
        far = shapely.distance(cut, shapely.LinearRing(ring)) > R
        if far.any():
            if not others:
                continue
            d_other = np.min(np.stack([shapely.distance(cut[far], g) for g in others]), axis=0)
            if np.any(d_other > twin * band):
                continue
        return ring
    return None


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


def _trim_hooks(p: np.ndarray, R: float, *, near: float | None = None) -> np.ndarray | None:
    """Cut the fewest end vertices (within R of arc each) that let the curve close simply.

    A trace's last steps can curl past the other end (a dead end's vertex placed at the
    support's far point, a tangent turned by the last support), so the chord between
    the ends crosses the curve near them; cutting the curl makes the ring simple. With
    ``near``, every vertex cut must lie within ``near`` of the rest of the curve: the
    cut is a stretch traced twice, not a part of the loop.
    """
    import shapely

    seg = np.hypot(*np.diff(p, axis=0).T)
    head = int(np.searchsorted(np.cumsum(seg), R)) + 1
    tail = int(np.searchsorted(np.cumsum(seg[::-1]), R)) + 1
    for total in range(1, head + tail + 1):
        for a in range(max(0, total - tail), min(head, total) + 1):
            b = total - a
            q = p[a : len(p) - b]
            if len(q) < 4 or not shapely.LinearRing(q).is_simple:
                continue
            if near is not None:
                cut = np.vstack([p[:a], p[len(p) - b :]])
                if np.any(shapely.distance(shapely.points(cut), shapely.LineString(q)) > near):
                    continue
            return q
    return None


def _is_sliver(p: np.ndarray, band: float) -> bool:
    """Whether a closed ring is thinner than the noise band or half its own steps.

    Its mean width 2A/L (the radius, for a circle) is compared with the noise band and
    with half its median edge: a loop of the sample is wider than both (the tracer
    steps half a support, and loops tighter than a support are fitted, not traced); a
    thinner ring is one stretch traced there and back (two directions from a seed, a
    retrace closed on itself). Half the edge, not the whole: a thin section traced
    with steps grown in a sparse stretch (a label volume's vertex lattice) is as wide
    as a step or less and still a loop.
    """
    import shapely

    from ..contour import signed_area

    L = polyline_length(p, closed=True)
    if L <= 0 or len(p) < 3 or not shapely.LinearRing(p).is_simple:
        return False  # a self-crossing ring's signed area says nothing of its width
    step = float(np.median(np.hypot(*np.diff(np.vstack([p, p[:1]]), axis=0).T)))
    return 2.0 * abs(signed_area(p)) / L < max(band, 0.5 * step)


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


def force_close(
    curves: list[Curve], *, radius: float, band: float, tuning: Tuning | None = None
) -> tuple[list[Curve], list[int]]:
    """Close each open curve as the largest simple region it bounds with its chord.

    The last resort of a slice that must close, where :func:`close_curves` could not
    (the chord crosses the curve, or another curve): a curve that nearly comes round
    (its chord at most ``self_gap_fraction`` of its length, as for any curve whose
    ends may pair) and its chord make a polygon that crosses itself; of the simple
    regions it falls into (shapely's ``make_valid``) the largest is kept, its outline
    the contour, when that outline touches no other curve, keeps the curve but the
    hooks at its ends (``force_keep`` of the vertices farther than R, or the chord if
    longer, along it from both ends lie within the band of the outline: a spiral's
    inner turn is not dropped), and is a
    section (at least ``min_loop_length`` R round, not a sliver: a stretch traced
    there and back stays open). The chord is a guess, not a bridge the sample
    supports: the caller reports every curve closed this way. A curve that does not
    come round (a zig-zag, an arc) is left open.

    Parameters
    ----------
    curves : list of (ndarray of shape (M, 2), bool)
    radius, band : float
        Support radius R and the noise band (input units).
    tuning : Tuning, optional

    Returns
    -------
    curves : list of (ndarray, bool)
        The same list, the open curves that could be closed replaced in place.
    forced : list of int
        Their indices.

    Examples
    --------
    A curve whose ends hook past each other (the chord crosses it):

    >>> import shapely
    >>> p = np.array([[0.0, 0], [10, 0], [10, 10], [0, 10], [0, 2], [3, -1]])
    >>> out, k = force_close([(p, False)], radius=1.0, band=0.2)
    >>> k, out[0][1], round(abs(shapely.Polygon(out[0][0]).area))
    ([0], True, 98)
    """
    import shapely

    tn = tuning or Tuning()
    out = list(curves)
    forced: list[int] = []
    for k, (p, c) in enumerate(curves):
        if c or len(p) < 3:
            continue
        chord = float(np.hypot(*(p[-1] - p[0])))
        if chord > tn.self_gap_fraction * polyline_length(p, closed=False):
            continue
        poly = shapely.make_valid(shapely.Polygon(p))
        parts = [g for g in shapely.get_parts(poly) if g.geom_type == "Polygon" and g.area > 0]
        if not parts:
            continue
        ring = np.asarray(max(parts, key=lambda g: g.area).exterior.coords)[:-1]
        g = shapely.LinearRing(ring)
        if polyline_length(ring, closed=True) < tn.min_loop_length * radius or _is_sliver(
            ring, band
        ):
            continue
        seg = np.hypot(*np.diff(p, axis=0).T)
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        hook = max(radius, chord)  # the ends may hook past each other by the chord
        body = p[(arc > hook) & (arc < arc[-1] - hook)]
        kept = shapely.distance(g, shapely.points(body)) <= band if len(body) else np.ones(1)
        if float(np.mean(kept)) < tn.force_keep:
            continue  # more of the curve than its hooks would go
        if any(
            g.intersects(shapely.LinearRing(q) if cq else shapely.LineString(q))
            for j, (q, cq) in enumerate(out)
            if j != k and len(q) >= (3 if cq else 2)
        ):
            continue
        out[k] = (np.ascontiguousarray(ring, dtype=np.float64), True)
        forced.append(k)
    return out, forced

"""Tees: the two walls of a narrow slot that end on the edge traced across its mouth.

The tracer of an outline runs straight across the mouth of a slot narrower than its
support (the far side is in reach, as it is across a random gap of the sample), and
the slot's walls, traced on their own, end at that edge: each wall meets it in a tee,
with the empty mouth between the two tees. The edge's stretch across the mouth is
bare: no sample point lies within the noise (half the band) of it.

Where two free ends head into the same curve (within ``tee_reach`` supports ahead, at
more than ``tee_min_deg`` to it), from the same side, at two points at most
``tee_mouth`` supports apart along it, and the curve's stretch between the two points
(less a band at each end, where the walls' own points lie) is bare (``tee_bare`` of it
farther than the noise from every point), the stretch is cut
out and each wall is joined to the edge on its side: the outline runs down one wall,
round the slot and up the other. A wall that ran a little past the edge is cut back to
it. Every mouth of one curve is cut at once.

A random gap of the sample that happens to lie between two walls meeting an edge from
the same side is this picture too; two walls a few noise widths apart ending on an
edge from one side, with the edge unsampled between them, are a slot's mouth in every
sample we know of. On a fully sampled edge (random positions, spacing δ), with two walls
ending a noise width below it, 3 of 20 seeds read a stretch between them as bare. A
mouth whose joins (the only new segments) would cross a curve is not cut.

Cost: O(E log M) ray queries for the E free ends against the M curves (shapely
STRtrees), the walls paired as neighbours along each curve (O(E log E)), repeated once
per curve that has mouths.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial import cKDTree

from ..params import Tuning
from .bridges import end_frame
from .closure import _assemble
from .curves import Curve, _drop_close_duplicates

__all__ = ["join_tees"]


def join_tees(
    curves: list[Curve],
    points: np.ndarray,
    *,
    radius: float,
    band: float,
    tuning: Tuning | None = None,
) -> tuple[list[Curve], int]:
    """Join the walls of slots traced across their mouths (module docstring).

    Parameters
    ----------
    curves : list of (ndarray of shape (M, 2), bool)
        Working curves and their closed flags.
    points : ndarray of shape (N, 2)
        The slice's sample.
    radius, band : float
        Support radius R and the noise band (input units).
    tuning : Tuning, optional

    Returns
    -------
    curves : list of (ndarray, bool)
    count : int
        How many mouths were cut out.

    Examples
    --------
    A square outline traced across the mouth of a slot in its top edge, and the slot
    (its two walls and its bottom) traced as one open curve ending below that edge:

    >>> t = np.linspace(0, 1, 81)[:, None]
    >>> sq = np.array([[0.0, 0], [20, 0], [20, 20], [0, 20]])
    >>> slot = np.array([[9.0, 19.2], [9, 8], [11, 8], [11, 19.2]])
    >>> pts = np.vstack([a + t * (b - a) for a, b in zip(sq, np.roll(sq, -1, 0))])
    >>> pts = pts[~((pts[:, 1] == 20) & (pts[:, 0] > 9.2) & (pts[:, 0] < 10.8))]
    >>> pts = np.vstack([pts] + [a + t * (b - a) for a, b in zip(slot[:-1], slot[1:])])
    >>> out, n = join_tees([(sq, True), (slot, False)], pts, radius=2.0, band=0.3)
    >>> n, [(len(p), c) for p, c in out]
    (1, [(10, True)])
    """
    tn = tuning or Tuning()
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 3 or not any(not c for _, c in curves):
        return curves, 0
    tree = cKDTree(pts)
    count = 0
    refused: set[tuple] = set()  # mouths (by their tee points) whose joins would cross
    for _ in range(2 * len(curves) + 1):
        cands = [c for c in _candidates(curves, tree, radius, band, tn) if _key(c) not in refused]
        if not cands:
            break
        # every mouth of the curve with the narrowest one, cut at once (a comb's edge
        # has one per slot); a mouth whose new joins would cross a curve is left, and
        # the other curves' mouths are still cut
        m = cands[0][1]
        group = _disjoint([c for c in cands if c[1] == m])
        out = None
        while group:
            out, bad = _cut(curves, m, group, radius)
            if bad is None:
                break
            refused.add(_key(group[bad]))
            group = [c for k, c in enumerate(group) if k != bad]
            out = None
        if out is not None:
            curves = out
            count += len(group)
    return curves, count


def _key(cand: tuple) -> tuple:
    """Return a mouth's identity across rounds: its two tee points (curves renumber)."""
    return tuple(np.round(np.concatenate([cand[6][0], cand[7][0]]), 9).tolist())


def _candidates(curves, tree, R, band, tn: Tuning) -> list[tuple]:
    """Pairs of free ends that meet one curve across a bare stretch, narrowest first.

    Each is ``(width, curve, lo, hi, (wall curve, at_start) at lo, ... at hi, (tee
    point, wall tangent) at lo, ... at hi)``; lo < hi are arc positions along the
    curve (hi past its length for a mouth across a ring's start).
    """
    import shapely

    lines = [
        shapely.LineString(np.vstack([p, p[:1]]) if c else p) if len(p) >= 2 else None
        for p, c in curves
    ]
    valid = [k for k, g in enumerate(lines) if g is not None]
    if not valid:
        return []
    index = shapely.STRtree([lines[k] for k in valid])
    reach = tn.tee_reach * R
    cos_min = np.cos(np.radians(90.0 - tn.tee_min_deg))
    hits = []  # (curve, arc position, wall curve, at_start, side, tee point, wall tangent)
    for k, (p, c) in enumerate(curves):
        if c or len(p) < 2:
            continue
        length = lines[k].length
        for at_start in (True, False):
            e, t = end_frame(p, at_start, R)
            # from half a support behind the end: it may have run a little past the edge
            ray = shapely.LineString([e - tn.tee_back * R * t, e + reach * t])
            best = None
            for j in index.query(ray, predicate="intersects").tolist():
                m = valid[j]
                x = shapely.intersection(lines[m], ray)
                for q in shapely.get_parts(shapely.get_parts(x)):
                    if q.geom_type != "Point":
                        continue
                    s = lines[m].project(q)
                    if m == k and min(s, length - s) < tn.tee_own * R:
                        continue  # the end's own curve, near the end
                    xy = np.asarray(q.coords[0])
                    d = float((xy - e) @ t)
                    if best is None or abs(d) < abs(best[0]):
                        best = (d, m, s, xy)
            if best is None:
                continue
            _, m, s, xy = best
            tc = _tangent(lines[m], curves[m][1], s, R)
            if abs(float(t @ tc)) > cos_min:
                continue  # along the curve, not into it
            # the side the wall comes from (its end may have run a little past the edge)
            side = float(np.sign(-tc[0] * t[1] + tc[1] * t[0]))
            hits.append((m, s, k, at_start, side, xy, t))
    # a slot's two walls are neighbours along the edge, on the same side of it
    groups: dict[tuple[int, float], list[tuple]] = {}
    for h in hits:
        groups.setdefault((h[0], h[4]), []).append(h)
    out = []
    for (m, _), hs in groups.items():
        hs.sort(key=lambda h: h[1])
        L = lines[m].length
        pairs = [(a, b, a[1], b[1]) for a, b in itertools.pairwise(hs)]
        if curves[m][1] and len(hs) >= 2:
            # on a ring, the last and the first are neighbours across its start
            a, b = hs[-1], hs[0]
            if len(hs) == 2:
                pairs = [pairs[0] if hs[1][1] - hs[0][1] <= L / 2 else (a, b, a[1], b[1] + L)]
            else:
                pairs.append((a, b, a[1], b[1] + L))
        for first, second, lo, hi in pairs:
            width = hi - lo
            if width > tn.tee_mouth * R or width <= 0:
                continue
            if not _bare(lines[m], curves[m][1], lo, hi, tree, band, tn.tee_bare):
                continue
            out.append((width, m, lo, hi, first[2:4], second[2:4], first[5:7], second[5:7]))
    out.sort(key=lambda r: (r[0], r[1], r[2]))
    return out


def _disjoint(cands: list[tuple]) -> list[tuple]:
    """Mouths of one curve, narrowest first, that share no wall end and do not overlap."""
    used: set = set()
    keep: list[tuple] = []
    for c in cands:
        ends = {c[4], c[5]}
        if ends & used or any(c[2] < k[3] and k[2] < c[3] for k in keep):
            continue
        used |= ends
        keep.append(c)
    return sorted(keep, key=lambda c: c[2])


def _tangent(line, closed: bool, s: float, R: float) -> np.ndarray:
    """Return the unit tangent of a curve at arc position s (the chord over ±R/2)."""
    L = line.length
    if closed:
        a = np.asarray(line.interpolate((s - 0.5 * R) % L).coords[0])
        b = np.asarray(line.interpolate((s + 0.5 * R) % L).coords[0])
    else:
        a = np.asarray(line.interpolate(max(s - 0.5 * R, 0.0)).coords[0])
        b = np.asarray(line.interpolate(min(s + 0.5 * R, L)).coords[0])
    d = b - a
    n = float(np.hypot(*d))
    return d / n if n > 0 else np.array([1.0, 0.0])


def _bare(line, closed: bool, lo: float, hi: float, tree, band: float, share: float) -> bool:
    """Whether the stretch [lo, hi] of the line is bare: no point within the noise of it.

    The noise is half the band; bare are ``share`` of evenly spaced places along it. A
    band's width at each end is left out: the walls' own points lie within the noise of
    the walls' lines there.
    """
    h = 0.5 * band
    a, b = lo + band, hi - band
    if b <= a:
        return False
    L = line.length
    s = np.linspace(a, b, max(2, int(np.ceil((b - a) / (0.5 * h))) + 1))
    q = np.array([line.interpolate(x % L if closed else x).coords[0] for x in s])
    dist, _ = tree.query(q, k=1)
    return bool(np.mean(dist > h) >= share)


def _sub(p: np.ndarray, closed: bool, a: float, b: float) -> np.ndarray:
    """Return the stretch between arc positions a < b (b may pass a ring's start)."""
    q = np.vstack([p, p[:1]]) if closed else p
    S = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(q, axis=0).T))])
    L = S[-1]
    if closed:
        q = np.vstack([q, q[1:]])
        S = np.concatenate([S, S[1:] + L])
    inner = q[(S > a) & (S < b)]
    pa = np.array([np.interp(a, S, q[:, 0]), np.interp(a, S, q[:, 1])])
    pb = np.array([np.interp(b, S, q[:, 0]), np.interp(b, S, q[:, 1])])
    return np.vstack([pa, inner, pb])


def _trim_past(q: np.ndarray | None, at_start: bool, x: np.ndarray, t: np.ndarray):
    """Drop the end vertices of q past x along t (the end's outward tangent)."""
    if q is None:
        return None
    r = q[::-1] if at_start else q
    k = len(r)
    while k > 2 and float((r[k - 1] - x) @ t) > 0.0:
        k -= 1
    if k < 2:
        return None
    r = r[:k]
    return r[::-1] if at_start else r


def _cut(
    curves: list[Curve], m: int, group: list[tuple], R: float
) -> tuple[list[Curve] | None, int | None]:
    """Cut the mouths of ``group`` (sorted along curve m) out of it; join the walls.

    Returns the new curves and None, or None and the index in ``group`` of a mouth
    whose joins would cross a curve (the caller drops it and tries again).
    """
    import shapely

    p, closed = curves[m]
    q = np.vstack([p, p[:1]]) if closed else p
    L = float(np.hypot(*np.diff(q, axis=0).T).sum())
    n = len(group)
    # the pieces of m between the mouths; end ids as closure._assemble numbers them
    # (2 i the start of opened[i], 2 i + 1 its end): mouth i's near tee (lo) is the end
    # of the piece before it, its far tee (hi) the start of the piece after it
    if closed:
        bounds = [
            (group[i][3], group[(i + 1) % n][2] + (L if i == n - 1 else 0.0)) for i in range(n)
        ]
        near = [2 * ((i - 1) % n) + 1 for i in range(n)]
        far = [2 * i for i in range(n)]
    else:
        cuts = [0.0] + [v for g in group for v in (g[2], g[3])] + [L]
        bounds = [(cuts[2 * i], cuts[2 * i + 1]) for i in range(n + 1)]
        near = [2 * i + 1 for i in range(n)]
        far = [2 * (i + 1) for i in range(n)]
    opened: list[np.ndarray] = [_sub(p, closed, a, b) for a, b in bounds]
    where: dict[tuple[int, bool], int] = {}  # (curve, at_start) -> end id in `opened`
    if not closed:
        where[(m, True)], where[(m, False)] = 0, 2 * len(opened) - 1
    trims = {g[4]: g[6] for g in group} | {g[5]: g[7] for g in group}
    for k, (w, c) in enumerate(curves):
        if c or k == m:
            continue
        # a wall that ran past the edge is cut back to it
        for at_start in (True, False):
            if (k, at_start) in trims:
                x, t = trims[(k, at_start)]
                w = _trim_past(w, at_start, x, t)
        where[(k, True)] = 2 * len(opened)
        where[(k, False)] = 2 * len(opened) + 1
        opened.append(w)
    partner = np.full(2 * len(opened), -1, dtype=np.int64)
    bridge_of: dict[tuple[int, int], np.ndarray] = {}
    joins = []
    for i, g in enumerate(group):
        for a, e in ((near[i], where[g[4]]), (far[i], where[g[5]])):
            partner[a], partner[e] = e, a
            pa = opened[a // 2][-1 if a % 2 else 0]
            pe = opened[e // 2][-1 if e % 2 else 0]
            bridge_of[(a, e)] = np.vstack([pa, pe])
            bridge_of[(e, a)] = np.vstack([pe, pa])
            joins.append((i, pa, pe))
    # the joins are the only new geometry (the pieces and trimmed walls are parts of
    # curves that were disjoint, or crossed where they did): none may cross a curve
    # but at its own two ends, nor another join
    rest = [w for w in opened] + [w for k, (w, c) in enumerate(curves) if c and k != m]
    geoms = [
        shapely.LinearRing(w) if (k >= len(opened) and len(w) >= 3) else shapely.LineString(w)
        for k, w in enumerate(rest)
        if len(w) >= 2
    ]
    # (a join of no length, a wall that ends on the edge, adds nothing)
    joins = [(i, pa, pe) for i, pa, pe in joins if np.hypot(*(pe - pa)) > 1e-9 * R]
    segs = [
        shapely.LineString([pa + 1e-6 * (pe - pa), pe - 1e-6 * (pe - pa)]) for _, pa, pe in joins
    ]
    index = shapely.STRtree(geoms + segs)
    for j, (i, _, _) in enumerate(joins):
        hit = index.query(segs[j], predicate="intersects").tolist()
        if any(h != len(geoms) + j for h in hit):
            return None, i
    done: list[Curve] = [(w, c) for k, (w, c) in enumerate(curves) if c and k != m]
    chains = _assemble(opened, partner, bridge_of, done)
    out = done + [(w, False) for w in chains]
    return [(_drop_close_duplicates(w, closed=c), c) for w, c in out], None

"""Tees: the two walls of a narrow slot that end on the edge traced across its mouth.

The tracer of an outline runs straight across the mouth of a slot narrower than its
support (the far side is in reach, as it is across a random gap of the sample), and
the slot's walls, traced on their own, end at that edge: each wall meets it in a tee,
with the empty mouth between the two tees. The edge's stretch across the mouth is
bare: no sample point lies within the noise (half the band) of most of it.

Where two free ends head into the same curve (within ``tee_reach`` supports ahead, at
more than ``tee_min_deg`` to it), from the same side, at two points at most
``tee_mouth`` supports apart along it, and the curve's stretch between the two points
(less the noise at each end, where the walls' own points lie) is bare for half its
length, the stretch is cut out and each wall is joined to the edge on its side: the
outline runs down one wall, round the slot and up the other. A wall that ran a little
past the edge is cut back to it.

A random gap of the sample that happens to lie between two walls meeting an edge from
the same side is this picture too; two walls a few noise widths apart ending on an
edge from one side, with the edge unsampled between them, are a slot's mouth in every
sample we know of. One pair is cut at a time; a cut whose result crosses itself or
another curve more than the input did is not made.

Cost: O(E log M) ray queries for the E free ends against the M curves (a shapely
STRtree), repeated once per cut.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..params import Tuning
from .bridges import end_frame
from .closure import _assemble
from .crossings import find_crossings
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
    for _ in range(2 * len(curves)):
        done = False
        for cand in _candidates(curves, tree, radius, band, tn):
            out = _cut(curves, cand)
            if out is None:
                continue
            if len(find_crossings(out)) > len(find_crossings(curves)):
                continue
            curves, done = out, True
            count += 1
            break
        if not done:
            break
    return curves, count


def _candidates(curves, tree, R, band, tn: Tuning) -> list[tuple]:
    """Pairs of free ends that meet one curve across a bare stretch, narrowest first."""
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
    hits = []  # (curve, arc position, end curve, at_start, side, point)
    for k, (p, c) in enumerate(curves):
        if c or len(p) < 2:
            continue
        length = lines[k].length
        for at_start in (True, False):
            e, t = end_frame(p, at_start, R)
            ray = shapely.LineString([e - 0.5 * R * t, e + reach * t])
            best = None
            for j in index.query(ray, predicate="intersects").tolist():
                m = valid[j]
                x = shapely.intersection(lines[m], ray)
                for q in shapely.get_parts(shapely.get_parts(x)):
                    if q.geom_type != "Point":
                        continue
                    s = lines[m].project(q)
                    if m == k and min(s, length - s) < 2.0 * R:
                        continue  # the end's own curve, near the end
                    xy = np.asarray(q.coords[0])
                    d = float((xy - e) @ t)
                    if best is None or abs(d) < abs(best[0]):
                        best = (d, m, s, xy)
            if best is None:
                continue
            _, m, s, xy = best
            tc = _tangent(lines[m], s, R)
            if abs(float(t @ tc)) > cos_min:
                continue  # along the curve, not into it
            # the side the wall comes from (its end may have run a little past the edge)
            side = float(np.sign(-tc[0] * t[1] + tc[1] * t[0]))
            hits.append((m, s, k, at_start, side, xy, t))
    out = []
    for a in range(len(hits)):
        for b in range(a + 1, len(hits)):
            ma, sa, ka, ea, sda = hits[a][:5]
            mb, sb, kb, eb, sdb = hits[b][:5]
            if ma != mb or sda != sdb or (ka == kb and ea == eb):
                continue
            g = lines[ma]
            lo, hi = (sa, sb) if sa <= sb else (sb, sa)
            width = hi - lo
            if curves[ma][1] and g.length - width < width:
                lo, hi = hi, lo + g.length  # the short way round, through the start
                width = hi - lo
            if width > tn.tee_mouth * R or width <= 0:
                continue
            if not _bare(g, lo, hi, tree, band):
                continue
            first, second = (hits[a], hits[b]) if sa == lo % g.length else (hits[b], hits[a])
            out.append((width, ma, lo, hi, first[2:4], second[2:4], first[5:7], second[5:7]))
    out.sort(key=lambda r: r[0])
    return out


def _tangent(line, s: float, R: float) -> np.ndarray:
    """Return the unit tangent of a LineString at arc position s (the chord over ±R/2)."""
    L = line.length
    a = np.asarray(line.interpolate(max(s - 0.5 * R, 0.0)).coords[0])
    b = np.asarray(line.interpolate(min(s + 0.5 * R, L)).coords[0])
    d = b - a
    n = float(np.hypot(*d))
    return d / n if n > 0 else np.array([1.0, 0.0])


def _bare(line, lo: float, hi: float, tree, band: float) -> bool:
    """Whether the stretch [lo, hi] of the line is mostly bare.

    Bare: farther than the noise (half the band) from every point. The noise's width
    at each end is left out: the walls' own points lie there.
    """
    h = 0.5 * band
    L = line.length
    s = np.linspace(lo + h, hi - h, max(3, int(np.ceil((hi - lo - 2 * h) / (0.5 * h))) + 1))
    if hi - lo <= 2 * h:
        return False
    q = np.array([line.interpolate(x % L if line.is_ring else x).coords[0] for x in s])
    dist, _ = tree.query(q, k=1)
    return bool(np.mean(dist > h) >= 0.5)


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


def _cut(curves: list[Curve], cand: tuple) -> list[Curve] | None:
    """Cut the mouth [lo, hi] out of curve m and join each side to its wall's end."""
    import shapely

    _, m, lo, hi, (k1, s1), (k2, s2), (x1, t1), (x2, t2) = cand
    p, closed = curves[m]
    line = shapely.LineString(np.vstack([p, p[:1]]) if closed else p)
    L = line.length
    # end ids as closure._assemble numbers them: 2 i is the start of opened[i], 2 i + 1
    # its end; a1 is the piece end at the near tee (lo), a2 the piece start at the far
    if closed:
        pieces = [_sub(p, True, hi, lo + L)]  # from the far tee round to the near one
        a1, a2 = 1, 0
    else:
        pieces = [_sub(p, False, 0.0, lo), _sub(p, False, hi, L)]
        a1, a2 = 1, 2
    if any(len(q) < 2 for q in pieces):
        return None
    opened: list[np.ndarray] = list(pieces)
    where: dict[tuple[int, bool], int] = {}  # (curve, at_start) -> end id in `opened`
    for k, (q, c) in enumerate(curves):
        if c or k == m:
            continue
        # a wall that ran past the edge is cut back to it
        for kk, ss, x, t in ((k1, s1, x1, t1), (k2, s2, x2, t2)):
            if kk == k:
                q = _trim_past(q, ss, x, t)
        if q is None:
            return None
        where[(k, True)] = 2 * len(opened)
        where[(k, False)] = 2 * len(opened) + 1
        opened.append(q)
    if not closed:
        where[(m, True)], where[(m, False)] = 0, 3  # the curve's own ends, if it has a wall
    e1, e2 = where.get((k1, s1)), where.get((k2, s2))
    if e1 is None or e2 is None:
        return None
    partner = np.full(2 * len(opened), -1, dtype=np.int64)
    bridge_of: dict[tuple[int, int], np.ndarray] = {}
    for a, e in ((a1, e1), (a2, e2)):
        if partner[a] >= 0 or partner[e] >= 0 or a == e:
            return None
        partner[a], partner[e] = e, a
        pa = opened[a // 2][-1 if a % 2 else 0]
        pe = opened[e // 2][-1 if e % 2 else 0]
        bridge_of[(a, e)] = np.vstack([pa, pe])
        bridge_of[(e, a)] = np.vstack([pe, pa])
    done: list[Curve] = [(q, c) for k, (q, c) in enumerate(curves) if c and k != m]
    chains = _assemble(opened, partner, bridge_of, done)
    out = done + [(q, False) for q in chains]
    return [(_drop_close_duplicates(q, closed=c), c) for q, c in out]

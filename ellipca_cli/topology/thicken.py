"""Thin features traced as one curve: thickened into the region they bound (closed mode).

A section thinner than the noise band resolves (a leg cut across, a thin wall) or a
slot narrower than that (the gap between two fingers, a saw cut) is traced once, down
its middle: its two sides lie within one band of each other, so the support averages
them (see :meth:`ellipca_cli.trace._Tracer._own_band` for where they are far enough
apart to be kept apart). Such a curve cannot be closed by a chord between its ends: the
ring would be a sliver (:func:`~ellipca_cli.topology.closure.close_curves` reports it
so). When every curve must close (a stack of closed sections), it is the medial curve
of a thin region, and the region is what the sample shows:

- it is sampled along its whole length (no stretch of it without points longer than
  ``thin_max_gap`` of its own spacings: a curve that jumped a gap is not the middle of
  anything);
- its edge runs through the points the curve explains, half of them inside: along the
  curve, each side's half-width is the median offset of that side's points nearby, and
  each end reaches as far as the median of the points beyond it (:func:`_sides`). The
  slice's noise is no guide to the width: disks across a thin section see its two
  sides as one band, so thin sections inflate the slice's noise estimate (an ant's
  legs cut across: a band 2.4 times their sides' spacing), and a region as wide as
  that band was twice as wide as the leg;
- outside the material of the slice's closed contours it is material (a thin section,
  added: joined to a contour it touches); inside, it is a slot, cut out, and an end
  within reach of the material's boundary opens the slot through it. A slot has two
  sides: a curve inside whose points form one band is a stretch of boundary left open
  (one side of a notch traced there and back), and stays open.

The contours the region changes are replaced by the region's rings; the others stay as
they were. Runs only when a sliver is left open; then O(N K) distances for N points
and K curves (each point's distance to every curve, in shapely's vectorised calls),
each sliver's points sorted along it (its sides' windows by binary search, O(n log n)
for its n points), plus shapely's overlay of the M vertices.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..geometry import even_odd_region
from ..params import Tuning
from .closure import OpenEnd
from .curves import Curve, replace_by_region

if TYPE_CHECKING:
    import shapely

__all__ = ["thicken_slivers"]


def thicken_slivers(
    curves: list[Curve],
    points: np.ndarray,
    unclosed: list[OpenEnd],
    *,
    band: float,
    noise: float,
    delta: float,
    tuning: Tuning | None = None,
) -> tuple[list[Curve], int]:
    """Replace the open curves reported as slivers by the thin region they are the middle of.

    Parameters
    ----------
    curves : list of (ndarray of shape (M, 2), bool)
        Simple, pairwise disjoint curves and their closed flags (after the closure).
    points : ndarray of shape (N, 2)
        The slice's sample.
    unclosed : list of OpenEnd
        The closure's report: curves with reason ``sliver`` are thickened.
    band : float
        Half-width of the noise band (input units).
    noise : float
        Noise half-width of the slice (input units).
    delta : float
        Sampling interval of the slice (input units).
    tuning : Tuning, optional

    Returns
    -------
    curves : list of (ndarray, bool)
        The curves, with each thickened sliver gone and the closed curves it changed
        replaced by the new region's rings.
    count : int
        How many slivers were thickened.

    Examples
    --------
    A thin leg beside a square: its points lie in two rows 0.6 apart, traced as one
    line down the middle; it comes back as a thin closed loop through them.

    >>> sq = np.array([[0.0, 0], [10, 0], [10, 10], [0, 10]])
    >>> leg = np.array([[15.0, 0], [15, 10]])
    >>> y = np.linspace(0, 10, 21)
    >>> pts = np.vstack([np.column_stack([np.full(21, 14.7), y]),
    ...                  np.column_stack([np.full(21, 15.3), y])])
    >>> end = OpenEnd((15.0, 0.0), (15.0, 10.0), "sliver")
    >>> out, n = thicken_slivers([(sq, True), (leg, False)], pts, [end], band=0.5, noise=0.1,
    ...                          delta=0.5)
    >>> n, [c for _, c in out]
    (1, [True, True])
    """
    import shapely
    from shapely.ops import nearest_points

    tn = tuning or Tuning()
    ends = {(u.start, u.end) for u in unclosed if u.reason == "sliver"}
    targets = [
        k
        for k, (p, c) in enumerate(curves)
        if not c and len(p) >= 2 and ((tuple(p[0]), tuple(p[-1])) in ends)
    ]
    if not targets:
        return curves, 0
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    lines = {k: shapely.LineString(curves[k][0]) for k in targets}
    others = [
        shapely.LinearRing(p) if c else shapely.LineString(p)
        for k, (p, c) in enumerate(curves)
        if k not in lines and len(p) >= (3 if c else 2)
    ]
    where = shapely.points(pts)
    # the distance of every point to the nearest other curve: a point explained by one
    # of them is not the thin feature's
    d_other = (
        np.min(np.stack([shapely.distance(where, g) for g in others]), axis=0)
        if others
        else np.full(len(pts), np.inf)
    )
    rings = [p for p, c in curves if c and len(p) >= 3]
    material = even_odd_region(rings) if rings else None
    cuts = []
    done: set[int] = set()
    for k in targets:
        line = lines[k]
        d = shapely.distance(where, line)
        own = (d <= tn.thin_reach * band) & (d <= d_other)
        if np.count_nonzero(own) < 3:
            continue
        # the middle of a thin feature is sampled along its whole length (by both
        # sides); a curve with a stretch no point explains jumped a gap: not thin
        # in units of its own spacing: the slice's δ is set by its densest part, and
        # a mesh's vertices come in clusters; the 95th percentile of the steps
        # between its points is a spacing the clusters do not shrink (under uniform
        # sampling it is 3 mean steps, and random gaps beyond 4 of it, 12 mean
        # steps, come with odds n e^-12, under 0.5 % for n < 800)
        along = np.sort(shapely.line_locate_point(line, where[own]))
        holes = np.diff(np.concatenate([[0.0], along, [line.length]]))
        spacing = max(delta, float(np.percentile(holes, 95)))
        if float(holes.max()) > tn.thin_max_gap * spacing:
            continue
        # two sides at ±w under noise of variance σ² (a uniform band of half-width a:
        # σ² = a²/3): the mean squared distance to the middle is w² + σ²
        w2 = float(np.mean(d[own] ** 2)) - noise**2 / 3.0
        w = float(np.sqrt(max(w2, 0.0)))
        # the region's edge runs through its sides' points, half of them inside (the
        # median distance, w for sides at ±w under noise narrower than w; module doc)
        least = tn.thin_least_half * delta
        h = max(float(np.median(d[own])), least)
        mid = line.interpolate(0.5, normalized=True)
        inside = material is not None and bool(material.contains(mid))
        if inside and w < tn.thin_min_half * band:
            # one band, not two sides: a stretch of boundary left open inside the
            # material (one side of a notch traced out and back), not a slot
            continue
        region = _sides(line, pts[own], spacing, h, least)
        if inside:
            # a slot: an end within reach of the boundary opens it through the boundary
            edge = material.boundary
            for e in (curves[k][0][0], curves[k][0][-1]):
                q = nearest_points(edge, shapely.Point(e))[0]
                gap = float(q.distance(shapely.Point(e)))
                if gap <= h + band:
                    v = np.array(q.coords[0]) - e
                    n = float(np.hypot(*v))
                    tip = np.array(q.coords[0]) + (v / n * h if n > 0 else 0.0)
                    cut = shapely.LineString([e, tip]).buffer(h, quad_segs=4)
                    region = shapely.union(region, cut)
        if material is None:
            material = region
        elif inside:
            material = shapely.difference(material, region)
        else:
            material = shapely.union(material, region)
        cuts.append(region)
        done.add(k)
    if not done:
        return curves, 0
    return replace_by_region(curves, material, shapely.union_all(cuts), drop=done), len(done)


# points of a side a station's median needs (one is no median of anything)
_SIDE_MIN_POINTS = 2


def _sides(
    line: shapely.LineString, own: np.ndarray, spacing: float, h: float, least: float
) -> shapely.Polygon:
    """Return the thin region whose middle is ``line``, its edge through its sides' points.

    Each own point is written in the frame of the line where it projects (arc s,
    signed offset across). At stations a spacing apart along the line, each side's
    half-width is the median offset of that side's points within a spacing of arc,
    so that half of them lie inside (interpolated where a side has none there; ``h``
    where it has none at all); the ends reach as far as the median of the points
    beyond them. The line need not be the middle: traced down one side, the other
    side still sets the width. A region that folds over itself (a middle bending
    tighter than its width) is the round buffer of half-width ``h`` instead.
    """
    import shapely

    length = float(line.length)
    if length <= 0 or len(own) < 3:
        return line.buffer(h, quad_segs=4)
    eps = min(0.25 * spacing, 0.25 * length)
    where = shapely.points(own)
    s = shapely.line_locate_point(line, where)

    def frame(at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = shapely.get_coordinates(shapely.line_interpolate_point(line, np.maximum(at - eps, 0)))
        b = shapely.get_coordinates(shapely.line_interpolate_point(line, at + eps))
        t = b - a
        t /= np.maximum(np.hypot(*t.T), 1e-300)[:, None]
        return shapely.get_coordinates(shapely.line_interpolate_point(line, at)), t

    foot, t = frame(s)
    v = own - foot
    along = np.einsum("ij,ij->i", v, t)
    off = t[:, 0] * v[:, 1] - t[:, 1] * v[:, 0]
    m = max(3, int(np.ceil(length / spacing)) + 1)
    st = np.linspace(0.0, length, m)
    width = []
    for side in (off > 0, off < 0):
        # each station's window of arc by binary search in the side's points sorted
        # along the line: every point falls in two or three windows, O(n log n)
        o = np.argsort(s[side], kind="stable")
        ss, oo = s[side][o], np.abs(off[side])[o]
        lo = np.searchsorted(ss, st - spacing, side="left")
        hi = np.searchsorted(ss, st + spacing, side="right")
        w = np.full(m, np.nan)
        for j in np.flatnonzero(hi - lo >= _SIDE_MIN_POINTS):
            w[j] = float(np.median(oo[lo[j] : hi[j]]))
        ok = np.isfinite(w)
        w = np.interp(st, st[ok], w[ok]) if ok.any() else np.full(m, h)
        width.append(np.maximum(w, least))
    sf, tf = frame(st)
    nf = np.column_stack([-tf[:, 1], tf[:, 0]])
    left = sf + nf * width[0][:, None]
    right = sf - nf * width[1][:, None]
    tips = []
    for j, beyond in ((0, (s <= 0) & (along < 0)), (m - 1, (s >= length) & (along > 0))):
        e = float(np.median(np.abs(along[beyond]))) if np.count_nonzero(beyond) >= 2 else 0.0
        tips.append(sf[j] + (tf[j] * e if j else -tf[j] * e))
    ring = np.vstack([tips[0], left, tips[1], right[::-1]])
    poly = shapely.Polygon(ring)
    if not poly.is_valid:
        return line.buffer(h, quad_segs=4)
    return poly

"""Mouths: material the sample does not show, between a hole and the outside (closed mode).

At the mouth of a slot the tracer of the outline runs straight on across the empty
mouth (the support reaches the far side), and the slot's walls, traced apart, are
closed by a chord of their own near the outline: the slot comes out as a hole, cut off
from the outside by a strip of "material" that no point shows. Such a strip has two
marks: both its long sides are stretches of contour that no sample point supports
(a bridge across the mouth on each), nothing lies between them, and its two short
sides are sampled (the slot's walls run through the mouth; across plain material
between two rings with gaps side by side, nothing is sampled). Where two
unsupported stretches of different contours face each other within ``mouth_reach``
supports, the strip between them holds no point and the walls run through it, the
strip is cut out of the material, and the hole opens into the slot it is.

A mouth narrower than two spacings and two noise bands leaves only a short bare
stretch, as long as the ordinary gaps between points (a split ring's slot, traced as
the outline running in along the walls and turning back just short of the hole, whose
ring runs on across its mouth). Such a pair counts where one of the two contours turns
back there (``mouth_wall_deg``): a support on from either end of its bare stretch it
has gone the same way, away from the other stretch, up the slot's two walls, and the
other stretch lies between the lines of those walls. Two contours that merely pass
each other run on both ways. A blind slot ending a few bands short of a hole looks the
same where gaps of the sample lie across from each other in its end and in the hole's
rim (2 in 40 samples at 3 and 4 bands: tests/test_mouths.py, a strict xfail).

A thin-walled part whose wall is cut through by a gap of the sample and by a cross
wall at the same place would look the same: gaps of several spacings on both sides
of the wall within one support, with sampled walls at both ends (BENCHMARKS §8
measures the net effect). So is a tube's wall a couple of bands thick where gaps over
two spacings long lie side by side on both its sides: the strip's short sides across
the wall count as sampled, their ends lying on the sampled rings (tests/test_mouths.py
keeps that as a strict xfail).
O(M log M) in the contours' vertices to find the unsupported stretches (a k-d tree of
the points); each candidate strip then tests the points near it, and the overlay is
shapely's.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import densify, even_odd_region
from ..params import Tuning
from .curves import Curve, replace_by_region

__all__ = ["open_mouths"]


def open_mouths(
    curves: list[Curve],
    points: np.ndarray,
    *,
    radius: float,
    band: float,
    delta: float,
    tuning: Tuning | None = None,
) -> tuple[list[Curve], int]:
    """Cut out the unsupported strips between the slice's closed contours (module docstring).

    Parameters
    ----------
    curves : list of (ndarray of shape (M, 2), bool)
        Simple, pairwise disjoint curves and their closed flags.
    points : ndarray of shape (N, 2)
        The slice's sample.
    radius : float
        Support radius R of the tracer (input units).
    band : float
        Half-width of the noise band (input units).
    delta : float
        Sampling interval of the slice (input units).
    tuning : Tuning, optional

    Returns
    -------
    curves : list of (ndarray, bool)
        The curves, the closed ones a strip changed replaced by the new region's rings.
    count : int
        How many strips were cut out.

    Examples
    --------
    A square with a slot from its top edge, traced as the square's outline (running
    across the slot's mouth) and the slot closed as a hole just below it:

    >>> sq = np.array([[0.0, 0], [20, 0], [20, 20], [0, 20]])
    >>> hole = np.array([[9.0, 8], [11, 8], [11, 18.5], [9, 18.5]])
    >>> t = np.linspace(0, 1, 81)[:, None]
    >>> edges = [(sq[k], sq[(k + 1) % 4]) for k in range(4)]
    >>> pts = np.vstack([a + t * (b - a) for a, b in edges])
    >>> pts = pts[~((pts[:, 1] == 20) & (pts[:, 0] > 8.5) & (pts[:, 0] < 11.5))]
    >>> walls = [((9.0, 8), (9.0, 20)), ((11.0, 8), (11.0, 20)), ((9.0, 8), (11.0, 8))]
    >>> pts = np.vstack([pts] + [np.add(a, t * np.subtract(b, a)) for a, b in walls])
    >>> out, n = open_mouths([(sq, True), (hole, True)], pts, radius=2.0, band=0.3,
    ...                      delta=0.25)
    >>> n, len(out)
    (1, 1)
    """
    import shapely

    tn = tuning or Tuning()
    rings = [(k, np.asarray(p, dtype=np.float64)) for k, (p, c) in enumerate(curves) if c]
    rings = [(k, p) for k, p in rings if len(p) >= 3]
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(rings) < 2 or len(pts) < 3:
        return curves, 0
    tree = cKDTree(pts)
    step = 0.5 * band
    min_run = tn.mouth_min_run * delta
    cos_wall = np.cos(np.radians(tn.mouth_wall_deg))
    runs = []  # (ring index, LineString of an unsupported stretch, long, (ring, ends))
    for r, (_, p) in enumerate(rings):
        d = densify(p, closed=True, step=step)
        if len(d) > 1 and np.array_equal(d[0], d[-1]):
            d = d[:-1]  # densify repeats the first vertex at the end of a ring
        dist, _ = tree.query(d, k=1)
        bare = dist > band
        if not bare.any() or bare.all():
            continue
        # runs of bare samples around the ring, rolled to start on a supported one and
        # closed by it again at the end (so that a run through the first vertex counts)
        s = int(np.argmin(bare))
        b = np.append(np.roll(bare, -s), False)
        q = np.roll(d, -s, axis=0)
        m = len(q)
        ring = np.vstack([q, q[:1]])
        edges = np.flatnonzero(np.diff(b.astype(np.int8)))
        for a, z in zip(edges[::2] + 1, edges[1::2] + 1, strict=True):
            seg = ring[a - 1 : z + 1]
            if len(seg) >= 2:
                long = (z - a) * step >= min_run
                runs.append((r, shapely.LineString(seg), long, (q, a - 1, z % m)))
    if len(runs) < 2:
        return curves, 0
    reach = tn.mouth_reach * radius
    # a ring's way on from a stretch's end: the first of its next samples (over up to
    # mouth_wall_arc supports of arc) a support away
    ahead = int(np.ceil(tn.mouth_wall_arc * radius / step))
    ways: dict[int, tuple[np.ndarray, ...]] = {}  # (way on from each end, the ends)

    def turns_back(k: int, other: object) -> bool:
        if k not in ways:
            q, a0, z0 = runs[k][3]
            on = np.arange(1, min(ahead, len(q) // 2) + 1)
            ways[k] = (
                _away(q[(a0 - on) % len(q)], q[a0], radius),
                _away(q[(z0 + on) % len(q)], q[z0], radius),
                q[a0],
                q[z0],
            )
        return _turns_back(runs[k][1], other, ways[k], cos_wall)

    index = shapely.STRtree([g for _, g, _, _ in runs])
    material = grown = None
    strips = []
    for a, (ra, ga, long_a, _) in enumerate(runs):
        for b in index.query(ga, predicate="dwithin", distance=reach).tolist():
            rb, gb, long_b, _ = runs[b]
            if b <= a or rb == ra:
                continue
            if not (long_a and long_b) and not (turns_back(a, gb) or turns_back(b, ga)):
                # a short bare stretch is the ordinary spacing between points, unless one
                # contour turns back there: the end of a slot whose walls it runs along
                continue
            if material is None:
                material = even_odd_region([p for _, p in rings])
                grown = material.buffer(band)
            strip = shapely.convex_hull(shapely.union(ga, gb))
            if strip.area <= 0 or not grown.contains(strip):
                continue
            # nothing between the two stretches: no point farther than the band from both
            near = tree.query_ball_point(
                np.asarray(strip.centroid.coords[0]),
                float(np.hypot(*np.subtract(*np.reshape(strip.bounds, (2, 2))))),
            )
            q = pts[np.asarray(near, dtype=np.int64)]
            g = shapely.points(q)
            inside = (
                shapely.contains_xy(strip, q[:, 0], q[:, 1])
                & (shapely.distance(ga, g) > band)
                & (shapely.distance(gb, g) > band)
            )
            if inside.any():
                continue
            # the walls run through the mouth: the strip's two short sides (each end of
            # one stretch to the near end of the other) are sampled; across the
            # material between two rings that merely have gaps side by side, they
            # are not (the inside of material holds no points)
            a0, a1 = np.asarray(ga.coords[0]), np.asarray(ga.coords[-1])
            b0, b1 = np.asarray(gb.coords[0]), np.asarray(gb.coords[-1])
            if np.hypot(*(a0 - b0)) + np.hypot(*(a1 - b1)) > np.hypot(*(a0 - b1)) + np.hypot(
                *(a1 - b0)
            ):
                b0, b1 = b1, b0
            if not (_sampled(a0, b0, tree, band, delta) and _sampled(a1, b1, tree, band, delta)):
                continue
            strips.append(strip)
    if not strips:
        return curves, 0
    cut = shapely.union_all(strips)
    touched = cut.buffer(band)
    # a scrap of the strip's material left between two strips goes with them; a cut
    # that would leave no material at all is no mouth
    parts = [
        g for g in shapely.get_parts(shapely.difference(material, cut)) if not touched.contains(g)
    ]
    if not parts:
        return curves, 0
    return replace_by_region(curves, shapely.multipolygons(parts), touched), len(strips)


def _away(path: np.ndarray, start: np.ndarray, radius: float) -> np.ndarray:
    """Return the vector from ``start`` to the first point of ``path`` ``radius`` or more away."""
    far = np.flatnonzero(np.hypot(*(path - start).T) >= radius)
    return path[far[0]] - start if len(far) else np.zeros(2)


def _turns_back(g: object, other: object, out: tuple, cos_wall: float) -> bool:
    """Whether the ring of stretch g turns back across from ``other``, up a slot's walls.

    ``out`` holds the vectors from g's ends to where its ring is a support away, and
    those ends. At the end of a slot the ring runs back up both walls side by side
    (within ``cos_wall``), away from the other stretch, which lies across the slot's
    end: between the lines of the two walls. A ring that merely passes by runs on
    either way.
    """
    u, v, e0, e1 = out
    nu, nv = float(np.hypot(*u)), float(np.hypot(*v))
    if nu == 0 or nv == 0 or float(np.dot(u, v)) < cos_wall * nu * nv:
        return False
    c = np.asarray(g.centroid.coords[0]) - np.asarray(other.centroid.coords[0])
    if not (float(np.dot(u, c)) > 0 and float(np.dot(v, c)) > 0):
        return False
    # the other stretch lies across the slot's end, between the lines of its walls
    axis = u / nu + v / nv
    n = np.array([-axis[1], axis[0]]) / np.hypot(*axis)
    w0, w1 = float(np.dot(e0 + u, n)), float(np.dot(e1 + v, n))
    y = float(np.dot(np.asarray(other.centroid.coords[0]), n))
    return min(w0, w1) <= y <= max(w0, w1)


def _sampled(a: np.ndarray, b: np.ndarray, tree: cKDTree, band: float, delta: float) -> bool:
    """Whether the segment a–b is a sampled stretch: a point within the band of half of it."""
    n = max(2, int(np.ceil(np.hypot(*(b - a)) / (0.5 * band))) + 1)
    if np.hypot(*(b - a)) <= 2.0 * max(band, delta):
        return True  # as short as the spacing: nothing to sample
    t = np.linspace(0.0, 1.0, n)[:, None]
    dist, _ = tree.query(a + t * (b - a), k=1)
    return bool(np.mean(dist <= band) >= 0.5)

"""Sharp corners: a corner the trace rounded is put back where its two sides meet.

The tracer turns a sharp corner of a CAD section the way a support of radius R can: it
cuts the corner by about a support, or stops short of it. Where the closure bridged the
stop, the bridge already puts the vertex where the end tangents meet. Where the trace
went round, :func:`sharpen_corners` finds it: along the curve, resampled every R/4,
the direction turns by at least ``corner_turn_deg`` between the stretches
``corner_side_near``–``corner_side_far`` R (1–5 R) behind and ahead of a point. The
two stretches' own sample points (those within the noise band of them) must each lie
on a line (PCA, thickness under the band). The corner is the lines' intersection;
it must be supported (a sample point within two bands of it: the corner is sampled, the
outside of a bend is empty), near the curve (within 1.5 R), and the two lines must fit
the points round it better than a circle does (a bend is an arc). The stretch of the curve
between the last vertex on the one line and the first on the other gives way to the
corner vertex, when the result stays simple and crosses no other curve.

One cKDTree over the sample; each corner placed costs one pass over its curve
(O(M log M) for M vertices), so a curve with C corners costs O(C M log M).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import circle_rms, densify
from ..params import Tuning
from .curves import Curve, _unit

__all__ = ["sharpen_corners"]


def _line(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """PCA line of points q: centroid, unit direction, RMS distance across it."""
    c = q.mean(axis=0)
    d = q - c
    # LAPACK's eigh rather than geometry.principal_axes: it returns an axis-parallel
    # side's direction exactly (it deflates a negligible off-diagonal), so a corner of
    # axis-parallel sides lands on its exact coordinates (the doctest below); the
    # closed form is off by ~1e-15 there (kept as it is, to change no output)
    w, v = np.linalg.eigh(d.T @ d / len(q))
    return c, v[:, 1], math.sqrt(max(float(w[0]), 0.0))


def _meet(c1, d1, c2, d2) -> np.ndarray | None:
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-9:
        return None
    g = c2 - c1
    s = (g[0] * d2[1] - g[1] * d2[0]) / den
    return c1 + s * d1


def sharpen_corners(
    curves: list[Curve],
    points: np.ndarray,
    *,
    radius: float,
    band: float,
    tuning: Tuning | None = None,
) -> tuple[list[Curve], int]:
    """Put rounded corners back where their straight sides meet (module docstring).

    Parameters
    ----------
    curves : list of (ndarray of shape (M, 2), bool)
        Simple, pairwise disjoint curves.
    points : ndarray of shape (N, 2)
        The slice's sample.
    radius, band : float
        Support radius R and noise band half-width (input units).
    tuning : Tuning, optional

    Returns
    -------
    curves : list of (ndarray, bool)
    n : int
        Corners sharpened.

    Examples
    --------
    A square's sample and a contour that cut its corners by a support:

    >>> s = np.linspace(0.0, 40.0, 161)[:-1]
    >>> pts = np.vstack([np.c_[s, 0 * s], np.c_[40 + 0 * s, s],
    ...                  np.c_[40 - s, 40 + 0 * s], np.c_[0 * s, 40 - s]])
    >>> cut = np.array([[3.0, 0], [37, 0], [40, 3], [40, 37], [37, 40], [3, 40], [0, 37], [0, 3]])
    >>> out, n = sharpen_corners([(cut, True)], pts, radius=2.0, band=0.3)
    >>> corners = {(0.0, 0.0), (40.0, 0.0), (40.0, 40.0), (0.0, 40.0)}
    >>> n, corners <= set(map(tuple, out[0][0].tolist()))
    (4, True)
    """
    import shapely

    tn = tuning or Tuning()
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not len(pts) or not curves:
        return curves, 0
    R = float(radius)
    tree = cKDTree(pts)
    out = [(np.asarray(p, dtype=np.float64), c) for p, c in curves]
    total = 0
    for k in range(len(out)):
        p, closed = out[k]
        others = [
            shapely.LinearRing(q) if c and len(q) >= 3 else shapely.LineString(q)
            for m, (q, c) in enumerate(out)
            if m != k and len(q) >= 2
        ]
        done: list[np.ndarray] = []  # corners placed: each is placed once
        while True:  # one corner at a time: each changes the curve
            got = _sharpen_one(p, closed, pts, tree, R, band, tn, others, done)
            if got is None:
                break
            p, x = got
            done.append(x)
            total += 1
        out[k] = (p, closed)
    return out, total


def _sharpen_one(p, closed, pts, tree, R, band, tn, others, done):
    """Sharpen the sharpest corner of p that qualifies: (new p, corner) or None.

    Candidates within a support of a corner already placed (``done``) are that corner.
    """
    import shapely

    if len(p) < 3:
        return None
    h = 0.25 * R
    d = densify(p, closed=closed, step=h)
    if closed:
        d = d[:-1]
    n = len(d)
    seg = np.hypot(*np.diff(np.vstack([d, d[:1]]) if closed else d, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])[:n]
    length = float(arc[-1] + (seg[-1] if closed else 0.0))
    a_in, a_out = tn.corner_side_near * R, tn.corner_side_far * R
    if length < 2.0 * (a_out + a_in):
        return None

    def at(s: np.ndarray) -> np.ndarray:
        """Map arc positions s to the nearest resampled points (-1: off the curve)."""
        if closed:
            return np.clip(np.searchsorted(arc, s % length), 0, n - 1)
        k = np.clip(np.searchsorted(arc, s), 0, n - 1)
        return np.where((s < 0) | (s > arc[-1]), -1, k)

    # turning over [s - a_out, s - a_in] -> [s + a_in, s + a_out], every R/4
    i0, i1, j0, j1 = (at(arc + o) for o in (-a_out, -a_in, a_in, a_out))
    ok = (i0 >= 0) & (j1 >= 0)
    t1 = d[i1] - d[i0]
    t2 = d[j1] - d[j0]
    n1 = np.maximum(np.hypot(*t1.T), 1e-300)
    n2 = np.maximum(np.hypot(*t2.T), 1e-300)
    cosang = np.clip((t1 * t2).sum(axis=1) / (n1 * n2), -1.0, 1.0)
    turn = np.degrees(np.arccos(cosang))
    sel = np.flatnonzero(ok & (turn >= tn.corner_turn_deg))
    cand = [(float(turn[i]), int(i), int(i0[i]), int(i1[i]), int(j0[i]), int(j1[i])) for i in sel]
    # the sharpest first, one per support: neighbouring samples see the same corner
    cand.sort(key=lambda c: (-c[0], c[1]))
    picked: list[tuple] = []
    placed = np.array(done).reshape(-1, 2)
    for c in cand:
        if len(placed) and float(np.hypot(*(placed - d[c[1]]).T).min()) <= 2.0 * R:
            continue  # a corner already placed there
        if all(abs(arc[c[1]] - arc[q[1]]) > R for q in picked):
            picked.append(c)
    for _turn, i, i0, i1, j0, j1 in picked[:16]:
        sides = []
        for a, b in ((i0, i1), (j0, j1)):
            stretch = d[a : b + 1] if a <= b else np.vstack([d[a:], d[: b + 1]])
            near = tree.query_ball_point(stretch, band)
            idx = np.unique(np.concatenate([np.asarray(x, dtype=np.int64) for x in near]))
            if len(idx) < 3:
                break
            c, v, rms = _line(pts[idx])
            if rms > tn.corner_side_rms * band:
                break  # not straight: a bend, not a corner
            sides.append((c, v))
        if len(sides) < 2:
            continue
        x = _meet(sides[0][0], sides[0][1], sides[1][0], sides[1][1])
        if x is None or float(np.hypot(*(x - d[i]))) > tn.corner_reach_curve * R:
            continue
        if not tree.query_ball_point(x, 2.0 * band):
            continue  # the outside of a bend is empty; a corner is sampled (randomly)
        if float(np.hypot(*(p - x).T).min()) <= 0.25 * band:
            continue  # already sharp
        if any(float(np.hypot(*(x - y))) <= R for y in done):
            continue
        if not _corner_fits_better(pts, tree, d, i0, j1, x, sides, band, tn):
            continue
        # the stretch of p that leaves the lines gives way to the corner
        q = _replace(p, closed, x, sides, band, d[i], R)
        if q is None:
            continue
        g = shapely.LinearRing(q) if closed else shapely.LineString(q)
        if not g.is_simple or any(g.intersects(o) for o in others):
            continue
        return q, x
    return None


def _corner_fits_better(pts, tree, d, i0, j1, x, sides, band, tn) -> bool:
    """Whether two lines meeting at x explain the points round it better than a circle.

    The points within the band of the curve's stretch from i0 to j1 are fitted both
    ways; the corner wins when its RMS residual is under ``corner_model_ratio`` of the
    least-squares circle's. A bend is an arc: the circle fits it as well as the noise
    allows, and two lines do not.
    """
    import shapely

    stretch = d[i0 : j1 + 1] if i0 <= j1 else np.vstack([d[i0:], d[: j1 + 1]])
    near = tree.query_ball_point(stretch, band)
    idx = np.unique(np.concatenate([np.asarray(k, dtype=np.int64) for k in near]))
    if len(idx) < 6:
        return False
    q = pts[idx]
    ends = []
    for end, (c, u) in zip((stretch[0], stretch[-1]), sides, strict=True):
        ends.append(c + float((end - c) @ u) * u)  # the stretch's end, on its side line
    model = shapely.LineString([ends[0], x, ends[1]])
    r_corner = float(np.sqrt(np.mean(shapely.distance(shapely.points(q), model) ** 2)))
    return r_corner <= tn.corner_model_ratio * circle_rms(q)


def _replace(p, closed, x, sides, band, near, R) -> np.ndarray | None:
    """P with its vertices off both side lines near the corner replaced by x."""

    def off(v, side):
        c, u = side
        w = v - c
        return abs(w[0] * u[1] - w[1] * u[0])

    m = len(p)
    k = int(np.argmin(np.hypot(*(p - near).T)))
    reach = 4.0 * R

    def before(v, side) -> bool:
        # on the side's own half of its line: short of the corner, not past it
        c = side[0]
        toward = _unit(x - c)
        return float((v - x) @ toward) < -0.5 * band

    def walk(start: int, step: int, mine, other) -> int | None:
        # from the vertex nearest the corner, along the curve, to the first vertex on
        # this side's line, short of the corner and off the other side's line
        j = start
        for _ in range(m):
            if off(p[j], mine) <= band and off(p[j], other) > band and before(p[j], mine):
                return j
            j = (j + step) % m if closed else j + step
            if not 0 <= j < m or float(np.hypot(*(p[j] - near))) > reach:
                return None
        return None

    a = walk(k, -1, sides[0], sides[1])
    b = walk(k, 1, sides[1], sides[0])
    if a is None or b is None:
        return None
    if closed:
        # keep p[b] .. p[a] going round, then the corner
        keep = [(b + j) % m for j in range((a - b) % m + 1)]
        if len(keep) < 2:
            return None
        return np.vstack([p[keep], x[None, :]])
    if not (a < b):
        return None
    return np.vstack([p[: a + 1], x[None, :], p[b:]])

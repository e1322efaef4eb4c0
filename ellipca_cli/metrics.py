"""Geometric measures: densified polylines, points near curves, ground-truth scores.

Used by the reconstruction itself and by the tests and the benchmarks.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .contour import Contour

__all__ = ["best_match_iou", "curve_hausdorff", "densify", "near_curves", "topology_counts"]


def densify(points: np.ndarray, *, closed: bool, step: float) -> np.ndarray:
    """Points along a polyline at most ``step`` apart (vertices included).

    Parameters
    ----------
    points : ndarray of shape (M, 2) or (M, 3)
    closed : bool
    step : float

    Returns
    -------
    ndarray of shape (K, D)

    Examples
    --------
    >>> densify(np.array([[0.0, 0.0], [1.0, 0.0]]), closed=False, step=0.5).tolist()
    [[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]]
    """
    p = np.asarray(points, dtype=np.float64)
    q = np.vstack([p, p[:1]]) if closed and len(p) > 1 else p
    if len(q) < 2:
        return q.copy()
    seg = np.linalg.norm(np.diff(q, axis=0), axis=1)
    n = np.maximum(np.ceil(seg / step).astype(np.int64), 1)
    t = np.concatenate([np.arange(k) / k for k in n])
    i = np.repeat(np.arange(len(seg)), n)
    return np.vstack([q[i] + (q[i + 1] - q[i]) * t[:, None], q[-1:]])


def near_curves(
    points: np.ndarray, curves: list[tuple[np.ndarray, bool]], *, within: float, step: float
) -> np.ndarray:
    """Which points lie within ``within`` of the polylines (densified every ``step``).

    Parameters
    ----------
    points : ndarray of shape (N, 2)
    curves : list of (ndarray of shape (M, 2), bool)
        Polylines and their closed flags.
    within, step : float

    Returns
    -------
    ndarray of bool, shape (N,)

    Examples
    --------
    >>> line = (np.array([[0.0, 0.0], [10.0, 0.0]]), False)
    >>> near_curves(np.array([[5.0, 0.5], [5.0, 3.0]]), [line], within=1.0, step=0.5).tolist()
    [True, False]
    """
    pts = np.asarray(points, dtype=np.float64)
    if not curves or not len(pts):
        return np.zeros(len(pts), dtype=bool)
    dense = np.vstack([densify(p, closed=c, step=step) for p, c in curves])
    d, _ = cKDTree(dense).query(pts, distance_upper_bound=within)
    return np.isfinite(d)


def best_match_iou(got: list[Contour], truth: list[Contour]) -> list[float]:
    """For each true closed contour, the best area IoU with a reconstructed closed one.

    A slice is right in shape when every value is high: a contour made of pieces of two
    true curves overlaps neither of them well.
    """
    import shapely

    polys = [shapely.make_valid(shapely.Polygon(c.points)) for c in got if c.closed]
    out = []
    for t in truth:
        if not t.closed:
            continue
        q = shapely.Polygon(t.points)
        out.append(max((p.intersection(q).area / p.union(q).area for p in polys), default=0.0))
    return out


def curve_hausdorff(
    a: list[Contour] | list[tuple[np.ndarray, bool]],
    b: list[Contour] | list[tuple[np.ndarray, bool]],
    *,
    step: float,
) -> float:
    """Symmetric Hausdorff distance between two sets of polylines.

    Parameters
    ----------
    a, b : list of Contour or of (points, closed)
    step : float
        Densification step (the result is exact to within ``step / 2``).

    Returns
    -------
    float
        ``inf`` when exactly one side is empty, 0 when both are.

    Examples
    --------
    >>> sq = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    >>> round(curve_hausdorff([(sq, True)], [(sq + [0.1, 0], True)], step=0.01), 6)
    0.1
    """

    def pts(cs):
        out = []
        for c in cs:
            p, cl = (c.points, c.closed) if isinstance(c, Contour) else c
            out.append(densify(p, closed=cl, step=step))
        return np.vstack(out) if out else np.zeros((0, 2))

    pa, pb = pts(a), pts(b)
    if len(pa) == 0 and len(pb) == 0:
        return 0.0
    if len(pa) == 0 or len(pb) == 0:
        return float("inf")
    da, _ = cKDTree(pb).query(pa)
    db, _ = cKDTree(pa).query(pb)
    return float(max(da.max(), db.max()))


def topology_counts(contours: list[Contour]) -> tuple[int, int]:
    """Count the closed and the open contours of a list.

    Examples
    --------
    >>> topology_counts([])
    (0, 0)
    """
    nc = sum(1 for c in contours if c.closed)
    return nc, len(contours) - nc

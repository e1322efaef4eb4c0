"""Evaluation against ground truth, for the tests and the benchmarks.

:func:`densify` and :func:`near_curves` live in :mod:`ellipca_cli.geometry`; they are
re-exported here for the tests and the benchmarks.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .contour import Contour
from .geometry import densify, near_curves

__all__ = ["best_match_iou", "curve_hausdorff", "densify", "near_curves", "topology_counts"]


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

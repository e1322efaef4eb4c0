"""Shared geometric helpers: densified polylines and the points near them.

Written once and used everywhere: by the integration (redundancy, spurs, dropped-point
counts), the stack repair (explained fraction), the SDF loft and the tests and benchmarks
(through :mod:`ellipca_cli.metrics`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["densify", "near_curves"]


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

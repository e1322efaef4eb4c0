"""The :class:`Contour` type shared by every stage, and small polyline helpers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Contour", "nest", "polyline_length", "resample", "signed_area"]


def signed_area(points: np.ndarray) -> float:
    """Signed area of a closed polygon (positive when counter-clockwise).

    Parameters
    ----------
    points : ndarray of shape (M, 2)
        Vertices, first vertex not repeated.

    Returns
    -------
    float

    Examples
    --------
    >>> signed_area(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))
    1.0
    """
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 3:
        return 0.0
    # centre first: the shoelace formula loses digits far from the origin
    p = p - p.mean(axis=0)
    x, y = p[:, 0], p[:, 1]
    return float(0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)))


def polyline_length(points: np.ndarray, *, closed: bool) -> float:
    """Total length of a polyline.

    Parameters
    ----------
    points : ndarray of shape (M, 2)
    closed : bool
        Whether the closing edge (last to first vertex) counts.

    Returns
    -------
    float

    Examples
    --------
    >>> polyline_length(np.array([[0.0, 0.0], [3.0, 4.0]]), closed=False)
    5.0
    """
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 2:
        return 0.0
    q = np.vstack([p, p[:1]]) if closed else p
    return float(np.linalg.norm(np.diff(q, axis=0), axis=1).sum())


@dataclass(frozen=True, eq=False)
class Contour:
    """One reconstructed curve of a slice.

    Attributes
    ----------
    points : ndarray of shape (M, 2)
        Ordered vertices, float64. A closed contour does not repeat its first vertex.
    closed : bool
        Closed loop or open curve.
    depth : int
        Even-odd nesting depth: 0 for an outer boundary, 1 for a hole in it, ...
        Closed contours are counter-clockwise at even depth, clockwise at odd depth.
        Open contours have depth 0.
    parent : int or None
        Index (in the same list) of the closed contour directly enclosing this one.

    Examples
    --------
    >>> c = Contour(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), closed=True)
    >>> c.n_vertices, round(c.area, 3)
    (3, 0.5)
    """

    points: np.ndarray
    closed: bool
    depth: int = 0
    parent: int | None = None

    def __post_init__(self) -> None:
        p = np.ascontiguousarray(self.points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"Contour points must have shape (M, 2), got {p.shape}")
        if p is self.points:
            p = p.copy()  # never alias (or lock) the caller's array
        p.flags.writeable = False
        object.__setattr__(self, "points", p)

    @property
    def n_vertices(self) -> int:
        """Number of vertices."""
        return len(self.points)

    @property
    def area(self) -> float:
        """Signed area (0 for open contours)."""
        return signed_area(self.points) if self.closed else 0.0

    @property
    def length(self) -> float:
        """Arc length, including the closing edge of a closed contour."""
        return polyline_length(self.points, closed=self.closed)

    def __repr__(self) -> str:
        kind = "closed" if self.closed else "open"
        return (
            f"Contour({self.n_vertices} vertices, {kind}, depth={self.depth}, parent={self.parent})"
        )


def nest(
    polylines: list[np.ndarray], *, open_curves: list[np.ndarray] | None = None
) -> list[Contour]:
    """Orient closed curves by even-odd nesting depth and record each one's parent.

    Closed curves at even depth (material boundaries) become counter-clockwise, those at
    odd depth (holes) clockwise, whatever their input winding. Open curves are appended
    after the closed ones with depth 0 and no parent.

    Parameters
    ----------
    polylines : list of ndarray of shape (M, 2)
        Closed, pairwise disjoint simple curves (first vertex not repeated).
    open_curves : list of ndarray of shape (M, 2), optional

    Returns
    -------
    list of Contour
        Closed contours sorted by decreasing area (a parent precedes its children),
        then the open ones.

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    >>> ring = np.column_stack([np.cos(t), np.sin(t)])
    >>> cs = nest([ring * 1.0, ring[::-1] * 2.0])
    >>> [(c.depth, c.parent, c.area > 0) for c in cs]
    [(0, None, True), (1, 0, False)]
    """
    import shapely

    polys = [np.ascontiguousarray(p, dtype=np.float64) for p in polylines]
    areas = np.array([abs(signed_area(p)) for p in polys])
    order = np.argsort(-areas, kind="stable")
    polys = [polys[i] for i in order]
    shp = [shapely.Polygon(p) for p in polys]
    reps = [p[0] for p in polys]  # disjoint curves: any vertex decides containment
    tree = shapely.STRtree(shp)
    depth = [0] * len(polys)
    parent: list[int | None] = [None] * len(polys)
    for j, q in enumerate(reps):
        cand = tree.query(shapely.Point(q), predicate="intersects")
        containers = [int(i) for i in cand if i != j and areas[order[i]] > areas[order[j]]]
        containers = [i for i in containers if shapely.contains_xy(shp[i], *q)]
        depth[j] = len(containers)
        if containers:
            parent[j] = min(containers, key=lambda i: areas[order[i]])
    out = []
    for j, p in enumerate(polys):
        ccw = signed_area(p) > 0
        want_ccw = depth[j] % 2 == 0
        q = p if ccw == want_ccw else p[::-1].copy()
        out.append(Contour(q, closed=True, depth=depth[j], parent=parent[j]))
    for p in open_curves or []:
        out.append(Contour(np.asarray(p, dtype=np.float64), closed=False))
    return out


def resample(points: np.ndarray, spacing: float, *, closed: bool) -> np.ndarray:
    """Resample a polyline at (nearly) uniform arc-length spacing.

    Parameters
    ----------
    points : ndarray of shape (M, 2)
    spacing : float
    closed : bool

    Returns
    -------
    ndarray of shape (K, 2)

    Examples
    --------
    >>> resample(np.array([[0.0, 0.0], [10.0, 0.0]]), 2.5, closed=False)[:, 0].tolist()
    [0.0, 2.5, 5.0, 7.5, 10.0]
    """
    p = np.asarray(points, dtype=np.float64)
    q = np.vstack([p, p[:1]]) if closed else p
    seg = np.linalg.norm(np.diff(q, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    n = max(round(total / spacing), 3 if closed else 1)
    t = np.linspace(0.0, total, n, endpoint=not closed) if closed else np.linspace(0, total, n + 1)
    return np.column_stack([np.interp(t, s, q[:, 0]), np.interp(t, s, q[:, 1])])

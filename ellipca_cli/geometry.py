"""Shared geometric helpers, each written once and used everywhere.

- :func:`second_moments`, :func:`principal_axes` (and its scalar twin
  :func:`principal_axes_scalar`), :func:`pca`: PCA of a planar point set, in the closed
  form of the 2×2 covariance (Sect. 3.1 of the paper: ρ = (λ1 − λ2)/(λ1 + λ2)); used
  by the scale estimate and the tracer. (The corner sharpening's side lines and the
  small sections' moment ellipses call LAPACK's ``eigh``, whose eigenvector signs and
  exact axis-parallel directions their outputs depend on; see the comments there.)
- :func:`circle_rms`: how well one circle explains a point set (the corner sharpening's
  and the refinement's test of a corner against a bend).
- :func:`densify`, :class:`DenseCurves`, :func:`near_curves`: densified polylines, an
  index of them (which curve is nearest a point, and where along it), and the points
  near them (the integration's redundancy, spur and dropped-point counts, the stack
  repair's guides and explained fraction, the refinement's ownership, the SDF loft).
- :func:`filled`, :func:`even_odd_region`: the material of closed rings by even-odd
  nesting (``split=auto``'s reference, the benchmarks' and tests' truth).
- :func:`unique_rows`: exact duplicate points dropped (the tracer's input).
- :func:`polygonal`: the polygons of an overlay, without its stray lines and points.
- :func:`inradius`: the largest circle inside a region (the loft's domes).

:mod:`ellipca_cli.metrics` (evaluation against ground truth) builds on these and serves
the tests and the benchmarks only; no algorithm module imports it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "DenseCurves",
    "circle_rms",
    "densify",
    "even_odd_region",
    "filled",
    "inradius",
    "near_curves",
    "pca",
    "principal_axes",
    "principal_axes_scalar",
    "second_moments",
    "unique_rows",
]


# ---------------------------------------------------------------- PCA


def second_moments(points: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """Centroid and second moments (sums, not means) of a planar point set about it.

    Parameters
    ----------
    points : ndarray of shape (K, 2)

    Returns
    -------
    centroid : ndarray of shape (2,)
    sxx, sxy, syy : float
        Σ dx², Σ dx·dy, Σ dy² over the points, d = point − centroid.

    Examples
    --------
    >>> c, sxx, sxy, syy = second_moments(np.array([[0.0, 0.0], [2.0, 0.0]]))
    >>> c.tolist(), sxx, sxy, syy
    ([1.0, 0.0], 2.0, 0.0, 0.0)
    """
    p = np.asarray(points, dtype=np.float64)
    c = p.mean(axis=0)
    d = p - c
    return c, float(d[:, 0] @ d[:, 0]), float(d[:, 0] @ d[:, 1]), float(d[:, 1] @ d[:, 1])


def principal_axes(
    sxx: np.ndarray | float, sxy: np.ndarray | float, syy: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eigen-decomposition of 2×2 covariances [[sxx, sxy], [sxy, syy]] in closed form.

    With tr = sxx + syy and root = hypot(sxx − syy, 2 sxy) the eigenvalues are
    λ1,2 = (tr ± root)/2 and the major axis is at θ = ½ atan2(2 sxy, sxx − syy); the
    paper's slope-free correlation (Sect. 3.1) is ρ = (λ1 − λ2)/(λ1 + λ2) = root/tr.
    Works elementwise on arrays (any shape) or on scalars (0-d results).

    Parameters
    ----------
    sxx, sxy, syy : float or ndarray
        Second moments about the centroid (sums or means: ρ and the axis do not care,
        the eigenvalues scale with them).

    Returns
    -------
    rho : ndarray
        root/tr, 0 where tr ≤ 0 (fewer than two distinct points).
    direction : ndarray of shape (..., 2)
        Unit major axis (cos θ, sin θ); the minor axis is (−sin θ, cos θ).
    lam1, lam2 : ndarray
        Larger and smaller eigenvalue, λ2 clipped at 0.

    Examples
    --------
    >>> rho, v, l1, l2 = principal_axes(2.0, 2.0, 2.0)  # three points on y = x
    >>> float(rho), np.round(v, 4).tolist(), float(l1), float(l2)
    (1.0, [0.7071, 0.7071], 4.0, 0.0)
    """
    sxx, sxy, syy = (np.asarray(a, dtype=np.float64) for a in (sxx, sxy, syy))
    tr = sxx + syy
    diff = sxx - syy
    root = np.hypot(diff, 2.0 * sxy)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where(tr > 0, root / np.where(tr > 0, tr, 1.0), 0.0)
    th = 0.5 * np.arctan2(2.0 * sxy, diff)
    direction = np.stack([np.cos(th), np.sin(th)], axis=-1)
    return rho, direction, 0.5 * (tr + root), np.maximum(0.5 * (tr - root), 0.0)


def principal_axes_scalar(sxx: float, sxy: float, syy: float) -> tuple[float, float, float, float]:
    """:func:`principal_axes` of one covariance, in Python floats: ρ, ux, uy and λ2.

    The same closed form, for the tracer's inner loop, where each step fits a support of
    a few dozen points and numpy's per-call overhead (about a microsecond a ufunc on a
    scalar) would cost more than the arithmetic. :mod:`math`'s hypot and atan2 may
    differ from numpy's in the last bit; the tests check that the two agree to 1e-12.

    Examples
    --------
    >>> principal_axes_scalar(2.0, 0.0, 0.0)
    (1.0, 1.0, 0.0, 0.0)
    """
    tr = sxx + syy
    if tr <= 0.0:
        return 0.0, 1.0, 0.0, 0.0
    diff = sxx - syy
    root = math.hypot(diff, 2.0 * sxy)
    th = 0.5 * math.atan2(2.0 * sxy, diff)
    return root / tr, math.cos(th), math.sin(th), max(0.5 * (tr - root), 0.0)


def pca(points: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """PCA of a planar point set: ``[ρ, p, v] = pca(S)`` of Algorithm 1.

    Parameters
    ----------
    points : ndarray of shape (K, 2)

    Returns
    -------
    rho : float
        (λ1 − λ2)/(λ1 + λ2) in [0, 1]; 0 for fewer than 2 distinct points.
    centroid : ndarray of shape (2,)
    direction : ndarray of shape (2,)
        Unit principal direction (sign arbitrary).

    Examples
    --------
    >>> rho, c, v = pca(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]))
    >>> round(rho, 6), c.tolist(), np.round(np.abs(v), 4).tolist()
    (1.0, [1.0, 1.0], [0.7071, 0.7071])
    """
    c, sxx, sxy, syy = second_moments(points)
    rho, v, _, _ = principal_axes(sxx, sxy, syy)
    return float(rho), c, v


def circle_rms(points: np.ndarray) -> float:
    """RMS radial residual of the algebraic (Kasa) least-squares circle of a point set.

    The points are centred and scaled first, so the fit is scale-invariant; a bend is
    an arc, which this circle fits as well as the noise allows (the corner tests
    compare two lines against it).

    Parameters
    ----------
    points : ndarray of shape (K, 2)
        At least three points.

    Returns
    -------
    float
        In the points' units.

    Examples
    --------
    >>> t = np.linspace(0.0, 2.0, 9)
    >>> round(circle_rms(np.c_[5 * np.cos(t), 5 * np.sin(t)]), 12)
    0.0
    >>> circle_rms(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0], [2.0, 2.0]])) > 0.05
    True
    """
    q = np.asarray(points, dtype=np.float64)
    m = q.mean(axis=0)
    scale = max(float(np.abs(q - m).max()), 1e-300)
    z = (q - m) / scale
    A = np.column_stack([2 * z, np.ones(len(z))])
    sol, *_ = np.linalg.lstsq(A, (z**2).sum(axis=1), rcond=None)
    rad = math.sqrt(max(float(sol[2] + sol[0] ** 2 + sol[1] ** 2), 0.0))
    return float(np.sqrt(np.mean((np.hypot(*(z - sol[:2]).T) - rad) ** 2))) * scale


# ---------------------------------------------------------------- polylines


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


@dataclass(frozen=True, eq=False)
class DenseCurves:
    """Polylines densified every ``step`` and indexed (one cKDTree over all of them).

    Attributes
    ----------
    points : ndarray of shape (M, 2)
        The dense samples of every curve (:func:`densify`), curve after curve.
    owner : ndarray of int, shape (M,)
        Which curve each sample lies on (its index in the list given).
    arc : ndarray of shape (M,)
        Arc position of each sample along its curve (0 at the curve's first vertex).
    tree : cKDTree or None
        Over ``points``; None without any.

    Examples
    --------
    >>> dc = DenseCurves.of([(np.array([[0.0, 0], [4, 0]]), False)], step=1.0)
    >>> d, i = dc.tree.query([[2.2, 0.5]])
    >>> int(dc.owner[i[0]]), float(dc.arc[i[0]])
    (0, 2.0)
    """

    points: np.ndarray
    owner: np.ndarray
    arc: np.ndarray
    tree: cKDTree | None

    @classmethod
    def of(cls, curves: list[tuple[np.ndarray, bool]], *, step: float) -> DenseCurves:
        """Densify ``(points, closed)`` curves every ``step`` and index them."""
        dense = [densify(p, closed=c, step=step) for p, c in curves]
        if not dense:
            z = np.zeros(0)
            return cls(np.zeros((0, 2)), z.astype(np.int64), z, None)
        owner = np.concatenate([np.full(len(d), k) for k, d in enumerate(dense)])
        arc = np.concatenate(
            [np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(d, axis=0).T))]) for d in dense]
        )
        pts = np.vstack(dense)
        return cls(pts, owner, arc, cKDTree(pts))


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
    d, _ = DenseCurves.of(curves, step=step).tree.query(pts, distance_upper_bound=within)
    return np.isfinite(d)


# ---------------------------------------------------------------- points


def unique_rows(p: np.ndarray) -> np.ndarray:
    """``np.unique(p, axis=0)`` for (N, 2) floats, by a lexsort (several times faster).

    Parameters
    ----------
    p : ndarray of shape (N, 2)

    Returns
    -------
    ndarray of shape (M, 2)
        The distinct rows in lexicographic order (x, then y).

    Examples
    --------
    >>> unique_rows(np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 0.0]])).tolist()
    [[0.0, 2.0], [1.0, 0.0]]
    """
    if len(p) < 2:
        return p.copy()
    q = p[np.lexsort((p[:, 1], p[:, 0]))]
    keep = np.ones(len(q), dtype=bool)
    keep[1:] = (q[1:] != q[:-1]).any(axis=1)
    return q[keep]


# ---------------------------------------------------------------- regions


def filled(ring: np.ndarray):
    """Fill a closed ring: its polygon (shapely), made valid where the ring crosses itself.

    Parameters
    ----------
    ring : ndarray of shape (M, 2)
        M ≥ 3; the first vertex is not repeated.

    Returns
    -------
    shapely Polygon or MultiPolygon

    Examples
    --------
    >>> bow = np.array([[0.0, 0], [2, 2], [2, 0], [0, 2]])  # a bow tie
    >>> g = filled(bow)
    >>> g.geom_type, g.area
    ('MultiPolygon', 2.0)
    """
    import shapely

    g = shapely.Polygon(ring)
    return g if g.is_valid else polygonal(shapely.make_valid(g))


def even_odd_region(rings: list[np.ndarray]):
    """Return the even-odd region of closed rings: points inside an odd number of them.

    The symmetric difference of the rings' filled polygons (:func:`filled`), so nesting
    needs no depths: a ring inside one other is a hole, inside two an island.

    Parameters
    ----------
    rings : list of ndarray of shape (M, 2)
        Closed rings (first vertex not repeated); rings of fewer than 3 vertices bound
        nothing and are skipped.

    Returns
    -------
    shapely geometry
        An empty Polygon when no ring bounds anything.

    Examples
    --------
    >>> sq = np.array([[0.0, 0], [4, 0], [4, 4], [0, 4]])
    >>> even_odd_region([sq, sq / 4 + 1]).area
    15.0
    >>> even_odd_region([]).is_empty
    True
    """
    import shapely

    geom = None
    for r in rings:
        if len(r) < 3:
            continue
        p = filled(r)
        geom = p if geom is None else polygonal(shapely.symmetric_difference(geom, p))
    return shapely.Polygon() if geom is None else polygonal(geom)


def polygonal(geom):
    """Return the polygonal part of a shapely geometry (a (Multi)Polygon, maybe empty).

    ``make_valid`` of a ring with a zero-width spike (out and back along one line) gives
    a GeometryCollection of a polygon and that line, and a collection has no boundary:
    region code keeps only the polygons.

    Examples
    --------
    >>> import shapely
    >>> line = shapely.LineString([(2, 0), (3, 0)])
    >>> g = shapely.GeometryCollection([shapely.box(0, 0, 1, 1), line])
    >>> polygonal(g).geom_type, polygonal(g).area
    ('Polygon', 1.0)
    """
    import shapely

    if geom is None or geom.is_empty:
        return shapely.Polygon()
    if geom.geom_type in ("Polygon", "MultiPolygon"):
        return geom
    parts = [g for g in shapely.get_parts(geom) if g.geom_type in ("Polygon", "MultiPolygon")]
    return shapely.union_all(parts) if parts else shapely.Polygon()


def inradius(geom) -> float:
    """Radius of the largest circle inside a polygonal region (0 when there is none).

    Parameters
    ----------
    geom : shapely geometry or None
        A (Multi)Polygon; None, an empty geometry or one GEOS cannot handle give 0.

    Returns
    -------
    float

    Examples
    --------
    >>> import shapely
    >>> round(inradius(shapely.box(0, 0, 4, 2)), 6)
    1.0
    """
    import shapely

    if geom is None or geom.is_empty:
        return 0.0
    try:
        return float(shapely.maximum_inscribed_circle(geom).length)
    except shapely.errors.GEOSException:
        return 0.0

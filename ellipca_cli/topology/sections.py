"""Sections too small to trace: compact clusters and loops tighter than the support.

A cluster of points whose extent is at most ``small_extent`` R is too small for a
support of radius R to trace well (it cuts the bends by R²/(6r), and may not close at
all): :func:`fit_small_sections` gives it the best of three fitted loops (direct
least-squares ellipse, least-squares circle, the moments' ellipse). Rings of points
that no curve explains (the inner loop of a limaçon under heavy noise, which no
support narrower than the band can see) get theirs, kept clear of the other curves.
A speck smaller than the noise, apart from the rest of the sample (the tip of an
antenna in a slab of a scan), is a dot: its loop is its points' own spread. A traced
ring as small, but within a support of another section (two small circles side by
side), gets its fitted loop where the loop fits its points better
(:func:`refit_small_rings`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import densify, near_curves
from ..params import Tuning
from .curves import Curve

__all__ = ["fit_small_sections", "fit_sparse_sections", "refit_small_rings"]


def _ellipse(
    sub: np.ndarray, noise: float, tn: Tuning, dot: float | None = None
) -> np.ndarray | None:
    """Fit a closed 24-gon on the ellipse through a small cluster (None: a stroke, not a loop).

    Three candidates, and the one nearest the points for its parameters wins (Schwarz's
    criterion on the mean squared distance): the direct least-squares ellipse of
    scikit-image's EllipseModel (Halir and Flusser), the least-squares circle of its
    CircleModel (steadier on a few noisy points of a round section), and the ellipse of
    the cluster's moments (an ellipse of semi-axes a ≥ b sampled evenly, with noise of
    half-width w, has covariance eigenvalues a²/2 + w²/3 and b²/2 + w²/3). The fits use
    where the points are, the moments also how they are spread along the loop, which
    random positions make uneven. The cluster is centred and scaled first, so the fits
    are scale-invariant. Not the median distance alone: it lets an ellipse win on a
    round section by a hair, and the moments' ellipse of a circle at random positions
    is as uneven as the positions.
    """
    import shapely

    ctr = sub.mean(axis=0)
    d = sub - ctr
    # LAPACK's eigh rather than geometry.principal_axes: the axes' signs (eigh's
    # convention) set where the moments' ring starts and which way it runs, and the
    # loft tiles from there; the closed form gives the same ring from another vertex,
    # which moved the hand mesh's volume by 1.4e-5 (kept as it is, to change no output)
    lam, vec = np.linalg.eigh(d.T @ d / len(sub))  # ascending: minor axis first
    if dot is not None and float(np.hypot(*d.T).max()) <= dot:
        # a section smaller than the noise: the points' own spread is all there is
        ab = np.sqrt(2.0 * np.maximum(lam, 0.0))
    else:
        ab = np.sqrt(np.maximum(2.0 * (lam - noise * noise / 3.0), 0.0))
    if ab[1] <= 0 or ab[0] < tn.small_min_aspect * ab[1]:
        return None
    th = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    scale = float(ab[1])
    x = d / scale
    ref = ab / scale
    cands = [np.cos(th)[:, None] * ref[1] * vec[:, 1] + np.sin(th)[:, None] * ref[0] * vec[:, 0]]
    fits = []
    for fit in (_fit_ellipse, _fit_circle):
        c = fit(x, th)
        # a fit far from the moments' size or centre is a degenerate conic, not a loop
        if c is not None:
            r = np.hypot(*(c - c.mean(axis=0)).T)
            if (
                np.hypot(*c.mean(axis=0)) <= 0.5
                and 0.5 * ref[0] <= r.min()
                and r.max() <= 2.0 * ref[1]
            ):
                cands.append(c)
                fits.append(fit)
    # the nearest to the points for the parameters it spends (Schwarz's criterion:
    # n log(mean d²) + k log n; a circle has 3, an ellipse 5), so that an ellipse's two
    # more parameters must buy a fit a round section cannot give
    pts = shapely.points(x)
    k = [5, *(3 if f is _fit_circle else 5 for f in fits)]
    m = len(x)
    err = [
        m * np.log(max(float(np.mean(shapely.distance(pts, shapely.LinearRing(c)) ** 2)), 1e-24))
        + kc * np.log(m)
        for c, kc in zip(cands, k, strict=True)
    ]
    best = cands[int(np.argmin(err))]
    # an n-gon inscribed in the ellipse holds n sin(2π/n) / 2π of its area (1.1 % short
    # for 24): grown about its centre by the root of the inverse, it holds all of it,
    # its vertices as far outside the ellipse as its edges' middles are inside
    n = len(th)
    grow = float(np.sqrt(2.0 * np.pi / (n * np.sin(2.0 * np.pi / n))))
    mid = best.mean(axis=0)
    return ctr + scale * (mid + grow * (best - mid))


def _fit_ellipse(x: np.ndarray, th: np.ndarray) -> np.ndarray | None:
    """Direct least-squares ellipse through x, as a polygon at angles th (None: failed)."""
    from skimage.measure import EllipseModel

    if hasattr(EllipseModel, "from_estimate"):
        model = EllipseModel.from_estimate(x)
        if not model:
            return None
        (xc, yc), (a, b), theta = model.center, model.axis_lengths, model.theta
    else:  # scikit-image < 0.26
        model = EllipseModel()
        if not model.estimate(x):
            return None
        xc, yc, a, b, theta = model.params
    vals = np.array([xc, yc, a, b, theta], dtype=np.float64)
    if not np.all(np.isfinite(vals)):
        return None
    c, s = np.cos(vals[4]), np.sin(vals[4])
    loc = np.column_stack([vals[2] * np.cos(th), vals[3] * np.sin(th)])
    return vals[:2] + loc @ np.array([[c, s], [-s, c]])


def _fit_circle(x: np.ndarray, th: np.ndarray) -> np.ndarray | None:
    """Least-squares circle through x, as a polygon at angles th (None: failed)."""
    from skimage.measure import CircleModel

    if hasattr(CircleModel, "from_estimate"):
        model = CircleModel.from_estimate(x)
        if not model:
            return None
        (xc, yc), r = model.center, model.radius
    else:  # scikit-image < 0.26
        model = CircleModel()
        if not model.estimate(x):
            return None
        xc, yc, r = model.params
    vals = np.array([xc, yc, r], dtype=np.float64)
    if not np.all(np.isfinite(vals)) or vals[2] <= 0:
        return None
    # the radius about that centre that the points' distances give: the algebraic
    # fit's r² is their mean squared distance, which noise across the curve (of
    # variance σ²) makes r² + σ², a section a few noise widths across grown by σ²/2r
    vals[2] = float(np.mean(np.hypot(x[:, 0] - vals[0], x[:, 1] - vals[1])))
    return vals[:2] + vals[2] * np.column_stack([np.cos(th), np.sin(th)])


def _components(pts: np.ndarray, link: float) -> tuple[np.ndarray, int, np.ndarray, np.ndarray]:
    """Points in lexicographic order, their components at distance link, and the order.

    The order (indices into ``pts``) makes the clusters' order (and so which fitted
    loop is placed first) independent of the input's order.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    order = np.lexsort((pts[:, 1], pts[:, 0]))
    pts = pts[order]
    pairs = cKDTree(pts).query_pairs(link, output_type="ndarray")
    n = len(pts)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    ncomp, lab = connected_components(graph, directed=False)
    return pts, ncomp, lab, order


def _compact_loops(
    pts: np.ndarray, link: float, R: float, noise: float, tn: Tuning, *, isolated: bool = False
):
    """Yield (points, fitted loop or None, indices into ``pts``) of the compact clusters.

    A cluster is a connected component at distance ``link``; compact, when all its
    points lie within ``small_extent`` R of their centroid. A loop is fitted where it
    has at least ``small_min_points`` points and is not a stroke (:func:`_ellipse`
    gives a loop); only those are yielded, unless ``isolated`` (clusters of the whole
    sample), when every compact cluster is, and a cluster may be a dot: a section
    smaller than the noise (within ``small_dot_bands`` noise bands of its centroid).
    A dot is told from noise only by lying apart, so it must be no wider than
    ``small_dot_apart`` of the empty space round it, and other points must be there
    to show it.
    """
    pts, ncomp, lab, order = _components(pts, link)
    groups = np.split(np.argsort(lab, kind="stable"), np.cumsum(np.bincount(lab))[:-1])
    dots = isolated and ncomp > 1
    for idx in groups:
        sub = pts[idx]
        extent = float(np.hypot(*(sub - sub.mean(axis=0)).T).max())
        if extent > tn.small_extent * R:
            continue
        dot = None
        if dots and len(sub) >= tn.small_min_points and extent <= tn.small_dot_bands * 2 * noise:
            # the empty space round it: to the nearest point of another cluster
            others = np.ones(len(pts), dtype=bool)
            others[idx] = False
            apart = float(cKDTree(pts[others]).query(sub)[0].min())
            dot = min(tn.small_dot_bands * 2.0 * noise, tn.small_dot_apart * apart)
        ell = _ellipse(sub, noise, tn, dot) if len(sub) >= tn.small_min_points else None
        if ell is not None or isolated:
            yield sub, ell, order[idx]


def fit_small_sections(
    curves: list[Curve],
    points: np.ndarray,
    *,
    radius: float,
    noise: float,
    band: float | None = None,
    tuning: Tuning | None = None,
) -> tuple[list[Curve], int]:
    """Give each compact cluster of points a small closed contour: its fitted ellipse.

    A cluster is a connected component of the points at linking distance R. One whose
    extent (largest distance from its centroid) is at most ``small_extent`` R is too
    small for a support to trace well: a support of radius R on a loop of radius r ≲ 2R
    cuts its bends by R²/(6r) and may not close at all. Its contour is the best of the
    direct least-squares ellipse, the least-squares circle and the ellipse of its
    moments (:func:`_ellipse`), 24 vertices, and it replaces whatever curves the trace
    made of the cluster, and any open curve that is only a jump between such clusters
    (near no other point, far from every point for most of its length). A cluster
    thinner than ``small_min_aspect`` (a short stroke of points, not a section) or
    with fewer than ``small_min_points`` points is left as it is; one smaller than the
    noise, apart from the other points, is a dot (:func:`_compact_loops`).

    With ``band`` given, compact rings of the points that no curve explains (loops
    tighter than the support) also get their ellipse, clear of the other curves.

    Parameters
    ----------
    curves : list of (ndarray, bool)
    points : ndarray of shape (N, 2)
    radius, noise : float
        Support radius and noise half-width (input units).
    band : float, optional
        Half-width of the noise band (input units); enables the unexplained rings.
    tuning : Tuning, optional

    Returns
    -------
    curves : list of (ndarray, bool)
    added : int
        Number of ellipses fitted.

    Examples
    --------
    >>> t = np.random.default_rng(0).uniform(0, 2 * np.pi, 30)
    >>> dot = np.column_stack([np.cos(t), np.sin(t)]) * 2.0
    >>> out, n = fit_small_sections([], dot, radius=2.0, noise=0.0)
    >>> n, out[0][1], bool(np.abs(np.hypot(*out[0][0].T) - 2).max() < 0.25)
    (1, True, True)
    """
    import shapely

    tn = tuning or Tuning()
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) < tn.small_min_points:
        return curves, 0
    R = float(radius)
    # linked at one support: the gaps of a few dozen points at random positions (under
    # heavy noise too) do not split a section; sections closer than R are beyond what
    # the support can tell apart anyway
    out = list(curves)
    added = 0
    compact = list(_compact_loops(pts, R, R, noise, tn, isolated=True))
    loops = [(sub, ell) for sub, ell, _ in compact if ell is not None]
    if not loops:
        return _unexplained(out, pts, R, band, noise, tn)
    # an open curve near no point but the compact clusters', and far from every point
    # for most of its length (a trace that jumped from one speck towards the next
    # across the empty space between them), is the trace's attempt at them; an open
    # section whose sample falls into compact arcs runs along its points
    hit = np.zeros(len(pts), dtype=bool)
    for _, _, members in compact:
        hit[members] = True
    rest = cKDTree(pts[~hit]) if (~hit).any() else None
    every = cKDTree(pts)

    def attempt(p: np.ndarray, closed: bool) -> bool:
        if closed:
            return False  # a ring through several clusters is a section of its own
        d = densify(p, closed=False, step=0.5 * R)
        if rest is not None and np.isfinite(rest.query(d, distance_upper_bound=R)[0]).any():
            return False
        return float(np.isfinite(every.query(d, distance_upper_bound=R)[0]).mean()) < 0.5

    for sub, ell in loops:
        hull = shapely.MultiPoint(sub).convex_hull.buffer(R)
        keep, clash = [], False
        for p, cl in out:
            g = shapely.LinearRing(p) if cl and len(p) >= 3 else shapely.LineString(p)
            if hull.covers(g) or (g.intersects(hull) and attempt(p, cl)):
                continue  # the trace's own attempt at this cluster
            if g.intersects(shapely.Polygon(ell)):
                clash = True  # another curve runs through: not an isolated section
                break
            keep.append((p, cl))
        if clash:
            continue
        out = [*keep, (ell, True)]
        added += 1
    out, n_loops = _unexplained(out, pts, R, band, noise, tn)
    return out, added + n_loops


def _unexplained(
    curves: list[Curve], pts: np.ndarray, R: float, band: float | None, noise: float, tn: Tuning
) -> tuple[list[Curve], int]:
    """:func:`_unexplained_loops` where ``band`` is given and there are curves."""
    if band is None or not curves:
        return curves, 0
    return _unexplained_loops(curves, pts, R, band, noise, tn)


def _all_round(sub: np.ndarray, centre, tn: Tuning) -> bool:
    """Whether points lie all round ``centre``: in ``small_min_sectors`` of 12 sectors."""
    d = sub - np.asarray(centre, dtype=np.float64)
    ang = np.arctan2(d[:, 1], d[:, 0])
    sectors = np.unique(np.floor((ang + np.pi) / (2 * np.pi) * 12).astype(int) % 12)
    return len(sectors) >= tn.small_min_sectors


def _unexplained_loops(
    curves: list[Curve], pts: np.ndarray, R: float, band: float, noise: float, tn: Tuning
) -> tuple[list[Curve], int]:
    """Fit a loop to each compact ring of points that no curve explains.

    A loop tighter than the support (the inner loop of a limaçon under heavy noise: the
    support must be wider than the noise band, and the band nearly fills the loop) is
    never seeded, so its points stay unexplained beside the curve it touches. A compact
    cluster of them (extent ≤ ``small_extent`` R, at least ``small_min_points``) that
    lies on an ellipse (median residual within the band, points all round it:
    ``small_min_sectors`` of 12 sectors) gets that ellipse, kept clear of the other
    curves by a quarter of the band; it must keep most of its area (``small_keep``).
    """
    import shapely

    free = ~near_curves(pts, curves, within=band, step=0.5 * band)
    q = pts[free]
    if len(q) < tn.small_min_points:
        return curves, 0
    out = list(curves)
    added = 0
    for sub, ell, _ in _compact_loops(q, 0.5 * R, R, noise, tn):
        poly = shapely.Polygon(ell)
        # a ring, not a scatter: points near the ellipse, all round it
        ring = shapely.LinearRing(ell)
        resid = shapely.distance(shapely.points(sub), ring)
        if float(np.median(resid)) > band or not _all_round(sub, poly.centroid.coords[0], tn):
            continue
        others = [
            shapely.LinearRing(p) if cl and len(p) >= 3 else shapely.LineString(p) for p, cl in out
        ]
        clear = poly.difference(shapely.union_all(others).buffer(0.25 * band))
        parts = [g for g in getattr(clear, "geoms", [clear]) if g.geom_type == "Polygon"]
        if not parts:
            continue
        big = max(parts, key=lambda g: g.area)
        if big.area < tn.small_keep * poly.area:
            continue
        rim = np.asarray(big.exterior.coords)[:-1]
        out.append((rim, True))
        added += 1
    return out, added


def refit_small_rings(
    curves: list[Curve],
    points: np.ndarray,
    *,
    radius: float,
    noise: float,
    band: float,
    fitted: set[int] = frozenset(),
    pins: np.ndarray | None = None,
    tuning: Tuning | None = None,
) -> tuple[list[Curve], int]:
    """Replace a traced ring too small for the support by its fitted loop where that fits better.

    A closed curve whose vertices all lie within ``small_extent`` R of their centroid
    was traced by a support that cuts its bends (by R²/(6r) on a radius r) and spaces
    its vertices a step apart; :func:`fit_small_sections` did not fit it whole because
    another section lies within one support of it (two small circles side by side, the
    inner loop of a limaçon). Its own points (within R of it and nearer it than any
    other curve, all round it: ``small_min_sectors`` of 12) get the fits of
    :func:`_ellipse`, where another curve lies within two supports of it; the best
    replaces the ring where the points lie nearer it, at
    the median and at the 90th percentile of their distances (a stadium or a polygon
    traced with its corners keeps its ring), and it keeps a quarter band clear of
    every other curve and of the loops fitted before it. ``fitted`` are the indices
    of curves fitted already; a ring
    through one of ``pins`` (the crossings split, within a band) keeps its vertex
    there, so it is not fitted: a lens or a limaçon's inner loop has a tip there, and
    its neighbours meet it there. O(N log N) in the points and curves' vertices.
    """
    import shapely

    tn = tuning or Tuning()
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    R = float(radius)
    small = [
        k
        for k, (p, c) in enumerate(curves)
        if c
        and k not in fitted
        and len(p) >= 3
        and float(np.hypot(*(p - p.mean(axis=0)).T).max()) <= tn.small_extent * R
    ]
    if not small or len(pts) < tn.small_min_points:
        return curves, 0
    geoms = [
        shapely.LinearRing(p) if c and len(p) >= 3 else shapely.LineString(p) for p, c in curves
    ]
    tree = shapely.STRtree(geoms)
    if pins is not None and len(pins):
        pinned = set(
            tree.query(
                shapely.points(np.asarray(pins).reshape(-1, 2)), predicate="dwithin", distance=band
            )[1].tolist()
        )
        small = [k for k in small if k not in pinned]
        if not small:
            return curves, 0
    src, owner = tree.query_nearest(shapely.points(pts), max_distance=R)
    order = np.argsort(owner, kind="stable")
    cut = np.searchsorted(owner[order], np.arange(len(curves) + 1))
    out = list(curves)
    placed: list = []  # the loops fitted so far, which replace their rings
    n = 0
    for k in small:
        if not np.any(tree.query(geoms[k], predicate="dwithin", distance=2.0 * R) != k):
            continue  # alone: fit_small_sections would have fitted it, had it been one
        sub = pts[src[order[cut[k] : cut[k + 1]]]]
        if len(sub) < tn.small_min_points:
            continue
        if not _all_round(sub, curves[k][0].mean(axis=0), tn):
            continue
        ell = _ellipse(sub, noise, tn)
        if ell is None:
            continue
        fit = shapely.LinearRing(ell)
        g = shapely.points(sub)
        d_fit, d_ring = shapely.distance(g, fit), shapely.distance(g, geoms[k])
        if np.any(np.percentile(d_fit, [50, 90]) >= np.percentile(d_ring, [50, 90])):
            continue
        near = tree.query(fit, predicate="dwithin", distance=0.25 * band)
        if np.any(near != k) or any(shapely.dwithin(fit, f, 0.25 * band) for f in placed):
            continue
        if not shapely.Polygon(ell).is_valid:
            continue
        out[k] = (ell, True)
        placed.append(fit)
        n += 1
    return out, n


def fit_sparse_sections(
    curves: list[Curve], points: np.ndarray, *, tuning: Tuning | None = None
) -> tuple[list[Curve], int]:
    """Last resort for a slice of closed sections that closed nothing: one loop per cluster.

    A slice of a few dozen points or fewer (a mesh's vertices cut into thin slabs: an
    ant's legs as three or four vertices each) is too sparse for any support: the scale
    the tracer estimates from it spans several sections, and nothing closes. Its points
    still fall into clusters, each a section seen at a few of its boundary points: the
    components of the points linked within ``sparse_link`` times their median
    nearest-neighbour distance (a leg's vertices lie a few tenths apart, legs five
    units). A cluster gets the ellipse of its moments (points spread round an ellipse
    of semi-axes a ≥ b have covariance eigenvalues a²/2 and b²/2), no thinner than
    ``small_min_aspect`` of its length, as a 24-gon, when

    - it has at least ``sparse_min_points`` points and fewer than ``small_min_points``
      (a larger cluster was offered a fit by :func:`fit_small_sections`, and one that
      got none is a noise blob or a stroke, not a section);
    - it lies apart: the nearest point of another cluster of ``sparse_min_points`` or
      more ``sparse_apart`` times its width away (a curve's stretch between random
      gaps lies about as near the next as it is wide; a stray vertex or two beside a
      section may be its own, and says nothing);
    - no curve the trace left runs within the linking distance of it (its points).

    A single cluster (scattered points, one curve) is no sign of sections, and gets
    nothing. Larger loops are placed first; a loop that would touch one placed before,
    or a curve, is left out. Deterministic: the clusters come in the points'
    lexicographic order.

    Parameters
    ----------
    curves : list of (ndarray, bool)
        The slice's curves (none of them closed).
    points : ndarray of shape (N, 2)
    tuning : Tuning, optional

    Returns
    -------
    curves : list of (ndarray, bool)
        ``curves`` and the loops.
    added : int
        Number of loops.

    Examples
    --------
    Three clusters of three vertices each, far apart:

    >>> tri = np.array([[0.0, 0.0], [1.0, 0.2], [0.4, 0.9]])
    >>> pts = np.vstack([tri, tri + [8.0, 0.0], tri + [0.0, 8.0]])
    >>> out, n = fit_sparse_sections([], pts)
    >>> n, all(c for _, c in out)
    (3, True)
    """
    import shapely

    tn = tuning or Tuning()
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]
    if len(pts) < tn.sparse_min_points:
        return curves, 0
    nn = cKDTree(pts).query(pts, k=2)[0][:, 1]
    if not np.any(nn > 0):
        return curves, 0
    link = tn.sparse_link * float(np.median(nn[nn > 0]))
    pts, ncomp, lab, _ = _components(pts, link)
    if ncomp < 2:
        return curves, 0  # one cluster: scattered points, or one curve, not sections
    lines = [
        shapely.LinearRing(p) if cl else shapely.LineString(p) for p, cl in curves if len(p) >= 2
    ]
    near_line = (
        np.min(np.stack([shapely.distance(shapely.points(pts), g) for g in lines]), axis=0) <= link
        if lines
        else np.zeros(len(pts), dtype=bool)
    )
    # each point's nearest point of another cluster of sparse_min_points or more (a
    # stray vertex or two beside a section may be its own, and says nothing)
    # among its small_min_points + 1 nearest such points (a candidate has fewer points
    # than small_min_points, so one of them lies outside it): one index, O(N log N)
    size = np.bincount(lab, minlength=ncomp)
    big = np.flatnonzero(size[lab] >= tn.sparse_min_points)
    outside = np.full(len(pts), np.inf)
    if len(big):
        kb = min(len(big), tn.small_min_points + 1)
        db, jb = cKDTree(pts[big]).query(pts, k=kb)
        db, jb = db.reshape(len(pts), kb), jb.reshape(len(pts), kb)
        outside = np.where(lab[big][jb] != lab[:, None], db, np.inf).min(axis=1)
    th = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    grow = float(np.sqrt(2.0 * np.pi / (24 * np.sin(2.0 * np.pi / 24))))
    loops = []
    by = np.argsort(lab, kind="stable")
    cuts = np.searchsorted(lab[by], np.arange(ncomp + 1))
    for c in range(ncomp):
        members = by[cuts[c] : cuts[c + 1]]
        sub = pts[members]
        if not tn.sparse_min_points <= len(sub) < tn.small_min_points:
            # a larger cluster had its chance at a fit (fit_small_sections): one that
            # got none is no section (a noise blob, a stroke)
            continue
        wide = float(np.max(np.hypot(*(sub[:, None, :] - sub[None, :, :]).T)))
        if float(outside[members].min()) < tn.sparse_apart * max(wide, link):
            # not apart from the rest: a stretch of a curve between gaps, not a section
            continue
        if near_line[members].any():
            continue  # a curve the trace left open runs through it: its points, not a section
        ctr = sub.mean(axis=0)
        d = sub - ctr
        lam, vec = np.linalg.eigh(d.T @ d / len(sub))
        a = float(np.sqrt(2.0 * max(lam[1], 0.0)))
        if a <= 0:
            continue
        b = max(float(np.sqrt(2.0 * max(lam[0], 0.0))), tn.small_min_aspect * a)
        ring = ctr + grow * (
            np.cos(th)[:, None] * a * vec[:, 1] + np.sin(th)[:, None] * b * vec[:, 0]
        )
        loops.append((a * b, c, ring))
    placed = list(lines)
    out = list(curves)
    added = 0
    for _, _, ring in sorted(loops, key=lambda x: (-x[0], x[1])):
        g = shapely.Polygon(ring)
        if any(g.intersects(q) for q in placed):
            continue
        placed.append(g)
        out.append((ring, True))
        added += 1
    return out, added

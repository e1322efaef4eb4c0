"""Refinement: move each vertex of a final contour onto a local fit of its own points.

The tracer places a vertex at the centroid of a support of radius R. On a curve of
radius of curvature r that centroid lies about R²/(6 r) towards the centre of curvature,
so traced contours shrink inside every bend (issue 12). Refinement removes that bias
with what the tracer did not have: the contour's own ordering.

Every sample point is owned by the contour nearest to it (within twice the noise band;
farther points are outliers and own nothing). For each vertex p with tangent t (from
its two neighbours) and normal n, the points that its contour owns within h of arc of p
(h = ``refine_window`` R: the contour's own ordering says which stretch of the band is
p's, wherever else the contour passes near) are written in the frame
(u, w) = ((x − p)·t, (x − p)·n) and fitted, in weighted least squares with Gaussian
weights of width h/2 in u, by the parabola w = c₀ + c₁u + c₂u². The parabola models the
curvature, so its value at u = 0 is unbiased to second order where the centroid is not,
and the window can be wider than the tracer's support, which averages the fit's noise
down; the vertex moves to p + c₀ n (moving-least-squares style, one pass).

* **Corners stay sharp.** A vertex where the contour turns by more than
  ``refine_corner_deg`` (a corner placed by the closure or by the corner sharpening),
  and every vertex within R of arc of one, stays where it is: a parabola cannot model a
  corner, and the corner vertex is already the two sides' intersection.
* **Where the fit is not supported, nothing moves**: fewer than ``refine_min_points``
  owned points, or none on one side of the vertex along the tangent. A loop shorter
  than ``refine_min_loop`` R is no traced curve but a small section fitted to its
  points as a whole (an ellipse, :mod:`~ellipca_cli.topology.sections`): it stays.
* **Topology is checked, not assumed.** A refined contour must stay simple, keep its
  orientation, and touch no other contour (refined or not); where it would not, half
  the displacement is tried, then none. No vertex moves farther than the noise band.

Pure: arrays in, arrays out. Constants in :class:`~ellipca_cli.params.Tuning`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .contour import Contour, signed_area
from .geometry import DenseCurves, densify
from .params import Tuning

__all__ = ["RefineResult", "refine_contours"]


@dataclass(frozen=True, eq=False)
class RefineResult:
    """Refined contours and what was done.

    Attributes
    ----------
    contours : list of Contour
        Same order, closed flags, depths and parents as the input.
    mean_displacement : float
        Mean distance a vertex moved, over all vertices (input units).
    moved : int
        Vertices that moved.
    kept : int
        Contours left where they were because a refined version broke the topology.
    vertices_in, vertices_out : int
        Vertices before and after (spacing follows curvature: a vertex goes where the
        chord that replaces it stays within ``refine_chord`` noise bands).
    """

    contours: list[Contour]
    mean_displacement: float
    moved: int
    kept: int
    vertices_in: int = 0
    vertices_out: int = 0


def _frames(p: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return unit tangents, unit normals and turning angles (radians) at the vertices."""
    if closed:
        prev, nxt = np.roll(p, 1, axis=0), np.roll(p, -1, axis=0)
    else:
        prev = np.vstack([p[:1], p[:-1]])
        nxt = np.vstack([p[1:], p[-1:]])
    t = nxt - prev
    t /= np.maximum(np.hypot(*t.T), 1e-300)[:, None]
    n = np.column_stack([-t[:, 1], t[:, 0]])
    a, b = p - prev, nxt - p
    la, lb = np.hypot(*a.T), np.hypot(*b.T)
    ok = (la > 0) & (lb > 0)
    cos = np.ones(len(p))
    cos[ok] = np.einsum("ij,ij->i", a[ok], b[ok]) / (la[ok] * lb[ok])
    turn = np.arccos(np.clip(cos, -1.0, 1.0))
    if not closed:
        turn[[0, -1]] = 0.0
    return t, n, turn


def _frozen(p: np.ndarray, closed: bool, turn: np.ndarray, R: float, limit: float) -> np.ndarray:
    """Vertices within R of arc of a corner (a vertex turning by more than limit)."""
    corner = turn > limit
    if not corner.any():
        return corner
    seg = np.hypot(*np.diff(np.vstack([p, p[:1]]) if closed else p, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(arc[-1])
    s = arc[: len(p)]
    out = np.zeros(len(p), dtype=bool)
    for c in np.flatnonzero(corner):
        d = np.abs(s - s[c])
        if closed:
            d = np.minimum(d, total - d)
        out |= d <= R
    return out


def _arcs(p: np.ndarray, closed: bool) -> tuple[np.ndarray, float]:
    """Arc position of every vertex of p, and the total length."""
    q = np.vstack([p, p[:1]]) if closed else p
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(q, axis=0).T))])
    return arc[: len(p)], float(arc[-1])


def _subdivide(p: np.ndarray, closed: bool, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Return p with its edges split to at most ``step``, and where p's own vertices went.

    The input's vertices are kept (a corner stays a vertex) and the new ones lie on its
    edges: the same polyline, sampled densely enough for the fit to follow a bend
    between two traced vertices (a 24-gon fitted to a small section, too).
    """
    q = np.vstack([p, p[:1]]) if closed else p
    seg = np.hypot(*np.diff(q, axis=0).T)
    n = np.maximum(np.ceil(seg / step).astype(np.int64), 1)
    t = np.concatenate([np.arange(k) / k for k in n])
    i = np.repeat(np.arange(len(seg)), n)
    out = q[i] + (q[i + 1] - q[i]) * t[:, None]
    if not closed:
        out = np.vstack([out, q[-1:]])
    orig = np.concatenate([[0], np.cumsum(n)])[: len(p)]
    return out, orig


def _own_arcs(q: np.ndarray, closed: bool, own: np.ndarray, step: float) -> np.ndarray:
    """Arc position on q of the place nearest to each owned point (q densified every step)."""
    from scipy.spatial import cKDTree

    d = densify(q, closed=closed, step=step)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(d, axis=0).T))])
    _, j = cKDTree(d).query(own)
    a = arc[j]
    if closed:
        a = np.where(a >= arc[-1], a - arc[-1], a)
    return a


def _circle_fits(
    q: np.ndarray,
    closed: bool,
    own: np.ndarray,
    own_arc: np.ndarray,
    R: float,
    active: np.ndarray,
    corners: np.ndarray,
    tn: Tuning,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return each vertex's normal offset onto its local circle fit, its curvature, and a mask.

    For each window h of the ladder R, R√2, 2R, ... up to ``refine_window_max`` R (and
    half a loop), the owned points within h of arc of a vertex, in its tangent frame
    (u, w) and Gaussian-weighted by arc distance (width h/2), are fitted in least
    squares by the circle w = D + B u + A (u² + w²): linear in (D, B, A), exact on
    circles and on lines (A = 0), and its algebraic residual is the distance to the
    circle near the vertex (Pratt's normalisation holds there). The noise adds its
    variance σ² to u² + w² on average, which would put the circle σ² A outside; it is
    taken off. The circle crosses the normal at w = 2 D / (1 + √(1 − 4 A D)).

    Of the windows, a vertex takes the widest whose offset agrees with that of every
    narrower one within ``refine_lepski`` of the narrower one's standard error (Lepski's
    rule): the window grows while the curve is a circle to within the noise, so on gentle
    bends it averages many points, and where the curvature changes it stays narrow.
    """
    m = len(q)
    off, kappa, moved = np.zeros(m), np.zeros(m), np.zeros(m, dtype=bool)
    t, n, _ = _frames(q, closed)
    s, total = _arcs(q, closed)
    hmax = min(tn.refine_window_max * R, 0.5 * total if closed else total)
    levels = [float(h) for h in R * np.sqrt(2.0) ** np.arange(64) if h <= hmax] or [hmax]
    order = np.argsort(own_arc, kind="stable")
    arc, pts = own_arc[order], own[order]
    if closed:  # one more lap either side, so a window may wrap
        arc = np.concatenate([arc - total, arc, arc + total])
        pts = np.vstack([pts, pts, pts])
    lo = np.searchsorted(arc, s - levels[-1], side="left")
    hi = np.searchsorted(arc, s + levels[-1], side="right")
    cnt = np.where(active, hi - lo, 0)
    v = np.flatnonzero(cnt >= tn.refine_min_points)
    if not len(v):
        return off, kappa, moved
    # every (vertex, owned point in its widest window) pair at once
    c = cnt[v]
    loc = np.repeat(np.arange(len(v)), c)
    first = np.repeat(np.cumsum(c) - c, c)
    j = np.repeat(lo[v], c) + (np.arange(int(c.sum())) - first)
    ds = arc[j] - s[v][loc]
    d = pts[j] - q[v][loc]
    u = np.einsum("ij,ij->i", d, t[v][loc])
    w = np.einsum("ij,ij->i", d, n[v][loc])
    X = u * u + w * w
    nv = len(v)
    if len(corners):  # a window stops at the corners either side of its vertex
        cs = np.sort(s[corners])
        if closed:
            cs = np.concatenate([cs - total, cs, cs + total])
        sv = s[v]
        i = np.searchsorted(cs, sv, side="left")
        back = sv - cs[np.maximum(i - 1, 0)]
        fwd = cs[np.minimum(i, len(cs) - 1)] - sv
        if not closed:
            back = np.where(i > 0, back, np.inf)
            fwd = np.where(i < len(cs), fwd, np.inf)
        inside = (ds >= -back[loc]) & (ds <= fwd[loc])
    else:
        inside = np.ones(len(ds), dtype=bool)

    def tot(x):
        return np.bincount(loc, weights=x, minlength=nv)

    fits = []
    sigma2 = None
    for hk in levels:
        a = ds / hk
        wt = np.where((np.abs(a) <= 1.0) & inside, np.exp(-2.0 * a * a), 0.0)
        cols = (np.ones_like(u), u / hk, X / (hk * hk))  # scaled: the normal equations are
        wh = w / hk  # well conditioned at any window
        M = np.empty((nv, 3, 3))
        M2 = np.empty((nv, 3, 3))
        for r_ in range(3):
            for c_ in range(r_, 3):
                prod = cols[r_] * cols[c_]
                M[:, r_, c_] = M[:, c_, r_] = tot(wt * prod)
                M2[:, r_, c_] = M2[:, c_, r_] = tot(wt * wt * prod)
        rhs = np.stack([tot(wt * wh * x) for x in cols], -1)
        sides = np.minimum(tot((wt > 0) & (u > 0)), tot((wt > 0) & (u < 0)))
        S0 = M[:, 0, 0]
        det = np.linalg.det(M)
        neff = S0 * S0 / np.maximum(M2[:, 0, 0], 1e-300)  # the points the fit averages
        good = (sides >= 2) & (neff >= tn.refine_min_points)
        good &= np.abs(det) > 1e-9 * np.maximum(S0, 1e-300) ** 3
        coef = np.zeros((nv, 3))
        cov = np.full(nv, np.inf)
        if good.any():
            inv = np.linalg.inv(M[good])
            coef[good] = np.einsum("kij,kj->ki", inv, rhs[good])
            cov[good] = np.einsum("ki,kij,kj->k", inv[:, 0], M2[good], inv[:, 0])
        res = wh - (coef[loc, 0] + coef[loc, 1] * cols[1] + coef[loc, 2] * cols[2])
        if sigma2 is None:  # the noise, from the narrowest windows' residuals (the contour's)
            var = tot(wt * res * res) * hk * hk / np.maximum(S0, 1e-300)
            ok = good & (neff > 4)
            var = var[ok] * neff[ok] / (neff[ok] - 3.0)
            sigma2 = float(np.median(var)) if len(var) else 0.0
        D = coef[:, 0] * hk - coef[:, 2] / hk * sigma2
        A, B = coef[:, 2] / hk, coef[:, 1]
        disc = 1.0 - 4.0 * A * D
        good &= disc >= 0
        root = np.sqrt(np.where(good, disc, 1.0))
        w0 = np.where(good, 2.0 * D / (1.0 + root), 0.0)
        kap = 2.0 * A / np.sqrt(B * B + root * root)
        se = np.full(nv, np.inf)  # sigma2 is unscaled: D = h coef
        se[good] = np.sqrt(np.maximum(cov[good] * sigma2, 0.0))
        fits.append((w0, se, kap, good))
    # Lepski: the widest window agreeing with every narrower one
    w_pick, k_pick, g_pick = fits[0][0].copy(), fits[0][2].copy(), fits[0][3].copy()
    alive = g_pick.copy()
    for k in range(1, len(fits)):
        wk, _, kk, gk = fits[k]
        agree = alive & gk
        for jj in range(k):
            wj, sj, _, gj = fits[jj]
            agree &= ~gj | (np.abs(wk - wj) <= tn.refine_lepski * sj)
        w_pick[agree], k_pick[agree] = wk[agree], kk[agree]
        alive = agree
    off[v], kappa[v], moved[v] = np.where(g_pick, w_pick, 0.0), k_pick, g_pick
    return off, kappa, moved


def _refine_one(
    p: np.ndarray,
    closed: bool,
    own: np.ndarray,
    R: float,
    band: float,
    tn: Tuning,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return (dense input, refined, curvature, moved) of one contour's vertices.

    The contour is subdivided every ``refine_step`` R first (its vertices kept), then
    ``refine_passes`` times every vertex moves along its normal onto its local circle
    fit (:func:`_circle_fits`), with the frames and the points' arc positions taken
    afresh from the moved contour each time; no vertex ends farther than the band from
    where it started. Vertices within R of arc of a corner stay, and no window reaches
    past a corner (the sides are fitted each on its own points).
    """
    q0, orig = _subdivide(p, closed, tn.refine_step * R)
    m = len(q0)
    kappa = np.zeros(m)
    moved = np.zeros(m, dtype=bool)
    if len(own) < tn.refine_min_points or len(p) < (3 if closed else 2):
        return q0, q0, kappa, moved
    if closed and _arcs(p, closed)[1] < tn.refine_min_loop * R:
        return q0, q0, kappa, moved  # tighter than a support: fitted whole, not traced
    _, _, turn = _frames(p, closed)
    corner = np.zeros(m)
    corner[orig] = turn
    at = np.flatnonzero(corner > np.radians(tn.refine_corner_deg))
    active = ~_frozen(q0, closed, corner, R, np.radians(tn.refine_corner_deg))
    if not active.any():
        return q0, q0, kappa, moved
    q = q0.copy()
    step = 0.25 * band
    for _ in range(tn.refine_passes):
        arc = _own_arcs(q, closed, own, step)
        off, kappa, moved = _circle_fits(q, closed, own, arc, R, active, at, tn)
        _, n, _ = _frames(q, closed)
        q = q + off[:, None] * n
        # no farther than the band from the input (the touching check's margin needs it)
        dq = q - q0
        dist = np.hypot(*dq.T)
        far = dist > band
        if far.any():
            q[far] = q0[far] + dq[far] * (band / dist[far])[:, None]
    return q0, q, kappa, moved


def _compensate(q: np.ndarray, closed: bool, kappa: np.ndarray) -> np.ndarray:
    """Move each vertex off its bend by 2/3 of its chords' mean sagitta.

    A chord of length ℓ across a bend of curvature κ lies κ ℓ² / 8 inside it at its
    middle and 2/3 of that on average: vertices on the curve make a polygon short of the
    curve's area by that much along its length. Moved out by κ (ℓ₋² + ℓ₊²) / 24, the
    chords cross the curve and sit on it on average.
    """
    if closed:
        a = np.hypot(*(q - np.roll(q, 1, axis=0)).T)
        b = np.roll(a, -1)
    else:
        seg = np.hypot(*np.diff(q, axis=0).T)
        a = np.concatenate([[0.0], seg])
        b = np.concatenate([seg, [0.0]])
    _, n, _ = _frames(q, closed)
    shift = -kappa * (a * a + b * b) / 24.0
    if not closed:
        shift[[0, -1]] = 0.0
    return q + shift[:, None] * n


class _Others:
    """The slice's contours, STRtree-indexed, for "does g touch any contour but k".

    ``geoms`` holds every contour's current geometry and is updated as contours are
    refined; the tree indexes them as they came in. A contour refined since lies within
    ``margin`` of its input (no vertex moves farther than the band, and thinning keeps a
    subset of the vertices), so its input's envelope grown by ``margin`` holds it: the
    candidates of a query are the indexed envelopes meeting the query's envelope grown
    by ``margin``, and only those are tested exactly. A check then costs O(log K + its
    candidates), and the whole slice O(K log K) for K contours, where testing every
    other contour cost O(K²).
    """

    def __init__(self, geoms: list, margin: float) -> None:
        import shapely

        self.geoms = np.empty(len(geoms), dtype=object)
        self.geoms[:] = geoms
        self.tree = shapely.STRtree(self.geoms)
        self.margin = float(margin)

    def touch(self, g, k: int) -> bool:
        """Whether g meets the current geometry of any contour other than k."""
        import shapely

        x0, y0, x1, y1 = g.bounds
        m = self.margin
        near = self.tree.query(shapely.box(x0 - m, y0 - m, x1 + m, y1 + m))
        near = near[near != k]
        return bool(len(near)) and bool(shapely.intersects(g, self.geoms[near]).any())


# least clearance of a refined contour, in units of the touching margin (twice the band)
_CLEARANCE = 1e-6


def _valid(q: np.ndarray, closed: bool, sign: float, others: _Others, k: int) -> bool:
    """Check that q is simple, keeps its orientation and touches no contour but k.

    Simple with room to spare: a contour whose vertices could be moved by less than
    10⁻⁶ of the margin to make it cross itself (the two sides of a thin loop fitted
    onto the same points, a spike out and back) is as good as touching itself, and the
    loft and a float32 mesh file would make it so.
    """
    import shapely

    if closed:
        if len(q) < 3 or np.sign(signed_area(q)) != sign:
            return False
        g = shapely.LinearRing(q)
    else:
        g = shapely.LineString(q)
    if not g.is_simple or others.touch(g, k):
        return False
    return bool(shapely.minimum_clearance(g) > _CLEARANCE * others.margin)


def refine_contours(
    contours: list[Contour],
    points: np.ndarray,
    *,
    radius: float,
    band: float,
    fixed: tuple[int, ...] = (),
    tuning: Tuning | None = None,
) -> RefineResult:
    """Move contour vertices onto local parabola fits of their own points (module doc).

    Parameters
    ----------
    contours : list of Contour
        Simple, pairwise disjoint contours (the integration's output).
    points : ndarray of shape (N, 2)
        The slice's sample.
    radius : float
        Support radius R of the tracer (input units): the fit's neighbourhood.
    band : float
        Half-width of the noise band (input units): ownership reaches twice this, and
        no vertex moves farther.
    fixed : tuple of int
        Contours that stay as they are (small sections fitted whole); they still own
        their points.
    tuning : Tuning, optional

    Returns
    -------
    RefineResult

    Examples
    --------
    A traced circle sits inside its sample; refinement puts it back on the curve:

    >>> rng = np.random.default_rng(0)
    >>> a = rng.uniform(0, 2 * np.pi, 2000)
    >>> pts = np.column_stack([np.cos(a), np.sin(a)]) * (10 + rng.uniform(-0.5, 0.5, 2000))[:, None]
    >>> t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    >>> inside = Contour(9.6 * np.column_stack([np.cos(t), np.sin(t)]), closed=True)
    >>> res = refine_contours([inside], pts, radius=3.0, band=1.0)
    >>> r = np.hypot(*res.contours[0].points.T)
    >>> bool(abs(r.mean() - 10) < 0.1), res.moved
    (True, 40)
    """
    import shapely

    tn = tuning or Tuning()
    R, band = float(radius), float(band)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not contours or not len(pts) or R <= 0 or band <= 0:
        nv = sum(len(c.points) for c in contours)
        return RefineResult(list(contours), 0.0, 0, 0, nv, nv)
    # ownership: each point goes to the contour nearest to it (via a dense sampling),
    # at the arc position of the nearest dense sample
    dc = DenseCurves.of([(c.points, c.closed) for c in contours], step=0.25 * band)
    dist, j = dc.tree.query(pts, distance_upper_bound=2.0 * band)
    ok = np.isfinite(dist)
    own_of = np.full(len(pts), -1)
    own_of[ok] = dc.owner[j[ok]]
    own_arc = np.zeros(len(pts))
    own_arc[ok] = dc.arc[j[ok]]
    # each contour's points, in input order (a stable sort by owner, once: a mask per
    # contour cost O(K N) for K contours)
    by_owner = np.argsort(own_of, kind="stable")
    first = np.searchsorted(own_of[by_owner], np.arange(len(contours) + 1))

    geoms = [
        shapely.LinearRing(c.points) if c.closed else shapely.LineString(c.points) for c in contours
    ]
    # twice the band: a refined vertex moves at most one band (the offsets are clipped)
    others = _Others(geoms, 2.0 * band)
    out: list[Contour] = []
    moved = kept = 0
    total = 0.0
    nvert = nout = ndense = 0
    tol = tn.refine_chord * band
    for k, c in enumerate(contours):
        p = c.points
        nvert += len(p)
        if k in fixed:
            out.append(c)
            nout += len(p)
            continue
        mine = by_owner[first[k] : first[k + 1]]
        q0, q1, kappa, mv = _refine_one(p, c.closed, pts[mine], R, band, tn)
        ndense += len(q0)
        sign = float(np.sign(signed_area(p))) if c.closed else 0.0
        # the refined contour, thinned and its chords put on the curve; else unthinned;
        # else half the displacement; else the input as it was
        keep = _thin(q1, c.closed, tol)
        cands = [
            (_compensate(q1[keep], c.closed, kappa[keep]), 1.0),
            (q1[keep], 1.0),
            (q1, 1.0),
            (0.5 * (q0 + q1), 0.5),
        ]
        q, scale = p, 0.0
        if mv.any():
            # a refined contour must fit its own points at least as well as the input did
            mp = shapely.points(pts[mine])
            worst = _rms(mp, p, c.closed)
            for cand, sc in cands:
                if _rms(mp, cand, c.closed) <= worst and _valid(cand, c.closed, sign, others, k):
                    q, scale = cand, sc
                    break
        if scale:
            moved += int(np.count_nonzero(mv))
            total += scale * float(np.hypot(*(q1 - q0).T).sum())
        elif mv.any():
            kept += 1
        out.append(c if q is p else Contour(q, c.closed, c.depth, c.parent))
        others.geoms[k] = shapely.LinearRing(q) if c.closed else shapely.LineString(q)
        nout += len(q)
    return RefineResult(out, total / max(ndense, 1), moved, kept, nvert, nout)


def _rms(pts, q: np.ndarray, closed: bool) -> float:
    """Root mean square distance of shapely points to the polyline q."""
    import shapely

    g = shapely.LinearRing(q) if closed else shapely.LineString(q)
    return float(np.sqrt(np.mean(shapely.distance(pts, g) ** 2))) if len(pts) else 0.0


def _thin(q: np.ndarray, closed: bool, tol: float) -> np.ndarray:
    """Return the indices of the vertices a chord cannot replace within ``tol`` (Douglas-Peucker).

    Spacing then follows curvature: straight stretches keep few vertices, bends and
    corners all they need.
    """
    import shapely

    idx = np.arange(len(q))
    if tol <= 0 or len(q) < (5 if closed else 3):
        return idx
    g = shapely.LinearRing(q) if closed else shapely.LineString(q)
    t = np.asarray(shapely.simplify(g, tol, preserve_topology=False).coords)
    if closed:
        t = t[:-1]
    if len(t) < (4 if closed else 2):
        return idx
    where = {tuple(x): i for i, x in enumerate(q.tolist())}
    keep = np.array(sorted({where[tuple(x)] for x in t.tolist() if tuple(x) in where}))
    return keep if len(keep) >= (4 if closed else 2) else idx

"""Refinement: move each vertex of a final contour onto a local fit of its own points.

The tracer places a vertex at the centroid of a support of radius R. On a curve of
radius of curvature r that centroid lies about R²/(6 r) towards the centre of curvature,
so traced contours shrink inside every bend (issue 12). Refinement removes that bias
with what the tracer did not have: the contour's own ordering.

Every sample point is owned by the contour nearest to it (within twice the noise band;
farther points are outliers and own nothing). For each vertex p with tangent t (from
its two neighbours) and normal n, the points that its contour owns within h of arc of p
(its window, the contour's own ordering says which stretch of the band is p's, wherever
else the contour passes near) are written in the frame (u, w) = ((x − p)·t, (x − p)·n)
and fitted, in weighted least squares with weights (1 − (d/h)²)^P in their arc offset d
(``refine_kernel_power`` P), by the parabola w = c₀ + c₁u + c₂u². The parabola models
the curvature, so its value at u = 0 is unbiased to second order where the centroid
is not, and the window can be wider than the tracer's support, which averages the
fit's noise down; the vertex moves to p + c₀ n (moving-least-squares style, one pass).

* **The window follows the curve** (Lepski's rule). ``refine_levels`` nested windows,
  from h = ``refine_window`` R growing by ``refine_grow``: each vertex takes the widest
  whose c₀ agrees with that of every narrower one within ``refine_lepski`` standard
  deviations of their difference (each c₀'s variance from its window's residuals).
  Where the bend is gentle the wide windows agree and average more points; where the
  curvature changes within a window the parabola no longer models it, the wide fit's
  bias shows as a disagreement and a narrower window is kept.
* **Every window costs O(1) per vertex.** The weights are polynomials in the arc offset,
  so the sums a fit needs are differences of running sums of the products of u, w and d
  along the widest window's (vertex, point) pairs, taken once (:func:`_fits`).
* **Chords do not cut bends.** After the fit, a chord whose midpoint on the curve
  through its four nearest vertices (the arc of their mean curvature) lies farther than
  ``refine_chord`` bands from it is split there (:func:`_subdivide`: a few vertices a
  support apart round a tight bend cut it by L²/(8r); only where the fit moved some
  vertex), and vertices a chord replaces within ``refine_chord`` bands are dropped
  (Douglas-Peucker); a chord across a bend lies 2/3 of its sagitta inside it on
  average, so the kept vertices move out until each chord sits on the mean line of the
  run it replaced (:func:`_chord_shift`): the thinned contour keeps the refined one's
  area, corners stay where they are.
* **Corners stay sharp.** A corner (placed by the closure or by the corner
  sharpening, or where a crossing was split), and every vertex within R of arc of one,
  stays where it is: a parabola cannot model a corner, and the corner vertex is already
  the two sides' intersection. A corner is a vertex that turns by more than
  ``refine_corner_deg`` where the points either side of it lie on two curves (a line
  or a circle each) rather than on one circle (:func:`_corners`): the few vertices of
  a contour round a tight bend, a support apart, turn as sharply, and are refined.
* **Where the fit is not supported, nothing moves**: fewer than ``refine_min_points``
  owned points, or none on one side of the vertex along the tangent. A loop shorter
  than ``refine_min_loop`` R is too short for windows along it.
* **Small sections are refitted whole.** A section fitted whole by
  :mod:`~ellipca_cli.topology.sections` (its ellipse, 24 vertices: ``fixed``) is
  refitted as one radial Fourier series ρ(θ) of the points it owns, about its centre,
  of the order (at most ``refine_loop_order``) Schwarz's criterion picks: a round
  section keeps its circle, a lobed one gets the harmonics its points carry, which no
  ellipse has (:func:`_loop`).
* **Topology is checked, not assumed.** A refined contour must stay simple, keep its
  orientation, and touch no other contour (refined or not); where it would not, half
  the displacement is tried, then none (a refitted section: none). No vertex moves
  farther than the noise band.

Pure: arrays in, arrays out. Constants in :class:`~ellipca_cli.params.Tuning`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .contour import Contour, signed_area
from .geometry import DenseCurves, circle_rms, principal_axes, second_moments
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


def _corners(
    p: np.ndarray,
    closed: bool,
    turn: np.ndarray,
    own: np.ndarray,
    own_arc: np.ndarray,
    R: float,
    band: float,
    tn: Tuning,
    pins: cKDTree | None,
) -> np.ndarray:
    """Mark the vertices that are corners: they turn sharply, and their points say so.

    A vertex turning by more than ``refine_corner_deg`` is a corner when the points the
    contour owns within ``corner_side_far`` R of arc either side of it (the corner
    sharpening's reach; or as far as the next such vertex, where that is nearer: a side
    ends at the next corner) are explained better by two curves, one per side, than by
    one: each side's own line or circle, whichever fits it better, against one circle
    through both (RMS residuals, the sides' under ``corner_model_ratio`` of the one
    circle's; :func:`~ellipca_cli.geometry.circle_rms`). A corner of straight sides or
    of curved ones (two arcs meeting at a lens's tip) is two curves; a bend is one arc,
    which the one circle fits as well as the noise allows: a contour whose few vertices
    stand a support apart on a tight bend turns sharply at each (45° and more on a
    circle ten spacings round, sampled at random positions), and those vertices are no
    corners. Sides that long tell an obtuse corner from a bend under noise, where a
    support's worth of each does not. Where either side holds fewer than
    ``refine_min_points`` points the sharp turn is taken as a corner: nothing says
    otherwise (a side's own circle would fit a few points exactly). So is a sharp
    vertex within a band of one of ``pins``, the points where the integration split a
    crossing: each loop of a split crossing turns there by construction, whatever its
    points say.

    The owned points are sorted by arc once; each side is a run of them (O(N log N)
    for N owned points, plus the sides' sizes).
    """
    cand = turn > np.radians(tn.refine_corner_deg)
    if not cand.any() or not len(own):
        return cand
    s, total = _arcs(p, closed)
    W = tn.corner_side_far * R
    out = cand.copy()
    pinned = np.zeros(len(p), dtype=bool)
    if pins is not None:
        pinned = np.isfinite(pins.query(p, distance_upper_bound=band)[0])
    order = np.argsort(own_arc, kind="stable")
    arc, pts = own_arc[order], own[order]
    if closed:  # one more lap either side, so a side may wrap
        arc = np.concatenate([arc - total, arc, arc + total])
        pts = np.vstack([pts, pts, pts])
    ci = np.flatnonzero(cand)
    for k, i in enumerate(ci):
        if pinned[i]:
            continue
        # each side reaches W, or the next sharp turn along the contour if nearer (on
        # a closed contour at most half-way round)
        if closed:
            back = min((s[i] - s[ci[k - 1]]) % total or total, 0.5 * total)
            ahead = min((s[ci[(k + 1) % len(ci)]] - s[i]) % total or total, 0.5 * total)
        else:
            back = s[i] - s[ci[k - 1]] if k else np.inf
            ahead = s[ci[k + 1]] - s[i] if k + 1 < len(ci) else np.inf
        lo = np.searchsorted(arc, s[i] - min(W, back), side="left")
        mid0 = np.searchsorted(arc, s[i], side="left")
        mid1 = np.searchsorted(arc, s[i], side="right")
        hi = np.searchsorted(arc, s[i] + min(W, ahead), side="right")
        sides = [pts[lo:mid0], pts[mid1:hi]]
        if min(len(q) for q in sides) < tn.refine_min_points:
            continue
        ss = 0.0
        for q in sides:
            _, sxx, sxy, syy = second_moments(q)
            line = float(principal_axes(sxx, sxy, syy)[3])  # Σ squared distance to the line
            ss += min(line, len(q) * circle_rms(q) ** 2)
        r_sides = float(np.sqrt(ss / (len(sides[0]) + len(sides[1]))))
        out[i] = r_sides <= tn.corner_model_ratio * circle_rms(np.vstack(sides))
    return out


def _frozen(p: np.ndarray, closed: bool, corner: np.ndarray, R: float) -> np.ndarray:
    """Vertices within R of arc of a corner (:func:`_corners`)."""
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


def _offsets(
    p: np.ndarray,
    closed: bool,
    own: np.ndarray,
    own_arc: np.ndarray,
    R: float,
    band: float,
    tn: Tuning,
    frames: tuple[np.ndarray, np.ndarray, np.ndarray],
    corner: np.ndarray,
) -> np.ndarray:
    """Return the normal displacement of every vertex from the parabola fits (0: stays).

    ``own`` are the points this contour owns and ``own_arc`` the arc position of the
    nearest place on it: a vertex fits the points owned within its window of arc (its
    own stretch of the band, whatever the contour does elsewhere). Each vertex takes
    the widest of the nested windows whose intercept agrees with every narrower one's
    (Lepski's rule, module doc).
    """
    t, n, _ = frames  # _frames(p, closed)
    off = np.zeros(len(p))
    if len(own) < tn.refine_min_points or len(p) < 4:
        return off
    frozen = _frozen(p, closed, corner, R)
    s, total = _arcs(p, closed)
    if closed and total < tn.refine_min_loop * R:
        return off  # tighter than a support: not traced but fitted to its points whole
    order = np.argsort(own_arc, kind="stable")
    arc, pts = own_arc[order], own[order]
    if closed:  # one more lap either side, so a window may wrap
        arc = np.concatenate([arc - total, arc, arc + total])
        pts = np.vstack([pts, pts, pts])
    levels = [tn.refine_window * R * tn.refine_grow**i for i in range(max(tn.refine_levels, 1))]
    fits = _fits(p, t, n, s, arc, pts, frozen, levels, tn)
    est, _, good = fits[0]
    chosen = est.copy()
    alive = good.copy()
    for lev in range(1, len(fits)):
        # the wider window is taken where its intercept agrees with every narrower
        # one's within refine_lepski standard deviations of their difference (for
        # nested fits var(c_narrow − c_wide) ≈ var(c_narrow) − var(c_wide)): a bias
        # the wider one picks up from a bend it cannot follow shows as a disagreement
        e2, v2, g2 = fits[lev]
        alive &= g2
        for e1, v1, _ in fits[:lev]:
            both = np.isfinite(v1) & np.isfinite(v2)  # else not alive already
            sd = np.sqrt(np.maximum(np.where(both, v1, 0.0) - np.where(both, v2, 0.0), 0.0))
            alive &= np.abs(e2 - e1) <= tn.refine_lepski * sd
        chosen[alive] = e2[alive]
    off[good] = np.clip(chosen[good], -band, band)
    return off


def _fits(
    p: np.ndarray,
    t: np.ndarray,
    n: np.ndarray,
    s: np.ndarray,
    arc: np.ndarray,
    pts: np.ndarray,
    frozen: np.ndarray,
    levels: list[float],
    tn: Tuning,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Weighted parabola fits of every vertex in each of the nested windows ``levels``.

    For each vertex, the points owned within h of arc of it (``arc`` sorted, so a window
    is a run of them), in its frame: u along the tangent, w along the normal; the
    least-squares parabola w = c₀ + c₁u + c₂u² with weights (1 − ((a − s)/h)²)^P in the
    points' arc offset a − s (P = ``refine_kernel_power``: 1 Epanechnikov's, 2 the
    biweight; 0 at the window's ends, so a point enters or leaves a moving window
    without a jump). Returns, per window, c₀, its variance (the sandwich
    M⁻¹ (Xᵀ W² X) M⁻¹ times the window's weighted residual variance) and whether the
    fit is supported (at least ``refine_min_points`` points, two either side of the
    vertex along the tangent).

    Every window's sums come from one pass: the (vertex, point) pairs of the widest
    window, vertex by vertex in arc order, and the running sums along them of the
    products of powers of u, w and the arc offset (5 (2P + 1) + 3 (P + 1) + P + 3 terms:
    25 for P = 1, 39 for P = 2); the weights are polynomials in the arc offset, so a
    narrower window's weighted sums are differences of two running sums of those terms,
    O(1) per vertex and window. The cost is that of the widest window's pairs, whatever
    the number of windows inside it.
    """
    m = len(p)
    empty = (np.zeros(m), np.full(m, np.inf), np.zeros(m, dtype=bool))
    H = max(levels)
    lo = np.searchsorted(arc, s - H, side="left")
    hi = np.searchsorted(arc, s + H, side="right")
    cnt = hi - lo
    ok = ~frozen & (cnt >= tn.refine_min_points)
    if not ok.any():
        return [empty] * len(levels)
    v = np.flatnonzero(ok)
    c = cnt[v]
    start = np.cumsum(c) - c  # each vertex's first pair
    vi = np.repeat(v, c)
    j = np.repeat(lo[v] - start, c) + np.arange(int(c.sum()))
    d = pts[j] - p[vi]
    U = np.einsum("ij,ij->i", d, t[vi]) / H  # scaled by the widest window
    W = np.einsum("ij,ij->i", d, n[vi])
    D2 = ((arc[j] - s[vi]) / H) ** 2
    # the terms, one row each: D^2m U^k (m ≤ 2P, k ≤ 4), D^2m W U^k (m ≤ P, k ≤ 2),
    # D^2m W² (m ≤ P), and the points either side of the vertex along the tangent, for
    # weights (1 − D²λ²)^P (P = refine_kernel_power)
    P = max(int(tn.refine_kernel_power), 0)
    n_pairs = len(U)
    nu, nb, nw = 5 * (2 * P + 1), 3 * (P + 1), P + 1
    run = np.zeros((nu + nb + nw + 2, n_pairs + 1))
    T = run[:, 1:]
    T[0] = 1.0
    for k in range(1, 5):
        np.multiply(T[k - 1], U, out=T[k])
    for mm in range(1, 2 * P + 1):
        np.multiply(T[5 * (mm - 1) : 5 * mm], D2, out=T[5 * mm : 5 * mm + 5])
    np.multiply(T[0:3], W, out=T[nu : nu + 3])
    for mm in range(1, P + 1):
        o = nu + 3 * mm
        np.multiply(T[o - 3 : o], D2, out=T[o : o + 3])
    o = nu + nb
    np.multiply(T[nu], W, out=T[o])
    for mm in range(1, P + 1):
        np.multiply(T[o + mm - 1], D2, out=T[o + mm])
    T[-2] = U > 0
    T[-1] = U < 0
    np.cumsum(T, axis=1, out=T)
    from math import comb

    out = []
    for h in levels:
        e = np.zeros(m)
        var = np.full(m, np.inf)
        good_all = np.zeros(m, dtype=bool)
        a = np.searchsorted(arc, s[v] - h, side="left") - lo[v] + start
        b = np.searchsorted(arc, s[v] + h, side="right") - lo[v] + start
        inw = (b - a) >= tn.refine_min_points
        T = (run[:, b] - run[:, a]).T
        lam = H / h
        l2 = lam * lam
        pw = lam ** np.arange(5)  # u in units of h: U λ
        w1 = np.array([comb(P, i) * (-l2) ** i for i in range(P + 1)])  # wt = Σ w1ᵢ D²ⁱ
        w2 = np.array([comb(2 * P, i) * (-l2) ** i for i in range(2 * P + 1)])  # wt²
        TU = T[:, :nu].reshape(-1, 2 * P + 1, 5)
        S = np.einsum("kmj,m->kj", TU[:, : P + 1], w1) * pw  # Σ wt u^j
        S2 = np.einsum("kmj,m->kj", TU, w2) * pw  # Σ wt² u^j
        B = np.einsum("kmj,m->kj", T[:, nu : nu + nb].reshape(-1, P + 1, 3), w1) * pw[:3]
        SW2 = T[:, nu + nb : nu + nb + nw] @ w1  # Σ wt w²
        sides = np.minimum(T[:, -2], T[:, -1])
        M = np.stack([S[:, 0:3], S[:, 1:4], S[:, 2:5]], axis=1)
        det = np.linalg.det(M)
        good = inw & (sides >= 2) & (np.abs(det) > 1e-12 * np.maximum(S[:, 0], 1e-300) ** 3)
        if good.any():
            g = v[good]
            Mi = np.linalg.inv(M[good])
            coef = np.einsum("kab,kb->ka", Mi, B[good])
            # weighted residual sum of squares: Σ wt (w − x·c)² = Σ wt w² − c·B (M c = B)
            rss = np.maximum(SW2[good] - np.einsum("ka,ka->k", coef, B[good]), 0.0)
            nn = (b - a)[good]
            dof = np.maximum(S[good, 0] * (1.0 - 3.0 / np.maximum(nn, 4)), 1e-300)
            M2 = np.stack([S2[good, 0:3], S2[good, 1:4], S2[good, 2:5]], axis=1)
            V = np.einsum("ka,kab,kb->k", Mi[:, 0], M2, Mi[:, 0])
            e[g] = coef[:, 0]
            var[g] = rss / dof * V
            good_all[g] = True
        out.append((e, var, good_all))
    return out


def _polar(p: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Angles from the first vertex (increasing) and radii about c (None: not star-shaped)."""
    d = p - c
    th = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    if th[-1] < th[0]:
        th = -th
    step = np.diff(np.concatenate([th, th[:1] + 2.0 * np.pi]))
    if not (np.all(step > 0) and abs(float(step.sum()) - 2.0 * np.pi) < 1e-9):
        return None
    return th - th[0], np.hypot(*d.T)


def _fourier(th: np.ndarray, m: int) -> np.ndarray:
    """Design matrix (1, cos θ, sin θ, ..., cos mθ, sin mθ) of shape (len(th), 2m + 1)."""
    k = np.arange(1, m + 1)
    a = th[:, None] * k
    return np.hstack([np.ones((len(th), 1)), np.cos(a), np.sin(a)])


# least radius of a refitted section, in noise bands (twice the noise half-width: 1.5
# half-widths, off the centre by more than the noise reaches with room to spare)
_FOLD = 0.75
# coefficients of the section fit a refit competes with (an ellipse's five)
_SECTION_COEFS = 5
# ... or a circle's three, when its vertices lie at one radius from their centre, up to
# this relative spread and this many units in the last place of its coordinates
_CIRCLE_COEFS = 3
_ROUND_RELATIVE = 1e-9
_ROUND_ULPS = 64


def _loop(p: np.ndarray, own: np.ndarray, band: float, tn: Tuning) -> np.ndarray | None:
    """Refit a small section fitted whole: ρ(θ) as a Fourier series of its points (None: stays).

    The section's loop (an ellipse, :mod:`~ellipca_cli.topology.sections`) is too short
    for windows along it, but its points all round it fix a low-order radial Fourier
    series ρ(θ) = a₀ + Σ (aₖ cos kθ + bₖ sin kθ) about its centre in least squares. The
    order m (1 to ``refine_loop_order``, with at least ``refine_loop_per_coef`` points
    per coefficient; sections of fewer than ``refine_loop_min_points`` points stay, as
    the tiny ellipses of tests/test_robustness.py lost IoU to it) is the one Schwarz's
    criterion N ln(RSS/N) + (2m + 1) ln N picks: a
    coefficient must pay for itself, so a round section keeps a circle's three (a
    leave-one-out choice took a fourth and fifth too often on 60 points) and a lobed one
    gets the harmonics its points carry. Fitted twice, the second time about the first
    fit's centroid. The section's own fit competes by the same criterion on the points'
    distances to either loop (five coefficients, three for a circle, against the
    series' 2m + 1 and the two of its centre): it stays unless the series beats it.
    The loop is sampled where the chord stays within ``refine_chord``
    bands (at least as many vertices as it had), its radii grown as the small-section
    fit grows its polygon (its area is the curve's), and no vertex moves farther than
    the band from the input loop's radius (which keeps the touching margin of
    :class:`_Others` true). A section whose fitted radius falls below 1.5 noise
    half-widths stays as it is: the noise reaches past its centre, and radii folded
    there bias the fit outwards (circles of radius 3 δn at noise 3–6 δn).
    """
    if len(own) < tn.refine_loop_min_points:
        return None
    q = np.vstack([p, p[:1]])
    cross = q[:-1, 0] * q[1:, 1] - q[1:, 0] * q[:-1, 1]
    area = 0.5 * float(cross.sum())
    if area == 0.0:
        return None
    c = np.array([((q[:-1, 0] + q[1:, 0]) * cross).sum(), ((q[:-1, 1] + q[1:, 1]) * cross).sum()])
    c /= 6.0 * area
    top = min(tn.refine_loop_order, (len(own) // tn.refine_loop_per_coef - 1) // 2)
    beta = None
    for it in range(2):
        d = own - c
        th, rho = np.arctan2(d[:, 1], d[:, 0]), np.hypot(*d.T)
        best = np.inf
        for m in range(1, top + 1):
            X = _fourier(th, m)
            G = X.T @ X
            if np.linalg.cond(G) > 1e8:
                break
            Gi = np.linalg.inv(G)
            b = Gi @ (X.T @ rho)
            rss = float(np.sum((rho - X @ b) ** 2))
            # Schwarz's criterion: a coefficient must pay ln N of log-likelihood
            crit = len(rho) * np.log(max(rss, 1e-300) / len(rho)) + (2 * m + 1) * np.log(len(rho))
            if crit < best:
                best, beta, order = crit, b, m
        if beta is None:
            return None
        t = np.linspace(0.0, 2.0 * np.pi, 256, endpoint=False)
        ring = c + (_fourier(t, order) @ beta)[:, None] * np.column_stack([np.cos(t), np.sin(t)])
        if it == 0:
            c = ring.mean(axis=0)
    # where the band reaches the centre the sample folds over it (ρ = |ρ₀ + w| > 0),
    # and the radial fit is biased outwards: such a section stays as it was fitted
    if float((_fourier(t, order) @ beta).min()) < _FOLD * band:
        return None
    pol = _polar(p, c)
    if pol is None:
        return None
    th0, r0 = pol
    a0 = float(np.arctan2(*(p[0] - c)[::-1]))
    ccw = area > 0
    # the section's own fit (an ellipse: five coefficients, a circle's vertices at one
    # radius from their centre: three) is a candidate too: it stays unless the series
    # beats it by the same criterion on the points' distances to either loop (radial
    # residuals favour the series, which minimises them, over an ellipse fitted to the
    # distances across it, by as much as it gains on an elongated one)
    import shapely

    rv = np.hypot(*(p - p.mean(axis=0)).T)
    # equal up to the rounding of the coordinates (a section far from the origin)
    tol_round = _ROUND_RELATIVE * float(rv.mean()) + _ROUND_ULPS * np.spacing(
        float(np.abs(p).max())
    )
    circle = float(np.ptp(rv)) <= tol_round
    where = shapely.points(own)
    N = len(own)
    rss = [float(np.sum(shapely.distance(where, shapely.LinearRing(g)) ** 2)) for g in (p, ring)]
    coefs = _CIRCLE_COEFS if circle else _SECTION_COEFS
    kept = N * np.log(max(rss[0], 1e-300) / N) + coefs * np.log(N)
    # the series spends its 2m + 1 coefficients and the two of the centre it is about
    if kept <= N * np.log(max(rss[1], 1e-300) / N) + (2 * order + 3) * np.log(N):
        return None
    rmax = float(np.max(np.abs(_fourier(t, order) @ beta)))
    tol = max(tn.refine_chord * band, 1e-12)
    n = max(len(p), int(np.ceil(np.pi * np.sqrt(rmax / (2.0 * tol)))))
    s = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    ang = a0 + (s if ccw else -s)
    r = _fourier(ang, order) @ beta
    grow = float(np.sqrt(2.0 * np.pi / (n * np.sin(2.0 * np.pi / n))))
    r = r * grow
    old = np.interp(s, np.concatenate([th0, [2.0 * np.pi]]), np.concatenate([r0, r0[:1]]))
    r = np.clip(r, old - band, old + band)
    if np.any(r <= 0):
        return None
    return c + r[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])


class _Others:
    """The slice's contours, STRtree-indexed, for "does g touch any contour but k".

    ``geoms`` holds every contour's current geometry and is updated as contours are
    refined; the tree indexes them as they came in. A contour refined since lies within
    ``margin`` of its input: :meth:`update` grows the margin to the farthest any refined
    contour lies from its input (no vertex moves farther than the band, but a chord
    split over a bend may rise farther), so its input's envelope grown by ``margin``
    holds it. The candidates of a query are the indexed envelopes meeting the query's
    envelope grown by ``margin``, and only those are tested exactly. A check then costs
    O(log K + its candidates), and the whole slice O(K log K) for K contours, where
    testing every other contour cost O(K²).
    """

    def __init__(self, geoms: list, margin: float) -> None:
        import shapely

        self.geoms = np.empty(len(geoms), dtype=object)
        self.geoms[:] = geoms
        self.inputs = self.geoms.copy()
        self.tree = shapely.STRtree(self.inputs)
        self.margin = float(margin)

    def update(self, k: int, g) -> None:
        """Contour k is g now: the margin grows to its farthest point from its input."""
        import shapely

        pts = shapely.points(shapely.get_coordinates(g))
        far = float(shapely.distance(pts, self.inputs[k]).max())
        self.margin = max(self.margin, far)
        self.geoms[k] = g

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
    pins: object = (),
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
        Small sections fitted whole: refitted whole (a radial Fourier series of the
        points they own) rather than vertex by vertex.
    pins : array_like of shape (K, 2), optional
        Points where the integration split a crossing (``Crossing.point``): a vertex
        within a band of one that turns by more than ``refine_corner_deg`` is a corner,
        whatever its points say (:func:`_corners`).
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
    pin_xy = np.asarray(pins, dtype=np.float64).reshape(-1, 2)
    pin = cKDTree(pin_xy) if len(pin_xy) else None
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
    nvert = nout = 0
    for k, c in enumerate(contours):
        p = c.points
        nvert += len(p)
        mine = by_owner[first[k] : first[k + 1]]
        if k in fixed:
            # a small section fitted whole: refitted whole (its loop is too short for
            # windows along it), or left as it is
            q = _loop(p, pts[mine], band, tn) if tn.refine_loop_order > 0 else None
            sign = float(np.sign(signed_area(p)))
            if q is not None and _valid(q, True, sign, others, k):
                moved += len(p)
                total += float(shapely.distance(shapely.points(p), shapely.LinearRing(q)).sum())
                out.append(Contour(q, c.closed, c.depth, c.parent))
                others.update(k, shapely.LinearRing(q))
                nout += len(q)
            else:
                kept += q is not None
                out.append(c)
                nout += len(p)
            continue
        frames = _frames(p, c.closed)
        corner = _corners(p, c.closed, frames[2], pts[mine], own_arc[mine], R, band, tn, pin)
        off = _offsets(p, c.closed, pts[mine], own_arc[mine], R, band, tn, frames, corner)
        sign = float(np.sign(signed_area(p))) if c.closed else 0.0
        tol = tn.refine_chord * band
        q = p
        done = None
        if off.any():
            n = frames[1]
            # the refined contour, its long chords across bends split and its short
            # ones on straight stretches thinned, checked once (the output is what is
            # checked); where no such version is valid, the full displacement, half,
            # then none
            q1, keep1 = _subdivide(p + off[:, None] * n, c.closed, corner, tol, pts[mine], band)
            done = _thin(q1, c.closed, sign, others, k, tol, keep1, False)
            scale = 1.0
            if done is None:
                for scale in (1.0, 0.5, 0.0):
                    q = p + (scale * off)[:, None] * n
                    if scale == 0.0 or _valid(q, c.closed, sign, others, k):
                        break
            if scale:
                moved += int(np.count_nonzero(off))
                total += float(np.abs(scale * off).sum())
            else:
                kept += 1
        q = done if done is not None else _thin(q, c.closed, sign, others, k, tol, corner)
        out.append(c if q is p else Contour(q, c.closed, c.depth, c.parent))
        others.update(k, shapely.LinearRing(q) if c.closed else shapely.LineString(q))
        nout += len(q)
    return RefineResult(out, total / max(nvert, 1), moved, kept, nvert, nout)


def _thin(
    q: np.ndarray,
    closed: bool,
    sign: float,
    others: _Others,
    k: int,
    tol: float,
    keep: np.ndarray | None = None,
    fallback: bool = True,
) -> np.ndarray | None:
    """Drop the vertices a chord replaces within ``tol`` (Douglas-Peucker; checked).

    Spacing then follows curvature: straight stretches keep few vertices, bends and
    corners all they need. A chord across a bend lies on its inner side (by 2/3 of its
    sagitta on average), so the kept vertices then move out by what the chords lost
    (:func:`_chord_shift`; ``keep`` marks vertices that stay, the corners). The thinned
    contour must stay valid (simple, same orientation, clear of the others): else the
    unshifted thinned one, else q (unchecked; without ``fallback``, q where it is
    valid and nothing was thinned, else None).
    """
    import shapely

    if tol <= 0 or len(q) < (5 if closed else 3):
        return q if fallback or _valid(q, closed, sign, others, k) else None
    g = shapely.LinearRing(q) if closed else shapely.LineString(q)
    t = np.asarray(shapely.simplify(g, tol, preserve_topology=True).coords)
    if closed:
        t = t[:-1]
    if len(t) >= len(q) or len(t) < (4 if closed else 2):
        return q if fallback or _valid(q, closed, sign, others, k) else None
    shifted = _chord_shift(q, t, closed, keep)
    for cand in (shifted, t):
        if cand is not None and _valid(cand, closed, sign, others, k):
            return cand
    return q if fallback else None


def _menger(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Return the signed curvature of the circle through a, b, c, row by row (> 0: left)."""
    ab, bc, ca = b - a, c - b, a - c
    cross = ab[:, 0] * bc[:, 1] - ab[:, 1] * bc[:, 0]
    den = np.hypot(*ab.T) * np.hypot(*bc.T) * np.hypot(*ca.T)
    return np.where(den > 0, 2.0 * cross / np.maximum(den, 1e-300), 0.0)


def _subdivide(
    q: np.ndarray,
    closed: bool,
    corner: np.ndarray,
    tol: float,
    own: np.ndarray,
    band: float,
    levels: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """Split the chords of q that cut a bend by more than ``tol``; return q and its corners.

    Each edge's midpoint on the curve is that of the arc over it whose curvature is the
    mean of the circles through its two vertex triples (the edge with the vertex before
    it, and with the vertex after): an arc of curvature κ over a chord of length L rises
    (1 − √(1 − (κL/2)²))/κ above its middle, on the bend's outer side. Four vertices on
    one circle give a point on that circle, on one line a point on the line. Where the
    rise exceeds ``tol`` the point is inserted, up to ``levels`` times: a contour whose
    few vertices stand a support apart round a tight bend then follows the bend instead
    of cutting it (by L²/(8r) on a radius r). The point must be where the contour's own
    points ``own`` are, one within ``band`` of it: a long straight edge between two
    sharp turns is no arc (its circle would bulge far off the points). No edge at a
    corner (``corner``) is split, nor an open curve's end edges: the arc would round the
    corner. ``corner`` is returned for the new vertex list (inserted vertices are no
    corners).
    """
    keep = np.asarray(corner, dtype=bool)
    tree = None
    for _ in range(levels):
        if len(q) < 4:
            break
        if closed:
            q0, q1, q2, q3 = (np.roll(q, -o, axis=0) for o in (-1, 0, 1, 2))
            k1, k2 = keep, np.roll(keep, -1)
        else:
            q0, q1, q2, q3 = q[:-3], q[1:-2], q[2:-1], q[3:]
            k1, k2 = keep[1:-2], keep[2:-1]
        kappa = 0.5 * (_menger(q0, q1, q2) + _menger(q1, q2, q3))
        e = q2 - q1
        L = np.hypot(*e.T)
        x = 0.5 * kappa * L
        ok = (np.abs(x) < 1.0) & (L > 0)
        rise = np.zeros(len(L))
        k = ok & (kappa != 0)
        rise[k] = (1.0 - np.sqrt(1.0 - x[k] ** 2)) / kappa[k]  # signed with κ
        split = ok & (np.abs(rise) > tol) & ~k1 & ~k2
        if not split.any() or not len(own):
            break
        left = np.column_stack([-e[:, 1], e[:, 0]]) / np.maximum(L, 1e-300)[:, None]
        # a left turn (κ > 0) has its centre on the left: the arc rises on the right
        mid = 0.5 * (q1 + q2) - rise[:, None] * left
        if tree is None:
            tree = cKDTree(own)
        split[split] = np.isfinite(tree.query(mid[split], distance_upper_bound=band)[0])
        if not split.any():
            break
        # edge e runs from vertex e (closed) or e + 1 (open) to the next
        at = np.flatnonzero(split) + (0 if closed else 1) + 1
        q = np.insert(q, at, mid[split], axis=0)
        keep = np.insert(keep, at, False)
    return q, keep


def _chord_shift(
    q: np.ndarray, t: np.ndarray, closed: bool, keep: np.ndarray | None
) -> np.ndarray | None:
    """Move the kept vertices t of q so that each chord sits where q's run along it does.

    Each chord of t replaces a run of q; the run's signed area against the chord over
    the chord's length is the mean distance between them (2/3 of the sagitta on a
    bend, toward its outer side). Moving the chord's line out by that much puts the
    thinned contour on the same mean line as q and keeps the area q had; each vertex
    moves to where its two chords' moved lines meet (along the bisector of their
    normals). Vertices of q marked in ``keep`` stay. None when t is not a subsequence
    of q's vertices.
    """
    dist, idx = cKDTree(q).query(t)
    if np.any(dist > 0):
        return None
    m, nq = len(t), len(q)
    if closed:
        # t may start anywhere on the ring: runs go forward, cyclically
        nxt = np.roll(idx, -1)
        span = (nxt - idx) % nq
    else:
        nxt = idx[1:]
        span = nxt - idx[:-1]
    if np.any(span <= 0):
        return None
    ncho = m if closed else m - 1
    i0 = idx[:ncho]
    i1 = i0 + span[:ncho]  # on the doubled ring where closed
    x = q - q.mean(axis=0)
    if closed:
        x = np.vstack([x, x])
    # the shoelace of each run closed by its chord, from running sums of the edges' terms
    term = x[:-1, 0] * x[1:, 1] - x[1:, 0] * x[:-1, 1]
    acc = np.concatenate([[0.0], np.cumsum(term)])
    A, B = x[i0], x[i1]
    area = 0.5 * (acc[i1] - acc[i0] + B[:, 0] * A[:, 1] - A[:, 0] * B[:, 1])
    ab = B - A
    L = np.hypot(*ab.T)
    if np.any(L <= 0):
        return None
    nrm = np.column_stack([-ab[:, 1], ab[:, 0]]) / L[:, None]  # left of the chord
    # a run left of its chord closes clockwise (negative area): dev > 0 to the left
    dev = -area / L
    if closed:
        before, after = np.roll(np.arange(m), 1), np.arange(m)
    else:
        before = np.concatenate([[0], np.arange(m - 1)])
        after = np.concatenate([np.arange(m - 1), [m - 2]])
    n1, n2 = nrm[before], nrm[after]
    e = 0.5 * (dev[before] + dev[after])
    bis = n1 + n2
    bl = np.hypot(*bis.T)
    cos = np.einsum("ij,ij->i", bis, n1) / np.maximum(bl, 1e-300)
    ok = (bl > 1e-9) & (cos > 0.5)  # where the chords turn by less than 120°
    d = np.zeros((m, 2))
    d[ok] = (e[ok] / cos[ok] / bl[ok])[:, None] * bis[ok]
    if keep is not None:
        d[keep[idx]] = 0.0
    return t + d

"""Local PCA, the slope-free correlation ρ, and scale/noise estimation.

The paper (Sect. 3.1) grades a local linear fit by the regression correlation coefficient
after rotating the local point set to a 45° trend, so that ρ does not depend on the slope.
For a 2D covariance with eigenvalues λ1 ≥ λ2 that rotated coefficient has the closed form
ρ = (λ1 − λ2) / (λ1 + λ2): at 45° the rotated covariance has equal variances
(λ1 + λ2)/2 and covariance (λ1 − λ2)/2. :func:`rho_rotate_regress` implements the
paper's recipe literally; the tests check the identity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .geometry import pca, principal_axes

__all__ = ["Scale", "estimate_scale", "pca", "pca_batch", "rho_rotate_regress"]

_K_START = 8  # neighbours behind the spacing at which the search for R starts
_GROWTH_STEPS = 24  # R grows by 1.25× a step from there: up to 1.25²³ ≈ 170× the start


def pca_batch(sums: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised PCA from raw moment sums of many point sets.

    Parameters
    ----------
    sums : ndarray of shape (M, 6)
        Per set: count, Σx, Σy, Σx², Σxy, Σy².

    Returns
    -------
    rho : ndarray of shape (M,)
    centroid : ndarray of shape (M, 2)
    direction : ndarray of shape (M, 2)
    lam2 : ndarray of shape (M,)
        Smaller eigenvalue of the covariance (variance across the trend).

    Examples
    --------
    >>> s = np.array([[3, 3.0, 3.0, 5.0, 5.0, 5.0]])  # (0,0), (1,1), (2,2)
    >>> rho, c, v, l2 = pca_batch(s)
    >>> round(float(rho[0]), 6), c[0].tolist(), round(float(l2[0]), 9)
    (1.0, [1.0, 1.0], 0.0)
    """
    n = np.maximum(sums[:, 0], 1.0)
    mx, my = sums[:, 1] / n, sums[:, 2] / n
    sxx = sums[:, 3] / n - mx * mx
    syy = sums[:, 5] / n - my * my
    sxy = sums[:, 4] / n - mx * my
    rho, direction, _, lam2 = principal_axes(sxx, sxy, syy)
    return np.clip(rho, 0.0, 1.0), np.column_stack([mx, my]), direction, lam2


def rho_rotate_regress(points: np.ndarray, *, iterations: int = 3) -> float:
    """Compute ρ by the paper's recipe (Sect. 3.1): rotate to a 45° trend, regress.

    (a) fit y = m0 x + b0, (b) rotate so the trend has slope 1, (c) compute the standard
    regression correlation; repeated a few times as the tentative trend improves. Used to
    validate the closed form of :func:`ellipca_cli.geometry.pca`; not used by the tracer.

    Parameters
    ----------
    points : ndarray of shape (K, 2)
    iterations : int

    Returns
    -------
    float

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> p = rng.normal(size=(200, 2)) * [3.0, 0.5]
    >>> abs(rho_rotate_regress(p) - pca(p)[0]) < 1e-9
    True
    """
    p = np.asarray(points, dtype=np.float64)
    p = p - p.mean(axis=0)
    # (a) tentative trend: the orthogonal (total least squares) regression line, whose
    # angle is 0.5 atan2(2 Sxy, Sxx - Syy); an ordinary y-on-x fit is biased towards
    # slope 0 and undefined for vertical sets, which is why the paper iterates.
    ang = 0.0
    for _ in range(iterations):
        c, s = np.cos(-ang), np.sin(-ang)
        q = p @ np.array([[c, -s], [s, c]]).T
        sxx, syy, sxy = q[:, 0] @ q[:, 0], q[:, 1] @ q[:, 1], q[:, 0] @ q[:, 1]
        ang += 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    # (b) rotate the set so that the trend has slope 1
    rot = np.pi / 4 - ang
    c, s = np.cos(rot), np.sin(rot)
    q = p @ np.array([[c, -s], [s, c]]).T
    # (c) the standard regression correlation coefficient of the rotated set
    sx, sy = np.sqrt(q[:, 0] @ q[:, 0]), np.sqrt(q[:, 1] @ q[:, 1])
    if sx == 0 or sy == 0:
        return 0.0
    return float(abs(q[:, 0] @ q[:, 1]) / (sx * sy))


@dataclass(frozen=True)
class Scale:
    """Estimated scale of one slice sample (input units).

    Attributes
    ----------
    delta : float
        Effective sampling interval δ along the curve.
    noise : float
        Noise half-width w (half-thickness of the sampled band, uniform-equivalent).
    radius : float
        Support radius R = max(5 δ, 3.5 w).
    rho_typical : float
        Median ρ of disks of radius R on the sample: ρ of a clean stretch.
    rho_spread : float
        Robust standard deviation (1.4826 MAD) of those ρ.
    nn : float
        Median nearest-neighbour distance (over the subsample of at most 1,000 points).
    """

    delta: float
    noise: float
    radius: float
    rho_typical: float
    nn: float
    rho_spread: float = 0.0


def _moment_sums(pts: np.ndarray, owner: np.ndarray, flat: np.ndarray, m: int) -> np.ndarray:
    """Per-disk moment sums [n, Σx, Σy, Σx², Σxy, Σy²] from (disk, point) index pairs."""
    q = pts[flat]
    out = np.zeros((m, 6))
    out[:, 0] = np.bincount(owner, minlength=m)
    for k, col in enumerate((q[:, 0], q[:, 1], q[:, 0] ** 2, q[:, 0] * q[:, 1], q[:, 1] ** 2)):
        out[:, k + 1] = np.bincount(owner, weights=col, minlength=m)
    return out


def estimate_scale(
    points: np.ndarray,
    *,
    tree: cKDTree | None = None,
    delta: float | None = None,
    noise: float | None = None,
    radius: float | None = None,
    max_samples: int = 1000,
) -> Scale:
    """Estimate δ, the noise half-width and the support radius of a noisy curve sample.

    δ is the spacing of points along the curve: the number of points n in a disk of radius
    R centred on the band gives δ ≈ 2R/n. The noise half-width is √(3 λ2) of those disks
    (exact for a uniform band). R starts at 3 spacings (of the 8 nearest neighbours) and
    is iterated to R = max(5 δ, 3.5 w), so the disk always spans several band widths.
    The estimate uses an evenly spaced subsample in lexicographic order, so it does not
    depend on the input order.

    Parameters
    ----------
    points : ndarray of shape (N, 2)
        Distinct points.
    tree : cKDTree, optional
        Index over ``points`` (built when missing).
    delta, noise, radius : float, optional
        Known values; each given value is used instead of its estimate.
    max_samples : int
        Size of the subsample the medians are taken over.

    Returns
    -------
    Scale

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    >>> s = estimate_scale(np.column_stack([np.cos(t), np.sin(t)]) * 100)
    >>> bool(abs(s.delta / (2 * np.pi * 100 / 400) - 1) < 0.15)
    True
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    if tree is None:
        tree = cKDTree(pts)
    if n < 2:
        d = delta or 1.0
        return Scale(d, noise or 0.0, radius or 5 * d, 0.0, d, 0.0)
    order = np.lexsort((pts[:, 1], pts[:, 0]))
    sample = order[np.linspace(0, n - 1, min(n, max_samples)).astype(np.int64)]
    sp = pts[sample]
    # median nearest-neighbour distance over the subsample (all points when n ≤ 1000)
    kq = min(n, _K_START + 1)
    dd, _ = tree.query(sp, k=kq)
    nn = float(np.median(dd[:, 1]))
    if nn <= 0:
        nn = float(np.mean(dd[:, 1])) or 1.0
    # where the search for R starts: the median spacing 2 r_k / k of the k nearest
    # neighbours, or the nearest-neighbour distance when larger. Near-duplicate points
    # (a mesh's vertices from several levels projected onto one plane, a dense band
    # beside sparse stretches) make the nearest neighbour far closer than the spacing
    # along the curve; the k-th neighbour is not fooled by a pair.
    start = max(nn, float(np.median(2.0 * dd[:, -1] / (kq - 1)))) if kq > 2 else nn
    stree = cKDTree(sp)

    def measure(r: float) -> tuple[float, float, float, float] | None:
        # every (sample, point) pair within r, as arrays (no per-disk Python lists)
        pairs = stree.sparse_distance_matrix(tree, r, output_type="ndarray")
        sums = _moment_sums(pts, pairs["i"], pairs["j"], len(sp))
        rho, _, _, lam2 = pca_batch(sums)
        cnt = sums[:, 0]
        ok = cnt >= 3
        if not ok.any():
            return None
        d = delta if delta is not None else float(np.median(2.0 * r / cnt[ok]))
        w = noise if noise is not None else float(np.median(np.sqrt(3.0 * lam2[ok])))
        med = float(np.median(rho[ok]))
        return d, w, med, 1.4826 * float(np.median(np.abs(rho[ok] - med)))

    if radius is not None:
        r = float(radius)
        m = measure(r)
    else:
        # grow R geometrically from 3 spacings (see `start`) and keep the first R
        # that is consistent, R ≥ max(5δ, 3.5 w) measured at R itself. Growing further
        # would let disks reach neighbouring curves, inflating w, and with it R, without
        # bound (nearly touching curves, nested contours).
        # If ρ̃ (the median linearity of the disks) peaks and falls before R becomes
        # consistent, the curves are closer than the noise allows at that ratio: take the
        # peak, the scale at which the sample looks most like curves.
        r0 = 3.0 * (delta if delta is not None else start)
        m, r = None, r0
        peak: tuple[float, tuple[float, float, float, float], float] | None = None
        for j in range(_GROWTH_STEPS):
            rj = r0 * 1.25**j
            mj = measure(rj)
            if mj is None:
                continue
            m, r = mj, rj
            if rj >= max(5.0 * mj[0], 3.5 * mj[1]):
                # consistent: settle on the radius the measurement asks for
                break
            if rj < 5.0 * mj[0]:
                continue  # too few points per disk for ρ̃ to mean much yet
            if peak is None or mj[2] > peak[0]:
                peak = (mj[2], mj, rj)
            if mj[2] < peak[0] - 0.05:
                m, r = peak[1], peak[2]
                break
    if m is None:
        d = delta or nn
        return Scale(float(d), float(noise or 0.0), float(radius or 5.0 * d), 0.0, nn, 0.0)
    d_est, w_est, rho_med, rho_mad = m
    return Scale(float(d_est), float(w_est), float(r), rho_med, nn, rho_mad)

"""Synthetic ground truth: 2D test curves and Hand/Pelvis/Skull-like implicit solids.

Noise models (``K`` is the noise level in units of the nominal sampling interval δn,
as in the paper's Figs. 14–16; the noise *amplitude* is ``a = K δn``):

``uniform``
    each point is displaced along the true curve normal by ``U(-a, a)``; the sample is a
    band of half-width exactly ``a``.
``gaussian``
    each point is displaced by an isotropic 2D normal vector with standard deviation
    ``a / 2`` per axis (95 % of the normal offsets lie within ``a``).

Points are placed along each true curve at arc-length spacing δn with a uniform jitter of
±δn/4 (a nominal sampling interval, not a Poisson process). Outliers are drawn uniformly
in the bounding box of the slice's curves, enlarged by 10 %.

:func:`sample_random_positions` samples as real data does instead: independent uniformly
random arc positions (so gaps of several spacings occur), an optional piecewise-constant
density along the curve, and noise across the curve given as an absolute half-width.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .contour import Contour, nest, polyline_length, resample
from .errors import InputError
from .params import NoiseModel

__all__ = [
    "CURVES",
    "MODELS",
    "Curve",
    "model_slices",
    "resample",
    "sample_contours",
    "sample_random_positions",
    "true_mesh",
    "write_synthetic_stack",
]


# ---------------------------------------------------------------- polylines


def _normals(points: np.ndarray, closed: bool) -> np.ndarray:
    if closed:
        tang = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)
    else:
        tang = np.gradient(points, axis=0)
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-300)
    return np.column_stack([-tang[:, 1], tang[:, 0]])


def sample_contours(
    curves: list[tuple[np.ndarray, bool]],
    *,
    spacing: float = 1.0,
    noise: float = 0.0,
    noise_model: NoiseModel | str = NoiseModel.UNIFORM,
    outliers: float = 0.0,
    rng: np.random.Generator,
) -> np.ndarray:
    """Noisy point sample of some planar curves (see the module docstring for the models).

    Parameters
    ----------
    curves : list of (ndarray of shape (M, 2), bool)
        Dense true polylines and their closed flags.
    spacing : float
        Nominal sampling interval δn.
    noise : float
        Noise level K (amplitude K δn).
    noise_model : NoiseModel or str
    outliers : float
        Extra points, as a fraction of the curve points, uniform in the bounding box.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of shape (N, 2)

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    >>> c = np.column_stack([np.cos(t), np.sin(t)]) * 20
    >>> p = sample_contours([(c, True)], noise=2.0, rng=np.random.default_rng(0))
    >>> bool(np.abs(np.hypot(*p.T) - 20).max() <= 2.0 + 0.05)
    True
    """
    model = NoiseModel.parse(noise_model, name="noise_model")
    if noise < 0 or spacing <= 0 or not (0 <= outliers <= 1):
        raise InputError("need noise ≥ 0, spacing > 0 and 0 ≤ outliers ≤ 1")
    out = []
    for pts, closed in curves:
        fine = resample(pts, spacing / 8.0, closed=closed)
        q = np.vstack([fine, fine[:1]]) if closed else fine
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))])
        total = s[-1]
        n = max(round(total / spacing), 3)
        base = np.arange(n) + (0.0 if closed else 0.5)
        t = (base + rng.uniform(-0.25, 0.25, n)) * (total / (n if closed else n + 0.0))
        t = np.clip(t, 0, total)
        xy = np.column_stack([np.interp(t, s, q[:, 0]), np.interp(t, s, q[:, 1])])
        nrm = _normals(
            np.column_stack([np.interp(t, s, q[:, 0]), np.interp(t, s, q[:, 1])]), closed
        )
        a = noise * spacing
        if model is NoiseModel.UNIFORM:
            xy = xy + nrm * rng.uniform(-a, a, (n, 1))
        else:
            xy = xy + rng.normal(0.0, a / 2.0, (n, 2))
        out.append(xy)
    pts_all = np.vstack(out) if out else np.zeros((0, 2))
    k = round(outliers * len(pts_all))
    if k:
        lo, hi = pts_all.min(axis=0), pts_all.max(axis=0)
        pad = 0.1 * (hi - lo)
        pts_all = np.vstack([pts_all, rng.uniform(lo - pad, hi + pad, (k, 2))])
    return pts_all


def _density_cdf(density: object) -> tuple[np.ndarray, np.ndarray]:
    """Breakpoints (arc fractions) and CDF values of a piecewise-constant density."""
    pieces = [] if density is None else list(density)  # type: ignore[call-overload]
    cuts, weights = [0.0], []
    for k, piece in enumerate(sorted(pieces)):
        try:
            f0, f1, ratio = (float(v) for v in piece)
        except (TypeError, ValueError) as err:
            raise InputError(
                f"density[{k}] must be a (start, end, ratio) triple, got {piece!r}"
            ) from err
        if not (cuts[-1] <= f0 < f1 <= 1.0) or not ratio > 0:
            raise InputError(
                "density pieces must satisfy 0 ≤ start < end ≤ 1, not overlap, and have "
                f"ratio > 0; got {piece!r}"
            )
        if f0 > cuts[-1]:
            cuts.append(f0)
            weights.append(1.0)
        cuts.append(f1)
        weights.append(ratio)
    if cuts[-1] < 1.0:
        cuts.append(1.0)
        weights.append(1.0)
    mass = np.diff(cuts) * np.asarray(weights)
    return np.asarray(cuts), np.concatenate([[0.0], np.cumsum(mass) / mass.sum()])


def sample_random_positions(
    curves: list[tuple[np.ndarray, bool]],
    *,
    spacing: float = 1.0,
    density: list[tuple[float, float, float]] | None = None,
    half_width: float = 0.0,
    noise_model: NoiseModel | str = NoiseModel.UNIFORM,
    rng: np.random.Generator,
) -> np.ndarray:
    """Sample curves at independent, uniformly random arc positions, as real data is.

    Unlike :func:`sample_contours` (a nominal interval with a small jitter), the positions
    are independent draws, so gaps of several spacings occur (the largest of ``n`` gaps
    is about ``spacing · ln n``). Each curve gets ``round(length / spacing)`` points (at
    least 3), so ``spacing`` is the mean sample spacing along the curve, whatever the
    density profile.

    Parameters
    ----------
    curves : list of (ndarray of shape (M, 2), bool)
        True polylines and their closed flags. They are used as given (not resampled):
        polygon corners stay exact, and smooth curves should be passed densely.
    spacing : float
        Mean arc-length spacing of the samples.
    density : list of (float, float, float), optional
        Piecewise-constant relative density along each curve: ``(start, end, ratio)``
        over arc fractions in [0, 1] measured from the first vertex, not overlapping;
        the density is 1 elsewhere. ``[(0.0, 0.3, 10.0)]`` puts 10 times as many points
        per unit length on the first 30 % of each curve as on the rest.
    half_width : float
        Noise across the curve, in input units. ``uniform``: each point moves along the
        normal of its segment by ``U(-half_width, half_width)``, so every point lies
        within ``half_width`` of the curve. ``gaussian``: by ``N(0, half_width / 2)``
        along that normal (95 % within ``half_width``).
    noise_model : NoiseModel or str
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of shape (N, 2)
        The points of all curves, each curve's in the (random) order drawn.

    Raises
    ------
    InputError
        For a malformed curve, ``spacing ≤ 0``, ``half_width < 0`` or a bad density.

    Examples
    --------
    >>> sq = np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]])
    >>> p = sample_random_positions(
    ...     [(sq, True)], half_width=0.5, density=[(0.0, 0.25, 3.0)],
    ...     rng=np.random.default_rng(0))
    >>> len(p)  # perimeter 160 at a mean spacing of 1
    160
    >>> bottom = (p[:, 1] < 1) & (p[:, 0] > 1) & (p[:, 0] < 39)  # the dense quarter
    >>> bool(60 < bottom.sum() < 90)  # 3 / (3 + 1 + 1 + 1) of the points, less corners
    True
    >>> d = np.minimum.reduce([p[:, 0], p[:, 1], 40 - p[:, 0], 40 - p[:, 1]])
    >>> bool(np.abs(d).max() <= 0.5)
    True
    """
    model = NoiseModel.parse(noise_model, name="noise_model")
    if not spacing > 0 or not half_width >= 0:
        raise InputError(f"need spacing > 0 and half_width ≥ 0, got {spacing!r}, {half_width!r}")
    cuts, cdf = _density_cdf(density)
    out = []
    for k, (pts, closed) in enumerate(curves):
        p = np.asarray(pts, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2:
            raise InputError(f"curves[{k}] must be an (M, 2) array with M ≥ 2, got {p.shape}")
        q = np.vstack([p, p[:1]]) if closed else p
        seg = np.diff(q, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg_len)])
        total = s[-1]
        if not total > 0:
            raise InputError(f"curves[{k}] has zero length")
        n = max(round(total / spacing), 3)
        # inverse CDF of the piecewise-constant density, in arc fractions
        t = np.interp(rng.uniform(0.0, 1.0, n), cdf, cuts) * total
        i = np.clip(np.searchsorted(s, t, side="right") - 1, 0, len(seg) - 1)
        u = (t - s[i]) / np.maximum(seg_len[i], 1e-300)
        xy = q[i] + seg[i] * u[:, None]
        # the normal of the point's own segment: exact across a polygon's corners, where
        # a vertex normal would push points off the band
        tang = seg[i] / np.maximum(seg_len[i], 1e-300)[:, None]
        nrm = np.column_stack([-tang[:, 1], tang[:, 0]])
        if model is NoiseModel.UNIFORM:
            off = rng.uniform(-half_width, half_width, n)
        else:
            off = rng.normal(0.0, half_width / 2.0, n)
        out.append(xy + nrm * off[:, None])
    return np.vstack(out) if out else np.zeros((0, 2))


# ---------------------------------------------------------------- 2D test curves


@dataclass(frozen=True)
class Curve:
    """A 2D test case: true curves and the topologies a correct 1-manifold may have.

    Attributes
    ----------
    name : str
    curves : list of (ndarray of shape (M, 2), bool)
        Dense true polylines (closed flag); sizes in units of δn = 1.
    accept : tuple of (int, int)
        Acceptable (closed count, open count) after integration; several when the truth
        self-intersects (any left/right splitting is a correct 1-manifold).
    """

    name: str
    curves: list[tuple[np.ndarray, bool]]
    accept: tuple[tuple[int, int], ...]


def _param(
    f: Callable[[np.ndarray], np.ndarray], t0: float, t1: float, n: int = 4000, closed: bool = True
) -> np.ndarray:
    t = np.linspace(t0, t1, n, endpoint=not closed)
    return np.ascontiguousarray(f(t))


def _circle(cx: float, cy: float, r: float) -> np.ndarray:
    return _param(lambda t: np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)]), 0, 2 * np.pi)


def _curves() -> dict[str, Curve]:
    c: dict[str, Curve] = {}
    c["circle"] = Curve("circle", [(_circle(0, 0, 60), True)], ((1, 0),))
    c["ellipse"] = Curve(
        "ellipse",
        [(_param(lambda t: np.column_stack([90 * np.cos(t), 45 * np.sin(t)]), 0, 2 * np.pi), True)],
        ((1, 0),),
    )
    c["figure_eight"] = Curve(
        "figure_eight",
        [
            (
                _param(
                    lambda t: np.column_stack([100 * np.sin(t), 60 * np.sin(t) * np.cos(t)]),
                    0,
                    2 * np.pi,
                ),
                True,
            )
        ],
        ((1, 0), (2, 0)),
    )
    # limaçon r = 35 + 70 cos θ: a large loop with an inner loop through the node
    c["limacon"] = Curve(
        "limacon",
        [
            (
                _param(
                    lambda t: np.column_stack(
                        [(35 + 70 * np.cos(t)) * np.cos(t), (35 + 70 * np.cos(t)) * np.sin(t)]
                    ),
                    0,
                    2 * np.pi,
                ),
                True,
            )
        ],
        ((1, 0), (2, 0)),
    )
    c["two_circles_crossing"] = Curve(
        "two_circles_crossing",
        [(_circle(-30, 0, 50), True), (_circle(30, 0, 50), True)],
        ((2, 0), (1, 0), (3, 0)),
    )
    c["two_circles_touching"] = Curve(
        "two_circles_touching",
        [(_circle(-50.75, 0, 50), True), (_circle(50.75, 0, 50), True)],
        ((2, 0),),
    )
    c["nested_circles"] = Curve(
        "nested_circles", [(_circle(0, 0, 70), True), (_circle(0, 0, 40), True)], ((2, 0),)
    )
    c["sine_arc"] = Curve(
        "sine_arc",
        [
            (
                _param(
                    lambda t: np.column_stack([t, 25 * np.sin(t / 25)]), -120, 120, closed=False
                ),
                False,
            )
        ],
        ((0, 1),),
    )
    # nodal cubic y² = x²(x + 1), scaled: an open curve crossing itself at the origin
    c["open_self_crossing"] = Curve(
        "open_self_crossing",
        [
            (
                _param(
                    lambda t: np.column_stack([60 * (t * t - 1), 60 * t * (t * t - 1)]),
                    -1.5,
                    1.5,
                    closed=False,
                ),
                False,
            )
        ],
        ((0, 1), (1, 1)),
    )
    c["rounded_square"] = Curve(
        "rounded_square",
        [
            (
                _param(
                    lambda t: np.column_stack(
                        [
                            70 * np.sign(np.cos(t)) * np.abs(np.cos(t)) ** 0.5,
                            70 * np.sign(np.sin(t)) * np.abs(np.sin(t)) ** 0.5,
                        ]
                    ),
                    0,
                    2 * np.pi,
                ),
                True,
            )
        ],
        ((1, 0),),
    )
    # sparse: about 100 points on a closed curve (radius 16 δn); at 5δn the noise is a
    # third of the radius
    c["sparse_circle"] = Curve("sparse_circle", [(_circle(0, 0, 16), True)], ((1, 0),))
    a = np.radians(15)
    c["lines_30deg"] = Curve(
        "lines_30deg",
        [
            (
                _param(
                    lambda t: np.column_stack([t * np.cos(a), t * np.sin(a)]), -90, 90, closed=False
                ),
                False,
            ),
            (
                _param(
                    lambda t: np.column_stack([t * np.cos(a), -t * np.sin(a)]),
                    -90,
                    90,
                    closed=False,
                ),
                False,
            ),
        ],
        ((0, 2),),
    )
    return c


CURVES: dict[str, Curve] = _curves()


# ---------------------------------------------------------------- 3D models (SDF < 0 inside)


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b * (1 - h) + a * h - k * h * (1 - h)


def _capsule(x, y, z, a, b, r):
    pa = np.stack([x - a[0], y - a[1], z - a[2]], axis=-1)
    ba = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    h = np.clip((pa @ ba) / (ba @ ba), 0.0, 1.0)
    return np.linalg.norm(pa - h[..., None] * ba, axis=-1) - r


def _round_box(x, y, z, c, half, r):
    q = np.abs(np.stack([x - c[0], y - c[1], z - c[2]], axis=-1)) - (np.asarray(half) - r)
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0) - r


def _hand(x, y, z):
    # palm and five fingers 29 wide on a 32 pitch: neighbouring fingers 3 δn apart
    d = _round_box(x, y, z, (0, 0, 40), (84, 27, 42), 16)
    for k, xk in enumerate((-64, -32, 0, 32, 64)):
        top = 172 - 14 * abs(k - 2)
        d = _smin(d, _capsule(x, y, z, (xk, 0, 66), (xk, 0, top), 14.5), 5.0)
    return d


def _torus(x, y, z, cx, R, r):
    q = np.hypot(x - cx, y) - R
    return np.hypot(q, z) - r


def _pelvis(x, y, z):
    # two ring bones whose tubes cross: genus 3, thin crossing rings near the top/bottom
    return _smin(_torus(x, y, z, -27, 30, 10), _torus(x, y, z, 27, 30, 10), 2.0)


def _ellipsoid(x, y, z, a, b, c):
    k0 = np.sqrt((x / a) ** 2 + (y / b) ** 2 + (z / c) ** 2)
    return (k0 - 1.0) * min(a, b, c)


def _skull(x, y, z):
    th = np.arctan2(y, x)
    bumps = 1.2 * np.sin(9 * th) * np.cos(z / 9.0)
    outer = _ellipsoid(x, y, z, 70, 85, 60) - bumps
    inner = _ellipsoid(x, y, z, 61, 76, 51)
    d = np.maximum(outer, -inner)
    for sx in (-26, 26):
        eye = np.sqrt((x - sx) ** 2 + (y - 89.0) ** 2 + (z - 8.0) ** 2) - 14.0
        d = np.maximum(d, -eye)
    return d


@dataclass(frozen=True)
class Model:
    """An implicit solid with its slicing range and bounding box."""

    name: str
    sdf: Callable[..., np.ndarray]
    bounds: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    z_range: tuple[float, float]
    default_slices: int


MODELS: dict[str, Model] = {
    "hand": Model("hand", _hand, ((-105, 105), (-45, 45), (-8, 195)), (6.0, 176.0), 24),
    "pelvis": Model("pelvis", _pelvis, ((-75, 75), (-50, 50), (-14, 14)), (-9.0, 9.0), 16),
    "skull": Model("skull", _skull, ((-80, 80), (-95, 110), (-68, 68)), (-54.0, 54.0), 24),
}


def _model(name: str) -> Model:
    try:
        return MODELS[name]
    except KeyError:
        raise InputError(
            f"unknown model {name!r}; choose one of {', '.join(repr(m) for m in MODELS)}"
        ) from None


def model_slices(name: str, z: np.ndarray, *, resolution: float = 0.25) -> list[list[Contour]]:
    """Extract the true contours of a model at levels ``z`` (marching squares).

    Parameters
    ----------
    name : {"hand", "pelvis", "skull"}
    z : ndarray of shape (S,)
    resolution : float
        Grid step of the zero-set extraction.

    Returns
    -------
    list (S) of list of Contour
        Nested and oriented (counter-clockwise around material).
    """
    from skimage.measure import find_contours

    m = _model(name)
    (x0, x1), (y0, y1), _ = m.bounds
    xs = np.arange(x0, x1 + resolution, resolution)
    ys = np.arange(y0, y1 + resolution, resolution)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    out = []
    for zk in np.asarray(z, dtype=float):
        F = m.sdf(X, Y, np.full_like(X, zk))
        F = np.where(F == 0.0, 1e-12, F)  # keep marching squares off exact zeros
        polys = []
        for c in find_contours(F, 0.0):
            if len(c) < 4 or not np.allclose(c[0], c[-1]):
                continue
            p = np.column_stack([x0 + c[:-1, 0] * resolution, y0 + c[:-1, 1] * resolution])
            if polyline_length(p, closed=True) > 4 * resolution:
                polys.append(resample(p, 2 * resolution, closed=True))
        out.append(nest(polys))
    return out


def true_mesh(name: str, *, spacing: float | None = None):
    """Marching-cubes mesh of a model's SDF (watertight: the grid is padded outside).

    Parameters
    ----------
    name : {"hand", "pelvis", "skull"}
    spacing : float, optional
        Grid step (default: 1/100 of the longest side of the bounding box, at least 1).

    Returns
    -------
    trimesh.Trimesh
    """
    import trimesh
    from skimage.measure import marching_cubes

    m = _model(name)
    if spacing is None:
        spacing = max(1.0, max(hi - lo for lo, hi in m.bounds) / 100.0)
    axes = [np.arange(lo - 2 * spacing, hi + 2 * spacing, spacing) for lo, hi in m.bounds]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    F = m.sdf(X, Y, Z)
    # nudge samples off the iso-level so no vertex falls on a grid node
    F = np.where(np.abs(F) < 1e-3 * spacing, 1e-3 * spacing, F)
    verts, faces, _, _ = marching_cubes(F, 0.0, spacing=(spacing,) * 3)
    verts += np.array([a[0] for a in axes])
    # skimage returns an indexed mesh already; process=False keeps it as is (merging
    # vertices by position or dropping degenerate faces would break its manifoldness)
    mesh = trimesh.Trimesh(verts, faces[:, ::-1], process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def write_synthetic_stack(
    name: str,
    out: str | Path,
    *,
    slices: int | None = None,
    spacing: float = 1.0,
    noise: float = 1.0,
    noise_model: NoiseModel | str = NoiseModel.UNIFORM,
    outliers: float = 0.0,
    seed: int = 0,
    with_mesh: bool = True,
) -> dict:
    """Write a synthetic noisy slice stack with its ground truth into folder ``out``.

    Layout: ``out/<name>_NNN.xyz`` (x y z per point), ``out/truth/<name>_NNN.csv``
    (true contours), ``out/truth/mesh.ply`` (marching cubes of the SDF) and
    ``out/manifest.json``. The folder is written to a temporary name and renamed when
    complete; it must not exist yet (the CLI's ``--force`` replaces it).

    Parameters
    ----------
    name : {"hand", "pelvis", "skull"}
    out : path-like
    slices : int, optional
        Number of slices (default: the model's).
    spacing : float
        Nominal sampling interval δn along the curves.
    noise : float
        Noise level K in units of δn.
    noise_model : {"uniform", "gaussian"}
    outliers : float
        Fraction of outlier points.
    seed : int
    with_mesh : bool
        Also write the true mesh (slower).

    Returns
    -------
    dict
        The manifest.
    """
    from .io import atomic_dir, write_contours_csv, write_json, write_mesh

    m = _model(name)
    n = slices or m.default_slices
    if n < 2:
        raise InputError(f"slices must be at least 2, got {n}")
    model = NoiseModel.parse(noise_model, name="noise_model")
    z = np.linspace(m.z_range[0], m.z_range[1], n)
    truth = model_slices(name, z)
    rng = np.random.default_rng(seed)
    manifest: dict = {
        "model": name,
        "slices": n,
        "delta_n": spacing,
        "noise": noise,
        "noise_model": model.value,
        "outliers": outliers,
        "seed": seed,
        "z": z.tolist(),
        "z_spacing": float(z[1] - z[0]),
        "expected_contours": [len(t) for t in truth],
        "files": [],
    }
    out = Path(out)
    with atomic_dir(out, force=True) as tmp:
        (tmp / "truth").mkdir()
        for k, (zk, cs) in enumerate(zip(z, truth, strict=True)):
            stem = f"{name}_{k:03d}"
            pts = sample_contours(
                [(c.points, True) for c in cs],
                spacing=spacing,
                noise=noise,
                noise_model=model,
                outliers=outliers,
                rng=rng,
            )
            pts = pts[rng.permutation(len(pts))]  # unorganised, as a scanner would give
            np.savetxt(
                tmp / f"{stem}.xyz",
                np.column_stack([pts, np.full(len(pts), zk)]),
                fmt="%.5f",
                header=f"{name} slice {k} z={zk:.6g}",
            )
            write_contours_csv(tmp / "truth" / f"{stem}.csv", cs, float(zk))
            manifest["files"].append(f"{stem}.xyz")
        if with_mesh:
            mesh = true_mesh(name)
            write_mesh(tmp / "truth" / "mesh.ply", mesh)
            parts = mesh.split(only_watertight=False)
            manifest["mesh"] = {
                "path": "truth/mesh.ply",
                "watertight": bool(mesh.is_watertight),
                "components": len(parts),
                "bodies": sum(1 for p in parts if p.volume > 0),
                "euler_number": int(mesh.euler_number),
                "genus": [round((2 - p.euler_number) / 2) for p in parts],
                "volume": float(mesh.volume),
            }
        write_json(tmp / "manifest.json", manifest)
    return manifest


# ---------------------------------------------------------------- analytic contour stacks


def _ring(cx: float, cy: float, r: float, n: int, *, ccw: bool = True) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    p = np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])
    return p if ccw else p[::-1].copy()


def torus_stack(
    slices: int, *, n: int = 500, R: float = 30.0, r: float = 10.0
) -> tuple[list[list[Contour]], np.ndarray]:
    """Exact contours of a torus (axis z) on ``slices`` levels strictly inside ±r.

    Parameters
    ----------
    slices : int
    n : int
        Vertices per contour.
    R, r : float
        Major and minor radius.

    Returns
    -------
    contours : list (S) of [outer, hole]
    z : ndarray of shape (S,)

    Examples
    --------
    >>> cs, z = torus_stack(4, n=16)
    >>> len(cs), [c.depth for c in cs[0]]
    (4, [0, 1])
    """
    z = np.linspace(-r, r, slices + 2)[1:-1]
    out = []
    for zk in z:
        w = np.sqrt(r * r - zk * zk)
        out.append(
            [
                Contour(_ring(0, 0, R + w, n), closed=True),
                Contour(_ring(0, 0, R - w, n, ccw=False), closed=True, depth=1, parent=0),
            ]
        )
    return out, z


def spheres_stack(
    slices: int, *, n: int = 500, radius: float = 10.0, separation: float = 16.0
) -> tuple[list[list[Contour]], np.ndarray]:
    """Exact contours of two overlapping spheres: one contour splitting into two.

    Parameters
    ----------
    slices : int
    n : int
        Vertices per contour (approximately, for the merged ones).
    radius, separation : float

    Returns
    -------
    contours : list (S) of list of Contour
    z : ndarray of shape (S,)
    """
    import shapely

    z = np.linspace(-radius, radius, slices + 2)[1:-1]
    h = separation / 2
    out = []
    for zk in z:
        w = np.sqrt(radius * radius - zk * zk)
        u = shapely.union(
            shapely.Point(-h, 0).buffer(w, max(n // 4, 4)),
            shapely.Point(h, 0).buffer(w, max(n // 4, 4)),
        )
        polys = [u] if u.geom_type == "Polygon" else list(u.geoms)
        out.append(
            [
                Contour(np.asarray(shapely.orient_polygons(p).exterior.coords)[:-1], closed=True)
                for p in polys
            ]
        )
    return out, z


def torus_distance(v: np.ndarray, *, R: float = 30.0, r: float = 10.0) -> np.ndarray:
    """Unsigned distance of points (K, 3) to the torus surface."""
    return np.abs(np.hypot(np.hypot(v[:, 0], v[:, 1]) - R, v[:, 2]) - r)


def spheres_distance(
    v: np.ndarray, *, radius: float = 10.0, separation: float = 16.0
) -> np.ndarray:
    """Unsigned distance of points (K, 3) to the surface of the union of two spheres."""
    h = separation / 2
    d1 = np.linalg.norm(v - [-h, 0, 0], axis=1) - radius
    d2 = np.linalg.norm(v - [h, 0, 0], axis=1) - radius
    return np.abs(np.minimum(d1, d2))

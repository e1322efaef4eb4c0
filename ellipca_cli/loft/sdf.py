"""Shape-based interpolation (``method=sdf``): the robust reference lofting method.

Each slice's contours give a signed distance field on a common xy grid (distance to the
polylines through a cKDTree of points spaced an eighth of a cell apart, so within 1/16
of a cell of exact; sign by even-odd containment, negative inside material). Fields are
interpolated linearly along z onto a uniform z grid and iso-surfaced by marching cubes
(scikit-image). Values are nudged off the iso-level (|f| ≥ 10⁻⁴ cell), so marching cubes
never meets an exact zero and the mesh stays manifold. The ends are closed like the tiler's
caps: ``flat`` right at the last slice, ``dome`` up to half a slice spacing beyond it.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..contour import Contour
from ..errors import InputError
from ..geometry import densify
from ..params import CapMode, LoftParams
from .result import LoftResult

__all__ = ["loft_sdf", "signed_distance"]


def signed_distance(
    contours: list[Contour], X: np.ndarray, Y: np.ndarray, *, step: float
) -> np.ndarray:
    """Signed distance to a slice's closed contours (negative inside material).

    Parameters
    ----------
    contours : list of Contour
    X, Y : ndarray
        Query coordinates (same shape).
    step : float
        Densification step of the contours.

    Returns
    -------
    ndarray
        Same shape as X; +inf-free (a slice without contours gives +1e30).

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 256, endpoint=False)
    >>> c = Contour(np.column_stack([np.cos(t), np.sin(t)]) * 10, closed=True)
    >>> d = signed_distance([c], np.array([0.0, 12.0]), np.array([0.0, 0.0]), step=0.05)
    >>> np.round(d, 1).tolist()
    [-10.0, 2.0]
    """
    import shapely

    closed = [c for c in contours if c.closed and len(c.points) >= 3]
    q = np.column_stack([X.ravel(), Y.ravel()])
    if not closed:
        return np.full(X.shape, 1e30)
    pts = np.vstack([densify(c.points, closed=True, step=step) for c in closed])
    d, _ = cKDTree(pts).query(q, workers=-1)
    inside = np.zeros(len(q), dtype=np.int64)
    for c in closed:
        inside += shapely.contains_xy(shapely.Polygon(c.points), q[:, 0], q[:, 1])
    sign = np.where(inside % 2 == 1, -1.0, 1.0)
    return (sign * d).reshape(X.shape)


def loft_sdf(contours: list[list[Contour]], z: np.ndarray, *, params: LoftParams):
    """Mesh a contour stack by shape-based interpolation and marching cubes.

    Parameters
    ----------
    contours : list (S) of list of Contour
    z : ndarray of shape (S,)
    params : LoftParams

    Returns
    -------
    LoftResult
    """
    import trimesh
    from skimage.measure import marching_cubes

    allp = [c.points for cs in contours for c in cs if c.closed]
    if not allp:
        raise InputError("no closed contour in any slice: nothing to loft")
    P = np.vstack(allp)
    lo, hi = P.min(axis=0), P.max(axis=0)
    cell = float((hi - lo).max()) / params.sdf_resolution
    lo, hi = lo - 3 * cell, hi + 3 * cell
    xs = np.arange(lo[0], hi[0] + cell, cell)
    ys = np.arange(lo[1], hi[1] + cell, cell)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    fields = [signed_distance(cs, X, Y, step=cell / 8) for cs in contours]
    fields = [np.minimum(f, 1e3 * cell) for f in fields]
    dz = np.diff(z)
    h0 = float(dz[0]) if len(dz) else cell
    h1 = float(dz[-1]) if len(dz) else cell
    outside = np.full(X.shape, 1e3 * cell)
    if params.caps is CapMode.DOME:
        # half a spacing beyond the ends the section shrinks by that much; then nothing
        zs = [
            z[0] - 0.5 * h0 - 1e-3 * h0,
            z[0] - 0.5 * h0,
            *z,
            z[-1] + 0.5 * h1,
            z[-1] + 0.5 * h1 + 1e-3 * h1,
        ]
        fs = [outside, fields[0] + 0.5 * h0, *fields, fields[-1] + 0.5 * h1, outside]
    else:
        zs = [z[0] - 1e-3 * h0, *z, z[-1] + 1e-3 * h1]
        fs = [outside, *fields, outside]
    zs = np.asarray(zs)
    nz = max(int(np.ceil((zs[-1] - zs[0]) / min(cell, float(np.min(dz)) if len(dz) else cell))), 2)
    zg = np.linspace(zs[0], zs[-1], nz + 1)
    k = np.clip(np.searchsorted(zs, zg, side="right") - 1, 0, len(zs) - 2)
    w = ((zg - zs[k]) / (zs[k + 1] - zs[k]))[:, None, None]
    F = np.stack(fs)  # (Z, X, Y)
    vol = (1 - w) * F[k] + w * F[k + 1]
    vol = np.concatenate([outside[None], vol, outside[None]])  # closed at the ends
    zg = np.concatenate([[zg[0] - cell], zg, [zg[-1] + cell]])
    vol = np.where(np.abs(vol) < 1e-4 * cell, 1e-4 * cell, vol)
    vol = np.transpose(vol, (1, 2, 0))  # (X, Y, Z)
    # non-uniform z: march on index space, then map z through the grid
    verts, faces, _, _ = marching_cubes(vol, 0.0)
    zi = np.interp(verts[:, 2], np.arange(len(zg)), zg)
    V = np.column_stack([lo[0] + verts[:, 0] * cell, lo[1] + verts[:, 1] * cell, zi])
    mesh = trimesh.Trimesh(V, faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    slabs = [{"slab": i, "method": "sdf"} for i in range(len(z) - 1)]
    return LoftResult(mesh, slabs)

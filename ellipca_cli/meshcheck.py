"""Mesh self-intersection test: grid-indexed candidate pairs, exact triangle-triangle test.

trimesh checks watertightness and winding but has no self-intersection test without
python-fcl; this one bins triangle bounding boxes in a uniform grid (cell = twice the
median edge length), so the candidate pairs grow linearly with the mesh, and then applies
the interval-overlap test of Möller (1997) to every candidate pair that shares no vertex.
Coplanar pairs are not reported.
"""

from __future__ import annotations

import numpy as np

__all__ = ["self_intersections"]


def _candidate_pairs(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    T = V[F]
    lo, hi = T.min(axis=1), T.max(axis=1)
    e = np.linalg.norm(T[:, [1, 2, 0]] - T, axis=2)
    cell = 2.0 * float(np.median(e)) or 1.0
    origin = lo.min(axis=0)
    a = np.floor((lo - origin) / cell).astype(np.int64)
    b = np.floor((hi - origin) / cell).astype(np.int64)
    span = b - a + 1
    counts = span.prod(axis=1)
    tri = np.repeat(np.arange(len(F)), counts)
    # enumerate the cells of each box
    off = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    sp = span[tri]
    ix = off % sp[:, 0]
    iy = (off // sp[:, 0]) % sp[:, 1]
    iz = off // (sp[:, 0] * sp[:, 1])
    c = a[tri] + np.column_stack([ix, iy, iz])
    key = (c[:, 0] * 73856093) ^ (c[:, 1] * 19349663) ^ (c[:, 2] * 83492791)
    order = np.lexsort((tri, key))
    key, tri = key[order], tri[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    ends = np.r_[starts[1:], len(key)]
    pairs = []
    for s, t in zip(starts, ends, strict=True):
        n = t - s
        if n < 2:
            continue
        ids = tri[s:t]
        i, j = np.triu_indices(n, 1)
        pairs.append(np.column_stack([ids[i], ids[j]]))
    if not pairs:
        return np.zeros((0, 2), dtype=np.int64)
    P = np.unique(np.sort(np.vstack(pairs), axis=1), axis=0)
    # boxes must overlap; pairs sharing a vertex are adjacent, not intersecting
    ov = np.all((lo[P[:, 0]] <= hi[P[:, 1]]) & (lo[P[:, 1]] <= hi[P[:, 0]]), axis=1)
    P = P[ov]
    fa, fb = F[P[:, 0]], F[P[:, 1]]
    share = (fa[:, :, None] == fb[:, None, :]).any(axis=(1, 2))
    return P[~share]


def self_intersections(mesh, *, tol: float = 1e-9) -> np.ndarray:
    """Pairs of faces that intersect although they share no vertex.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    tol : float
        Relative tolerance on plane distances (units of the bounding box diagonal).

    Returns
    -------
    ndarray of shape (K, 2)
        Face index pairs (empty for a mesh without self-intersections).

    Examples
    --------
    >>> import trimesh
    >>> len(self_intersections(trimesh.creation.icosphere(subdivisions=2)))
    0
    """
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    if len(F) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    P = _candidate_pairs(V, F)
    if len(P) == 0:
        return P
    eps = tol * float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    A, B = V[F[P[:, 0]]], V[F[P[:, 1]]]

    def plane_dist(T, Q):
        n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        d = np.einsum("kij,kj->ki", Q - T[:, :1], n)
        return np.where(np.abs(d) < eps, 0.0, d), n

    dB, nA = plane_dist(A, B)
    dA, nB = plane_dist(B, A)
    sep = (
        np.all(dB > 0, axis=1)
        | np.all(dB < 0, axis=1)
        | np.all(dA > 0, axis=1)
        | np.all(dA < 0, axis=1)
    )
    coplanar = np.all(dB == 0, axis=1)
    cand = ~sep & ~coplanar
    if not cand.any():
        return np.zeros((0, 2), dtype=np.int64)
    A, B, dA, dB, nA, nB, P = A[cand], B[cand], dA[cand], dB[cand], nA[cand], nB[cand], P[cand]
    D = np.cross(nA, nB)
    ax = np.argmax(np.abs(D), axis=1)

    def interval(T, d):
        p = T[np.arange(len(T)), :, ax]  # projection of the vertices on the line's axis
        # the vertex alone on its side of the plane
        s = np.sign(d)
        lone = np.where(s[:, 0] == s[:, 1], 2, np.where(s[:, 0] == s[:, 2], 1, 0))
        # a vertex on the plane: use it as the lone one when the others straddle
        lone = np.where(
            (s == 0).any(axis=1)
            & ~((s[:, 0] == s[:, 1]) | (s[:, 0] == s[:, 2]) | (s[:, 1] == s[:, 2])),
            np.argmin(np.abs(s), axis=1),
            lone,
        )
        k = np.arange(len(T))
        o1 = (lone + 1) % 3
        o2 = (lone + 2) % 3
        pl, dl = p[k, lone], d[k, lone]

        def cut(o):
            po, do = p[k, o], d[k, o]
            den = dl - do
            return np.where(den != 0, pl + (po - pl) * dl / np.where(den != 0, den, 1), pl)

        t1, t2 = cut(o1), cut(o2)
        return np.minimum(t1, t2), np.maximum(t1, t2)

    a0, a1 = interval(A, dA)
    b0, b1 = interval(B, dB)
    hit = (a0 < b1 - eps) & (b0 < a1 - eps)
    return P[hit]

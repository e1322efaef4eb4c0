"""The loft's result type and mesh summary, shared by the tiler and the sdf method.

Kept apart so that :mod:`ellipca_cli.loft.tiling` and :mod:`ellipca_cli.loft.sdf` do not
import each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["CapFallback", "DroppedSlice", "LoftResult", "mesh_summary"]


@dataclass(frozen=True)
class CapFallback:
    """A dome cap that could not be built and was closed flat instead (issue 16).

    Attributes
    ----------
    slice : int
        Index of the capped contours' slice.
    z : float
        Level of that slice.
    side : str
        ``"top"`` (the cap faces +z) or ``"bottom"``.
    reason : str
        Why: the GEOS error message, or the geometric condition met.
    """

    slice: int
    z: float
    side: str
    reason: str


@dataclass(frozen=True)
class DroppedSlice:
    """A slice that was left out of the loft: it has no closed contour (issue 14).

    The stack is lofted across it as if it were not there, so the mesh may come out in
    several bodies; this says where and why.

    Attributes
    ----------
    slice : int
        Index of the slice in the input.
    z : float
        Its level.
    reason : str
        What it holds instead: no contour, or how many open ones.
    """

    slice: int
    z: float
    reason: str


@dataclass(frozen=True, eq=False)
class LoftResult:
    """A lofted mesh with per-slab information.

    Attributes
    ----------
    mesh : trimesh.Trimesh
    slabs : list of dict
        Per slab (i, i+1): method used, pairs, branchings, caps.
    cap_fallbacks : list of CapFallback
        Dome caps closed flat because their offsets could not be computed; empty when
        every cap is what was asked for.
    dropped : tuple of DroppedSlice
        Slices without any closed contour, left out (each also logged as a warning);
        empty when every slice was lofted.
    """

    mesh: object
    slabs: list[dict] = field(default_factory=list)
    cap_fallbacks: list[CapFallback] = field(default_factory=list)
    dropped: tuple[DroppedSlice, ...] = ()


def mesh_summary(mesh: object) -> dict:
    """Vertices, faces, watertightness, bodies, Euler number and volume of a mesh.

    ``components`` counts connected surface pieces; ``bodies`` counts those enclosing
    material (positive volume), so a hollow shell is one body with two components.

    Parameters
    ----------
    mesh : trimesh.Trimesh

    Returns
    -------
    dict
    """
    import trimesh

    vols = np.zeros(0)
    if len(mesh.faces):
        # face components over shared edges, and each one's signed volume (the divergence
        # theorem: a sum of tetrahedra against the origin), without building submeshes
        labels = trimesh.graph.connected_component_labels(
            mesh.face_adjacency, node_count=len(mesh.faces)
        )
        tri = mesh.triangles
        tet = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
        vols = np.bincount(labels, weights=tet)
    return {
        "vertices": len(mesh.vertices),
        "faces": len(mesh.faces),
        "watertight": bool(mesh.is_watertight),
        "winding_consistent": bool(mesh.is_winding_consistent),
        "components": len(vols),
        "bodies": int(np.count_nonzero(vols > 0)),
        "euler_number": int(mesh.euler_number),
        "volume": float(vols.sum()),
    }

"""Lofting: contours of adjacent slices into one watertight mesh (``method=tile``).

* **Correspondence** between slices i and i+1 by overlap of the contours' nesting
  faces (a contour's region minus its direct children's; shapely, STRtree-indexed),
  only between contours of equal nesting parity (outer boundaries with outer
  boundaries, holes with holes); never by input order. With
  ``proximity``, a contour left without a partner is matched to the nearest unmatched
  contour of the same parity on the other slice when they are closer than the smaller
  one's equivalent radius (a thin oblique tube whose sections do not overlap).
* **Components** of the correspondence graph are tiled as one band each:
  a 1:1 pair directly; a 1:n, n:1 or n:m component by first merging each side into one
  *composite* contour — the side's contours joined by a pair of bridges between their
  closest vertices (Christiansen–Sederberg / Meyers et al.), no vertex repeated; a thin
  corridor of two triangles closes the crotch. The merge happens a tenth of a spacing
  inside the slab (the rings are carried there by straight walls), so the slice plane
  keeps its own rings and no corridor lies in the plane of a cap. Only siblings (rings
  with the same parent) are merged; other members of a component are capped.
* **Tiling** of two loops: vertices are matched by normalised arc length from a common
  start (the closest vertex pair), advancing on whichever loop is behind; O(m + n). A
  band whose section would fold at some height is retiled with the shortest total span
  (avoiding fans that fold next to a loop: a cusp's tip fanned to an edge turning back),
  and a fold left is retiled by trying every order of the steps in a short window.
  Every triangle uses contour vertices only, so cutting the mesh at a slice returns the
  slice's contours exactly.
* **Caps** close every contour that has no partner on one side (appearing/vanishing
  contours, first and last slices), over the even-odd regions of the capped rings:
  ``flat`` triangulates them (earcut, with the collinear ring vertices earcut skips put
  back) in their plane; ``dome`` follows the trend of the section from the slice a
  spacing back (:func:`~ellipca_cli.loft.caps.cap_shape`): a section that closes gets
  inward offsets of the region on a circular profile up to where its half-width
  extrapolates to zero (a quarter to one spacing), the last level closed flat; one that
  does not (a prism's end) is carried straight by vertical walls half a spacing beyond
  the slice, where its end is expected, and closed flat there; a region with no partner
  either way gets domes of half a spacing.
  A region with no partner on either side (a structure seen on one slice only) would get
  two flat caps in one plane, of no thickness: with ``flat`` it is a slab instead, its
  rings carried a quarter of the spacing below and above the slice by vertical walls
  and closed flat there (less where another tube leans over the region), so the mesh's
  section on both sides of the slice is the slice's region, as with domes, which rise
  up to half a spacing each way.

Triangles are wound counter-clockwise seen from outside: outer contours run
counter-clockwise and holes clockwise (the integration's convention), and each band
triangle ``(a_i, a_i+1, b_j)`` / ``(a_i, b_j+1, b_j)`` then faces away from material.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable

import numpy as np

from ..contour import Contour
from ..errors import InputError, InvariantError
from ..geometry import densify
from ..params import CapMode, LoftMethod, LoftParams, is_strict
from .caps import _cap, _cap_regions, _slab
from .correspondence import _closed_nested, _faces, one_to_one
from .domes import _domes
from .result import CapFallback, DroppedSlice, LoftResult, mesh_summary
from .tiling import _band_job, _drop_cancelling, _to_global

__all__ = ["CapFallback", "DroppedSlice", "LoftResult", "loft", "mesh_summary", "one_to_one"]

log = logging.getLogger(__name__)


def _ceiling(
    swept: list[list[tuple[float, np.ndarray]]],
    trees: dict[int, tuple],
    k: int,
    top: bool,
    rings: list[np.ndarray],
    V: np.ndarray,
) -> float:
    """How far a dome over ``rings`` (slice k) may rise before another tube is over it.

    The other tubes of the slab the dome rises into are sampled at a few heights
    (:func:`~ellipca_cli.loft.tiling._swept`); where a sampled section's boundary
    crosses into the region, a tube leans over it at that height, and the dome keeps to
    half the height of the first such section (inf: nothing over it).
    """
    import shapely

    s = k if top else k - 1
    if not 0 <= s < len(swept) or not swept[s]:
        return np.inf
    if s not in trees:
        zs = np.array([zz for zz, _ in swept[s]])
        geoms = [shapely.linearrings(p) for _, p in swept[s]]
        trees[s] = (zs, shapely.STRtree(geoms))
    zs, tree = trees[s]
    region = shapely.Polygon(V[rings[0], :2], [V[r, :2] for r in rings[1:]])
    if not region.is_valid:
        region = shapely.make_valid(region)
    hit = tree.query(region, predicate="intersects")
    if not len(hit):
        return np.inf
    z0 = float(V[rings[0][0], 2])
    return 0.5 * float(np.min(np.abs(zs[hit] - z0)))


#: with flat caps, a region capped on both sides (rings with no partner on either side:
#: a structure seen on one slice only) is a slab reaching this fraction of the spacing
#: below and above its slice. Its two flat caps would coincide and cancel (no thickness,
#: no section); a quarter spacing is half of what a dome cap rises, so the slab of a ring
#: never meets that of a ring on the next slice (which stops a quarter spacing short of
#: it from the other side), and the mesh's section anywhere within it is the region
FLAT_SLAB = 0.25

#: ... and one side of such a slab is closed flat in the slice plane when another tube
#: leans over the region closer than this fraction of the spacing (see :func:`_ceiling`)
_MIN_SLAB = 1e-3


#: contour edges longer than this many times the stack's median edge are split (see
#: :func:`_split_long_edges`)
LONG_EDGE = 2.0


def _split_long_edges(slices: list[list[Contour]]) -> list[list[Contour]]:
    """Split edges longer than ``LONG_EDGE`` median edges into equal pieces.

    The tiler matches vertices by arc length, so a coarse loop (a four-vertex box against
    a finely sampled ring) is tiled in long fans that cut through the slab, where they
    meet the domes of the caps beside them. The new vertices lie on the edges: each
    slice's region, and so the mesh's section there, is unchanged.
    """
    edges = [
        np.hypot(*np.diff(np.vstack([c.points, c.points[:1]]), axis=0).T)
        for cs in slices
        for c in cs
    ]
    if not edges:
        return slices
    h = LONG_EDGE * float(np.median(np.concatenate(edges)))
    if h <= 0:
        return slices
    out = []
    for cs in slices:
        row = []
        for c in cs:
            seg = np.hypot(*np.diff(np.vstack([c.points, c.points[:1]]), axis=0).T)
            if seg.max() > h:
                p = densify(c.points, closed=True, step=h)[:-1]
                c = dataclasses.replace(c, points=np.ascontiguousarray(p))
            row.append(c)
        out.append(row)
    return out


def _dropped(contours: list[list[Contour]], z: np.ndarray) -> tuple[DroppedSlice, ...]:
    """List the slices without a closed contour of three vertices or more, and why."""
    out = []
    for k, cs in enumerate(contours):
        if any(c.closed and len(c.points) >= 3 for c in cs):
            continue
        n_open = sum(1 for c in cs if not c.closed)
        n_short = len(cs) - n_open
        if not cs:
            why = "no contour"
        elif n_open and not n_short:
            why = f"{n_open} open contour{'s' if n_open > 1 else ''}, no closed one"
        else:
            why = (
                f"{n_open} open contour{'s' if n_open != 1 else ''} and {n_short} closed "
                f"one{'s' if n_short > 1 else ''} of fewer than 3 vertices"
            )
        out.append(DroppedSlice(k, float(z[k]), why))
    return tuple(out)


def loft(
    contours: list[list[Contour]],
    z: np.ndarray,
    *,
    params: LoftParams | None = None,
    map_fn: Callable | None = None,
    **kwargs: object,
) -> LoftResult:
    """Loft per-slice closed contours into a watertight, outward-wound mesh.

    Parameters
    ----------
    contours : list (S) of list of Contour
        Closed contours per slice (open ones are ignored); nesting is recomputed.
    z : ndarray of shape (S,)
        Strictly increasing slice levels.
    params : LoftParams, optional
    map_fn : callable, optional
        ``map``-like function the slabs between consecutive slices are tiled with (a
        process pool's ``map``); the built-in ``map`` by default. The mesh does not
        depend on it.
    **kwargs
        Fields of :class:`~ellipca_cli.params.LoftParams` instead of ``params``.

    Returns
    -------
    LoftResult
        A slice without any closed contour is left out (the slices beside it are lofted
        to each other across it) and listed in ``dropped``, with a logged warning.

    Raises
    ------
    InputError
        For mismatched lengths, non-increasing z or a stack without any closed contour.

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    >>> ring = np.column_stack([np.cos(t), np.sin(t)]) * 10
    >>> res = loft([[Contour(ring, closed=True)]] * 3, np.array([0.0, 1.0, 2.0]))
    >>> s = mesh_summary(res.mesh); s["watertight"], s["bodies"], s["euler_number"]
    (True, 1, 2)
    """
    import shapely
    import trimesh

    prm = params if params is not None else LoftParams(**kwargs)  # type: ignore[arg-type]
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 1 or len(z) != len(contours):
        raise InputError(f"z must have shape ({len(contours)},), got {z.shape}")
    if len(z) > 1 and not np.all(np.diff(z) > 0):
        raise InputError("z must be strictly increasing")
    dropped = _dropped(contours, z)
    if dropped and len(dropped) < len(contours):
        for d in dropped:
            log.warning("slice %d (z = %g) is not lofted: %s", d.slice, d.z, d.reason)
    if prm.method is LoftMethod.SDF:
        from .sdf import loft_sdf

        return dataclasses.replace(loft_sdf(contours, z, params=prm), dropped=dropped)
    slices = _split_long_edges([_closed_nested(cs) for cs in contours])
    if not any(slices):
        raise InputError("no closed contour in any slice: nothing to loft")
    if prm.caps is CapMode.FLAT and sum(1 for cs in slices if cs) == 1:
        raise InputError(
            "one slice with flat caps encloses no volume (both caps lie in its plane); "
            "use dome caps or more slices"
        )
    # global vertex array: every contour vertex once
    verts, loops = [], []
    base = 0
    for k, cs in enumerate(slices):
        lk = []
        for c in cs:
            verts.append(np.column_stack([c.points, np.full(len(c.points), z[k])]))
            lk.append(np.arange(base, base + len(c.points)))
            base += len(c.points)
        loops.append(lk)
    V = np.vstack(verts)
    faces: list[np.ndarray] = []
    flat_caps: list[np.ndarray] = []
    dz_all = np.diff(z)
    dz_typ = float(np.median(dz_all)) if len(dz_all) else 1.0
    slabs = []
    matched_lo: list[set[int]] = [set() for _ in slices]  # contours with a partner above
    matched_hi: list[set[int]] = [set() for _ in slices]  # contours with a partner below
    # slabs are independent: each job gets the vertices of its two slices only
    starts = [int(lk[0][0]) if lk else 0 for lk in loops]
    jobs = []
    for k in range(len(slices) - 1):
        s0 = starts[k] if loops[k] else starts[k + 1]
        e1 = max([int(lp[-1]) + 1 for lp in loops[k] + loops[k + 1]], default=s0)
        jobs.append(
            (
                slices[k],
                [lp - s0 for lp in loops[k]],
                slices[k + 1],
                [lp - s0 for lp in loops[k + 1]],
                V[s0:e1],
                prm,
                float(dz_all[k]),
                s0,
            )
        )
    # partners of each contour in the slice below / above (for the domes' reach)
    below: list[dict[int, list[int]]] = [{} for _ in slices]
    above: list[dict[int, list[int]]] = [{} for _ in slices]
    # new vertices (the composites' levels, the domes) go after the contour vertices,
    # in a fixed order, and are stacked once at the end
    extra_v: list[np.ndarray] = []
    n_verts = len(V)
    swept: list[list[tuple[float, np.ndarray]]] = []  # per slab: its bands' sections
    for k, (f, ma, mb, info, new_v) in enumerate((map_fn or map)(_band_job, jobs)):
        n_local, s0 = len(jobs[k][4]), jobs[k][7]
        faces += [_to_global(x, n_local, s0, n_verts) for x in f]
        if len(new_v):
            extra_v.append(new_v)
            n_verts += len(new_v)
        matched_lo[k] |= ma
        matched_hi[k + 1] |= mb
        for ga, gb in info.pop("tiled", []):
            for j in gb:
                below[k + 1][j] = ga
            for i in ga:
                above[k][i] = gb
        swept.append(info.pop("swept", []))
        slabs.append({"slab": k, "method": "tile", **info})
    faces_of: dict[int, list] = {}  # nesting faces of a slice, computed once
    fallbacks: list[CapFallback] = []
    domes: list[tuple] = []  # (slice, top, region, rings, dz, trend, ceiling), at the end
    trees: dict[int, tuple] = {}  # per slab: an STRtree of its bands' sections
    for k, cs in enumerate(slices):
        dz_up = float(dz_all[k]) if k < len(dz_all) else dz_typ
        dz_dn = float(dz_all[k - 1]) if k > 0 else dz_typ
        both: list[list[int]] = []
        if prm.caps is CapMode.FLAT:
            # a region capped alike on both sides (rings with no partner either way) is
            # a slab through its plane, not two flat caps that cancel
            tops = _cap_regions(cs, {i for i in range(len(cs)) if i not in matched_lo[k]})
            dns = _cap_regions(cs, {i for i in range(len(cs)) if i not in matched_hi[k]})
            both = [r for r in tops if r in dns]
            for region in list(both):
                rings = [loops[k][i] for i in region]
                reach = []
                for top, dz in ((True, dz_up), (False, dz_dn)):
                    h = min(FLAT_SLAB * dz, _ceiling(swept, trees, k, top, rings, V))
                    reach.append(h if h >= _MIN_SLAB * dz else 0.0)
                if not any(reach):
                    both.remove(region)  # nowhere to rise: two cancelling caps, as before
                    continue
                f, new_v = _slab(rings, V, up=reach[0], down=reach[1], base=n_verts)
                faces += f
                extra_v.append(new_v)
                n_verts += len(new_v)
        for top, matched, dz in ((True, matched_lo[k], dz_up), (False, matched_hi[k], dz_dn)):
            capped = {i for i in range(len(cs)) if i not in matched}
            for region in _cap_regions(cs, capped):
                if region in both:
                    continue
                rings = [loops[k][i] for i in region]
                if prm.caps is CapMode.DOME:
                    # the neighbour on the other side says how fast the section shrinks
                    j = k - 1 if top else k + 1
                    prev = (below if top else above)[k].get(region[0], [])
                    trend = None
                    if prev and 0 <= j < len(slices):
                        if j not in faces_of:
                            faces_of[j] = _faces(slices[j])
                        face = shapely.union_all([faces_of[j][i] for i in prev])
                        trend = (face, abs(float(z[k] - z[j])))
                    ceiling = _ceiling(swept, trees, k, top, rings, V)
                    domes.append((k, top, [cs[i] for i in region], rings, dz, trend, ceiling))
                else:
                    flat_caps.append(_cap(rings, V, top=top))
    if domes:
        f, new_v, why = _domes(domes, V, base=n_verts, prm=prm)
        # a dome that could not rise closes flat in its slice plane: those faces (on
        # contour vertices only) may cancel like flat caps
        for Fd in f:
            in_plane = (Fd < len(V)).all(axis=1)
            if in_plane.any():
                flat_caps.append(Fd[in_plane])
                Fd = Fd[~in_plane]
            faces.append(Fd)
        extra_v.append(new_v)
        for (k, top, *_), reason in zip(domes, why, strict=True):
            if reason is not None:
                side = "top" if top else "bottom"
                log.warning("dome cap at slice %d (%s) closed flat: %s", k, side, reason)
                fallbacks.append(CapFallback(k, float(z[k]), side, reason))
    V = np.vstack([V, *extra_v])
    # a ring without a partner on either side gets a top and a bottom flat cap, the same
    # faces wound both ways: zero thickness, no surface. Nothing else can coincide (the
    # branchings' corridors lie off the slice planes, domes that rise go opposite ways)
    if flat_caps:
        faces.append(_drop_cancelling(np.vstack(flat_caps)))
    F = np.vstack(faces)
    mesh = trimesh.Trimesh(V, F, process=False)
    if is_strict():
        s = mesh_summary(mesh)
        if not s["watertight"] or s["volume"] <= 0:
            raise InvariantError(f"lofted mesh is not watertight with positive volume: {s}")
    return LoftResult(mesh, slabs, fallbacks, dropped)

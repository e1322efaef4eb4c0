"""Caps: closing every contour that has no partner on one side.

Appearing and vanishing contours, first and last slices are closed over the even-odd
regions of the capped rings: ``flat`` triangulates them (earcut, with the collinear ring
vertices earcut skips put back) in their plane; ``dome`` follows the trend of the
section (:func:`cap_shape`): where it closes (its partner a slice back is wider), a dome
of inward offsets of the region on a circular profile, up to where the section's
half-width extrapolates to zero (within a spacing), the last level closed flat; where it
does not close (a prism's end, a cylinder's), a prism: vertical walls half a spacing
beyond the slice, closed flat.
"""

from __future__ import annotations

import itertools

import numpy as np

from ..contour import Contour, resample, signed_area
from ..errors import InvariantError
from ..params import LoftParams
from .correspondence import _with_parents
from .tiling import _band, _tile


def _cap(rings: list[np.ndarray], V: np.ndarray, *, top: bool) -> np.ndarray:
    """Flat faces closing a region (outer ring, then hole rings) in its slice plane."""
    import mapbox_earcut as earcut

    loop = np.concatenate(rings)
    P = V[loop, :2]
    ends = np.cumsum([len(r) for r in rings]).astype(np.uint32)
    tri = earcut.triangulate_float64(P, ends).reshape(-1, 3)
    if len(tri) == 0:
        raise InvariantError("earcut could not triangulate a cap")
    tri = _restore_collinear(tri.astype(np.int64), ends.astype(np.int64))
    tri = _flip_slivers(tri, P)
    # wind like the outer ring for a top cap (facing +z around material), else reversed
    a, b, c = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
    ccw = ((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]) > 0
    outer_ccw = signed_area(V[rings[0], :2]) > 0
    want = outer_ccw if top else not outer_ccw
    tri = np.where((ccw == want)[:, None], tri, tri[:, ::-1])
    return loop[tri]


#: a cap triangle whose height is below this fraction of its longest edge is a sliver
#: (earcut clips ears through nearly straight ring vertices), and its longest edge is
#: flipped (:func:`_flip_slivers`). Dome levels resampled along an offset's straight edge
#: put vertices on it to 10⁻¹⁶ of its length, and once the mesh is written in float32
#: (STL) such an ear lies on its long edge or folds over it (pelvis reconstruction, dome
#: caps: 14 self-intersecting faces). 10⁻⁴ (a turn of 0.006°) is far above rounding and
#: far below any triangle a cap needs
SLIVER = 1e-4

#: ... and so is one lower than this many float32 units (2⁻²⁴) of the cap's largest
#: coordinate, whatever its edges: rounding to float32 moves each vertex by up to 0.7 of
#: one, so a height changes by up to about 1.4; 4 keeps every other triangle's winding
#: (64 flagged the ears of a 400-vertex ring of radius 10 at coordinates near 600)
SLIVER_ULPS = 4.0

#: at most this many rounds of flips (a flip can leave a sliver beside it)
_FLIP_ROUNDS = 8


def _slivers(tri: np.ndarray, P: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Find the slivers (see ``SLIVER``) and each triangle's vertex opposite its longest edge.

    ``floor`` is the least height that is not a sliver, whatever the edge.
    """
    a, b, c = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
    edge = np.column_stack([np.hypot(*(c - b).T), np.hypot(*(a - c).T), np.hypot(*(b - a).T)])
    k = np.argmax(edge, axis=1)
    L = edge[np.arange(len(tri)), k]
    ar = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    return ar <= np.maximum(SLIVER * L, floor) * L, k


def _caps_many(loops: list[np.ndarray], V: np.ndarray, tops: np.ndarray) -> np.ndarray:
    """Flat faces closing many single-ring regions (:func:`_cap` for each, batched).

    Earcut runs ring by ring; the orientation, the check for skipped vertices and for
    slivers run once over all rings, and only the rare ring that needs it goes through
    :func:`_restore_collinear` or :func:`_flip_slivers`.

    Parameters
    ----------
    loops : list of ndarray of int
        Each region's ring (indices into ``V``), at least three vertices.
    V : ndarray of shape (N, 3)
    tops : ndarray of shape (R,) of bool
        Whether each cap faces +z.

    Returns
    -------
    ndarray of shape (K, 3)
        Faces, in indices into ``V``.
    """
    import mapbox_earcut as earcut

    if not loops:
        return np.zeros((0, 3), dtype=np.int64)
    lens = np.array([len(lp) for lp in loops])
    loop = np.concatenate(loops)
    P = np.ascontiguousarray(V[loop, :2])
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
    tris = []
    for s, m in zip(starts.tolist(), lens.tolist(), strict=True):
        t = earcut.triangulate_float64(P[s : s + m], np.array([m], dtype=np.uint32))
        if len(t) == 0:
            raise InvariantError("earcut could not triangulate a cap")
        tris.append(t.reshape(-1, 3).astype(np.int64) + s)
    cnt = np.array([len(t) for t in tris])
    tri = np.vstack(tris)
    rid = np.repeat(np.arange(len(loops)), cnt)
    used = np.zeros(len(P), dtype=bool)
    used[tri.ravel()] = True
    all_used = np.logical_and.reduceat(used, starts)
    floor = SLIVER_ULPS * 2.0**-24 * float(np.abs(P).max(initial=0.0))
    thin = np.zeros(len(loops), dtype=bool)
    thin[rid[_slivers(tri, P, floor)[0]]] = True
    fix = np.flatnonzero(~all_used | thin)
    if len(fix):
        parts = np.split(tri, np.cumsum(cnt)[:-1])
        for r in fix.tolist():
            s, m = int(starts[r]), int(lens[r])
            t = _restore_collinear(parts[r] - s, np.array([m]))
            parts[r] = _flip_slivers(t, P[s : s + m]) + s
        cnt = np.array([len(t) for t in parts])
        tri = np.vstack(parts)
        rid = np.repeat(np.arange(len(loops)), cnt)
    # wind like the ring for a top cap (facing +z around material), else reversed: the
    # ring's orientation by the shoelace formula about its first vertex
    q = P - P[np.repeat(starts, lens)]
    nxt = np.roll(np.arange(len(P)), -1)
    nxt[starts + lens - 1] = starts
    area = np.add.reduceat(q[:, 0] * q[nxt, 1] - q[nxt, 0] * q[:, 1], starts)
    a, b, c = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
    ccw = ((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]) > 0
    want = (area > 0) == np.asarray(tops, dtype=bool)
    tri = np.where((ccw == want[rid])[:, None], tri, tri[:, ::-1])
    return loop[tri]


def _flip_slivers(tri: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Flip the long edge of every sliver of a planar triangulation.

    A sliver (a, v, b), with v within ``SLIVER`` of its longest edge (a, b) (and not less
    than ``SLIVER_ULPS`` float32 units of the coordinates), shares that edge with a
    triangle (b, a, c) on the other side; the two become (v, a, c) and (v, c, b), which
    cover the same quadrilateral, when both keep the winding. A sliver on the region's
    boundary (no triangle across) stays.

    Parameters
    ----------
    tri : ndarray of shape (T, 3)
        Triangles (indices into ``P``), consistently wound.
    P : ndarray of shape (N, 2)

    Returns
    -------
    ndarray of shape (T, 3)
    """
    tri = tri.copy()
    n = len(P)
    floor = SLIVER_ULPS * 2.0**-24 * float(np.abs(P).max(initial=0.0))

    def area2(t: np.ndarray) -> np.ndarray:
        a, b, c = P[t[..., 0]], P[t[..., 1]], P[t[..., 2]]
        return (b - a)[..., 0] * (c - a)[..., 1] - (b - a)[..., 1] * (c - a)[..., 0]

    n_bad = len(tri) + 1
    for _ in range(_FLIP_ROUNDS):
        bad, k = _slivers(tri, P, floor)
        if not bad.any() or np.count_nonzero(bad) >= n_bad:
            break  # none left, or the flips only moved them
        n_bad = np.count_nonzero(bad)
        # directed edges (u, v) of every triangle, for the one across each sliver's
        # long edge
        u = tri.ravel()
        w = np.roll(tri, -1, axis=1).ravel()
        key = u * n + w
        order = np.argsort(key)
        skey = key[order]
        sign = np.sign(area2(tri))
        busy = np.zeros(len(tri), dtype=bool)
        flipped = False
        for t in np.flatnonzero(bad).tolist():
            if busy[t]:
                continue
            kk = int(k[t])
            v, a, b = int(tri[t, kk]), int(tri[t, (kk + 1) % 3]), int(tri[t, (kk + 2) % 3])
            j = int(np.searchsorted(skey, b * n + a))
            if j == len(skey) or skey[j] != b * n + a:
                continue  # the long edge is on the boundary
            s = int(order[j]) // 3
            if busy[s]:
                continue
            c = int(next(x for x in tri[s].tolist() if x not in (a, b)))
            new = np.array([[v, a, c], [v, c, b]])
            ar = area2(new)
            ref = sign[s]
            if ref == 0 or not (np.sign(ar) == ref).all():
                continue
            tri[t], tri[s] = new
            busy[t] = busy[s] = True
            flipped = True
        if not flipped:
            break
    return tri


def _restore_collinear(tri: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Put back the ring vertices earcut skipped, so every ring edge bounds one face.

    Earcut drops vertices collinear with their neighbours; the cap then spans the edge
    (a, b) past a skipped run v1..vk while the band beside it uses (a, v1) ... (vk, b),
    and the mesh is not watertight. The triangle on (a, b) is fanned from its third
    vertex into (a, v1, c), (v1, v2, c), ..., (vk, b, c): same area, no T-junction.

    One triangle can span runs on two or three of its edges (two long ring edges in a row
    split at their midpoints, both skipped, and one ear clipped over the three ends:
    pelvis reconstruction, slice 0). Each run then fans the fan triangle that now holds
    its edge, from that triangle's own third vertex (the previous run's vertex next to
    it, which lies off this edge's line), so the triangle is cut once into a fan of fans;
    fanning the original triangle once per run laid the fans over each other and left
    its other ring edges open.
    """
    n = int(ends[-1])
    used = np.zeros(n, dtype=bool)
    used[tri.ravel()] = True
    if used.all():
        return tri
    starts = np.concatenate([[0], ends[:-1]])
    # only the triangles on a used vertex next to a skipped one can span a run
    gap = ~used
    near = np.zeros(n, dtype=bool)
    rid = np.repeat(np.arange(len(ends)), ends - starts)
    pos = np.arange(n) - starts[rid]
    m_r = (ends - starts)[rid]
    near |= gap[starts[rid] + (pos + 1) % m_r] | gap[starts[rid] + (pos - 1) % m_r]
    # the live triangles near a gap, by id (the originals' rows, then the fans' from
    # len(tri) on), and which one holds each directed edge now
    live: dict[int, tuple[int, int, int]] = {}
    edge_tri: dict[tuple[int, int], int] = {}

    def add(t: int, f: tuple[int, int, int]) -> None:
        live[t] = f
        i, j, k = f
        for a, b in ((i, j), (j, k), (k, i)):
            edge_tri[(a, b)] = t

    for t in np.flatnonzero(near[tri].any(axis=1)).tolist():
        add(t, tuple(tri[t].tolist()))
    n_new = len(tri)
    keep = np.ones(len(tri), dtype=bool)
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        m = e - s
        if used[s:e].all() or not used[s:e].any():
            continue
        first = s + int(np.flatnonzero(used[s:e])[0])
        r = 0
        while r < m:
            a = s + (first - s + r) % m
            run = []
            b = s + (a - s + 1) % m
            while not used[b]:
                run.append(b)
                b = s + (b - s + 1) % m
            r += len(run) + 1
            if not run:
                continue
            for key, chain in (((a, b), [a, *run, b]), ((b, a), [b, *run[::-1], a])):
                t = edge_tri.get(key)
                if t is None or t not in live:
                    continue
                c = set(live[t]) - {key[0], key[1]}
                if len(c) != 1:
                    continue
                c = c.pop()
                del live[t]
                if t < len(tri):
                    keep[t] = False
                # (a, b, c) keeps the triangle's winding, and so does each (p, q, c)
                for p, q in itertools.pairwise(chain):
                    add(n_new, (p, q, c))
                    n_new += 1
                break
    extra = [f for t, f in live.items() if t >= len(tri)]
    if not extra:
        return tri
    return np.vstack([tri[keep], np.asarray(extra, dtype=np.int64)])


#: a capped region counts as closing when the partner it is tiled to on the slice a
#: spacing back has an inradius more than this factor above its own (5 %: well above the
#: error of GEOS's inscribed circle, a thousandth of the region's extent, so two sections
#: of one prism never count as closing)
CLOSING_RATIO = 1.05

#: a closing section's dome reaches where its half-width extrapolates to zero, kept
#: within this fraction of the spacing and ``DOME_MAX_REACH`` of it. Near a smooth
#: extremum ρ² shrinks linearly with the distance to it (ρ here, ρ' a spacing s back:
#: H = s·ρ²/(ρ'² − ρ²)); the floor keeps a dome over a section that closes fast (a cone's
#: tip, whose ρ² shrinks faster than linearly) from vanishing into its plane
DOME_MIN_REACH = 0.25

#: ... and a closed object ends within one spacing beyond its last section, whatever the
#: trend says (evenly spaced planes through it leave no more than a spacing uncut)
DOME_MAX_REACH = 1.0

#: a section that does not close (as wide as its partner a spacing back or wider, or with
#: none: a prism's or an end-on cylinder's end, a bottle's base) is carried straight
#: beyond its slice by this fraction of the spacing and closed flat. Its object ends
#: somewhere within the next spacing, anywhere alike for planes laid without regard to
#: it: half a spacing is that end's expected position, and straight walls keep the
#: section as it is up to there (a dome of that reach held two thirds of the volume:
#: boxes and cylinders sliced at random offsets came out 7 % and 6 % short on average)
PRISM_REACH = 0.5

#: a prism that a neighbouring tube's band leaves less than this fraction of the spacing
#: to rise into (see ``ceiling``) is closed flat in the slice plane instead
PRISM_MIN_REACH = 1e-3


def cap_shape(
    rmax: np.ndarray, r_prev: np.ndarray, s_prev: np.ndarray, dz: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """How far each cap reaches beyond its slice, and whether it is a prism.

    Parameters
    ----------
    rmax : ndarray of shape (R,)
        The capped regions' inradii.
    r_prev : ndarray of shape (R,)
        The inradius of the face each region is tiled to on the slice a spacing back
        (NaN where it has none: a region capped on both sides).
    s_prev : ndarray of shape (R,)
        The distance to that slice.
    dz : ndarray of shape (R,)
        The spacing beyond the region's slice.

    Returns
    -------
    reach : ndarray of shape (R,)
        The dome's or the prism's height H beyond the slice (before any ceiling).
    prism : ndarray of shape (R,) of bool
        Whether the section does not close there (``CLOSING_RATIO``): a prism of
        ``PRISM_REACH`` spacings; else a dome (reach ``DOME_MIN_REACH`` to
        ``DOME_MAX_REACH`` spacings, where the half-width extrapolates to zero). A
        region with no partner either way (``r_prev`` NaN) gets a dome of half a spacing.

    Examples
    --------
    >>> reach, prism = cap_shape(
    ...     np.array([10.0, 10.0, 6.0, 5.0]),
    ...     np.array([10.0, 12.0, 8.0, np.nan]),
    ...     np.ones(4),
    ...     np.ones(4),
    ... )
    >>> reach.round(3).tolist(), prism.tolist()
    ([0.5, 1.0, 1.0, 0.5], [True, False, False, False])
    """
    rmax, r_prev = np.asarray(rmax, dtype=np.float64), np.asarray(r_prev, dtype=np.float64)
    s_prev, dz = np.asarray(s_prev, dtype=np.float64), np.asarray(dz, dtype=np.float64)
    known = np.isfinite(r_prev)
    closing = known & (r_prev > CLOSING_RATIO * rmax)
    gap = np.where(closing, r_prev**2 - rmax**2, 1.0)
    h_end = np.where(closing, s_prev * rmax**2 / gap, 0.0)
    reach = np.where(
        closing,
        np.clip(h_end, DOME_MIN_REACH * dz, DOME_MAX_REACH * dz),
        np.where(known, PRISM_REACH * dz, 0.5 * dz),
    )
    return reach, known & ~closing


def _prisms(
    regions: list[list[np.ndarray]],
    V: np.ndarray,
    *,
    tops: np.ndarray,
    heights: np.ndarray,
    base: int,
) -> tuple[list[np.ndarray], np.ndarray]:
    """Close regions by vertical walls carried beyond their planes, closed flat there.

    Each region's rings (outer ring, then holes) are copied ``heights`` above their plane
    (below for a bottom cap, ``tops`` False), joined to their copies by walls of two
    triangles per ring edge, and the copies closed flat (:func:`_caps_many` for the
    single-ring regions in one batch, :func:`_cap` for the others). The walls pass
    through the rings' own vertices, so the mesh's section anywhere within a prism is its
    region, exactly; time is linear in the number of ring vertices.

    Parameters
    ----------
    regions : list of list of ndarray of int
        Each region's rings, indices into ``V``: outer ring first.
    V : ndarray of shape (N, 3)
    tops : ndarray of shape (R,) of bool
        Whether each prism rises above its plane.
    heights : ndarray of shape (R,)
        How far each rises (> 0).
    base : int
        The index the first new vertex will have.

    Returns
    -------
    faces : list of ndarray of shape (K, 3)
        In global indices.
    new_v : ndarray of shape (P, 3)
        The copies' vertices, in region order (faces index them from ``base`` on).
    """
    if not regions:
        return [], np.zeros((0, 3))
    rings = [r for reg in regions for r in reg]
    rid = np.repeat(np.arange(len(regions)), [len(reg) for reg in regions])
    lens = np.array([len(r) for r in rings], dtype=np.int64)
    own = np.concatenate(rings)
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
    vid = np.repeat(rid, lens)  # each ring vertex's region
    top_v = np.asarray(tops, dtype=bool)[vid]
    new_v = V[own].copy()
    new_v[:, 2] += np.where(top_v, 1.0, -1.0) * np.asarray(heights, dtype=np.float64)[vid]
    cp = base + np.arange(len(own))  # each ring vertex's copy, in global indices
    # the walls: ring edge (a, a') and its copy (c, c'), lower loop first, as in _tile's
    # bands: (lo, lo', hi) and (lo', hi', hi)
    nxt = np.arange(1, len(own) + 1)
    nxt[starts + lens - 1] = starts
    lo = np.where(top_v, own, cp)
    hi = np.where(top_v, cp, own)
    walls = np.concatenate(
        [
            np.column_stack([lo, lo[nxt], hi]),
            np.column_stack([lo[nxt], hi[nxt], hi]),
        ]
    )
    faces = [walls]
    # the copies closed flat: local indices into new_v, then global
    local = [np.arange(s, s + n) for s, n in zip(starts.tolist(), lens.tolist(), strict=True)]
    by_region: list[list[np.ndarray]] = [[] for _ in regions]
    for r, lp in zip(rid.tolist(), local, strict=True):
        by_region[r].append(lp)
    single = [i for i, reg in enumerate(by_region) if len(reg) == 1]
    tops = np.asarray(tops, dtype=bool)
    if single:
        f = _caps_many([by_region[i][0] for i in single], new_v, tops[single])
        faces.append(base + f)
    for i, reg in enumerate(by_region):
        if len(reg) > 1:
            faces.append(base + _cap(reg, new_v, top=bool(tops[i])))
    return faces, new_v


#: a dome's levels are resampled at this many times the capped ring's median edge. The
#: dome is an extrapolation past the last slice, its profile a guess; its levels' chord
#: error at twice the edge, s²/8ρ, is 10⁻³ of a spacing on the torus of BENCHMARKS §5
#: against the profile's own 10⁻¹. Half as many vertices as at the edge itself: the
#: dome's cost (tiling, offsets, resampling) is in proportion to them
DOME_LEVEL_SPACING = 2.0

#: a dome level whose resampled ring is not simple (or, with holes, not a valid polygon)
#: is resampled at half the spacing up to this many times (a quarter of the median edge)
#: before it keeps its offset's own vertices: a level thinner than the spacing gets
#: crossing chords, whatever the spacing, near the tips of a crescent
LEVEL_RESAMPLE_HALVINGS = 3

#: a dome whose first offset changes the region's topology retries with the step halved
#: up to this many times (1/16 of the usual step) before closing flat
_FIRST_STEP_HALVINGS = 4


def _dome(
    region: list[Contour],
    rings: list[np.ndarray],
    V: np.ndarray,
    *,
    base: int,
    top: bool,
    dz: float,
    prm: LoftParams,
    levels: int = 4,
    reach: float | None = None,
    ceiling: float = np.inf,
) -> tuple[list[np.ndarray], np.ndarray, str | None]:
    """Close a region with a dome reaching beyond its slice.

    The dome is lofted like the stack itself: inward offsets of the region (shapely
    buffers, so a region may split or lose a hole on the way) at heights following a
    circular profile, h(o) = H·√(1 − (1 − o/o_max)²) for offset o up to the region's
    inradius o_max, tiled level to level with the same correspondence, composite and
    tiling code; the last level is closed flat.

    The reach H follows the trend of the section (:func:`cap_shape`, computed by the
    caller; ``None``: half of ``dz``) and stays below ``ceiling``, where another tube of
    the slab leans over the region.

    The dome works on its own small vertex array (the region's rings, then its levels)
    and never copies ``V``: its new vertices get the global indices ``base, base + 1,
    ...`` and are returned for the caller to stack once, so all domes of a stack cost
    time linear in the number of vertices.

    Returns
    -------
    faces : list of ndarray of shape (K, 3)
        In global indices.
    new_vertices : ndarray of shape (N, 3)
        The dome's vertices, to be appended to ``V`` at index ``base``.
    fallback : str or None
        Why the region was closed flat instead (a GEOS error, no interior); None when a
        dome was built.
    """
    import shapely

    ring_idx = np.concatenate(rings)
    n0 = len(ring_idx)
    z0 = float(V[rings[0][0], 2])
    outer, holes = V[rings[0], :2], [V[r, :2] for r in rings[1:]]
    ends = np.cumsum([0] + [len(r) for r in rings])
    local_rings = [np.arange(a, b) for a, b in itertools.pairwise(ends)]
    blocks = [V[ring_idx]]  # the local vertex array, block by block
    n_local = n0

    def flat(why: str) -> tuple[list[np.ndarray], np.ndarray, str]:
        return [_cap(rings, V, top=top)], np.zeros((0, 3)), why

    poly = shapely.Polygon(outer, holes)
    try:
        if not poly.is_valid:
            poly = shapely.make_valid(poly)
        rmax = float(shapely.maximum_inscribed_circle(poly).length)
    except shapely.errors.GEOSException as err:
        return flat(f"GEOSException in the inradius: {err}")
    seg = float(np.median(np.hypot(*np.diff(np.vstack([outer, outer[:1]]), axis=0).T)))
    seg *= DOME_LEVEL_SPACING
    if rmax <= 0 or not np.isfinite(rmax):
        return flat(f"the region has no interior (inradius {rmax:g})")
    # never up into a neighbouring tube that leans over the region
    reach = min(0.5 * dz if reach is None else reach, ceiling)
    parity = region[0].depth % 2
    sgn = 1.0 if top else -1.0
    faces: list[np.ndarray] = []
    # parents re-indexed within the region: a hole's parent index points into its slice's
    # list, and read against the region's list it made the hole its own parent (its face
    # empty, no partner on the first level: the cavity closed flat; skull truth, planes 1
    # and 22, re-slicing IoU 0.84)
    cur_cs, cur_loops = _with_parents(list(region)), local_rings
    scale = 1.0  # of the offset steps; smaller where the first offset splits the region
    for k in range(1, levels + 1):
        for _ in range(1 + (_FIRST_STEP_HALVINGS if k == 1 else 0)):
            off = scale * rmax * k / (levels + 0.5)
            try:
                level = shapely.buffer(poly, -off, quad_segs=8)
            except shapely.errors.GEOSException as err:
                if k == 1:
                    return flat(f"GEOSException in the offset: {err}")
                level = None
                break
            polys = [
                g
                for g in getattr(level, "geoms", [level])
                if g.geom_type == "Polygon" and not g.is_empty and g.area > 0
            ]
            # the offset must keep the region's topology (no split, no hole lost); a first
            # offset that does not is retried smaller (see _simple_domes)
            same = len(polys) == 1 and len(polys[0].interiors) == len(rings) - 1
            if same or k > 1:
                break
            scale /= 2
        # stop where the offset would change the region's topology: the dome then closes
        # flat at the last level that still has it
        if level is None or not same:
            break
        h = reach * np.sqrt(max(1.0 - (1.0 - off / rmax) ** 2, 0.0))
        new_cs, new_loops, new_v = [], [], []
        nxt = n_local
        for g in polys:
            for p, is_hole in _level_rings(shapely.orient_polygons(g), seg):
                ccw_wanted = (parity == 0) != is_hole
                if (signed_area(p) > 0) != ccw_wanted:
                    p = p[::-1].copy()
                new_cs.append(Contour(p, closed=True, depth=parity + int(is_hole)))
                new_loops.append(np.arange(nxt, nxt + len(p)))
                new_v.append(np.column_stack([p, np.full(len(p), z0 + sgn * h)]))
                nxt += len(p)
        if not new_cs:
            break
        # the band sees only the current level and the new one (local indices)
        lo_i = int(min(lp[0] for lp in cur_loops))
        V_pair = np.vstack([*blocks, *new_v])[lo_i:]
        cur_rel = [lp - lo_i for lp in cur_loops]
        new_rel = [lp - lo_i for lp in new_loops]
        if top:
            f, ma, mb, info, _ = _band(cur_cs, cur_rel, new_cs, new_rel, V_pair, prm, dz)
        else:
            f, mb, ma, info, _ = _band(new_cs, new_rel, cur_cs, cur_rel, V_pair, prm, dz)
        # an offset level must continue each ring one to one; where the correspondence
        # branches (a deep notch whose offset overlaps a hole) the level is dropped and
        # the dome closes flat at the previous one
        if info["branchings"] or len(ma) != len(cur_cs) or len(mb) != len(new_cs):
            break
        blocks += new_v
        n_local = nxt
        faces += [x + lo_i for x in f]
        Vl = np.vstack(blocks)
        # contours of the current level that found no partner close flat where they are;
        # so do new ones without a predecessor, facing the other way
        for cs_, loops_, matched, t in (
            (cur_cs, cur_loops, ma, top),
            (new_cs, new_loops, mb, not top),
        ):
            left = {i for i in range(len(cs_)) if i not in matched}
            for reg in _cap_regions(_with_parents(cs_), left):
                faces.append(_cap([loops_[i] for i in reg], Vl, top=t))
        cur_cs, cur_loops = new_cs, new_loops
    Vl = np.vstack(blocks)
    for reg in _cap_regions(_with_parents(cur_cs), set(range(len(cur_cs)))):
        faces.append(_cap([cur_loops[i] for i in reg], Vl, top=top))
    # local indices to global: the region's rings first, then the new levels
    to_global = np.concatenate([ring_idx, base + np.arange(n_local - n0)])
    return [to_global[f] for f in faces], Vl[n0:], None


def _level_rings(g: object, seg: float) -> list[tuple[np.ndarray, bool]]:
    """Resample a dome level's rings (exterior, then holes) at ``seg``, as a valid polygon.

    The rings resampled at the spacing, or at half of it, up to
    ``LEVEL_RESAMPLE_HALVINGS`` times, where they cross themselves or each other (a
    level thinner than the spacing, see :func:`~ellipca_cli.loft.domes._simple_levels`);
    else the offset's own vertices. Each ring without its closing point, with whether it
    is a hole.
    """
    import shapely

    raw = [(np.asarray(g.exterior.coords)[:-1], False)]
    raw += [(np.asarray(r.coords)[:-1], True) for r in g.interiors]
    for h in range(LEVEL_RESAMPLE_HALVINGS + 1):
        step = max(seg / 2**h, 1e-12)
        out = [(resample(p, step, closed=True), hole) for p, hole in raw]
        if shapely.is_valid(shapely.Polygon(out[0][0], [p for p, _ in out[1:]])):
            return out
    return raw


def _slab(
    rings: list[np.ndarray], V: np.ndarray, *, down: float, up: float, base: int
) -> tuple[list[np.ndarray], np.ndarray]:
    """Close a region capped on both sides by flat caps as a slab through its plane.

    The region's rings (outer ring, then holes) are carried ``down`` below and ``up``
    above their plane by vertical walls through the rings' own vertices, and the two
    carried copies are closed flat. A side given 0 is closed flat in the plane itself.
    The walls pass through the rings, so the section of the mesh anywhere inside the slab
    is the region, exactly.

    Parameters
    ----------
    rings : list of ndarray of int
        The region's rings, indices into ``V``: outer ring first.
    V : ndarray of shape (N, 3)
    down, up : float
        How far the slab reaches below and above the plane (≥ 0, not both 0).
    base : int
        The index the first new vertex will have.

    Returns
    -------
    faces : list of ndarray of shape (K, 3)
    new_v : ndarray of shape (P, 3)
        The carried copies' vertices (faces index them from ``base`` on).
    """
    # tiled and capped on local indices: the rings' vertices, then the copies
    own = np.concatenate(rings)
    pts = [V[own]]
    gidx = [own]
    cuts = np.cumsum([0] + [len(r) for r in rings])
    local = [np.arange(cuts[i], cuts[i + 1]) for i in range(len(rings))]
    ends: dict[bool, list[np.ndarray]] = {}
    n = len(own)
    for top, h in ((True, up), (False, down)):
        if h <= 0:
            ends[top] = local
            continue
        p = V[own].copy()
        p[:, 2] += h if top else -h
        pts.append(p)
        gidx.append(base + (n - len(own)) + np.arange(len(own)))
        ends[top] = [lp + n for lp in local]
        n += len(own)
    W = np.vstack(pts)
    faces = []
    for top in (True, False):
        if ends[top] is local:
            continue
        for lp, cp in zip(local, ends[top], strict=True):
            faces.append(_tile(lp, cp, W, check=False) if top else _tile(cp, lp, W, check=False))
    for top in (True, False):
        faces.append(_cap(ends[top], W, top=top))
    to_global = np.concatenate(gidx)
    return [to_global[f] for f in faces], W[len(own) :]


def _cap_regions(cs: list[Contour], capped: set[int]) -> list[list[int]]:
    """Group capped contours into planar regions: a ring with its capped holes.

    The cap is the even-odd region of the capped rings alone: each ring nested in an
    even number of capped rings bounds a region, and the capped rings directly inside it
    are its holes. (An island inside a capped hole is a region of its own.)
    """

    def capped_parent(i: int) -> int | None:
        p = cs[i].parent
        while p is not None and p not in capped:
            p = cs[p].parent
        return p

    up = {i: capped_parent(i) for i in sorted(capped)}

    def level(i: int) -> int:
        n = 0
        while up[i] is not None:
            i = up[i]
            n += 1
        return n

    regions: dict[int, list[int]] = {}
    for i in sorted(capped):
        if level(i) % 2 == 0:
            regions[i] = [i]
    for i in sorted(capped):
        if level(i) % 2 == 1:
            regions[up[i]].append(i)
    return list(regions.values())

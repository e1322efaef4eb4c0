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
  corridor of two triangles in the slice plane closes the crotch, so the branching
  saddle lies on the slice plane. Only siblings (rings with the same parent) are
  merged; other members of a component are capped.
* **Tiling** of two loops: vertices are matched by normalised arc length from a common
  start (the closest vertex pair), advancing on whichever loop is behind; O(m + n) and
  every triangle uses contour vertices only, so cutting the mesh at a slice returns the
  slice's contours exactly.
* **Caps** close every contour that has no partner on one side (appearing/vanishing
  contours, first and last slices), over the even-odd regions of the capped rings:
  ``flat`` triangulates them (earcut, with the collinear ring vertices earcut skips put
  back) in their plane; ``dome`` lofts inward offsets of the region up to half a slice
  spacing beyond the slice with a circular profile, and closes the last level flat.

Triangles are wound counter-clockwise seen from outside: outer contours run
counter-clockwise and holes clockwise (the integration's convention), and each band
triangle ``(a_i, a_i+1, b_j)`` / ``(a_i, b_j+1, b_j)`` then faces away from material.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .contour import Contour, nest, resample, signed_area
from .errors import InputError, InvariantError
from .params import CapMode, LoftMethod, LoftParams, is_strict

__all__ = ["LoftResult", "loft", "mesh_summary", "one_to_one"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class LoftResult:
    """A lofted mesh with per-slab information.

    Attributes
    ----------
    mesh : trimesh.Trimesh
    slabs : list of dict
        Per slab (i, i+1): method used, pairs, branchings, caps.
    """

    mesh: object
    slabs: list[dict] = field(default_factory=list)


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


# ---------------------------------------------------------------- correspondence


def _closed_nested(cs: list[Contour]) -> list[Contour]:
    closed = [c.points for c in cs if c.closed and len(c.points) >= 3]
    return nest(closed)


def _faces(cs: list[Contour]) -> list:
    """Each contour's face of the nesting: its region minus its direct children's.

    Correspondence compares faces, not filled contours: an outer ring's material does
    not contain the island lying in its hole, a hole's void does not contain that island.
    """
    import shapely

    polys = [shapely.Polygon(c.points) for c in cs]
    polys = [p if p.is_valid else shapely.make_valid(p) for p in polys]
    kids: dict[int, list[int]] = {}
    for i, c in enumerate(cs):
        if c.parent is not None:
            kids.setdefault(c.parent, []).append(i)
    out = []
    for i, p in enumerate(polys):
        if i in kids:
            p = p.difference(shapely.union_all([polys[j] for j in kids[i]]))
        out.append(p)
    return out


def _match(
    lo: list[Contour], hi: list[Contour], prm: LoftParams, dz: float
) -> list[tuple[int, int]]:
    import shapely

    if not lo or not hi:
        return []
    pa, pb = _faces(lo), _faces(hi)
    tol = prm.overlap_tolerance * dz
    tree = shapely.STRtree(pb)
    geoms = [p.buffer(tol) if tol > 0 else p for p in pa]
    ia, ib = tree.query(geoms, predicate="intersects")
    # a pair needs an overlap of at least 2 % of the smaller region: two neighbouring
    # sections (fingers a few δ apart) whose noisy contours graze each other across
    # slices must not be joined into a handle; a contour left without any such partner
    # still takes its best positive overlap
    pairs = []
    best: dict[int, tuple[float, int]] = {}
    for i, j in zip(ia.tolist(), ib.tolist(), strict=True):
        if lo[i].depth % 2 != hi[j].depth % 2:
            continue
        inter = geoms[i].intersection(pb[j]).area
        if inter <= 0 and tol == 0:
            continue
        small = max(min(pa[i].area, pb[j].area), 1e-300)
        if inter >= 0.02 * small or tol > 0:
            pairs.append((i, j))
        for key, val in ((("lo", i), (inter / small, j)), (("hi", j), (inter / small, i))):
            if key not in best or val[0] > best[key][0]:
                best[key] = val
    got_lo = {i for i, _ in pairs}
    got_hi = {j for _, j in pairs}
    for (side, k), (_, other) in sorted(best.items()):
        if side == "lo" and k not in got_lo:
            pairs.append((k, other))
        elif side == "hi" and k not in got_hi:
            pairs.append((other, k))
    if prm.proximity:
        ma = {i for i, _ in pairs}
        mb = {j for _, j in pairs}
        for i in range(len(lo)):
            if i in ma:
                continue
            best = None
            for j in range(len(hi)):
                if j in mb or lo[i].depth % 2 != hi[j].depth % 2:
                    continue
                d = pa[i].distance(pb[j])
                r = np.sqrt(min(pa[i].area, pb[j].area) / np.pi)
                if d < r and (best is None or d < best[0]):
                    best = (d, j)
            if best is not None:
                pairs.append((i, best[1]))
                mb.add(best[1])
    return sorted(set(pairs))


def _components(
    n_lo: int, n_hi: int, pairs: list[tuple[int, int]]
) -> list[tuple[list[int], list[int]]]:
    parent = list(range(n_lo + n_hi))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for i, j in pairs:
        ra, rb = find(i), find(n_lo + j)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    groups: dict[int, tuple[list[int], list[int]]] = {}
    for k in range(n_lo + n_hi):
        g = groups.setdefault(find(k), ([], []))
        (g[0] if k < n_lo else g[1]).append(k if k < n_lo else k - n_lo)
    return [g for g in groups.values()]


def one_to_one(
    a: list[Contour], b: list[Contour], *, dz: float = 1.0, params: LoftParams | None = None
) -> bool:
    """Whether two consecutive slices' closed contours correspond one to one.

    The correspondence is the loft's own (overlap of the nesting faces, same parity);
    True when every contour of each slice has exactly one partner and the partners'
    partner is itself: the slab between them is a bundle of tubes, no branching.
    """
    prm = params if params is not None else LoftParams()
    lo, hi = _closed_nested(a), _closed_nested(b)
    if len(lo) != len(hi):
        return False
    comps = _components(len(lo), len(hi), _match(lo, hi, prm, dz))
    return all(len(ga) == 1 and len(gb) == 1 for ga, gb in comps)


# ---------------------------------------------------------------- tiling


def _seg_cross(p1, p2, q1, q2) -> bool:
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def _composite(
    loops: list[np.ndarray], V: np.ndarray, *, top: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertex-index loops of one slice into one simple composite loop.

    Two loops are joined by a pair of bridges between their closest vertices, a_k → b_l
    and b_l−1 → a_k+1: the composite is A ∪ B ∪ a thin corridor, with no vertex
    repeated. The corridor (two triangles in the slice plane) closes the crotch of the
    branching; it faces up for the upper side of a slab (``top``) and down for the lower.

    Returns the composite loop and the corridor faces.
    """
    xy = V[:, :2]
    order = sorted(range(len(loops)), key=lambda k: -abs(signed_area(xy[loops[k]])))
    comp = list(loops[order[0]])
    rest = [loops[k] for k in order[1:]]
    faces = []
    sign = 1.0 if signed_area(xy[comp]) > 0 else -1.0
    while rest:
        ctree = cKDTree(xy[comp])
        best = None
        for r_i, lp in enumerate(rest):
            d, j = ctree.query(xy[lp])
            k = int(np.argmin(d))
            if best is None or d[k] < best[0]:
                best = (float(d[k]), r_i, k, int(j[k]))
        _, r_i, lk, pos = best
        lp = list(rest.pop(r_i))
        n, m = len(comp), len(lp)
        a0, b0 = comp[pos], lp[lk]
        # second bridge from b0's predecessor to a0's successor, or mirrored: the one
        # whose bridges do not cross
        cands = []
        for da in (1, -1):
            a1, b1 = comp[(pos + da) % n], lp[(lk - da) % m]
            ok = not _seg_cross(xy[a0], xy[b0], xy[b1], xy[a1])
            cands.append((not ok, np.hypot(*(xy[a1] - xy[b1])), da))
        _, _, da = min(cands)
        if da == 1:
            rot = [lp[(lk + t) % m] for t in range(m)]  # b0 ... b_{l-1}
            new = comp[: pos + 1] + rot + comp[pos + 1 :]
            quad = (a0, b0, rot[-1], comp[(pos + 1) % n])
        else:
            rot = [lp[(lk + 1 + t) % m] for t in range(m)]  # b_{l+1} ... b0
            new = comp[:pos] + rot + comp[pos:]
            quad = (comp[(pos - 1) % n], rot[0], b0, a0)
        p, q, r, t = quad
        for tri in ((p, q, r), (p, r, t)):
            a, b, c = xy[list(tri)]
            ar = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
            if ar == 0:
                continue
            want = sign if top else -sign
            faces.append(tri if ar * want > 0 else tri[::-1])
        comp = new
    return np.asarray(comp, dtype=np.int64), np.asarray(faces, dtype=np.int64).reshape(-1, 3)


def _tile(la: np.ndarray, lb: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Triangles between loop la (lower slice) and loop lb (upper), both like-oriented."""
    A, B = V[la, :2], V[lb, :2]
    # start at the closest pair of vertices once both loops are centred on their centroids
    # (an oblique tube's sections do not overlap; the raw closest pair would twist it)
    A = A - A.mean(axis=0)
    B = B - B.mean(axis=0)
    d, j = cKDTree(B).query(A)
    i0 = int(np.argmin(d))
    j0 = int(j[i0])
    la = np.roll(la, -i0)
    lb = np.roll(lb, -j0)
    A, B = V[la, :2], V[lb, :2]
    m, n = len(la), len(lb)

    def cum(P):
        q = np.vstack([P, P[:1]])
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(q, axis=0).T))])
        return s / s[-1] if s[-1] > 0 else np.linspace(0, 1, len(q))

    sa, sb = cum(A), cum(B)
    ia = np.arange(m + 1) % m
    ib = np.arange(n + 1) % n
    # merge the two parameter sequences: advance on whichever loop's next vertex comes
    # first (a stable sort of both; on a tie the lower loop advances first)
    order = np.argsort(np.concatenate([sa[1:], sb[1:]]), kind="stable")
    adv_a = order < m
    ca = np.concatenate([[0], np.cumsum(adv_a)])[:-1]
    cb = np.concatenate([[0], np.cumsum(~adv_a)])[:-1]
    ai, ai1 = la[ia[ca]], la[ia[np.minimum(ca + 1, m)]]
    bj, bj1 = lb[ib[cb]], lb[ib[np.minimum(cb + 1, n)]]
    tri_a = np.column_stack([ai, ai1, bj])
    tri_b = np.column_stack([ai, bj1, bj])
    return np.where(adv_a[:, None], tri_a, tri_b)


# ---------------------------------------------------------------- caps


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
    # wind like the outer ring for a top cap (facing +z around material), else reversed
    a, b, c = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
    ccw = ((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]) > 0
    outer_ccw = signed_area(V[rings[0], :2]) > 0
    want = outer_ccw if top else not outer_ccw
    tri = np.where((ccw == want)[:, None], tri, tri[:, ::-1])
    return loop[tri]


def _restore_collinear(tri: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Put back the ring vertices earcut skipped, so every ring edge bounds one face.

    Earcut drops vertices collinear with their neighbours; the cap then spans the edge
    (a, b) past a skipped run v1..vk while the band beside it uses (a, v1) ... (vk, b),
    and the mesh is not watertight. The triangle on (a, b) is fanned from its third
    vertex into (a, v1, c), (v1, v2, c), ..., (vk, b, c): same area, no T-junction.
    """
    n = int(ends[-1])
    used = np.zeros(n, dtype=bool)
    used[tri.ravel()] = True
    if used.all():
        return tri
    starts = np.concatenate([[0], ends[:-1]])
    edge_tri: dict[tuple[int, int], int] = {}
    for t, (i, j, k) in enumerate(tri.tolist()):
        for a, b in ((i, j), (j, k), (k, i)):
            edge_tri[(a, b)] = t
    keep = np.ones(len(tri), dtype=bool)
    extra = []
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
                if t is None:
                    continue
                i, j, k = tri[t].tolist()
                c = {i, j, k} - {key[0], key[1]}
                if len(c) != 1:
                    continue
                c = c.pop()
                keep[t] = False
                extra += [(p, q, c) for p, q in itertools.pairwise(chain)]
                break
    if not extra:
        return tri
    return np.vstack([tri[keep], np.asarray(extra, dtype=np.int64)])


def _siblings(group: list[int], cs: list[Contour]) -> list[int]:
    """Keep the members of ``group`` that share the parent of its largest contour."""
    if len(group) < 2:
        return group
    big = max(group, key=lambda i: (abs(signed_area(cs[i].points)), -i))
    return [i for i in group if cs[i].parent == cs[big].parent]


def _band(
    lo: list[Contour],
    lo_loops: list[np.ndarray],
    hi: list[Contour],
    hi_loops: list[np.ndarray],
    V: np.ndarray,
    prm: LoftParams,
    dz: float,
) -> tuple[list[np.ndarray], set[int], set[int], dict]:
    """Faces between two levels of contours (lower ``lo``, upper ``hi``).

    Returns the faces, the indices of the contours of each level that got a partner, and
    counts for the report.
    """
    faces: list[np.ndarray] = []
    pairs = _match(lo, hi, prm, dz)
    info = {"pairs": len(pairs), "branchings": 0}
    ma: set[int] = set()
    mb: set[int] = set()
    for ga, gb in _components(len(lo), len(hi), pairs):
        if not ga or not gb:
            continue
        # a composite joins rings of one face of the slice's nesting (siblings): rings
        # with different parents (an island in a hole beside an outer ring) cannot be
        # bridged without crossing the rings between them. Keep the siblings of the
        # largest ring on each side; the rest stay unmatched and are capped.
        ga, gb = _siblings(ga, lo), _siblings(gb, hi)
        if len(ga) > 1 or len(gb) > 1:
            info["branchings"] += 1
        if len(ga) == 1:
            la = lo_loops[ga[0]]
        else:
            la, corridor = _composite([lo_loops[i] for i in ga], V, top=False)
            faces.append(corridor)
        if len(gb) == 1:
            lb = hi_loops[gb[0]]
        else:
            lb, corridor = _composite([hi_loops[j] for j in gb], V, top=True)
            faces.append(corridor)
        faces.append(_tile(la, lb, V))
        ma.update(ga)
        mb.update(gb)
        info.setdefault("tiled", []).append((ga, gb))
    return faces, ma, mb, info


def _band_job(args: tuple) -> tuple[list[np.ndarray], set[int], set[int], dict]:
    """One slab's :func:`_band` on its own vertices (offset ``s0`` in the global array)."""
    lo, lo_loops, hi, hi_loops, V, prm, dz, s0 = args
    f, ma, mb, info = _band(lo, lo_loops, hi, hi_loops, V, prm, dz)
    return [x + s0 for x in f], ma, mb, info


def _inradius(geom) -> float:
    """Radius of the largest circle inside a polygonal region (0 when there is none)."""
    import shapely

    if geom is None or geom.is_empty:
        return 0.0
    try:
        return float(shapely.maximum_inscribed_circle(geom).length)
    except shapely.errors.GEOSException:
        return 0.0


def _dome(
    region: list[Contour],
    rings: list[np.ndarray],
    V: np.ndarray,
    *,
    top: bool,
    dz: float,
    prm: LoftParams,
    levels: int = 4,
    trend: tuple[object, float] | None = None,
) -> tuple[list[np.ndarray], np.ndarray]:
    """Close a region with a dome reaching beyond its slice.

    The dome is lofted like the stack itself: inward offsets of the region (shapely
    buffers, so a region may split or lose a hole on the way) at heights following a
    circular profile, h(o) = H·√(1 − (1 − o/o_max)²) for offset o up to the region's
    inradius o_max, tiled level to level with the same correspondence, composite and
    tiling code; the last level is closed flat.

    The reach H follows the trend of the section: near a smooth extremum the section's
    half-width ρ grows like √(distance to the extremum), so with ρ here and ρ' on the
    partner face a spacing s before (``trend``: its geometry and s), H = s·ρ²/(ρ'² − ρ²),
    kept within
    [dz/4, dz]. Without a shrinking trend (a new or a widening section) H = dz/2.
    """
    import shapely

    z0 = float(V[rings[0][0], 2])
    outer, holes = V[rings[0], :2], [V[r, :2] for r in rings[1:]]
    poly = shapely.Polygon(outer, holes)
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
    try:
        rmax = float(shapely.maximum_inscribed_circle(poly).length)
    except shapely.errors.GEOSException:
        rmax = 0.0
    seg = float(np.median(np.hypot(*np.diff(np.vstack([outer, outer[:1]]), axis=0).T)))
    if rmax <= 0 or not np.isfinite(rmax):
        return [_cap(rings, V, top=top)], V
    reach = 0.5 * dz
    if trend is not None:
        prev, s_prev = trend
        rp = _inradius(prev)
        if rp > 1.05 * rmax:
            reach = float(np.clip(s_prev * rmax**2 / (rp**2 - rmax**2), 0.25 * dz, dz))
    parity = region[0].depth % 2
    sgn = 1.0 if top else -1.0
    faces: list[np.ndarray] = []
    cur_cs, cur_loops = list(region), list(rings)
    for k in range(1, levels + 1):
        off = rmax * k / (levels + 0.5)
        h = reach * np.sqrt(max(1.0 - (1.0 - off / rmax) ** 2, 0.0))
        level = shapely.buffer(poly, -off, quad_segs=8)
        polys = [
            g
            for g in getattr(level, "geoms", [level])
            if g.geom_type == "Polygon" and not g.is_empty and g.area > 0
        ]
        # stop where the offset would change the region's topology (split, lose a hole):
        # the dome then closes flat at the last level that still has it
        if len(polys) != 1 or len(polys[0].interiors) != len(rings) - 1:
            break
        new_cs, new_loops, new_v = [], [], []
        base = len(V)
        for g in polys:
            g = shapely.orient_polygons(g)
            for ring, is_hole in [(g.exterior, False)] + [(r, True) for r in g.interiors]:
                p = resample(np.asarray(ring.coords)[:-1], max(seg, 1e-12), closed=True)
                if len(p) < 3:
                    continue
                ccw_wanted = (parity == 0) != is_hole
                if (signed_area(p) > 0) != ccw_wanted:
                    p = p[::-1].copy()
                new_cs.append(Contour(p, closed=True, depth=parity + int(is_hole)))
                new_loops.append(np.arange(base, base + len(p)))
                new_v.append(np.column_stack([p, np.full(len(p), z0 + sgn * h)]))
                base += len(p)
        if not new_cs:
            break
        V_next = np.vstack([V, *new_v])
        if top:
            f, ma, mb, info = _band(cur_cs, cur_loops, new_cs, new_loops, V_next, prm, dz)
        else:
            f, mb, ma, info = _band(new_cs, new_loops, cur_cs, cur_loops, V_next, prm, dz)
        # an offset level must continue each ring one to one; where the correspondence
        # branches (a deep notch whose offset overlaps a hole) the level is dropped and
        # the dome closes flat at the previous one
        if info["branchings"] or len(ma) != len(cur_cs) or len(mb) != len(new_cs):
            break
        V = V_next
        faces += f
        # contours of the current level that found no partner close flat where they are;
        # so do new ones without a predecessor, facing the other way
        for cs_, loops_, matched, t in (
            (cur_cs, cur_loops, ma, top),
            (new_cs, new_loops, mb, not top),
        ):
            left = {i for i in range(len(cs_)) if i not in matched}
            for reg in _cap_regions(_with_parents(cs_), left):
                faces.append(_cap([loops_[i] for i in reg], V, top=t))
        cur_cs, cur_loops = new_cs, new_loops
    for reg in _cap_regions(_with_parents(cur_cs), set(range(len(cur_cs)))):
        faces.append(_cap([cur_loops[i] for i in reg], V, top=top))
    return faces, V


def _with_parents(cs: list[Contour]) -> list[Contour]:
    """Set each contour's parent: the smallest enclosing contour of the depth just above.

    The few rings of one dome level are compared pairwise with shapely.
    """
    import shapely

    polys = [shapely.Polygon(c.points) for c in cs]
    out = []
    for i, c in enumerate(cs):
        enclosing = [
            j
            for j in range(len(cs))
            if j != i
            and cs[j].depth == c.depth - 1
            and polys[j].contains(shapely.Point(c.points[0]))
        ]
        parent = min(enclosing, key=lambda j: polys[j].area) if enclosing else None
        out.append(Contour(c.points, closed=True, depth=c.depth, parent=parent))
    return out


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


def _drop_cancelling(F: np.ndarray) -> np.ndarray:
    """Remove pairs of identical faces of opposite winding.

    A slice whose contours branch on both sides gets the same crotch corridor from the
    slab below (facing up) and the slab above (facing down); material passes through
    it, so neither face belongs to the surface.
    """
    key = np.sort(F, axis=1)
    if len(F) and int(key.max()) < (1 << 21):
        # one int64 per face: a 1-D unique is several times faster than a row unique
        key = (key[:, 0] << 42) | (key[:, 1] << 21) | key[:, 2]
        _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    else:
        _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    dup = cnt[inv.reshape(-1)] == 2
    return F[~dup]


# ---------------------------------------------------------------- the whole loft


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
    if prm.method is LoftMethod.SDF:
        from .sdf import loft_sdf

        return loft_sdf(contours, z, params=prm)
    slices = [_closed_nested(cs) for cs in contours]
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
    for k, (f, ma, mb, info) in enumerate((map_fn or map)(_band_job, jobs)):
        faces += f
        matched_lo[k] |= ma
        matched_hi[k + 1] |= mb
        for ga, gb in info.pop("tiled", []):
            for j in gb:
                below[k + 1][j] = ga
            for i in ga:
                above[k][i] = gb
        slabs.append({"slab": k, "method": "tile", **info})
    faces_of: dict[int, list] = {}  # nesting faces of a slice, computed once
    for k, cs in enumerate(slices):
        dz_up = float(dz_all[k]) if k < len(dz_all) else dz_typ
        dz_dn = float(dz_all[k - 1]) if k > 0 else dz_typ
        for top, matched, dz in ((True, matched_lo[k], dz_up), (False, matched_hi[k], dz_dn)):
            capped = {i for i in range(len(cs)) if i not in matched}
            for region in _cap_regions(cs, capped):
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
                    f, V = _dome(
                        [cs[i] for i in region], rings, V, top=top, dz=dz, prm=prm, trend=trend
                    )
                    faces += f
                else:
                    faces.append(_cap(rings, V, top=top))
    F = _drop_cancelling(np.vstack(faces))
    mesh = trimesh.Trimesh(V, F, process=False)
    if is_strict():
        s = mesh_summary(mesh)
        if not s["watertight"] or s["volume"] <= 0:
            raise InvariantError(f"lofted mesh is not watertight with positive volume: {s}")
    return LoftResult(mesh, slabs)

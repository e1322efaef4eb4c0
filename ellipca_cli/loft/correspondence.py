"""Correspondence between the contours of two consecutive slices.

By overlap of the contours' nesting faces (a contour's region minus its direct
children's; shapely, STRtree-indexed), only between contours of equal nesting parity
(outer boundaries with outer boundaries, holes with holes); never by input order. With
``proximity``, a contour left without a partner is matched to the nearest unmatched
contour of the same parity on the other slice when they are closer than the smaller
one's equivalent radius (a thin oblique tube whose sections do not overlap).
"""

from __future__ import annotations

import numpy as np

from ..contour import Contour, nest
from ..params import LoftParams

__all__ = ["one_to_one"]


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

"""Branching: the contours of one slice merged into one composite loop.

A 1:n, n:1 or n:m component of the correspondence is tiled as one band by first merging
each side into one *composite* contour — the side's contours joined by a pair of bridges
between their closest vertices (Christiansen–Sederberg / Meyers et al.), no vertex
repeated; a thin corridor of two triangles closes the crotch (on a level a little inside
the slab, see :func:`~ellipca_cli.loft.tiling._band`). Only siblings (rings with the same
parent) are merged; other members of a component are capped.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..contour import Contour, signed_area


def _seg_cross(p1, p2, q1, q2) -> bool:
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


#: at most this many vertices of each loop are tried as a guided bridge's ends (every
#: k-th vertex): the pairs are tested in one vectorised shapely call
_GUIDE_VERTICES = 200


def _guided_bridge(
    comp: list[int], rest: list[np.ndarray], xy: np.ndarray, guide: object
) -> tuple[float, int, int, int, int] | None:
    """Find the shortest bridge pair from ``comp`` to a loop of ``rest`` inside ``guide``.

    ``guide`` is the region of the slab's other side: a corridor inside it is where that
    side's contour joins the two loops (its neck), and the band tiles the neck to the
    corridor. Both bridges of the corridor, a_k → b_l and its neighbour pair, must lie
    inside and cross no loop. Returns (length, loop, vertex in the loop, position in
    ``comp``, direction of the second bridge), or None when no tried pair lies inside.
    """
    import shapely

    walls = shapely.multilinestrings(
        [shapely.linearrings(xy[comp])] + [shapely.linearrings(xy[lp]) for lp in rest]
    )
    shapely.prepare(walls)
    shapely.prepare(guide)
    comp_a = np.asarray(comp)
    n = len(comp_a)
    ci = np.arange(0, n, max(n // _GUIDE_VERTICES, 1))

    def inside(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        # the open segments p-q (their ends lie on the loops) in the guide, off the walls
        pa, pb = p + 1e-6 * (q - p), q - 1e-6 * (q - p)
        segs = shapely.linestrings(np.stack([pa, pb], axis=1))
        return shapely.covered_by(segs, guide) & ~shapely.intersects(segs, walls)

    best = None
    for r_i, lp in enumerate(rest):
        m = len(lp)
        li = np.arange(0, m, max(m // _GUIDE_VERTICES, 1))
        pos = np.repeat(ci, len(li))
        lk = np.tile(li, len(ci))
        d = np.hypot(*(xy[lp[lk]] - xy[comp_a[pos]]).T)
        order = np.argsort(d, kind="stable")
        # the shortest first, in chunks: most necks are found among the first few
        for lo in range(0, len(order), 4096):
            idx = order[lo : lo + 4096]
            if best is not None and d[idx[0]] >= best[0]:
                break
            p, k = pos[idx], lk[idx]
            ok = inside(xy[comp_a[p]], xy[lp[k]])
            both = {}
            for da in (1, -1):
                a1, b1 = comp_a[(p + da) % n], lp[(k - da) % m]
                both[da] = ok & inside(xy[a1], xy[b1])
            hit = np.flatnonzero(both[1] | both[-1])
            if len(hit):
                t = int(hit[0])
                da = 1 if both[1][t] else -1
                cand = (float(d[idx[t]]), r_i, int(k[t]), int(p[t]), da)
                if best is None or cand[0] < best[0]:
                    best = cand
                break
    return best


def _composite(
    loops: list[np.ndarray], V: np.ndarray, *, top: bool, guide: object = None
) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertex-index loops of one slice into one simple composite loop.

    Two loops are joined by a pair of bridges between their closest vertices, a_k → b_l
    and b_l−1 → a_k+1: the composite is A ∪ B ∪ a thin corridor, with no vertex
    repeated. The corridor (two triangles in the loops' plane) closes the crotch of the
    branching; it faces up for the upper side of a slab (``top``) and down for the lower.
    With a ``guide`` (a shapely region: the other side of the slab), the bridges are the
    shortest that lie inside it, where it has one (see :func:`_guided_bridge`).

    Returns the composite loop and the corridor faces.
    """
    xy = V[:, :2]
    order = sorted(range(len(loops)), key=lambda k: -abs(signed_area(xy[loops[k]])))
    comp = list(loops[order[0]])
    rest = [loops[k] for k in order[1:]]
    faces = []
    sign = 1.0 if signed_area(xy[comp]) > 0 else -1.0
    while rest:
        best = _guided_bridge(comp, rest, xy, guide) if guide is not None else None
        if best is None:
            ctree = cKDTree(xy[comp])
            for r_i, lp in enumerate(rest):
                d, j = ctree.query(xy[lp])
                k = int(np.argmin(d))
                if best is None or d[k] < best[0]:
                    best = (float(d[k]), r_i, k, int(j[k]), 0)
        _, r_i, lk, pos, guided_da = best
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
        if guided_da:
            da = guided_da  # the side whose second bridge lies in the guide too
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


def _siblings(group: list[int], cs: list[Contour]) -> list[int]:
    """Keep the members of ``group`` that share the parent of its largest contour."""
    if len(group) < 2:
        return group
    big = max(group, key=lambda i: (abs(signed_area(cs[i].points)), -i))
    return [i for i in group if cs[i].parent == cs[big].parent]

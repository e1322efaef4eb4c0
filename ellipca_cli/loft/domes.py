"""Domes in one batch: every single-ring region of a stack capped at once.

:func:`~ellipca_cli.loft.caps._dome`'s construction, vectorised over regions: the
inradii, offsets, resampling and orientation are one shapely call each over all regions,
and the level-to-level tiling one numpy batch, so a stack's domes cost about as much as
its flat caps and time stays linear in the number of vertices. Regions with holes go
through :func:`~ellipca_cli.loft.caps._dome` one by one.
"""

from __future__ import annotations

import numpy as np

from ..geometry import inradius
from ..params import LoftParams
from .caps import _FIRST_STEP_HALVINGS, _cap, _dome
from .tiling import _tile

#: heights at which the domes' upper bands, tiled in one batch, are checked for folds
#: (fewer than _tile's: the levels are offsets of one region, alike but near its medial
#: axis, where the last levels of an odd shape can fold; the lower bands are checked
#: halfway only)
_DOME_CHECK_HEIGHTS = (0.05, 0.25, 0.5, 0.75, 0.95)


def _reach(rmax: np.ndarray, trends: list, dz: np.ndarray) -> np.ndarray:
    """Compute the domes' reach H (see :func:`_dome`) for many regions at once."""
    import shapely

    reach = 0.5 * dz
    have = [i for i, t in enumerate(trends) if t is not None]
    if not have:
        return reach
    geoms = [trends[i][0] for i in have]
    try:
        rp = shapely.length(shapely.maximum_inscribed_circle(geoms))
    except shapely.errors.GEOSException:
        rp = np.array([inradius(g) for g in geoms])
    rp = np.nan_to_num(np.asarray(rp, dtype=np.float64))
    for i, r in zip(have, rp.tolist(), strict=True):
        s_prev = trends[i][1]
        if r > 1.05 * rmax[i]:
            reach[i] = float(
                np.clip(s_prev * rmax[i] ** 2 / (r**2 - rmax[i] ** 2), 0.25 * dz[i], dz[i])
            )
    return reach


def _ragged(lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Group id, start offset of the group and position within it, for each element."""
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    gid = np.repeat(np.arange(len(lengths)), lengths)
    pos = np.arange(int(np.sum(lengths))) - starts[gid]
    return gid, starts, pos


def _tile_many(
    ia: np.ndarray,
    na: np.ndarray,
    ib: np.ndarray,
    nb: np.ndarray,
    P: np.ndarray,
    heights: tuple[float, ...] = (0.5,),
) -> np.ndarray:
    """Arc-length tiling of many loop pairs at once (lower loops a, upper loops b).

    ``ia`` holds the lower loops' vertex indices one loop after the other (``na`` long
    each), ``ib`` the upper ones'; ``P`` the coordinates. Each pair starts at its
    loops' vertices furthest in +x from their centroids: for an inward offset of a
    region (a dome level), the extreme point of the offset is the offset of the extreme
    point, so the two starts face each other.
    """
    rolled = []
    for idx, n in ((ia, na), (ib, nb)):
        gid, starts, pos = _ragged(n)
        x = P[idx, 0]
        top_x = np.maximum.reduceat(x, starts)
        at = np.where(x == top_x[gid], np.arange(len(x)), len(x))
        first = np.minimum.reduceat(at, starts) - starts  # first argmax per group
        new_pos = (pos + first[gid]) % n[gid]
        r = idx[starts[gid] + new_pos]
        q = P[r, :2]
        nxt = P[r[starts[gid] + (pos + 1) % n[gid]], :2]
        seg = np.hypot(*(nxt - q).T)
        total = np.add.reduceat(seg, starts)
        csum = np.cumsum(seg)
        s = (csum - (csum[starts] - seg[starts])[gid]) / np.where(total > 0, total, 1.0)[gid]
        rolled.append((r, gid, starts, pos, n, s))
    (ra, ga, sa0, _, na, sa), (rb, gb, sb0, _, nb, sb) = rolled
    # merge per pair: sort the vertices' end parameters; on a tie the lower loop first
    grp = np.concatenate([ga, gb])
    src = np.concatenate([np.zeros(len(sa), np.int8), np.ones(len(sb), np.int8)])
    # one stable sort on pair + parameter (in [0, 1]): the lower loop's vertices come
    # first in the concatenation, so they go first on a tie
    order = np.argsort(2.0 * grp + np.concatenate([sa, sb]), kind="stable")
    adv_a = src[order] == 0
    g = grp[order]
    step_starts = np.concatenate([[0], np.cumsum(na + nb)[:-1]])
    ca_all = np.cumsum(adv_a) - adv_a  # a-advances before each step, global
    cb_all = np.cumsum(~adv_a) - ~adv_a
    ca = ca_all - ca_all[step_starts][g]
    cb = cb_all - cb_all[step_starts][g]
    ai = ra[sa0[g] + ca % na[g]]
    ai1 = ra[sa0[g] + (ca + 1) % na[g]]
    bj = rb[sb0[g] + cb % nb[g]]
    bj1 = rb[sb0[g] + (cb + 1) % nb[g]]
    tri = np.where(adv_a[:, None], np.column_stack([ai, ai1, bj]), np.column_stack([ai, bj1, bj]))
    # a band whose section folds at some height (the last levels of an odd shape, near its
    # medial axis) is retiled on its own, with the checks of _tile
    import shapely

    A, B = P[ai, :2], P[bj, :2]
    folded = np.zeros(len(na), dtype=bool)
    for t in heights:
        rings = shapely.linearrings((1 - t) * A + t * B, indices=g)
        folded |= ~shapely.is_simple(rings)
    if not folded.any():
        return tri
    out = [tri[~folded[g]]]
    for i in np.flatnonzero(folded).tolist():
        out.append(_tile(ra[sa0[i] : sa0[i] + na[i]], rb[sb0[i] : sb0[i] + nb[i]], P))
    return np.vstack(out)


def _resample_rings(
    xy: np.ndarray, which: np.ndarray, step: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Resample closed rings (closing point included, ring ids ``which``) at ``step``.

    Each ring gets max(3, round(length / step)) points evenly spaced along it, by one
    interpolation over all rings' concatenated arc length. Returns the points (no
    closing point) and the count per ring.
    """
    cnt_in = np.bincount(which)
    seg = np.hypot(*np.diff(xy, axis=0).T)
    # a unit gap between one ring and the next, which no sample falls in: the abscissae
    # increase strictly, and a ring's first sample is its own first point
    seg[np.diff(which) != 0] = 1.0
    s = np.concatenate([[0.0], np.cumsum(seg)])
    starts = np.concatenate([[0], np.cumsum(cnt_in)[:-1]])
    s0 = s[starts]
    length = s[starts + cnt_in - 1] - s0
    n = np.maximum(np.round(length / np.maximum(step, 1e-300)), 3).astype(np.int64)
    gid, _, pos = _ragged(n)
    t = s0[gid] + length[gid] * pos / n[gid]
    out = np.column_stack([np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])])
    return out, n


def _coords(V: np.ndarray, base: int, blocks: list[np.ndarray]) -> np.ndarray:
    """Coordinates by global index: ``V``, then (from ``base``) the domes' new blocks.

    Indices between ``len(V)`` and ``base`` (the branchings' vertices) are never read
    by a dome; they are filled with zeros. One copy per dome level, not per dome.
    """
    gap = np.zeros((base - len(V), 3))
    return np.vstack([V, gap, *blocks])


def _simple_domes(
    rings: list[np.ndarray],
    V: np.ndarray,
    *,
    base: int,
    tops: np.ndarray,
    parity: np.ndarray,
    dz: np.ndarray,
    trends: list,
    ceiling: np.ndarray,
    levels: int = 4,
) -> tuple[list[np.ndarray], np.ndarray, list[str | None]]:
    """Domes over many single-ring regions at once: :func:`_dome`, vectorised.

    The same construction (inward offsets on a circular profile, the last level closed
    flat), with every shapely step (inradius, offsets, orientation, coordinates) one
    call over all regions and the level-to-level tiling one batch (:func:`_tile_many`),
    so a stack's domes cost about as much as its flat caps. A ring whose offset splits
    stops rising there, as in :func:`_dome`.
    """
    import shapely

    R = len(rings)
    lens = np.array([len(r) for r in rings])
    ring_idx = np.concatenate(rings)
    gid, _, _ = _ragged(lens)
    polys = shapely.polygons(shapely.linearrings(V[ring_idx, :2], indices=gid))
    why: list[str | None] = [None] * R
    rmax = np.zeros(R)
    try:
        rmax = shapely.length(shapely.maximum_inscribed_circle(polys))
    except shapely.errors.GEOSException:
        for i, p in enumerate(polys):
            try:
                rmax[i] = shapely.length(shapely.maximum_inscribed_circle(p))
            except shapely.errors.GEOSException as err:
                why[i] = f"GEOSException in the inradius: {err}"
    rmax = np.nan_to_num(np.asarray(rmax, dtype=np.float64))
    alive = rmax > 0
    for i in np.flatnonzero(~alive):
        if why[i] is None:
            why[i] = f"the region has no interior (inradius {rmax[i]:g})"
    reach = np.minimum(_reach(rmax, trends, dz), ceiling)
    # the levels are resampled at the ring's median edge, as in _dome
    P0 = V[ring_idx, :2]
    e = np.hypot(*(V[ring_idx[(np.arange(len(ring_idx)) + 1) % len(ring_idx)], :2] - P0).T)
    starts0 = np.concatenate([[0], np.cumsum(lens)[:-1]])
    last = starts0 + lens - 1
    e[last] = np.hypot(*(P0[starts0] - P0[last]).T)  # each ring's closing edge
    seg = np.array([np.median(x) for x in np.split(e, starts0[1:])])
    sgn = np.where(tops, 1.0, -1.0)
    level_polys = polys.copy()
    z0 = V[[r[0] for r in rings], 2]
    # the current top level of each dome: its vertex indices (global)
    cur = list(rings)
    new_blocks: list[np.ndarray] = []
    n_new = 0
    faces: list[np.ndarray] = []
    step = rmax / (levels + 0.5)
    off = np.zeros(R)

    def erode(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lv = shapely.buffer(level_polys[ids], -step[ids], quad_segs=8)
        ok = (
            (shapely.get_type_id(lv) == 3)
            & (shapely.get_num_interior_rings(lv) == 0)
            & (shapely.area(lv) > 0)
        )
        return lv, ok

    for k in range(1, levels + 1):
        if not alive.any():
            break
        ids = np.flatnonzero(alive)
        try:
            # erosions add up: each level is the previous (resampled, so smaller) level
            # eroded by one more step
            lv, ok = erode(ids)
            # a region whose first offset splits (cusps between touching disks) would
            # not rise at all, and capped on both sides it would vanish: smaller steps
            for _ in range(_FIRST_STEP_HALVINGS if k == 1 else 0):
                if ok.all():
                    break
                bad = ids[~ok]
                step[bad] /= 2
                lv_b, ok_b = erode(bad)
                lv[~ok], ok[~ok] = lv_b, ok_b
        except shapely.errors.GEOSException:
            break
        alive[ids[~ok]] = False
        ids, lv = ids[ok], lv[ok]
        if not len(ids):
            break
        lv = shapely.orient_polygons(lv)  # exteriors counter-clockwise
        xy, which = shapely.get_coordinates(shapely.get_exterior_ring(lv), return_index=True)
        xy, cnt = _resample_rings(xy, which, seg[ids])
        gid_r = np.repeat(np.arange(len(ids)), cnt)
        level_polys[ids] = shapely.polygons(shapely.linearrings(xy, indices=gid_r))
        # holes (odd parity) run clockwise: reverse those rings
        gid_l, st_l, pos_l = _ragged(cnt)
        rev = parity[ids][gid_l] == 1
        src = np.where(rev, st_l[gid_l] + cnt[gid_l] - 1 - pos_l, st_l[gid_l] + pos_l)
        xy = xy[src]
        off[ids] += step[ids]
        h = reach[ids] * np.sqrt(np.maximum(1.0 - (1.0 - off[ids] / rmax[ids]) ** 2, 0.0))
        zz = (z0[ids] + sgn[ids] * h)[gid_l]
        new_idx = base + n_new + np.arange(len(xy))
        new_blocks.append(np.column_stack([xy, zz]))
        n_new += len(xy)
        lo_idx, lo_n, hi_idx, hi_n = [], [], [], []
        new_loops = np.split(new_idx, np.cumsum(cnt)[:-1])
        for t, i in enumerate(ids.tolist()):
            a, b = (cur[i], new_loops[t]) if tops[i] else (new_loops[t], cur[i])
            lo_idx.append(a)
            hi_idx.append(b)
            lo_n.append(len(a))
            hi_n.append(len(b))
            cur[i] = new_loops[t]
        coords = _coords(V, base, new_blocks)
        faces.append(
            _tile_many(
                np.concatenate(lo_idx),
                np.array(lo_n),
                np.concatenate(hi_idx),
                np.array(hi_n),
                coords,
                _DOME_CHECK_HEIGHTS if k > levels // 2 else (0.5,),
            )
        )
    coords = _coords(V, base, new_blocks)
    for i in range(R):
        loop = cur[i]
        P = coords[loop]
        f = _cap([np.arange(len(loop))], P, top=bool(tops[i]))
        faces.append(loop[f])
    new_v = np.vstack(new_blocks) if new_blocks else np.zeros((0, 3))
    return faces, new_v, why


def _domes(
    requests: list[tuple], V: np.ndarray, *, base: int, prm: LoftParams
) -> tuple[list[np.ndarray], np.ndarray, list[str | None]]:
    """All of a stack's domes: single-ring regions in one batch, the others one by one.

    ``requests`` are (slice, top, region contours, rings, dz, trend, ceiling: how high the
    dome may rise before another tube is over it). Returns the faces,
    the new vertices (global indices from ``base``, in request order of the one-by-one
    domes, then the batch) and, per request, why it was closed flat (or None).
    """
    why: list[str | None] = [None] * len(requests)
    faces: list[np.ndarray] = []
    blocks: list[np.ndarray] = []
    n = base
    simple = []
    for t, (_k, top, region, rings, dz, trend, ceiling) in enumerate(requests):
        if len(rings) == 1:
            simple.append(t)
            continue
        f, new_v, w = _dome(
            region, rings, V, base=n, top=top, dz=dz, prm=prm, trend=trend, ceiling=ceiling
        )
        faces += f
        blocks.append(new_v)
        n += len(new_v)
        why[t] = w
    if simple:
        f, new_v, w = _simple_domes(
            [requests[t][3][0] for t in simple],
            V,
            base=n,
            tops=np.array([requests[t][1] for t in simple]),
            parity=np.array([requests[t][2][0].depth % 2 for t in simple]),
            dz=np.array([requests[t][4] for t in simple], dtype=np.float64),
            trends=[requests[t][5] for t in simple],
            ceiling=np.array([requests[t][6] for t in simple], dtype=np.float64),
        )
        faces += f
        blocks.append(new_v)
        for t, w_t in zip(simple, w, strict=True):
            why[t] = w_t
    new = np.vstack(blocks) if blocks else np.zeros((0, 3))
    return faces, new, why

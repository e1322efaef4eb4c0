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
from .caps import (
    _FIRST_STEP_HALVINGS,
    DOME_LEVEL_SPACING,
    LEVEL_RESAMPLE_HALVINGS,
    _caps_many,
    _dome,
)
from .tiling import _tile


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


#: the domes' bands are tiled in chunks of about this many loop vertices: numpy's passes
#: over a chunk stay in the processor's cache, so the time stays linear to 10⁶ vertices
#: and beyond (in one piece, 10⁶ contour vertices took three times as long per vertex)
_TILE_CHUNK = 1 << 16


def _tile_many(
    ia: np.ndarray,
    na: np.ndarray,
    ib: np.ndarray,
    nb: np.ndarray,
    P: np.ndarray,
) -> np.ndarray:
    """Arc-length tiling of many loop pairs at once: :func:`_tile_chunk` by chunks."""
    size = np.cumsum(na + nb)
    cuts = np.searchsorted(size, np.arange(_TILE_CHUNK, int(size[-1]), _TILE_CHUNK))
    bounds = np.unique(np.concatenate([[0], cuts + 1, [len(na)]]).clip(0, len(na)))
    ea = np.concatenate([[0], np.cumsum(na)])
    eb = np.concatenate([[0], np.cumsum(nb)])
    out = []
    for p0, p1 in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
        out.append(_tile_chunk(ia[ea[p0] : ea[p1]], na[p0:p1], ib[eb[p0] : eb[p1]], nb[p0:p1], P))
    return np.vstack(out)


def _tile_chunk(
    ia: np.ndarray,
    na: np.ndarray,
    ib: np.ndarray,
    nb: np.ndarray,
    P: np.ndarray,
) -> np.ndarray:
    """Arc-length tiling of many loop pairs at once (lower loops a, upper loops b).

    ``ia`` holds the lower loops' vertex indices one loop after the other (``na`` long
    each), ``ib`` the upper ones'; ``P`` the coordinates. Each pair starts at its
    loops' vertices furthest in +x from their centroids: for an inward offset of a
    region (a dome level), the extreme point of the offset is the offset of the extreme
    point, so the two starts face each other.
    """
    G, NA = len(na), len(ia)
    # both sides' loops as one list of 2G rings: the lower loops, then the upper ones
    idx = np.concatenate([ia, ib])
    n = np.concatenate([na, nb])
    gid, st, pos = _ragged(n)
    x, y = P[idx, 0], P[idx, 1]
    # each ring rolled to start at its first vertex of greatest x
    cand = np.flatnonzero(x == np.maximum.reduceat(x, st)[gid])
    first = np.full(len(n), len(idx))
    np.minimum.at(first, gid[cand], cand)
    rp = pos + (first - st)[gid]
    rp -= n[gid] * (rp >= n[gid])
    r = st[gid] + rp
    R, xr, yr = idx[r], x[r], y[r]
    nxt = np.arange(1, len(idx) + 1)
    nxt[st + n - 1] = st
    seg = np.hypot(xr[nxt] - xr, yr[nxt] - yr)
    csum = np.cumsum(seg)
    before = csum[st] - seg[st]
    total = csum[st + n - 1] - before
    # each step's end parameter: the normalised arc length at the vertex it advances to
    s = (csum - before[gid]) / np.where(total > 0, total, 1.0)[gid]
    # merge per pair: one stable sort on pair + parameter (in [0, 1]); the lower loop's
    # vertices come first in the concatenation, so they go first on a tie
    pair = np.where(gid < G, gid, gid - G)
    order = np.argsort(2.0 * pair + s, kind="stable")
    adv_a = order < NA
    g = np.repeat(np.arange(G), na + nb)  # the pair of each step, in merged order
    step_starts = np.concatenate([[0], np.cumsum(na + nb)[:-1]])
    ca_all = np.cumsum(adv_a) - adv_a  # a-advances before each step, global
    cb_all = np.cumsum(~adv_a) - ~adv_a
    ca = ca_all - ca_all[step_starts][g]
    cb = cb_all - cb_all[step_starts][g]
    sa0, sb0 = st[:G], st[G:]
    na_g, nb_g = na[g], nb[g]

    def at(c: np.ndarray, n_: np.ndarray, s0: np.ndarray) -> np.ndarray:
        # the rolled ring's vertex c (c = n_ is vertex 0 again)
        return s0 + np.where(c >= n_, c - n_, c)

    a0, b0 = at(ca, na_g, sa0[g]), at(cb, nb_g, sb0[g])
    nxt_v = np.where(adv_a, at(ca + 1, na_g, sa0[g]), at(cb + 1, nb_g, sb0[g]))
    tri = np.empty((len(g), 3), dtype=np.int64)
    tri[:, 0] = R[a0]
    tri[:, 1] = R[nxt_v]
    tri[:, 2] = R[b0]
    # a band folds nowhere when every triangle of it, seen from above, turns the way the
    # pair's rings nest (the lower ring outside the upper one for a top dome, inside it
    # for a bottom one): both rings are simple, so the triangles then cover the annulus
    # between them exactly once and the band is a graph over it, every section simple.
    # The others (the last levels of an odd shape, near its medial axis) are retiled on
    # their own, with the checks of _tile
    qx, qy = xr - xr[st][gid], yr - yr[st][gid]
    ring2 = np.add.reduceat(qx * qy[nxt] - qx[nxt] * qy, st)  # twice the signed areas
    want = np.sign(ring2[:G] - ring2[G:])
    ax, ay = xr[a0], yr[a0]
    ux, uy = xr[nxt_v] - ax, yr[nxt_v] - ay
    vx, vy = xr[b0] - ax, yr[b0] - ay
    turn = (ux * vy - uy * vx) * want[g]
    folded = (want == 0) | (np.bincount(g, weights=turn <= 0, minlength=G) > 0)
    if not folded.any():
        return tri
    ra, rb = R[:NA], R[NA:]
    sb0 = sb0 - NA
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


def _simple_levels(
    xy: np.ndarray, which: np.ndarray, step: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_resample_rings`, with every resampled ring simple.

    A thin level (a crescent whose width is below the step) resampled at the step gets
    chords that cross (ant reconstruction, slice 6: the ring crossed itself and earcut
    left a triangle out of its cap, 6 boundary edges). Each ring that is not simple is
    resampled again at half the step, up to ``LEVEL_RESAMPLE_HALVINGS`` times, and then
    keeps the offset's own vertices (the exterior of a valid polygon, so simple).
    """
    import shapely

    out, cnt = _resample_rings(xy, which, step)
    bad = ~shapely.is_simple(shapely.linearrings(out, indices=_ragged(cnt)[0]))
    if not bad.any():
        return out, cnt
    parts = np.split(out, np.cumsum(cnt)[:-1])
    ends = np.concatenate([[0], np.cumsum(np.bincount(which, minlength=len(cnt)))])
    for r in np.flatnonzero(bad).tolist():
        ring = xy[ends[r] : ends[r + 1]]  # closed: its first point repeated
        best = ring[:-1]
        for h in range(1, LEVEL_RESAMPLE_HALVINGS + 1):
            p, _ = _resample_rings(
                ring, np.zeros(len(ring), dtype=np.int64), step[r : r + 1] / 2**h
            )
            if shapely.is_simple(shapely.linearrings(p)):
                best = p
                break
        parts[r] = best
    return np.concatenate(parts), np.array([len(p) for p in parts])


def _cross_next(P: np.ndarray, lens: np.ndarray) -> np.ndarray:
    """Per vertex of rings concatenated in ``P``: x_i·y_i+1 − x_i+1·y_i (shoelace terms).

    About each ring's first vertex, so the sum over a ring is twice its signed area
    without losing digits far from the origin.
    """
    gid, st, pos = _ragged(lens)
    nxt = st[gid] + (pos + 1) % lens[gid]
    q = P - P[st[gid]]
    return q[:, 0] * q[nxt, 1] - q[nxt, 0] * q[:, 1]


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
    seg = DOME_LEVEL_SPACING * np.array([np.median(x) for x in np.split(e, starts0[1:])])
    sgn = np.where(tops, 1.0, -1.0)
    # each dome's current level, counter-clockwise (the offsets' inward side is left)
    lvl = np.split(P0, starts0[1:])
    area = np.add.reduceat(_cross_next(P0, lens), starts0)
    lvl = [p if a > 0 else p[::-1] for p, a in zip(lvl, area.tolist(), strict=True)]
    z0 = V[[r[0] for r in rings], 2]
    # the current top level of each dome: its vertex indices (global) and coordinates
    cur = list(rings)
    cur_xyz = [V[r] for r in rings]
    new_blocks: list[np.ndarray] = []
    n_new = 0
    faces: list[np.ndarray] = []
    step = rmax / (levels + 0.5)
    off = np.zeros(R)

    def erode(ids: np.ndarray) -> list[np.ndarray | None]:
        # each level's inward offset by its step (its exterior ring, counter-clockwise),
        # or None where it splits, loses its interior or gains a hole
        cnt = np.array([len(lvl[i]) for i in ids])
        rings_l = shapely.linearrings(
            np.concatenate([lvl[i] for i in ids]), indices=np.repeat(np.arange(len(ids)), cnt)
        )
        lv = shapely.buffer(shapely.polygons(rings_l), -step[ids], quad_segs=8)
        ok = (
            (shapely.get_type_id(lv) == 3)
            & (shapely.get_num_interior_rings(lv) == 0)
            & (shapely.area(lv) > 0)
        )
        out: list[np.ndarray | None] = [None] * len(ids)
        good = np.flatnonzero(ok)
        if len(good):
            ext = shapely.get_exterior_ring(shapely.orient_polygons(lv[good]))
            xy, which = shapely.get_coordinates(ext, return_index=True)
            n_w = np.bincount(which, minlength=len(good))
            for t, x in zip(good.tolist(), np.split(xy, np.cumsum(n_w)[:-1]), strict=True):
                out[t] = x[:-1]  # without the closing point
        return out

    for k in range(1, levels + 1):
        if not alive.any():
            break
        ids = np.flatnonzero(alive)
        try:
            # erosions add up: each level is the previous (resampled, so smaller) level
            # eroded by one more step
            lv = erode(ids)
            # a region whose first offset splits (cusps between touching disks) would
            # not rise at all, and capped on both sides it would vanish: smaller steps
            for _ in range(_FIRST_STEP_HALVINGS if k == 1 else 0):
                miss = [t for t, x in enumerate(lv) if x is None]
                if not miss:
                    break
                step[ids[miss]] /= 2
                for t, x in zip(miss, erode(ids[miss]), strict=True):
                    lv[t] = x
        except shapely.errors.GEOSException:
            break
        ok = np.array([x is not None for x in lv], dtype=bool)
        alive[ids[~ok]] = False
        ids = ids[ok]
        lv = [x for x in lv if x is not None]
        if not len(ids):
            break
        # closed rings (first point repeated) for the resampling
        n_lv = np.array([len(x) for x in lv])
        which, _, pos = _ragged(n_lv + 1)
        st_lv = np.concatenate([[0], np.cumsum(n_lv)[:-1]])
        src = st_lv[which] + np.where(pos < n_lv[which], pos, 0)
        xy, cnt = _simple_levels(np.concatenate(lv)[src], which, seg[ids])
        for i, x in zip(ids.tolist(), np.split(xy, np.cumsum(cnt)[:-1]), strict=True):
            lvl[i] = x
        # holes (odd parity) run clockwise: reverse those rings
        gid_l, st_l, pos_l = _ragged(cnt)
        rev = parity[ids][gid_l] == 1
        src = np.where(rev, st_l[gid_l] + cnt[gid_l] - 1 - pos_l, st_l[gid_l] + pos_l)
        xy = xy[src]
        off[ids] += step[ids]
        h = reach[ids] * np.sqrt(np.maximum(1.0 - (1.0 - off[ids] / rmax[ids]) ** 2, 0.0))
        zz = (z0[ids] + sgn[ids] * h)[gid_l]
        new_idx = base + n_new + np.arange(len(xy))
        block = np.column_stack([xy, zz])
        new_blocks.append(block)
        n_new += len(xy)
        # the bands between each dome's current level and its new one, tiled on their
        # own coordinates (no copy of V or of the levels so far)
        new_loops = np.split(new_idx, np.cumsum(cnt)[:-1])
        new_xyz = np.split(block, np.cumsum(cnt)[:-1])
        lo_idx, lo_xyz, hi_idx, hi_xyz = [], [], [], []
        for t, i in enumerate(ids.tolist()):
            a, b = (cur[i], new_loops[t]) if tops[i] else (new_loops[t], cur[i])
            pa, pb = (cur_xyz[i], new_xyz[t]) if tops[i] else (new_xyz[t], cur_xyz[i])
            lo_idx.append(a)
            hi_idx.append(b)
            lo_xyz.append(pa)
            hi_xyz.append(pb)
            cur[i], cur_xyz[i] = new_loops[t], new_xyz[t]
        lo_n = np.array([len(a) for a in lo_idx])
        hi_n = np.array([len(b) for b in hi_idx])
        to_global = np.concatenate(lo_idx + hi_idx)
        local = np.arange(len(to_global))
        tri = _tile_many(
            local[: lo_n.sum()],
            lo_n,
            local[lo_n.sum() :],
            hi_n,
            np.vstack(lo_xyz + hi_xyz),
        )
        faces.append(to_global[tri])
    # every dome's last level closed flat, in one batch
    lens_c = np.array([len(c) for c in cur])
    loops_c = np.split(np.arange(lens_c.sum()), np.cumsum(lens_c)[:-1])
    faces.append(np.concatenate(cur)[_caps_many(loops_c, np.vstack(cur_xyz), tops)])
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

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
    PRISM_MIN_REACH,
    _cap,
    _caps_many,
    _dome,
    _prisms,
    cap_shape,
)
from .tiling import _tile


def _inradii(geoms: list) -> np.ndarray:
    """Inradii of many regions in one shapely call (one by one where GEOS fails: 0)."""
    import shapely

    if not geoms:
        return np.zeros(0)
    try:
        r = shapely.length(shapely.maximum_inscribed_circle(geoms))
    except shapely.errors.GEOSException:
        r = np.array([inradius(g) for g in geoms])
    return np.nan_to_num(np.asarray(r, dtype=np.float64))


def _trends(requests: list[tuple], V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each cap's reach and whether it is a prism (:func:`~.caps.cap_shape`).

    The regions with a partner face a slice back are measured (their inradius and the
    partner's) in one batch; a region GEOS cannot measure is left to a dome, which then
    records why it closed flat.
    """
    import shapely

    dz = np.array([r[4] for r in requests], dtype=np.float64)
    r_prev = np.full(len(requests), np.nan)
    s_prev = np.ones(len(requests))
    rmax = np.ones(len(requests))
    have = [t for t, r in enumerate(requests) if r[5] is not None]
    if have:
        regions = []
        for t in have:
            rings = requests[t][3]
            poly = shapely.Polygon(V[rings[0], :2], [V[r, :2] for r in rings[1:]])
            regions.append(poly if poly.is_valid else shapely.make_valid(poly))
        rm = _inradii(regions)
        rp = _inradii([requests[t][5][0] for t in have])
        ok = (rm > 0) & (rp > 0)
        idx = np.array(have)[ok]
        rmax[idx], r_prev[idx] = rm[ok], rp[ok]
        s_prev[idx] = [requests[t][5][1] for t in idx.tolist()]
    return cap_shape(rmax, r_prev, s_prev, dz)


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


def _gather(starts: np.ndarray, counts: np.ndarray, rev: np.ndarray | None = None) -> np.ndarray:
    """Index the runs ``starts[i] .. starts[i] + counts[i]``, one after the other.

    Each run backwards where ``rev`` is set.
    """
    gid, _, pos = _ragged(counts)
    if rev is not None:
        pos = np.where(rev[gid], counts[gid] - 1 - pos, pos)
    return starts[gid] + pos


def _ring_medians(values: np.ndarray, lens: np.ndarray) -> np.ndarray:
    """Median of each run of ``values`` (runs of ``lens``, one after the other)."""
    gid, st, _ = _ragged(lens)
    s = values[np.lexsort((values, gid))]
    return 0.5 * (s[st + (lens - 1) // 2] + s[st + lens // 2])


def _offsets(
    lvl: np.ndarray, cnt: np.ndarray, step: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inward offsets of many counter-clockwise rings, each by its step: one buffer call.

    Returns whether each ring's offset keeps its topology (one polygon, no hole, some
    area), and the exterior rings of those that do, counter-clockwise with their closing
    points, one after the other (coordinates, and the ring each belongs to among them).
    """
    import shapely

    polys = shapely.polygons(shapely.linearrings(lvl, indices=_ragged(cnt)[0]))
    lv = shapely.buffer(polys, -step, quad_segs=8)
    ok = (
        (shapely.get_type_id(lv) == 3)
        & (shapely.get_num_interior_rings(lv) == 0)
        & (shapely.area(lv) > 0)
    )
    ext = shapely.get_exterior_ring(shapely.orient_polygons(lv[ok]))
    xy, which = shapely.get_coordinates(ext, return_index=True)
    return ok, xy, which


def _simple_domes(
    rings: list[np.ndarray],
    V: np.ndarray,
    *,
    base: int,
    tops: np.ndarray,
    parity: np.ndarray,
    reach: np.ndarray,
    ceiling: np.ndarray,
    levels: int = 4,
) -> tuple[list[np.ndarray], np.ndarray, list[str | None]]:
    """Domes over many single-ring regions at once: :func:`_dome`, vectorised.

    The same construction (inward offsets on a circular profile, the last level closed
    flat), with every shapely step (inradius, offsets, orientation, coordinates) one
    call over all regions and the level-to-level tiling one batch (:func:`_tile_many`),
    so a stack's domes cost about as much as its flat caps. A ring whose offset splits
    stops rising there, as in :func:`_dome`. A ring capped on both sides (no partner
    above or below) gets two domes on the same levels, which are offset once.
    """
    import shapely

    # the distinct rings (a ring's vertices are one block of V: its first index names it)
    first = np.array([r[0] for r in rings], dtype=np.int64)
    _, uniq, u_of = np.unique(first, return_index=True, return_inverse=True)
    U = len(uniq)
    lens = np.array([len(rings[i]) for i in uniq.tolist()], dtype=np.int64)
    ring_idx = np.concatenate([rings[i] for i in uniq.tolist()])
    P0 = V[ring_idx, :2]
    gid0, starts0, pos0 = _ragged(lens)
    polys = shapely.polygons(shapely.linearrings(P0, indices=gid0))
    why_u: list[str | None] = [None] * U
    rmax = np.zeros(U)
    try:
        rmax = shapely.length(shapely.maximum_inscribed_circle(polys))
    except shapely.errors.GEOSException:
        for i, p in enumerate(polys):
            try:
                rmax[i] = shapely.length(shapely.maximum_inscribed_circle(p))
            except shapely.errors.GEOSException as err:
                why_u[i] = f"GEOSException in the inradius: {err}"
    rmax = np.nan_to_num(np.asarray(rmax, dtype=np.float64))
    alive = rmax > 0  # per distinct ring
    for i in np.flatnonzero(~alive).tolist():
        if why_u[i] is None:
            why_u[i] = f"the region has no interior (inradius {rmax[i]:g})"
    why = [why_u[u] for u in u_of.tolist()]
    reach = np.minimum(reach, ceiling)
    # the levels are resampled at the ring's median edge, as in _dome
    nxt0 = starts0[gid0] + (pos0 + 1) % lens[gid0]
    e = np.hypot(*(P0[nxt0] - P0).T)
    seg = DOME_LEVEL_SPACING * _ring_medians(e, lens)
    # each distinct ring's current level, counter-clockwise (the offsets' inward side is
    # left), one after the other: lvl, lvl_n (the rings alive, in order)
    area = np.add.reduceat(_cross_next(P0, lens), starts0)
    lvl = P0[_gather(starts0, lens, area < 0)]
    lvl_n = lens.copy()
    step = rmax / (levels + 0.5)
    off = np.zeros(U)
    # per dome: its ring, side, base level and the parity (holes run clockwise)
    sgn = np.where(tops, 1.0, -1.0)
    z0 = V[first, 2]
    rev = parity == 1
    # the current top level of each dome alive, in dome order: its vertices' global
    # indices and coordinates, and their count
    live = np.flatnonzero(alive[u_of])
    cur_n = np.array([len(rings[i]) for i in live.tolist()], dtype=np.int64)
    cur_idx = np.concatenate([rings[i] for i in live.tolist()]) if len(live) else first[:0]
    cur_xyz = V[cur_idx]
    # the last level of each dome that stops rising, to be closed flat
    done_i: list[np.ndarray] = [np.flatnonzero(~alive[u_of])]
    done_idx = [np.concatenate([rings[i] for i in done_i[0].tolist()] or [first[:0]])]
    done_xyz = [V[done_idx[0]]]
    done_n = [np.array([len(rings[i]) for i in done_i[0].tolist()], dtype=np.int64)]
    new_blocks: list[np.ndarray] = []
    n_new = 0
    faces: list[np.ndarray] = []
    for k in range(1, levels + 1):
        ids = np.flatnonzero(alive)  # the distinct rings alive, in lvl's order
        if not len(ids):
            break
        try:
            # erosions add up: each level is the previous (resampled, so smaller) level
            # eroded by one more step
            ok, xy, which = _offsets(lvl, lvl_n, step[ids])
            at = np.flatnonzero(ok)[which]  # each coordinate's ring, among ids
            n_found = len(at)
            # a region whose first offset splits (cusps between touching disks) would
            # not rise at all, and capped on both sides it would vanish: smaller steps
            for _ in range(_FIRST_STEP_HALVINGS if k == 1 else 0):
                miss = np.flatnonzero(~ok)
                if not len(miss):
                    break
                step[ids[miss]] /= 2
                ok2, xy2, which2 = _offsets(
                    lvl[np.repeat(~ok, lvl_n)], lvl_n[miss], step[ids[miss]]
                )
                ok[miss[ok2]] = True
                xy = np.concatenate([xy, xy2])
                at = np.concatenate([at, miss[ok2][which2]])
            if len(at) > n_found:  # rings found on a retry: back in ring order
                order = np.argsort(at, kind="stable")
                xy, at = xy[order], at[order]
            which = (np.cumsum(ok) - 1)[at]
        except shapely.errors.GEOSException:
            break
        alive[ids[~ok]] = False
        ids = ids[ok]
        # the domes still rising; those whose ring stopped keep their current level
        d_alive = alive[u_of[live]]
        if not d_alive.all():
            m = np.repeat(~d_alive, cur_n)
            done_i.append(live[~d_alive])
            done_idx.append(cur_idx[m])
            done_xyz.append(cur_xyz[m])
            done_n.append(cur_n[~d_alive])
            cur_idx, cur_xyz, cur_n = cur_idx[~m], cur_xyz[~m], cur_n[d_alive]
            live = live[d_alive]
        if not len(ids):
            break
        lvl, lvl_n = _simple_levels(xy, which, seg[ids])
        off[ids] += step[ids]
        # each live dome's new level: its ring's level (reversed for a hole), at its height
        pos_u = np.full(U, -1)
        pos_u[ids] = np.arange(len(ids))
        st_l = np.concatenate([[0], np.cumsum(lvl_n)[:-1]])
        u = u_of[live]
        new_n = lvl_n[pos_u[u]]
        src = _gather(st_l[pos_u[u]], new_n, rev[live])
        h = reach[live] * np.sqrt(np.maximum(1.0 - (1.0 - off[u] / rmax[u]) ** 2, 0.0))
        block = np.column_stack([lvl[src], np.repeat(z0[live] + sgn[live] * h, new_n)])
        new_idx = base + n_new + np.arange(len(block))
        new_blocks.append(block)
        n_new += len(block)
        # the bands between each dome's current level and its new one, tiled on their
        # own coordinates (no copy of V or of the levels so far): the lower loop is the
        # current level for a top dome, the new one for a bottom dome. The two domes of
        # a ring capped on both sides have the same loops seen from above, so the same
        # band mirrored: the first is tiled, the second takes its faces wound backwards
        # (the folds and _tile's checks do not depend on the heights)
        nc = len(cur_idx)
        st_c = np.concatenate([[0], np.cumsum(cur_n)[:-1]])
        st_n = nc + np.concatenate([[0], np.cumsum(new_n)[:-1]])
        _, rep, inv = np.unique(u, return_index=True, return_inverse=True)
        top = tops[live[rep]]
        c_n, n_n = cur_n[rep], new_n[rep]
        lo_n, hi_n = np.where(top, c_n, n_n), np.where(top, n_n, c_n)
        ia = _gather(np.where(top, st_c[rep], st_n[rep]), lo_n)
        ib = _gather(np.where(top, st_n[rep], st_c[rep]), hi_n)
        tri = _tile_many(ia, lo_n, ib, hi_n, np.vstack([cur_xyz, block]))
        to_global = np.concatenate([cur_idx, new_idx])
        faces.append(to_global[tri])
        twin = np.flatnonzero(rep[inv] != np.arange(len(live)))  # the second domes
        if len(twin):
            lead = rep[inv[twin]]
            mirror = np.full(len(to_global), -1)
            for st_, n_ in ((st_c, cur_n), (st_n, new_n)):
                mirror[_gather(st_[lead], n_[lead])] = _gather(st_[twin], n_[twin])
            m = mirror[tri]
            m = m[m[:, 0] >= 0]
            faces.append(to_global[m[:, ::-1]])
        cur_idx, cur_xyz, cur_n = new_idx, block, new_n
    # every dome's last level closed flat, in one batch
    done_i.append(live)
    done_idx.append(cur_idx)
    done_xyz.append(cur_xyz)
    done_n.append(cur_n)
    d_i, lens_c = np.concatenate(done_i), np.concatenate(done_n)
    loops_c = np.split(np.arange(lens_c.sum()), np.cumsum(lens_c)[:-1])
    f_c = _caps_many(loops_c, np.vstack(done_xyz), tops[d_i])
    faces.append(np.concatenate(done_idx)[f_c])
    new_v = np.vstack(new_blocks) if new_blocks else np.zeros((0, 3))
    return faces, new_v, why


def _domes(
    requests: list[tuple], V: np.ndarray, *, base: int, prm: LoftParams
) -> tuple[list[np.ndarray], np.ndarray, list[str | None]]:
    """All of a stack's dome caps: prisms, single-ring domes in one batch, the others.

    ``requests`` are (slice, top, region contours, rings, dz, trend: the partner face a
    slice back and its distance or None, ceiling: how high the cap may rise before
    another tube is over it). The trend says how each cap closes (:func:`~.caps.cap_shape`):
    a section that does not close gets a prism (:func:`~.caps._prisms`), one that does a
    dome. Returns the faces, the new vertices (global indices from ``base``: the prisms',
    then the one-by-one domes' in request order, then the batch's) and, per request, why
    it was closed flat (or None).
    """
    why: list[str | None] = [None] * len(requests)
    faces: list[np.ndarray] = []
    blocks: list[np.ndarray] = []
    n = base
    reach, prism = _trends(requests, V)
    ceiling = np.array([r[6] for r in requests], dtype=np.float64)
    dz = np.array([r[4] for r in requests], dtype=np.float64)
    height = np.minimum(reach, ceiling)
    # a prism with no room to rise (a tube leans over the region) closes in its plane
    low = prism & (height < PRISM_MIN_REACH * dz)
    for t in np.flatnonzero(low).tolist():
        faces.append(_cap(requests[t][3], V, top=requests[t][1]))
    rise = np.flatnonzero(prism & ~low)
    if len(rise):
        f, new_v = _prisms(
            [requests[t][3] for t in rise.tolist()],
            V,
            tops=np.array([requests[t][1] for t in rise.tolist()], dtype=bool),
            heights=height[rise],
            base=n,
        )
        faces += f
        blocks.append(new_v)
        n += len(new_v)
    simple = []
    for t, (_k, top, region, rings, dz_t, _trend, ceil_t) in enumerate(requests):
        if prism[t]:
            continue
        if len(rings) == 1:
            simple.append(t)
            continue
        f, new_v, w = _dome(
            region,
            rings,
            V,
            base=n,
            top=top,
            dz=dz_t,
            prm=prm,
            reach=float(reach[t]),
            ceiling=ceil_t,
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
            reach=reach[simple],
            ceiling=ceiling[simple],
        )
        faces += f
        blocks.append(new_v)
        for t, w_t in zip(simple, w, strict=True):
            why[t] = w_t
    new = np.vstack(blocks) if blocks else np.zeros((0, 3))
    return faces, new, why

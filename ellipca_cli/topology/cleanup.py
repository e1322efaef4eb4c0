"""Clean-up of the integrated curves: doubled stretches, spurs, the final guard, checks.

- **Stretches traced twice** (:func:`drop_redundant`): a curve lying (80 %) within half
  the noise band of a longer curve is dropped; shorter doubled runs (over 3 R) are cut
  out, and the pieces are joined again.
- **Spurs** (:func:`_drop_spurs`): short open pieces left between two branches that
  cross at a shallow angle, explaining no point the other curves do not.
- **Guard** (:func:`_guard`): a last check of simplicity and disjointness with shapely;
  anything that still violates them (only ever seen on adversarial input) is dropped
  and counted.
- **Check** (:func:`check_manifold`): the problems that keep a contour set from being a
  1-manifold, for the strict mode and the tests.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..contour import Contour, polyline_length
from ..geometry import DenseCurves, densify
from ..params import Tuning
from .curves import Curve

__all__ = ["check_manifold", "drop_redundant"]


def drop_redundant(curves: list[Curve], band: float, R: float) -> tuple[list[Curve], int]:
    """Remove stretches traced twice: parts of a curve lying along a longer curve.

    Curves are visited from the shortest. A vertex is redundant when a longer curve that
    is kept passes within ``band``; a curve that is redundant for 80 % of its vertices is
    dropped, and runs of redundant vertices longer than 3 R are cut out of the others
    (a closed curve cut open becomes open pieces). Without this, two noisy traces of one
    stretch would cross each other again and again.

    Returns the curves and the number of curves dropped or cut.
    """
    if len(curves) < 2:
        return curves, 0
    lens = np.array([polyline_length(p, closed=c) for p, c in curves])
    order = np.argsort(lens, kind="stable")
    rank = np.empty(len(curves), dtype=np.int64)
    rank[order] = np.arange(len(curves))
    dc = DenseCurves.of(curves, step=band * 0.5)
    owner, tree = dc.owner, dc.tree
    alive = np.ones(len(curves), dtype=bool)
    out: list[Curve] = []
    changed = 0
    for k in order:
        p, closed = curves[k]
        near = tree.query_ball_point(p, band)
        red = np.array(
            [bool(np.any(alive[owner[lst]] & (rank[owner[lst]] > rank[k]))) for lst in near]
        )
        if not red.any():
            out.append((p, closed))
            continue
        if red.mean() >= 0.8:
            alive[k] = False
            changed += 1
            continue
        pieces = _split_runs(p, closed, red, 3.0 * R)
        if pieces is None:
            out.append((p, closed))
            continue
        changed += 1
        out.extend((q, False) for q in pieces if len(q) >= 2)
    return out, changed


def _split_runs(
    p: np.ndarray, closed: bool, red: np.ndarray, min_run: float
) -> list[np.ndarray] | None:
    """Pieces of p outside the redundant runs longer than min_run (None: nothing cut)."""
    if closed:
        # rotate so that the curve starts at a non-redundant vertex
        start = int(np.flatnonzero(~red)[0])
        p, red = np.roll(p, -start, axis=0), np.roll(red, -start)
        p, red = np.vstack([p, p[:1]]), np.append(red, red[0])
    seg = np.r_[0.0, np.cumsum(np.hypot(*np.diff(p, axis=0).T))]
    cut = np.zeros(len(p), dtype=bool)
    i = 0
    while i < len(p):
        if red[i]:
            j = i
            while j + 1 < len(p) and red[j + 1]:
                j += 1
            if seg[j] - seg[i] >= min_run:
                cut[i : j + 1] = True
            i = j + 1
        else:
            i += 1
    if not cut.any():
        return None
    pieces, cur = [], []
    for v, c in zip(p, cut, strict=True):
        if c:
            if len(cur) >= 2:
                pieces.append(np.asarray(cur))
            cur = []
        else:
            cur.append(v)
    if len(cur) >= 2:
        pieces.append(np.asarray(cur))
    return pieces


def _drop_spurs(
    curves: list[Curve],
    points: np.ndarray,
    band: float,
    R: float,
    tuning: Tuning | None = None,
    *,
    any_length: bool = False,
) -> tuple[list[Curve], int]:
    """Drop open pieces that explain no point the other curves do not explain.

    Where two branches cross at a shallow angle their noise bands overlap over several
    radii, and a trace may run down the middle of the overlap: after the crossing is
    split it is left as a short open piece beside the two true branches. A piece is
    dropped, the shortest first, when at least ``spur_explained`` (90 %) of the points
    within ``band`` of it are also within ``band`` of another curve that stays. Only
    open pieces shorter than ``spur_max_length`` (6 R) are considered (any open piece
    with ``any_length``: once a stack's slice is closed, an open curve whose points the
    closed ones explain is a second trace of them, and each curve then explains the
    points within the larger of ``band`` and its own median step); closed contours are
    never dropped here.
    """
    tn = tuning or Tuning()
    if len(curves) < 2:
        return curves, 0
    tree = cKDTree(points)
    covers = []
    for p, c in curves:
        # once the slice is closed, each curve explains the points within its own
        # step too: where a dense cluster set the slice's band far below the spacing
        # of the rest (a mesh's exact vertices), two traces of one stretch run a step
        # apart, not a band
        r = band
        if any_length and len(p) >= 2:
            q = np.vstack([p, p[:1]]) if c else p
            r = max(band, float(np.median(np.hypot(*np.diff(q, axis=0).T))))
        d = densify(p, closed=c, step=0.5 * r)
        idx = tree.query_ball_point(d, r)
        covers.append(np.unique(np.concatenate([np.asarray(i, dtype=np.int64) for i in idx])))
    count = np.zeros(len(points), dtype=np.int64)
    for cov in covers:
        count[cov] += 1
    lens = [polyline_length(p, closed=c) for p, c in curves]
    alive = [True] * len(curves)
    dropped = 0
    for k in sorted(range(len(curves)), key=lambda k: (lens[k], k)):
        p, c = curves[k]
        too_long = not any_length and lens[k] >= tn.spur_max_length * R
        if c or too_long or not len(covers[k]):
            continue
        if np.mean(count[covers[k]] >= 2) >= tn.spur_explained:
            alive[k] = False
            count[covers[k]] -= 1
            dropped += 1
    return [cv for cv, a in zip(curves, alive, strict=True) if a], dropped


def _guard(curves: list[Curve]) -> tuple[list[Curve], int]:
    """Drop curves until the set is simple and pairwise disjoint (last resort)."""
    import shapely

    def geom(p, c):
        if len(p) < (3 if c else 2):
            return None
        return shapely.LinearRing(p) if c else shapely.LineString(p)

    geoms = [geom(p, c) for p, c in curves]
    keep = [g is not None and g.is_valid and g.is_simple for g in geoms]
    dropped = keep.count(False)
    live = [k for k in range(len(curves)) if keep[k]]
    if len(live) > 1:
        tree = shapely.STRtree([geoms[k] for k in live])
        a, b = tree.query([geoms[k] for k in live], predicate="intersects")
        lens = [polyline_length(curves[k][0], closed=curves[k][1]) for k in live]
        for i, j in sorted(zip(a.tolist(), b.tolist(), strict=True)):
            if i >= j or not (keep[live[i]] and keep[live[j]]):
                continue
            drop = live[i] if lens[i] < lens[j] else live[j]
            keep[drop] = False
            dropped += 1
    return [cv for cv, k in zip(curves, keep, strict=True) if k], dropped


def check_manifold(contours: list[Contour]) -> list[str]:
    """Problems that keep a contour set from being a 1-manifold (empty when fine).

    Parameters
    ----------
    contours : list of Contour

    Returns
    -------
    list of str

    Examples
    --------
    >>> sq = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    >>> check_manifold([Contour(sq, closed=True)])
    []
    >>> bow = np.array([[0.0, 0], [1, 1], [1, 0], [0, 1]])
    >>> check_manifold([Contour(bow, closed=True)])
    ['contour 0 is not simple']
    """
    import shapely

    geoms = []
    bad = []
    for k, c in enumerate(contours):
        if c.closed and len(c.points) < 3:
            bad.append(f"contour {k} is closed with {len(c.points)} vertices")
            geoms.append(None)
            continue
        g = shapely.LinearRing(c.points) if c.closed else shapely.LineString(c.points)
        if not g.is_simple:
            bad.append(f"contour {k} is not simple")
        geoms.append(g)
    valid = [g for g in geoms if g is not None]
    idx = [k for k, g in enumerate(geoms) if g is not None]
    if len(valid) > 1:
        tree = shapely.STRtree(valid)
        a, b = tree.query(valid, predicate="intersects")
        for i, j in zip(a.tolist(), b.tolist(), strict=True):
            if i < j:
                bad.append(f"contours {idx[i]} and {idx[j]} intersect")
    return bad

"""The whole integration of one slice.

:func:`integrate` runs the stages in order (M fragment vertices, C corners):

1. **Join** (:func:`~ellipca_cli.topology.join.join_fragments`, Fig. 4(c)).
2. **Stretches traced twice** (:func:`~ellipca_cli.topology.cleanup.drop_redundant`),
   after which the trimmed pieces are joined again.
3. **Early closure** (:func:`~ellipca_cli.topology.closure.close_curves`, not forced):
   ends the sample plainly continues are bridged, so that a self-crossing loop is
   whole when its crossings are split.
4. **Crossings** (:func:`~ellipca_cli.topology.crossings.resolve_crossings`, Fig. 4(d)).
5. **Spurs** (:func:`~ellipca_cli.topology.cleanup._drop_spurs`): open pieces whose
   points other curves already explain.
6. **Closure** (:func:`~ellipca_cli.topology.closure.close_curves`): free ends are
   paired (greedily, cheapest first) and bridged (corner, smooth or straight) where
   the sample supports the bridge; with ``closed=True`` every curve must close, and
   one that cannot is reported with where and why.
   With ``closed=True``, a curve left open as a sliver is the middle of a section or
   slot thinner than the band; it becomes that thin region
   (:func:`~ellipca_cli.topology.thicken.thicken_slivers`: added as material outside
   the contours, cut out as a slot inside them); a curve whose chord would cross a
   curve or itself is merged, with the region it bounds with its chord, into the
   material of the contours it runs beside
   (:func:`~ellipca_cli.topology.enclose.enclose_leftovers`); and a strip of material
   between two
   bridges of different contours that no point shows is cut out
   (:func:`~ellipca_cli.topology.mouths.open_mouths`: a slot's mouth). Then, with
   ``split=auto``, a ring touching itself (or another) where the tracer left a shallow
   crossing on the other strand is split there as that crossing
   (:func:`~ellipca_cli.topology.pinches.split_pinches`).
7. **Clean-up**: open curves shorter than ``min_open_length`` R and closed curves with a
   perimeter under ``min_closed_length`` R are dropped (counted in the stats with the
   points they covered); rounded corners are sharpened
   (:func:`~ellipca_cli.topology.corners.sharpen_corners`, O(C M log M)); compact
   clusters too small to trace get their fitted loop
   (:func:`~ellipca_cli.topology.sections.fit_small_sections`), and so do traced rings
   as small beside another section, where it fits better
   (:func:`~ellipca_cli.topology.sections.refit_small_rings`); then the final guard.
8. **Orientation and nesting** by even-odd depth (:func:`ellipca_cli.contour.nest`).

With ``closed=True``, when curves stay open and some open joined curve crosses a closed
one, stages 3–8 run again without the open curves that cross closed ones (a second
trace down a wide stretch of a loop's band, split with the loop into one open curve,
can otherwise lose the loop); the second result is kept when it leaves fewer curves
open and no fewer closed (``crossers_dropped`` in the stats).

Every stage but the corners is O(M log M) (the crossing flips re-walk the arc graph
once per flip). The per-slice entry points (trace, integrate, refine) are in
:mod:`ellipca_cli.reconstruction`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..contour import Contour, nest, polyline_length, signed_area
from ..errors import InvariantError
from ..geometry import near_curves
from ..params import SplitMode, TopologyParams, is_strict
from .cleanup import _drop_spurs, _guard, check_manifold, drop_redundant
from .closure import OpenEnd, close_curves
from .corners import sharpen_corners
from .crossings import Crossing, find_crossings, resolve_crossings
from .curves import Curve, _drop_close_duplicates
from .enclose import enclose_leftovers
from .join import join_fragments
from .mouths import open_mouths
from .pinches import split_pinches
from .sections import fit_small_sections, refit_small_rings
from .tees import join_tees
from .thicken import thicken_slivers

__all__ = ["IntegrationResult", "integrate"]


@dataclass(frozen=True, eq=False)
class IntegrationResult:
    """Contours of one slice and the integration statistics.

    Attributes
    ----------
    contours : list of Contour
    crossings : list of Crossing
        Every crossing that was split, where, and by which rule.
    stats : dict
        Counts of each stage (see :func:`integrate`).
    unclosed : list of OpenEnd
        Curves left open although closure was requested, with their ends and why.
    fitted : tuple of int
        Indices of the contours that are small sections fitted whole to their points
        (not traced): refinement leaves them as they are.
    """

    contours: list[Contour]
    crossings: list[Crossing]
    stats: dict = field(default_factory=dict)
    unclosed: list[OpenEnd] = field(default_factory=list)
    fitted: tuple[int, ...] = ()


def integrate(
    fragments: list[np.ndarray],
    *,
    radius: float,
    band: float,
    params: TopologyParams | None = None,
    reference: object | None = None,
    points: np.ndarray | None = None,
    delta: float | None = None,
    noise: float | None = None,
) -> IntegrationResult:
    """Turn traced fragments into pairwise disjoint simple contours (a 1-manifold).

    Parameters
    ----------
    fragments : list of ndarray of shape (M, 2)
    radius : float
        Support radius R of the tracer (input units): the unit of every threshold.
    band : float
        Half-width of the noise band (input units): redundancy tolerance.
    params : TopologyParams, optional
    reference : shapely geometry, optional
        Material region of the neighbouring slices for ``split=auto``.
    points : ndarray of shape (N, 2), optional
        The slice's points: bridges must be supported by them, small clusters of them
        get an ellipse, and dropped pieces are counted by the points they covered.
    delta, noise : float, optional
        Sampling interval δ and noise half-width of the slice (input units); default
        R/5 and band/2.

    Returns
    -------
    IntegrationResult

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    >>> ring = np.column_stack([np.cos(t), np.sin(t)]) * 10
    >>> res = integrate([ring[:25], ring[24:]], radius=1.0, band=0.5)
    >>> [(c.closed, c.depth) for c in res.contours]
    [(True, 0)]
    """
    prm = params or TopologyParams()
    R = float(radius)
    curves = join_fragments(fragments, R, prm)
    n_joined = len(curves)
    curves, n_redundant = drop_redundant(curves, max(0.5 * band, 0.25 * R), R)
    if n_redundant:
        # trimmed pieces may now meet end to end
        closed_first = [p for p, c in curves if c]
        rejoined = join_fragments([p for p, c in curves if not c], R, prm)
        curves = [(p, True) for p in closed_first] + rejoined
    counts = {
        "fragments": len(fragments),
        "joined_curves": n_joined,
        "redundant_dropped": n_redundant,
        "crossers_dropped": 0,
    }
    kw = dict(points=points, R=R, band=band, prm=prm, reference=reference, delta=delta, noise=noise)
    res = _finish(curves, counts=counts, **kw)
    if prm.closed and any(not c.closed for c in res.contours):
        # a closed loop the tracer found whole can be opened by an open piece that
        # crosses it (a second trace down a wide stretch of its band), split with it at
        # the crossings into one open curve: without the pieces that cross closed
        # loops, the slice may close; that is kept when it leaves fewer curves open
        # and no fewer closed
        crossers = _open_crossing_closed(curves)
        if crossers:
            alt = _finish(
                [cv for k, cv in enumerate(curves) if k not in crossers],
                counts={**counts, "crossers_dropped": len(crossers)},
                **kw,
            )
            n_open = [sum(not c.closed for c in r.contours) for r in (res, alt)]
            n_closed = [sum(c.closed for c in r.contours) for r in (res, alt)]
            if n_open[1] < n_open[0] and n_closed[1] >= n_closed[0]:
                res = alt
    return res


def _open_crossing_closed(curves: list[Curve]) -> set[int]:
    """Return the indices of the open curves that cross a closed one."""
    hits = find_crossings(curves)
    out: set[int] = set()
    for a, _, _, b, _, _ in hits.tolist():
        a, b = int(a), int(b)
        if a != b and curves[a][1] != curves[b][1]:
            out.add(b if curves[a][1] else a)
    return out


def _finish(
    curves: list[Curve],
    *,
    counts: dict,
    points: np.ndarray | None,
    R: float,
    band: float,
    prm: TopologyParams,
    reference: object | None,
    delta: float | None,
    noise: float | None,
) -> IntegrationResult:
    """Integrate the joined curves from the early closure on (stages 3 to 8)."""
    pts = (
        np.zeros((0, 2)) if points is None else np.asarray(points, dtype=np.float64).reshape(-1, 2)
    )

    # ends the sample plainly continues are bridged before the crossings are split, so
    # that a self-crossing loop is whole when its crossings are (a ring must not pass
    # through one node twice: see resolve_crossings)
    def close(curves: list[Curve], closed: bool):
        return close_curves(
            curves,
            pts,
            radius=R,
            band=band,
            delta=delta if delta is not None else 0.2 * R,
            closed=closed,
            tuning=prm.tuning,
        )

    # the walls of a slot end on the edge the tracer ran across its mouth
    curves, n_tee = join_tees(curves, pts, radius=R, band=band, tuning=prm.tuning)
    early = close(curves, False)
    curves = early.curves
    curves, crossings = resolve_crossings(
        curves, split=prm.split, R=R, reference=reference, tuning=prm.tuning
    )
    n_spur = 0
    if len(pts):
        curves, n_spur = _drop_spurs(curves, pts, band, R, prm.tuning)
    closure = close(curves, prm.closed)
    curves = closure.curves
    if prm.closed and len(pts) and any(not c for _, c in curves):
        # what stays open beside closed sections and explains no point of its own is a
        # second trace of them (across nearly touching loops): it goes
        curves, n_extra = _drop_spurs(curves, pts, band, R, prm.tuning, any_length=True)
        n_spur += n_extra
    n_thin = 0
    if prm.closed and len(pts) and closure.unclosed:
        # an open sliver is the middle of a section or slot thinner than the band
        curves, n_thin = thicken_slivers(
            curves,
            pts,
            closure.unclosed,
            band=band,
            noise=0.5 * band if noise is None else noise,
            delta=delta if delta is not None else 0.2 * R,
            tuning=prm.tuning,
        )
    n_enclosed = 0
    if prm.closed and closure.unclosed:
        # a curve whose chord crosses a curve or itself bounds a region with it
        curves, n_enclosed = enclose_leftovers(
            curves,
            closure.unclosed,
            band=band,
            delta=delta if delta is not None else 0.2 * R,
            tuning=prm.tuning,
        )
    n_mouth = 0
    if prm.closed and len(pts):
        # a slot traced across its mouth and closed off as a hole opens again
        curves, n_mouth = open_mouths(
            curves,
            pts,
            radius=R,
            band=band,
            delta=delta if delta is not None else 0.2 * R,
            tuning=prm.tuning,
        )
    # crossings the tracer passed by switching strands: one ring pinched at each (a
    # rule the user asked for, left or right, is kept as it is)
    n_pinch = 0
    if prm.split is SplitMode.AUTO:
        curves, n_pinch = split_pinches(
            curves,
            radius=R,
            band=band,
            tuning=prm.tuning,
            # a shallow crossing resolved as a bounce may be a crossing after all
            resolved=np.array([x.point for x in crossings if x.reason != "bounce"]).reshape(-1, 2),
        )
    kept: list[Curve] = []
    dropped_len: list[np.ndarray] = []
    for p, c in curves:
        p = _drop_close_duplicates(p, closed=c)
        length = polyline_length(p, closed=c)
        if c and (len(p) < 3 or length < prm.min_closed_length * R or abs(signed_area(p)) == 0):
            dropped_len.append(p)
            continue
        if not c and (len(p) < 2 or length < prm.min_open_length * R):
            dropped_len.append(p)
            continue
        kept.append((p, c))
    n_small = n_corner = 0
    if len(pts):
        kept, n_corner = sharpen_corners(kept, pts, radius=R, band=band, tuning=prm.tuning)
        before = {id(p) for p, _ in kept}
        scale = {
            "radius": R,
            "noise": 0.5 * band if noise is None else noise,
            "band": band,
            "tuning": prm.tuning,
        }
        kept, n_small = fit_small_sections(kept, pts, **scale)
        # a traced ring too small for the support, beside another curve, fitted whole
        kept, n_refit = refit_small_rings(
            kept,
            pts,
            fitted={k for k, (p, _) in enumerate(kept) if id(p) not in before},
            pins=np.array([x.point for x in crossings]).reshape(-1, 2),
            **scale,
        )
        n_small += n_refit
    else:
        before = {id(p) for p, _ in kept}
    kept, n_guard = _guard(kept)
    closed = [p for p, c in kept if c]
    opened = [p for p, c in kept if not c]
    contours = nest(closed, open_curves=opened)
    # the small sections fitted whole (an ellipse, a circle), found again after nesting
    # by their lexicographically least vertex (kept by any rotation or reversal)
    fits = {_least(p) for p, c in kept if c and id(p) not in before}
    fitted = tuple(k for k, c in enumerate(contours) if c.closed and _least(c.points) in fits)
    # what stays open in the output (a too-short or sliver curve the clean-up dropped
    # is not reported: it is not there)
    ends = {(tuple(p[0]), tuple(p[-1])) for p in opened}
    unclosed = [u for u in closure.unclosed if (u.start, u.end) in ends]
    covered = 0
    if points is not None and dropped_len and len(points):
        covered = int(
            near_curves(
                points, [(p, False) for p in dropped_len], within=max(band, 0.25 * R), step=0.25 * R
            ).sum()
        )
    stats = {
        **counts,
        "crossings_split": len(crossings),
        "pinches_split": n_pinch,
        "gaps_closed": sum(closure.kinds.values()) + sum(early.kinds.values()),
        "bridges": {k: closure.kinds[k] + early.kinds[k] for k in closure.kinds},
        "spurs_dropped": n_spur,
        "thin_thickened": n_thin,
        "curves_enclosed": n_enclosed,
        "mouths_opened": n_mouth,
        "tees_joined": n_tee,
        "small_sections": n_small,
        "corners_sharpened": n_corner,
        "unclosed": len(unclosed),
        "forced_closed": 0,  # set by the last resort (reconstruction._force_closed)
        "short_dropped": len(dropped_len),
        "short_dropped_points": covered,
        "guard_dropped": n_guard,
        "contours_closed": len(closed),
        "contours_open": len(opened),
    }
    if is_strict():
        problems = check_manifold(contours)
        if problems:
            raise InvariantError("integration produced a non-manifold: " + "; ".join(problems))
    return IntegrationResult(contours, crossings, stats, unclosed, fitted)


def _least(p: np.ndarray) -> tuple[float, float]:
    """Lexicographically least vertex of a ring."""
    k = np.lexsort((p[:, 1], p[:, 0]))[0]
    return float(p[k, 0]), float(p[k, 1])

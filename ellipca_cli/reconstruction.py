"""The per-slice entry points: trace a slice (Algorithm 1), integrate it, refine it.

:func:`reconstruct_slice` runs the three stages on one slice's sample and keeps every
intermediate result (:class:`SliceResult`); :func:`reconstruct` returns only the
contours. This module sits to the right of both :mod:`ellipca_cli.topology` (the
integration) and :mod:`ellipca_cli.refine` (the refinement runs on the integration's
output), so that neither of those imports the other. (Not named ``reconstruct.py``:
the package exports the function :func:`reconstruct`, which a submodule of that name
would shadow.)
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from .contour import Contour
from .errors import NoCurveWarning
from .params import TopologyParams, TraceParams, Tuning, split_kwargs
from .refine import RefineResult, refine_contours
from .topology.integrate import IntegrationResult, _least, integrate
from .trace import TraceResult, trace, validate_points

__all__ = ["SliceResult", "reconstruct", "reconstruct_slice"]

# fewer points than this cannot make a curve (two points make a segment, not a curve)
_MIN_CURVE_POINTS = 3


@dataclass(frozen=True, eq=False)
class SliceResult:
    """Everything known about one reconstructed slice.

    Attributes
    ----------
    contours : list of Contour
    trace : TraceResult
        Fragments (with the support used at every vertex) and tracer statistics.
    integration : IntegrationResult
    refinement : RefineResult or None
        What the refinement did (None when it was off); ``contours`` are its output.
    coarse : float
        δ of this trace over the slice's estimate: 1, or the factor of
        ``Tuning.coarse_factors`` whose trace closed every curve (closed mode).
    """

    contours: list[Contour]
    trace: TraceResult
    integration: IntegrationResult
    refinement: RefineResult | None = None
    coarse: float = 1.0

    @property
    def stats(self) -> dict:
        """Tracer and integration statistics merged, plus the scale of the trace kept.

        ``delta``, ``noise`` and ``radius`` are that trace's: with ``coarse`` > 1 (a
        coarser trace closed every curve) ``delta`` is ``coarse`` × the estimate.
        """
        s = dict(self.trace.stats)
        s.update(self.integration.stats)
        sc = self.trace.scale
        s.update(
            delta=sc.delta,
            noise=sc.noise,
            radius=sc.radius,
            lower_bound=self.trace.lower_bound,
            coarse=self.coarse,
        )
        if self.refinement is not None:
            s.update(
                refine_mean_displacement=self.refinement.mean_displacement,
                refine_moved=self.refinement.moved,
                refine_kept=self.refinement.kept,
                refine_vertices_in=self.refinement.vertices_in,
                refine_vertices_out=self.refinement.vertices_out,
            )
        return s


def reconstruct_slice(
    points: np.ndarray,
    *,
    reference: object | None = None,
    trace_params: TraceParams | None = None,
    topology_params: TopologyParams | None = None,
    trace_result: TraceResult | None = None,
) -> SliceResult:
    """Trace and integrate one slice, keeping every intermediate result.

    In closed mode, when a curve is left open (or no curve is found) and neither δ nor
    the support radius was given, the slice is traced again at the coarser scales of
    ``Tuning.coarse_factors`` and the first trace whose curves all close is kept
    (``SliceResult.coarse`` says which; the trace's scale is then the coarse one).
    What is still open then is closed by force where it nearly comes round
    (:func:`~ellipca_cli.topology.closure.force_close`), and reported: its
    ``OpenEnd`` in ``integration.unclosed`` is marked ``forced``.

    Parameters
    ----------
    points : ndarray of shape (N, 2)
    reference : shapely geometry, optional
        Material region of neighbouring slices, for ``split=auto``.
    trace_params, topology_params : optional
    trace_result : TraceResult, optional
        Reuse fragments already traced (the pipeline's second, neighbour-aware pass).

    Returns
    -------
    SliceResult
    """
    gp = topology_params or TopologyParams()
    pts = validate_points(points)
    tr = trace_result if trace_result is not None else trace(points, params=trace_params)
    ig = _integrate(pts, tr, gp, reference)
    tp = trace_params or TraceParams()
    coarse = 1.0
    if (
        gp.closed
        and trace_result is None
        and tp.delta is None
        and tp.radius is None
        and (not ig.contours or any(not c.closed for c in ig.contours))
    ):
        # closed mode with a curve left open (or none at all), δ estimated: try
        # coarser scales (Tuning.coarse_factors says why), keep the first whose curves
        # all close, and stop where the support outgrows the slice or a section must
        # be fitted whole
        diameter = float(np.hypot(*np.ptp(pts, axis=0)))
        for f in gp.tuning.coarse_factors:
            tr2 = trace(points, params=replace(tp, delta=f * tr.scale.delta))
            if tr2.scale.radius > gp.tuning.coarse_max_radius * diameter:
                break
            ig2 = _integrate(pts, tr2, gp, reference)
            if _new_blobs(ig2, ig):
                # a cluster the first trace did not close, too small for the coarse
                # support: the scale has outgrown the curves, and coarser ones only
                # see blobs
                break
            if ig2.contours and all(c.closed for c in ig2.contours):
                tr, ig, coarse = tr2, ig2, f
                break
    if gp.closed and any(not c.closed for c in ig.contours):
        # the last resort: what still cannot close (at any scale tried) is closed by
        # force where it nearly comes round, and reported
        ig = _force_closed(ig, tr, gp.tuning)
    if gp.closed and len(pts) and not any(c.closed for c in ig.contours):
        # too sparse for any support (a few vertices a section): a loop per cluster
        ig = _sparse_sections(ig, pts, gp.tuning)
    if not gp.refine:
        return SliceResult(ig.contours, tr, ig, coarse=coarse)
    sc = tr.scale
    rf = refine_contours(
        ig.contours,
        pts,
        radius=sc.radius,
        band=max(2.0 * sc.noise, sc.delta),
        fixed=ig.fitted,
        pins=[x.point for x in ig.crossings],
        tuning=gp.tuning,
    )
    return SliceResult(rf.contours, tr, ig, rf, coarse=coarse)


def _force_closed(ig: IntegrationResult, tr: TraceResult, tuning: Tuning) -> IntegrationResult:
    """Close the open curves of a slice that must close by force (``force_close``).

    Each curve closed this way keeps its :class:`~ellipca_cli.topology.OpenEnd` in
    ``unclosed``, marked ``forced``, so the report says where and why; the contours are
    nested again, and the small sections fitted whole are found again by their
    lexicographically least vertex.
    """
    from .topology.closure import OpenEnd, force_close

    sc = tr.scale
    curves = [(c.points, c.closed) for c in ig.contours]
    curves, forced = force_close(
        curves, radius=sc.radius, band=max(2.0 * sc.noise, sc.delta), tuning=tuning
    )
    if not forced:
        return ig

    def ends_of(p: np.ndarray) -> tuple:
        return (float(p[0, 0]), float(p[0, 1])), (float(p[-1, 0]), float(p[-1, 1]))

    ends = {ends_of(ig.contours[k].points) for k in forced}
    unclosed = [replace(u, forced=True) if (u.start, u.end) in ends else u for u in ig.unclosed]
    # a forced curve the closure did not report (its ends changed after it) is reported
    known = {(u.start, u.end) for u in ig.unclosed}
    unclosed += [OpenEnd(a, b, "open", forced=True) for a, b in sorted(ends - known)]

    fits = {_least(ig.contours[k].points) for k in ig.fitted}
    out = _renested(ig, curves, fits, forced_closed=len(forced))
    return replace(out, unclosed=unclosed)


def _renested(ig: IntegrationResult, curves: list, fits: set, **counts: int) -> IntegrationResult:
    """``ig`` with ``curves`` nested again as its contours, ``counts`` added to its stats.

    The small sections fitted whole are found again by their lexicographically least
    vertex (``fits``: those of the ones fitted).
    """
    from .contour import nest

    contours = nest([p for p, c in curves if c], open_curves=[p for p, c in curves if not c])
    fitted = tuple(k for k, c in enumerate(contours) if c.closed and _least(c.points) in fits)
    stats = {
        **ig.stats,
        **counts,
        "contours_closed": sum(c.closed for c in contours),
        "contours_open": sum(not c.closed for c in contours),
    }
    return replace(ig, contours=contours, stats=stats, fitted=fitted)


def _sparse_sections(ig: IntegrationResult, pts: np.ndarray, tuning: Tuning) -> IntegrationResult:
    """Give a slice that closed nothing a loop per cluster of its points (last resort).

    :func:`~ellipca_cli.topology.sections.fit_sparse_sections`; the loops are fitted
    sections (``fitted``: refinement leaves them), counted in ``sparse_sections``.
    """
    from .topology.sections import fit_sparse_sections

    curves = [(c.points, c.closed) for c in ig.contours]
    curves, added = fit_sparse_sections(curves, pts, tuning=tuning)
    if not added:
        return ig
    # the slice closed nothing before: every closed curve is one of the loops
    return _renested(ig, curves, {_least(p) for p, c in curves if c}, sparse_sections=added)


def _new_blobs(coarse: IntegrationResult, fine: IntegrationResult) -> bool:
    """Whether the coarse integration fitted a section whole where the fine closed none.

    A small section fitted at both scales (a pin hole, a boss) is the sample's own; one
    fitted only at the coarse scale, over no closed contour of the fine trace, is a
    stretch of curve the coarse support swallowed.
    """
    import shapely

    from .geometry import filled

    if not coarse.fitted:
        return False
    known = [filled(c.points) for c in fine.contours if c.closed and len(c.points) >= 3]
    for k in coarse.fitted:
        blob = filled(coarse.contours[k].points)
        if not any(shapely.intersects(blob, g) for g in known):
            return True
    return False


def _integrate(
    pts: np.ndarray, tr: TraceResult, gp: TopologyParams, reference: object | None
) -> IntegrationResult:
    """Integrate one trace's fragments at the trace's own scale."""
    sc = tr.scale
    return integrate(
        [f.points for f in tr.fragments],
        radius=sc.radius,
        band=max(2.0 * sc.noise, sc.delta),
        params=gp,
        reference=reference,
        points=pts,
        delta=sc.delta,
        noise=sc.noise,
    )


def reconstruct(points: np.ndarray, **params: object) -> list[Contour]:
    """Reconstruct the curves of one noisy planar slice sample as a 1-manifold.

    Parameters
    ----------
    points : ndarray of shape (N, 2), or (N, 3) with a constant z
        Unorganised noisy sample (any order) of one slice, in input units.
    **params
        Fields of :class:`~ellipca_cli.params.TraceParams` and
        :class:`~ellipca_cli.params.TopologyParams` (``radius``, ``split``, ...), each
        with an automatic default.

    Returns
    -------
    list of Contour
        Simple, pairwise disjoint curves; closed ones oriented by nesting depth. Empty
        (with a :class:`NoCurveWarning` saying why) when no curve could be traced, e.g.
        from fewer than 3 points.

    Raises
    ------
    InputError
        For malformed points (not (N, 2), or (N, 3) with a constant z) or an unknown
        or invalid parameter.

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    >>> rings = [np.column_stack([np.cos(t), np.sin(t)]) * r for r in (60.0, 30.0)]
    >>> cs = reconstruct(np.vstack(rings))
    >>> [(c.closed, c.depth, c.area > 0) for c in cs]
    [(True, 0, True), (True, 1, False)]
    """
    tp, gp = split_kwargs(dict(params))
    res = reconstruct_slice(points, trace_params=tp, topology_params=gp)
    if not res.contours:
        n = res.stats.get("n_points", 0)
        why = (
            f"{n} points are too few to trace: a curve needs at least {_MIN_CURVE_POINTS}"
            if n < _MIN_CURVE_POINTS
            else f"no support of radius {res.stats['radius']:.4g} found a clear tangent in "
            f"{n} points ({res.stats['seeds']} seeds)"
        )
        warnings.warn(f"reconstruct: no curve: {why}", NoCurveWarning, stacklevel=2)
    return res.contours

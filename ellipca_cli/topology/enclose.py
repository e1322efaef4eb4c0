"""Curves no chord can close: merged into the region they bound (closed mode, last resort).

In a stack of closed sections every curve is a stretch of some section's boundary. The
closure (:func:`~ellipca_cli.topology.closure.close_curves`) closes a curve whose ends
found no partner by the chord between them, but only where the ring is simple and the
chord crosses nothing; slivers go to :mod:`~ellipca_cli.topology.thicken`. What is left
has a chord that crosses another curve (``crosses``) or the curve itself
(``not_simple``). Met on real sampling as:

- a second trace of part of a closed contour that cut a corner, running round the
  corner the contour missed (its chord crosses that contour);
- one side of a loop traced past where it began, hooking round it;
- the only curve of a sparse slice, which curls past its own start.

Each of them bounds, together with its chord, the region the curve delimits: the
curve closed by its chord, taken as a polygon with even-odd filling (shapely's
``make_valid`` splits a self-crossing ring into its lobes). That region is merged into
the slice's material, the region of its closed contours: added where the curve runs
outside that material (it traced material the closed contours missed), cut out where
it runs inside (it traced a hole's boundary). The curve then goes: the merged region's
rings replace it and the contours the region changed.

A curve is merged only where the sample does not say otherwise:

- the region must be wider than the noise band on average (area over length), else the
  curve is a stretch traced there and back, and stays open;
- it may change only the contours the curve itself comes within
  ``enclose_reach`` noise bands of: a chord across another body never joins it to
  this one;
- the boundary it makes must be the sample's: no more than ``max_gap`` sampling
  intervals of the new material's boundary may lie beyond the noise band of the curve
  and of the old contours (the chord runs through material, or across a gap the
  closure would bridge anyway). A zig-zag's chord, running through empty space, cuts
  no lobes out of it.

Curves it merges are counted in the integration's ``curves_enclosed``; those it refuses
stay open and reported, with their ends and reason. O(M log M) in the vertices of the
contours involved (shapely's overlay), run only when such a curve is left.
"""

from __future__ import annotations

import numpy as np

from ..contour import polyline_length
from ..geometry import even_odd_region, polygonal
from ..params import Tuning
from .closure import OpenEnd
from .curves import Curve, replace_by_region

__all__ = ["enclose_leftovers"]

#: the closure's reasons whose curves are merged here (slivers are thickened; a curve
#: too short to be a section bounds nothing)
REASONS = ("crosses", "not_simple")


def enclose_leftovers(
    curves: list[Curve],
    unclosed: list[OpenEnd],
    *,
    band: float,
    delta: float,
    tuning: Tuning | None = None,
) -> tuple[list[Curve], int]:
    """Merge the open curves no chord could close into the region they bound.

    Parameters
    ----------
    curves : list of (ndarray of shape (M, 2), bool)
        Simple, pairwise disjoint curves and their closed flags (after the closure).
    unclosed : list of OpenEnd
        The closure's report: curves with reason ``crosses`` or ``not_simple`` are
        merged.
    band : float
        Half-width of the noise band (input units).
    delta : float
        Sampling interval of the slice (input units).
    tuning : Tuning, optional

    Returns
    -------
    curves : list of (ndarray, bool)
        The curves, each merged curve gone and the closed curves its region changed
        replaced by the new region's rings.
    count : int
        How many curves were merged.

    Examples
    --------
    A square whose contour cut one corner, and a second trace that went round the
    corner but whose chord crosses the contour: the corner comes back.

    >>> cut = np.array([[0.0, 0], [10, 0], [10, 8], [8, 10], [0, 10]])
    >>> corner = np.array([[10.5, 6], [10, 10], [6, 10.5]])
    >>> end = OpenEnd((10.5, 6.0), (6.0, 10.5), "crosses")
    >>> out, n = enclose_leftovers([(cut, True), (corner, False)], [end], band=0.5,
    ...                            delta=0.5)
    >>> import shapely
    >>> n, [c for _, c in out], round(shapely.Polygon(out[0][0]).area, 1)
    (1, [True], 101.8)
    """
    import shapely

    tn = tuning or Tuning()
    ends = {(u.start, u.end) for u in unclosed if u.reason in REASONS}
    targets = [
        k
        for k, (p, c) in enumerate(curves)
        if not c and len(p) >= 3 and ((tuple(p[0]), tuple(p[-1])) in ends)
    ]
    if not targets:
        return curves, 0
    # longest first: the most evidence settles the material the shorter ones see
    targets.sort(key=lambda k: (-polyline_length(curves[k][0], closed=False), k))
    rings = [p for p, c in curves if c and len(p) >= 3]
    material = even_odd_region(rings) if rings else shapely.Polygon()
    near = tn.enclose_reach * band
    touched = []
    done: set[int] = set()
    for k in targets:
        p = curves[k][0]
        line = shapely.LineString(p)
        region = shapely.make_valid(shapely.Polygon(p))
        region = _wide(region, band)
        if region.is_empty or region.area < band * line.length:
            continue  # thinner than the band: a stretch traced there and back
        # the material the region would change must be the curve's own: parts of the
        # material it overlaps lie within reach of the curve
        hit = [g for g in shapely.get_parts(material) if g.intersects(region)]
        if any(g.distance(line) > near for g in hit):
            continue
        verts = shapely.points(p)
        inside = not material.is_empty and np.count_nonzero(
            shapely.contains(material, verts)
        ) > 0.5 * len(p)
        merged = polygonal((shapely.difference if inside else shapely.union)(material, region))
        # the new boundary beyond the band of the curve and the old contours is the
        # chord's own: it must be short
        known = shapely.union(line, material.boundary).buffer(band, quad_segs=4)
        if shapely.difference(merged.boundary, known).length > tn.max_gap * delta:
            continue
        material = merged
        touched.append(region)
        done.add(k)
    if not done:
        return curves, 0
    return replace_by_region(curves, material, shapely.union_all(touched), drop=done), len(done)


def _wide(region, band: float):
    """Keep the lobes and holes of a polygonal region that are a noise band wide or more.

    A lobe or hole thinner than the band (mean width 2A/L) is a stretch doubled where a
    curve's ends run past each other, not a part of the region: lobes go, holes fill.
    """
    import shapely

    def wide(ring) -> bool:
        g = shapely.Polygon(ring)
        return 2.0 * g.area > band * g.length

    keep = []
    for g in shapely.get_parts(region):
        if g.geom_type == "Polygon" and wide(g.exterior):
            keep.append(shapely.Polygon(g.exterior, [h for h in g.interiors if wide(h)]))
    return shapely.union_all(keep) if keep else shapely.Polygon()

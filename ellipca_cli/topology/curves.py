"""The integration's working curve type and the small helpers every stage uses.

A working curve is a pair ``(vertices, closed)``: vertices an (M, 2) float64 array, and
a closed curve does not repeat its first vertex. The stages (join, clean-up, crossings)
pass lists of them to each other; the last stage turns them into
:class:`~ellipca_cli.contour.Contour` objects.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Curve"]

Curve = tuple[np.ndarray, bool]  # (vertices (M, 2), closed)


def _unit(v: np.ndarray) -> np.ndarray:
    """Return ``v`` scaled to unit length (the x axis for a zero vector)."""
    n = float(np.hypot(v[0], v[1]))
    return v / n if n > 0 else np.array([1.0, 0.0])


def _drop_close_duplicates(p: np.ndarray, *, closed: bool) -> np.ndarray:
    """Drop vertices within 10⁻⁶ of the median segment length of their predecessor."""
    if len(p) < 2:
        return p
    q = np.vstack([p, p[:1]]) if closed else p
    seg = np.hypot(*np.diff(q, axis=0).T)
    scale = max(float(np.median(seg)), 1e-300)
    keep = np.ones(len(p), dtype=bool)
    keep[1:] = seg[: len(p) - 1] > 1e-6 * scale
    if closed and len(p) > 1 and seg[-1] <= 1e-6 * scale:
        keep[-1] = False
    return p[keep]


def replace_by_region(
    curves: list[Curve], region, touched, *, drop: set[int] = frozenset()
) -> list[Curve]:
    """Replace the closed curves an edit touched by the edited region's rings.

    ``region`` is the slice's material after an edit (shapely), ``touched`` the area the
    edit changed (shapely): closed curves that meet it are replaced by the rings of
    ``region`` that meet it; the others, and every open curve but those in ``drop``,
    stay as they were (same arrays).
    """
    import shapely

    out: list[Curve] = []
    for k, (p, c) in enumerate(curves):
        if k in drop:
            continue
        if c and len(p) >= 3 and shapely.LinearRing(p).intersects(touched):
            continue  # replaced by the region's ring through it
        out.append((p, c))
    for poly in shapely.get_parts(region):
        if poly.geom_type != "Polygon" or poly.is_empty:
            continue
        for ring in [poly.exterior, *poly.interiors]:
            if ring.intersects(touched):
                q = np.asarray(ring.coords)[:-1]
                if len(q) >= 3:
                    out.append((np.ascontiguousarray(q, dtype=np.float64), True))
    return out

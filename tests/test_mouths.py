"""A slot traced across its mouth and closed off as a hole opens again (closed mode)."""

import numpy as np
import shapely

from ellipca_cli.topology.mouths import open_mouths

T = np.linspace(0, 1, 81)[:, None]
SQUARE = np.array([[0.0, 0], [20, 0], [20, 20], [0, 20]])


def _edges(ring):
    return np.vstack(
        [ring[k] + T * (ring[(k + 1) % len(ring)] - ring[k]) for k in range(len(ring))]
    )


def _region(curves):
    geom = shapely.Polygon()
    for p, c in curves:
        assert c
        geom = shapely.symmetric_difference(geom, shapely.Polygon(p))
    return geom


def test_a_slot_closed_off_below_the_outline_opens_into_a_u():
    hole = np.array([[9.0, 8], [11, 8], [11, 18.5], [9, 18.5]])
    pts = _edges(SQUARE)
    pts = pts[~((pts[:, 1] == 20) & (pts[:, 0] > 8.5) & (pts[:, 0] < 11.5))]  # the mouth
    walls = [((9.0, 8), (9.0, 20)), ((11.0, 8), (11.0, 20)), ((9.0, 8), (11.0, 8))]
    pts = np.vstack([pts] + [np.add(a, T * np.subtract(b, a)) for a, b in walls])
    out, n = open_mouths([(SQUARE, True), (hole, True)], pts, radius=2.0, band=0.3, delta=0.25)
    assert n == 1 and len(out) == 1, "one U-shaped contour, no hole"
    reg = _region(out)
    assert not reg.contains(shapely.Point(10, 19.5)), "the mouth is open"
    assert reg.contains(shapely.Point(5, 19.5)) and reg.contains(shapely.Point(15, 19.5))
    assert abs(reg.area - (400 - 2 * 12)) <= 1.0, "the slot (2 × 12) is cut out, no more"


def test_two_rings_with_gaps_side_by_side_stay_apart():
    # an annulus whose outer and inner rings both have a gap of the sample at the same
    # place: the material between them holds no points, but it is material
    outer = SQUARE
    inner = np.array([[3.0, 3], [17, 3], [17, 17], [3, 17]])
    pts = np.vstack([_edges(outer), _edges(inner)])
    gap = (pts[:, 1] > 15) & (pts[:, 0] > 8) & (pts[:, 0] < 12)
    pts = pts[~gap]
    curves = [(outer, True), (inner, True)]
    out, n = open_mouths(curves, pts, radius=2.0, band=0.3, delta=0.25)
    assert n == 0 and out is curves


def test_contours_with_every_stretch_sampled_are_left_alone():
    inner = np.array([[9.0, 8], [11, 8], [11, 18.5], [9, 18.5]])
    pts = np.vstack([_edges(SQUARE), _edges(inner)])
    curves = [(SQUARE, True), (inner, True)]
    out, n = open_mouths(curves, pts, radius=2.0, band=0.3, delta=0.25)
    assert n == 0 and out is curves

"""Curves no chord can close are merged into the region they bound, where the sample says so."""

import itertools

import numpy as np
import shapely

from ellipca_cli.topology.closure import OpenEnd
from ellipca_cli.topology.enclose import enclose_leftovers

from .conftest import closed_region

BAND, DELTA = 0.5, 0.5

# a square whose contour cut its top-right corner off
CUT = np.array([[0.0, 0], [20, 0], [20, 14], [14, 20], [0, 20]])


def _end(p, reason):
    return OpenEnd(tuple(p[0]), tuple(p[-1]), reason)


def test_a_second_trace_round_a_cut_corner_gives_the_corner_back():
    # it starts inside the contour and ends on its far side: its chord crosses the cut
    corner = np.array([[19.0, 10], [20.2, 12], [20.2, 20.2], [12, 20.2], [10, 19]])
    out, n = enclose_leftovers(
        [(CUT, True), (corner, False)], [_end(corner, "crosses")], band=BAND, delta=DELTA
    )
    assert n == 1 and len(out) == 1
    reg = closed_region(out)
    assert reg.contains(shapely.Point(19.5, 19.5)), "the corner is material again"
    square = shapely.box(0, 0, 20, 20)
    assert reg.symmetric_difference(square).area < 0.05 * square.area


def test_a_contour_with_a_zero_width_spike_does_not_break_the_region_overlay():
    # a spike out and back along one edge fills to a polygon plus a line (a collection,
    # which has no boundary): the material must stay a region
    spiked = np.array([[0.0, 0], [10, 0], [10, -5], [10, 0], [20, 0], [20, 14], [14, 20], [0, 20]])
    corner = np.array([[19.0, 10], [20.2, 12], [20.2, 20.2], [12, 20.2], [10, 19]])
    out, n = enclose_leftovers(
        [(spiked, True), (corner, False)], [_end(corner, "crosses")], band=BAND, delta=DELTA
    )
    assert n == 1 and len(out) == 1
    assert closed_region(out).contains(shapely.Point(19.5, 19.5))


def test_a_loop_that_curls_past_its_start_closes_into_its_loop():
    # a circle traced a little more than once round: its chord crosses the curve
    t = np.linspace(0.0, 2 * np.pi + 0.6, 60)
    p = np.column_stack([10 * np.cos(t), 10 * np.sin(t)])
    p[-10:] *= 1.04  # the last stretch runs just outside the first
    out, n = enclose_leftovers([(p, False)], [_end(p, "not_simple")], band=BAND, delta=DELTA)
    assert n == 1 and len(out) == 1
    disk = shapely.Point(0, 0).buffer(10, quad_segs=32)
    assert closed_region(out).symmetric_difference(disk).area < 0.03 * disk.area


def test_a_hole_boundary_inside_the_material_is_cut_out():
    # a hole traced as one curve whose ends hook past each other, inside a big square
    big = np.array([[-30.0, -30], [30, -30], [30, 30], [-30, 30]])
    t = np.linspace(0.0, 2 * np.pi + 0.5, 50)
    hole = np.column_stack([8 * np.cos(t), 8 * np.sin(t)])
    hole[-8:] *= 0.96
    out, n = enclose_leftovers(
        [(big, True), (hole, False)], [_end(hole, "not_simple")], band=BAND, delta=DELTA
    )
    assert n == 1 and len(out) == 2
    reg = closed_region(out)
    assert not reg.contains(shapely.Point(0, 0)) and reg.contains(shapely.Point(20, 20))
    assert abs(reg.area - (60**2 - np.pi * 64)) < 0.03 * np.pi * 64


def test_a_chord_through_empty_space_cuts_no_lobes():
    # a zig-zag: its chord crosses it three times, 40 units through empty space
    zig = np.array([[0.0, 0], [10, 12], [20, -12], [30, 12], [40, 0]])
    legs = [np.linspace(a, b, 20, endpoint=False) for a, b in itertools.pairwise(zig)]
    zig = np.vstack([*legs, zig[-1:]])
    out, n = enclose_leftovers([(zig, False)], [_end(zig, "not_simple")], band=BAND, delta=DELTA)
    assert n == 0 and [c for _, c in out] == [False]


def test_a_region_overlapping_another_body_is_not_merged():
    # an arc beside square A whose chord region reaches over square B, far from the arc
    a = np.array([[0.0, 0], [10, 0], [10, 10], [0, 10]])
    b = np.array([[14.0, -30], [18, -30], [18, 40], [14, 40]])
    t = np.linspace(-0.5 * np.pi, 1.2 * np.pi, 40)
    arc = np.column_stack([11 + 12 * np.cos(t), 5 + 12 * np.sin(t)])
    curves = [(a, True), (b, True), (arc, False)]
    out, n = enclose_leftovers(curves, [_end(arc, "crosses")], band=BAND, delta=DELTA)
    assert n == 0 and len(out) == 3


def test_a_sliver_or_a_curve_not_reported_is_left_alone():
    line = np.array([[0.0, 0], [10, 0.1], [20, 0]])
    for reason in ("sliver", "too_short"):
        out, n = enclose_leftovers([(line, False)], [_end(line, reason)], band=BAND, delta=DELTA)
        assert n == 0 and out[0][0] is line
    # reported, but thinner than the band: a stretch traced there and back
    back = np.array([[0.0, 0], [10, 0.1], [20, 0], [10.0, -0.1], [0.1, 0.05]])
    out, n = enclose_leftovers([(back, False)], [_end(back, "not_simple")], band=BAND, delta=DELTA)
    assert n == 0

"""Thin features traced as one curve become the thin region they are the middle of (closed mode)."""

import numpy as np
import pytest
import shapely

from ellipca_cli.topology.closure import OpenEnd
from ellipca_cli.topology.thicken import thicken_slivers

from .conftest import closed_region

BAND, NOISE, DELTA = 0.5, 0.2, 0.5


def _rows(x0, x1, ys, n=41, rng=None):
    """Points in rows along x at heights ys (the two sides of a thin feature)."""
    rng = rng or np.random.default_rng(0)
    x = np.linspace(x0, x1, n)
    return np.vstack([np.column_stack([x, y + rng.uniform(-NOISE, NOISE, n)]) for y in ys])


def _sliver(p):
    return OpenEnd(tuple(p[0]), tuple(p[-1]), "sliver")


SQUARE = np.array([[0.0, 0], [20, 0], [20, 20], [0, 20]])


def test_a_thin_section_outside_the_material_becomes_a_loop_through_its_two_sides():
    mid = np.array([[25.0, 10], [35, 10]])
    pts = np.vstack([_rows(0, 20, [0, 20]), _rows(25, 35, [9.6, 10.4])])
    out, n = thicken_slivers(
        [(SQUARE, True), (mid, False)], pts, [_sliver(mid)], band=BAND, noise=NOISE, delta=DELTA
    )
    assert n == 1 and len(out) == 2
    leg = closed_region([c for c in out if not np.array_equal(c[0], SQUARE)])
    # the two sides lie 0.4 off the middle: the loop's edge runs through them
    side = _rows(25, 35, [9.6, 10.4])
    assert 0.35 <= shapely.contains_xy(leg, side[:, 0], side[:, 1]).mean() <= 0.65
    assert 0.8 - NOISE <= leg.area / 10.0 <= 0.8 + NOISE  # mean width: the sides' spacing
    assert any(np.array_equal(p, SQUARE) for p, _ in out), "the square is left as it was"


@pytest.mark.parametrize("seed", range(5))
def test_a_thin_section_is_as_wide_as_its_sides_whatever_the_slice_noise(seed):
    # disks across a thin section see its two sides as one band, so thin sections
    # inflate the slice's noise estimate (an ant's legs cut across: 2.4 times the
    # sides' spacing); the loop follows the sides, not that estimate
    rng = np.random.default_rng(seed)
    mid = np.array([[25.0, 10], [35, 10]])
    pts = np.vstack([_rows(0, 20, [0, 20], rng=rng), _rows(25, 35, [9.6, 10.4], rng=rng)])
    noise = 1.0
    out, n = thicken_slivers(
        [(SQUARE, True), (mid, False)],
        pts,
        [_sliver(mid)],
        band=2 * noise,
        noise=noise,
        delta=DELTA,
    )
    assert n == 1 and len(out) == 2
    leg = closed_region([c for c in out if not np.array_equal(c[0], SQUARE)])
    assert 0.8 - NOISE <= leg.area / 10.0 <= 0.8 + NOISE


@pytest.mark.parametrize("seed", range(5))
def test_a_thin_section_traced_down_one_side_still_spans_both(seed):
    # the trace ran along one side (the lower wall): the region reaches the other
    rng = np.random.default_rng(seed)
    mid = np.array([[25.0, 9.6], [35, 9.6]])
    pts = np.vstack([_rows(0, 20, [0, 20], rng=rng), _rows(25, 35, [9.6, 10.4], rng=rng)])
    out, n = thicken_slivers(
        [(SQUARE, True), (mid, False)], pts, [_sliver(mid)], band=BAND, noise=NOISE, delta=DELTA
    )
    assert n == 1 and len(out) == 2
    leg = closed_region([c for c in out if not np.array_equal(c[0], SQUARE)])
    # each edge within the noise of its wall
    strip = shapely.box(25, 9.6, 35, 10.4)
    assert leg.difference(strip.buffer(NOISE)).area <= 0.05 * strip.area
    assert strip.buffer(-NOISE).difference(leg).area <= 0.05 * strip.area


def test_a_thin_section_touching_a_contour_is_joined_to_it():
    mid = np.array([[19.6, 10], [30, 10]])
    pts = np.vstack([_rows(0, 20, [0, 20]), _rows(20, 30, [9.6, 10.4])])
    out, n = thicken_slivers(
        [(SQUARE, True), (mid, False)], pts, [_sliver(mid)], band=BAND, noise=NOISE, delta=DELTA
    )
    assert n == 1 and len(out) == 1, "one body: the square with its leg"
    reg = closed_region(out)
    assert reg.contains(shapely.Point(27, 10)) and reg.contains(shapely.Point(10, 10))


def test_a_slot_inside_the_material_is_cut_out_and_opened_through_the_boundary():
    # a slot 1 wide from the top edge down to y = 8: its walls traced as one middle line
    mid = np.array([[10.0, 19.5], [10, 8]])
    walls = np.vstack([_rows(8, 19.5, [9.5, 10.5])[:, ::-1]])
    pts = np.vstack([_rows(0, 20, [0]), walls])
    out, n = thicken_slivers(
        [(SQUARE, True), (mid, False)], pts, [_sliver(mid)], band=BAND, noise=NOISE, delta=DELTA
    )
    assert n == 1 and len(out) == 1, "the slot opens the square: one U, no hole"
    reg = closed_region(out)
    assert not reg.contains(shapely.Point(10, 15)), "the slot is empty"
    assert not reg.contains(shapely.Point(10, 19.9)), "the slot is open at the top"
    assert reg.contains(shapely.Point(5, 15)) and reg.contains(shapely.Point(15, 15))
    assert reg.area == pytest.approx(400 - 11.5 * 1.0, rel=0.03)


def test_one_band_inside_the_material_stays_open():
    # one side of a notch traced there and back: a single band, not two sides
    mid = np.array([[10.0, 19.5], [10, 8]])
    pts = np.vstack([_rows(0, 20, [0]), _rows(8, 19.5, [10.0])[:, ::-1]])
    curves = [(SQUARE, True), (mid, False)]
    out, n = thicken_slivers(curves, pts, [_sliver(mid)], band=BAND, noise=NOISE, delta=DELTA)
    assert n == 0 and out is curves


def test_a_curve_with_a_stretch_no_point_explains_stays_open():
    # the middle line runs on 6 sampling intervals past its points: it jumped a gap
    mid = np.array([[25.0, 10], [38, 10]])
    pts = np.vstack([_rows(0, 20, [0, 20]), _rows(25, 35, [9.6, 10.4])])
    curves = [(SQUARE, True), (mid, False)]
    out, n = thicken_slivers(curves, pts, [_sliver(mid)], band=BAND, noise=NOISE, delta=DELTA)
    assert n == 0 and out is curves


def test_only_curves_reported_as_slivers_are_thickened():
    mid = np.array([[25.0, 10], [35, 10]])
    pts = np.vstack([_rows(0, 20, [0, 20]), _rows(25, 35, [9.6, 10.4])])
    curves = [(SQUARE, True), (mid, False)]
    other = OpenEnd(tuple(mid[0]), tuple(mid[-1]), "crosses")
    out, n = thicken_slivers(curves, pts, [other], band=BAND, noise=NOISE, delta=DELTA)
    assert n == 0 and out is curves


def _clustered_rows(x0, x1, ys, step=1.0, per=6, spread=0.01):
    """Rows of clusters: `per` near-duplicate points every `step` (a mesh's vertices)."""
    rng = np.random.default_rng(3)
    x = np.arange(x0, x1 + 1e-9, step)
    rows = []
    for y in ys:
        c = np.repeat(np.column_stack([x, np.full(len(x), y)]), per, axis=0)
        rows.append(c + rng.uniform(-spread, spread, c.shape))
    return np.vstack(rows)


def test_the_gap_rule_counts_in_the_curves_own_spacing_not_the_slices_delta():
    # a thin leg sampled as clusters of near-duplicates 1 apart: the slice's δ (set by
    # the clusters, 0.02) is 50 times below the leg's own spacing; its points run on
    # without a gap in their own spacing, so it is thin, not a jump
    mid = np.array([[25.0, 10], [35, 10]])
    pts = np.vstack([_clustered_rows(0, 20, [0, 20]), _clustered_rows(25, 35, [9.6, 10.4])])
    curves = [(SQUARE, True), (mid, False)]
    out, n = thicken_slivers(curves, pts, [_sliver(mid)], band=BAND, noise=0.01, delta=0.02)
    assert n == 1 and all(c for _, c in out)


def test_a_gap_of_several_own_spacings_still_stops_a_clustered_sliver():
    # the same leg with 6 of its clusters missing in the middle: a jump across a gap
    mid = np.array([[25.0, 10], [35, 10]])
    leg = _clustered_rows(25, 35, [9.6, 10.4])
    leg = leg[(leg[:, 0] < 27.5) | (leg[:, 0] > 33.5)]
    pts = np.vstack([_clustered_rows(0, 20, [0, 20]), leg])
    curves = [(SQUARE, True), (mid, False)]
    out, n = thicken_slivers(curves, pts, [_sliver(mid)], band=BAND, noise=0.01, delta=0.02)
    assert n == 0 and out is curves

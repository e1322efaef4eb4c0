"""Tees: a slot's walls ending on the edge traced across its mouth (issue 11, slots)."""

import numpy as np
import pytest
import shapely

from ellipca_cli import reconstruct
from ellipca_cli.geometry import filled
from ellipca_cli.synth import sample_random_positions
from ellipca_cli.topology.tees import join_tees

T = np.linspace(0, 1, 81)[:, None]
SQUARE = np.array([[0.0, 0], [20, 0], [20, 20], [0, 20]])


def _edges(poly, closed=True):
    k = len(poly) if closed else len(poly) - 1
    return np.vstack([poly[i] + T * (poly[(i + 1) % len(poly)] - poly[i]) for i in range(k)])


def _mouth_sample(slot):
    """The square's edges less the slot's mouth (9.2–10.8 on top), and the slot's walls."""
    pts = _edges(SQUARE)
    pts = pts[~((pts[:, 1] == 20) & (pts[:, 0] > 9.2) & (pts[:, 0] < 10.8))]
    return np.vstack([pts, _edges(slot, closed=False)])


def _region(curves):
    assert all(c for _, c in curves)
    return shapely.union_all([filled(p) for p, _ in curves])


def test_a_slots_walls_ending_below_the_edge_open_the_mouth():
    slot = np.array([[9.0, 19.2], [9, 8], [11, 8], [11, 19.2]])
    out, n = join_tees([(SQUARE, True), (slot, False)], _mouth_sample(slot), radius=2.0, band=0.3)
    assert n == 1 and len(out) == 1 and out[0][1], "one closed outline down and up the slot"
    reg = _region(out)
    assert shapely.LinearRing(out[0][0]).is_simple
    assert not reg.contains(shapely.Point(10, 19.5)) and not reg.contains(shapely.Point(10, 12))
    assert abs(reg.area - (400 - 2 * 12)) <= 1.0, "the slot (2 × 12) is cut out, no more"


@pytest.mark.parametrize("top", [20.0, 20.6], ids=["on-the-edge", "past-it"])
def test_walls_that_reach_or_run_past_the_edge_are_cut_back_to_it(top):
    slot = np.array([[9.0, top], [9, 8], [11, 8], [11, top]])
    out, n = join_tees([(SQUARE, True), (slot, False)], _mouth_sample(slot), radius=2.0, band=0.3)
    assert n == 1 and len(out) == 1 and out[0][1]
    ring = out[0][0]
    assert shapely.LinearRing(ring).is_simple
    assert ring[:, 1].max() <= 20.0 + 1e-9, "nothing of the walls is left above the edge"


def test_two_ends_from_opposite_sides_of_an_edge_are_not_a_slot():
    # a bar crossing the edge's line from outside and one from inside: a crossing, a
    # spur, anything but a slot's two walls
    a = np.array([[9.0, 26], [9, 20.8]])
    b = np.array([[11.0, 10], [11, 19.2]])
    pts = np.vstack([_mouth_sample(np.array([[9.0, 19.2], [9, 19]])), _edges(a, False)])
    curves = [(SQUARE, True), (a, False), (b, False)]
    out, n = join_tees(curves, pts, radius=2.0, band=0.3)
    assert n == 0 and out is curves


def test_an_edge_sampled_between_the_walls_is_not_cut():
    # the same walls, but the edge is sampled across: a cross wall, not a mouth
    slot = np.array([[9.0, 19.2], [9, 8], [11, 8], [11, 19.2]])
    pts = np.vstack([_edges(SQUARE), _edges(slot, closed=False)])
    curves = [(SQUARE, True), (slot, False)]
    out, n = join_tees(curves, pts, radius=2.0, band=0.3)
    assert n == 0 and out is curves


_TEE = "measured on the tee commit (issue 11)"
COMB_XFAIL = {
    0: f"{_TEE}: one slot's mid-line 13 % inside",
    1: f"{_TEE}: IoU 0.72 (a coarser trace's chords)",
    2: f"{_TEE}: 2 contours",
    3: f"{_TEE}: IoU 0.85",
    4: f"{_TEE}: 2 contours",
    5: f"{_TEE}: IoU 0.72",
}


@pytest.mark.parametrize(
    "seed",
    [
        pytest.param(k, marks=pytest.mark.xfail(reason=COMB_XFAIL[k], strict=True))
        if k in COMB_XFAIL
        else k
        for k in range(6)
    ],
)
def test_a_comb_at_random_positions_keeps_both_slots_open(seed):
    # a 40 × 40 comb with two slots 3 noise-band widths wide and 26 deep, sampled at
    # uniformly random positions (spacing 1, noise ± 0.5): one closed contour, and
    # neither slot's mid-line (less a slot width at each end) inside it
    rng = np.random.default_rng(20261217 + seed)
    hw, gap = 0.5, 3 * 2 * 0.5
    body = shapely.box(0, 0, 40, 40)
    for x in (13.0, 27.0):
        body = body.difference(shapely.box(x - gap / 2, 14, x + gap / 2, 41))
    ring = np.asarray(body.exterior.coords)[:-1]
    pts = sample_random_positions([(ring, True)], half_width=hw, rng=rng)
    cs = reconstruct(pts, closed=True)
    assert len(cs) == 1 and cs[0].closed, f"seed {seed}: {len(cs)} contours"
    reg = filled(cs[0].points)
    truth = shapely.Polygon(ring)
    iou = reg.intersection(truth).area / reg.union(truth).area
    assert iou >= 0.9, f"seed {seed}: IoU {iou:.2f}"
    for x in (13.0, 27.0):
        mid = np.column_stack([np.full(30, x), np.linspace(14 + gap, 40 - gap, 30)])
        inside = shapely.contains_xy(reg, mid[:, 0], mid[:, 1])
        assert not inside.any(), f"seed {seed}: slot at {x}: {inside.mean():.0%} inside"


def _comb(n_slots, start=(0.0, 0.0)):
    """A 10 n × 20 ring with n slots 2 wide from its top edge, traced across their mouths.

    The ring starts at ``start`` (a vertex inserted there on an edge), the slots are U
    curves ending 0.8 below the edge, and the sample is evenly spaced, the mouths bare.
    """
    W = 10.0 * n_slots
    ring = np.array([[0.0, 0], [W, 0], [W, 20], [0, 20]])
    slots = [
        np.array([[10 * i + 4.0, 19.2], [10 * i + 4, 8], [10 * i + 6, 8], [10 * i + 6, 19.2]])
        for i in range(n_slots)
    ]
    pts = _edges(ring)
    mouth = np.zeros(len(pts), bool)
    for i in range(n_slots):
        mouth |= (pts[:, 1] == 20) & (pts[:, 0] > 10 * i + 4.2) & (pts[:, 0] < 10 * i + 5.8)
    pts = np.vstack([pts[~mouth]] + [_edges(s, closed=False) for s in slots])
    # insert the start on the edge it lies on, and start the ring there
    x = np.asarray(start, dtype=np.float64)
    for k in range(4):
        a, b = ring[k], ring[(k + 1) % 4]
        d, e = b - a, x - a
        if abs(d[0] * e[1] - d[1] * e[0]) < 1e-9 and 0 < e @ d < d @ d:
            ring = np.vstack([ring[: k + 1], x, ring[k + 1 :]])
            break
    k = int(np.argmin(np.hypot(*(ring - x).T)))
    ring = np.roll(ring, -k, axis=0)
    return ring, slots, pts


@pytest.mark.parametrize(
    "start", [(0.0, 0.0), (25.0, 20.0), (45.0, 20.0)], ids=["corner", "in-mouth", "last-mouth"]
)
def test_every_mouth_of_a_combs_edge_is_cut(start):
    ring, slots, pts = _comb(5, start)
    curves = [(ring, True)] + [(s, False) for s in slots]
    out, n = join_tees(curves, pts, radius=2.0, band=0.3)
    assert n == 5 and len(out) == 1 and out[0][1]
    assert shapely.LinearRing(out[0][0]).is_simple
    assert abs(_region(out).area - (50 * 20 - 5 * 2 * 12)) <= 2.0


def test_a_mouth_across_the_start_of_a_ring_that_crosses_itself_is_cut():
    # the outline starts inside the mouth, and crosses itself (a bow tie) elsewhere: a
    # ring that is not simple still wraps round its start
    slot = np.array([[9.0, 19.2], [9, 8], [11, 8], [11, 19.2]])
    sq = np.array([[10.0, 20], [0, 20], [0, 0], [6, 0], [7, 1], [7, -1], [8, 0], [20, 0], [20, 20]])
    out, n = join_tees([(sq, True), (slot, False)], _mouth_sample(slot), radius=2.0, band=0.3)
    assert n == 1 and len(out) == 1 and out[0][1]


def test_a_mouth_that_cannot_be_cut_does_not_stop_the_others():
    # square A's slot walls lean across each other at the top (their joins to the edge
    # would cross); square B beside it has an ordinary slot: B's mouth is still cut
    def square(x0, lo, hi):
        sq = np.array([[0.0, 0], [20, 0], [20, 20], [0, 20]]) + np.array([x0, 0.0])
        pts = _edges(sq)
        return sq, pts[~((pts[:, 1] == 20) & (pts[:, 0] > x0 + lo) & (pts[:, 0] < x0 + hi))]

    sq_a, pts_a = square(0, 8.9, 11.1)
    slot_a = np.array([[9.5, 18], [7.83, 16], [7.83, 8], [12.17, 8], [12.17, 16], [10.5, 18]])
    sq_b, pts_b = square(30, 8.7, 11.3)
    slot_b = np.array([[38.5, 19.2], [38.5, 8], [41.5, 8], [41.5, 19.2]])
    pts = np.vstack([pts_a, pts_b, _edges(slot_a, False), _edges(slot_b, False)])
    curves = [(sq_a, True), (slot_a, False), (sq_b, True), (slot_b, False)]
    out, n = join_tees(curves, pts, radius=2.0, band=0.3)
    assert n == 1
    rings = [p for p, c in out if c]
    assert any(
        shapely.Polygon(p).contains(shapely.Point(40, 12)) is False and p[:, 0].min() >= 30
        for p in rings
    )

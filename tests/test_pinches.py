"""Pinches (issue 11, tight loops): a crossing the tracer passed by switching strands.

Under noise a shallow crossing's two bands overlap for a support or more, and the tracer
can leave it on the other strand: each pass through it then turns by the crossing angle,
the two passes touch without crossing, and a self-crossing curve comes out as one ring
pinched at the crossing. :func:`split_pinches` must split such a pinch the even-odd way
(each lobe a ring of its own, sharp at the crossing) and leave alone two passes that
merely come close: rings already split at the crossing, a slot's parallel walls, two
circles touching.
"""

import numpy as np
import pytest
import shapely

from ellipca_cli.contour import Contour
from ellipca_cli.topology.cleanup import check_manifold
from ellipca_cli.topology.pinches import split_pinches

R, BAND = 2.0, 1.0
HALF = np.radians(15.0)  # the strands cross at 30°
A = np.array([np.cos(HALF), np.sin(HALF)])  # strand A's direction
B = np.array([np.cos(HALF), -np.sin(HALF)])  # strand B's
L = 40.0  # strand length on each side of the crossing


def _line(p, q, step=1.0):
    n = max(int(np.ceil(np.hypot(*(q - p)) / step)), 1)
    return p + (q - p) * np.linspace(0.0, 1.0, n, endpoint=False)[:, None]


def _arc(p, q, bulge, step=1.0):
    """Half-ellipse from p to q bulging ``bulge`` to the right of p → q."""
    m, d = 0.5 * (p + q), q - p
    n = np.array([d[1], -d[0]]) / np.hypot(*d)
    k = max(int(np.ceil(np.pi * max(np.hypot(*d), bulge) / step)), 8)
    t = np.linspace(np.pi, 0.0, k, endpoint=False)
    return m + 0.5 * np.cos(t)[:, None] * d + np.sin(t)[:, None] * bulge * n


def _region(p):
    return shapely.make_valid(shapely.Polygon(p))


def _switched_ring(gap=0.6, step=1.0):
    """One ring through the crossing twice, each pass turning onto the other strand.

    In along A from the left, out along B to the right, round the right lobe, in along A
    from the right, out along B to the left, round the left lobe. The passes keep
    ``gap`` apart at the crossing, as traced passes do.
    """
    lo, hi = np.array([0.0, -0.5 * gap]), np.array([0.0, 0.5 * gap])
    pass1 = np.vstack([_line(-L * A, lo, step)[1:], [lo], _line(lo, L * B, step)[1:]])
    right = _arc(L * B, L * A, 15.0, step)
    pass2 = np.vstack([_line(L * A, hi, step)[1:], [hi], _line(hi, -L * B, step)[1:]])
    left = _arc(-L * B, -L * A, 15.0, step)
    return np.vstack([pass1, right, pass2, left])


def _place(p):
    c, s = np.cos(0.7), np.sin(0.7)
    return p @ np.array([[c, s], [-s, c]]) + np.array([300.0, -120.0])


def test_a_crossing_traced_by_switching_strands_is_split_into_its_lobes():
    ring = _place(_switched_ring())
    assert shapely.LinearRing(ring).is_simple  # a valid integration input
    out, n = split_pinches([(ring, True)], radius=R, band=BAND)
    assert n == 1
    assert len(out) == 2 and all(c for _, c in out)
    assert not check_manifold([Contour(p, closed=True) for p, _ in out])
    # each is one lobe: the sector between its two strands and its arc
    X = _place(np.zeros((1, 2)))[0]
    for sign in (1.0, -1.0):
        a, b = sign * L * A, sign * L * B
        arc = _arc(b, a, 15.0)
        truth = _region(_place(np.vstack([[0.0, 0.0], b, arc[1:], a])))
        best = max(
            (_region(p).intersection(truth).area / _region(p).union(truth).area for p, _ in out)
        )
        assert best >= 0.97, f"lobe {sign:+.0f}: best IoU {best:.3f}"
    # sharp at the crossing: both lobes have a vertex on the crossing point
    for p, _ in out:
        assert np.min(np.hypot(*(p - X).T)) <= 0.01 * R


@pytest.mark.parametrize("step", [1.5 * R, 2.5 * R])
def test_a_pinch_traced_with_a_vertex_every_support_or_two_is_split(step):
    # under heavy noise the tracer puts a vertex every support or so: each branch window
    # (1 to 3 R from the pinch) holds one vertex or none, and the branches are read
    # along the polyline between them (a three-loop curve at 4 dn kept a petal and its
    # middle as one ring)
    ring = _place(_switched_ring(step=step))
    assert shapely.LinearRing(ring).is_simple
    out, n = split_pinches([(ring, True)], radius=R, band=BAND)
    assert n == 1 and len(out) == 2 and all(c for _, c in out)
    assert not check_manifold([Contour(p, closed=True) for p, _ in out])


def _bent_wall(bend, thickness, arm=30.0, step=0.5):
    """A closed wall ``thickness`` thick along a spine bent by ``bend`` at its middle."""
    u = np.array([np.cos(bend), np.sin(bend)])
    s = np.arange(-arm, arm + 1e-9, step)[:, None]
    spine = np.where(s < 0, s * np.array([1.0, 0.0]), s * u)
    n = np.where(s < 0, np.array([0.0, 1.0]), np.array([-u[1], u[0]]))
    n[np.abs(s[:, 0]) < 1e-9] = np.array([-np.sin(bend / 2), np.cos(bend / 2)]) / np.cos(bend / 2)
    th = np.linspace(np.pi / 2, -np.pi / 2, 9)[1:-1, None]
    right = spine[-1] + 0.5 * thickness * (np.cos(th) * u + np.sin(th) * np.array([-u[1], u[0]]))
    left = spine[0] - 0.5 * thickness * (np.cos(th) * np.array([1.0, 0.0]) + np.sin(th) * [0, 1.0])
    top, bot = spine + 0.5 * thickness * n, spine - 0.5 * thickness * n
    return np.vstack([bot, right[::-1], top[::-1], left[::-1]])


@pytest.mark.parametrize(
    ("bend", "band"), [(45.0, 1.0), (20.0, 1.0), (10.0, 2.0), (20.0, 2.0), (30.0, 2.0)]
)
def test_a_bent_thin_wall_is_not_split_at_its_bend(bend, band):
    # a closed wall 1.4 bands thick bent by a few tens of degrees: at the bend both
    # sides turn, and each side runs on into the other side's far arm within a band of
    # one line, as crossing strands do; but the sides keep their distance where crossing
    # strands draw apart: one ring, as it came
    ring = _place(_bent_wall(np.radians(bend), 1.4 * band))
    assert shapely.LinearRing(ring).is_simple
    out, n = split_pinches([(ring, True)], radius=R, band=band)
    assert n == 0 and len(out) == 1


def test_two_lobes_already_split_at_a_crossing_stay_as_they_are():
    # the even-odd resolution, as resolve_crossings leaves a crossing of two curves
    # nearly touching: two rings meeting at the crossing point
    e = np.array([0.3, 0.0])
    right = np.vstack([_line(e, L * B + e), _arc(L * B + e, L * A + e, 15.0), _line(L * A + e, e)])
    left = -right
    curves = [(_place(right), True), (_place(left), True)]
    out, n = split_pinches(curves, radius=R, band=BAND)
    assert n == 0 and out is curves


def test_a_slots_parallel_walls_are_not_a_crossing():
    # a long slot 0.6 wide: its walls are within the pinch gap all along
    top = _line(np.array([0.0, 0.3]), np.array([60.0, 0.3]))
    end = _arc(np.array([60.0, 0.3]), np.array([60.0, -0.3]), 0.5, step=0.2)
    bottom = _line(np.array([60.0, -0.3]), np.array([0.0, -0.3]))
    body = _arc(np.array([0.0, -0.3]), np.array([0.0, 0.3]), 25.0)
    ring = _place(np.vstack([top, end, bottom, body]))
    curves = [(ring, True)]
    out, n = split_pinches(curves, radius=R, band=BAND)
    assert n == 0 and out is curves


def test_two_circles_touching_are_not_a_crossing():
    t = np.linspace(0.0, 2.0 * np.pi, 130, endpoint=False)
    c = np.column_stack([np.cos(t), np.sin(t)]) * 20.0
    left, right = c + np.array([-20.3, 0.0]), c + np.array([20.3, 0.0])
    curves = [(_place(left), True), (_place(right), True)]
    out, n = split_pinches(curves, radius=R, band=BAND)
    assert n == 0 and out is curves


@pytest.mark.parametrize("gap", [0.2, 0.6, 1.4])
def test_the_split_keeps_every_curve_simple_and_apart(gap):
    # however close the switched passes come (within the pinch gap), the crossing is
    # split and the output is a 1-manifold
    ring = _place(_switched_ring(gap))
    out, n = split_pinches([(ring, True)], radius=R, band=BAND)
    assert n == 1
    assert not check_manifold([Contour(p, closed=c) for p, c in out])


def _strip(width, length=60.0, step=0.25):
    """A thin strip of material, one ring: its two long sides ``width`` apart."""
    ring = shapely.box(0.0, -0.5 * width, length, 0.5 * width).exterior
    d = np.arange(0.0, ring.length, step)
    return np.array([ring.interpolate(x).coords[0] for x in d])


@pytest.mark.parametrize("width", [0.6, 0.9, 1.2, 1.4])
def test_a_thin_wall_is_not_cut_into_pieces(width):
    # a wall thinner than the pinch gap: its two sides are passes within the gap all
    # along, whose joint line fits tilt (the sides "cross" at 2 atan(w / 4 R)), but
    # neither pass turns there
    ring = _place(_strip(width))
    out, n = split_pinches([(ring, True)], radius=R, band=BAND)
    assert n == 0 and len(out) == 1
    t = np.linspace(0.0, 2.0 * np.pi, 2000, endpoint=False)
    rings = [np.column_stack([np.cos(t), np.sin(t)]) * r for r in (100.0, 100.0 + BAND)]
    curves = [(_place(r), True) for r in rings]  # an annulus with a wall a band thick
    out, n = split_pinches(curves, radius=R, band=BAND)
    assert n == 0 and len(out) == 2


@pytest.mark.parametrize("shift", [0, 72, 145, 217])
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_the_split_depends_neither_on_where_the_ring_starts_nor_on_curves_nearby(shift, side):
    # a small ring just beside the crossing (above or below it, at 0.4 to 1 of the
    # gap): the pinch is still that crossing, however the ring is numbered
    ring = np.roll(_switched_ring(), shift, axis=0)
    t = np.linspace(0.0, 2.0 * np.pi, 40, endpoint=False)
    for g in (0.4, 1.0):
        small = np.column_stack([np.cos(t), np.sin(t)]) * 3.0 + np.array(
            [0.0, side * (0.3 + g + 3.0)]
        )
        for curves in ([(ring, True), (small, True)], [(small, True), (ring, True)]):
            out, n = split_pinches(curves, radius=R, band=BAND)
            assert n == 1, (shift, side, g)
            assert not check_manifold([Contour(p, closed=c) for p, c in out])


def test_a_split_that_would_cross_is_skipped_and_the_others_still_made():
    # a speck (a tiny ring) on the crossing point of one switched figure-eight: its
    # split would cut through the speck; a second figure-eight far away still splits
    ring = _switched_ring()
    speck = np.array([[-0.5, -0.15], [0.5, -0.15], [0.0, 0.15]])
    curves = [(ring, True), (speck, True), (ring + np.array([500.0, 0.0]), True)]
    out, n = split_pinches(curves, radius=R, band=BAND)
    assert n == 1 and len(out) == 4
    assert not check_manifold([Contour(p, closed=c) for p, c in out])


def test_branches_that_do_not_run_straight_on_are_not_a_crossing():
    # the passes turn at the pinch, but what leaves on the right runs at 60° to the
    # strands coming in from the left: no straight strand goes through
    lo, hi = np.array([0.0, -0.3]), np.array([0.0, 0.3])
    c, s = np.cos(np.radians(60.0)), np.sin(np.radians(60.0))
    ra, rb = L * np.array([c, s]), L * np.array([c, -s])
    pass1 = np.vstack([_line(-L * A, lo)[1:], [lo], _line(lo, rb)[1:]])
    pass2 = np.vstack([_line(ra, hi)[1:], [hi], _line(hi, -L * B)[1:]])
    ring = np.vstack([pass1, _arc(rb, ra, 15.0), pass2, _arc(-L * B, -L * A, 15.0)])
    assert shapely.LinearRing(ring).is_simple
    curves = [(ring, True)]
    out, n = split_pinches(curves, radius=R, band=BAND)
    assert n == 0 and out is curves


def test_strands_off_one_line_are_not_a_crossing():
    # the switched ring with its strands zig-zagging by 0.8 bands each side from three
    # supports out (RMS about 0.7 bands off their lines over the windows, over the 0.5
    # the rule allows): not straight strands
    ring = _switched_ring()
    far = np.hypot(*ring.T)
    sign = np.where(np.arange(len(ring)) % 2, 1.0, -1.0)
    zig = ring.copy()
    zig[:, 1] += np.where((far > 3.0) & (far < 38.0), 0.8 * BAND * sign, 0.0)
    assert shapely.LinearRing(zig).is_simple
    curves = [(zig, True)]
    out, n = split_pinches(curves, radius=R, band=BAND)
    assert n == 0 and out is curves


@pytest.mark.parametrize(("width", "seed"), [(0.5, 1), (1.0, 2), (1.5, 1), (2.0, 1)])
def test_a_thin_strip_comes_out_as_one_section(width, seed):
    # end to end, as a slice of a stack of closed sections: a strip 80 long and 0.5 to
    # 2 wide under noise 0.5 is one section (its traced sliver is thickened into one
    # ring, which the pinches must leave whole)
    from ellipca_cli.params import TopologyParams
    from ellipca_cli.reconstruction import reconstruct_slice
    from ellipca_cli.synth import sample_contours

    rng = np.random.default_rng(seed)
    pts = sample_contours([(_strip(width, 80.0, 0.05), True)], spacing=0.5, noise=0.5, rng=rng)
    res = reconstruct_slice(pts, topology_params=TopologyParams(closed=True))
    assert [c.closed for c in res.contours] == [True]
    assert res.stats["pinches_split"] == 0


@pytest.mark.parametrize("seed", range(5))
def test_crossings_the_tracer_went_through_are_not_split_again(seed):
    # two circles crossing at a wide angle: the tracer crosses them, resolve_crossings
    # splits both crossings, and the passes touch there; re-splitting them as pinches
    # moved the contours 2-5 noise widths off the circles (suite Hausdorff 0.6-1.9 ->
    # 2.5-5.1 at 1-2 dn)
    from ellipca_cli.metrics import curve_hausdorff
    from ellipca_cli.reconstruction import reconstruct_slice
    from ellipca_cli.synth import CURVES, sample_contours

    cv = CURVES["two_circles_crossing"]
    rng = np.random.default_rng(seed)
    pts = sample_contours(cv.curves, spacing=1.0, noise=1.0, rng=rng)
    res = reconstruct_slice(pts[rng.permutation(len(pts))])
    assert res.integration.crossings and res.stats["pinches_split"] == 0
    # issue 11's geometric bound: (noise + 3) δn
    assert curve_hausdorff(res.contours, cv.curves, step=0.25) <= 1.0 + 3.0

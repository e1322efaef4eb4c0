"""The closure stage (issue 11): which free ends are bridged, how, and what stays open.

The curves handed to :func:`close_curves` stand in for the tracer's output: true curves
cut where a trace stops (at a corner, a gap, a slot bottom), with vertices half a
support apart and a small jitter, as a trace's local PCA centres have. The sample is
drawn at random arc positions along the true curves, with noise of half-width ``HW``.
Units: the mean sample spacing is 1, the support radius ``R`` 5 (the tracer's 5 δ) and
the noise band ``BAND`` 1 (``max(2 noise, δ)``, as the integration passes it).
"""

import numpy as np
import pytest
import shapely

from ellipca_cli.contour import Contour
from ellipca_cli.metrics import curve_hausdorff, densify
from ellipca_cli.synth import sample_random_positions
from ellipca_cli.topology import (
    OpenEnd,
    check_manifold,
    close_curves,
    fit_small_sections,
    join_fragments,
    refit_small_rings,
)

R, BAND, DELTA, HW = 5.0, 1.0, 1.0, 0.5


def _trace(poly, rng, *, closed=False, step=R / 2, jitter=0.1):
    """A traced polyline along ``poly``: vertices at most ``step`` apart, jittered."""
    p = densify(np.asarray(poly, dtype=np.float64), closed=closed, step=step)
    if closed:
        p = p[:-1]
    return p + rng.uniform(-jitter, jitter, p.shape)


def _sample(curves, rng, *, hw=HW, spacing=1.0, density=None):
    return sample_random_positions(curves, spacing=spacing, density=density, half_width=hw, rng=rng)


def _close(curves, points, *, closed=False):
    return close_curves(curves, points, radius=R, band=BAND, delta=DELTA, closed=closed)


def _circle(r, n=720, t0=0.0, t1=2 * np.pi, endpoint=False, c=(0.0, 0.0)):
    t = np.linspace(t0, t1, n, endpoint=endpoint)
    return np.column_stack([c[0] + r * np.cos(t), c[1] + r * np.sin(t)])


def _closed_curves(res):
    return [p for p, c in res.curves if c]


def _disjoint_and_simple(curves):
    geoms = [shapely.LinearRing(p) if c else shapely.LineString(p) for p, c in curves]
    assert all(g.is_simple for g in geoms)
    for i in range(len(geoms)):
        for j in range(i):
            assert not geoms[i].intersects(geoms[j])


# ---------------------------------------------------------------- corners


def _corner_polygon(theta, convex, L=40.0):
    """Counter-clockwise ring whose first vertex (the origin) is a corner of θ degrees.

    Convex: a triangle with the apex θ. Concave: a plate with a V notch θ wide, whose
    bottom (interior angle 360° − θ) is the corner.
    """
    h = np.radians(theta) / 2
    d1, d2 = L * np.array([np.sin(h), np.cos(h)]), L * np.array([-np.sin(h), np.cos(h)])
    if convex:
        ring = [(0.0, 0.0), d1, d2]
    else:
        ring = [(0.0, 0.0), d2, (d2[0], -L), (d1[0], -L), d1]
    ring = np.array(ring, dtype=np.float64)
    assert shapely.LinearRing(ring).is_ccw
    return ring


def _cut_at_corner(ring, stop_before, *, overshoot=0.0):
    """The ring traced from ``stop_before`` after its corner round to ``stop_before`` before.

    With ``overshoot`` the trace's last stretch runs past the corner by that much, along
    the line of the side it came down.
    """
    a, b = ring[1] - ring[0], ring[-1] - ring[0]
    a, b = a / np.hypot(*a), b / np.hypot(*b)
    start = stop_before * a
    end = -overshoot * b if overshoot else stop_before * b
    return np.vstack([start, ring[1:], end])


_HEAD = "70dff52"  # today's code when the figures of the xfail marks were measured


def _miss(figure):
    return f"measured on {_HEAD}: {figure} (issue 11)"


# where today's code misses: the nearest vertex of the closed curve to the true corner
# (a smooth bridge cuts the corner, but for the one corner bridge marked)
_MISSED = {
    (30, True, 0): "a corner bridge's vertex 0.54",
    (90, False, 1): 2.44,
    (120, True, 0): 1.50,
    (150, True, 2): 0.92,
}
CORNER_XFAIL = {
    key: _miss(
        f"{d} from the corner" if isinstance(d, str) else f"a smooth bridge, vertex {d} from it"
    )
    for key, d in _MISSED.items()
}


@pytest.mark.parametrize(
    ("theta", "convex", "seed"),
    [
        pytest.param(
            t,
            cv,
            k,
            id=f"{t}-{'convex' if cv else 'concave'}-{k}",
            marks=[
                pytest.mark.xfail(
                    strict=True, raises=AssertionError, reason=CORNER_XFAIL[(t, cv, k)]
                )
            ]
            if (t, cv, k) in CORNER_XFAIL
            else [],
        )
        for t in (30, 60, 90, 120, 150)
        for cv in (True, False)
        for k in range(3)
    ],
)
def test_corner_bridge_lands_its_vertex_within_the_noise_of_the_true_corner(theta, convex, seed):
    # the trace stopped one support before the corner on both sides
    rng = np.random.default_rng([theta, convex, seed])
    ring = _corner_polygon(theta, convex)
    pts = _sample([(ring, True)], rng)
    trace = _trace(_cut_at_corner(ring, R), rng)
    res = _close([(trace, False)], pts)
    closed = _closed_curves(res)
    assert len(closed) == 1 and len(res.curves) == 1, res.kinds
    d = float(np.hypot(*closed[0].T).min())  # the true corner is the origin
    assert d <= HW, f"nearest vertex {d:.2f} from the corner ({res.kinds})"
    _disjoint_and_simple(res.curves)


@pytest.mark.parametrize("convex", [True, False], ids=["convex", "concave"])
def test_a_trace_that_overshoots_a_corner_is_cut_back_to_it(convex):
    # a trace may run past a corner by up to about half a support before it stops
    rng = np.random.default_rng(7)
    ring = _corner_polygon(90, convex)
    pts = _sample([(ring, True)], rng)
    trace = _trace(_cut_at_corner(ring, R, overshoot=0.4 * R), rng, step=R / 4)
    res = _close([(trace, False)], pts)
    closed = _closed_curves(res)
    assert len(closed) == 1 and res.kinds["corner"] == 1
    assert float(np.hypot(*closed[0].T).min()) <= HW
    # nothing of the overshoot is left beyond the corner (the sides meet at 90°, so
    # near the corner nothing else lies beyond it along that side's line)
    near = closed[0][np.hypot(*closed[0].T) <= 2 * R]
    beyond = near @ (-(ring[-1] - ring[0]) / np.hypot(*(ring[-1] - ring[0])))
    assert beyond.max() <= HW
    _disjoint_and_simple(res.curves)


@pytest.mark.parametrize("seed", range(5))
def test_a_side_shorter_than_a_support_between_two_corners_is_bridged_through_its_points(seed):
    # the narrow end of a bar (6 wide, about one support): the trace cannot turn two
    # right angles within a support, so it stops at both corners facing the same way;
    # no corner, Hermite or chord fits there, and the side's own points say where the
    # curve goes
    rng = np.random.default_rng([11, seed])
    bar = np.array([[0.0, 0], [40, 0], [40, 6], [0, 6]])
    pts = _sample([(bar, True)], rng)
    trace = _trace(np.array([[40.0, 6], [0, 6], [0, 0], [40, 0]]), rng)
    res = _close([(trace, False)], pts)
    closed = _closed_curves(res)
    assert len(closed) == 1 and len(res.curves) == 1, res.kinds
    ring = closed[0]
    for corner in ([40.0, 0.0], [40.0, 6.0]):
        d = float(np.hypot(*(ring - corner).T).min())
        assert d <= 2 * HW, f"nearest vertex {d:.2f} from the corner {corner}"
    # the bridge runs along the short side, within the noise of it
    side = ring[(ring[:, 0] > 40.0 - R) & (ring[:, 1] > 1.0) & (ring[:, 1] < 5.0)]
    assert len(side) and np.abs(side[:, 0] - 40.0).max() <= HW + 0.1
    got, want = shapely.Polygon(ring), shapely.Polygon(bar)
    assert got.intersection(want).area / got.union(want).area >= 0.95
    _disjoint_and_simple(res.curves)


def _notched_ring(gap_deg, n=75, r=30.0):
    """A ring whose two ends meet at a sharp inward notch (a saddle's V), gap_deg apart."""
    t = np.linspace(np.radians(gap_deg / 2), 2 * np.pi - np.radians(gap_deg / 2), n)
    rad = r - 12.0 * np.exp(-(((t - np.pi) % (2 * np.pi) - np.pi) ** 2) / 0.02)
    return np.column_stack([rad * np.cos(t), rad * np.sin(t)])


def _notched_sample(rng):
    t = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    rad = 30.0 - 12.0 * np.exp(-(((t - np.pi) % (2 * np.pi) - np.pi) ** 2) / 0.02)
    return _sample([(np.column_stack([rad * np.cos(t), rad * np.sin(t)]), True)], rng)


def test_a_notch_the_tangent_join_leaves_open_closes():
    # (was test_close_gaps_closes_a_notch_the_tangent_join_leaves_open)
    rng = np.random.default_rng(3)
    p = _notched_ring(6.0)
    # the ends' tangents are far apart: join_fragments refuses them
    assert join_fragments([p], R, _topology())[0][1] is False
    res = _close([(p, False)], _notched_sample(rng))
    closed = _closed_curves(res)
    assert len(closed) == 1 and len(res.curves) == 1
    assert check_manifold([Contour(closed[0], closed=True)]) == []


def _topology():
    from ellipca_cli.params import TopologyParams

    return TopologyParams()


# ---------------------------------------------------------------- gaps


def test_a_gap_on_a_smooth_curve_is_bridged_where_the_sample_resumes_ahead():
    # the trace stopped at both sides of a stretch of 6 spacings without a point
    rng = np.random.default_rng(11)
    circle = _circle(30.0, 4000)
    f = 6.0 / (2 * np.pi * 30.0)
    pts = _sample([(circle, True)], rng, density=[(0.0, f, 1e-9)])
    arc = _circle(30.0, 200, 2 * np.pi * f, 2 * np.pi, endpoint=True)
    res = _close([(_trace(arc, rng), False)], pts)
    closed = _closed_curves(res)
    assert len(closed) == 1 and len(res.curves) == 1
    assert res.kinds["smooth"] + res.kinds["chord"] + res.kinds["corner"] == 1
    hd = curve_hausdorff([Contour(closed[0], closed=True)], [(circle, True)], step=0.5)
    assert hd <= HW


def test_a_gap_far_wider_than_the_spacing_is_not_bridged():
    # the same circle, 20 spacings empty: that is not a gap in the sample but its end
    rng = np.random.default_rng(12)
    circle = _circle(30.0, 4000)
    f = 20.0 / (2 * np.pi * 30.0)
    pts = _sample([(circle, True)], rng, density=[(0.0, f, 1e-9)])
    arc = _circle(30.0, 200, 2 * np.pi * f, 2 * np.pi, endpoint=True)
    res = _close([(_trace(arc, rng), False)], pts)
    assert [c for _, c in res.curves] == [False] and not res.bridges


@pytest.mark.parametrize("seed", range(3))
def test_two_arcs_facing_each_other_across_empty_space_stay_unbridged(seed):
    # two unrelated straight arcs, their tangents in line, facing each other across 12
    # spacings with no point between: the cheapest bridge there is, and it has no support
    rng = np.random.default_rng([13, seed])
    left = np.array([[-46.0, 0.0], [-6.0, 0.0]])
    right = np.array([[6.0, 0.0], [46.0, 0.0]])
    pts = _sample([(left, False), (right, False)], rng)
    curves = [(_trace(left, rng), False), (_trace(right, rng), False)]
    res = _close(curves, pts)
    assert [c for _, c in res.curves] == [False, False] and not res.bridges
    # where the sample resumes across the same stretch, the two are one curve
    filled = np.vstack([pts, _sample([(np.array([[-6.0, 0.0], [6.0, 0.0]]), False)], rng)])
    res = _close(curves, filled)
    assert [c for _, c in res.curves] == [False] and len(res.bridges) == 1


# ---------------------------------------------------------------- third curves


def _halves_and_wall(rng):
    p = _notched_ring(6.0)
    a, b = p[:37], p[39:]
    mid = 0.5 * (a[-1] + b[0])
    u = mid / np.hypot(*mid)
    wall = mid + np.outer([-8.0, 8.0], u)  # across the gap, its own ends 8 from theirs
    return a, b, wall, _notched_sample(rng), _sample([(wall, False)], rng)


def test_two_curves_bridge_into_one_ring():
    # (was test_close_gaps_bridges_two_curves_but_never_across_a_third)
    a, b, _, pts, _ = _halves_and_wall(np.random.default_rng(21))
    res = _close([(a, False), (b, False)], pts)
    assert len(res.bridges) == 2 and [c for _, c in res.curves] == [True]
    _disjoint_and_simple(res.curves)


def test_a_wall_between_two_ends_blocks_their_bridge_and_is_bridged_to_nothing():
    # (the second half of the old test): a third curve lies across the gap between the
    # halves; they still join at the notch, and stay open
    a, b, wall, pts, wall_pts = _halves_and_wall(np.random.default_rng(21))
    res = _close([(a, False), (b, False), (wall, False)], np.vstack([pts, wall_pts]))
    assert [c for _, c in res.curves] == [False, False], res.kinds
    assert any(np.array_equal(p, wall) for p, _ in res.curves)
    _disjoint_and_simple(res.curves)


def test_a_bridge_never_crosses_a_closed_third_curve():
    # a small ring sits across a gap in a traced circle: the gap's points are there, but
    # the only bridges would cross the ring
    rng = np.random.default_rng(22)
    circle = _circle(30.0, 4000)
    ring = _circle(2.5, 60, c=(30.0, 0.0))
    pts = _sample([(circle, True), (ring, True)], rng)
    arc = _circle(30.0, 200, 0.12, 2 * np.pi - 0.12, endpoint=True)
    res = _close([(_trace(arc, rng), False), (ring, True)], pts)
    assert sorted(c for _, c in res.curves) == [False, True]
    _disjoint_and_simple(res.curves)


# ---------------------------------------------------------------- loops


def test_a_short_arc_is_not_bent_into_a_loop():
    # three quarters of a circle of radius R / 2 (length < 4 R), its ends 0.7 R apart
    # across an opening of 14 spacings with no point: a hook, not a section
    rng = np.random.default_rng(31)
    arc = _circle(R / 2, 200, 0.0, 0.75 * 2 * np.pi, endpoint=True)
    pts = _sample([(arc, False)], rng, hw=0.05, spacing=0.25)
    res = _close([(_trace(arc, rng, step=R / 4, jitter=0.02), False)], pts)
    assert [c for _, c in res.curves] == [False] and not res.bridges


def test_a_wide_open_arc_is_not_bent_shut():
    # two thirds of a circle: its opening (26 spacings, 40 % of its length) is empty
    rng = np.random.default_rng(32)
    arc = _circle(15.0, 400, 0.0, 2 * np.pi * 2 / 3, endpoint=True)
    pts = _sample([(arc, False)], rng)
    res = _close([(_trace(arc, rng), False)], pts)
    assert [c for _, c in res.curves] == [False] and not res.bridges


def test_a_nearly_closed_loop_of_a_few_supports_closes():
    # a sparse circle traced coarsely: all but one edge of a 12-gon of radius 2 R
    rng = np.random.default_rng(33)
    poly = _circle(2 * R, 12)
    pts = _sample([(_circle(2 * R, 2000), True)], rng)
    res = _close([(poly, False)], pts)
    assert [c for _, c in res.curves] == [True]


def test_overlapping_loop_ends_close_into_a_simple_ring():
    # two directions traced from one seed ran past each other by 12 spacings: the end
    # lies in the noise band of the start, heading the same way
    rng = np.random.default_rng(41)
    circle = _circle(30.0, 4000)
    t = np.linspace(0.0, 2 * np.pi + 0.4, 200)
    r = np.where(t > 2 * np.pi, 30.3, 30.0)
    p = np.column_stack([r * np.cos(t), r * np.sin(t)])
    res = _close([(p, False)], _sample([(circle, True)], rng))
    closed = _closed_curves(res)
    assert len(closed) == 1 and len(res.curves) == 1
    assert shapely.LinearRing(closed[0]).is_simple
    # the doubled stretch is gone: one turn round the circle
    length = shapely.LinearRing(closed[0]).length
    assert length == pytest.approx(2 * np.pi * 30.0, rel=0.02)
    assert curve_hausdorff([Contour(closed[0], closed=True)], [(circle, True)], step=0.5) <= HW


# ---------------------------------------------------------------- forced closure


def _ends_reported(end, p):
    """The OpenEnd names the curve's two ends (within one support: a hook may be cut)."""
    got = np.array([end.start, end.end])
    want = np.array([p[0], p[-1]])
    d = min(np.hypot(*(got - want).T).max(), np.hypot(*(got - want[::-1]).T).max())
    return d <= R


def test_forced_closure_closes_an_open_curve_on_itself_where_it_can():
    rng = np.random.default_rng(51)
    arc = _circle(15.0, 400, 0.0, 2 * np.pi * 2 / 3, endpoint=True)
    res = _close([(_trace(arc, rng), False)], _sample([(arc, False)], rng), closed=True)
    assert [c for _, c in res.curves] == [True] and res.unclosed == []
    assert res.kinds["self"] == 1


def test_forced_closure_reports_a_curve_too_short_to_be_a_section():
    rng = np.random.default_rng(52)
    stroke = np.array([[0.0, 0.0], [1.5 * R, 0.0]])
    p = _trace(stroke, rng)
    res = _close([(p, False)], _sample([(stroke, False)], rng), closed=True)
    assert [c for _, c in res.curves] == [False]
    assert len(res.unclosed) == 1 and isinstance(res.unclosed[0], OpenEnd)
    assert res.unclosed[0].reason == "too_short"
    assert _ends_reported(res.unclosed[0], p)


def test_forced_closure_reports_a_curve_whose_chord_would_cross_it():
    # a Z: the chord between its ends crosses its own diagonal
    rng = np.random.default_rng(53)
    z = np.array([[0.0, 0.0], [30.0, 0.0], [0.0, 10.0], [30.0, 10.0]])
    p = _trace(z, rng)
    res = _close([(p, False)], _sample([(z, False)], rng), closed=True)
    assert [c for _, c in res.curves] == [False]
    assert [e.reason for e in res.unclosed] == ["not_simple"]
    assert _ends_reported(res.unclosed[0], p)


def test_forced_closure_reports_a_chord_that_would_cross_another_curve():
    # three quarters of a circle; a small closed ring sits across its opening
    rng = np.random.default_rng(54)
    arc = _circle(15.0, 400, 0.0, 1.5 * np.pi, endpoint=True)
    ring = _circle(3.0, 60, c=(7.5, -7.5))
    p = _trace(arc, rng)
    pts = _sample([(arc, False), (ring, True)], rng)
    res = _close([(p, False), (ring, True)], pts, closed=True)
    assert sorted(c for _, c in res.curves) == [False, True]
    assert [e.reason for e in res.unclosed] == ["crosses"]
    assert _ends_reported(res.unclosed[0], p)
    _disjoint_and_simple(res.curves)


# ---------------------------------------------------------------- small sections


def _iou(a, b):
    a, b = shapely.Polygon(a), shapely.Polygon(b)
    return a.intersection(b).area / a.union(b).area


@pytest.mark.parametrize(("r", "n", "noise"), [(2.0, 20, 0.1), (3.5, 30, 0.2), (5.0, 45, 0.25)])
@pytest.mark.parametrize("seed", range(3))
def test_a_compact_cluster_gets_an_ellipse_close_to_the_true_small_circle(r, n, noise, seed):
    # a few dozen points round a loop too small for a support (noise a fraction of r)
    rng = np.random.default_rng([61, seed])
    circle = _circle(r, 2000, c=(40.0, -25.0))
    a = noise * r
    pts = _sample([(circle, True)], rng, hw=a, spacing=2 * np.pi * r / n)
    radius = max(5 * 2 * np.pi * r / n, 3.5 * a)  # the tracer's R for such a cluster
    out, added = fit_small_sections([], pts, radius=radius, noise=a)
    assert added == 1 and len(out) == 1 and out[0][1] is True
    assert _iou(out[0][0], circle) >= 0.9


@pytest.mark.parametrize(
    "noise",
    [
        0.15,
        pytest.param(
            0.25,
            marks=pytest.mark.xfail(
                strict=True, raises=AssertionError, reason="35 of 40 (issue 11)"
            ),
        ),
    ],
)
def test_round_clusters_at_random_positions_are_fitted_round(noise):
    # 20-48 points at random angles round a circle of radius 3 are spread unevenly; the
    # ellipse of their moments is as uneven as the positions, and a least-squares
    # ellipse's two more parameters fit the noise: the fit that pays for its
    # parameters is the circle. The tiny family's rule: IoU ≥ 0.9 in 95 % of samples
    r, good = 3.0, 0
    circle = _circle(r, 2000, c=(40.0, -25.0))
    for seed in range(40):
        rng = np.random.default_rng([63, seed])
        n, a = int(rng.integers(20, 49)), noise * r
        pts = _sample([(circle, True)], rng, hw=a, spacing=2 * np.pi * r / n)
        out, _ = fit_small_sections([], pts, radius=max(10 * np.pi * r / n, 3.5 * a), noise=a)
        good += len(out) == 1 and _iou(out[0][0], circle) >= 0.9
    assert good >= 0.95 * 40, f"{good} of 40"


def test_a_small_circle_under_heavy_noise_is_not_grown_by_it():
    # noise across the curve of variance σ² makes an algebraic circle fit's r² the
    # points' mean squared distance, r² + σ²: a circle of radius 3 under a band ±1.5
    # grew by a tenth (median of these samples); the points' mean distance from the
    # centre is r
    rng = np.random.default_rng(64)
    r, a = 3.0, 1.5
    circle = _circle(r, 2000)
    errs = []
    for _ in range(20):
        pts = _sample([(circle, True)], rng, hw=a, spacing=2 * np.pi * r / 48)
        out, _ = fit_small_sections([], pts, radius=3.5 * a, noise=a)
        assert len(out) == 1
        errs.append(shapely.Polygon(out[0][0]).area / (np.pi * r * r) - 1.0)
    assert abs(float(np.median(errs))) <= 0.02, f"median area error {np.median(errs):+.3f}"


def test_a_compact_cluster_beside_a_normal_curve_is_not_dropped():
    rng = np.random.default_rng(62)
    big = _circle(25.0, 4000)
    small = _circle(3.0, 2000, c=(45.0, 0.0))
    pts = np.vstack(
        [_sample([(big, True)], rng), _sample([(small, True)], rng, hw=0.45, spacing=0.6)]
    )
    traced = (_trace(big, rng, closed=True), True)
    out, added = fit_small_sections([traced], pts, radius=R, noise=HW)
    assert added == 1 and len(out) == 2 and all(c for _, c in out)
    assert any(p is traced[0] for p, _ in out)  # the normal curve is kept as it was
    ell = next(p for p, _ in out if p is not traced[0])
    assert _iou(ell, small) >= 0.9


@pytest.mark.parametrize("seed", range(3))
def test_two_specks_smaller_than_the_noise_get_a_loop_each_not_the_jump_between(seed):
    # the tips of an ant's antennae in a slab of a scan: 10 points each within 0.4 of
    # their centre, noise 0.2, 9 apart, and the trace's jump from one to the other
    rng = np.random.default_rng([64, seed])
    centres = np.array([[-4.5, 7.3], [4.5, 7.2]])
    pts = np.vstack([c + rng.uniform(-0.3, 0.3, (10, 2)) for c in centres])
    jump = (np.array([[-4.6, 7.3], [0.0, 7.3], [4.9, 7.2]]), False)
    out, added = fit_small_sections([jump], pts, radius=0.85, noise=0.2, band=0.4)
    assert added == 2 and len(out) == 2 and all(c for _, c in out), "two loops, no jump"
    for c in centres:
        loops = [shapely.Polygon(p) for p, _ in out]
        loop = next(g for g in loops if g.contains(shapely.Point(c)))
        assert loop.area <= np.pi * 0.6**2, "a loop the size of its speck"


def test_a_ring_through_two_compact_arcs_of_one_section_is_kept():
    # a hole whose sample has gaps at both sides: linked at one support its two arcs are
    # two compact clusters, but the traced ring runs through both, and it is kept
    rng = np.random.default_rng(65)
    hole = _circle(7.0, 2000)
    arcs = [_circle(7.0, 500, t0, t0 + 2.2) for t0 in (0.47, 0.47 + np.pi)]
    pts = _sample([(a, False) for a in arcs], rng, hw=0.2, spacing=0.6)
    traced = (_trace(hole, rng, closed=True), True)
    out, added = fit_small_sections([traced], pts, radius=3.2, noise=0.2, band=0.4)
    assert added == 0 and len(out) == 1 and out[0][0] is traced[0]


@pytest.mark.parametrize("seed", range(5))
def test_an_open_curve_through_two_compact_arcs_is_kept(seed):
    # an open C (radius 7, 5.2 rad) whose sample falls into two arcs of 2.2 rad with a
    # gap between them, each compact at one support: the traced curve runs along both
    # and is no jump between specks (it was replaced by two ellipses)
    rng = np.random.default_rng([66, seed])
    arcs = [_circle(7.0, 500, t0, t0 + 2.2) for t0 in (0.0, 3.0)]
    pts = _sample([(a, False) for a in arcs], rng, hw=0.2, spacing=0.6)
    traced = (_trace(_circle(7.0, 2000, 0.0, 5.2, endpoint=True), rng), False)
    out, added = fit_small_sections([traced], pts, radius=3.2, noise=0.2, band=0.4)
    assert added == 0 and len(out) == 1 and out[0][0] is traced[0]


def _two_small_circles(rng, hw=1.0):
    """Circles of radius 7 and 8, 4 apart, at random positions with uniform noise hw."""
    a, b = _circle(7.0, 2000), _circle(8.0, 2000, c=(19.0, 0.0))
    return a, b, _sample([(a, True), (b, True)], rng, hw=hw)


@pytest.mark.parametrize("seed", range(5))
def test_small_rings_traced_inside_their_bends_beside_each_other_are_fitted(seed):
    # two small circles a support apart (so not fitted whole as isolated clusters),
    # traced 12 % inside their bends (R^2 / 6r and the chords): each gets its fit
    rng = np.random.default_rng([67, seed])
    a, b, pts = _two_small_circles(rng)
    ctr_b = np.array([19.0, 0.0])
    traced = [(0.88 * a[::100], True), (ctr_b + 0.88 * (b[::100] - ctr_b), True)]
    out, n = refit_small_rings(traced, pts, radius=4.5, noise=1.0, band=2.0)
    assert n == 2 and len(out) == 2 and all(c for _, c in out)
    assert _iou(out[0][0], a) >= 0.9 and _iou(out[1][0], b) >= 0.9


@pytest.mark.parametrize("seed", range(5))
def test_two_small_rings_fitted_side_by_side_stay_clear_of_each_other(seed):
    # two small circles 0.3 apart (well within the band), traced 12 % inside: each fit
    # grows back to its circle, and the second must keep clear of the first's fit, not
    # only of the ring it replaced
    rng = np.random.default_rng([70, seed])
    a, b = _circle(7.0, 2000), _circle(8.0, 2000, c=(15.3, 0.0))
    pts = _sample([(a, True), (b, True)], rng, hw=1.0)
    ctr_b = np.array([15.3, 0.0])
    traced = [(0.88 * a[::100], True), (ctr_b + 0.88 * (b[::100] - ctr_b), True)]
    out, _ = refit_small_rings(traced, pts, radius=4.5, noise=1.0, band=2.0)
    ra, rb = (shapely.LinearRing(p) for p, _ in out)
    assert ra.distance(rb) >= 0.25 * 2.0


def test_small_squares_traced_with_their_corners_keep_their_rings():
    # two small squares 3 apart, traced with their corners: an ellipse fits their points
    # worse, so neither ring is replaced
    rng = np.random.default_rng(68)
    sq = np.array([[0.0, 0], [10, 0], [10, 10], [0, 10]])
    sq2 = sq + np.array([13.0, 0.0])
    pts = _sample([(sq, True), (sq2, True)], rng, hw=0.2, spacing=0.5)
    traced = [(sq, True), (sq2, True)]
    out, n = refit_small_rings(traced, pts, radius=4.5, noise=0.2, band=0.4)
    assert n == 0 and out[0][0] is sq and out[1][0] is sq2


def test_a_small_ring_through_a_split_crossing_keeps_its_ring():
    # the inner loop of a limacon ends in a tip at the crossing, where the outer loop
    # meets it: its vertex there stays
    rng = np.random.default_rng(69)
    a, b, pts = _two_small_circles(rng)
    traced = [(0.88 * a[::100], True), (b[::100], True)]
    pin = 0.88 * a[0]
    out, _ = refit_small_rings(traced, pts, radius=4.5, noise=1.0, band=2.0, pins=pin[None])
    assert out[0][0] is traced[0][0]


@pytest.mark.parametrize("seed", range(3))
def test_a_short_stroke_of_points_gets_no_ellipse(seed):
    rng = np.random.default_rng([63, seed])
    stroke = np.array([[0.0, 0.0], [10.0, 0.0]])
    pts = _sample([(stroke, False)], rng, hw=0.2, spacing=1 / 3)
    out, added = fit_small_sections([], pts, radius=R, noise=0.2)
    assert added == 0 and out == []


def test_a_loop_traced_past_its_start_through_a_sparse_stretch_closes():
    # a circle of radius 20 traced once round and on for 0.5 rad more through a sparse
    # stretch (steps of ~4, the support there), the overshoot 1 outside the start's
    # trace: the closing chord crosses the curve, and the cut needed is beyond one R
    a = np.concatenate([np.linspace(0.0, 2 * np.pi, 80, endpoint=False), [2 * np.pi + 0.2]])
    a = np.concatenate([a, 2 * np.pi + np.array([0.35, 0.5])])
    r = np.where(a > 2 * np.pi, 21.0, 20.0)
    p = np.column_stack([r * np.cos(a), r * np.sin(a)])
    p[:3] = np.column_stack([20.6 * np.cos(a[:3] - 0.05), 20.6 * np.sin(a[:3] - 0.05)])
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    pts = np.column_stack([20 * np.cos(t), 20 * np.sin(t)])
    res = close_curves([(p, False)], pts, radius=1.0, band=0.3, delta=0.3, closed=True)
    assert [c for _, c in res.curves] == [True], res.unclosed
    ring = shapely.LinearRing(res.curves[0][0])
    assert ring.is_simple and abs(shapely.Polygon(ring).area / (np.pi * 400) - 1) < 0.03


# a plate's boundary traced from the top of a slot's wall, down the slot, round the
# plate, and on across the slot's mouth: the end runs beside the stretch after the slot
_SLOTTED = np.array(
    [
        [10.0, 24],
        [10, 10],
        [13, 10],
        [13, 25],
        [40, 25],
        [40, 0],
        [0, 0],
        [0, 25],
        [10, 25],
        [15, 25.05],
    ]
)


def test_an_end_run_across_a_slots_mouth_does_not_cut_the_slot_away():
    from ellipca_cli.topology.closure import _close_overlap

    # the head the overlap rule would cut is the slot's walls, 10 from the rest of the
    # ring: not a stretch traced twice, so the curve is not closed that way
    assert _close_overlap(_SLOTTED, 0.5, 2.0, []) is None


def test_a_head_traced_twice_is_cut_where_another_curve_runs_beside_it():
    from ellipca_cli.topology.closure import _close_overlap

    # the same head, with another curve along the slot's walls: it was traced twice
    twin = shapely.LineString(_SLOTTED[:4] + np.array([0.2, 0.0]))
    ring = _close_overlap(_SLOTTED, 0.5, 2.0, [twin])
    assert ring is not None and len(ring) == len(_SLOTTED) - 4
    assert shapely.LinearRing(ring).is_simple


@pytest.mark.parametrize("neighbour", [False, True], ids=["alone", "edge-beyond"])
@pytest.mark.parametrize("theta", [60, 90, 120])
def test_two_sides_traced_a_little_past_their_corner_meet_there(theta, neighbour):
    # a triangle's apex: both sides were traced up to the corner and each ran a little
    # past it (less than the noise band), so each end lies behind the other's line; the
    # corner is where the two sides meet, and it costs next to nothing (the slot-mouth
    # picture of a slotted plate, where a dearer bridge took one of these ends first)
    # with `neighbour`, another section's edge continues side a's line 3 beyond the
    # apex (the far side of a narrow mouth): only one end runs on, still a corner
    rng = np.random.default_rng(theta)
    ring = _corner_polygon(theta, True)
    pts = _sample([(ring, True)], rng, hw=0.1)
    a, b = ring[1] / np.hypot(*ring[1]), ring[2] / np.hypot(*ring[2])
    if neighbour:
        n, p0 = np.array([a[1], -a[0]]), -3.0 * a
        sq = np.array([p0, p0 - 20 * a, p0 - 20 * a + 20 * n, p0 + 20 * n])
        if shapely.Polygon(sq).intersects(shapely.Polygon(ring)):
            sq = np.array([p0, p0 - 20 * a, p0 - 20 * a - 20 * n, p0 - 20 * n])
        pts = np.vstack([pts, _sample([(sq, True)], rng, hw=0.1)])
    side_a = _trace(np.vstack([ring[1], -0.4 * a]), rng, jitter=0.0)  # down side a, past 0
    side_b = _trace(np.vstack([-0.4 * b, ring[2]]), rng, jitter=0.0)  # from past 0 up side b
    rest = _trace(np.vstack([ring[2] + 2 * (ring[1] - ring[2]) / 40, ring[1]]), rng, jitter=0.0)
    res = _close([(side_a, False), (side_b, False), (rest, False)], pts, closed=True)
    closed = _closed_curves(res)
    assert len(closed) == 1 and res.kinds["corner"] >= 1
    assert float(np.hypot(*closed[0].T).min()) <= 0.1, "the corner vertex is at the apex"
    _disjoint_and_simple(res.curves)


@pytest.mark.parametrize("past", [0.3, 0.9])
@pytest.mark.parametrize("gap", [2.0, 4.0])
def test_strands_traced_a_little_past_a_crossing_are_joined_through_it(past, gap):
    # an X of two straight strands, sampled through the crossing; each strand traced
    # `past` beyond the crossing point, its other half starting `gap` later: the ends
    # lie behind each other's line as at a corner, but the sample runs on beyond them
    rng = np.random.default_rng(1)
    h, v = np.array([[-30.0, 0], [30, 0]]), np.array([[0.0, -30], [0, 30]])
    pts = _sample([(h, False), (v, False)], rng)
    a1 = np.column_stack([np.linspace(-30, past, 40), np.zeros(40)])
    a2 = np.column_stack([np.linspace(past + gap, 30, 40), np.zeros(40)])
    b1, b2 = a1[:, ::-1].copy(), a2[:, ::-1].copy()
    res = _close([(a1, False), (a2, False), (b1, False), (b2, False)], pts)
    for end_a, end_b in (((-30, 0), (30, 0)), ((0, -30), (0, 30))):
        assert any(
            np.all(np.isclose(p, end_a), axis=1).any()
            and np.all(np.isclose(p, end_b), axis=1).any()
            for p, _ in res.curves
        ), f"the strand from {end_a} to {end_b} is not joined straight through"
    assert res.kinds["corner"] == 0


def test_force_close_keeps_the_largest_region_a_hooked_curve_bounds():
    from ellipca_cli.topology.closure import force_close

    # the ends hook past each other: the chord would cross the curve
    p = np.array([[0.0, 0], [10, 0], [10, 10], [0, 10], [0, 2], [3, -1]])
    other = np.array([[20.0, 0], [30, 0]])  # a segment bounds no region
    out, forced = force_close([(p, False), (other, False)], radius=1.0, band=0.2)
    assert forced == [0] and out[0][1] and not out[1][1]
    ring = shapely.LinearRing(out[0][0])
    assert ring.is_simple and abs(shapely.Polygon(ring).area - 98) < 1
    # one whose region would touch another curve is left open
    blocker = np.array([[5.0, 5], [5, 20]])
    out, forced = force_close([(p, False), (blocker, False)], radius=1.0, band=0.2)
    assert forced == [] and not out[0][1]


def test_force_close_leaves_a_spiral_and_a_there_and_back_stretch_open():
    from ellipca_cli.topology.closure import force_close

    # a spiral of 1.7 turns: the largest region of it and its chord drops the inner
    # turn; a stretch traced there and back, 0.1 apart: a sliver, not a section
    t = np.linspace(0.0, 1.7 * 2 * np.pi, 400)
    spiral = np.column_stack([np.cos(t), np.sin(t)]) * (20.0 + 8.0 * t / (2 * np.pi))[:, None]
    x = np.linspace(0.0, 30.0, 60)
    back = np.vstack(
        [np.column_stack([x, np.zeros(60)]), np.column_stack([x[::-1], np.full(60, 0.1)])]
    )
    for p in (spiral, back):
        out, forced = force_close([(p, False)], radius=2.0, band=0.5)
        assert forced == [] and not out[0][1]

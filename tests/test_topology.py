import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ellipca_cli.contour import Contour
from ellipca_cli.errors import InputError, NoCurveWarning
from ellipca_cli.metrics import curve_hausdorff, topology_counts
from ellipca_cli.params import SplitMode, TopologyParams, Tuning
from ellipca_cli.reconstruction import reconstruct, reconstruct_slice
from ellipca_cli.stack import reconstruct_with_prior
from ellipca_cli.synth import CURVES, sample_contours
from ellipca_cli.topology import (
    check_manifold,
    find_crossings,
    integrate,
    join_fragments,
    resolve_crossings,
)

from .conftest import ring


def sample(name, noise=1.0, seed=0, model="uniform"):
    cv = CURVES[name]
    rng = np.random.default_rng(seed)
    p = sample_contours(cv.curves, spacing=1.0, noise=noise, noise_model=model, rng=rng)
    return p[rng.permutation(len(p))], cv


def test_join_closes_a_ring_split_in_pieces():
    r = ring(r=30, n=120)
    res = integrate([r[:50], r[49:100], r[99:]], radius=2.0, band=0.5)
    assert topology_counts(res.contours) == (1, 0)
    assert res.stats["joined_curves"] == 1


def _notched_ring(gap_deg, n=200, r=30.0):
    """A ring whose two ends meet at a sharp inward notch (a saddle's V), gap_deg apart."""
    t = np.linspace(np.radians(gap_deg / 2), 2 * np.pi - np.radians(gap_deg / 2), n)
    rad = r - 12.0 * np.exp(-(((t - np.pi) % (2 * np.pi) - np.pi) ** 2) / 0.02)
    return np.column_stack([rad * np.cos(t), rad * np.sin(t)])


def test_a_loop_whose_ends_run_along_each_other_closes():
    # the tracer overshoots its own start by a few radii: the ends lie along each other,
    # farther apart than the join distance, and the doubled stretch must go
    t = np.linspace(0.0, 2 * np.pi + 0.45, 140)  # 13.5 = 2.7 R doubled
    p = np.column_stack([30 * np.cos(t), 30 * np.sin(t)])
    R = 5.0
    assert np.hypot(*(p[-1] - p[0])) > 2.5 * R  # beyond the join distance
    res = integrate([p], radius=R, band=1.0)
    assert topology_counts(res.contours) == (1, 0)
    c = res.contours[0]
    assert curve_hausdorff([c], [(ring(r=30, n=400), True)], step=0.25) < 0.5
    assert res.stats["crossings_split"] == 0
    # an open arc whose ends merely come close is not a loop
    arc = p[(t > 0.3) & (t < 2 * np.pi - 0.3)]
    res = integrate([arc], radius=R, band=1.0)
    assert topology_counts(res.contours) == (0, 1)


def test_join_merges_overlapping_ends_without_doubling():
    r = ring(r=30, n=120)
    # the same stretch (vertices 40..60) traced by both fragments
    curves = join_fragments([r[:44], r[40:]], 2.0, TopologyParams())  # 40..43 twice
    assert len(curves) == 1 and curves[0][1]
    assert len(curves[0][0]) <= 125  # ~ one copy of each vertex
    assert not check_manifold([Contour(curves[0][0], closed=True)])


def test_crossings_are_found_within_and_between_curves():
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False) + 0.003  # no vertex on the node
    eight = np.column_stack([np.sin(t), np.sin(t) * np.cos(t)]) * 50
    assert len(find_crossings([(eight, True)])) == 1
    a, b = ring(-20, 0, 30), ring(20, 0, 30)
    assert len(find_crossings([(a, True), (b, True)])) == 2


@pytest.mark.parametrize(("split", "expected"), [("left", (2, 0)), ("right", (1, 0))])
def test_figure_eight_split_setting(split, expected):
    p, _ = sample("figure_eight", noise=1.0)
    cs = reconstruct(p, split=split)
    assert topology_counts(cs) == expected
    assert not check_manifold(cs)


def test_figure_eight_exact_split_counts():
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False) + 0.003
    eight = np.column_stack([100 * np.sin(t), 60 * np.sin(t) * np.cos(t)])
    for split, n in (("left", 2), ("right", 1)):
        out, xs = resolve_crossings([(eight, True)], split=SplitMode(split), R=2.0)
        assert len(xs) == 1 and xs[0].rule == split
        assert len(out) == n
        cs = [Contour(q, closed=c) for q, c in out]
        assert not check_manifold(cs)


def test_limacon_with_inner_loop():
    p, cv = sample("limacon", noise=1.0)
    cs = reconstruct(p)
    assert topology_counts(cs) in cv.accept
    assert not check_manifold(cs)
    assert curve_hausdorff(cs, cv.curves, step=0.25) <= 1.0 + 1.0  # noise + 1 δn


def test_two_circles_crossing_twice():
    p, cv = sample("two_circles_crossing", noise=1.0)
    cs = reconstruct(p)
    assert topology_counts(cs) in cv.accept
    assert not check_manifold(cs)


def test_nearly_touching_circles_stay_two():
    p, _cv = sample("two_circles_touching", noise=1.0, seed=1)
    cs = reconstruct(p)
    assert topology_counts(cs) == (2, 0)
    assert [c.depth for c in cs] == [0, 0]


def test_nested_circles_depth_and_orientation():
    p, _ = sample("nested_circles", noise=1.0)
    cs = reconstruct(p)
    assert topology_counts(cs) == (2, 0)
    outer, inner = cs
    assert (outer.depth, inner.depth) == (0, 1)
    assert inner.parent == 0 and outer.parent is None
    assert outer.area > 0 > inner.area  # counter-clockwise material, clockwise hole


def test_open_curve_crossing_itself():
    p, cv = sample("open_self_crossing", noise=1.0)
    cs = reconstruct(p)
    assert topology_counts(cs) in cv.accept
    assert not check_manifold(cs)
    assert any(not c.closed for c in cs)


def test_integration_does_not_trust_input_winding():
    # a clockwise outer ring must come out counter-clockwise
    cs = integrate([ring(r=30, n=150, ccw=False)], radius=2.0, band=0.5).contours
    assert cs[0].area > 0


def test_check_manifold_reports_crossing_contours():
    a = Contour(ring(-5, 0, 10), closed=True)
    b = Contour(ring(5, 0, 10), closed=True)
    assert check_manifold([a, b]) == ["contours 0 and 1 intersect"]


def test_unknown_parameter_lists_valid_ones():
    with pytest.raises(InputError, match=r"unknown parameter.*valid: .*radius"):
        reconstruct(np.zeros((5, 2)), radiu=3)
    with pytest.raises(InputError, match="split must be one of 'auto', 'left', 'right'"):
        reconstruct(np.zeros((5, 2)), split="up")


def test_reference_region_picks_the_split():
    import shapely

    t = np.linspace(0, 2 * np.pi, 400, endpoint=False) + 0.003
    eight = np.column_stack([100 * np.sin(t), 60 * np.sin(t) * np.cos(t)])
    # neighbours say: one peanut whose waist spans the node -> one loop
    left = shapely.Polygon(np.vstack([[0, 0], eight[eight[:, 0] < 0]]))
    right = shapely.Polygon(np.vstack([[0, 0], eight[eight[:, 0] > 0]]))
    lobes = shapely.union(left.buffer(-0.5), right.buffer(-0.5))
    blob = shapely.union(lobes, shapely.box(-60, -1, 60, 1))
    out, xs = resolve_crossings([(eight, True)], split=SplitMode.AUTO, R=5.0, reference=blob)
    assert xs[0].reason == "neighbours" and len(out) == 1
    # neighbours say: two separate lobes -> two loops
    out2, xs2 = resolve_crossings([(eight, True)], split=SplitMode.AUTO, R=5.0, reference=lobes)
    assert xs2[0].reason == "neighbours" and len(out2) == 2


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
@given(
    arrays(np.float64, st.tuples(st.integers(0, 300), st.just(2)), elements=finite),
    st.sampled_from([1e-6, 1.0, 1e5]),
)
def test_any_input_gives_a_manifold(points, scale):
    # the integration itself yields the manifold: the last-resort guard, which drops
    # curves until the set is simple and disjoint, has nothing to drop (an empty output
    # would pass the manifold check; a dropped curve would not pass this one)
    res = reconstruct_slice(points * scale)
    assert res.integration.stats["guard_dropped"] == 0
    assert not check_manifold(res.contours)
    for c in res.contours:
        assert not c.closed or len(c.points) >= 3


@settings(
    max_examples=12,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
@given(
    st.lists(
        st.tuples(st.floats(12.0, 40.0), st.floats(-0.4, 0.4), st.floats(-0.4, 0.4)),
        min_size=1,
        max_size=3,
    ),
    st.sampled_from([0.5, 1.0, 2.0]),
    st.sampled_from([1e-3, 1.0, 1e4]),
    st.integers(0, 2**31 - 1),
)
def test_separate_curves_give_a_manifold_that_explains_every_curve(circles, noise, scale, seed):
    # circles on a grid of 100 δn cells (radius ≤ 40, jitter ≤ 0.4·(50 − r): at least
    # 10 δn + 2·noise between any two), so the true curves are disjoint and nothing
    # should drop; every one must come out as a contour within noise + 1 δn of it
    truth = []
    for k, (r, jx, jy) in enumerate(circles):
        room = 50.0 - r - 5.0
        cx, cy = 100.0 * k + jx * room, jy * room
        truth.append((ring(cx, cy, r, n=int(8 * r)), True))
    rng = np.random.default_rng(seed)
    pts = sample_contours(truth, spacing=1.0, noise=noise, rng=rng)
    res = reconstruct_slice(pts[rng.permutation(len(pts))] * scale)
    assert res.integration.stats["guard_dropped"] == 0
    assert not check_manifold(res.contours)
    for p, _ in truth:
        best = min(
            (
                curve_hausdorff([(c.points / scale, c.closed)], [(p, True)], step=0.25)
                for c in res.contours
            ),
            default=np.inf,
        )
        assert best <= noise + 1.0


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1), st.sampled_from(["circle", "nested_circles", "sine_arc"]))
def test_same_input_same_output_shuffle_same_topology(seed, name):
    p, _ = sample(name, noise=1.5, seed=seed % 1000)
    a, b = reconstruct(p), reconstruct(p)
    assert len(a) == len(b)
    for ca, cb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ca.points, cb.points)
    perm = np.random.default_rng(seed).permutation(len(p))
    c = reconstruct(p[perm])
    assert topology_counts(c) == topology_counts(a)


def test_clusters_duplicates_and_collinear_points():
    rng = np.random.default_rng(3)
    clusters = np.vstack([rng.normal(c, 0.1, (40, 2)) for c in ((0, 0), (50, 0), (0, 50))])
    for pts in (
        clusters,
        np.repeat(ring(r=20, n=100), 3, axis=0),
        np.column_stack([np.arange(50.0), np.arange(50.0)]),
    ):
        cs = reconstruct(pts)
        assert not check_manifold(cs)


def _fingers(gap, noise, seed):
    """Three circles of radius 14 in a row, ``gap`` apart (the hand's fingers)."""
    curves = [(ring(r=14.0, n=200) + np.array([cx, 0.0]), True) for cx in (-28 - gap, 0, 28 + gap)]
    rng = np.random.default_rng(seed)
    return sample_contours(curves, spacing=1.0, noise=noise, rng=rng), curves


@pytest.mark.parametrize("seed", range(4))
def test_prior_separates_curves_the_tracer_merges(seed):
    pts, curves = _fingers(3.0, 1.0, seed)
    res = reconstruct_slice(pts)
    # a neighbour's contours: the same fingers, 10 % smaller and shifted by 1.5
    prior = [Contour(0.9 * (p - p.mean(0)) + p.mean(0) + 1.5, closed=True) for p, _ in curves]
    cs = reconstruct_with_prior(pts, prior, res.trace.scale)
    assert cs is not None and topology_counts(cs) == (3, 0)
    assert check_manifold(cs) == []
    assert curve_hausdorff(cs, curves, step=0.25) <= 1.0 + 1.0  # noise + 1 δn


def test_prior_that_does_not_fit_is_refused():
    # one wide ring sampled; the prior says two small rings side by side (a genuine
    # merge between the slices): the groups are open arcs, not closed curves
    rng = np.random.default_rng(0)
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    big = [(np.column_stack([30 * np.cos(t), 14 * np.sin(t)]), True)]
    pts = sample_contours(big, spacing=1.0, noise=1.0, rng=rng)
    prior = [Contour(ring(r=12.0, n=80) + np.array([cx, 0.0]), closed=True) for cx in (-15, 15)]
    sc = reconstruct_slice(pts).trace.scale
    assert reconstruct_with_prior(pts, prior, sc) is None
    # a prior of one contour cannot separate anything
    assert reconstruct_with_prior(pts, prior[:1], sc) is None


def test_a_spur_between_two_branches_is_dropped_a_lone_arc_is_kept():
    rng = np.random.default_rng(0)
    t = np.linspace(-80, 80, 160)  # (no vertex at the crossing itself)
    a = np.column_stack([t, 0.27 * t])  # two lines crossing at 30°
    b = np.column_stack([t, -0.27 * t])
    lone = np.column_stack([np.linspace(0, 20, 21), np.full(21, 60.0)])  # short, alone
    pts = sample_contours([(a, False), (b, False), (lone, False)], noise=1.0, rng=rng)
    spur = np.column_stack([np.linspace(-16, -6, 11), np.zeros(11)])  # between the bands
    res = integrate([a, b, spur, lone], radius=5.0, band=2.0, points=pts)
    assert res.stats["spurs_dropped"] == 1
    assert topology_counts(res.contours) == (0, 3)  # the crossing split in two, the arc
    kept = [c.points for c in res.contours]
    assert any(np.allclose(p[:, 1], 60.0) for p in kept)  # the lone arc stays
    assert not any(np.allclose(p[:, 1], 0.0) for p in kept)


def test_a_second_trace_a_step_beside_a_closed_contour_of_clustered_vertices_is_dropped():
    # a square sampled as clusters of near-duplicates 1 apart (a mesh's vertices): the
    # band (0.02) is far below the spacing, and a second, open trace of one side runs
    # half a step beside it. Once the slice is closed, each curve explains the points
    # within its own step, so the second trace explains nothing new and goes; an open
    # arc with points of its own stays
    from ellipca_cli.topology.cleanup import _drop_spurs

    rng = np.random.default_rng(5)
    side = np.arange(0.0, 20.0, 1.0)
    ring = np.vstack(
        [
            np.column_stack([side, np.zeros_like(side)]),
            np.column_stack([np.full_like(side, 20.0), side]),
            np.column_stack([20.0 - side, np.full_like(side, 20.0)]),
            np.column_stack([np.zeros_like(side), 20.0 - side]),
        ]
    )
    arc = np.column_stack([np.arange(0.0, 15.0, 1.0), np.full(15, 40.0)])
    pts = np.vstack([np.repeat(ring, 5, axis=0), np.repeat(arc, 5, axis=0)])
    pts = pts + rng.uniform(-0.01, 0.01, pts.shape)
    second = np.column_stack([np.arange(2.0, 18.0, 1.0), np.full(16, 0.5)])
    curves = [(ring, True), (second, False), (arc, False)]
    out, dropped = _drop_spurs(curves, pts, 0.02, 0.1, any_length=True)
    assert dropped == 1
    assert [len(p) for p, _ in out] == [len(ring), len(arc)]


def test_a_crossing_through_a_vertex_of_both_passes_resolves_into_simple_curves():
    # a figure-eight whose node is a vertex of both passes (t = 0 on both segments):
    # the raw node vertex must not stay in both passes, or they touch there
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    eight = np.column_stack([10 * np.sin(2 * t), 10 * np.sin(t)])
    assert np.count_nonzero(np.hypot(*eight.T) < 1e-12) == 2
    for rule in (SplitMode.LEFT, SplitMode.RIGHT, SplitMode.AUTO):
        out, xs = resolve_crossings([(eight, True)], split=rule, R=1.0)
        assert len(xs) == 1
        assert not check_manifold([Contour(p, closed=c) for p, c in out]), rule


@pytest.mark.parametrize(
    "bad", [{"pinch_window": (3.0, 1.0)}, {"pinch_window": (0.0, 3.0)}, {"pinch_window": (1.0,)},
            {"pinch_gap": -1.0}]
)  # fmt: skip
def test_pinch_tuning_is_checked_and_named(bad):
    with pytest.raises(InputError, match=next(iter(bad))):
        Tuning(**bad)


def test_coarse_factors_are_checked_and_named():
    from ellipca_cli.params import Tuning

    for bad in [(0.5, 2.0), (3.0, 1.5), (-1.0,)]:
        with pytest.raises(InputError, match="coarse_factors"):
            Tuning(coarse_factors=bad)
    with pytest.raises(InputError, match="coarse_max_radius"):
        Tuning(coarse_max_radius=0.0)
    assert Tuning(coarse_factors=()).coarse_factors == ()  # the retry off


def test_reconstruct_takes_points_of_one_plane_with_their_z():
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    xy = np.column_stack([30 * np.cos(t), 30 * np.sin(t)])
    flat = reconstruct(xy)
    with_z = reconstruct(np.column_stack([xy, np.full(len(xy), 4.0)]))
    assert len(with_z) == len(flat) == 1
    np.testing.assert_array_equal(with_z[0].points, flat[0].points)


def test_reconstruct_refuses_points_whose_z_varies_and_says_so():
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    pts = np.column_stack([30 * np.cos(t), 30 * np.sin(t), t])
    with pytest.raises(InputError, match=r"shape \(300, 3\) must be one slice.*z spreads over 6.2"):
        reconstruct(pts)


def test_reconstruct_says_why_two_points_give_no_curve():
    with pytest.warns(NoCurveWarning, match="2 points are too few to trace"):
        assert reconstruct(np.array([[0.0, 0.0], [1.0, 1.0]])) == []

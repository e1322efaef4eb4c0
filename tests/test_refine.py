"""Refinement (ellipca_cli.refine): contours sit on the curve, corners stay, topology holds."""

from pathlib import Path

import numpy as np
import pytest
import shapely
import shapely.affinity

from ellipca_cli.contour import Contour
from ellipca_cli.io import read_slice
from ellipca_cli.params import TopologyParams
from ellipca_cli.reconstruction import reconstruct_slice
from ellipca_cli.refine import refine_contours


def _ring(r, n=60, c=(0.0, 0.0)):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([c[0] + r * np.cos(t), c[1] + r * np.sin(t)])


def _annulus(rng, r, hw, n):
    a = rng.uniform(0, 2 * np.pi, n)
    rad = r + rng.uniform(-hw, hw, n)
    return np.column_stack([rad * np.cos(a), rad * np.sin(a)])


def test_a_contour_inside_its_bend_moves_back_onto_the_curve():
    # a traced circle shrunk by the support's centroid bias (0.4 inside, radius 10)
    rng = np.random.default_rng(1)
    pts = _annulus(rng, 10.0, 0.5, 3000)
    res = refine_contours([Contour(_ring(9.6), True)], pts, radius=3.0, band=1.0)
    r = np.hypot(*res.contours[0].points.T)
    assert abs(r.mean() - 10.0) <= 0.05  # a tenth of the noise half-width
    assert r.std() <= 0.1
    assert res.moved == 60 and res.kept == 0 and 0.35 <= res.mean_displacement <= 0.45


def test_reconstruction_has_no_bias_inside_bends():
    # radius 1 sampled by 400 points at random angles, noise ±0.1: without refinement the
    # contour sits about 0.02 inside (a fifth of the noise); a user needs the bias well
    # below the noise, here at most a tenth of it
    bias = {True: [], False: []}
    for seed in range(8):
        pts = _annulus(np.random.default_rng([7, seed]), 1.0, 0.1, 400)
        for on in (True, False):
            res = reconstruct_slice(pts, topology_params=TopologyParams(closed=True, refine=on))
            (c,) = res.contours
            bias[on].append(float(np.mean(np.hypot(*c.points.T) - 1.0)))
    assert abs(np.mean(bias[True])) <= 0.01, bias[True]
    assert abs(np.mean(bias[True])) < abs(np.mean(bias[False]))


def test_corner_vertices_stay_where_they_are():
    # a square whose sides' points lie 0.3 outside the contour: the sides move out, the
    # corner vertices (a right angle) and their neighbours within R stay
    rng = np.random.default_rng(3)
    sq = np.array([[0.0, 0], [20, 0], [20, 20], [0, 20]])
    from ellipca_cli.geometry import densify

    contour = densify(sq, closed=True, step=1.0)[:-1]
    t = rng.uniform(0, 80, 3000)
    side = (t // 20).astype(int)
    u = t % 20
    base = sq[side] + (sq[(side + 1) % 4] - sq[side]) * (u / 20)[:, None]
    outward = np.array([[0, -1], [1, 0], [0, 1], [-1, 0]], dtype=float)[side]
    pts = base + outward * (0.3 + rng.uniform(-0.2, 0.2, len(t)))[:, None]
    res = refine_contours([Contour(contour, True)], pts, radius=3.0, band=1.0)
    out = res.contours[0].points
    for q in sq:  # the corners are still vertices, where they were
        assert float(np.hypot(*(out - q).T).min()) <= 1e-9
    ring = shapely.LinearRing(out)
    for m in ([10.0, -0.3], [20.3, 10.0], [10.0, 20.3], [-0.3, 10.0]):  # the sides moved out
        assert ring.distance(shapely.Point(m)) <= 0.1
    # straight sides need no vertex between the corners' neighbourhoods
    assert res.vertices_in == len(contour) and res.vertices_out < 0.5 * len(contour)


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_a_tight_bend_traced_by_few_vertices_is_refined_onto_it(seed):
    # a circle of radius 10 traced by a 9-gon 0.7 inside it, its vertices at random
    # angles (each turns by 40° on average, some by 60°: sharper than refine_corner_deg,
    # as a trace a support apart round a tight bend at random positions does); the
    # points say bend, not corners: the contour moves onto the circle and its chords
    # are split, so the region is the circle's within the 1 % (issue 12)
    rng = np.random.default_rng(seed)
    pts = _annulus(rng, 10.0, 0.5, 600)
    a = np.sort(
        rng.uniform(0, 2 * np.pi, 1)[0]
        + np.linspace(0, 2 * np.pi, 9, endpoint=False)
        + rng.uniform(-0.2, 0.2, 9)
    )
    coarse = 9.3 * np.column_stack([np.cos(a), np.sin(a)])
    res = refine_contours([Contour(coarse, True)], pts, radius=3.0, band=1.0)
    out = res.contours[0].points
    area = shapely.Polygon(out).area / (np.pi * 100.0)
    assert abs(area - 1.0) <= 0.01, f"area ratio {area:.4f}"
    assert res.moved == 9 and res.vertices_out > 9


def test_a_vertex_where_a_crossing_was_split_stays_put():
    # the same bend traced by an even 9-gon 0.7 inside (each vertex turns by 40°): its
    # points say bend, so every vertex moves out; but where the integration split a
    # crossing (a pin) the vertex is a corner of the loop by construction, and it stays
    rng = np.random.default_rng(5)
    pts = _annulus(rng, 10.0, 0.5, 600)
    a = np.linspace(0, 2 * np.pi, 9, endpoint=False)
    coarse = 9.3 * np.column_stack([np.cos(a), np.sin(a)])
    free = refine_contours([Contour(coarse, True)], pts, radius=3.0, band=1.0)
    pinned = refine_contours([Contour(coarse, True)], pts, radius=3.0, band=1.0, pins=[coarse[0]])
    assert float(np.hypot(*(free.contours[0].points - coarse[0]).T).min()) >= 0.3
    assert float(np.hypot(*(pinned.contours[0].points - coarse[0]).T).min()) <= 1e-12
    assert free.moved == 9 and pinned.moved == 8


def test_refinement_never_makes_two_contours_touch():
    # two boxes 0.4 apart whose facing sides' points both lie in the gap's middle: each
    # side alone would move onto them and the boxes would touch
    rng = np.random.default_rng(5)
    lower = np.array([[0.0, -10], [20, -10], [20, 0], [0, 0]])
    upper = np.array([[0.0, 0.4], [20, 0.4], [20, 10], [0, 10]])
    from ellipca_cli.geometry import densify

    cs = [Contour(densify(b, closed=True, step=1.0)[:-1], True) for b in (lower, upper)]
    x = rng.uniform(1, 19, 400)
    pts = np.column_stack([x, 0.2 + rng.uniform(-0.05, 0.05, 400)])
    res = refine_contours(cs, pts, radius=3.0, band=1.0)
    a, b = (shapely.LinearRing(c.points) for c in res.contours)
    assert a.is_simple and b.is_simple and not a.intersects(b)
    assert [np.sign(shapely.Polygon(c.points).area) for c in res.contours] == [1.0, 1.0]


def test_touching_check_sees_every_contour_as_refined_so_far():
    # the check looks only at the contours an STRtree of their input geometry puts near
    # the query (grown by the margin); it must answer as a test against every other
    # contour's current geometry does, after contours moved by up to half the margin
    from ellipca_cli.refine import _Others

    rng = np.random.default_rng(6)

    def ring(c, r):
        return shapely.LinearRing(_ring(r, 24, c))

    geoms = [ring(rng.uniform(0, 100, 2), rng.uniform(1, 3)) for _ in range(200)]
    others = _Others(geoms, margin=2.0)
    current = list(geoms)
    answers = []
    for _ in range(400):
        j = int(rng.integers(200))  # contour j is refined: it moves by up to 1
        moved = shapely.affinity.translate(current[j], *rng.uniform(-0.7, 0.7, 2))
        others.geoms[j] = current[j] = moved
        k = int(rng.integers(200))
        # a probe near contour k, often crossing it: k itself does not count
        g = ring(
            np.asarray(current[k].centroid.coords[0]) + rng.uniform(-2, 2, 2), rng.uniform(1, 4)
        )
        want = any(g.intersects(o) for i, o in enumerate(current) if i != k)
        assert others.touch(g, k) == want
        answers.append(want)
    assert 0.2 < np.mean(answers) < 0.8  # both answers were exercised


def test_touching_check_sees_a_contour_that_rose_past_the_margin():
    # a chord split over a bend may rise farther from the input than a vertex may move:
    # the margin grows to what a refined contour's farthest point is from its input, so
    # a probe there still finds it
    from ellipca_cli.refine import _Others

    a = shapely.LinearRing([(0, 0), (10, 0), (10, 1), (0, 1)])
    b = shapely.LinearRing([(20, 0), (30, 0), (30, 1), (20, 1)])
    others = _Others([a, b], margin=2.0)
    risen = shapely.LinearRing([(0, 0), (10, 0), (10, 1), (5, 6), (0, 1)])  # 5 above a
    others.update(0, risen)
    probe = shapely.LinearRing([(4, 5.5), (6, 5.5), (6, 8), (4, 8)])
    assert others.margin >= 5.0 - 1e-9
    assert others.touch(probe, 1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_corner_where_two_arcs_meet_stays_sharp(seed):
    # a lens: two arcs of radius 15 meeting at 74° tips, its points 0.3 outside the
    # contour; each side is an arc (no line fits it), but two arcs are still a corner:
    # the tips stay where they are while the sides move out
    from ellipca_cli.geometry import densify

    r, h = 15.0, 9.0
    th = np.arccos(h / r)
    t = np.linspace(-th, th, int(2 * th * r / 1.5) + 1)
    a1 = np.column_stack([-h + r * np.cos(t), r * np.sin(t)])
    a2 = np.column_stack([h - r * np.cos(t), -r * np.sin(t)])
    lens = np.vstack([a1, a2[1:-1]])
    rng = np.random.default_rng(seed)
    d = densify(lens, closed=True, step=0.01)
    pts = d[rng.integers(0, len(d) - 1, 1500)]
    ang = rng.uniform(0, 2 * np.pi, len(pts))
    pts = (
        pts
        + np.column_stack([np.cos(ang), np.sin(ang)]) * rng.uniform(-0.5, 0.5, len(pts))[:, None]
    )
    shrunk = shapely.Polygon(lens).buffer(-0.3, join_style="mitre")
    contour = np.asarray(shrunk.exterior.coords)[:-1]
    res = refine_contours([Contour(contour, True)], pts, radius=3.0, band=1.0)
    out = res.contours[0].points
    corners = np.asarray(shrunk.exterior.coords)[:-1]
    tip_in = corners[np.argsort(np.abs(corners[:, 0]))[:2]]  # the shrunk lens's tips
    for tip in tip_in:  # still vertices, where they were
        assert float(np.hypot(*(out - tip).T).min()) <= 1e-9
    assert res.moved > 0


def test_a_chord_over_a_bend_is_split_on_an_open_curve_and_either_way_round():
    # an open 270° arc of radius 10 traced by 7 vertices on it, and the same circle as a
    # clockwise 9-gon: the split points lie on the circle (not reflected inside), the
    # open curve's end vertices stay its ends
    from ellipca_cli.refine import _subdivide

    u = np.linspace(0.0, 2 * np.pi, 2000, endpoint=False)
    sample = 10.0 * np.column_stack([np.cos(u), np.sin(u)])  # where the points are
    t = np.linspace(0.0, 1.5 * np.pi, 7)
    arc = 10.0 * np.column_stack([np.cos(t), np.sin(t)])
    q, keep = _subdivide(arc, False, np.zeros(7, dtype=bool), 0.05, sample, 1.0)
    assert len(q) > 7 and len(keep) == len(q) and not keep.any()
    assert np.allclose(np.hypot(*q.T), 10.0, atol=0.02)
    assert np.array_equal(q[0], arc[0]) and np.array_equal(q[-1], arc[-1])
    a = -np.linspace(0.0, 2 * np.pi, 9, endpoint=False)  # clockwise
    ring = 10.0 * np.column_stack([np.cos(a), np.sin(a)])
    corner = np.zeros(9, dtype=bool)
    corner[0] = True  # no edge at a corner is split
    q, keep = _subdivide(ring, True, corner, 0.05, sample, 1.0)
    assert len(q) > 9 and np.allclose(np.hypot(*q.T), 10.0, atol=1e-9)
    i = int(np.flatnonzero(keep)[0])
    assert np.array_equal(q[i], ring[0])
    assert np.array_equal(q[i - 1], ring[-1]) and np.array_equal(q[(i + 1) % len(q)], ring[1])


def test_refinement_is_on_by_default_and_can_be_turned_off():
    pts = _annulus(np.random.default_rng(9), 5.0, 0.3, 500)
    on = reconstruct_slice(pts, topology_params=TopologyParams(closed=True))
    off = reconstruct_slice(pts, topology_params=TopologyParams(closed=True, refine=False))
    assert off.refinement is None and "refine_mean_displacement" not in off.stats
    assert on.refinement is not None and on.stats["refine_mean_displacement"] > 0
    assert [c.points.tolist() for c in off.contours] == [
        c.points.tolist() for c in off.integration.contours
    ]
    # the same traced contour, moved, its vertices thinned where the curve allows
    assert len(on.contours) == len(off.contours) == 1
    assert on.refinement.vertices_in == off.contours[0].n_vertices
    assert on.refinement.vertices_out == on.contours[0].n_vertices <= off.contours[0].n_vertices


def test_a_thin_section_is_never_refined_into_a_spike():
    # a slab of pyvista's airplane (surface samples, bench/cloud_roundtrip.py, x slice
    # 12): a thin section thickened around its traced middle line. Refined, its two
    # sides met within 1e-13 (a spike out and back: simple by the exact predicate, but
    # the loft's mesh stopped being watertight once written as float32 STL)
    s = read_slice(Path(__file__).parent / "data" / "airplane_thin_slice.xyz")
    res = reconstruct_slice(s.points, topology_params=TopologyParams(closed=True))
    assert res.contours and all(c.closed for c in res.contours)
    for c in res.contours:
        ring = shapely.LinearRing(c.points)
        assert ring.is_simple and shapely.minimum_clearance(ring) > 1e-6 * res.trace.scale.delta


def test_every_nested_window_is_the_weighted_least_squares_parabola_of_its_points():
    # the running-sum fits (refine._fits) against a direct weighted least-squares fit of
    # each window's points: the same intercept, for every kernel power and window
    from ellipca_cli.params import Tuning
    from ellipca_cli.refine import _arcs, _fits, _frames

    rng = np.random.default_rng(11)
    p = _ring(20.0, 80)
    a = rng.uniform(0, 2 * np.pi, 1500)
    rad = 20 + 0.3 * np.sin(3 * a) + rng.uniform(-0.5, 0.5, 1500)
    pts = np.column_stack([rad * np.cos(a), rad * np.sin(a)])
    s, total = _arcs(p, True)
    own_arc = np.mod(a, 2 * np.pi) * 20.0 * total / (2 * np.pi * 20.0)
    order = np.argsort(own_arc)
    arc, srt = own_arc[order], pts[order]
    arc = np.concatenate([arc - total, arc, arc + total])
    srt = np.vstack([srt, srt, srt])
    t, n, _ = _frames(p, True)
    frozen = np.zeros(len(p), dtype=bool)
    levels = [3.0, 4.5, 7.0]
    for power in (0, 1, 2):
        tn = Tuning(refine_kernel_power=power)
        fits = _fits(p, t, n, s, arc, srt, frozen, levels, tn)
        for h, (est, var, good) in zip(levels, fits, strict=True):
            assert good.all() and np.isfinite(var).all() and (var > 0).all()
            for i in (0, 17, 41, 79):
                inw = np.abs(arc - s[i]) <= h
                d = srt[inw] - p[i]
                u, w = d @ t[i] / h, d @ n[i]
                wt = (1 - ((arc[inw] - s[i]) / h) ** 2) ** power
                X = np.column_stack([np.ones_like(u), u, u * u]) * np.sqrt(wt)[:, None]
                c = np.linalg.lstsq(X, w * np.sqrt(wt), rcond=None)[0]
                assert est[i] == pytest.approx(c[0], abs=1e-9)


def test_thinned_chords_keep_the_area_of_the_refined_contour():
    # a dense refined circle thinned to chords a sixteenth of a band off it: plain
    # chords cut every bend (area short by 2/3 of the sagitta times the length); moved
    # out onto the mean line of the runs they replace, the area is the dense contour's
    from ellipca_cli.refine import _chord_shift

    q = _ring(100.0, 2000)
    t = np.asarray(shapely.simplify(shapely.LinearRing(q), 0.0625).coords)[:-1]
    assert len(t) < 0.1 * len(q)
    shifted = _chord_shift(q, t, True, None)
    dense = shapely.Polygon(q).area
    assert abs(shapely.Polygon(t).area / dense - 1) > 1e-4  # what the chords cut off
    assert abs(shapely.Polygon(shifted).area / dense - 1) <= 1e-5
    # the shifted polygon straddles the dense one: within the plain chords' error of it
    r = np.hypot(*densify_ring(shifted).T)
    assert abs(r.mean() - 100.0) <= 0.01 and r.max() - r.min() <= 0.0625


def densify_ring(q):
    from ellipca_cli.geometry import densify

    return densify(q, closed=True, step=0.05)


def _section_case(kind, seed):
    """A small section's sample (150 points, ±0.5 across the curve) and its true ring."""
    rng = np.random.default_rng([21, seed])
    t = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    if kind == "blob":  # three lobes, which no ellipse has
        rr = 6.0 * (1 + 0.15 * np.cos(3 * t))
        truth = np.column_stack([rr * np.cos(t), rr * np.sin(t)])
    else:
        truth = np.column_stack([7.5 * np.cos(t), 5.0 * np.sin(t)])
    ring = shapely.LinearRing(truth)
    base = np.array([ring.interpolate(x).coords[0] for x in rng.uniform(0, ring.length, 150)])
    pts = base + (base / np.hypot(*base.T)[:, None]) * rng.uniform(-0.5, 0.5, 150)[:, None]
    return pts, ring


def _mean_distance(c, ring):
    from ellipca_cli.geometry import densify

    return float(shapely.distance(shapely.points(densify(c, closed=True, step=0.05)), ring).mean())


def test_a_lobed_small_section_is_refitted_onto_its_lobes():
    # the section fit of a three-lobed section is a circle (0.55 off the lobes); the
    # Fourier refit must put it on the curve: within a quarter of the noise half-width
    for seed in range(6):
        pts, ring = _section_case("blob", seed)
        sec = Contour(_ring(6.0, 24), True)
        res = refine_contours([sec], pts, radius=2.0, band=1.0, fixed=(0,))
        assert _mean_distance(sec.points, ring) > 0.5
        assert _mean_distance(res.contours[0].points, ring) <= 0.125, seed


def test_a_small_section_fitted_by_its_true_ellipse_is_not_refitted_farther_off():
    for seed in range(6):
        pts, ring = _section_case("ellipse", seed)
        t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        grow = np.sqrt(2 * np.pi / (24 * np.sin(2 * np.pi / 24)))  # the section fit's area
        sec = Contour(grow * np.column_stack([7.5 * np.cos(t), 5.0 * np.sin(t)]), True)
        res = refine_contours([sec], pts, radius=2.0, band=1.0, fixed=(0,))
        got, was = _mean_distance(res.contours[0].points, ring), _mean_distance(sec.points, ring)
        assert got <= was + 1e-9, f"seed {seed}: {was:.3f} -> {got:.3f}"


def test_a_round_section_far_from_the_origin_is_refitted_as_at_the_origin():
    # a fitted circle is charged a circle's three coefficients: told by its vertices at
    # one radius, which must hold however far the section lies (UTM coordinates in
    # metres, a section half a metre across)
    rng = np.random.default_rng(22)
    t = rng.uniform(0, 2 * np.pi, 60)
    r = 0.5 + rng.uniform(-0.07, 0.07, 60)
    pts = np.column_stack([np.cos(t), np.sin(t)]) * r[:, None]
    a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    sec = 0.5 * np.column_stack([np.cos(a), np.sin(a)])
    got = []
    for off in (np.zeros(2), np.array([3.0e7, 5.0e7])):
        res = refine_contours(
            [Contour(sec + off, True)], pts + off, radius=0.2, band=0.07, fixed=(0,)
        )
        got.append(res.contours[0].points - off)
    assert got[0].shape == got[1].shape
    assert np.abs(got[0] - got[1]).max() <= 1e-6

"""The real-sampling corpus of bench/ (BENCHMARKS.md section 8) is itself sound.

Its truth must be valid even-odd rings, its points must lie where the sampling puts them
(within the noise of the truth, plus the spread a slab's projection adds), and each case
must be reproducible from its seed.
"""

import doctest
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

from ellipca_cli.geometry import even_odd_region

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

import corpus as C


def _boundary_distance(case):
    rings = shapely.MultiLineString([np.vstack([r, r[:1]]) for r in case.truth])
    return shapely.distance(shapely.points(case.points), rings)


def _check_truth(case):
    assert case.truth, f"{case.family} #{case.index}: empty truth"
    for r in case.truth:
        assert r.ndim == 2 and r.shape[1] == 2 and len(r) >= 3
        assert shapely.LinearRing(r).is_simple
    reg = even_odd_region(case.truth)
    assert reg.is_valid and reg.area > 0
    perimeter = sum(shapely.LinearRing(r).length for r in case.truth)
    assert case.spacing == pytest.approx(perimeter / len(case.points))
    assert case.points.shape == (len(case.points), 2) and case.points.dtype == np.float64


@pytest.mark.parametrize("family", sorted(C.FAMILIES_2D))
def test_2d_family_truth_is_valid_and_points_lie_in_the_noise_band(family):
    cases = C.FAMILIES_2D[family](0)
    assert cases
    for c in cases:
        _check_truth(c)
        d = _boundary_distance(c)
        if c.meta["noise_model"] == "uniform":  # a band of half-width exactly `noise`
            assert d.max() <= c.noise + 1e-9
        else:  # N(0, noise / 2) across the curve: 95 % within `noise`
            assert np.mean(d <= c.noise) >= 0.85
            assert d.max() <= 3.0 * c.noise


@pytest.mark.parametrize("family", sorted(C.FAMILIES_2D))
def test_2d_family_is_reproducible_from_its_seed(family):
    gen = C.FAMILIES_2D[family]
    a, b, other = gen(3), gen(3), gen(4)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.points, y.points)
        assert all(np.array_equal(r, q) for r, q in zip(x.truth, y.truth, strict=True))
    assert not np.array_equal(a[0].points, other[0].points)


def test_tiny_counts_every_loop_and_others_count_loops_of_100_square_spacings():
    assert all(c.min_area == 0 for c in C.tiny(0))
    c = C.gaps(0)[0]
    assert c.min_area == pytest.approx((10 * c.spacing) ** 2)


def test_limacon_truth_is_its_outer_loop_with_the_inner_loop_as_a_hole():
    c = C.tight_loops(0)[0]
    assert c.meta["shape"] == "limacon"
    assert len(c.truth) == 2
    areas = sorted(shapely.Polygon(r).area for r in c.truth)
    assert even_odd_region(c.truth).area == pytest.approx(areas[1] - areas[0], rel=1e-6)


def test_cad_slabs_lie_on_their_section():
    # untilted solids with walls across the cutting plane: the projection adds nothing,
    # so every point is within the surface noise of the true section
    for source, sampling, loops in [("holes_plate", "surface", 5), ("U", "vertices", 1)]:
        cases = C.mesh_stack("cad", source, sampling, "z", 0, slabs=6)
        assert cases
        for c in cases:
            _check_truth(c)
            assert len(c.truth) == loops  # the plate and its four holes; the U
            assert _boundary_distance(c).max() <= c.noise + 1e-6


@pytest.mark.parametrize(("family", "source"), [("nut", "nut"), ("frog", "frog:heart")])
def test_scan_slabs_lie_within_the_slab_spread_of_their_section(family, source):
    # a point on surface at angle θ to the plane, within t/2 of it, projects within
    # (t/2) cot θ of the section; slabs where surface within 10° of the plane holds more
    # than 10 % of the points are skipped, so 90 % of the points obey θ ≥ 10°
    for sampling in ("vertices", "surface"):
        cases = C.mesh_stack(family, source, sampling, "z", 0, slabs=6)
        assert cases
        for c in cases:
            _check_truth(c)
            bound = c.noise + c.meta["thickness"] / 2 / np.tan(np.radians(10))
            assert np.quantile(_boundary_distance(c), 0.9) <= bound


def test_mesh_stacks_are_reproducible_and_seeds_differ():
    a = C.mesh_stack("cad", "L", "surface", "z", 5, slabs=4)
    b = C.mesh_stack("cad", "L", "surface", "z", 5, slabs=4)
    c = C.mesh_stack("cad", "L", "surface", "z", 6, slabs=4)
    assert [x.meta for x in a] == [x.meta for x in b]
    assert all(np.array_equal(x.points, y.points) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0].points, c[0].points)


def test_section_rings_reports_open_sections():
    import trimesh

    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    rings = C.section_rings(box.vertices, box.faces, 0.3)
    assert len(rings) == 1 and shapely.Polygon(rings[0]).area == pytest.approx(4.0)
    side = np.flatnonzero(np.abs(box.face_normals[:, 0]) > 0.5)[:1]
    open_box = np.delete(np.asarray(box.faces), side, axis=0)
    assert C.section_rings(box.vertices, open_box, 0.3) == "open"
    assert C.section_rings(box.vertices, box.faces, 1.0) == "vertex on plane"
    assert C.section_rings(box.vertices, box.faces, 5.0) == []


def test_score_follows_the_issue_rule():
    import real_sampling as R

    case = next(c for c in C.nested(0) if c.meta["shape"] == "holes")
    truth = [(r, True) for r in case.truth]
    assert R.score(truth, case).right
    assert "unmatched (best IoU 0.00)" in R.score(truth[:-1], case).reason  # a lost hole
    far = (case.truth[0] + 1000.0, True)
    assert "1 extra contour(s)" in R.score([*truth, far], case).reason
    assert R.score([*truth, (case.truth[0][:10], False)], case).reason == "1 open curve(s)"
    assert R.score([], case).reason == "no closed contour"
    # a loop 1.5 % larger than the truth on each side still matches; 10 % does not
    outer = case.truth[0]
    c0 = outer.mean(axis=0)
    assert R.score([((outer - c0) * 1.015 + c0, True), *truth[1:]], case).right
    assert not R.score([((outer - c0) * 1.1 + c0, True), *truth[1:]], case).right


def test_unknown_family_is_named():
    with pytest.raises(ValueError, match="unknown family 'blobs'; choose from gaps"):
        C.corpus(["blobs"], seeds=[0])


def test_corpus_doctests():
    assert doctest.testmod(C, optionflags=doctest.ELLIPSIS).failed == 0

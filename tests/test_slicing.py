import numpy as np
import pytest
from scipy.spatial import cKDTree

from ellipca_cli.errors import InputError
from ellipca_cli.slicing import (
    NN_SUBSAMPLE,
    Frame,
    SliceAxis,
    SliceParams,
    estimate_nn_spacing,
    iter_chunks,
    plan_levels,
    slice_cloud,
)


def sphere_points(n, r=10.0, centre=(0.0, 0.0, 0.0), seed=0):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True) * r + np.asarray(centre)


def chunked(points, size):
    return lambda: iter_chunks(points, size)


@pytest.mark.parametrize("seed", range(5))
def test_frame_from_any_normal_is_orthonormal_right_handed_and_invertible(seed):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=3)
    f = Frame.from_normal(n, origin=rng.normal(size=3) * 100)
    np.testing.assert_allclose(f.axes @ f.axes.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(f.axes) == pytest.approx(1.0)
    np.testing.assert_allclose(f.normal, n / np.linalg.norm(n))
    p = rng.normal(size=(50, 3)) * 30
    np.testing.assert_allclose(f.to_world(f.to_local(p)), p, atol=1e-9)
    # the 4x4 matrix is the same map
    h = np.column_stack([f.to_local(p), np.ones(len(p))]) @ f.matrix().T
    np.testing.assert_allclose(h[:, :3], p, atol=1e-9)
    # and survives JSON
    g = Frame.from_dict(f.to_dict())
    np.testing.assert_array_equal(g.axes, f.axes)


def test_axis_frames_keep_world_axes_in_cyclic_order():
    assert Frame.from_normal((0, 0, 1)).is_identity()
    np.testing.assert_array_equal(
        Frame.from_normal((1, 0, 0)).axes, [[0, 1, 0], [0, 0, 1], [1, 0, 0]]
    )
    np.testing.assert_array_equal(
        Frame.from_normal((0, 1, 0)).axes, [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    )


@pytest.mark.parametrize(
    ("d", "fragment"),
    [
        ({"u": [1, 0, 0], "v": [1, 0, 0], "normal": [0, 0, 1]}, "orthonormal"),
        ({"u": [1, 0, 0], "v": [0, -1, 0], "normal": [0, 0, 1]}, "right-handed"),
        ({"normal": [0, 0, 0]}, "not all zero"),
        ({"origin": [0, 0]}, "needs at least a 'normal'"),
    ],
)
def test_bad_frames_are_refused_with_a_reason(d, fragment):
    with pytest.raises(InputError, match=fragment):
        Frame.from_dict(d)


def test_axis_enum_lists_the_choices():
    with pytest.raises(InputError, match="axis must be one of x, y, z, auto; got 'w'"):
        SliceAxis.parse("w")


@pytest.mark.parametrize(
    ("kw", "fragment"),
    [
        ({}, "exactly one of spacing"),
        ({"spacing": 1.0, "count": 3}, "exactly one of spacing"),
        ({"spacing": -1.0}, "spacing must be positive"),
        ({"count": 0}, "count must be at least 1"),
        ({"count": 3, "thickness": 0.0}, "thickness must be positive"),
        ({"count": 3, "range": (2.0, 1.0)}, "A < B"),
        ({"count": 3, "normal": (0.0, 0.0, 0.0)}, "not all zero"),
    ],
)
def test_bad_slice_params(kw, fragment):
    with pytest.raises(InputError, match=fragment):
        SliceParams(**kw)


def test_plan_levels_spacing_wider_than_the_range_gives_one_middle_plane():
    lv, h = plan_levels(2.0, 3.0, spacing=10.0)
    assert lv.tolist() == [2.5] and h == 10.0


def brute_force_slabs(points, frame, levels, spacing, thickness):
    local = frame.to_local(points)
    out = []
    for i, lv in enumerate(levels):
        k = np.rint((local[:, 2] - levels[0]) / spacing)
        sel = (k == i) & (np.abs(local[:, 2] - lv) <= thickness / 2)
        out.append(local[sel, :2])
    return out


@pytest.mark.parametrize("normal", [None, (1.0, 2.0, -0.5)])
def test_slabs_are_the_points_near_each_plane_projected_onto_it(normal):
    pts = sphere_points(20000, centre=(40.0, -7.0, 3.0))
    params = SliceParams(axis="y", normal=normal, spacing=2.0, thickness=0.5)
    res = slice_cloud(chunked(pts, 3000), params)
    want = brute_force_slabs(pts, res.frame, res.levels, res.spacing, res.thickness)
    assert [len(s) for s in res.slabs] == [len(s) for s in want]
    for got, exp in zip(res.slabs, want, strict=True):
        np.testing.assert_allclose(got, exp)
    # a plane at distance d from the centre cuts a circle of radius sqrt(r² - d²)
    c = res.frame.to_local(np.array([[40.0, -7.0, 3.0]]))[0]
    for lv, uv in zip(res.levels, res.slabs, strict=True):
        if len(uv) < 50:
            continue
        r = np.hypot(*(uv - c[:2]).T)
        assert np.median(r) == pytest.approx(np.sqrt(100 - (lv - c[2]) ** 2), abs=0.2)
    assert res.axis == ("y" if normal is None else "normal")
    assert res.n_points == len(pts)


def test_auto_axis_is_the_longest_extent_and_chunking_does_not_matter():
    pts = sphere_points(5000) * np.array([1.0, 3.0, 1.0])
    a = slice_cloud(chunked(pts, 700), SliceParams(axis="auto", count=7, thickness=0.4))
    b = slice_cloud(chunked(pts, len(pts)), SliceParams(axis="auto", count=7, thickness=0.4))
    assert a.axis == "y"
    np.testing.assert_array_equal(a.levels, b.levels)
    for x, y in zip(a.slabs, b.slabs, strict=True):
        np.testing.assert_array_equal(x, y)


def test_overlapping_slabs_give_each_point_to_its_nearest_plane():
    pts = sphere_points(3000)
    res = slice_cloud(chunked(pts, 1000), SliceParams(axis="z", spacing=1.0, thickness=5.0))
    assert sum(len(s) for s in res.slabs) <= len(pts)
    assert sum(len(s) for s in res.slabs) >= 0.99 * len(pts)


def test_nn_spacing_of_a_grid_bigger_than_the_subsample_is_exact():
    h = 0.37
    n = int(np.ceil(np.sqrt(NN_SUBSAMPLE * 1.3)))
    g = np.stack(np.meshgrid(np.arange(n) * h, np.arange(n) * h, [5.0]), -1).reshape(-1, 3)
    assert len(g) > NN_SUBSAMPLE
    b = np.array([g.min(0), g.max(0)])
    d = estimate_nn_spacing(chunked(g, 50_000), g[::7], len(g), b, rng=np.random.default_rng(1))
    assert d == pytest.approx(h, rel=1e-9)


def test_nn_spacing_of_a_random_surface_matches_brute_force():
    pts = sphere_points(300_000, r=50.0, seed=3)
    res = slice_cloud(chunked(pts, 100_000), SliceParams(count=5))
    q = pts[np.random.default_rng(9).choice(len(pts), 3000, replace=False)]
    d, _ = cKDTree(pts).query(q, k=2)
    assert res.nn_spacing == pytest.approx(float(np.median(d[:, 1])), rel=0.05)
    assert res.thickness == pytest.approx(1.5 * res.nn_spacing)


def test_duplicates_are_not_their_own_neighbours():
    pts = np.repeat(sphere_points(2000), 3, axis=0)
    res = slice_cloud(chunked(pts, 1000), SliceParams(count=3))
    assert res.nn_spacing > 0.05


def test_empty_slab_range_outside_the_cloud():
    pts = sphere_points(1000)
    with pytest.raises(
        InputError, match=r"empty slab range: the range 20,30 .* spans -9\.9\d* to 9\.9"
    ):
        slice_cloud(chunked(pts, 500), SliceParams(count=3, range=(20.0, 30.0)))


def test_empty_slab_range_when_slabs_are_too_thin():
    pts = np.array([[0.0, 0.0, z] for z in range(10)], dtype=float)
    with pytest.raises(InputError, match=r"empty slab range: no slab of thickness 0\.01 holds 3"):
        slice_cloud(chunked(pts, 4), SliceParams(count=4, thickness=0.01))


def test_flat_cloud_along_the_normal_and_empty_cloud():
    pts = sphere_points(100) * np.array([1.0, 1.0, 0.0])
    with pytest.raises(InputError, match="flat along the normal"):
        slice_cloud(chunked(pts, 50), SliceParams(count=3, thickness=1.0))
    with pytest.raises(InputError, match="no points"):
        slice_cloud(lambda: iter([np.empty((0, 3))]), SliceParams(count=3))


def test_caller_arrays_are_not_modified():
    pts = sphere_points(2000)
    before = pts.copy()
    slice_cloud(chunked(pts, 300), SliceParams(axis="x", count=4))
    np.testing.assert_array_equal(pts, before)

"""Shared geometry (ellipca_cli.geometry): PCA, unique rows, even-odd regions, inradius."""

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ellipca_cli.geometry import (
    DenseCurves,
    even_odd_region,
    filled,
    inradius,
    pca,
    principal_axes,
    principal_axes_scalar,
    second_moments,
    unique_rows,
)


def _square(side, c=(0.0, 0.0)):
    return np.array([[0.0, 0], [side, 0], [side, side], [0, side]]) + c


# ---------------------------------------------------------------- PCA


@settings(max_examples=80, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(2, 40), st.just(2)),
        elements=st.floats(-1e3, 1e3, allow_nan=False),
    )
)
def test_principal_axes_are_the_covariance_eigenpairs(p):
    _, sxx, sxy, syy = second_moments(p)
    rho, v, lam1, lam2 = principal_axes(sxx, sxy, syy)
    cov = np.array([[sxx, sxy], [sxy, syy]])
    w, vec = np.linalg.eigh(cov)
    scale = max(float(w[1]), 1e-300)
    assert float(lam1) == pytest.approx(w[1], abs=1e-9 * scale)
    assert float(lam2) == pytest.approx(max(w[0], 0.0), abs=1e-9 * scale)
    assert np.hypot(*v) == pytest.approx(1.0)
    if w[1] - w[0] > 1e-6 * scale:  # a major axis exists: the same up to sign
        assert abs(float(v @ vec[:, 1])) == pytest.approx(1.0, abs=1e-6)
        assert float(rho) == pytest.approx((w[1] - w[0]) / (w[1] + w[0]), abs=1e-9)


def test_scalar_principal_axes_agree_with_the_array_form(rng):
    # the tracer's Python-float twin of the one closed form: the same numbers (math's
    # hypot and atan2 may differ from numpy's in the last bit, never by more)
    m = rng.normal(size=(2000, 2, 5)) * 10.0 ** rng.uniform(-3, 3, (2000, 1, 1))
    cov = np.einsum("kij,klj->kil", m, m)
    sxx, sxy, syy = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    rho, v, _, lam2 = principal_axes(sxx, sxy, syy)
    for k in range(len(m)):
        r, ux, uy, l2 = principal_axes_scalar(float(sxx[k]), float(sxy[k]), float(syy[k]))
        tr = sxx[k] + syy[k]
        assert r == pytest.approx(rho[k], abs=1e-12)
        assert (ux, uy) == pytest.approx(tuple(v[k]), abs=1e-12)
        assert l2 == pytest.approx(lam2[k], abs=1e-12 * tr)


def test_principal_axes_of_no_spread():
    assert principal_axes_scalar(0.0, 0.0, 0.0) == (0.0, 1.0, 0.0, 0.0)
    rho, v, lam1, lam2 = principal_axes(np.zeros(3), np.zeros(3), np.zeros(3))
    assert rho.tolist() == [0.0] * 3 and v.tolist() == [[1.0, 0.0]] * 3
    assert lam1.tolist() == lam2.tolist() == [0.0] * 3
    assert pca(np.ones((4, 2))) == (0.0, pytest.approx([1.0, 1.0]), pytest.approx([1.0, 0.0]))


def test_pca_of_a_thin_band_follows_it(rng):
    t = rng.uniform(-10, 10, 500)
    ang = np.radians(30.0)
    p = np.column_stack([t, rng.uniform(-0.5, 0.5, 500)]) @ np.array(
        [[np.cos(ang), np.sin(ang)], [-np.sin(ang), np.cos(ang)]]
    )
    rho, c, v = pca(np.add(p, (5.0, -2.0)))
    # λ2/λ1 of a 20 x 1 uniform band is 1/400: ρ = 399/401
    assert rho == pytest.approx(399 / 401, abs=0.01)
    assert c == pytest.approx([5.0, -2.0], abs=0.5)
    assert abs(v @ [np.cos(ang), np.sin(ang)]) == pytest.approx(1.0, abs=1e-3)


# ---------------------------------------------------------------- dense curves


def test_dense_curves_say_which_curve_is_nearest_and_where_along_it():
    square = _square(10.0)  # closed: 40 long, back to its start
    line = np.array([[20.0, 0.0], [20.0, 10.0]])  # open: 10 long
    dc = DenseCurves.of([(square, True), (line, False)], step=1.0)
    assert len(dc.points) == len(dc.owner) == len(dc.arc) == 41 + 11
    q = np.array([[5.0, -0.3], [10.2, 5.0], [0.1, 9.0], [19.6, 7.0], [20.0, 12.0]])
    _, i = dc.tree.query(q)
    assert dc.owner[i].tolist() == [0, 0, 0, 1, 1]
    assert dc.arc[i].tolist() == [5.0, 15.0, 31.0, 7.0, 10.0]
    # within a bound: the far point has no curve
    d, _ = dc.tree.query(q, distance_upper_bound=1.0)
    assert np.isfinite(d).tolist() == [True, True, True, True, False]


def test_dense_curves_of_nothing():
    dc = DenseCurves.of([], step=1.0)
    assert dc.tree is None and dc.points.shape == (0, 2) and len(dc.owner) == len(dc.arc) == 0


# ---------------------------------------------------------------- unique rows


def test_unique_rows_matches_numpy():
    rng = np.random.default_rng(0)
    for n in (0, 1, 2, 7, 500):
        p = np.round(rng.normal(size=(n, 2)), 1)
        p = np.vstack([p, p[: n // 2]])
        want = np.unique(p, axis=0) if len(p) else p
        assert np.array_equal(unique_rows(p), want)


def test_unique_rows_does_not_touch_its_input():
    p = np.array([[1.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    keep = p.copy()
    out = unique_rows(p)
    assert np.array_equal(p, keep) and out.tolist() == [[0.0, 0.0], [1.0, 0.0]]
    one = p[:1]
    assert unique_rows(one) is not one


# ---------------------------------------------------------------- regions


def test_even_odd_region_of_nested_rings():
    # a ring in one other is a hole, in two an island, in three a hole again
    rings = [_square(s, ((40 - s) / 2, (40 - s) / 2)) for s in (40.0, 30.0, 20.0, 10.0)]
    reg = even_odd_region(rings)
    assert reg.area == pytest.approx(40**2 - 30**2 + 20**2 - 10**2)
    for x, inside in ((2.0, True), (7.0, False), (12.0, True), (20.0, False)):
        assert shapely.contains_xy(reg, x, 20.0) == inside, x
    # the order of the rings does not matter
    assert even_odd_region(rings[::-1]).symmetric_difference(reg).area == pytest.approx(0.0)


def test_even_odd_region_of_overlapping_and_crossing_rings():
    # two overlapping squares: their overlap is inside both, so outside the material
    a, b = _square(10.0), _square(10.0, (5.0, 5.0))
    assert even_odd_region([a, b]).area == pytest.approx(200 - 2 * 25)
    # a bow tie (a ring that crosses itself) is filled as its two lobes
    bow = np.array([[0.0, 0], [2, 2], [2, 0], [0, 2]])
    assert filled(bow).geom_type == "MultiPolygon" and filled(bow).area == pytest.approx(2.0)
    assert even_odd_region([bow]).area == pytest.approx(2.0)


def test_even_odd_region_of_nothing_is_empty():
    assert even_odd_region([]).is_empty
    # fewer than three vertices bound nothing
    assert even_odd_region([np.array([[0.0, 0.0], [1.0, 1.0]])]).is_empty


def test_material_region_is_the_even_odd_region_of_closed_contours():
    from ellipca_cli.contour import Contour
    from ellipca_cli.stack import material_region

    sq = _square(4.0)
    cs = [Contour(sq, closed=True), Contour(sq / 4 + 1, closed=True), Contour(sq + 9, False)]
    assert material_region(cs).equals(even_odd_region([sq, sq / 4 + 1]))
    assert material_region([Contour(sq, closed=False)]) is None


# ---------------------------------------------------------------- inradius


def test_inradius():
    assert inradius(shapely.box(0, 0, 4, 2)) == pytest.approx(1.0, abs=1e-6)
    disk = shapely.Point(3.0, 3.0).buffer(5.0, 64)
    assert inradius(disk) == pytest.approx(5.0, rel=1e-3)
    # an annulus of radii 5 and 3: the largest circle inside it has radius 1
    assert inradius(disk.difference(shapely.Point(3.0, 3.0).buffer(3.0, 64))) == pytest.approx(
        1.0, rel=1e-2
    )
    assert inradius(None) == 0.0
    assert inradius(shapely.Polygon()) == 0.0

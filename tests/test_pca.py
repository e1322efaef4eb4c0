import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ellipca_cli.pca import estimate_scale, pca, pca_batch, rho_rotate_regress

from .conftest import noisy_ring


@settings(max_examples=60, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(3, 40), st.just(2)),
        elements=st.floats(-1e3, 1e3, allow_nan=False),
    )
)
def test_closed_form_rho_equals_rotate_and_regress(p):
    rho, _, _ = pca(p)
    if np.ptp(p, axis=0).min() < 1e-6 * max(1.0, np.abs(p).max()):
        return  # (near-)degenerate sets: both are ill-conditioned
    assert rho == pytest.approx(rho_rotate_regress(p), abs=1e-6)


@pytest.mark.parametrize("angle", np.linspace(0, np.pi, 7))
def test_rho_does_not_depend_on_slope(angle, rng):
    base = rng.normal(size=(300, 2)) * [5.0, 1.0]
    c, s = np.cos(angle), np.sin(angle)
    p = base @ np.array([[c, -s], [s, c]]).T
    rho, _, v = pca(p)
    rho0, _, _ = pca(base)
    assert rho == pytest.approx(rho0, abs=1e-12)
    assert abs(v @ [c, s]) > 0.99


def test_rho_extremes():
    line = np.column_stack([np.arange(10.0), 2 * np.arange(10.0)])
    assert pca(line)[0] == pytest.approx(1.0)
    t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    assert pca(np.column_stack([np.cos(t), np.sin(t)]))[0] == pytest.approx(0.0, abs=1e-12)
    assert pca(np.zeros((5, 2)))[0] == 0.0


def test_batch_matches_single(rng):
    sets = [rng.normal(size=(k, 2)) * [3, 1] for k in (3, 10, 50)]
    sums = np.array(
        [
            [
                len(p),
                *p.sum(0),
                (p[:, 0] ** 2).sum(),
                (p[:, 0] * p[:, 1]).sum(),
                (p[:, 1] ** 2).sum(),
            ]
            for p in sets
        ]
    )
    rho, c, v, _ = pca_batch(sums)
    for k, p in enumerate(sets):
        r1, c1, v1 = pca(p)
        assert rho[k] == pytest.approx(r1, abs=1e-9)
        np.testing.assert_allclose(c[k], c1, atol=1e-12)
        assert abs(v[k] @ v1) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("noise", [0.0, 1.0, 3.0, 6.0])
def test_scale_estimates_delta_and_noise(noise, rng):
    p = noisy_ring(rng, r=200.0, noise=noise)
    sc = estimate_scale(p)
    assert sc.delta == pytest.approx(1.0, rel=0.15)
    assert sc.noise == pytest.approx(noise, abs=0.2 + 0.15 * noise)
    assert sc.radius >= 5 * sc.delta * 0.999


def test_scale_is_scale_invariant(rng):
    p = noisy_ring(rng, noise=2.0)
    a, b = estimate_scale(p), estimate_scale(p * 7.5)
    assert b.delta == pytest.approx(7.5 * a.delta, rel=1e-9)
    assert b.radius == pytest.approx(7.5 * a.radius, rel=1e-9)

"""ellipca_cli.synth.sample_random_positions (kept apart from test_synth.py while that file
is being edited elsewhere; it belongs there)."""

import numpy as np
import pytest

from ellipca_cli.errors import InputError
from ellipca_cli.synth import sample_random_positions

from .conftest import ring

SQUARE = np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]])


def _square_distance(p):
    return np.minimum.reduce([np.abs(p[:, 0]), np.abs(p[:, 1]), 40 - p[:, 0], 40 - p[:, 1]])


def test_uniform_noise_is_a_band_of_the_stated_half_width_even_at_corners(rng):
    p = sample_random_positions([(SQUARE, True)], spacing=0.05, half_width=0.5, rng=rng)
    d = _square_distance(p)
    assert d.max() <= 0.5 + 1e-12
    assert d.max() > 0.49


def test_gaussian_noise_is_across_the_curve_with_sigma_half_the_half_width(rng):
    p = sample_random_positions(
        [(ring(r=200, n=4000), True)], half_width=2.0, noise_model="gaussian", rng=rng
    )
    assert np.std(np.hypot(*p.T) - 200) == pytest.approx(1.0, rel=0.1)


def test_positions_are_independent_so_gaps_occur(rng):
    # 600 points on a circle: independent uniform positions leave a largest gap of about
    # ln(600) ≈ 6.4 mean spacings (a jittered grid never exceeds 1.5)
    n = 600
    p = sample_random_positions([(ring(r=n / (2 * np.pi), n=4000), True)], rng=rng)
    ang = np.sort(np.arctan2(p[:, 1], p[:, 0]))
    gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi])) * n / (2 * np.pi)
    assert len(p) == n
    assert gaps.max() > 3.0


def test_density_profile_puts_the_ratio_of_points_on_its_stretch(rng):
    p = sample_random_positions([(SQUARE, True)], spacing=0.1, density=[(0.0, 0.25, 10.0)], rng=rng)
    bottom = np.mean(p[:, 1] < 1e-9)  # the first quarter of the arc: the bottom side
    assert bottom == pytest.approx(10 / 13, abs=0.02)
    assert len(p) == 1600  # mean spacing 0.1 over a perimeter of 160


def test_open_curves_and_reproducibility():
    line = np.array([[0.0, 0.0], [10.0, 0.0]])
    a = sample_random_positions([(line, False)], rng=np.random.default_rng(1))
    b = sample_random_positions([(line, False)], rng=np.random.default_rng(1))
    assert np.array_equal(a, b) and len(a) == 10
    assert a[:, 0].min() >= 0 and a[:, 0].max() <= 10


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"spacing": 0.0}, "need spacing > 0 and half_width ≥ 0, got 0.0, 0.0"),
        ({"half_width": -1.0}, "need spacing > 0 and half_width ≥ 0, got 1.0, -1.0"),
        ({"density": [(0.5, 0.2, 2.0)]}, r"density pieces must satisfy 0 ≤ start < end ≤ 1"),
        ({"density": [(0.0, 0.5, 2.0), (0.4, 0.6, 2.0)]}, "not overlap"),
        ({"density": [(0.0, 0.5, 0.0)]}, "ratio > 0; got"),
        ({"density": [(0.0, 0.5)]}, r"density\[0\] must be a \(start, end, ratio\) triple"),
        ({"noise_model": "poisson"}, "noise_model must be one of 'gaussian', 'uniform'"),
    ],
)
def test_errors_name_the_parameter(rng, kwargs, message):
    with pytest.raises(InputError, match=message):
        sample_random_positions([(SQUARE, True)], rng=rng, **kwargs)


def test_malformed_curves_are_named(rng):
    with pytest.raises(InputError, match=r"curves\[0\] must be an \(M, 2\) array"):
        sample_random_positions([(np.zeros((4, 3)), True)], rng=rng)
    with pytest.raises(InputError, match=r"curves\[1\] has zero length"):
        sample_random_positions([(SQUARE, True), (np.zeros((3, 2)), True)], rng=rng)

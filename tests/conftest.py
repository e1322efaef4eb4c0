import numpy as np
import pytest

from ellipca_cli import params
from ellipca_cli.contour import Contour


@pytest.fixture(autouse=True)
def strict_mode():
    """Every test runs with the expensive invariant checks on."""
    params.set_strict(True)
    yield
    params.set_strict(False)


def ring(cx=0.0, cy=0.0, r=10.0, n=200, ccw=True):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    p = np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])
    return p if ccw else p[::-1].copy()


def noisy_ring(rng, r=60.0, noise=1.0, cx=0.0, cy=0.0):
    n = int(2 * np.pi * r)
    t = (np.arange(n) + rng.uniform(-0.25, 0.25, n)) * 2 * np.pi / n
    nr = np.column_stack([np.cos(t), np.sin(t)])
    return np.array([cx, cy]) + nr * (r + rng.uniform(-noise, noise, (n, 1)))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def contour_ring():
    return Contour(ring(), closed=True)

import json

import numpy as np
import pytest

from ellipca_cli.errors import InputError
from ellipca_cli.io import read_contours_csv, read_stack
from ellipca_cli.synth import CURVES, MODELS, model_slices, sample_contours, write_synthetic_stack

from .conftest import ring


def test_uniform_noise_is_a_band_of_the_stated_width(rng):
    p = sample_contours([(ring(r=50, n=2000), True)], noise=3.0, noise_model="uniform", rng=rng)
    d = np.hypot(*p.T) - 50
    assert np.abs(d).max() <= 3.0 + 1e-3
    assert np.abs(d).max() > 2.9
    assert len(p) == pytest.approx(2 * np.pi * 50, abs=2)


def test_gaussian_noise_sigma(rng):
    p = sample_contours([(ring(r=200, n=4000), True)], noise=4.0, noise_model="gaussian", rng=rng)
    d = np.hypot(*p.T) - 200
    assert np.std(d) == pytest.approx(2.0, rel=0.1)  # sigma = K δn / 2 per axis


def test_outliers_and_errors(rng):
    p = sample_contours([(ring(r=50, n=500), True)], outliers=0.1, rng=rng)
    assert len(p) == pytest.approx(1.1 * 2 * np.pi * 50, abs=3)
    with pytest.raises(InputError, match="noise_model must be one of 'gaussian', 'uniform'"):
        sample_contours([(ring(), True)], noise_model="poisson", rng=rng)
    with pytest.raises(InputError, match="unknown model 'heart'"):
        model_slices("heart", np.array([0.0]))


def test_curve_suite_is_complete():
    assert {
        "circle",
        "ellipse",
        "figure_eight",
        "limacon",
        "two_circles_crossing",
        "two_circles_touching",
        "nested_circles",
        "sine_arc",
        "open_self_crossing",
        "rounded_square",
        "lines_30deg",
    } <= set(CURVES)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_true_contours_lie_on_the_zero_set(name):
    m = MODELS[name]
    z = np.linspace(*m.z_range, 3)
    for zk, cs in zip(z, model_slices(name, z), strict=True):
        assert cs
        for c in cs:
            f = m.sdf(c.points[:, 0], c.points[:, 1], np.full(len(c.points), zk))
            assert np.abs(f).max() < 0.1


def test_synth_deterministic_and_consistent(tmp_path):
    a = write_synthetic_stack(
        "pelvis", tmp_path / "a", slices=4, noise=2.0, seed=7, with_mesh=False
    )
    b = write_synthetic_stack(
        "pelvis", tmp_path / "b", slices=4, noise=2.0, seed=7, with_mesh=False
    )
    assert a == b
    for f in a["files"]:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
    st = read_stack(tmp_path / "a")
    assert st.z.tolist() == pytest.approx(a["z"], abs=1e-5)
    for k, f in enumerate(a["files"]):
        cs, _z = read_contours_csv(tmp_path / "a" / "truth" / f.replace(".xyz", ".csv"))
        assert len(cs) == a["expected_contours"][k]
    c = write_synthetic_stack(
        "pelvis", tmp_path / "c", slices=4, noise=2.0, seed=8, with_mesh=False
    )
    assert (tmp_path / "a" / a["files"][0]).read_bytes() != (
        tmp_path / "c" / c["files"][0]
    ).read_bytes()


@pytest.mark.parametrize("name", sorted(MODELS))
def test_committed_sample_data_manifests(name):
    import trimesh

    with open(f"sample_data/{name}/manifest.json") as fh:
        man = json.load(fh)
    mesh = trimesh.load(f"sample_data/{name}/{man['mesh']['path']}", force="mesh", process=False)
    assert mesh.is_watertight
    parts = mesh.split(only_watertight=False)
    genus = sorted(round((2 - p.euler_number) / 2) for p in parts)
    assert genus == sorted(man["mesh"]["genus"])
    assert mesh.euler_number == man["mesh"]["euler_number"]
    expected_genus = {"hand": [0], "pelvis": [2], "skull": [0, 0]}[name]
    assert genus == expected_genus

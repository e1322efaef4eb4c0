import json
from pathlib import Path

import numpy as np
import pytest

from ellipca_cli.errors import InputError
from ellipca_cli.io import read_contours_csv, read_stack
from ellipca_cli.synth import (
    CURVES,
    MODELS,
    model_slices,
    sample_contours,
    true_mesh,
    write_synthetic_stack,
)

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


CROSSING = {"figure_eight", "limacon", "open_self_crossing", "two_circles_crossing", "lines_30deg"}


def test_suite_curves_are_what_their_names_say():
    import shapely

    assert CROSSING < set(CURVES)
    for name, cv in CURVES.items():
        gs = [shapely.LinearRing(p) if c else shapely.LineString(p) for p, c in cv.curves]
        crossing = any(not g.is_simple for g in gs) or any(
            a.intersects(b) for i, a in enumerate(gs) for b in gs[i + 1 :]
        )
        assert crossing == (name in CROSSING), name
        counts = (sum(c for _, c in cv.curves), sum(not c for _, c in cv.curves))
        # a simple truth is its only right answer; a crossing one admits its splittings
        if crossing:
            assert counts in cv.accept, name
        else:
            assert cv.accept == (counts,), name
    (a, _), (b, _) = CURVES["two_circles_touching"].curves
    gap = shapely.distance(shapely.LinearRing(a), shapely.LinearRing(b))
    assert 1.0 < gap < 2.0  # nearly touching: under the noise band from 1δn on
    (o, _), (i, _) = CURVES["nested_circles"].curves
    assert shapely.Polygon(o).contains(shapely.Polygon(i))
    sparse = CURVES["sparse_circle"].curves[0][0]
    p = sample_contours([(sparse, True)], rng=np.random.default_rng(0))
    assert 90 <= len(p) <= 110  # about 100 points
    (l1, _), (l2, _) = CURVES["lines_30deg"].curves
    d1, d2 = l1[-1] - l1[0], l2[-1] - l2[0]
    ang = np.degrees(np.arccos(abs(d1 @ d2) / np.hypot(*d1) / np.hypot(*d2)))
    assert ang == pytest.approx(30.0, abs=0.01)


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


@pytest.mark.parametrize(("name", "genus"), [("hand", [0]), ("pelvis", [2]), ("skull", [0, 0])])
def test_true_meshes_have_the_models_topology(name, genus):
    # the models as designed: a hand (a sphere's topology), a pelvis of two fused ring
    # bones (genus 2), a skull shell (outer and inner surface, two spheres)
    mesh = true_mesh(name)
    assert mesh.is_watertight and mesh.volume > 0
    parts = mesh.split(only_watertight=False)
    assert sorted(round((2 - p.euler_number) / 2) for p in parts) == genus


@pytest.mark.parametrize("name", sorted(MODELS))
def test_committed_sample_data_is_what_the_code_generates(name, tmp_path):
    # the CI regression runs on sample_data/: it must be the generator's output for the
    # parameters its manifest states, not a stale copy
    with open(f"sample_data/{name}/manifest.json") as fh:
        man = json.load(fh)
    got = write_synthetic_stack(
        name,
        tmp_path / name,
        slices=man["slices"],
        spacing=man["delta_n"],
        noise=man["noise"],
        noise_model=man["noise_model"],
        outliers=man["outliers"],
        seed=man["seed"],
        with_mesh=False,
    )
    assert got["expected_contours"] == man["expected_contours"]
    assert got["z"] == pytest.approx(man["z"])
    for f in got["files"]:
        truth = f"truth/{f.replace('.xyz', '.csv')}"
        for rel in (f, truth):
            want = (Path("sample_data") / name / rel).read_bytes()
            assert (tmp_path / name / rel).read_bytes() == want, rel

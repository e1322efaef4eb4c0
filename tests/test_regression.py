"""CI regression on the committed synthetic Hand/Pelvis/Skull-like stacks.

Each stack goes through ``ellipca run`` end to end (once per module) and is compared with
its ground truth. Every bound states what a user of the contours and the mesh needs, not
the last measured figure plus a margin:

* every slice right: the true number of closed contours, each true contour matched by a
  reconstructed one with area IoU ≥ 0.8 (no contour made of two fingers);
* every slice's contours within the noise band plus one spacing of the truth:
  Hausdorff ≤ noise + 1 δn;
* the mesh watertight, consistently wound, with the true bodies and Euler number;
* the mesh no farther from the true surface, on average, than the samples are: mean
  |SDF| of its vertices ≤ the mean |noise| (half the amplitude of uniform noise);
* the mesh valid (issue 13): no self-intersecting face by the independent checker, and
  its sections at the slices give back their regions (IoU ≥ 0.999).

Where today's code misses a requirement the test is a strict xfail with the measured
figure (issue 16).
"""

import json

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from ellipca_cli.cli import main
from ellipca_cli.io import read_contours_csv, read_contours_dir
from ellipca_cli.metrics import best_match_iou, curve_hausdorff
from ellipca_cli.synth import MODELS

from .conftest import reslice_ious, self_intersecting_faces

NAMES = ["hand", "pelvis", "skull"]
_RUNS: dict = {}


def _miss(name, figure):
    return pytest.param(
        name,
        marks=pytest.mark.xfail(strict=True, raises=AssertionError, reason=f"{figure}; issue 16"),
    )


@pytest.fixture(scope="module")
def stack_run(tmp_path_factory):
    """``ellipca run`` on a committed stack, once per model: (manifest, report, out)."""

    def get(name):
        if name not in _RUNS:
            out = tmp_path_factory.mktemp("regression") / name
            r = CliRunner().invoke(
                main, ["run", f"sample_data/{name}", "-o", str(out), "-q", "--workers", "2"]
            )
            assert r.exit_code == 0, r.output
            with open(f"sample_data/{name}/manifest.json") as fh:
                man = json.load(fh)
            _RUNS[name] = (man, json.loads((out / "report.json").read_text()), out)
        return _RUNS[name]

    return get


def _slice_contours(name, out, s):
    a, _ = read_contours_csv(out / "contours" / f"{s['stem']}.csv")
    b, _ = read_contours_csv(f"sample_data/{name}/truth/{s['stem']}.csv")
    return a, b


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_every_slice_right_and_the_true_topology(name, stack_run):
    man, rep, out = stack_run(name)
    got = [s.get("contours_closed") for s in rep["slices"]]
    assert got == man["expected_contours"]
    for s in rep["slices"]:
        assert s["status"] == "ok", s
        a, b = _slice_contours(name, out, s)
        assert min(best_match_iou(a, b)) >= 0.8, s["stem"]
        if "repaired_from" in s:  # repaired with an adjacent slice as the prior
            k = [t["stem"] for t in rep["slices"]].index(s["stem"])
            nbrs = {rep["slices"][j]["stem"] for j in (k - 1, k + 1) if 0 <= j < len(got)}
            assert s["repaired_from"] in nbrs
    mesh_rep = rep["mesh"]
    assert mesh_rep["watertight"] and mesh_rep["winding_consistent"] and mesh_rep["volume"] > 0
    assert mesh_rep["bodies"] == man["mesh"]["bodies"]
    assert mesh_rep["euler_number"] == man["mesh"]["euler_number"]


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    [
        _miss("hand", "worst slice Hausdorff 2.09 δn (hand_021; goal 2.0; 1 of 24 over)"),
        _miss("pelvis", "worst slice Hausdorff 2.50 δn (pelvis_014; goal 2.0; 3 of 16 over)"),
        "skull",
    ],
)
def test_every_slice_within_noise_plus_one_spacing(name, stack_run):
    man, rep, out = stack_run(name)
    bound = (man["noise"] + 1.0) * man["delta_n"]
    worst = max(curve_hausdorff(*_slice_contours(name, out, s), step=0.25) for s in rep["slices"])
    assert worst <= bound


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)  # measured mean |SDF|: 0.46, 0.16, 0.21 δn
def test_mesh_as_close_to_the_surface_as_the_samples(name, stack_run):
    man, _, out = stack_run(name)
    assert man["noise_model"] == "uniform"  # mean |noise| = amplitude / 2
    mesh = trimesh.load(out / "mesh.stl", force="mesh")
    # |SDF| at the mesh vertices (the models' SDFs are exact or, for the ellipsoids,
    # within a few per cent near the surface)
    err = np.abs(MODELS[name].sdf(*mesh.vertices.T)).mean()
    assert err <= 0.5 * man["noise"] * man["delta_n"]


@pytest.mark.slow
def test_hand_repairs_are_worker_invariant_and_optional(tmp_path):
    def run(out, *extra):
        r = CliRunner().invoke(main, ["run", "sample_data/hand", "-o", str(out), "-q", *extra])
        assert r.exit_code == 0, r.output
        return json.loads((out / "report.json").read_text())

    a = run(tmp_path / "w1", "--workers", "1")
    b = run(tmp_path / "w2", "--workers", "2")
    assert any("repaired_from" in s for s in a["slices"])  # the stack needs repairs
    for s in a["slices"]:
        f = f"contours/{s['stem']}.csv"
        assert (tmp_path / "w1" / f).read_bytes() == (tmp_path / "w2" / f).read_bytes()
    assert (tmp_path / "w1" / "mesh.stl").read_bytes() == (
        tmp_path / "w2" / "mesh.stl"
    ).read_bytes()
    assert [s.get("repaired_from") for s in a["slices"]] == [
        s.get("repaired_from") for s in b["slices"]
    ]
    c = run(tmp_path / "raw", "--no-repair")
    assert c["parameters"]["repair"] is False
    assert not any("repaired_from" in s for s in c["slices"])


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_mesh_of_the_reconstruction_is_valid(name, stack_run):
    # issue 13: no self-intersections by the independent checker, and the mesh's
    # sections at the slices give back the slices' regions
    _, _, out = stack_run(name)
    mesh = trimesh.load(out / "mesh.stl", force="mesh")
    bad = self_intersecting_faces(mesh)
    assert len(bad) == 0, f"{len(bad)} self-intersecting faces"
    cs, z, _ = read_contours_dir(out / "contours")
    ious = reslice_ious(mesh, cs, z)
    assert ious.min() >= 0.999, f"plane {int(np.argmin(ious))}: IoU {ious.min():.4f}"

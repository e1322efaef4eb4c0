"""CI regression on the committed synthetic Hand/Pelvis/Skull-like stacks.

Each stack goes through ``ellipca run`` end to end and is compared with its ground
truth: every slice's contour count, each true contour matched by a reconstructed one
(area IoU ≥ 0.8), the Hausdorff distance per slice, the mesh's body count and Euler
number, and the mean distance of the mesh to the true surface. The bounds are the
figures measured when they were set with some margin (see BENCHMARKS.md).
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

# name: (max median / max per-slice Hausdorff in δn, max mean |sdf| of mesh vertices)
# measured: hand 0.86 / 2.42 / 0.69, pelvis 1.38 / 4.49 / 0.19, skull 0.60 / 1.44 / 0.21
EXPECT = {
    "skull": (1.0, 2.5, 0.4),
    "hand": (1.2, 3.5, 1.0),
    "pelvis": (1.8, 5.5, 0.4),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPECT))
def test_sample_stack_end_to_end(name, tmp_path):
    max_hd_median, max_hd, max_sdf = EXPECT[name]
    out = tmp_path / name
    r = CliRunner().invoke(
        main, ["run", f"sample_data/{name}", "-o", str(out), "-q", "--workers", "2"]
    )
    assert r.exit_code == 0, r.output
    with open(f"sample_data/{name}/manifest.json") as fh:
        man = json.load(fh)
    rep = json.loads((out / "report.json").read_text())
    got = [s.get("contours_closed") for s in rep["slices"]]
    assert got == man["expected_contours"]
    hds = []
    for s in rep["slices"]:
        assert s["status"] == "ok", s
        a, _ = read_contours_csv(out / "contours" / f"{s['stem']}.csv")
        b, _ = read_contours_csv(f"sample_data/{name}/truth/{s['stem']}.csv")
        # the right curves, not only the right number: no contour made of two fingers
        assert min(best_match_iou(a, b)) >= 0.8, s["stem"]
        hds.append(curve_hausdorff(a, b, step=0.25))
        if "repaired_from" in s:  # repaired with an adjacent slice as the prior
            k = [t["stem"] for t in rep["slices"]].index(s["stem"])
            nbrs = {rep["slices"][j]["stem"] for j in (k - 1, k + 1) if 0 <= j < len(got)}
            assert s["repaired_from"] in nbrs
    assert np.median(hds) <= max_hd_median * man["delta_n"]
    assert max(hds) <= max_hd * man["delta_n"]
    mesh_rep = rep["mesh"]
    assert mesh_rep["watertight"] and mesh_rep["winding_consistent"] and mesh_rep["volume"] > 0
    assert mesh_rep["bodies"] == man["mesh"]["bodies"]
    assert mesh_rep["euler_number"] == man["mesh"]["euler_number"]
    mesh = trimesh.load(out / "mesh.stl", force="mesh")
    # distance to the true surface: |SDF| at the mesh vertices (the models' SDFs are
    # exact or, for the ellipsoids, within a few per cent near the surface)
    err = np.abs(MODELS[name].sdf(*mesh.vertices.T)).mean()
    assert err <= max_sdf
    # the mesh of the noisy reconstruction is valid (issue 13): no self-intersections by
    # the independent checker, and its sections at the slices are the slices' regions
    bad = self_intersecting_faces(mesh)
    assert len(bad) == 0, f"{len(bad)} self-intersecting faces"
    cs, z, _ = read_contours_dir(out / "contours")
    ious = reslice_ious(mesh, cs, z)
    assert ious.min() >= 0.999, f"plane {int(np.argmin(ious))}: IoU {ious.min():.4f}"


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

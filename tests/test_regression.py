"""CI regression on the committed synthetic Hand/Pelvis/Skull-like stacks.

Each stack goes through ``ellipca run`` end to end and is compared with its ground
truth. The thresholds are the figures measured when they were set (see
BENCHMARKS.md); a drop below them is a regression. Where a figure misses the goal
(every slice's contour count right, the true Euler number) the test says so in its
expectation table rather than hiding it.
"""

import json

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from ellipca_cli.cli import main
from ellipca_cli.io import read_contours_csv
from ellipca_cli.metrics import curve_hausdorff
from ellipca_cli.synth import MODELS

# name: (min fraction of slices with the true contour count, max median Hausdorff / δn,
#        topology (bodies, Euler) must equal the truth, max mean |sdf| of mesh vertices)
EXPECT = {
    "skull": (1.0, 1.0, True, 0.3),
    "hand": (0.8, 1.5, False, 2.0),
    "pelvis": (0.5, 2.0, False, 3.0),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPECT))
def test_sample_stack_end_to_end(name, tmp_path):
    min_frac, max_hd, topo, max_sdf = EXPECT[name]
    out = tmp_path / name
    r = CliRunner().invoke(
        main, ["run", f"sample_data/{name}", "-o", str(out), "-q", "--workers", "2"]
    )
    assert r.exit_code in (0, 3), r.output
    with open(f"sample_data/{name}/manifest.json") as fh:
        man = json.load(fh)
    rep = json.loads((out / "report.json").read_text())
    got = [s.get("contours_closed") for s in rep["slices"]]
    frac = np.mean([g == e for g, e in zip(got, man["expected_contours"], strict=True)])
    assert frac >= min_frac, (got, man["expected_contours"])
    hds = []
    for s in rep["slices"]:
        if s["status"] != "ok":
            continue
        a, _ = read_contours_csv(out / "contours" / f"{s['stem']}.csv")
        b, _ = read_contours_csv(f"sample_data/{name}/truth/{s['stem']}.csv")
        hds.append(curve_hausdorff(a, b, step=0.25))
    assert np.median(hds) <= max_hd * man["delta_n"]
    mesh_rep = rep["mesh"]
    assert mesh_rep["watertight"] and mesh_rep["volume"] > 0
    if topo:
        assert mesh_rep["bodies"] == man["mesh"]["bodies"]
        assert mesh_rep["euler_number"] == man["mesh"]["euler_number"]
    mesh = trimesh.load(out / "mesh.stl", force="mesh")
    # distance to the true surface: |SDF| at the mesh vertices (the models' SDFs are
    # exact or, for the ellipsoids, within a few per cent near the surface)
    err = np.abs(MODELS[name].sdf(*mesh.vertices.T)).mean()
    assert err <= max_sdf

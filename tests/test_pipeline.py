import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from ellipca_cli.cli import main
from ellipca_cli.io import read_contours_csv
from ellipca_cli.synth import write_synthetic_stack


@pytest.fixture(scope="module")
def small_stack(tmp_path_factory):
    d = tmp_path_factory.mktemp("stack") / "pelvis"
    write_synthetic_stack("pelvis", d, slices=6, noise=1.0, seed=3, with_mesh=False)
    return d


def run(args):
    return CliRunner().invoke(main, ["run", *map(str, args)])


def read_report(out):
    return json.loads((out / "report.json").read_text())


def test_run_writes_everything(small_stack, tmp_path):
    out = tmp_path / "out"
    r = run([small_stack, "-o", out, "--workers", "1", "--plots", "--mesh-format", "ply", "-q"])
    assert r.exit_code == 0, r.output
    rep = read_report(out)
    assert rep["summary"] == {"slices": 6, "ok": 6, "failed": 0}
    s0 = rep["slices"][0]
    for key in (
        "file",
        "z",
        "points_read",
        "duplicates_dropped",
        "delta",
        "noise",
        "fragments",
        "crossings_split",
        "contours_closed",
        "contours_open",
        "points_unexplained",
        "point_accesses",
        "seconds",
        "status",
    ):
        assert key in s0
    assert rep["mesh"]["watertight"] and rep["mesh"]["path"] == "mesh.ply"
    assert rep["parameters"]["trace"]["max_trials"] == 10
    assert len(list((out / "contours").glob("*.csv"))) == 6
    for png in ["stack.png", "mesh.png", "pelvis_000.png"]:
        data = (out / "plots" / png).read_bytes()
        assert len(data) > 5000
        from matplotlib.image import imread

        img = imread(out / "plots" / png)
        assert img[..., :3].std() > 0.02  # not blank


def test_worker_count_invariance(small_stack, tmp_path):
    outs = []
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        r = run([small_stack, "-o", out, "--workers", w, "-q"])
        assert r.exit_code == 0, r.output
        outs.append(out)
    for f in sorted((outs[0] / "contours").iterdir()):
        assert f.read_bytes() == (outs[1] / "contours" / f.name).read_bytes()
    assert (outs[0] / "mesh.stl").read_bytes() == (outs[1] / "mesh.stl").read_bytes()


def test_refuses_to_overwrite(small_stack, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    r = run([small_stack, "-o", out, "-q"])
    assert r.exit_code == 2 and "use --force" in r.output
    assert (out / "keep.txt").read_text() == "mine"


def test_corrupt_slice_in_the_middle(small_stack, tmp_path):
    d = tmp_path / "in"
    shutil.copytree(small_stack, d)
    (d / "pelvis_002.xyz").write_text("1 2 3\nnot a number\n")
    before = (d / "pelvis_002.xyz").read_bytes()
    out = tmp_path / "out"
    r = run([d, "-o", out, "--workers", "1", "--json", "-q"])
    assert r.exit_code == 3, r.output
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["failed_slices"] == ["pelvis_002"] and summary["exit_code"] == 3
    rep = read_report(out)
    bad = [s for s in rep["slices"] if s["status"] == "failed"]
    assert len(bad) == 1 and "pelvis_002.xyz:2" in bad[0]["error"]
    assert rep["mesh"]["watertight"]  # lofted across the gap
    assert (d / "pelvis_002.xyz").read_bytes() == before
    r = run([d, "-o", tmp_path / "strict", "--strict", "-q"])
    assert r.exit_code == 3 and not (tmp_path / "strict").exists()


def test_fill_missing(small_stack, tmp_path):
    d = tmp_path / "in"
    shutil.copytree(small_stack, d)
    (d / "pelvis_003.xyz").unlink()
    out = tmp_path / "out"
    r = run([d, "-o", out, "--fill-missing", "--workers", "1", "-q"])
    assert r.exit_code == 0, r.output
    rep = read_report(out)
    filled = [s for s in rep["slices"] if s["filled"]]
    assert len(filled) == 1
    zs = [s["z"] for s in rep["slices"]]
    assert len(zs) == 6 and np.allclose(np.diff(zs), np.diff(zs)[0])
    assert filled[0]["contours_closed"] >= 1


def test_bad_input_and_usage(tmp_path):
    r = run([tmp_path / "nothing", "-o", tmp_path / "o"])
    assert r.exit_code == 2 and "no such file or folder" in r.output
    r = run([tmp_path, "-o", tmp_path / "o", "--mesh-format", "3mf"])
    assert r.exit_code == 2


def test_dask_local_cluster(small_stack, tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "dask"
    r = run([small_stack, "-o", out, "--scheduler", "local", "-q"])
    assert r.exit_code == 0, r.output
    ref = tmp_path / "ref"
    assert run([small_stack, "-o", ref, "--workers", "1", "-q"]).exit_code == 0
    for f in sorted((ref / "contours").iterdir()):
        a, _ = read_contours_csv(f)
        b, _ = read_contours_csv(out / "contours" / f.name)
        assert len(a) == len(b)
        for ca, cb in zip(a, b, strict=True):
            np.testing.assert_array_equal(ca.points, cb.points)

"""`ellipca slice`, `run` on a sliced folder and `run CLOUD --slice-spacing` (CliRunner)."""

import json
import sys

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from ellipca_cli.cli import main

CENTRE = np.array([100.0, -50.0, 30.0])
AXES = np.array([12.0, 8.0, 6.0])


def ellipsoid_cloud(n=40000, seed=0):
    """Points on an ellipsoid surface (roughly uniform by area), off the origin."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(4 * n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    p = v * AXES
    # thin to a uniform density by area: keep with probability ∝ the area element
    g = np.linalg.norm(v / AXES, axis=1) * AXES.prod()
    keep = rng.uniform(0, g.max(), len(g)) < g
    return p[keep][:n] + CENTRE


def ellipsoid_distance(p):
    """Approximate distance of points to the ellipsoid (first order)."""
    q = (p - CENTRE) / AXES
    r = np.linalg.norm(q, axis=1)
    grad = np.linalg.norm(q / AXES, axis=1)
    return np.abs(r**2 - 1) / (2 * grad)


@pytest.fixture
def runner():
    return CliRunner()


@pytest.fixture
def cloud(tmp_path):
    p = tmp_path / "egg.npy"
    np.save(p, ellipsoid_cloud())
    return p


def test_slice_writes_slices_and_slicing_json_and_prints_the_thickness(runner, tmp_path, cloud):
    before = cloud.read_bytes()
    r = runner.invoke(
        main, ["slice", str(cloud), "-o", str(tmp_path / "s"), "--axis", "x", "--spacing", "3"]
    )
    assert r.exit_code == 0, r.output
    assert "thickness" in r.stderr and "median nearest-neighbour spacing" in r.stderr
    assert "estimated" in r.stderr and "40000 points" in r.stderr
    rec = json.loads((tmp_path / "s" / "slicing.json").read_text())
    assert rec["axis"] == "x" and rec["frame"]["normal"] == [1.0, 0.0, 0.0]
    assert rec["frame"]["origin"] == [0.0, 0.0, 0.0]
    assert rec["source"]["path"] == str(cloud.resolve())
    levels = [p["level"] for p in rec["planes"]]
    assert np.allclose(np.diff(levels), 3.0) and len(levels) == 8
    assert f"{rec['thickness']:.4g}" in r.stderr
    files = sorted(p.name for p in (tmp_path / "s").glob("*.xyz"))
    assert files == sorted(p["file"] for p in rec["planes"] if p["file"])
    assert cloud.read_bytes() == before


def test_run_on_a_sliced_folder_puts_contours_and_mesh_on_the_cloud(runner, tmp_path, cloud):
    s, out = tmp_path / "s", tmp_path / "out"
    assert (
        runner.invoke(
            main, ["slice", str(cloud), "-o", str(s), "--normal", "1,1,0.5", "--spacing", "2.5"]
        ).exit_code
        == 0
    )
    r = runner.invoke(main, ["run", str(s), "-o", str(out), "--workers", "1"])
    assert r.exit_code == 0, r.output
    mesh = trimesh.load(out / "mesh.stl")
    assert mesh.is_watertight
    # on the scan: within a fraction of the spacing of the surface (not in the slice frame)
    d = ellipsoid_distance(mesh.vertices)
    assert np.median(d) < 0.3 * 2.5
    # the contour files are in world coordinates too
    rows = np.vstack(
        [
            np.loadtxt(f, delimiter=",", skiprows=1, usecols=(-3, -2, -1))  # x, y, z
            for f in (out / "contours").glob("*.csv")
        ]
    )
    assert np.median(ellipsoid_distance(rows)) < 0.3 * 2.5
    rep = json.loads((out / "report.json").read_text())
    assert rep["frame"]["normal"] == pytest.approx(np.array([1, 1, 0.5]) / 1.5)
    # `loft` on the contours folder maps them back into the frame: the same body
    r = runner.invoke(main, ["loft", str(out / "contours"), "-o", str(tmp_path / "m.stl")])
    assert r.exit_code == 0, r.output
    m2 = trimesh.load(tmp_path / "m.stl")
    assert m2.volume == pytest.approx(mesh.volume, rel=0.02)


def test_run_cloud_with_slice_spacing_in_one_go(runner, tmp_path, cloud):
    out = tmp_path / "out"
    r = runner.invoke(
        main,
        [
            "run",
            str(cloud),
            "-o",
            str(out),
            "--slice-spacing",
            "3",
            "--slice-axis",
            "y",
            "--workers",
            "1",
        ],
    )
    assert r.exit_code == 0, r.output
    # 6 planes 3 apart across the extent 16 along y
    assert (out / "slices" / "slicing.json").is_file()
    assert len(list((out / "slices").glob("*.xyz"))) == 6
    rep = json.loads((out / "report.json").read_text())
    assert rep["input"] == str(cloud) and rep["slicing"]["axis"] == "y"
    assert all(str(out) in e["file"] for e in rep["slices"])
    mesh = trimesh.load(out / "mesh.stl")
    assert mesh.is_watertight and np.median(ellipsoid_distance(mesh.vertices)) < 0.3 * 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["egg.npy", "out"]


def test_run_on_an_unsliced_cloud_file_suggests_slice(runner, tmp_path, cloud):
    p = tmp_path / "egg.xyz"
    np.savetxt(p, np.load(cloud)[:3000])
    r = runner.invoke(main, ["run", str(p), "-o", str(tmp_path / "out")])
    assert r.exit_code == 2
    assert "looks like an unsliced 3D point cloud" in r.stderr and "ellipca slice" in r.stderr
    assert not (tmp_path / "out").exists()


def test_run_on_a_ply_without_slice_options_suggests_slice(runner, tmp_path):
    p = tmp_path / "a.ply"
    trimesh.creation.icosphere().export(p)
    r = runner.invoke(main, ["run", str(p), "-o", str(tmp_path / "out")])
    assert r.exit_code == 2
    assert "is a 3D point cloud or mesh, not a stack of slices" in r.stderr
    assert "--slice-spacing H" in r.stderr


def test_a_mesh_as_cloud_prints_a_note(runner, tmp_path):
    p = tmp_path / "ball.ply"
    trimesh.creation.icosphere(subdivisions=4, radius=5).export(p)
    r = runner.invoke(main, ["slice", str(p), "-o", str(tmp_path / "s"), "--count", "4"])
    assert r.exit_code == 0, r.output
    assert (
        "ellipca: note: ball.ply is a mesh: its 2562 vertices are used as the point cloud"
        in r.stderr
    )


@pytest.mark.parametrize(
    ("make", "args", "message"),
    [
        ("csv_no_z", [], "c.csv:1: missing column 'z': the header names x, y, intensity"),
        ("csv_no_z", ["--columns", "x,y,height"], "missing column 'height'"),
        ("unknown", [], "unknown point cloud format '.e57'"),
        (
            "npy",
            ["--range", "500,600"],
            "empty slab range: the range 500,600 along the normal holds no point",
        ),
        (
            "npy",
            ["--thickness", "1e-9"],
            "empty slab range: no slab of thickness 1e-09 holds 3 points",
        ),
        (
            "las",
            [],
            (
                "reading .las/.laz files needs the optional extra 'las': "
                "pip install 'ellipca-cli[las]'"
            ),
        ),
    ],
)
def test_slice_errors_exit_2_with_a_message_and_write_nothing(
    runner, tmp_path, monkeypatch, make, args, message
):
    if make == "csv_no_z":
        src = tmp_path / "c.csv"
        src.write_text("x,y,intensity\n0,0,1\n1,0,1\n0,1,1\n")
    elif make == "unknown":
        src = tmp_path / "c.e57"
        src.write_bytes(b"\x00")
    elif make == "npy":
        src = tmp_path / "c.npy"
        np.save(src, ellipsoid_cloud(2000))
    else:
        src = tmp_path / "c.las"
        src.write_bytes(b"LASF")
        monkeypatch.setitem(sys.modules, "laspy", None)  # as without the extra
    before = src.read_bytes()
    r = runner.invoke(main, ["slice", str(src), "-o", str(tmp_path / "s"), "--count", "5", *args])
    assert r.exit_code == 2, r.output
    assert message in r.stderr
    assert r.stderr.startswith("ellipca: error: ")
    assert not (tmp_path / "s").exists() and src.read_bytes() == before
    # the same through run's one-go slicing
    r = runner.invoke(
        main,
        [
            "run",
            str(src),
            "-o",
            str(tmp_path / "o"),
            "--slice-count",
            "5",
            *[
                a.replace("--", "--slice-", 1) if a in ("--range", "--thickness") else a
                for a in args
            ],
        ],
    )
    assert r.exit_code == 2, r.output
    assert message in r.stderr and not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([], "give the distance between planes (--spacing H) or their number (--count N)"),
        (["--spacing", "1", "--count", "3"], "--spacing and --count exclude each other"),
        (
            ["--count", "3", "--normal", "1,2"],
            "expected 3 comma-separated numbers (NX,NY,NZ), got '1,2'",
        ),
        (["--count", "3", "--range", "4,1"], "range must be two finite numbers A < B, got 4,1"),
        (["--count", "3", "--axis", "w"], "'w' is not one of 'x', 'y', 'z', 'auto'"),
    ],
)
def test_slice_usage_errors(runner, tmp_path, cloud, args, message):
    r = runner.invoke(main, ["slice", str(cloud), "-o", str(tmp_path / "s"), *args])
    assert r.exit_code == 2
    assert message in r.stderr
    assert not (tmp_path / "s").exists()


def test_run_slice_options_need_a_spacing_or_count(runner, tmp_path, cloud):
    r = runner.invoke(main, ["run", str(cloud), "-o", str(tmp_path / "o"), "--slice-axis", "x"])
    assert r.exit_code == 2
    assert "--slice-axis slice a cloud: give --slice-spacing H or --slice-count N" in r.stderr


def test_run_reads_tolerant_slice_files(runner, tmp_path):
    """Semicolons, an extra column and a header: a stack that was rejected before."""
    d = tmp_path / "stack"
    d.mkdir()
    rng = np.random.default_rng(0)
    for k, z in enumerate((0.0, 1.0, 2.0, 3.0)):
        t = rng.uniform(0, 2 * np.pi, 400)
        rr = 10 + rng.uniform(-0.2, 0.2, 400)
        lines = ["x;y;z;intensity"] + [
            f"{a!r};{b!r};{z!r};{i}"
            for i, (a, b) in enumerate(
                zip((rr * np.cos(t)).tolist(), (rr * np.sin(t)).tolist(), strict=True)
            )
        ]
        (d / f"s{k}.csv").write_text("\n".join(lines) + "\n")
    r = runner.invoke(main, ["run", str(d), "-o", str(tmp_path / "out"), "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert trimesh.load(tmp_path / "out" / "mesh.stl").is_watertight


def tilted_torus_distance(p):
    a = np.radians(25)
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    q = (p - np.array([120.0, 40.0, 15.0])) @ rot  # rot.T applied to row vectors
    return np.abs(np.hypot(np.hypot(q[:, 0], q[:, 1]) - 30.0, q[:, 2]) - 11.0)


def test_committed_sample_cloud_reconstructs_the_tilted_torus(runner, tmp_path):
    """The demo's cloud (sample_data/cloud): the torus's topology, on the scan."""
    out = tmp_path / "out"
    args = ["run", "sample_data/cloud/torus_scan.csv", "-o", str(out), "-q"]
    r = runner.invoke(main, [*args, "--slice-spacing", "3", "--slice-axis", "x"])
    assert r.exit_code == 0, r.output
    rep = json.loads((out / "report.json").read_text())
    assert rep["summary"]["failed"] == 0
    m = rep["mesh"]
    assert m["watertight"] and m["bodies"] == 1 and m["euler_number"] == 0
    mesh = trimesh.load(out / "mesh.stl")
    pts, _ = trimesh.sample.sample_surface(mesh, 5000, seed=0)
    # mean distance to the true surface within a fraction of the slice spacing (3)
    assert tilted_torus_distance(np.asarray(pts)).mean() < 0.3 * 3


def test_help_of_slice_and_run_lists_the_slicing_options(runner):
    r = runner.invoke(main, ["slice", "--help"])
    assert r.exit_code == 0, r.output
    for opt in (
        "--axis",
        "--normal NX,NY,NZ",
        "--spacing",
        "--count",
        "--thickness",
        "--range A,B",
        "--columns",
    ):
        assert opt in r.output
    r = runner.invoke(main, ["run", "--help"])
    assert r.exit_code == 0, r.output
    for opt in (
        "--slice-spacing",
        "--slice-count",
        "--slice-normal NX,NY,NZ",
        "--slice-range A,B",
        "--columns",
    ):
        assert opt in r.output


def test_run_columns_pick_the_columns_of_headerless_slice_files(runner, tmp_path):
    d = tmp_path / "stack"
    d.mkdir()
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    for k in range(3):
        rows = np.column_stack([np.full(300, 7.0), 10 * np.cos(t), 10 * np.sin(t), np.full(300, k)])
        np.savetxt(d / f"s{k}.txt", rows, delimiter="\t")
    r = runner.invoke(main, ["run", str(d), "-o", str(tmp_path / "bad"), "--workers", "1"])
    # every file is refused (the reasons per file are issue 14's)
    assert r.exit_code == 2 and "no readable slice" in r.stderr
    r = runner.invoke(
        main, ["run", str(d), "-o", str(tmp_path / "out"), "--workers", "1", "--columns", "2,3,4"]
    )
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert [s["z"] for s in rep["slices"]] == [0.0, 1.0, 2.0]


def test_contours_columns(runner, tmp_path):
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    p = tmp_path / "s.csv"
    lines = ["id,east,north"] + [
        f"{i},{10 * float(np.cos(a))!r},{10 * float(np.sin(a))!r}" for i, a in enumerate(t.tolist())
    ]
    p.write_text("\n".join(lines) + "\n")
    out = tmp_path / "c.csv"
    r = runner.invoke(main, ["contours", str(p), "-o", str(out)])
    assert r.exit_code == 2 and "missing column 'x': the header names id, east, north" in r.stderr
    r = runner.invoke(main, ["contours", str(p), "-o", str(out), "--columns", "East,North"])
    assert r.exit_code == 0, r.output
    assert "1 closed" in r.stderr and out.is_file()
    r = runner.invoke(main, ["contours", str(p), "-o", str(out), "--force", "--columns", "0,1"])
    assert r.exit_code == 2 and "column numbers start at 1" in r.stderr


def test_round_trip_of_pyvistas_nut_lands_on_the_source_mesh(runner, tmp_path):
    """A mesh the project did not make: sampled, sliced along x, run, compared."""
    import os

    import pyvista as pv
    import pyvista.examples

    src = trimesh.load(
        os.path.join(os.path.dirname(pyvista.examples.__file__), "nut.ply"), process=False
    )
    pts, _ = trimesh.sample.sample_surface(src, 40000, seed=15)
    cloud = tmp_path / "nut.npy"
    np.save(cloud, np.asarray(pts))
    out = tmp_path / "out"
    r = runner.invoke(
        main, ["run", str(cloud), "-o", str(out), "-q", "--slice-count", "20", "--slice-axis", "x"]
    )
    assert r.exit_code == 0, r.output
    rep = json.loads((out / "report.json").read_text())
    assert rep["summary"]["failed"] == 0 and rep["mesh"]["watertight"]
    rec = json.loads((out / "slices" / "slicing.json").read_text())
    levels = [p["level"] for p in rec["planes"]]
    got = trimesh.load(out / "mesh.stl")
    probes, _ = trimesh.sample.sample_surface(got, 5000, seed=1)
    probes = np.asarray(probes)
    probes = probes[(probes[:, 0] >= levels[0]) & (probes[:, 0] <= levels[-1])]
    faces = np.column_stack([np.full(len(src.faces), 3), src.faces]).ravel()
    d = pv.PolyData(probes).compute_implicit_distance(
        pv.PolyData(np.asarray(src.vertices, float), faces)
    )
    # the requirement: within 0.3 slice spacings of the source, on average
    assert np.abs(d["implicit_distance"]).mean() <= 0.3 * rec["spacing"]


@pytest.mark.parametrize("command", ["slice", "run"])
def test_an_output_folder_holding_the_input_is_refused_even_with_force(runner, tmp_path, command):
    d = tmp_path / "scans"
    d.mkdir()
    src = d / "egg.npy"
    np.save(src, ellipsoid_cloud(3000))
    before = src.read_bytes()
    opt = "--spacing" if command == "slice" else "--slice-spacing"
    for out in (d, tmp_path):
        r = runner.invoke(main, [command, str(src), "-o", str(out), opt, "3", "--force"])
        assert r.exit_code == 2
        assert f"{out}: the output folder would replace the input {src}" in r.stderr
    assert src.read_bytes() == before

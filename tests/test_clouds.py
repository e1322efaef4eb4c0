import json
import sys

import numpy as np
import pytest
import trimesh

from ellipca_cli import clouds
from ellipca_cli.clouds import open_cloud, slice_cloud_file
from ellipca_cli.errors import InputError, SliceFileError
from ellipca_cli.io import read_stack
from ellipca_cli.slicing import SliceParams


def cloud_points(n=400, seed=0):
    rng = np.random.default_rng(seed)
    return np.round(rng.uniform(-50, 50, size=(n, 3)), 4)


def write_text(path, pts, sep, header=None, extra=True):
    rows = []
    if header is not None:
        rows.append(sep.join(header))
    for i, (x, y, z) in enumerate(pts):
        f = [repr(float(x)), repr(float(y)), repr(float(z))]
        if extra:
            f += [str(i % 7), "0.5"]
        rows.append(sep.join(f))
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize(
    ("sep", "name"), [(",", "a.csv"), (";", "a.csv"), ("\t", "a.txt"), (" ", "a.xyz")]
)
def test_text_clouds_with_extra_columns_and_each_delimiter(tmp_path, sep, name):
    pts = cloud_points()
    # columns in another order, other names beside them, any case
    header = ["intensity", "Z", "x", "Y", "gps_time"]
    rows = [header] + [
        [str(i), repr(float(z)), repr(float(x)), repr(float(y)), "1e9"]
        for i, (x, y, z) in enumerate(pts)
    ]
    p = tmp_path / name
    p.write_text("\n".join(sep.join(r) for r in rows) + "\n")
    c = open_cloud(p)
    np.testing.assert_array_equal(c.points(), pts)
    assert c.n_points == len(pts) and c.format == "text"


def test_cloudcompare_header_and_comments(tmp_path):
    pts = cloud_points(50)
    body = "\n".join(f"{x},{y},{z},255,0,0" for x, y, z in pts)
    p = tmp_path / "cc.txt"
    p.write_text("//X,Y,Z,R,G,B\n# exported\n" + body + "\n")
    np.testing.assert_array_equal(open_cloud(p).points(), pts)


def test_columns_pick_a_headerless_file_by_number(tmp_path):
    pts = cloud_points(60)
    p = write_text(tmp_path / "h.xyz", pts[:, [2, 0, 1]], " ")
    np.testing.assert_array_equal(open_cloud(p, columns=("2", "3", "1")).points(), pts)
    with pytest.raises(SliceFileError, match=r"expected 3 columns \(x y z\), found 5; .*--columns"):
        open_cloud(p)
    with pytest.raises(SliceFileError, match="asks for column 9, but the rows have 5 columns"):
        open_cloud(p, columns=("1", "2", "9"))
    with pytest.raises(SliceFileError, match="no header line; pick columns by number"):
        open_cloud(p, columns=("x", "y", "z"))


def test_missing_column_is_named_with_the_header_and_its_line(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("x,y,intensity\n0,0,1\n1,0,1\n0,1,1\n")
    with pytest.raises(SliceFileError) as ei:
        open_cloud(p)
    assert str(ei.value).startswith(f"{p}:1: missing column 'z': the header names x, y, intensity")
    with pytest.raises(SliceFileError, match="missing column 'height'"):
        open_cloud(p, columns=("x", "y", "height"))


def test_bad_row_beyond_the_first_chunk_names_its_line(tmp_path, monkeypatch):
    monkeypatch.setattr(clouds, "CHUNK", 500)
    pts = cloud_points(3000)
    lines = [f"{x} {y} {z}" for x, y, z in pts]
    lines[2345] = "1.0 2.0 oops"
    p = tmp_path / "big.xyz"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(SliceFileError) as ei:
        open_cloud(p)
    assert str(ei.value) == f"{p}:2346: non-numeric field 'oops'"
    x, y, z = pts[2345]
    lines[2345] = f"{x} {y} {z}"
    p.write_text("\n".join(lines) + "\n")
    c = open_cloud(p)
    np.testing.assert_array_equal(c.points(), pts)
    assert len(list(c.chunks())) > 2  # read in chunks


def test_npy_cloud(tmp_path):
    pts = cloud_points()
    np.save(tmp_path / "c.npy", pts.astype(np.float32))
    np.testing.assert_allclose(open_cloud(tmp_path / "c.npy").points(), pts, rtol=1e-6)
    np.save(tmp_path / "bad.npy", np.zeros((5, 4)))
    with pytest.raises(InputError, match=r"shape \(N, 3\), found \(5, 4\)"):
        open_cloud(tmp_path / "bad.npy")
    bad = pts.copy()
    bad[7, 1] = np.nan
    np.save(tmp_path / "nan.npy", bad)
    with pytest.raises(InputError, match="non-finite value in point 7"):
        open_cloud(tmp_path / "nan.npy").points()


def ply_header(fmt, n, props):
    lines = ["ply", f"format {fmt} 1.0", "comment written by the test", f"element vertex {n}"]
    lines += [f"property {t} {name}" for t, name in props]
    return ("\n".join([*lines, "end_header"]) + "\n").encode()


def test_ply_ascii_with_extra_properties(tmp_path):
    pts = cloud_points(100)
    body = "\n".join(f"{x} {y} {z} 0.25" for x, y, z in pts) + "\n"
    p = tmp_path / "a.ply"
    props = [("float", "x"), ("float", "y"), ("float", "z"), ("float", "intensity")]
    p.write_bytes(ply_header("ascii", len(pts), props) + body.encode())
    c = open_cloud(p)
    np.testing.assert_allclose(c.points(), pts, rtol=1e-6)
    assert c.note is None and c.format == "ply"


def test_ply_binary_with_colours(tmp_path):
    pts = cloud_points(100)
    dt = np.dtype(
        [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")]
    )
    rec = np.zeros(len(pts), dt)
    rec["x"], rec["y"], rec["z"] = pts.T
    rec["red"] = 200
    props = [("float", "x"), ("float", "y"), ("float", "z")] + [
        ("uchar", c) for c in ("red", "green", "blue")
    ]
    p = tmp_path / "b.ply"
    p.write_bytes(ply_header("binary_little_endian", len(pts), props) + rec.tobytes())
    np.testing.assert_allclose(open_cloud(p).points(), pts, rtol=1e-6)


@pytest.mark.parametrize("ext", [".ply", ".stl", ".obj", ".off"])
def test_a_mesh_given_as_a_cloud_uses_its_vertices_with_a_note(tmp_path, ext):
    m = trimesh.creation.icosphere(subdivisions=2, radius=3.0)
    p = tmp_path / f"m{ext}"
    m.export(p)
    c = open_cloud(p)
    got = c.points()
    # every vertex of the file, and nothing else (STL repeats them per face)
    np.testing.assert_allclose(
        np.unique(np.round(got, 5), axis=0), np.unique(np.round(m.vertices, 5), axis=0)
    )
    assert "is a mesh: its" in c.note and "vertices are used as the point cloud" in c.note


def test_unknown_format_and_missing_file(tmp_path):
    p = tmp_path / "scan.e57"
    p.write_bytes(b"\x00")
    with pytest.raises(
        InputError, match=r"unknown point cloud format '\.e57'; expected one of \.xyz"
    ):
        open_cloud(p)
    with pytest.raises(InputError, match="no such file"):
        open_cloud(tmp_path / "gone.ply")


def test_corrupt_ply_is_an_input_error(tmp_path):
    p = tmp_path / "bad.ply"
    p.write_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 10\n"
        b"property float x\nend_header\n\x00"
    )
    with pytest.raises(InputError, match=r"bad\.ply"):
        open_cloud(p)


def test_las_and_laz_clouds(tmp_path):
    laspy = pytest.importorskip("laspy", reason="laspy is the optional extra 'las'")
    pts = cloud_points(500) + np.array([500_000.0, 4_200_000.0, 120.0])  # UTM-like
    for ext in (".las", ".laz"):
        hdr = laspy.LasHeader(point_format=3, version="1.2")
        hdr.scales = np.array([0.0001, 0.0001, 0.0001])
        hdr.offsets = pts.min(axis=0)
        las = laspy.LasData(hdr)
        las.x, las.y, las.z = pts.T
        las.write(tmp_path / f"c{ext}")
        c = open_cloud(tmp_path / f"c{ext}")
        assert c.n_points == len(pts) and c.format == "las"
        np.testing.assert_allclose(c.points(), pts, atol=1e-4)


def test_missing_las_extra_says_how_to_install_it(tmp_path, monkeypatch):
    p = tmp_path / "scan.las"
    p.write_bytes(b"LASF")
    monkeypatch.setitem(sys.modules, "laspy", None)  # import laspy raises ImportError
    with pytest.raises(InputError) as ei:
        open_cloud(p)
    assert str(ei.value) == (
        f"{p}: reading .las/.laz files needs the optional extra 'las': "
        "pip install 'ellipca-cli[las]'"
    )


def test_slice_cloud_file_writes_slices_and_slicing_json(tmp_path):
    rng = np.random.default_rng(0)
    v = rng.normal(size=(20000, 3))
    pts = v / np.linalg.norm(v, axis=1, keepdims=True) * 10 + np.array([5.0, 6.0, 7.0])
    np.save(tmp_path / "s.npy", pts)
    before = (tmp_path / "s.npy").read_bytes()
    rec = slice_cloud_file(tmp_path / "s.npy", tmp_path / "out", SliceParams(axis="x", spacing=4.0))
    assert (tmp_path / "s.npy").read_bytes() == before
    on_disk = json.loads((tmp_path / "out" / "slicing.json").read_text())
    assert on_disk == json.loads(json.dumps(rec))
    assert rec["frame"]["normal"] == [1.0, 0.0, 0.0] and rec["axis"] == "x"
    assert rec["thickness_estimated"] and rec["thickness"] == pytest.approx(1.5 * rec["nn_spacing"])
    assert rec["source"]["points"] == 20000 and rec["source"]["path"].endswith("s.npy")
    # 5 planes 4 apart, centred on the extent -5..15 (random samples: nearly)
    assert [p["level"] for p in rec["planes"]] == pytest.approx([-3, 1, 5, 9, 13], abs=0.01)
    # the files read back as a stack at the planes' levels, in the slice frame
    st = read_stack(tmp_path / "out")
    assert st.z.tolist() == [p["level"] for p in rec["planes"]]
    np.testing.assert_array_equal(st.frame.normal, [1.0, 0.0, 0.0])
    for s in st.slices:
        r = np.hypot(s.points[:, 0] - 6.0, s.points[:, 1] - 7.0)  # (u, v) = (y, z)
        assert np.median(r) == pytest.approx(np.sqrt(100 - (s.z - 5.0) ** 2), abs=0.3)


def test_failed_slicing_leaves_no_output(tmp_path):
    np.save(tmp_path / "s.npy", cloud_points())
    with pytest.raises(InputError, match="empty slab range"):
        slice_cloud_file(
            tmp_path / "s.npy", tmp_path / "out", SliceParams(count=3, range=(100.0, 200.0))
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.npy"]


def test_binary_ply_big_endian_double_and_truncated(tmp_path):
    pts = cloud_points(80)
    props = [("double", "x"), ("double", "y"), ("double", "z")]
    p = tmp_path / "be.ply"
    p.write_bytes(ply_header("binary_big_endian", len(pts), props) + pts.astype(">f8").tobytes())
    np.testing.assert_array_equal(open_cloud(p).points(), pts)
    p.write_bytes(
        ply_header("binary_big_endian", len(pts), props) + pts[:50].astype(">f8").tobytes()
    )
    with pytest.raises(
        InputError, match=r"truncated PLY: 80 vertices need \d+ bytes, the file has"
    ):
        open_cloud(p)


def test_text_cloud_with_a_byte_order_mark(tmp_path):
    p = tmp_path / "bom.csv"
    p.write_bytes("X,Y,Z\n0,0,0\n1,0,0\n0,1,2\n".encode("utf-8-sig"))
    assert open_cloud(p).points().tolist() == [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 2.0]]

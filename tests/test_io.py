import numpy as np
import pytest

from ellipca_cli.contour import Contour
from ellipca_cli.errors import InputError, SliceFileError
from ellipca_cli.io import (
    atomic_dir,
    natural_key,
    read_contour_objects,
    read_contours_csv,
    read_contours_dir,
    read_slice,
    read_stack,
    write_contours_csv,
    write_mesh,
)

from .conftest import ring

TRI = "0 0\n1 0\n0 1\n"


def write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("name", "text", "line", "fragment"),
    [
        ("a.xyz", "0 0\n1 x\n0 1\n", 2, "non-numeric field 'x'"),
        ("b.xyz", "0 0\n1 0 3\n0 1\n", 2, "expected 2 columns"),
        ("c.xyz", "0 0 1 1\n", 1, "expected 2 or 3 columns"),
        ("d.xyz", "0 0\nnan 0\n0 1\n", 2, "non-finite"),
        ("e.xyz", "0 0\ninf 0\n0 1\n", 2, "non-finite"),
        ("f.csv", "x,y\n0,0\n1,oops\n", 3, "non-numeric field 'oops'"),
        ("g.csv", "a,b\n0,0\n", 1, "missing column 'x': the header names a, b"),
        ("h.xyz", "0 0 5\n1 0 5\n0 1 7\n", 3, "not planar"),
    ],
)
def test_bad_rows_name_file_and_line(tmp_path, name, text, line, fragment):
    p = write(tmp_path / name, text)
    with pytest.raises(SliceFileError) as ei:
        read_slice(p)
    msg = str(ei.value)
    assert msg.startswith(f"{p}:{line}: ")
    assert fragment in msg
    assert ei.value.line == line


@pytest.mark.parametrize(
    ("name", "text", "fragment"),
    [
        ("empty.xyz", "", "empty file"),
        ("comments.xyz", "# nothing\n\n", "empty file"),
        ("two.xyz", "0 0\n1 1\n", "at least 3 distinct points, found 2"),
        ("dups.xyz", "0 0\n0 0\n1 1\n1 1\n", "at least 3 distinct points, found 2"),
        ("s.ply", "0 0\n", "unknown extension '.ply'"),
    ],
)
def test_bad_files(tmp_path, name, text, fragment):
    p = write(tmp_path / name, text)
    with pytest.raises(SliceFileError, match=fragment) as ei:
        read_slice(p)
    assert str(p) in str(ei.value)


def test_unreadable_file(tmp_path):
    p = tmp_path / "bin.xyz"
    p.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(SliceFileError, match="not a text file"):
        read_slice(p)
    with pytest.raises(InputError, match="no such file"):
        read_stack(tmp_path / "missing")


def test_npy_and_csv_header_any_order(tmp_path):
    pts = np.array([[0.0, 0.0, 2.0], [1.0, 0.0, 2.0], [0.0, 1.0, 2.0]])
    np.save(tmp_path / "a.npy", pts)
    s = read_slice(tmp_path / "a.npy")
    assert s.z == 2.0 and s.points.shape == (3, 2)
    write(tmp_path / "b.csv", "z,y,x\n2,0,0\n2,0,1\n2,1,0\n")
    s = read_slice(tmp_path / "b.csv")
    np.testing.assert_array_equal(s.points, pts[:, :2])
    np.save(tmp_path / "bad.npy", np.zeros((3, 4)))
    with pytest.raises(SliceFileError, match=r"shape \(N, 2\) or \(N, 3\)"):
        read_slice(tmp_path / "bad.npy")


def test_duplicates_dropped_and_counted(tmp_path):
    p = write(tmp_path / "a.xyz", "# c\n0 0\n1 0\n1 0\n0 1 # trailing\n")
    s = read_slice(p)
    assert s.n_read == 4 and s.n_duplicates == 1 and len(s.points) == 3


def test_input_file_not_modified(tmp_path):
    p = write(tmp_path / "a.xyz", TRI)
    before = p.read_bytes()
    read_stack(tmp_path)
    assert p.read_bytes() == before


def test_natural_sort_and_z_from_order(tmp_path):
    for name in ("s10.xyz", "s2.xyz", "s1.xyz"):
        write(tmp_path / name, TRI)
    st = read_stack(tmp_path, z_spacing=0.5, z0=1.0)
    assert [s.stem for s in st.slices] == ["s1", "s2", "s10"]
    assert st.z.tolist() == [1.0, 1.5, 2.0]
    assert natural_key("a2") < natural_key("a10")


def test_sorted_by_z_when_present_and_glob(tmp_path):
    write(tmp_path / "a.xyz", "0 0 5\n1 0 5\n0 1 5\n")
    write(tmp_path / "b.xyz", "0 0 1\n1 0 1\n0 1 1\n")
    st = read_stack(tmp_path)
    assert [s.stem for s in st.slices] == ["b", "a"]
    st2 = read_stack(str(tmp_path / "*.xyz"))
    assert st2.z.tolist() == [1.0, 5.0]
    with pytest.raises(InputError, match="matches no files"):
        read_stack(str(tmp_path / "*.csv"))


def test_same_z_twice_is_an_error(tmp_path):
    write(tmp_path / "a.xyz", "0 0 5\n1 0 5\n0 1 5\n")
    write(tmp_path / "b.xyz", "0 0 5\n1 0 5\n0 1 5\n")
    with pytest.raises(SliceFileError, match="same z = 5"):
        read_stack(tmp_path)


def test_z_tolerance_relative_to_spacing(tmp_path):
    write(tmp_path / "a.xyz", "0 0 0\n1 0 0.0001\n0 1 0\n")
    write(tmp_path / "b.xyz", "0 0 1\n1 0 1\n0 1 1\n")
    assert len(read_stack(tmp_path).slices) == 2  # 1e-4 < 1e-3 * spacing
    with pytest.raises(SliceFileError, match="not planar"):
        read_stack(tmp_path, z_tolerance=1e-6)


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("0 0 0\n1 0 0\n0 1 0.5\n", 3),  # every line is data (the fast path)
        ("0 0 0\n\n1 0 0\n0 1 0.5\n", 4),  # a blank line counts
        ("# header\n0 0 0\n1 0 0\n   \n0 1 0.5\n\n", 5),  # comments and spaces
        ("\n0 0 0\r\n1 0 0\r\n0 1 0.5\r\n", 4),  # leading blank, CRLF
    ],
)
def test_off_plane_point_is_reported_on_its_line(tmp_path, text, line):
    write(tmp_path / "a.xyz", text)
    write(tmp_path / "b.xyz", "0 0 1\n1 0 1\n0 1 1\n")
    with pytest.raises(SliceFileError, match=rf"a\.xyz:{line}: .*not planar"):
        read_stack(tmp_path, z_tolerance=1e-6)


def test_single_stacked_file(tmp_path):
    rows = [f"{x} {y} {z}" for z in (0.0, 2.0, 1.0) for x, y in ((0, 0), (1, 0), (0, 1))]
    p = write(tmp_path / "all.xyz", "\n".join(rows) + "\n")
    st = read_stack(p)
    assert st.z.tolist() == [0.0, 1.0, 2.0]
    assert all(len(s.points) == 3 for s in st.slices)
    p2 = write(tmp_path / "flat.xyz", TRI)
    with pytest.raises(SliceFileError, match="x,y,z rows"):
        read_stack(p2)


def test_collect_mode_keeps_going(tmp_path):
    write(tmp_path / "s1.xyz", TRI)
    write(tmp_path / "s2.xyz", "0 0\nbad\n")
    write(tmp_path / "s3.xyz", TRI)
    st = read_stack(tmp_path, on_error="collect")
    assert [s.stem for s in st.slices] == ["s1", "s3"]
    assert st.z.tolist() == [0.0, 2.0]  # s2 keeps its place in the spacing
    assert st.errors[0][0] == "s2" and st.errors[0][1] == 1.0
    with pytest.raises(SliceFileError):
        read_stack(tmp_path)


def test_contour_csv_round_trip(tmp_path):
    cs = [
        Contour(ring(r=3.0, n=7), closed=True),
        Contour(np.array([[0.1, 0.2], [1 / 3, 2.0]]), closed=False),
    ]
    p = tmp_path / "c.csv"
    write_contours_csv(p, cs, 1.25)
    lines = p.read_text().splitlines()
    assert lines[0] == "contour,closed,x,y,z"
    assert len(lines) == 1 + 7 + 2  # closed contour does not repeat its first vertex
    back, z = read_contours_csv(p)
    assert z == 1.25
    assert [c.closed for c in back] == [True, False]
    for a, b in zip(cs, back, strict=True):
        np.testing.assert_array_equal(a.points, b.points)  # exact float round trip


def test_contour_csv_object_column_round_trip_and_old_files(tmp_path):
    cs = [
        Contour(ring(r=3.0, n=7), closed=True),
        Contour(ring(r=1.0, n=5, ccw=False), closed=True),
        Contour(np.array([[0.1, 0.2], [1 / 3, 2.0]]), closed=False),
    ]
    p = tmp_path / "c.csv"
    write_contours_csv(p, cs, 1.25, objects=[7, 7, None])
    lines = p.read_text().splitlines()
    assert lines[0] == "contour,object,closed,x,y,z"
    assert lines[1].startswith("0,7,1,") and lines[-1].startswith("2,,0,")
    back, z = read_contours_csv(p)
    assert z == 1.25 and [c.closed for c in back] == [True, True, False]
    for a, b in zip(cs, back, strict=True):
        np.testing.assert_array_equal(a.points, b.points)
    assert read_contour_objects(p) == [7, 7, None]
    # a file of an older run, without the column: read as before, no object IDs
    old = tmp_path / "old.csv"
    write_contours_csv(old, cs, 1.25)
    assert [len(c.points) for c in read_contours_csv(old)[0]] == [7, 5, 2]
    assert read_contour_objects(old) == [None, None, None]


def test_contour_csv_object_column_errors(tmp_path):
    p = write(tmp_path / "a.csv", "contour,object,closed,x,y,z\n0,1,1,0,0\n")
    with pytest.raises(SliceFileError, match=r"a.csv:2: expected 6 fields, found 5"):
        read_contours_csv(p)
    p = write(tmp_path / "b.csv", "contour,object,closed,x,y,z\n0,x,1,0,0,0\n")
    with pytest.raises(SliceFileError, match=r"b.csv:2: bad field"):
        read_contours_csv(p)
    rows = "0,1,1,0,0,0\n0,2,1,1,0,0\n0,1,1,0,1,0\n"
    p = write(tmp_path / "c.csv", "contour,object,closed,x,y,z\n" + rows)
    with pytest.raises(SliceFileError, match="contour 0 has mixed object IDs"):
        read_contours_csv(p)
    with pytest.raises(ValueError, match="objects must have 1 entries, got 2"):
        write_contours_csv(
            tmp_path / "d.csv", [Contour(ring(n=5), closed=True)], 0.0, objects=[0, 1]
        )


def test_contour_csv_errors(tmp_path):
    p = write(tmp_path / "c.csv", "x,y\n")
    with pytest.raises(SliceFileError, match="expected header"):
        read_contours_csv(p)
    p = write(tmp_path / "d.csv", "contour,closed,x,y,z\n0,1,0,0\n")
    with pytest.raises(SliceFileError, match=r"d.csv:2: expected 5 fields"):
        read_contours_csv(p)
    with pytest.raises(InputError, match=r"no contour \.csv"):
        read_contours_dir(tmp_path / "nothing")


def test_atomic_dir_refuses_and_cleans(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(InputError, match="use --force"):
        with atomic_dir(out):
            pass
    with pytest.raises(RuntimeError):
        with atomic_dir(out, force=True) as tmp:
            (tmp / "half.txt").write_text("x")
            raise RuntimeError("boom")
    assert not (out / "half.txt").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary left behind


@pytest.mark.parametrize("ext", [".stl", ".ply", ".obj", ".off", ".glb"])
def test_write_mesh_formats(tmp_path, ext):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=1)
    write_mesh(tmp_path / f"m{ext}", m)
    back = trimesh.load(tmp_path / f"m{ext}", force="mesh")
    assert len(back.faces) == len(m.faces)


def test_write_mesh_unknown_format(tmp_path):
    import trimesh

    with pytest.raises(InputError, match=r"unknown mesh format '\.xyz'"):
        write_mesh(tmp_path / "m.xyz", trimesh.creation.box())


def test_slice_errors_survive_pickling():
    import pickle

    err = SliceFileError("s1.xyz", "non-numeric field 'abc'", line=3)
    back = pickle.loads(pickle.dumps(err))
    assert isinstance(back, SliceFileError)
    assert (back.path, back.line, back.message, str(back)) == (
        err.path,
        err.line,
        err.message,
        str(err),
    )


def test_read_stack_through_a_map_is_the_same(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    for i in range(5):
        write(tmp_path / f"s{i}.xyz", f"0 0 {i}\n1 0 {i}\n0 1 {i}\n1 1 {i}\n")
    write(tmp_path / "s5.xyz", "0 0 5\n1 x 5\n")  # a bad slice is collected, not raised
    a = read_stack(tmp_path, on_error="collect")
    with ThreadPoolExecutor(2) as ex:
        b = read_stack(tmp_path, on_error="collect", map_fn=ex.map)
    assert [s.stem for s in a.slices] == [s.stem for s in b.slices]
    assert all(np.array_equal(x.points, y.points) for x, y in zip(a.slices, b.slices, strict=True))
    assert [str(e) for *_, e in a.errors] == [str(e) for *_, e in b.errors]
    assert "s5.xyz:2" in str(b.errors[0][2])

"""Tolerant slice files: delimiters, header-named columns, --columns, helpful errors."""

import json

import numpy as np
import pytest

from ellipca_cli.errors import InputError, SliceFileError
from ellipca_cli.io import read_slice, read_stack
from ellipca_cli.slicing import Frame
from ellipca_cli.tables import parse_columns, sniff_layout

from .conftest import ring

PTS = np.array([[0.0, 0.0], [1.5, 0.0], [0.0, 2.25], [3.0, 1.0]])
PTS_ROWS = PTS.tolist()  # Python floats, whose repr is the number


def rows(sep, header=None, z=None, extra=None):
    out = [sep.join(header)] if header else []
    for i, (x, y) in enumerate(PTS_ROWS):
        f = [repr(x), repr(y)] + ([repr(z)] if z is not None else [])
        if extra:
            f.append(str(extra * i))
        out.append(sep.join(f))
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("sep", [",", ";", "\t", " ", "   "])
@pytest.mark.parametrize("name", ["s.csv", "s.xyz", "s.txt"])
def test_each_delimiter_in_each_extension(tmp_path, sep, name):
    p = tmp_path / name
    p.write_text(rows(sep, z=4.0))
    s = read_slice(p)
    np.testing.assert_array_equal(s.points, PTS)
    assert s.z == 4.0


@pytest.mark.parametrize("sep", [",", ";", "\t", " "])
def test_extra_columns_are_ignored_when_a_header_names_x_y_z(tmp_path, sep):
    p = tmp_path / "s.csv"
    p.write_text(rows(sep, header=["x", "y", "z", "intensity"], z=2.0, extra=10))
    s = read_slice(p)
    np.testing.assert_array_equal(s.points, PTS)
    assert s.z == 2.0


def test_header_in_any_order_and_case_with_text_columns(tmp_path):
    p = tmp_path / "s.csv"
    lines = ["label;Y;X"] + [f"pt{i};{y!r};{x!r}" for i, (x, y) in enumerate(PTS_ROWS)]
    p.write_text("\n".join(lines) + "\n")
    np.testing.assert_array_equal(read_slice(p).points, PTS)


def test_columns_for_a_headerless_file(tmp_path):
    p = tmp_path / "s.xyz"
    p.write_text("\n".join(f"7 {x!r} 9 {y!r}" for x, y in PTS_ROWS) + "\n")
    with pytest.raises(SliceFileError) as ei:
        read_slice(p)
    assert str(ei.value) == (
        f"{p}:1: expected 2 or 3 columns (x y z), found 4; with more columns, name them "
        "in a header line or pick them with --columns"
    )
    np.testing.assert_array_equal(read_slice(p, columns=("2", "4")).points, PTS)
    st = read_stack(tmp_path, columns=("2", "4"))
    np.testing.assert_array_equal(st.slices[0].points, PTS)


def test_missing_column_names_the_header(tmp_path):
    p = tmp_path / "s.csv"
    p.write_text("x,z\n0,1\n1,1\n0,1\n")
    with pytest.raises(SliceFileError) as ei:
        read_slice(p)
    assert str(ei.value) == (
        f"{p}:1: missing column 'y': the header names x, z; it must name x, y (and z), "
        "or pick the columns with --columns"
    )


def test_a_row_of_another_width_names_the_delimiter(tmp_path):
    p = tmp_path / "s.csv"
    p.write_text("0;0\n1;0\n0;1;5\n")
    with pytest.raises(
        SliceFileError,
        match=r"s\.csv:3: expected 2 columns as on the first row, found 3 \(delimiter: semicolon\)",
    ):
        read_slice(p)


def test_parse_columns_refuses_column_zero():
    with pytest.raises(ValueError, match="column numbers start at 1"):
        parse_columns("0,1,2")


def test_sniff_layout_on_a_header_only_file_names_the_missing_rows():
    lay = sniff_layout("a.csv", [(1, "x,y,z")], want=("x", "y"), optional=("z",))
    assert lay.usecols == (0, 1, 2) and lay.header_line == 1


def test_z_spread_names_the_spread_and_suggests_what_to_do(tmp_path):
    p = tmp_path / "s.xyz"
    p.write_text("0 0 5\n1 0 5.02\n0 1 5\n1 1 5.042\n")
    with pytest.raises(SliceFileError) as ei:
        read_slice(p, z_tolerance=0.001)
    msg = str(ei.value)
    assert msg.startswith(f"{p}:4: slice is not planar: z spreads over 0.042 (from 5 to 5.042)")
    assert "--z-tolerance 0.05" in msg and "`ellipca slice`" in msg
    assert read_slice(p, z_tolerance=0.05).z == 5.0 + 0.01  # the median


def test_a_3d_cloud_as_one_file_is_called_an_unsliced_cloud(tmp_path):
    rng = np.random.default_rng(0)
    p = tmp_path / "scan.xyz"
    np.savetxt(p, rng.uniform(0, 10, size=(500, 3)))
    with pytest.raises(InputError) as ei:
        read_stack(p)
    msg = str(ei.value)
    assert msg.startswith(f"{p}: looks like an unsliced 3D point cloud (500 points on ")
    assert f"`ellipca slice {p} -o DIR --spacing H`" in msg
    assert "--slice-spacing H" in msg


@pytest.mark.parametrize("ext", [".ply", ".las", ".stl"])
def test_a_cloud_format_given_as_a_stack_points_to_slice(tmp_path, ext):
    p = tmp_path / f"scan{ext}"
    p.write_bytes(b"x")
    with pytest.raises(
        InputError,
        match=rf"a \{ext} file is a 3D point cloud or mesh, not a stack of slices; "
        r"cut it into slices with `ellipca slice",
    ):
        read_stack(p)


def test_a_tilted_stack_is_read_through_slicing_json(tmp_path):
    frame = Frame.from_normal((0.0, 0.5, np.sqrt(3) / 2), origin=(10.0, 20.0, 30.0))
    levels = [0.0, 1.5, 3.0]
    for k, w in enumerate(levels):
        uv = ring(r=5.0 - k, n=200)
        world = frame.to_world(np.column_stack([uv, np.full(len(uv), w)]))
        np.savetxt(tmp_path / f"t{k}.xyz", world)
    # a hand-written slicing.json: world coordinates, only the normal and the origin
    (tmp_path / "slicing.json").write_text(
        json.dumps(
            {
                "coordinates": "world",
                "frame": {"normal": frame.normal.tolist(), "origin": [10, 20, 30]},
            }
        )
    )
    st = read_stack(tmp_path)
    np.testing.assert_allclose(st.z, levels, atol=1e-9)
    for k, s in enumerate(st.slices):
        np.testing.assert_allclose(np.hypot(*s.points.T), 5.0 - k, atol=0.5)
    # without it, each file is not planar in z
    (tmp_path / "slicing.json").unlink()
    with pytest.raises(SliceFileError, match="not planar"):
        read_stack(tmp_path)


def test_bad_slicing_json_is_named(tmp_path):
    (tmp_path / "a.xyz").write_text("0 0 0\n1 0 0\n0 1 0\n")
    (tmp_path / "slicing.json").write_text("{not json")
    with pytest.raises(InputError, match=r"slicing\.json: cannot read the slicing file"):
        read_stack(tmp_path)
    (tmp_path / "slicing.json").write_text(
        '{"frame": {"normal": [0, 0, 1]}, "coordinates": "page"}'
    )
    with pytest.raises(InputError, match="'coordinates' must be 'slice' or 'world', got 'page'"):
        read_stack(tmp_path)


def test_a_byte_order_mark_does_not_hide_the_header(tmp_path):
    p = tmp_path / "excel.csv"
    p.write_bytes("x,y,z,note\n0,0,1,a\n1,0,1,b\n0,1,1,c\n".encode("utf-8-sig"))
    assert read_slice(p).points.tolist() == [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]


def test_a_decimal_comma_is_named(tmp_path):
    p = tmp_path / "eu.csv"
    p.write_text("x;y\n0,5;1,5\n1,0;2,0\n")
    with pytest.raises(SliceFileError) as ei:
        read_slice(p)
    assert (
        str(ei.value)
        == f"{p}:2: non-numeric field '0,5' (a decimal comma? numbers need a decimal point)"
    )

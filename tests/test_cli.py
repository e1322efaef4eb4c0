import json
import re
from pathlib import Path

import numpy as np
import pytest
import shapely
from click.testing import CliRunner

from ellipca_cli import __version__
from ellipca_cli.cli import main
from ellipca_cli.io import read_contours_csv
from ellipca_cli.synth import sample_random_positions

from .conftest import noisy_ring

# "ellipca: slice FILE (z=Z): 1 curve left open from (x, y) to (x, y): REASON"
NUM = r"(-?[\d.]+(?:e[-+]?\d+)?)"
OPEN_LINE = re.compile(
    rf"ellipca: slice (\S+) \(z=(\S+)\): 1 curve left open "
    rf"from \({NUM}, {NUM}\) to \({NUM}, {NUM}\): (\w+)"
)
# an open zig-zag far from the origin: the chord between its ends, (200, 0) and
# (240, 0), crosses its middle, so forced closure cannot close it on itself
ZIGZAG = np.array([[0.0, 0], [10, 12], [20, -12], [30, 12], [40, 0]]) + np.array([200.0, 0.0])
ZIGZAG_ENDS = ZIGZAG[[0, -1]]


def half_circle_points(seed, r=20.0):
    """A half circle (an open arc) sampled at random positions, so with gaps."""
    t = np.linspace(0, np.pi, 400)
    arc = np.column_stack([np.cos(t), np.sin(t)]) * r
    return sample_random_positions(
        [(arc, False)], spacing=0.5, half_width=0.2, rng=np.random.default_rng(seed)
    )


def zigzag_points(seed):
    return sample_random_positions(
        [(ZIGZAG, False)], spacing=0.2, half_width=0.1, rng=np.random.default_rng(seed)
    )


def assert_ends_are_zigzag_ends(start, end, tol=2.0):
    """The reported ends are the zig-zag's two ends (either way round), within tol."""
    got = np.array([start, end])
    d = np.minimum(
        np.hypot(*(got - ZIGZAG_ENDS).T).max(), np.hypot(*(got[::-1] - ZIGZAG_ENDS).T).max()
    )
    assert d <= tol, (start, end)


@pytest.fixture
def runner():
    return CliRunner()


def test_version_and_help(runner):
    r = runner.invoke(main, ["--version"])
    assert r.exit_code == 0 and __version__ in r.output
    r = runner.invoke(main, ["--help"])
    for cmd in ("synth", "contours", "run", "loft"):
        assert cmd in r.output


def test_contours_writes_csv_and_plot(runner, tmp_path):
    pts = noisy_ring(np.random.default_rng(0), r=40, noise=1.0)
    np.savetxt(tmp_path / "s.xyz", np.column_stack([pts, np.full(len(pts), 3.0)]))
    before = (tmp_path / "s.xyz").read_bytes()
    r = runner.invoke(
        main,
        [
            "contours",
            str(tmp_path / "s.xyz"),
            "-o",
            str(tmp_path / "c.csv"),
            "--plot",
            str(tmp_path / "c.png"),
        ],
    )
    assert r.exit_code == 0, r.output
    cs, z = read_contours_csv(tmp_path / "c.csv")
    assert z == 3.0 and len(cs) == 1 and cs[0].closed
    assert (tmp_path / "c.png").stat().st_size > 10_000
    assert (tmp_path / "s.xyz").read_bytes() == before
    r = runner.invoke(main, ["contours", str(tmp_path / "s.xyz"), "-o", str(tmp_path / "c.csv")])
    assert r.exit_code == 2 and "use --force" in r.output


def test_bad_input_exit_2_with_file_and_line(runner, tmp_path):
    (tmp_path / "bad.xyz").write_text("0 0\n1 zz\n")
    r = runner.invoke(main, ["contours", str(tmp_path / "bad.xyz"), "-o", str(tmp_path / "o.csv")])
    assert r.exit_code == 2
    assert f"{tmp_path / 'bad.xyz'}:2: non-numeric field 'zz'" in r.output
    assert "Traceback" not in r.output
    assert not (tmp_path / "o.csv").exists()


def test_loft_command(runner, tmp_path):
    r = runner.invoke(main, ["loft", "sample_data/pelvis/truth", "-o", str(tmp_path / "m.ply")])
    assert r.exit_code == 0, r.output
    assert "watertight=True" in r.output and "euler=-2" in r.output
    assert (tmp_path / "m.ply").exists()


def test_synth_command(runner, tmp_path):
    r = runner.invoke(
        main,
        [
            "synth",
            "skull",
            "-o",
            str(tmp_path / "sk"),
            "--slices",
            "3",
            "--noise",
            "2",
            "--no-mesh",
        ],
    )
    assert r.exit_code == 0, r.output
    man = json.loads((tmp_path / "sk" / "manifest.json").read_text())
    assert man["slices"] == 3 and man["noise"] == 2.0
    r = runner.invoke(main, ["synth", "skull", "-o", str(tmp_path / "sk")])
    assert r.exit_code == 2 and "use --force" in r.output
    r = runner.invoke(main, ["synth", "heart", "-o", str(tmp_path / "h")])
    assert r.exit_code == 2


def test_interrupt_exits_130_and_leaves_nothing(runner, tmp_path, monkeypatch):
    import ellipca_cli.pipeline as pl

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(pl, "reconstruct_stack", boom)
    out = tmp_path / "o"
    r = runner.invoke(main, ["run", "sample_data/pelvis", "-o", str(out), "-q"])
    assert r.exit_code == 130 and "interrupted" in r.output
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == []


def test_contours_help_documents_closed(runner):
    r = runner.invoke(main, ["contours", "--help"])
    assert r.exit_code == 0
    assert "--closed" in r.output and "Close every curve" in r.output


def test_contours_keeps_an_open_arc_open_unless_closed(runner, tmp_path, monkeypatch):
    # click's isolated_filesystem is deprecated (warnings are errors): the same, by hand
    monkeypatch.chdir(tmp_path)
    np.savetxt("arc.xyz", half_circle_points(seed=1))
    r = runner.invoke(main, ["contours", "arc.xyz", "-o", "open.csv", "--z", "1.5"])
    assert r.exit_code == 0, r.output
    cs, z = read_contours_csv(Path("open.csv"))
    assert z == 1.5 and [c.closed for c in cs] == [False]
    assert "0 closed, 1 open contours" in r.stderr and "left open" not in r.stderr

    r = runner.invoke(main, ["contours", "arc.xyz", "-o", "closed.csv", "--closed"])
    assert r.exit_code == 0, r.output
    cs, _ = read_contours_csv(Path("closed.csv"))
    # the chord closes a half circle into a simple ring: the half disc, matched by the
    # issue's rule for a right section (area IoU ≥ 0.9)
    assert [c.closed for c in cs] == [True]
    t = np.linspace(0, np.pi, 200)
    half_disc = shapely.Polygon(np.column_stack([np.cos(t), np.sin(t)]) * 20.0)
    got = shapely.Polygon(cs[0].points)
    assert got.intersection(half_disc).area / got.union(half_disc).area >= 0.9
    assert "1 closed, 0 open contours" in r.stderr and "left open" not in r.stderr


def test_contours_closed_says_where_and_why_a_curve_stays_open(runner, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    np.savetxt("zig.xyz", zigzag_points(seed=2))
    r = runner.invoke(main, ["contours", "zig.xyz", "-o", "open.csv"])
    assert r.exit_code == 0, r.output
    assert "left open" not in r.stderr  # nothing was asked to close

    # a warning, not progress: -q does not hide it
    r = runner.invoke(main, ["-q", "contours", "zig.xyz", "-o", "c.csv", "--closed"])
    assert r.exit_code == 0, r.output
    cs, _ = read_contours_csv(Path("c.csv"))
    assert [c.closed for c in cs] == [False]  # kept, as the open curve it is
    lines = [m for m in map(OPEN_LINE.search, r.stderr.splitlines()) if m]
    assert len(lines) == 1, r.stderr
    m = lines[0]
    assert m.group(1) == "zig.xyz" and m.group(2) == "0" and m.group(7) == "not_simple"
    x0, y0, x1, y1 = map(float, m.group(3, 4, 5, 6))
    assert_ends_are_zigzag_ends((x0, y0), (x1, y1))


def test_contours_closed_says_when_a_coarser_trace_closed_the_slice(runner, tmp_path, monkeypatch):
    # a slab across a CAD plate's holes, as its mesh vertices: the walls' vertex rings
    # are rungs 50:1 denser than the walls, so the estimated δ follows every rung and
    # only a coarser trace closes the walls; the user is told, with the estimate
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "bench"))
    import corpus as C

    case = C.mesh_stack("cad", "holes_plate", "vertices", "x", 0, slabs=12)[1]
    monkeypatch.chdir(tmp_path)
    np.savetxt("slab.xyz", np.column_stack([case.points, np.zeros(len(case.points))]))
    r = runner.invoke(main, ["contours", "slab.xyz", "-o", "c.csv", "--closed"])
    assert r.exit_code == 0, r.output
    m = re.search(r"δ=([0-9.e+-]+) .*traced at ([0-9.]+)× the estimated δ ([0-9.e+-]+)", r.stderr)
    assert m, r.stderr
    delta, factor, estimate = map(float, m.groups())
    # the estimate is the first trace's own δ, and the kept trace's is factor × it
    from ellipca_cli.trace import trace

    first = trace(case.points).scale.delta
    assert factor > 1.0 and estimate == pytest.approx(first, rel=1e-3)
    assert delta == pytest.approx(factor * first, rel=1e-3)
    assert "left open" not in r.stderr
    cs, _ = read_contours_csv(Path("c.csv"))
    assert cs and all(c.closed for c in cs)


def test_no_refine_leaves_the_traced_contour_and_run_reports_the_displacement(runner, tmp_path):
    # a ring of radius 40: refinement moves the traced vertices (off: they stay where the
    # tracer put them); run's report gives each slice's mean displacement
    pts = noisy_ring(np.random.default_rng(4), r=40, noise=1.0)
    np.savetxt(tmp_path / "s.xyz", np.column_stack([pts, np.full(len(pts), 3.0)]))
    got = {}
    for flag in ("--refine", "--no-refine"):
        out = tmp_path / f"c{flag}.csv"
        r = runner.invoke(main, ["contours", str(tmp_path / "s.xyz"), "-o", str(out), flag])
        assert r.exit_code == 0, r.output
        (got[flag],), _ = read_contours_csv(out)
    a, b = got["--refine"].points, got["--no-refine"].points
    ra, rb = shapely.LinearRing(a), shapely.LinearRing(b)
    assert not ra.equals(rb) and ra.hausdorff_distance(rb) <= 2.0  # moved, within the band
    for flag, want in (("--refine", True), ("--no-refine", False)):
        out = tmp_path / f"run{flag}"
        r = runner.invoke(main, ["run", "sample_data/pelvis", "-o", str(out), "-q", flag])
        assert r.exit_code == 0, r.output
        rep = json.loads((out / "report.json").read_text())
        d = [s["refine_mean_displacement"] for s in rep["slices"] if s["status"] == "ok"]
        assert d and all((x is not None and x > 0) if want else x is None for x in d)


def test_loft_names_a_slice_it_leaves_out(runner, tmp_path):
    # the middle slice holds only an open curve: the mesh is lofted without it, and
    # stderr says which slice and why
    from ellipca_cli import Contour, write_contours_csv

    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    ring = np.column_stack([np.cos(t), np.sin(t)]) * 10
    src = tmp_path / "cs"
    src.mkdir()
    for k in range(5):
        c = Contour(ring[:25], closed=False) if k == 2 else Contour(ring, closed=True)
        write_contours_csv(src / f"s{k}.csv", [c], float(k))
    r = runner.invoke(main, ["loft", str(src), "-o", str(tmp_path / "m.ply")])
    assert r.exit_code == 0, r.output
    assert "slice 2 (z=2) left out of the mesh: 1 open contour, no closed one" in r.output
    assert (tmp_path / "m.ply").exists()

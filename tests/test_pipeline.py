import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from ellipca_cli.cli import main
from ellipca_cli.io import Slice, read_contours_csv
from ellipca_cli.metrics import best_match_iou, curve_hausdorff
from ellipca_cli.params import RunConfig, TopologyParams, TraceParams
from ellipca_cli.pipeline import describe_unclosed, reconstruct_stack, unclosed_entries
from ellipca_cli.synth import sample_random_positions
from ellipca_cli.topology.closure import OpenEnd

from .conftest import noisy_ring, synthetic_pelvis
from .test_cli import OPEN_LINE, assert_ends_are_zigzag_ends, half_circle_points, zigzag_points


@pytest.fixture(scope="module")
def small_stack(tmp_path_factory):
    return synthetic_pelvis(tmp_path_factory, 6)


def run(args):
    return CliRunner().invoke(main, ["run", *map(str, args)])


def read_report(out):
    return json.loads((out / "report.json").read_text())


def test_run_writes_everything(small_stack, tmp_path):
    out = tmp_path / "out"
    r = run([small_stack, "-o", out, "--workers", "1", "--plots", "--mesh-format", "ply", "-q"])
    assert r.exit_code == 0, r.output
    rep = read_report(out)
    assert rep["summary"] == {"slices": 6, "ok": 6, "failed": 0, "internal_errors": 0}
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
        "pinches_split",
        "delta_estimate",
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
    # the file and line once, beside the reason (not "F: F:2: ...")
    assert len(bad) == 1 and bad[0]["file"].endswith("pelvis_002.xyz") and bad[0]["line"] == 2
    assert bad[0]["error"] == "non-numeric field 'not'"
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
    # the filled slice is the missing one: its true contours, each matched (IoU ≥ 0.8),
    # within the doubled noise (two projected slices) plus one spacing
    got, _ = read_contours_csv(out / "contours" / f"{filled[0]['stem']}.csv")
    truth, _ = read_contours_csv(d / "truth" / "pelvis_003.csv")
    assert filled[0]["contours_closed"] == len(truth)
    assert min(best_match_iou(got, truth)) >= 0.8
    assert curve_hausdorff(got, truth, step=0.25) <= 2 * 1.0 + 1.0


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


def random_position_stack(folder, n=6, seed=7, extra=None):
    """Slices of an ellipse growing with z, 300 points at random arc positions each.

    Random positions leave gaps of several mean spacings (the issue's failing case:
    ``no closed contour`` on a few slices in 100). ``extra`` maps a slice index to
    ``("add", points)`` (added to its sample) or ``("replace", points)`` (its sample).
    Returns the largest angular gap of the ellipse samples, in mean spacings.
    """
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    folder.mkdir()
    largest = 0.0
    for k in range(n):
        a, b = 10.0 + 0.4 * k, 8.0 + 0.3 * k
        truth = np.column_stack([a * np.cos(t), b * np.sin(t)])
        pts = sample_random_positions(
            [(truth, True)], spacing=2 * np.pi * 10 / 300, half_width=0.3, rng=rng
        )
        ang = np.sort(np.arctan2(pts[:, 1] / b, pts[:, 0] / a))
        gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
        largest = max(largest, float(gaps.max() * len(pts) / (2 * np.pi)))
        kind, more = (extra or {}).get(k, (None, None))
        if kind == "add":
            pts = np.vstack([pts, more])
        elif kind == "replace":
            pts = more
        np.savetxt(folder / f"s{k}.xyz", np.column_stack([pts, np.full(len(pts), float(k))]))
    return largest


def test_run_closes_every_slice_sampled_at_random_positions(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    largest_gap = random_position_stack(tmp_path / "in")
    assert largest_gap > 4  # the sample really has gaps
    r = run(["in", "-o", "out", "--workers", "1"])
    assert r.exit_code == 0, r.output
    rep = read_report(tmp_path / "out")
    assert rep["summary"] == {"slices": 6, "ok": 6, "failed": 0, "internal_errors": 0}
    assert rep["parameters"]["topology"]["closed"] is True  # a stack is closed sections
    assert all(s["unclosed"] == [] for s in rep["slices"])
    for k in range(6):
        cs, z = read_contours_csv(tmp_path / "out" / "contours" / f"s{k}.csv")
        assert z == k and [c.closed for c in cs] == [True]
    assert rep["mesh"]["watertight"] and rep["mesh"]["bodies"] == 1
    assert "left open" not in r.stderr and "failed" not in r.stderr


def test_run_reports_a_curve_that_cannot_close(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    random_position_stack(tmp_path / "in", extra={2: ("add", zigzag_points(seed=3))})
    r = run(["in", "-o", "out", "--workers", "1", "-q"])
    # the slice keeps its closed contour: one curve left open does not fail it
    assert r.exit_code == 0, r.output
    rep = read_report(tmp_path / "out")
    assert rep["summary"] == {"slices": 6, "ok": 6, "failed": 0, "internal_errors": 0}
    assert len(list((tmp_path / "out" / "contours").glob("*.csv"))) == 6
    by_stem = {s["stem"]: s for s in rep["slices"]}
    assert all(by_stem[f"s{k}"]["unclosed"] == [] for k in (0, 1, 3, 4, 5))
    (entry,) = by_stem["s2"]["unclosed"]
    assert sorted(entry) == ["end", "forced", "reason", "start"]
    assert entry["reason"] == "not_simple" and entry["forced"] is False  # a zig-zag: not round
    assert_ends_are_zigzag_ends(entry["start"], entry["end"])
    cs, _ = read_contours_csv(tmp_path / "out" / "contours" / "s2.csv")
    assert sorted(c.closed for c in cs) == [False, True]
    assert rep["mesh"]["watertight"] and rep["mesh"]["bodies"] == 1
    # on stderr under -q (a warning, not progress), the same coordinates as the report
    lines = [m for m in map(OPEN_LINE.search, r.stderr.splitlines()) if m]
    assert len(lines) == 1, r.stderr
    m = lines[0]
    assert m.group(1).endswith("s2.xyz") and m.group(2) == "2" and m.group(7) == "not_simple"
    x0, y0, x1, y1 = map(float, m.group(3, 4, 5, 6))
    np.testing.assert_allclose([x0, y0, x1, y1], [*entry["start"], *entry["end"]], rtol=1e-5)
    assert "slices ok" not in r.stderr  # the summary is what -q hides


def test_run_fails_a_slice_without_closed_contour_and_says_where(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    random_position_stack(tmp_path / "in", extra={2: ("replace", zigzag_points(seed=4))})
    r = run(["in", "-o", "out", "--workers", "1", "--json", "-q"])
    assert r.exit_code == 3, r.output
    assert json.loads(r.stdout.strip().splitlines()[-1])["failed_slices"] == ["s2"]
    rep = read_report(tmp_path / "out")
    (bad,) = [s for s in rep["slices"] if s["status"] == "failed"]
    assert bad["stem"] == "s2"
    prefix = "ReconstructionError: no closed contour; 1 curve left open from ("
    assert bad["error"].startswith(prefix) and bad["error"].endswith("): not_simple")
    (entry,) = bad["unclosed"]
    assert_ends_are_zigzag_ends(entry["start"], entry["end"])
    line = f"ellipca: slice failed: {bad['file']} (z=2): {bad['error']}"
    assert r.stderr.count(line) == 1 and r.stderr.count("slice failed") == 1, r.stderr
    written = sorted(p.name for p in (tmp_path / "out" / "contours").iterdir())
    assert written == ["s0.csv", "s1.csv", "s3.csv", "s4.csv", "s5.csv"]
    assert rep["mesh"]["watertight"]  # lofted across the gap


def test_reconstruct_stack_closes_whatever_the_params_say():
    pts = half_circle_points(seed=5)
    slices = [Slice(pts, 0.0, "arc", "arc", len(pts), 0)]
    cfg = RunConfig(trace=TraceParams(), topology=TopologyParams(closed=False), workers=1)
    (res,) = reconstruct_stack(slices, cfg)
    assert res.ok and [c.closed for c in res.contours] == [True]
    assert res.unclosed == []


def test_describe_unclosed_names_the_first_few_and_counts_the_rest():
    ends = [OpenEnd((float(k), 0.5), (float(k), 2.0), f"r{k}") for k in range(5)]
    entries = unclosed_entries(ends)
    assert entries[1] == {"start": [1.0, 0.5], "end": [1.0, 2.0], "reason": "r1", "forced": False}
    msg = describe_unclosed(entries)
    assert msg == (
        "5 curves left open: from (0, 0.5) to (0, 2): r0; from (1, 0.5) to (1, 2): r1; "
        "from (2, 0.5) to (2, 2): r2; and 2 more"
    )
    assert describe_unclosed(entries[:3]).endswith("from (2, 0.5) to (2, 2): r2")
    assert describe_unclosed(entries[:1]) == "1 curve left open from (0, 0.5) to (0, 2): r0"


def test_invariant_checks_reach_spawned_workers():
    # a spawned worker starts with the module default (off): the flag travels in the config
    import concurrent.futures as cf
    import multiprocessing as mp

    pts = noisy_ring(np.random.default_rng(3), r=30, noise=0.5)
    slices = [Slice(pts, float(k), f"s{k}", f"s{k}", len(pts), 0) for k in range(2)]
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=2, mp_context=ctx) as ex:
        for flag in (True, False):
            cfg = RunConfig(checks=flag, repair=False, workers=2)
            out = reconstruct_stack(slices, cfg, executor=ex)
            assert [o.stats["invariant_checks"] for o in out] == [flag, flag]


def test_report_says_which_dome_fell_back_to_flat_and_why(small_stack, tmp_path, monkeypatch):
    # issue 16: report.json shows every dome cap that closed flat, with the reason
    import shapely

    def boom(*args, **kwargs):
        raise shapely.errors.GEOSException("TopologyException: found non-noded intersection")

    monkeypatch.setattr(shapely, "maximum_inscribed_circle", boom)
    out = tmp_path / "out"
    r = run([small_stack, "-o", out, "--workers", "1", "-q"])
    assert r.exit_code == 0, r.output
    rep = read_report(out)
    fb = rep["mesh"]["cap_fallbacks"]
    assert fb, rep["mesh"]
    assert {f["side"] for f in fb} == {"top", "bottom"}
    stems = [s["stem"] for s in rep["slices"]]
    assert {f["stem"] for f in fb} <= {stems[0], stems[-1]}
    assert all("non-noded intersection" in f["reason"] for f in fb)


def test_run_keeps_slices_only_a_coarser_trace_closes_and_says_so(tmp_path, monkeypatch):
    # two slabs across a CAD plate's holes, as its own mesh vertices (the walls' vertex
    # rings are rungs 50:1 denser than the walls): at the estimated δ each leaves
    # curves open; run keeps both, each from a coarser trace, and report.json says by
    # how much
    from pathlib import Path

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "bench"))
    import corpus as C

    cases = C.mesh_stack("cad", "holes_plate", "vertices", "x", 0, slabs=12)[1:4:2]
    monkeypatch.chdir(tmp_path)
    (tmp_path / "in").mkdir()
    for k, c in enumerate(cases):
        np.savetxt(f"in/s{k}.xyz", np.column_stack([c.points, np.full(len(c.points), 6.0 * k)]))
    r = run(["in", "-o", "out", "--workers", "1", "-q"])
    assert r.exit_code == 0, r.output
    rep = read_report(tmp_path / "out")
    assert rep["summary"]["ok"] == 2
    assert all(s["contours_open"] == 0 and s["contours_closed"] >= 1 for s in rep["slices"])
    assert all(s["coarse"] > 1.0 for s in rep["slices"]), [s["coarse"] for s in rep["slices"]]
    # the slice's own estimate (the first trace's δ) is kept beside the δ of the trace
    # used, which is coarse × it
    from ellipca_cli.trace import trace

    for s, c in zip(rep["slices"], cases, strict=True):
        first = trace(c.points).scale.delta
        assert s["delta_estimate"] == pytest.approx(first, rel=1e-9)
        assert s["delta"] == pytest.approx(s["coarse"] * first, rel=1e-9)
        assert s["pinches_split"] == 0  # a plate's walls cross nothing
    assert rep["mesh"]["watertight"]


def test_describe_unclosed_says_which_curves_were_closed_by_force():
    ends = [
        OpenEnd((0.0, 0.5), (0.0, 2.0), "not_simple"),
        OpenEnd((1.0, 0.5), (1.0, 2.0), "crosses", forced=True),
    ]
    msg = describe_unclosed(unclosed_entries(ends))
    assert msg.startswith("1 curve left open from (0, 0.5) to (0, 2): not_simple; ")
    assert msg.endswith(
        "1 curve closed by force (the largest region it bounds with its chord) "
        "from (1, 0.5) to (1, 2): crosses"
    )
    assert [e["forced"] for e in unclosed_entries(ends)] == [False, True]

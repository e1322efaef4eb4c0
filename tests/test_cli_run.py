"""`ellipca run` as users meet it (issue 14): messages, exit codes, files written."""

import json
import os
import re
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import click
import numpy as np
import pytest
from click.testing import CliRunner

from ellipca_cli.cli import main

from .conftest import ring


def run(args):
    return CliRunner().invoke(main, ["run", *args])


def write_rings(folder, zs, *, extra_col=False, bad_row=None):
    """Ring slice files s0, s1, ... at levels zs (3 columns), optionally with a bad row."""
    folder.mkdir(parents=True, exist_ok=True)
    pts = ring(r=20.0, n=160)
    for k, z in enumerate(zs):
        cols = [pts, np.full((len(pts), 1), float(z))]
        if extra_col:
            cols.append(np.ones((len(pts), 1)))
        text = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in np.hstack(cols))
        if bad_row == k:
            text += "\n1.0 2.0 abc"
        (folder / f"s{k}.xyz").write_text(text + "\n")


def mode(p):
    return stat.S_IMODE(os.stat(p).st_mode)


@pytest.fixture
def umask022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def test_outputs_get_ordinary_permissions(tmp_path, monkeypatch, umask022):
    monkeypatch.chdir(tmp_path)
    write_rings(tmp_path / "in", [0, 1, 2])
    r = run(["in", "-o", "out", "--workers", "1", "-q"])
    assert r.exit_code == 0, r.output
    assert mode("out") == 0o755 and mode("out/contours") == 0o755
    for f in ("out/mesh.stl", "out/report.json", "out/contours/s1.csv"):
        assert mode(f) == 0o644, f
    r = CliRunner().invoke(main, ["contours", "in/s0.xyz", "-o", "c.csv"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["loft", "out/contours", "-o", "m.ply"])
    assert r.exit_code == 0, r.output
    assert mode("c.csv") == 0o644 and mode("m.ply") == 0o644


def test_no_readable_file_names_each_reason_then_counts(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_rings(tmp_path / "in", range(7), extra_col=True)
    r = run(["in", "-o", "out", "-q"])
    assert r.exit_code == 2
    assert "in: no readable slice file (7 rejected):" in r.stderr
    reason = "expected 2 or 3 columns (x y z), found 4"
    named = [ln for ln in r.stderr.splitlines() if reason in ln]
    assert len(named) == 5 and named[0].strip().startswith(os.path.join("in", "s0.xyz") + ":1:")
    assert "--columns" in named[0]  # the hint
    assert "... and 2 more files rejected" in r.stderr
    assert not (tmp_path / "out").exists()


def test_jittered_z_names_the_tolerance_to_use(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_rings(tmp_path / "in", [0, 1, 2])
    rng = np.random.default_rng(0)
    for f in sorted((tmp_path / "in").iterdir()):
        a = np.loadtxt(f)
        a[:, 2] += rng.uniform(-0.01, 0.01, len(a))
        np.savetxt(f, a)
    r = run(["in", "-o", "out", "-q"])
    assert r.exit_code == 2 and r.stderr.count("--z-tolerance 0.02") == 3, r.stderr
    r = run(["in", "-o", "out", "-q", "--z-tolerance", "0.02"])
    assert r.exit_code == 0, r.output


@pytest.mark.parametrize("quiet", [False, True])
def test_bad_row_in_one_file_is_a_failed_slice_named_once(tmp_path, monkeypatch, quiet):
    monkeypatch.chdir(tmp_path)
    write_rings(tmp_path / "in", [0, 1, 2, 3], bad_row=1)
    r = run(["in", "-o", "out", "--workers", "1", *(["-q"] if quiet else [])])
    # one unreadable file among readable ones: exit 3, the others written
    assert r.exit_code == 3, r.output
    f = os.path.join("in", "s1.xyz")
    lines = [ln for ln in r.stderr.splitlines() if "s1.xyz" in ln]
    assert lines == [f"ellipca: slice failed: {f}:161: non-numeric field 'abc'"], r.stderr
    rep = json.loads(Path("out/report.json").read_text())
    assert [s["stem"] for s in rep["slices"]] == ["s0", "s1", "s2", "s3"]  # z order
    assert rep["slices"][1]["status"] == "failed" and rep["slices"][1]["line"] == 161
    assert sorted(p.name for p in Path("out/contours").iterdir()) == ["s0.csv", "s2.csv", "s3.csv"]
    assert Path("out/mesh.stl").stat().st_size > 0
    assert ("slices ok" in r.stderr) is not quiet  # -q hides the summary, not failures


def test_glob_input_takes_slice_files_only(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_rings(tmp_path / "in", [0, 1, 2])
    (tmp_path / "in" / "manifest.json").write_text('{"slices": 3}')
    r = run(["in/*", "-o", "out", "-q", "--workers", "1"])
    assert r.exit_code == 0, r.output
    rep = json.loads(Path("out/report.json").read_text())
    assert [s["stem"] for s in rep["slices"]] == ["s0", "s1", "s2"]
    r = run(["in/*.json", "-o", "out2", "-q"])
    assert r.exit_code == 2 and "matches 1 files but no slice files" in r.stderr


def test_gap_in_z_is_warned(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_rings(tmp_path / "in", [0, 1, 2, 100])
    r = run(["in", "-o", "out", "-q", "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert (
        "ellipca: warning: gap in z from 2 (s2) to 100 (s3), 98 against a spacing of 1; "
        "lofted straight across" in r.stderr
    )
    rep = json.loads(Path("out/report.json").read_text())
    assert [(g["from"]["stem"], g["to"]["stem"]) for g in rep["gaps"]] == [("s2", "s3")]
    write_rings(tmp_path / "even", [0, 1, 2, 3])
    r = run(["even", "-o", "out2", "-q", "--workers", "1"])
    assert r.exit_code == 0 and "gap" not in r.stderr


def test_fill_missing_fills_a_failed_slice_from_its_neighbours(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_rings(tmp_path / "in", range(5))
    # slice s2's sample: a few scattered points, which make no section
    (tmp_path / "in" / "s2.xyz").write_text("0 0 2\n5 1 2\n-3 4 2\n2 -6 2\n")
    r = run(["in", "-o", "skip", "-q", "--workers", "1"])
    assert r.exit_code == 3 and "ellipca: slice failed: " in r.stderr
    reason = json.loads(Path("skip/report.json").read_text())["slices"][2]["error"]
    assert not Path("skip/contours/s2.csv").exists()
    r = run(["in", "-o", "out", "-q", "--workers", "2", "--fill-missing", "--json"])
    assert r.exit_code == 3, r.output  # its own sample was not reconstructed
    line = f"ellipca: slice failed: {os.path.join('in', 's2.xyz')} (z=2): {reason}; "
    assert line + "filled from its neighbours' points (--fill-missing)" in r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["filled_slices"] == ["s2"] and summary["failed_slices"] == []
    rep = json.loads(Path("out/report.json").read_text())
    s2 = rep["slices"][2]
    assert (s2["stem"], s2["status"], s2["filled"], s2["fill_reason"]) == ("s2", "ok", True, reason)
    assert s2["points_read"] == 160  # the neighbours' points (the same ring), each once
    # its contour: the ring of radius 20 its neighbours have, within their noise (none)
    rows = np.genfromtxt("out/contours/s2.csv", delimiter=",", names=True)
    assert set(rows["object"]) == {0} and np.allclose(rows["z"], 2.0)
    assert np.allclose(np.hypot(rows["x"], rows["y"]), 20.0, atol=0.5)
    assert rep["mesh"]["watertight"] and not rep["gaps"]
    # a failed slice at the end of the stack has one neighbour: not filled
    write_rings(tmp_path / "end", range(4))
    (tmp_path / "end" / "s3.xyz").write_text("0 0 3\n5 1 3\n-3 4 3\n2 -6 3\n")
    r = run(["end", "-o", "out2", "-q", "--workers", "1", "--fill-missing", "--json"])
    assert r.exit_code == 3
    assert json.loads(r.stdout.strip().splitlines()[-1])["failed_slices"] == ["s3"]


def test_programming_error_in_a_slice_job_is_an_internal_error(tmp_path, monkeypatch):
    # fault injection: a bug (IndexError) inside the slice job on one slice
    import ellipca_cli.reconstruction as reconstruction

    real = reconstruction.reconstruct_slice

    def buggy(points, **kw):
        if abs(points[:, 0].max() - 20.0) < 1e-9 and len(points) == 161:
            raise IndexError("index 7 is out of bounds for axis 0 with size 3")
        return real(points, **kw)

    monkeypatch.setattr(reconstruction, "reconstruct_slice", buggy)
    monkeypatch.chdir(tmp_path)
    write_rings(tmp_path / "in", [0, 1, 2])
    a = np.loadtxt("in/s1.xyz")
    np.savetxt("in/s1.xyz", np.vstack([a, [[0.0, 0.0, 1.0]]]))  # 161 points: the bug's slice
    r = run(["in", "-o", "out", "-q", "--workers", "1"])
    assert r.exit_code == 1, r.output
    f = os.path.join("in", "s1.xyz")
    assert (
        f"ellipca: internal error in slice {f} (z=1): IndexError: index 7 is out of bounds"
        in r.stderr
    )
    assert "slice failed" not in r.stderr
    rep = json.loads(Path("out/report.json").read_text())
    (bad,) = [s for s in rep["slices"] if s["status"] != "ok"]
    assert bad["status"] == "internal_error" and "Traceback" in bad["traceback"]
    assert "IndexError" in bad["traceback"] and rep["summary"]["internal_errors"] == 1


def test_invariant_error_of_the_loft_is_not_exit_3(tmp_path, monkeypatch):
    # fault injection: the loft's watertightness check fails
    import importlib

    from ellipca_cli.errors import InvariantError

    loft = importlib.import_module(
        "ellipca_cli.loft"
    )  # the module (the package exports a function)

    def broken(*args, **kw):
        raise InvariantError("lofted mesh is not watertight with positive volume")

    monkeypatch.setattr(loft, "loft", broken)
    monkeypatch.chdir(tmp_path)
    write_rings(tmp_path / "in", [0, 1, 2])
    r = run(["in", "-o", "out", "-q", "--workers", "1"])
    assert r.exit_code == 1, r.output
    assert "ellipca: internal error: no mesh written: lofted mesh is not watertight" in r.stderr
    assert not Path("out/mesh.stl").exists()
    rep = json.loads(Path("out/report.json").read_text())
    assert "InvariantError" in rep["mesh"]["traceback"]


def test_exit_code_rule_is_the_same_in_readme_and_help():
    readme = " ".join(Path(__file__).parents[1].joinpath("README.md").read_text().split())
    r = CliRunner().invoke(main, ["run", "--help"], terminal_width=200)
    help_text = " ".join(r.output.split())
    for rule in (
        "0 every slice reconstructed, mesh written",
        "3 OUTDIR written but incomplete",
        "2 bad input or usage, nothing written",
        "1 internal error",
        "130 interrupted, nothing written",
    ):
        assert rule in readme and rule in help_text, rule


def _children(pid):
    try:
        return Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_exits_130_without_tracebacks_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    exe = Path(sys.executable).with_name("ellipca")
    p = subprocess.Popen(
        [str(exe), "run", "sample_data/hand", "-o", str(out), "--workers", "2", "--plots"],
        cwd=Path(__file__).parents[1],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )
    # Ctrl-C goes to the whole foreground process group, once the workers run
    deadline = time.monotonic() + 60
    while len(_children(p.pid)) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "ellipca: interrupted" in err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert list(tmp_path.iterdir()) == []


def _usage_block():
    text = Path(__file__).parents[1].joinpath("README.md").read_text()
    block = text.split("<!-- usage:begin")[1].split("<!-- usage:end -->")[0]
    block = block.split("```sh")[1].split("```")[0]
    by_cmd: dict[str, set[str]] = {}
    cmd = None
    for line in block.splitlines():
        words = line.split()
        if words and words[0] == "ellipca":
            cmd = words[1] if not words[1].startswith(("-", "[")) else ""
        for tok in re.findall(r"(?<![\w-])(--?[a-z][\w-]*)", line):
            by_cmd.setdefault(cmd, set()).add(tok)
    return by_cmd


def test_readme_usage_block_lists_exactly_the_options_of_help():
    usage = _usage_block()
    for name, cmd in [("", main), *main.commands.items()]:
        got = usage.get(name, set()) - {"-h", "--help"}
        options = [p for p in cmd.params if isinstance(p, click.Option)]
        names = {n for p in options for n in p.opts + p.secondary_opts}
        # every option is in the block (by one of its names), nothing else is
        missing = [p.opts for p in options if not got & set(p.opts + p.secondary_opts)]
        assert not missing, (name, missing)
        assert got <= names, (name, sorted(got - names))
        r = CliRunner().invoke(main, [*([name] if name else []), "--help"])
        assert r.exit_code == 0
        for o in got:
            assert o in r.output, (name, o)


def test_every_option_has_help_and_command_one_liners_are_whole():
    for name, cmd in main.commands.items():
        for p in cmd.params:
            if isinstance(p, click.Option):
                assert p.help, (name, p.opts)
    r = CliRunner().invoke(main, ["--help"], terminal_width=80)
    listing = r.output.split("Commands:")[1]
    assert "..." not in listing, listing


def test_tilted_slices_get_the_slicing_json_hint(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "in").mkdir()
    pts = ring(r=20.0, n=160)
    for k in range(3):
        np.savetxt(tmp_path / "in" / f"s{k}.xyz", np.column_stack([pts, k + 0.3 * pts[:, 0]]))
    r = run(["in", "-o", "out", "-q"])
    assert r.exit_code == 2 and r.stderr.count("slice is not planar") == 3, r.stderr
    assert (
        "hint: slices tilted against z, in world coordinates, are read with a slicing.json"
        in r.stderr
    )


def read_objects(csv_path):
    """Per contour of a run's contour CSV: (object ID, centroid x)."""
    rows = np.genfromtxt(csv_path, delimiter=",", names=True)
    return {
        int(k): (
            int(rows["object"][rows["contour"] == k][0]),
            rows["x"][rows["contour"] == k].mean(),
        )
        for k in np.unique(rows["contour"])
    }


def test_object_ids_are_stable_across_slices_and_workers(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    hand = Path(__file__).parents[1] / "sample_data" / "hand"
    expected = json.loads((hand / "manifest.json").read_text())["expected_contours"]
    ids = {}
    for w in (1, 2):
        r = run([str(hand), "-o", f"w{w}", "--workers", str(w), "-q"])
        assert r.exit_code == 0, r.output
        files = sorted(Path(f"w{w}/contours").glob("hand_*.csv"))
        assert all(f.read_text().startswith("contour,object,closed,x,y,z\n") for f in files)
        ids[w] = [read_objects(f) for f in files]
    assert ids[1] == ids[2]  # identical with 1 and 2 workers
    per_slice = ids[1]
    assert [len(s) for s in per_slice] == expected
    # the palm and wrist (one contour per slice, slices 0-10) are one object throughout
    palm = {
        obj for s, n in zip(per_slice, expected, strict=True) if n == 1 for obj, _ in s.values()
    }
    assert {s[0][0] for s in per_slice[:11]} == {0}
    # each finger (told apart by its x) keeps one ID of its own through its slices
    fingers: dict[int, set[int]] = {}
    for s in per_slice[11:]:
        for obj, x in s.values():
            fingers.setdefault(round(x / 32.0), set()).add(obj)
    assert sorted(fingers) == [-2, -1, 0, 1, 2]
    assert all(len(v) == 1 for v in fingers.values()), fingers
    finger_ids = [next(iter(v)) for _, v in sorted(fingers.items())]
    assert finger_ids == [1, 2, 3, 4, 5]  # numbered from 0 in z, then position, order
    assert palm - {0} == {finger_ids[2]}  # the last slice is the middle finger's tip
    rep = json.loads(Path("w1/report.json").read_text())
    assert rep["slices"][0]["objects"] == [0]
    assert [(o["object"], o["first"], o["last"]) for o in rep["objects"]][:2] == [
        (0, "hand_000", "hand_010"),
        (1, "hand_011", "hand_020"),
    ]


# ---------------------------------------------------------------- --plots levels


@pytest.fixture(scope="module")
def pelvis_stack(tmp_path_factory):
    from .conftest import synthetic_pelvis

    return synthetic_pelvis(tmp_path_factory, 5, name="plots")


def _faint_colour_pixels(png):
    """Pixels of a light tint of a colour: the translucent supports (lines are solid)."""
    from matplotlib.image import imread

    rgb = imread(png)[..., :3]
    spread = rgb.max(axis=-1) - rgb.min(axis=-1)
    return int(np.sum((rgb.min(axis=-1) > 0.55) & (spread > 0.08)))


def _without_timings(value):
    if isinstance(value, dict):
        return {k: _without_timings(v) for k, v in value.items() if k != "seconds"}
    if isinstance(value, list):
        return [_without_timings(v) for v in value]
    return value


def test_plots_levels_write_the_figures_and_only_full_draws_the_supports(pelvis_stack, tmp_path):
    faint = {}
    # a bare --plots before INPUT does not take INPUT for its level
    for args in (["--plots", str(pelvis_stack)], [str(pelvis_stack), "--plots=full"]):
        level = "full" if "--plots=full" in args else "basic"
        out = tmp_path / level
        r = run([*args, "-o", str(out), "--workers", "2", "-q"])
        assert r.exit_code == 0, r.output
        names = sorted(p.name for p in (out / "plots").iterdir())
        assert names == sorted(
            ["mesh.png", "stack.png", *(f"pelvis_{k:03d}.png" for k in range(5))]
        )
        faint[level] = [
            _faint_colour_pixels(out / "plots" / f"pelvis_{k:03d}.png") for k in range(5)
        ]
    # the supports cover much of a slice figure at full; the basic one has only the
    # antialiased edges of its solid curves
    for basic, full in zip(faint["basic"], faint["full"], strict=True):
        assert full > 2000 and full > 5 * basic, faint


def test_plots_level_is_checked_and_listed(pelvis_stack, tmp_path):
    r = run([str(pelvis_stack), "-o", str(tmp_path / "o"), "--plots=some"])
    assert r.exit_code == 2
    assert "'some' is not one of 'basic', 'full'" in r.output
    assert not (tmp_path / "o").exists()
    r = CliRunner().invoke(main, ["run", "--help"])
    text = " ".join(r.output.split())
    assert "--plots [=basic|full]" in text and "--plots=full also draws the tracer's disk" in text


def test_plots_do_not_change_contours_mesh_or_report(pelvis_stack, tmp_path):
    outs = {}
    for level, extra in (("none", []), ("basic", ["--plots"]), ("full", ["--plots=full"])):
        out = tmp_path / level
        r = run([str(pelvis_stack), "-o", str(out), "--workers", "2", "-q", *extra])
        assert r.exit_code == 0, r.output
        outs[level] = out
    ref = outs["none"]
    for level in ("basic", "full"):
        out = outs[level]
        csvs = sorted(p.name for p in (ref / "contours").iterdir())
        assert csvs == sorted(p.name for p in (out / "contours").iterdir())
        for name in csvs:
            same = (ref / "contours" / name).read_bytes() == (out / "contours" / name).read_bytes()
            assert same, (level, name)
        assert (ref / "mesh.stl").read_bytes() == (out / "mesh.stl").read_bytes(), level
        rep = json.loads((out / "report.json").read_text())
        # the one addition: which renderer drew plots/mesh.png
        assert rep["mesh"].pop("render") in ("vtk", "matplotlib")
        assert _without_timings(rep) == _without_timings(
            json.loads((ref / "report.json").read_text())
        )


def test_run_config_plots_level_accepts_the_bool_spelling_and_names_the_choices():
    from ellipca_cli.errors import InputError
    from ellipca_cli.params import PlotLevel, RunConfig

    assert RunConfig().plots is None and RunConfig(plots=False).plots is None
    assert RunConfig(plots=True).plots is PlotLevel.BASIC
    assert RunConfig(plots="FULL").plots is PlotLevel.FULL
    with pytest.raises(InputError, match="plots must be one of 'basic', 'full', got 'all'"):
        RunConfig(plots="all")


def test_plots_are_the_same_bytes_whatever_the_worker_count(pelvis_stack, tmp_path):
    # each worker reuses one slice figure (and its renderer) for the slices it gets,
    # which depend on the worker count: the figures must not
    outs = {}
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        r = run([str(pelvis_stack), "-o", str(out), "--workers", str(w), "-q", "--plots"])
        assert r.exit_code == 0, r.output
        outs[w] = out / "plots"
    names = sorted(p.name for p in outs[1].iterdir() if p.name != "mesh.png")
    assert len(names) == 6
    for name in names:
        assert (outs[1] / name).read_bytes() == (outs[2] / name).read_bytes(), name

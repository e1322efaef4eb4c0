"""Figures (plot.py): object colours the same in every slice, legends, paletted PNGs."""

import itertools
import multiprocessing as mp
import os
import sys

import numpy as np
import pytest
from matplotlib.image import imread

from ellipca_cli import plot
from ellipca_cli.contour import Contour
from ellipca_cli.reconstruction import reconstruct_slice

from .conftest import noisy_ring, ring


def _contour_colours(ax):
    (lines,) = [c for c in ax.collections if type(c).__name__ == "LineCollection"]
    return [tuple(c) for c in lines.get_colors()]


def test_same_object_same_colour_in_every_slice_and_named_in_the_legend(tmp_path):
    a = [Contour(ring(-30, 0, 10), closed=True), Contour(ring(30, 0, 10), closed=True)]
    pts = np.vstack([c.points for c in a])
    plot.plot_slice(tmp_path / "a.png", pts, a, objects=[4, 7])
    _, ax = plot._SLICE_FIGURE
    first = dict(zip([4, 7], _contour_colours(ax), strict=True))
    labels_a = [t.get_text() for t in ax.texts]
    # the next slice lists them the other way round, with a hole in object 4
    b = [a[1], a[0], Contour(ring(-30, 0, 4, ccw=False), closed=True, depth=1, parent=1)]
    plot.plot_slice(tmp_path / "b.png", pts, b, objects=[7, 4, 4])
    second = _contour_colours(ax)
    assert second == [first[7], first[4], first[4]]
    assert first[4] != first[7]
    assert [tuple(c) for c in (plot.object_colour(4), plot.object_colour(7))] == [
        first[4],
        first[7],
    ]
    labels_b = [t.get_text() for t in ax.texts]
    assert "object 4: contour 0 (closed)" in labels_a and "object 7: contour 1 (closed)" in labels_a
    # in object order, whatever the contours' order in the slice; the hole named as one
    assert [t for t in labels_b if t.startswith("object")] == [
        "object 4: contour 1 (closed)",
        "object 4: contour 2 (hole)",
        "object 7: contour 0 (closed)",
    ]
    for png in ("a.png", "b.png"):
        img = imread(tmp_path / png)
        assert img.shape[0] > 200 and img[..., :3].std() > 0.02  # drawn, not blank


def test_stack_figure_colours_contours_by_object(tmp_path):
    cs = [[Contour(ring(0, 0, 10), closed=True)], [Contour(ring(0, 0, 9), closed=True)]]
    plot.plot_stack(tmp_path / "s.png", cs, np.array([0.0, 1.0]), objects=[[2], [2]])
    img = imread(tmp_path / "s.png")[..., :3]
    # the contours (and the legend's key) are drawn in object 2's colour
    near = np.abs(img - np.array(plot.object_colour(2)[:3])).max(axis=-1) < 0.05
    assert near.sum() > 200


def test_slice_png_keeps_the_figure_s_colours(tmp_path):
    # a reconstructed slice with its supports: points over lines over the faint disks
    rng = np.random.default_rng(7)
    pts = np.vstack([noisy_ring(rng, r=60.0), noisy_ring(rng, r=30.0, cx=5.0)])
    res = reconstruct_slice(pts)
    objects = [3, 5][: len(res.contours)]
    plot.plot_slice(
        tmp_path / "a.png", pts, res.contours, objects=objects, fragments=res.trace.fragments
    )
    fig, _ = plot._SLICE_FIGURE
    drawn = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(float)
    png = np.round(imread(tmp_path / "a.png")[..., :3] * 255)
    assert png.shape == drawn.shape
    err = np.abs(png - drawn).max(axis=-1)
    # the palette's colours may shift an antialiased blend, never visibly: under two
    # levels (of 255) on average, and hardly a pixel by more than an eighth of the range
    assert err.mean() < 2.0
    assert np.mean(err > 32) < 1e-3
    # each object's own colour is kept exactly wherever the figure drew it
    for obj in objects:
        ink = np.round(np.array(plot.object_colour(obj)[:3]) * 255)
        where = np.all(drawn == ink, axis=-1)
        assert where.sum() > 20
        assert np.all(png[where] == ink)


def test_supports_are_drawn_only_when_given_and_the_next_figure_drops_them(tmp_path):
    rng = np.random.default_rng(3)
    pts = noisy_ring(rng, r=40.0)
    res = reconstruct_slice(pts)

    def kinds():
        _, ax = plot._SLICE_FIGURE
        labels = [t.get_text() for t in ax.texts]
        ellipses = [c for c in ax.collections if type(c).__name__ == "EllipseCollection"]
        return len(ellipses), [t for t in labels if "support" in t]

    plot.plot_slice(tmp_path / "full.png", pts, res.contours, fragments=res.trace.fragments)
    n, labels = kinds()
    assert n >= 1 and labels and labels[0].endswith(("disk support", "disk supports"))
    # the reused figure keeps nothing of the one before
    plot.plot_slice(tmp_path / "basic.png", pts, res.contours)
    assert kinds() == (0, [])


def test_a_reused_slice_figure_draws_what_a_new_one_draws(tmp_path, monkeypatch):
    # each worker reuses one figure: a slice's pixels must not depend on the slices the
    # worker drew before it (a taller one, one with supports)
    from matplotlib.image import imread

    rng = np.random.default_rng(5)
    pts = np.vstack([noisy_ring(rng, r=50.0), noisy_ring(rng, r=20.0, cx=4.0)])
    res = reconstruct_slice(pts)
    monkeypatch.setattr(plot, "_SLICE_FIGURE", [])
    plot.plot_slice(tmp_path / "new.png", pts, res.contours, title="slice 1")
    plot.plot_slice(tmp_path / "tall.png", pts * [1, 3], res.contours, title="tall")
    plot.plot_slice(tmp_path / "full.png", pts, res.contours, fragments=res.trace.fragments)
    plot.plot_slice(tmp_path / "again.png", pts, res.contours, title="slice 1")
    assert np.array_equal(imread(tmp_path / "new.png"), imread(tmp_path / "again.png"))


def test_slice_legend_frame_holds_its_rows_beside_the_axes(tmp_path):
    rng = np.random.default_rng(6)
    pts = noisy_ring(rng, r=40.0)
    res = reconstruct_slice(pts)
    plot.plot_slice(tmp_path / "a.png", pts, res.contours, fragments=res.trace.fragments, title="t")
    fig, ax = plot._SLICE_FIGURE
    r = fig.canvas.get_renderer()
    (frame,) = ax.patches
    box = frame.get_window_extent(r)
    axes_box = ax.get_window_extent(r)
    texts = [t.get_window_extent(r) for t in ax.texts]
    assert len(texts) >= 3  # points, supports, a contour
    assert box.x0 > axes_box.x1
    for t in texts:
        assert box.x0 < t.x0 and t.x1 < box.x1 and box.y0 < t.y0 and t.y1 < box.y1
    # rows top to bottom, none overlapping the next
    for a, b in itertools.pairwise(texts):
        assert b.y1 <= a.y0 + 1


def test_dollar_signs_of_a_file_name_are_drawn_as_written(tmp_path):
    # a slice's title names its file: `$` in a name is not mathtext (an unclosed
    # group failed the plot job, and with it the run)
    pts = ring(0, 0, 10)
    title = "scan_$x^{$ (z = 1): 1 contour"
    plot.plot_slice(tmp_path / "a.png", pts, [Contour(pts, closed=True)], title=title)
    _, ax = plot._SLICE_FIGURE
    assert ax.get_title() == title and (tmp_path / "a.png").stat().st_size > 0
    plot.plot_stack(tmp_path / "s.png", [[Contour(pts, closed=True)]], np.zeros(1), title=title)
    assert (tmp_path / "s.png").stat().st_size > 0


# ---------------------------------------------------------------- fonts across fork

# an offset no font file is read at (the fonts are well under 1 GB)
_MARK = 987_654_321


def _open_font_files() -> dict[int, str]:
    """Return this process's file descriptors open on a font file, with the file."""
    out = {}
    for name in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{name}")
        except OSError:
            continue
        if target.lower().endswith((".ttf", ".otf", ".ttc", ".afm", ".pfb")):
            out[int(name)] = target
    return out


def _offset(fd: int) -> int:
    with open(f"/proc/self/fdinfo/{fd}") as f:
        return int(f.readline().split()[1])


def _draw_then_mark_font_files(png: str) -> None:
    rng = np.random.default_rng(8)
    pts = noisy_ring(rng, r=30.0)
    res = reconstruct_slice(pts)
    # other strings than the parent's, and the same ones
    plot.plot_slice(png, pts, res.contours, objects=[5], title="child: slice Ωμ 0.25")
    plot.plot_slice(png, pts, res.contours, title="parent")
    for fd in _open_font_files():
        os.lseek(fd, _MARK, os.SEEK_SET)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork and /proc")
def test_a_forked_process_draws_with_font_files_of_its_own(tmp_path):
    # The pool's workers (and the render process) are forked from a process that may
    # have drawn figures already. A matplotlib font object (FT2Font) kept across the
    # fork, in any cache, has its font file open in the parent and in every worker as
    # ONE open file (one offset): FreeType's seek-then-read of one process lands in
    # another's, and a 2-worker run fails now and then with FT_Load_Glyph "invalid
    # outline" (the reverted glyph caches of plots2-old, d40725f). Probe: the parent
    # draws, a forked child draws, then moves every font file it has open to a marked
    # offset; none of the parent's may move.
    rng = np.random.default_rng(7)
    pts = noisy_ring(rng, r=40.0)
    res = reconstruct_slice(pts)
    plot.plot_slice(tmp_path / "parent.png", pts, res.contours, title="parent")
    plot.plot_stack(tmp_path / "stack.png", [res.contours], np.array([0.0]))
    before = _open_font_files()
    assert before, "the parent holds no font file open: the probe would prove nothing"
    child = mp.get_context("fork").Process(
        target=_draw_then_mark_font_files, args=(str(tmp_path / "child.png"),)
    )
    child.start()
    child.join(60)
    assert child.exitcode == 0
    assert (tmp_path / "child.png").stat().st_size > 0
    shared = {fd: path for fd, path in before.items() if _offset(fd) == _MARK}
    assert not shared, f"font files shared with a forked process: {shared}"


# ---------------------------------------------------------------- the mesh render


def _shells(tmp_path):
    """A hollow box (an outer shell, outward, and a cavity, inward) as PLY, and as trimesh."""
    import trimesh

    outer = trimesh.creation.box(extents=(10.0, 10.0, 10.0))
    inner = trimesh.creation.box(extents=(4.0, 4.0, 4.0))
    inner.invert()
    mesh = trimesh.util.concatenate([outer, inner])
    path = tmp_path / "shells.ply"
    mesh.export(path)
    return path, mesh


def test_a_mesh_of_shells_is_cut_open_at_mid_y_and_its_title_says_so(tmp_path):
    from ellipca_cli import _render_server as rs

    v = rs._vtk()
    path, mesh = _shells(tmp_path)
    title, bounds = rs._scene(v, v["vtkRenderer"](), str(path))
    size = f"{len(mesh.vertices)} vertices, {len(mesh.faces)} faces"
    assert title == f"{size}; 2 shells, cut away at y = 0"
    # the half nearer the (+x +y +z) camera is gone: what is drawn ends at the cut
    assert bounds[2] == pytest.approx(-5.0) and bounds[3] == pytest.approx(0.0, abs=1e-9)
    import trimesh

    one = tmp_path / "box.ply"
    trimesh.creation.box(extents=(10.0, 6.0, 4.0)).export(one)
    title, bounds = rs._scene(v, v["vtkRenderer"](), str(one))
    assert title == "8 vertices, 12 faces"  # one shell: drawn whole
    assert np.allclose(bounds, (-5, 5, -3, 3, -2, 2))


def test_mesh_render_is_a_titled_shaded_picture(tmp_path):
    _, mesh = _shells(tmp_path)
    png = tmp_path / "mesh.png"
    with plot.MeshRenderer() as r:
        used = r.render(png, mesh)
    assert used in ("vtk", "matplotlib")
    img = imread(png)[..., :3]
    if used == "vtk":
        assert img.shape[:2] == (750, 900)
    dark = img.max(axis=2) < 0.3
    # a title along the top, the axes' labels and ticks elsewhere
    assert dark[: img.shape[0] // 12].any() and dark[img.shape[0] // 12 :].any()
    # the mesh, shaded: warm pixels (red > green > blue) in a range of brightness
    warm = (img[..., 0] > img[..., 1] + 0.03) & (img[..., 1] > img[..., 2] + 0.03)
    assert warm.mean() > 0.05
    assert np.ptp(img[warm].sum(axis=1)) > 0.5


def test_the_render_process_imports_vtk_alone(tmp_path):
    # it is started before this process imports matplotlib, to take the idle core
    # then: it must need neither matplotlib nor pyvista (whose plotting imports
    # pyplot), nor this package
    import subprocess

    server = os.path.join(os.path.dirname(plot.__file__), "_render_server.py")
    code = (
        "import io, runpy, sys; "
        f"ns = runpy.run_path({server!r}); "
        "ns['serve'](io.StringIO('\\n'), io.StringIO()); "
        "print(sorted(m for m in ('matplotlib', 'pyvista', 'ellipca_cli') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.strip().splitlines()[-1] == "[]"

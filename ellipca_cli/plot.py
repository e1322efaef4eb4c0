"""Figures: one slice (paper Figs. 8/14), the contour stack, a shaded mesh render.

matplotlib is imported lazily with the Agg backend; the mesh render uses VTK off
screen in a child process (VTK can abort a process when no off-screen context exists;
:class:`MeshRenderer`, ``_render_server.py``) and falls back to matplotlib.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from .contour import Contour

__all__ = ["MeshRenderer", "object_colour", "plot_mesh", "plot_slice", "plot_stack", "preload"]

log = logging.getLogger(__name__)

# the longest a mesh render may take before the matplotlib fallback
_RENDER_SECONDS = 120.0
# how long a render process that has answered (or is idle) gets to exit before it is
# killed: it exits at once after its answer or an empty job
_CLOSE_SECONDS = 0.1


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def preload() -> None:
    """Import matplotlib (Agg) now: a process pool forked after it need not each import it."""
    _plt()


# the slice figure's width (inches) and resolution; its height follows the sample
_SLICE_WIDTH = 8.5
_SLICE_DPI = 100
# the slice figure's height is a multiple of this (inches)
_SLICE_HEIGHT_STEP = 0.4
# the axes' box in figure fractions: the legend has the right-hand strip
_SLICE_AXES = (0.09, 0.08, 0.66, 0.84)
# contours named one by one in a slice's legend; the others are counted
_LEGEND_CONTOURS = 12
# the objects' colours (tab10 less its orange and grey, which the ellipse supports and
# the points use), cycled by object ID
_OBJECT_COLOURS = (0, 3, 2, 4, 5, 6, 8, 9)
# colours of a slice figure's paletted PNG when its palette is not built from its inks
# (:func:`_save_png`): the figure's dozen colours and enough of their blends that
# antialiased edges stay smooth
_PNG_COLOURS = 128
# the points' grey (drawn over everything else, so most blends are with it)
_POINT_GREY = 0.25
# a palette of a figure's inks (:func:`_ink_palette`): each ink over white in this many
# steps (the antialiased edges of a line), greys (text, axes) in finer ones, and the
# blends of each ink with the points' grey and black in eighths; a PNG palette holds
# at most 256 colours
_INK_STEPS = 12
_GREY_STEPS = 32
_PALETTE_MAX = 256
# unhinted glyphs: a sixth less drawing time for text barely softer at 100 dpi
_TEXT_RC = {"text.hinting": "none"}


@contextlib.contextmanager
def _text_rc():
    """Set ``_TEXT_RC`` for the block, then restore the values it replaced.

    As ``matplotlib.rc_context(_TEXT_RC)``, less its copy of every rcParam (a
    millisecond, twice per slice figure).
    """
    import matplotlib

    old = {k: matplotlib.rcParams[k] for k in _TEXT_RC}
    matplotlib.rcParams.update(_TEXT_RC)
    try:
        yield
    finally:
        matplotlib.rcParams.update(old)


# one reusable slice figure per process (the pool's workers draw many slices each)
_SLICE_FIGURE: list = []


def object_colour(obj: int | None) -> tuple[float, float, float, float]:
    """Return the colour of an object ID: the same in every slice plot and the stack figure.

    Examples
    --------
    >>> object_colour(3) == object_colour(11), object_colour(None)
    (True, (0.0, 0.0, 0.0, 1.0))
    """
    _plt()
    from matplotlib import colormaps

    if obj is None:
        return (0.0, 0.0, 0.0, 1.0)
    k = _OBJECT_COLOURS[obj % len(_OBJECT_COLOURS)]
    return tuple(colormaps["tab10"](k))  # type: ignore[return-value]


def _slice_figure():
    """Return this process's slice figure and axes, emptied (made once, then reused).

    A figure of its own canvas (no pyplot figure manager); reusing it keeps the axes'
    tick and text machinery, which is most of the cost of a new figure.
    """
    if not _SLICE_FIGURE:
        _plt()
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(_SLICE_WIDTH, _SLICE_WIDTH * 0.66), dpi=_SLICE_DPI)
        FigureCanvasAgg(fig)
        ax = fig.add_axes(_SLICE_AXES)
        ax.set_aspect("equal")
        from matplotlib.ticker import MaxNLocator

        # a handful of ticks: each label is text to lay out and draw in every figure
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_locator(MaxNLocator(6))
        _SLICE_FIGURE.extend([fig, ax])
    fig, ax = _SLICE_FIGURE
    # (the legend is texts, lines and a frame of the axes: see _slice_legend)
    for artist in [*ax.lines, *ax.collections, *ax.texts, *ax.patches]:
        artist.remove()
    return fig, ax


# the slice legend's layout, in points (as matplotlib's legend at font size 7): the
# font size, the row pitch, the handle's length, the gap to the label, the padding
_LEGEND_FONT = 7.0
_LEGEND_PITCH = 11.9
_LEGEND_HANDLE = 14.0
_LEGEND_GAP = 5.6
_LEGEND_PAD = 4.0


def _slice_legend(fig, ax, handles: list) -> None:
    """Draw a legend of ``handles`` (labelled Line2D) beside the axes, as plain artists.

    It looks as matplotlib's (``loc="upper left"`` at ``bbox_to_anchor=(1.02, 1)``,
    font size 7, a faint frame), at a third of the cost: a Legend lays out its rows as
    nested boxes, measured anew at every draw, a third of a slice figure's time. Rows
    here are a fixed pitch apart: a handle (a line, or a marker at its middle) and a
    text, in points from the anchor.
    """
    from matplotlib.patches import Rectangle
    from matplotlib.transforms import Affine2D, ScaledTranslation

    # points from the anchor (1.02, 1) of the axes
    pts = (
        Affine2D().scale(1 / 72) + fig.dpi_scale_trans + ScaledTranslation(1.02, 1.0, ax.transAxes)
    )
    x0, x1 = _LEGEND_PAD, _LEGEND_PAD + _LEGEND_HANDLE
    texts = []
    for i, h in enumerate(handles):
        y = -_LEGEND_PAD - (i + 0.5) * _LEGEND_PITCH
        if h.get_linestyle() in ("None", "", " "):
            h.set_data([(x0 + x1) / 2], [y])  # a marker, or nothing ("and 3 more")
        else:
            h.set_data([x0, x1], [y, y])
        h.set_transform(pts)
        h.set_clip_on(False)
        h.set_zorder(6)
        ax.add_line(h)
        t = ax.text(
            x1 + _LEGEND_GAP,
            y,
            h.get_label(),
            transform=pts,
            fontsize=_LEGEND_FONT,
            va="center_baseline",
            clip_on=False,
            zorder=6,
            parse_math=False,
        )
        texts.append(t)
    # the frame: as wide as the longest label (measured with the settings the figure
    # is drawn with: matplotlib caches the metrics, whatever the hinting)
    r = fig.canvas.get_renderer()
    with _text_rc():
        width = max((t.get_window_extent(r).width for t in texts), default=0.0)
    width *= 72 / fig.dpi
    height = 2 * _LEGEND_PAD + len(handles) * _LEGEND_PITCH
    ax.add_patch(
        Rectangle(
            (0.0, -height),
            x1 + _LEGEND_GAP + width + _LEGEND_PAD,
            height,
            transform=pts,
            facecolor="white",
            edgecolor="0.8",
            linewidth=0.8,
            alpha=0.8,
            clip_on=False,
            zorder=5,
        )
    )


def plot_slice(
    path: str | os.PathLike,
    points: np.ndarray,
    contours: list[Contour],
    *,
    objects: list[int | None] | None = None,
    fragments: list | None = None,
    crossings: list | None = None,
    title: str = "",
    max_supports: int = 400,
    units: str = "input units",
) -> None:
    """Draw the points, the contours by object, split crossings and (thin) the supports.

    Parameters
    ----------
    path : path-like
        PNG to write.
    points : ndarray of shape (N, 2)
    contours : list of Contour
    objects : list of int or None, optional
        Each contour's object ID in the stack (:func:`ellipca_cli.stack.object_ids`):
        its colour (:func:`object_colour`, the same in every slice) and its legend
        entry. Without it each contour is its own colour. Holes are dashed.
    fragments : list of Fragment, optional
        Traced fragments; their supports are drawn (disks blue, ellipses orange).
    crossings : list of Crossing, optional
    title : str
    max_supports : int
        Draw at most this many disks (every ellipse is drawn).
    units : str
        Axis-label units.
    """
    from matplotlib.collections import EllipseCollection, LineCollection
    from matplotlib.lines import Line2D

    fig, ax = _slice_figure()
    # (the height follows the sample's aspect, so a long slice is not a strip in a square)
    ext = np.ptp(points, axis=0) if len(points) else np.ones(2)
    aspect = float(np.clip(ext[1] / max(float(ext[0]), 1e-12), 0.35, 1.2))
    w, h = _SLICE_AXES[2], _SLICE_AXES[3]
    # in steps of _SLICE_HEIGHT_STEP: the slices of a stack mostly keep one size, and
    # with it the canvas's renderer, whose text measurements matplotlib caches (a new
    # size is a new renderer, measuring every label again)
    height = max(3.2, _SLICE_WIDTH * w * aspect / h)
    fig.set_size_inches(_SLICE_WIDTH, _SLICE_HEIGHT_STEP * round(height / _SLICE_HEIGHT_STEP))
    handles: list = []
    # the points on top, in a dark grey; supports a thin, faint overlay beneath them
    grey = str(_POINT_GREY)
    # (markers of a line: as a scatter of size 3 looks, without its per-point sizes and
    # colours to set up)
    ax.plot(points[:, 0], points[:, 1], ls="none", marker="o", ms=3**0.5, mew=0, c=grey, zorder=3)
    handles.append(Line2D([], [], ls="", marker="o", ms=2, c=grey, label=_n(len(points), "point")))
    inks = ["tab:blue", "tab:orange"]
    if fragments:
        centers = np.vstack([f.center for f in fragments])
        axes = np.vstack([f.axis for f in fragments])
        rad = np.concatenate([f.radius for f in fragments])
        foc = np.concatenate([f.focal for f in fragments])
        disk = np.flatnonzero(foc == 0)[:: max(1, int(np.sum(foc == 0)) // max_supports)]
        ell = np.flatnonzero(foc > 0)
        for sel, colour, lw, alpha, noun in (
            (disk, "tab:blue", 0.3, 0.3, "disk support"),
            (ell, "tab:orange", 0.4, 0.5, "ellipse support"),
        ):
            if not len(sel):
                continue
            a = rad[sel]
            b = np.sqrt(np.maximum(a * a - (foc[sel] / 2) ** 2, 0.0))
            ang = np.degrees(np.arctan2(axes[sel][:, 1], axes[sel][:, 0]))
            ax.add_collection(
                EllipseCollection(
                    2 * a,
                    2 * b,
                    ang,
                    units="xy",
                    offsets=centers[sel],
                    offset_transform=ax.transData,
                    facecolors="none",
                    edgecolors=colour,
                    linewidths=lw,
                    alpha=alpha,
                    zorder=1,
                ),
                autolim=False,  # the limits are the data's, set below
            )
            handles.append(Line2D([], [], c=colour, lw=0.6, label=_n(len(sel), noun)))
    # the contours in one collection; a legend entry per contour (the first few)
    segs, colours, styles, named = [], [], [], []
    for k, c in enumerate(contours):
        p = np.vstack([c.points, c.points[:1]]) if c.closed else c.points
        kind = "hole" if c.closed and c.depth % 2 else ("closed" if c.closed else "open")
        obj = objects[k] if objects is not None else k
        colour = object_colour(obj)
        inks.append(colour)
        style = "--" if kind == "hole" else (":" if kind == "open" else "-")
        segs.append(p)
        colours.append(colour)
        styles.append(style)
        if k < _LEGEND_CONTOURS:
            who = f"object {obj}: " if objects is not None and obj is not None else ""
            key = (obj if objects is not None and obj is not None else len(contours), k)
            line = Line2D([], [], c=colour, ls=style, lw=1.4, label=f"{who}contour {k} ({kind})")
            named.append((key, line))
    # in object order: the legend reads the same from slice to slice
    handles += [h for _, h in sorted(named, key=lambda t: t[0])]
    if len(contours) > _LEGEND_CONTOURS:
        handles.append(
            Line2D(
                [], [], ls="", label=f"and {_n(len(contours) - _LEGEND_CONTOURS, 'more contour')}"
            )
        )
    if segs:
        ax.add_collection(
            LineCollection(segs, colors=colours, linestyles=styles, linewidths=1.4, zorder=2),
            autolim=False,
        )
    if crossings:
        xy = np.array([c.point for c in crossings])
        ax.plot(xy[:, 0], xy[:, 1], "kx", ms=5, mew=1.2, zorder=4)
        handles.append(
            Line2D(
                [], [], ls="", marker="x", ms=5, mew=1.2, c="k", label=_n(len(xy), "split crossing")
            )
        )
    # the data's box with a small margin (the curves and the points); the aspect is
    # kept equal by widening the shorter side
    allp = [points, *segs] if len(points) else segs
    if allp:
        q = np.vstack(allp)
        lo, hi = q.min(axis=0), q.max(axis=0)
        pad = 0.04 * float(np.max(hi - lo) or 1.0)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_xlabel(f"x ({units})")
    ax.set_ylabel(f"y ({units})")
    # a fixed title position: the automatic one measures every tick label first; the
    # title names the slice's file, whose `$` signs are not mathtext
    ax.set_title(title or "slice reconstruction", y=1.0, pad=6, parse_math=False)
    # beside the axes, so that it never hides a curve
    _slice_legend(fig, ax, handles)
    _save_png(fig, path, inks=inks)


def _save_png(fig, path: str | os.PathLike, *, inks: list | None = None) -> None:
    """Write the figure as a paletted PNG: a third of the size, three times as fast.

    A figure per slice is written in the workers: its few colours (and their
    antialiased blends) fit a palette, which PNG encodes without the per-row filters an
    RGBA image needs; zlib level 1 (light compression). With ``inks`` (the figure's
    colours besides black, white and greys) the palette is built from them
    (:func:`_ink_palette`: each pixel then takes its nearest colour, ten times faster
    than choosing a palette, and closer); else, or when they are too many, a palette of
    ``_PNG_COLOURS`` is chosen from the image.
    """
    from PIL import Image

    canvas = fig.canvas
    with _text_rc():
        canvas.draw()
    size = canvas.get_width_height(physical=True)
    # the RGB of Agg's RGBA buffer read as such (the figure is opaque), not converted
    rgb = Image.frombytes("RGB", size, canvas.buffer_rgba(), "raw", "RGBX")
    palette = _ink_palette(_rgb_key(inks)) if inks is not None else None
    if palette is not None:
        pal = rgb.quantize(palette=palette, dither=Image.Dither.NONE)
    else:
        pal = rgb.quantize(_PNG_COLOURS, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    pal.save(path, format="png", compress_level=1)


def _rgb_key(colours: list) -> tuple[tuple[float, float, float], ...]:
    """Return the distinct colours as RGB tuples, in their first order (a cache key)."""
    from matplotlib.colors import to_rgb

    return tuple(dict.fromkeys(tuple(float(v) for v in to_rgb(c)) for c in colours))


@functools.lru_cache(maxsize=64)
def _ink_palette(inks: tuple[tuple[float, float, float], ...]):
    """Return a PIL palette image of the colours a figure of these inks draws, or None.

    White, greys (text, axes, the points), each ink over white (an antialiased edge),
    the blends of two inks, and of an ink with the points' grey or black, also over
    white (a point over a line's edge). None when that is more than a PNG palette holds.

    Examples
    --------
    >>> p = _ink_palette(((0.12, 0.47, 0.71),))
    >>> p.mode, 50 < len(p.getpalette()) // 3 <= _PALETTE_MAX
    ('P', True)
    """
    from PIL import Image

    ink = [np.array(c) for c in inks]
    white = np.ones(3)
    cols = [white]
    cols += [white * (1 - t) for t in np.arange(1, _GREY_STEPS + 1) / _GREY_STEPS]
    steps = np.arange(1, _INK_STEPS + 1) / _INK_STEPS
    quarters = (0.25, 0.5, 0.75)
    for a in ink:
        cols += [white + t * (a - white) for t in steps]
    for i, a in enumerate(ink):
        for b in ink[i + 1 :]:
            cols += [t * a + (1 - t) * b for t in quarters]
    for a in ink:
        for b in (np.zeros(3), np.full(3, _POINT_GREY)):
            cols += [t * a + (1 - t) * b for t in np.arange(1, 8) / 8]
            cols += [white + s * (t * a + (1 - t) * b - white) for t in quarters for s in quarters]
    table = np.unique(np.round(np.array(cols) * 255).astype(np.uint8), axis=0)
    if len(table) > _PALETTE_MAX:
        return None
    img = Image.new("P", (1, 1))
    img.putpalette(table.ravel().tolist())
    return img


def _n(n: int, noun: str) -> str:
    """Return ``"1 point"``, ``"2 points"``.

    Examples
    --------
    >>> _n(1, "contour"), _n(3, "contour")
    ('1 contour', '3 contours')
    """
    return f"{n} {noun}{'' if n == 1 else 's'}"


def plot_stack(
    path: str | os.PathLike,
    contours: list[list[Contour]],
    z: np.ndarray,
    *,
    objects: list[list[int | None]] | None = None,
    title: str = "",
) -> None:
    """All contours of a stack drawn in 3D at their levels, coloured by object.

    Parameters
    ----------
    path : path-like
    contours : list (S) of list of Contour
    z : ndarray of shape (S,)
    objects : list (S) of list of int or None, optional
        Each contour's object ID (:func:`ellipca_cli.stack.object_ids`): its colour, as
        in the slice plots (:func:`object_colour`), and a legend of the objects. Without
        it the contours are coloured by z.
    title : str
    """
    plt = _plt()
    from matplotlib.lines import Line2D
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    fig = plt.figure(figsize=(8, 7), dpi=110)
    ax = fig.add_axes((0.0, 0.07, 0.84, 0.86), projection="3d")
    cmap = plt.get_cmap("viridis")
    zr = (z.min(), z.max()) if len(z) else (0, 1)
    # one collection for the whole stack: a line per contour
    segs, colours = [], []
    for k, (cs, zk) in enumerate(zip(contours, z, strict=True)):
        for i, c in enumerate(cs):
            p = np.vstack([c.points, c.points[:1]]) if c.closed else c.points
            segs.append(np.column_stack([p, np.full(len(p), zk)]))
            if objects is not None:
                colours.append(object_colour(objects[k][i]))
            else:
                colours.append(cmap((zk - zr[0]) / ((zr[1] - zr[0]) or 1)))
    if segs:
        ax.add_collection3d(Line3DCollection(segs, colors=colours, linewidths=0.8))
    ax.set_xlabel("x (input units)")
    ax.set_ylabel("y (input units)")
    ax.set_zlabel("z (input units)")
    _equal_3d(ax, contours, z)
    n = sum(len(c) for c in contours)
    ax.set_title(title or f"{_n(n, 'contour')} on {_n(len(z), 'slice')}", y=1.0, parse_math=False)
    if objects is not None:
        ids = sorted({o for row in objects for o in row if o is not None})
        shown = ids[:_LEGEND_CONTOURS]
        handles = [Line2D([], [], c=object_colour(o), lw=1.4, label=f"object {o}") for o in shown]
        if len(ids) > len(shown):
            handles.append(Line2D([], [], ls="", label=f"and {len(ids) - len(shown)} more"))
        if handles:
            fig.legend(handles=handles, loc="center right", fontsize=7, framealpha=0.8)
    from matplotlib.ticker import MaxNLocator

    ax.zaxis.set_major_locator(MaxNLocator(4))
    fig.savefig(path, pil_kwargs={"compress_level": 1})
    plt.close(fig)


def _equal_3d(ax, contours, z):
    pts = [c.points for cs in contours for c in cs]
    if not pts:
        return
    p = np.vstack(pts)
    lo = np.array([*p.min(axis=0), z.min()])
    hi = np.array([*p.max(axis=0), z.max()])
    # limits exactly the data's and a box of the same proportions: one unit is as
    # long along every axis (the default margins differ per axis)
    span = np.maximum(hi - lo, 1e-9 * float(np.max(hi - lo)) + 1e-12)
    ax.set_xlim(lo[0], lo[0] + span[0])
    ax.set_ylim(lo[1], lo[1] + span[1])
    ax.set_zlim(lo[2], lo[2] + span[2])
    ax.set_box_aspect(span)


class MeshRenderer:
    """A VTK render process, started ahead so that VTK imports while other work runs.

    Off screen in a child process of its own (VTK can abort a process when no off-screen
    context exists): on Linux a fork of this process, elsewhere a Python running
    ``_render_server.py``; either imports VTK alone (not matplotlib, pyvista or this
    package), so start it before :func:`preload`: its imports and OpenGL context then
    take the core this process leaves idle while it imports matplotlib. Started with
    SIGINT ignored: Ctrl-C is the parent's, which kills it. Use as a context manager;
    :meth:`render` once.

    Examples
    --------
    >>> import tempfile, pathlib, trimesh
    >>> png = pathlib.Path(tempfile.mkdtemp()) / "box.png"
    >>> with MeshRenderer() as r:
    ...     r.render(png, trimesh.creation.box()) in ("vtk", "matplotlib")
    True
    """

    def __init__(self) -> None:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)  # kept across fork and exec
        try:
            if sys.platform.startswith("linux"):
                # forked: this process's numpy (which VTK imports) comes with it, so the
                # child imports only VTK's modules
                self._proc: Any = _ForkedServer()
            else:
                server = Path(__file__).with_name("_render_server.py")
                self._proc = subprocess.Popen(
                    [sys.executable, str(server)],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.DEVNULL,
                    text=True,
                )
        finally:
            signal.signal(signal.SIGINT, old)

    def __enter__(self) -> MeshRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the render process (at once if it is still busy: it holds nothing to save)."""
        if self._proc.poll() is None:
            with contextlib.suppress(OSError, ValueError):
                # an empty line: nothing to do (an EOF would not come while a pool
                # worker forked after the server still holds this end of the pipe)
                self._proc.stdin.write("\n")
                self._proc.stdin.flush()
            with contextlib.suppress(OSError, ValueError):
                self._proc.stdin.close()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._proc.wait(_CLOSE_SECONDS)
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        with contextlib.suppress(OSError, ValueError):
            self._proc.stdout.close()

    def render(self, path: str | os.PathLike, mesh, *, title: str = "") -> str:
        """Render a trimesh.Trimesh to the PNG ``path``; return the renderer used.

        Falls back to matplotlib when VTK fails or takes longer than
        ``_RENDER_SECONDS``.
        """
        path = Path(path)
        tmp_mesh = path.with_suffix(".render.ply")
        mesh.export(tmp_mesh)
        ok = False
        try:
            job = json.dumps({"mesh": str(tmp_mesh), "png": str(path)})
            self._proc.stdin.write(job + "\n")
            self._proc.stdin.flush()
            # short waits: Ctrl-C may reach another thread of this process, and the main
            # thread sees it only when it wakes
            out = self._proc.stdout
            deadline = time.monotonic() + _RENDER_SECONDS
            while time.monotonic() < deadline:
                ready, _, _ = select.select([out], [], [], 0.2)
                if ready:
                    ok = out.readline().strip() == "ok"
                    break
                if self._proc.poll() is not None:
                    break
        except (OSError, ValueError) as err:
            log.info("VTK render process failed: %s", err)
        finally:
            tmp_mesh.unlink(missing_ok=True)
        self.close()
        if ok and path.exists() and path.stat().st_size > 0:
            return "vtk"
        log.info("VTK render failed (exit %s); using matplotlib", self._proc.returncode)
        return _plot_mesh_matplotlib(path, mesh, title=title)


class _ForkedServer:
    """The render server in a forked child, with the interface of the ``Popen`` it replaces.

    Its ``stdin`` and ``stdout`` are the parent's ends of two pipes; the child runs
    :func:`ellipca_cli._render_server.serve_fds` on the others.
    """

    def __init__(self) -> None:
        import multiprocessing as mp

        from . import _render_server

        jobs_r, jobs_w = os.pipe()
        answers_r, answers_w = os.pipe()
        self._p = mp.get_context("fork").Process(
            target=_render_server.serve_fds,
            args=(jobs_r, answers_w, (jobs_w, answers_r)),
            daemon=True,
        )
        try:
            self._p.start()
        finally:
            os.close(jobs_r)
            os.close(answers_w)
        self.stdin = os.fdopen(jobs_w, "w")
        self.stdout = os.fdopen(answers_r, "r")

    @property
    def returncode(self) -> int | None:
        return self._p.exitcode

    def poll(self) -> int | None:
        return None if self._p.is_alive() else self._p.exitcode

    def wait(self, timeout: float | None = None) -> int | None:
        self._p.join(timeout)
        if self._p.is_alive():
            raise subprocess.TimeoutExpired("render server", timeout or 0.0)
        return self._p.exitcode

    def kill(self) -> None:
        self._p.kill()


def plot_mesh(
    path: str | os.PathLike, mesh, *, title: str = "", renderer: MeshRenderer | None = None
) -> str:
    """Render a mesh shaded, off screen, and return the renderer used.

    Parameters
    ----------
    path : path-like
        PNG to write.
    mesh : trimesh.Trimesh
    title : str
    renderer : MeshRenderer, optional
        One started ahead (the pipeline starts it with the run); else one is started.

    Returns
    -------
    str
        ``"vtk"`` or ``"matplotlib"``.
    """
    if renderer is not None:
        return renderer.render(path, mesh, title=title)
    with MeshRenderer() as r:
        return r.render(path, mesh, title=title)


def _plot_mesh_matplotlib(path: Path, mesh, *, title: str = "") -> str:
    plt = _plt()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(8, 7), dpi=110)
    ax = fig.add_subplot(projection="3d")
    tris = mesh.vertices[mesh.faces]
    n = mesh.face_normals
    light = np.array([0.4, -0.5, 0.75]) / np.linalg.norm([0.4, -0.5, 0.75])
    shade = 0.35 + 0.65 * np.clip(n @ light, 0, 1)
    col = np.column_stack([0.85 * shade, 0.76 * shade, 0.65 * shade, np.ones_like(shade)])
    ax.add_collection3d(Poly3DCollection(tris, facecolors=col, linewidths=0))
    lo, hi = mesh.bounds
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.set_xlabel("x (input units)")
    ax.set_ylabel("y (input units)")
    ax.set_zlabel("z (input units)")
    ax.set_title(
        title or f"{len(mesh.vertices)} vertices, {len(mesh.faces)} faces", parse_math=False
    )
    fig.savefig(path)
    plt.close(fig)
    return "matplotlib"

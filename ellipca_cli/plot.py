"""Figures: one slice (paper Figs. 8/14), the contour stack, a shaded mesh render.

matplotlib is imported lazily with the Agg backend; the mesh render uses pyvista off
screen in a child process (VTK can abort a process when no off-screen context exists)
and falls back to matplotlib.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import signal
import time
from pathlib import Path

import numpy as np

from .contour import Contour

__all__ = ["MeshRenderer", "plot_mesh", "plot_slice", "plot_stack", "preload"]

log = logging.getLogger(__name__)

# the longest a mesh render may take before the matplotlib fallback
_RENDER_SECONDS = 120.0


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def preload() -> None:
    """Import matplotlib (Agg) now: a process pool forked after it need not each import it."""
    _plt()


def plot_slice(
    path: str | os.PathLike,
    points: np.ndarray,
    contours: list[Contour],
    *,
    fragments: list | None = None,
    crossings: list | None = None,
    title: str = "",
    max_supports: int = 400,
    units: str = "input units",
) -> None:
    """Draw the points, contours by component, split crossings and (thin) the supports.

    Parameters
    ----------
    path : path-like
        PNG to write.
    points : ndarray of shape (N, 2)
    contours : list of Contour
    fragments : list of Fragment, optional
        Traced fragments; their supports are drawn (disks grey, ellipses orange).
    crossings : list of Crossing, optional
    title : str
    max_supports : int
        Draw at most this many disks (every ellipse is drawn).
    units : str
        Axis-label units.
    """
    plt = _plt()
    from matplotlib.collections import EllipseCollection

    # a fixed layout (the legend in the right-hand strip): one draw when saving, where
    # bbox_inches="tight" costs a second one
    # (the height follows the sample's aspect, so a long slice is not a strip in a square)
    ext = np.ptp(points, axis=0) if len(points) else np.ones(2)
    aspect = float(np.clip(ext[1] / max(float(ext[0]), 1e-12), 0.35, 1.2))
    fig = plt.figure(figsize=(8.5, max(3.2, 8.5 * 0.66 * aspect / 0.84)), dpi=100)
    ax = fig.add_axes((0.09, 0.08, 0.66, 0.84))
    # the points on top, in a dark grey; supports a thin, faint overlay beneath them
    ax.scatter(
        points[:, 0], points[:, 1], s=3, c="0.25", lw=0, zorder=3, label=_n(len(points), "point")
    )
    if fragments:
        centers = np.vstack([f.center for f in fragments])
        axes = np.vstack([f.axis for f in fragments])
        rad = np.concatenate([f.radius for f in fragments])
        foc = np.concatenate([f.focal for f in fragments])
        disk = np.flatnonzero(foc == 0)[:: max(1, int(np.sum(foc == 0)) // max_supports)]
        ell = np.flatnonzero(foc > 0)
        if len(disk):
            d = 2 * rad[disk]
            ax.add_collection(
                EllipseCollection(
                    d,
                    d,
                    np.zeros(len(disk)),
                    units="xy",
                    offsets=centers[disk],
                    offset_transform=ax.transData,
                    facecolors="none",
                    edgecolors="tab:blue",
                    linewidths=0.3,
                    alpha=0.3,
                    zorder=1,
                )
            )
            ax.plot([], [], c="tab:blue", lw=0.6, alpha=0.5, label=_n(len(disk), "disk support"))
        if len(ell):
            a = rad[ell]
            b = np.sqrt(np.maximum(a * a - (foc[ell] / 2) ** 2, 0.0))
            ang = np.degrees(np.arctan2(axes[ell][:, 1], axes[ell][:, 0]))
            ax.add_collection(
                EllipseCollection(
                    2 * a,
                    2 * b,
                    ang,
                    units="xy",
                    offsets=centers[ell],
                    offset_transform=ax.transData,
                    facecolors="none",
                    edgecolors="tab:orange",
                    linewidths=0.4,
                    alpha=0.5,
                    zorder=1,
                )
            )
            ax.plot([], [], c="tab:orange", lw=0.6, label=_n(len(ell), "ellipse support"))
    cmap = plt.get_cmap("tab10")
    for k, c in enumerate(contours):
        p = np.vstack([c.points, c.points[:1]]) if c.closed else c.points
        kind = "hole" if c.closed and c.depth % 2 else ("closed" if c.closed else "open")
        ax.plot(
            p[:, 0], p[:, 1], "-", lw=1.4, c=cmap(k % 10), zorder=2, label=f"contour {k} ({kind})"
        )
    if crossings:
        xy = np.array([c.point for c in crossings])
        ax.plot(
            xy[:, 0], xy[:, 1], "kx", ms=5, mew=1.2, zorder=4, label=_n(len(xy), "split crossing")
        )
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel(f"x ({units})")
    ax.set_ylabel(f"y ({units})")
    ax.set_title(title or "slice reconstruction")
    # beside the axes, so that it never hides a curve
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, framealpha=0.8)
    # light PNG compression: a figure per slice, written in the workers (zlib level 1
    # encodes several times faster, for files about 1.5x larger)
    fig.savefig(path, pil_kwargs={"compress_level": 1})
    plt.close(fig)


def _n(n: int, noun: str) -> str:
    """Return ``"1 point"``, ``"2 points"``.

    Examples
    --------
    >>> _n(1, "contour"), _n(3, "contour")
    ('1 contour', '3 contours')
    """
    return f"{n} {noun}{'' if n == 1 else 's'}"


def plot_stack(
    path: str | os.PathLike, contours: list[list[Contour]], z: np.ndarray, *, title: str = ""
) -> None:
    """All contours of a stack drawn in 3D at their levels.

    Parameters
    ----------
    path : path-like
    contours : list (S) of list of Contour
    z : ndarray of shape (S,)
    title : str
    """
    plt = _plt()
    fig = plt.figure(figsize=(8, 7), dpi=110)
    ax = fig.add_subplot(projection="3d")
    cmap = plt.get_cmap("viridis")
    zr = (z.min(), z.max()) if len(z) else (0, 1)
    for cs, zk in zip(contours, z, strict=True):
        col = cmap((zk - zr[0]) / ((zr[1] - zr[0]) or 1))
        for c in cs:
            p = np.vstack([c.points, c.points[:1]]) if c.closed else c.points
            ax.plot(p[:, 0], p[:, 1], zs=zk, lw=0.8, c=col)
    ax.set_xlabel("x (input units)")
    ax.set_ylabel("y (input units)")
    ax.set_zlabel("z (input units)")
    _equal_3d(ax, contours, z)
    n = sum(len(c) for c in contours)
    ax.set_title(title or f"{_n(n, 'contour')} on {_n(len(z), 'slice')}")
    from matplotlib.ticker import MaxNLocator

    ax.zaxis.set_major_locator(MaxNLocator(4))
    fig.savefig(path, bbox_inches="tight", pad_inches=0.3)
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


def _render_server(conn) -> None:
    """Import pyvista, then render the one (mesh file, png) the parent sends, if any."""
    # VTK reports its off-screen fallback on stderr; this child's stderr is not the user's
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    import pyvista as pv

    pv.OFF_SCREEN = True
    job = conn.recv()
    if job is None:
        return
    mesh_path, png = job
    m = pv.read(mesh_path)
    title = f"{m.n_points} vertices, {m.n_cells} faces"
    bodies = m.connectivity().get_array("RegionId").max() + 1 if m.n_points else 0
    if bodies > 1:
        # shells inside shells (cavities) hide each other: cut away the half nearer the
        # (isometric, +x +y +z) camera, so the cut shows the inner shells
        centre = m.center
        m = m.clip(normal=(0.0, 1.0, 0.0), origin=centre)  # keeps y < centre: faces the camera
        title += f"; {bodies} shells, cut away at y = {centre[1]:.4g}"
    p = pv.Plotter(off_screen=True, window_size=(900, 750))
    p.add_mesh(m, color="#d8c3a5", smooth_shading=True, specular=0.3, show_edges=False)
    p.show_bounds(xtitle="x", ytitle="y", ztitle="z (input units)", font_size=9, location="outer")
    p.view_isometric()
    p.add_text(title, position="upper_edge", font_size=10)
    p.screenshot(png)
    p.close()
    conn.send(True)


class MeshRenderer:
    """A pyvista render process, started ahead so that VTK imports while other work runs.

    Off screen in a child process of its own (VTK can abort a process when no off-screen
    context exists), started with SIGINT ignored: Ctrl-C is the parent's, which kills
    it. Use as a context manager; :meth:`render` once.

    Examples
    --------
    >>> import tempfile, pathlib, trimesh
    >>> png = pathlib.Path(tempfile.mkdtemp()) / "box.png"
    >>> with MeshRenderer() as r:
    ...     r.render(png, trimesh.creation.box()) in ("pyvista", "matplotlib")
    True
    """

    def __init__(self) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_render_server, args=(child,), daemon=True)
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)  # kept across exec
        try:
            self._proc.start()
        finally:
            signal.signal(signal.SIGINT, old)
        child.close()

    def __enter__(self) -> MeshRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the render process (at once if it is still busy)."""
        if self._proc.is_alive():
            with contextlib.suppress(OSError):
                self._conn.send(None)
            self._proc.join(0.5)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._conn.close()

    def render(self, path: str | os.PathLike, mesh, *, title: str = "") -> str:
        """Render a trimesh.Trimesh to the PNG ``path``; return the renderer used.

        Falls back to matplotlib when pyvista fails or takes longer than
        ``_RENDER_SECONDS``.
        """
        path = Path(path)
        tmp_mesh = path.with_suffix(".render.ply")
        mesh.export(tmp_mesh)
        ok = False
        try:
            self._conn.send((str(tmp_mesh), str(path)))
            # short polls: Ctrl-C may reach another thread of this process, and the main
            # thread sees it only when it wakes
            deadline = time.monotonic() + _RENDER_SECONDS
            while self._proc.is_alive() and time.monotonic() < deadline:
                if self._conn.poll(0.2):
                    ok = bool(self._conn.recv())
                    break
        except (OSError, EOFError) as err:
            log.info("pyvista render process failed: %s", err)
        finally:
            tmp_mesh.unlink(missing_ok=True)
        self.close()
        if ok and path.exists() and path.stat().st_size > 0:
            return "pyvista"
        log.info("pyvista render failed (exit %s); using matplotlib", self._proc.exitcode)
        return _plot_mesh_matplotlib(path, mesh, title=title)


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
        ``"pyvista"`` or ``"matplotlib"``.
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
    ax.set_title(title or f"{len(mesh.vertices)} vertices, {len(mesh.faces)} faces")
    fig.savefig(path)
    plt.close(fig)
    return "matplotlib"

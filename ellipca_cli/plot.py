"""Figures: one slice (paper Figs. 8/14), the contour stack, a shaded mesh render.

matplotlib is imported lazily with the Agg backend; the mesh render uses pyvista off
screen in a child process (VTK can abort a process when no off-screen context exists)
and falls back to matplotlib.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import time
from pathlib import Path

import numpy as np

from .contour import Contour

__all__ = ["plot_mesh", "plot_slice", "plot_stack"]

log = logging.getLogger(__name__)

# the longest a mesh render may take before the matplotlib fallback
_RENDER_SECONDS = 120.0


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_slice(
    path: str | os.PathLike,
    points: np.ndarray,
    contours: list[Contour],
    *,
    fragments: list | None = None,
    crossings: list | None = None,
    title: str = "",
    max_supports: int = 400,
) -> None:
    """Points, the support disks and ellipses used, contours by component, split crossings.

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
    """
    plt = _plt()
    from matplotlib.patches import Circle, Ellipse

    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    ax.scatter(points[:, 0], points[:, 1], s=2, c="0.55", lw=0, label=f"{len(points)} points")
    if fragments:
        centers = np.vstack([f.center for f in fragments])
        axes = np.vstack([f.axis for f in fragments])
        rad = np.concatenate([f.radius for f in fragments])
        foc = np.concatenate([f.focal for f in fragments])
        disk = np.flatnonzero(foc == 0)
        ell = np.flatnonzero(foc > 0)
        for k in disk[:: max(1, len(disk) // max_supports)]:
            ax.add_patch(Circle(centers[k], rad[k], fill=False, lw=0.4, ec="tab:blue", alpha=0.35))
        for k in ell:
            a = rad[k]
            b = np.sqrt(max(a * a - (foc[k] / 2) ** 2, 0.0))
            ang = np.degrees(np.arctan2(axes[k][1], axes[k][0]))
            ax.add_patch(
                Ellipse(centers[k], 2 * a, 2 * b, angle=ang, fill=False, lw=0.8, ec="tab:orange")
            )
        ax.plot([], [], c="tab:blue", lw=0.8, label="disk supports")
        ax.plot([], [], c="tab:orange", lw=0.8, label=f"ellipse supports ({len(ell)})")
    cmap = plt.get_cmap("tab10")
    for k, c in enumerate(contours):
        p = np.vstack([c.points, c.points[:1]]) if c.closed else c.points
        kind = "hole" if c.closed and c.depth % 2 else ("closed" if c.closed else "open")
        ax.plot(p[:, 0], p[:, 1], "-", lw=1.6, c=cmap(k % 10), label=f"contour {k} ({kind})")
    if crossings:
        xy = np.array([c.point for c in crossings])
        ax.plot(xy[:, 0], xy[:, 1], "kx", ms=9, mew=2, label=f"split crossings ({len(xy)})")
    ax.set_aspect("equal")
    ax.set_title(title or "slice reconstruction")
    # beside the axes, so that it never hides a curve
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, framealpha=0.8)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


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
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    _equal_3d(ax, contours, z)
    ax.set_title(title or f"{sum(len(c) for c in contours)} contours on {len(z)} slices")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _equal_3d(ax, contours, z):
    pts = [c.points for cs in contours for c in cs]
    if not pts:
        return
    p = np.vstack(pts)
    lo = np.array([*p.min(axis=0), z.min()])
    hi = np.array([*p.max(axis=0), z.max()])
    ax.set_box_aspect(np.maximum(hi - lo, 1e-9 * np.ptp(hi - lo) + 1e-12))


def _render_pyvista(mesh_path: str, png: str) -> None:
    # VTK reports its off-screen fallback on stderr; this child's stderr is not the user's
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    import pyvista as pv

    pv.OFF_SCREEN = True
    m = pv.read(mesh_path)
    p = pv.Plotter(off_screen=True, window_size=(900, 750))
    p.add_mesh(m, color="#d8c3a5", smooth_shading=True, specular=0.3)
    p.view_isometric()
    p.add_text(f"{m.n_points} vertices, {m.n_cells} faces", font_size=9)
    p.screenshot(png)
    p.close()


def plot_mesh(path: str | os.PathLike, mesh, *, title: str = "") -> str:
    """Render a mesh shaded, off screen, and return the renderer used.

    Parameters
    ----------
    path : path-like
        PNG to write.
    mesh : trimesh.Trimesh
    title : str

    Returns
    -------
    str
        ``"pyvista"`` or ``"matplotlib"``.
    """
    path = Path(path)
    tmp_mesh = path.with_suffix(".render.ply")
    mesh.export(tmp_mesh)
    try:
        ctx = mp.get_context("spawn")
        proc = ctx.Process(target=_render_pyvista, args=(str(tmp_mesh), str(path)))
        # the child starts with SIGINT ignored (kept across exec): Ctrl-C is the
        # parent's to handle, and it kills the child, which prints no traceback
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            proc.start()
        finally:
            signal.signal(signal.SIGINT, old)
        try:
            # short joins: Ctrl-C may reach another thread of this process, and the
            # main thread sees it only when it wakes
            deadline = time.monotonic() + _RENDER_SECONDS
            while proc.is_alive() and time.monotonic() < deadline:
                proc.join(0.2)
        finally:
            # on time-out, and on Ctrl-C: the parent would wait for it at exit
            if proc.is_alive():
                proc.kill()
                proc.join()
        if proc.exitcode == 0 and path.exists() and path.stat().st_size > 0:
            return "pyvista"
        log.info("pyvista render failed (exit %s); using matplotlib", proc.exitcode)
    finally:
        tmp_mesh.unlink(missing_ok=True)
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
    ax.set_title(title or f"{len(mesh.vertices)} vertices, {len(mesh.faces)} faces")
    fig.savefig(path)
    plt.close(fig)
    return "matplotlib"

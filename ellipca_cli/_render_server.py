"""The mesh render process of :class:`ellipca_cli.plot.MeshRenderer` (pyvista, off screen).

On Linux the parent forks it (:func:`serve_fds`) after it has imported matplotlib: the
child then imports only pyvista and VTK (pyvista imports matplotlib.pyplot, which the
fork already holds). Elsewhere it runs as a script (``python _render_server.py``,
:func:`main`): the child then imports pyvista alone, not this package (whose import
costs as much again as pyvista's). Either way it reads one job, a JSON line
``{"mesh": PATH, "png": PATH}`` (an empty line: nothing to do), renders it, answers
``ok`` and exits at once (no interpreter teardown: the parent does not wait for VTK's).

Nothing here imports this package: the script form runs outside it.
"""

import json
import os
import sys


def serve(jobs, answers) -> None:
    """Import pyvista, make the render window, then render the one job read from ``jobs``.

    ``jobs`` and ``answers`` are text streams (the parent's pipe ends); ``ok`` is
    written to ``answers`` when the PNG is written.
    """
    # VTK reports its off-screen fallback on stderr; this child's stderr is not the user's
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    import pyvista as pv

    pv.OFF_SCREEN = True
    # the render window (its OpenGL context: most of a render's cost) is made while the
    # parent still reconstructs, before the job comes
    p = pv.Plotter(off_screen=True, window_size=(900, 750))
    p.ren_win.Render()  # an empty first frame: the context is made now, not at the screenshot
    line = jobs.readline()
    if not line.strip():
        return
    job = json.loads(line)
    m = pv.read(job["mesh"])
    title = f"{m.n_points} vertices, {m.n_cells} faces"
    bodies = m.connectivity().get_array("RegionId").max() + 1 if m.n_points else 0
    if bodies > 1:
        # shells inside shells (cavities) hide each other: cut away the half nearer the
        # (isometric, +x +y +z) camera, so the cut shows the inner shells
        centre = m.center
        m = m.clip(normal=(0.0, 1.0, 0.0), origin=centre)  # keeps y < centre: faces the camera
        title += f"; {bodies} shells, cut away at y = {centre[1]:.4g}"
    p.add_mesh(m, color="#d8c3a5", smooth_shading=True, specular=0.3, show_edges=False)
    p.show_bounds(xtitle="x", ytitle="y", ztitle="z (input units)", font_size=9, location="outer")
    p.view_isometric()
    p.add_text(title, position="upper_edge", font_size=10)
    p.screenshot(job["png"])
    answers.write("ok\n")
    answers.flush()


def serve_fds(jobs_fd: int, answers_fd: int, parent_fds: tuple[int, ...] = ()) -> None:
    """Serve on pipe file descriptors, in a child forked from the parent, then exit.

    ``parent_fds`` are the parent's ends of the pipes, which the fork also holds:
    closed here. The child exits with ``os._exit`` (no teardown of VTK or of the
    parent's modules, which the fork inherited).
    """
    for fd in parent_fds:
        os.close(fd)
    code = 1
    try:
        with os.fdopen(jobs_fd, "r") as jobs, os.fdopen(answers_fd, "w") as answers:
            serve(jobs, answers)
        code = 0
    finally:
        os._exit(code)


def main() -> None:
    """Serve on stdin and stdout (the script form), then exit at once."""
    serve(sys.stdin, sys.stdout)
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    main()

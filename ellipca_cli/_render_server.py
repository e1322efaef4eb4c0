"""The mesh render process of :class:`ellipca_cli.plot.MeshRenderer` (pyvista, off screen).

Run as a script (``python _render_server.py``), not imported: the child then imports
pyvista alone, not this package (whose import costs as much again as pyvista's). It reads
one job from stdin, a JSON line ``{"mesh": PATH, "png": PATH}`` (an empty line: nothing
to do), renders it, and answers ``ok`` on stdout.
"""

import json
import os
import sys


def main() -> None:
    """Import pyvista, then render the one job the parent sends, if any."""
    # VTK reports its off-screen fallback on stderr; this child's stderr is not the user's
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    import pyvista as pv

    pv.OFF_SCREEN = True
    # the render window (its OpenGL context: most of a render's cost) is made while the
    # parent still reconstructs, before the job comes
    p = pv.Plotter(off_screen=True, window_size=(900, 750))
    p.ren_win.Render()  # an empty first frame: the context is made now, not at the screenshot
    line = sys.stdin.readline()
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
    p.close()
    sys.stdout.write("ok\n")
    sys.stdout.flush()


if __name__ == "__main__":
    main()

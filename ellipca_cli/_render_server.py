"""The mesh render process of :class:`ellipca_cli.plot.MeshRenderer` (VTK, off screen).

It imports only the VTK modules the render needs (rendering, FreeType text, the cube
axes, the PLY reader, two filters, the PNG writer): neither pyvista (whose plotting
module imports matplotlib.pyplot, about as much again as VTK) nor this package. So on
Linux the parent forks it (:func:`serve_fds`) first thing in a run, before it imports
matplotlib, and the child's imports and OpenGL context are made while the parent
imports matplotlib and reads the slices, on the core that is otherwise idle then.
Elsewhere it runs as a script (``python _render_server.py``, :func:`main`). Either way
it reads one job, a JSON line ``{"mesh": PATH, "png": PATH}`` (an empty line: nothing
to do), renders it, answers ``ok`` and exits at once (no interpreter teardown: the
parent does not wait for VTK's).

The figure is the one pyvista drew here before (its default "document" theme: white
ground, black text, its five-light kit, 8x multisampling, Phong shading with specular
power 100): the mesh shaded, its size in the title, axes with ticks and labels in the
input units along its bounds, and a mesh of several shells cut open.

Nothing here imports this package: the script form runs outside it.
"""

import json
import os
import sys

# the render's size in pixels (width, height)
WINDOW_SIZE = (900, 750)
# multisample anti-aliasing: samples per pixel (pyvista's default, which drew it before)
MULTI_SAMPLES = 8
# the mesh's colour (a bone beige) and its highlight: specular weight and power
MESH_RGB = (0xD8 / 255, 0xC3 / 255, 0xA5 / 255)
SPECULAR = 0.3
SPECULAR_POWER = 100.0
# the axes' tick labels and titles: font size (points), bold, black
AXES_FONT_SIZE = 9
# labels per axis, evenly spaced from its minimum to its maximum, one decimal
AXES_LABELS = 5
AXES_LABEL_FORMAT = "{:.1f}"
# the title along the upper edge: vtkCornerAnnotation's linear font scale factor and
# its text's font size (pyvista's add_text(font_size=10): factor 10 // 2, size 2 x 10)
TITLE_SCALE = 5
TITLE_FONT_SIZE = 20
# vtkCornerAnnotation's slot for text centred along the upper edge
_UPPER_EDGE = 7


def _vtk():
    """Import the VTK classes of the render (and the OpenGL and FreeType back ends)."""
    # imported for the factories they register: FreeType text, the OpenGL render window
    import vtkmodules.vtkRenderingFreeType
    import vtkmodules.vtkRenderingOpenGL2  # noqa: F401
    from vtkmodules import vtkCommonCore, vtkRenderingAnnotation, vtkRenderingCore
    from vtkmodules.vtkCommonDataModel import vtkPlane
    from vtkmodules.vtkFiltersCore import (
        vtkClipPolyData,
        vtkPolyDataConnectivityFilter,
        vtkPolyDataNormals,
    )
    from vtkmodules.vtkIOImage import vtkPNGWriter
    from vtkmodules.vtkIOPLY import vtkPLYReader

    return {
        "vtkStringArray": vtkCommonCore.vtkStringArray,
        "vtkCubeAxesActor": vtkRenderingAnnotation.vtkCubeAxesActor,
        "vtkCornerAnnotation": vtkRenderingAnnotation.vtkCornerAnnotation,
        "vtkActor": vtkRenderingCore.vtkActor,
        "vtkLightKit": vtkRenderingCore.vtkLightKit,
        "vtkPolyDataMapper": vtkRenderingCore.vtkPolyDataMapper,
        "vtkRenderer": vtkRenderingCore.vtkRenderer,
        "vtkRenderWindow": vtkRenderingCore.vtkRenderWindow,
        "vtkWindowToImageFilter": vtkRenderingCore.vtkWindowToImageFilter,
        "vtkPlane": vtkPlane,
        "vtkClipPolyData": vtkClipPolyData,
        "vtkPolyDataConnectivityFilter": vtkPolyDataConnectivityFilter,
        "vtkPolyDataNormals": vtkPolyDataNormals,
        "vtkPNGWriter": vtkPNGWriter,
        "vtkPLYReader": vtkPLYReader,
    }


def _window(v):
    """Return an off-screen render window and its renderer, white, with the light kit."""
    win = v["vtkRenderWindow"]()
    win.SetOffScreenRendering(1)
    win.SetSize(*WINDOW_SIZE)
    win.SetMultiSamples(MULTI_SAMPLES)
    ren = v["vtkRenderer"]()
    ren.SetBackground(1.0, 1.0, 1.0)
    # a key, a fill, two back lights and a headlight, all following the camera
    v["vtkLightKit"]().AddLightsToRenderer(ren)
    win.AddRenderer(ren)
    return win, ren


def _labels(v, lo: float, hi: float):
    """Return the tick labels of an axis from ``lo`` to ``hi`` (a vtkStringArray)."""
    out = v["vtkStringArray"]()
    n = AXES_LABELS
    for i in range(n):
        out.InsertNextValue(AXES_LABEL_FORMAT.format(lo + (hi - lo) * i / (n - 1)))
    return out


def _scene(v, ren, mesh_path: str) -> tuple[str, tuple[float, ...]]:
    """Add the mesh (cut open when it has several shells), its axes and title.

    Returns the title and the bounds of what is drawn (xmin, xmax, ymin, ymax, zmin,
    zmax): the cut mesh's, for several shells.
    """
    reader = v["vtkPLYReader"]()
    reader.SetFileName(mesh_path)
    reader.Update()
    mesh = reader.GetOutput()
    title = f"{mesh.GetNumberOfPoints()} vertices, {mesh.GetNumberOfCells()} faces"
    bodies = 0
    if mesh.GetNumberOfPoints():
        conn = v["vtkPolyDataConnectivityFilter"]()
        conn.SetInputData(mesh)
        conn.SetExtractionModeToAllRegions()
        conn.Update()
        bodies = conn.GetNumberOfExtractedRegions()
    if bodies > 1:
        # shells inside shells (cavities) hide each other: cut away the half nearer the
        # (isometric, +x +y +z) camera, so the cut shows the inner shells
        centre = mesh.GetCenter()
        plane = v["vtkPlane"]()
        plane.SetOrigin(centre)
        plane.SetNormal(0.0, -1.0, 0.0)  # kept: where the plane's function is > 0, y < centre
        clip = v["vtkClipPolyData"]()
        clip.SetInputData(mesh)
        clip.SetClipFunction(plane)
        clip.Update()
        mesh = clip.GetOutput()
        title += f"; {bodies} shells, cut away at y = {centre[1]:.4g}"
    # smooth shading: point normals averaged over the faces round each vertex
    normals = v["vtkPolyDataNormals"]()
    normals.SetInputData(mesh)
    normals.SplittingOff()
    normals.ComputeCellNormalsOff()
    normals.Update()
    mapper = v["vtkPolyDataMapper"]()
    mapper.SetInputData(normals.GetOutput())
    mapper.ScalarVisibilityOff()
    actor = v["vtkActor"]()
    actor.SetMapper(mapper)
    prop = actor.GetProperty()
    prop.SetColor(*MESH_RGB)
    prop.SetInterpolationToPhong()
    prop.SetSpecular(SPECULAR)
    prop.SetSpecularPower(SPECULAR_POWER)
    ren.AddActor(actor)
    bounds = mesh.GetBounds()
    # the camera first: the axes pick their outer edges from it
    cam = ren.GetActiveCamera()
    cam.SetFocalPoint(0.0, 0.0, 0.0)
    cam.SetPosition(1.0, 1.0, 1.0)
    cam.SetViewUp(0.0, 0.0, 1.0)
    ren.ResetCamera(bounds)
    axes = v["vtkCubeAxesActor"]()
    axes.SetBounds(bounds)
    axes.SetCamera(cam)
    axes.SetFlyModeToOuterEdges()
    axes.SetUseTextActor3D(False)
    axes.SetXTitle("x")
    axes.SetYTitle("y")
    axes.SetZTitle("z (input units)")
    axes.XAxisMinorTickVisibilityOff()
    axes.YAxisMinorTickVisibilityOff()
    axes.ZAxisMinorTickVisibilityOff()
    for i in range(3):
        axes.SetAxisLabels(i, _labels(v, bounds[2 * i], bounds[2 * i + 1]))
        for tp in (axes.GetTitleTextProperty(i), axes.GetLabelTextProperty(i)):
            tp.SetColor(0.0, 0.0, 0.0)
            tp.SetFontFamilyToArial()
            tp.SetBold(True)
            tp.SetFontSize(AXES_FONT_SIZE)
    for lines in (
        axes.GetXAxesLinesProperty(),
        axes.GetYAxesLinesProperty(),
        axes.GetZAxesLinesProperty(),
    ):
        lines.SetColor(0.0, 0.0, 0.0)
    ren.AddActor(axes)
    text = v["vtkCornerAnnotation"]()
    text.SetLinearFontScaleFactor(TITLE_SCALE)
    text.SetText(_UPPER_EDGE, title)
    tp = text.GetTextProperty()
    tp.SetColor(0.0, 0.0, 0.0)
    tp.SetFontFamilyToArial()
    tp.SetFontSize(TITLE_FONT_SIZE)
    ren.AddViewProp(text)
    return title, bounds


def _write_png(v, win, path: str) -> None:
    """Render the window once and write it as an RGB PNG."""
    win.Render()
    grab = v["vtkWindowToImageFilter"]()
    grab.SetInput(win)
    # read the frame just rendered: by default the filter renders it again (a second
    # frame, about half a render's CPU), which pyvista's screenshot also did
    grab.ShouldRerenderOff()
    grab.SetInputBufferTypeToRGB()
    grab.ReadFrontBufferOff()
    grab.Update()
    png = v["vtkPNGWriter"]()
    png.SetFileName(path)
    png.SetInputConnection(grab.GetOutputPort())
    png.Write()


def serve(jobs, answers) -> None:
    """Import VTK, make the render window, then render the one job read from ``jobs``.

    ``jobs`` and ``answers`` are text streams (the parent's pipe ends); ``ok`` is
    written to ``answers`` when the PNG is written.
    """
    # VTK reports its off-screen fallback on stderr; this child's stderr is not the user's
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    v = _vtk()
    # the render window (its OpenGL context: most of a render's cost) is made while the
    # parent still reads and reconstructs, before the job comes
    win, ren = _window(v)
    win.Render()  # an empty first frame: the context is made now, not at the screenshot
    line = jobs.readline()
    if not line.strip():
        return
    job = json.loads(line)
    _scene(v, ren, job["mesh"])
    _write_png(v, win, job["png"])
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

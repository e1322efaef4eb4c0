"""VTK's vtkVoxelContoursToSurfaceFilter on the same contours, for side-by-side numbers.

The filter wants integer x, y, z (one voxel per unit): contours are scaled by 1/cell in
x, y and put on z = slice index; its output is mapped back to the input units. The
filter caps the ends flat at the first and last slice.
"""

from __future__ import annotations

import numpy as np


def vtk_voxel_contours(contours, z, *, cell):
    import trimesh
    import vtk
    from vtk.util.numpy_support import numpy_to_vtk, vtk_to_numpy

    pts, cells = [], []
    base = 0
    lo = np.min([c.points.min(axis=0) for cs in contours for c in cs], axis=0) - 2 * cell
    for k, cs in enumerate(contours):
        for c in cs:
            if not c.closed:
                continue
            p = np.column_stack([(c.points - lo) / cell, np.full(len(c.points), float(k))])
            pts.append(p)
            cells.append(np.arange(base, base + len(p)))
            base += len(p)
    P = np.vstack(pts)
    vp = vtk.vtkPoints()
    vp.SetData(numpy_to_vtk(P, deep=True))
    polys = vtk.vtkCellArray()
    for ids in cells:
        polys.InsertNextCell(len(ids))
        for i in ids:
            polys.InsertCellPoint(int(i))
    pd = vtk.vtkPolyData()
    pd.SetPoints(vp)
    pd.SetPolys(polys)
    f = vtk.vtkVoxelContoursToSurfaceFilter()
    f.SetInputData(pd)
    f.SetMemoryLimitInBytes(1024**3)
    f.Update()
    out = f.GetOutput()
    tri = vtk.vtkTriangleFilter()
    tri.SetInputData(out)
    tri.Update()
    o = tri.GetOutput()
    V = vtk_to_numpy(o.GetPoints().GetData()).astype(float)
    F = vtk_to_numpy(o.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    zz = np.interp(V[:, 2], np.arange(len(z)), z)
    V = np.column_stack([V[:, :2] * cell + lo, zz])
    m = trimesh.Trimesh(V, F, process=False)
    m.merge_vertices()
    if m.volume < 0:
        m.invert()
    return m

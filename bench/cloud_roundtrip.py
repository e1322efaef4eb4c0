"""Round trip of issue 15: slice meshes shipped with pyvista, run them, compare.

For each of pyvista's ``examples/ant.ply``, ``airplane.ply`` and ``nut.ply``, a cloud is
made from the mesh's vertices and from random samples of its surface; it is sliced along
x, y, z and one oblique normal (``ellipca slice`` as a library call), the slices are run
(``ellipca run``), and the output mesh, in the cloud's coordinates, is measured against
the source mesh within the sliced range (between the first and the last plane):

* mean surface distance: the area-weighted mean distance of the output mesh's surface to
  the source mesh (exact point-to-mesh distance, VTK), in slice spacings (goal ≤ 0.3);
* watertight: the output mesh is closed and manifold;
* failed: slices with no closed contour (and unreadable ones).

    python bench/cloud_roundtrip.py [--quick] [--json OUT.json]

Figures are as measured; the reconstruction itself is being improved in parallel.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

MESHES = ("ant", "airplane", "nut")
DIRECTIONS = {"x": "x", "y": "y", "z": "z", "oblique": (1.0, 2.0, 2.0)}
# planes per slicing, spread over the cloud's extent along the normal
COUNT = 20
# random surface samples per mesh (an ordinary scan density for a 20-slice stack)
SURFACE_POINTS = 40_000
# points sampled on the output mesh to measure its distance to the source
PROBES = 20_000
GOAL = 0.3


def source_mesh(name):
    import os

    import pyvista.examples
    import trimesh

    path = Path(os.path.dirname(pyvista.examples.__file__)) / f"{name}.ply"
    return path, trimesh.load(str(path), process=False)


def distance_to(mesh, pts):
    """Unsigned distance of points to a triangle mesh (VTK's implicit distance)."""
    import pyvista as pv

    faces = np.column_stack([np.full(len(mesh.faces), 3), mesh.faces]).ravel()
    pm = pv.PolyData(np.asarray(mesh.vertices, dtype=float), faces)
    probe = pv.PolyData(np.asarray(pts, dtype=float)).compute_implicit_distance(pm)
    return np.abs(np.asarray(probe["implicit_distance"]))


def one_case(name, source, direction, work, *, workers=1):
    import trimesh

    from ellipca_cli.clouds import slice_cloud_file
    from ellipca_cli.errors import EllipcaError
    from ellipca_cli.pipeline import run_stack
    from ellipca_cli.slicing import SliceParams

    path, mesh = source_mesh(name)
    case = work / f"{name}-{source}-{direction}"
    case.mkdir()
    if source == "vertices":
        cloud = path  # the mesh file itself: its vertices are the cloud
    else:
        pts, _ = trimesh.sample.sample_surface(mesh, SURFACE_POINTS, seed=15)
        cloud = case / "cloud.npy"
        np.save(cloud, np.asarray(pts))
    d = DIRECTIONS[direction]
    params = (
        SliceParams(axis=d, count=COUNT)
        if isinstance(d, str)
        else SliceParams(normal=d, count=COUNT)
    )
    row = {"mesh": name, "source": source, "direction": direction}
    t0 = time.perf_counter()
    try:
        rec = slice_cloud_file(cloud, case / "slices", params)
        out = run_stack(case / "slices", case / "out", workers=workers)
    except EllipcaError as err:
        row.update(error=str(err), seconds=time.perf_counter() - t0)
        return row
    row["seconds"] = time.perf_counter() - t0
    rep = out.report
    row["slices"] = rep["summary"]["slices"]
    row["failed"] = rep["summary"]["failed"]
    row["spacing"] = rec["spacing"]
    row["points"] = rec["source"]["points"]
    mpath = case / "out" / rep.get("mesh", {}).get("path", "mesh.stl")
    if not mpath.is_file():
        row["error"] = rep.get("mesh", {}).get("error", "no mesh")
        return row
    got = trimesh.load(str(mpath))
    row["watertight"] = bool(got.is_watertight)
    levels = [p["level"] for p in rec["planes"]]
    n = np.asarray(rec["frame"]["normal"])
    probes, _ = trimesh.sample.sample_surface(got, PROBES, seed=1)
    w = np.asarray(probes) @ n
    inside = (w >= levels[0]) & (w <= levels[-1])
    dist = distance_to(mesh, np.asarray(probes)[inside])
    row["mean_distance_spacings"] = float(dist.mean() / rec["spacing"]) if len(dist) else None
    row["p95_distance_spacings"] = (
        float(np.percentile(dist, 95) / rec["spacing"]) if len(dist) else None
    )
    return row


def run(quick=False, workers=1):
    meshes = MESHES[:1] + MESHES[2:] if quick else MESHES
    sources = ("surface",) if quick else ("vertices", "surface")
    dirs = ("z", "oblique") if quick else tuple(DIRECTIONS)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in meshes:
            for source in sources:
                for direction in dirs:
                    r = one_case(name, source, direction, Path(tmp), workers=workers)
                    rows.append(r)
                    print(json.dumps(r), file=sys.stderr)
    return rows


def table_lines(rows):
    def f(x, nd=2):
        return "—" if x is None else f"{x:.{nd}f}"

    out = [
        (
            "| mesh | cloud | normal | points | slices | failed | watertight | mean dist. / H "
            "| p95 / H | ≤ 0.3 H | s |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r and "mean_distance_spacings" not in r:
            out.append(
                f"| {r['mesh']} | {r['source']} | {r['direction']} | {r.get('points', '—')} "
                f"| {r.get('slices', '—')} | {r.get('failed', '—')} | — | — | — | no "
                f"| {r['seconds']:.1f} |"
            )
            continue
        m = r["mean_distance_spacings"]
        ok = "yes" if m is not None and m <= GOAL else "no"
        out.append(
            f"| {r['mesh']} | {r['source']} | {r['direction']} | {r['points']} | {r['slices']} "
            f"| {r['failed']} | {r['watertight']} | {f(m)} | {f(r['p95_distance_spacings'])} "
            f"| {ok} | {r['seconds']:.1f} |"
        )
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="ant and nut, surface, z and oblique")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", default=None, help="also write the rows as JSON")
    a = ap.parse_args(argv)
    rows = run(a.quick, a.workers)
    print("\n".join(table_lines(rows)))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()

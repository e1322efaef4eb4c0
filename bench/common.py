"""Shared helpers of the benchmark scripts: machine header, timing, surface errors."""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import time

import numpy as np


def machine() -> str:
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numpy
    import scipy
    import shapely
    import trimesh

    try:
        import vtk

        vv = vtk.vtkVersion.GetVTKVersion()
    except ImportError:
        vv = "n/a"
    return (
        f"{cpu}, {os.cpu_count()} cores; Python {platform.python_version()}, numpy "
        f"{numpy.__version__}, scipy {scipy.__version__}, shapely {shapely.__version__}, "
        f"trimesh {trimesh.__version__}, VTK {vv}"
    )


def timed(fn, *, repeat=3):
    """Median wall time of ``repeat`` calls and the last result."""
    ts, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def surface_errors(mesh, dist_fn, true_samples, *, n=40000, seed=0):
    """(mean, Hausdorff) of a mesh against an analytic surface.

    mean: area-weighted mean distance of the mesh surface to the truth (``dist_fn``);
    Hausdorff: the larger of that max and the max distance of ``true_samples`` to the mesh
    (exact point-to-mesh distance with VTK's vtkImplicitPolyDataDistance).
    """
    import pyvista as pv
    import trimesh

    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    d1 = dist_fn(np.asarray(pts))
    faces = np.column_stack([np.full(len(mesh.faces), 3), mesh.faces]).ravel()
    pm = pv.PolyData(np.asarray(mesh.vertices), faces)
    probe = pv.PolyData(np.asarray(true_samples)).compute_implicit_distance(pm)
    d2 = np.abs(probe["implicit_distance"])
    return float(d1.mean()), float(max(d1.max(), d2.max()))


_PEAK = """
import resource
try:  # VmHWM belongs to the address space, which exec replaces: this process's own peak
    with open("/proc/self/status") as fh:
        kb = next(int(ln.split()[1]) for ln in fh if ln.startswith("VmHWM:"))
except (OSError, StopIteration):  # ru_maxrss survives exec: it includes the forking parent
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(kb)
"""


def peak_rss_of(code: str) -> float:
    """Peak resident memory (MB) of a fresh Python running ``code``."""
    out = subprocess.run(
        [sys.executable, "-c", code + "\n" + _PEAK],
        capture_output=True,
        text=True,
        check=True,
    )
    return int(out.stdout.strip().splitlines()[-1]) / 1024.0


def torus_samples(n=20000, R=30.0, r=10.0, seed=0):
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(0, 2 * np.pi, (2, n))
    return np.column_stack(
        [(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)]
    )


def spheres_samples(n=20000, radius=10.0, separation=16.0, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(2 * n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    h = separation / 2
    a = p[:n] * radius + [-h, 0, 0]
    b = p[n:] * radius + [h, 0, 0]
    a = a[np.linalg.norm(a - [h, 0, 0], axis=1) >= radius]
    b = b[np.linalg.norm(b - [-h, 0, 0], axis=1) >= radius]
    return np.vstack([a, b])


def cassini_oval(gap=2.0, c=60.0, n=8000):
    """A single closed curve that nearly crosses itself: a Cassini oval with a narrow waist.

    (x² + y²)² − 2c²(x² − y²) = a⁴ − c⁴ with a² = c² + (gap/2)²: the lemniscate's two
    branches, crossing at 90°, pulled ``gap`` apart at the node, so that a noisy sample
    of it looks like a sample of a self-intersecting curve (the paper's Fig. 2). Sizes in
    units of δn = 1; returned as the [(points, closed)] list that ``sample_contours`` takes.
    """
    a2 = c * c + (gap / 2) ** 2
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    c2 = np.cos(2 * th)
    r = np.sqrt(c * c * c2 + np.sqrt(c**4 * c2**2 + a2 * a2 - c**4))
    return [(np.column_stack([r * np.cos(th), r * np.sin(th)]), True)]


def pipeline_tubes_slice(k: int, rng: np.random.Generator) -> np.ndarray:
    """Slice k of the pipeline benchmark (§6): four tubes of radius ~200 δn, noise 3 δn.

    About 5,000 points; the radius swings by ±10 along the stack. One generator drawn
    from slice after slice gives the benchmark's stack.
    """
    from ellipca_cli.synth import sample_contours

    t = np.linspace(0, 2 * np.pi, 600, endpoint=False)
    r = 195 + 10 * np.sin(k / 10)
    curves = [
        (np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)]), True)
        for cx, cy in ((0, 0), (500, 0), (0, 500), (500, 500))
    ]
    return sample_contours(curves, noise=3.0, rng=rng)

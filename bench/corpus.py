"""Real-sampling corpus for BENCHMARKS.md section 8 (issue 11): slices sampled as real data is.

Every case is one planar slice: an unorganised point sample, its truth (closed rings whose
even-odd region, :func:`ellipca_cli.geometry.even_odd_region`, is the material), the
mean sample spacing ``s`` along the curves, the noise half-width, and where it came
from. Cases come in families; each family is a function
``family(seed, quick=False) -> list[Case]``, deterministic in its seed.

2D random-position families (:func:`ellipca_cli.synth.sample_random_positions`: uniformly
random arc positions, so gaps occur; noise across the curve, uniform or gaussian at
random; random position and rotation; ``s = 1`` unless stated):

``gaps``         circles, ellipses and smooth blobs, radius 8–50 s, noise 0.25–1.25 s.
``density3``     the same shapes with one stretch (15–50 % of the arc) 3× as dense; the
``density10``    sparse spacing is 1, so ``s`` (the mean) is below 1. 10× for density10.
``corners``      triangles (apex 30–60°), regular 4/5/6/8/12-gons (90–150°), stars,
                 L, U and plus shapes: convex and concave corners; noise 0.2–0.75 s.
``slots``        U shapes, combs and split rings whose slot is 2–4 noise widths (band
                 widths, 2 × half-width) wide: the two bands never overlap.
``tight_loops``  a limaçon's inner loop, a curve with three loops (three self-crossings),
                 small circles and ellipses 6–10 s in radius, under noise 0.5–1.5 s.
``tiny``         compact clusters of 20–48 points: circles and ellipses of radius 2–5
                 alone (noise 0.1–0.25 of the radius), or of radius 2–4 beside a normal
                 curve (s = 1) with its noise (0.25–0.75). Every true loop counts here,
                 whatever its area (``min_area = 0``).
``nested``       blobs with 1–3 holes, several components, an island inside a hole.

Slabs of meshes the project did not make (pyvista's example files, trimesh solids):

``ant``, ``airplane``, ``nut``   pyvista's ``examples/*.ply``.
``frog``         iso-surfaces (marching cubes, after a 1-voxel gaussian) of the largest
                 connected part of three labels of pyvista's ``frog_tissues.vti``
                 (6 heart, 8 kidney, 10 liver).
``channels``     the same for the largest body of facies 1 in ``channels.vti``.
``cad``          ``trimesh.creation`` solids: a box and extrusions of an L profile, a U
                 profile, a slotted plate and a plate with holes.

Units: the ply and frog meshes are scaled to a longest side of 100, channels to 175 (its
voxels), the CAD solids are 60–80 long; the point spacing on the surface is ``h = 1``.
Each mesh is taken (a) as its vertices (the ply and CAD meshes first subdivided to edges
of at most one point spacing ``h``, as a scanner's mesh would be dense; marching-cubes
vertices as they are) and (b) as ``area / h²`` random surface samples moved along the
face normal by ``U(-0.2 h, 0.2 h)``. It is cut into 30 (quick) or 40 slabs across its
extent along z (and along x in full mode), each 1–2 ``h`` thick (random per stack); the
points within a slab are projected onto its mid-plane. The scans (ply, frog, channels)
are first tilted by up to 5° about a random axis, so each seed gives fresh sections; the
CAD solids are cut along their own axes, as a CAD user would. The truth is the mesh's
section at the mid-plane, walked edge by edge (:func:`section_rings`).

A slab is skipped (and counted, by reason, in :data:`SKIPPED`) when

* the section is not closed: the airplane is not watertight (223 boundary edges,
  ``trimesh.repair.fill_holes`` cannot close them), so slabs whose section meets a
  boundary edge are skipped, and only its closed sections are kept;
* the section rings cross: the ant's legs are separate shells that run into its body,
  where the even-odd region is not the solid;
* more than 10 % of the slab's points lie on surface within 10° of the cutting plane:
  such a slab holds a filled patch (the face of a CAD part, a nut's flat), not a sample
  of a curve;
* the truth is empty or the slab holds fewer than 30 points.
"""

from __future__ import annotations

import functools
import os
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ellipca_cli.synth import sample_random_positions

MIN_POINTS = 30  # slabs with fewer points are skipped (no slice a user would keep)
BIG_LOOP = 10.0  # a true loop counts when its area is at least (BIG_LOOP · s)² (issue 11)
SKIPPED: Counter = Counter()  # slabs skipped so far in this process, by reason


@dataclass(frozen=True, eq=False)
class Case:
    """One slice of the corpus.

    Attributes
    ----------
    points : ndarray of shape (N, 2)
    truth : list of ndarray of shape (M, 2)
        Closed rings (first vertex not repeated); the material is their even-odd region.
    spacing : float
        Mean sample spacing along the true curves: total ring length / N.
    noise : float
        Half-width of the noise across the curve (surface noise for mesh slabs).
    family : str
    seed : int
    index : int
        Position of the case within its family's list for this seed.
    meta : dict
        Shape, sampling, axis, slab height and thickness, ...
    min_area : float
        True loops of at least this area must be reconstructed: (10 s)², 0 for ``tiny``.
    """

    points: np.ndarray
    truth: list[np.ndarray]
    spacing: float
    noise: float
    family: str
    seed: int
    index: int
    meta: dict = field(default_factory=dict)
    min_area: float = 0.0


def _rng(*keys: object) -> np.random.Generator:
    """A generator seeded by names and numbers (stable across processes and runs)."""
    return np.random.default_rng(
        [zlib.crc32(k.encode()) if isinstance(k, str) else int(k) for k in keys]
    )


def _perimeter(rings: list[np.ndarray]) -> float:
    return float(
        sum(np.linalg.norm(np.diff(np.vstack([r, r[:1]]), axis=0), axis=1).sum() for r in rings)
    )


def _case(points, truth, noise, family, seed, index, meta, *, min_area=None) -> Case:
    pts = np.ascontiguousarray(points, dtype=np.float64)
    truth = [np.ascontiguousarray(r, dtype=np.float64) for r in truth]
    s = _perimeter(truth) / max(len(pts), 1)
    if min_area is None:
        min_area = (BIG_LOOP * s) ** 2
    return Case(pts, truth, s, float(noise), family, seed, index, meta, float(min_area))


# ---------------------------------------------------------------- even-odd truth


def _crossings_right(x: np.ndarray, y: np.ndarray, curves: list[np.ndarray]) -> np.ndarray:
    """How many segments of the closed curves a ray from each point towards +x crosses."""
    n = np.zeros(len(x), dtype=np.int64)
    for c in curves:
        a, b = c, np.roll(c, -1, axis=0)
        up = (a[:, 1] <= y[:, None]) != (b[:, 1] <= y[:, None])
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = a[:, 0] + (y[:, None] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        n += (up & (xc > x[:, None])).sum(axis=1)
    return n


def even_odd_rings(curves: list[np.ndarray]) -> list[np.ndarray]:
    """Simple rings bounding the even-odd region of closed curves that may cross.

    A limaçon gives its outer loop and its inner loop (a hole, touching at the node);
    simple disjoint curves come back as they are (up to orientation and start).

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    >>> r = 1 + 2 * np.cos(t)
    >>> len(even_odd_rings([np.column_stack([r * np.cos(t), r * np.sin(t)])]))
    2
    """
    import shapely

    lines = shapely.unary_union([shapely.LinearRing(c) for c in curves])  # noded
    faces = list(shapely.get_parts(shapely.polygonize(shapely.get_parts(lines))))
    reps = [f.point_on_surface() for f in faces]
    x = np.array([p.x for p in reps])
    y = np.array([p.y for p in reps])
    odd = _crossings_right(x, y, curves) % 2 == 1
    reg = shapely.union_all([f for f, o in zip(faces, odd, strict=True) if o])
    rings = []
    for poly in shapely.get_parts(reg):
        for ring in [poly.exterior, *poly.interiors]:
            rings.append(np.asarray(ring.coords)[:-1])
    return rings


# ---------------------------------------------------------------- 2D shapes


def _rot(p: np.ndarray, ang: float) -> np.ndarray:
    c, s = np.cos(ang), np.sin(ang)
    return p @ np.array([[c, s], [-s, c]])


def _ellipse(a: float, b: float, n: int = 2000) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([a * np.cos(t), b * np.sin(t)])


def _blob(r0: float, rng: np.random.Generator, n: int = 2000) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = np.ones(n)
    for k in (2, 3, 4):  # amplitude / k² keeps the curvature moderate
        r += rng.uniform(0, 0.25) / k**2 * np.cos(k * t + rng.uniform(0, 2 * np.pi))
    return np.column_stack([r0 * r * np.cos(t), r0 * r * np.sin(t)])


def _smooth_shape(rng: np.random.Generator, lo: float, hi: float) -> tuple[np.ndarray, str]:
    kind = ["circle", "ellipse", "blob"][rng.integers(3)]
    if kind == "circle":
        return _ellipse(*(2 * [rng.uniform(lo, hi)])), kind
    if kind == "ellipse":
        a = rng.uniform(lo, hi)
        return _ellipse(a, a * rng.uniform(0.35, 0.9)), kind
    return _blob(rng.uniform(lo, hi), rng), kind


def _poly(coords) -> np.ndarray:
    import shapely

    g = coords if isinstance(coords, shapely.Polygon) else shapely.Polygon(coords)
    g = shapely.orient_polygons(g)
    return np.asarray(g.exterior.coords)[:-1]


def _angles(p: np.ndarray) -> list[int]:
    """Interior angles (degrees) of a counter-clockwise polygon, rounded and unique."""
    a = np.roll(p, 1, axis=0) - p
    b = np.roll(p, -1, axis=0) - p
    cross = b[:, 0] * a[:, 1] - b[:, 1] * a[:, 0]
    ang = np.degrees(np.arctan2(cross, (a * b).sum(axis=1))) % 360
    return sorted({round(float(v)) for v in ang if abs(v - 180) > 1})


def _place(curves: list[np.ndarray], rng: np.random.Generator) -> list[np.ndarray]:
    """Rotate about the origin and move far from it (results must not depend on either)."""
    ang = rng.uniform(0, 2 * np.pi)
    off = rng.uniform(-500, 500, 2)
    return [_rot(c, ang) + off for c in curves]


def _noise(rng: np.random.Generator, lo: float, hi: float) -> tuple[float, str]:
    return float(rng.uniform(lo, hi)), ["uniform", "gaussian"][rng.integers(2)]


def _sampled(
    family, seed, index, curves, rng, *, lo, hi, spacing=1.0, density=None, meta=None, **kw
) -> Case:
    a, model = _noise(rng, lo, hi)
    curves = _place(curves, rng)
    pts = sample_random_positions(
        [(c, True) for c in curves],
        spacing=spacing,
        density=density,
        half_width=a,
        noise_model=model,
        rng=rng,
    )
    meta = {"noise_model": model, **(meta or {})}
    return _case(pts, even_odd_rings(curves), a, family, seed, index, meta, **kw)


def gaps(seed: int, quick: bool = False) -> list[Case]:
    """Single smooth closed curves at random positions (gaps of several spacings)."""
    rng = _rng("gaps", seed)
    out = []
    for i in range(5):
        c, kind = _smooth_shape(rng, 8, 50)
        out.append(_sampled("gaps", seed, i, [c], rng, lo=0.25, hi=1.25, meta={"shape": kind}))
    return out


def _density(name: str, ratio: float, seed: int) -> list[Case]:
    rng = _rng(name, seed)
    out = []
    for i in range(5):
        c, kind = _smooth_shape(rng, 15, 50)
        w = rng.uniform(0.15, 0.5)
        f0 = rng.uniform(0, 1 - w)
        # sparse spacing 1: the mean spacing is 1 / (mean relative density)
        mean = 1.0 / ((1 - w) + ratio * w)
        out.append(
            _sampled(
                name,
                seed,
                i,
                [c],
                rng,
                lo=0.25,
                hi=1.0,
                spacing=mean,
                density=[(f0, f0 + w, ratio)],
                meta={"shape": kind, "dense_fraction": round(w, 3), "ratio": ratio},
            )
        )
    return out


def density3(seed: int, quick: bool = False) -> list[Case]:
    """Smooth curves with a 3:1 density jump."""
    return _density("density3", 3.0, seed)


def density10(seed: int, quick: bool = False) -> list[Case]:
    """Smooth curves with a 10:1 density jump."""
    return _density("density10", 10.0, seed)


def _star(k: int, ratio: float, r: float) -> np.ndarray:
    t = np.arange(2 * k) * np.pi / k
    rr = np.where(np.arange(2 * k) % 2 == 0, r, r * ratio)
    return np.column_stack([rr * np.cos(t), rr * np.sin(t)])


def corners(seed: int, quick: bool = False) -> list[Case]:
    """Polygons with convex and concave corners of 30–150° (and 270°: concave 90°)."""
    rng = _rng("corners", seed)
    shapes = []
    size = rng.uniform(25, 50, 6)
    apex = np.radians(rng.uniform(30, 60))
    h = size[0] * 1.6
    shapes.append(
        ("triangle", _poly([(0, 0), (h * np.tan(apex / 2), -h), (-h * np.tan(apex / 2), -h)]))
    )
    n = int(rng.choice([4, 5, 6, 8, 12]))
    t = np.arange(n) * 2 * np.pi / n
    shapes.append((f"{n}-gon", _poly(np.column_stack([np.cos(t), np.sin(t)]) * size[1])))
    shapes.append(("star", _poly(_star(int(rng.integers(4, 7)), rng.uniform(0.45, 0.7), size[2]))))
    a, b = size[3], size[3] * rng.uniform(0.25, 0.45)
    shapes.append(("L", _poly([(0, 0), (a, 0), (a, b), (b, b), (b, a), (0, a)])))
    w, d = size[4], size[4] * rng.uniform(0.3, 0.5)
    shapes.append(
        ("U", _poly([(0, 0), (w, 0), (w, w), (w - d, w), (w - d, d), (d, d), (d, w), (0, w)]))
    )
    c, e = size[5] / 2, size[5] * rng.uniform(0.15, 0.25)
    shapes.append(
        (
            "plus",
            _poly(
                [(-e, -c), (e, -c), (e, -e), (c, -e), (c, e), (e, e), (e, c), (-e, c), (-e, e),
                 (-c, e), (-c, -e), (-e, -e)]
            ),
        )
    )  # fmt: skip
    return [
        _sampled(
            "corners",
            seed,
            i,
            [p],
            rng,
            lo=0.2,
            hi=0.75,
            meta={"shape": kind, "angles": _angles(p)},
        )
        for i, (kind, p) in enumerate(shapes)
    ]


def slots(seed: int, quick: bool = False) -> list[Case]:
    """Outlines with a slot 2–4 noise widths wide: U shapes, combs, split rings."""
    import shapely

    rng = _rng("slots", seed)
    out = []
    for i, kind in enumerate(["U", "comb", "split_ring", "U"]):
        a, model = _noise(rng, 0.4, 0.8)
        gap = rng.uniform(2, 4) * 2 * a  # between the curves: the bands are 2a wide
        W, H = rng.uniform(30, 55), rng.uniform(30, 55)
        depth = H * rng.uniform(0.5, 0.8)
        body = shapely.box(0, 0, W, H)
        if kind == "U":
            x0 = W * rng.uniform(0.3, 0.7)
            cut = shapely.box(x0 - gap / 2, H - depth, x0 + gap / 2, H + 1)
        elif kind == "comb":
            cut = shapely.union(
                shapely.box(W / 3 - gap / 2, H - depth, W / 3 + gap / 2, H + 1),
                shapely.box(2 * W / 3 - gap / 2, H - depth, 2 * W / 3 + gap / 2, H + 1),
            )
        else:
            ro = W / 2
            body = (
                shapely.Point(0, 0)
                .buffer(ro, quad_segs=128)
                .difference(shapely.Point(0, 0).buffer(ro * rng.uniform(0.45, 0.65), quad_segs=128))
            )
            cut = shapely.box(-gap / 2, 0, gap / 2, ro + 1)
        p = _poly(body.difference(cut))
        curves = _place([p], rng)
        pts = sample_random_positions([(curves[0], True)], half_width=a, noise_model=model, rng=rng)
        meta = {"shape": kind, "noise_model": model, "slot_width": round(gap, 3)}
        out.append(_case(pts, even_odd_rings(curves), a, "slots", seed, i, meta))
    return out


def tight_loops(seed: int, quick: bool = False) -> list[Case]:
    """Small loops a few support widths across, under heavy noise."""
    rng = _rng("tight_loops", seed)
    t = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    shapes = []
    b = rng.uniform(10, 25)
    c = b + rng.uniform(12, 20)  # the inner loop is c - b across
    r = b + c * np.cos(t)
    shapes.append(("limacon", [np.column_stack([r * np.cos(t), r * np.sin(t)])]))
    R, k = rng.uniform(40, 60), rng.uniform(0.7, 0.8)
    z = R * (np.exp(1j * t) + k * np.exp(-2j * t))  # three loops, three self-crossings
    shapes.append(("three_loops", [np.column_stack([z.real, z.imag])]))
    r1, r2 = rng.uniform(6, 10, 2)
    gap = rng.uniform(3, 6)
    shapes.append(
        ("two_small_circles", [_ellipse(r1, r1), _ellipse(r2, r2) + np.array([r1 + r2 + gap, 0.0])])
    )
    a = rng.uniform(7, 12)
    shapes.append(("small_ellipse", [_ellipse(a, a * rng.uniform(0.6, 0.9))]))
    return [
        _sampled("tight_loops", seed, i, cs, rng, lo=0.5, hi=1.5, meta={"shape": kind})
        for i, (kind, cs) in enumerate(shapes)
    ]


def tiny(seed: int, quick: bool = False) -> list[Case]:
    """Compact clusters of a few dozen points, alone or beside a normal curve."""
    rng = _rng("tiny", seed)
    out = []
    for i, kind in enumerate(["circle", "ellipse", "beside_blob", "beside_blob"]):
        model = ["uniform", "gaussian"][rng.integers(2)]
        alone = kind != "beside_blob"
        curves, spacing = [], []
        for j in range(1 if alone else 2):
            r = rng.uniform(2, 5) if alone else rng.uniform(2, 4)
            c = _ellipse(r, r * (rng.uniform(0.6, 0.9) if kind == "ellipse" else 1.0))
            curves.append(c + np.array([60.0 * j, 0.0]))
            spacing.append(2 * np.pi * r / rng.integers(20, 49))
        if alone:  # the cluster's own noise: a tenth to a quarter of its radius
            a = float(rng.uniform(0.1, 0.25) * np.ptp(curves[0], axis=0).min() / 2)
        else:  # the slice's noise, set by the normal curve beside the clusters
            a = float(rng.uniform(0.25, 0.75))
            curves.append(_blob(rng.uniform(20, 30), rng) + np.array([30.0, 50.0]))
            spacing.append(1.0)
        curves = _place(curves, rng)
        pts = np.vstack(
            [
                sample_random_positions(
                    [(c, True)], spacing=sp, half_width=a, noise_model=model, rng=rng
                )
                for c, sp in zip(curves, spacing, strict=True)
            ]
        )
        meta = {"shape": kind, "noise_model": model}
        out.append(_case(pts, even_odd_rings(curves), a, "tiny", seed, i, meta, min_area=0.0))
    return out


def nested(seed: int, quick: bool = False) -> list[Case]:
    """Rings with holes, several components, an island inside a hole."""
    rng = _rng("nested", seed)
    out = []
    for i, kind in enumerate(["holes", "components", "island"]):
        R = rng.uniform(35, 50)
        outer = _blob(R, rng) if kind != "island" else _ellipse(R, R * rng.uniform(0.7, 0.9))
        curves = [outer]
        if kind == "holes":
            placed: list[tuple[np.ndarray, float]] = []
            want = int(rng.integers(1, 4))
            for _ in range(200):  # rejection: holes apart and inside, with a margin
                if len(placed) == want:
                    break
                r = rng.uniform(6, 14)
                cxy = rng.uniform(-0.55, 0.55, 2) * R
                if np.hypot(*cxy) + r > 0.7 * R:
                    continue
                if all(np.hypot(*(cxy - q)) > r + rq + 6 for q, rq in placed):
                    placed.append((cxy, r))
            curves += [_ellipse(r, r) + q for q, r in placed]
        elif kind == "components":
            curves = [outer, _ellipse(0.5 * R, 0.5 * R)]  # a hole
            curves.append(_blob(rng.uniform(15, 25), rng) + np.array([2.4 * R, 0.0]))
            curves.append(
                _ellipse(rng.uniform(10, 20), rng.uniform(8, 10)) + np.array([0.0, -2.2 * R])
            )
        else:
            curves += [_ellipse(0.6 * R, 0.6 * R), _ellipse(0.3 * R, 0.25 * R)]
        out.append(_sampled("nested", seed, i, curves, rng, lo=0.25, hi=1.0, meta={"shape": kind}))
    return out


# ---------------------------------------------------------------- meshes


def pyvista_examples() -> str:
    """Folder of the example files inside the installed pyvista package."""
    import pyvista

    return os.path.join(os.path.dirname(pyvista.__file__), "examples")


def _normalised(mesh, size: float):
    """Centred at the origin, longest side ``size``."""
    mesh = mesh.copy()
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    mesh.apply_scale(size / mesh.extents.max())
    return mesh


@functools.cache
def _ply(name: str):
    import trimesh

    mesh = trimesh.load(os.path.join(pyvista_examples(), f"{name}.ply"), process=False)
    mesh.merge_vertices()
    return _normalised(mesh, 100.0)


@functools.cache
def _label_volume(file: str) -> tuple[np.ndarray, tuple[float, ...]]:
    import pyvista

    g = pyvista.read(os.path.join(pyvista_examples(), file))
    name = g.array_names[0]
    if name in g.cell_data:  # channels.vti labels its cells
        arr, dims = np.asarray(g.cell_data[name]), np.array(g.dimensions) - 1
    else:
        arr, dims = np.asarray(g.point_data[name]), np.array(g.dimensions)
    return arr.reshape(dims[::-1]).transpose(2, 1, 0), tuple(g.spacing)


@functools.cache
def _label_mesh(file: str, label: int, size: float):
    """Iso-surface of the largest connected part of one label (watertight: padded)."""
    import trimesh
    from scipy import ndimage
    from skimage.measure import marching_cubes

    vol, spacing = _label_volume(file)
    lab, _ = ndimage.label(vol == label)
    biggest = np.argmax(np.bincount(lab.ravel())[1:]) + 1
    box = ndimage.find_objects((lab == biggest).astype(np.int8))[0]
    mask = np.pad(lab[box] == biggest, 3).astype(np.float64)
    # a 1-voxel gaussian turns the voxel staircase into a surface a scanner could see
    verts, faces, _, _ = marching_cubes(ndimage.gaussian_filter(mask, 1.0), 0.5, spacing=spacing)
    # process=False: merging or dropping faces would break marching cubes' manifoldness
    mesh = trimesh.Trimesh(verts, faces[:, ::-1], process=False)
    return _normalised(mesh, size)


def _extrude(poly, height: float):
    import trimesh

    return trimesh.creation.extrude_polygon(poly, height)


@functools.cache
def _cad(name: str):
    import shapely
    import trimesh

    if name == "box":
        return trimesh.creation.box(extents=(60.0, 40.0, 30.0))
    if name == "L":
        p = shapely.Polygon([(0, 0), (60, 0), (60, 15), (15, 15), (15, 50), (0, 50)])
        m = _extrude(p, 30.0)
    elif name == "U":
        p = shapely.Polygon(
            [(0, 0), (60, 0), (60, 50), (42, 50), (42, 15), (18, 15), (18, 50), (0, 50)]
        )
        m = _extrude(p, 30.0)
    elif name == "slotted_plate":
        p = shapely.box(0, 0, 80, 50).difference(shapely.box(30, 15, 33, 51))
        p = p.difference(shapely.box(50, 10, 70, 13.5).buffer(1.75, quad_segs=16))
        m = _extrude(p, 20.0)
    elif name == "holes_plate":
        p = shapely.box(0, 0, 80, 50)
        for x, y, r in [(15, 25, 8), (40, 20, 6), (62, 30, 10), (40, 40, 3)]:
            p = p.difference(shapely.Point(x, y).buffer(r, quad_segs=32))
        m = _extrude(p, 20.0)
    else:
        raise ValueError(f"unknown CAD solid {name!r}")
    m.apply_translation(-m.bounds.mean(axis=0))
    return m


@dataclass(frozen=True)
class MeshSource:
    """A mesh of the corpus: how to load it and whether its scans are tilted."""

    name: str
    load: Callable
    tilt: bool = True


MESH_FAMILIES: dict[str, list[MeshSource]] = {
    "ant": [MeshSource("ant", lambda: _ply("ant"))],
    "airplane": [MeshSource("airplane", lambda: _ply("airplane"))],
    "nut": [MeshSource("nut", lambda: _ply("nut"))],
    "frog": [
        MeshSource(f"frog:{nm}", functools.partial(_label_mesh, "frog_tissues.vti", lab, 100.0))
        for nm, lab in [("heart", 6), ("kidney", 8), ("liver", 10)]
    ],
    "channels": [
        MeshSource("channels:1", functools.partial(_label_mesh, "channels.vti", 1, 175.0))
    ],
    "cad": [
        MeshSource(n, functools.partial(_cad, n), tilt=False)
        for n in ["box", "L", "U", "slotted_plate", "holes_plate"]
    ],
}

H = 1.0  # point spacing on the surface, in the meshes' (normalised) units
SURFACE_NOISE = 0.2  # half-width of the surface noise, in H
PARALLEL_COS = np.cos(np.radians(10.0))  # surface within 10° of the cutting plane
PARALLEL_SHARE = 0.10  # ... holding more of a slab's points than this: a patch, skipped


def section_rings(vertices: np.ndarray, faces: np.ndarray, z: float) -> list[np.ndarray] | str:
    """The section of a triangle mesh with the plane ``Z = z`` as closed rings.

    The section's vertices are the mesh edges that cross the plane; two of them are
    neighbours when they bound the same face, so the rings follow the mesh's own
    connectivity (no snapping of nearly equal points).

    Parameters
    ----------
    vertices : ndarray of shape (V, 3)
    faces : ndarray of shape (F, 3)
    z : float
        Must not pass through a vertex (move it by a hair if it does).

    Returns
    -------
    list of ndarray of shape (M, 2), or str
        The rings in (x, y); or the reason there are none: ``"open"`` (the section meets
        a boundary edge), ``"non-manifold"``, ``"vertex on plane"``.

    Examples
    --------
    >>> import trimesh
    >>> box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    >>> rings = section_rings(box.vertices, box.faces, 0.25)
    >>> import shapely
    >>> len(rings), shapely.Polygon(rings[0]).area
    (1, 4.0)
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    d = V[:, 2] - z
    if np.any(np.abs(d) <= 1e-12 * max(np.ptp(V, axis=0).max(), 1.0)):
        return "vertex on plane"
    above = d > 0
    fa = above[F]
    Fc = F[fa.any(axis=1) & ~fa.all(axis=1)]
    if not len(Fc):
        return []
    e = np.stack([Fc[:, [0, 1]], Fc[:, [1, 2]], Fc[:, [2, 0]]], axis=1)  # (K, 3, 2)
    crosses = above[e[..., 0]] != above[e[..., 1]]  # two of the three per face
    ends = np.sort(e[crosses].reshape(-1, 2, 2), axis=2)
    keys, inv = np.unique(ends.reshape(-1, 2), axis=0, return_inverse=True)
    inv = inv.reshape(-1, 2)
    deg = np.bincount(inv.ravel(), minlength=len(keys))
    if np.any(deg == 1):
        return "open"
    if np.any(deg != 2):
        return "non-manifold"
    a, b = V[keys[:, 0]], V[keys[:, 1]]
    t = (z - a[:, 2]) / (b[:, 2] - a[:, 2])
    P = a[:, :2] + (b[:, :2] - a[:, :2]) * t[:, None]
    # neighbours of each section vertex: the other crossing edge of its two faces
    order = np.argsort(inv.ravel(), kind="stable")
    other = inv[:, ::-1].ravel()[order].reshape(-1, 2)
    seen = np.zeros(len(keys), dtype=bool)
    rings = []
    for start in range(len(keys)):
        if seen[start]:
            continue
        ring, prev, cur = [start], -1, start
        seen[start] = True
        while True:
            n0, n1 = other[cur]
            nxt = n1 if n0 == prev else n0
            if nxt == start:
                break
            if seen[nxt]:
                return "non-manifold"
            ring.append(nxt)
            seen[nxt] = True
            prev, cur = cur, nxt
        rings.append(P[ring])
    return rings


def _tilt(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis[2] = 0.0  # about a horizontal axis: it moves the cutting planes off the mesh's own
    axis /= np.linalg.norm(axis)
    ang = np.radians(rng.uniform(0, max_deg))
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K


_AXES = {"z": [0, 1, 2], "x": [1, 2, 0]}  # slicing axis last, right-handed


@functools.lru_cache(maxsize=8)
def _samples(source: str, family: str, sampling: str, axis: str, seed: int):
    """A stack's 3D points and mesh in the slicing frame, |n·axis| per point, noise, h.

    Cached: the two slab counts of one stack share their samples. Callers must not
    change the arrays.
    """
    import trimesh

    src = next(s for s in MESH_FAMILIES[family] if s.name == source)
    mesh = src.load()
    rng = _rng(family, source, sampling, axis, seed)
    Rm = _tilt(rng, 5.0) if src.tilt else np.eye(3)
    perm = _AXES[axis]

    def frame(v):
        return (np.asarray(v)[:, perm]) @ Rm.T

    if sampling == "vertices":
        if src.name.startswith(("frog", "channels")):
            fine = mesh  # marching cubes: a scanner-like vertex density already
        else:
            v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=H)
            fine = trimesh.Trimesh(v, f, process=False)
        pts = np.asarray(fine.vertices)
        nrm = np.asarray(fine.vertex_normals)
        noise = 0.0
        e = fine.edges_unique_length
        h = float(np.median(e))
    else:
        n = round(mesh.area / H**2)
        pts, fidx = trimesh.sample.sample_surface(mesh, n, seed=int(rng.integers(2**31)))
        nrm = np.asarray(mesh.face_normals)[fidx]
        noise = SURFACE_NOISE * H
        pts = np.asarray(pts) + nrm * rng.uniform(-noise, noise, (n, 1))
        h = H
    P = frame(pts)
    N = frame(nrm)
    return P, frame(mesh.vertices), np.asarray(mesh.faces), np.abs(N[:, 2]), noise, h


def mesh_stack(
    family: str,
    source: str,
    sampling: str,
    axis: str,
    seed: int,
    *,
    slabs: int,
    skipped: Counter | None = None,
) -> list[Case]:
    """The slabs of one mesh, sampled one way, cut along one axis (one stack).

    Parameters
    ----------
    family : str
        A key of :data:`MESH_FAMILIES`.
    source : str
        The name of one of its meshes.
    sampling : {"vertices", "surface"}
    axis : {"z", "x"}
    seed : int
    slabs : int
    skipped : Counter, optional
        Where to count the skipped slabs by reason (default :data:`SKIPPED`).

    Returns
    -------
    list of Case
        The kept slabs, indexed within the stack.
    """
    skip = SKIPPED if skipped is None else skipped
    P, V, F, nz, noise, h = _samples(source, family, sampling, axis, seed)
    rng = _rng(family, source, sampling, axis, seed, "slabs", slabs)
    t = rng.uniform(1.0, 2.0) * h
    lo, hi = V[:, 2].min(), V[:, 2].max()
    zs = lo + (hi - lo) * (np.arange(slabs) + rng.uniform(0.0, 1.0)) / slabs
    order = np.argsort(P[:, 2], kind="stable")
    zsorted = P[order, 2]
    out = []
    for k, z in enumerate(zs):
        rings = section_rings(V, F, z)
        if rings == "vertex on plane":
            z += 1e-7 * (hi - lo)
            rings = section_rings(V, F, z)
        if isinstance(rings, str):
            skip[f"{family}: section {rings}"] += 1
            continue
        rings = [r for r in rings if len(r) >= 3]
        i0, i1 = np.searchsorted(zsorted, [z - t / 2, z + t / 2])
        idx = np.sort(order[i0:i1])
        if not rings or len(idx) < MIN_POINTS:
            skip[f"{family}: empty or < {MIN_POINTS} points"] += 1
            continue
        if np.mean(nz[idx] > PARALLEL_COS) > PARALLEL_SHARE:
            skip[f"{family}: surface in the cutting plane"] += 1
            continue
        import shapely

        lr = [shapely.LinearRing(r) for r in rings]
        if not all(r.is_simple for r in lr) or any(
            lr[i].intersects(lr[j]) for i in range(len(lr)) for j in range(i)
        ):
            skip[f"{family}: section rings cross"] += 1
            continue
        pts = P[idx[rng.permutation(len(idx))], :2]  # unorganised, as a scanner gives
        meta = {
            "source": source,
            "sampling": sampling,
            "axis": axis,
            "slab": k,
            "z": round(float(z), 4),
            "thickness": round(float(t), 4),
            "h": round(h, 4),
        }
        out.append(_case(pts, rings, noise, family, seed, len(out), meta))
    return out


def stacks(family: str, seed: int, quick: bool = False) -> list[tuple]:
    """The stacks of a mesh family for one seed: (family, source, sampling, axis, seed, slabs)."""
    axes = ["z"] if quick else ["z", "x"]
    slabs = 30 if quick else 40
    return [
        (family, src.name, sampling, axis, seed, slabs)
        for src in MESH_FAMILIES[family]
        for sampling in ("vertices", "surface")
        for axis in axes
    ]


def _mesh_family(family: str) -> Callable[..., list[Case]]:
    def gen(seed: int, quick: bool = False) -> list[Case]:
        out = []
        for fam, src, sampling, axis, sd, n in stacks(family, seed, quick):
            out += mesh_stack(fam, src, sampling, axis, sd, slabs=n)
        return out

    gen.__name__ = family
    gen.__doc__ = f"Slabs of the {family} meshes (both samplings; z, and x in full mode)."
    return gen


FAMILIES_2D: dict[str, Callable[..., list[Case]]] = {
    "gaps": gaps,
    "density3": density3,
    "density10": density10,
    "corners": corners,
    "slots": slots,
    "tight_loops": tight_loops,
    "tiny": tiny,
    "nested": nested,
}
FAMILIES_MESH: dict[str, Callable[..., list[Case]]] = {f: _mesh_family(f) for f in MESH_FAMILIES}
FAMILIES: dict[str, Callable[..., list[Case]]] = {**FAMILIES_2D, **FAMILIES_MESH}


def tasks(
    families: list[str] | None = None,
    *,
    seeds: list[int],
    mesh_seeds: list[int] | None = None,
    quick: bool = False,
) -> list[tuple]:
    """Independent pieces of the corpus, in order: (family, seed) or a stack tuple.

    :func:`generate` turns each into its cases; a pool can build them in parallel.
    """
    out: list[tuple] = []
    for name in families or list(FAMILIES):
        if name not in FAMILIES:
            raise ValueError(f"unknown family {name!r}; choose from {', '.join(FAMILIES)}")
        if name in FAMILIES_MESH:
            for seed in seeds if mesh_seeds is None else mesh_seeds:
                out += stacks(name, seed, quick)
        else:
            out += [(name, seed, quick) for seed in seeds]
    return out


def generate(task: tuple, skipped: Counter | None = None) -> list[Case]:
    """The cases of one task of :func:`tasks`."""
    if len(task) == 3:
        name, seed, quick = task
        return FAMILIES_2D[name](seed, quick)
    family, source, sampling, axis, seed, slabs = task
    return mesh_stack(family, source, sampling, axis, seed, slabs=slabs, skipped=skipped)


def corpus(
    families: list[str] | None = None,
    *,
    seeds: list[int],
    mesh_seeds: list[int] | None = None,
    quick: bool = False,
) -> list[Case]:
    """All cases of some families for some seeds (mesh families: ``mesh_seeds``)."""
    out = []
    for task in tasks(families, seeds=seeds, mesh_seeds=mesh_seeds, quick=quick):
        out += generate(task)
    return out

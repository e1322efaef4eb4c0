import numpy as np
import pytest

from ellipca_cli import params
from ellipca_cli.contour import Contour
from ellipca_cli.geometry import even_odd_region


@pytest.fixture(autouse=True)
def strict_mode():
    """Every test runs with the expensive invariant checks on."""
    params.set_strict(True)
    yield
    params.set_strict(False)


def synthetic_pelvis(tmp_path_factory, slices, name="stack"):
    """A small synthetic Pelvis-like stack (noise 1 δn, seed 3, no mesh) in a fresh folder."""
    from ellipca_cli.synth import write_synthetic_stack

    d = tmp_path_factory.mktemp(name) / "pelvis"
    write_synthetic_stack("pelvis", d, slices=slices, noise=1.0, seed=3, with_mesh=False)
    return d


def ring(cx=0.0, cy=0.0, r=10.0, n=200, ccw=True):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    p = np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])
    return p if ccw else p[::-1].copy()


def noisy_ring(rng, r=60.0, noise=1.0, cx=0.0, cy=0.0):
    n = int(2 * np.pi * r)
    t = (np.arange(n) + rng.uniform(-0.25, 0.25, n)) * 2 * np.pi / n
    nr = np.column_stack([np.cos(t), np.sin(t)])
    return np.array([cx, cy]) + nr * (r + rng.uniform(-noise, noise, (n, 1)))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def contour_ring():
    return Contour(ring(), closed=True)


# ---------------------------------------------------------------- meshes: independent checks


def closed_region(curves):
    """The even-odd region of (points, closed) curves, every one of them closed."""
    assert all(c for _, c in curves), "every curve is closed"
    return even_odd_region([p for p, _ in curves])


def self_intersecting_faces(mesh):
    """Faces of ``mesh`` that intersect another face other than along a shared edge.

    The trusted checker: CGAL's exact-predicate self-intersection detection through
    libigl (``igl.copyleft.cgal.remesh_self_intersections`` with ``detect_only``). It
    reports crossing faces, coplanar overlaps (caps and corridors lie in the slice
    planes) and faces touching at a point that is not a shared vertex; MeshLab's
    per-face test (pymeshlab) misses the last two, see test_checker_finds_*.
    """
    from igl.copyleft.cgal import remesh_self_intersections

    V = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    _, _, pairs, _, _ = remesh_self_intersections(V, F, detect_only=True)
    return np.unique(pairs)


def section_region(mesh, z):
    """The even-odd region of the mesh's section by the plane at height z."""
    import trimesh

    # only the faces reaching the plane (sectioning the whole mesh per plane is slow)
    zs = mesh.vertices[mesh.faces, 2]
    near = (zs.min(axis=1) <= z) & (zs.max(axis=1) >= z)
    part = trimesh.Trimesh(mesh.vertices, mesh.faces[near], process=False)
    sec = part.section(plane_origin=[0, 0, z], plane_normal=[0, 0, 1])
    if sec is None:
        return even_odd_region([])
    return even_odd_region([d[:, :2] for d in sec.discrete])


def iou(a, b):
    union = a.union(b).area
    return a.intersection(b).area / union if union > 0 else 1.0


def reslice_ious(mesh, contours, z):
    """Per input plane, the IoU of the plane's even-odd region with the mesh's sections.

    The mesh is cut a hair (10⁻⁴ of the spacing) below and above each plane: at the plane
    itself the caps lie in it and the section is degenerate, and much closer to it
    trimesh merges the section's points of faces meeting at a vertex into false loops.
    Returns the smaller of the two IoUs per plane.
    """
    dz = float(np.min(np.diff(z))) if len(z) > 1 else 1.0
    out = []
    for cs, zk in zip(contours, z, strict=True):
        want = even_odd_region([c.points for c in cs if c.closed])
        got = [section_region(mesh, zk + s * 1e-4 * dz) for s in (-1, 1)]
        out.append(min(iou(want, g) for g in got))
    return np.array(out)


# ---------------------------------------------------------------- hard stacks


def _region_contours(geom, seg=1.0):
    out = []
    for g in getattr(geom, "geoms", [geom]):
        if g.is_empty or g.geom_type != "Polygon":
            continue
        for r in [g.exterior, *g.interiors]:
            p = np.asarray(r.segmentize(seg).coords)[:-1]
            if len(p) >= 3:
                out.append(Contour(np.ascontiguousarray(p), closed=True))
    return out


def _disk(x, y, r):
    import shapely

    return shapely.Point(x, y).buffer(r, quad_segs=32)


def hollow_sphere_stack():
    """A sphere of radius 20 with a spherical cavity of radius 10: rings nested 2 deep."""
    z = np.linspace(-20, 20, 22)[1:-1]
    cs = []
    for zk in z:
        cur = [Contour(ring(0, 0, np.sqrt(400 - zk * zk), 120), closed=True)]
        if abs(zk) < 10:
            cur.append(Contour(ring(0, 0, np.sqrt(100 - zk * zk), 120, ccw=False), closed=True))
        cs.append(cur)
    return cs, z


def blobs_stack(slices=14, seed=0):
    """Many contours per plane: 16 drifting disks whose union merges and splits them."""
    import shapely

    rng = np.random.default_rng(seed)
    n = 16
    c0 = rng.uniform(-40, 40, (n, 2))
    v = rng.uniform(-1.5, 1.5, (n, 2))
    r0 = rng.uniform(4, 9, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    z = np.arange(slices, dtype=float) * 2
    cs = []
    for k in range(slices):
        r = r0 * np.sin(np.pi * (k + 0.5) / slices) + 3 * np.sin(ph + k * 0.5)
        g = shapely.union_all([_disk(*(c0[i] + v[i] * k), r[i]) for i in range(n) if r[i] > 1])
        cs.append(_region_contours(g))
    return cs, z


def nested_stack(slices=16):
    """Rings nested 4 deep (outer, hole, island, hole in the island), off-centre, growing
    and shrinking so each level appears and vanishes on its own slice."""
    z = np.arange(slices, dtype=float) * 2
    cs = []
    for k in range(slices):
        s = np.sin(np.pi * (k + 0.5) / slices)
        radii = [30 * s, 22 * s - 2, 14 * s - 4, 7 * s - 3]
        cx = np.array([0.4 * k, 0.2 * k])
        g = _disk(*cx, radii[0])
        for i, ri in enumerate(radii[1:], 1):
            if ri > 1.5:
                d = _disk(*(cx + np.array([0.3 * i * np.sin(k), 0.3 * i])), ri)
                g = g.difference(d) if i % 2 else g.union(d)
        cs.append(_region_contours(g))
    return cs, z


def branching_stack(slices=9):
    """One section splitting into three drifting legs and merging again (1→3→1)."""
    import shapely

    z = np.arange(slices, dtype=float) * 2
    cs = []
    for k in range(slices):
        if k < 3 or k >= slices - 2:
            g = _disk(0.5 * k, 0, 28 - abs(k - 4))
        else:
            g = shapely.union_all(
                [_disk(x + 0.5 * k, 0.3 * k * np.sign(x), 7 + 0.3 * k) for x in (-17, 0, 17)]
            )
        cs.append(_region_contours(g))
    return cs, z

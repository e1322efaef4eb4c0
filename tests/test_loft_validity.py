"""Every lofted mesh is valid (issue 13): no self-intersections by an independent checker,
watertight and consistently wound, and its sections at the input planes give back the
planes' even-odd regions.

The checker is CGAL's exact self-intersection test through libigl (conftest.py); it is
first shown to find the kinds of intersection a loft can make: faces crossing, coplanar
faces overlapping (caps and corridors lie in the slice planes), and a vertex touching a
face it does not share an edge with.
"""

import io
from pathlib import Path

import numpy as np
import pytest
import trimesh

from ellipca_cli.contour import Contour, nest
from ellipca_cli.geometry import even_odd_region
from ellipca_cli.io import read_contours_dir
from ellipca_cli.loft import loft, mesh_summary
from ellipca_cli.params import strict_scope
from ellipca_cli.synth import spheres_stack, torus_stack

from .conftest import (
    blobs_stack,
    branching_stack,
    hollow_sphere_stack,
    iou,
    nested_stack,
    reslice_ious,
    ring,
    section_region,
    self_intersecting_faces,
)

ROOT = Path(__file__).resolve().parent.parent


# ---------------------------------------------------------------- the checker itself


def test_checker_finds_crossing_faces():
    a = trimesh.creation.icosphere(subdivisions=2)
    b = trimesh.creation.icosphere(subdivisions=2)
    b.vertices += [0.5, 0.0, 0.0]
    assert len(self_intersecting_faces(a)) == 0
    both = trimesh.util.concatenate([a, b])
    bad = self_intersecting_faces(both)
    # faces of both spheres, along the circle where they cross
    assert (bad < len(a.faces)).any() and (bad >= len(a.faces)).any()


def test_checker_finds_a_cap_overlapping_a_coplanar_face():
    # a closed box whose top is covered a second time by a smaller square in its plane
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    top = box.bounds[1, 2]
    V = np.array([[-0.5, -0.5, top], [0.5, -0.5, top], [0.5, 0.5, top], [-0.5, 0.5, top]])
    n = len(box.vertices)
    F = np.array([[n, n + 1, n + 2], [n, n + 2, n + 3]])
    m = trimesh.Trimesh(np.vstack([box.vertices, V]), np.vstack([box.faces, F]), process=False)
    bad = self_intersecting_faces(m)
    assert {n_face for n_face in (len(box.faces), len(box.faces) + 1)} <= set(bad.tolist())


def test_checker_finds_a_vertex_touching_a_face():
    # two triangles that only touch: a vertex of one lies on an edge of the other
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [1, 0, 0], [1, -1, 1], [1, -1, -1.0]])
    m = trimesh.Trimesh(V, np.array([[0, 1, 2], [3, 4, 5]]), process=False)
    assert sorted(self_intersecting_faces(m).tolist()) == [0, 1]
    # sharing an edge, as neighbours do, is not an intersection
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [2, 2, 0.0]])
    m = trimesh.Trimesh(V, np.array([[0, 1, 2], [1, 3, 2]]), process=False)
    assert len(self_intersecting_faces(m)) == 0


# ---------------------------------------------------------------- the stacks


def _one_three_one():
    big = [Contour(ring(0, 0, 30, 150), closed=True)]
    three = [Contour(ring(x, 0, 8, 60), closed=True) for x in (-18, 0, 18)]
    return [big, big, three, three, three, big, big], np.arange(7, dtype=float)


def _truth(name):
    cs, z, _ = read_contours_dir(ROOT / "sample_data" / name / "truth")
    return cs, z


STACKS = {
    "torus": lambda: torus_stack(20, n=120),
    "two spheres": lambda: spheres_stack(20, n=300),
    "hollow sphere": hollow_sphere_stack,
    "1-3-1 aligned": _one_three_one,
    "1-3-1 drifting": branching_stack,
    "nested 4 deep": nested_stack,
    "blobs seed 0": lambda: blobs_stack(seed=0),
    "blobs seed 1": lambda: blobs_stack(seed=1),
    "blobs seed 2": lambda: blobs_stack(seed=2),
    "hand truth": lambda: _truth("hand"),
    "pelvis truth": lambda: _truth("pelvis"),
    "skull truth": lambda: _truth("skull"),
}


@pytest.fixture(scope="module")
def stacks():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = STACKS[name]()
        return cache[name]

    return get


def assert_valid(mesh):
    s = mesh_summary(mesh)
    assert s["watertight"] and s["winding_consistent"] and s["volume"] > 0, s
    assert mesh.area_faces.min() > 0
    bad = self_intersecting_faces(mesh)
    assert len(bad) == 0, f"{len(bad)} self-intersecting faces"


@pytest.mark.parametrize("caps", ["dome", "flat"])
@pytest.mark.parametrize("name", sorted(STACKS))
def test_tiled_mesh_is_free_of_self_intersections(stacks, name, caps):
    cs, z = stacks(name)
    assert_valid(loft(cs, z, caps=caps).mesh)


@pytest.mark.parametrize("name", sorted(STACKS))
def test_sections_at_the_input_planes_give_back_their_regions(stacks, name):
    # dome caps (the default): just above and just below every plane, caps included
    cs, z = stacks(name)
    ious = reslice_ious(loft(cs, z).mesh, cs, z)
    assert ious.min() >= 0.999, f"plane {int(np.argmin(ious))}: IoU {ious.min():.4f}"


def flat_reslice_ious(mesh, contours, z):
    """Per input plane, the IoU of its even-odd region with a flat-capped mesh's section.

    At a capped plane the flat caps lie in the plane itself, where the section is
    degenerate; the section there is taken a hair (1e-4 of the spacing) inside the stack,
    on the side where the plane's contours go on: above the first plane, below the last,
    and at an inner plane the better of the two sides (a plane whose contours all go on
    both ways gives its region on both, see reslice_ious; one where some contours end,
    on the side where they come from).
    """
    dz = float(np.min(np.diff(z)))
    out = []
    for k, (cs, zk) in enumerate(zip(contours, z, strict=True)):
        want = even_odd_region([c.points for c in cs if c.closed])
        sides = (1,) if k == 0 else (-1,) if k == len(z) - 1 else (-1, 1)
        out.append(max(iou(want, section_region(mesh, zk + s * 1e-4 * dz)) for s in sides))
    return np.array(out)


@pytest.mark.parametrize("name", sorted(STACKS))
def test_flat_caps_give_back_every_plane_capped_ends_included(stacks, name):
    cs, z = stacks(name)
    ious = flat_reslice_ious(loft(cs, z, caps="flat").mesh, cs, z)
    assert ious.min() >= 0.999, f"plane {int(np.argmin(ious))}: IoU {ious.min():.4f}"


def test_flat_caps_give_back_the_regions_where_the_stack_goes_on():
    # with flat caps a plane's region is the section on the side where its contours go
    # on; every plane of a torus but the two ends has contours going on on both sides
    cs, z = torus_stack(20, n=120)
    ious = reslice_ious(loft(cs, z, caps="flat").mesh, cs, z)
    assert ious[1:-1].min() >= 0.999


def test_a_ring_on_one_slice_only_is_a_flat_slab():
    # regression (issue 13): with flat caps, a ring with no partner on either side got a
    # top and a bottom cap that cancelled (no thickness: absent from the mesh, its
    # plane's section empty). It is now a slab a quarter spacing each way
    cs, z = nested_stack()
    mesh = loft(cs, z, caps="flat").mesh
    assert_valid(mesh)
    p = cs[0][0].points
    lo, hi = mesh.vertices[:, 2].min(), mesh.vertices[:, 2].max()
    assert np.isclose(lo, z[0] - 0.25 * (z[1] - z[0]))
    assert np.isclose(hi, z[-1] + 0.25 * (z[-1] - z[-2]))
    for zz in (z[0] - 0.2, z[0] + 0.2):
        assert iou(even_odd_region([p]), section_region(mesh, zz)) >= 0.999


def test_blobs_seed_4_regression():
    # regression (issue 13): a composite of a peanut and a small ring tiled against one
    # contour with a narrow crack folded whatever the tiling from the centred start (153
    # self-intersecting faces), and a cusped hole between three disks, capped on both
    # sides, lost both domes and vanished (re-slicing IoU 0.9977)
    cs, z = blobs_stack(seed=4)
    assert_valid(loft(cs, z, caps="flat").mesh)
    mesh = loft(cs, z).mesh
    assert_valid(mesh)
    ious = reslice_ious(mesh, cs, z)
    assert ious.min() >= 0.999, f"plane {int(np.argmin(ious))}: IoU {ious.min():.4f}"


@pytest.mark.parametrize(
    "seed",
    [
        # a branching band folded only between 0.21 and 0.25 of its height (4 faces)
        16,
        # a dome's last levels, near the region's medial axis, folded (10 faces)
        18,
        # a band against a branching's thin corridor folded close to its level (12 faces)
        24,
        # a contour whose lobe vanishes, joined to the rest by two thin necks, tiled to a
        # composite bridged at its closest vertices, away from the necks: folded whatever
        # the tiling (14 faces); the composite is now bridged inside the contour's region
        69,
    ],
)
def test_blobs_regressions(seed):
    cs, z = blobs_stack(seed=seed)
    assert_valid(loft(cs, z).mesh)


@pytest.mark.parametrize("seed", [8, 43])
def test_a_dome_never_meets_a_neighbouring_tube(seed):
    # regression (issue 13): a dome rising into its slab met the band of a neighbouring
    # tube leaning over its region (seed 8: 25 faces, seed 43: 34 faces); the dome now
    # keeps below the first sampled section of that tube over the region
    cs, z = blobs_stack(seed=seed)
    mesh = loft(cs, z).mesh
    assert_valid(mesh)
    ious = reslice_ious(mesh, cs, z)
    assert ious.min() >= 0.999


# regression (issue 13): a band from a contour to a branching composite fanned a thin
# spike of the contour (its two edges turning back by almost 180 degrees) to edges of the
# composite turning back: folded at every height whatever the start (5 and 4 faces; seed
# 28 had 26 before the guided bridges). Fans that fold next to a loop are now avoided by
# the shortest tiling, and a fold left is retiled in a window of steps around it
@pytest.mark.parametrize("seed", [28, 70])
def test_a_branching_band_that_folds_at_a_cusp(seed):
    cs, z = blobs_stack(seed=seed)
    assert_valid(loft(cs, z, caps="flat").mesh)


def as_written(mesh):
    """The mesh as ``ellipca`` writes it and reads it back: STL, float32 vertices."""
    return trimesh.load(io.BytesIO(mesh.export(file_type="stl")), file_type="stl")


def _box(cx, cy, w, h, angle, step=2.5):
    import shapely
    from shapely import affinity

    g = affinity.rotate(shapely.box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2), angle)
    return Contour(
        np.ascontiguousarray(np.asarray(g.exterior.segmentize(step).coords)[:-1]), closed=True
    )


@pytest.mark.parametrize("caps", ["dome", "flat"])
@pytest.mark.parametrize("angle", [17.0, 30.0, 45.0, 61.0])
def test_caps_over_straight_runs_stay_valid_as_written(caps, angle):
    # regression (issue 13, pelvis reconstruction: 14 self-intersecting faces in its STL):
    # ring vertices resampled along a straight edge (a dome level's offset, a box) lie on
    # it to 1e-16; earcut clipped ears of no height through them, wound by the sign of
    # rounding noise (these boxes: winding inconsistent in 4 of 8 meshes) and, once
    # rounded to float32 in the STL, lying on their long edge (5 faces in 2 more); the
    # slivers' long edges are now flipped
    z = np.arange(6, dtype=float) * 1.2
    cs = [
        [
            _box(0.3 * k, 0.0, 30 - abs(k - 2.5), 12, angle),
            _box(40.0, 0.2 * k, 16, 30, angle + 10),
        ]
        for k in range(6)
    ]
    mesh = loft(cs, z, caps=caps).mesh
    assert_valid(mesh)
    assert_valid(as_written(mesh))
    ious = (reslice_ious if caps == "dome" else flat_reslice_ious)(mesh, cs, z)
    assert ious.min() >= 0.999


@pytest.mark.parametrize("caps", ["dome", "flat"])
@pytest.mark.parametrize(
    "name", ["torus", "two spheres", "nested 4 deep", "1-3-1 drifting", "blobs seed 0"]
)
def test_sdf_mesh_is_free_of_self_intersections(stacks, name, caps):
    cs, z = stacks(name)
    assert_valid(loft(cs, z, method="sdf", caps=caps, sdf_resolution=96).mesh)


@pytest.mark.parametrize("name", ["hand truth", "pelvis truth", "skull truth"])
def test_sdf_mesh_of_the_truths_is_free_of_self_intersections(stacks, name):
    cs, z = stacks(name)
    assert_valid(loft(cs, z, method="sdf", sdf_resolution=96).mesh)


def _saved_slices(name):
    """A stack of closed contours saved as tests/data/NAME (``z``, and ``sKK_J`` rings)."""
    data = np.load(Path(__file__).parent / "data" / name)
    z = data["z"]
    cs = [
        nest([data[k] for k in sorted(data.files) if k.startswith(f"s{i:02d}_")])
        for i in range(len(z))
    ]
    return cs, z


def _ant_slices():
    # the closed contours of a reconstruction of pyvista's ant, 16 slices along z
    # (surface samples; bench/cloud_roundtrip.py), as the run lofted them
    return _saved_slices("ant_dome_slices.npz")


def test_domes_over_reconstructed_ant_slices_close():
    # regression (issue 13): the run's mesh of this reconstruction was not watertight
    # (BENCHMARKS §9, ant surface z): 6 boundary edges in the domes over slice 6, whose
    # last level, a crescent thinner than the levels' spacing, crossed itself once
    # resampled, and earcut left a triangle out of its cap
    cs, z = _ant_slices()
    for caps in ("dome", "flat"):
        mesh = loft(cs, z, caps=caps).mesh
        assert mesh.is_watertight, caps
        assert len(self_intersecting_faces(mesh)) == 0, caps


def test_domes_over_three_reconstructed_ant_slices_close():
    # regression (issue 13): slices 4-6 alone (1, 3 and 2 contours) left the mesh open,
    # by the same crossing level
    cs, z = _ant_slices()
    with strict_scope(True):
        mesh = loft(cs[4:7], z[4:7], caps="dome").mesh
    assert mesh.is_watertight


def _islands(seed):
    # contours that overlap nothing in the planes beside them, each capped on both sides
    # (the worst case of bench/loft_caps.py): unions of a few disks, every other plane
    # half a pitch over
    import shapely

    rng = np.random.default_rng(seed)
    cs = []
    for k in range(4):
        row = []
        for i in range(3):
            c = np.array([60.0 * i + 30.0 * (k % 2), 30.0 * (k % 2)])
            disks = [
                shapely.Point(c + rng.uniform(-6, 6, 2)).buffer(rng.uniform(3, 8)) for _ in range(3)
            ]
            g = shapely.union_all(disks)
            if g.geom_type != "Polygon" or len(g.interiors):
                g = shapely.Point(c).buffer(8.0)
            p = np.asarray(g.exterior.segmentize(0.8).coords)[:-1]
            row.append(Contour(np.ascontiguousarray(p), closed=True))
        cs.append(row)
    return cs, np.arange(4, dtype=float) * 2.0


@pytest.mark.parametrize("seed", range(4))
def test_domes_over_islands_capped_on_both_sides(seed):
    # a ring without partners gets a dome up and a dome down on the same levels (offset
    # once, each band tiled once and mirrored)
    cs, z = _islands(seed)
    mesh = loft(cs, z).mesh
    assert_valid(mesh)
    assert mesh_summary(mesh)["bodies"] == sum(len(row) for row in cs)
    ious = reslice_ious(mesh, cs, z)
    assert ious.min() >= 0.999, f"plane {int(np.argmin(ious))}: IoU {ious.min():.4f}"


def _pelvis_split_edge_slices():
    # the contours of a 6-slice reconstructed pelvis stack (z = -9 ... 9), as the run
    # lofted them: slice 0 has an outer ring of 78 vertices and two holes of 42 and 46
    return _saved_slices("pelvis_split_edge_caps.npz")


@pytest.mark.parametrize("caps", ["flat", "dome", "dome fallen back to flat"])
def test_caps_over_two_split_edges_in_a_row_close(monkeypatch, caps):
    # regression (issue 13): the flat cap over slice 0 left 2 boundary edges on the outer
    # ring. Two long edges in a row there are split at their midpoints (the loft's
    # _split_long_edges), earcut skips both midpoints and clips one ear over the three
    # ends, and _restore_collinear fanned that one triangle twice, once per skipped run,
    # from the far end of each: the fans overlapped and the triangle's other ring edge
    # was left open. The dome that falls back to flat caps the same way.
    import shapely

    cs, z = _pelvis_split_edge_slices()
    if caps == "dome fallen back to flat":

        def no_inradius(*args, **kwargs):
            raise shapely.errors.GEOSException("inradius disabled by the test")

        monkeypatch.setattr(shapely, "maximum_inscribed_circle", no_inradius)
        caps = "dome"
    with strict_scope(True):
        res = loft(cs, z, caps=caps)
    assert_valid(res.mesh)
    ious = (flat_reslice_ious if caps == "flat" or res.cap_fallbacks else reslice_ious)(
        res.mesh, cs, z
    )
    assert ious.min() >= 0.999, f"plane {int(np.argmin(ious))}: IoU {ious.min():.4f}"

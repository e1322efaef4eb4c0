from pathlib import Path

import numpy as np
import pytest

from ellipca_cli.contour import Contour
from ellipca_cli.errors import InputError
from ellipca_cli.io import read_contours_csv
from ellipca_cli.loft import loft, mesh_summary
from ellipca_cli.metrics import curve_hausdorff
from ellipca_cli.synth import spheres_stack, torus_stack

from .conftest import (
    hollow_sphere_stack,
    ring,
    self_intersecting_faces,
)


def check_mesh(mesh, *, bodies, euler):
    s = mesh_summary(mesh)
    assert s["watertight"] and s["winding_consistent"]
    assert s["volume"] > 0
    assert s["bodies"] == bodies and s["euler_number"] == euler
    assert mesh.area_faces.min() > 0  # no degenerate faces
    edges = np.sort(mesh.edges, axis=1)
    _, cnt = np.unique(edges, axis=0, return_counts=True)
    assert (cnt == 2).all()  # every edge shared by exactly two faces: no non-manifold edge
    bad = self_intersecting_faces(mesh)
    assert len(bad) == 0, f"{len(bad)} self-intersecting faces"
    return s


def slice_mesh(mesh, z):
    sec = mesh.section(plane_origin=[0, 0, z], plane_normal=[0, 0, 1])
    return [(d[:, :2], False) for d in sec.discrete] if sec is not None else []


@pytest.mark.parametrize("caps", ["dome", "flat"])
def test_torus_genus_one(caps):
    cs, z = torus_stack(20, n=120)
    s = check_mesh(loft(cs, z, caps=caps).mesh, bodies=1, euler=0)
    assert s["volume"] == pytest.approx(2 * np.pi**2 * 30 * 100, rel=0.05)


def test_dome_caps_reduce_volume_error():
    cs, z = torus_stack(10, n=120)
    true = 2 * np.pi**2 * 30 * 100
    flat = loft(cs, z, caps="flat").mesh.volume
    dome = loft(cs, z, caps="dome").mesh.volume
    assert abs(dome - true) < abs(flat - true)


def test_cutting_at_slices_gives_back_the_contours():
    cs, z = torus_stack(8, n=90)
    mesh = loft(cs, z).mesh
    ext = float(np.ptp(mesh.bounds, axis=0).max())
    for k in (1, 4, 6):
        got = slice_mesh(mesh, z[k])
        truth = [(c.points, True) for c in cs[k]]
        assert curve_hausdorff(got, truth, step=0.05) <= 1e-6 * ext + 0.05


def test_two_spheres_one_contour_splitting_into_two():
    cs, _z = spheres_stack(20, n=300)
    counts = [len(c) for c in cs]
    assert 1 in counts and 2 in counts
    res = loft(cs, _z)
    check_mesh(res.mesh, bodies=1, euler=2)
    assert sum(s["branchings"] for s in res.slabs) >= 2


def test_hollow_sphere_nested():
    cs, z = hollow_sphere_stack()
    s = check_mesh(loft(cs, z).mesh, bodies=1, euler=4)
    assert s["components"] == 2


def test_one_three_one_branching():
    z = np.arange(7, dtype=float)
    big = [Contour(ring(0, 0, 30, 150), closed=True)]
    three = [Contour(ring(x, 0, 8, 60), closed=True) for x in (-18, 0, 18)]
    cs = [big, big, three, three, three, big, big]
    res = loft(cs, z)
    check_mesh(res.mesh, bodies=1, euler=-2)  # genus 2: two tunnels between three legs


def test_appearing_and_vanishing_contours_are_capped():
    z = np.arange(5, dtype=float)
    a = Contour(ring(0, 0, 10, 80), closed=True)
    b = Contour(ring(40, 0, 5, 60), closed=True)
    cs = [[a], [a, b], [a, b], [a], [a]]
    check_mesh(loft(cs, z).mesh, bodies=2, euler=4)


def test_oblique_tube_needs_proximity():
    z = np.arange(6, dtype=float)
    cs = [[Contour(ring(12.0 * k, 0, 5, 60), closed=True)] for k in range(6)]
    apart = mesh_summary(loft(cs, z).mesh)
    assert apart["bodies"] == 6  # sections do not overlap: every peer breaks the tube
    check_mesh(loft(cs, z, proximity=True).mesh, bodies=1, euler=2)


def test_synthetic_truth_stacks():
    from ellipca_cli.io import read_contours_dir

    expect = {"hand": (1, 2), "pelvis": (1, -2), "skull": (1, 4)}
    for name, (bodies, euler) in expect.items():
        cs, z, _ = read_contours_dir(f"sample_data/{name}/truth")
        check_mesh(loft(cs, z).mesh, bodies=bodies, euler=euler)


def test_sdf_method_same_topology():
    cs, z = torus_stack(12, n=120)
    check_mesh(loft(cs, z, method="sdf", sdf_resolution=96).mesh, bodies=1, euler=0)
    cs2, zz = spheres_stack(20, n=200)
    check_mesh(loft(cs2, zz, method="sdf", sdf_resolution=96).mesh, bodies=1, euler=2)


def test_mesh_size_within_twice_the_contour_vertices():
    cs, z = torus_stack(20, n=200)
    nv = sum(len(c.points) for s in cs for c in s)
    mesh = loft(cs, z).mesh
    assert len(mesh.vertices) <= 2 * nv


def test_errors():
    with pytest.raises(InputError, match="strictly increasing"):
        loft([[Contour(ring(), closed=True)]] * 2, np.array([1.0, 1.0]))
    with pytest.raises(InputError, match="no closed contour"):
        loft([[]], np.array([0.0]))
    with pytest.raises(InputError, match="method must be one of 'tile', 'sdf'"):
        loft([[Contour(ring(), closed=True)]], np.array([0.0]), method="voxel")
    with pytest.raises(InputError, match=r"branch_offset must be in \(0, 0.5\), got 0.5"):
        loft([[Contour(ring(), closed=True)]], np.array([0.0]), branch_offset=0.5)


def test_dome_caps_keep_collinear_ring_vertices():
    # a reconstructed pelvis slice (outer contour with a deep notch, two holes): the
    # dome's offset ring has exactly collinear vertices, which earcut skips; the cap must
    # still use every ring edge, or the mesh has T-junctions and is not watertight
    cs, z = read_contours_csv(Path(__file__).parent / "data" / "notched_pelvis_slice.csv")
    for stack in ([cs], [cs, cs]):
        res = loft(stack, z + np.arange(len(stack)), caps="dome")
        s = mesh_summary(res.mesh)
        assert s["watertight"] and s["winding_consistent"], s
        assert s["bodies"] == 1 and s["euler_number"] == -2  # genus 2: the two holes
        assert len(self_intersecting_faces(res.mesh)) == 0


@pytest.mark.parametrize("runs", [2, 3])
def test_restore_collinear_cuts_a_triangle_spanning_several_runs_once(runs):
    # regression (issue 13): earcut skips a ring vertex on each of two (or three) edges of
    # one ear; the ear was fanned once per run from the original triangle, the fans
    # overlapped and its other ring edges stayed open (pelvis reconstruction, flat caps)
    from ellipca_cli.loft.caps import _restore_collinear

    # the ring a, v, b, w, c(, u) with v, w (and u) the midpoints of the triangle's edges
    P = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0], [2.0, 2.0], [0.0, 4.0], [0.0, 2.0]])
    P = P[: 5 if runs == 2 else 6]
    n = len(P)
    tri = _restore_collinear(np.array([[0, 2, 4]]), np.array([n]))
    a, b, c = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
    area2 = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    assert (area2 > 0).all(), "every triangle keeps the winding and is not degenerate"
    assert area2.sum() == pytest.approx(16.0), "the triangle is covered once"
    edges = {(int(x), int(y)) for t in tri for x, y in zip(t, np.roll(t, -1), strict=True)}
    assert len(edges) == 3 * len(tri), "no directed edge twice"
    ring = {(i, (i + 1) % n) for i in range(n)}
    inner = edges - ring
    assert ring <= edges and all((y, x) in inner for x, y in inner)


def test_one_slice_with_flat_caps_is_refused():
    c = Contour(ring(r=5.0, n=40), closed=True)
    with pytest.raises(InputError, match="flat caps encloses no volume"):
        loft([[c]], np.array([0.0]), caps="flat")
    mesh = loft([[c]], np.array([0.0]), caps="dome").mesh
    s = mesh_summary(mesh)
    assert s["watertight"] and s["volume"] > 0
    assert len(self_intersecting_faces(mesh)) == 0


def _nested_with_island():
    """An outer ring with a hole holding an island, and a second ring beside it."""
    return [
        Contour(ring(r=20.0, n=80), closed=True),
        Contour(ring(r=12.0, n=60), closed=True),
        Contour(ring(r=5.0, n=30), closed=True),
        Contour(ring(r=6.0, n=30) + np.array([35.0, 0.0]), closed=True),
    ]


@pytest.mark.parametrize("caps", ["flat", "dome"])
def test_an_island_in_a_hole_gets_its_own_cap(caps):
    cs = _nested_with_island()
    res = loft([cs, cs], np.array([0.0, 2.0]), caps=caps)
    s = mesh_summary(res.mesh)
    assert s["watertight"] and s["winding_consistent"], s
    # the ring with a hole (genus 1), the island and the ring beside it (spheres)
    assert s["bodies"] == 3 and s["euler_number"] == 0 + 2 + 2
    assert len(self_intersecting_faces(res.mesh)) == 0


def test_branching_never_bridges_rings_of_different_faces():
    # below: one contour overlapping the outer ring, the island in its hole and the ring
    # beside it; a corridor from the island to a ring outside would cross the hole
    box = np.array([[-25.0, -25.0], [45.0, -25.0], [45.0, 25.0], [-25.0, 25.0]])
    big = Contour(box, closed=True)
    res = loft([[big], _nested_with_island()], np.array([0.0, 2.0]))
    s = mesh_summary(res.mesh)
    assert s["watertight"] and s["winding_consistent"], s
    assert s["volume"] > 0
    assert len(self_intersecting_faces(res.mesh)) == 0


def test_slabs_tiled_through_a_map_give_the_same_mesh():
    from concurrent.futures import ThreadPoolExecutor

    stack, z = torus_stack(slices=12, n=80)
    a = loft(stack, z).mesh
    with ThreadPoolExecutor(2) as ex:
        b = loft(stack, z, map_fn=ex.map).mesh
    assert np.array_equal(a.faces, b.faces) and np.array_equal(a.vertices, b.vertices)


def test_dome_reach_follows_the_shrinking_section():
    # a torus sliced strictly inside ±r: its top lies one spacing above the last slice,
    # and the sections' half-width shrinks like the square root of the distance to it
    stack, z = torus_stack(slices=20, n=200)
    dz = float(np.diff(z).mean())
    top = loft(stack, z).mesh.vertices[:, 2]
    assert abs(top.max() - 10.0) < 0.1 * dz and abs(top.min() + 10.0) < 0.1 * dz
    # a section that does not shrink (a cylinder's) keeps half a spacing
    c = Contour(ring(r=10.0, n=100), closed=True)
    top = loft([[c]] * 5, np.arange(5.0)).mesh.vertices[:, 2]
    assert abs(top.max() - 4.5) < 0.02 and abs(top.min() + 0.5) < 0.02


def _geos_fails(*args, **kwargs):
    import shapely

    raise shapely.errors.GEOSException("TopologyException: side location conflict")


def test_a_dome_that_fails_in_geos_is_recorded_not_silent(monkeypatch):
    # issue 16: a GEOSException in a dome used to become a flat cap without a word
    import shapely

    c = Contour(ring(r=10.0, n=80), closed=True)
    z = np.arange(3.0)
    monkeypatch.setattr(shapely, "maximum_inscribed_circle", _geos_fails)
    res = loft([[c]] * 3, z, caps="dome")
    check_mesh(res.mesh, bodies=1, euler=2)
    assert res.mesh.vertices[:, 2].min() == 0.0 and res.mesh.vertices[:, 2].max() == 2.0
    got = sorted((f.slice, f.z, f.side) for f in res.cap_fallbacks)
    assert got == [(0, 0.0, "bottom"), (2, 2.0, "top")]
    assert all(
        "GEOSException" in f.reason and "side location" in f.reason for f in res.cap_fallbacks
    )
    # a region with a hole goes the other way (one dome at a time); same record
    hole = Contour(ring(r=4.0, n=40, ccw=False), closed=True)
    res = loft([[c, hole]] * 3, z, caps="dome")
    assert sorted(f.side for f in res.cap_fallbacks) == ["bottom", "top"]
    monkeypatch.undo()
    assert loft([[c]] * 3, z, caps="dome").cap_fallbacks == []


@pytest.mark.parametrize("method", ["tile", "sdf"])
def test_a_slice_without_a_closed_contour_is_reported_not_silent(method, caplog):
    # issue 14: a slice holding only an open contour was left out without a word, and the
    # tube came out as two bodies
    c = Contour(ring(r=10.0, n=80), closed=True)
    arc = Contour(ring(r=10.0, n=80)[:30], closed=False)
    stack = [[c], [c], [arc], [c], [c], []]
    z = np.arange(6.0)
    with caplog.at_level("WARNING", logger="ellipca_cli.loft"):
        res = loft(stack, z, method=method, sdf_resolution=32)
    assert [(d.slice, d.z) for d in res.dropped] == [(2, 2.0), (5, 5.0)]
    assert res.dropped[0].reason == "1 open contour, no closed one"
    assert res.dropped[1].reason == "no contour"
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert "slice 2 (z = 2) is not lofted: 1 open contour, no closed one" in warned
    assert "slice 5 (z = 5) is not lofted: no contour" in warned
    # a stack where every slice has its contours drops nothing
    assert loft([[c]] * 3, np.arange(3.0), method=method, sdf_resolution=32).dropped == ()


def test_limit_folds_flags_an_edge_turning_back_across_a_corner():
    from ellipca_cli.loft.tiling import _limit_folds

    # P: a square (counter-clockwise) with a thin spike whose tip, vertex 2, turns left
    # by 177 degrees
    P = np.array([[0, 0], [1, 0], [3, 0.05], [1, 0.1], [1, 1], [0, 1.0]])
    # Q's edges: back and up, back and down, then along +x
    Q = np.array([[0, 0], [-1, 0.2], [-2, 0.0]])
    bad = _limit_folds(P, Q)
    assert bad.shape == (6, 3)
    # fanned to the tip, an edge pointing back folds nothing when it turns the way the
    # tip does (left) and folds the band when it turns the other way
    assert not bad[2, 0] and bad[2, 1]
    # an edge along the way P goes folds nothing at a corner
    assert not bad[0, 2] and not bad[1, 2]

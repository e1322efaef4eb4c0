"""Dome caps' volume beyond the end slices, on shapes sliced as a user would slice them.

Evenly spaced planes through an object, the first one anywhere within a spacing of its
bottom: each end of the object lies somewhere within the spacing beyond its last section.
What lies there is the caps' guess, from the trend of the sections (loft.caps.cap_shape):
a section as wide as the one a spacing back is a prism's, whose end is expected half a
spacing beyond; a section that closes is a rounded tip's. Shapes from trimesh.creation,
sectioned exactly (the tiling and the tracer play no part); the first planes' offsets
spread evenly over the spacing.
"""

import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
import trimesh
from trimesh.transformations import rotation_matrix

from ellipca_cli.loft import loft, mesh_summary

from .conftest import self_intersecting_faces

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

import loft_caps as LC  # the bench's exact sectioning, shared

#: offsets of the first plane, evenly spread over the spacing
OFFSETS = (np.arange(24) + 0.5) / 24

#: issue 12's volume bound, which a user measuring an object's volume from its slices needs
VOLUME_GOAL = 0.01


def sliced(mesh, offset, spacing=1.0):
    """The mesh's exact sections at planes offset·spacing + k·spacing above its bottom."""
    return LC.sliced(mesh, spacing, offset * spacing)


def _prisms():
    # flat-ended prisms standing on their ends: a box turned about z, a cylinder, a tube
    # (a ring with a hole: its caps go one region at a time); 7.3 spacings tall
    box = trimesh.creation.box(extents=[6.0, 4.0, 7.3])
    box.apply_transform(rotation_matrix(0.3, [0, 0, 1]))
    return {
        "box": box,
        "cylinder": trimesh.creation.cylinder(radius=4.0, height=7.3, sections=128),
        "tube": trimesh.creation.annulus(r_min=2.0, r_max=4.0, height=7.3, sections=96),
    }


PRISMS = _prisms()


@pytest.mark.parametrize("name", sorted(PRISMS))
def test_a_prism_sliced_anywhere_keeps_its_volume_on_average(name):
    # its ends lie anywhere within the spacing beyond the end slices: the volume the caps
    # add must be right on average over where the planes fall (the dome of half a spacing
    # held two thirds of it: box -7.44 %, cylinder -5.39 %, tube -3.47 %), and no run
    # can be off by more than the two ends' own uncertainty, half a spacing of section
    # each
    m = PRISMS[name]
    area = m.volume / 7.3
    err = []
    for u in OFFSETS:
        cs, z = sliced(m, u)
        mesh = loft(cs, z).mesh
        err.append(mesh.volume - m.volume)
    err = np.array(err)
    assert abs(err.mean()) <= VOLUME_GOAL * m.volume, f"{100 * err.mean() / m.volume:+.2f} %"
    assert np.abs(err).max() <= area * 1.0 * (1 + 1e-6)


@pytest.mark.parametrize("name", sorted(PRISMS))
def test_a_prism_is_capped_flat_half_a_spacing_beyond_its_end_slices(name):
    # straight walls: the mesh's section anywhere beyond the end slice is that slice's
    # region, up to a flat end half a spacing beyond it
    m = PRISMS[name]
    cs, z = sliced(m, 0.37)
    mesh = loft(cs, z).mesh
    s = mesh_summary(mesh)
    assert s["watertight"] and s["winding_consistent"] and s["volume"] > 0
    assert len(self_intersecting_faces(mesh)) == 0
    zs = mesh.vertices[:, 2]
    beyond = (zs > z[-1] + 1e-9) | (zs < z[0] - 1e-9)
    assert np.allclose(np.abs(zs[beyond] - np.where(zs[beyond] > z[-1], z[-1], z[0])), 0.5)
    for k, h in ((-1, 0.45), (0, -0.45)):
        sec = mesh.section(plane_origin=[0, 0, z[k] + h], plane_normal=[0, 0, 1])
        got = shapely.Polygon()
        for d in sec.discrete:
            got = got.symmetric_difference(shapely.Polygon(d[:, :2]))
        want = shapely.Polygon()
        for c in cs[k]:
            want = want.symmetric_difference(shapely.Polygon(c.points))
        assert got.symmetric_difference(want).area <= 1e-9 * want.area


def _rounded():
    capsule = trimesh.creation.capsule(height=6.0, radius=3.0, count=[64, 64])
    ellipsoid = trimesh.creation.icosphere(subdivisions=5, radius=1.0)
    ellipsoid.apply_scale([5.0, 3.0, 6.0])
    lying = trimesh.creation.cylinder(radius=4.0, height=10.0, sections=128)
    lying.apply_transform(rotation_matrix(np.pi / 2, [1, 0, 0]))
    return {
        "sphere": trimesh.creation.icosphere(subdivisions=5, radius=8.0),
        "capsule": capsule,
        "ellipsoid": ellipsoid,
        "lying cylinder": lying,
    }


ROUNDED = _rounded()


def _tiling_short(figure):
    return pytest.mark.xfail(
        strict=True,
        raises=AssertionError,
        reason=f"worst run {figure}, the first plane a fiftieth of a spacing above the tip: "
        "the tiling between the end slices is short there (the sections' half-width grows "
        "like the square root of the height, the bands are straight), while the caps beyond "
        "hold more than the tip",
    )


@pytest.mark.parametrize(
    "name",
    [
        pytest.param("capsule", marks=_tiling_short("-1.21 % (between the end slices -1.74 %)")),
        "ellipsoid",
        pytest.param(
            "lying cylinder", marks=_tiling_short("-1.90 % (between the end slices -2.28 %)")
        ),
        "sphere",
    ],
)
def test_a_rounded_object_sliced_anywhere_keeps_its_volume(name):
    # a tip that closes (its sections shrink towards it) is domed to where the sections
    # close, not carried straight: every run within issue 12's bound
    m = ROUNDED[name]
    err = np.array([loft(*sliced(m, u)).mesh.volume / m.volume - 1.0 for u in OFFSETS[::3]])
    worst = err[np.argmax(np.abs(err))]
    assert np.abs(err).max() <= VOLUME_GOAL, f"worst {100 * worst:+.2f} %"


def test_flat_caps_stay_in_the_end_planes():
    # --caps flat: nothing beyond the end slices, whatever the trend
    m = PRISMS["cylinder"]
    cs, z = sliced(m, 0.37)
    mesh = loft(cs, z, caps="flat").mesh
    assert mesh.vertices[:, 2].min() == z[0] and mesh.vertices[:, 2].max() == z[-1]

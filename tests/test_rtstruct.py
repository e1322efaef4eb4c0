"""DICOM RTSTRUCT input: reading, grouping by plane, the CLI end to end (issue 13)."""

import sys

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from ellipca_cli.cli import main
from ellipca_cli.errors import EllipcaError, InputError
from ellipca_cli.loft import loft, mesh_summary
from ellipca_cli.rtstruct import list_rois, read_rtstruct
from ellipca_cli.synth import spheres_stack, torus_stack

from .conftest import reslice_ious, self_intersecting_faces

pydicom = pytest.importorskip("pydicom")
PYDICOM_RTSTRUCT = pydicom.data.get_testdata_file("rtstruct.dcm")


def write_rtstruct(path, structures):
    """An RTSTRUCT with one ROI per (name, contours per slice, z) in ``structures``."""
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.sequence import Sequence
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.481.3"
    meta.MediaStorageSOPInstanceUID = generate_uid(entropy_srcs=["ellipca-test"])
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = meta.MediaStorageSOPClassUID
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.Modality = "RTSTRUCT"
    ds.StructureSetLabel = "test"
    rois, roi_contours = [], []
    for number, (name, stack, z) in enumerate(structures, start=1):
        roi = Dataset()
        roi.ROINumber = number
        roi.ROIName = name
        rois.append(roi)
        items = []
        for cs, zk in zip(stack, z, strict=True):
            for c in cs:
                item = Dataset()
                item.ContourGeometricType = "CLOSED_PLANAR"
                item.NumberOfContourPoints = len(c.points)
                p = np.column_stack([c.points, np.full(len(c.points), zk)])
                item.ContourData = [f"{v:.4f}" for v in p.ravel()]
                items.append(item)
        rc = Dataset()
        rc.ReferencedROINumber = number
        rc.ContourSequence = Sequence(items)
        roi_contours.append(rc)
    ds.StructureSetROISequence = Sequence(rois)
    ds.ROIContourSequence = Sequence(roi_contours)
    ds.save_as(path, enforce_file_format=True)
    return path


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    # 3 mm planes, as clinical structures come: a torus (a hole on every plane, outer
    # ring and hole as two separate contours) and two spheres (one contour splitting)
    tor, zt = torus_stack(14, n=200)
    sph, zs = spheres_stack(12, n=200)
    path = tmp_path_factory.mktemp("rt") / "rtstruct.dcm"
    return write_rtstruct(
        path, [("TORUS", tor, 3.0 * np.arange(len(zt))), ("SPHERES", sph, 3.0 * np.arange(len(zs)))]
    )


def test_lists_the_structures_of_pydicoms_own_rtstruct():
    rois = list_rois(PYDICOM_RTSTRUCT)
    assert [(r.number, r.name) for r in rois] == [
        (1, "patient"),
        (2, "Isocenter 1"),
        (3, "Isocenter 2"),
    ]
    assert [(r.closed_contours, r.other_contours) for r in rois] == [(3, 0), (0, 1), (0, 1)]


def test_pydicoms_rtstruct_lofts_into_a_valid_mesh():
    cs, z = read_rtstruct(PYDICOM_RTSTRUCT, "patient")
    assert z.tolist() == [-200.0, -190.0, -180.0]
    assert [len(c) for c in cs] == [1, 1, 1]
    for caps in ("dome", "flat"):
        mesh = loft(cs, z, caps=caps).mesh
        s = mesh_summary(mesh)
        assert s["watertight"] and s["bodies"] == 1 and s["euler_number"] == 2
        assert len(self_intersecting_faces(mesh)) == 0
    assert reslice_ious(loft(cs, z).mesh, cs, z).min() >= 0.999


def test_built_rtstruct_round_trips_and_lofts(built):
    assert [r.name for r in list_rois(built)] == ["TORUS", "SPHERES"]
    cs, z = read_rtstruct(built, "TORUS")
    assert np.allclose(z, 3.0 * np.arange(14)) and all(len(c) == 2 for c in cs)
    mesh = loft(cs, z).mesh
    s = mesh_summary(mesh)
    assert s["watertight"] and s["bodies"] == 1 and s["euler_number"] == 0  # genus 1
    assert len(self_intersecting_faces(mesh)) == 0
    assert reslice_ious(mesh, cs, z).min() >= 0.999
    cs, z = read_rtstruct(built, "SPHERES")
    mesh = loft(cs, z).mesh
    s = mesh_summary(mesh)
    assert s["watertight"] and s["bodies"] == 1 and s["euler_number"] == 2
    assert len(self_intersecting_faces(mesh)) == 0
    assert reslice_ious(mesh, cs, z).min() >= 0.999


def test_contours_of_one_plane_written_with_slightly_different_z_are_grouped(tmp_path):
    tor, _ = torus_stack(4, n=60)
    # each plane's hole written 0.001 mm off its outer ring (writers round differently)
    stack = [[c] for cs in tor for c in cs]
    z = np.repeat(3.0 * np.arange(4), 2) + np.tile([0.0, 0.001], 4)
    path = write_rtstruct(tmp_path / "rt.dcm", [("T", stack, z)])
    cs, zz = read_rtstruct(path, "T")
    assert len(cs) == 4 and all(len(c) == 2 for c in cs)
    assert np.allclose(zz, 3.0 * np.arange(4) + 0.0005)


def test_errors_name_what_is_wrong(tmp_path, built):
    with pytest.raises(
        InputError, match=r"no ROI named 'LUNG'; valid ROI names: 'TORUS', 'SPHERES'"
    ):
        read_rtstruct(built, "LUNG")
    with pytest.raises(InputError, match=r"'Isocenter 1' has no closed planar contour .*POINT"):
        read_rtstruct(PYDICOM_RTSTRUCT, "Isocenter 1")
    ct = pydicom.data.get_testdata_file("CT_small.dcm")
    with pytest.raises(InputError, match=r"not a DICOM RTSTRUCT \(Modality 'CT'"):
        list_rois(ct)


def test_missing_extra_is_named(monkeypatch):
    monkeypatch.setitem(sys.modules, "pydicom", None)  # import pydicom now fails
    with pytest.raises(EllipcaError, match=r"pip install 'ellipca-cli\[dicom\]'"):
        list_rois(PYDICOM_RTSTRUCT)


# ---------------------------------------------------------------- the CLI


@pytest.fixture
def runner():
    return CliRunner()


def test_cli_lists_rois(runner):
    r = runner.invoke(main, ["loft", PYDICOM_RTSTRUCT, "--list-rois"])
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert lines[0] == "1\tpatient\t3 closed planar contours"
    assert lines[1].startswith("2\tIsocenter 1\t0 closed planar contours, 1 others")


def test_cli_lofts_an_roi(runner, tmp_path, built):
    out = tmp_path / "torus.stl"
    r = runner.invoke(main, ["loft", str(built), "--roi", "TORUS", "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "watertight=True" in r.output and "euler=0" in r.output
    mesh = trimesh.load(out, force="mesh")
    assert mesh.is_watertight and len(self_intersecting_faces(mesh)) == 0
    r = runner.invoke(main, ["loft", PYDICOM_RTSTRUCT, "--roi", "patient", "-o", str(out)])
    assert r.exit_code == 2 and "use --force" in r.output


def test_cli_bad_roi_exits_2_listing_valid_names(runner, tmp_path, built):
    r = runner.invoke(main, ["loft", str(built), "--roi", "BODY", "-o", str(tmp_path / "m.stl")])
    assert r.exit_code == 2
    assert "no ROI named 'BODY'; valid ROI names: 'TORUS', 'SPHERES'" in r.output
    assert not (tmp_path / "m.stl").exists()


def test_cli_usage_errors(runner, tmp_path):
    r = runner.invoke(main, ["loft", PYDICOM_RTSTRUCT, "-o", str(tmp_path / "m.stl")])
    assert r.exit_code == 2 and "needs --roi NAME" in r.output
    r = runner.invoke(main, ["loft", PYDICOM_RTSTRUCT, "--roi", "patient"])
    assert r.exit_code == 2 and "missing option '-o'" in r.output
    r = runner.invoke(main, ["loft", "sample_data/pelvis/truth", "--list-rois"])
    assert r.exit_code == 2 and "need a DICOM RTSTRUCT" in r.output


def test_cli_names_the_missing_extra(runner, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pydicom", None)
    r = runner.invoke(main, ["loft", PYDICOM_RTSTRUCT, "--list-rois"])
    assert r.exit_code == 1
    assert "ellipca-cli[dicom]" in r.output

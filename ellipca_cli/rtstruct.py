"""DICOM RTSTRUCT input: a structure's closed planar contours as a contour stack.

Reading needs pydicom, the optional extra ``ellipca-cli[dicom]``; without it the reader
raises an :class:`~ellipca_cli.errors.EllipcaError` that names the extra. The contours of
one ROI (a structure: BODY, a lung, ...) are grouped by plane, and each CLOSED_PLANAR
contour is taken as it is (its even-odd nesting is the loft's business). Contour points
are in patient coordinates (mm); the planes are axial, so each contour has one z.

This module reads files and belongs to the io layer (``io/`` in ../shared/GUIDE.md).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .contour import Contour
from .errors import EllipcaError, InputError

__all__ = ["RoiInfo", "list_rois", "read_rtstruct"]

log = logging.getLogger(__name__)

#: contours whose z differ by less than this fraction of the stack's median plane
#: spacing lie on one plane (RTSTRUCT writers round z differently from contour to
#: contour); a contour whose own points spread more than this in z is not planar
PLANE_TOLERANCE = 1e-3

MISSING_EXTRA = (
    "reading a DICOM RTSTRUCT needs pydicom, the optional extra 'ellipca-cli[dicom]': "
    "pip install 'ellipca-cli[dicom]'"
)


@dataclass(frozen=True)
class RoiInfo:
    """One structure of an RTSTRUCT.

    Attributes
    ----------
    number : int
        ROI Number.
    name : str
        ROI Name.
    closed_contours : int
        Its CLOSED_PLANAR contours (the ones a mesh is lofted from).
    other_contours : int
        Its contours of other types (POINT, OPEN_PLANAR, ...), which are ignored.
    """

    number: int
    name: str
    closed_contours: int
    other_contours: int


def _read(path: str | os.PathLike):
    try:
        import pydicom
        from pydicom.errors import InvalidDicomError
    except ImportError as err:
        raise EllipcaError(MISSING_EXTRA) from err
    p = Path(path)
    try:
        try:
            ds = pydicom.dcmread(p)
        except InvalidDicomError:
            # files written without the 128-byte preamble (pydicom's own rtstruct.dcm)
            ds = pydicom.dcmread(p, force=True)
    except OSError as err:
        raise InputError(f"{p}: cannot read: {err}") from err
    if ds.get("Modality") != "RTSTRUCT" or "StructureSetROISequence" not in ds:
        raise InputError(
            f"{p}: not a DICOM RTSTRUCT (Modality {ds.get('Modality')!r}, expected "
            "'RTSTRUCT' with a Structure Set ROI Sequence)"
        )
    return ds


def _contours_by_roi(ds) -> dict[int, list]:
    out: dict[int, list] = {}
    for rc in ds.get("ROIContourSequence", []):
        out.setdefault(int(rc.ReferencedROINumber), []).extend(rc.get("ContourSequence", []))
    return out


def list_rois(path: str | os.PathLike) -> list[RoiInfo]:
    """List the structures of an RTSTRUCT file, in file order.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    list of RoiInfo

    Raises
    ------
    InputError
        When the file is not an RTSTRUCT.
    EllipcaError
        When pydicom is not installed (the message names the extra).

    Examples
    --------
    >>> from pydicom.data import get_testdata_file
    >>> [r.name for r in list_rois(get_testdata_file("rtstruct.dcm"))]
    ['patient', 'Isocenter 1', 'Isocenter 2']
    """
    ds = _read(path)
    by_roi = _contours_by_roi(ds)
    out = []
    for r in ds.StructureSetROISequence:
        cs = by_roi.get(int(r.ROINumber), [])
        closed = sum(1 for c in cs if c.get("ContourGeometricType") == "CLOSED_PLANAR")
        out.append(RoiInfo(int(r.ROINumber), str(r.ROIName), closed, len(cs) - closed))
    return out


def read_rtstruct(path: str | os.PathLike, roi: str) -> tuple[list[list[Contour]], np.ndarray]:
    """Read one structure's closed planar contours, grouped by plane.

    Parameters
    ----------
    path : path-like
        An RTSTRUCT file.
    roi : str
        The structure's ROI Name (exactly as :func:`list_rois` gives it).

    Returns
    -------
    contours : list (S) of list of Contour
        Per plane, bottom to top, the closed contours as they are in the file (a
        repeated closing vertex dropped).
    z : ndarray of shape (S,)
        The planes' z (mean of their contours'), increasing.

    Raises
    ------
    InputError
        An unknown ROI name (the message lists the valid ones), a structure without
        closed planar contours, or a contour that is not planar.
    EllipcaError
        When pydicom is not installed.

    Examples
    --------
    >>> from pydicom.data import get_testdata_file
    >>> cs, z = read_rtstruct(get_testdata_file("rtstruct.dcm"), "patient")
    >>> z.tolist(), [len(c) for c in cs]
    ([-200.0, -190.0, -180.0], [1, 1, 1])
    """
    ds = _read(path)
    rois = {str(r.ROIName): int(r.ROINumber) for r in ds.StructureSetROISequence}
    if roi not in rois:
        valid = ", ".join(repr(n) for n in rois)
        raise InputError(f"{path}: no ROI named {roi!r}; valid ROI names: {valid}")
    items = _contours_by_roi(ds).get(rois[roi], [])
    loops, zs = [], []
    for k, c in enumerate(items):
        kind = c.get("ContourGeometricType")
        if kind != "CLOSED_PLANAR":
            log.info("ROI %r contour %d: %s, ignored", roi, k, kind)
            continue
        p = np.asarray([float(v) for v in c.ContourData], dtype=np.float64).reshape(-1, 3)
        if len(p) > 1 and np.array_equal(p[0], p[-1]):
            p = p[:-1]
        if len(p) < 3:
            log.info("ROI %r contour %d: %d points, ignored", roi, k, len(p))
            continue
        loops.append((k, p))
        zs.append(float(p[:, 2].mean()))
    if not loops:
        kinds = sorted({str(c.get("ContourGeometricType")) for c in items}) or ["none"]
        raise InputError(
            f"{path}: ROI {roi!r} has no closed planar contour to loft "
            f"(contour types: {', '.join(kinds)})"
        )
    z_all = np.asarray(zs)
    levels = np.unique(z_all)
    gaps = np.diff(levels)
    # the plane spacing: the median of the gaps between distinct z, leaving out the tiny
    # ones (z of one plane written a little differently, far below a tenth of the
    # largest gap)
    big = gaps[gaps > 0.1 * gaps.max()] if len(gaps) else gaps
    spacing = float(np.median(big)) if len(big) else 1.0
    tol = PLANE_TOLERANCE * spacing
    for k, p in loops:
        if np.ptp(p[:, 2]) > tol:
            raise InputError(
                f"{path}: ROI {roi!r} contour {k} is not planar: its z spans "
                f"{np.ptp(p[:, 2]):.4g} mm, more than {tol:.3g} mm"
            )
    # planes: z values closer than the tolerance are one plane
    order = np.argsort(z_all, kind="stable")
    plane = np.concatenate([[0], np.cumsum(np.diff(z_all[order]) > tol)])
    n = int(plane[-1]) + 1
    contours: list[list[Contour]] = [[] for _ in range(n)]
    zsum = np.zeros(n)
    cnt = np.zeros(n)
    for idx, pl in zip(order.tolist(), plane.tolist(), strict=True):
        p = loops[idx][1]
        contours[pl].append(Contour(np.ascontiguousarray(p[:, :2]), closed=True))
        zsum[pl] += z_all[idx]
        cnt[pl] += 1
    return contours, zsum / cnt

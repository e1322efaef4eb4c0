"""Reading slice files and stacks; writing contour CSV, meshes and reports atomically.

Formats of one slice file (chosen by extension):

``.xyz`` / ``.txt`` / ``.csv``
    delimited text, the delimiter detected (tab, ``;``, ``,`` or whitespace); columns
    ``x y`` or ``x y z``, or any columns under a header line that names ``x``, ``y``
    (and ``z``) in any order and case (the others are ignored), or columns picked with
    ``columns`` (:mod:`ellipca_cli.tables`); ``#`` starts a comment.
``.npy``
    an array of shape (N, 2) or (N, 3).

A folder with a ``slicing.json`` (written by ``ellipca slice``; see
:func:`read_slicing_json`) carries its slice frame; 3D clouds are read by
:mod:`ellipca_cli.clouds`.

Two columns: z comes from the slice's position in the stack (``z0 + i * z_spacing``).
Three columns: z must be constant within ``z_tolerance`` in the file.
"""

from __future__ import annotations

import contextlib
import functools
import glob as _glob
import itertools
import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .contour import Contour
from .errors import InputError, SliceFileError
from .slicing import Frame
from .tables import parse_rows, sniff_layout

__all__ = [
    "SLICE_EXTENSIONS",
    "SLICING_JSON",
    "Slice",
    "Stack",
    "atomic_dir",
    "atomic_file",
    "format_contours_csv",
    "natural_key",
    "read_contour_objects",
    "read_contours_csv",
    "read_contours_dir",
    "read_slice",
    "read_slicing_json",
    "read_stack",
    "write_contours_csv",
    "write_json",
    "write_mesh",
]

SLICE_EXTENSIONS = (".xyz", ".txt", ".csv", ".npy")
MESH_EXTENSIONS = (".stl", ".ply", ".obj", ".off", ".glb")
# the file beside slice files that gives their frame (written by ``ellipca slice``)
SLICING_JSON = "slicing.json"
# extensions of 3D clouds that are not slice files (see ellipca_cli.clouds)
_CLOUD_ONLY_EXTENSIONS = (".ply", ".las", ".laz", ".stl", ".obj", ".off", ".glb")
# lines read to sniff a text file's layout
_HEAD_LINES = 1000
# a single x,y,z file whose z levels hold fewer points than this, on median, is a 3D
# cloud rather than a stack (a slice needs 3 points; a real stack has hundreds a level)
_CLOUD_POINTS_PER_LEVEL = 3


@dataclass(frozen=True, eq=False)
class Slice:
    """Points of one slice.

    Attributes
    ----------
    points : ndarray of shape (N, 2)
        Distinct points (duplicates dropped, first occurrence kept, input order).
    z : float or None
        The slice's level from the file's third column, or None for 2-column files.
    source : str
        File the slice came from (with ``#z=...`` for a slice of a stacked file).
    stem : str
        Name used for per-slice outputs.
    n_read : int
        Rows read, before dropping duplicates.
    n_duplicates : int
        Rows dropped as exact duplicates.
    filled : bool
        True for a slice synthesised by ``--fill-missing``.
    """

    points: np.ndarray
    z: float | None
    source: str
    stem: str
    n_read: int
    n_duplicates: int
    filled: bool = False


@dataclass(frozen=True, eq=False)
class Stack:
    """Slices in increasing z.

    Attributes
    ----------
    slices : list of Slice
    z : ndarray of shape (S,)
        Strictly increasing levels.
    errors : list of (stem, z or None, SliceFileError)
        Files that could not be read when reading with ``on_error="collect"``.
    frame : Frame or None
        The slice frame from the folder's ``slicing.json``: points and z are slice
        coordinates (u, v, w), and ``frame.to_world`` maps them onto the source.
        None: slice coordinates are world coordinates.
    """

    slices: list[Slice]
    z: np.ndarray
    errors: list[tuple[str, float | None, SliceFileError]] = field(default_factory=list)
    frame: Frame | None = None


def natural_key(name: str) -> tuple:
    """Sort key that orders embedded numbers numerically (``s2`` before ``s10``).

    Parameters
    ----------
    name : str

    Returns
    -------
    tuple

    Examples
    --------
    >>> sorted(["s10.xyz", "s2.xyz", "s1.xyz"], key=natural_key)
    ['s1.xyz', 's2.xyz', 's10.xyz']
    """
    parts = re.split(r"(\d+)", name)
    return tuple((0, int(p), p) if p.isdigit() else (1, 0, p.lower()) for p in parts)


def _load_array(
    path: Path, columns: Sequence[str] | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    ext = path.suffix.lower()
    if ext not in SLICE_EXTENSIONS:
        raise SliceFileError(
            str(path), f"unknown extension {ext!r}; expected one of {', '.join(SLICE_EXTENSIONS)}"
        )
    try:
        if ext == ".npy":
            arr = np.load(path, allow_pickle=False)
            linenos = None
        else:
            text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as err:
        raise SliceFileError(str(path), f"not a text file ({err.reason})") from err
    except (OSError, ValueError) as err:
        raise SliceFileError(str(path), f"cannot read file: {err}") from err
    if ext == ".npy":
        if arr.ndim != 2 or arr.shape[1] not in (2, 3):
            raise SliceFileError(
                str(path), f"expected an array of shape (N, 2) or (N, 3), found {arr.shape}"
            )
        if not np.issubdtype(arr.dtype, np.number):
            raise SliceFileError(str(path), f"expected a numeric array, found dtype {arr.dtype}")
        arr = np.asarray(arr, dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
        if len(bad):
            raise SliceFileError(
                str(path), f"non-finite value in row {bad[0]}", line=int(bad[0]) + 1
            )
        if len(arr) == 0:
            raise SliceFileError(str(path), "no data rows (empty array)")
        return arr, linenos
    return _parse_text(path, text, columns)


def _parse_text(
    path: Path, text: str, columns: Sequence[str] | None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Rows x, y[, z] of a delimited text file (see :mod:`ellipca_cli.tables`)."""
    lines = text.splitlines()
    layout = sniff_layout(
        str(path),
        list(enumerate(lines[:_HEAD_LINES], start=1)),
        want=("x", "y"),
        optional=("z",),
        columns=columns,
    )
    arr, linenos = parse_rows(str(path), lines, 1, layout, linenos=True)
    if len(arr) == 0:
        raise SliceFileError(str(path), "no data rows (empty file)")
    return arr, linenos


def _try_load(
    path: Path, columns: Sequence[str] | None = None
) -> tuple[np.ndarray, np.ndarray | None] | SliceFileError:
    """_load_array, with a bad file's error returned instead of raised (for map)."""
    try:
        return _load_array(path, columns)
    except SliceFileError as err:
        return err


def _z_of(
    path: Path, arr: np.ndarray, linenos: np.ndarray | None, tol: float | None
) -> float | None:
    if arr.shape[1] == 2:
        return None
    z = arr[:, 2]
    zmed = float(np.median(z))
    if tol is None:
        # no stack spacing known: relative to the slice's in-plane extent
        ext = float(np.ptp(arr[:, :2], axis=0).max()) or 1.0
        tol = 1e-6 * max(ext, abs(zmed), 1.0)
    dev = np.abs(z - zmed)
    i = int(np.argmax(dev))
    if dev[i] > tol:
        line = int(linenos[i]) if linenos is not None else i + 1
        spread = float(np.ptp(z))
        raise SliceFileError(
            str(path),
            f"slice is not planar: z spreads over {spread:.3g} (from {z.min():g} to "
            f"{z.max():g}); z = {z[i]:g} differs from the slice's z = {zmed:g} by "
            f"{dev[i]:.3g} > z tolerance {tol:.3g}. If the file is one slice, allow the "
            f"spread with --z-tolerance {_round_up(spread)}; if it is a 3D point cloud, "
            f"cut it into slices with `ellipca slice`",
            line=line,
        )
    return zmed


def _round_up(x: float) -> str:
    """Return a round number a little above x, for a suggested tolerance (0.042 -> 0.05)."""
    if x <= 0:
        return "0"
    e = 10.0 ** np.floor(np.log10(x))
    return f"{np.ceil(x / e * 1.0000001) * e:.2g}"


def _dedupe(points: np.ndarray) -> tuple[np.ndarray, int]:
    # np.unique(points, axis=0, return_index=True) by a stable lexsort: the first
    # occurrence of every distinct row, in file order
    if len(points) < 2:
        return np.ascontiguousarray(points), 0
    order = np.lexsort(points.T[::-1])
    q = points[order]
    new = np.ones(len(q), dtype=bool)
    new[1:] = (q[1:] != q[:-1]).any(axis=1)
    first = np.sort(order[new])
    return np.ascontiguousarray(points[first]), len(points) - len(first)


def _make_slice(path: Path, pts: np.ndarray, z: float | None, stem: str, source: str) -> Slice:
    uniq, ndup = _dedupe(pts)
    if len(uniq) < 3:
        raise SliceFileError(source, f"a slice needs at least 3 distinct points, found {len(uniq)}")
    return Slice(uniq, z, source, stem, len(pts), ndup)


def read_slice(
    path: str | os.PathLike,
    *,
    z_tolerance: float | None = None,
    columns: Sequence[str] | None = None,
) -> Slice:
    r"""Read one slice file.

    Parameters
    ----------
    path : path-like
    z_tolerance : float, optional
        Largest allowed deviation of z within the file (3-column files).
    columns : sequence of str, optional
        Text files: names or 1-based numbers of the x, y[, z] columns (for a file
        without a header, or with other names); by default a header naming x, y (and
        z) picks them and other columns are ignored.

    Returns
    -------
    Slice

    Raises
    ------
    SliceFileError
        With the file name and line of the first problem.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "s1.xyz"
    >>> _ = p.write_text("# x y z\n0 0 5\n1 0 5\n0 1 5\n0 1 5\n")
    >>> s = read_slice(p); s.points.shape, s.z, s.n_duplicates
    ((3, 2), 5.0, 1)
    """
    p = Path(path)
    arr, linenos = _load_array(p, columns)
    z = _z_of(p, arr, linenos, z_tolerance)
    return _make_slice(p, arr[:, :2], z, p.stem, str(p))


def read_slicing_json(folder: str | os.PathLike) -> tuple[Frame, str] | None:
    """Return the frame of a folder of slices, from its ``slicing.json`` (None without one).

    ``coordinates`` in the file says how the slice files are written: ``"slice"``
    (u, v, w in the frame, as ``ellipca slice`` writes them) or ``"world"`` (x, y, z of
    a tilted stack, each file in one plane of normal ``frame.normal``). A hand-written
    file needs only ``{"coordinates": "world", "frame": {"normal": [nx, ny, nz]}}``.

    Parameters
    ----------
    folder : path-like

    Returns
    -------
    (Frame, str) or None

    Raises
    ------
    InputError
        On a malformed file, naming it.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> text = '{"coordinates": "world", "frame": {"normal": [1, 0, 0]}}'
    >>> _ = (d / "slicing.json").write_text(text)
    >>> f, coords = read_slicing_json(d); f.normal.tolist(), coords
    ([1.0, 0.0, 0.0], 'world')
    """
    p = Path(folder) / SLICING_JSON
    if not p.is_file():
        return None
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f"{p}: cannot read the slicing file: {err}") from err
    if not isinstance(d, dict) or "frame" not in d:
        raise InputError(f"{p}: expected a JSON object with a 'frame'")
    coords = d.get("coordinates", "slice")
    if coords not in ("slice", "world"):
        raise InputError(f"{p}: 'coordinates' must be 'slice' or 'world', got {coords!r}")
    try:
        frame = Frame.from_dict(d["frame"])
    except InputError as err:
        raise InputError(f"{p}: {err}") from err
    return frame, coords


def _resolve_inputs(
    source: str | os.PathLike | Sequence[str | os.PathLike],
) -> tuple[list[Path], bool]:
    """Files of a stack, and whether ``source`` was one stacked file."""
    if isinstance(source, list | tuple):
        files = [Path(s) for s in source]
        return sorted(files, key=lambda f: natural_key(f.name)), False
    s = str(source)
    p = Path(s)
    if p.is_dir():
        files = [f for f in p.iterdir() if f.is_file() and f.suffix.lower() in SLICE_EXTENSIONS]
        if not files:
            raise InputError(f"{p}: no slice files ({', '.join(SLICE_EXTENSIONS)}) in this folder")
        return sorted(files, key=lambda f: natural_key(f.name)), False
    if p.is_file():
        if p.suffix.lower() in _CLOUD_ONLY_EXTENSIONS:
            raise InputError(
                f"{p}: a {p.suffix} file is a 3D point cloud or mesh, not a stack of slices; "
                f"cut it into slices with `ellipca slice {p} -o DIR`, or slice and run in "
                f"one go with `ellipca run {p} -o OUT --slice-spacing H`"
            )
        return [p], True
    if any(ch in s for ch in "*?["):
        matched = [Path(f) for f in _glob.glob(s) if Path(f).is_file()]
        if not matched:
            raise InputError(f"{s}: the pattern matches no files")
        # as for a folder: only slice files (a glob over a synth folder also matches
        # its manifest.json)
        files = [f for f in matched if f.suffix.lower() in SLICE_EXTENSIONS]
        if not files:
            raise InputError(
                f"{s}: the pattern matches {len(matched)} files but no slice files "
                f"({', '.join(SLICE_EXTENSIONS)})"
            )
        return sorted(files, key=lambda f: natural_key(f.name)), False
    raise InputError(f"{s}: no such file or folder")


def read_stack(
    source: str | os.PathLike | Sequence[str | os.PathLike],
    *,
    z_spacing: float = 1.0,
    z0: float = 0.0,
    z_tolerance: float | None = None,
    on_error: str = "raise",
    map_fn: Callable | None = None,
    columns: Sequence[str] | None = None,
) -> Stack:
    r"""Read a stack: a folder, a glob pattern, a list of files, or one stacked file.

    Parameters
    ----------
    source : path-like, str pattern or sequence of paths
        A folder (files in natural order, then by z where files carry z), a glob, or ONE
        file of x,y,z rows grouped into slices by z.
    z_spacing, z0 : float
        Levels of 2-column files: ``z0 + i * z_spacing`` in file order.
    z_tolerance : float, optional
        Largest deviation of z within one slice. Default: 1e-3 of the stack's z spacing.
    on_error : {"raise", "collect"}
        Whether a bad slice file raises or is collected in :attr:`Stack.errors`.
    map_fn : callable, optional
        ``map``-like function used to parse the files (e.g. a process pool's ``map``);
        the built-in ``map`` by default. The result does not depend on it.
    columns : sequence of str, optional
        Names or 1-based numbers of the x, y[, z] columns of text files
        (:func:`read_slice`).

    A folder with a ``slicing.json`` (:func:`read_slicing_json`) gives the stack its
    frame (:attr:`Stack.frame`); files in world coordinates are mapped into it.

    Returns
    -------
    Stack

    Raises
    ------
    InputError, SliceFileError

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> for i in (10, 2):
    ...     _ = (d / f"s{i}.xyz").write_text("0 0\n1 0\n0 1\n")
    >>> st = read_stack(d, z_spacing=2.0)
    >>> [s.stem for s in st.slices], st.z.tolist()
    (['s2', 's10'], [0.0, 2.0])
    """
    if on_error not in ("raise", "collect"):
        raise InputError(f"on_error must be 'raise' or 'collect', got {on_error!r}")
    if not (z_spacing > 0):
        raise InputError(f"z_spacing must be positive, got {z_spacing}")
    files, single = _resolve_inputs(source)
    if single:
        return _read_stacked_file(files[0], z_tolerance=z_tolerance, columns=columns)
    framed = (
        read_slicing_json(source)
        if not isinstance(source, list | tuple) and Path(str(source)).is_dir()
        else None
    )
    errors: list[tuple[str, float | None, SliceFileError]] = []
    loaded: list[tuple[Path, np.ndarray, np.ndarray | None]] = []
    failed: dict[int, SliceFileError] = {}
    load = functools.partial(_try_load, columns=columns) if columns else _try_load
    for i, (f, got) in enumerate(zip(files, (map_fn or map)(load, files), strict=True)):
        if isinstance(got, SliceFileError):
            if on_error == "raise":
                raise got
            failed[i] = got
        else:
            loaded.append((f, *got))
    if framed is not None and framed[1] == "world":
        loaded = [(f, _world_to_slice(f, arr, framed[0]), ln) for f, arr, ln in loaded]
    three = [x[1].shape[1] == 3 for x in loaded]
    if any(three) and not all(three):
        f = next(x[0] for x in loaded if x[1].shape[1] == 2)
        raise SliceFileError(str(f), "this file has 2 columns but other slices of the stack have z")
    slices: list[Slice] = []
    if loaded and all(three):
        errors.extend((files[i].stem, None, e) for i, e in failed.items())
        zs = np.array([np.median(x[1][:, 2]) for x in loaded])
        spacing = float(np.median(np.diff(np.sort(zs)))) if len(zs) > 1 else 0.0
        tol = z_tolerance if z_tolerance is not None else (1e-3 * spacing if spacing > 0 else None)
        for f, arr, ln in loaded:
            try:
                z = _z_of(f, arr, ln, tol)
                slices.append(_make_slice(f, arr[:, :2], z, f.stem, str(f)))
            except SliceFileError as err:
                if on_error == "raise":
                    raise
                errors.append((f.stem, float(np.median(arr[:, 2])), err))
        slices.sort(key=lambda s: s.z)
        _check_distinct_z(slices)
    else:
        # 2-column files: the level follows the file order, failed files keep their place
        by_name = {x[0]: x for x in loaded}
        for i, f in enumerate(files):
            z = z0 + i * z_spacing
            if i in failed:
                errors.append((f.stem, z, failed[i]))
                continue
            _, arr, _ = by_name[f]
            try:
                s = _make_slice(f, arr, None, f.stem, str(f))
            except SliceFileError as err:
                if on_error == "raise":
                    raise
                errors.append((f.stem, z, err))
                continue
            slices.append(Slice(s.points, z, s.source, s.stem, s.n_read, s.n_duplicates))
    zarr = np.array([s.z for s in slices], dtype=np.float64)
    return Stack(slices, zarr, errors, framed[0] if framed is not None else None)


def _world_to_slice(path: Path, arr: np.ndarray, frame: Frame) -> np.ndarray:
    if arr.shape[1] != 3:
        raise SliceFileError(
            str(path),
            f"{SLICING_JSON} says the slices are in world coordinates, so each file needs "
            f"x, y, z columns (found 2)",
        )
    return frame.to_local(arr)


def _check_distinct_z(slices: list[Slice]) -> None:
    for a, b in itertools.pairwise(slices):
        if a.z == b.z:
            raise SliceFileError(
                b.source, f"same z = {b.z:g} as {a.source}; each slice needs its own z"
            )


def _read_stacked_file(
    path: Path, *, z_tolerance: float | None, columns: Sequence[str] | None = None
) -> Stack:
    arr, _linenos = _load_array(path, columns)
    if arr.shape[1] != 3:
        raise SliceFileError(
            str(path), "a single input file must hold all slices as x,y,z rows (found 2 columns)"
        )
    z = arr[:, 2]
    zs = np.unique(z)
    # group rows whose z differ by less than the tolerance (default 1e-3 of the spacing)
    if len(zs) > 1:
        gaps = np.diff(zs)
        big = gaps[gaps > 1e-9 * max(1.0, float(np.abs(zs).max()))]
        spacing = float(np.median(big)) if len(big) else 0.0
    else:
        spacing = 0.0
    tol = z_tolerance if z_tolerance is not None else (1e-3 * spacing if spacing > 0 else 0.0)
    breaks = np.flatnonzero(np.diff(zs) > tol) + 1
    groups = np.split(zs, breaks)
    sizes = np.diff(np.searchsorted(z, [g[0] for g in groups] + [np.inf], sorter=np.argsort(z)))
    if len(groups) > 2 and float(np.median(sizes)) < _CLOUD_POINTS_PER_LEVEL:
        raise InputError(
            f"{path}: looks like an unsliced 3D point cloud ({len(arr)} points on "
            f"{len(groups)} distinct z levels, a median of {float(np.median(sizes)):g} "
            f"points a level), not a stack of slices; cut it into slices with "
            f"`ellipca slice {path} -o DIR --spacing H`, or slice and run in one go with "
            f"`ellipca run {path} -o OUT --slice-spacing H`"
        )
    slices = []
    for k, g in enumerate(groups):
        sel = (z >= g[0]) & (z <= g[-1])
        zk = float(np.median(z[sel]))
        stem = f"{path.stem}_{k:04d}"
        slices.append(_make_slice(path, arr[sel, :2], zk, stem, f"{path}#z={zk:g}"))
    return Stack(slices, np.array([s.z for s in slices]), [])


# ---------------------------------------------------------------- atomic outputs


def _umask() -> int:
    """Return the process's umask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` on success only.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> with atomic_file(target) as tmp:
    ...     _ = tmp.write_text("hi")
    >>> target.read_text()
    'hi'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.stem}.", suffix=path.suffix + ".part", dir=path.parent
    )
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp makes the file private (0600): give it what an ordinary write would
        os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside ``path``; it replaces ``path`` on success only.

    Parameters
    ----------
    path : path-like
        Output folder.
    force : bool
        Replace an existing folder. Without it an existing ``path`` is refused.

    Raises
    ------
    InputError
        When ``path`` exists and ``force`` is false, or is a file.
    """
    path = Path(path)
    if path.exists() and not force:
        raise InputError(f"{path}: output folder exists; use --force to replace it")
    if path.exists() and not path.is_dir():
        raise InputError(f"{path}: exists and is not a folder")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent))
    try:
        yield tmp
        # mkdtemp makes the folder private (0700): give it what mkdir would
        os.chmod(tmp, 0o777 & ~_umask())
        if path.exists():
            old = path.with_name(f".{path.name}.old.{os.getpid()}")
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


# ---------------------------------------------------------------- contours CSV

CONTOUR_HEADER = "contour,closed,x,y,z"
#: the header of a stack's contour CSV (``ellipca run``): with each contour's object ID
CONTOUR_HEADER_OBJECTS = "contour,object,closed,x,y,z"


def write_contours_csv(
    path: str | os.PathLike,
    contours: Sequence[Contour],
    z: float,
    *,
    objects: Sequence[int | None] | None = None,
) -> None:
    """Write one slice's contours: header ``contour,closed,x,y,z``, one row per vertex.

    Closed contours do not repeat their first vertex. With ``objects`` (a stack's
    object IDs, :func:`ellipca_cli.stack.object_ids`) the header is
    ``contour,object,closed,x,y,z``. Written atomically.

    Parameters
    ----------
    path : path-like
    contours : sequence of Contour
    z : float
    objects : sequence of int or None, optional
        Each contour's object ID (None, written as an empty field: an open curve).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "c.csv"
    >>> c = Contour(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), closed=True)
    >>> write_contours_csv(p, [c], 2.5)
    >>> p.read_text().splitlines()[:2]
    ['contour,closed,x,y,z', '0,1,0,0,2.5']
    >>> write_contours_csv(p, [c], 2.5, objects=[4])
    >>> p.read_text().splitlines()[:2]
    ['contour,object,closed,x,y,z', '0,4,1,0,0,2.5']
    """
    text = format_contours_csv(contours, z, objects=objects)
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


_TRAILING_ZERO = re.compile(r"(?<=\d)\.0(?=,|$)", re.MULTILINE)


def format_contours_csv(
    contours: Sequence[Contour],
    z: float,
    *,
    frame: Frame | None = None,
    objects: Sequence[int | None] | None = None,
) -> str:
    """Format contours as the CSV text :func:`write_contours_csv` writes.

    With a ``frame`` the contours (in slice coordinates, at level ``z``) are written in
    world coordinates: x, y, z of every vertex (z then varies along a contour of a
    plane that is not horizontal). With ``objects``, each contour's object ID goes in an
    ``object`` column after ``contour``.
    """
    if objects is not None and len(objects) != len(contours):
        raise ValueError(f"objects must have {len(contours)} entries, got {len(objects)}")
    lines = [CONTOUR_HEADER if objects is None else CONTOUR_HEADER_OBJECTS]
    for k, c in enumerate(contours):
        cl = int(bool(c.closed))
        if objects is None:
            head = f"{k},{cl}"
        else:
            head = f"{k},{'' if objects[k] is None else int(objects[k])},{cl}"  # type: ignore[arg-type]
        if frame is None or frame.is_identity():
            lines.extend(f"{head},{x!r},{y!r},{z!r}" for x, y in c.points.tolist())
            continue
        pts = frame.to_world(np.column_stack([c.points, np.full(len(c.points), z)]))
        lines.extend(f"{head},{x!r},{y!r},{w!r}" for x, y, w in pts.tolist())
    # repr of floats is the shortest round-tripping form; drop a trailing ".0"
    return _TRAILING_ZERO.sub("", "\n".join(lines) + "\n")


def read_contours_csv(
    path: str | os.PathLike, *, frame: Frame | None = None
) -> tuple[list[Contour], float | None]:
    """Read a contour CSV written by :func:`write_contours_csv`.

    Reads both headers, ``contour,closed,x,y,z`` and a stack's
    ``contour,object,closed,x,y,z`` (the object IDs are checked, not returned: see
    :func:`read_contour_objects`). Nesting depth and parents are recomputed from
    geometry by the caller when needed (:func:`ellipca_cli.topology.nest`); here every
    contour has depth 0.

    Parameters
    ----------
    path : path-like
    frame : Frame, optional
        The file is in world coordinates: map its vertices into this slice frame
        (contours in (u, v), z the level w).

    Returns
    -------
    contours : list of Contour
    z : float or None
        The slice level (None for a file with no rows).

    Raises
    ------
    SliceFileError
    """
    contours, z, _ = _read_contours(path, frame)
    return contours, z


def read_contour_objects(path: str | os.PathLike) -> list[int | None]:
    """Read each contour's object ID from a stack's contour CSV (``ellipca run``).

    Parameters
    ----------
    path : path-like

    Returns
    -------
    list of int or None
        In the file's contour order; None for an open curve, and for every contour of a
        file without the ``object`` column.

    Raises
    ------
    SliceFileError

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "c.csv"
    >>> c = Contour(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), closed=True)
    >>> write_contours_csv(p, [c, c], 0.0, objects=[3, None])
    >>> read_contour_objects(p)
    [3, None]
    """
    return _read_contours(path, None)[2]


def _read_contours(
    path: str | os.PathLike, frame: Frame | None
) -> tuple[list[Contour], float | None, list[int | None]]:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise SliceFileError(str(p), f"cannot read file: {err}") from err
    lines = text.splitlines()
    header = lines[0].strip().replace(" ", "") if lines else ""
    if header not in (CONTOUR_HEADER, CONTOUR_HEADER_OBJECTS):
        raise SliceFileError(
            str(p), f"expected header {CONTOUR_HEADER!r} or {CONTOUR_HEADER_OBJECTS!r}", line=1
        )
    with_obj = header == CONTOUR_HEADER_OBJECTS
    n_fields = 6 if with_obj else 5
    ids: list[int] = []
    objs: list[int | None] = []
    closed: list[int] = []
    xyz: list[tuple[float, float, float]] = []
    for lineno, raw in enumerate(lines[1:], start=2):
        if not raw.strip():
            continue
        f = raw.split(",")
        if len(f) != n_fields:
            raise SliceFileError(str(p), f"expected {n_fields} fields, found {len(f)}", line=lineno)
        if with_obj:
            o = f.pop(1).strip()
        try:
            ids.append(int(f[0]))
            objs.append(int(o) if with_obj and o else None)
            closed.append(int(f[1]))
            xyz.append((float(f[2]), float(f[3]), float(f[4])))
        except ValueError:
            raise SliceFileError(str(p), f"bad field in {raw!r}", line=lineno) from None
        if not np.isfinite(xyz[-1]).all():
            raise SliceFileError(str(p), f"non-finite value in {raw!r}", line=lineno)
    if not xyz:
        return [], None, []
    arr = np.asarray(xyz)
    if frame is not None:
        arr = frame.to_local(arr)
    ida = np.asarray(ids)
    out = []
    out_objs: list[int | None] = []
    zs = arr[:, 2]
    for k in dict.fromkeys(ids):
        sel = ida == k
        if not np.all(np.diff(np.flatnonzero(sel)) == 1):
            raise SliceFileError(str(p), f"rows of contour {k} are not contiguous")
        cl = {closed[i] for i in np.flatnonzero(sel)}
        if len(cl) != 1:
            raise SliceFileError(str(p), f"contour {k} has mixed closed flags")
        ob = {objs[i] for i in np.flatnonzero(sel)}
        if len(ob) != 1:
            raise SliceFileError(str(p), f"contour {k} has mixed object IDs")
        out.append(Contour(arr[sel, :2], closed=bool(cl.pop())))
        out_objs.append(ob.pop())
    return out, float(np.median(zs)), out_objs


def read_contours_dir(
    source: str | os.PathLike,
) -> tuple[list[list[Contour]], np.ndarray, list[str]]:
    """Read a folder (or glob) of contour CSV files, one per slice, sorted by z.

    Parameters
    ----------
    source : path-like or glob pattern

    Returns
    -------
    contours : list (S) of list of Contour
    z : ndarray of shape (S,)
    stems : list of str

    A folder with a ``slicing.json`` (as ``ellipca run`` writes into ``contours/`` for a
    sliced cloud) holds contours in world coordinates: they are mapped into its frame,
    so the contours and z returned are in slice coordinates.

    Raises
    ------
    InputError
    """
    s = str(source)
    p = Path(s)
    frame = None
    if p.is_dir():
        framed = read_slicing_json(p)
        frame = framed[0] if framed is not None else None
        files = sorted(p.glob("*.csv"), key=lambda f: natural_key(f.name))
    else:
        files = sorted((Path(f) for f in _glob.glob(s)), key=lambda f: natural_key(f.name))
    if not files:
        raise InputError(f"{s}: no contour .csv files found")
    items = []
    for f in files:
        cs, z = read_contours_csv(f, frame=frame)
        if z is None:
            raise SliceFileError(str(f), "no contour rows; cannot tell its z")
        items.append((z, f.stem, cs, f))
    items.sort(key=lambda t: t[0])
    for a, b in itertools.pairwise(items):
        if a[0] == b[0]:
            raise SliceFileError(str(b[3]), f"same z = {b[0]:g} as {a[3]}")
    return [t[2] for t in items], np.array([t[0] for t in items]), [t[1] for t in items]


# ---------------------------------------------------------------- meshes and reports


def write_mesh(path: str | os.PathLike, mesh: Any) -> None:
    """Write a trimesh.Trimesh; the format follows the extension (.stl .ply .obj .off .glb).

    Parameters
    ----------
    path : path-like
    mesh : trimesh.Trimesh

    Raises
    ------
    InputError
        On an unknown extension.
    """
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in MESH_EXTENSIONS:
        raise InputError(
            f"{p}: unknown mesh format {ext!r}; expected one of {', '.join(MESH_EXTENSIONS)}"
        )
    with atomic_file(p) as tmp:
        mesh.export(str(tmp), file_type=ext[1:])


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write JSON atomically (indent 2, sorted keys for stable diffs)."""
    with atomic_file(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def _json_default(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if hasattr(o, "value"):
        return o.value
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")

"""Reading 3D point clouds and writing them as a stack of slice files (part of the io layer).

Formats, by extension:

``.xyz`` / ``.txt`` / ``.csv``
    delimited text (tab, ``;``, ``,`` or whitespace, detected); columns x, y, z by header
    name (other columns ignored) or picked with ``columns``; ``#`` comments. Parsed in
    chunks of a million lines and held as float64 (24 bytes a point).
``.npy``
    an array of shape (N, 3), memory-mapped (read chunk by chunk from disk).
``.ply``
    ascii or binary, read with trimesh; a PLY with faces gives its vertices.
``.las`` / ``.laz``
    with laspy (the optional extra ``ellipca-cli[las]``), read chunk by chunk.
``.stl`` / ``.obj`` / ``.off`` / ``.glb``
    a mesh, read with trimesh: its vertices are the cloud (with a note saying so).

:func:`slice_cloud_file` slices a cloud (:func:`ellipca_cli.slicing.slice_cloud`) and
writes one slice file per slab plus ``slicing.json`` into a folder, atomically.
"""

from __future__ import annotations

import itertools
import logging
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._version import __version__
from .errors import InputError, SliceFileError
from .io import SLICING_JSON, atomic_dir, write_json
from .slicing import SliceParams, SlicingResult, iter_chunks, slice_cloud
from .tables import parse_rows, sniff_layout

__all__ = [
    "CLOUD_EXTENSIONS",
    "Cloud",
    "open_cloud",
    "slice_cloud_file",
]

log = logging.getLogger(__name__)

TEXT_EXTENSIONS = (".xyz", ".txt", ".csv")
MESH_EXTENSIONS = (".stl", ".obj", ".off", ".glb")
LAS_EXTENSIONS = (".las", ".laz")
CLOUD_EXTENSIONS = (*TEXT_EXTENSIONS, ".npy", ".ply", *LAS_EXTENSIONS, *MESH_EXTENSIONS)
# points per chunk: 24 MB of float64 per chunk, and a bar that moves every ~0.1 s
CHUNK = 1_000_000
# lines read to sniff a text file's layout (comments at the top included)
_HEAD_LINES = 1000
# slice files' number format: 12 significant digits keep 0.1 mm on coordinates of
# 10^7 m (UTM northings), and read back exactly as the levels in slicing.json
_LEVEL_FMT = "%.12g"
# what trimesh and the PLY/mesh parsers raise on a malformed file
_PARSE_ERRORS = (ValueError, KeyError, IndexError, TypeError, AttributeError, EOFError)


@dataclass(frozen=True, eq=False)
class Cloud:
    """A point cloud ready to be read in chunks.

    Attributes
    ----------
    path : Path
    format : str
        ``text``, ``npy``, ``ply``, ``las`` or ``mesh``.
    n_points : int
    note : str or None
        Said to the user, e.g. that a mesh's vertices are used.
    chunks : callable
        Returns a fresh iterable of (M, 3) float64 arrays (one pass over the cloud),
        with a length (the number of chunks).
    """

    path: Path
    format: str
    n_points: int
    note: str | None
    chunks: Callable[[], Iterable[np.ndarray]]

    def points(self) -> np.ndarray:
        """All points as one (N, 3) array (for small clouds and tests)."""
        parts = list(self.chunks())
        return np.concatenate(parts) if parts else np.empty((0, 3))


def open_cloud(
    path: str | os.PathLike,
    *,
    columns: Sequence[str] | None = None,
    progress: Callable[[Iterable, str], Iterable] | None = None,
) -> Cloud:
    r"""Open a point cloud file; its format follows the extension.

    Parameters
    ----------
    path : path-like
    columns : sequence of str, optional
        For text files: names or 1-based numbers of the x, y, z columns.
    progress : callable, optional
        ``progress(iterable, desc)`` wraps the parsing of a text file (a tqdm bar).

    Returns
    -------
    Cloud

    Raises
    ------
    InputError
        Unknown format, missing extra (laspy), unreadable file.
    SliceFileError
        A bad row of a text file (file and line named), a missing column.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "c.csv"
    >>> _ = p.write_text("X;Y;Z;intensity\n0;0;0;7\n1;0;0;7\n0;1;2;7\n")
    >>> open_cloud(p).points().tolist()
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 2.0]]
    """
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in CLOUD_EXTENSIONS:
        raise InputError(
            f"{p}: unknown point cloud format {ext!r}; expected one of "
            f"{', '.join(CLOUD_EXTENSIONS)}"
        )
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    if ext in TEXT_EXTENSIONS:
        return _open_text(p, columns, progress or (lambda it, desc: it))
    if columns is not None:
        raise InputError(f"{p}: --columns applies to text files (.xyz, .txt, .csv) only")
    if ext == ".npy":
        return _open_npy(p)
    if ext in LAS_EXTENSIONS:
        return _open_las(p)
    if ext == ".ply":
        mm = _open_binary_ply(p)
        if mm is not None:
            return mm
    return _open_trimesh(p)


class _Sized:
    """An iterable of chunks with a length, so that a progress bar shows its total."""

    def __init__(self, make: Callable[[], Iterator[np.ndarray]], n: int) -> None:
        self.make, self.n = make, n

    def __iter__(self) -> Iterator[np.ndarray]:
        return self.make()

    def __len__(self) -> int:
        return self.n


def _sized(make: Callable[[], Iterator[np.ndarray]], n_points: int) -> Callable[[], _Sized]:
    n = -(-n_points // CHUNK)
    return lambda: _Sized(make, n)


def _open_text(
    p: Path, columns: Sequence[str] | None, progress: Callable[[Iterable, str], Iterable]
) -> Cloud:
    try:
        with p.open(encoding="utf-8-sig") as f:
            head = list(itertools.islice(f, _HEAD_LINES))
            layout = sniff_layout(
                str(p), list(enumerate(head, start=1)), want=("x", "y", "z"), columns=columns
            )
            parts: list[np.ndarray] = []
            lineno = 1
            block: list[str] = head

            def blocks() -> Iterator[list[str]]:
                yield block
                while True:
                    nxt = list(itertools.islice(f, CHUNK))
                    if not nxt:
                        return
                    yield nxt

            for lines in progress(blocks(), "reading"):
                arr, _ = parse_rows(str(p), lines, lineno, layout)
                lineno += len(lines)
                if len(arr):
                    parts.append(arr)
    except UnicodeDecodeError as err:
        raise SliceFileError(str(p), f"not a text file ({err.reason})") from err
    except OSError as err:
        raise InputError(f"{p}: cannot read file: {err}") from err
    n = sum(len(a) for a in parts)
    if n == 0:
        raise SliceFileError(str(p), "no data rows (empty file)")
    note = None
    if layout.header is not None:
        names = ", ".join(layout.header[k] for k in layout.usecols)
        note = (
            f"reading columns {names} of the {len(layout.header)} the header names "
            f"(delimiter: {layout.delimiter_name})"
        )
    return Cloud(p, "text", n, note, lambda: _Sized(lambda: iter(parts), len(parts)))


def _open_npy(p: Path) -> Cloud:
    try:
        arr = np.load(p, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as err:
        raise InputError(f"{p}: cannot read file: {err}") from err
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{p}: expected an array of shape (N, 3), found {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number):
        raise InputError(f"{p}: expected a numeric array, found dtype {arr.dtype}")

    def chunks() -> Iterator[np.ndarray]:
        for i, ch in enumerate(iter_chunks(arr, CHUNK)):
            c = np.asarray(ch, dtype=np.float64)
            _check_finite(p, c, i * CHUNK)
            yield c

    return Cloud(p, "npy", len(arr), None, _sized(chunks, len(arr)))


def _check_finite(p: Path, c: np.ndarray, offset: int) -> None:
    bad = np.flatnonzero(~np.isfinite(c).all(axis=1))
    if len(bad):
        raise InputError(f"{p}: non-finite value in point {offset + int(bad[0])}")


def _open_las(p: Path) -> Cloud:
    try:
        import laspy
    except ImportError as err:
        raise InputError(
            f"{p}: reading .las/.laz files needs the optional extra 'las': "
            f"pip install 'ellipca-cli[las]'"
        ) from err
    try:
        with laspy.open(str(p)) as f:
            n = int(f.header.point_count)
    except (laspy.errors.LaspyException, OSError, ValueError) as err:
        raise InputError(f"{p}: cannot read LAS file: {err}") from err

    def chunks() -> Iterator[np.ndarray]:
        try:
            with laspy.open(str(p)) as f:
                for pts in f.chunk_iterator(CHUNK):
                    # scaled and offset coordinates, in the file's units
                    yield np.column_stack([np.asarray(pts.x), np.asarray(pts.y), np.asarray(pts.z)])
        except laspy.errors.LaspyException as err:
            hint = (
                "; install the extra 'las' (pip install 'ellipca-cli[las]'), which "
                "brings the LAZ decompressor lazrs"
                if p.suffix.lower() == ".laz"
                else ""
            )
            raise InputError(f"{p}: cannot read LAS file: {err}{hint}") from err

    return Cloud(p, "las", n, None, _sized(chunks, n))


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
# a PLY header longer than this is not one we memory-map (trimesh reads it)
_PLY_HEADER_LINES = 10_000


def _open_binary_ply(p: Path) -> Cloud | None:
    """Open a binary PLY whose first element is the vertices, memory-mapped (else None).

    The common layout of scanners' and VTK's PLY files: the vertex element comes first
    and has only scalar properties, so its records are a fixed-size array at the end of
    the header. Other layouts (ascii, list properties in the vertices) go to trimesh.
    """
    try:
        with p.open("rb") as fh:
            if fh.readline().strip() != b"ply":
                return None
            lines = []
            for _ in range(_PLY_HEADER_LINES):
                ln = fh.readline()
                if not ln or ln.strip() == b"end_header":
                    break
                lines.append(ln.decode("ascii", "replace").split())
            else:
                return None
            offset = fh.tell()
    except OSError as err:
        raise InputError(f"{p}: cannot read file: {err}") from err
    fmt = next((ln[1] for ln in lines if ln and ln[0] == "format" and len(ln) > 1), None)
    endian = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(fmt or "")
    elements: list[tuple[str, int, list[list[str]]]] = []
    for ln in lines:
        if ln and ln[0] == "element" and len(ln) == 3 and ln[2].isdigit():
            elements.append((ln[1], int(ln[2]), []))
        elif ln and ln[0] == "property" and elements:
            elements[-1][2].append(ln[1:])
    if endian is None or not elements or elements[0][0] != "vertex":
        return None
    _, count, props = elements[0]
    if any(len(pr) != 2 or pr[0] not in _PLY_TYPES for pr in props):
        return None
    names = [pr[1] for pr in props]
    if not {"x", "y", "z"} <= set(names):
        raise InputError(f"{p}: the PLY vertices have no x, y, z (found {', '.join(names)})")
    dtype = np.dtype([(pr[1], endian + _PLY_TYPES[pr[0]]) for pr in props])
    need = offset + count * dtype.itemsize
    if p.stat().st_size < need:
        raise InputError(
            f"{p}: truncated PLY: {count} vertices need {need} bytes, the file has "
            f"{p.stat().st_size}"
        )
    if count == 0:
        raise InputError(f"{p}: no vertices found")
    mm = np.memmap(p, dtype=dtype, mode="r", offset=offset, shape=(count,))
    faces = any(name == "face" and n > 0 for name, n, _ in elements[1:])

    def chunks() -> Iterator[np.ndarray]:
        for i in range(0, count, CHUNK):
            blk = mm[i : i + CHUNK]
            c = np.column_stack([blk["x"], blk["y"], blk["z"]]).astype(np.float64)
            _check_finite(p, c, i)
            yield c

    return Cloud(p, "ply", count, _mesh_note(p, count) if faces else None, _sized(chunks, count))


def _mesh_note(p: Path, n: int) -> str:
    return (
        f"{p.name} is a mesh: its {n} vertices are used as the point cloud "
        f"(a sparse cloud where the mesh has large faces)"
    )


def _open_trimesh(p: Path) -> Cloud:
    import trimesh

    try:
        obj: Any = trimesh.load(str(p), process=False)
    except _PARSE_ERRORS as err:
        raise InputError(f"{p}: cannot read {p.suffix} file: {err}") from err
    if isinstance(obj, trimesh.Scene):
        geoms = [g for g in obj.dump() if hasattr(g, "vertices")]
        verts = (
            np.concatenate([np.asarray(g.vertices, dtype=np.float64) for g in geoms])
            if geoms
            else np.empty((0, 3))
        )
        faces = any(len(getattr(g, "faces", ())) for g in geoms)
    else:
        verts = np.asarray(getattr(obj, "vertices", np.empty((0, 3))), dtype=np.float64)
        faces = len(getattr(obj, "faces", ())) > 0
    if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) == 0:
        raise InputError(f"{p}: no vertices found")
    _check_finite(p, verts, 0)
    note = _mesh_note(p, len(verts)) if faces else None
    fmt = "ply" if p.suffix.lower() == ".ply" else "mesh"
    verts.flags.writeable = False
    return Cloud(p, fmt, len(verts), note, _sized(lambda: iter_chunks(verts, CHUNK), len(verts)))


def refuse_output_over(out: Path, source: Path) -> None:
    """Refuse an output folder that holds the input (replacing it would delete it).

    Raises
    ------
    InputError
    """
    src = source.resolve()
    dst = out.resolve()
    if dst == src or dst in src.parents:
        raise InputError(
            f"{out}: the output folder would replace the input {source}; choose another one"
        )


def _write_rows(path: Path, header: str, rows: np.ndarray) -> None:
    """Write rows of 3 numbers (as np.savetxt would, several times faster)."""
    line = " ".join([_LEVEL_FMT] * rows.shape[1]) + "\n"
    with path.open("w", encoding="utf-8") as fh:
        fh.write(header)
        for i in range(0, len(rows), 100_000):
            blk = rows[i : i + 100_000]
            fh.write((line * len(blk)) % tuple(blk.ravel().tolist()))


def slicing_record(cloud: Cloud, res: SlicingResult, files: list[str | None]) -> dict:
    """Return the content of ``slicing.json`` for a slicing of ``cloud``.

    Levels are given as the slice files write them (``_LEVEL_FMT``), so that the z
    read back from a file is the level recorded here, to the bit.
    """
    return {
        "tool": "ellipca_cli",
        "version": __version__,
        "coordinates": "slice",
        "source": {
            "path": str(cloud.path.resolve()),
            "format": cloud.format,
            "points": cloud.n_points,
            "note": cloud.note,
        },
        "frame": res.frame.to_dict(),
        "axis": res.axis,
        "spacing": res.spacing,
        "thickness": res.thickness,
        "thickness_estimated": res.nn_spacing is not None,
        "nn_spacing": res.nn_spacing,
        "range": list(res.range),
        "extent": list(res.extent),
        "planes": [
            {"level": float(_LEVEL_FMT % w), "points": len(s), "file": f}
            for w, s, f in zip(res.levels, res.slabs, files, strict=True)
        ],
    }


def slice_cloud_file(
    path: str | os.PathLike,
    outdir: str | os.PathLike,
    params: SliceParams,
    *,
    columns: Sequence[str] | None = None,
    force: bool = False,
    progress: Callable[[Iterable, str], Iterable] | None = None,
) -> dict:
    """Slice a cloud file into OUTDIR: one ``.xyz`` file per slab, and ``slicing.json``.

    Each slice file holds its slab's points projected onto the plane, in slice
    coordinates ``u v w`` (w is the plane's level on every row), with a comment header.
    Slabs with fewer than 3 points get no file (``"file": null`` in slicing.json).
    OUTDIR is written atomically; the input is only read.

    Parameters
    ----------
    path : path-like
        The cloud (see :func:`open_cloud`).
    outdir : path-like
    params : SliceParams
    columns : sequence of str, optional
        Text clouds: the x, y, z columns by name or 1-based number.
    force : bool
        Replace an existing OUTDIR.
    progress : callable, optional
        ``progress(iterable, desc)`` (a tqdm bar).

    Returns
    -------
    dict
        The content of slicing.json.

    Raises
    ------
    InputError, SliceFileError

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    >>> cyl = [[np.cos(a), np.sin(a), z] for z in (0.0, 1.0, 2.0) for a in t]
    >>> np.save(d / "c.npy", np.array(cyl))
    >>> rec = slice_cloud_file(d / "c.npy", d / "s", SliceParams(count=3, thickness=0.1))
    >>> [pl["file"] for pl in rec["planes"]], sorted(p.name for p in (d / "s").iterdir())
    ([None, 'slice_0001.xyz', None], ['slice_0001.xyz', 'slicing.json'])
    """
    show = progress or (lambda it, desc: it)
    cloud = open_cloud(path, columns=columns, progress=show)
    if cloud.note:
        log.info("%s", cloud.note)
    out = Path(outdir)
    refuse_output_over(out, cloud.path)
    if out.exists() and not force:
        raise InputError(f"{out}: output folder exists; use --force to replace it")
    res = slice_cloud(cloud.chunks, params, progress=show, n_points=cloud.n_points)
    width = max(4, len(str(len(res.levels) - 1)))
    files: list[str | None] = []
    with atomic_dir(out, force=force) as tmp:
        for k, (w, uv) in enumerate(show(list(zip(res.levels, res.slabs, strict=True)), "writing")):
            if len(uv) < 3:
                files.append(None)
                continue
            name = f"slice_{k:0{width}d}.xyz"
            header = (
                f"# slice {k} of {len(res.levels)}: plane w = {w:.12g}, thickness "
                f"{res.thickness:.6g}; columns u v w in the slice frame of {SLICING_JSON}\n"
                "# u v w\n"
            )
            _write_rows(tmp / name, header, np.column_stack([uv, np.full(len(uv), w)]))
            files.append(name)
        rec = slicing_record(cloud, res, files)
        write_json(tmp / SLICING_JSON, rec)
    return rec

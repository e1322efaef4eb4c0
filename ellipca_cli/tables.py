"""Delimited numeric text tables: layout sniffing and row parsing (part of the io layer).

Shared by the slice-file reader (:mod:`ellipca_cli.io`) and the cloud reader
(:mod:`ellipca_cli.clouds`), so that both accept the same files:

* the delimiter is detected from the first data lines: tab, ``;`` or ``,`` when every
  sampled line holds it the same number of times, whitespace otherwise;
* ``#`` starts a comment anywhere on a line; a first line starting with ``//`` is a
  header (CloudCompare writes ``//X,Y,Z,R,G,B``);
* a first data line with a non-numeric field is a header: the columns are picked by
  name (``x``, ``y``, ``z``, any case), other columns are ignored;
* ``columns`` picks columns by header name or by 1-based number (``("1", "2", "3")``),
  for files without a header or with other names.

Functions here parse text they are given; opening files is left to the callers.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import SliceFileError

__all__ = ["TableLayout", "parse_columns", "parse_rows", "sniff_layout"]

# lines sampled to detect the delimiter: enough to see a consistent count, few enough to
# stay instant on a file of 10^7 lines
_SNIFF_LINES = 20
_DELIMITERS = ("\t", ";", ",")
_DELIM_NAMES = {"\t": "tab", ";": "semicolon", ",": "comma", None: "whitespace"}
_FLOAT_RE = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf|infinity)$", re.I)


@dataclass(frozen=True)
class TableLayout:
    """How to read a table's rows.

    Attributes
    ----------
    delimiter : str or None
        Field separator; None for runs of whitespace.
    ncols : int
        Fields per data row.
    usecols : tuple of int
        0-based indices of the wanted columns, in the wanted order (x, y[, z]).
    header : tuple of str or None
        The header's names as written, when the file has one.
    header_line : int or None
        1-based line number of the header.
    """

    delimiter: str | None
    ncols: int
    usecols: tuple[int, ...]
    header: tuple[str, ...] | None = None
    header_line: int | None = None

    @property
    def delimiter_name(self) -> str:
        """The delimiter in words (``comma``, ``semicolon``, ``tab``, ``whitespace``)."""
        return _DELIM_NAMES[self.delimiter]


def parse_columns(text: str | None) -> tuple[str, ...] | None:
    """Split a ``--columns`` value (``"x,y,z"``, ``"1,2,3"``, ``"X;Y;Z"``) into names.

    Parameters
    ----------
    text : str or None

    Returns
    -------
    tuple of str or None

    Raises
    ------
    ValueError
        On an empty name or a column number below 1.

    Examples
    --------
    >>> parse_columns("East, North ,Height")
    ('East', 'North', 'Height')
    >>> parse_columns("1,2,4")
    ('1', '2', '4')
    """
    if text is None:
        return None
    parts = tuple(p.strip() for p in re.split(r"[,;\s]+", text.strip()) if p.strip())
    if not parts:
        raise ValueError(f"--columns: expected names or 1-based numbers, got {text!r}")
    for p in parts:
        if p.isdigit() and int(p) < 1:
            raise ValueError(f"--columns: column numbers start at 1, got {p}")
    return parts


def _strip_comment(line: str) -> str:
    return line.split("#", 1)[0].strip()


def _split(line: str, delimiter: str | None) -> list[str]:
    if delimiter is None:
        return line.split()
    return [f.strip() for f in line.split(delimiter)]


def _norm_name(name: str) -> str:
    return name.strip().strip("\"'").strip().lower()


def _detect_delimiter(lines: Sequence[str]) -> str | None:
    # the same count on every line first; then on every line at all (a row of another
    # width is then reported as such, with its line)
    for d in _DELIMITERS:
        counts = {ln.count(d) for ln in lines}
        if len(counts) == 1 and counts.pop() > 0:
            return d
    for d in _DELIMITERS:
        if all(d in ln for ln in lines):
            return d
    return None


def sniff_layout(
    path: str,
    head: Sequence[tuple[int, str]],
    *,
    want: Sequence[str],
    optional: Sequence[str] = (),
    columns: Sequence[str] | None = None,
) -> TableLayout:
    """Find the delimiter, the header and the wanted columns from a table's first lines.

    Parameters
    ----------
    path : str
        File name, for messages.
    head : sequence of (int, str)
        The first lines with their 1-based line numbers (comments and blanks included).
    want : sequence of str
        Column names that must be present (``("x", "y")``).
    optional : sequence of str
        Names taken after ``want`` when present (``("z",)``).
    columns : sequence of str, optional
        Names or 1-based numbers picking the columns, in the order of ``want`` then
        ``optional`` (see :func:`parse_columns`).

    Returns
    -------
    TableLayout

    Raises
    ------
    SliceFileError
        Naming the file and line: a missing column, a header that names none of the
        wanted columns, or a row of the wrong width.

    Examples
    --------
    >>> lay = sniff_layout("a.csv", [(1, "y;x;i"), (2, "1;2;9")], want=("x", "y"))
    >>> lay.delimiter, lay.usecols, lay.header_line
    (';', (1, 0), 1)
    """
    lines: list[tuple[int, str]] = []
    header_prefix = None
    for lineno, raw in head:
        if not lines and header_prefix is None and raw.lstrip().startswith("//"):
            header_prefix = (lineno, raw.lstrip()[2:].strip())
            continue
        s = _strip_comment(raw)
        if s:
            lines.append((lineno, s))
        if len(lines) >= _SNIFF_LINES:
            break
    if not lines and header_prefix is None:
        raise SliceFileError(path, "no data rows (empty file)")
    header: tuple[str, ...] | None = None
    header_line: int | None = None
    if header_prefix is not None:
        header_line, htext = header_prefix
        sample = [s for _, s in lines] or [htext]
        delimiter = _detect_delimiter([htext, *sample]) if lines else _detect_delimiter([htext])
        header = tuple(_split(htext, delimiter))
    else:
        first_fields = _split(lines[0][1], _detect_delimiter([s for _, s in lines]))
        if not all(_FLOAT_RE.match(f) for f in first_fields):
            header_line, htext = lines[0]
            lines = lines[1:]
            delimiter = _detect_delimiter([htext, *(s for _, s in lines)])
            header = tuple(_split(htext, delimiter))
        else:
            delimiter = _detect_delimiter([s for _, s in lines])
    if lines:
        ncols = len(_split(lines[0][1], delimiter))
    else:
        ncols = len(header or ())
    names = tuple(want) + tuple(optional)
    allowed = f"{', '.join(want)}" + (f" (and {', '.join(optional)})" if optional else "")
    if columns is not None:
        usecols = _pick(path, columns, header, header_line, ncols, lines, names)
        if len(usecols) < len(want) or len(usecols) > len(names):
            n = f"{len(want)}" + (f" or {len(names)}" if optional else "")
            raise SliceFileError(
                path, f"--columns names {len(usecols)} columns; expected {n} ({allowed})"
            )
    elif header is not None:
        normed = [_norm_name(h) for h in header]
        usecols_l: list[int] = []
        for name in names:
            if name in normed:
                usecols_l.append(normed.index(name))
            elif name in want:
                raise SliceFileError(
                    path,
                    f"missing column {name!r}: the header names {', '.join(header)}; "
                    f"it must name {allowed}, or pick the columns with --columns",
                    line=header_line,
                )
        usecols = tuple(usecols_l)
    else:
        widths = (len(want), len(names)) if optional else (len(want),)
        if ncols not in widths:
            exp = " or ".join(str(w) for w in widths)
            raise SliceFileError(
                path,
                f"expected {exp} columns ({' '.join(names)}), found {ncols}; with more "
                f"columns, name them in a header line or pick them with --columns",
                line=lines[0][0],
            )
        usecols = tuple(range(ncols))
    return TableLayout(delimiter, ncols, usecols, header, header_line)


def _pick(
    path: str,
    columns: Sequence[str],
    header: tuple[str, ...] | None,
    header_line: int | None,
    ncols: int,
    lines: Sequence[tuple[int, str]],
    names: Sequence[str],
) -> tuple[int, ...]:
    out = []
    normed = [_norm_name(h) for h in header] if header else []
    for c in columns:
        if c.isdigit():
            k = int(c) - 1
            if k >= ncols:
                raise SliceFileError(
                    path,
                    f"--columns asks for column {c}, but the rows have {ncols} columns",
                    line=lines[0][0] if lines else header_line,
                )
            out.append(k)
        elif header is None:
            raise SliceFileError(
                path,
                f"--columns names column {c!r}, but the file has no header line; "
                f"pick columns by number (1 is the first)",
            )
        elif _norm_name(c) in normed:
            out.append(normed.index(_norm_name(c)))
        else:
            raise SliceFileError(
                path,
                f"missing column {c!r}: the header names {', '.join(header)}",
                line=header_line,
            )
    return tuple(out)


def parse_rows(
    path: str,
    lines: Sequence[str],
    first_lineno: int,
    layout: TableLayout,
    *,
    linenos: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Parse data lines into the layout's columns, reporting the first bad line.

    Parameters
    ----------
    path : str
        File name, for messages.
    lines : sequence of str
        Consecutive lines of the file (comments, blanks and the header line are skipped).
    first_lineno : int
        1-based line number of ``lines[0]``.
    layout : TableLayout
    linenos : bool
        Also return the line number of every row (slower).

    Returns
    -------
    values : ndarray of shape (M, len(layout.usecols))
    line_numbers : ndarray of shape (M,) or None

    Raises
    ------
    SliceFileError
        Naming the file and line of the first bad row.

    Examples
    --------
    >>> lay = TableLayout(",", 3, (0, 1))
    >>> parse_rows("a.csv", ["0,1,7", "# c", "2,3,8"], 1, lay, linenos=True)[1].tolist()
    [1, 3]
    """
    if layout.header_line is not None and first_lineno <= layout.header_line:
        skip = layout.header_line - first_lineno + 1
        lines = list(lines[skip:])
        first_lineno += skip
    fast = _parse_fast(lines, layout)
    if fast is not None:
        if not linenos:
            return fast, None
        nums = [i for i, ln in enumerate(lines, start=first_lineno) if _strip_comment(ln)]
        if len(nums) == len(fast):
            return fast, np.asarray(nums, dtype=np.int64)
    return _parse_slow(path, lines, first_lineno, layout, linenos)


def _parse_fast(lines: Sequence[str], layout: TableLayout) -> np.ndarray | None:
    if not lines:
        return np.empty((0, len(layout.usecols)))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            arr = np.loadtxt(
                lines, comments="#", delimiter=layout.delimiter, ndmin=2, dtype=np.float64
            )
    except (ValueError, UserWarning):
        return None
    if arr.size == 0:
        return np.empty((0, len(layout.usecols)))
    if arr.shape[1] != layout.ncols or not np.isfinite(arr).all():
        return None
    return np.ascontiguousarray(arr[:, list(layout.usecols)])


def _parse_slow(
    path: str,
    lines: Sequence[str],
    first_lineno: int,
    layout: TableLayout,
    want_linenos: bool,
) -> tuple[np.ndarray, np.ndarray | None]:
    rows: list[list[float]] = []
    nums: list[int] = []
    use = layout.usecols
    for lineno, raw in enumerate(lines, start=first_lineno):
        line = _strip_comment(raw)
        if not line:
            continue
        fields = _split(line, layout.delimiter)
        if len(fields) != layout.ncols:
            raise SliceFileError(
                path,
                f"expected {layout.ncols} columns as on the first row, found {len(fields)}"
                + (
                    f" (delimiter: {layout.delimiter_name})" if layout.delimiter is not None else ""
                ),
                line=lineno,
            )
        picked = [fields[k] for k in use]
        try:
            vals = [float(f) for f in picked]
        except ValueError:
            bad = next(f for f in picked if not _is_float(f))
            hint = (
                " (a decimal comma? numbers need a decimal point)"
                if re.fullmatch(r"[+-]?\d+,\d+", bad) and layout.delimiter != ","
                else ""
            )
            raise SliceFileError(path, f"non-numeric field {bad!r}{hint}", line=lineno) from None
        if not all(np.isfinite(vals)):
            raise SliceFileError(path, f"non-finite value in {line!r}", line=lineno)
        rows.append(vals)
        nums.append(lineno)
    arr = np.asarray(rows, dtype=np.float64).reshape(-1, len(use))
    return arr, (np.asarray(nums, dtype=np.int64) if want_linenos else None)


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True

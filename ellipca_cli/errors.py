"""Exception hierarchy.

Every error the library raises on purpose derives from :class:`EllipcaError`.
The CLI maps :class:`InputError` to exit code 2 and everything else to 1.
"""

from __future__ import annotations

import functools

__all__ = [
    "EllipcaError",
    "InputError",
    "InvariantError",
    "NoCurveWarning",
    "ReconstructionError",
    "SliceFileError",
]


class EllipcaError(Exception):
    """Base class of all ellipca_cli errors."""


class InputError(EllipcaError, ValueError):
    """Bad input: a file, an option or an array that does not meet the contract."""


class SliceFileError(InputError):
    """A slice file that cannot be read, with the file name and (1-based) line.

    Parameters
    ----------
    path : str
        The offending file.
    message : str
        What was expected and what was found.
    line : int or None
        1-based line number, when the problem is on one line.

    Examples
    --------
    >>> str(SliceFileError("s1.xyz", "non-numeric field 'abc'", line=3))
    "s1.xyz:3: non-numeric field 'abc'"
    """

    def __init__(self, path: str, message: str, *, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        self.message = message
        where = self.path if line is None else f"{self.path}:{line}"
        super().__init__(f"{where}: {message}")

    def __reduce__(self):  # picklable across worker processes (keyword-only line)
        return (functools.partial(SliceFileError, line=self.line), (self.path, self.message))


class ReconstructionError(EllipcaError):
    """A slice or a stack could not be reconstructed."""


class InvariantError(EllipcaError):
    """An internal guarantee (1-manifold contours, watertight mesh) was violated.

    Raised only by the checks that strict mode turns on (see :mod:`ellipca_cli.params`).
    """


class NoCurveWarning(UserWarning):
    """:func:`ellipca_cli.reconstruct` found no curve; the message says why."""

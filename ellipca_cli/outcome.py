"""The outcome of one slice of a stack: the type the pipeline's stages pass along.

A module of its own because both :mod:`ellipca_cli.stack` (which updates outcomes when
it makes the stack consistent) and :mod:`ellipca_cli.pipeline` (which makes them in the
workers and reports them) use it, and neither may import the other.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .contour import Contour
from .topology.closure import OpenEnd

__all__ = ["SliceOutcome"]


@dataclass
class SliceOutcome:
    """What became of one slice of a stack.

    A slice is ``ok`` when ``error`` is None. A failed slice (a bad sample: no closed
    contour, too few points) has ``error``; a slice whose job hit a programming error
    also has ``traceback`` (``internal``): the run then exits 1, not 3.

    Attributes
    ----------
    seconds : float
        Time spent reconstructing it (the first pass, in its worker).
    contours : list of Contour
    stats : dict
        :attr:`ellipca_cli.reconstruction.SliceResult.stats` of its reconstruction.
    crossings : list of Crossing
        Crossings split (empty after a repair).
    unclosed : list of OpenEnd
        Curves that could not close.
    trace : TraceResult or None
        The tracer's fragments, kept for the plots and for ``split=auto``.
    objects : list of int or None
        The object ID of each contour (:func:`ellipca_cli.stack.object_ids`): the same
        body keeps its ID from slice to slice; None for an open curve.
    error : str or None
        Why it failed, e.g. ``"ReconstructionError: no closed contour"``.
    traceback : str or None
        The worker's traceback of a programming error.
    repaired_from : int or None
        Index (in the stack) of the neighbour whose contours served as the prior of a
        repair (:func:`ellipca_cli.stack.repair_from_neighbours`).
    contours_before : int or None
        Closed contours before that repair.
    fill_reason : str or None
        Why the slice's own sample failed, when ``--fill-missing`` then reconstructed it
        from its neighbours' points (its Slice is then ``filled``).

    Examples
    --------
    >>> SliceOutcome(0.1, error="ReconstructionError: no closed contour").ok
    False
    """

    seconds: float
    contours: list[Contour] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)
    crossings: list[Any] = field(default_factory=list)
    unclosed: list[OpenEnd] = field(default_factory=list)
    trace: Any = None
    objects: list[int | None] = field(default_factory=list)
    error: str | None = None
    traceback: str | None = None
    repaired_from: int | None = None
    contours_before: int | None = None
    fill_reason: str | None = None

    @property
    def ok(self) -> bool:
        """Whether the slice was reconstructed (has contours to loft)."""
        return self.error is None

    @property
    def internal(self) -> bool:
        """Whether the slice's job hit a programming error (a bug, exit 1)."""
        return self.traceback is not None

"""Integration of traced fragments into a 1-manifold (paper, "Integration of PL fragments").

The stages, one module each, in the order :func:`integrate` runs them:

- :mod:`~ellipca_cli.topology.curves`: the working curve type ``(vertices, closed)``
  and small helpers shared by the stages.
- :mod:`~ellipca_cli.topology.join`: fragment ends that meet are joined (Fig. 4(c)).
- :mod:`~ellipca_cli.topology.closure`: free ends paired globally and bridged where the
  sample supports it (gaps, corners, slot bottoms); forced closure for stacks, with
  what stays open reported (:class:`OpenEnd`). The bridges' shapes, support and cost
  are in :mod:`~ellipca_cli.topology.bridges`.
- :mod:`~ellipca_cli.topology.corners`: corners the trace rounded are put back where
  their straight sides meet.
- :mod:`~ellipca_cli.topology.sections`: sections too small to trace, and loops
  tighter than the support, get fitted loops.
- :mod:`~ellipca_cli.topology.cleanup`: stretches traced twice, spurs, the final guard
  and the 1-manifold check.
- :mod:`~ellipca_cli.topology.crossings`: crossings found and split through an arc
  graph (Fig. 4(d)).
- :mod:`~ellipca_cli.topology.integrate`: the whole integration, orientation and
  nesting.

The per-slice entry points (trace, integrate, refine) are in
:mod:`ellipca_cli.reconstruction`; the stack-level reconstruction with a neighbouring
slice as a prior lives in :mod:`ellipca_cli.stack`.
"""

from .cleanup import check_manifold, drop_redundant
from .closure import ClosureResult, OpenEnd, close_curves
from .corners import sharpen_corners
from .crossings import Arc, ArcGraph, Crossing, find_crossings, resolve_crossings
from .curves import Curve
from .integrate import IntegrationResult, integrate
from .join import join_fragments
from .sections import fit_small_sections, fit_sparse_sections, refit_small_rings

__all__ = [
    "Arc",
    "ArcGraph",
    "ClosureResult",
    "Crossing",
    "Curve",
    "IntegrationResult",
    "OpenEnd",
    "check_manifold",
    "close_curves",
    "drop_redundant",
    "find_crossings",
    "fit_small_sections",
    "fit_sparse_sections",
    "integrate",
    "join_fragments",
    "refit_small_rings",
    "resolve_crossings",
    "sharpen_corners",
]

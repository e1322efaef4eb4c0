"""ellipca_cli: noisy planar slice samples to 1-manifold contours and watertight meshes."""

from ._version import __version__
from .contour import Contour
from .errors import EllipcaError, InputError, InvariantError, ReconstructionError, SliceFileError
from .params import TopologyParams, TraceParams
from .trace import Fragment, TraceResult, trace

__all__ = [
    "Contour",
    "EllipcaError",
    "Fragment",
    "InputError",
    "InvariantError",
    "ReconstructionError",
    "SliceFileError",
    "TopologyParams",
    "TraceParams",
    "TraceResult",
    "__version__",
    "trace",
]

"""ellipca_cli: noisy planar slice samples to 1-manifold contours and watertight meshes.

The public API: :func:`reconstruct` (one slice → contours), :func:`trace` (Algorithm 1
alone), :func:`loft` (contour stack → mesh), :func:`read_stack` / :func:`read_slice`
(files → points), :func:`open_cloud` / :func:`slice_cloud_file` (a 3D cloud → a stack of
slice files with its frame, ``ellipca slice``). The whole pipeline (``ellipca run``) is
:func:`ellipca_cli.pipeline.run_stack`.
"""

from ._version import __version__
from .clouds import Cloud, open_cloud, slice_cloud_file
from .contour import Contour
from .errors import (
    EllipcaError,
    InputError,
    InvariantError,
    NoCurveWarning,
    ReconstructionError,
    SliceFileError,
)
from .io import read_contours_csv, read_slice, read_stack, write_contours_csv
from .loft import LoftResult, loft, mesh_summary
from .params import CapMode, LoftMethod, LoftParams, SplitMode, TopologyParams, TraceParams
from .reconstruction import reconstruct, reconstruct_slice
from .slicing import Frame, SliceAxis, SliceParams, SlicingResult, slice_cloud
from .trace import Fragment, TraceResult, trace

__all__ = [
    "CapMode",
    "Cloud",
    "Contour",
    "EllipcaError",
    "Fragment",
    "Frame",
    "InputError",
    "InvariantError",
    "LoftMethod",
    "LoftParams",
    "LoftResult",
    "NoCurveWarning",
    "ReconstructionError",
    "SliceAxis",
    "SliceFileError",
    "SliceParams",
    "SlicingResult",
    "SplitMode",
    "TopologyParams",
    "TraceParams",
    "TraceResult",
    "__version__",
    "loft",
    "mesh_summary",
    "open_cloud",
    "read_contours_csv",
    "read_slice",
    "read_stack",
    "reconstruct",
    "reconstruct_slice",
    "slice_cloud",
    "slice_cloud_file",
    "trace",
    "write_contours_csv",
]

"""The ``ellipca`` command line: thin click commands, one library call each.

Exit codes: 0 success; 1 internal error; 2 bad input or usage; 3 some slices failed
(``run``); 130 interrupted.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import sys
from pathlib import Path

import click

from ._version import __version__
from .errors import EllipcaError, InputError, ReconstructionError

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_PARTIAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def _fail(msg: str, code: int) -> None:
    click.echo(f"ellipca: error: {msg}", err=True)
    sys.exit(code)


class _Group(click.Group):
    """Maps library errors to one-line messages and exit codes."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except InputError as err:
            _fail(str(err), EXIT_INPUT)
        except ReconstructionError as err:
            _fail(str(err), EXIT_PARTIAL)
        except EllipcaError as err:
            _fail(str(err), EXIT_INTERNAL)
        except KeyboardInterrupt:
            click.echo("ellipca: interrupted", err=True)
            sys.exit(EXIT_INTERRUPTED)


def _trace_options(f):
    opts = [
        click.option(
            "--delta",
            type=float,
            default=None,
            help="Sampling interval δ along the curve, in input units [default: estimated].",
        ),
        click.option(
            "--noise",
            type=float,
            default=None,
            help="Noise as an absolute half-width of the noise band, in input units (not "
            "synth's K in δn) [default: estimated].",
        ),
        click.option(
            "--radius",
            type=float,
            default=None,
            help="Support radius R = α, in input units [default: max(5δ, 3.5·noise)].",
        ),
        click.option(
            "--step",
            type=float,
            default=0.5,
            show_default=True,
            help="Step λ along the tangent, as a fraction of R.",
        ),
        click.option(
            "--lower-bound",
            type=float,
            default=None,
            help="Lower_Bound on ρ [default: from the sample's typical ρ].",
        ),
        click.option(
            "--max-trials",
            type=click.IntRange(1, 10),
            default=10,
            show_default=True,
            help="Max_Trials: supports tried per step (disk + flattenings).",
        ),
        click.option(
            "--split",
            type=click.Choice(["auto", "left", "right"]),
            default="auto",
            show_default=True,
            help="Crossing reconnection (left keeps directions).",
        ),
        click.option(
            "--refine/--no-refine",
            default=True,
            show_default=True,
            help="Move every final vertex onto a local parabola fit of its points, so "
            "contours sit on the curve, not inside its bends.",
        ),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _loft_options(f):
    """Add the lofting options shared by ``loft`` and ``run``."""
    f = click.option(
        "--proximity",
        is_flag=True,
        help="Also match contours of consecutive slices that do not overlap but are close.",
    )(f)
    f = click.option(
        "--caps",
        type=click.Choice(["dome", "flat"]),
        default="dome",
        show_default=True,
        help="How the ends are closed: dome (inward offsets beyond the end slice, as far "
        "as the shrinking of the section predicts) or flat (a cap in the end slice).",
    )(f)
    return click.option(
        "--method",
        type=click.Choice(["tile", "sdf"]),
        default="tile",
        show_default=True,
        help="tile: arc-length tiling between matched contours, with branching; sdf: "
        "shape-based interpolation and marching cubes.",
    )(f)


class _Floats(click.ParamType):
    """Comma-separated floats, a fixed number of them (``--range -5,5``)."""

    def __init__(self, n: int, metavar: str) -> None:
        self.n = n
        self.name = metavar

    def get_metavar(self, param, ctx=None) -> str:
        return self.name

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        try:
            out = tuple(float(v) for v in str(value).split(","))
        except ValueError:
            out = ()
        if len(out) != self.n:
            self.fail(f"expected {self.n} comma-separated numbers ({self.name}), got {value!r}")
        return out


def _slice_options(prefix: str):
    """Add the slicing options of ``slice`` (``prefix=""``) and ``run`` (``"slice-"``)."""
    pre = f"--{prefix}"
    key = prefix.replace("-", "_")

    def deco(f):
        opts = [
            click.option(
                f"{pre}axis",
                f"{key}axis",
                type=click.Choice(["x", "y", "z", "auto"]),
                default="z",
                show_default=True,
                help="Normal of the planes: a world axis, or auto (the axis of largest extent).",
            ),
            click.option(
                f"{pre}normal",
                f"{key}normal",
                type=_Floats(3, "NX,NY,NZ"),
                default=None,
                help="Normal of the planes in any direction (instead of the axis).",
            ),
            click.option(
                f"{pre}spacing",
                f"{key}spacing",
                type=click.FloatRange(min=0, min_open=True),
                default=None,
                help="Distance H between planes (or give the count).",
            ),
            click.option(
                f"{pre}count",
                f"{key}count",
                type=click.IntRange(1, None),
                default=None,
                help="Number of planes, spread over the range (or give the spacing).",
            ),
            click.option(
                f"{pre}thickness",
                f"{key}thickness",
                type=click.FloatRange(min=0, min_open=True),
                default=None,
                help="Slab thickness T around each plane [default: 1.5 × the cloud's median "
                "nearest-neighbour spacing, estimated and printed].",
            ),
            click.option(
                f"{pre}range",
                f"{key}range",
                type=_Floats(2, "A,B"),
                default=None,
                help="First and last plane levels along the normal, in input units "
                "[default: the cloud's extent, planes kept off its tips].",
            ),
        ]
        for o in reversed(opts):
            f = o(f)
        return f

    return deco


def _columns_option(f):
    return click.option(
        "--columns",
        type=str,
        default=None,
        help="Columns of text files: header names or 1-based numbers, x,y[,z] in this "
        "order (e.g. 1,2,3 or East,North,Height) [default: the header's x, y, z; other "
        "columns are ignored].",
    )(f)


def _slice_params(kw: dict, prefix: str = ""):
    from .slicing import SliceParams

    v = {k: kw.pop(f"{prefix}{k}") for k in ("axis", "normal", "spacing", "count", "thickness")}
    rng = kw.pop(f"{prefix}range")
    opt = f"--{prefix.replace('_', '-')}"
    if v["spacing"] is None and v["count"] is None:
        raise click.UsageError(
            f"give the distance between planes ({opt}spacing H) or their number ({opt}count N)"
        )
    if v["spacing"] is not None and v["count"] is not None:
        raise click.UsageError(f"{opt}spacing and {opt}count exclude each other")
    return SliceParams(range=rng, **v)


def _bar(enabled: bool):
    """Return a ``progress(iterable, desc)`` callback drawing tqdm bars on stderr."""
    from tqdm import tqdm

    def show(it, desc):
        return tqdm(it, desc=desc, disable=not enabled, file=sys.stderr, leave=False)

    return show


def _describe_slicing(rec: dict) -> str:
    planes = rec["planes"]
    written = sum(1 for p in planes if p["file"])
    t = rec["thickness"]
    how = (
        f"1.5 × the median nearest-neighbour spacing {rec['nn_spacing']:.4g}, estimated"
        if rec["thickness_estimated"]
        else "given"
    )
    axis = (
        rec["axis"]
        if rec["axis"] != "normal"
        else "normal " + ",".join(f"{c:.4g}" for c in rec["frame"]["normal"])
    )
    lv = [p["level"] for p in planes]
    empty = len(planes) - written
    return (
        f"{rec['source']['path']}: {rec['source']['points']} points; {len(planes)} planes "
        f"along {axis}, {rec['spacing']:.4g} apart, from {lv[0]:.6g} to {lv[-1]:.6g}; "
        f"thickness {t:.4g} ({how}); {written} slice files"
        + (f" ({empty} slabs with fewer than 3 points skipped)" if empty else "")
    )


def _params(kw: dict):
    from .params import TopologyParams, TraceParams

    tp = TraceParams(
        delta=kw.pop("delta"),
        noise=kw.pop("noise"),
        radius=kw.pop("radius"),
        step=kw.pop("step"),
        lower_bound=kw.pop("lower_bound"),
        max_trials=kw.pop("max_trials"),
    )
    gp = TopologyParams(split=kw.pop("split"), refine=kw.pop("refine"))
    return tp, gp


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="ellipca")
@click.option("-v", "--verbose", count=True, help="More log output on stderr (-v info, -vv debug).")
@click.option(
    "-q",
    "--quiet",
    is_flag=True,
    help="No progress bars, summary or log messages (failures, curves left open and "
    "gap warnings are still reported).",
)
@click.pass_context
def main(ctx: click.Context, verbose: int, quiet: bool) -> None:
    """Noisy planar slice samples to 1-manifold contours and watertight meshes.

    Lengths are in the input's units throughout, except for ``synth``, whose
    --spacing δn and --noise K (in δn) define a synthetic sample.
    """
    level = (
        logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    )
    logging.basicConfig(
        level=level, format="ellipca: %(levelname)s: %(message)s", stream=sys.stderr
    )
    ctx.obj = {"quiet": quiet}


@main.command(short_help="Write a synthetic Hand/Pelvis/Skull-like stack and its truth.")
@click.argument("name", type=click.Choice(["hand", "pelvis", "skull"]))
@click.option(
    "-o",
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Output folder.",
)
@click.option(
    "--slices",
    type=click.IntRange(2, None),
    default=None,
    help="Number of slices [default: the model's].",
)
@click.option(
    "--spacing",
    type=click.FloatRange(min=0, min_open=True),
    default=1.0,
    show_default=True,
    help="Nominal sampling interval δn along the curves.",
)
@click.option(
    "--noise",
    type=click.FloatRange(0, 6),
    default=1.0,
    show_default=True,
    help="Noise level K in units of δn (paper: 1..6): the half-width is K·δn.",
)
@click.option(
    "--noise-model",
    type=click.Choice(["uniform", "gaussian"]),
    default="uniform",
    show_default=True,
    help="uniform: U(-Kδn, Kδn) along the normal; gaussian: isotropic, σ = Kδn/2 per axis.",
)
@click.option(
    "--outliers",
    type=click.FloatRange(0, 1),
    default=0.0,
    show_default=True,
    help="Fraction of outlier points.",
)
@click.option(
    "--seed", type=int, default=0, show_default=True, help="Random seed (same seed, same files)."
)
@click.option("--no-mesh", is_flag=True, help="Skip the (slower) true mesh.")
@click.option("--force", is_flag=True, help="Replace an existing output folder.")
def synth(name, out, slices, spacing, noise, noise_model, outliers, seed, no_mesh, force):
    """Write a synthetic Hand/Pelvis/Skull-like stack with its ground truth."""
    from .synth import write_synthetic_stack

    if out.exists() and not force:
        raise InputError(f"{out}: output folder exists; use --force to replace it")
    m = write_synthetic_stack(
        name,
        out,
        slices=slices,
        spacing=spacing,
        noise=noise,
        noise_model=noise_model,
        outliers=outliers,
        seed=seed,
        with_mesh=not no_mesh,
    )
    click.echo(
        f"wrote {m['slices']} slices of {name} to {out} "
        f"(contours per slice: {m['expected_contours']})",
        err=True,
    )


@main.command(short_help="Reconstruct the contours of one slice file.")
@click.argument("slice_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Contour CSV to write.",
)
@click.option(
    "--plot",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write a figure (PNG) of points, supports and contours.",
)
@click.option("--z", "z_level", type=float, default=None, help="z of a 2-column file [default: 0].")
@click.option(
    "--closed",
    is_flag=True,
    help="Close every curve, as for a slice of a stack of closed sections: free ends are "
    "paired and bridged where the sample supports it, and a curve that still cannot "
    "close is reported on stderr with its end points and why [default: open curves "
    "are kept open].",
)
@click.option("--force", is_flag=True, help="Replace existing output files.")
@_columns_option
@_trace_options
def contours(slice_file, out, plot, z_level, closed, force, columns, **kw):
    """Reconstruct the contours of one slice file."""
    from .io import read_slice, write_contours_csv
    from .pipeline import describe_unclosed, unclosed_entries
    from .reconstruction import reconstruct_slice
    from .tables import parse_columns

    try:
        cols = parse_columns(columns)
    except ValueError as err:
        raise click.BadParameter(str(err), param_hint="--columns") from None

    for p in (out, plot):
        if p is not None and p.exists() and not force:
            raise InputError(f"{p}: exists; use --force to replace it")
    tp, gp = _params(kw)
    gp = dataclasses.replace(gp, closed=closed)
    s = read_slice(slice_file, columns=cols)
    res = reconstruct_slice(s.points, trace_params=tp, topology_params=gp)
    z = s.z if s.z is not None else (z_level or 0.0)
    if plot is not None:
        from .plot import plot_slice

        plot_slice(
            plot,
            s.points,
            res.contours,
            fragments=res.trace.fragments,
            crossings=res.integration.crossings,
            title=f"{slice_file.name}: {len(res.contours)} contour"
            + ("" if len(res.contours) == 1 else "s"),
        )
    write_contours_csv(out, res.contours, z)
    st = res.stats
    click.echo(
        f"{slice_file}: {st['contours_closed']} closed, {st['contours_open']} open "
        f"contours; {st['crossings_split']} crossings split; "
        f"δ={st['delta']:.4g} noise={st['noise']:.4g}"
        + (
            f" (traced at {st['coarse']:g}× the estimated δ {st['delta'] / st['coarse']:.4g}: "
            "the first trace left a curve open or found none)"
            if st.get("coarse", 1.0) > 1.0
            else ""
        ),
        err=True,
    )
    unclosed = unclosed_entries(res.integration.unclosed)
    if unclosed:
        click.echo(
            f"ellipca: slice {slice_file} (z={z:g}): {describe_unclosed(unclosed)}", err=True
        )


@main.command(short_help="Loft contour CSV files or a DICOM RTSTRUCT into a mesh.")
@click.argument("source", type=str)
@click.option(
    "-o",
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Mesh file (.stl .ply .obj .off .glb).",
)
@click.option(
    "--roi",
    default=None,
    help="With a DICOM RTSTRUCT SOURCE: the structure (ROI Name) to loft.",
)
@click.option(
    "--list-rois",
    is_flag=True,
    help="With a DICOM RTSTRUCT SOURCE: list its structures and exit.",
)
@_loft_options
@click.option("--force", is_flag=True, help="Replace an existing mesh file.")
def loft(source, out, roi, list_rois, method, caps, proximity, force):
    """Loft contours into a mesh.

    SOURCE is a folder of contour CSV files (one per slice) or a DICOM RTSTRUCT file
    (.dcm; needs the extra ellipca-cli[dicom]) with --roi NAME.
    """
    from .io import read_contours_dir, write_mesh
    from .loft import loft as do_loft
    from .loft import mesh_summary
    from .params import LoftParams

    dicom = not Path(source).is_dir() and Path(source).suffix.lower() in (".dcm", ".dicom")
    if (roi is not None or list_rois) and not dicom:
        raise click.UsageError("--roi and --list-rois need a DICOM RTSTRUCT file (.dcm)")
    if list_rois:
        from .rtstruct import list_rois as do_list

        for r in do_list(source):
            click.echo(
                f"{r.number}\t{r.name}\t{r.closed_contours} closed planar contours"
                + (f", {r.other_contours} others (ignored)" if r.other_contours else "")
            )
        return
    if out is None:
        raise click.UsageError("missing option '-o' / '--out'")
    if dicom and roi is None:
        raise click.UsageError("a DICOM RTSTRUCT needs --roi NAME (see --list-rois)")
    if out.exists() and not force:
        raise InputError(f"{out}: exists; use --force to replace it")
    if dicom:
        from .rtstruct import read_rtstruct

        cs, z = read_rtstruct(source, roi)
    else:
        cs, z, _ = read_contours_dir(source)
    res = do_loft(cs, z, params=LoftParams(method=method, caps=caps, proximity=proximity))
    write_mesh(out, res.mesh)
    s = mesh_summary(res.mesh)
    for d in res.dropped:
        click.echo(
            f"ellipca: warning: slice {d.slice} (z={d.z:g}) left out of the mesh: {d.reason}",
            err=True,
        )
    for f in res.cap_fallbacks:
        click.echo(
            f"ellipca: warning: dome cap at slice {f.slice} (z={f.z:g}, {f.side}) closed "
            f"flat: {f.reason}",
            err=True,
        )
    click.echo(
        f"{out}: {s['vertices']} vertices, {s['faces']} faces, "
        f"watertight={s['watertight']}, bodies={s['bodies']}, "
        f"euler={s['euler_number']}, volume={s['volume']:.6g}"
    )


@main.command("slice", short_help="Cut a 3D point cloud into a stack of slice files.")
@click.argument("cloud", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Output folder: one slice file per slab, and slicing.json.",
)
@_slice_options("")
@_columns_option
@click.option("--force", is_flag=True, help="Replace an existing output folder.")
@click.pass_context
def slice_(ctx, cloud, out, columns, force, **kw):
    """Cut a 3D point cloud into a stack of slices for ``ellipca run``.

    CLOUD is .xyz/.txt/.csv, .npy (N, 3), .ply, .las/.laz (with the extra 'las'), or a
    mesh (.stl .obj .off .glb, whose vertices are used). Each slab of the given
    thickness around a plane is projected onto the plane and written to OUT as one
    file, in the slice frame (u v w); OUT/slicing.json records the frame, the planes,
    the thickness and the source, so that ``ellipca run OUT`` puts its contours and
    mesh back on the cloud.
    """
    from .clouds import slice_cloud_file
    from .tables import parse_columns

    params = _slice_params(kw)
    try:
        cols = parse_columns(columns)
    except ValueError as err:
        raise click.BadParameter(str(err), param_hint="--columns") from None
    show = _bar(not ctx.obj["quiet"] and sys.stderr.isatty())
    rec = slice_cloud_file(cloud, out, params, columns=cols, force=force, progress=show)
    if rec["source"]["note"]:
        click.echo(f"ellipca: note: {rec['source']['note']}", err=True)
    click.echo(f"{_describe_slicing(rec)}; wrote {out}", err=True)


class _RunCommand(click.Command):
    """``run``: its ``--plots`` takes an optional level, which must not swallow INPUT."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        # a bare `--plots` not followed by a level is `--plots=basic`: else click would
        # take the next word (`--plots STACK -o OUT`) as the level and reject it
        levels = ("basic", "full")
        args = [
            "--plots=basic"
            if a == "--plots" and (args[i + 1 : i + 2] or [""])[0] not in levels
            else a
            for i, a in enumerate(args)
        ]
        return super().parse_args(ctx, args)


@main.command(cls=_RunCommand, short_help="Reconstruct a stack: contours, a mesh, a report, plots.")
@click.argument("input_", metavar="INPUT", type=str)
@click.option(
    "-o",
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Output folder.",
)
@click.option(
    "--workers",
    type=click.IntRange(1, None),
    default=None,
    help="Worker processes [default: CPU count].",
)
@click.option(
    "--scheduler",
    type=str,
    default=None,
    help="Dask scheduler address (tcp://HOST:8786), or 'local' for a LocalCluster of "
    "--workers workers [default: no Dask, a local process pool].",
)
@click.option(
    "--mesh-format",
    type=click.Choice(["stl", "ply", "obj", "off", "glb"]),
    default="stl",
    show_default=True,
    help="File format of OUTDIR/mesh.<fmt>.",
)
@_loft_options
@click.option(
    "--plots",
    type=click.Choice(["basic", "full"]),
    is_flag=False,
    flag_value="basic",
    default=None,
    metavar="[=basic|full]",
    help="Write OUTDIR/plots: a figure per slice (points, contours by object, split "
    "crossings), the stack and a mesh render. --plots=full also draws the tracer's disk "
    "and ellipse supports as a thin overlay (slower).",
)
@click.option(
    "--fill-missing",
    is_flag=True,
    help="Insert a slice where the input's z spacing shows a gap of exactly one slice, "
    "from its neighbours' points projected onto it. A slice that fails to reconstruct "
    "between two that did is filled the same way (named on stderr, fill_reason in "
    "report.json, exit 3); one that still fails is skipped and lofted across.",
)
@click.option(
    "--repair/--no-repair",
    default=True,
    show_default=True,
    help="Reconstruct a slice again with a neighbour as prior where the two do not "
    "correspond one to one.",
)
@click.option(
    "--strict",
    is_flag=True,
    help="Stop at the first slice file that cannot be read or slice that cannot be "
    "reconstructed (exit 3, nothing written).",
)
@click.option("--force", is_flag=True, help="Replace an existing output folder.")
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="Print a JSON summary on stdout (out, exit_code, slices, ok, failed, mesh, ...).",
)
@click.option(
    "-q",
    "--quiet",
    "quiet_run",
    is_flag=True,
    help="No progress bars or summary (failures, curves left open and gap warnings are "
    "still reported).",
)
@click.option(
    "--z-spacing",
    type=click.FloatRange(min=0, min_open=True),
    default=1.0,
    show_default=True,
    help="Slice spacing of 2-column files, in input units (z = z0 + i · spacing).",
)
@click.option(
    "--z0",
    type=float,
    default=0.0,
    show_default=True,
    help="z of the first 2-column file, in input units.",
)
@click.option(
    "--z-tolerance",
    type=float,
    default=None,
    help="Largest z deviation within a 3-column slice file, in input units [default: 1e-3 "
    "of the stack's z spacing].",
)
@_columns_option
@_slice_options("slice-")
@_trace_options
@click.pass_context
def run(
    ctx,
    input_,
    out,
    workers,
    scheduler,
    mesh_format,
    method,
    caps,
    proximity,
    plots,
    fill_missing,
    repair,
    strict,
    force,
    as_json,
    quiet_run,
    z_spacing,
    z0,
    z_tolerance,
    columns,
    **kw,
):
    """Reconstruct a stack of slice files: contours, a mesh, a report (and plots).

    Every slice is reconstructed as closed sections: free ends are paired and bridged
    where the sample supports it. A curve that still cannot close is listed in
    report.json (``unclosed``: end points and reason) and on stderr; a slice fails only
    when it has no closed contour.

    INPUT is a folder of slice files, a glob ('scans/*.xyz'; slice files only) or one
    file of x,y,z rows. It may also be a 3D point cloud (as for ``ellipca slice``) with
    --slice-spacing H or --slice-count N: it is sliced into OUT/slices, then run, and
    the contours and mesh are written in the cloud's coordinates (as for a folder
    made by ``ellipca slice``, whose slicing.json is read). Open contours are not
    lofted.

    \b
    Exit codes:
      0 every slice reconstructed, mesh written;
      3 OUTDIR written but incomplete: a slice file could not be read (a bad row in
        one file of a folder) or a slice not reconstructed (the mesh is lofted from
        the others, or with --fill-missing it is filled from its neighbours), or no
        mesh could be lofted; report.json says which and why
        (with --strict the first such failure stops the run, nothing written);
      2 bad input or usage, nothing written: an option, an existing OUTDIR, an input
        with no readable slice file (each rejected file is named with its reason);
      1 internal error (a bug): OUTDIR written, the traceback in report.json;
      130 interrupted, nothing written.
    """  # noqa: D301 (click's \b keeps the exit-code lines as they are)
    from .params import LoftParams, RunConfig
    from .pipeline import run_cloud, run_stack
    from .tables import parse_columns

    try:
        cols = parse_columns(columns)
    except ValueError as err:
        raise click.BadParameter(str(err), param_hint="--columns") from None
    sliced = kw["slice_spacing"] is not None or kw["slice_count"] is not None
    others = [
        f"--slice-{k}"
        for k in ("axis", "normal", "thickness", "range")
        if ctx.get_parameter_source(f"slice_{k}") is click.core.ParameterSource.COMMANDLINE
    ]
    slicing = _slice_params(kw, "slice_") if sliced else None
    if not sliced:
        for k in ("axis", "normal", "spacing", "count", "thickness", "range"):
            kw.pop(f"slice_{k}")
        if others:
            raise click.UsageError(
                f"{', '.join(others)} slice a cloud: give --slice-spacing H or --slice-count N"
            )
    tp, gp = _params(kw)
    quiet = ctx.obj["quiet"] or quiet_run
    if quiet_run:
        logging.getLogger().setLevel(logging.ERROR)
    cfg = RunConfig(
        trace=tp,
        topology=gp,
        loft=LoftParams(method=method, caps=caps, proximity=proximity),
        mesh_format=mesh_format,
        workers=workers,
        scheduler=scheduler,
        plots=plots,
        fill=fill_missing,
        repair=repair,
        strict=strict,
        force=force,
        progress=not quiet and sys.stderr.isatty(),
        z_spacing=z_spacing,
        z0=z0,
        z_tolerance=z_tolerance,
        columns=cols,
    )
    if slicing is not None:
        outcome = run_cloud(input_, out, slicing, cfg)
    else:
        outcome = run_stack(input_, out, cfg)
    rep = outcome.report
    note = (rep.get("slicing") or {}).get("source", {}).get("note")
    if note:
        click.echo(f"ellipca: note: {note}", err=True)
    summary = {
        "out": str(out),
        "exit_code": outcome.exit_code,
        **rep["summary"],
        "mesh": rep.get("mesh"),
        "seconds": rep["seconds"]["total"],
        "failed_slices": [s["stem"] for s in rep["slices"] if s["status"] != "ok"],
        # failed, then filled from their neighbours (--fill-missing)
        "filled_slices": [s["stem"] for s in rep["slices"] if s.get("fill_reason")],
    }
    if as_json:
        click.echo(json.dumps(summary, sort_keys=True))
    if not quiet:
        m = rep.get("mesh") or {}
        click.echo(
            f"{out}: {rep['summary']['ok']}/{rep['summary']['slices']} slices ok; "
            f"mesh watertight={m.get('watertight')} bodies={m.get('bodies')} "
            f"euler={m.get('euler_number')} in {rep['seconds']['total']:.2f}s",
            err=True,
        )
    # outcomes, not progress: shown under -q too, each once
    for line in _outcome_lines(rep, out):
        click.echo(line, err=True)
    sys.exit(outcome.exit_code)


def _outcome_lines(rep: dict, out: Path) -> list[str]:
    """Return the lines a run prints whatever -q says: failures, open curves, gaps, mesh."""
    from .pipeline import describe_unclosed

    lines = []
    for s in rep["slices"]:
        where = f"{s['file']}:{s['line']}" if s.get("line") else str(s["file"])
        at = f" (z={s['z']:g})" if s.get("z") is not None and "line" not in s else ""
        if s["status"] == "failed":
            lines.append(f"ellipca: slice failed: {where}{at}: {s['error']}")
        elif s["status"] == "internal_error":
            lines.append(
                f"ellipca: internal error in slice {where}{at}: {s['error']} (a bug; the "
                f"traceback is in {out / 'report.json'})"
            )
        elif s.get("fill_reason"):
            lines.append(
                f"ellipca: slice failed: {where}{at}: {s['fill_reason']}; filled from its "
                "neighbours' points (--fill-missing)"
            )
        elif s.get("unclosed"):
            lines.append(f"ellipca: slice {where}{at}: {describe_unclosed(s['unclosed'])}")
    for g in rep.get("gaps", []):
        a, b = g["from"], g["to"]
        why = (
            f" ({len(g['failed_slices'])} failed slice(s) in between: "
            f"{', '.join(g['failed_slices'])})"
            if g["failed_slices"]
            else ""
        )
        lines.append(
            f"ellipca: warning: gap in z from {a['z']:g} ({a['stem']}) to {b['z']:g} "
            f"({b['stem']}), {b['z'] - a['z']:g} against a spacing of {g['spacing']:g}{why}; "
            f"lofted straight across"
        )
    m = rep.get("mesh") or {}
    if "error" in m:
        kind = "internal error" if "traceback" in m else "error"
        lines.append(f"ellipca: {kind}: no mesh written: {m['error']}")
    return lines

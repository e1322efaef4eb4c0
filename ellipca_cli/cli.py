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
            help="Sampling interval δ along the curve [default: estimated].",
        ),
        click.option(
            "--noise", type=float, default=None, help="Noise half-width [default: estimated]."
        ),
        click.option(
            "--radius",
            type=float,
            default=None,
            help="Support radius R = α [default: max(5δ, 3.5·noise)].",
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
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _loft_options(f):
    """Add the lofting options shared by ``loft`` and ``run``."""
    f = click.option(
        "--proximity", is_flag=True, help="Match non-overlapping consecutive sections."
    )(f)
    f = click.option(
        "--caps", type=click.Choice(["dome", "flat"]), default="dome", show_default=True
    )(f)
    return click.option(
        "--method", type=click.Choice(["tile", "sdf"]), default="tile", show_default=True
    )(f)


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
    gp = TopologyParams(split=kw.pop("split"))
    return tp, gp


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="ellipca")
@click.option("-v", "--verbose", count=True, help="More log output on stderr.")
@click.option(
    "-q",
    "--quiet",
    is_flag=True,
    help="No progress bars or log messages (failed slices and curves left open are "
    "still reported).",
)
@click.pass_context
def main(ctx: click.Context, verbose: int, quiet: bool) -> None:
    """Noisy planar slice samples to 1-manifold contours and watertight meshes."""
    level = (
        logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    )
    logging.basicConfig(
        level=level, format="ellipca: %(levelname)s: %(message)s", stream=sys.stderr
    )
    ctx.obj = {"quiet": quiet}


@main.command()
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
    help="Noise level K in units of δn (paper: 1..6).",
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
@click.option("--seed", type=int, default=0, show_default=True)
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


@main.command()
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
@_trace_options
def contours(slice_file, out, plot, z_level, closed, force, **kw):
    """Reconstruct the contours of one slice file."""
    from .io import read_slice, write_contours_csv
    from .pipeline import describe_unclosed, unclosed_entries
    from .topology import reconstruct_slice

    for p in (out, plot):
        if p is not None and p.exists() and not force:
            raise InputError(f"{p}: exists; use --force to replace it")
    tp, gp = _params(kw)
    gp = dataclasses.replace(gp, closed=closed)
    s = read_slice(slice_file)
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
            title=f"{slice_file.name}: {len(res.contours)} contours",
        )
    write_contours_csv(out, res.contours, z)
    st = res.stats
    click.echo(
        f"{slice_file}: {st['contours_closed']} closed, {st['contours_open']} open "
        f"contours; {st['crossings_split']} crossings split; "
        f"δ={st['delta']:.4g} noise={st['noise']:.4g}",
        err=True,
    )
    unclosed = unclosed_entries(res.integration.unclosed)
    if unclosed:
        click.echo(
            f"ellipca: slice {slice_file} (z={z:g}): {describe_unclosed(unclosed)}", err=True
        )


@main.command()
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


@main.command()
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
    help="Dask scheduler address, or 'local' for a local cluster.",
)
@click.option(
    "--mesh-format",
    type=click.Choice(["stl", "ply", "obj", "off", "glb"]),
    default="stl",
    show_default=True,
)
@_loft_options
@click.option("--plots", is_flag=True, help="Write per-slice, stack and mesh figures.")
@click.option("--fill-missing", is_flag=True, help="Fill one-slice gaps by projection.")
@click.option(
    "--repair/--no-repair",
    default=True,
    show_default=True,
    help="Reconstruct a slice again with a neighbour as prior where the two do not "
    "correspond one to one.",
)
@click.option("--strict", is_flag=True, help="Stop at the first failed slice (exit 3).")
@click.option("--force", is_flag=True, help="Replace an existing output folder.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
@click.option(
    "-q",
    "--quiet",
    "quiet_run",
    is_flag=True,
    help="No progress bars or summary (failed slices and curves left open are still reported).",
)
@click.option(
    "--z-spacing",
    type=click.FloatRange(min=0, min_open=True),
    default=1.0,
    show_default=True,
    help="Slice spacing of 2-column files.",
)
@click.option(
    "--z0", type=float, default=0.0, show_default=True, help="z of the first 2-column file."
)
@click.option(
    "--z-tolerance",
    type=float,
    default=None,
    help="Allowed z variation within a slice [default: 1e-3 of the spacing].",
)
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
    **kw,
):
    """Reconstruct a stack of slice files: contours, a mesh, a report (and plots).

    Every slice is reconstructed as closed sections: free ends are paired and bridged
    where the sample supports it. A curve that still cannot close is listed in
    report.json (``unclosed``: end points and reason) and on stderr; a slice fails only
    when it has no closed contour.
    """
    from .params import LoftParams
    from .pipeline import describe_unclosed, run_stack

    tp, gp = _params(kw)
    quiet = ctx.obj["quiet"] or quiet_run
    if quiet_run:
        logging.getLogger().setLevel(logging.ERROR)
    outcome = run_stack(
        input_,
        out,
        trace_params=tp,
        topology_params=gp,
        loft_params=LoftParams(method=method, caps=caps, proximity=proximity),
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
    )
    rep = outcome.report
    summary = {
        "out": str(out),
        "exit_code": outcome.exit_code,
        **rep["summary"],
        "mesh": rep.get("mesh"),
        "seconds": rep["seconds"]["total"],
        "failed_slices": [s["stem"] for s in rep["slices"] if s["status"] == "failed"],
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
    # outcomes, not progress: shown under -q too
    for s in rep["slices"]:
        if s["status"] == "failed":
            click.echo(f"ellipca: slice failed: {s['file']}: {s['error']}", err=True)
        elif s.get("unclosed"):
            click.echo(
                f"ellipca: slice {s['file']} (z={s['z']:g}): {describe_unclosed(s['unclosed'])}",
                err=True,
            )
    sys.exit(outcome.exit_code)

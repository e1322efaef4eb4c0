"""A stack end to end: read, reconstruct, make consistent, loft, write, plot.

:func:`run_stack` reads top to bottom as those stages. Per-slice reconstruction runs in
a process pool (or on a Dask cluster) and comes back in slice order, so the output does
not depend on the worker count; the slice plots render in the same pool. Every slice
is reconstructed as closed sections (``TopologyParams.closed``): a curve that still
cannot close is reported per slice (``unclosed``), and a slice fails only when it has
no closed contour. ``split=auto`` and the neighbour repair then make the stack
consistent (:mod:`ellipca_cli.stack`). A slice that fails is reported and skipped; its
neighbours are lofted across the gap.

Exit status (:attr:`RunOutcome.exit_code`, the rule of the README and ``--help``):

* 0: every slice was reconstructed and the mesh written;
* 3: OUTDIR was written, but incomplete: some slice files could not be read (a bad
  row, a bad z) or some slices could not be reconstructed (the mesh is lofted from the
  others, or with ``fill`` such a slice is filled from its neighbours' points), or the
  mesh could not be lofted; report.json says which and why. With
  ``strict`` the first such failure stops the run instead, and nothing is written;
* 2: bad input or usage, nothing written (:class:`~ellipca_cli.errors.InputError`):
  an option, an existing OUTDIR, an input with no readable slice file at all;
* 1: internal error (a bug: a programming error in a slice job, a broken invariant of
  the mesh); OUTDIR is written with the traceback in report.json.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .contour import Contour
from .errors import EllipcaError, InputError, InvariantError, ReconstructionError
from .io import (
    SLICING_JSON,
    Slice,
    Stack,
    atomic_dir,
    format_contours_csv,
    read_stack,
    write_json,
    write_mesh,
)
from .outcome import SliceOutcome
from .params import PlotLevel, RunConfig, SplitMode, is_strict, strict_scope
from .report import build_report, file_error_entry, slice_entry, unclosed_entries
from .stack import (
    fill_missing,
    fill_points,
    find_gaps,
    object_ids,
    repair_from_neighbours,
    resplit_from_neighbours,
)

__all__ = [
    "RunConfig",
    "RunOutcome",
    "SliceOutcome",
    "describe_unclosed",
    "fill_missing",
    "reconstruct_stack",
    "run_cloud",
    "run_stack",
    "unclosed_entries",
]

log = logging.getLogger(__name__)

# open curves named one by one in a message; the rest are counted
_UNCLOSED_SHOWN = 3
# rejected files named one by one when no file of the input is readable
_REJECTED_SHOWN = 5

# programming errors a slice job reports as an internal error (with its traceback)
# instead of letting one slice take the run down without a report
_BUG_ERRORS: tuple[type[BaseException], ...] = (
    InvariantError,
    ArithmeticError,
    AssertionError,
    AttributeError,
    LookupError,
    RuntimeError,
    TypeError,
    ValueError,
    np.linalg.LinAlgError,
)


@dataclass
class RunOutcome:
    """What a run produced: the report (as written to report.json) and the exit code."""

    report: dict
    exit_code: int
    contours: list[list[Contour]] = field(default_factory=list)
    z: np.ndarray | None = None


def describe_unclosed(entries: list[dict[str, Any]], *, shown: int = _UNCLOSED_SHOWN) -> str:
    """Say in one line where the open curves of a slice are and why they stayed open.

    Parameters
    ----------
    entries : list of dict
        As from :func:`unclosed_entries` (report.json's ``unclosed``).
    shown : int
        The first this many curves are named; the others are counted.

    Returns
    -------
    str

    Examples
    --------
    >>> from ellipca_cli.topology.closure import OpenEnd
    >>> e = unclosed_entries([OpenEnd((0.0, 1.0), (2.5, 1.0), "not_simple")])
    >>> describe_unclosed(e)
    '1 curve left open from (0, 1) to (2.5, 1): not_simple'
    >>> describe_unclosed(e * 5)  # doctest: +NORMALIZE_WHITESPACE
    '5 curves left open: from (0, 1) to (2.5, 1): not_simple; from (0, 1) to (2.5, 1):
    not_simple; from (0, 1) to (2.5, 1): not_simple; and 2 more'
    >>> f = unclosed_entries([OpenEnd((0.0, 1.0), (2.5, 1.0), "crosses", forced=True)])
    >>> describe_unclosed(f)  # doctest: +NORMALIZE_WHITESPACE
    '1 curve closed by force (the largest region it bounds with its chord) from (0, 1)
    to (2.5, 1): crosses'
    """

    def one(e: dict[str, Any]) -> str:
        (x0, y0), (x1, y1) = e["start"], e["end"]
        return f"from ({x0:g}, {y0:g}) to ({x1:g}, {y1:g}): {e['reason']}"

    def some(group: list[dict[str, Any]], what: str) -> str:
        if len(group) == 1:
            return f"1 curve {what} {one(group[0])}"
        parts = [one(e) for e in group[:shown]]
        if len(group) > shown:
            parts.append(f"and {len(group) - shown} more")
        return f"{len(group)} curves {what}: " + "; ".join(parts)

    left = [e for e in entries if not e.get("forced")]
    forced = [e for e in entries if e.get("forced")]
    out = [some(left, "left open")] if left else []
    if forced:
        out.append(some(forced, "closed by force (the largest region it bounds with its chord)"))
    return "; ".join(out)


# ---------------------------------------------------------------- executors, progress


def _progress(iterable: Iterable, *, total: int, desc: str, enabled: bool) -> Iterable:
    from tqdm import tqdm

    return tqdm(
        iterable,
        total=total,
        desc=desc,
        disable=not enabled,
        file=sys.stderr,
        leave=False,
        unit="slice",
        dynamic_ncols=True,
    )


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group: the parent handles it, the workers are
    # ended by it (no KeyboardInterrupt traceback from each worker)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def _local_pool(workers: int) -> Iterator[Any]:
    """Yield a process pool for the run (None for one worker); shut it down after."""
    if workers <= 1:
        yield None
        return
    import concurrent.futures as cf
    import multiprocessing as mp

    # fork on Linux: workers start at once with the parent's imported modules (the CLI
    # process runs no threads of its own); spawn elsewhere
    ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_ignore_sigint)
    try:
        yield ex
    except BaseException:
        # interrupted or failed: drop the queued jobs; the workers (which ignore
        # SIGINT) finish the job in hand and exit. Terminating them instead races with
        # the pool's own clean-up of the cancelled futures (a thread traceback).
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def _map_pool(
    fn: Callable, jobs: list, ex: Any, progress: bool, desc: str, chunksize: int = 1
) -> list:
    """Map fn over jobs, in order: serially, or on the executor ex.

    Slices are submitted one at a time by default: a job takes 10 ms to seconds, so the
    cost of a round trip is small, and chunks would leave one worker idle at the end.
    """
    if ex is None or len(jobs) <= 1:
        return [fn(j) for j in _progress(jobs, total=len(jobs), desc=desc, enabled=progress)]
    if chunksize > 1:
        it = ex.map(fn, jobs, chunksize=chunksize)
    else:
        it = _in_order([ex.submit(fn, j) for j in jobs])
    return list(_progress(it, total=len(jobs), desc=desc, enabled=progress))


# how often a wait on the workers wakes up to see a Ctrl-C (the kernel may hand SIGINT
# to one of the pool's threads, and the main thread only sees it when it wakes)
_POLL_SECONDS = 0.2


def _in_order(futs: list[Future]) -> Iterator[Any]:
    """Yield the futures' results in order, waking up every so often for Ctrl-C."""
    import concurrent.futures as cf

    for f in futs:
        while True:
            try:
                yield f.result(timeout=_POLL_SECONDS)
                break
            except cf.TimeoutError:
                continue


def _map_dask(fn: Callable, jobs: list, cfg: RunConfig, desc: str) -> list:
    try:
        from distributed import Client, LocalCluster
    except ImportError as err:
        raise InputError(
            "--scheduler needs Dask distributed: pip install 'ellipca-cli[dask]'"
        ) from err
    cluster = None
    if cfg.scheduler == "local":
        cluster = LocalCluster(
            n_workers=cfg.n_workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
        )
        client = Client(cluster)
    else:
        try:
            client = Client(cfg.scheduler, timeout="20s")
        except OSError as err:
            raise InputError(f"cannot reach the Dask scheduler at {cfg.scheduler}: {err}") from err
    try:
        futs = client.map(fn, jobs, pure=False)
        return [
            f.result() for f in _progress(futs, total=len(futs), desc=desc, enabled=cfg.progress)
        ]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# ---------------------------------------------------------------- one slice (a worker job)


def _slice_job(args: tuple[np.ndarray, float, RunConfig, bool]) -> SliceOutcome:
    """Reconstruct one slice in a worker: a bad slice or a bug is returned, not raised."""
    from .reconstruction import reconstruct_slice

    points, _z, cfg, keep_trace = args
    t0 = time.perf_counter()
    try:
        with strict_scope(cfg.checks):
            res = reconstruct_slice(points, trace_params=cfg.trace, topology_params=cfg.topology)
            checked = is_strict()  # as the job ran: the config's flag, in any worker
    except _BUG_ERRORS as err:
        if isinstance(err, EllipcaError) and not isinstance(err, InvariantError):
            # a sample the library refuses on purpose (InputError is a ValueError)
            return SliceOutcome(time.perf_counter() - t0, error=f"{type(err).__name__}: {err}")
        return SliceOutcome(
            time.perf_counter() - t0,
            error=f"{type(err).__name__}: {err}",
            traceback=traceback.format_exc(),
        )
    except EllipcaError as err:
        return SliceOutcome(time.perf_counter() - t0, error=f"{type(err).__name__}: {err}")
    return SliceOutcome(
        time.perf_counter() - t0,
        contours=res.contours,
        stats={**res.stats, "invariant_checks": checked},
        crossings=res.integration.crossings,
        unclosed=list(res.integration.unclosed),
        # split=auto integrates a slice with crossings again, reusing its fragments
        trace=res.trace if keep_trace or res.integration.stats["crossings_split"] else None,
    )


def reconstruct_stack(
    slices: list[Slice],
    config: RunConfig | None = None,
    *,
    executor: Any = None,
) -> list[SliceOutcome]:
    """Reconstruct every slice and make the stack consistent; outcomes in slice order.

    The slices of a stack are closed sections (``config.topology.closed`` is always
    set): each outcome's ``unclosed`` lists the curves that still could not close, and a
    slice with no closed contour at all fails. With ``split=auto`` a slice with
    crossings is integrated again with its neighbours as reference; with
    ``config.repair`` slices that do not correspond one to one with a neighbour are
    reconstructed again with that neighbour as a prior (:mod:`ellipca_cli.stack`).
    With ``config.fill`` a slice that failed (not by a bug) between two reconstructed
    neighbours is reconstructed again from their points (:func:`~ellipca_cli.stack.fill_points`):
    it is replaced in ``slices`` by that filled slice, and its outcome keeps the first
    failure in ``fill_reason``. Each reconstructed slice's contours then get their object IDs
    (:func:`ellipca_cli.stack.object_ids`, ``SliceOutcome.objects``): the same body
    keeps its ID from slice to slice.

    Parameters
    ----------
    slices : list of Slice
    config : RunConfig, optional
    executor : concurrent.futures.Executor, optional
        A running process pool (:func:`run_stack` shares one between its stages);
        without it a pool of ``config.workers`` is started here. With a Dask
        ``config.scheduler`` the slices go to the cluster and the rest runs here.

    Returns
    -------
    list of SliceOutcome
    """
    cfg = config or RunConfig()
    with contextlib.ExitStack() as scope:
        ex = executor
        if ex is None and not cfg.scheduler:
            ex = scope.enter_context(_local_pool(cfg.n_workers))
        jobs = [(s.points, s.z, cfg, _keep_supports(cfg)) for s in slices]
        if cfg.scheduler:
            outcomes = _map_dask(_slice_job, jobs, cfg, "reconstruction")
        else:
            outcomes = _map_pool(_slice_job, jobs, ex, cfg.progress, "reconstruction")

        def show(iterable: Iterable, *, total: int, desc: str) -> Iterable:
            return _progress(iterable, total=total, desc=desc, enabled=cfg.progress)

        def map_fn(fn: Callable, jobs: Iterable) -> list:
            return _map_pool(fn, list(jobs), ex, False, "")

        with strict_scope(cfg.checks):
            if cfg.topology.split is SplitMode.AUTO:
                resplit_from_neighbours(slices, outcomes, cfg.topology, progress=show)
            if cfg.repair:
                repair_from_neighbours(
                    slices, outcomes, cfg.trace, cfg.topology, map_fn=map_fn, progress=show
                )
        for o in outcomes:
            if not _keep_supports(cfg):
                o.trace = None
            if o.ok and not any(c.closed for c in o.contours):
                # a slice fails only without any closed contour (a curve left open beside
                # a closed one is reported, not fatal); the message says where and why
                why = describe_unclosed(unclosed_entries(o.unclosed)) if o.unclosed else ""
                o.error = "ReconstructionError: no closed contour" + (f"; {why}" if why else "")
        if cfg.fill:
            _fill_failed(slices, outcomes, cfg, map_fn)
        # object IDs over the slices that are lofted (across a failed one, as the loft)
        good = [o for o in outcomes if o.ok]
        zz = np.array([s.z for s, o in zip(slices, outcomes, strict=True) if o.ok])
        ids = object_ids([o.contours for o in good], zz, params=cfg.loft, map_fn=map_fn)
        for o, obj in zip(good, ids, strict=True):
            o.objects = obj
    return outcomes


def _fill_failed(
    slices: list[Slice], outcomes: list[SliceOutcome], cfg: RunConfig, map_fn: Callable
) -> None:
    """Reconstruct each failed slice between two good ones from their points, in place."""
    todo = [
        k
        for k in range(1, len(slices) - 1)
        if not outcomes[k].ok
        and not outcomes[k].internal
        and outcomes[k - 1].ok
        and outcomes[k + 1].ok
        and not (slices[k - 1].filled or slices[k + 1].filled)
    ]
    filled = [
        dataclasses.replace(
            slices[k],
            points=fill_points(slices[k - 1], slices[k + 1]),
            filled=True,
            n_duplicates=0,
        )
        for k in todo
    ]
    jobs = [(s.points, s.z, cfg, _keep_supports(cfg)) for s in filled]
    for k, s, o in zip(todo, filled, map_fn(_slice_job, jobs), strict=True):
        if not o.ok or not any(c.closed for c in o.contours):
            continue  # the neighbours' points do not make a section either: still failed
        log.info("slice %s failed (%s); filled from its neighbours", s.stem, outcomes[k].error)
        o.fill_reason = outcomes[k].error
        if not _keep_supports(cfg):
            o.trace = None
        slices[k] = dataclasses.replace(s, n_read=len(s.points))
        outcomes[k] = o


# ---------------------------------------------------------------- the run


def _config(config: RunConfig | None, options: dict[str, Any]) -> RunConfig:
    """Return the run's config: ``config`` with keyword options (older spelling) on top."""
    renames = {"trace_params": "trace", "topology_params": "topology", "loft_params": "loft"}
    opts = {renames.get(k, k): v for k, v in options.items()}
    opts = {k: v for k, v in opts.items() if not (k in renames.values() and v is None)}
    names = {f.name for f in dataclasses.fields(RunConfig)}
    unknown = sorted(set(opts) - names)
    if unknown:
        raise TypeError(f"run_stack() got unexpected options: {', '.join(unknown)}")
    return dataclasses.replace(config or RunConfig(), **opts)


def _read(source: Any, cfg: RunConfig, ex: Any) -> Stack:
    """Read the stack; refuse an input of which no file is readable, saying why per file."""

    def map_fn(fn: Callable, jobs: Iterable) -> list:
        # parsing a file takes milliseconds: a few chunks per worker
        jobs = list(jobs)
        return _map_pool(fn, jobs, ex, False, "", max(1, len(jobs) // (4 * cfg.n_workers)))

    stack = read_stack(
        source,
        z_spacing=cfg.z_spacing,
        z0=cfg.z0,
        z_tolerance=cfg.z_tolerance,
        on_error="collect",
        map_fn=map_fn,
        columns=cfg.columns,
    )
    if not stack.slices:
        errs = [e for _, _, e in stack.errors]
        lines = [f"  {e}" for e in errs[:_REJECTED_SHOWN]]
        if len(errs) > _REJECTED_SHOWN:
            lines.append(f"  ... and {len(errs) - _REJECTED_SHOWN} more files rejected")
        if any("not planar" in e.message for e in errs):
            lines.append(
                "hint: slices tilted against z, in world coordinates, are read with a "
                'slicing.json beside them: {"coordinates": "world", "frame": {"normal": '
                "[nx, ny, nz]}} (README, Point clouds)"
            )
        raise InputError(
            f"{source}: no readable slice file ({len(errs)} rejected):\n" + "\n".join(lines)
        )
    if cfg.strict and stack.errors:
        raise ReconstructionError(f"slice failed: {stack.errors[0][2]}")
    return fill_missing(stack) if cfg.fill else stack


def _loft(
    contours: list[list[Contour]], z: np.ndarray, cfg: RunConfig, frame: Any, stems: list[str]
) -> tuple[Any, dict[str, Any] | None, bool]:
    """Loft the good slices: (mesh in output coordinates or None, report entry, internal)."""
    from .loft import loft, mesh_summary

    if not contours:
        return None, {"error": "no slice was reconstructed: nothing to loft"}, False
    try:
        with strict_scope(cfg.checks):
            res = loft(contours, z, params=cfg.loft)
    except InvariantError as err:
        # a broken guarantee of the mesh is a bug, not a bad input
        return None, {"error": str(err), "traceback": traceback.format_exc()}, True
    except EllipcaError as err:
        return None, {"error": str(err)}, False
    mesh = res.mesh
    if frame is not None:
        mesh = mesh.copy()
        mesh.apply_transform(frame.matrix())
    info = {
        "path": f"mesh.{cfg.mesh_format}",
        **mesh_summary(mesh),
        "method_per_slab": [s["method"] for s in res.slabs],
        "branching_slabs": [s["slab"] for s in res.slabs if s.get("branchings")],
        # dome caps that had to close flat, and why (issue 16)
        "cap_fallbacks": [{**asdict(f), "stem": stems[f.slice]} for f in res.cap_fallbacks],
        # slices the loft left out (no closed contour), and why
        "dropped_slices": [{**asdict(d), "stem": stems[d.slice]} for d in res.dropped],
    }
    return mesh, info, False


def _write_contours(
    tmp: Path, slices: list[Slice], outcomes: list[SliceOutcome], frame: Any
) -> None:
    (tmp / "contours").mkdir()
    for s, o in zip(slices, outcomes, strict=True):
        if not o.ok:
            continue
        csv = format_contours_csv(o.contours, s.z, frame=frame, objects=o.objects)
        (tmp / "contours" / f"{s.stem}.csv").write_text(csv, encoding="utf-8")
    if frame is not None:
        # `ellipca loft OUT/contours` maps the world coordinates back into the frame
        write_json(
            tmp / "contours" / SLICING_JSON, {"coordinates": "world", "frame": frame.to_dict()}
        )


def _keep_supports(cfg: RunConfig) -> bool:
    """Whether the tracer's fragments travel back from the workers: for ``--plots=full``."""
    return cfg.plots is PlotLevel.FULL


def _plot_slice_job(args: tuple) -> None:
    from . import plot

    path, points, contours, objects, fragments, crossings, title = args
    plot.plot_slice(
        path,
        points,
        contours,
        objects=objects,
        fragments=fragments,
        crossings=crossings,
        title=title,
    )


def _plot_stack_job(args: tuple) -> None:
    from . import plot

    path, contours, z, objects = args
    plot.plot_stack(path, contours, z, objects=objects)


def _slice_title(s: Slice, o: SliceOutcome, slices: list[Slice]) -> str:
    n = len(o.contours)
    title = f"{s.stem} (z = {s.z:g}): {n} contour{'' if n == 1 else 's'}"
    if o.repaired_from is not None:
        title += f", traced again with {slices[o.repaired_from].stem} as prior"
    return title


def _submit_plots(
    folder: Path,
    slices: list[Slice],
    outcomes: list[SliceOutcome],
    ex: Any,
    plots: PlotLevel,
) -> list[Future | Callable[[], None]]:
    """Start the slice and stack figures: on the pool, or as calls to make later."""
    folder.mkdir()
    full = plots is PlotLevel.FULL
    good = [k for k, o in enumerate(outcomes) if o.ok]
    jobs: list[tuple[Callable, tuple]] = [
        (
            _plot_slice_job,
            (
                folder / f"{slices[k].stem}.png",
                slices[k].points,
                outcomes[k].contours,
                outcomes[k].objects,
                # the supports only at --plots=full (the basic figure is points and curves)
                outcomes[k].trace.fragments if full and outcomes[k].trace is not None else None,
                outcomes[k].crossings,
                _slice_title(slices[k], outcomes[k], slices),
            ),
        )
        for k in good
    ]
    if good:
        zz = np.array([slices[k].z for k in good])
        # first: the longest job (it also imports mplot3d); queued last, it would end
        # the run on one worker while the other idles
        jobs.insert(
            0,
            (
                _plot_stack_job,
                (
                    folder / "stack.png",
                    [outcomes[k].contours for k in good],
                    zz,
                    [outcomes[k].objects for k in good],
                ),
            ),
        )
    if ex is None:
        return [lambda fn=fn, a=a: fn(a) for fn, a in jobs]
    return [ex.submit(fn, a) for fn, a in jobs]


def _wait_plots(pending: list[Future | Callable[[], None]], progress: bool) -> None:
    import concurrent.futures as cf

    futs = [p for p in pending if isinstance(p, Future)]
    calls = [p for p in pending if not isinstance(p, Future)]
    for p in _progress(calls, total=len(calls), desc="plots", enabled=progress):
        p()
    with _progress(range(len(futs)), total=len(futs), desc="plots", enabled=progress) as bar:
        todo = set(futs)
        while todo:
            done, todo = cf.wait(todo, timeout=_POLL_SECONDS, return_when=cf.FIRST_COMPLETED)
            for f in done:
                f.result()
            bar.update(len(done))


def _gaps(slices: list[Slice], outcomes: list[SliceOutcome]) -> list[dict[str, Any]]:
    """Return the jumps of the lofted levels, with the failed slices that lie in them."""
    good = [k for k, o in enumerate(outcomes) if o.ok]
    zz = np.array([slices[k].z for k in good])
    out = []
    for i, j in find_gaps(zz):
        a, b = slices[good[i]], slices[good[j]]
        failed = [
            s.stem for s, o in zip(slices, outcomes, strict=True) if not o.ok and a.z < s.z < b.z
        ]
        out.append(
            {
                "from": {"stem": a.stem, "z": a.z},
                "to": {"stem": b.stem, "z": b.z},
                "spacing": float(np.median(np.diff(zz))),
                "failed_slices": failed,
            }
        )
    return out


def run_stack(
    source: str | os.PathLike,
    outdir: str | os.PathLike,
    config: RunConfig | None = None,
    **options: Any,
) -> RunOutcome:
    """Run the whole pipeline on a stack and write OUTDIR atomically.

    Parameters
    ----------
    source : path-like or glob
        Folder, glob or single stacked file (:func:`ellipca_cli.io.read_stack`).
    outdir : path-like
        Output folder: ``contours/*.csv``, ``mesh.<fmt>``, ``report.json``, ``plots/``.
    config : RunConfig, optional
        The run's settings (defaults: :class:`~ellipca_cli.params.RunConfig`).
    **options
        Fields of :class:`~ellipca_cli.params.RunConfig` that replace the config's
        (``workers=2``, ``fill=True``, ...); ``trace_params``, ``topology_params`` and
        ``loft_params`` are accepted for ``trace``, ``topology`` and ``loft``.

    A folder with a ``slicing.json`` (``ellipca slice``) has its contours CSV and mesh
    written in the source's coordinates (the frame's ``to_world``), with a copy of the
    frame in ``contours/slicing.json``; :attr:`RunOutcome.contours` and ``z`` stay in
    slice coordinates.

    Returns
    -------
    RunOutcome
        Its ``exit_code`` follows the module's rule (0, 3 or 1).

    Raises
    ------
    InputError
        Bad input or usage (exit 2): nothing is written.
    ReconstructionError
        ``strict`` and a slice failed (exit 3): nothing is written.
    """
    cfg = _config(config, options)
    out = Path(outdir)
    if out.exists() and not cfg.force:
        raise InputError(f"{out}: output folder exists; use --force to replace it")
    t_start = time.perf_counter()
    # one local pool serves every stage (with a Dask scheduler the files are read here
    # and the slices reconstructed on the cluster, whose workers need not see the files)
    with contextlib.ExitStack() as scope:
        renderer = None
        if cfg.plots:
            from . import plot

            # first: VTK imports in its own process (which needs nothing of matplotlib)
            # while this one imports matplotlib and reads the stack
            renderer = scope.enter_context(plot.MeshRenderer())
            plot.preload()  # once, before the pool forks, not once per worker
        ex = scope.enter_context(_local_pool(1 if cfg.scheduler else cfg.n_workers))
        report, mesh, bug, contours, zz = _run(source, out, cfg, ex, renderer, t_start)
    if bug or any(s["status"] == "internal_error" for s in report["slices"]):
        code = 1
    elif (
        mesh is None
        or report["summary"]["failed"]
        or any(s.get("fill_reason") for s in report["slices"])
    ):
        # a slice filled after failing: its own sample was not reconstructed
        code = 3
    else:
        code = 0
    return RunOutcome(report, code, contours, zz)


def _run(
    source: Any, out: Path, cfg: RunConfig, ex: Any, renderer: Any, t_start: float
) -> tuple[dict[str, Any], Any, bool, list[list[Contour]], np.ndarray]:
    """Run the stages of :func:`run_stack` with its pool ``ex`` and mesh ``renderer``."""
    seconds: dict[str, float] = {}

    def lap(stage: str, t0: float) -> float:
        seconds[stage] = time.perf_counter() - t0
        return time.perf_counter()

    t0 = time.perf_counter()
    stack = _read(source, cfg, ex)
    slices = stack.slices
    t0 = lap("reading", t0)
    outcomes = reconstruct_stack(slices, cfg, executor=ex)
    t0 = lap("reconstruction", t0)
    if cfg.strict:
        bad = next((k for k, o in enumerate(outcomes) if not o.ok), None)
        if bad is not None:
            raise ReconstructionError(
                f"slice failed: {slices[bad].source} (z={slices[bad].z:g}): {outcomes[bad].error}"
            )
    good = [k for k, o in enumerate(outcomes) if o.ok]
    contours = [outcomes[k].contours for k in good]
    zz = np.array([slices[k].z for k in good])
    with atomic_dir(out, force=cfg.force) as tmp:
        pending = _submit_plots(tmp / "plots", slices, outcomes, ex, cfg.plots) if cfg.plots else []
        mesh, mesh_info, mesh_bug = _loft(
            contours, zz, cfg, stack.frame, [slices[k].stem for k in good]
        )
        if mesh is not None:
            write_mesh(tmp / f"mesh.{cfg.mesh_format}", mesh)
        t0 = lap("lofting", t0)
        _write_contours(tmp, slices, outcomes, stack.frame)
        t0 = lap("writing", t0)
        if cfg.plots:
            if mesh is not None:
                # its own process (VTK), while the pool renders the slices
                mesh_info["render"] = renderer.render(tmp / "plots" / "mesh.png", mesh)
            _wait_plots(pending, cfg.progress)
            t0 = lap("plots", t0)
        seconds["total"] = time.perf_counter() - t_start
        entries = [file_error_entry(stem, z, e) for stem, z, e in stack.errors]
        entries += [
            slice_entry(
                s,
                o,
                prior_stem=slices[o.repaired_from].stem if o.repaired_from is not None else None,
            )
            for s, o in zip(slices, outcomes, strict=True)
        ]
        report = build_report(
            str(source),
            cfg,
            entries,
            frame=stack.frame.to_dict() if stack.frame is not None else None,
            mesh=mesh_info,
            gaps=_gaps(slices, outcomes),
            seconds=seconds,
        )
        write_json(tmp / "report.json", report)
    return report, mesh, mesh_bug, contours, zz


def run_cloud(
    cloud: str | os.PathLike,
    outdir: str | os.PathLike,
    slicing: Any,
    config: RunConfig | None = None,
    **options: Any,
) -> RunOutcome:
    """Slice a 3D point cloud and run the pipeline on the slices, in one go.

    The slices go to ``OUTDIR/slices`` (with their ``slicing.json``), the run's outputs
    to OUTDIR as with :func:`run_stack`, in the cloud's coordinates. OUTDIR is written
    atomically: on any error nothing is left.

    Parameters
    ----------
    cloud : path-like
        A cloud file (:func:`ellipca_cli.clouds.open_cloud`).
    outdir : path-like
    slicing : SliceParams
        How to slice (:class:`ellipca_cli.slicing.SliceParams`).
    config : RunConfig, optional
        ``columns`` also picks the columns of a text cloud.
    **options
        Fields of :class:`~ellipca_cli.params.RunConfig`, as for :func:`run_stack`.

    Returns
    -------
    RunOutcome
        Its report has ``input`` (the cloud) and ``slicing`` (as in slicing.json, less
        the planes, which ``slices`` lists).
    """
    from .clouds import refuse_output_over, slice_cloud_file

    cfg = _config(config, options)
    out = Path(outdir)
    refuse_output_over(out, Path(cloud))
    if out.exists() and not cfg.force:
        raise InputError(f"{out}: output folder exists; use --force to replace it")

    def show(iterable: Iterable, desc: str) -> Iterable:
        from tqdm import tqdm

        return tqdm(iterable, desc=desc, disable=not cfg.progress, file=sys.stderr, leave=False)

    with atomic_dir(out, force=cfg.force) as tmp:
        rec = slice_cloud_file(cloud, tmp / "slices", slicing, columns=cfg.columns, progress=show)
        outcome = run_stack(tmp / "slices", tmp / "run", dataclasses.replace(cfg, force=False))
        for child in (tmp / "run").iterdir():
            os.replace(child, tmp / child.name)
        (tmp / "run").rmdir()
        report = outcome.report
        # the run saw the slices in the temporary folder: name them where they end up
        for e in report["slices"]:
            e["file"] = str(e["file"]).replace(str(tmp), str(out), 1)
        report["input"] = str(cloud)
        report["slicing"] = {k: v for k, v in rec.items() if k != "planes"}
        write_json(tmp / "report.json", report)
    return RunOutcome(report, outcome.exit_code, outcome.contours, outcome.z)

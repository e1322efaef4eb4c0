"""A stack end to end: read, reconstruct slices in parallel, loft, write, report.

Per-slice reconstruction runs in a process pool (or on a Dask cluster) and comes back in
slice order, so the output does not depend on the worker count. A stack is made of closed
sections, so every slice is reconstructed with ``TopologyParams.closed`` set: free ends
are paired and bridged, and a curve that still cannot close is reported per slice with
its end coordinates and the reason (``unclosed`` in report.json). A slice fails only
when it has no closed contour at all. ``split=auto`` then
re-integrates, in the parent, every slice that had crossings, with its neighbours'
material as the reference (integration only: fragments are reused). Then a slice whose
contours do not correspond one to one with a neighbour's is reconstructed again with that
neighbour's contours as a prior, and keeps the result only where it makes the stack more
consistent (``repair``; :func:`ellipca_cli.stack.repair_from_neighbours`). A slice that
fails is reported and skipped; its neighbours are lofted across the gap.

Exit status (:class:`RunOutcome.exit_code`): 0 all slices succeeded; 3 some slices failed
but a mesh was written (or ``strict`` stopped at the first failure); 2 bad input or usage
(raised as :class:`~ellipca_cli.errors.InputError`); 1 internal error.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import platform
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._version import __version__
from .contour import Contour
from .errors import EllipcaError, InputError, ReconstructionError
from .io import (
    Slice,
    atomic_dir,
    format_contours_csv,
    read_stack,
    write_json,
    write_mesh,
)
from .params import LoftParams, SplitMode, TopologyParams, TraceParams
from .stack import fill_missing, material_region, repair_from_neighbours
from .topology.closure import OpenEnd

__all__ = [
    "RunOutcome",
    "describe_unclosed",
    "fill_missing",
    "reconstruct_stack",
    "run_stack",
    "unclosed_entries",
]

log = logging.getLogger(__name__)

# open curves named one by one in a message; the rest are counted
_UNCLOSED_SHOWN = 3

# errors a single slice may raise without taking down the stack (the job boundary);
# anything else is a bug and propagates (exit 1)
_SLICE_ERRORS: tuple[type[BaseException], ...] = (
    EllipcaError,
    ValueError,
    ArithmeticError,
    IndexError,
    np.linalg.LinAlgError,
)


@dataclass
class RunOutcome:
    """What a run produced: the report (as written to report.json) and the exit code."""

    report: dict
    exit_code: int
    contours: list[list[Contour]] = field(default_factory=list)
    z: np.ndarray | None = None


def unclosed_entries(unclosed: Iterable[OpenEnd]) -> list[dict[str, Any]]:
    """Return the curves left open as report.json entries.

    Parameters
    ----------
    unclosed : iterable of OpenEnd
        From :attr:`ellipca_cli.topology.IntegrationResult.unclosed`.

    Returns
    -------
    list of dict
        ``{"start": [x, y], "end": [x, y], "reason": str}`` per curve: the end points in
        input units, in the slice's own frame (z is the slice's).

    Examples
    --------
    >>> unclosed_entries([OpenEnd((0.0, 1.0), (2.5, 1.0), "not_simple")])
    [{'start': [0.0, 1.0], 'end': [2.5, 1.0], 'reason': 'not_simple'}]
    """
    return [
        {"start": [float(v) for v in o.start], "end": [float(v) for v in o.end], "reason": o.reason}
        for o in unclosed
    ]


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
    >>> e = unclosed_entries([OpenEnd((0.0, 1.0), (2.5, 1.0), "not_simple")])
    >>> describe_unclosed(e)
    '1 curve left open from (0, 1) to (2.5, 1): not_simple'
    >>> describe_unclosed(e * 5)  # doctest: +NORMALIZE_WHITESPACE
    '5 curves left open: from (0, 1) to (2.5, 1): not_simple; from (0, 1) to (2.5, 1):
    not_simple; from (0, 1) to (2.5, 1): not_simple; and 2 more'
    """

    def one(e: dict[str, Any]) -> str:
        (x0, y0), (x1, y1) = e["start"], e["end"]
        return f"from ({x0:g}, {y0:g}) to ({x1:g}, {y1:g}): {e['reason']}"

    if len(entries) == 1:
        return f"1 curve left open {one(entries[0])}"
    parts = [one(e) for e in entries[:shown]]
    if len(entries) > shown:
        parts.append(f"and {len(entries) - shown} more")
    return f"{len(entries)} curves left open: " + "; ".join(parts)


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
    )


def _slice_job(args: tuple) -> dict:
    """Reconstruct one slice (runs in a worker): never raises for a bad slice.

    Also formats the slice's contour CSV, so that the parent only writes bytes.
    """
    from .topology import reconstruct_slice

    points, z, tp, gp, keep_trace = args
    t0 = time.perf_counter()
    try:
        res = reconstruct_slice(points, trace_params=tp, topology_params=gp)
    except _SLICE_ERRORS as err:
        return {
            "ok": False,
            "error": f"{type(err).__name__}: {err}",
            "seconds": time.perf_counter() - t0,
        }
    return {
        "ok": True,
        "contours": res.contours,
        "csv": format_contours_csv(res.contours, z),
        "stats": res.stats,
        "crossings": res.integration.crossings,
        "unclosed": list(res.integration.unclosed),
        "trace": res.trace if keep_trace else None,
        "trace_for_auto": res.trace if res.integration.stats["crossings_split"] else None,
        "seconds": time.perf_counter() - t0,
    }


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
    ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    try:
        yield ex
    except BaseException:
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
    it = ex.map(fn, jobs, chunksize=chunksize)
    return list(_progress(it, total=len(jobs), desc=desc, enabled=progress))


def _map_dask(fn: Callable, jobs: list, scheduler: str, progress: bool, desc: str) -> list:
    try:
        from distributed import Client, LocalCluster
    except ImportError as err:
        raise InputError(
            "--scheduler needs Dask distributed: pip install 'ellipca-cli[dask]'"
        ) from err
    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(
            n_workers=min(2, os.cpu_count() or 1),
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
        )
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout="20s")
        except OSError as err:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {err}") from err
    try:
        futs = client.map(fn, jobs, pure=False)
        out = []
        for f in _progress(futs, total=len(futs), desc=desc, enabled=progress):
            out.append(f.result())
        return out
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def reconstruct_stack(
    slices: list[Slice],
    *,
    trace_params: TraceParams,
    topology_params: TopologyParams,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = False,
    keep_traces: bool = False,
    executor: Any = None,
    repair: bool = True,
) -> list[dict]:
    """Reconstruct every slice; results in slice order (see :func:`_slice_job`).

    The slices of a stack are closed sections: they are reconstructed with
    ``closed=True`` whatever ``topology_params.closed`` says, and each result's
    ``unclosed`` lists the curves that still could not close
    (:class:`~ellipca_cli.topology.closure.OpenEnd`).

    With ``repair``, slices that do not correspond one to one with a neighbour are
    reconstructed again with that neighbour as a prior
    (:func:`ellipca_cli.stack.repair_from_neighbours`).

    ``executor`` is a running process pool to use (:func:`run_stack` shares one between
    reading and reconstruction); without it a pool of ``workers`` is started here. With
    a Dask ``scheduler`` the slices go to the cluster and the repair runs here.
    """
    gp = dataclasses.replace(topology_params, closed=True)
    with contextlib.ExitStack() as scope:
        ex = executor
        if ex is None and not scheduler:
            ex = scope.enter_context(_local_pool(workers))
        return _reconstruct_stack(
            slices, trace_params, gp, scheduler, progress, keep_traces, ex, repair
        )


def _reconstruct_stack(
    slices: list[Slice],
    trace_params: TraceParams,
    topology_params: TopologyParams,
    scheduler: str | None,
    progress: bool,
    keep_traces: bool,
    ex: Any,
    repair: bool,
) -> list[dict]:
    jobs = [(s.points, s.z, trace_params, topology_params, keep_traces) for s in slices]
    if scheduler:
        results = _map_dask(_slice_job, jobs, scheduler, progress, "reconstruction")
    else:
        results = _map_pool(_slice_job, jobs, ex, progress, "reconstruction")
    if topology_params.split is SplitMode.AUTO:
        from .topology import reconstruct_slice

        todo = [k for k, r in enumerate(results) if r["ok"] and r.get("trace_for_auto")]
        for k in _progress(todo, total=len(todo), desc="integration", enabled=progress):
            nb = [
                results[j]["contours"]
                for j in (k - 1, k + 1)
                if 0 <= j < len(results) and results[j]["ok"]
            ]
            ref = [m for m in (material_region(cs) for cs in nb) if m is not None]
            if not ref:
                continue
            res = reconstruct_slice(
                slices[k].points,
                reference=ref,
                topology_params=topology_params,
                trace_result=results[k]["trace_for_auto"],
            )
            results[k].update(
                contours=res.contours,
                csv=format_contours_csv(res.contours, slices[k].z),
                stats=res.stats,
                crossings=res.integration.crossings,
                unclosed=list(res.integration.unclosed),
            )
    for r in results:
        r.pop("trace_for_auto", None)
    if repair:

        def map_fn(fn: Callable, jobs: Iterable) -> list:
            return _map_pool(fn, list(jobs), ex, False, "")

        def show(iterable: Iterable, *, total: int, desc: str) -> Iterable:
            return _progress(iterable, total=total, desc=desc, enabled=progress)

        repair_from_neighbours(
            slices, results, trace_params, topology_params, map_fn=map_fn, progress=show
        )
    return results


def _machine() -> dict:
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
    }


def run_stack(
    source: str | os.PathLike,
    outdir: str | os.PathLike,
    *,
    trace_params: TraceParams | None = None,
    topology_params: TopologyParams | None = None,
    loft_params: LoftParams | None = None,
    mesh_format: str = "stl",
    workers: int | None = None,
    scheduler: str | None = None,
    plots: bool = False,
    fill: bool = False,
    repair: bool = True,
    strict: bool = False,
    force: bool = False,
    progress: bool = False,
    z_spacing: float = 1.0,
    z0: float = 0.0,
    z_tolerance: float | None = None,
) -> RunOutcome:
    """Run the whole pipeline on a stack and write OUTDIR atomically.

    Parameters
    ----------
    source : path-like or glob
        Folder, glob or single stacked file (:func:`ellipca_cli.io.read_stack`).
    outdir : path-like
        Output folder: ``contours/*.csv``, ``mesh.<fmt>``, ``report.json``, ``plots/``.
    trace_params, topology_params, loft_params : optional
        ``topology_params.closed`` is set: every slice is reconstructed as closed
        sections, and the curves that cannot close are listed per slice in the report
        (``unclosed``: end points and reason).
    mesh_format : {"stl", "ply", "obj", "off", "glb"}
    workers : int, optional
        Process-pool size (default: CPU count).
    scheduler : str, optional
        Dask scheduler address, or ``"local"`` for a LocalCluster.
    plots : bool
    fill : bool
        Fill one-slice gaps by projecting the neighbours (:func:`fill_missing`).
    repair : bool
        Reconstruct slices that break the stack's continuity again with a neighbour as
        prior (:func:`ellipca_cli.stack.repair_from_neighbours`).
    strict : bool
        Stop at the first failed slice (exit 3, nothing written).
    force : bool
        Replace an existing OUTDIR.
    progress : bool
        tqdm progress bars on stderr.
    z_spacing, z0, z_tolerance : float
        See :func:`ellipca_cli.io.read_stack`.

    Returns
    -------
    RunOutcome

    Raises
    ------
    InputError
        Bad input or usage (exit 2).
    """
    tp = trace_params or TraceParams()
    # a stack is closed sections (and the report shows the parameters in effect)
    gp = dataclasses.replace(topology_params or TopologyParams(), closed=True)
    lp = loft_params or LoftParams()
    fmt = mesh_format.lower().lstrip(".")
    if fmt not in ("stl", "ply", "obj", "off", "glb"):
        raise InputError(f"mesh format must be one of stl, ply, obj, off, glb; got {mesh_format!r}")
    out = Path(outdir)
    if out.exists() and not force:
        raise InputError(f"{out}: output folder exists; use --force to replace it")
    nw = workers if workers is not None else (os.cpu_count() or 1)
    # one local pool serves reading and reconstruction (with a Dask scheduler the files
    # are read here: the cluster's workers need not see this file system)
    with _local_pool(1 if scheduler else nw) as ex:
        return _run(
            source,
            out,
            ex,
            params=(tp, gp, lp),
            fmt=fmt,
            nw=nw,
            scheduler=scheduler,
            flags={
                "plots": plots,
                "fill": fill,
                "repair": repair,
                "strict": strict,
                "force": force,
            },
            progress=progress,
            read_kw={"z_spacing": z_spacing, "z0": z0, "z_tolerance": z_tolerance},
        )


def _run(
    source: str | os.PathLike,
    out: Path,
    ex: Any,
    *,
    params: tuple[TraceParams, TopologyParams, LoftParams],
    fmt: str,
    nw: int,
    scheduler: str | None,
    flags: dict[str, bool],
    progress: bool,
    read_kw: dict[str, Any],
) -> RunOutcome:
    """Run the body of :func:`run_stack` with the run's process pool ``ex`` (or None)."""
    tp, gp, lp = params
    plots, fill, repair, strict, force = (
        flags[k] for k in ("plots", "fill", "repair", "strict", "force")
    )
    z_spacing, z0, z_tolerance = (read_kw[k] for k in ("z_spacing", "z0", "z_tolerance"))
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    def map_fn(fn: Callable, jobs: Iterable) -> list:
        # parsing a file takes milliseconds: a few chunks per worker
        jobs = list(jobs)
        return _map_pool(fn, jobs, ex, False, "", max(1, len(jobs) // (4 * nw)))

    stack = read_stack(
        source,
        z_spacing=z_spacing,
        z0=z0,
        z_tolerance=z_tolerance,
        on_error="collect",
        map_fn=map_fn,
    )
    if strict and stack.errors:
        raise ReconstructionError(f"slice failed: {stack.errors[0][2]}")
    if fill:
        stack = fill_missing(stack)
    timings["reading"] = time.perf_counter() - t0
    if not stack.slices:
        raise InputError(f"{source}: no readable slice")
    t0 = time.perf_counter()
    results = reconstruct_stack(
        stack.slices,
        trace_params=tp,
        topology_params=gp,
        workers=nw,
        scheduler=scheduler,
        progress=progress,
        keep_traces=plots,
        executor=ex,
        repair=repair,
    )
    timings["reconstruction"] = time.perf_counter() - t0
    per_slice: list[dict] = []
    for stem, z, err in stack.errors:
        per_slice.append(
            {"file": err.path, "stem": stem, "z": z, "status": "failed", "error": str(err)}
        )
    good: list[int] = []
    for k, (s, r) in enumerate(zip(stack.slices, results, strict=True)):
        entry: dict[str, Any] = {
            "file": s.source,
            "stem": s.stem,
            "z": s.z,
            "points_read": s.n_read,
            "duplicates_dropped": s.n_duplicates,
            "filled": s.filled,
            "seconds": round(r["seconds"], 4),
        }
        unclosed = unclosed_entries(r.get("unclosed", ()))
        if r["ok"]:
            entry["unclosed"] = unclosed
        if r["ok"] and not any(c.closed for c in r["contours"]):
            # a slice fails only without any closed contour (a curve left open beside
            # a closed one is reported, not fatal); the message says where and why
            why = f"; {describe_unclosed(unclosed)}" if unclosed else ""
            r = {**r, "ok": False, "error": f"ReconstructionError: no closed contour{why}"}
            results[k] = r
        if r["ok"]:
            st = r["stats"]
            entry.update(
                status="ok",
                delta=st["delta"],
                noise=st["noise"],
                radius=st["radius"],
                fragments=st["fragments"],
                crossings_split=st["crossings_split"],
                contours_closed=st["contours_closed"],
                contours_open=st["contours_open"],
                points_unexplained=st["points_unexplained"],
                point_accesses={
                    "inclusion": st["point_accesses_inclusion"],
                    "decimation": st["point_accesses_decimation"],
                },
                seeds=st["seeds"],
                trials_histogram=st["trials_histogram"],
            )
            if "repaired_from" in r:
                # the tracer's figures above describe the first reconstruction
                entry.update(
                    repaired_from=stack.slices[r["repaired_from"]].stem,
                    contours_before=r["contours_before"],
                )
            good.append(k)
        else:
            entry.update(status="failed", error=r["error"])
            log.warning("slice %s failed: %s", s.source, r["error"])
            if strict:
                raise ReconstructionError(f"{s.source}: {r['error']}")
        per_slice.append(entry)
    per_slice.sort(key=lambda e: (e["z"] is None, e["z"] if e["z"] is not None else 0))
    n_failed = sum(1 for e in per_slice if e["status"] == "failed")
    if strict and n_failed:
        raise ReconstructionError(f"{n_failed} slice(s) failed")
    contours = [results[k]["contours"] for k in good]
    zz = np.array([stack.slices[k].z for k in good])
    report: dict[str, Any] = {
        "tool": "ellipca_cli",
        "version": __version__,
        "input": str(source),
        "parameters": {
            "trace": asdict(tp),
            "topology": asdict(gp),
            "loft": asdict(lp),
            "mesh_format": fmt,
            "workers": nw,
            "scheduler": scheduler,
            "fill_missing": fill,
            "repair": repair,
            "z_spacing": z_spacing,
            "z0": z0,
            "z_tolerance": z_tolerance,
        },
        "machine": _machine(),
        "slices": per_slice,
        "summary": {"slices": len(per_slice), "ok": len(good), "failed": n_failed},
    }
    with atomic_dir(out, force=force) as tmp:
        (tmp / "contours").mkdir()
        t0 = time.perf_counter()
        for k in _progress(good, total=len(good), desc="writing", enabled=progress):
            s = stack.slices[k]
            (tmp / "contours" / f"{s.stem}.csv").write_text(results[k]["csv"], encoding="utf-8")
        timings["writing"] = time.perf_counter() - t0
        mesh = None
        if len(good) >= 1:
            from .loft import loft, mesh_summary

            t0 = time.perf_counter()
            try:
                res = loft(contours, zz, params=lp)
            except EllipcaError as err:
                report["mesh"] = {"error": str(err)}
                log.warning("lofting failed: %s", err)
            else:
                mesh = res.mesh
                mpath = tmp / f"mesh.{fmt}"
                write_mesh(mpath, mesh)
                report["mesh"] = {
                    "path": f"mesh.{fmt}",
                    **mesh_summary(mesh),
                    "method_per_slab": [s["method"] for s in res.slabs],
                    "branching_slabs": [s["slab"] for s in res.slabs if s.get("branchings")],
                    # dome caps that had to close flat, and why (issue 16)
                    "cap_fallbacks": [
                        {**asdict(f), "stem": stack.slices[good[f.slice]].stem}
                        for f in res.cap_fallbacks
                    ],
                }
            timings["lofting"] = time.perf_counter() - t0
        if plots:
            from . import plot

            t0 = time.perf_counter()
            (tmp / "plots").mkdir()
            for k in _progress(good, total=len(good), desc="plots", enabled=progress):
                s = stack.slices[k]
                r = results[k]
                plot.plot_slice(
                    tmp / "plots" / f"{s.stem}.png",
                    s.points,
                    r["contours"],
                    fragments=r["trace"].fragments if r.get("trace") else None,
                    crossings=r["crossings"],
                    title=f"{s.stem} (z = {s.z:g}): {len(r['contours'])} contours"
                    + (
                        f", traced again with {stack.slices[r['repaired_from']].stem} as prior"
                        if "repaired_from" in r
                        else ""
                    ),
                )
            if contours:
                plot.plot_stack(tmp / "plots" / "stack.png", contours, zz)
            if mesh is not None:
                report["mesh"]["render"] = plot.plot_mesh(tmp / "plots" / "mesh.png", mesh)
            timings["plots"] = time.perf_counter() - t0
        timings["total"] = time.perf_counter() - t_start
        report["seconds"] = {k: round(v, 4) for k, v in timings.items()}
        write_json(tmp / "report.json", report)
    code = 0 if n_failed == 0 and mesh is not None else 3
    if mesh is None and not good:
        code = 3
    return RunOutcome(report, code, contours, zz)

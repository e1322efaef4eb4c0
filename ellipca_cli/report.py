"""report.json: what a run of a stack did, slice by slice, in z order.

Builds plain dicts from the run's config, slices and outcomes; the pipeline writes them
(:func:`ellipca_cli.io.write_json`). Lengths are in input units, in the slice frame
(the per-slice ``z`` is the level along the frame's normal for a sliced cloud).
"""

from __future__ import annotations

import os
import platform
from collections.abc import Iterable
from dataclasses import asdict
from typing import Any

from ._version import __version__
from .errors import SliceFileError
from .io import Slice, natural_key
from .outcome import SliceOutcome
from .params import RunConfig
from .topology.closure import OpenEnd

__all__ = [
    "build_report",
    "file_error_entry",
    "object_entries",
    "slice_entry",
    "sort_slices",
    "unclosed_entries",
]


def unclosed_entries(unclosed: Iterable[OpenEnd]) -> list[dict[str, Any]]:
    """Return the curves left open as report.json entries.

    Parameters
    ----------
    unclosed : iterable of OpenEnd
        From :attr:`ellipca_cli.topology.IntegrationResult.unclosed`.

    Returns
    -------
    list of dict
        ``{"start": [x, y], "end": [x, y], "reason": str, "forced": bool}`` per curve:
        the end points in input units, in the slice's own frame (z is the slice's), why
        no supported bridge closed it, and whether the last resort then closed it by
        force (its contour is the largest simple region it bounds with its chord).

    Examples
    --------
    >>> unclosed_entries([OpenEnd((0.0, 1.0), (2.5, 1.0), "not_simple")])
    [{'start': [0.0, 1.0], 'end': [2.5, 1.0], 'reason': 'not_simple', 'forced': False}]
    """
    return [
        {
            "start": [float(v) for v in o.start],
            "end": [float(v) for v in o.end],
            "reason": o.reason,
            "forced": bool(o.forced),
        }
        for o in unclosed
    ]


def file_error_entry(stem: str, z: float | None, err: SliceFileError) -> dict[str, Any]:
    """Return the entry of a slice file that could not be read.

    ``error`` is the reason alone; ``file`` and ``line`` say where (so that a message
    built from them names the file once).

    Examples
    --------
    >>> e = file_error_entry("s1", 1.0, SliceFileError("s1.xyz", "non-numeric field", line=3))
    >>> e["file"], e["line"], e["error"], e["status"]
    ('s1.xyz', 3, 'non-numeric field', 'failed')
    """
    return {
        "file": err.path,
        "line": err.line,
        "stem": stem,
        "z": z,
        "status": "failed",
        "error": err.message,
    }


def slice_entry(s: Slice, o: SliceOutcome, *, prior_stem: str | None = None) -> dict[str, Any]:
    """Return the entry of a slice that was read: its sample, and what became of it.

    ``status`` is ``ok``, ``failed`` (a bad sample: ``error`` says why) or
    ``internal_error`` (a bug: ``error`` and ``traceback``).
    """
    entry: dict[str, Any] = {
        "file": s.source,
        "stem": s.stem,
        "z": s.z,
        "points_read": s.n_read,
        "duplicates_dropped": s.n_duplicates,
        "filled": s.filled,
        "seconds": round(o.seconds, 4),
    }
    if o.internal:
        entry.update(status="internal_error", error=o.error, traceback=o.traceback)
        return entry
    if not o.ok:
        entry.update(status="failed", error=o.error, unclosed=unclosed_entries(o.unclosed))
        return entry
    st = o.stats
    entry.update(
        status="ok",
        unclosed=unclosed_entries(o.unclosed),
        delta=st["delta"],
        noise=st["noise"],
        radius=st["radius"],
        # δ of the trace kept over the slice's estimate (> 1: a coarser trace closed
        # every curve where the first left one open; Tuning.coarse_factors)
        coarse=st.get("coarse", 1.0),
        # the slice's own δ estimate (delta is coarse × it)
        delta_estimate=st["delta"] / st.get("coarse", 1.0),
        fragments=st["fragments"],
        crossings_split=st["crossings_split"],
        # crossings the tracer passed by switching strands, split at their pinch
        pinches_split=st.get("pinches_split", 0),
        contours_closed=st["contours_closed"],
        # each contour's object ID, in the contour CSV's order (None: an open curve)
        objects=list(o.objects),
        contours_open=st["contours_open"],
        points_unexplained=st["points_unexplained"],
        point_accesses={
            "inclusion": st["point_accesses_inclusion"],
            "decimation": st["point_accesses_decimation"],
        },
        seeds=st["seeds"],
        trials_histogram=st["trials_histogram"],
        # refinement (None when --no-refine): mean vertex displacement, input units
        refine_mean_displacement=st.get("refine_mean_displacement"),
    )
    if o.fill_reason is not None:
        # its own sample failed; the contours come from its neighbours' points
        entry.update(fill_reason=o.fill_reason)
    if o.repaired_from is not None:
        # the tracer's figures above describe the first reconstruction
        entry.update(repaired_from=prior_stem, contours_before=o.contours_before)
    return entry


def sort_slices(entries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Return the entries in z order.

    A file whose z could not be read (a 3-column file with a bad row) goes right after
    the file that precedes it in natural file-name order.

    Examples
    --------
    >>> es = [{"stem": "s2", "z": None}, {"stem": "s3", "z": 2.0}, {"stem": "s1", "z": 0.0}]
    >>> [e["stem"] for e in sort_slices(es)]
    ['s1', 's2', 's3']
    """
    known = sorted((e for e in entries if e["z"] is not None), key=lambda e: e["z"])
    unknown = sorted((e for e in entries if e["z"] is None), key=lambda e: natural_key(e["stem"]))
    out = list(known)
    for e in unknown:
        key = natural_key(e["stem"])
        pos = 0
        for i, k in enumerate(out):
            if natural_key(k["stem"]) < key:
                pos = i + 1
        out.insert(pos, e)
    return out


def object_entries(entries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Return one entry per object ID: the slices it spans and its contours.

    Parameters
    ----------
    entries : list of dict
        Slice entries in z order (:func:`slice_entry`); those with ``objects``.

    Returns
    -------
    list of dict
        ``{"object", "first", "last", "slices", "contours"}`` by ID: the stems of its
        first and last slices, how many slices and contours (outer boundaries and the
        holes in them) it has.

    Examples
    --------
    >>> es = [{"stem": "a", "objects": [0]}, {"stem": "b", "objects": [1, 2, None]}]
    >>> es += [{"stem": "c", "objects": [2, 2]}]
    >>> [(o["object"], o["first"], o["last"], o["slices"]) for o in object_entries(es)]
    [(0, 'a', 'a', 1), (1, 'b', 'b', 1), (2, 'b', 'c', 2)]
    """
    out: dict[int, dict[str, Any]] = {}
    for e in entries:
        seen = set()
        for obj in e.get("objects") or []:
            if obj is None:
                continue
            o = out.setdefault(
                obj,
                {"object": obj, "first": e["stem"], "last": e["stem"], "slices": 0, "contours": 0},
            )
            o["contours"] += 1
            if obj not in seen:
                seen.add(obj)
                o["slices"] += 1
                o["last"] = e["stem"]
    return [out[k] for k in sorted(out)]


def _machine() -> dict[str, Any]:
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
    }


def build_report(
    source: str,
    cfg: RunConfig,
    entries: list[dict[str, Any]],
    *,
    frame: dict[str, Any] | None,
    mesh: dict[str, Any] | None,
    gaps: list[dict[str, Any]],
    seconds: dict[str, float],
) -> dict[str, Any]:
    """Return report.json's content.

    Parameters
    ----------
    source : str
        The input as given.
    cfg : RunConfig
    entries : list of dict
        Per slice (:func:`slice_entry`, :func:`file_error_entry`), in any order.
    frame : dict or None
        The slice frame of a sliced cloud.
    mesh : dict or None
        The mesh summary, or ``{"error": ...}``.
    gaps : list of dict
        Gaps of the z spacing that were lofted across.
    seconds : dict
        Time per stage.
    """
    entries = sort_slices(entries)
    status = [e["status"] for e in entries]
    return {
        "tool": "ellipca_cli",
        "version": __version__,
        "input": source,
        "parameters": {
            "trace": asdict(cfg.trace),
            "topology": asdict(cfg.topology),
            "loft": asdict(cfg.loft),
            "mesh_format": cfg.mesh_format,
            "workers": cfg.n_workers,
            "scheduler": cfg.scheduler,
            "fill_missing": cfg.fill,
            "repair": cfg.repair,
            "z_spacing": cfg.z_spacing,
            "z0": cfg.z0,
            "z_tolerance": cfg.z_tolerance,
            "invariant_checks": cfg.checks,
        },
        "machine": _machine(),
        "frame": frame,
        "slices": entries,
        "gaps": gaps,
        "objects": object_entries(entries),
        "mesh": mesh,
        "summary": {
            "slices": len(entries),
            "ok": status.count("ok"),
            "failed": status.count("failed"),
            "internal_errors": status.count("internal_error"),
        },
        "seconds": {k: round(v, 4) for k, v in seconds.items()},
    }

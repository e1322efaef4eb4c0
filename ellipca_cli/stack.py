"""Slice-to-slice consistency of a stack: repair with a neighbour as prior, filled gaps.

Pure: arrays and contours in, contours out; no files, processes or terminal. The
pipeline hands in the map function (a process pool's map) and a progress wrapper.

- :func:`reconstruct_with_prior`: one slice reconstructed one contour of a neighbouring
  slice at a time, for curves closer than the support can resolve.
- :func:`repair_from_neighbours`: slices whose contours do not correspond one to one
  with a neighbour's are reconstructed again with that neighbour as a prior, and keep
  the result only where it makes the stack more consistent.
- :func:`fill_missing`: a slice inserted where the z spacing shows a gap of one slice
  (:func:`fill_points`, also the sample of a failed slice that ``--fill-missing``
  fills).
- :func:`material_region`: the even-odd material of a slice's contours, the reference
  of ``split=auto``.
- :func:`resplit_from_neighbours`: ``split=auto``'s second pass, crossings reconnected
  with the neighbours' material as reference.
- :func:`find_gaps`: where the z spacing jumps (lofted across, worth a warning).
- :func:`object_ids`: a stable ID per body across slices, from the loft's correspondence.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Iterable

import numpy as np

from .contour import Contour, nest, polyline_length
from .geometry import DenseCurves, even_odd_region, near_curves, unique_rows
from .io import Slice, Stack
from .outcome import SliceOutcome
from .params import OBJECT_CONTINUATION, LoftParams, TopologyParams, TraceParams
from .pca import Scale
from .reconstruction import reconstruct_slice
from .refine import refine_contours
from .topology import check_manifold, integrate
from .trace import trace, validate_points

__all__ = [
    "fill_missing",
    "fill_points",
    "find_gaps",
    "material_region",
    "object_ids",
    "reconstruct_with_prior",
    "repair_from_neighbours",
    "resplit_from_neighbours",
]

log = logging.getLogger(__name__)


def _no_progress(iterable: Iterable, *, total: int, desc: str) -> Iterable:
    """Return the iterable itself (the default progress wrapper)."""
    return iterable


def reconstruct_with_prior(
    points: np.ndarray,
    prior: list[Contour],
    scale: Scale,
    *,
    trace_params: TraceParams | None = None,
    topology_params: TopologyParams | None = None,
) -> list[Contour] | None:
    """Reconstruct a slice one contour of a neighbouring slice at a time.

    Where two curves of a slice come closer than the support can resolve (fingers a few
    noise widths apart), the tracer may cross from one to the other; the neighbouring
    slice, where the same curves were resolved, says which points belong together. Each
    point goes to its nearest prior contour, each group is traced and integrated on its
    own with the slice's scale; points are then reassigned to the nearest of the groups'
    traces and the groups traced again (at most 3 rounds: a neighbour's contour may be
    smaller or shifted). The result is accepted only if every group yields exactly one
    closed contour (open leftovers are dropped) and the contours together are a
    1-manifold. Groups whose
    points make no single closed curve (a genuine change of topology between the slices)
    return None, and the caller keeps its own reconstruction. The groups' curves are
    closed only where the sample supports it: a group is not a section but a part of one,
    and forcing it shut (``TopologyParams.closed``) would chord each arc of a genuine
    merge into a section of its own, so that a prior that does not fit would seem to.
    Every contour returned is closed, so the repair keeps the stack's closed sections.

    Parameters
    ----------
    points : ndarray of shape (N, 2)
    prior : list of Contour
        The neighbouring slice's contours (closed ones are used; at least two).
    scale : Scale
        The slice's own scale estimate (groups are too small to estimate it).
    trace_params, topology_params : optional
        ``topology_params.closed`` is ignored (see above).

    Returns
    -------
    list of Contour, or None when the prior does not fit
    """
    pts = validate_points(points)
    rings_prior = [c for c in prior if c.closed and len(c.points) >= 3]
    if len(rings_prior) < 2 or len(pts) < 3:
        return None
    step = 0.5 * scale.delta
    tp = dataclasses.replace(
        trace_params or TraceParams(), delta=scale.delta, noise=scale.noise, radius=scale.radius
    )
    # the pipeline passes the stack's closed=True; a group must not be forced shut
    gp = dataclasses.replace(topology_params or TopologyParams(), closed=False)
    band = max(2.0 * scale.noise, scale.delta)
    guides: list[tuple[np.ndarray, bool]] = [(c.points, True) for c in rings_prior]
    label = None
    for _ in range(3):
        # assign every point to the nearest guide curve: the prior first, then what each
        # group traced (a neighbour's contour may be smaller or shifted; the traces of
        # the groups are where the curves of this slice are)
        dc = DenseCurves.of(guides, step=step)
        _, near = dc.tree.query(pts)
        new_label = dc.owner[near]
        if label is not None and np.array_equal(new_label, label):
            break
        label = new_label
        rings, ok = [], True
        for g in range(len(rings_prior)):
            sub = pts[label == g]
            if len(sub) < 3:
                ok = False
                continue
            tr = trace(sub, params=tp)
            ig = integrate(
                [f.points for f in tr.fragments],
                radius=scale.radius,
                band=band,
                params=gp,
                points=sub,
                delta=scale.delta,
                noise=scale.noise,
            )
            # one closed contour per group; open leftovers (a few points of the other
            # curve where the bands overlap) are dropped, the caller checks that the
            # points stay explained
            closed = [c for c in ig.contours if c.closed]
            if len(closed) == 1:
                rings.append(closed[0].points)
            else:
                ok = False
            if ig.contours:  # the longest trace guides the next assignment
                c = max(ig.contours, key=lambda c: polyline_length(c.points, closed=c.closed))
                guides[g] = (c.points, c.closed)
        if ok:
            contours = nest(rings)
            return None if check_manifold(contours) else contours
    return None


def fill_missing(stack: Stack) -> Stack:
    """Insert a slice where the z spacing shows a gap of exactly one slice.

    The new slice's points are the points of slices i−1 and i+1 projected onto its plane
    (the paper's Hand experiment, Sect. 4.1): a doubly noisy sample.

    Parameters
    ----------
    stack : Stack

    Returns
    -------
    Stack
        With the filled slices marked ``filled=True``.
    """
    z = stack.z
    if len(z) < 3:
        return stack
    h = float(np.median(np.diff(z)))
    out = [stack.slices[0]]
    for a, b in zip(stack.slices, stack.slices[1:], strict=False):
        gap = b.z - a.z
        if abs(gap - 2 * h) <= 0.25 * h:
            pts = fill_points(a, b)
            zm = 0.5 * (a.z + b.z)
            out.append(
                Slice(
                    pts,
                    zm,
                    f"filled from {a.stem} and {b.stem}",
                    f"filled_{a.stem}_{b.stem}",
                    len(pts),
                    0,
                    filled=True,
                )
            )
        out.append(b)
    return Stack(out, np.array([s.z for s in out]), stack.errors)


def fill_points(a: Slice, b: Slice) -> np.ndarray:
    """Return the sample of a slice filled between slices a and b: their points, projected.

    The points of both neighbours, each once (the paper's Hand experiment, Sect. 4.1),
    in a fixed order: a doubly noisy sample of the section between them.

    Parameters
    ----------
    a, b : Slice

    Returns
    -------
    ndarray of shape (N, 2)

    Examples
    --------
    >>> def one(p, z):
    ...     return Slice(np.array(p, dtype=float), z, "f", "s", len(p), 0)
    >>> fill_points(one([[1, 0], [0, 1]], 0.0), one([[0, 1], [2, 2]], 2.0)).tolist()
    [[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]]
    """
    return unique_rows(np.vstack([a.points, b.points]))


def material_region(contours: list[Contour]) -> object | None:
    """Return the even-odd material region of a slice's closed contours (None without any).

    Parameters
    ----------
    contours : list of Contour

    Returns
    -------
    shapely geometry or None
        The reference of ``split=auto`` for a neighbouring slice.

    Examples
    --------
    >>> sq = np.array([[0.0, 0], [4, 0], [4, 4], [0, 4]])
    >>> material_region([Contour(sq, closed=True), Contour(sq / 4 + 1, closed=True)]).area
    15.0
    """
    rings = [c.points for c in contours if c.closed and len(c.points) >= 3]
    return even_odd_region(rings) if rings else None


def _explained(points: np.ndarray, contours: list[Contour], band: float) -> float:
    """Fraction of the points within ``band`` of the contours."""
    if not contours or not len(points):
        return 0.0
    curves = [(c.points, c.closed) for c in contours]
    return float(near_curves(points, curves, within=band, step=0.5 * band).mean())


def _pair_job(args: tuple) -> bool:
    """One_to_one of two slices' contours (runs in a worker)."""
    from .loft import one_to_one

    a, b, dz = args
    return one_to_one(a, b, dz=dz)


def _prior_job(args: tuple) -> tuple[list[Contour] | None, list[bool], float, dict]:
    """One repair attempt (runs in a worker): slice k again with neighbour j as prior.

    Returns the contours (None when the prior does not fit; refined when the topology
    parameters ask for it), their consistency with each of the slice's neighbours, the
    fraction of the slice's points they explain and the refinement's statistics.
    """
    from .loft import one_to_one

    points, prior, scale, tp, gp, neighbours, band = args
    cs = reconstruct_with_prior(points, prior, scale, trace_params=tp, topology_params=gp)
    if cs is None:
        return None, [], 0.0, {}
    refined: dict = {}
    if gp.refine:
        # the repaired contours are placed on their points as a first pass's are
        rf = refine_contours(cs, points, radius=scale.radius, band=band, tuning=gp.tuning)
        cs = rf.contours
        refined = {
            "refine_mean_displacement": rf.mean_displacement,
            "refine_moved": rf.moved,
            "refine_kept": rf.kept,
            "refine_vertices_in": rf.vertices_in,
            "refine_vertices_out": rf.vertices_out,
        }
    cons = [one_to_one(cs, nb, dz=dz) for nb, dz in neighbours]
    return cs, cons, _explained(points, cs, band), refined


def repair_from_neighbours(
    slices: list[Slice],
    results: list[SliceOutcome],
    tp: TraceParams,
    gp: TopologyParams,
    *,
    map_fn: Callable[[Callable, Iterable], Iterable] | None = None,
    progress: Callable[..., Iterable] | None = None,
) -> None:
    """Re-reconstruct slices that break the stack's continuity, with a neighbour as prior.

    A slice is consistent with a neighbour when their contours correspond one to one
    (:func:`ellipca_cli.loft.one_to_one`). A slice consistent with fewer of its
    neighbours than it has is reconstructed again with each inconsistent neighbour's
    contours as the prior (:func:`reconstruct_with_prior`); the new
    contours replace the old ones only if they are consistent with more neighbours (or
    with as many, separating more contours) and explain the slice's points as well
    (within 2 %). Where the topology really changes between two slices (a branching)
    the prior's groups do not form single closed curves and nothing changes.

    Each pass tries every inconsistent slice against the stack as it was at the start of
    the pass (the attempts are independent jobs for ``map_fn``, a process pool's map)
    and then applies the accepted ones; passes repeat while a slice changes (a slice is
    repaired at most twice), so a repaired slice serves as the prior of the next one and
    a run of bad slices is repaired from its ends inwards. Deterministic and independent
    of the worker count. Updates ``results`` in place; a repaired slice gets
    ``repaired_from`` (the neighbour's index) and ``contours_before``, and an empty
    ``unclosed`` (its new contours are all closed).

    Parameters
    ----------
    slices : list of Slice
    results : list of SliceOutcome
        The pipeline's per-slice outcomes, in slice order; updated in place.
    tp, gp : TraceParams, TopologyParams
    map_fn : callable, optional
        ``map_fn(fn, jobs)``: the results of ``fn`` over ``jobs``, in order (the builtin
        ``map`` by default; a process pool's map in the pipeline).
    progress : callable, optional
        ``progress(iterable, total=..., desc=...)``: wraps the repair attempts' results
        (a progress bar in the pipeline; nothing by default).
    """
    n = len(results)
    show = progress or _no_progress
    zs = [s.z for s in slices]
    run = map_fn or map
    consistent: dict[tuple[int, int], bool] = {}

    def nbrs(k: int) -> list[int]:
        return [j for j in (k - 1, k + 1) if 0 <= j < n and results[j].ok]

    times: dict[int, int] = {}  # how often each slice was repaired (at most twice)
    tried: set[tuple[int, int, int, int]] = set()  # (k, j, times[k], times[j]) attempted
    for _ in range(n):  # a run of L bad slices is repaired from its ends in L passes
        pairs = [
            (k, k + 1)
            for k in range(n - 1)
            if results[k].ok and results[k + 1].ok and (k, k + 1) not in consistent
        ]
        jobs = [(results[a].contours, results[b].contours, zs[b] - zs[a]) for a, b in pairs]
        consistent.update(zip(pairs, run(_pair_job, jobs), strict=True))

        def ok_with(k: int, j: int) -> bool:
            return consistent[(min(j, k), max(j, k))]

        todo = [
            k
            for k in range(n)
            if results[k].ok and times.get(k, 0) < 2 and not all(ok_with(k, j) for j in nbrs(k))
        ]
        attempts, jobs = [], []
        for k in todo:
            st = results[k].stats
            scale = Scale(st["delta"], st["noise"], st["radius"], 0.0, st["delta"])
            band = max(2.0 * st["noise"], st["delta"])
            neighbours = [(results[i].contours, abs(zs[i] - zs[k])) for i in nbrs(k)]
            for j in nbrs(k):
                key = (k, j, times.get(k, 0), times.get(j, 0))
                if not ok_with(k, j) and key not in tried:  # (same inputs, same outcome)
                    tried.add(key)
                    attempts.append((k, j))
                    jobs.append(
                        (slices[k].points, results[j].contours, scale, tp, gp, neighbours, band)
                    )
        outcomes = list(show(run(_prior_job, jobs), total=len(jobs), desc="repair"))
        best: dict[int, tuple] = {}
        for (k, j), (cs, cons, expl, refined) in zip(attempts, outcomes, strict=True):
            if cs is None:
                continue
            r = results[k]
            js = nbrs(k)
            score0 = sum(ok_with(k, i) for i in js)
            score = sum(cons)
            st = r.stats
            band = max(2.0 * st["noise"], st["delta"])
            # more consistent neighbours, or as many and a finer separation: each group
            # closing on its own is the points' evidence for the split (two neighbouring
            # slices merged the same way tie otherwise)
            n_new, n_old = len(cs), sum(1 for c in r.contours if c.closed)
            if not (score > score0 or (score == score0 and n_new > n_old)):
                continue
            if expl < _explained(slices[k].points, r.contours, band) - 0.02:
                continue
            if k not in best or (score, n_new) > best[k][0]:
                best[k] = ((score, n_new), j, cs, refined)
        for k in sorted(best):
            _, j, cs, refined = best[k]
            r = results[k]
            log.info("slice %s reconstructed again with slice %s as prior", k, j)
            times[k] = times.get(k, 0) + 1
            if r.contours_before is None:
                r.contours_before = sum(1 for c in r.contours if c.closed)
            r.contours = cs
            r.repaired_from = j
            r.crossings = []
            r.unclosed = []  # every contour of an accepted repair is closed
            r.trace = None  # the first trace's fragments no longer describe the contours
            r.stats = {
                **{key: v for key, v in r.stats.items() if not key.startswith("refine_")},
                **refined,  # the first pass's refinement no longer describes the contours
                "contours_closed": sum(1 for c in cs if c.closed),
                "contours_open": sum(1 for c in cs if not c.closed),
            }
            for key in [key for key in consistent if k in key]:
                del consistent[key]
        if not best:
            break


def resplit_from_neighbours(
    slices: list[Slice],
    results: list[SliceOutcome],
    gp: TopologyParams,
    *,
    progress: Callable[..., Iterable] | None = None,
) -> None:
    """Integrate each slice that split crossings again, its neighbours' material as reference.

    ``split=auto`` decides how a crossing reconnects by the material of the slices on
    either side (:func:`material_region`); the fragments are reused (``trace`` of
    each outcome). Updates ``results`` in place; a slice without a reconstructed
    neighbour keeps its first integration.

    Parameters
    ----------
    slices : list of Slice
    results : list of SliceOutcome
        In slice order; those with a ``trace`` and crossings split are integrated again.
    gp : TopologyParams
    progress : callable, optional
        ``progress(iterable, total=..., desc=...)``.
    """
    show = progress or _no_progress
    n = len(results)
    todo = [
        k
        for k, r in enumerate(results)
        if r.ok and r.trace is not None and r.stats.get("crossings_split")
    ]
    for k in show(todo, total=len(todo), desc="integration"):
        nb = [results[j].contours for j in (k - 1, k + 1) if 0 <= j < n and results[j].ok]
        ref = [m for m in (material_region(cs) for cs in nb) if m is not None]
        if not ref:
            continue
        res = reconstruct_slice(
            slices[k].points, reference=ref, topology_params=gp, trace_result=results[k].trace
        )
        r = results[k]
        r.contours = res.contours
        # the trace reused is the one the first pass kept, at its coarse factor
        r.stats = {**res.stats, "coarse": r.stats.get("coarse", 1.0)}
        r.crossings = res.integration.crossings
        r.unclosed = list(res.integration.unclosed)


def find_gaps(z: np.ndarray, *, factor: float = 1.5) -> list[tuple[int, int]]:
    """Return the pairs of consecutive levels farther apart than ``factor`` × the spacing.

    The spacing is the median of the level differences; with fewer than three levels
    there is no spacing to compare with and no gap.

    Parameters
    ----------
    z : ndarray of shape (S,)
        Increasing levels.
    factor : float
        A difference above ``factor`` times the median spacing is a gap (1.5: more
        than half a slice is missing).

    Returns
    -------
    list of (int, int)
        Indices ``(i, i + 1)`` of the levels on either side of each gap.

    Examples
    --------
    >>> find_gaps(np.array([0.0, 1.0, 2.0, 100.0]))
    [(2, 3)]
    >>> find_gaps(np.array([0.0, 1.0, 2.0]))
    []
    """
    z = np.asarray(z, dtype=np.float64)
    if len(z) < 3:
        return []
    d = np.diff(z)
    h = float(np.median(d))
    if not h > 0:
        return []
    return [(int(i), int(i) + 1) for i in np.flatnonzero(d > factor * h)]


# ---------------------------------------------------------------- object IDs


def _nested(cs: list[Contour]) -> tuple[list[Contour], list[int]]:
    """Return the closed contours nested as the loft nests them, and their indices in cs.

    :func:`~ellipca_cli.contour.nest` reorders the curves (by decreasing area) and may
    reverse them; each nested contour is found again among the originals by its
    vertices.
    """
    idx = [k for k, c in enumerate(cs) if c.closed and len(c.points) >= 3]
    nested = nest([cs[k].points for k in idx])
    free = list(idx)
    orig = []
    for c in nested:
        k = next(
            k
            for k in free
            if len(cs[k].points) == len(c.points)
            and (
                np.array_equal(cs[k].points, c.points)
                or np.array_equal(cs[k].points[::-1], c.points)
            )
        )
        free.remove(k)
        orig.append(k)
    return nested, orig


def _continuation_job(args: tuple) -> list[tuple[int, int]]:
    """Return the pairs (i, j) of bodies of two consecutive slices where j continues i.

    Runs in a worker. Indices are into each slice's own contour list. The pairs are the
    loft's correspondence (:mod:`ellipca_cli.loft.correspondence`) between outer
    boundaries (even depth): every pair of a one-to-one component, and in a branching
    or merging component the pairs whose overlap exceeds ``OBJECT_CONTINUATION`` of
    each one's nesting face.
    """
    from .loft.correspondence import _components, _faces, _match

    a, b, prm, dz = args
    (lo, oa), (hi, ob) = _nested(a), _nested(b)
    if not lo or not hi:
        return []
    pairs = _match(lo, hi, prm, dz)
    pa = pb = None
    out = []
    for ga, gb in _components(len(lo), len(hi), pairs):
        if not ga or not gb or lo[ga[0]].depth % 2:
            continue  # a contour without a partner, or holes (they follow their body)
        if len(ga) == 1 and len(gb) == 1:
            out.append((oa[ga[0]], ob[gb[0]]))
            continue
        if pa is None:
            pa, pb = _faces(lo), _faces(hi)
        for i, j in pairs:
            if i not in ga or j not in gb:
                continue
            inter = pa[i].intersection(pb[j]).area
            if inter > OBJECT_CONTINUATION * max(pa[i].area, pb[j].area):
                out.append((oa[i], ob[j]))
    return out


def object_ids(
    contours: list[list[Contour]],
    z: np.ndarray,
    *,
    params: LoftParams | None = None,
    map_fn: Callable[[Callable, Iterable], Iterable] | None = None,
) -> list[list[int | None]]:
    """Give every body of a stack an ID that it keeps from slice to slice.

    Two contours of consecutive slices are the same object when the loft pairs them
    (its correspondence: overlap of the nesting faces) and the pair is the whole of
    their component, or, where a body branches or merges, when their overlap is more
    than ``OBJECT_CONTINUATION`` of each one's region: the branch that carries on most
    of the body keeps its ID, the others start new objects; a body that splits into
    parts of similar size ends, and each part is a new object. The objects are the
    components of these continuations (union-find). A hole has the ID of the body it
    lies in (the contour around it); an open curve, which is not lofted, has none.

    IDs are numbered from 0 by the slice where an object first appears (in z order),
    then by the position of its contour there (the vertices' mean, x then y): they
    depend on the contours alone, not on their order in a slice or on the workers.

    Parameters
    ----------
    contours : list (S) of list of Contour
        Per slice, in z order.
    z : ndarray of shape (S,)
        Increasing slice levels (the loft's overlap tolerance is in units of their
        spacing).
    params : LoftParams, optional
        The loft's parameters (``proximity``, ``overlap_tolerance``).
    map_fn : callable, optional
        ``map``-like function for the slabs (a process pool's ``map``).

    Returns
    -------
    list (S) of list of int or None
        Per slice, the object ID of each contour, in the slice's contour order.

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    >>> ring = np.column_stack([np.cos(t), np.sin(t)])
    >>> def two(dx):  # two discs dx apart
    ...     return [Contour(ring - [dx, 0], closed=True), Contour(ring + [dx, 0], closed=True)]
    >>> object_ids([[Contour(ring * 3, closed=True)], two(1.5), two(1.6)], np.arange(3.0))
    [[0], [1, 2], [1, 2]]
    """
    prm = params if params is not None else LoftParams()
    z = np.asarray(z, dtype=np.float64)
    dz = np.diff(z) if len(z) > 1 else np.ones(0)
    jobs = [(contours[k], contours[k + 1], prm, float(dz[k])) for k in range(len(contours) - 1)]
    links = list((map_fn or map)(_continuation_job, jobs))
    # union-find over the bodies (slice, contour); the smaller root wins, so each
    # object's root is its first contour in z order
    parent: dict[tuple[int, int], tuple[int, int]] = {}

    def find(x: tuple[int, int]) -> tuple[int, int]:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    nests = [_nested(cs) for cs in contours]
    for k, (nested, orig) in enumerate(nests):
        for c, i in zip(nested, orig, strict=True):
            if c.depth % 2 == 0:
                parent[(k, i)] = (k, i)
    for k, pairs in enumerate(links):
        for i, j in pairs:
            ra, rb = find((k, i)), find((k + 1, j))
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    roots = sorted(
        {find(x) for x in parent},
        key=lambda r: (r[0], *np.mean(contours[r[0]][r[1]].points, axis=0).tolist(), r[1]),
    )
    number = {r: n for n, r in enumerate(roots)}
    out: list[list[int | None]] = []
    for k, (nested, orig) in enumerate(nests):
        ids: list[int | None] = [None] * len(contours[k])
        for m, i in enumerate(orig):
            # a hole takes its body's ID: up the nesting to the nearest even depth
            while nested[m].depth % 2:
                m = nested[m].parent  # type: ignore[assignment]
            ids[i] = number[find((k, orig[m]))]
        out.append(ids)
    return out

"""BENCHMARKS.md section 8, "real sampling": slices sampled as real data is (issue 11).

The cases come from :mod:`corpus` (2D random-position families and slabs of meshes
shipped inside pyvista and made with trimesh). Each slice is reconstructed by

* **ours**: ``ellipca_cli.reconstruct(points, closed=True)``: a slice of a stack
  of closed sections, where every curve must close;
* **concave hull** (the yardstick): ``shapely.concave_hull(MultiPoint(points),
  ratio=0.2)``; its polygon's exterior and interiors are its contours (shapely's default
  ``allow_holes=False`` gives none, and one polygon can never be two components).

Scoring rule (issue 11: "exactly one closed contour per true loop of area ≥ (10 s)²,
each matched one-to-one with area IoU ≥ 0.9"), with ``s`` the case's mean sample
spacing along the true curves:

1. The true loops are the truth's rings (the material is their even-odd region); a loop
   *counts* when the area it encloses is at least ``case.min_area`` = (10 s)² (0 in the
   ``tiny`` family, where every loop counts).
2. Each reconstructed closed contour is filled (``make_valid`` if it self-intersects).
   The IoU of a true loop and a contour is that of the two filled regions, so a hole is
   compared with the hole that bounds it. Counted loops and contours are paired
   one-to-one by a maximum-IoU assignment (``linear_sum_assignment``); every counted
   loop needs a partner with IoU ≥ 0.9.
3. A closed contour left without a partner fails the slice when its area is at least
   (10 s)² (a spurious or merged curve); smaller ones are tolerated (a tiny section the
   truth may not count either).
4. Any open curve fails the slice: closure was asked for.
5. An exception fails the slice (reason: the exception's message).

A slice is *right* when none of 2–5 fails it. Also measured: the two-sided Hausdorff
distance from the contours to the true rings (column ``H ≤ a + 3s``: right and within
the noise half-width ``a`` plus 3 spacings, the issue's geometric criterion of the 2D
suite; given for the 2D families, where ``a`` is the whole noise; on slabs the
projection adds its own spread), the time per case, and for mesh families the stacks
(one mesh, one sampling, one axis, one seed) with every slice right.

Fresh seeds: family seeds are ``seed_base + k``; the default base comes from the date, and
the run prints it, so each day draws fresh seeds and any run can be repeated.

Usage::

    .venv/bin/python bench/real_sampling.py [--quick] [--families F ...] [--seeds N]
        [--mesh-seeds M] [--seed-base B] [--workers 2] [--figure PATH] [-v]
"""

from __future__ import annotations

import argparse
import concurrent.futures
import sys
import textwrap
import time
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ellipca_cli.geometry import filled

sys.path.insert(0, str(Path(__file__).parent))

import corpus as C

IOU_MIN = 0.9  # issue 11
HULL_RATIO = 0.2
H_SPACINGS = 3.0  # geometric criterion: Hausdorff ≤ noise + 3 spacings


@dataclass(frozen=True)
class Score:
    """The verdict on one method's contours for one slice."""

    right: bool
    reason: str  # "" when right
    n_closed: int
    n_open: int
    hausdorff: float  # in input units
    seconds: float
    raised: bool = False  # the reconstruction raised (the reason is its message)


def score(curves: list[tuple[np.ndarray, bool]], case: C.Case, *, seconds: float = 0.0) -> Score:
    """Judge reconstructed curves against a case's truth (rule: module docstring).

    Parameters
    ----------
    curves : list of (ndarray of shape (M, 2), bool)
        The contours and their closed flags.
    case : Case
    seconds : float
        Time the reconstruction took (recorded only).

    Returns
    -------
    Score
    """
    from scipy.optimize import linear_sum_assignment

    from ellipca_cli.metrics import curve_hausdorff

    closed = [p for p, c in curves if c and len(p) >= 3]
    n_open = sum(1 for p, c in curves if not c)
    truth = [filled(r) for r in case.truth]
    counted = [t for t in truth if t.area >= case.min_area]
    got = [filled(p) for p in closed]
    iou = np.zeros((len(counted), len(got)))
    for i, t in enumerate(counted):
        for j, g in enumerate(got):
            if t.intersects(g):
                inter = t.intersection(g).area
                iou[i, j] = inter / (t.area + g.area - inter)
    reasons = []
    partner = np.full(len(counted), -1)
    if len(counted) and len(got):
        r, c = linear_sum_assignment(-iou)
        partner[r] = c
    best = [float(iou[i, partner[i]]) if partner[i] >= 0 else 0.0 for i in range(len(counted))]
    missed = [b for b in best if b < IOU_MIN]
    if not closed and counted:
        reasons.append("no closed contour")
    elif missed:
        reasons.append(f"{len(missed)} loop(s) unmatched (best IoU {max(missed):.2f})")
    # a contour paired with a loop it overlaps is that loop's (wrong or right) contour,
    # not an extra one
    used = {int(partner[i]) for i in range(len(counted)) if best[i] > 0}
    big = (C.BIG_LOOP * case.spacing) ** 2
    extra = [g.area for j, g in enumerate(got) if j not in used and g.area >= big]
    if extra:
        reasons.append(f"{len(extra)} extra contour(s) (area {max(extra) / big:.1f}·(10s)²)")
    if n_open:
        reasons.append(f"{n_open} open curve(s)")
    hd = curve_hausdorff(curves, [(r, True) for r in case.truth], step=case.spacing / 2)
    return Score(not reasons, "; ".join(reasons), len(closed), n_open, hd, seconds)


def ours(points: np.ndarray) -> list[tuple[np.ndarray, bool]]:
    """Our reconstruction of a slice of a stack of closed sections."""
    from ellipca_cli.reconstruction import reconstruct

    return [(c.points, c.closed) for c in reconstruct(points, closed=True)]


def concave_hull(points: np.ndarray) -> list[tuple[np.ndarray, bool]]:
    """The yardstick: shapely's concave hull (ratio 0.2), exterior and interiors."""
    import shapely

    hull = shapely.concave_hull(shapely.MultiPoint(points), ratio=HULL_RATIO)
    out = []
    for poly in shapely.get_parts(hull):
        if poly.geom_type != "Polygon":
            continue  # a hull of collinear points is a line: no contour
        for ring in [poly.exterior, *poly.interiors]:
            out.append((np.asarray(ring.coords)[:-1], True))
    return out


def evaluate(case: C.Case) -> tuple[Score, Score]:
    """Ours and the concave hull on one case."""
    t0 = time.perf_counter()
    try:
        cs = ours(case.points)
    except Exception as err:  # any exception is a failed slice: recorded, not raised
        s_ours = Score(False, f"{type(err).__name__}: {err}", 0, 0, np.inf, 0.0, raised=True)
    else:
        s_ours = score(cs, case, seconds=time.perf_counter() - t0)
    import shapely

    t0 = time.perf_counter()
    try:
        hull = concave_hull(case.points)
    except shapely.errors.GEOSException as err:  # GEOS fails on some vertex grids
        s_hull = Score(False, f"GEOSException: {err}", 0, 0, np.inf, 0.0, raised=True)
    else:
        s_hull = score(hull, case, seconds=time.perf_counter() - t0)
    return s_ours, s_hull


def _work(task: tuple) -> tuple[list[C.Case], list[tuple[Score, Score]], Counter]:
    """Build one piece of the corpus and evaluate its cases (runs in a worker)."""
    skipped: Counter = Counter()
    cases = C.generate(task, skipped)
    return cases, [evaluate(c) for c in cases], skipped


def run(
    families: list[str] | None = None,
    *,
    seeds: int,
    mesh_seeds: int,
    seed_base: int,
    quick: bool,
    workers: int = 2,
) -> tuple[list[C.Case], list[tuple[Score, Score]]]:
    """Build the corpus and evaluate every case (in a pool of ``workers`` processes).

    The pieces (a 2D family's seed, a mesh stack) are built and evaluated in the
    workers and gathered in order, so the result does not depend on the scheduling.
    The skipped slabs are added to :data:`corpus.SKIPPED`.
    """
    todo = C.tasks(
        families,
        seeds=[seed_base + k for k in range(seeds)],
        mesh_seeds=[seed_base + k for k in range(mesh_seeds)],
        quick=quick,
    )
    # the big stacks first, so that no worker is left with a long one at the end
    heavy = sorted(range(len(todo)), key=lambda i: len(todo[i]) == 3)
    if workers <= 1:
        done = {i: _work(todo[i]) for i in heavy}
    else:
        with concurrent.futures.ProcessPoolExecutor(max_workers=workers) as pool:
            done = dict(zip(heavy, pool.map(_work, [todo[i] for i in heavy]), strict=True))
    cases, results = [], []
    for i in range(len(todo)):
        cs, rs, sk = done[i]
        cases += cs
        results += rs
        C.SKIPPED.update(sk)
    return cases, results


def _right(cases: list[C.Case], results: list[tuple[Score, Score]], family: str) -> list[bool]:
    return [r[0].right for c, r in zip(cases, results, strict=True) if c.family == family]


def _stack(c: C.Case) -> tuple:
    m = c.meta
    return (m.get("source"), m.get("sampling"), m.get("axis"), c.seed)


def rows(cases: list[C.Case], results: list[tuple[Score, Score]]) -> list[list[str]]:
    """The per-family table (see :data:`HEADER`)."""
    by = defaultdict(list)
    for c, r in zip(cases, results, strict=True):
        by[c.family].append((c, r))
    out = []
    for fam in [f for f in C.FAMILIES if f in by]:
        items = by[fam]
        o = [r[0] for _, r in items]
        h = [r[1] for _, r in items]
        n = len(items)
        exc = sum(1 for s in o if s.raised)
        noclose = sum(1 for s in o if "no closed contour" in s.reason)
        opened = sum(1 for s in o if s.n_open)
        if fam in C.FAMILIES_2D:
            geo = np.mean(
                [s.right and s.hausdorff <= c.noise + H_SPACINGS * c.spacing for (c, _), s in
                 zip(items, o, strict=True)]
            )  # fmt: skip
            geo_s = f"{geo:.0%}"
            stacks = "—"
        else:
            geo_s = "—"
            st = defaultdict(list)
            for (c, _), s in zip(items, o, strict=True):
                st[_stack(c)].append(s.right)
            stacks = f"{sum(all(v) for v in st.values())}/{len(st)}"
        ms = 1000 * np.median([s.seconds for s in o])
        out.append(
            [
                fam,
                str(n),
                f"{np.mean([s.right for s in o]):.0%}",
                f"{np.mean([s.right for s in h]):.0%}",
                geo_s,
                str(exc),
                str(noclose),
                str(opened),
                stacks,
                f"{ms:.0f}",
            ]
        )
    return out


HEADER = [
    "family",
    "slices",
    "ours right",
    "concave hull right",
    "ours right, H ≤ a+3s",
    "ours: exceptions",
    "ours: no closed contour",
    "ours: with open curves",
    "stacks all right (ours)",
    "ours ms/slice (median)",
]


def _table(header: list[str], body: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(out)


def failures(cases: list[C.Case], results: list[tuple[Score, Score]]) -> list[str]:
    """One line per slice ours gets wrong: family, seed, index, where from, why."""
    out = []
    for c, (o, _) in zip(cases, results, strict=True):
        if not o.right:
            where = ", ".join(f"{k}={v}" for k, v in c.meta.items() if k != "noise_model")
            out.append(
                f"{c.family} seed {c.seed} #{c.index} ({where}; N={len(c.points)}): {o.reason}"
            )
    return out


def markdown(
    cases: list[C.Case],
    results: list[tuple[Score, Score]],
    *,
    seed_base: int,
    seeds: int,
    mesh_seeds: int,
    quick: bool,
    figure: str | None = None,
    seconds: float | None = None,
) -> list[str]:
    """BENCHMARKS.md section 8 as lines of markdown."""
    body = rows(cases, results)
    below = [f"{r[0]} {r[2]}" for r in body if np.mean(_right(cases, results, r[0])) < 0.95]
    st = defaultdict(list)
    for c, (o, _) in zip(cases, results, strict=True):
        if c.family in C.FAMILIES_MESH:
            st[_stack(c)].append(o.right)
    bad_stacks = sum(not all(v) for v in st.values())
    missed = []
    if below:
        missed.append("below 95 % in " + ", ".join(below))
    if bad_stacks:
        missed.append(f"{bad_stacks} of {len(st)} mesh stacks have a failed slice")
    slabs = "30 slabs along z" if quick else "40 slabs along z and along x"
    last = seed_base + max(seeds, mesh_seeds) - 1
    skipped = ", ".join(f"{k} {v}" for k, v in sorted(C.SKIPPED.items())) or "none"
    md = [
        "## 8. Real sampling",
        "",
        (
            f"{len(cases)} slices from `bench/corpus.py` (families described there): 2D "
            "curves sampled at uniformly random arc positions (gaps, 3:1 and 10:1 density "
            "jumps, corners of 30–150°, slots 2–4 noise widths wide, tight loops, tiny "
            f"clusters, nesting), {seeds} seeds each, and slabs 1–2 point spacings thick of "
            "pyvista's example meshes (ant, airplane, nut; iso-surfaces of frog_tissues.vti "
            "and channels.vti labels) and trimesh CAD solids, as vertices and as noisy "
            f"surface samples, {mesh_seeds} seed(s), {slabs} per stack. Seeds "
            f"{seed_base}…{last} (fresh each run; repeat with `--seed-base {seed_base}`)."
        ),
        "",
        (
            "Ours is `reconstruct(points, closed=True)`; the yardstick is "
            "`shapely.concave_hull(MultiPoint(points), ratio=0.2)`. A slice is right when "
            "every true loop of area ≥ (10 s)² (every loop for `tiny`) is matched "
            "one-to-one by a closed contour with area IoU ≥ 0.9, no unmatched closed contour "
            "of area ≥ (10 s)² remains, no curve is open and nothing raised (s: mean "
            "sample spacing along the curves; full rule in `bench/real_sampling.py`)."
        ),
        "",
        _table(HEADER, body),
        "",
        (
            "Skipped slabs (not closed, crossing shells, a face in the cutting plane, < 30 "
            f"points): {skipped}."
        ),
        "",
        "**Goal (≥ 95 % right in every family, no failed slice on a mesh stack): "
        + ("met.**" if not below and not bad_stacks else "missed**: " + "; ".join(missed) + "."),
        "",
    ]
    if seconds is not None:
        md[-1:-1] = [f"Section time: {seconds:.0f} s.", ""]
    if figure:
        md += [f"![real sampling]({figure})", ""]
    return md


def figure(
    cases: list[C.Case],
    results: list[tuple[Score, Score]],
    path: str | Path,
    *,
    families: tuple[str, ...] = (
        "gaps",
        "density10",
        "corners",
        "slots",
        "tight_loops",
        "nested",
        "frog",
        "cad",
    ),
) -> None:
    """Points, truth, ours and the concave hull for one slice of each of some families.

    Each panel shows the family's first slice that ours gets wrong (else its first).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    picks = []
    for fam in families:
        items = [(c, r) for c, r in zip(cases, results, strict=True) if c.family == fam]
        if items:
            bad = [it for it in items if not it[1][0].right]
            picks.append((bad or items)[0])
    if not picks:
        return
    ncol = 4
    nrow = (len(picks) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.4 * ncol, 5.3 * nrow + 0.8), squeeze=False)
    for ax in axes.ravel()[len(picks) :]:
        ax.axis("off")

    def draw(ax, p, closed, **kw):
        q = np.vstack([p, p[:1]]) if closed else p
        ax.plot(q[:, 0], q[:, 1], **kw)

    for ax, (c, (so, sh)) in zip(axes.ravel(), picks, strict=False):
        ax.scatter(*c.points.T, s=3, c="0.55", lw=0, zorder=1)
        for r in c.truth:
            draw(ax, r, True, color="k", lw=1.0, zorder=2)
        for p, cl in concave_hull(c.points):
            draw(ax, p, cl, color="tab:red", lw=1.2, ls=":", zorder=3)
        try:
            mine = ours(c.points)
        except Exception:  # the panel shows what there is
            mine = []
        for p, cl in mine:
            draw(ax, p, cl, color="tab:blue" if cl else "tab:orange", lw=1.4, zorder=4,
                 ls="-" if cl else "--")  # fmt: skip
            if not cl:
                ax.plot(*p[[0, -1]].T, "o", color="tab:orange", ms=4, zorder=5)
        src = c.meta.get("source") or c.meta.get("shape", "")
        extra = f" {c.meta['sampling']}" if "sampling" in c.meta else ""
        verdicts = [
            textwrap.fill(f"{who} {'right' if sc.right else 'wrong: ' + sc.reason}", 62)
            for who, sc in (("ours", so), ("hull", sh))
        ]
        ax.set_title(
            f"{c.family}: {src}{extra} (seed {c.seed} #{c.index}, N={len(c.points)})\n"
            + "\n".join(verdicts),
            fontsize=8,
        )
        ax.set_aspect("equal", adjustable="datalim")
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.yaxis.set_major_locator(MaxNLocator(4))
        ax.tick_params(labelsize=7)
    handles = [
        Line2D([], [], marker="o", ls="", color="0.55", ms=3, label="sample points"),
        Line2D([], [], color="k", lw=1.0, label="truth (section)"),
        Line2D([], [], color="tab:blue", lw=1.4, label="ours: closed contour"),
        Line2D([], [], color="tab:orange", lw=1.4, ls="--", marker="o", ms=4,
               label="ours: open curve (ends)"),
        Line2D([], [], color="tab:red", lw=1.2, ls=":", label="concave hull (ratio 0.2)"),
    ]  # fmt: skip
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=9, frameon=False)
    fig.suptitle(
        "Real sampling (bench/real_sampling.py): per family, the first slice ours gets wrong "
        "(else the first slice)",
        fontsize=11,
    )
    fig.tight_layout(rect=(0, 0.04, 1, 0.96), h_pad=2.0)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def default_seed_base() -> int:
    """Today's date as a number (YYYYMMDD): fresh seeds every day."""
    return int(time.strftime("%Y%m%d"))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer seeds, slabs and axes")
    ap.add_argument("--families", nargs="*", default=None, choices=list(C.FAMILIES))
    ap.add_argument("--seeds", type=int, default=None, help="2D seeds (20; quick 5)")
    ap.add_argument("--mesh-seeds", type=int, default=None, help="mesh seeds (2; quick 1)")
    ap.add_argument("--seed-base", type=int, default=None, help="first seed (default: date)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--figure", default=None, help="write the figure here (png)")
    ap.add_argument("--markdown", action="store_true", help="print the section as markdown")
    ap.add_argument("-v", action="store_true", help="list the slices ours gets wrong")
    a = ap.parse_args(argv)
    seeds = a.seeds or (5 if a.quick else 20)
    mesh_seeds = a.mesh_seeds or (1 if a.quick else 2)
    base = default_seed_base() if a.seed_base is None else a.seed_base
    print(f"seed base {base} (repeat with --seed-base {base})", file=sys.stderr)
    t0 = time.perf_counter()
    cases, results = run(
        a.families,
        seeds=seeds,
        mesh_seeds=mesh_seeds,
        seed_base=base,
        quick=a.quick,
        workers=a.workers,
    )
    dt = time.perf_counter() - t0
    if a.markdown:
        print(
            "\n".join(
                markdown(
                    cases,
                    results,
                    seed_base=base,
                    seeds=seeds,
                    mesh_seeds=mesh_seeds,
                    quick=a.quick,
                    seconds=dt,
                )
            )
        )
    else:
        body = rows(cases, results)
        width = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(HEADER)]
        print("  ".join(h.ljust(w) for h, w in zip(HEADER, width, strict=True)))
        for r in body:
            print("  ".join(v.ljust(w) for v, w in zip(r, width, strict=True)))
        print(f"skipped slabs: {dict(sorted(C.SKIPPED.items()))}")
        print(f"{len(cases)} slices in {dt:.0f} s")
    if a.v:
        for line in failures(cases, results):
            print(line)
    if a.figure:
        figure(cases, results, a.figure)


if __name__ == "__main__":
    main()

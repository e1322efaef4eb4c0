"""BENCHMARKS.md section 10, "Accuracy": where the contours sit, with and without refinement.

Issue 12 asks for this measurement (it calls it section 9, which the point clouds took).
Three parts, every figure with refinement on and off (``TopologyParams(refine=False)``,
``--no-refine``) side by side; the two share one trace per sample, so the difference is
the refinement alone:

* **Test curves.** Closed (circle, ellipse, smooth blob) and open (arc, sine) curves
  whose least radius of curvature is r ∈ :data:`RADII` δn, noise K ∈ :data:`NOISES` δn
  (uniform across the curve, ±K δn), sampled at a nominal spacing δn = 1 (``even``:
  :func:`~ellipca_cli.synth.sample_contours`, ±δn/4 jitter) and at independent random arc
  positions (``random``: :func:`~ellipca_cli.synth.sample_random_positions`),
  :data:`SEEDS` seeds each. Closed curves are reconstructed with ``closed=True`` (what
  a user who knows them to be closed asks for, as a stack does), open ones with the
  defaults. Measured on the runs with the right topology (one closed contour, or one open
  one; refinement never changes it): mean, RMS and max distance from the output to the
  true curve (at points 0.1 δn apart along the output, exact point-to-polyline distance),
  the area ratio output/true and the fraction of the sample inside the contour (closed
  curves), and the vertex count.
* **The committed stacks** (sample_data/hand, pelvis, skull) through
  :func:`~ellipca_cli.pipeline.run_stack`: per true contour, the area error of the
  reconstructed contour that overlaps it best and the fraction of the true contour's own
  points (those nearest to it) inside that contour; the mesh volume against the true mesh
  (truth/mesh.ply) whole, and both clipped to the slab between the first and the last
  slice (the caps beyond the end slices are extrapolation, not contour accuracy).
* **The issue's unit circle:** radius 1, 100 points, noise ±0.25 (a band 0.5 wide, the
  issue's "noise of 0.5 across it") and ±0.5; mean radial error along the output.

Usage::

    .venv/bin/python bench/accuracy.py [--quick] [--workers 2] [--figure PATH] [--markdown]
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import json
import tempfile
import time
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ellipca_cli.contour import Contour, resample, signed_area
from ellipca_cli.errors import EllipcaError
from ellipca_cli.geometry import densify
from ellipca_cli.params import TopologyParams
from ellipca_cli.reconstruction import reconstruct_slice
from ellipca_cli.synth import sample_contours, sample_random_positions

ROOT = Path(__file__).resolve().parent.parent

RADII = (3, 5, 10, 30, 100)  # time grows with length: r = 20 and 50 cost a third more
NOISES = (0.5, 1, 2, 3, 4, 6)
SEEDS = 10
RADII_QUICK = (3, 10, 100)
NOISES_QUICK = (0.5, 2, 6)
SEEDS_QUICK = 2
SAMPLINGS = ("even", "random")
CLOSED_SHAPES = ("circle", "ellipse", "blob")
OPEN_SHAPES = ("arc", "sine")
SHAPES = CLOSED_SHAPES + OPEN_SHAPES
STACKS = ("hand", "pelvis", "skull")
TRUTH_STEP = 0.05  # truth polylines, δn: chord error ≤ 0.05² / (8 · 3) ≈ 1e-4 δn
PROBE_STEP = 0.1  # distances are taken at output points this far apart (δn)
SEED_BASE = 12_000  # fixed: the section is deterministic (issue 12)

# issue 12's "Done when" bounds
RATIO_GOAL = 0.5
AREA_GOAL = 0.01
AREA_NOISE_MAX = 3
AREA_RADIUS_MIN = 10
INSIDE_GOAL = (0.45, 0.55)
VOLUME_GOAL = 0.01
CIRCLE_GOAL = 0.04
AREA_SCALE = 8.0  # the figure's area panel spans ±8 %


# ---------------------------------------------------------------- true curves


def _blob_unit(n: int = 4096) -> np.ndarray:
    """r(θ) = 1 + 0.15 cos 3θ: three bulges and three concave waists, smooth."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rr = 1 + 0.15 * np.cos(3 * t)
    return np.column_stack([rr * np.cos(t), rr * np.sin(t)])


def least_radius_of_curvature(p: np.ndarray, *, closed: bool) -> float:
    """Least |radius of curvature| of a densely sampled smooth polyline (finite differences)."""
    if closed:
        a, b, c = np.roll(p, 1, axis=0), p, np.roll(p, -1, axis=0)
    else:
        a, b, c = p[:-2], p[1:-1], p[2:]
    # circumradius of consecutive triples
    ab, bc, ca = (np.hypot(*(x - y).T) for x, y in ((a, b), (b, c), (c, a)))
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    rc = ab * bc * ca / np.maximum(2 * cross, 1e-300)
    return float(rc.min())


_BLOB_RC = least_radius_of_curvature(_blob_unit(), closed=True)


def true_curve(shape: str, r: float) -> tuple[np.ndarray, bool]:
    """Dense polyline (TRUTH_STEP apart) of a test curve whose least radius of curvature is r.

    circle: radius r; ellipse: semi-axes 2.25 r and 1.5 r (b²/a = r); blob: three bulges
    of radius r; arc: 270° of a circle of radius r; sine: one period of
    y = A sin(2π x / L), L = π² r, A = L / 4 (radius L² / (4π² A) = r at the crests).
    """
    if shape in ("circle", "arc"):
        span = 2 * np.pi if shape == "circle" else 1.5 * np.pi
        n = max(int(np.ceil(span * r / TRUTH_STEP)), 64)
        t = np.linspace(0, span, n, endpoint=shape == "arc")
        p, closed = r * np.column_stack([np.cos(t), np.sin(t)]), shape == "circle"
    elif shape == "ellipse":
        t = np.linspace(0, 2 * np.pi, 8192, endpoint=False)
        p, closed = np.column_stack([2.25 * r * np.cos(t), 1.5 * r * np.sin(t)]), True
    elif shape == "blob":
        p, closed = _blob_unit() * (r / _BLOB_RC), True
    elif shape == "sine":
        L = np.pi**2 * r
        x = np.linspace(0, L, 8192)
        p, closed = np.column_stack([x, L / 4 * np.sin(2 * np.pi * x / L)]), False
    else:
        raise ValueError(f"unknown shape {shape!r}; choose one of {', '.join(SHAPES)}")
    return resample(p, TRUTH_STEP, closed=closed), closed


def sample(
    curve: tuple[np.ndarray, bool], noise: float, sampling: str, rng: np.random.Generator
) -> np.ndarray:
    """A noisy sample of one true curve at δn = 1 (noise ±``noise``), in random order."""
    if sampling == "even":
        pts = sample_contours([curve], spacing=1.0, noise=noise, rng=rng)
    elif sampling == "random":
        pts = sample_random_positions([curve], spacing=1.0, half_width=noise, rng=rng)
    else:
        raise ValueError(f"unknown sampling {sampling!r}; choose one of {', '.join(SAMPLINGS)}")
    return pts[rng.permutation(len(pts))]


# ---------------------------------------------------------------- measures


def distances_to(probe: np.ndarray, truth: np.ndarray, *, closed: bool) -> np.ndarray:
    """Exact distance of each probe point to a dense, smooth true polyline.

    The nearest true vertex (cKDTree) and the two segments at it: exact where the truth
    is sampled far more densely than it bends (TRUTH_STEP).
    """
    _, i = cKDTree(truth).query(probe)
    n = len(truth)
    best = np.full(len(probe), np.inf)
    for j0, j1 in ((i - 1, i), (i, i + 1)):
        if closed:
            j0, j1 = j0 % n, j1 % n
        else:
            j0, j1 = np.clip(j0, 0, n - 1), np.clip(j1, 0, n - 1)
        a, b = truth[j0], truth[j1]
        ab = b - a
        L2 = np.einsum("ij,ij->i", ab, ab)
        u = np.clip(np.einsum("ij,ij->i", probe - a, ab) / np.maximum(L2, 1e-300), 0, 1)
        d = np.hypot(*(probe - a - u[:, None] * ab).T)
        best = np.minimum(best, d)
    return best


def inside_fraction(contour: np.ndarray, points: np.ndarray) -> float:
    """Fraction of ``points`` inside the closed ring ``contour`` (shapely)."""
    import shapely

    return float(shapely.contains_xy(shapely.Polygon(contour), points[:, 0], points[:, 1]).mean())


def curve_measures(
    contours: list[Contour], curve: tuple[np.ndarray, bool], points: np.ndarray
) -> dict[str, float]:
    """Distances of the output to the truth, area ratio, inside fraction, vertices."""
    truth, closed = curve
    probe = np.vstack([densify(c.points, closed=c.closed, step=PROBE_STEP) for c in contours])
    d = distances_to(probe, truth, closed=closed)
    out = {
        "mean": float(d.mean()),
        "ms": float(np.mean(d * d)),
        "max": float(d.max()),
        "vertices": float(sum(c.n_vertices for c in contours)),
    }
    if closed:
        (c,) = contours
        out["area"] = abs(signed_area(c.points)) / abs(signed_area(truth))
        out["inside"] = inside_fraction(c.points, points)
    return out


def reconstruct_both(points: np.ndarray, *, closed: bool) -> dict[str, list[Contour]]:
    """The slice's contours with refinement off and on, from one trace."""
    tp = TopologyParams(closed=closed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a sample with no curve warns; it scores as wrong
        off = reconstruct_slice(points, topology_params=dataclasses.replace(tp, refine=False))
        on = reconstruct_slice(points, topology_params=tp, trace_result=off.trace)
    return {"off": off.contours, "on": on.contours}


def run_curve(task: tuple[str, float, float, str, int]) -> dict:
    """One test-curve sample, reconstructed both ways and measured (runs in a worker)."""
    shape, r, noise, sampling, seed = task
    curve = true_curve(shape, r)
    # the seed names the cell, so a cell's samples do not depend on the grid around it
    cell = [SHAPES.index(shape), int(10 * r), int(10 * noise), SAMPLINGS.index(sampling)]
    rng = np.random.default_rng([SEED_BASE, *cell, seed])
    pts = sample(curve, noise, sampling, rng)
    rec = {"shape": shape, "r": r, "noise": noise, "sampling": sampling, "seed": seed}
    try:
        both = reconstruct_both(pts, closed=curve[1])
    except EllipcaError as err:
        rec.update(ok=False, error=f"{type(err).__name__}: {err}")
        return rec
    want = (1, 0) if curve[1] else (0, 1)
    got = {k: (sum(c.closed for c in v), sum(not c.closed for c in v)) for k, v in both.items()}
    rec["ok"] = got["off"] == want and got["on"] == want
    if rec["ok"]:
        for k, cs in both.items():
            rec[k] = curve_measures(cs, curve, pts)
    return rec


# ---------------------------------------------------------------- the unit circle


def unit_circle_errors(
    half_width: float, sampling: str, seed: int, *, n: int = 100
) -> dict[str, float] | None:
    """Mean radial error of the issue's unit circle (radius 1, ``n`` points), off and on.

    None when the reconstruction is not one closed contour.
    """
    delta = 2 * np.pi / n
    t = np.linspace(0, 2 * np.pi, 4096, endpoint=False)
    curve = (np.column_stack([np.cos(t), np.sin(t)]), True)
    rng = np.random.default_rng([SEED_BASE, 1, int(1000 * half_width), len(sampling), seed])
    if sampling == "even":
        pts = sample_contours([curve], spacing=delta, noise=half_width / delta, rng=rng)
    else:
        pts = sample_random_positions([curve], spacing=delta, half_width=half_width, rng=rng)
    pts = pts[rng.permutation(len(pts))]
    try:
        both = reconstruct_both(pts, closed=True)
    except EllipcaError:
        return None
    out = {}
    for k, cs in both.items():
        if len(cs) != 1 or not cs[0].closed:
            return None
        q = densify(cs[0].points, closed=True, step=delta / 10)
        out[k] = float(np.abs(np.hypot(*q.T) - 1.0).mean())
    return out


# ---------------------------------------------------------------- the committed stacks


def slab_volume(mesh, z0: float, z1: float) -> float:
    """Volume of a closed mesh between the planes z0 and z1.

    Gauss: V = ∮ x n_x dA, and the flux of (x, 0, 0) through the horizontal cuts is 0,
    so the surface clipped to the slab (trimesh, uncapped) gives the volume exactly.
    """
    from trimesh.intersections import slice_mesh_plane

    m = slice_mesh_plane(mesh, [0, 0, 1], [0, 0, z0], cap=False)
    m = slice_mesh_plane(m, [0, 0, -1], [0, 0, z1], cap=False)
    return float(np.sum(m.area_faces * m.face_normals[:, 0] * m.triangles_center[:, 0]))


def contour_matches(got: list[Contour], truth: list[Contour], points: np.ndarray) -> list[dict]:
    """Per true contour: area error and inside fraction of its best-overlapping output ring.

    Rings are compared filled (a hole with the hole that bounds it); a true contour's own
    points are the sample points nearest to it.
    """
    import shapely

    rings = [c.points for c in got if c.closed]
    polys = [shapely.make_valid(shapely.Polygon(p)) for p in rings]
    dense = [densify(t.points, closed=True, step=0.25) for t in truth]
    which = np.concatenate([np.full(len(d), k) for k, d in enumerate(dense)])
    _, j = cKDTree(np.vstack(dense)).query(points)
    owner = which[j]
    out = []
    for k, t in enumerate(truth):
        q = shapely.Polygon(t.points)
        iou = [p.intersection(q).area / p.union(q).area for p in polys]
        if not iou or max(iou) < 0.5:
            out.append({"matched": False})
            continue
        b = int(np.argmax(iou))
        mine = points[owner == k]
        out.append(
            {
                "matched": True,
                "area_error": abs(signed_area(rings[b])) / abs(signed_area(t.points)) - 1.0,
                "inside": inside_fraction(rings[b], mine) if len(mine) else float("nan"),
                "points": len(mine),
            }
        )
    return out


def run_stack_both(name: str, *, workers: int = 2) -> dict[str, dict]:
    """``run_stack`` on sample_data/<name> with refinement on and off, measured."""
    import trimesh

    from ellipca_cli.io import read_contours_csv, read_slice
    from ellipca_cli.pipeline import run_stack

    src = ROOT / "sample_data" / name
    man = json.loads((src / "manifest.json").read_text())
    true_mesh = trimesh.load(src / "truth" / "mesh.ply", force="mesh")
    z0, z1 = float(man["z"][0]), float(man["z"][-1])
    true_slab = slab_volume(true_mesh, z0, z1)
    truth = [read_contours_csv(src / "truth" / f.replace(".xyz", ".csv"))[0] for f in man["files"]]
    points = [read_slice(src / f).points for f in man["files"]]
    res = {}
    for key, on in (("off", False), ("on", True)):
        with tempfile.TemporaryDirectory() as tmp:
            out = run_stack(
                src, Path(tmp) / "out", workers=workers, topology_params=TopologyParams(refine=on)
            )
            fmt = out.report["parameters"]["mesh_format"]
            mesh = trimesh.load(Path(tmp) / "out" / f"mesh.{fmt}", force="mesh")
        # the slice files carry z to 5 decimals: each true level's nearest reconstructed one
        tol = 1e-3 * float(man["z_spacing"])
        matches = []
        for k, zk in enumerate(man["z"]):
            j = int(np.argmin(np.abs(out.z - zk))) if len(out.z) else -1
            got = out.contours[j] if j >= 0 and abs(out.z[j] - zk) <= tol else []
            matches += contour_matches(got, truth[k], points[k])
        ok = [m for m in matches if m["matched"]]
        err = np.array([m["area_error"] for m in ok])
        ins = np.array([m["inside"] for m in ok])
        res[key] = {
            "contours": len(matches),
            "matched": len(ok),
            "area_mean_abs": float(np.abs(err).mean()),
            "area_mean": float(err.mean()),
            "area_worst": float(err[np.argmax(np.abs(err))]),
            "area_within_goal": int(np.sum(np.abs(err) <= AREA_GOAL)),
            "inside_mean": float(np.nanmean(ins)),
            "inside_min": float(np.nanmin(ins)),
            "inside_max": float(np.nanmax(ins)),
            "volume_error": float(mesh.volume / true_mesh.volume - 1.0),
            "slab_volume_error": float(slab_volume(mesh, z0, z1) / true_slab - 1.0),
            "vertices": int(sum(c.n_vertices for cs in out.contours for c in cs)),
        }
    return res


# ---------------------------------------------------------------- run, tables, figure


def run(*, quick: bool, workers: int = 2) -> dict:
    """Every measurement of the section (test curves in a pool of ``workers``)."""
    t0 = time.perf_counter()
    radii, noises = (RADII_QUICK, NOISES_QUICK) if quick else (RADII, NOISES)
    seeds = SEEDS_QUICK if quick else SEEDS
    tasks = [
        (s, float(r), float(k), m, seed)
        for s in SHAPES
        for r in radii
        for k in noises
        for m in SAMPLINGS
        for seed in range(seeds)
    ]
    # the longest curves first, so that no worker is left with one at the end
    order = sorted(range(len(tasks)), key=lambda i: -tasks[i][1])
    if workers <= 1:
        done = {i: run_curve(tasks[i]) for i in order}
    else:
        with concurrent.futures.ProcessPoolExecutor(max_workers=workers) as pool:
            work = pool.map(run_curve, [tasks[i] for i in order], chunksize=4)
            done = dict(zip(order, work, strict=True))
    curves = [done[i] for i in range(len(tasks))]
    t1 = time.perf_counter()
    circle = {}
    for hw in (0.25, 0.5):
        for m in SAMPLINGS:
            circle[(hw, m)] = [unit_circle_errors(hw, m, s) for s in range(max(seeds, 10))]
    stacks = {name: run_stack_both(name, workers=workers) for name in STACKS}
    return {
        "radii": radii,
        "noises": noises,
        "seeds": seeds,
        "curves": curves,
        "circle": circle,
        "stacks": stacks,
        "seconds": {"curves": t1 - t0, "rest": time.perf_counter() - t1},
    }


def _cells(curves: list[dict]) -> dict[tuple, list[dict]]:
    cells = defaultdict(list)
    for rec in curves:
        cells[(rec["shape"], rec["r"], rec["noise"])].append(rec)
    return cells


def _agg(recs: list[dict], key: str, field: str) -> float:
    vals = [x[key][field] for x in recs if x["ok"] and field in x[key]]
    if not vals:
        return float("nan")
    if field == "max":
        return float(np.max(vals))
    if field == "ms":
        return float(np.sqrt(np.mean(vals)))
    return float(np.mean(vals))


def summary(res: dict) -> dict:
    """The figures issue 12's bounds are judged on (see the section's text)."""
    cells = _cells(res["curves"])
    by_noise = {}
    worse = []
    for k in res["noises"]:
        recs = [x for x in res["curves"] if x["noise"] == k and x["ok"]]
        off = float(np.mean([x["off"]["mean"] for x in recs])) if recs else float("nan")
        on = float(np.mean([x["on"]["mean"] for x in recs])) if recs else float("nan")
        by_noise[k] = {"off": off, "on": on, "ratio": on / off, "runs": len(recs)}
    for key, recs in cells.items():
        a, b = _agg(recs, "off", "mean"), _agg(recs, "on", "mean")
        if np.isfinite(a) and b > a:
            worse.append((key, a, b))
    area = [
        (key, _agg(recs, "on", "area") - 1.0)
        for key, recs in cells.items()
        if key[0] in CLOSED_SHAPES and key[2] <= AREA_NOISE_MAX and key[1] >= AREA_RADIUS_MIN
    ]
    area = [a for a in area if np.isfinite(a[1])]
    inside = [
        (key, _agg(recs, "on", "inside")) for key, recs in cells.items() if key[0] in CLOSED_SHAPES
    ]
    inside = [a for a in inside if np.isfinite(a[1])]
    circ = {}
    for (hw, m), vals in res["circle"].items():
        ok = [v for v in vals if v is not None]
        circ[(hw, m)] = {
            "runs": len(vals),
            "ok": len(ok),
            "off": float(np.mean([v["off"] for v in ok])) if ok else float("nan"),
            "on": float(np.mean([v["on"] for v in ok])) if ok else float("nan"),
        }
    return {"by_noise": by_noise, "worse": worse, "area": area, "inside": inside, "circle": circ}


def _f(x: float, nd: int = 2) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{x:.{nd}f}"


def _pct(x: float, nd: int = 1) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{100 * x:+.{nd}f} %"


def _table(header: list[str], body: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return out + ["| " + " | ".join(str(c) for c in r) + " |" for r in body]


def markdown(res: dict, *, quick: bool, figure: str | None = None) -> list[str]:
    """The section's lines."""
    sm = summary(res)
    cells = _cells(res["curves"])
    n_runs = len(res["curves"])
    n_ok = sum(x["ok"] for x in res["curves"])
    lines = [
        "## 10. Accuracy",
        "",
        (
            "Issue 12's measurement (the issue calls it section 9, which the point clouds "
            "took): where the contours sit against the truth, with refinement (the default) "
            "and without (`--no-refine`, `TopologyParams(refine=False)`) side by side, from "
            "the same trace of each sample. `bench/accuracy.py`, section `accuracy` of "
            "`make bench`; alone, `python bench/accuracy.py"
            f"{' --quick' if quick else ''} --figure {figure or 'PATH'} --markdown` "
            "prints this section. Fixed seeds: the section is deterministic."
        ),
        "",
        "### Test curves",
        "",
        (
            "Closed curves (circle; ellipse with semi-axes 2.25r × 1.5r; a smooth blob with "
            "three bulges and three concave waists) and open ones (270° arc; one period of a "
            "sine with A = L/4), r their least radius of curvature, δn = 1, uniform noise "
            f"±K δn; {res['seeds']} seeds × 2 samplings (nominal spacing with ±δn/4 jitter, "
            "and independent random arc positions) per cell. Closed curves with "
            "`closed=True`, open ones with the defaults. Measures over the runs whose "
            "topology is right (one closed contour, or one open; the same with and without "
            f"refinement): {n_ok} of {n_runs}. Distances from the output (points 0.1 δn "
            "apart along it) to the true curve, exact; mean and RMS over the cell's runs, "
            "max the largest of them. Area: output/true. Inside: the fraction of the "
            "sample inside the contour (an unbiased contour holds half)."
        ),
        "",
        "Mean distance to the truth per noise level, all shapes and radii pooled:",
        "",
    ]
    body = [
        [
            f"{k:g}",
            v["runs"],
            _f(v["off"], 3),
            _f(v["on"], 3),
            _f(v["ratio"]),
            "yes" if v["ratio"] <= RATIO_GOAL else "no",
        ]
        for k, v in sm["by_noise"].items()
    ]
    lines += _table(
        ["noise K", "runs", "mean off (δn)", "mean on (δn)", "on / off", f"≤ {RATIO_GOAL:g}"], body
    )
    lines += ["", "The same per radius (mean distance on / off, pooled over shapes):", ""]
    hdr = ["r (δn)"] + [f"K = {k:g}" for k in res["noises"]]
    body = []
    for r in res["radii"]:
        row = [f"{r:g}"]
        for k in res["noises"]:
            recs = [x for key, v in cells.items() if key[1] == r and key[2] == k for x in v]
            a, b = _agg(recs, "off", "mean"), _agg(recs, "on", "mean")
            row.append(_f(b / a) if np.isfinite(a) else "—")
        body.append(row)
    lines += _table(hdr, body)
    lines += [
        "",
        "Every cell (off / on):",
        "",
        "<details><summary>the full table</summary>",
        "",
    ]
    body = []
    for (shape, r, k), recs in cells.items():
        ok = sum(x["ok"] for x in recs)

        def pair(field, recs=recs, fmt=_f):
            return f"{fmt(_agg(recs, 'off', field))} / {fmt(_agg(recs, 'on', field))}"

        closed = shape in CLOSED_SHAPES
        body.append(
            [
                shape,
                f"{r:g}",
                f"{k:g}",
                f"{ok}/{len(recs)}",
                pair("mean", fmt=lambda x: _f(x, 3)),
                pair("ms", fmt=lambda x: _f(x, 3)),
                pair("max"),
                pair("area", fmt=lambda x: _f(x, 4)) if closed else "—",
                pair("inside", fmt=lambda x: _f(x, 3)) if closed else "—",
                pair("vertices", fmt=lambda x: _f(x, 0)),
            ]
        )
    lines += _table(
        [
            "shape",
            "r",
            "K",
            "right",
            "mean",
            "RMS",
            "max",
            "area ratio",
            "inside",
            "vertices",
        ],
        body,
    )
    lines += ["", "</details>", ""]
    if figure:
        lines += [
            f"![mean distance to the truth against noise, refinement on and off]({figure})",
            "",
        ]
    # the unit circle
    lines += [
        "### The issue's unit circle",
        "",
        (
            "Radius 1, 100 points (δn = 2π/100), uniform noise ±0.25 (a band 0.5 wide: the "
            'issue\'s "noise of 0.5 across it", the reading its bound is for) and ±0.5; '
            "mean |‖q‖ − 1| along the output (points δn/10 apart); mean over the seeds "
            "whose output is one closed contour."
        ),
        "",
    ]
    body = [
        [
            f"±{hw:g}",
            m,
            f"{v['ok']}/{v['runs']}",
            _f(v["off"], 3),
            _f(v["on"], 3),
            "yes" if v["on"] <= CIRCLE_GOAL else "no",
        ]
        for (hw, m), v in sm["circle"].items()
    ]
    lines += _table(
        ["noise", "sampling", "one contour", "off", "on", f"on ≤ {CIRCLE_GOAL:g}"], body
    )
    # the stacks
    lines += [
        "",
        "### The committed stacks",
        "",
        (
            "`run_stack` (2 workers) on sample_data/hand, pelvis and skull. Per true contour "
            "(truth/*.csv): the reconstructed contour that overlaps it best (IoU ≥ 0.5), its "
            "area error and the fraction of the true contour's own points (those nearest to "
            "it) inside it. Mesh volume against truth/mesh.ply: whole, and both meshes "
            "clipped to the slab between the first and the last slice (beyond them the caps "
            "extrapolate)."
        ),
        "",
    ]
    body = []
    for name, rr in res["stacks"].items():
        for key in ("off", "on"):
            s = rr[key]
            body.append(
                [
                    name,
                    key,
                    f"{s['matched']}/{s['contours']}",
                    _pct(s["area_mean"], 2),
                    f"{100 * s['area_mean_abs']:.2f} %",
                    _pct(s["area_worst"], 2),
                    f"{s['area_within_goal']}/{s['matched']}",
                    (
                        f"{_f(s['inside_mean'], 3)} ({_f(s['inside_min'], 2)}–"
                        f"{_f(s['inside_max'], 2)})"
                    ),
                    _pct(s["volume_error"], 2),
                    _pct(s["slab_volume_error"], 2),
                    f"{s['vertices']:,}",
                ]
            )
    lines += _table(
        [
            "stack",
            "refine",
            "matched",
            "area error mean",
            "mean abs",
            "worst",
            "≤ 1 %",
            "inside mean (range)",
            "mesh volume",
            "volume, end slices' slab",
            "vertices",
        ],
        body,
    )
    # the bounds
    ratios = [v["ratio"] for v in sm["by_noise"].values()]
    worst_area = max(sm["area"], key=lambda a: abs(a[1]), default=None)
    ins = [a[1] for a in sm["inside"]]
    ins_out = [a for a in sm["inside"] if not INSIDE_GOAL[0] <= a[1] <= INSIDE_GOAL[1]]
    hand = res["stacks"]["hand"]["on"]
    circ = sm["circle"][(0.25, "even")], sm["circle"][(0.25, "random")]
    lines += [
        "",
        "### Issue 12's bounds",
        "",
    ]
    body = [
        [
            f"mean distance ≤ {RATIO_GOAL:g}× unrefined at every noise level",
            f"on / off {_f(min(ratios))}–{_f(max(ratios))}",
            "met" if max(ratios) <= RATIO_GOAL else "missed",
        ],
        [
            "never worse than unrefined (cell means)",
            f"{len(sm['worse'])} of {len(cells)} cells worse"
            + (
                ""
                if not sm["worse"]
                else " (worst: "
                + ", ".join(
                    f"{s} r={r:g} K={k:g} {_f(a, 3)} → {_f(b, 3)}"
                    for (s, r, k), a, b in sorted(sm["worse"], key=lambda w: w[1] - w[2])[:3]
                )
                + ")"
            ),
            "met" if not sm["worse"] else "missed",
        ],
        [
            f"area error ≤ 1 % at K ≤ {AREA_NOISE_MAX}, r ≥ {AREA_RADIUS_MIN} (cell means)",
            (
                f"worst {_pct(worst_area[1], 2)} ({worst_area[0][0]} r={worst_area[0][1]:g} "
                f"K={worst_area[0][2]:g}); {sum(abs(a[1]) > AREA_GOAL for a in sm['area'])} of "
                f"{len(sm['area'])} cells over"
            )
            if worst_area
            else "—",
            "met" if worst_area and abs(worst_area[1]) <= AREA_GOAL else "missed",
        ],
        [
            "inside fraction within 45–55 % (closed cells)",
            f"{_f(min(ins), 3)}–{_f(max(ins), 3)}; {len(ins_out)} of {len(ins)} cells outside"
            if ins
            else "—",
            "met" if ins and not ins_out else "missed",
        ],
        [
            "hand mesh volume error ≤ 1 %",
            (
                f"whole {_pct(hand['volume_error'], 2)}; end slices' slab "
                f"{_pct(hand['slab_volume_error'], 2)}"
            ),
            ("met" if abs(hand["volume_error"]) <= VOLUME_GOAL else "missed (whole)")
            + ("" if abs(hand["slab_volume_error"]) <= VOLUME_GOAL else ", missed (slab)"),
        ],
        [
            "unit circle, 100 points, noise ±0.25: mean radial error ≤ 0.04",
            f"{_f(circ[0]['on'], 3)} (even), {_f(circ[1]['on'], 3)} (random)",
            "met" if max(circ[0]["on"], circ[1]["on"]) <= CIRCLE_GOAL else "missed",
        ],
    ]
    lines += _table(["bound", "measured", ""], body)
    sec = res["seconds"]
    lines += [
        "",
        f"Section time: {sec['curves'] + sec['rest']:.0f} s (test curves {sec['curves']:.0f} s).",
        "",
    ]
    return lines


def figure(res: dict, path: str | Path) -> None:
    """Mean distance against noise, refinement on (solid) and off (dashed), per radius."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = _cells(res["curves"])
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), dpi=90)
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(res["radii"])))
    panels = (
        ("closed curves (circle, ellipse, blob)", CLOSED_SHAPES, "mean"),
        ("open curves (arc, sine)", OPEN_SHAPES, "mean"),
        ("closed curves: area error", CLOSED_SHAPES, "area"),
    )
    for ax, (title, shapes, field) in zip(axes, panels, strict=True):
        off_scale = set()
        for r, col in zip(res["radii"], colours, strict=True):
            for key, style in (("off", "--"), ("on", "-")):
                ys = []
                for k in res["noises"]:
                    recs = [x for s in shapes for x in cells.get((s, r, k), [])]
                    y = _agg(recs, key, field)
                    ys.append(100 * (y - 1) if field == "area" else y)
                if field == "area" and np.nanmax(np.abs(ys), initial=0) > AREA_SCALE:
                    off_scale.add(r)
                ax.plot(
                    res["noises"],
                    ys,
                    style,
                    marker="o" if key == "on" else None,
                    ms=3,
                    color=col,
                    label=f"r = {r:g} δn" if key == "on" else None,
                )
        ax.set_xlabel("noise half-width K (δn)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        if field == "area":
            ax.axhspan(-100 * AREA_GOAL, 100 * AREA_GOAL, color="0.85", zorder=0)
            ax.axhline(0, color="0.4", lw=0.8)
            ax.set_ylabel("area output / true − 1 (%)")
            # the tightest bends under heavy noise are tens of per cent off: keep the
            # scale where the bound (±1 %) can be read, and say what leaves it
            ax.set_ylim(-AREA_SCALE, AREA_SCALE)
            note = "grey band: ±1 % (issue 12)"
            if off_scale:
                radii = ", ".join(f"{r:g}" for r in sorted(off_scale))
                note += f"; r = {radii} δn leave the scale at some noise levels"
            ax.text(0.02, 0.03, note, transform=ax.transAxes, fontsize=8)
        else:
            ax.set_ylabel("mean distance to the true curve (δn)")
    axes[0].plot([], [], "k-", label="refined (default)")
    axes[0].plot([], [], "k--", label="--no-refine")
    axes[0].legend(fontsize=8, ncol=2)
    fig.suptitle(
        f"Accuracy against noise, refinement on (solid) and off (dashed); "
        f"{res['seeds']} seeds × 2 samplings per point, over the runs with the right "
        "topology (a gap: none)",
        fontsize=11,
    )
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer radii, noises and seeds")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--figure", default=None, help="write the figure here (png)")
    ap.add_argument("--markdown", action="store_true", help="print the section as markdown")
    a = ap.parse_args(argv)
    res = run(quick=a.quick, workers=a.workers)
    if a.figure:
        figure(res, a.figure)
    print("\n".join(markdown(res, quick=a.quick, figure=a.figure)))


if __name__ == "__main__":
    main()

"""`make bench`: measure what the issues promise and rewrite BENCHMARKS.md.

Every number in BENCHMARKS.md comes from the run that wrote it. ``--quick`` runs a subset
(fewer seeds, smaller sizes) for a fast look; it writes to another file by default.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from baseline_paper import reconstruct_paper, trace_paper
from common import (
    cassini_oval,
    machine,
    peak_rss_of,
    pipeline_tubes_slice,
    spheres_samples,
    surface_errors,
    timed,
    torus_samples,
)
from readme_figures import update_readme

from ellipca_cli.contour import Contour
from ellipca_cli.metrics import best_match_iou, curve_hausdorff, topology_counts
from ellipca_cli.reconstruction import reconstruct_slice
from ellipca_cli.synth import (
    CURVES,
    MODELS,
    model_slices,
    sample_contours,
    spheres_distance,
    spheres_stack,
    torus_distance,
    torus_stack,
)
from ellipca_cli.topology import check_manifold
from ellipca_cli.trace import trace

ROOT = Path(__file__).resolve().parent.parent
FIG = ROOT / "docs" / "bench"


def plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as p

    return p


def table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def f2(x, nd=2):
    return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"


# ---------------------------------------------------------------- 1. paper experiments


def slice_case(model, z):
    cs = model_slices(model, np.array([z]))[0]
    return [(c.points, True) for c in cs]


def run_ours(pts):
    t0 = time.perf_counter()
    r = reconstruct_slice(pts)
    dt = time.perf_counter() - t0
    return r, dt


def as_contours(curves):
    """The baseline's (points, closed) curves as Contours, for the shared metrics."""
    return [Contour(p, closed=c) for p, c in curves]


def paper_experiment(name, truth, noises, seeds, accept=None):
    accept = accept or ((len(truth), 0),)
    rows, figs = [], []
    acc = {"ours_incl": [], "ours_dec": [], "base_incl": [], "base_dec": []}
    for k in noises:
        res = {"ours": [], "base": []}
        for s in range(seeds):
            rng = np.random.default_rng(100 + s)
            pts = sample_contours(truth, noise=k, rng=rng)
            pts = pts[rng.permutation(len(pts))]
            r, dt = run_ours(pts)
            cs = r.contours
            ok = topology_counts(cs) in accept and not check_manifold(cs)
            res["ours"].append(
                (
                    len(r.trace.fragments),
                    len(cs),
                    ok,
                    curve_hausdorff(cs, truth, step=0.25),
                    dt,
                    r.trace.stats["point_accesses_inclusion"],
                    r.trace.stats["point_accesses_decimation"],
                )
            )
            t0 = time.perf_counter()
            bc, bfr, bst = reconstruct_paper(pts, delta=1.0, noise=float(k))
            bdt = time.perf_counter() - t0
            bc = as_contours(bc)
            bok = topology_counts(bc) in accept and not check_manifold(bc)
            res["base"].append(
                (
                    len(bfr),
                    len(bc),
                    bok,
                    curve_hausdorff(bc, truth, step=0.25),
                    bdt,
                    bst["point_accesses_inclusion"],
                    bst["point_accesses_decimation"],
                )
            )
            if s == 0:
                figs.append((k, pts, r, bfr, bc))
        for who in ("ours", "base"):
            a = res[who]
            rows.append(
                [
                    f"{k}",
                    "ours" if who == "ours" else "paper (baseline)",
                    f2(np.median([x[0] for x in a]), 0),
                    f2(np.median([x[1] for x in a]), 0),
                    f"{sum(x[2] for x in a)}/{len(a)}",
                    f2(np.median([x[3] for x in a])),
                    f2(np.median([x[4] for x in a]), 3),
                    f"{int(np.median([x[5] for x in a])):,}",
                    f"{int(np.median([x[6] for x in a])):,}",
                ]
            )
            acc[("ours" if who == "ours" else "base") + "_incl"].append(
                np.median([x[5] for x in a])
            )
            acc[("ours" if who == "ours" else "base") + "_dec"].append(np.median([x[6] for x in a]))
            acc.setdefault(who + "_ok", []).append(f"{sum(x[2] for x in a)}/{len(a)}")
    # figure: per noise, ellipse sequence (left) and contours (right), like Figs. 14/16
    p = plt()
    from matplotlib.patches import Circle, Ellipse

    fig, axes = p.subplots(len(figs), 3, figsize=(13, 3.6 * len(figs)), dpi=80)
    axes = np.atleast_2d(axes)
    for row, (k, pts, r, bfr, bc) in zip(axes, figs, strict=True):
        for ax in row:
            ax.scatter(pts[:, 0], pts[:, 1], s=1, c="0.6", lw=0)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
        ax = row[0]
        for f in r.trace.fragments:
            for c, a, R, d in zip(f.center, f.axis, f.radius, f.focal, strict=True):
                if d > 0:
                    b = np.sqrt(max(R * R - d * d / 4, 0))
                    ax.add_patch(
                        Ellipse(
                            c,
                            2 * R,
                            2 * b,
                            angle=np.degrees(np.arctan2(a[1], a[0])),
                            fill=False,
                            ec="tab:orange",
                            lw=0.7,
                        )
                    )
            for c, R in zip(f.center[::4], f.radius[::4], strict=True):
                ax.add_patch(Circle(c, R, fill=False, ec="tab:blue", lw=0.3, alpha=0.4))
            ax.plot(f.points[:, 0], f.points[:, 1], "-", lw=1)
        ax.set_title(
            f"{k}δn: ours, {len(r.trace.fragments)} PL curves (ellipses orange)", fontsize=9
        )
        ax = row[1]
        for c in r.contours:
            q = np.vstack([c.points, c.points[:1]]) if c.closed else c.points
            ax.plot(q[:, 0], q[:, 1], "-", lw=1.2)
        ax.set_title(f"ours after integration: {len(r.contours)} contours", fontsize=9)
        ax = row[2]
        for f in bfr:
            ax.plot(f[:, 0], f[:, 1], ":", lw=0.8, c="0.3")
        for c in bc:
            q = np.vstack([c.points, c.points[:1]]) if c.closed else c.points
            ax.plot(q[:, 0], q[:, 1], "-", lw=1.2)
        ax.set_title(
            f"paper baseline: {len(bfr)} PL curves (dotted), {len(bc)} contours", fontsize=9
        )
    fig.tight_layout()
    fig.savefig(FIG / f"{name}_noise.png")
    p.close(fig)
    return rows, acc


def section_paper(quick):
    md = ["## 1. The paper's experiments on the synthetic stacks", ""]
    seeds = 2 if quick else 5
    hdr = [
        "noise",
        "method",
        "PL curves (tracing)",
        "contours",
        "topology ok",
        "Hausdorff/δn",
        "seconds",
        "accesses: inclusion",
        "accesses: decimation",
    ]
    pel_noise = [1, 2, 3, 4, 5, 6]
    rows, acc_c = paper_experiment(
        "cassini", cassini_oval(gap=2.0), [1, 2, 3, 4], seeds, accept=((1, 0), (2, 0))
    )
    cas_ok = ", ".join(
        f"ours {o}, baseline {b} at {k}δn"
        for o, b, k in zip(acc_c["ours_ok"], acc_c["base_ok"], [1, 2, 3, 4], strict=True)
    )
    md += [
        "### A single nearly self-intersecting curve (paper Figs. 2 and 14)",
        "",
        (
            "A Cassini oval whose two lobes come within 2δn of each other at the waist (the "
            "lemniscate's crossing pulled apart), 1–4 δn: the case where the paper fits one "
            f"PL curve to the whole sample. Medians over {seeds} seeds (uniform noise). "
            "`topology ok`: one or two closed contours (either splitting of the near "
            "crossing), as a 1-manifold."
        ),
        "",
        table(hdr, rows),
        "",
        f"Topology ok: {cas_ok}.",
        "",
        "![cassini](docs/bench/cassini_noise.png)",
        "",
    ]
    rows, acc_p = paper_experiment("pelvis", slice_case("pelvis", -7.8), pel_noise, seeds)
    md += [
        "### Pelvis-like contour (paper Fig. 14)",
        "",
        (
            "Slice z = −7.8 of the pelvis model: an outer contour whose concave corners come "
            f"within a few δn of two holes. Medians over {seeds} seeds (uniform noise). "
            "`topology ok`: the 3 true contours, closed, as a 1-manifold. The holes are "
            "12.5 δn from the outer contour: the baseline's support semi-axis α = 5δ = "
            "5(1 + K) δn (paper Sect. 3.2) reaches across from 2δn on, which no open choice "
            "of Algorithm 1 changes (bench/baseline_paper.py)."
        ),
        "",
        table(hdr, rows),
        "",
        "![pelvis](docs/bench/pelvis_noise.png)",
        "",
    ]
    rows, acc_s = paper_experiment("skull", slice_case("skull", 8.0), [1, 3, 6], seeds)
    md += [
        "### Skull-like contour (paper Figs. 15–16)",
        "",
        (
            "Slice z = 8 of the skull model: outer and inner boundary of the shell, the eye "
            "sockets denting the outer one to within 3 δn of the inner. The paper reports "
            "success at 1δn and 3δn and failure at 6δn."
        ),
        "",
        table(hdr, rows),
        "",
        "Where we stand: correct topology in "
        + ", ".join(f"{o} runs at {k}δn" for o, k in zip(acc_s["ours_ok"], [1, 3, 6], strict=True))
        + " (paper baseline: "
        + ", ".join(f"{o} at {k}δn" for o, k in zip(acc_s["base_ok"], [1, 3, 6], strict=True))
        + ").",
        "",
        "![skull](docs/bench/skull_noise.png)",
        "",
    ]
    # point accesses plot (Fig. 18)
    p = plt()
    fig, axs = p.subplots(1, 2, figsize=(11, 4), dpi=90)
    for ax, acc, ns, title in (
        (axs[0], acc_p, pel_noise, "Pelvis-like"),
        (axs[1], acc_s, [1, 3, 6], "Skull-like"),
    ):
        ax.semilogy(ns, acc["ours_incl"], "o-", label="ours: inclusion tests")
        ax.semilogy(ns, acc["ours_dec"], "s-", label="ours: decimation")
        ax.semilogy(ns, acc["base_incl"], "o--", label="paper baseline: inclusion")
        ax.semilogy(ns, acc["base_dec"], "s--", label="paper baseline: decimation")
        ax.set_xlabel("noise (δn)")
        ax.set_ylabel("point accesses")
        ax.set_title(f"{title} (paper Fig. 18)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(FIG / "point_accesses.png")
    p.close(fig)
    md += [
        "### Point accesses against noise (paper Fig. 18)",
        "",
        (
            "The baseline's inclusion accesses include the N² of its seed ranking (every "
            "point's disk tested once, best tangents first; bench/baseline_paper.py), most of "
            "them on these slices of 440–920 points."
        ),
        "",
        "![accesses](docs/bench/point_accesses.png)",
        "",
    ]
    md += section_hand_missing()
    return md


def section_hand_missing():
    from ellipca_cli.io import read_contours_csv
    from ellipca_cli.pipeline import run_stack
    from ellipca_cli.plot import plot_slice
    from ellipca_cli.synth import write_synthetic_stack

    tmp = Path(tempfile.mkdtemp())
    try:
        man = write_synthetic_stack("hand", tmp / "hand", noise=1.0, seed=5, with_mesh=False)
        gone = 14
        stem = f"hand_{gone:03d}"
        (tmp / "hand" / f"{stem}.xyz").unlink()
        out = run_stack(tmp / "hand", tmp / "out", fill=True, workers=2)
        filled = [s for s in out.report["slices"] if s.get("filled")]
        f = filled[0]
        cs, _ = read_contours_csv(tmp / "out" / "contours" / f"{f['stem']}.csv")
        truth, _ = read_contours_csv(tmp / "hand" / "truth" / f"{stem}.csv")
        hd = curve_hausdorff(cs, truth, step=0.25)
        from ellipca_cli.io import read_stack

        st = read_stack(tmp / "hand")
        k = int(np.searchsorted(st.z, f["z"]))
        pts = np.vstack([st.slices[k - 1].points, st.slices[k].points])
        plot_slice(
            FIG / "hand_filled.png",
            pts,
            cs,
            title=f"filled slice z = {f['z']:.4g}: {len(cs)} contours "
            f"(truth {man['expected_contours'][gone]})",
        )
        return [
            "### Hand-like stack with a missing slice (paper Fig. 9)",
            "",
            (
                f"Slice {gone} of the hand stack (noise 1δn) removed; `--fill-missing` "
                "projects slices i−1 and i+1 onto its plane (a doubly noisy sample)."
            ),
            "",
            table(
                [
                    "filled z",
                    "points",
                    "contours",
                    "true contours",
                    "Hausdorff/δn",
                    "crossings split",
                ],
                [
                    [
                        f2(f["z"]),
                        f["points_read"],
                        f["contours_closed"],
                        man["expected_contours"][gone],
                        f2(hd),
                        f["crossings_split"],
                    ]
                ],
            ),
            "",
            "![hand filled](docs/bench/hand_filled.png)",
            "",
        ]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# ---------------------------------------------------------------- 3. the 2D suite


def section_suite(quick):
    seeds = 2 if quick else 5
    noises = [1, 2, 3, 4, 5, 6]
    models = ["uniform", "gaussian"]
    rows = []
    fails: dict[str, int] = {}
    goal_rows = []
    for k in noises:
        for m in models:
            ours, base = [], []
            for name, cv in CURVES.items():
                for s in range(seeds):
                    rng = np.random.default_rng(1000 * s + 7)
                    pts = sample_contours(cv.curves, noise=k, noise_model=m, rng=rng)
                    pts = pts[rng.permutation(len(pts))]
                    cs = reconstruct_slice(pts).contours
                    ok = topology_counts(cs) in cv.accept and not check_manifold(cs)
                    ours.append((ok, curve_hausdorff(cs, cv.curves, step=0.25)))
                    if not ok:
                        fails[name] = fails.get(name, 0) + 1
                    amp = k  # amplitude K δn in both models
                    bc, _, _ = reconstruct_paper(pts, delta=1.0, noise=float(amp))
                    bc = as_contours(bc)
                    bok = topology_counts(bc) in cv.accept and not check_manifold(bc)
                    base.append((bok, curve_hausdorff(bc, cv.curves, step=0.25)))
            o_ok = np.mean([x[0] for x in ours])
            b_ok = np.mean([x[0] for x in base])
            o_h = np.median([x[1] for x in ours if x[0]] or [np.nan])
            b_h = np.median([x[1] for x in base if x[0]] or [np.nan])
            o_h_goal = np.mean([x[1] <= k + 1 for x in ours if x[0]] or [0])
            # issue 11's geometric criterion: topology right and Hausdorff ≤ (K + 3) δn
            o_geo = np.mean([x[0] and x[1] <= k + 3 for x in ours])
            rows.append(
                [
                    k,
                    m,
                    f"{o_ok:.0%}",
                    f"{b_ok:.0%}",
                    f2(o_h),
                    f2(b_h),
                    f"{o_h_goal:.0%}",
                    f"{o_geo:.0%}",
                ]
            )
            goal = 0.95 if k <= 4 else 0.90
            goal_rows.append((k, m, o_ok, goal))
    missed = [f"{k}δn {m}: {o:.0%} (goal {g:.0%})" for k, m, o, g in goal_rows if o < g]
    md = [
        "## 3. The 2D test-curve suite",
        "",
        (
            f"{len(CURVES)} cases ({', '.join(CURVES)}), {seeds} seeds each, both noise models. "
            "Topology ok: right number of curves with the right closed/open flags, output a "
            "1-manifold (any left/right splitting of a true self-intersection counts). "
            "Hausdorff to the true curves in δn, median over the correct cases; the last "
            "column but one is the share of correct cases within noise amplitude + δn; the "
            "last is issue 11's geometric criterion: topology ok and Hausdorff ≤ (K + 3) δn, "
            "over all cases."
        ),
        "",
        table(
            [
                "noise (δn)",
                "model",
                "ours: topology ok",
                "paper baseline: topology ok",
                "ours: Hausdorff/δn",
                "baseline: Hausdorff/δn",
                "ours: H ≤ K+1",
                "ours: topology ok and H ≤ (K+3)δn",
            ],
            rows,
        ),
        "",
        "Failures of ours by case (all noise levels and models): "
        + ", ".join(f"{k} {v}" for k, v in sorted(fails.items(), key=lambda t: -t[1])),
        "",
        "**Goal (≥95 % through 4δn, ≥90 % at 5–6δn): "
        + ("met.**" if not missed else "missed** at " + "; ".join(missed) + "."),
        "",
    ]
    return md


# ---------------------------------------------------------------- 4. speed


def many_circles(N, noise, seed=0):
    per = int(2 * np.pi * 40)
    k = max(1, N // per)
    side = int(np.ceil(np.sqrt(k)))
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    curves = [
        (
            np.column_stack(
                [(i % side) * 120 + 40 * np.cos(t), (i // side) * 120 + 40 * np.sin(t)]
            ),
            True,
        )
        for i in range(k)
    ]
    return sample_contours(curves, noise=noise, rng=np.random.default_rng(seed))


def section_speed(quick):
    from scipy.spatial import cKDTree

    sizes = [1_000, 10_000, 100_000] + ([] if quick else [1_000_000])
    rows, ts, ns = [], [], []
    for N in sizes:
        p = many_circles(N, 3.0)
        rep = 1 if N >= 1_000_000 else 3

        def floor(p=p):
            cKDTree(p).query(p, k=10)

        tf, _ = timed(floor, repeat=rep)
        tt, res = timed(lambda p=p: trace(p), repeat=rep)
        ts.append(tt)
        ns.append(len(p))
        rows.append(
            [
                f"{len(p):,}",
                f2(tt, 3),
                f"{len(p) / tt:,.0f}",
                f2(tf, 3),
                f"{tt / tf:.1f}×",
                len(res.fragments),
            ]
        )
    sel = [i for i, n in enumerate(ns) if n >= 9_000]
    slope = float(np.polyfit(np.log(np.array(ns)[sel]), np.log(np.array(ts)[sel]), 1)[0])
    nmax = sizes[-1]
    mem = peak_rss_of(
        "import sys; sys.path.insert(0, 'bench'); from run_all import many_circles; "
        f"from ellipca_cli.trace import trace; p = many_circles({nmax}, 3.0); trace(p)"
    )
    base_rows = []
    for N in (500, 2000) if quick else (500, 2000, 8000):
        p = many_circles(N, 3.0)
        tb, _ = timed(lambda p=p: trace_paper(p, delta=1.0, noise=3.0), repeat=1)
        to, _ = timed(lambda p=p: trace(p), repeat=1)
        base_rows.append([f"{len(p):,}", f2(tb, 2), f2(to, 3), f"{tb / to:.0f}×"])
    at = {n: r for n, r in zip(sizes, rows, strict=True)}
    pts100k = float(at[100_000][2].replace(",", ""))
    md = [
        "## 4. Speed of the tracer",
        "",
        (
            "A slice of many closed curves (circles of radius 40δn) at noise 3δn, single "
            "process, `trace()` only. Floor: building a cKDTree and one 10-nearest-neighbour "
            "query of every point, measured in the same run. Medians of 3 runs (1 at 10⁶)."
        ),
        "",
        table(["N", "trace s", "points/s", "floor s", "trace / floor", "fragments"], rows),
        "",
        (
            f"Fitted growth exponent of time against N (≥10⁴): **{slope:.2f}** (goal ≤ 1.15). "
            f"Peak memory (max RSS of a fresh process tracing N = {nmax:,}): **{mem:.0f} MB** "
            "(goal < 2 GB at 10⁶)."
        ),
        "",
        f"Goal ≥ 30,000 points/s at 10⁵ and 10⁶: {pts100k:,.0f} at 10⁵"
        + (f", {float(at[1_000_000][2].replace(',', '')):,.0f} at 10⁶" if not quick else "")
        + ". Goal ≤ 10× the floor: "
        + ", ".join(f"{r[4]} at {r[0]}" for r in rows if int(r[0].replace(",", "")) >= 90_000)
        + ".",
        "",
        (
            "The paper's brute-force version (baseline, every inclusion test scans the sample) "
            "on the same kind of slice:"
        ),
        "",
        table(["N", "baseline s", "ours s", "ratio"], base_rows),
        "",
    ]
    return md


# ---------------------------------------------------------------- 5. lofting


def self_intersecting(mesh):
    """Faces of a mesh that intersect another (CGAL via libigl), or 'n/a' without it."""
    try:
        from igl.copyleft.cgal import remesh_self_intersections
    except ImportError:
        return "n/a"
    V = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    _, _, pairs, _, _ = remesh_self_intersections(V, F, detect_only=True)
    return len(np.unique(pairs))


def section_loft(quick):
    from vtk_peer import vtk_voxel_contours

    from ellipca_cli.loft import loft, mesh_summary

    rows = []
    cases = [
        ("torus, 100 slices", *torus_stack(100, n=500), torus_distance, torus_samples()),
        ("torus, 20 slices", *torus_stack(20, n=500), torus_distance, torus_samples()),
        (
            "two spheres, 100 slices",
            *spheres_stack(100, n=500),
            spheres_distance,
            spheres_samples(),
        ),
        ("two spheres, 20 slices", *spheres_stack(20, n=500), spheres_distance, spheres_samples()),
    ]
    if quick:
        cases = cases[:2]
    for name, cs, z, dist, samples in cases:
        nv = sum(len(c.points) for s in cs for c in s)
        runs = [
            ("tile (dome)", lambda cs=cs, z=z: loft(cs, z).mesh),
            ("tile (flat)", lambda cs=cs, z=z: loft(cs, z, caps="flat").mesh),
            ("sdf (dome)", lambda cs=cs, z=z: loft(cs, z, method="sdf").mesh),
            ("VTK voxel filter", lambda cs=cs, z=z: vtk_voxel_contours(cs, z, cell=0.25)),
        ]
        times = {}
        for label, fn in runs:
            t, mesh = timed(fn, repeat=1 if quick else 3)
            times[label] = t
            s = mesh_summary(mesh)
            mean, hd = surface_errors(mesh, dist, samples)
            rows.append(
                [
                    name,
                    label,
                    f2(mean, 4),
                    f2(hd, 3),
                    s["watertight"],
                    self_intersecting(mesh),
                    s["euler_number"],
                    f2(t, 2),
                    f"{len(mesh.vertices):,}",
                    f"{len(mesh.vertices) / nv:.2f}",
                ]
            )
    # synthetic truths
    from ellipca_cli.io import read_contours_dir

    for model in ("hand", "pelvis", "skull"):
        cs, z, _ = read_contours_dir(ROOT / "sample_data" / model / "truth")
        for label, fn in (
            ("tile (dome)", lambda cs=cs, z=z: loft(cs, z).mesh),
            ("tile (flat)", lambda cs=cs, z=z: loft(cs, z, caps="flat").mesh),
            ("sdf (dome)", lambda cs=cs, z=z: loft(cs, z, method="sdf").mesh),
        ):
            t, mesh = timed(fn, repeat=1)
            s = mesh_summary(mesh)
            err = np.abs(MODELS[model].sdf(*mesh.vertices.T))
            rows.append(
                [
                    f"{model} (true contours)",
                    label,
                    f2(float(err.mean()), 4),
                    f2(float(err.max()), 3) + " (one-sided)",
                    s["watertight"],
                    self_intersecting(mesh),
                    s["euler_number"],
                    f2(t, 2),
                    f"{len(mesh.vertices):,}",
                    "—",
                ]
            )
    # linear time in contour vertices, both cap styles: the torus (two capped slices)
    # and rings that move between slices (every contour capped on both sides)
    from loft_caps import moving_rings

    lin = []
    for n in (500, 1500) if quick else (500, 1500, 5000):
        cs, z = torus_stack(100, n=n)
        td, _ = timed(lambda cs=cs, z=z: loft(cs, z).mesh, repeat=1)
        tf, _ = timed(lambda cs=cs, z=z: loft(cs, z, caps="flat").mesh, repeat=1)
        nv = 200 * n
        lin.append(["torus, 100 slices", f"{nv:,}", f2(tf, 2), f2(td, 2), f"{td / tf:.2f}"])
    for nv in (40_000, 160_000) if quick else (40_000, 160_000, 1_000_000):
        cs, z = moving_rings(nv)
        nv = sum(len(c.points) for s_ in cs for c in s_)
        td, _ = timed(lambda cs=cs, z=z: loft(cs, z).mesh, repeat=1)
        tf, _ = timed(lambda cs=cs, z=z: loft(cs, z, caps="flat").mesh, repeat=1)
        lin.append(["moving rings, 20 slices", f"{nv:,}", f2(tf, 2), f2(td, 2), f"{td / tf:.2f}"])
    md = [
        "## 5. Lofting",
        "",
        (
            "Analytic shapes (torus R = 30, r = 10; two spheres of radius 10 with centres 16 "
            "apart), 500 vertices per contour. Mean: area-weighted mean distance of the mesh "
            "to the true surface; Hausdorff: two-sided (true-surface samples to the mesh with "
            "VTK's exact point-to-mesh distance). VTK's vtkVoxelContoursToSurfaceFilter runs "
            "on the same contours scaled to a 0.25-unit voxel grid. Synthetic models: |SDF| of "
            "the mesh vertices (one-sided)."
        ),
        "",
        table(
            [
                "shape",
                "method",
                "mean error",
                "Hausdorff",
                "watertight",
                "self-intersecting faces",
                "Euler",
                "seconds",
                "vertices",
                "vertices / contour vertices",
            ],
            rows,
        ),
        "",
        (
            "Self-intersecting faces: CGAL's exact test through libigl (coplanar overlaps and "
            "faces touching without a shared edge included)."
        ),
        "",
        (
            "Lofting time against the number of contour vertices, both cap styles: a torus "
            "(only the end slices capped) and rings that move between slices (every contour "
            "capped on both sides, the worst case for domes; bench/loft_caps.py):"
        ),
        "",
        table(["stack", "contour vertices", "flat (s)", "dome (s)", "dome / flat"], lin),
        "",
    ]
    return md


# ---------------------------------------------------------------- 6. pipeline


def section_pipeline(quick):
    from ellipca_cli.pipeline import run_stack

    tmp = Path(tempfile.mkdtemp())
    try:
        n_sl = 20 if quick else 100
        d = tmp / "stack"
        d.mkdir()
        rng = np.random.default_rng(0)
        for k in range(n_sl):
            p = pipeline_tubes_slice(k, rng)  # four tubes: ~5,000 points per slice
            np.savetxt(
                d / f"s{k:03d}.xyz", np.column_stack([p, np.full(len(p), 2.0 * k)]), fmt="%.4f"
            )
        rows, tot, jobs = [], {}, {}
        for w in (1, 2):
            ts, reps = [], []
            for _ in range(1 if quick else 3):
                t0 = time.perf_counter()
                out = run_stack(d, tmp / f"out{w}", workers=w, force=True)
                ts.append(time.perf_counter() - t0)
                reps.append(out.report)
            i = int(np.argsort(ts)[len(ts) // 2])
            tot[w] = ts[i]
            sec = reps[i]["seconds"]
            job_s = sum(s.get("seconds", 0.0) for s in reps[i]["slices"])
            jobs[w] = job_s
            rows.append(
                [w, f2(ts[i], 2)]
                + [
                    f2(sec.get(k, 0.0), 2)
                    for k in ("reading", "reconstruction", "writing", "lofting")
                ]
                + [f2(job_s, 2), reps[i]["mesh"]["watertight"]]
            )
        pts = np.loadtxt(d / "s000.xyz").shape[0]
        sp = tot[1] / tot[2]
        slow = jobs[2] / jobs[1]
        md = [
            "## 6. Pipeline",
            "",
            (
                f"`ellipca run` on {n_sl} slices of about {pts:,} points each (four tubes, noise "
                "3δn), end to end including writing contours, mesh and report; medians of 3."
            ),
            "",
            table(
                [
                    "workers",
                    "total s",
                    "reading",
                    "reconstruction",
                    "writing",
                    "lofting",
                    "sum of slice jobs s",
                    "watertight",
                ],
                rows,
            ),
            "",
            f"2 workers vs 1: **{sp:.2f}×** (goal ≥ 1.6×); total with 2 workers "
            f"**{tot[2]:.1f} s** (goal < 10 s for 100 × 5,000)."
            + ("" if not quick else " (quick: 20 slices)"),
            "",
            (
                f"The same slice jobs took {slow:.2f}× as long in total with 2 workers as with "
                "1 (two processes on the two cores slow each other down), so the "
                f"reconstruction stage alone cannot run more than {2 / slow:.2f}× faster "
                "here; the stages in the parent (correspondence checks, caps, mesh summary "
                "and writing) lower the end-to-end ratio further."
            ),
            "",
        ]
        return md + plots_cost_md(quick)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def plots_cost_md(quick):
    """Section 6's plot cost: ``ellipca run --plots`` against a run without (issue 14)."""
    import plots_cost

    n_sl = 20 if quick else 60
    reps = 1 if quick else 3
    res = plots_cost.measure(repeat=reps, slices=n_sl, workers=2, levels=("basic", "full"))
    stage_keys = ("reading", "reconstruction", "lofting", "writing", "plots", "total")
    rows = []
    for label in res["labels"]:
        r = res[label]
        rows.append(
            [label, f2(r["wall"], 2), f2(r["cpu"], 1), f2(r.get("ratio", 1.0), 2)]
            + [f2(r["stages"].get(k, 0.0), 2) for k in stage_keys]
        )
    basic = res["--plots=basic"]
    ok = "met" if basic["ratio"] <= plots_cost.GOAL else "**missed**"
    return [
        "### Plot cost",
        "",
        (
            f"`ellipca run --workers 2` on a synthetic skull of {n_sl} slices "
            f"(`ellipca synth skull --slices {n_sl}`), each run in its own process, the "
            f"levels alternating, medians of {reps} (`bench/plots_cost.py`). CPU s: the "
            "run's, with its workers and render process. Stage seconds from report.json."
        ),
        "",
        table(
            ["run", "wall s", "CPU s", "× no plots", *(f"{k} s" for k in stage_keys)],
            rows,
        ),
        "",
        (
            f"`--plots` costs **{basic['ratio']:.2f}×** a run without (goal ≤ "
            f"{plots_cost.GOAL}×: {ok}), {basic['cpu_ratio']:.2f}× its CPU; `--plots=full` "
            f"(the supports drawn too) {res['--plots=full']['ratio']:.2f}×."
            + ("" if not quick else f" (quick: {n_sl} slices, one run each)")
        ),
        "",
    ]


def section_stacks(quick):
    """Hand/Pelvis/Skull-like stacks end to end (other seeds than the committed samples)."""
    import json

    from ellipca_cli.io import read_contours_csv
    from ellipca_cli.pipeline import run_stack
    from ellipca_cli.synth import write_synthetic_stack

    noises = [1.0] if quick else [1.0, 2.0]
    seeds = [1] if quick else [1, 2, 3]
    rows = []
    tot = {}
    for name in ("hand", "pelvis", "skull"):
        for noise in noises:
            for repair in (False, True):
                n_ok = n_sl = n_topo = n_wt = n_rep = 0
                for seed in seeds:
                    tmp = Path(tempfile.mkdtemp())
                    try:
                        write_synthetic_stack(name, tmp / "in", noise=noise, seed=seed)
                        out = run_stack(tmp / "in", tmp / "out", workers=2, repair=repair)
                        rep = out.report
                        man = json.loads((tmp / "in" / "manifest.json").read_text())
                        for s in rep["slices"]:
                            n_sl += 1
                            if s["status"] != "ok":
                                continue
                            a, _ = read_contours_csv(tmp / "out" / "contours" / f"{s['stem']}.csv")
                            b, _ = read_contours_csv(tmp / "in" / "truth" / f"{s['stem']}.csv")
                            closed = sum(1 for c in a if c.closed)
                            n_ok += (
                                closed == len(b) and min(best_match_iou(a, b), default=0.0) >= 0.8
                            )
                            n_rep += "repaired_from" in s
                        m = rep["mesh"]
                        n_wt += bool(m.get("watertight"))
                        n_topo += (m.get("bodies"), m.get("euler_number")) == (
                            man["mesh"]["bodies"],
                            man["mesh"]["euler_number"],
                        )
                    finally:
                        shutil.rmtree(tmp, ignore_errors=True)
                key = (noise, repair)
                t = tot.setdefault(key, [0, 0, 0])
                t[0] += n_topo
                t[1] += len(seeds)
                rows.append(
                    [
                        name,
                        f"{noise:g}",
                        "on" if repair else "off",
                        f"{n_ok}/{n_sl}",
                        n_rep,
                        f"{n_topo}/{len(seeds)}",
                        f"{n_wt}/{len(seeds)}",
                    ]
                )
    md = [
        "## 7. Synthetic stacks end to end",
        "",
        (
            f"`ellipca run` (2 workers) on freshly generated Hand/Pelvis/Skull-like stacks, "
            f"seeds {', '.join(map(str, seeds))} (the committed samples are seed 0), uniform "
            "noise, with and without the neighbour repair (`--no-repair`). A slice is right "
            "when it has the true number of closed contours and every true contour is "
            "matched by one with area IoU ≥ 0.8; topology is the mesh's body count and Euler "
            "number against the true mesh's."
        ),
        "",
        table(
            [
                "stack",
                "noise δn",
                "repair",
                "slices right",
                "slices repaired",
                "true topology",
                "watertight",
            ],
            rows,
        ),
        "",
        "True topology over the three models: "
        + "; ".join(
            f"{'with' if r else 'without'} repair at {n:g}δn **{v[0]}/{v[1]}**"
            for (n, r), v in sorted(tot.items(), key=lambda kv: (kv[0][0], not kv[0][1]))
        )
        + ".",
        "",
    ]
    return md


# ---------------------------------------------------------------- 8. real sampling


def section_real(quick, seed_base):
    """Slices sampled as real data is: bench/corpus.py, scored by bench/real_sampling.py."""
    import real_sampling

    seeds = 5 if quick else 20
    mesh_seeds = 1 if quick else 2
    ts = time.perf_counter()
    cases, results = real_sampling.run(
        seeds=seeds, mesh_seeds=mesh_seeds, seed_base=seed_base, quick=quick, workers=2
    )
    fig = FIG / "real_sampling.png"
    real_sampling.figure(cases, results, fig)
    return real_sampling.markdown(
        cases,
        results,
        seed_base=seed_base,
        seeds=seeds,
        mesh_seeds=mesh_seeds,
        quick=quick,
        figure=str(fig.relative_to(ROOT)),
        seconds=time.perf_counter() - ts,
    )


def section_cloud(quick):
    """Issue 15: slicing 3D clouds (bench/cloud_roundtrip.py, bench/cloud_scale.py)."""
    import cloud_roundtrip
    import cloud_scale

    ts = time.perf_counter()
    rows = cloud_roundtrip.run(quick=quick, workers=1)
    n = 1_000_000 if quick else 10_000_000
    import importlib.util

    has_las = importlib.util.find_spec("laspy") is not None
    scale = cloud_scale.run(n, text=not quick, las=has_las and not quick)
    return [
        "## 9. Point clouds: slice, run, compare",
        "",
        (
            "Round trip (`bench/cloud_roundtrip.py`): pyvista's example meshes as clouds "
            "(their vertices, and "
            f"{cloud_roundtrip.SURFACE_POINTS} random surface samples), cut by `ellipca slice` "
            f"into {cloud_roundtrip.COUNT} planes along x, y, z and the oblique normal "
            "(1, 2, 2)/3 (thickness estimated), run by `ellipca run` (1 worker); the mesh, "
            "in the cloud's coordinates, against the source mesh between the first and the "
            "last plane: area-weighted mean and 95th percentile of the surface distance in "
            f"slice spacings H (goal ≤ {cloud_roundtrip.GOAL} H), watertightness, failed slices."
        ),
        "",
        *cloud_roundtrip.table_lines(rows),
        "",
        (
            f"Scale (`bench/cloud_scale.py`): `ellipca slice --spacing 2` of a {n:,}-point "
            "noisy torus, in a fresh process (wall time with start-up; peak resident memory, "
            "VmHWM). Goal: < 15 s, < 2 GB."
        ),
        "",
        *cloud_scale.table_lines(scale),
        "",
        f"Section time: {time.perf_counter() - ts:.0f} s.",
        "",
    ]


def section_accuracy(quick):
    """Issue 12: where the contours sit, refinement on and off (bench/accuracy.py)."""
    import accuracy

    res = accuracy.run(quick=quick, workers=2)
    fig = FIG / "accuracy.png"
    accuracy.figure(res, fig)
    return accuracy.markdown(res, quick=quick, figure=str(fig.relative_to(ROOT)))


def _split_sections(text: str) -> tuple[list[str], list[tuple[str, list[str]]], list[str]]:
    """Split a BENCHMARKS.md into its header, its ``## N.`` sections and its trailer.

    Each section is ``(number, lines)``, from its ``## N. Title`` line to the next one
    (its ``###`` parts included); the trailer is the final ``Total benchmark time`` line
    and what follows it.

    >>> text = "# B\\n\\n## 1. A\\na\\n## 2. B\\nb\\nTotal benchmark time: 1 s.\\n"
    >>> h, s, t = _split_sections(text)
    >>> h, [(n, len(x)) for n, x in s], t
    (['# B', ''], [('1', 2), ('2', 2)], ['Total benchmark time: 1 s.', ''])
    """
    lines = text.split("\n")
    end = next(
        (i for i in range(len(lines) - 1, -1, -1) if lines[i].startswith("Total benchmark time")),
        len(lines),
    )
    lines, trailer = lines[:end], lines[end:]
    header: list[str] = []
    sections: list[tuple[str, list[str]]] = []
    for line in lines:
        if line.startswith("## ") and line[3:].split(".", 1)[0].isdigit():
            sections.append((line[3:].split(".", 1)[0], [line]))
        elif sections:
            sections[-1][1].append(line)
        else:
            header.append(line)
    return header, sections, trailer


def splice_sections(old: str | None, new: list[str], note: str, header: str) -> str:
    """Return ``old`` (a BENCHMARKS.md) with the sections in ``new`` lines replaced.

    A section of ``new`` replaces the one of the same number in ``old``, in place, with
    ``note`` (which run measured it) at its end; one that ``old`` lacks is inserted in
    number order. The other sections, the header and the trailer are kept as they are.
    Without ``old`` the file is ``header``, then the new sections.

    >>> old = "# B\\n\\n## 1. A\\na\\n\\n## 2. B\\nb\\n\\nTotal benchmark time: 9 s.\\n"
    >>> print(splice_sections(old, ["## 2. B", "b2", ""], "(again)", "# B"))
    # B
    <BLANKLINE>
    ## 1. A
    a
    <BLANKLINE>
    ## 2. B
    b2
    <BLANKLINE>
    (again)
    <BLANKLINE>
    Total benchmark time: 9 s.
    <BLANKLINE>
    """
    _, fresh, _ = _split_sections("\n".join(new))
    fresh = [(n, [*lines, note, ""]) for n, lines in fresh]
    if old is None:
        head, sections, trailer = header.split("\n"), [], []
    else:
        head, sections, trailer = _split_sections(old)
    by_number = dict(fresh)
    merged = [(n, by_number.pop(n, lines)) for n, lines in sections]
    for n, lines in by_number.items():  # sections the file did not have
        at = next((i for i, (m, _) in enumerate(merged) if int(m) > int(n)), len(merged))
        merged.insert(at, (n, lines))
    return "\n".join([*head, *(x for _, lines in merged for x in lines), *trailer])


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="BENCHMARKS.md")
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument(
        "--seed-base",
        type=int,
        default=None,
        help="first seed of section 8 (default: today's date, YYYYMMDD: fresh seeds)",
    )
    a = ap.parse_args(argv)
    seed_base = int(time.strftime("%Y%m%d")) if a.seed_base is None else a.seed_base
    print(f"section 8 seed base {seed_base} (repeat with --seed-base {seed_base})", file=sys.stderr)
    global FIG
    if a.quick:  # a quick look must not overwrite the figures of the last full run
        FIG = FIG / "quick"
    FIG.mkdir(parents=True, exist_ok=True)
    cmd = "make bench-quick" if a.quick else "make bench"
    t0 = time.perf_counter()
    parts = [
        "# Benchmarks",
        "",
        (
            f"Produced by `{cmd}` (`python bench/run_all.py{' --quick' if a.quick else ''}`) "
            f"on {time.strftime('%Y-%m-%d')}."
        ),
        "",
        f"Machine: {machine()}.",
        "",
        (
            "Every number below comes from that run; comparisons are ratios measured in the "
            "same run. The baseline is `bench/baseline_paper.py`, the paper's Algorithm 1 at "
            "its best: brute-force inclusion tests, α = 5δ, r = noise + δn, Max_Trials = 10, "
            "given δn and noise, and every choice the paper leaves open made in its favour "
            "(documented in that module)."
        ),
        "",
    ]
    sections = {
        "paper": section_paper,
        "suite": section_suite,
        "speed": section_speed,
        "loft": section_loft,
        "pipeline": section_pipeline,
        "stacks": section_stacks,
        "real": lambda quick: section_real(quick, seed_base),
        "cloud": section_cloud,
        "accuracy": section_accuracy,
    }
    unknown = sorted(set(a.only or ()) - set(sections))
    if unknown:
        ap.error(f"--only: no section {', '.join(unknown)} (sections: {', '.join(sections)})")
    body: list[str] = []
    for key, fn in sections.items():
        if a.only and key not in a.only:
            continue
        ts = time.perf_counter()
        body += fn(a.quick)
        print(f"{key}: {time.perf_counter() - ts:.1f}s", file=sys.stderr)
    out = ROOT / a.out
    if a.only:
        # a partial run replaces its own sections of the file and keeps the others
        # (and the header and total time of the run that wrote them)
        note = (
            f"(Section re-measured on {time.strftime('%Y-%m-%d')} by `python bench/run_all.py "
            f"--only {' '.join(a.only)}{' --quick' if a.quick else ''}`; the other sections "
            "come from the run named at the top.)"
        )
        old = out.read_text() if out.exists() else None
        out.write_text(splice_sections(old, body, note, "\n".join(parts)))
        print(f"{out}: replaced {', '.join(a.only)} in place", file=sys.stderr)
    else:
        parts += body
        parts += [f"Total benchmark time: {time.perf_counter() - t0:.0f} s.", ""]
        out.write_text("\n".join(parts))
    # the README's figure block comes from the same run, and only from a full one
    if not a.only and not a.quick and out.resolve() == (ROOT / "BENCHMARKS.md").resolve():
        update_readme(out, ROOT / "README.md")
        print("README.md figure block rewritten", file=sys.stderr)


if __name__ == "__main__":
    main()

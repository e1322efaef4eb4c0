"""Dome against flat caps: lofting time, and the caps' volume on shapes sliced anywhere.

Time: 20 slices of rings that move between slices (no ring overlaps its neighbour
slice's rings, so every ring gets two caps): the worst case for caps. Run as
``python bench/loft_caps.py [--max-vertices N] [--repeat K] [--cpu]``; prints a markdown
table.

Volume (``--volume [--seeds N]``): shapes of ``trimesh.creation`` (boxes, cylinders, both
also tilted up to 30°, spheres, capsules, ellipsoids, cylinders lying on their side,
cones), sized 2 to 14 spacings, sectioned at evenly spaced planes as a user would slice
them (the first plane at a random offset within a spacing of the shape's bottom), lofted
from the exact sections with each cap style; the mesh's volume against the shape's, whole,
and split into the part between the end slices (the tiling's) and the rest (the caps').
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from ellipca_cli.contour import Contour
from ellipca_cli.loft import loft


def moving_rings(total: int, *, slices: int = 20, per_ring: int = 400, run: int = 1):
    """``slices`` slices of rings of ``per_ring`` vertices, ``total`` vertices in all.

    The rings move half a pitch every ``run`` slices: with 1, every ring is capped on
    both sides (domes of half a spacing each way); with 2, each ring has a partner on one
    side and is capped on the other with a section that does not shrink (a prism).
    """
    rings = max(total // (slices * per_ring), 1)
    t = np.linspace(0, 2 * np.pi, per_ring, endpoint=False)
    unit = np.column_stack([np.cos(t), np.sin(t)])
    side = int(np.ceil(np.sqrt(rings)))
    cs = []
    for k in range(slices):
        shift = 25.0 * ((k // run) % 2)  # half a pitch over every run slices: no overlap
        row = []
        for i in range(rings):
            c = np.array([50.0 * (i % side) + shift, 50.0 * (i // side) + shift])
            row.append(Contour(c + 10.0 * unit, closed=True))
        cs.append(row)
    return cs, np.arange(slices, dtype=float)


#: the volume corpus's shape families, each drawn at random sizes (in spacings)
FAMILIES = (
    "box",
    "cylinder",
    "tilted box",
    "tilted cylinder",
    "sphere",
    "capsule",
    "ellipsoid",
    "lying cylinder",
    "cone",
)


def _shape(family: str, rng: np.random.Generator):
    """One random shape of a family, its sizes in units of the slice spacing."""
    import trimesh
    from trimesh.transformations import rotation_matrix

    def tilted(m):
        # a random turn about z, then a tilt of up to 30° about x
        m.apply_transform(rotation_matrix(rng.uniform(0, np.pi), [0, 0, 1]))
        return m.apply_transform(rotation_matrix(np.radians(rng.uniform(-30, 30)), [1, 0, 0]))

    def cylinder():
        r, h = rng.uniform(2, 6), rng.uniform(4, 12)
        return trimesh.creation.cylinder(radius=r, height=h, sections=96)

    if family == "box":
        return trimesh.creation.box(extents=rng.uniform([3, 3, 4], [12, 12, 12]))
    if family == "cylinder":
        return cylinder()
    if family == "tilted box":
        return tilted(trimesh.creation.box(extents=rng.uniform([3, 3, 4], [12, 12, 12])))
    if family == "tilted cylinder":
        return tilted(cylinder())
    if family == "sphere":
        return trimesh.creation.icosphere(subdivisions=5, radius=rng.uniform(2, 8))
    if family == "capsule":
        h, r = rng.uniform(2, 8), rng.uniform(1.5, 5)
        return trimesh.creation.capsule(height=h, radius=r, count=[48, 48])
    if family == "ellipsoid":
        m = trimesh.creation.icosphere(subdivisions=5, radius=1.0)
        return m.apply_scale(rng.uniform([2, 2, 2], [8, 8, 10]))
    if family == "lying cylinder":  # axis horizontal: a ridge closes each end
        r, h = rng.uniform(2, 6), rng.uniform(6, 14)
        m = trimesh.creation.cylinder(radius=r, height=h, sections=96)
        return m.apply_transform(rotation_matrix(np.pi / 2, [1, 0, 0]))
    if family == "cone":
        r, h = rng.uniform(2, 6), rng.uniform(4, 12)
        return trimesh.creation.cone(radius=r, height=h, sections=96)
    raise ValueError(f"no shape family {family!r}")


def sliced(mesh, spacing: float, offset: float):
    """A mesh's exact sections at planes ``offset`` + k·``spacing`` above its bottom."""
    lo, hi = mesh.bounds[:, 2]
    cs, zs = [], []
    for z in np.arange(lo + offset, hi, spacing):
        sec = mesh.section(plane_origin=[0, 0, z], plane_normal=[0, 0, 1])
        if sec is None:
            continue
        row = []
        for d in sec.discrete:
            p = d[:-1, :2] if np.allclose(d[0], d[-1]) else d[:, :2]
            row.append(Contour(np.ascontiguousarray(p), closed=True))
        cs.append(row)
        zs.append(float(z))
    return cs, np.array(zs)


def volume_corpus(seeds: int) -> dict:
    """Volume errors per family and cap style: whole, between the end slices, beyond."""
    from accuracy import slab_volume

    out = {}
    for family in FAMILIES:
        for caps in ("dome", "flat"):
            rows = []
            for seed in range(seeds):
                rng = np.random.default_rng([seed, FAMILIES.index(family)])
                m = _shape(family, rng)
                cs, z = sliced(m, 1.0, float(rng.uniform(0, 1)))
                mesh = loft(cs, z, caps=caps).mesh
                inner, true_inner = slab_volume(mesh, z[0], z[-1]), slab_volume(m, z[0], z[-1])
                v = m.volume
                rows.append(
                    (
                        mesh.volume / v - 1.0,
                        (inner - true_inner) / v,
                        ((mesh.volume - inner) - (v - true_inner)) / v,
                    )
                )
            out[family, caps] = np.array(rows)
    return out


def volume_table(res: dict) -> list[str]:
    """The corpus's markdown table: per family and cap style, and all families pooled."""

    def pct(x):
        return f"{100 * x:+.2f} %"

    lines = [
        (
            "| shapes | caps | mean | mean abs | median abs | worst | between end slices (mean) "
            "| beyond them (mean) | beyond, mean abs |"
        ),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for caps in ("dome", "flat"):
        pooled = []
        for family in FAMILIES:
            r = res[family, caps]
            pooled.append(r)
            e = r[:, 0]
            lines.append(
                f"| {family} ({len(r)}) | {caps} | {pct(e.mean())} "
                f"| {100 * np.abs(e).mean():.2f} % "
                f"| {100 * np.median(np.abs(e)):.2f} % | {pct(e[np.argmax(np.abs(e))])} "
                f"| {pct(r[:, 1].mean())} | {pct(r[:, 2].mean())} "
                f"| {100 * np.abs(r[:, 2]).mean():.2f} % |"
            )
        r = np.vstack(pooled)
        e = np.abs(r[:, 0])
        lines.append(
            f"| all ({len(r)}) | {caps} | {pct(r[:, 0].mean())} | {100 * e.mean():.2f} % "
            f"| {100 * np.median(e):.2f} % | — | {pct(r[:, 1].mean())} | {pct(r[:, 2].mean())} "
            f"| {100 * np.abs(r[:, 2]).mean():.2f} % |"
        )
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--max-vertices", type=int, default=160_000)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument(
        "--cpu",
        action="store_true",
        help="time in process CPU seconds instead of wall seconds (steadier on a shared machine)",
    )
    ap.add_argument(
        "--volume",
        action="store_true",
        help="the caps' volume on the shape corpus instead of the timing",
    )
    ap.add_argument("--seeds", type=int, default=24, help="shapes per family (--volume)")
    a = ap.parse_args(argv)
    if a.volume:
        print("\n".join(volume_table(volume_corpus(a.seeds))))
        return
    clock = time.process_time if a.cpu else time.perf_counter

    def timed(fn, *, repeat):
        # the median of ``repeat`` calls, on the chosen clock
        ts = []
        for _ in range(repeat):
            t0 = clock()
            fn()
            ts.append(clock() - t0)
        return statistics.median(ts), None

    sizes = [n for n in (20_000, 40_000, 80_000, 160_000, 320_000, 640_000, 1_000_000)]
    sizes = [n for n in sizes if n <= a.max_vertices]
    cs, z = moving_rings(16_000)
    loft(cs, z, caps="dome")  # warm up: imports, first calls
    print("| rings | contour vertices | flat (s) | dome (s) | dome / flat |")
    print("|---|---|---|---|---|")
    for run, label in ((1, "moving every slice (domes)"), (2, "in pairs of slices (prisms)")):
        for n in sizes:
            cs, z = moving_rings(n, run=run)
            nv = sum(len(c.points) for s in cs for c in s)
            tf, _ = timed(lambda cs=cs, z=z: loft(cs, z, caps="flat").mesh, repeat=a.repeat)
            td, _ = timed(lambda cs=cs, z=z: loft(cs, z, caps="dome").mesh, repeat=a.repeat)
            print(f"| {label} | {nv:,} | {tf:.2f} | {td:.2f} | {td / tf:.2f} |", flush=True)


if __name__ == "__main__":
    main()

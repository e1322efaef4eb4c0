"""Scale of issue 15: `ellipca slice` on a synthetic cloud of 10^7 points.

The cloud is the surface of a torus (R = 30, r = 10) sampled at random with a little
normal noise, written as ``.npy`` (float64, memory-mapped when read) and as binary
``.ply`` (float32, memory-mapped), and ``.xyz`` text with ``--text``, ``.las`` with
``--las``. Each file is
sliced along z with ``--spacing 2`` and the thickness estimated (the default), by the
installed ``ellipca`` in a fresh process. Wall time is the whole command (interpreter
start and imports included); peak memory is that process's maximum resident set size
(its own VmHWM). Goal: < 15 s and < 2 GB.

    python bench/cloud_scale.py [--points N] [--text] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

GOAL_SECONDS = 15.0
GOAL_MB = 2048.0


def torus_cloud(n, seed=0, R=30.0, r=10.0, noise=0.05):
    rng = np.random.default_rng(seed)
    out = np.empty((n, 3))
    step = 1_000_000
    for i in range(0, n, step):
        m = min(step, n - i)
        u, v = rng.uniform(0, 2 * np.pi, (2, m))
        rr = r + rng.normal(0, noise, m)
        out[i : i + m] = np.column_stack(
            [(R + rr * np.cos(v)) * np.cos(u), (R + rr * np.cos(v)) * np.sin(u), rr * np.sin(v)]
        )
    return out


def write_ply(path, pts):
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(pts)}\nproperty float x\nproperty float y\nproperty float z\n"
        "end_header\n"
    ).encode()
    with open(path, "wb") as fh:
        fh.write(header)
        fh.write(np.ascontiguousarray(pts, dtype="<f4").tobytes())


# the child reports its own peak: VmHWM belongs to its address space (ru_maxrss of a
# forked child would include this parent's peak, made while writing the clouds)
_CHILD = """
import atexit, sys
def _peak():
    with open("/proc/self/status") as fh:
        kb = next(int(ln.split()[1]) for ln in fh if ln.startswith("VmHWM:"))
    print(f"VmHWM {kb}", file=sys.stderr)
atexit.register(_peak)
from ellipca_cli.cli import main
sys.argv = ["ellipca", *sys.argv[1:]]
main()
"""


def measure(cloud, out):
    """(seconds, peak MB, last line said) of `ellipca -q slice CLOUD -o OUT --spacing 2`."""
    args = ["-q", "slice", str(cloud), "-o", str(out), "--spacing", "2", "--force"]
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", _CHILD, *args], capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"ellipca {' '.join(args)} exited {p.returncode}: {p.stderr}")
    lines = p.stderr.strip().splitlines()
    kb = int(next(ln for ln in reversed(lines) if ln.startswith("VmHWM ")).split()[1])
    said = next(ln for ln in reversed(lines) if not ln.startswith("VmHWM "))
    return dt, kb / 1024.0, said


def write_las(path, pts):
    import laspy

    hdr = laspy.LasHeader(point_format=3, version="1.2")
    hdr.scales = np.array([1e-4, 1e-4, 1e-4])
    hdr.offsets = pts.min(axis=0)
    las = laspy.LasData(hdr)
    las.x, las.y, las.z = pts.T
    las.write(path)


def run(n=10_000_000, text=False, las=False):
    rows = []
    with tempfile.TemporaryDirectory(dir=os.environ.get("TMPDIR")) as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        pts = torus_cloud(n)
        files = [("npy", tmp / "torus.npy")]
        np.save(files[0][1], pts)
        files.append(("ply (binary)", tmp / "torus.ply"))
        write_ply(files[-1][1], pts)
        if text:
            files.append(("xyz (text)", tmp / "torus.xyz"))
            np.savetxt(files[-1][1], pts, fmt="%.5f")
        if las:
            files.append(("las", tmp / "torus.las"))
            write_las(files[-1][1], pts)
        del pts
        print(f"wrote the clouds in {time.perf_counter() - t0:.1f}s", file=sys.stderr)
        for fmt, f in files:
            dt, mb, said = measure(f, tmp / "slices")
            rec = json.loads((tmp / "slices" / "slicing.json").read_text())
            row = {
                "format": fmt,
                "points": n,
                "file_mb": f.stat().st_size / 2**20,
                "seconds": dt,
                "peak_mb": mb,
                "planes": len(rec["planes"]),
                "slab_points": sum(p["points"] for p in rec["planes"]),
                "thickness": rec["thickness"],
                "nn_spacing": rec["nn_spacing"],
            }
            rows.append(row)
            print(json.dumps(row), "|", said, file=sys.stderr)
    return rows


def table_lines(rows):
    out = [
        (
            "| cloud | points | file MB | planes | points in slabs | thickness (1.5 × NN) "
            "| seconds | peak MB | goal (< 15 s, < 2 GB) |"
        ),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ok = "met" if r["seconds"] < GOAL_SECONDS and r["peak_mb"] < GOAL_MB else "missed"
        out.append(
            f"| {r['format']} | {r['points']:,} | {r['file_mb']:.0f} | {r['planes']} "
            f"| {r['slab_points']:,} | {r['thickness']:.4f} ({r['nn_spacing']:.4f}) "
            f"| {r['seconds']:.1f} | {r['peak_mb']:.0f} | {ok} |"
        )
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--text", action="store_true", help="also an .xyz text cloud (slow to write)")
    ap.add_argument("--las", action="store_true", help="also a .las cloud (needs laspy)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rows = run(a.points, a.text, a.las)
    print("\n".join(table_lines(rows)))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()

"""bench/baseline_paper.py is the paper's Algorithm 1 at its best, not a strawman (issue 16).

A baseline that fails what the paper shows succeeding measures our reading of the paper.
The paper (Sect. 4.2) fits one PL curve to a nearly self-intersecting sample at 1–4 δn
and splits it into a 1-manifold; a plain circle is the least it must do. Requirement on
the output after the paper's integration (Fig. 4): the true topology (either splitting
of a near crossing counts), a 1-manifold, and Hausdorff ≤ noise + 1 δn on the circle,
≤ noise + 3 δn (issue 11's geometric criterion) on the near crossing, where the split
cuts across the waist.
"""

import ast
import sys
from pathlib import Path

import numpy as np
import pytest

from ellipca_cli.contour import Contour
from ellipca_cli.metrics import curve_hausdorff, topology_counts
from ellipca_cli.synth import CURVES, sample_contours
from ellipca_cli.topology import check_manifold

BENCH = Path(__file__).resolve().parent.parent / "bench"
sys.path.insert(0, str(BENCH))

import baseline_paper as B  # noqa: E402
from common import cassini_oval  # noqa: E402


def _run(curves, noise, seed):
    rng = np.random.default_rng(seed)
    pts = sample_contours(curves, noise=noise, rng=rng)
    pts = pts[rng.permutation(len(pts))]
    out, frags, _ = B.reconstruct_paper(pts, delta=1.0, noise=float(noise))
    return [Contour(p, closed=c) for p, c in out], frags


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("noise", [0, 1])
def test_reconstructs_a_circle(noise, seed):
    truth = CURVES["circle"].curves
    cs, _ = _run(truth, noise, seed)
    assert topology_counts(cs) == (1, 0)
    assert check_manifold(cs) == []
    assert curve_hausdorff(cs, truth, step=0.25) <= noise + 1.0


@pytest.mark.parametrize(
    "noise",
    [
        1,
        2,
        pytest.param(
            3,
            marks=pytest.mark.xfail(
                strict=True,
                raises=AssertionError,
                reason="Hausdorff 8.0 δn at 3δn (goal 6): supports of α = 20 δn cut the "
                "lobe tips; issue 16",
            ),
        ),
        4,
    ],
)
def test_reconstructs_a_nearly_self_intersecting_curve(noise):
    truth = cassini_oval(gap=2.0)
    cs, frags = _run(truth, noise, seed=0)
    assert len(frags) <= 2  # one PL curve for the whole sample, or two
    assert topology_counts(cs) in ((1, 0), (2, 0))
    assert check_manifold(cs) == []
    assert curve_hausdorff(cs, truth, step=0.25) <= noise + 3.0


def test_uses_no_library_code():
    tree = ast.parse((BENCH / "baseline_paper.py").read_text())
    mods = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    mods |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not any(m and m.split(".")[0] == "ellipca_cli" for m in mods)
    assert {m.split(".")[0] for m in mods if m} <= {"__future__", "collections", "numpy"}

"""Pinches (issue 11, tight loops): a crossing the tracer passed by switching strands.

Under noise a shallow crossing's two bands overlap for a support or more, and the tracer
can leave it on the other strand: each pass through it then turns by the crossing angle,
the two passes touch without crossing, and a self-crossing curve comes out as one ring
pinched at the crossing. :func:`split_pinches` must split such a pinch the even-odd way
(each lobe a ring of its own, sharp at the crossing) and leave alone two passes that
merely come close: rings already split at the crossing, a slot's parallel walls, two
circles touching.
"""

import numpy as np
import pytest
import shapely

from ellipca_cli.contour import Contour
from ellipca_cli.topology.cleanup import check_manifold
from ellipca_cli.topology.pinches import split_pinches

R, BAND = 2.0, 1.0
HALF = np.radians(15.0)  # the strands cross at 30°
A = np.array([np.cos(HALF), np.sin(HALF)])  # strand A's direction
B = np.array([np.cos(HALF), -np.sin(HALF)])  # strand B's
L = 40.0  # strand length on each side of the crossing


def _line(p, q, step=1.0):
    n = max(int(np.ceil(np.hypot(*(q - p)) / step)), 1)
    return p + (q - p) * np.linspace(0.0, 1.0, n, endpoint=False)[:, None]


def _arc(p, q, bulge, step=1.0):
    """Half-ellipse from p to q bulging ``bulge`` to the right of p → q."""
    m, d = 0.5 * (p + q), q - p
    n = np.array([d[1], -d[0]]) / np.hypot(*d)
    k = max(int(np.ceil(np.pi * max(np.hypot(*d), bulge) / step)), 8)
    t = np.linspace(np.pi, 0.0, k, endpoint=False)
    return m + 0.5 * np.cos(t)[:, None] * d + np.sin(t)[:, None] * bulge * n


def _region(p):
    return shapely.make_valid(shapely.Polygon(p))


def _switched_ring(gap=0.6):
    """One ring through the crossing twice, each pass turning onto the other strand.

    In along A from the left, out along B to the right, round the right lobe, in along A
    from the right, out along B to the left, round the left lobe. The passes keep
    ``gap`` apart at the crossing, as traced passes do.
    """
    lo, hi = np.array([0.0, -0.5 * gap]), np.array([0.0, 0.5 * gap])
    pass1 = np.vstack([_line(-L * A, lo)[1:], [lo], _line(lo, L * B)[1:]])
    right = _arc(L * B, L * A, 15.0)
    pass2 = np.vstack([_line(L * A, hi)[1:], [hi], _line(hi, -L * B)[1:]])
    left = _arc(-L * B, -L * A, 15.0)
    return np.vstack([pass1, right, pass2, left])


def _place(p):
    c, s = np.cos(0.7), np.sin(0.7)
    return p @ np.array([[c, s], [-s, c]]) + np.array([300.0, -120.0])


def test_a_crossing_traced_by_switching_strands_is_split_into_its_lobes():
    ring = _place(_switched_ring())
    assert shapely.LinearRing(ring).is_simple  # a valid integration input
    out, n = split_pinches([(ring, True)], radius=R, band=BAND)
    assert n == 1
    assert len(out) == 2 and all(c for _, c in out)
    assert not check_manifold([Contour(p, closed=True) for p, _ in out])
    # each is one lobe: the sector between its two strands and its arc
    X = _place(np.zeros((1, 2)))[0]
    for sign in (1.0, -1.0):
        a, b = sign * L * A, sign * L * B
        arc = _arc(b, a, 15.0)
        truth = _region(_place(np.vstack([[0.0, 0.0], b, arc[1:], a])))
        best = max(
            (_region(p).intersection(truth).area / _region(p).union(truth).area for p, _ in out)
        )
        assert best >= 0.97, f"lobe {sign:+.0f}: best IoU {best:.3f}"
    # sharp at the crossing: both lobes have a vertex on the crossing point
    for p, _ in out:
        assert np.min(np.hypot(*(p - X).T)) <= 0.01 * R


def test_two_lobes_already_split_at_a_crossing_stay_as_they_are():
    # the even-odd resolution, as resolve_crossings leaves a crossing of two curves
    # nearly touching: two rings meeting at the crossing point
    e = np.array([0.3, 0.0])
    right = np.vstack([_line(e, L * B + e), _arc(L * B + e, L * A + e, 15.0), _line(L * A + e, e)])
    left = -right
    curves = [(_place(right), True), (_place(left), True)]
    out, n = split_pinches(curves, radius=R, band=BAND)
    assert n == 0 and out is curves


def test_a_slots_parallel_walls_are_not_a_crossing():
    # a long slot 0.6 wide: its walls are within the pinch gap all along
    top = _line(np.array([0.0, 0.3]), np.array([60.0, 0.3]))
    end = _arc(np.array([60.0, 0.3]), np.array([60.0, -0.3]), 0.5, step=0.2)
    bottom = _line(np.array([60.0, -0.3]), np.array([0.0, -0.3]))
    body = _arc(np.array([0.0, -0.3]), np.array([0.0, 0.3]), 25.0)
    ring = _place(np.vstack([top, end, bottom, body]))
    curves = [(ring, True)]
    out, n = split_pinches(curves, radius=R, band=BAND)
    assert n == 0 and out is curves


def test_two_circles_touching_are_not_a_crossing():
    t = np.linspace(0.0, 2.0 * np.pi, 130, endpoint=False)
    c = np.column_stack([np.cos(t), np.sin(t)]) * 20.0
    left, right = c + np.array([-20.3, 0.0]), c + np.array([20.3, 0.0])
    curves = [(_place(left), True), (_place(right), True)]
    out, n = split_pinches(curves, radius=R, band=BAND)
    assert n == 0 and out is curves


@pytest.mark.parametrize("gap", [0.0, 0.6, 1.4])
def test_the_split_keeps_every_curve_simple_and_apart(gap):
    # however close the switched passes come (touching at gap 0 is not a valid input:
    # it is skipped), the output is a 1-manifold
    ring = _place(_switched_ring(gap))
    if not shapely.LinearRing(ring).is_simple:
        return
    out, _ = split_pinches([(ring, True)], radius=R, band=BAND)
    assert not check_manifold([Contour(p, closed=c) for p, c in out])

"""Object IDs across the slices of a stack (stack.object_ids, issue 14)."""

import numpy as np
import pytest

from ellipca_cli.contour import Contour
from ellipca_cli.stack import object_ids

from .conftest import ring


def disc(cx, cy, r, n=120):
    return Contour(ring(cx, cy, r, n=n), closed=True)


def hole(cx, cy, r, n=80):
    return Contour(ring(cx, cy, r, n=n, ccw=False), closed=True)


def palm_and_fingers():
    """A palm (slices 0-2) that sheds a thumb at slice 2 and splits into 3 fingers at 3."""
    palm = [disc(0, 0, 30)] * 2
    shed = [disc(0, 0, 29), disc(-40, 0, 5)]  # palm goes on, a thumb appears beside it
    fingers = [disc(-15, 0, 6), disc(0, 0, 6), disc(15, 0, 6), disc(-40, 0, 5)]
    return [[c] for c in palm] + [shed, shed, fingers, fingers]


def test_a_body_keeps_its_id_and_each_branch_gets_its_own():
    cs = palm_and_fingers()
    ids = object_ids(cs, np.arange(len(cs), dtype=float))
    assert ids[:4] == [[0], [0], [0, 1], [0, 1]]  # the palm goes on beside the new thumb
    # the palm splits into three fingers of about a 25th of its area each: it ends there,
    # each finger is an object of its own, numbered by x; the thumb keeps its ID
    assert ids[4] == ids[5] == [2, 3, 4, 1]


def test_ids_do_not_depend_on_the_contours_order_in_a_slice():
    cs = palm_and_fingers()
    z = np.arange(len(cs), dtype=float)
    ids = object_ids(cs, z)
    rng = np.random.default_rng(7)
    perms = [rng.permutation(len(row)) for row in cs]
    shuffled = object_ids([[row[i] for i in p] for row, p in zip(cs, perms, strict=True)], z)
    for got, want, p in zip(shuffled, ids, perms, strict=True):
        assert got == [want[i] for i in p]


def test_merge_keeps_the_id_of_the_body_that_carries_on():
    # two tubes; the big one takes in the small one at slice 2 and carries on
    cs = [[disc(0, 0, 20), disc(23, 0, 4)]] * 2 + [[disc(2, 0, 22)]] * 2
    ids = object_ids(cs, np.arange(4.0))
    assert ids == [[0, 1], [0, 1], [0], [0]]
    # two equal tubes that join: neither carries on most of the union, a new object
    cs = [[disc(-12, 0, 10), disc(12, 0, 10)], [Contour(ring(0, 0, 24, n=200), closed=True)]]
    assert object_ids(cs, np.arange(2.0)) == [[0, 1], [2]]


def test_holes_take_their_body_id_and_open_curves_have_none():
    pipe = [disc(0, 0, 20), hole(0, 0, 10)]
    open_curve = Contour(np.array([[50.0, 0.0], [60.0, 5.0], [70.0, 0.0]]), closed=False)
    cs = [[disc(60, 0, 5), *pipe], [*pipe, open_curve, disc(60, 0, 5)]]
    ids = object_ids(cs, np.array([0.0, 1.0]))
    assert ids == [[1, 0, 0], [0, 0, None, 1]]


def test_a_failed_slice_between_is_bridged_like_the_loft():
    # the caller drops a failed slice; the levels say how far apart the others are
    cs = [[disc(0, 0, 10)], [disc(1, 0, 10)], [disc(2, 0, 10)]]
    assert object_ids(cs, np.array([0.0, 1.0, 3.0])) == [[0], [0], [0]]


@pytest.mark.parametrize("n_slices", [0, 1])
def test_short_stacks(n_slices):
    cs = [[disc(0, 0, 10), disc(40, 0, 10)]] * n_slices
    assert object_ids(cs, np.arange(float(n_slices))) == [[0, 1]] * n_slices

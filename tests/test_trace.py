import numpy as np
import pytest

from ellipca_cli.errors import InputError
from ellipca_cli.params import TraceParams
from ellipca_cli.trace import trace

from .conftest import noisy_ring


def total_vertices(res):
    return sum(len(f.points) for f in res.fragments)


def test_fragments_follow_a_noisy_circle(rng):
    p = noisy_ring(rng, r=60, noise=2.0)
    res = trace(p)
    assert res.fragments
    allv = np.vstack([f.points for f in res.fragments])
    assert np.abs(np.hypot(*allv.T) - 60).max() < 2.0 + 1.0
    assert res.stats["points_unexplained"] < 0.05 * len(p)
    for f in res.fragments:
        assert f.rho.shape == (len(f.points),) and f.center.shape == f.points.shape


def test_stats_are_counted(rng):
    res = trace(noisy_ring(rng, noise=1.0))
    st = res.stats
    assert st["point_accesses_inclusion"] > st["n_points"]
    assert 0 < st["point_accesses_decimation"] <= st["point_accesses_inclusion"]
    assert sum(st["trials_histogram"]) >= st["steps"] - 2 * st["seeds"] * 2
    assert st["seeds"] >= 1
    assert res.scale.delta > 0 and res.scale.noise > 0


def test_ellipse_supports_used_at_a_crossing(rng):
    # two long lines crossing at 90 degrees: the disk at the crossing is isotropic
    t = np.arange(-100, 100, 1.0)
    a = np.column_stack([t, np.zeros_like(t)])
    b = np.column_stack([np.zeros_like(t), t])
    p = np.vstack([a, b]) + rng.uniform(-0.5, 0.5, (2 * len(t), 2))
    res = trace(p)
    assert res.stats["ellipse_steps"] > 0
    foc = np.concatenate([f.focal for f in res.fragments])
    ctr = np.vstack([f.center for f in res.fragments])
    assert (np.hypot(*ctr[foc > 0].T) < 15).all()  # ellipses only near the crossing
    # the tracer went straight through: some fragment spans both sides of the crossing
    spans = [np.ptp(f.points, axis=0).max() for f in res.fragments]
    assert max(spans) > 150


def test_disk_mutates_into_flatter_ellipses():
    # a star of three lines: no direction is clear in a disk at the centre
    t = np.arange(-60, 60, 0.8)
    lines = [np.column_stack([t * np.cos(a), t * np.sin(a)]) for a in (0, np.pi / 3, 2 * np.pi / 3)]
    res = trace(np.vstack(lines))
    foc = np.concatenate([f.focal for f in res.fragments])
    rad = np.concatenate([f.radius for f in res.fragments])
    assert (foc <= 2 * rad).all()
    assert foc.max() > 0.5 * rad[np.argmax(foc)]


def test_scale_invariance(rng):
    p = noisy_ring(rng, r=50, noise=1.5)
    a = trace(p)
    for s in (1e-3, 4.0, 1e4):
        b = trace(p * s)
        assert len(a.fragments) == len(b.fragments)
        for fa, fb in zip(a.fragments, b.fragments, strict=True):
            assert len(fa.points) == len(fb.points)
            np.testing.assert_allclose(fb.points, fa.points * s, rtol=1e-6, atol=1e-9 * s)


def test_deterministic_and_shuffle_invariant_topology(rng):
    p = noisy_ring(rng, noise=2.0)
    a, b = trace(p), trace(p)
    assert [len(f.points) for f in a.fragments] == [len(f.points) for f in b.fragments]
    for fa, fb in zip(a.fragments, b.fragments, strict=True):
        np.testing.assert_array_equal(fa.points, fb.points)
    c = trace(p[rng.permutation(len(p))])
    assert [len(f.points) for f in c.fragments] == [len(f.points) for f in a.fragments]


def _traced_length(res):
    return sum(float(np.hypot(*np.diff(f.points, axis=0).T).sum()) for f in res.fragments)


@pytest.mark.parametrize(
    "points",
    [np.zeros((0, 2)), np.array([[0.0, 0.0], [1.0, 1.0]]), np.ones((50, 2))],
    ids=["empty", "two", "identical"],
)
def test_no_curve_from_too_few_distinct_points(points):
    assert trace(points).fragments == []


def test_collinear_points_give_one_fragment_end_to_end():
    res = trace(np.column_stack([np.arange(100.0), np.zeros(100)]))
    assert len(res.fragments) == 1
    ends = res.fragments[0].points[[0, -1]]
    assert sorted(ends[:, 0].tolist()) == pytest.approx([0.0, 99.0], abs=res.scale.delta)
    assert np.abs(res.fragments[0].points[:, 1]).max() <= 1e-9


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="a Gaussian blob of 300 points, diameter 0.0095: 6 fragments, 0.0205 traced "
    "(2.2× the blob); issue 16",
)
def test_a_blob_gives_no_curve_longer_than_itself():
    p = np.random.default_rng(0).normal(size=(300, 2)) * 1e-3
    res = trace(p)
    size = float(np.hypot(*np.ptp(p, axis=0)))
    assert _traced_length(res) <= size
    for f in res.fragments:
        assert np.isfinite(f.points).all()
        assert (f.points >= p.min(0) - size).all() and (f.points <= p.max(0) + size).all()


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="2,000 uniform points in a 100×100 square: 27 fragments, 3,816 units traced "
    "against N·δ = 1,571 (2.4×); issue 16",
)
def test_uniform_noise_is_not_traced_over_and_over():
    # a tracer that follows each stretch once traces at most about N·δ (each point
    # explains one spacing of curve); more means it went over the same points again
    p = np.random.default_rng(1).uniform(-50, 50, (2000, 2))
    res = trace(p)
    for f in res.fragments:
        assert np.isfinite(f.points).all()
    assert _traced_length(res) <= len(p) * res.scale.delta


def test_open_curve_ends_found(rng):
    x = np.arange(-100.0, 100.0 + 1e-9, 1.0) + rng.uniform(-0.25, 0.25, 201)
    y = 20 * np.sin(x / 25.0)
    res = trace(np.column_stack([x, y + rng.uniform(-1, 1, len(x))]))
    allv = np.vstack([f.points for f in res.fragments])
    d = res.scale.delta
    assert allv[:, 0].min() == pytest.approx(-100.0, abs=2 * d)
    assert allv[:, 0].max() == pytest.approx(100.0, abs=2 * d)


def test_parameters_validated():
    with pytest.raises(InputError, match=r"max_trials must be an integer in 1\.\.10"):
        TraceParams(max_trials=11)
    with pytest.raises(InputError, match="radius must be a positive number"):
        trace(np.zeros((5, 2)), radius=-1.0)
    with pytest.raises(InputError, match=r"shape \(N, 2\)"):
        trace(np.zeros((5, 4)))
    # (N, 3) only as one plane: z constant (issue 14)
    with pytest.raises(InputError, match=r"must be one slice: x, y and a constant z"):
        trace(np.column_stack([np.zeros((5, 2)), np.arange(5.0)]))
    with pytest.raises(InputError, match="NaN or infinite"):
        trace(np.array([[0.0, np.nan], [1, 1], [2, 2]]))


@pytest.mark.parametrize(("r", "noise", "seed"), [(6.0, 1.0, 5), (10.0, 2.0, 1)])
def test_a_tight_loop_closes_at_its_seed_without_going_round_twice(r, noise, seed):
    # circles of 1–2 support radii: the marked points' tangents turn too fast for the
    # parallel test, and without the return-to-seed test these went round 2.4–2.5 times
    from ellipca_cli.synth import sample_contours

    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    circle = np.column_stack([r * np.cos(t), r * np.sin(t)])
    pts = sample_contours([(circle, True)], spacing=1.0, noise=noise, rng=rng)
    res = trace(pts)
    traced = sum(np.hypot(*np.diff(f.points, axis=0).T).sum() for f in res.fragments)
    assert traced < 1.4 * 2 * np.pi * r
    assert "loop" in res.fragments[0].ends


# the walls of a narrow slot, sparsely sampled: each wall's disk holds the other wall too,
# so no disk there is linear and (before the band seeds) neither wall seeded in 6 of 8
# seeds; measured on the tee commit's review fixes (share of each wall's depth traced)
_WALLS_XFAIL = {2: (0.43, 0.81), 3: (0.87, 0.47), 5: (0.34, 0.82)}


@pytest.mark.parametrize(
    "seed",
    [
        pytest.param(
            k,
            marks=pytest.mark.xfail(
                strict=True, reason=f"walls traced over {_WALLS_XFAIL[k]} of their depth"
            ),
        )
        if k in _WALLS_XFAIL
        else k
        for k in range(8)
    ],
)
def test_both_walls_of_a_narrow_slot_are_traced(seed):
    import shapely

    from ellipca_cli.synth import sample_random_positions

    # a 40 × 40 plate with a slot 3 wide (3 noise bands) and 28 deep, random positions
    rng = np.random.default_rng(100 + seed)
    gap = 3.0
    body = shapely.box(0, 0, 40, 40).difference(shapely.box(20 - gap / 2, 12, 20 + gap / 2, 41))
    pts = sample_random_positions(
        [(np.asarray(body.exterior.coords)[:-1], True)], half_width=0.5, rng=rng
    )
    res = trace(pts)
    for x in (20 - gap / 2, 20 + gap / 2):
        best = 0.0
        for f in res.fragments:
            on = (np.abs(f.points[:, 0] - x) <= 0.75) & (f.points[:, 1] > 12)
            if on.sum() >= 2:
                best = max(best, float(np.ptp(f.points[on, 1])) / 28)
        assert best >= 0.5, f"seed {seed}: the wall at x = {x} traced over {best:.2f} of it"

"""Issue 12's accuracy requirements, pinned with the issue's bounds (BENCHMARKS.md section 10).

The measures are bench/accuracy.py's, on a few seeds of its grid (the benchmark runs
the many): test curves whose least radius of curvature is 10 and 30 δn, at each of the
section's noise levels, 2 seeds x 2 samplings (nominal spacing, random arc positions),
reconstructed with and without refinement from one trace. Every bound is the issue's
requirement, not a measured value; where today's code misses it the test is a strict
xfail whose reason is the figure measured on this grid.

* mean distance to the truth ≤ 0.5x the unrefined at every noise level, and never worse
  than unrefined (per curve and radius);
* area error ≤ 1 % for closed curves at noise ≤ 3 δn, radii ≥ 10 δn;
* the fraction of the sample inside a closed contour within 45-55 %;
* the hand stack's mesh volume within 1 % of the true mesh's, and half of each slice's
  points inside its contours (the issue's finger measure);
* the unit circle of 100 points with "noise of 0.5 across it" (read as a band 0.5 wide,
  ±0.25, as the issue words it): mean radial error ≤ 0.04; the ±0.5 reading as well.

And a property: refinement never breaks the 1-manifold (checked with shapely here, not
with refine's own checker).
"""

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import shapely
import shapely.affinity
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from ellipca_cli.contour import Contour, signed_area
from ellipca_cli.params import TopologyParams
from ellipca_cli.refine import refine_contours

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import accuracy as A  # noqa: E402

GRID_SHAPES = A.SHAPES
GRID_RADII = (10.0, 30.0)
GRID_SEEDS = (0, 1)
_RUNS: dict = {}


def _grid(noise: float) -> list[dict]:
    """bench/accuracy.py's runs of the test grid at one noise level (cached per module)."""
    if noise not in _RUNS:
        _RUNS[noise] = [
            A.run_curve((shape, r, float(noise), sampling, seed))
            for shape in GRID_SHAPES
            for r in GRID_RADII
            for sampling in A.SAMPLINGS
            for seed in GRID_SEEDS
        ]
    return _RUNS[noise]


def _cells(noise: float, shapes=GRID_SHAPES) -> dict[tuple, list[dict]]:
    """The runs with the right topology, by (shape, radius); at least half of each cell."""
    runs = [x for x in _grid(noise) if x["shape"] in shapes]
    cells = defaultdict(list)
    for x in runs:
        if x["ok"]:
            cells[(x["shape"], x["r"])].append(x)
    right = sum(len(v) for v in cells.values())
    # the accuracy figures mean something only where the topology is right
    assert right >= 0.5 * len(runs), f"{right} of {len(runs)} runs with the right topology"
    return cells


def _mean(recs: list[dict], key: str, field: str) -> float:
    return float(np.mean([x[key][field] for x in recs]))


def _miss(value, figure):
    return pytest.param(
        value,
        marks=pytest.mark.xfail(strict=True, raises=AssertionError, reason=f"{figure}; issue 12"),
    )


@pytest.mark.parametrize(
    "noise",
    [
        0.5,
        _miss(1, "on / off 0.595"),
        _miss(2, "on / off 0.684"),
        # right on 29a0d71 (0.467): the unrefined small-section fits came nearer the
        # truth (0.767 -> 0.689) than the refined ones did (0.358 -> 0.354)
        _miss(3, "on / off 0.514"),
        _miss(4, "on / off 0.556"),
        _miss(6, "on / off 0.629"),
    ],
)
def test_refined_mean_distance_at_most_half_the_unrefined(noise):
    recs = [x for v in _cells(noise).values() for x in v]
    ratio = _mean(recs, "on", "mean") / _mean(recs, "off", "mean")
    assert ratio <= A.RATIO_GOAL, f"on / off = {ratio:.3f}"


@pytest.mark.parametrize(
    "noise",
    [
        0.5,
        1,
        2,
        3,
        4,
        6,
    ],
)
def test_refined_never_worse_than_unrefined(noise):
    worse = {
        key: (round(_mean(v, "off", "mean"), 3), round(_mean(v, "on", "mean"), 3))
        for key, v in _cells(noise).items()
        if _mean(v, "on", "mean") > _mean(v, "off", "mean")
    }
    assert not worse, f"mean distance off -> on: {worse}"


@pytest.mark.parametrize(
    "noise",
    [
        0.5,
        _miss(1, "circle r = 10 -2.13 %"),
        _miss(2, "circle r = 10 +3.94 %, blob r = 10 -1.74 %"),
        _miss(3, "circle r = 30 -1.37 %"),
    ],
)
def test_closed_contour_area_within_one_percent(noise):
    cells = _cells(noise, A.CLOSED_SHAPES)
    err = {key: _mean(v, "on", "area") - 1.0 for key, v in cells.items()}
    assert all(key[1] >= A.AREA_RADIUS_MIN for key in err)
    bad = {key: f"{100 * e:+.2f} %" for key, e in err.items() if abs(e) > A.AREA_GOAL}
    assert not bad, f"area output/true - 1: {bad}"


@pytest.mark.parametrize(
    "noise",
    [
        0.5,
        1,
        _miss(2, "ellipse r = 10: 0.429"),
        3,
        4,
        _miss(6, "circle r = 10: 0.437 (0.466 on 29a0d71, mean distance 2.18 then, 1.58 now)"),
    ],
)
def test_half_the_sample_inside_each_closed_contour(noise):
    lo, hi = A.INSIDE_GOAL
    got = {key: _mean(v, "on", "inside") for key, v in _cells(noise, A.CLOSED_SHAPES).items()}
    bad = {key: round(f, 3) for key, f in got.items() if not lo <= f <= hi}
    assert not bad, f"inside fraction: {bad}"


# ---------------------------------------------------------------- the hand stack


@pytest.fixture(scope="module")
def hand_run(tmp_path_factory):
    """The committed hand stack through run_stack (refinement on, the default)."""
    import trimesh

    from ellipca_cli.pipeline import run_stack

    src = ROOT / "sample_data" / "hand"
    out = tmp_path_factory.mktemp("accuracy") / "hand"
    res = run_stack(src, out, workers=2, topology_params=TopologyParams())
    assert res.exit_code == 0
    man = json.loads((src / "manifest.json").read_text())
    return {
        "outcome": res,
        "manifest": man,
        "mesh": trimesh.load(out / "mesh.stl", force="mesh"),
        "truth": trimesh.load(src / "truth" / "mesh.ply", force="mesh"),
        "slab": (float(man["z"][0]), float(man["z"][-1])),
    }


@pytest.fixture(scope="module")
def hand_mesh(hand_run):
    return hand_run["mesh"], hand_run["truth"], hand_run["slab"]


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="whole hand mesh -1.002 % (unrefined -2.26 %; the part between the end slices "
    "is within 1 %: the deficit is beyond them, where the true mesh reaches 1.08 spacings "
    "past the wrist's end slice and a cap rises half a spacing); issue 12",
)
def test_hand_mesh_volume_within_one_percent(hand_mesh):
    # the reading: the whole mesh against the whole true mesh
    mesh, truth, _ = hand_mesh
    err = mesh.volume / truth.volume - 1.0
    assert abs(err) <= A.VOLUME_GOAL, f"{100 * err:+.2f} %"


@pytest.mark.slow
def test_hand_mesh_volume_between_the_end_slices_within_one_percent(hand_mesh):
    # the part of the mesh the slices sample: both meshes clipped to the end slices' slab
    mesh, truth, (z0, z1) = hand_mesh
    err = A.slab_volume(mesh, z0, z1) / A.slab_volume(truth, z0, z1) - 1.0
    assert abs(err) <= A.VOLUME_GOAL, f"{100 * err:+.2f} %"


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="hand_014 0.571, hand_016 0.558 (over 0.55: the finger contours of these "
    "slices now sit a little outside); issue 12",
)
def test_every_hand_slice_holds_half_its_points(hand_run):
    # the finger measure, per slice: of each true contour's own points (those
    # nearest to it), the fraction inside the contour matched to it, averaged over the slice
    from ellipca_cli.io import read_contours_csv, read_slice

    src = ROOT / "sample_data" / "hand"
    man, res = hand_run["manifest"], hand_run["outcome"]
    lo, hi = A.INSIDE_GOAL
    bad = {}
    for k, f in enumerate(man["files"]):
        truth, _ = read_contours_csv(src / "truth" / f.replace(".xyz", ".csv"))
        j = int(np.argmin(np.abs(res.z - man["z"][k])))
        ms = A.contour_matches(res.contours[j], truth, read_slice(src / f).points)
        assert all(m["matched"] for m in ms), f
        frac = float(np.mean([m["inside"] for m in ms]))
        if not lo <= frac <= hi:
            bad[f] = round(frac, 3)
    assert not bad, f"inside fraction: {bad}"


def test_slab_volume_is_the_volume_between_the_planes():
    import trimesh

    box = trimesh.creation.box(extents=(2.0, 3.0, 10.0))  # z from -5 to 5
    assert A.slab_volume(box, -1.0, 2.0) == pytest.approx(2.0 * 3.0 * 3.0, rel=1e-9)
    assert A.slab_volume(box, -9.0, 9.0) == pytest.approx(box.volume, rel=1e-9)


# ---------------------------------------------------------------- the unit circle


@pytest.mark.parametrize(
    "half_width",
    [
        # a band 0.5 wide: "noise of 0.5 across it", the wording (met, 0.03, by the
        # small-section fit, with or without refinement; the "today 0.11" is the
        # ±0.5 reading's figure)
        0.25,
        _miss(
            0.5,
            "mean radial error 0.057 (even), 0.053 (random) (0.072, 0.077 unrefined): the "
            "section fitted whole, refitted as a circle (Fourier order 1), its centre "
            "and radius off by what 100 points at ±0.5 leave (σ/√N ≈ 0.03 each): the "
            "geometric least-squares circle of the same samples (scipy least_squares on "
            "the radial residuals) is off by 0.055 (even), 0.053 (random) on these seeds",
        ),
    ],
)
@pytest.mark.parametrize("sampling", A.SAMPLINGS)
def test_unit_circle_mean_radial_error(half_width, sampling):
    errs = [A.unit_circle_errors(half_width, sampling, seed) for seed in range(4)]
    got = [e["on"] for e in errs if e is not None]
    assert len(got) >= 3, f"{len(got)} of 4 seeds give one closed contour"
    assert np.mean(got) <= A.CIRCLE_GOAL, f"mean radial error {np.mean(got):.3f}"


# ---------------------------------------------------------------- the 1-manifold property


def _star(r0, centre, harmonics, n):
    """A smooth star-shaped closed curve r(θ) = r0 (1 + Σ a_k cos(kθ + φ_k)), CCW."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rr = np.ones(n)
    for k, a, phi in harmonics:
        rr += a * np.cos(k * t + phi)
    return np.asarray(centre) + r0 * rr[:, None] * np.column_stack([np.cos(t), np.sin(t)])


def _noisy(ring, rng, noise, spacing=1.0):
    """Points at random arc positions along a closed polyline, ±noise across it."""
    from ellipca_cli.synth import sample_random_positions

    return sample_random_positions([(ring, True)], spacing=spacing, half_width=noise, rng=rng)


harmonic = st.tuples(
    st.integers(2, 5), st.floats(-0.08, 0.08), st.floats(0.0, 2 * np.pi, allow_nan=False)
)


@st.composite
def scenes(draw):
    """Contours as a tracer leaves them (shrunk inside the band) and the sample around them.

    One smooth closed curve, a nested pair (a hole inside an outline), or two curves side
    by side a fraction of the noise band apart; random noise and a random inward bias.
    """
    kind = draw(st.sampled_from(["single", "nested", "touching"]))
    noise = draw(st.floats(0.2, 2.0))
    band = max(2.0 * noise, 1.0)
    radius = max(3.5 * noise, 2.0)
    bias = draw(st.floats(-0.3, 0.5)) * band  # < 0: outside the curve, towards the other
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    r0 = draw(st.floats(12.0, 40.0))
    hs = draw(st.lists(harmonic, min_size=1, max_size=3))
    outer = _star(r0, (0.0, 0.0), hs, 2000)
    rings = [outer]
    if kind == "nested":
        gap = draw(st.floats(0.3, 2.0)) * band
        inner = shapely.Polygon(outer).buffer(-(gap + 2 * noise), join_style="round")
        if inner.geom_type != "Polygon" or inner.area < 50:
            inner = None
        else:
            rings.append(np.asarray(inner.exterior.coords)[:-1])
    elif kind == "touching":
        gap = draw(st.floats(0.02, 1.0)) * band
        other = _star(draw(st.floats(12.0, 40.0)), (0.0, 0.0), hs[::-1], 2000)
        a, b = shapely.Polygon(outer), shapely.Polygon(other)
        dx = a.bounds[2] - b.bounds[0] + gap
        for _ in range(3):  # slide the second along x until the gap is about `gap`
            moved = shapely.affinity.translate(b, dx)
            dx -= a.distance(moved) - gap
        rings.append(np.asarray(shapely.affinity.translate(b, dx).exterior.coords)[:-1])
    pts = np.vstack([_noisy(r, rng, noise) for r in rings])
    contours = []
    for k, ring in enumerate(rings):
        # the traced contour: the true one moved towards its centre of curvature by the
        # bias (a hole's too), about R/2 between vertices (the tracer's step)
        poly = shapely.Polygon(ring)
        shrunk = poly.buffer(-bias)
        if shrunk.geom_type != "Polygon" or shrunk.is_empty:
            shrunk = poly
        q = np.asarray(shrunk.exterior.segmentize(radius / 2).coords)[:-1]
        q = shapely.simplify(shapely.LinearRing(q), 0.01 * radius).coords[:-1]
        q = np.asarray(q)
        depth = 1 if (kind == "nested" and k == 1) else 0
        if (signed_area(q) > 0) == bool(depth):  # outlines counter-clockwise, holes not
            q = q[::-1]
        contours.append(Contour(q, True, depth, 0 if depth else None))
    return contours, pts, radius, band


def _valid_scene(contours):
    rings = [shapely.LinearRing(c.points) for c in contours]
    return all(r.is_simple for r in rings) and not any(
        rings[i].intersects(rings[j]) for i in range(len(rings)) for j in range(i)
    )


@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(scenes())
def test_refinement_never_breaks_the_one_manifold(scene):
    contours, pts, radius, band = scene
    assume(_valid_scene(contours))
    res = refine_contours(contours, pts, radius=radius, band=band)
    out = res.contours
    event(f"{len(contours)} contour(s)")
    event("vertices moved" if res.moved else "nothing moved")
    event("a refined contour was refused" if res.kept else "every refined contour kept")
    assert len(out) == len(contours)
    assert [c.closed for c in out] == [True] * len(contours)
    rings = [shapely.LinearRing(c.points) for c in out]
    for k, (c, r) in enumerate(zip(out, rings, strict=True)):
        assert len(c.points) >= 3 and r.is_valid and r.is_simple, f"contour {k} not simple"
        assert np.sign(signed_area(c.points)) == np.sign(signed_area(contours[k].points)), (
            f"contour {k} changed orientation"
        )
    for i in range(len(rings)):
        for j in range(i):
            assert not rings[i].intersects(rings[j]), f"contours {j} and {i} touch or cross"
    # a nested pair stays nested
    for k, c in enumerate(contours):
        if c.depth == 1:
            assert shapely.Polygon(out[0].points).contains(shapely.Polygon(out[k].points))

"""Issue 11: one named regression test per failure class of real sampling.

Every sample is drawn as real data is, at independent random arc positions
(:func:`ellipca_cli.synth.sample_random_positions`), so gaps of several spacings occur
and the density is never even; every shape is rotated and moved far from the origin.
A slice is judged by the issue's rule (``bench/real_sampling.score``): exactly one
closed contour per true loop of area ≥ (10 spacings)², matched one to one with area
IoU ≥ 0.9, no other large contour and no open curve. Each slice is reconstructed as a
slice of a stack of closed sections (``closed=True``).

Each test failed on the code before the robustness work (426bbd9). A parameter that
today's code still gets wrong is marked ``xfail(strict=True)`` with the measured figure:
the bound states the requirement and is never loosened to pass.
"""

import functools
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from ellipca_cli.geometry import filled
from ellipca_cli.params import TopologyParams
from ellipca_cli.reconstruction import reconstruct, reconstruct_slice
from ellipca_cli.synth import sample_random_positions

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

import corpus as C
import real_sampling as RS

# 426bbd9 had neither a closure stage nor TopologyParams.closed; these tests may be run
# against it (to check that they fail there), so they ask for closure only where it exists
_CLOSED = "closed" in {f.name for f in fields(TopologyParams)}

SEEDS = range(5)
_HEAD = "70dff52"  # today's code when the figures of the xfail marks were measured


def _miss(figure, head=_HEAD):
    return f"measured on {head}: {figure} (issue 11)"


def _reconstruct(points):
    cs = reconstruct(points, closed=True) if _CLOSED else reconstruct(points)
    return [(c.points, c.closed) for c in cs]


def _placement(rng):
    """Random rotation and a far offset: results must depend on neither."""
    ang = rng.uniform(0.0, 2.0 * np.pi)
    c, s = np.cos(ang), np.sin(ang)
    rot = np.array([[c, s], [-s, c]])
    off = rng.uniform(-500.0, 500.0, 2)
    return lambda p: np.asarray(p, dtype=np.float64) @ rot + off


def _slice(curves, seed, half_width, *, spacing=1.0, density=None, model="uniform"):
    """(case, placed curves, placement): the curves sampled at random positions."""
    rng = np.random.default_rng([11, seed])
    place = _placement(rng)
    curves = [place(c) for c in curves]
    pts = sample_random_positions(
        [(c, True) for c in curves],
        spacing=spacing,
        density=density,
        half_width=half_width,
        noise_model=model,
        rng=rng,
    )
    case = C._case(pts, C.even_odd_rings(curves), half_width, "robustness", seed, 0, {})
    return case, curves, place


def _assert_right(curves, case, what):
    s = RS.score(curves, case)
    assert s.right, f"{what}: {s.reason}"


def _ellipse(a, b, n=2000):
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.column_stack([a * np.cos(t), b * np.sin(t)])


def _blob(r0, n=2000):
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    r = r0 * (1.0 + 0.06 * np.cos(2 * t + 0.4) + 0.03 * np.cos(3 * t + 2.0))
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


def _polygon(coords):
    return C._poly(coords)


def _params(cases, xfail):
    """Pytest params, marked xfail(strict) where ``xfail`` records a measured miss."""
    out = []
    for c in cases:
        key = c if isinstance(c, tuple) else (c,)
        marks = (
            [pytest.mark.xfail(strict=True, raises=AssertionError, reason=xfail[key])]
            if key in xfail
            else []
        )
        out.append(pytest.param(*key, marks=marks, id="-".join(map(str, key))))
    return out


# ---------------------------------------------------------------- gaps

GAP_SHAPES = {"ellipse": (_ellipse(30, 18), 0.5), "blob": (_blob(25), 0.5)}
GAP_SHAPES["circle"] = (_ellipse(15, 15), 0.4)
GAP_SPACINGS = 6.0  # each occlusion: 6 mean spacings without a point
GAP_XFAIL: dict = {}


@pytest.mark.parametrize(
    ("shape", "seed"), _params([(s, k) for s in GAP_SHAPES for k in SEEDS], GAP_XFAIL)
)
def test_gaps_of_several_spacings_are_crossed(shape, seed):
    # random positions leave gaps of ~ln N spacings; two occlusions of 6 spacings more
    curve, a = GAP_SHAPES[shape]
    rng = np.random.default_rng([110, seed])
    f = GAP_SPACINGS / C._perimeter([curve])
    s0 = rng.uniform(0.0, 0.45 - f)
    s1 = s0 + rng.uniform(0.5, 0.55)
    density = [(s0, s0 + f, 1e-9), (s1, s1 + f, 1e-9)]
    case, _, _ = _slice([curve], seed, a, density=density)
    _assert_right(_reconstruct(case.points), case, f"{shape} with two gaps, seed {seed}")


# ---------------------------------------------------------------- corners

CORNER_HW = 0.5  # noise half-width, in mean spacings
_T15 = np.tan(np.radians(15.0))
CORNER_SHAPES = {
    "triangle_30": _polygon([(0, 0), (60 * _T15, -60), (-60 * _T15, -60)]),  # 30°, 75°, 75°
    "square_90": _polygon([(0, 0), (40, 0), (40, 40), (0, 40)]),
    "hexagon_120": _polygon(
        30 * np.column_stack([np.cos(np.arange(6) * np.pi / 3), np.sin(np.arange(6) * np.pi / 3)])
    ),
    "dodecagon_150": _polygon(
        40 * np.column_stack([np.cos(np.arange(12) * np.pi / 6), np.sin(np.arange(12) * np.pi / 6)])
    ),
    # concave 90° (interior 270°) beside convex 90° ones
    "L_concave_90": _polygon([(0, 0), (40, 0), (40, 15), (15, 15), (15, 40), (0, 40)]),
    # convex tips of 53°, concave corners of 125° (interior 235°)
    "star_concave_125": _polygon(C._star(5, 0.5, 40.0)),
    # a V notch 30° wide (interior 330°) in the top of a square
    "notch_concave_30": _polygon(
        [(0, 0), (50, 0), (50, 50), (25 + 20 * _T15, 50), (25, 30), (25 - 20 * _T15, 50), (0, 50)]
    ),
}


def _corners(p):
    """(vertex, interior angle in degrees) of a counter-clockwise polygon's sharp corners."""
    a = np.roll(p, 1, axis=0) - p
    b = np.roll(p, -1, axis=0) - p
    cross = b[:, 0] * a[:, 1] - b[:, 1] * a[:, 0]
    ang = np.degrees(np.arctan2(cross, (a * b).sum(axis=1))) % 360
    sharp = (np.abs(ang - 180) >= 30 - 1e-6) & (np.abs(ang - 180) <= 150 + 1e-6)
    return [(p[k], float(ang[k])) for k in np.flatnonzero(sharp)]


@functools.cache
def _corner_slice(shape, seed):
    case, curves, _ = _slice([CORNER_SHAPES[shape]], seed, CORNER_HW)
    return case, curves[0], _reconstruct(case.points)


CORNER_CASES = [(s, k) for s in CORNER_SHAPES for k in SEEDS]
CORNER_XFAIL: dict = {}
# worst distance from a true corner to the nearest contour vertex, seeds 0–4 (noise hw)
_CORNER_WORST = {  # measured with the corner sharpening (topology/corners.py)
    "triangle_30": (0.7, 0.6, 5.0, 1.5, 0.9),
    "square_90": (1.1, 0.9, 0.8, 0.7, 0.9),
    "hexagon_120": (0.8, 1.0, 0.8, 4.4, 0.9),
    "dodecagon_150": (8.4, 7.7, 4.2, 5.0, 4.6),
    "L_concave_90": (1.9, 5.9, 3.2, 3.6, 4.2),
    "star_concave_125": (1.6, 0.8, 1.0, 1.2, 0.9),  # seed 1: 1.4 before the tee commit
    "notch_concave_30": (3.2, 3.4, 35.0, 3.9, 2.9),
}
CORNER_VERTEX_XFAIL = {
    (shape, k): _miss(f"a corner's nearest vertex {w} noise half-widths away", "the corner commit")
    for shape, worst in _CORNER_WORST.items()
    for k, w in enumerate(worst)
    if w > 1.0
}
# went beyond the noise when a support across a gap stopped growing past what the points
# beyond need (the gap-support commit; measured there)
CORNER_VERTEX_XFAIL.update(
    {
        (shape, k): _miss(
            f"a corner's nearest vertex {w} noise half-widths away (was within)",
            "the gap-support commit",
        )
        for shape, k, w in [
            ("triangle_30", 0, 1.03),
            ("hexagon_120", 0, 1.17),
            ("star_concave_125", 2, 1.25),
        ]
    }
)


@pytest.mark.parametrize(("shape", "seed"), _params(CORNER_CASES, CORNER_XFAIL))
def test_sharp_corners_give_one_closed_contour(shape, seed):
    case, _, curves = _corner_slice(shape, seed)
    _assert_right(curves, case, f"{shape}, seed {seed}")


@pytest.mark.parametrize(("shape", "seed"), _params(CORNER_CASES, CORNER_VERTEX_XFAIL))
def test_corner_vertex_lands_within_the_noise_of_the_true_corner(shape, seed):
    _, truth, curves = _corner_slice(shape, seed)
    verts = np.vstack([p for p, c in curves if c]) if any(c for _, c in curves) else None
    assert verts is not None, f"{shape}, seed {seed}: no closed contour"
    far = []
    for q, ang in _corners(truth):
        d = float(np.hypot(*(verts - q).T).min())
        if d > CORNER_HW:
            far.append(f"{ang:.0f}°: {d / CORNER_HW:.1f} hw")
    assert not far, f"{shape}, seed {seed}: nearest vertex beyond the noise at " + ", ".join(far)


# ---------------------------------------------------------------- density jumps

DENSITY_XFAIL: dict = {}


@pytest.mark.parametrize(
    ("ratio", "seed"), _params([(r, k) for r in (3, 10) for k in SEEDS], DENSITY_XFAIL)
)
def test_density_jump_is_followed(ratio, seed):
    # a dense band (spacing 1 / ratio) over 30 % of the curve beside sparse stretches
    # (spacing 1), as where a scanned surface runs nearly parallel to the slicing plane
    w = 0.3
    f0 = np.random.default_rng([120, seed]).uniform(0.0, 1.0 - w)
    case, _, _ = _slice(
        [_ellipse(35, 22)],
        seed,
        0.5,
        spacing=1.0 / ((1 - w) + ratio * w),
        density=[(f0, f0 + w, float(ratio))],
    )
    _assert_right(_reconstruct(case.points), case, f"{ratio}:1 density jump, seed {seed}")


# ---------------------------------------------------------------- narrow slots

SLOT_HW = 0.5
# share of the slot's mid-line inside the contour (it spans the mouth), seeds 0–3
# (measured on the tee commit; None: passes)
_SLOT_INSIDE = {2: (2, 14, 38, 98), 3: (None, 28, 16, None), 4: (None, None, None, 90)}
SLOT_XFAIL = {
    (w, k): _miss(f"mid-line {f} % inside the contour", "the tee commit")
    for w, inside in _SLOT_INSIDE.items()
    for k, f in enumerate(inside)
    if f is not None
}


@pytest.mark.parametrize(
    ("width", "seed"), _params([(w, k) for w in (2, 3, 4) for k in SEEDS[:4]], SLOT_XFAIL)
)
def test_narrow_slot_walls_stay_separate(width, seed):
    # a slot `width` noise-band widths (2 hw) wide, 28 deep, in a 40 × 40 plate: the walls'
    # bands do not overlap, so the contour must run down one wall and up the other
    gap = width * 2 * SLOT_HW
    body = shapely.box(0, 0, 40, 40).difference(shapely.box(20 - gap / 2, 12, 20 + gap / 2, 41))
    case, _, place = _slice([_polygon(body)], seed, SLOT_HW)
    curves = _reconstruct(case.points)
    _assert_right(curves, case, f"slot {width} bands wide, seed {seed}")
    # the slot's mid-line, from the mouth to one slot width above the bottom, lies
    # outside the reconstructed material (the two walls were not merged into one trace)
    mid = place(np.column_stack([np.full(50, 20.0), np.linspace(12 + gap, 40, 50)]))
    material = shapely.union_all([filled(p) for p, c in curves if c])
    inside = shapely.contains_xy(material, mid[:, 0], mid[:, 1])
    assert not inside.any(), (
        f"slot {width} bands wide, seed {seed}: mid-line {inside.mean():.0%} inside"
    )


MOUTH_XFAIL = {
    (31344, 2): _miss(
        "right on the mouth-wall commit, wrong again (best IoU 0.69) on its fix: the "
        "hole's bare stretch lies outside the lines of the traced walls",
        "f706fa5",
    )
}


@pytest.mark.parametrize(
    ("seed", "index"),
    _params([(31339, 2), (31344, 2), (31354, 2), (555006, 1)], MOUTH_XFAIL),
)
def test_a_slot_mouth_narrower_than_two_spacings_opens(seed, index):
    # bench/corpus.py's split rings and combs with slots 2.3-4.6 wide (seeds the mouth-wall
    # commit looked at, each wrong before it): the mouth is bare for less than two
    # spacings, but the contour on one side turns back there up the slot's walls
    case = C.slots(seed)[index]
    assert case.meta["shape"] in ("split_ring", "comb")
    _assert_right(_reconstruct(case.points), case, f"{case.meta['shape']}, seed {seed}")


# ---------------------------------------------------------------- tight loops

LOOP_HW = 4.0  # 4 δn: noise half-width 4 mean spacings
_T = np.linspace(0.0, 2.0 * np.pi, 4000, endpoint=False)
_R = 35 + 70 * np.cos(_T)
LIMACON = np.column_stack([_R * np.cos(_T), _R * np.sin(_T)])  # the suite's limaçon
_Z = 50 * (np.exp(1j * _T) + 0.75 * np.exp(-2j * _T))
THREE_CROSSINGS = np.column_stack([_Z.real, _Z.imag])  # three loops, three self-crossings
LIMACON_XFAIL = {
    (k,): _miss(f"inner loop's best IoU {iou}")
    for k, iou in enumerate((0.74, 0.61, 0.56, 0.48, "0.00 and 1 open curve"))
}
THREE_XFAIL = {
    (k,): _miss(f"4 loops unmatched, {what}")
    for k, what in enumerate(
        (
            "best IoU 0.55",
            "best IoU 0.63",
            "best IoU 0.13 and 1 open curve",
            "no closed contour and 1 open curve",
            "best IoU 0.18 and 1 open curve",
        )
    )
}


@pytest.mark.parametrize("seed", _params(list(SEEDS), LIMACON_XFAIL))
def test_limacon_inner_loop_is_kept_at_4dn(seed):
    case, _, _ = _slice([LIMACON], seed, LOOP_HW)
    _assert_right(_reconstruct(case.points), case, f"limaçon at 4δn, seed {seed}")


@pytest.mark.parametrize("seed", _params(list(SEEDS), THREE_XFAIL))
def test_three_crossing_curve_is_kept_at_4dn(seed):
    case, _, _ = _slice([THREE_CROSSINGS], seed, LOOP_HW)
    _assert_right(_reconstruct(case.points), case, f"three-crossing curve at 4δn, seed {seed}")


THREE_1DN_XFAIL = {
    (3,): _miss("3 loops unmatched, best IoU 0.41 (a crossing traced as a zig-zag)", "abf506e"),
}


@pytest.mark.parametrize("seed", _params(list(SEEDS), THREE_1DN_XFAIL))
def test_three_crossing_curve_is_split_at_its_shallow_crossings_at_1dn(seed):
    # the crossings of THREE_CROSSINGS are shallow (about 30°): the bands overlap for a
    # support, and the tracer may leave a crossing on the other strand, tracing the curve
    # as one ring pinched at it (topology/pinches.py splits such a pinch). Seed 0 failed
    # so before the pinches were split: 3 loops unmatched, best IoU 0.41; seed 4 (2 loops
    # unmatched, best IoU 0.57) until a pinch's branches were read along the polyline
    case, _, _ = _slice([THREE_CROSSINGS], seed, 1.0)
    _assert_right(_reconstruct(case.points), case, f"three-crossing curve at 1δn, seed {seed}")


@pytest.mark.parametrize("seed", [31342, 555006])
def test_a_shallow_crossing_passed_by_switching_strands_is_split(seed):
    # bench/corpus.py's three-loop curve at 3-4 dn (seeds the pinch commit looked at): a
    # crossing of about 25° traced by switching strands leaves one ring round a petal
    # and the middle; the bands overlap along b / sin(θ/2) either side of the crossing,
    # and the passes' closest approach lay 6 from where the strands meet, past the
    # support the pinch's safety net allowed
    case = C.tight_loops(seed)[1]
    assert case.meta["shape"] == "three_loops"
    _assert_right(_reconstruct(case.points), case, f"three loops, seed {seed}")


@pytest.mark.parametrize("seed", [31341, 31356])
def test_two_small_circles_a_support_apart_are_each_fitted(seed):
    # bench/corpus.py's two small circles (radius 6-10, 3-6 apart) at 1.1-1.2 noise: a
    # support apart, so no isolated cluster; traced, each cut its bends (best IoU 0.87,
    # 0.77 before the ring refit)
    case = C.tight_loops(seed)[2]
    assert case.meta["shape"] == "two_small_circles"
    _assert_right(_reconstruct(case.points), case, f"two small circles, seed {seed}")


# ---------------------------------------------------------------- tiny sections

TINY_XFAIL = {
    (1, 3): _miss("beside a curve, IoU 0.79"),
    (2, 2): _miss("beside a curve, 2 loops unmatched, best IoU 0.84"),
    (4, 0): _miss("circle, IoU 0.87"),
    (4, 1): _miss("ellipse, IoU 0.75"),
}


@pytest.mark.parametrize(
    ("seed", "index"), _params([(k, i) for k in SEEDS for i in range(4)], TINY_XFAIL)
)
def test_tiny_sections_get_a_small_closed_contour(seed, index):
    # bench/corpus.py's tiny family: 20–48 points on a loop of radius 2–5, alone (noise
    # a tenth to a quarter of its radius) or two beside a normal curve; every loop counts
    case = C.tiny(seed)[index]
    _assert_right(_reconstruct(case.points), case, f"tiny {case.meta['shape']}, seed {seed}")


@functools.cache
def _ant_vertex_slabs():
    """pyvista's ant.ply, its 486 vertices cut as ``ellipca slice --axis x --count 20``."""
    import pyvista.examples

    from ellipca_cli.slicing import SliceParams, slice_cloud

    cloud = np.asarray(pyvista.read(pyvista.examples.antfile).points, dtype=np.float64)
    return [s[:, :2] for s in slice_cloud(lambda: [cloud], SliceParams(axis="x", count=20)).slabs]


LEGS_XFAIL = {
    (5,): _miss(
        "the middle leg's fourth vertex, 1.2 from the other three (3.6 median neighbour "
        "distances), is left out of its loop: 1.06 from it",
        "7846bd1",
    )
}


@pytest.mark.parametrize("slab", _params([0, 5], LEGS_XFAIL))
def test_legs_of_a_few_vertices_each_get_a_loop_each(slab):
    # the slab holds three legs, each as 3-5 vertices about 6 apart: too sparse for any
    # support, nothing closes, and the slice must not be lost (it failed `ellipca run`)
    pts = _ant_vertex_slabs()[slab]
    res = reconstruct_slice(pts, topology_params=TopologyParams(closed=True))
    loops = [filled(c.points) for c in res.contours if c.closed]
    assert len(loops) == 3 and len(res.contours) == 3
    legs = [pts[pts[:, 1] > 2.5], pts[np.abs(pts[:, 1]) <= 2.5], pts[pts[:, 1] < -2.5]]
    # each leg's loop is the one nearest its points, a different loop for each leg
    mine = [min(loops, key=lambda g, q=leg: g.distance(shapely.MultiPoint(q))) for leg in legs]
    assert len({id(g) for g in mine}) == 3, "one loop per leg"
    for g, leg in zip(mine, legs, strict=True):
        assert float(shapely.distance(g.boundary, shapely.points(leg)).max()) <= 1.0


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="4 of 20 (slabs 3, 4 and 16: three legs of two vertices each; slab 15: five "
    "vertices, three legs of one or two, linked into one cluster; 14 of 20 before the sparse "
    "sections; issue 11)",
)
def test_no_slab_of_the_ant_vertices_is_without_a_closed_contour():
    failed = [
        k
        for k, pts in enumerate(_ant_vertex_slabs())
        if not any(
            c.closed
            for c in reconstruct_slice(pts, topology_params=TopologyParams(closed=True)).contours
        )
    ]
    assert not failed, f"{len(failed)} of 20 slabs without a closed contour: {failed}"


# ---------------------------------------------------------------- slabs of real meshes

MESH_STACKS = [
    ("nut", "nut", "surface"),  # pyvista's examples/nut.ply, random surface samples
    ("ant", "ant", "vertices"),  # pyvista's examples/ant.ply, its (subdivided) vertices
    ("cad", "L", "surface"),  # trimesh CAD solids: an extruded L ...
    ("cad", "slotted_plate", "surface"),  # ... and a plate with a slot and a slotted hole
    # the CAD plates' own vertices: near-duplicate clusters beside sparse straight edges
    # (the slice's R comes from the clusters; each end's support from its own steps)
    ("cad", "holes_plate", "vertices"),
    ("cad", "slotted_plate", "vertices"),
]
MESH_XFAIL = {
    ("ant", "ant", "vertices", 0): _miss(
        "4 of 10 slabs wrong (slabs 3, 5, 7, 11)", "the tee commit"
    ),
    ("ant", "ant", "vertices", 1): _miss(
        "5 of 10 slabs wrong (slabs 3, 7, 8, 10, 11)", "the tee commit"
    ),
    ("cad", "slotted_plate", "surface", 0): _miss("1 of 10 slabs wrong (slab 9)", "the tee commit"),
    ("cad", "slotted_plate", "surface", 1): _miss(
        "2 of 11 slabs wrong (slabs 0, 7)", "the tee commit"
    ),
}


@pytest.mark.parametrize(
    ("family", "source", "sampling", "seed"),
    _params([(*m, k) for m in MESH_STACKS for k in (0, 1)], MESH_XFAIL),
)
def test_every_slab_of_a_real_mesh_is_right(family, source, sampling, seed):
    # 12 slabs 1–2 spacings thick projected onto their mid-planes; truth: the mesh section
    cases = C.mesh_stack(family, source, sampling, "z", seed, slabs=12)
    assert len(cases) >= 8
    wrong = []
    for c in cases:
        s = RS.score(_reconstruct(c.points), c)
        if not s.right:
            wrong.append(f"slab {c.meta['slab']}: {s.reason}")
    assert not wrong, f"{len(wrong)} of {len(cases)} slabs wrong: " + "; ".join(wrong)


def test_a_loop_opened_by_a_second_trace_across_it_closes():
    # a slab of pyvista's frog heart label surface (random surface samples, cut along
    # x): the tracer closes the heart's loop, and a second trace down a wide fold of
    # its band crosses it; split with the loop at the crossings, it left one open
    # curve and no closed contour (the slice was lost)
    data = np.load(Path(__file__).parent / "data" / "frog_heart_x_slab.npz")
    truth = data["truth"]
    s = float(data["spacing"])
    case = C.Case(data["points"], [truth], s, 0.2, "frog", 0, 0, min_area=(C.BIG_LOOP * s) ** 2)
    _assert_right(_reconstruct(data["points"]), case, "frog heart slab")


def test_a_curve_that_nearly_comes_round_is_closed_by_force_and_reported():
    # a slab of pyvista's frog liver label surface (marching-cubes vertices, cut along
    # z): the trace of the section comes round, but its ends hook past each other in a
    # dense patch of vertices (the surface runs along the slab there), and no scale
    # closes it; the slice was lost (no closed contour). The last resort closes it as
    # the largest region it bounds with its chord, and says so
    from ellipca_cli import reconstruct_slice
    from ellipca_cli.params import TopologyParams

    data = np.load(Path(__file__).parent / "data" / "frog_liver_z_slab.npz")
    s = float(data["spacing"])
    case = C.Case(
        data["points"], [data["truth"]], s, 0.0, "frog", 0, 0, min_area=(C.BIG_LOOP * s) ** 2
    )
    res = reconstruct_slice(data["points"], topology_params=TopologyParams(closed=True))
    _assert_right([(c.points, c.closed) for c in res.contours], case, "frog liver slab")
    assert [u.forced for u in res.integration.unclosed] == [True]
    assert res.stats["forced_closed"] == 1


# ---------------------------------------------------------------- no slice lost

LOST_XFAIL: dict = {}


def _issue_circles():
    # the issue's stack: 300 points at random angles on a circle of radius 10, ±0.3
    for seed in range(100):
        case, _, _ = _slice([_ellipse(10, 10)], seed, 0.3, spacing=2 * np.pi * 10 / 300)
        yield f"circle {seed}", case


def _cad_slabs():
    for source in ("L", "U"):
        for seed in (0, 1):
            for c in C.mesh_stack("cad", source, "surface", "z", seed, slabs=12):
                yield f"{source} seed {seed} slab {c.meta['slab']}", c


@pytest.mark.parametrize("stack", _params(["issue_circles", "cad_slabs"], LOST_XFAIL))
def test_no_slice_lost_for_want_of_a_closure(stack):
    # a slice of a stack of closed sections must give closed contours and no open curve
    # (`ellipca run` fails a slice without a closed contour), and be right
    lost, wrong = [], []
    for name, case in {"issue_circles": _issue_circles, "cad_slabs": _cad_slabs}[stack]():
        curves = _reconstruct(case.points)
        if not any(c for _, c in curves) or not all(c for _, c in curves):
            lost.append(name)
        s = RS.score(curves, case)
        if not s.right:
            wrong.append(f"{name}: {s.reason}")
    assert not lost, f"{len(lost)} slices without a closed contour or with open curves: {lost}"
    assert not wrong, f"{len(wrong)} slices wrong: " + "; ".join(wrong)


@pytest.mark.parametrize("source", ["holes_plate", "slotted_plate"])
def test_a_cad_parts_vertices_cut_across_its_walls_still_close(source):
    # slabs across the plates (axis x) hold the hole walls' vertex rings as short rungs,
    # dozens of points each, 50:1 denser than the walls' own spacing: the slice's δ
    # comes from the rungs, and a trace at that δ follows each rung. Closed mode must
    # still close every curve (the coarser trace of Tuning.coarse_factors sees the wall)
    lost = []
    for c in C.mesh_stack("cad", source, "vertices", "x", 0, slabs=8):
        r = reconstruct_slice(c.points, topology_params=TopologyParams(closed=True))
        n_open = sum(not k.closed for k in r.contours)
        if n_open or not r.contours:
            lost.append(f"slab {c.meta['slab']}: {n_open} open")
    assert not lost, f"{len(lost)} slabs with no closed contour or an open curve: {lost}"


# ---------------------------------------------------------------- property

STAR_XFAIL = _miss(
    "33 of 200 random stars wrong in test_most_random_stars_with_corners_are_right (29 at IoU "
    "0.72–0.90, 4 with an open curve; noise mostly 0.6–1.0 of the bound, where a support of "
    "3.5 noise widths rounds the acute corners); falsifying example on 70dff52: a regular "
    "pentagon of radius 15, uniform noise 2.20, IoU 0.89",
    "the end-step commit",
)


def _feature_size(p):
    """Smallest feature of a polygon: its shortest edge and the closest non-adjacent edges."""
    n = len(p)
    edges = [shapely.LineString([p[k], p[(k + 1) % n]]) for k in range(n)]
    size = min(e.length for e in edges)
    for i in range(n):
        for j in range(i + 2, n):
            if (j + 1) % n != i:
                size = min(size, edges[i].distance(edges[j]))
    return size


@st.composite
def _stars(draw):
    n = draw(st.integers(5, 12))
    radii = draw(st.lists(st.floats(15.0, 45.0), min_size=n, max_size=n))
    jitter = draw(st.lists(st.floats(-0.3, 0.3), min_size=n, max_size=n))
    t = (np.arange(n) + np.array(jitter)) * 2 * np.pi / n
    poly = _polygon(np.column_stack([np.array(radii) * np.cos(t), np.array(radii) * np.sin(t)]))
    frac = draw(st.floats(0.05, 0.999))  # noise as a fraction of a quarter of the feature
    model = draw(st.sampled_from(["uniform", "gaussian"]))
    seed = draw(st.integers(0, 2**31 - 1))
    return poly, frac * _feature_size(poly) / 4, model, seed


@pytest.mark.xfail(STAR_XFAIL is not None, strict=True, reason=str(STAR_XFAIL))
@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(star=_stars())
def test_star_polygons_with_corners_give_one_closed_contour(star):
    poly, hw, model, seed = star
    case, _, _ = _slice([poly], seed, hw, model=model)
    _assert_right(_reconstruct(case.points), case, f"star, noise {hw:.2f}")


def _random_star(k):
    # the same draw as _stars, from a numpy seed
    rng = np.random.default_rng([2026, k])
    n = int(rng.integers(5, 13))
    radii, jit = rng.uniform(15, 45, n), rng.uniform(-0.3, 0.3, n)
    t = (np.arange(n) + jit) * 2 * np.pi / n
    poly = _polygon(np.column_stack([radii * np.cos(t), radii * np.sin(t)]))
    frac, model = rng.uniform(0.05, 0.999), ["uniform", "gaussian"][int(rng.integers(2))]
    return poly, frac * _feature_size(poly) / 4, model, int(rng.integers(0, 2**31 - 1))


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason=_miss(
        "178 of 200 right (89 %; all 22 misses are IoU 0.82-0.90: acute corners cut "
        "under noise up to a quarter of the feature, where R is a fifth of the polygon "
        "and the corner sharpening's sides of 1-5 R do not fit)",
        "7846bd1",
    ),
)
def test_most_random_stars_with_corners_are_right():
    # the property's rate: what a user needs of random star polygons with corners,
    # sampled at random positions with noise below a quarter of the smallest feature, is
    # the family's bar of issue 11: at least 95 % right
    right = 0
    for k in range(200):
        poly, hw, model, seed = _random_star(k)
        case, _, _ = _slice([poly], seed, hw, model=model)
        right += RS.score(_reconstruct(case.points), case).right
    assert right >= 190, f"{right} of 200 right"


# ---------------------------------------------------------------- input order


@pytest.mark.parametrize(
    ("family", "index"), [("corners", 0), ("slots", 0), ("tiny", 2), ("density10", 0)]
)
def test_the_reconstruction_does_not_depend_on_the_order_of_the_points(family, index):
    # the closure, the corners and the small sections see the points as given: a
    # shuffled file must give the same contours (the tracer sorts its own copy)
    case = next(c for c in C.FAMILIES[family](3, quick=True) if c.index == index)
    ref = reconstruct(case.points, closed=True)
    perm = np.random.default_rng(5).permutation(len(case.points))
    got = reconstruct(case.points[perm], closed=True)
    assert [(c.closed, len(c.points)) for c in got] == [(c.closed, len(c.points)) for c in ref]
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_allclose(a.points, b.points, rtol=0, atol=1e-9)


@pytest.mark.parametrize("stem", ["hand_015", "hand_016"])
def test_a_closed_slice_keeps_no_open_second_trace_of_its_loops(stem):
    # five nearly touching finger sections: a second trace across two of them was left
    # open beside the five closed contours (a 50-unit open curve, reported as unclosed)
    from ellipca_cli.io import read_slice

    sl = read_slice(Path(__file__).parent.parent / "sample_data" / "hand" / f"{stem}.xyz")
    cs = reconstruct(sl.points, closed=True)
    assert [c.closed for c in cs].count(False) == 0
    assert [c.closed for c in cs].count(True) == 5

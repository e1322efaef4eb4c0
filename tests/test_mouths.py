"""A slot traced across its mouth and closed off as a hole opens again (closed mode)."""

import numpy as np
import pytest
import shapely

from ellipca_cli.topology.mouths import open_mouths

T = np.linspace(0, 1, 81)[:, None]
SQUARE = np.array([[0.0, 0], [20, 0], [20, 20], [0, 20]])


def _edges(ring):
    return np.vstack(
        [ring[k] + T * (ring[(k + 1) % len(ring)] - ring[k]) for k in range(len(ring))]
    )


def _region(curves):
    geom = shapely.Polygon()
    for p, c in curves:
        assert c
        geom = shapely.symmetric_difference(geom, shapely.Polygon(p))
    return geom


def test_a_slot_closed_off_below_the_outline_opens_into_a_u():
    hole = np.array([[9.0, 8], [11, 8], [11, 18.5], [9, 18.5]])
    pts = _edges(SQUARE)
    pts = pts[~((pts[:, 1] == 20) & (pts[:, 0] > 8.5) & (pts[:, 0] < 11.5))]  # the mouth
    walls = [((9.0, 8), (9.0, 20)), ((11.0, 8), (11.0, 20)), ((9.0, 8), (11.0, 8))]
    pts = np.vstack([pts] + [np.add(a, T * np.subtract(b, a)) for a, b in walls])
    out, n = open_mouths([(SQUARE, True), (hole, True)], pts, radius=2.0, band=0.3, delta=0.25)
    assert n == 1 and len(out) == 1, "one U-shaped contour, no hole"
    reg = _region(out)
    assert not reg.contains(shapely.Point(10, 19.5)), "the mouth is open"
    assert reg.contains(shapely.Point(5, 19.5)) and reg.contains(shapely.Point(15, 19.5))
    assert abs(reg.area - (400 - 2 * 12)) <= 1.0, "the slot (2 × 12) is cut out, no more"


def test_two_rings_with_gaps_side_by_side_stay_apart():
    # an annulus whose outer and inner rings both have a gap of the sample at the same
    # place: the material between them holds no points, but it is material
    outer = SQUARE
    inner = np.array([[3.0, 3], [17, 3], [17, 17], [3, 17]])
    pts = np.vstack([_edges(outer), _edges(inner)])
    gap = (pts[:, 1] > 15) & (pts[:, 0] > 8) & (pts[:, 0] < 12)
    pts = pts[~gap]
    curves = [(outer, True), (inner, True)]
    out, n = open_mouths(curves, pts, radius=2.0, band=0.3, delta=0.25)
    assert n == 0 and out is curves


def test_contours_with_every_stretch_sampled_are_left_alone():
    inner = np.array([[9.0, 8], [11, 8], [11, 18.5], [9, 18.5]])
    pts = np.vstack([_edges(SQUARE), _edges(inner)])
    curves = [(SQUARE, True), (inner, True)]
    out, n = open_mouths(curves, pts, radius=2.0, band=0.3, delta=0.25)
    assert n == 0 and out is curves


def _random_boundary(geom, spacing, hw, rng):
    """Points at uniformly random positions along geom's boundary, jittered within hw."""
    line = geom.boundary
    s = np.sort(rng.uniform(0.0, line.length, int(line.length / spacing)))
    p = shapely.get_coordinates(shapely.line_interpolate_point(line, s))
    return p + rng.uniform(-hw, hw, p.shape)


def _circle(r, n=400):
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


def test_a_slot_reaching_a_hole_through_a_mouth_narrower_than_the_spacing_opens_into_it():
    # a split ring (annulus 10–20 cut through by a slot 1.6 wide): the outline ran in along
    # both walls and turned back just short of the hole, whose ring ran on across the
    # slot's mouth. Either mouth is bare for under 1 (two spacings, the ordinary
    # gap between points), but the outline turns back there, up the walls
    truth = shapely.Polygon(_circle(20.0), [_circle(10.0)]).difference(
        shapely.box(-0.8, 0.0, 0.8, 21.0)
    )
    rng = np.random.default_rng(7)
    pts = _random_boundary(truth, 0.6, 0.2, rng)
    arc = _circle(20.0, 800)
    arc = arc[(arc[:, 1] <= 0) | (np.abs(arc[:, 0]) > 0.8)]
    start = int(np.argmax((arc[:, 1] > 0) & (arc[:, 0] < 0)))  # the arc's end left of the slot
    arc = np.roll(arc, -start, axis=0)
    y0 = float(np.sqrt(400.0 - 0.64))
    walls = [[-0.8, y0], [-0.8, 10.6], [0.8, 10.6], [0.8, y0]]
    outline = np.vstack([arc[::-1], walls]) if arc[0, 0] > 0 else np.vstack([arc, walls[::-1]])
    outline = outline[::-1] if shapely.LinearRing(outline).is_ccw else outline
    assert shapely.Polygon(outline).is_valid
    curves = [(outline, True), (_circle(10.0, 200), True)]
    out, n = open_mouths(curves, pts, radius=3.0, band=0.5, delta=0.6)
    assert n >= 1 and len(out) == 1, "one C-shaped contour, no hole"
    reg = _region(out)
    assert not reg.contains(shapely.Point(0.0, 10.3)), "the slot runs into the hole"
    iou = reg.intersection(truth).area / reg.union(truth).area
    assert iou >= 0.97, f"IoU {iou:.3f} with the split ring"


def _tube(spacing, gap, rng):
    """A tube wall (rings of radius 10 and 8.8) sampled every ``spacing`` (give or take a
    third), with a gap ``gap`` long atop both rings."""
    pts = []
    for r in (10.0, 8.8):
        n = int(2.0 * np.pi * r / spacing)
        t = (np.arange(n) + rng.uniform(-0.3, 0.3, n)) * 2.0 * np.pi / n
        t = t[np.abs(np.angle(np.exp(1j * (t - np.pi / 2)))) * r > gap / 2]
        p = np.column_stack([r * np.cos(t), r * np.sin(t)])
        pts.append(p + rng.uniform(-0.2, 0.2, p.shape))
    return [(_circle(10.0), True), (_circle(8.8), True)], np.vstack(pts)


@pytest.mark.parametrize("seed", range(20))
def test_a_thin_wall_with_short_gaps_side_by_side_stays_whole(seed):
    # a tube wall 1.2 thick (over two bands) whose rings both have a gap of 0.9 at the
    # same place, bare for about 0.4 (under two spacings): neither ring turns back there
    # (with any short pair counted, 10 of these 20 seeds were cut)
    curves, pts = _tube(0.3, 0.9, np.random.default_rng([8, seed]))
    out, n = open_mouths(curves, pts, radius=3.0, band=0.5, delta=0.3)
    assert n == 0 and out is curves


@pytest.mark.xfail(
    strict=True,
    reason="measured on the mouth-wall commit: 1 or more strips cut. Gaps over two "
    "spacings long side by side on both sides of a wall 2.4 bands thick look like a "
    "mouth: both stretches bare, nothing between, and the short sides across the wall "
    "count as sampled, their ends lying on the sampled rings",
)
def test_a_thin_wall_with_long_gaps_side_by_side_stays_whole():
    curves, pts = _tube(0.3, 2.4, np.random.default_rng(8))
    out, n = open_mouths(curves, pts, radius=3.0, band=0.5, delta=0.3)
    assert n == 0 and out is curves


def test_a_bare_stretch_through_the_rings_first_vertex_counts():
    # the first test's square, its vertex list starting in the mouth: the mouth's bare
    # stretch runs through the ring's first vertex (it was dropped, so the slot stayed a
    # hole whichever way round the list started there)
    square = np.array([[10.0, 20], [0, 20], [0, 0], [20, 0], [20, 20]])
    hole = np.array([[9.0, 8], [11, 8], [11, 18.5], [9, 18.5]])
    pts = _edges(SQUARE)
    pts = pts[~((pts[:, 1] == 20) & (pts[:, 0] > 8.5) & (pts[:, 0] < 11.5))]
    walls = [((9.0, 8), (9.0, 20)), ((11.0, 8), (11.0, 20)), ((9.0, 8), (11.0, 8))]
    pts = np.vstack([pts] + [np.add(a, T * np.subtract(b, a)) for a, b in walls])
    out, n = open_mouths([(square, True), (hole, True)], pts, radius=2.0, band=0.3, delta=0.25)
    assert n == 1 and len(out) == 1


def test_a_cut_that_would_leave_no_material_is_refused():
    # a 4 x 4 square round a 2 x 2 hole, sampled at its corners only: every stretch is
    # bare, and the strips between them cover all the material (which raised, then
    # deleted the section)
    outer = np.array([[0.0, 0], [4, 0], [4, 4], [0, 4]])
    hole = np.array([[1.0, 1], [3, 1], [3, 3], [1, 3]])
    curves = [(outer, True), (hole, True)]
    out, n = open_mouths(curves, np.vstack([outer, hole]), radius=2.0, band=0.5, delta=0.5)
    assert n == 0 and out is curves


def _split_ring(rng, wall=None):
    """A split ring (annulus 10-20, slot 1.6 wide) at random positions, traced as the
    outline running in along the slot's walls and turning back just short of the hole
    (0.6 short; with ``wall``, the slot is blind and ends that far short of it, sampled),
    and the hole's ring running on across the slot's mouth."""
    top = 10.6 if wall is None else 10.0 + wall
    truth = shapely.Polygon(_circle(20.0), [_circle(10.0)]).difference(
        shapely.box(-0.8, 0.0 if wall is None else top, 0.8, 21.0)
    )
    pts = _random_boundary(truth, 0.6, 0.2, rng)
    arc = _circle(20.0, 800)
    arc = arc[(arc[:, 1] <= 0) | (np.abs(arc[:, 0]) > 0.8)]
    arc = np.roll(arc, -int(np.argmax((arc[:, 1] > 0) & (arc[:, 0] < 0))), axis=0)
    y0 = float(np.sqrt(400.0 - 0.64))
    outline = np.vstack([arc, [[0.8, y0], [0.8, top], [-0.8, top], [-0.8, y0]]])
    return [(outline, True), (_circle(10.0, 200), True)], pts, truth


def test_most_split_rings_open_into_their_hole():
    # 40 samples: the mouth's evidence is two short bare stretches and the outline
    # turning back there; a gap of the sample in either stretch's way hides it
    opened = sum(
        open_mouths(
            *_split_ring(np.random.default_rng([9, k]))[:2], radius=3.0, band=0.5, delta=0.6
        )[1]
        > 0
        for k in range(40)
    )
    assert opened >= 20, f"{opened} of 40 opened"


@pytest.mark.xfail(
    strict=True,
    reason="measured on the mouth-wall fix: cut in 2 and 2 of 40 samples (walls 1.5 and "
    "2.0). The blind slot's end and the hole's rim are sampled, but a gap of the sample "
    "in each, across from each other between the walls, reads as a mouth",
)
@pytest.mark.parametrize("wall", [1.5, 2.0])
def test_a_blind_slot_ending_three_bands_or_more_short_of_a_hole_stays_shut(wall):
    cut = sum(
        open_mouths(
            *_split_ring(np.random.default_rng([10, k]), wall)[:2], radius=3.0, band=0.5, delta=0.6
        )[1]
        > 0
        for k in range(40)
    )
    assert cut <= 1, f"{cut} of 40 cut"

"""Parameters (frozen dataclasses with documented defaults), option enums and strict mode.

Every tolerance is expressed in units of the estimated sampling interval δ (or of the
support radius, itself a multiple of δ), never as an absolute length, so results do not
depend on the units of the input.
"""

from __future__ import annotations

import contextlib
import enum
import os
from collections.abc import Iterator
from dataclasses import dataclass, field, fields, replace
from typing import Any

from .errors import InputError

__all__ = [
    "CapMode",
    "LoftMethod",
    "LoftParams",
    "MeshFormat",
    "NoiseModel",
    "PlotLevel",
    "RunConfig",
    "SplitMode",
    "TopologyParams",
    "TraceParams",
    "Tuning",
    "is_strict",
    "set_strict",
    "strict_scope",
]

_STRICT = False


def set_strict(flag: bool) -> None:
    """Turn the expensive invariant checks on or off (tests turn them on).

    Parameters
    ----------
    flag : bool

    Examples
    --------
    >>> set_strict(False); is_strict()
    False
    """
    global _STRICT
    _STRICT = bool(flag)


def is_strict() -> bool:
    """Whether strict invariant checking is on.

    Returns
    -------
    bool

    Examples
    --------
    >>> isinstance(is_strict(), bool)
    True
    """
    return _STRICT


@contextlib.contextmanager
def strict_scope(flag: bool) -> Iterator[None]:
    """Run a block with the invariant checks set to ``flag``, then restore them.

    A worker process (spawned, or on a Dask cluster) does not share the parent's
    strict flag: the pipeline carries it in :attr:`RunConfig.checks` and each job runs
    under this scope.

    Parameters
    ----------
    flag : bool

    Examples
    --------
    >>> before = is_strict()
    >>> with strict_scope(True):
    ...     is_strict()
    True
    >>> is_strict() == before
    True
    """
    global _STRICT
    old = _STRICT
    _STRICT = bool(flag)
    try:
        yield
    finally:
        _STRICT = old


class _ChoiceEnum(enum.StrEnum):
    """String enum whose parse error lists the valid choices."""

    @classmethod
    def parse(cls, value: Any, *, name: str = "value") -> _ChoiceEnum:
        """Return the member named ``value`` (case-insensitive).

        Raises
        ------
        InputError
            When ``value`` is not one of the choices; the message lists them.
        """
        if isinstance(value, cls):
            return value
        try:
            return cls(str(value).lower())
        except ValueError:
            choices = ", ".join(repr(m.value) for m in cls)
            raise InputError(f"{name} must be one of {choices}, got {value!r}") from None

    def __str__(self) -> str:
        return self.value


class SplitMode(_ChoiceEnum):
    """How a crossing's four half-branches are reconnected (paper, Fig. 4(d)).

    ``left``: keep every branch's direction (Seifert smoothing): a figure-eight becomes two
    loops. ``right``: reverse one branch: a figure-eight becomes one simple loop.
    ``auto``: per crossing, the reconnection that agrees best with the neighbouring slices
    of a stack; on a lone slice, the one with the smaller turning angle (the branches
    "bounce" off each other, which keeps nearly touching curves apart).
    """

    AUTO = "auto"
    LEFT = "left"
    RIGHT = "right"


class LoftMethod(_ChoiceEnum):
    """Surface construction between slices: contour tiling or shape-based interpolation."""

    TILE = "tile"
    SDF = "sdf"


class CapMode(_ChoiceEnum):
    """End caps: ``flat`` at the last slice, ``dome`` half a slice spacing beyond it."""

    DOME = "dome"
    FLAT = "flat"


class MeshFormat(_ChoiceEnum):
    """File format of the lofted mesh."""

    STL = "stl"
    PLY = "ply"
    OBJ = "obj"
    OFF = "off"
    GLB = "glb"


class PlotLevel(_ChoiceEnum):
    """What ``ellipca run --plots`` draws in a slice figure.

    ``basic``: the points, the contours by object, split crossings, axes and legend.
    ``full``: the same with the tracer's disk and ellipse supports as a thin overlay
    (the slower figure: the supports are kept and sent back from the workers).
    """

    BASIC = "basic"
    FULL = "full"


class NoiseModel(_ChoiceEnum):
    """Synthetic noise: see :func:`ellipca_cli.synth.sample_contours`."""

    GAUSSIAN = "gaussian"
    UNIFORM = "uniform"


def _check_positive(obj: Any, *names: str, allow_none: bool = True) -> None:
    for n in names:
        v = getattr(obj, n)
        if v is None and allow_none:
            continue
        if not (isinstance(v, int | float) and v > 0):
            raise InputError(f"{n} must be a positive number, got {v!r}")


@dataclass(frozen=True)
class Tuning:
    """Every heuristic constant of the tracer and the integration, named and documented.

    Lengths are in units of the local spacing along the curve (``sp``: tracked by the
    tracer from the supports it accepts, measured by the closure at each end from the
    points behind it), of the noise band, or of the support radius R (itself ≥ 5
    spacings and ≥ 3.5 noise half-widths); angles in degrees. None is set to make one
    shape pass: each says what it stands for. The tracer reads the first group, the
    integration the others; both parameter sets carry the same instance.

    Attributes
    ----------
    Tracer: local scale and gaps

    max_radius_factor : float
        The local support radius may grow to this many times the slice's R0, where the
        sample is sparser than the slice's typical spacing: samples that mix densities
        10:1 need a support about that much wider in the sparse stretch, and a mesh's
        vertices (dense round holes, bare straight edges) mix them 50:1 (64.0).
    gap_reach : float
        How far ahead (sp, plus one support) a trace looks for the sample to resume
        before calling a dead end: points at uniformly random positions leave gaps of
        about ln N spacings, ≈ 6 for 500 points (8.0).
    gap_cone_deg : float
        The resumed sample must lie within this angle of the tangent: a curve of
        curvature radius r bends by about g/(2r) over a gap g, 30° at g = r (30).
    gap_radius : float
        After a jump across a gap of g, the support radius is at least this many times
        g, so that the sparse stretch puts a few points in it (1.5).
    ellipse_max_gap : float
        A support (disk or ellipse) whose points leave an empty stretch longer than
        this (R) along its trend is not a clear tangent: it spans the mouth of a
        slot (1.0).
    band_gap : float
        Two bands in one support are parted by an empty stretch across the tangent
        wider than this many noise bands: the points of one band lie far closer
        together than that, and the walls of a slot 2–4 noise widths wide leave a
        band or more of empty space between them (1.0).
    band_seed_flank : float
        A seed on one of several parallel bands in its disk (the walls of a narrow
        slot): at most this fraction of its band's points may lie in the next band width
        on either side; a band of a clean wall has none there, a blob or a crossing
        about as many as in the band (0.15).
    band_seed_branch : float
        ... and no branch crosses it: points on both sides of it spanning more than
        this many bands across it (and less than R along it) are a crossing's other
        strand, whose own passes seed away from the crossing (2.0).
    turn_reach : float
        No jump when a few points lie within this many R of the end beside the trend
        (off the noise band, not behind): the curve turns there, it has no gap (1.5).

    Integration: tees, crossings and clean-up

    tee_reach : float
        A free end meets a curve in a tee when the curve lies within this many R ahead
        of it (the tracer's dead end is at most a support short of the edge) (1.5).
    tee_min_deg : float
        ... at more than this angle to the curve: a wall runs into the edge, not
        along it (45).
    tee_mouth : float
        Two tees at most this many R apart along the edge, with the edge bare between
        them, are the walls of a slot whose mouth the edge was traced across: a mouth
        wider than a support leaves the tracer's support empty there, and the tracer
        does not cross it (1.5).
    tee_back : float
        The ray from a free end looking for the edge it meets starts this many R
        behind the end: a trace may run a little past the edge before it stops (0.5).
    tee_own : float
        A free end's ray does not meet its own curve within this many R of the end
        along it (the curve's last stretch leads to the end) (2.0).
    tee_bare : float
        ... and bare: this share of the edge across the mouth (less a band at each
        end) lies farther than the noise from every point. Most, not all: one point
        of a wall's noise may stray into the mouth; a fully sampled edge at random
        positions (spacing δ) reads as bare there in about 3 of 20 samples (0.85).

    shallow_crossing_deg : float
        Branches crossing within this angle of parallel are two curves nearly
        touching, which the noise made cross: they bounce apart (30).
    pinch_gap : float
        Two passes of closed curves within this many noise bands of each other, far
        apart along the curve, are a pinch: where the tracer may have left a crossing
        on the other strand (1.5).
    pinch_window : (float, float)
        A pinch's four branches are fitted as lines from this far to that far along
        the curve, in R: the switched trace runs down the middle of both bands for
        about a support from the crossing. The strands' crossing point may lie from
        the first to the second of these from the pinch (b / sin(θ/2) between: where
        bands crossing at θ overlap), and the passes are cut back the first and its
        distance further (1, 3).
    pinch_residual : float
        ... when the branches of one pass run straight on into the other's: the points
        of each strand so found lie within this many noise bands (RMS) of one line (0.5).
    pinch_min_deg : float
        ... and each pass turns by this angle or more at the pinch: passes running
        straight on are a thin wall's two sides, a neck or a slot's walls (10).
    spur_explained : float
        An open piece is a spur, and goes, when at least this fraction of the points
        near it are also near another curve (0.9).
    spur_max_length : float
        Only open pieces shorter than this (R) can be spurs: a trace down the middle
        of a shallow crossing is a few supports long (6.0).

    Closure: pairing free ends, small sections

    tangent_reach : float
        An end's tangent is the chord over this much arc (R) behind it: one support,
        the length over which the tracer itself averaged (1.0).
    max_gap : float
        Longest stretch of a bridge with no sample point near it (sp). Points at
        uniformly random positions leave gaps of about ln N spacings (≈ 6 for 500
        points); 8 crosses those and never an empty stretch twice as long (8.0).
    end_radius : float
        Support radius over sample spacing (the paper's α = 5 δ), for the spacing at an
        end whose own support is wider than the slice's R (5.0).
    end_step : float
        The tracer's step as a fraction of its support (λ = R/2): an end's own support
        is its last steps' median length over this, where that is at least twice the
        slice's R (set by a much denser part of the slice, so the bridges at a sparse
        end reach as far as its own sampling asks) (0.5).
    end_support_ratio : float
        ... where that support is at least this many times the slice's R: the jitter
        of ordinary steps (λ R, give or take) never reaches it (2.0).
    overlap_reach : float
        In closed mode, a curve whose closing chord would cross itself may have its
        ends cut back by up to this many of its end supports (each cut vertex within
        one support of the rest): the ends of a loop traced past its start through a
        sparse stretch run along each other for a step or two of the support there,
        which is wider than the slice's R (4.0).
    overlap_twin : float
        A curve whose end runs on beside its own start is closed by cutting the doubled
        head only where the head was traced twice: each of its vertices within one
        support of the ring left, or within this many noise bands of another curve
        (a second trace of it). A head that leaves both is boundary, such as the walls
        of a slot whose mouth the end ran across (2.0).
    mouth_reach : float
        In closed mode, two stretches of different contours that no sample point
        supports (bridges) and face each other within this many R, with no point
        between them, bound material the sample does not show: the mouth of a slot
        traced across by the outline and closed off as a hole by its walls' chord
        (both bridges overshoot by up to a support, so 1.5).
    mouth_min_run : float
        ... each such stretch at least this many sampling intervals long: shorter bare
        stretches are the ordinary spacing between points (2.0), unless ...
    mouth_wall_deg : float
        ... the contour of one of the two stretches turns back there: a support on from
        either end of its stretch it has gone the same way within this angle, away
        from the other stretch, which lies between those two ways' lines. That contour
        runs up a slot's two walls from the slot's end, which lies across the other
        contour's edge of a mouth narrower than two spacings and two noise bands. On
        the corpus's split rings the traced walls left 23–30° apart, and rings passing
        by 100° or more apart (45).
    mouth_wall_arc : float
        ... where its ring is a support away, searched over this many supports of arc
        from the stretch's end: a U-turn round a slot's end takes about π/2 of them,
        and the search stays linear in the ring's length (4.0).
    thin_reach : float
        A curve left open as a sliver in closed mode is the middle of a thin section
        or slot; the points within this many noise bands of it (and nearer it than to
        any other curve) are its two sides: a sliver is thinner than one band, so its
        sides and their noise lie within two (2.0).
    thin_max_gap : float
        ... and is explained along its whole length: no stretch longer than this many
        of its own spacings without a point, the spacing being the 95th percentile of
        the steps between its points along it (at least δ; clusters of a mesh's
        vertices do not shrink it): under uniform sampling that is 12 mean steps, which
        random gaps reach with odds n e^-12 (4.0).
    thin_min_half : float
        Inside the material, a sliver whose sides (their root mean square distance to
        it, less the noise's share) lie closer than this many noise bands is one band,
        a stretch of boundary traced out and back, not the two walls of a slot (0.5).
    thin_least_half : float
        Least half-width of a thin region's side, in spacings δ: where a side's points
        lie on the middle line (the trace ran down that side), the region still has an
        inside, and the side stays within the noise of its points (0.1).
    enclose_reach : float
        A curve left open in closed mode because its chord crosses a curve (or itself)
        is merged into the material with the region it bounds
        (:mod:`~ellipca_cli.topology.enclose`), but only where every part of the
        material that region overlaps lies within this many noise bands of the curve:
        a stretch of a section's boundary runs within its noise of that section, so
        two bands; never a chord across another body (2.0).
    smooth_min_radius : float
        Least mean radius of curvature (length over total turning) of a smooth
        (Hermite) bridge (R): the tracer follows bends as tight as its support, so a
        gap it stopped at bends less; ends facing the same way across a short gap are
        two corners round a side shorter than a support, which the sample's own
        points bridge (1.0).
    refine_corner_deg : float
        Refinement leaves a vertex that turns by more than this (degrees), and the
        vertices within R of it, where they are, when it is a corner: its points either
        side lie on two curves (a line or a circle each) rather than on one circle
        (``corner_model_ratio``), or it is where a crossing was split. The tracer's
        vertices half a support apart turn by less than 30° on a bend it follows
        evenly; a few vertices a support apart round a tight bend, sampled at random
        positions, turn by 45° and more, and are refined (35.0).
    refine_min_points : int
        Least number of owned points within R of a vertex for its parabola fit (three
        coefficients, twice over) (6).
    refine_window : float
        A vertex's parabola fits the points its contour owns within this much arc of it
        either side (R) in the narrowest of its nested windows, with Gaussian weights of
        half that width: the parabola models the bend, so the window can be wider than
        the tracer's support, which averages the noise of the fit down (2.0).
    refine_levels : int
        Number of nested windows a vertex chooses from (the narrowest
        ``refine_window`` R, each ``refine_grow`` times the last): four reach 5.7 R; a
        fifth (8 R) changed the accuracy grid's means by less than 0.002 δn (4).
    refine_grow : float
        Ratio of one window's half-width to the next narrower one's: √2, so each holds
        about twice the points of the one before it (half its intercept's variance);
        steps of 2 (three windows to 8 R) did worse at every noise level (1.41421356).
    refine_lepski : float
        A wider window is taken where its intercept agrees with every narrower one's
        within this many standard deviations of their difference (Lepski's rule): the
        tail of a normal difference beyond 3 is rare, so a window is rarely refused for
        noise, while a bend the parabola cannot follow still shows (on the accuracy
        grid's radii 10 and 30, 3 did as well as 2 or better at every noise level; 4
        gained little more and made more cells worse than the single window) (3.0).
    refine_kernel_power : int
        Weights of a window's parabola fit: (1 − (d/h)²)^P in a point's arc offset d from
        the vertex, h the window's half-width: 1 is Epanechnikov's, 2 the biweight (more
        weight near the vertex, less bias where a window spans a bend, more noise). A
        polynomial in d, so every nested window's sums are differences of running sums
        along the contour (the cost does not grow with the windows' number). On the
        accuracy grid (2 seeds) 2 matched 1 within 0.01 of the on/off ratio at every
        noise level, was better at 4–6 δn (where even the narrowest window, 2 R, spans
        bends of radius 30 δn) and kept the blob r = 30, noise 6 inside fraction in
        45–55 % where 1 did not (0.449); 1 costs about 15 % less (2).
    refine_loop_min_points : int
        Least number of owned points of a small section fitted whole for its Fourier
        refit (:func:`~ellipca_cli.refine._loop`); fewer stay as the section fit made
        them: the tiny ellipses of tests/test_robustness.py lost IoU to refits of fewer,
        and on the accuracy grid's r = 3 δn sections (about 36 points) a floor of 24
        gained at noise ≤ 1 δn but lost at 2–6 δn, where Schwarz's criterion took a
        circle over the ellipse the points came from (48: 8 ``refine_min_points``).
    refine_loop_per_coef : int
        Least number of owned points per coefficient of that refit: the highest order
        is the largest with this many points for each of its 2m + 1 coefficients (6).
    refine_chord : float
        After the fit, a vertex goes where the chord that replaces it stays within this
        many noise bands (Douglas-Peucker): a sixteenth of the band, an eighth of the
        noise half-width (issue 12 asks for at most a quarter; a quarter thinned the
        hand stack's contours to 31 % of their vertices but put its mesh 0.54 δn off
        the surface, over the samples' own 0.5), so vertex spacing follows curvature;
        and a chord whose midpoint on the curve through its four nearest vertices (the
        arc of their mean curvature) lies farther than this from it is split there,
        where the contour's own points are (one within a band) and neither end is a
        corner, so a few refined vertices round a tight bend do not cut it (0.0625).
    refine_min_loop : float
        Traced loops shorter than this (R) stay as they are: a circle of radius R or
        less is tighter than a support, too short for windows along it (2π ≈ 6.28).
    refine_loop_order : int
        Highest harmonic of the radial Fourier series a small section fitted whole is
        refitted with (Schwarz's criterion picks the order up to it): a blob with three
        lobes needs 3, an ellipse of aspect 1.5 is within 1 % of its radius at 4
        (4; 0 leaves those sections as the section fit made them).
    free_gap : float
        A smooth or straight bridge with an unsupported stretch longer than this (sp)
        must head where it goes: the other end within ``gap_cone_deg`` of both end
        tangents. Shorter holes are the ordinary spacing of a random sample (2.0).
    support_spacings : float
        A bridge point is supported when a sample point lies within the noise band or
        this many local spacings of it, whichever is larger (1.0).
    corner_reach : float
        Longest arm of a corner bridge, from each end to the corner (R). The tracer
        stops within about one support of a corner, sooner at sharp ones where the two
        sides' bands merge (3.0).
    corner_overshoot : float
        A trace may run past a corner before it stops, by up to this much (R): the
        corner vertex then replaces the overshooting vertices (0.75).
    corner_min_deg, corner_max_deg : float
        Interior angles a corner bridge may have: the 30°–150° corners of CAD sections,
        with a margin for the noise of the end tangents (20, 170).
    corner_run_on : float
        A corner bridge that cuts back an end is at a crossing, not a corner, where the
        sample runs on beyond that end: this share of the stretch from one band to R
        ahead of it within the band of some point (both ends so: no corner; one: the
        corner costs its full length) (0.5).
    max_end_turn_deg : float
        A smooth or straight bridge may not turn more than this away from an end's
        tangent: a continuing curve does not turn more within a gap (60).
    turn_cost : float
        Cost of one radian of turning at the ends of a bridge, in spacings of length (4).
    gap_cost : float
        Extra cost per spacing of unsupported bridge length (2).
    loop_length_ratio : float
        A bridge that closes a chain of curves into a loop must be shorter than the
        chain by this factor: an arc is not bent shut across its opening (3).
    self_gap_fraction : float
        A curve's two ends are paired only when their gap is at most this fraction of
        its length (0.35): the same rule, for a single curve, before any other test;
        the last resort of a slice that must close (``force_close``) closes only such
        a curve.
    force_keep : float
        A curve closed by force (the last resort) keeps this share of its vertices
        beyond its end hooks on its contour: the largest region of a curve and its
        chord may drop a small fold where the ends hooked through a dense patch, not a
        spiral's inner turn (0.8).
    min_loop_length : float
        A curve shorter than this (R) is not closed on itself when closure is forced:
        it is a spur, not a section (2.0, as ``TopologyParams.min_closed_length``).
    corner_turn_deg : float
        A traced curve whose direction turns by at least this between the stretches
        ``corner_side_near``–``corner_side_far`` R behind and ahead of a point may have
        rounded a corner there: the 150° corners of CAD sections turn by 30°, read
        with the noise of the stretches (20).
    corner_side_near, corner_side_far : float
        Where the two sides of a rounded corner are read (R): beyond the support that
        rounded it, over four supports, whose points fix each side's line well enough
        to place the corner within the noise; the refinement reads a sharp vertex's
        sides out to ``corner_side_far`` (1.0, 5.0).
    corner_side_rms : float
        Each side's points must lie on a line, their RMS distance across it under this
        fraction of the noise band (uniform noise of half-width w gives w/√3, about
        0.3 band) (0.5).
    corner_model_ratio : float
        The two lines meeting at the corner must fit the points round it with an RMS
        residual under this fraction of the least-squares circle's: a bend is an arc,
        which the circle fits as well as the noise allows. The refinement's test of a
        sharp vertex is alike, with each side its own line or circle (two arcs meeting
        are a corner too) (0.7).
    corner_reach_curve : float
        The corner lies within this many R of the rounded curve (1.5).
    sparse_link : float
        A slice of closed sections that closed nothing (too sparse for any support)
        falls into clusters, one section each: its points linked within this many
        times their median nearest-neighbour distance (a section's few vertices lie
        one or two of it apart, sections many) (3.0).
    sparse_min_points : int
        ... and a cluster of at least this many points gets the ellipse of its
        moments (three points span an ellipse; two only a stroke) (3).
    sparse_apart : float
        ... when the nearest point of another cluster lies this many times its width
        away (or the linking distance, if more): legs cut across lie several widths
        apart, while a curve's stretches between random gaps lie about a width apart
        (2.0).
    small_min_points : int
        Fewest points a compact cluster needs to get an ellipse of its own (8).
    small_extent : float
        A cluster whose points all lie within this distance of its centroid (R) is too
        small for the tracer: it gets its PCA ellipse (2.5).
    small_min_aspect : float
        Clusters thinner than this (minor/major axis) are strokes, not sections (0.2).
    small_min_sectors : int
        An unexplained cluster is a loop when its points lie in at least this many of
        12 sectors round its ellipse: a loop touching another curve loses one or two
        sectors to it, a stroke or a scatter holds far fewer (9).
    small_keep : float
        A loop kept clear of the other curves must keep this fraction of its ellipse's
        area; less means it belongs to them (0.6).
    small_dot_bands : float
        A cluster whose points all lie within this many noise bands of its centroid is
        a section smaller than the noise (the tip of an antenna in a slab of a scan):
        its ellipse is that of its points' spread, with no noise taken off, which would
        leave nothing or a stroke. A noise band here is twice the noise half-width (2.0).
    small_dot_apart : float
        ... and no wider than this fraction of the empty space round it (to the nearest
        point of another cluster), beside other points: in a slice of a dozen
        scattered points, the noise estimate is their spread, and the whole slice
        would be one dot (0.5).

    Closed mode: a coarser scale

    coarse_factors : tuple of float
        When a slice in closed mode still has a curve that cannot close, and δ was
        estimated (not given), it is traced again with δ this many times the estimate,
        coarsest last, and the first trace whose curves all close is kept. δ is a median
        over the sample's points, so a dense part holds it down: a mesh's vertices
        projected into a slab put rungs of dozens of points across each wall, 50:1
        denser than the wall's own spacing, and the trace at δ follows each rung. A
        coarser δ sees the wall. The factors double from 1.5, the least step that
        changes the trace, up to the 50:1 of such rungs (1.5, 3, 6, 12, 24, 48); () turns
        the retry off. The retry also stops at the first coarser trace that must fit a
        section whole: its support has outgrown the curves.
    coarse_max_radius : float
        No coarser trace whose support radius would exceed this fraction of the sample's
        diameter D (bounding-box diagonal): a circle of diameter D holds 2πD/R steps of
        half a support, about 25 at R = D/4, which a closed curve needs at the least
        (0.25).
    """

    max_radius_factor: float = 64.0
    gap_reach: float = 8.0
    gap_cone_deg: float = 30.0
    gap_radius: float = 1.5
    turn_reach: float = 1.5
    tee_reach: float = 1.5
    tee_min_deg: float = 45.0
    tee_mouth: float = 1.5
    tee_bare: float = 0.85
    tee_back: float = 0.5
    tee_own: float = 2.0
    band_gap: float = 1.0
    band_seed_flank: float = 0.15
    band_seed_branch: float = 2.0
    ellipse_max_gap: float = 1.0
    tangent_reach: float = 1.0
    max_gap: float = 8.0
    end_radius: float = 5.0
    end_step: float = 0.5
    end_support_ratio: float = 2.0
    overlap_reach: float = 4.0
    overlap_twin: float = 2.0
    mouth_reach: float = 1.5
    mouth_min_run: float = 2.0
    mouth_wall_deg: float = 45.0
    mouth_wall_arc: float = 4.0
    thin_reach: float = 2.0
    thin_max_gap: float = 4.0
    thin_min_half: float = 0.5
    thin_least_half: float = 0.1
    enclose_reach: float = 2.0
    free_gap: float = 2.0
    support_spacings: float = 1.0
    corner_reach: float = 3.0
    corner_overshoot: float = 0.75
    corner_min_deg: float = 20.0
    corner_max_deg: float = 170.0
    corner_run_on: float = 0.5
    max_end_turn_deg: float = 60.0
    smooth_min_radius: float = 1.0
    refine_corner_deg: float = 35.0
    refine_min_points: int = 6
    refine_window: float = 2.0
    refine_chord: float = 0.0625
    refine_min_loop: float = 6.28
    refine_loop_order: int = 4
    refine_levels: int = 4
    refine_grow: float = 1.41421356
    refine_lepski: float = 3.0
    refine_kernel_power: int = 2
    refine_loop_min_points: int = 48
    refine_loop_per_coef: int = 6
    turn_cost: float = 4.0
    gap_cost: float = 2.0
    loop_length_ratio: float = 3.0
    self_gap_fraction: float = 0.35
    force_keep: float = 0.8
    min_loop_length: float = 2.0
    corner_turn_deg: float = 20.0
    corner_side_near: float = 1.0
    corner_side_far: float = 5.0
    corner_side_rms: float = 0.5
    corner_model_ratio: float = 0.7
    corner_reach_curve: float = 1.5
    small_min_points: int = 8
    sparse_link: float = 3.0
    sparse_min_points: int = 3
    sparse_apart: float = 2.0
    small_extent: float = 2.5
    small_min_aspect: float = 0.2
    small_min_sectors: int = 9
    small_keep: float = 0.6
    small_dot_bands: float = 2.0
    small_dot_apart: float = 0.5
    coarse_factors: tuple[float, ...] = (1.5, 3.0, 6.0, 12.0, 24.0, 48.0)
    coarse_max_radius: float = 0.25
    shallow_crossing_deg: float = 30.0
    pinch_gap: float = 1.5
    pinch_window: tuple[float, float] = (1.0, 3.0)
    pinch_residual: float = 0.5
    pinch_min_deg: float = 10.0
    spur_explained: float = 0.9
    spur_max_length: float = 6.0

    def __post_init__(self) -> None:
        f = tuple(self.coarse_factors)
        if any(not (isinstance(x, int | float) and x > 1) for x in f) or list(f) != sorted(f):
            raise InputError(
                f"coarse_factors must be increasing numbers > 1 (multiples of the estimated "
                f"delta), got {self.coarse_factors!r}"
            )
        if not (isinstance(self.coarse_max_radius, int | float) and self.coarse_max_radius > 0):
            raise InputError(f"coarse_max_radius must be > 0, got {self.coarse_max_radius!r}")
        w = tuple(self.pinch_window)
        if len(w) != 2 or not all(isinstance(x, int | float) for x in w) or not 0 < w[0] < w[1]:
            raise InputError(
                f"pinch_window must be two numbers 0 < near < far (in R), got {self.pinch_window!r}"
            )
        if not (isinstance(self.pinch_gap, int | float) and self.pinch_gap > 0):
            raise InputError(f"pinch_gap must be > 0, got {self.pinch_gap!r}")


@dataclass(frozen=True)
class TraceParams:
    """Parameters of the ellipse-PCA tracer (Algorithm 1). ``None`` means estimated.

    Attributes
    ----------
    delta : float or None
        Effective sampling interval δ along the curve (input units). Default: estimated
        from nearest-neighbour spacing and local point counts.
    noise : float or None
        Noise half-width (input units). Default: estimated from local PCA thickness.
    radius : float or None
        Support radius R (disk radius, and semi-major axis α of the ellipse). Default
        ``max(5 δ, 3.5 noise)``: the paper's α = 5δ, widened so the support stays several
        times thicker than the noise band (with the paper's r = noise + δ the disk is
        as wide as the band and ρ carries no information at 3δn and above).
    step : float
        Step λ along the tangent, as a fraction of R (default 0.5).
    lower_bound : float or None
        Lower_Bound on ρ for a clear tangent. Default: the ρ of a support twice as thick
        (relative to its length) as a typical clean disk of the sample, clipped to
        [0.3, 0.97] (see :func:`ellipca_cli.trace._lower_bound`).
    max_trials : int
        Max_Trials: at most this many support regions per step (1 disk + flattenings), ≤ 10.
    max_turn_deg : float
        A new tangent turning more than this from the last reliable one is not clear.
    adaptive : bool
        Adapt R along the curve to the local density and thickness (within
        [0.5, ``tuning.max_radius_factor``] × R0).
    tuning : Tuning
        The heuristic constants (documented there).
    """

    delta: float | None = None
    noise: float | None = None
    radius: float | None = None
    step: float = 0.5
    lower_bound: float | None = None
    max_trials: int = 10
    max_turn_deg: float = 60.0
    adaptive: bool = True
    tuning: Tuning = field(default_factory=Tuning)

    def __post_init__(self) -> None:
        _check_positive(self, "delta", "radius", "step")
        if self.noise is not None and not (isinstance(self.noise, int | float) and self.noise >= 0):
            raise InputError(f"noise must be a number ≥ 0, got {self.noise!r}")
        if not (isinstance(self.max_trials, int) and 1 <= self.max_trials <= 10):
            raise InputError(f"max_trials must be an integer in 1..10, got {self.max_trials!r}")
        if self.lower_bound is not None and not (0 < self.lower_bound < 1):
            raise InputError(f"lower_bound must be in (0, 1), got {self.lower_bound!r}")
        if not (0 < self.step <= 1):
            raise InputError(f"step must be in (0, 1] (fraction of the radius), got {self.step}")


@dataclass(frozen=True)
class TopologyParams:
    """Parameters of fragment integration (join, split crossings, clean, orient, nest).

    Attributes
    ----------
    split : SplitMode
        Crossing reconnection rule (default ``auto``).
    join_distance : float
        δ_s: fragment ends closer than this (in units of R) may be joined (default 2.5).
    join_angle_deg : float
        Largest angle between the tangents of two ends that may be joined (default 60°).
    min_open_length : float
        Open curves shorter than this (units of R) are dropped as noise (default 3.0).
    min_closed_length : float
        Closed curves with a perimeter below this (units of R) are dropped (default 2.0).
    closed : bool
        Every curve must close (a slice of a stack of closed sections): free ends are
        paired and bridged, and a curve that still cannot close is reported with where
        and why. Default False (open curves are kept as they are).
    refine : bool
        Move every final vertex onto a parabola fit of the points its contour owns
        (:mod:`~ellipca_cli.refine`): contours then sit on the curve, not inside its
        bends. Default True.
    tuning : Tuning
        The heuristic constants (documented there).
    """

    split: SplitMode = SplitMode.AUTO
    join_distance: float = 2.5
    join_angle_deg: float = 60.0
    min_open_length: float = 3.0
    min_closed_length: float = 2.0
    closed: bool = False
    refine: bool = True
    tuning: Tuning = field(default_factory=Tuning)

    def __post_init__(self) -> None:
        object.__setattr__(self, "split", SplitMode.parse(self.split, name="split"))
        _check_positive(self, "join_distance", "join_angle_deg", allow_none=False)
        for n in ("min_open_length", "min_closed_length"):
            if getattr(self, n) < 0:
                raise InputError(f"{n} must be ≥ 0, got {getattr(self, n)!r}")


@dataclass(frozen=True)
class LoftParams:
    """Parameters of lofting.

    Attributes
    ----------
    method : LoftMethod
        ``tile`` (default) or ``sdf``.
    caps : CapMode
        ``dome`` (default) or ``flat``.
    proximity : bool
        Also match contours of adjacent slices that do not overlap but are close.
    overlap_tolerance : float
        Regions are grown by this fraction of the slice spacing before overlap tests.
    sdf_resolution : int
        Grid cells along the longest in-plane side for ``sdf`` (default 192).
    branch_offset : float
        Where a branching's crotch lies, as a fraction of the slab's spacing inside the
        slab (default 0.1). The branching rings are carried straight to that level and
        merged there, so the slice plane keeps its own rings (exact re-slicing) and the
        crotch corridor never lies in the plane of a cap. Small, so the walls change the
        volume little; in (0, 0.5), so the two sides of a slab never meet.
    """

    method: LoftMethod = LoftMethod.TILE
    caps: CapMode = CapMode.DOME
    proximity: bool = False
    overlap_tolerance: float = 0.0
    sdf_resolution: int = 192
    branch_offset: float = 0.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "method", LoftMethod.parse(self.method, name="method"))
        object.__setattr__(self, "caps", CapMode.parse(self.caps, name="caps"))
        if self.overlap_tolerance < 0:
            raise InputError(f"overlap_tolerance must be ≥ 0, got {self.overlap_tolerance}")
        if not (isinstance(self.sdf_resolution, int) and self.sdf_resolution >= 16):
            raise InputError(f"sdf_resolution must be an integer ≥ 16, got {self.sdf_resolution}")
        if not 0 < self.branch_offset < 0.5:
            raise InputError(f"branch_offset must be in (0, 0.5), got {self.branch_offset}")


@dataclass(frozen=True)
class RunConfig:
    """Everything a run of a stack (``ellipca run``) is given, in one frozen value.

    It travels whole to every worker, so a job sees the same settings (the invariant
    checks included) wherever it runs.

    Attributes
    ----------
    trace, topology, loft : TraceParams, TopologyParams, LoftParams
        ``topology.closed`` is always set: a stack is made of closed sections.
    mesh_format : MeshFormat
        Format of ``mesh.<fmt>`` (default stl).
    workers : int or None
        Process-pool size, also the Dask LocalCluster's worker count (default: CPU count).
    scheduler : str or None
        Dask scheduler address, or ``"local"`` for a LocalCluster of ``workers``.
    plots : PlotLevel or None
        Write ``plots/`` (a figure per slice, the stack, the mesh) at this level
        (:class:`PlotLevel`; ``True`` means ``basic``); None or False: no plots.
    fill : bool
        Insert a slice where the input's z spacing shows a gap of exactly one slice
        (the neighbours' points projected). Slices that fail to reconstruct are not
        filled: they are skipped and lofted across.
    repair : bool
        Reconstruct a slice again with a neighbour as prior where the two do not
        correspond one to one.
    strict : bool
        Stop at the first failed slice (nothing written).
    force : bool
        Replace an existing output folder.
    progress : bool
        Progress bars on stderr.
    z_spacing, z0 : float
        Levels ``z0 + i * z_spacing`` of 2-column files, in input units.
    z_tolerance : float or None
        Largest z deviation within a slice file, input units (default 1e-3 of the
        spacing).
    columns : tuple of str or None
        Columns of text slice files (names or 1-based numbers).
    checks : bool
        The expensive invariant checks (:func:`is_strict`); by default the current
        setting of the process that makes the config.
    """

    trace: TraceParams = field(default_factory=TraceParams)
    topology: TopologyParams = field(default_factory=TopologyParams)
    loft: LoftParams = field(default_factory=LoftParams)
    mesh_format: MeshFormat = MeshFormat.STL
    workers: int | None = None
    scheduler: str | None = None
    plots: PlotLevel | None = None
    fill: bool = False
    repair: bool = True
    strict: bool = False
    force: bool = False
    progress: bool = False
    z_spacing: float = 1.0
    z0: float = 0.0
    z_tolerance: float | None = None
    columns: tuple[str, ...] | None = None
    checks: bool = field(default_factory=is_strict)

    def __post_init__(self) -> None:
        fmt = str(self.mesh_format).lower().lstrip(".")
        object.__setattr__(self, "mesh_format", MeshFormat.parse(fmt, name="mesh format"))
        if not self.topology.closed:
            object.__setattr__(self, "topology", replace(self.topology, closed=True))
        if self.plots is not None:
            # (True / False: the older spelling of a bool option)
            level = None if self.plots is False else "basic" if self.plots is True else self.plots
            object.__setattr__(
                self, "plots", None if level is None else PlotLevel.parse(level, name="plots")
            )
        if self.workers is not None and not (isinstance(self.workers, int) and self.workers >= 1):
            raise InputError(f"workers must be an integer ≥ 1, got {self.workers!r}")
        if not (self.z_spacing > 0):
            raise InputError(f"z_spacing must be positive, got {self.z_spacing}")
        if self.columns is not None:
            object.__setattr__(self, "columns", tuple(self.columns))

    @property
    def n_workers(self) -> int:
        """The worker count in effect (``workers``, or the CPU count)."""
        return self.workers if self.workers is not None else (os.cpu_count() or 1)


def split_kwargs(kwargs: dict[str, Any]) -> tuple[TraceParams, TopologyParams]:
    """Split flat keyword arguments into tracer and topology parameters.

    Parameters
    ----------
    kwargs : dict
        Any field names of :class:`TraceParams` and :class:`TopologyParams`.

    Returns
    -------
    (TraceParams, TopologyParams)

    Raises
    ------
    InputError
        On an unknown name; the message lists the valid ones.

    Examples
    --------
    >>> tp, gp = split_kwargs({"radius": 2.0, "split": "left"})
    >>> tp.radius, gp.split.value
    (2.0, 'left')
    """
    tnames = {f.name for f in fields(TraceParams)}
    gnames = {f.name for f in fields(TopologyParams)}
    unknown = sorted(set(kwargs) - tnames - gnames)
    if unknown:
        valid = ", ".join(sorted(tnames | gnames))
        raise InputError(f"unknown parameter(s) {', '.join(unknown)}; valid: {valid}")
    t = replace(TraceParams(), **{k: v for k, v in kwargs.items() if k in tnames})
    g = replace(TopologyParams(), **{k: v for k, v in kwargs.items() if k in gnames})
    return t, g


#: A contour of a branching or merging slab continues an object of the slice next to
#: it (keeps its ID, :func:`ellipca_cli.stack.object_ids`) when their overlap is more
#: than this fraction of each one's region: above a half, a contour continues at most
#: one contour on each side (two disjoint overlaps cannot both exceed half of it), so
#: a palm that splits into five fingers of a fifth of its area ends there, each finger
#: a new object, while a palm that sheds a thumb keeps its ID (0.5).
OBJECT_CONTINUATION = 0.5

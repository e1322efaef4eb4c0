"""Algorithm 1 of the paper: tracing a noisy planar sample with disk → ellipse supports.

Overview (paper Sect. 3.3–3.4, with what the paper leaves open made explicit):

* The sample is centred and divided by the estimated sampling interval δ, so every
  length below is in units of δ and the result is scale-invariant by construction.
* A seed is an unused point whose disk B(p, R) is clearly linear (ρ high, few used
  points). Seeds are visited in lexicographic (x, y) order, so a shuffled input gives the
  same seeds. Each seed is traced in both directions ``+v`` and ``-v`` (queue Q).
* One step: ``p_t = p + λ v``; PCA of S ∩ B(p_t, R). When ρ < Lower_Bound or the new
  tangent turns too far from ``v``, the support flattens into the ellipse E(f1, f2, R)
  with foci ``p_t ± (d/2) v`` along the last reliable tangent, ``d = 2R(1 − ρ²)``
  (Sect. 3.3, Fig. 7), at most Max_Trials supports in all. Our one change to the
  schedule: d never decreases between trials (``d_k ≥ d_{k−1} + 2R/Max_Trials``), so the
  trials sweep from disk to a thin ellipse instead of oscillating.
* Accepted step: the new vertex is ``p_t`` moved across the trend onto the support's
  centroid (re-centring), and ``v`` becomes the new tangent.
* Decimation: points of an accepted support within the noise band of the trend line are
  marked used, with the fragment, arc position and tangent that used them; they leave the
  seed search space (paper Sect. 4.4).
* A fragment direction ends at: a dead end (fewer than a quarter of the support ahead;
  the end vertex is the support's farthest point along the tangent), no clear tangent
  after Max_Trials, running onto a stretch already traced in parallel for two steps
  (retrace, or loop closure when it is the fragment's own start), coming back within
  R/2 of the seed heading the way it left (loop closure on curves too tight for the
  parallel test; the backward direction is then not traced), or the step budget.
  Crossing an already traced branch transversally does not stop the tracer.

Every neighbourhood query goes through a cKDTree, so a step costs O(log N + k) and a
slice O(N log N) overall. Point accesses are counted as in the paper's Fig. 18.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .errors import InputError
from .geometry import near_curves, principal_axes_scalar, unique_rows
from .params import TraceParams
from .pca import Scale, estimate_scale

__all__ = ["Fragment", "TraceResult", "trace", "validate_points"]


@dataclass(frozen=True, eq=False)
class Fragment:
    """One traced polyline fragment (input units).

    Attributes
    ----------
    points : ndarray of shape (M, 2)
        Ordered vertices.
    rho : ndarray of shape (M,)
        ρ of the support that produced each vertex.
    focal : ndarray of shape (M,)
        Focal distance d of that support (0 for a disk).
    radius : ndarray of shape (M,)
        Its radius / semi-major axis α.
    center : ndarray of shape (M, 2)
        Its centre p_t.
    axis : ndarray of shape (M, 2)
        Its major-axis direction (the last reliable tangent).
    ends : tuple of str
        Why the start and the end of the fragment stopped: ``dead_end``, ``unclear``,
        ``retrace``, ``loop`` or ``budget``.
    """

    points: np.ndarray
    rho: np.ndarray
    focal: np.ndarray
    radius: np.ndarray
    center: np.ndarray
    axis: np.ndarray
    ends: tuple[str, str]


@dataclass(frozen=True, eq=False)
class TraceResult:
    """Fragments of one slice and the tracer's statistics.

    Attributes
    ----------
    fragments : list of Fragment
    scale : Scale
        Estimated (or given) δ, noise and radius, input units.
    lower_bound : float
        Lower_Bound on ρ that was used.
    stats : dict
        ``point_accesses_inclusion``, ``point_accesses_decimation``, ``seeds``,
        ``steps``, ``trials_histogram`` (steps by number of supports tried),
        ``ellipse_steps``, ``points_used``, ``points_unexplained``, ``end_reasons``.
    """

    fragments: list[Fragment]
    scale: Scale
    lower_bound: float
    stats: dict = field(default_factory=dict)


def validate_points(points: object, *, name: str = "points") -> np.ndarray:
    """Check and copy a point array: (N, 2), finite, float64 C-contiguous.

    (N, 3) points of one plane z = const are accepted too (x, y kept): a slice read with
    its z column. Points whose z varies are refused, since the slice is the plane.

    Parameters
    ----------
    points : array-like of shape (N, 2), or (N, 3) with one z
    name : str
        Name used in the error message.

    Returns
    -------
    ndarray of shape (N, 2)

    Raises
    ------
    InputError

    Examples
    --------
    >>> validate_points([[0, 0], [1, 2]]).dtype
    dtype('float64')
    >>> validate_points([[0, 0, 5.0], [1, 2, 5.0]]).tolist()
    [[0.0, 0.0], [1.0, 2.0]]
    """
    try:
        p = np.array(points, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name} must be a numeric array of shape (N, 2): {err}") from err
    if p.ndim != 2:
        raise InputError(f"{name} must be 2-dimensional (N, 2), got ndim={p.ndim}")
    if p.shape[1] == 3 and len(p):
        z = p[:, 2]
        spread = float(np.ptp(z)) if np.isfinite(z).all() else float("nan")
        extent = float(np.ptp(p[:, :2], axis=0).max()) if np.isfinite(p[:, :2]).all() else 0.0
        # one plane up to rounding: the spread relative to the slice's own extent
        if not spread <= 1e-9 * max(extent, abs(float(z[0])), 1.0):
            raise InputError(
                f"{name} of shape {p.shape} must be one slice: x, y and a constant z; z "
                f"spreads over {spread:g}. Pass the (N, 2) x, y of one slice (a 3D cloud is "
                f"cut into slices by ellipca_cli.slice_cloud)"
            )
        p = np.ascontiguousarray(p[:, :2])
    if p.shape[1] != 2 and len(p):
        raise InputError(
            f"{name} must have shape (N, 2) (or (N, 3) with a constant z), got {p.shape}"
        )
    if len(p) == 0:
        return np.zeros((0, 2))
    if not np.isfinite(p).all():
        raise InputError(f"{name} contains NaN or infinite values")
    return np.ascontiguousarray(p)


_DEAD, _UNCLEAR, _RETRACE, _LOOP, _BUDGET = "dead_end", "unclear", "retrace", "loop", "budget"
_K_SPACING = 8  # neighbours behind a point's local spacing estimate


@dataclass(slots=True)
class _Support:
    """One support region's points: indices, coordinates, relative to p_t, along v."""

    tx: float
    ty: float
    idx: np.ndarray
    Q: np.ndarray
    D: np.ndarray
    proj: np.ndarray
    pmax: float = field(init=False)

    def __post_init__(self) -> None:
        self.pmax = float(self.proj.max()) if len(self.proj) else 0.0

    def subset(self, mask: np.ndarray) -> _Support:
        """Restrict the support to the points of ``mask``."""
        return _Support(
            self.tx, self.ty, self.idx[mask], self.Q[mask], self.D[mask], self.proj[mask]
        )


@dataclass(slots=True)
class _Fit:
    """The clear tangent of a step: ρ, centroid, direction, λ2 and the support used."""

    rho: float
    cx: float
    cy: float
    ux: float
    uy: float
    lam2: float
    trials: int
    focal: float
    inside: np.ndarray | None
    Qs: np.ndarray
    ids: np.ndarray


class _Tracer:
    """State of one run of Algorithm 1 in normalised units (δ = 1)."""

    def __init__(
        self, P: np.ndarray, tree: _ScaledTree, R: float, w: float, lb: float, prm: TraceParams
    ) -> None:
        self.P = P
        self.tree = tree
        self.R0 = R
        self.lb = lb
        self.prm = prm
        n = len(P)
        self.used = np.zeros(n, dtype=bool)
        self.used_frag = np.full(n, -1, dtype=np.int64)
        self.used_pos = np.zeros(n)
        self.used_dir = np.zeros((n, 2))
        self.band = max(2.0 * w, 1.0)
        self.cos_turn = math.cos(math.radians(prm.max_turn_deg))
        self.cos_par = math.cos(math.radians(25.0))
        self.tn = prm.tuning
        self.cos_cone = math.cos(math.radians(self.tn.gap_cone_deg))
        self.R_max = self.tn.max_radius_factor * R
        self.retrace_steps = math.ceil(6.0 / prm.step)
        self.min_pts = 3
        self.band_seeds = False
        self.acc_incl = 0
        self.acc_dec = 0
        self.steps = 0
        self.budget = 20 * n + 1000
        self.trials_hist = np.zeros(prm.max_trials + 1, dtype=np.int64)
        self.ellipse_steps = 0

    def d_max(self, R: float) -> float:
        """Largest focal distance: the minor semi-axis stays at least the noise band."""
        beta = min(self.band, 0.5 * R)
        return 2.0 * math.sqrt(R * R - beta * beta)

    # -- PCA of a small point set, in Python floats (numpy call overhead dominates here)
    def _pca(self, D: np.ndarray) -> tuple[float, float, float, float, float, float]:
        """ρ, mean, major axis and λ2 of points D given relative to a nearby origin.

        The moments are taken about that origin (two numpy calls) and centred after;
        the origin is the support's centre, so the cancellation is harmless. The axes
        come from :func:`~ellipca_cli.geometry.principal_axes_scalar`, the Python-float
        form of the one PCA (this runs once or more per step, on a few dozen points).
        """
        k = len(D)
        sx, sy = D.sum(axis=0)
        c = D.T @ D
        mx, my = sx / k, sy / k
        rho, ux, uy, lam2 = principal_axes_scalar(
            c[0, 0] - sx * mx, c[0, 1] - sx * my, c[1, 1] - sy * my
        )
        return rho, mx, my, ux, uy, lam2 / k

    def _mark(
        self, idx: np.ndarray, in_band: np.ndarray, ux: float, uy: float, frag: int, pos: float
    ) -> None:
        """Mark the points idx[in_band] used (those within the noise band of the trend)."""
        # first marking wins: a point keeps the arc position of its first visit, so a
        # fragment coming back to its own start sees "far" positions (loop closure)
        sel = idx[in_band & ~self.used[idx]]
        self.acc_dec += len(sel)
        self.used[sel] = True
        self.used_frag[sel] = frag
        self.used_pos[sel] = pos
        self.used_dir[sel] = (ux, uy)

    def run_direction(
        self,
        px: float,
        py: float,
        vx: float,
        vy: float,
        frag: int,
        sign: float,
        R: float,
        sp: float,
    ) -> tuple[list[tuple], str]:
        """Trace from (p, v) until the fragment ends; returns vertex records and the reason.

        R and sp are the support radius and the local spacing at the seed (units of δ).
        Each step: gather the support ahead (:meth:`_gather`), cross a gap if the sample
        stops (:meth:`_across_gap`), keep the trace's own band (:meth:`_own_band`), fit
        the tangent with disk → ellipse supports (:meth:`_fit`), stop at a dead end or a
        retrace (:meth:`_runs_parallel`), re-centre and mark (:meth:`_recentre`), and
        follow the local scale (:meth:`_adapt`).
        """
        prm = self.prm
        sx, sy, svx, svy = px, py, vx, vy  # the seed: where a loop closes
        out: list[tuple] = []
        pos = 0.0
        parallel_run = 0
        jumped = False
        reason = _BUDGET
        # a direction never runs longer than twice the length the whole sample can cover
        cap = self.steps + math.ceil(2.0 * len(self.P) / (prm.step * self.R0)) + 10
        while self.steps < min(self.budget, cap):
            self.steps += 1
            lam = prm.step * R
            sup = self._gather(px + lam * vx, py + lam * vy, vx, vy, R)
            if len(sup.idx) < self.min_pts or (not jumped and sup.pmax < 0.3 * R):
                # a sampling gap, a drop in density or the end of an open curve
                hop = self._across_gap(px, py, vx, vy, R, sp, frag, sign * pos)
                if hop is not None:
                    sup, lam, R = hop
                    jumped = True
                if len(sup.idx) < self.min_pts:
                    reason = _DEAD
                    break
            else:
                jumped = False
            own = self._own_band(sup.D, vx, vy)
            if own is not None:
                # two parallel bands in the support (the walls of a slot, a neck): keep
                # the one the trace is on rather than averaging them down the middle
                sup = sup.subset(own)
            fit = self._fit(sup, vx, vy, R, sp)
            if fit is None:
                reason = _UNCLEAR
                break
            ux, uy = fit.ux, fit.uy
            # dead end: nothing of the disk lies ahead (tested on the disk, not on a thin
            # ellipse, which a small lateral offset can make miss the curve ahead)
            if sup.pmax < 0.3 * R:
                t = (fit.Qs[:, 0] - fit.cx) * ux + (fit.Qs[:, 1] - fit.cy) * uy
                tmax = float(t.max())
                if tmax > 0:
                    end = (fit.cx + tmax * ux, fit.cy + tmax * uy)
                    out.append((*end, fit.rho, fit.focal, R, sup.tx, sup.ty, vx, vy))
                reason = _DEAD
                break
            # running onto an already traced stretch in parallel (not a transversal crossing)
            hit = self._runs_parallel(fit.ids, ux, uy, frag, sign * pos)
            if hit is None:
                parallel_run = 0
            else:
                parallel_run += 1
                # closing onto the own start is unambiguous after two steps; onto
                # another fragment allow a run of 6 R, more than the overlap of two
                # curves that nearly touch, before calling it a retrace
                if parallel_run >= (2 if hit else self.retrace_steps):
                    reason = _LOOP if hit else _RETRACE
                    del out[max(0, len(out) - (parallel_run - 1)) :]  # the doubled run
                    break
            px, py = self._recentre(sup, fit, frag, sign * (pos + lam))
            vx, vy = ux, uy
            pos += lam
            out.append((px, py, fit.rho, fit.focal, R, sup.tx, sup.ty, vx, vy))
            # back at the seed, heading the way it left: the loop is closed (on a tight
            # curve the marked points' tangents turn too fast for the parallel test)
            if (
                pos > 4.0 * self.R0
                and (px - sx) ** 2 + (py - sy) ** 2 <= (0.5 * self.R0) ** 2
                and vx * svx + vy * svy > 0.5
            ):
                reason = _LOOP
                break
            if (
                prm.adaptive
                and fit.trials == 1
                and 0.35 <= np.count_nonzero(sup.proj > 0.0) / len(sup.proj) <= 0.65
            ):
                R, sp = self._adapt(R, sp, len(fit.Qs), fit.lam2)
        return out, reason

    def _gather(self, tx: float, ty: float, vx: float, vy: float, R: float) -> _Support:
        """Gather the support S ∩ B(p_t, R), relative to p_t, with projections along v."""
        idx = np.asarray(self.tree.query_ball_point((tx, ty), R), dtype=np.int64)
        self.acc_incl += len(idx)
        Q = self.P[idx]
        D = Q - (tx, ty)
        return _Support(tx, ty, idx, Q, D, D @ (vx, vy))

    def _across_gap(
        self, px: float, py: float, vx: float, vy: float, R: float, sp: float, frag: int, pos: float
    ) -> tuple[_Support, float, float] | None:
        """Find the support where the sample resumes ahead, its step and radius (None: an end).

        A gap of g spacings in a sparse stretch: the support must hold several points
        there, so it grows with the gap (within R_max), as far as the points beyond
        need.
        """
        hop = self._resume(px, py, vx, vy, R, sp, frag, pos)
        if hop is None:
            return None
        tx, ty, g = hop
        # the support grows from R towards gap_radius × g only while the stretch beyond
        # holds fewer points than a seed's disk needs: a wide disk on a bend puts its
        # centroid deep inside it (R²/6r), so a stretch as dense as before keeps R
        R_gap = min(max(R, self.tn.gap_radius * g), self.R_max)
        sup = self._gather(tx, ty, vx, vy, R)
        while R < R_gap and len(sup.idx) < max(self.min_pts, 0.4 * R / sp):
            R = min(1.25 * R, R_gap)
            sup = self._gather(tx, ty, vx, vy, R)
        return sup, g, R

    def _fit(self, sup: _Support, vx: float, vy: float, R: float, sp: float) -> _Fit | None:
        """PCA of the disk, flattened into ellipses along v while unclear (Sect. 3.3).

        Returns None when no support of Max_Trials gives a clear tangent (ρ ≥ Lower_Bound,
        within the turn limit, not straddling an empty mouth).
        """
        max_trials = self.prm.max_trials
        D, Q, idx = sup.D, sup.Q, sup.idx
        rho, cx, cy, ux, uy, lam2 = self._pca(D)
        trials, focal = 1, 0.0
        Qs, ids, inside = Q, idx, None
        clear = rho >= self.lb and abs(ux * vx + uy * vy) >= self.cos_turn
        if clear and self._straddles_gap(D, cx, cy, ux, uy, R):
            clear = False
        if not clear:
            d_prev = 0.0
            while trials < max_trials and not clear:
                d = max(2.0 * R * (1.0 - rho * rho), d_prev + 2.0 * R / max_trials)
                d = min(d, self.d_max(R))
                d_prev = d
                h = 0.5 * d
                hx, hy = h * vx, h * vy  # foci p_t ± (d/2) v
                self.acc_incl += len(Q)
                inside = (
                    np.hypot(D[:, 0] - hx, D[:, 1] - hy) + np.hypot(D[:, 0] + hx, D[:, 1] + hy)
                ) <= 2.0 * R
                trials += 1
                if inside.sum() < max(self.min_pts, 0.25 * R / sp):
                    rho = 0.0
                    continue
                Qs, ids = Q[inside], idx[inside]
                rho, cx, cy, ux, uy, lam2 = self._pca(D[inside])
                focal = d
                clear = rho >= self.lb and abs(ux * vx + uy * vy) >= self.cos_turn
                if clear and self._straddles_gap(D[inside], cx, cy, ux, uy, R):
                    clear = False
            if not clear:
                self.trials_hist[min(trials, max_trials)] += 1
                return None
            self.ellipse_steps += 1
        self.trials_hist[trials] += 1
        if ux * vx + uy * vy < 0.0:
            ux, uy = -ux, -uy
        return _Fit(rho, cx + sup.tx, cy + sup.ty, ux, uy, lam2, trials, focal, inside, Qs, ids)

    def _runs_parallel(
        self, ids: np.ndarray, ux: float, uy: float, frag: int, pos: float
    ) -> bool | None:
        """Whether the support runs along an already traced stretch (not across it).

        None: it does not (fewer than 60 % of its points were marked, far along the
        fragment or by another one, with a tangent within 25°); True: mostly this
        fragment's own start (a loop); False: another fragment's (a retrace).
        """
        u_mask = self.used[ids]
        if not u_mask.any():
            return None
        uid = ids[u_mask]
        fr = self.used_frag[uid]
        far = (fr != frag) | (np.abs(self.used_pos[uid] - pos) > 4.0 * self.R0)
        par = np.abs(self.used_dir[uid] @ (ux, uy)) >= self.cos_par
        hit = far & par
        if hit.sum() <= 0.6 * len(ids):
            return None
        return bool(np.count_nonzero(fr[hit] == frag) * 2 > hit.sum())

    def _recentre(self, sup: _Support, fit: _Fit, frag: int, pos: float) -> tuple[float, float]:
        """Move p_t across the trend onto its band (the new vertex); mark the band used.

        Re-centred on the points within the noise band of the predicted position: a
        second branch alongside (a near self-intersection) must not drag the tracer
        into the gap. The progress along v is kept.
        """
        nx, ny = -fit.uy, fit.ux
        off = (sup.D if fit.inside is None else sup.D[fit.inside]) @ (nx, ny)
        near = np.abs(off) <= self.band
        k_near = np.count_nonzero(near)
        o = float(off[near].sum()) / k_near if k_near >= 3 else float(off.sum()) / len(off)
        # offsets from the new vertex along the same normal: off − o
        self._mark(fit.ids, np.abs(off - o) <= self.band, fit.ux, fit.uy, frag, pos)
        return sup.tx + o * nx, sup.ty + o * ny

    def _adapt(self, R: float, sp: float, k: int, lam2: float) -> tuple[float, float]:
        """Local scale: R follows the local spacing (2R/k across the band) and thickness.

        As the global estimate does for the whole slice, R ≥ max(5 sp, 3.5 w), within
        [0.5 R0, R_max] and smoothed over a few steps.
        """
        sp = 0.7 * sp + 0.3 * (2.0 * R / k)
        r_t = max(5.0 * 2.0 * R / k, 3.5 * math.sqrt(3.0 * lam2), 2.5)
        r_t = min(max(r_t, 0.5 * self.R0), self.R_max)
        return 0.7 * R + 0.3 * r_t, sp

    def _own_band(self, D: np.ndarray, vx: float, vy: float) -> np.ndarray | None:
        """Mask of the support's points in the band the trace is on, when it sees two.

        D are the points relative to the predicted position p_t, v the last tangent. The
        offsets across v are sorted; an empty stretch wider than ``band_gap`` noise
        bands between them parts two bands, and the one holding the
        point nearest the trace's line is kept, when both bands run the length of the
        support. One band (however curved, or crossed transversally by another branch,
        whose offsets run on without a gap) gives None.
        """
        off = D[:, 0] * -vy + D[:, 1] * vx
        if len(off) < 2 * self.min_pts:
            return None
        # two bands parted by more than the gap, each a band wide, span over twice it
        if float(off.max() - off.min()) <= 2.0 * self.tn.band_gap * self.band:
            return None
        order = np.argsort(off)
        o = off[order]
        cut = np.flatnonzero(np.diff(o) > self.tn.band_gap * self.band)
        if len(cut) == 0:
            return None
        j = int(np.argmin(np.abs(o)))
        lo = int(cut[cut < j].max()) + 1 if np.any(cut < j) else 0
        hi = int(cut[cut >= j].min()) + 1 if np.any(cut >= j) else len(o)
        if hi - lo < self.min_pts or hi - lo == len(o):
            return None
        keep = np.zeros(len(off), dtype=bool)
        keep[order[lo:hi]] = True
        # parallel bands run the length of the support, both of them; a curved band
        # under a sparse sample only looks parted (its middle near the line, its ends
        # off it), and its near part covers only the middle of the support
        t = D[:, 0] * vx + D[:, 1] * vy
        R = float(np.hypot(D[:, 0], D[:, 1]).max())
        for part in (keep, ~keep):
            tp = t[part]
            if len(tp) < self.min_pts or tp.min() > -0.5 * R or tp.max() < 0.5 * R:
                return None
        return keep

    def _straddles_gap(
        self, D: np.ndarray, mx: float, my: float, ux: float, uy: float, R: float
    ) -> bool:
        """Whether a support's points along its trend leave an empty stretch over R long.

        D are the support's points and (mx, my) their mean, relative to its centre; only
        the points within the noise band of the trend line count. At the mouth of a slot
        or a T-junction a support sees the two edges on either side of the empty mouth
        (and the walls below them, off the band): following that trend would cut the
        slot off. A support through a crossing, or along a curve, sees the branch run
        on. Random gaps of R (≥ 5 spacings) are rare (about e⁻⁵ of the gaps), and the
        closure bridges them.
        """
        g = self.tn.ellipse_max_gap * R
        h = 0.5 * g
        t = D @ (ux, uy)
        t = t[np.abs(D @ (-uy, ux) - (mx * -uy + my * ux)) <= self.band]
        if t.size < 2:
            return False
        # an empty stretch longer than g inside [-R, R] covers [-g/2, 0] or [0, g/2]
        # whole (g ≥ R): an in-band point in each of those settles it without a sort
        near = t[np.abs(t) < h]
        if np.count_nonzero(near < 0.0) and np.count_nonzero(near > 0.0):
            return False
        t.sort()
        return float(np.diff(t).max()) > g

    def _resume(
        self, px: float, py: float, vx: float, vy: float, R: float, sp: float, frag: int, pos: float
    ) -> tuple[float, float, float] | None:
        """Where the sample resumes ahead of (p, v) across a gap: (x, y, distance) or None.

        Candidates are the points within ``gap_reach`` local spacings (plus one support)
        of p, at least 0.3 R ahead along v and within ``gap_cone_deg`` of it; points
        this fragment marked in the last 4 R are behind it, not ahead. The nearest
        candidate is where the curve continues; none means a true end.
        """
        tn, P = self.tn, self.P
        reach = tn.gap_reach * max(sp, 1.0) + R
        cand = np.asarray(self.tree.query_ball_point((px, py), reach), dtype=np.int64)
        self.acc_incl += len(cand)
        if len(cand) == 0:
            return None
        D = P[cand] - (px, py)
        along = D @ (vx, vy)
        dist = np.hypot(D[:, 0], D[:, 1])
        # the curve turns here (a corner, the mouth of a slot) when points beside the
        # trend, not ahead along it, are near: then the end is a corner for the closure
        # to bridge, not a gap to jump (jumping would cut across the slot's mouth)
        across = np.abs(D @ (-vy, vx))
        turn = (dist <= tn.turn_reach * R) & (along >= -0.3 * R) & (across > self.band)
        if np.count_nonzero(turn) >= self.min_pts:
            return None
        ok = (along >= 0.3 * R) & (along >= dist * self.cos_cone)
        mine = self.used[cand] & (self.used_frag[cand] == frag)
        ok &= ~(mine & (np.abs(self.used_pos[cand] - pos) <= 4.0 * self.R0))
        if not ok.any():
            return None
        j = int(np.flatnonzero(ok)[np.argmin(dist[ok])])
        return float(P[cand[j], 0]), float(P[cand[j], 1]), float(along[j])

    def seed(self, i: int) -> tuple[float, float, float, float, float, float] | None:
        """Disk PCA at point i; a seed (p, v, R, sp) when clearly linear and mostly unused.

        The disk follows the local spacing at i (from its nearest neighbours): where the
        sample is sparser than the slice's typical spacing the disk widens, so that a
        sparse stretch seeds at all.
        """
        sp = max(1.0, float(self.sp_point[i]))
        R = min(max(self.R0, 5.0 * sp), self.R_max)
        s = self._disk_seed(i, R, sp)
        if s is None and self.band_seeds:
            s = self._band_seed(i, R, sp)
        return s

    def _disk_seed(self, i: int, R: float, sp: float) -> tuple | None:
        """Seed as the paper does: the disk at i (moved once onto its centroid) is linear."""
        P, tree = self.P, self.tree
        px, py = P[i]
        for _ in range(2):
            idx = np.asarray(tree.query_ball_point((px, py), R), dtype=np.int64)
            self.acc_incl += len(idx)
            if len(idx) < max(self.min_pts, 0.4 * R / sp):
                return None
            if np.count_nonzero(self.used[idx]) > 0.3 * len(idx):
                return None
            rho, mx, my, ux, uy, _ = self._pca(P[idx] - (px, py))
            px, py = px + mx, py + my
        if rho < self.seed_lb:
            return None
        return px, py, ux, uy, R, sp

    def _band_seed(self, i: int, R: float, sp: float) -> tuple | None:
        """Seed on the one band through point i when its disk holds parallel bands.

        The walls of a slot a few noise widths wide, sparsely sampled, put two or three
        bands into one disk, whose PCA is then unclear (or runs across them) and never
        seeds. Of the lines through i and each other point of the disk, the one whose
        noise band holds the most points is the wall's when that band is parted from
        the rest: no more than ``band_seed_flank`` of its count lie in the next band
        width on either side (a blob has points all across), no branch crosses it (on
        both sides, points spanning more than two bands across and less than R along
        it: a crossing, whose strands the first passes seed away from it; a corner's
        other side, on one side only, is fine), and it runs the length of the disk
        and holds the points a seed's disk needs, mostly unused.
        """
        P = self.P
        idx = np.asarray(self.tree.query_ball_point((P[i, 0], P[i, 1]), R), dtype=np.int64)
        self.acc_incl += len(idx)
        D = P[idx] - P[i]
        d = np.hypot(D[:, 0], D[:, 1])
        far = d > 1.0
        if np.count_nonzero(far) < self.min_pts:
            return None
        U = D[far] / d[far, None]
        off = np.abs(D @ np.column_stack([-U[:, 1], U[:, 0]]).T)  # (points, lines)
        inb = off <= self.band
        j = int(np.argmax(inb.sum(axis=0)))
        band = inb[:, j]
        k = int(np.count_nonzero(band))
        flank = np.count_nonzero((off[:, j] > self.band) & (off[:, j] <= 2.0 * self.band))
        if k < max(self.min_pts, 0.4 * R / sp) or flank > self.tn.band_seed_flank * k:
            return None
        # the other points are bands parallel to it (a slot's other wall), not a branch
        # across it (a crossing, a corner): on each side their offsets span a band or so
        rest = D[~band]
        o = rest @ np.array([-U[j, 1], U[j, 0]])
        along = rest @ U[j]
        across = [
            np.any(side)
            and float(np.ptp(o[side])) > self.tn.band_seed_branch * self.band
            and float(np.ptp(along[side])) < R
            for side in (o > 0, o < 0)
        ]
        if all(across):
            return None  # a branch across it on both sides: a crossing
        if np.count_nonzero(self.used[idx[band]]) > 0.3 * k:
            return None
        t = D[band] @ U[j]
        if t.min() > -0.5 * R or t.max() < 0.5 * R:
            return None
        rho, mx, my, ux, uy, _ = self._pca(D[band])
        if rho < self.seed_lb:
            return None
        return P[i, 0] + mx, P[i, 1] + my, ux, uy, R, sp


class _ScaledTree:
    """A cKDTree over X queried as if it indexed X / unit (one index per slice, not two)."""

    def __init__(self, tree: cKDTree, unit: float) -> None:
        self._tree = tree
        self._unit = unit

    def query_ball_point(self, x: tuple[float, float], r: float) -> list[int]:
        u = self._unit
        return self._tree.query_ball_point((x[0] * u, x[1] * u), r * u)


def _lower_bound(sc: Scale, prm: TraceParams) -> float:
    """Lower_Bound: ρ of a support twice as thick (relative to its length) as a clean one.

    With κ = λ2/λ1 = (1 − ρ)/(1 + ρ), the squared aspect ratio of the support's point set,
    a clean stretch has the sample's typical κ̃ (from the median ρ of disks); the bound
    accepts κ ≤ 4 κ̃, i.e. twice the typical thickness. Working on κ rather than on ρ keeps
    the bound meaningful near ρ = 1 (noise-free samples), where a 30° crossing lowers ρ by
    only a few hundredths. Clipped to [0.3, 0.97].
    """
    if prm.lower_bound is not None:
        return prm.lower_bound
    rho = min(max(sc.rho_typical, 0.0), 0.9999)
    kappa = (1.0 - rho) / (1.0 + rho)
    k_max = 4.0 * kappa + 0.005
    return float(np.clip((1.0 - k_max) / (1.0 + k_max), 0.3, 0.97))


def trace(
    points: np.ndarray, *, params: TraceParams | None = None, **kwargs: object
) -> TraceResult:
    """Trace ordered polyline fragments through a noisy planar point sample (Algorithm 1).

    Parameters
    ----------
    points : ndarray of shape (N, 2)
        Unorganised noisy sample of one slice (any order; duplicates allowed).
    params : TraceParams, optional
        Parameters; alternatively give their fields as keyword arguments.
    **kwargs
        Fields of :class:`~ellipca_cli.params.TraceParams` (``delta``, ``noise``,
        ``radius``, ``step``, ``lower_bound``, ``max_trials``, ...).

    Returns
    -------
    TraceResult

    Raises
    ------
    InputError
        For a malformed array or an invalid parameter.

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    >>> res = trace(np.column_stack([np.cos(t), np.sin(t)]) * 50)
    >>> len(res.fragments) >= 1, res.stats["points_unexplained"] < 15
    (True, True)
    """
    if params is None:
        params = TraceParams(**kwargs)  # type: ignore[arg-type]
    elif kwargs:
        raise InputError("give either params or keyword parameters, not both")
    pts = validate_points(points)
    pts = unique_rows(pts)  # lexicographic order, no duplicates
    n = len(pts)
    empty_stats = {
        "point_accesses_inclusion": 0,
        "point_accesses_decimation": 0,
        "seeds": 0,
        "steps": 0,
        "trials_histogram": [0] * (params.max_trials + 1),
        "ellipse_steps": 0,
        "points_used": 0,
        "points_unexplained": n,
        "end_reasons": {},
        "n_points": n,
    }
    if n < 3:
        return TraceResult([], Scale(1.0, 0.0, 5.0, 0.0, 1.0, 0.0), 0.0, empty_stats)
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    tree0 = cKDTree(pts - centre)
    sc = estimate_scale(
        pts - centre, tree=tree0, delta=params.delta, noise=params.noise, radius=params.radius
    )
    if not (sc.delta > 0 and np.isfinite(sc.delta)):
        return TraceResult([], sc, 0.0, empty_stats)
    unit = sc.delta
    P = np.ascontiguousarray((pts - centre) / unit)
    tree = _ScaledTree(tree0, unit)  # the index of the scale estimate, in units of δ
    R = max(sc.radius / unit, 1.5)
    lb = _lower_bound(sc, params)
    tr = _Tracer(P, tree, R, sc.noise / unit, lb, params)
    # local spacing at every point (units of δ): a disk through the band holding k
    # neighbours spans about 2 r_k along the curve, so the spacing is 2 r_k / k
    k_nn = min(_K_SPACING + 1, n)
    dk, _ = tree0.query(pts - centre, k=k_nn)
    tr.sp_point = 2.0 * dk[:, -1] / (k_nn - 1) / unit
    tr.seed_lb = min(0.99, max(lb, 1.0 - 1.5 * (1.0 - sc.rho_typical)))
    considered = np.zeros(n, dtype=bool)
    fragments: list[Fragment] = []
    reasons: dict[str, int] = {}
    nseeds = 0

    def seed_pass(candidates: np.ndarray) -> None:
        nonlocal nseeds
        for i in candidates.tolist():  # lexicographic order: shuffle-invariant seeds
            if tr.used[i] or considered[i] or tr.steps >= tr.budget:
                continue
            considered[i] = True
            s = tr.seed(i)
            if s is None:
                continue
            nseeds += 1
            px, py, ux, uy, Rs, sps = s
            fid = len(fragments)
            near = np.asarray(tree.query_ball_point((px, py), Rs), dtype=np.int64)
            Qn = P[near]
            in_band = np.abs((Qn[:, 0] - px) * -uy + (Qn[:, 1] - py) * ux) <= tr.band
            tr._mark(near, in_band, ux, uy, fid, 0.0)
            fwd, r1 = tr.run_direction(px, py, ux, uy, fid, 1.0, Rs, sps)
            if r1 == _LOOP:  # the forward direction came round: nothing left behind
                bwd, r2 = [], _LOOP
            else:
                bwd, r2 = tr.run_direction(px, py, -ux, -uy, fid, -1.0, Rs, sps)
            recs = [*bwd[::-1], (px, py, 1.0, 0.0, Rs, px, py, ux, uy), *fwd]
            a = np.asarray(recs, dtype=np.float64)
            for r in (r1, r2):
                reasons[r] = reasons.get(r, 0) + 1
            fragments.append(
                Fragment(
                    points=a[:, 0:2] * unit + centre,
                    rho=a[:, 2].copy(),
                    focal=a[:, 3] * unit,
                    radius=a[:, 4] * unit,
                    center=a[:, 5:7] * unit + centre,
                    axis=np.ascontiguousarray(a[:, 7:9]),
                    ends=(r2, r1),
                )
            )
            traced.append(a[:, 0:2])

    traced: list[np.ndarray] = []
    seed_pass(np.arange(n))
    # Second pass: decimation marks every point in the band of a trace, and where two
    # curves nearly touch it also marks the other curve's points, which then never seed.
    # Points farther than 3/4 of the band from every trace are released and seeded again.
    if traced:
        near = near_curves(P, [(t, False) for t in traced], within=0.75 * tr.band, step=0.5)
        lost = np.flatnonzero(~near & tr.used)
        if len(lost) >= max(3, 0.4 * R):
            tr.used[lost] = False
            considered[lost] = False
            seed_pass(lost)
    # Third pass: the seed bound follows the slice's typical ρ, which straight edges make
    # nearly 1; a tight bend elsewhere (a small hole of a CAD part) never reaches it.
    # Points still unused seed again with the step's own Lower_Bound.
    rest = np.flatnonzero(~tr.used)
    if len(rest) >= max(3, 0.4 * R) and tr.seed_lb > lb:
        tr.seed_lb = lb
        considered[rest] = False
        seed_pass(rest)
    # Fourth pass: points whose disks hold parallel bands (the walls of a narrow slot)
    # seed on their own band (:meth:`_Tracer._band_seed`).
    rest = np.flatnonzero(~tr.used)
    if len(rest) >= max(3, 0.4 * R):
        tr.band_seeds = True
        considered[rest] = False
        seed_pass(rest)
    used = int(tr.used.sum())
    stats = {
        "n_points": n,
        "point_accesses_inclusion": int(tr.acc_incl),
        "point_accesses_decimation": int(tr.acc_dec),
        "seeds": nseeds,
        "steps": int(tr.steps),
        "trials_histogram": tr.trials_hist.tolist(),
        "ellipse_steps": int(tr.ellipse_steps),
        "points_used": used,
        "points_unexplained": n - used,
        "end_reasons": reasons,
    }
    return TraceResult(fragments, sc, lb, stats)

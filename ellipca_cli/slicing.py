"""Slicing a 3D point cloud into a stack of planar slices (pure: arrays in, arrays out).

A slice frame is a right-handed orthonormal frame (u, v, n) at an origin: n is the
planes' normal, and a point p has slice coordinates ``(u, v, w) = axes @ (p - origin)``.
Planes sit at levels w = const. Each plane owns the slab of points within half the
thickness of it; the slab's points are projected onto the plane (their w is dropped), so
a slice is the (u, v) points of one slab. The frame maps the reconstruction (contours,
mesh, all in slice coordinates) back onto the cloud: ``p = origin + axes.T @ (u, v, w)``.

The cloud arrives as chunks (an iterable of (M, 3) arrays, possibly made again for a
second pass), so that 10^7 points slice in memory bounded by the chunk size plus the
points kept in slabs. Nothing here reads files or prints; progress goes through a
callback.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

__all__ = [
    "Frame",
    "SliceAxis",
    "SliceParams",
    "SlicingResult",
    "estimate_nn_spacing",
    "plan_levels",
    "slice_cloud",
]

# Default slab thickness in units of the cloud's median nearest-neighbour spacing: a
# slab 1.5 spacings thick through a surface sampled at spacing s holds the surface's
# points along the section at about s / 1.5 apart (dense enough for the tracer's
# supports of 5δ), while the projection onto the mid-plane moves a point by at most
# 0.75 s times the surface's slope against the plane.
THICKNESS_FACTOR = 1.5
# Points of the uniform random subsample used to estimate the spacing: enough for a
# median within a few percent, few enough for a KD-tree in well under a second.
NN_SUBSAMPLE = 200_000
# Query points whose nearest neighbour in the full cloud gives the median spacing.
NN_QUERIES = 2_000
# A slab needs this many points to make a slice (the reader's minimum).
MIN_SLAB_POINTS = 3
# Axes are accepted as orthonormal within this tolerance (a frame read from JSON).
_ORTHO_TOL = 1e-6


class SliceAxis(enum.Enum):
    """Direction of the planes' normal: a world axis, or ``auto`` (largest extent)."""

    X = "x"
    Y = "y"
    Z = "z"
    AUTO = "auto"

    @classmethod
    def parse(cls, value: str | SliceAxis) -> SliceAxis:
        """Return the member for ``value``; the error lists the valid choices.

        Examples
        --------
        >>> SliceAxis.parse("Y")
        <SliceAxis.Y: 'y'>
        """
        if isinstance(value, cls):
            return value
        try:
            return cls(str(value).lower())
        except ValueError:
            choices = ", ".join(m.value for m in cls)
            raise InputError(f"axis must be one of {choices}; got {value!r}") from None


@dataclass(frozen=True, eq=False)
class Frame:
    """A slice frame: origin and the rows u, v, n of a right-handed orthonormal basis.

    Attributes
    ----------
    origin : ndarray of shape (3,)
    axes : ndarray of shape (3, 3)
        Rows u, v, n (n is the planes' normal).

    Examples
    --------
    >>> f = Frame.from_normal((1.0, 0.0, 0.0))
    >>> f.axes.tolist()
    [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]
    >>> f.to_local(np.array([[3.0, 4.0, 5.0]])).tolist()
    [[4.0, 5.0, 3.0]]
    """

    origin: np.ndarray
    axes: np.ndarray

    def __post_init__(self) -> None:
        o = np.array(self.origin, dtype=np.float64).reshape(-1)
        a = np.array(self.axes, dtype=np.float64)
        finite = np.isfinite(o).all() and np.isfinite(a).all()
        if o.shape != (3,) or a.shape != (3, 3) or not finite:
            raise InputError(
                f"a frame needs a finite origin of 3 numbers and 3 axes of 3 numbers; "
                f"got origin {o.shape} and axes {a.shape}"
            )
        if np.abs(a @ a.T - np.eye(3)).max() > _ORTHO_TOL or np.linalg.det(a) < 0:
            raise InputError("the frame's axes u, v, n must be orthonormal and right-handed")
        o.flags.writeable = False
        a.flags.writeable = False
        object.__setattr__(self, "origin", o)
        object.__setattr__(self, "axes", a)

    @classmethod
    def from_normal(
        cls, normal: Sequence[float], origin: Sequence[float] = (0.0, 0.0, 0.0)
    ) -> Frame:
        """Make the frame whose n is ``normal`` (normalised).

        u comes from the world axis least aligned with n, made orthogonal to it, and
        v = n × u.

        For the world axes this gives x → (y, z, x), y → (x, −z, y), z → (x, y, z):
        slicing along z keeps the world coordinates.
        """
        n = np.asarray(normal, dtype=np.float64).reshape(-1)
        if n.shape != (3,) or not np.isfinite(n).all() or np.linalg.norm(n) == 0:
            raise InputError(f"normal must be 3 finite numbers, not all zero; got {normal!r}")
        n = n / np.linalg.norm(n)
        e = np.eye(3)[int(np.argmin(np.abs(n)))]
        u = e - (e @ n) * n
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        return cls(np.asarray(origin, dtype=np.float64), np.vstack([u, v, n]))

    @property
    def normal(self) -> np.ndarray:
        """The planes' normal n, shape (3,)."""
        return self.axes[2]

    def to_local(self, points: np.ndarray) -> np.ndarray:
        """World points (N, 3) to slice coordinates (u, v, w), shape (N, 3)."""
        return (np.asarray(points, dtype=np.float64) - self.origin) @ self.axes.T

    def to_world(self, local: np.ndarray) -> np.ndarray:
        """Slice coordinates (N, 3) to world points, shape (N, 3)."""
        return np.asarray(local, dtype=np.float64) @ self.axes + self.origin

    def matrix(self) -> np.ndarray:
        """Return the 4×4 homogeneous transform from slice coordinates to world coordinates."""
        m = np.eye(4)
        m[:3, :3] = self.axes.T
        m[:3, 3] = self.origin
        return m

    def is_identity(self) -> bool:
        """Whether slice coordinates are world coordinates (slicing along +z at 0)."""
        return bool(np.array_equal(self.axes, np.eye(3)) and not self.origin.any())

    def to_dict(self) -> dict:
        """JSON-ready form: ``{"origin": [...], "u": [...], "v": [...], "normal": [...]}``."""
        return {
            "origin": self.origin.tolist(),
            "u": self.axes[0].tolist(),
            "v": self.axes[1].tolist(),
            "normal": self.axes[2].tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Frame:
        """Make a frame from :meth:`to_dict`'s form.

        ``u`` and ``v`` may be left out (see :meth:`from_normal`), and ``origin``
        defaults to (0, 0, 0).

        Examples
        --------
        >>> Frame.from_dict({"normal": [0, 0, 2]}).is_identity()
        True
        """
        if not isinstance(d, dict) or "normal" not in d:
            raise InputError("a frame needs at least a 'normal' (3 numbers)")
        origin = d.get("origin", (0.0, 0.0, 0.0))
        try:
            if "u" in d or "v" in d:
                axes = np.array([d["u"], d["v"], d["normal"]], float)
                return cls(np.asarray(origin, float), axes)
            return cls.from_normal(d["normal"], origin)
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(f"bad frame {d!r}: {err}") from err


@dataclass(frozen=True)
class SliceParams:
    """How to slice a cloud.

    Attributes
    ----------
    axis : SliceAxis
        The normal's world axis (``auto``: the axis of largest extent). Ignored when
        ``normal`` is set.
    normal : tuple of 3 float, optional
        Any direction for the normal.
    spacing : float, optional
        Distance between planes. Exactly one of ``spacing`` and ``count`` is set.
    count : int, optional
        Number of planes, spread evenly over the range.
    thickness : float, optional
        Slab thickness [default: THICKNESS_FACTOR × the median nearest-neighbour spacing].
    range : (float, float), optional
        The first and last levels (w, along the normal from the origin) [default: the
        cloud's extent, with the planes kept off its tips; see :func:`plan_levels`].
    seed : int
        Seed of the random subsample that estimates the spacing.
    """

    axis: SliceAxis = SliceAxis.Z
    normal: tuple[float, float, float] | None = None
    spacing: float | None = None
    count: int | None = None
    thickness: float | None = None
    range: tuple[float, float] | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", SliceAxis.parse(self.axis))
        if (self.spacing is None) == (self.count is None):
            raise InputError("give exactly one of spacing (--spacing H) and count (--count N)")
        if self.spacing is not None and not (self.spacing > 0 and math.isfinite(self.spacing)):
            raise InputError(f"spacing must be positive, got {self.spacing}")
        if self.count is not None and not self.count >= 1:
            raise InputError(f"count must be at least 1, got {self.count}")
        if self.thickness is not None and not (
            self.thickness > 0 and math.isfinite(self.thickness)
        ):
            raise InputError(f"thickness must be positive, got {self.thickness}")
        if self.range is not None:
            a, b = self.range
            if not (math.isfinite(a) and math.isfinite(b) and a < b):
                raise InputError(f"range must be two finite numbers A < B, got {a:g},{b:g}")
            object.__setattr__(self, "range", (float(a), float(b)))
        if self.normal is not None:
            Frame.from_normal(self.normal)  # validates


@dataclass(frozen=True, eq=False)
class SlicingResult:
    """Slabs of a cloud, in slice coordinates.

    Attributes
    ----------
    frame : Frame
    axis : str
        ``x``, ``y``, ``z`` or ``normal`` (an explicit normal).
    levels : ndarray of shape (S,)
        The planes' levels w, increasing.
    spacing : float
    thickness : float
    nn_spacing : float or None
        The estimated median nearest-neighbour spacing (None when the thickness was given).
    range : (float, float)
        The sliced range of w.
    extent : (float, float)
        The cloud's extent in w.
    n_points : int
        Points in the cloud.
    slabs : list of ndarray of shape (M_k, 2)
        The (u, v) points of each slab, projected onto its plane (in cloud order).
    """

    frame: Frame
    axis: str
    levels: np.ndarray
    spacing: float
    thickness: float
    nn_spacing: float | None
    range: tuple[float, float]
    extent: tuple[float, float]
    n_points: int
    slabs: list[np.ndarray] = field(default_factory=list)


Progress = Callable[[Iterable, str], Iterable]


def _no_progress(it: Iterable, desc: str) -> Iterable:
    return it


def plan_levels(
    lo: float,
    hi: float,
    *,
    spacing: float | None = None,
    count: int | None = None,
    ends: bool = False,
) -> tuple[np.ndarray, float]:
    """Levels of the planes in [lo, hi] and their spacing.

    With ``ends`` (a range the user gave) lo and hi are the first and last levels:
    ``count`` N planes from lo to hi, or planes ``spacing`` apart from lo up to hi.
    Without (the cloud's extent) the planes are kept off the extreme tips: N planes in
    the middles of N equal slabs, or as many planes as fit ``spacing`` apart (at least
    one), centred in the range.

    Parameters
    ----------
    lo, hi : float
    spacing : float, optional
    count : int, optional
    ends : bool

    Returns
    -------
    levels : ndarray of shape (S,)
    spacing : float

    Examples
    --------
    >>> plan_levels(0.0, 10.0, count=5)[0].tolist()
    [1.0, 3.0, 5.0, 7.0, 9.0]
    >>> plan_levels(0.0, 10.0, spacing=4.0)[0].tolist()
    [1.0, 5.0, 9.0]
    >>> plan_levels(0.0, 10.0, spacing=4.0, ends=True)[0].tolist()
    [0.0, 4.0, 8.0]
    >>> plan_levels(0.0, 10.0, count=3, ends=True)[0].tolist()
    [0.0, 5.0, 10.0]
    """
    width = hi - lo
    if count is not None:
        if ends:
            if count == 1:
                return np.array([(lo + hi) / 2]), float(width)
            return np.linspace(lo, hi, count), width / (count - 1)
        h = width / count
        return lo + (np.arange(count) + 0.5) * h, h
    if spacing is None:
        raise InputError("give a spacing or a count of planes")
    # a level within 1e-9 spacings of hi still counts (rounding of hi - lo)
    if ends:
        n = math.floor(width / spacing + 1e-9) + 1
        return lo + np.arange(n) * spacing, float(spacing)
    # planes spanning less than the extent, so that none cuts a tip
    n = max(1, math.ceil(width / spacing - 1e-9))
    off = (width - (n - 1) * spacing) / 2
    return lo + off + np.arange(n) * spacing, float(spacing)


def _cell_keys(p: np.ndarray, lo: np.ndarray, c: float, dims: np.ndarray) -> np.ndarray:
    ijk = np.floor((p - lo) / c).astype(np.int64) + 1  # +1: room for the -1 neighbours
    return (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]


def _nn_dist(tree_points: np.ndarray, queries: np.ndarray, eps: float) -> np.ndarray:
    """Return each query's distance to its nearest tree point farther than eps.

    A duplicate of the query, or the query itself, is not its neighbour; inf if none.
    """
    from scipy.spatial import cKDTree

    k = min(8, len(tree_points))
    d, _ = cKDTree(tree_points).query(queries, k=k)
    d = np.asarray(d).reshape(len(queries), k)
    d = np.where(d > eps, d, np.inf)
    return d.min(axis=1)


def estimate_nn_spacing(
    chunks: Callable[[], Iterable[np.ndarray]],
    sample: np.ndarray,
    n_points: int,
    bounds: np.ndarray,
    *,
    rng: np.random.Generator,
    progress: Progress = _no_progress,
) -> float:
    """Median distance from a point of the cloud to its nearest neighbour.

    Measured exactly for random query points: from the uniform subsample the spacing
    of the subsample is an upper bound ``c`` of the cloud's; one more pass keeps the
    cloud's points in the cells of size ``c`` around each query, which hold every point
    within ``c`` of it; the median over queries of the nearest kept neighbour follows.

    Parameters
    ----------
    chunks : callable
        Returns a fresh iterable of (M, 3) chunks of the cloud.
    sample : ndarray of shape (K, 3)
        A uniform random subsample of the cloud (all of it for a small cloud).
    n_points : int
    bounds : ndarray of shape (2, 3)
        The cloud's bounding box.
    rng : numpy Generator
    progress : callable

    Returns
    -------
    float

    Examples
    --------
    >>> g = np.stack(np.meshgrid(np.arange(20.0), np.arange(20.0), [0.0]), -1).reshape(-1, 3)
    >>> b = np.array([g.min(0), g.max(0)])
    >>> float(estimate_nn_spacing(lambda: [g], g, len(g), b, rng=np.random.default_rng(0)))
    1.0
    """
    ext = float(np.ptp(bounds, axis=0).max()) or 1.0
    eps = 1e-12 * max(ext, float(np.abs(bounds).max()))
    nq = min(NN_QUERIES, len(sample))
    queries = sample[rng.choice(len(sample), nq, replace=False)] if nq < len(sample) else sample
    if len(sample) >= n_points:
        d = _nn_dist(sample, queries, eps)
    else:
        c = float(np.median(_nn_dist(sample, queries, eps)))
        if not np.isfinite(c) or c <= 0:
            c = ext / max(1.0, len(sample) ** 0.5)
        # cells fit an int64 key (and a neighbourhood wide enough for rounding)
        c = max(c * 1.01, ext / 1e6)
        dims = np.floor(np.ptp(bounds, axis=0) / c).astype(np.int64) + 3
        lo = bounds[0]
        offs = np.stack(np.meshgrid(*[np.arange(-1, 2)] * 3, indexing="ij"), -1).reshape(-1, 3)
        qijk = np.floor((queries - lo) / c).astype(np.int64) + 1
        cells = (qijk[:, None, :] + offs[None]).reshape(-1, 3)
        want = np.unique((cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2])
        kept = []
        for ch in progress(chunks(), "spacing"):
            keys = _cell_keys(ch, lo, c, dims)
            i = np.searchsorted(want, keys).clip(0, len(want) - 1)
            kept.append(ch[want[i] == keys])
        local = np.concatenate(kept) if kept else np.empty((0, 3))
        d = _nn_dist(local, queries, eps) if len(local) > 1 else np.full(nq, np.inf)
        d = np.minimum(d, c)  # a query alone in its cells is at least c from the rest
    d = d[np.isfinite(d)]
    if len(d) == 0:
        raise InputError("cannot estimate the point spacing: every point is a duplicate")
    return float(np.median(d))


def slice_cloud(
    chunks: Callable[[], Iterable[np.ndarray]],
    params: SliceParams,
    *,
    progress: Progress = _no_progress,
    n_points: int | None = None,
) -> SlicingResult:
    """Cut a cloud into slabs along a normal, each projected onto its mid-plane.

    Parameters
    ----------
    chunks : callable
        Returns a fresh iterable of (M, 3) float arrays (the cloud, in order); called
        once per pass (two or three passes).
    params : SliceParams
    progress : callable, optional
        ``progress(iterable, desc)`` wraps each pass (a tqdm bar).
    n_points : int, optional
        The cloud's size when known (a file header says it): the spacing's subsample is
        then drawn point by point at a fixed rate, cheaper than a reservoir.

    Returns
    -------
    SlicingResult

    Raises
    ------
    InputError
        An empty cloud; a range outside the cloud ("empty slab range"); slabs with
        fewer than 3 points each.

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    >>> ring = np.column_stack([np.cos(t), np.sin(t)])
    >>> cyl = np.vstack([np.column_stack([ring, np.full(400, z)]) for z in range(5)])
    >>> r = slice_cloud(lambda: [cyl], SliceParams(spacing=2, thickness=0.1, range=(0, 4)))
    >>> r.levels.tolist(), [len(s) for s in r.slabs]
    ([0.0, 2.0, 4.0], [400, 400, 400])
    """
    rng = np.random.default_rng(params.seed)
    frame0 = None
    if params.normal is not None:
        frame0 = Frame.from_normal(params.normal)
    elif params.axis is not SliceAxis.AUTO:
        frame0 = Frame.from_normal(np.eye(3)["xyz".index(params.axis.value)])
    # pass 1: count, bounds, extent along the normal, uniform subsample
    n = 0
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    wlo, whi = np.inf, -np.inf
    sampler = _Reservoir(NN_SUBSAMPLE, rng, n_points)
    for ch in progress(chunks(), "bounds"):
        ch = _as_points(ch)
        if not len(ch):
            continue
        n += len(ch)
        lo = np.minimum(lo, ch.min(axis=0))
        hi = np.maximum(hi, ch.max(axis=0))
        if frame0 is not None:
            w = ch @ frame0.normal
            wlo, whi = min(wlo, float(w.min())), max(whi, float(w.max()))
        sampler.add(ch)
    if n == 0:
        raise InputError("the cloud has no points")
    sample = sampler.points()
    bounds = np.array([lo, hi])
    if frame0 is None:
        k = int(np.argmax(hi - lo))
        axis = "xyz"[k]
        frame0 = Frame.from_normal(np.eye(3)[k])
        wlo, whi = float(lo[k]), float(hi[k])
    else:
        axis = params.axis.value if params.normal is None else "normal"
    frame = frame0
    nn = None
    if params.thickness is None:
        nn = estimate_nn_spacing(chunks, sample, n, bounds, rng=rng, progress=progress)
        thickness = THICKNESS_FACTOR * nn
    else:
        thickness = float(params.thickness)
    a, b = params.range if params.range is not None else (wlo, whi)
    if b < wlo or a > whi:
        raise InputError(
            f"empty slab range: the range {a:g},{b:g} along the normal holds no point; "
            f"the cloud spans {wlo:g} to {whi:g}"
        )
    if a == b:
        raise InputError(f"empty slab range: the cloud is flat along the normal (w = {a:g})")
    levels, spacing = plan_levels(
        a, b, spacing=params.spacing, count=params.count, ends=params.range is not None
    )
    slabs = _cut(chunks, frame, levels, spacing, thickness, progress)
    if max(len(s) for s in slabs) < MIN_SLAB_POINTS:
        raise InputError(
            f"empty slab range: no slab of thickness {thickness:.4g} holds "
            f"{MIN_SLAB_POINTS} points in the range {a:g},{b:g}; give a larger --thickness"
        )
    return SlicingResult(frame, axis, levels, spacing, thickness, nn, (a, b), (wlo, whi), n, slabs)


def _as_points(ch: np.ndarray) -> np.ndarray:
    ch = np.asarray(ch, dtype=np.float64)
    if ch.ndim != 2 or ch.shape[1] != 3:
        raise InputError(f"cloud chunks must have shape (M, 3), got {ch.shape}")
    return ch


class _Reservoir:
    """A uniform random subset of m points of a stream.

    The m points with the smallest random keys, so memory stays at m points plus a chunk.
    """

    def __init__(self, m: int, rng: np.random.Generator, n: int | None = None) -> None:
        self.m, self.rng = m, rng
        self.pts = np.empty((0, 3))
        self.keys = np.empty(0)
        # with the stream's length known: Bernoulli sampling at the rate m / n
        self.rate = None if n is None or n <= 0 else min(1.0, m / n)
        self.parts: list[np.ndarray] = []

    def add(self, ch: np.ndarray) -> None:
        if self.rate is not None:
            self.parts.append(ch[self.rng.random(len(ch)) < self.rate] if self.rate < 1 else ch)
            return
        keys = self.rng.random(len(ch))
        if len(self.keys) >= self.m:
            sel = keys < self.keys.max()
            ch, keys = ch[sel], keys[sel]
        pts = np.concatenate([self.pts, ch])
        keys = np.concatenate([self.keys, keys])
        if len(keys) > self.m:
            keep = np.argpartition(keys, self.m - 1)[: self.m]
            pts, keys = pts[keep], keys[keep]
        self.pts, self.keys = pts, keys

    def points(self) -> np.ndarray:
        if self.rate is not None:
            return np.concatenate(self.parts) if self.parts else np.empty((0, 3))
        return self.pts


def _cut(
    chunks: Callable[[], Iterable[np.ndarray]],
    frame: Frame,
    levels: np.ndarray,
    spacing: float,
    thickness: float,
    progress: Progress,
) -> list[np.ndarray]:
    """Each point to its nearest plane, kept when within half the thickness of it."""
    kept_uv: list[np.ndarray] = []
    kept_k: list[np.ndarray] = []
    half = thickness / 2
    for ch in progress(chunks(), "slicing"):
        ch = _as_points(ch)
        if not len(ch):
            continue
        # w alone for every point; the full frame only for the few kept
        w = (ch - frame.origin) @ frame.normal if frame.origin.any() else ch @ frame.normal
        k = np.rint((w - levels[0]) / spacing).astype(np.int64)
        ok = (k >= 0) & (k < len(levels))
        ok[ok] &= np.abs(w[ok] - levels[k[ok]]) <= half
        kept_uv.append(frame.to_local(ch[ok])[:, :2])
        kept_k.append(k[ok])
    uv = np.concatenate(kept_uv) if kept_uv else np.empty((0, 2))
    kk = np.concatenate(kept_k) if kept_k else np.empty(0, np.int64)
    order = np.argsort(kk, kind="stable")
    bounds = np.searchsorted(kk[order], np.arange(len(levels) + 1))
    uv = uv[order]
    return [np.ascontiguousarray(uv[bounds[i] : bounds[i + 1]]) for i in range(len(levels))]


def iter_chunks(points: np.ndarray, size: int) -> Iterator[np.ndarray]:
    """Yield row chunks of an (N, 3) array (views; a memory map stays on disk).

    Examples
    --------
    >>> [len(c) for c in iter_chunks(np.zeros((5, 3)), 2)]
    [2, 2, 1]
    """
    for i in range(0, len(points), size):
        yield points[i : i + size]

"""Crossings (paper, "Integration of PL fragments", Fig. 4(d)): find them, split them.

Every proper intersection of the polylines, within one curve and between curves, is
found from candidate segment pairs of an STRtree over the segments
(:func:`find_crossings`). The curves are cut there into an :class:`ArcGraph`: arcs
between nodes, four half-branches at every crossing. At each crossing the four
half-branches are reconnected pairwise into two non-crossing passes (``left``: keep the
branches' directions, ``right``: reverse one; ``auto``: agree with a reference region
from the neighbouring slices, else the smaller turn; :func:`_choose`). Each pass's copy
of the crossing point moves a hair (10⁻³ R) into its own sector, so the resulting curves
are simple and disjoint; walking the linked graph gives them
(:func:`resolve_crossings`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from ..contour import signed_area
from ..params import SplitMode, Tuning
from .curves import Curve, _unit

__all__ = ["Arc", "ArcGraph", "Crossing", "HalfEdge", "find_crossings", "resolve_crossings"]

#: a pass's copy of a crossing point moves this many R into its own sector, so the
#: resolved curves are simple and disjoint (far below any sample's resolution)
PULL = 1e-3


@dataclass(frozen=True)
class Crossing:
    """A crossing that was split: where, which rule, and why."""

    point: tuple[float, float]
    rule: str
    reason: str


def find_crossings(curves: list[Curve]) -> np.ndarray:
    """All proper crossings between segments of the curves (indexed, not all-pairs).

    Parameters
    ----------
    curves : list of (ndarray of shape (M, 2), bool)

    Returns
    -------
    ndarray of shape (K, 6)
        Rows ``(curve_a, seg_a, t_a, curve_b, seg_b, t_b)``: the crossing is at parameter
        ``t_a`` of segment ``seg_a`` of ``curve_a``, and likewise for b.

    Examples
    --------
    >>> a = (np.array([[-1.0, 0], [1, 0]]), False)
    >>> b = (np.array([[0.0, -1], [0, 1]]), False)
    >>> find_crossings([a, b]).round(2).tolist()
    [[0.0, 0.0, 0.5, 1.0, 0.0, 0.5]]
    """
    starts, ends, cid, sid, nseg = [], [], [], [], []
    for k, (p, c) in enumerate(curves):
        q = np.vstack([p, p[:1]]) if c else p
        m = len(q) - 1
        if m < 1:
            nseg.append(0)
            continue
        starts.append(q[:-1])
        ends.append(q[1:])
        cid.append(np.full(m, k))
        sid.append(np.arange(m))
        nseg.append(m)
    if not starts:
        return np.zeros((0, 6))
    A, B = np.vstack(starts), np.vstack(ends)
    C, S = np.concatenate(cid), np.concatenate(sid)
    # candidate pairs: segments whose bounding boxes meet (GEOS STRtree; robust to a
    # mix of short and long segments, unlike a fixed-radius query)
    import shapely

    segs = shapely.linestrings(np.stack([A, B], axis=1))
    tree = shapely.STRtree(segs)
    i, j = tree.query(segs)
    keep = i < j
    i, j = i[keep], j[keep]
    if len(i) == 0:
        return np.zeros((0, 6))
    # adjacent segments of one curve share a vertex: not a crossing
    same = C[i] == C[j]
    n_of = np.asarray(nseg)[C[i]]
    closed_of = np.array([c for _, c in curves])[C[i]]
    adj = same & ((np.abs(S[i] - S[j]) == 1) | (closed_of & (np.abs(S[i] - S[j]) == n_of - 1)))
    i, j = i[~adj], j[~adj]
    p, rr = A[i], B[i] - A[i]
    q, ss = A[j], B[j] - A[j]
    den = rr[:, 0] * ss[:, 1] - rr[:, 1] * ss[:, 0]
    qp = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[:, 0] * ss[:, 1] - qp[:, 1] * ss[:, 0]) / den
        u = (qp[:, 0] * rr[:, 1] - qp[:, 1] * rr[:, 0]) / den
    # half-open parameter ranges [0, 1), with parameters within 1e-9 of an end snapped to
    # it, so a crossing through a shared vertex is counted once
    eps = 1e-9
    t = np.where(np.abs(t) < eps, 0.0, np.where(np.abs(t - 1) < eps, 1.0, t))
    u = np.where(np.abs(u) < eps, 0.0, np.where(np.abs(u - 1) < eps, 1.0, u))
    ok = (den != 0) & (t >= 0) & (t < 1) & (u >= 0) & (u < 1)
    out = np.column_stack([C[i], S[i], t, C[j], S[j], u])[ok]
    return out[np.lexsort((out[:, 2], out[:, 1], out[:, 0]))] if len(out) else out


def _orient_positive(curves: list[Curve]) -> list[Curve]:
    out = []
    for p, c in curves:
        if c and signed_area(p) < 0:
            p = p[::-1].copy()
        out.append((p, c))
    return out


def _ang(v: np.ndarray) -> float:
    return math.atan2(v[1], v[0])


Node = tuple[int, int]  # (crossing index k, branch: 0 = the crossing's curve a, 1 = curve b)


class HalfEdge(NamedTuple):
    """One side of an arc, where it meets a node.

    Attributes
    ----------
    arc : int
        Index of the arc in :attr:`ArcGraph.arcs`.
    side : int
        0: the arc's start, 1: its end.
    """

    arc: int
    side: int


@dataclass(frozen=True, eq=False)
class Arc:
    """A piece of a curve between two consecutive crossings (or a crossing and an end).

    Attributes
    ----------
    vertices : ndarray of shape (M, 2)
        From the start node's crossing point to the end node's (a crossing point is the
        first or last vertex; an open end keeps the curve's own end vertex).
    start, end : (int, int) or None
        The nodes ``(crossing, branch)`` at the two sides; None at an open end.
    """

    vertices: np.ndarray
    start: Node | None
    end: Node | None

    def node(self, side: int) -> Node | None:
        """Return the node at ``side`` (0: start, 1: end)."""
        return self.end if side == 1 else self.start

    def direction(self, side: int) -> np.ndarray:
        """Return the unit direction leaving the node at ``side`` along the arc.

        From the node's vertex to its neighbour; where the two coincide, to the next one.
        """
        v = self.vertices
        w = v[-2] - v[-1] if side == 1 else v[1] - v[0]
        if np.hypot(*w) == 0 and len(v) > 2:
            w = (v[-3] - v[-1]) if side == 1 else (v[2] - v[0])
        return _unit(w)


Links = Mapping[HalfEdge, tuple[HalfEdge, np.ndarray]]


@dataclass(frozen=True, eq=False)
class ArcGraph:
    """The curves cut at their crossings: arcs between nodes, and how passes continue.

    Every crossing k is two nodes, ``(k, 0)`` on its curve a and ``(k, 1)`` on its curve
    b. Each node has one arc arriving (the ``i`` half-edge, the arc's end) and one
    leaving (``o``, the arc's start); the four half-edges of crossing k are ``ai``,
    ``ao``, ``bi``, ``bo``. Resolving the crossing links them in two pairs
    (:meth:`linked`): a pass arriving at one half-edge of a pair continues out of the
    other, through a copy of the crossing point pulled into the pair's own sector.
    :meth:`passes` then walks the linked graph into curves.

    Attributes
    ----------
    arcs : tuple of Arc
    points : ndarray of shape (K, 2)
        The crossing points.
    untouched : tuple of (ndarray, bool)
        Curves without a crossing, passed through unchanged.
    incoming, outgoing : dict
        Node → index of the arc that ends there (starts there).
    links : dict
        Half-edge → (the half-edge a pass continues into, the pulled crossing point).
    """

    arcs: tuple[Arc, ...]
    points: np.ndarray
    untouched: tuple[Curve, ...]
    incoming: Mapping[Node, int]
    outgoing: Mapping[Node, int]
    links: Links = field(default_factory=dict)

    @classmethod
    def from_crossings(cls, curves: list[Curve], crossings: np.ndarray) -> ArcGraph:
        """Cut the curves at the crossings of :func:`find_crossings`.

        Parameters
        ----------
        curves : list of (ndarray of shape (M, 2), bool)
        crossings : ndarray of shape (K, 6)
            Rows ``(curve_a, seg_a, t_a, curve_b, seg_b, t_b)``.

        Returns
        -------
        ArcGraph
            Without links.
        """
        # events per curve: (segment, t, crossing id, which branch)
        events: dict[int, list[tuple[int, float, int, int]]] = {}
        pts = []
        for k, (ca, sa, ta, cb, sb, tb) in enumerate(crossings.tolist()):
            ca, sa, cb, sb = int(ca), int(sa), int(cb), int(sb)
            pa, _ = curves[ca]
            qa = np.vstack([pa, pa[:1]]) if curves[ca][1] else pa
            pts.append(qa[sa] + ta * (qa[sa + 1] - qa[sa]))
            events.setdefault(ca, []).append((sa, ta, k, 0))
            events.setdefault(cb, []).append((sb, tb, k, 1))
        P = np.asarray(pts)
        arcs: list[Arc] = []
        untouched: list[Curve] = []
        for c_id, (p, closed) in enumerate(curves):
            cuts = sorted(events.get(c_id, []))
            if not cuts:
                untouched.append((p, closed))
                continue
            q = np.vstack([p, p[:1]]) if closed else p
            if closed:
                for m in range(len(cuts)):
                    arcs.append(_piece(q, P, cuts[m], cuts[(m + 1) % len(cuts)]))
            else:
                s0, t0, k0, b0 = cuts[0]
                e0 = s0 + 1 if t0 > 0.0 or s0 == 0 else s0  # as in _piece
                arcs.append(Arc(np.vstack([q[:e0], P[k0]]), None, (k0, b0)))
                for m in range(len(cuts) - 1):
                    arcs.append(_piece(q, P, cuts[m], cuts[m + 1]))
                s1, _t1, k1, b1 = cuts[-1]
                arcs.append(Arc(np.vstack([P[k1], q[s1 + 1 :]]), (k1, b1), None))
        incoming: dict[Node, int] = {}
        outgoing: dict[Node, int] = {}
        for a_id, arc in enumerate(arcs):
            if arc.end is not None:
                incoming[arc.end] = a_id
            if arc.start is not None:
                outgoing[arc.start] = a_id
        return cls(tuple(arcs), P, tuple(untouched), incoming, outgoing)

    def half_edges(self, k: int) -> dict[str, HalfEdge]:
        """Return the four half-edges of crossing ``k``: ``ai``, ``ao``, ``bi``, ``bo``."""
        return {
            "ai": HalfEdge(self.incoming[(k, 0)], 1),
            "ao": HalfEdge(self.outgoing[(k, 0)], 0),
            "bi": HalfEdge(self.incoming[(k, 1)], 1),
            "bo": HalfEdge(self.outgoing[(k, 1)], 0),
        }

    def direction(self, h: HalfEdge) -> np.ndarray:
        """Return the unit direction of half-edge ``h`` leaving its node."""
        return self.arcs[h.arc].direction(h.side)

    def linked(self, pairs: Iterable[tuple[HalfEdge, HalfEdge, np.ndarray]]) -> ArcGraph:
        """Return a copy with the half-edge pairs ``(h1, h2, pulled point)`` linked both ways."""
        links = dict(self.links)
        for h1, h2, pulled in pairs:
            links[h1] = (h2, pulled)
            links[h2] = (h1, pulled)
        return replace(self, links=links)

    def passes(self) -> list[Curve]:
        """Walk the linked graph into curves: the untouched ones, open passes, then loops.

        Open passes start at an open end (in arc order); what is left are closed loops.
        """
        used = np.zeros(len(self.arcs), dtype=bool)
        result: list[Curve] = list(self.untouched)
        for a_id, arc in enumerate(self.arcs):
            if used[a_id]:
                continue
            if arc.start is None:
                result.append(self._walk(HalfEdge(a_id, 0), used))
            elif arc.end is None:
                result.append(self._walk(HalfEdge(a_id, 1), used))
        for a_id in range(len(self.arcs)):
            if not used[a_id]:
                result.append(self._walk(HalfEdge(a_id, 0), used))
        return result

    def _walk(self, first: HalfEdge, used: np.ndarray) -> Curve:
        """Traverse arcs from arc ``first.arc`` entered at side ``first.side``."""
        seq = []
        h = first
        closed = False
        while True:
            used[h.arc] = True
            arc = self.arcs[h.arc]
            v = arc.vertices if h.side == 0 else arc.vertices[::-1]
            seq.append(v[1:-1] if len(seq) else v[:-1])
            exit_ = HalfEdge(h.arc, 1 - h.side)
            if arc.node(exit_.side) is None:
                seq.append(v[-1:])
                break
            nxt, pulled = self.links[exit_]
            seq.append(pulled[None, :])
            if nxt == first:
                closed = True
                break
            if used[nxt.arc]:
                break
            h = nxt
        pts = np.vstack(seq)
        if closed and self.arcs[first.arc].node(first.side) is not None:
            pts = pts[1:]  # the raw crossing point; its pulled copy closes the loop
        return pts, closed


def _piece(
    q: np.ndarray, P: np.ndarray, a: tuple[int, float, int, int], b: tuple[int, float, int, int]
) -> Arc:
    """Cut the arc from event a to event b out of curve ``q`` (closed: first vertex repeated)."""
    (s0, t0, k0, b0), (s1, t1, k1, b1) = a, b
    # a crossing at a vertex (t = 0) is that vertex: the arc ends at its crossing point
    # only, so that the passes through the node do not both keep it
    e1 = s1 + 1 if t1 > 0.0 else s1
    if s1 > s0 or (s1 == s0 and t1 > t0):
        inner = q[s0 + 1 : e1]
    else:  # wraps around a closed curve
        inner = np.vstack([q[s0 + 1 : -1], q[:e1]])
    return Arc(np.vstack([P[k0], inner, P[k1]]), (k0, b0), (k1, b1))


def resolve_crossings(
    curves: list[Curve],
    *,
    split: SplitMode,
    R: float,
    reference: object | None = None,
    tuning: Tuning | None = None,
) -> tuple[list[Curve], list[Crossing]]:
    """Reconnect the half-branches at every crossing so that no two curves cross.

    Parameters
    ----------
    curves : list of (ndarray, bool)
    split : SplitMode
    R : float
        Support radius: the pull-apart distance is 10⁻³ R, probes for ``reference`` lie
        at 0.75 R.
    reference : shapely geometry, optional
        Material region of the neighbouring slices, consulted by ``auto``.
    tuning : Tuning, optional
        ``shallow_crossing_deg`` is read from it.

    Returns
    -------
    curves : list of (ndarray, bool)
    crossings : list of Crossing

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    >>> eight = np.column_stack([10 * np.sin(2 * t), 10 * np.sin(t)])
    >>> out, xs = resolve_crossings([(eight, True)], split=SplitMode.LEFT, R=1.0)
    >>> [c for _, c in out], [x.rule for x in xs]
    ([True, True], ['left'])
    """
    curves = _orient_positive(curves)
    X = find_crossings(curves)
    if len(X) == 0:
        return curves, []
    graph = ArcGraph.from_crossings(curves, X)
    tn = tuning or Tuning()
    eps = PULL * R
    choice: list[tuple[str, str]] = []
    geo = []
    for k in range(len(X)):
        h = graph.half_edges(k)
        d = {name: graph.direction(e) for name, e in h.items()}  # outgoing directions
        ta, tb = -d["ai"], -d["bi"]  # travel directions of branches a and b at the node
        x = graph.points[k]
        choice.append(
            _choose(split, ta, tb, d, x, R, reference, shallow_deg=tn.shallow_crossing_deg)
        )
        geo.append((h, d, x))

    def link(choice):
        pairs: list[tuple[HalfEdge, HalfEdge, np.ndarray]] = []
        pulled = []
        for (rule, _), (h, d, x) in zip(choice, geo, strict=True):
            names = (("ai", "bo"), ("bi", "ao")) if rule == "left" else (("ai", "bi"), ("ao", "bo"))
            pp = []
            for h1, h2 in names:
                others = [d[n] for n in d if n not in (h1, h2)]
                q = x + eps * _sector_bisector(d[h1], d[h2], others)
                pairs.append((h[h1], h[h2], q))
                pp.append(q)
            pulled.append(pp)
        return graph.linked(pairs).passes(), pulled

    out, pulled = link(choice)
    # A curve whose two passes through one node belong to one ring touches itself
    # there: the even-odd region of a self-crossing curve has its lobes as rings of
    # their own (a figure-eight's two lobes, a limaçon's inner loop, the petals of a
    # curve crossing itself three times). Such a node is split the other way, which
    # parts the ring in two; repeated until no ring passes through a node twice.
    # Shallow crossings (two curves nearly touching, or the two walls of a slot) and
    # crossings the neighbouring slices decided keep their rule.
    for _ in range(len(X)):
        owner = {}
        for c_id, (p, _) in enumerate(out):
            for v in map(tuple, p):
                owner[v] = c_id
        flip = [
            k
            for k, (q1, q2) in enumerate(pulled)
            if choice[k][1] in ("smaller_turn",)
            and owner.get(tuple(q1), -1) == owner.get(tuple(q2), -2)
        ]
        if not flip:
            break
        k = flip[0]  # one at a time: a flip can change which rings others lie on
        rule = "right" if choice[k][0] == "left" else "left"
        choice[k] = (rule, "split_loop")
        out, pulled = link(choice)
    crossings = [
        Crossing((float(x[0]), float(x[1])), rule, reason)
        for (rule, reason), (_, _, x) in zip(choice, geo, strict=True)
    ]
    return out, crossings


def _sector_bisector(d1: np.ndarray, d2: np.ndarray, others: list[np.ndarray]) -> np.ndarray:
    """Return the bisector of the sector between d1 and d2 that holds no other edge."""
    a1, a2 = _ang(d1), _ang(d2)
    span = (a2 - a1) % (2 * math.pi)  # CCW from d1 to d2
    inside = any(((_ang(o) - a1) % (2 * math.pi)) < span for o in others)
    if inside:  # use the sector CCW from d2 to d1
        mid = a2 + 0.5 * ((a1 - a2) % (2 * math.pi))
    else:
        mid = a1 + 0.5 * span
    return np.array([math.cos(mid), math.sin(mid)])


def _choose(
    split: SplitMode,
    ta: np.ndarray,
    tb: np.ndarray,
    d: dict,
    x: np.ndarray,
    R: float,
    reference: object | None,
    *,
    shallow_deg: float = 30.0,
) -> tuple[str, str]:
    """Pick the reconnection at one crossing, and say why.

    ``requested`` (a fixed rule); ``neighbours`` (the reference region of the adjacent
    slices connects one pair of opposite sectors and not the other); ``bounce`` (a
    shallow crossing is two curves nearly touching: they part); ``smaller_turn``
    otherwise, which :func:`resolve_crossings` turns into ``split_loop`` where it would
    leave a ring through the node twice.
    """
    if split is SplitMode.LEFT:
        return "left", "requested"
    if split is SplitMode.RIGHT:
        return "right", "requested"
    # a shallow crossing (branches within shallow_deg of parallel) is two curves nearly
    # touching, which the tracer's noise made cross: they bounce, whatever the
    # neighbours say
    shallow = abs(float(ta @ tb)) >= math.cos(math.radians(shallow_deg))
    if reference is not None and not shallow:
        import shapely

        # sector probes around the node, in angular order
        hs = sorted(["ao", "bo", "ai", "bi"], key=lambda h: _ang(d[h]))
        probes, secs = [], []
        for m in range(4):
            h1, h2 = hs[m], hs[(m + 1) % 4]
            b = _sector_bisector(d[h1], d[h2], [d[h] for h in hs if h not in (h1, h2)])
            probes.append(shapely.Point(x + 0.75 * R * b))
            secs.append({h1, h2})
        disk = shapely.Point(x).buffer(1.5 * R, 16)
        refs = reference if isinstance(reference, list | tuple) else [reference]

        def same_part(g, p, q) -> bool:
            parts = list(getattr(g, "geoms", [g]))
            return any(pt.covers(p) and pt.covers(q) for pt in parts if not pt.is_empty)

        def connects(ref, i: int, j: int) -> bool:
            """Sectors i and j lie in one piece of ref's material (or of its empty space)."""
            inner = shapely.intersection(ref, disk)
            pi, pj = probes[i], probes[j]
            ii, ij = inner.covers(pi), inner.covers(pj)
            if ii != ij:
                return False
            return same_part(inner if ii else shapely.difference(disk, ref), pi, pj)

        # a pairing's passes each bound one sector; the two other (opposite) sectors
        # become connected through the node. It is chosen when every neighbouring slice
        # connects those sectors, and none connects the other pair.
        def free(pairs):
            return [i for i, sc in enumerate(secs) if sc not in pairs]

        fl = free([{"ai", "bo"}, {"bi", "ao"}])
        fr = free([{"ai", "bi"}, {"ao", "bo"}])
        ok_l = len(fl) == 2 and all(connects(r, *fl) for r in refs)
        ok_r = len(fr) == 2 and all(connects(r, *fr) for r in refs)
        if ok_l != ok_r:
            return ("left" if ok_l else "right"), "neighbours"
    if shallow:
        return ("left" if float(ta @ tb) >= 0.0 else "right"), "bounce"
    return ("left" if float(ta @ tb) >= 0.0 else "right"), "smaller_turn"

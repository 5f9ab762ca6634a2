"""Exact point-to-point geodesic distances among axis-aligned boxes inflated by the agent radius (host-only).

The free space of a plan is the set of points at least the agent radius ``r`` from every obstacle box: the
plane minus rounded rectangles ``box ⊕ disc(r)``. A shortest path there is made of straight segments and
arcs of radius ``r`` around box corners. Each rounded rectangle is replaced by the convex polygon
``box ⊕ P_N`` that circumscribes it, ``P_N`` being the regular N-gon around ``disc(r)`` whose edges touch
the circle at 0, π/2, π and 3π/2 (so N/4 vertices per corner, each ``r / cos(π/N)`` from its corner, and
the four long sides lie on the rounded rectangle's straight sides). The polygons' vertices that lie in the
free space are the nodes of a visibility graph; an edge joins two nodes when the segment between them is
tangent to both polygons there (the only segments a shortest path can use) and misses every rounded
rectangle, tested exactly (`segments_blocked`). Shortest paths on it are Dijkstra's
(`scipy.sparse.csgraph`); a query point joins the graph through the nodes it sees.

What the distance `d` of this graph is, against the true geodesic ``d*``:

- ``d >= d*``: every edge is a segment of the free space, so every graph path is one an agent can follow
  (it may touch a rounded rectangle, never enter it; `TOLERANCE` is the slack of the tests).
- ``d <= d_N``, the shortest distance around the polygons (a path around them uses only polygon vertices
  and tangent segments that miss the polygons, hence the rounded rectangles).
- Around one corner, the polygon's boundary between two tangent points is ``tan(π/N) / (π/N)`` times the
  arc of angle it replaces, at most ``1 / cos(π/N)``: the excess is at most ``1/cos(π/N) - 1`` of the length
  spent on arcs (0.48 % at N = 32, `DEFAULT_SIDES`), and the straight parts are exact. The tests check the
  whole bound against closed-form distances (a corridor corner, a doorway, a pillar).

Everything here is deterministic NumPy / SciPy (float64).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from longhot_mjx.scenes.floorplan import AGENT_RADIUS, FloorPlan

#: Sides of the polygon that replaces each inflated corner's circle (a multiple of 4).
DEFAULT_SIDES = 32
#: Slack (m) of the exact tests: a segment may come this close inside a rounded rectangle's boundary.
TOLERANCE = 1e-9
#: Segment-box pairs tested at once (memory of the vectorised tests).
_CHUNK = 1 << 18


def arc_excess(sides: int = DEFAULT_SIDES) -> float:
    """Largest relative excess of the polygon's boundary over the arc it replaces, ``1/cos(π/N) - 1``."""
    return 1.0 / math.cos(math.pi / sides) - 1.0


# ---------------------------------------------------------------------------------------------------------
# Exact tests against rounded rectangles


def _slab_hits(a: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """bool ``(P,)``: segment ``a + t d`` (t in [0, 1]) meets the open box ``(lo, hi)`` (Liang-Barsky).

    All arrays ``(P, 2)``.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - a) / d
        t2 = (hi - a) / d
    zero = d == 0
    inside = (a > lo) & (a < hi)
    tmin = np.where(zero, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    tmax = np.where(zero, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    enter = np.maximum(np.maximum(tmin[:, 0], tmin[:, 1]), 0.0)
    leave = np.minimum(np.minimum(tmax[:, 0], tmax[:, 1]), 1.0)
    return enter < leave


def _cross_hits(a: np.ndarray, b: np.ndarray, box: np.ndarray, r: float) -> np.ndarray:
    """bool ``(P,)``: segment ``a -> b`` enters the box widened by r along x or the one widened along y.

    Arrays ``(P, 2)``, ``(P, 2)``, ``(P, 4)``; both boxes shrunk by the slack.
    """
    d = b - a
    t = TOLERANCE
    wx = np.array([r - t, -t])
    wy = np.array([-t, r - t])
    lo, hi = box[:, :2], box[:, 2:]
    return _slab_hits(a, d, lo - wx, hi + wx) | _slab_hits(a, d, lo - wy, hi + wy)


def _corner_hits(a: np.ndarray, b: np.ndarray, box: np.ndarray, r: float) -> np.ndarray:
    """bool ``(P,)``: segment ``a -> b`` comes closer than r (less the slack) to a corner of the box."""
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    dd = dx * dx + dy * dy
    safe = np.where(dd > 0, dd, 1.0)
    rr = (r - TOLERANCE) ** 2
    hit = np.zeros(len(a), bool)
    for cx, cy in ((0, 1), (2, 1), (0, 3), (2, 3)):
        ex, ey = box[:, cx] - a[:, 0], box[:, cy] - a[:, 1]
        u = np.clip((ex * dx + ey * dy) / safe, 0.0, 1.0)
        fx, fy = ex - u * dx, ey - u * dy
        hit |= fx * fx + fy * fy < rr
    return hit


def _pairs_blocked(a: np.ndarray, b: np.ndarray, box: np.ndarray, r: float) -> np.ndarray:
    """bool ``(P,)``: segment ``a -> b`` enters the rounded rectangle ``box ⊕ disc(r)`` beyond the slack.

    ``box ⊕ disc(r)`` is the box widened by r along x, the box widened by r along y, and four discs at its
    corners; each part is tested exactly. Arrays ``(P, 2)``, ``(P, 2)``, ``(P, 4)``.
    """
    return _cross_hits(a, b, box, r) | _corner_hits(a, b, box, r)


def segments_blocked(a: np.ndarray, b: np.ndarray, boxes: np.ndarray, r: float = AGENT_RADIUS) -> np.ndarray:
    """bool ``(S,)``: whether each segment ``a[i] -> b[i]`` enters some rounded rectangle ``box ⊕ disc(r)``.

    Exact up to `TOLERANCE` (a segment that only touches a rounded rectangle is free). Boxes whose widened
    bounding box misses the segment's are skipped before the exact test.

    Args:
      a, b: float ``(S, 2)`` segment ends.
      boxes: float ``(B, 4)`` ``[xmin, ymin, xmax, ymax]``.
    """
    a = np.asarray(a, np.float64).reshape(-1, 2)
    b = np.asarray(b, np.float64).reshape(-1, 2)
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    out = np.zeros(len(a), bool)
    if len(a) == 0 or len(boxes) == 0:
        return out
    x0, x1 = np.minimum(a[:, 0], b[:, 0]), np.maximum(a[:, 0], b[:, 0])
    y0, y1 = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
    # The segment's normal: its line misses the box widened by r (a square corner) when the box centre is
    # farther from the line than the box's half extent along the normal.
    nx, ny = a[:, 1] - b[:, 1], b[:, 0] - a[:, 0]
    cx, cy = (boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2
    hx, hy = (boxes[:, 2] - boxes[:, 0]) / 2 + r, (boxes[:, 3] - boxes[:, 1]) / 2 + r
    step = max(1, _CHUNK // len(boxes))
    for s0 in range(0, len(a), step):
        sl = slice(s0, min(s0 + step, len(a)))
        near = (
            (x0[sl, None] < cx + hx)
            & (x1[sl, None] > cx - hx)
            & (y0[sl, None] < cy + hy)
            & (y1[sl, None] > cy - hy)
        )
        ax, ay, mx, my = a[sl, 0, None], a[sl, 1, None], nx[sl, None], ny[sl, None]
        near &= np.abs(mx * (cx - ax) + my * (cy - ay)) < np.abs(mx) * hx + np.abs(my) * hy
        si, bi = np.nonzero(near)
        if len(si) == 0:
            continue
        si = si + s0
        # The cheaper test first; the corner discs only for segments it has not already blocked.
        hit = _cross_hits(a[si], b[si], boxes[bi], r)
        out[si[hit]] = True
        rest = ~out[si]
        si, bi = si[rest], bi[rest]
        hit = _corner_hits(a[si], b[si], boxes[bi], r)
        out[si[hit]] = True
    return out


def clearance(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """float ``(...)`` distance from each point ``(..., 2)`` to the nearest box (``inf`` without boxes)."""
    pts = np.asarray(points, np.float64)
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    if len(boxes) == 0:
        return np.full(pts.shape[:-1], np.inf)
    p = pts[..., None, :]
    dx = np.maximum(np.maximum(boxes[:, 0] - p[..., 0], p[..., 0] - boxes[:, 2]), 0.0)
    dy = np.maximum(np.maximum(boxes[:, 1] - p[..., 1], p[..., 1] - boxes[:, 3]), 0.0)
    return np.hypot(dx, dy).min(axis=-1)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _tangent(
    direction: np.ndarray,
    v: np.ndarray,
    prev: np.ndarray,
    nxt: np.ndarray,
    size_prev: np.ndarray | None = None,
    size_next: np.ndarray | None = None,
) -> np.ndarray:
    """bool: a line along `direction` through polygon vertex `v` has both polygon neighbours on one side.

    Only such lines can carry a shortest path past `v` (it bends around the polygon there, or grazes it).
    A neighbour within rounding of the line (a segment along a polygon side) counts as on either side, so
    that rounding never drops such a segment. `size_prev`, `size_next`: the lengths of ``prev - v`` and
    ``nxt - v`` when known.
    """
    e1, e2 = prev - v, nxt - v
    s1, s2 = _cross(direction, e1), _cross(direction, e2)
    n1 = np.hypot(e1[..., 0], e1[..., 1]) if size_prev is None else size_prev
    n2 = np.hypot(e2[..., 0], e2[..., 1]) if size_next is None else size_next
    eps = 1e-9 * np.hypot(direction[..., 0], direction[..., 1])
    return (s1 * s2 >= 0.0) | (np.abs(s1) <= eps * n1) | (np.abs(s2) <= eps * n2)


# ---------------------------------------------------------------------------------------------------------
# The visibility graph


class VisibilityGraph:
    """Exact geodesic distances among the obstacle boxes of one plan (see the module docstring).

    Attributes:
      boxes: float64 ``(B, 4)`` obstacle footprints ``[xmin, ymin, xmax, ymax]``.
      radius: the agent radius ``r`` (m).
      sides: N, the sides of the polygon around each corner's circle.
      vertices: float64 ``(V, 2)`` polygon vertices in the free space (the graph's nodes).
      prev, next: float64 ``(V, 2)`` each vertex's two neighbours on its polygon (for the tangent test).
      graph: scipy CSR ``(V, V)`` symmetric, edge weights in metres.
    """

    def __init__(
        self,
        boxes: np.ndarray,
        radius: float = AGENT_RADIUS,
        sides: int = DEFAULT_SIDES,
        extent: tuple[float, float, float, float] | None = None,
    ):
        """Build the graph of `boxes`; `extent` ``(xmin, ymin, xmax, ymax)`` keeps only the nodes inside it.

        Raises:
          ValueError: `sides` not a positive multiple of 4, or a radius that is not positive.
        """
        if sides < 4 or sides % 4:
            raise ValueError(f"sides must be a positive multiple of 4, got {sides}")
        if not radius > 0:
            raise ValueError(f"the agent radius must be positive, got {radius}")
        self.boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
        self.radius = float(radius)
        self.sides = int(sides)
        verts, prev, nxt = self._polygon_vertices()
        keep = clearance(verts, self.boxes) >= self.radius - TOLERANCE
        if extent is not None:
            x0, y0, x1, y1 = extent
            keep &= (verts[:, 0] > x0) & (verts[:, 0] < x1) & (verts[:, 1] > y0) & (verts[:, 1] < y1)
        self.vertices, self.prev, self.next = verts[keep], prev[keep], nxt[keep]
        self._size_prev = np.hypot(*(self.prev - self.vertices).T)
        self._size_next = np.hypot(*(self.next - self.vertices).T)
        self.graph = self._edges()
        coo = self.graph.tocoo()
        self._rows, self._cols, self._weights = coo.row, coo.col, coo.data

    @classmethod
    def from_plan(cls, plan: FloorPlan, radius: float = AGENT_RADIUS, sides: int = DEFAULT_SIDES):
        """The graph of `plan`'s walls and furniture, nodes inside the apartment only."""
        return cls(
            plan.obstacle_boxes, radius, sides, extent=(0.0, 0.0, float(plan.width), float(plan.depth))
        )

    @property
    def num_vertices(self) -> int:
        return len(self.vertices)

    def _polygon_vertices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vertices of every ``box ⊕ P_N`` ``(B * N, 2)`` in counter-clockwise order, with neighbours."""
        n = self.sides
        ang = (2 * np.arange(n) + 1) * math.pi / n
        rho = self.radius / math.cos(math.pi / n)
        off = rho * np.stack([np.cos(ang), np.sin(ang)], axis=-1)  # (N, 2)
        b = self.boxes[:, None, :]
        cx = np.where(off[None, :, 0] > 0, b[..., 2], b[..., 0])
        cy = np.where(off[None, :, 1] > 0, b[..., 3], b[..., 1])
        verts = np.stack([cx, cy], axis=-1) + off[None]  # (B, N, 2)
        prev = np.roll(verts, 1, axis=1)
        nxt = np.roll(verts, -1, axis=1)
        return verts.reshape(-1, 2), prev.reshape(-1, 2), nxt.reshape(-1, 2)

    def _edges(self) -> sp.csr_matrix:
        """Segments between nodes tangent at both ends and free of every rounded rectangle."""
        v, pv, nv = self.vertices, self.prev, self.next
        n = len(v)
        rows, cols = [], []
        step = max(1, _CHUNK // max(n, 1))
        for i0 in range(0, n, step):
            i1 = min(i0 + step, n)
            d = v[None, :, :] - v[i0:i1, None, :]  # (c, n, 2): from node i to node j
            ok = _tangent(d, v[i0:i1, None], pv[i0:i1, None], nv[i0:i1, None])
            ok &= _tangent(d, v[None], pv[None], nv[None])
            ok &= np.arange(n)[None, :] > np.arange(i0, i1)[:, None]
            i, j = np.nonzero(ok)
            rows.append(i + i0)
            cols.append(j)
        i = np.concatenate(rows) if rows else np.zeros(0, int)
        j = np.concatenate(cols) if cols else np.zeros(0, int)
        free = ~segments_blocked(v[i], v[j], self.boxes, self.radius)
        i, j = i[free], j[free]
        w = np.hypot(*(v[j] - v[i]).T)
        return sp.csr_matrix(
            (np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))), (n, n)
        )

    # -- queries --------------------------------------------------------------------------------------

    def free_mask(self, points: np.ndarray) -> np.ndarray:
        """bool ``(M,)``: which points ``(M, 2)`` are free (the agent radius or more from every box)."""
        pts = np.asarray(points, np.float64).reshape(-1, 2)
        return clearance(pts, self.boxes) >= self.radius - TOLERANCE

    def check_free(self, points: np.ndarray, what: str = "point") -> np.ndarray:
        """float64 ``(M, 2)`` `points`, after checking each is in the free space.

        Raises:
          ValueError: naming the first point closer than the agent radius to an obstacle.
        """
        pts = np.asarray(points, np.float64).reshape(-1, 2)
        c = clearance(pts, self.boxes)
        bad = np.flatnonzero(~(c >= self.radius - TOLERANCE))
        if len(bad):
            p = pts[bad[0]]
            raise ValueError(
                f"{what} ({p[0]:.3f}, {p[1]:.3f}) is {c[bad[0]]:.3f} m from an obstacle, closer than the "
                f"agent radius {self.radius} m"
            )
        return pts

    def visible(
        self, points: np.ndarray, facing: np.ndarray | None = None, slack: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The nodes each point sees along a segment tangent to the node's polygon.

        Args:
          points: float ``(M, 2)``.
          facing: optional float ``(M, 2)`` unit vectors: only nodes v with ``(v - p) . facing`` at least
            ``-slack |v - p|`` count (within the angle ``asin(slack)`` of the half-plane they face).
        Returns:
          (point index int64 ``(E,)``, node index int64 ``(E,)``, length float64 ``(E,)``).
        """
        pts = np.asarray(points, np.float64).reshape(-1, 2)
        v = self.vertices
        pi, vi = [], []
        step = max(1, _CHUNK // max(len(v), 1))
        for p0 in range(0, len(pts), step):
            d = v[None] - pts[p0 : p0 + step, None]
            ok = _tangent(d, v[None], self.prev[None], self.next[None], self._size_prev, self._size_next)
            if facing is not None:
                along = np.einsum("pvk,pk->pv", d, facing[p0 : p0 + step])
                ok &= along >= -slack * np.hypot(d[..., 0], d[..., 1])
            i, j = np.nonzero(ok)
            pi.append(i + p0)
            vi.append(j)
        pi = np.concatenate(pi) if pi else np.zeros(0, int)
        vi = np.concatenate(vi) if vi else np.zeros(0, int)
        free = ~segments_blocked(pts[pi], v[vi], self.boxes, self.radius)
        pi, vi = pi[free], vi[free]
        return pi, vi, np.hypot(*(v[vi] - pts[pi]).T)

    def source(self, point: np.ndarray) -> Source:
        """Distances from `point` to every node (one Dijkstra); raises ValueError off the free space."""
        p = self.check_free(point, "geodesic source")[0]
        _, vi, w = self.visible(p[None])
        n = self.num_vertices
        rows = np.concatenate([self._rows, np.full(len(vi), n)])
        cols = np.concatenate([self._cols, vi])
        g = sp.csr_matrix((np.concatenate([self._weights, w]), (rows, cols)), (n + 1, n + 1))
        dist = dijkstra(g, directed=True, indices=n)[:n] if len(vi) else np.full(n, np.inf)
        return Source(self, p, dist)

    def distance(self, a: np.ndarray, b: np.ndarray) -> float:
        """The geodesic distance from point `a` to point `b` (``inf`` if not connected)."""
        return float(self.source(a).to(np.asarray(b, np.float64)[None])[0])

    def distances(
        self,
        sources: Sequence[Source],
        points: np.ndarray,
        seen: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """float64 ``(S, M)`` geodesic distances from each source to each of `points` ``(M, 2)``.

        For each pair, the shorter of the straight segment (when free) and, over every node the point
        sees, the node's distance from the source plus the last segment. `seen`: `visible` of `points`,
        when known.

        Raises:
          ValueError: a point off the free space.
        """
        pts = self.check_free(points, "geodesic target")
        pi, vi, w = self.visible(pts) if seen is None else seen
        s, m = len(sources), len(pts)
        out = np.full((s, m), np.inf)
        if len(pi):
            via = np.stack([src.node_distance[vi] for src in sources]) + w  # (S, E)
            np.minimum.at(out, (np.repeat(np.arange(s), len(pi)), np.tile(pi, s)), via.ravel())
        a = np.repeat(np.array([src.point for src in sources]).reshape(-1, 2), m, axis=0)
        b = np.tile(pts, (s, 1))
        free = ~segments_blocked(a, b, self.boxes, self.radius)
        direct = np.hypot(*(b - a).T)
        return np.where(free, np.minimum(direct, out.ravel()), out.ravel()).reshape(s, m)


@dataclasses.dataclass(frozen=True, eq=False)
class Source:
    """Geodesic distances from one point to every node of a graph (one Dijkstra).

    Attributes:
      graph: the `VisibilityGraph`; point: float64 ``(2,)``; node_distance: float64 ``(V,)`` (``inf``
      where unreachable).
    """

    graph: VisibilityGraph
    point: np.ndarray
    node_distance: np.ndarray

    def to(
        self, points: np.ndarray, seen: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    ) -> np.ndarray:
        """float64 ``(M,)`` geodesic distances to `points` ``(M, 2)`` (`VisibilityGraph.distances`)."""
        return self.graph.distances([self], points, seen)[0]


@functools.lru_cache(maxsize=16)
def scene_graph(family: str, seed: int) -> VisibilityGraph:
    """The `VisibilityGraph` of scene (family, seed), built once per process (a scene is a pure function
    of its seed)."""
    from longhot_mjx.scenes.splits import load_plan

    return VisibilityGraph.from_plan(load_plan(family, int(seed)))

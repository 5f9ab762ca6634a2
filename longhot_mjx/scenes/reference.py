"""The reference routes of an episode on exact geodesics: G_ref (docs/task.md §6) and the reach-aware
G_ref^R.

Host-only (NumPy / SciPy). Distances come from `scenes.geodesics.VisibilityGraph`.

G_ref: start -> container -> repeatedly the closest remaining target from the previous location -> goal,
summing the geodesic distances between the objects' centres. *Tie rule*: the closest target is the one of
least distance; targets whose distances are within `TIE` (a micrometre) of the least count as tied, and
the lowest index among them wins (so that rounding in the last bits of a distance never flips the order).

G_ref^R (an addition, docs/task.md §6): PICKUP and DROP act within R (`REACH`, planar distance of centres, so
also through a wall) of an object, so an agent need not walk to the centres. G_ref^R is the length of the
shortest route from the start that visits, in G_ref's order, a point within R of the container, of each
target and of the goal: ``min over x_k in A_k of sum_k d(x_{k-1}, x_k)``, ``A_k`` the free points within R
of the k-th centre. It is a shortest path (Dijkstra) in a layered graph whose layer counts the regions
visited so far, over the visibility graph's nodes, the start, and points on each region's circle
(`CIRCLE_POINTS` evenly spaced, and either side of every point where the circle meets an obstacle):

- a segment that passes through the next regions in order moves up that many layers (exact);
- the last leg ends at the nearest point of the goal's disc: straight towards the goal from a node, or
  where a segment first enters the disc (exact);
- a route that only touches a region's circle and turns there does so at a circle point; each such point
  of the route found is then slid along its circle to its best place between its neighbours
  (`_ReachRoute._refine`), which makes it exact for that route. What remains is the chance that the
  spacing (29.5 cm at R = 1.5 m) hides a better route of another shape: against 512 points per circle, on
  the 200 held-out episodes of ``bench/bench_geodesics.py``, +0.3 mm at the median, +3.6 cm at p99 and
  +8.9 cm at most (``docs/geodesics.md``).

Every route the graph holds is feasible, so G_ref^R is never below the true minimum over routes in this
order (up to the visibility graph's own bound), and never above G_ref.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from longhot_mjx.errors import EpisodeError
from longhot_mjx.scenes.geodesics import Source, VisibilityGraph, segments_blocked

#: R (m): PICKUP and DROP reach, planar distance of centres (docs/task.md §4; `EnvConfig.pickup_radius`).
REACH = 1.5
#: Distances within this (m) of the least count as a tie in G_ref's greedy order (lowest index wins).
TIE = 1e-6
#: Points per region circle where a G_ref^R route may touch a region and turn.
CIRCLE_POINTS = 32
#: The circle points lie this much (m) inside R, so that they are within R after rounding.
_INSIDE = 1e-9
#: Angle (rad) by which the points where a circle meets an obstacle are moved off it, into the free space.
_NUDGE = 1e-7
#: Vertices closer than this (m) outside a region's circle get a circle point next to them.
_NEAR = 0.5
#: A segment may reach or leave a circle point up to this many spacings (as angles) inside the tangent.
_FACING_SPACINGS = 2.0
#: Angles tried at each zoom when a circle point of a route is moved to its best place.
_REFINE_STEPS = 33


@dataclasses.dataclass(frozen=True)
class Reference:
    """The reference routes of one episode.

    Attributes:
      g_ref: G_ref (m); order: the targets' indices in its visiting order; legs: float64 ``(K + 2,)`` its
      legs (start-container, container-first target, ..., last target-goal); g_ref_r: G_ref^R (m).
    """

    g_ref: float
    order: tuple[int, ...]
    legs: np.ndarray
    g_ref_r: float


def greedy_order(first: np.ndarray, pairs: np.ndarray) -> tuple[int, ...]:
    """The greedy visiting order: from the container, repeatedly the closest remaining target.

    Args:
      first: float ``(K,)`` distances from the container to each target.
      pairs: float ``(K, K)`` target-to-target distances.
    Returns:
      the K target indices in order (ties within `TIE` go to the lowest index).
    Raises:
      EpisodeError: if no remaining target is reachable.
    """
    remaining = list(range(len(first)))
    order: list[int] = []
    cand = np.asarray(first, np.float64)
    while remaining:
        d = cand[remaining]
        if not np.any(np.isfinite(d)):
            raise EpisodeError("G_ref: a target is unreachable")
        best = remaining[int(np.flatnonzero(d <= d.min() + TIE)[0])]
        order.append(best)
        remaining.remove(best)
        cand = np.asarray(pairs[best], np.float64)
    return tuple(order)


def is_greedy(order: Sequence[int], first: np.ndarray, pairs: np.ndarray) -> bool:
    """Whether `order` picks, at every step, a target within `TIE` of the closest remaining one."""
    remaining = set(range(len(first)))
    cand = np.asarray(first, np.float64)
    for j in order:
        if j not in remaining or cand[j] > min(cand[r] for r in remaining) + TIE:
            return False
        remaining.discard(j)
        cand = np.asarray(pairs[j], np.float64)
    return not remaining


def distance_table(
    graph: VisibilityGraph, points: np.ndarray, sources: dict[int, Source] | None = None
) -> np.ndarray:
    """float64 ``(M, M)`` geodesic distances among `points` ``(M, 2)`` (symmetric, zero diagonal).

    Entry (i, j), i < j, comes from point i's Dijkstra; `sources` maps point indices to `Source`s already
    computed (they are used, and the new ones added).
    """
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    m = len(pts)
    sources = {} if sources is None else sources
    for i in range(m - 1):
        if i not in sources:
            sources[i] = graph.source(pts[i])
    d = graph.distances([sources[i] for i in range(m - 1)], pts)
    out = np.zeros((m, m))
    upper = np.triu_indices(m, 1)
    out[upper] = d[upper]
    return out + out.T


def compute_reference(
    graph: VisibilityGraph,
    start: np.ndarray,
    container: np.ndarray,
    targets: np.ndarray,
    goal: np.ndarray,
    reach: float = REACH,
    table: np.ndarray | None = None,
) -> Reference:
    """G_ref, its order and G_ref^R of one episode.

    Args:
      start, container, goal: float ``(2,)``; targets: float ``(K, 2)``.
      table: `distance_table` of ``[start, container, *targets, goal]`` when already known.
    Raises:
      EpisodeError: if some leg is unreachable.
    """
    targets = np.asarray(targets, np.float64).reshape(-1, 2)
    k = len(targets)
    pts = np.vstack([start, container, targets, goal])
    d = distance_table(graph, pts) if table is None else table
    order = greedy_order(d[1, 2 : 2 + k], d[2 : 2 + k, 2 : 2 + k])
    stops = [0, 1, *(2 + j for j in order), 2 + k]
    legs = np.array([d[a, b] for a, b in zip(stops[:-1], stops[1:], strict=True)])
    if not np.all(np.isfinite(legs)):
        raise EpisodeError("G_ref: some leg of the route is unreachable")
    centres = pts[stops[1:]]
    g_ref_r = reach_route_length(graph, pts[0], centres, reach)
    return Reference(float(legs.sum()), order, legs, min(g_ref_r, float(legs.sum())))


# ---------------------------------------------------------------------------------------------------------
# G_ref^R


def _disc_intervals(a: np.ndarray, b: np.ndarray, centres: np.ndarray, reach: float):
    """Where segments ``a -> b`` ``(E, 2)`` lie within `reach` of each centre ``(n, 2)``.

    Returns:
      (t_in, t_out) float ``(E, n)`` clipped to [0, 1]; the segment misses a disc where t_in > t_out.
    """
    d = b - a
    f = a[:, None, :] - centres[None]
    qa = np.einsum("ek,ek->e", d, d)[:, None]
    qb = 2 * np.einsum("enk,ek->en", f, d)
    qc = np.einsum("enk,enk->en", f, f) - reach * reach
    disc = qb * qb - 4 * qa * qc
    moving = qa > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        t0 = np.where(moving, (-qb - root) / (2 * qa), np.where(qc <= 0, 0.0, np.inf))
        t1 = np.where(moving, (-qb + root) / (2 * qa), np.where(qc <= 0, 1.0, -np.inf))
    miss = moving & (disc < 0)
    return np.where(miss, np.inf, np.maximum(t0, 0.0)), np.where(miss, -np.inf, np.minimum(t1, 1.0))


def _advance(t_in: np.ndarray, t_out: np.ndarray, layer: int | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The layer reached along each segment that starts having visited `layer` regions (int or ``(E,)``).

    Region j (0-based) counts if the segment meets it at or after the point where it met the region
    before (and every region before it counted). Returns (new layer int ``(E,)``, the parameter where the
    last counted region is first met).
    """
    n = t_in.shape[1]
    layer = np.broadcast_to(np.asarray(layer), (len(t_in),))
    new = layer.copy()
    tau = np.zeros(len(t_in))
    going = np.ones(len(t_in), bool)
    for j in range(int(layer.min(initial=n)), n):
        active = j >= layer
        ok = (t_in[:, j] <= t_out[:, j]) & (t_out[:, j] >= tau)
        step = going & active & ok
        going &= ~active | ok
        tau = np.where(step, np.maximum(tau, t_in[:, j]), tau)
        new = np.where(step, j + 1, new)
    return new, tau


def _min_graph(rows: list, cols: list, weights: list, size: int) -> sp.csr_matrix:
    """CSR ``(size, size)`` of directed edges, the least weight where an edge is given twice."""
    r, c, w = (np.concatenate(x) for x in (rows, cols, weights))
    key = r.astype(np.int64) * size + c
    order = np.lexsort((w, key))
    key, w = key[order], w[order]
    first = np.ones(len(key), bool)
    first[1:] = key[1:] != key[:-1]
    key, w = key[first], w[first]
    # Zero-length steps (a segment that meets its region where it starts) keep a positive weight so the
    # sparse graph holds them.
    return sp.csr_matrix((np.maximum(w, 1e-12), (key // size, key % size)), (size, size))


def _circle_meets_obstacles(
    centres: np.ndarray, radius: float, boxes: np.ndarray, r: float
) -> list[np.ndarray]:
    """Per circle ``(centres[k], radius)``: float ``(A_k,)`` angles where it crosses a rounded rectangle's
    boundary.

    ``box ⊕ disc(r)`` has four straight sides (r outside the box's) and four quarter circles of radius r
    at the corners; both are intersected with the circles in closed form (arrays ``(n, B)``).
    """
    cx, cy = centres[:, 0, None], centres[:, 1, None]
    x0, y0, x1, y1 = (boxes[None, :, i] for i in range(4))
    pts, owner = [], []
    k = np.broadcast_to(np.arange(len(centres))[:, None], (len(centres), len(boxes)))
    for fixed, lo, hi, horizontal in (
        (y1 + r, x0, x1, True),
        (y0 - r, x0, x1, True),
        (x0 - r, y0, y1, False),
        (x1 + r, y0, y1, False),
    ):
        off = fixed - (cy if horizontal else cx)
        h2 = radius * radius - off * off
        h = np.sqrt(np.maximum(h2, 0.0))
        for sgn in (-1.0, 1.0):
            along = (cx if horizontal else cy) + sgn * h
            good = (h2 >= 0) & (along >= lo) & (along <= hi)
            f = np.broadcast_to(fixed, good.shape)
            xy = np.stack([along, f] if horizontal else [f, along], axis=-1)
            pts.append(xy[good])
            owner.append(k[good])
    for kx, ky, sx, sy in ((x0, y0, -1, -1), (x1, y0, 1, -1), (x0, y1, -1, 1), (x1, y1, 1, 1)):
        ex, ey = kx - cx, ky - cy
        dist = np.hypot(ex, ey)
        ok = (dist > 0) & (dist <= radius + r) & (dist >= abs(radius - r))
        safe = np.where(ok, dist, 1.0)
        along = (radius * radius - r * r + safe * safe) / (2 * safe)
        h = np.sqrt(np.maximum(radius * radius - along * along, 0.0))
        for sgn in (-1.0, 1.0):
            px = cx + (along * ex - sgn * h * ey) / safe
            py = cy + (along * ey + sgn * h * ex) / safe
            good = ok & (sx * (px - kx) >= 0) & (sy * (py - ky) >= 0)  # on this corner's arc
            pts.append(np.stack([px, py], axis=-1)[good])
            owner.append(k[good])
    xy, owner = np.concatenate(pts), np.concatenate(owner)
    ang = np.arctan2(xy[:, 1] - centres[owner, 1], xy[:, 0] - centres[owner, 0])
    return [ang[owner == i] for i in range(len(centres))]


def reach_route_length(
    graph: VisibilityGraph,
    start: np.ndarray,
    centres: np.ndarray,
    reach: float = REACH,
    circle_points: int = CIRCLE_POINTS,
) -> float:
    """Length of the shortest route from `start` that comes within `reach` of each of `centres` in turn.

    See the module docstring. `centres` float ``(n, 2)``: the container, the targets in order, the goal.

    Raises:
      EpisodeError: if no such route exists.
    """
    start = graph.check_free(start, "route start")[0]
    centres = np.asarray(centres, np.float64).reshape(-1, 2)
    n = len(centres)
    layer0 = int(_advance(*_disc_intervals(start[None], start[None], centres, reach), 0)[0][0])
    if layer0 == n:
        return 0.0
    return _ReachRoute(graph, start, centres, reach, circle_points, layer0).solve()


class _ReachRoute:
    """The layered graph of `reach_route_length` for one start and sequence of regions, and its solution.

    Nodes: the visibility graph's vertices, the start (index ``nv``), then points on the circle of every
    region but the last: evenly spaced, and just either side of where the circle meets an obstacle (the
    region has a corner there, and a thin piece of a region may lie between two such points). A circle
    point of region k is a node of one layer only, k + 1 plus the number of the next regions that hold it
    too: it is where region k is touched. A layered node is ``layer * nodes + node``; the nodes of layer
    n lead to the sink at no cost.
    """

    def __init__(self, graph: VisibilityGraph, start, centres, reach, circle_points, layer0):
        self.graph, self.centres, self.reach, self.layer0 = graph, centres, reach, layer0
        self.n = len(centres)
        self.rad = reach - _INSIDE
        self.spacing = 2 * math.pi / circle_points
        even = self.spacing * np.arange(circle_points)
        ang, region = [], []
        meets = _circle_meets_obstacles(centres[:-1], self.rad, graph.boxes, graph.radius)
        for k, meet in enumerate(meets):
            # Where a vertex just outside the circle is nearest to it: a route bending there touches the
            # region close by, and the even spacing would be coarse next to it.
            rel = graph.vertices - centres[k]
            gap = np.hypot(*rel.T)
            near = (gap > reach) & (gap < reach + _NEAR)
            close = np.arctan2(rel[near, 1], rel[near, 0])
            ang.append(np.concatenate([even, meet - _NUDGE, meet + _NUDGE, close]))
            region.append(np.full(len(ang[-1]), k))
        ang = np.concatenate(ang) if ang else np.zeros(0)
        region = np.concatenate(region) if region else np.zeros(0, int)
        circ = centres[region] + self.rad * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        keep = graph.free_mask(circ)
        self.nv = nv = graph.num_vertices
        self.pos = np.vstack([graph.vertices, start[None], circ[keep]])
        self.nodes = len(self.pos)
        self.angle = np.concatenate([np.zeros(nv + 1), ang[keep]])
        self.region = np.concatenate([np.full(nv + 1, -1), region[keep]])
        # The layer of a circle point: its region and every later one that holds it, consecutively.
        self.node_layer = np.full(self.nodes, -1)
        here = self.pos[nv + 1 :]
        self.node_layer[nv + 1 :] = _advance(*_disc_intervals(here, here, centres, reach), region[keep])[0]
        # Unit outward normals at circle points (0 elsewhere), and how far a segment may turn in past them.
        self.normal = np.where(
            (self.region >= 0)[:, None], (self.pos - centres[np.maximum(self.region, 0)]) / self.rad, 0.0
        )
        self.slack = math.sin(_FACING_SPACINGS * self.spacing)

    def _facing(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """A route touches a circle from outside: segments leave and reach circle points outwards, or
        within `_FACING_SPACINGS` circle spacings of the tangent there (a route that only grazes a region
        touches it between two circle points, and gets there through the nearer one)."""
        d = self.pos[b] - self.pos[a]
        tol = self.slack * np.hypot(d[:, 0], d[:, 1])
        return (np.einsum("ek,ek->e", d, self.normal[a]) >= -tol) & (
            np.einsum("ek,ek->e", d, self.normal[b]) <= tol
        )

    def _segments(self) -> tuple[np.ndarray, np.ndarray]:
        """Directed segments (from, to): vertex-vertex edges; the start and the circle points to the
        vertices they see (and back, for circle points); the start to the circle points of the regions not
        yet visited; circle points to those of later regions. Only free segments that face the circles they
        touch (`_facing`)."""
        g, nv, pos, reg = self.graph, self.nv, self.pos, self.region
        pi, vi, _ = g.visible(pos[nv:], self.normal[nv:], self.slack)
        pi = pi + nv
        c_nodes = np.arange(nv + 1, self.nodes)
        ci, cj = np.nonzero(reg[c_nodes][:, None] < reg[c_nodes][None, :])
        first = c_nodes[reg[c_nodes] >= self.layer0]
        xa = np.concatenate([np.full(len(first), nv), c_nodes[ci]])
        xb = np.concatenate([first, c_nodes[cj]])
        ok = self._facing(xa, xb)
        xa, xb = xa[ok], xb[ok]
        free = ~segments_blocked(pos[xa], pos[xb], g.boxes, g.radius)
        back = pi != nv
        ea = np.concatenate([g._rows, pi, vi[back], xa[free]])
        eb = np.concatenate([g._cols, vi, pi[back], xb[free]])
        return ea, eb

    def _radial(self, a: np.ndarray) -> np.ndarray:
        """float ``(E,)``: length of the straight way from points `a` to the goal's disc (inf: blocked)."""
        goal = self.centres[-1]
        gap = np.hypot(*(a - goal).T)
        out = gap > self.reach
        foot = goal + (a - goal) * (self.reach / np.where(out, gap, 1.0))[:, None]
        ok = out & ~segments_blocked(a, foot, self.graph.boxes, self.graph.radius)
        return np.where(ok, gap - self.reach, np.inf)

    def solve(self) -> float:
        n, nodes, pos, layer = self.n, self.nodes, self.pos, self.node_layer
        ea, eb = self._segments()
        length = np.hypot(*(pos[eb] - pos[ea]).T)
        t_in, t_out = _disc_intervals(pos[ea], pos[eb], self.centres, self.reach)
        sink = nodes * (n + 1)
        rows, cols, weights = [], [], []
        for m in range(self.layer0, n):
            new, tau = _advance(t_in, t_out, m)
            use = ((layer[ea] < 0) | (layer[ea] == m)) & ((layer[eb] < 0) | (layer[eb] == new))
            # A segment that reaches the last region ends where it enters it.
            rows.append(m * nodes + ea[use])
            cols.append(new[use] * nodes + eb[use])
            weights.append(np.where(new[use] == n, tau[use], 1.0) * length[use])
        ends = np.flatnonzero(layer < 0)
        rows.append(n * nodes + ends)
        cols.append(np.full(len(ends), sink))
        weights.append(np.zeros(len(ends)))
        # The last leg straight towards the goal's centre, from a node of layer n - 1 outside its disc.
        cand = np.flatnonzero((layer < 0) | (layer == n - 1))
        gap = self._radial(pos[cand])
        ok = np.isfinite(gap)
        rows.append((n - 1) * nodes + cand[ok])
        cols.append(np.full(int(ok.sum()), sink))
        weights.append(gap[ok])
        g = _min_graph(rows, cols, weights, sink + 1)
        source = self.layer0 * nodes + self.nv
        dist, pred = dijkstra(g, directed=True, indices=source, return_predecessors=True)
        if not math.isfinite(dist[sink]):
            raise EpisodeError("G_ref^R: no route reaches every region in turn")
        route = []
        at = int(pred[sink])
        while at != source:
            route.append(divmod(at, nodes))
            at = int(pred[at])
        route.append(divmod(source, nodes))
        return self._refine(route[::-1])

    # -- the touching points, made exact -------------------------------------------------------------

    def _steps(self, a: np.ndarray, m: np.ndarray, b: np.ndarray, m_b: np.ndarray) -> np.ndarray:
        """float ``(E,)`` costs of steps from points `a` at layers `m` to points `b` that must reach layers
        `m_b` (``inf`` where a step is not free or reaches another layer); where `m_b` is -1 the step is
        the straight last leg from `a` to the goal's disc instead (`b` is ignored)."""
        last = m_b < 0
        goal = self.centres[-1]
        gap = np.hypot(*(a - goal).T)
        foot = goal + (a - goal) * (self.reach / np.where(gap > 0, gap, 1.0))[:, None]
        b = np.where(last[:, None], foot, b)
        t_in, t_out = _disc_intervals(a, b, self.centres, self.reach)
        new, tau = _advance(t_in, t_out, m)
        cost = np.where(new == self.n, tau, 1.0) * np.hypot(*(b - a).T)
        ok = np.where(last, gap > self.reach, new == m_b)
        ok &= ~segments_blocked(a, b, self.graph.boxes, self.graph.radius)
        return np.where(ok, np.where(last, gap - self.reach, cost), np.inf)

    def _refine(self, route: list[tuple[int, int]]) -> float:
        """Slide each circle point of the route along its circle to its best place between its neighbours.

        The route's length is stationary at a true touching point, so the circle points' spacing costs a
        second-order error, except where a neighbour lies close to the circle; zooming in three times on
        `_REFINE_STEPS` angles removes it. Circle points next to each other on the route take turns; the
        others move at once, their neighbours staying put. Every step stays free, so the route
        stays feasible.
        """
        pts = np.array([self.pos[node] for _, node in route])
        lay = np.array([m for m, _ in route])
        # The layer each step must reach; -1 marks the straight last leg to the goal's disc.
        to = np.append(lay[1:], -1) if lay[-1] == self.n - 1 else lay[1:]
        bounce = np.array([i for i, (_, node) in enumerate(route) if self.region[node] >= 0], int)
        angle = self.angle[[route[i][1] for i in bounce]]
        region = self.region[[route[i][1] for i in bounce]]
        adjacent = bool(np.any(np.diff(bounce) == 1))
        groups = [bounce % 2 == 0, bounce % 2 == 1] if adjacent else [np.ones(len(bounce), bool)]
        s = _REFINE_STEPS + 1  # candidates per point: the grid, then where it is now
        for group in groups:
            sel = np.flatnonzero(group)
            if len(sel) == 0:
                continue
            idx, width = bounce[sel], self.spacing
            for _ in range(3):
                phi = angle[sel, None] + np.linspace(-width, width, _REFINE_STEPS)[None]
                ring = self.rad * np.stack([np.cos(phi), np.sin(phi)], -1)
                cand = np.concatenate([self.centres[region[sel], None] + ring, pts[idx, None]], axis=1)
                cand = cand.reshape(-1, 2)
                i = np.repeat(idx, s)
                # Into each candidate from the point before, and out of it to the next (or the goal's disc).
                has_next = i < len(to)
                j = i[has_next]
                a = np.concatenate([pts[i - 1], cand[has_next]])
                b = np.concatenate([cand, pts[np.minimum(j + 1, len(pts) - 1)]])
                m = np.concatenate([lay[i - 1], lay[j]])
                m_b = np.concatenate([lay[i], to[j]])
                steps = self._steps(a, m, b, m_b)
                cost = steps[: len(i)].copy()
                cost[has_next] += steps[len(i) :]
                cost = np.where(self.graph.free_mask(cand), cost, np.inf).reshape(len(idx), s)
                best = np.argmin(cost, axis=1)
                moved = (best < s - 1) & (cost[np.arange(len(idx)), best] < cost[:, -1])
                pts[idx[moved]] = cand.reshape(len(idx), s, 2)[moved, best[moved]]
                angle[sel[moved]] = phi[moved, best[moved]]
                width *= 4 / _REFINE_STEPS
        ends = np.minimum(np.arange(1, len(to) + 1), len(pts) - 1)
        return float(self._steps(pts[: len(to)], lay[: len(to)], pts[ends], to).sum())

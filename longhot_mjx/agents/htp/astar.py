"""HTP's low-level controller: A* on the explored map to a point goal, then discrete actions along the path
(host-only, NumPy + pyastar2d; paper §3.1.4, docs/task.md §7).

Planning (`plan_path`) runs on a `mapping.MapWindow` (the crop of the explored map around the seen cells),
all positions in the odometry (map) frame:

* Costs (`cost_map`): pyastar2d's A* charges the weight of the cell a move enters, the same for straight
  and diagonal moves (8-connected by default), so a path costs the sum of the weights of the cells it
  enters. Traversable cells (known free and not inflated, see `mapping`) weigh 1, plus up to
  ``clearance_cost`` on cells closer than ``clearance_range`` to an inflated cell, falling linearly with
  the distance, which keeps paths off walls where there is room. Occupied and inflated cells are blocked.
  *Unknown cells are blocked by default*: HTP's controller reaches goals "from within the explored
  regions" (frontier points, graph nodes), and the agent sees where it goes since it walks where it looks;
  with ``unknown_cost`` set they are passable at that weight instead (optimistic planning).
* Start: the agent's cell, or the nearest passable cell when the agent stands in a blocked one (nearer to a
  wall than the inflated map allows, which the 0.1 m cells can make happen).
* Goal: its cell if it is reachable from the start; otherwise (blocked, unknown, on an object, outside the
  window) the nearest reachable cell by Euclidean distance, and the plan says it was *snapped*.
* Ties: straight and diagonal moves costing the same, many cell paths are equally cheap and pyastar2d
  returns an arbitrary, often zig-zagging one; a small ``straightness`` weight per metre off the straight
  start-goal segment makes it return the straightest.

Following (`PointNavController`): each step, the path point nearest the agent marks its progress; the
*waypoint* is the farthest path point at most ``lookahead`` metres further along the path that the agent
sees in a straight line over passable cells (the goal itself when it is that point), which cuts the
corners of the cell path. The agent turns towards the waypoint (TURN_LEFT
when it lies to the left, counter-clockwise) until it is within ``heading_tolerance_deg`` (15 degrees:
half a turn, so a heading always exists), then goes FORWARD. It re-plans when the goal changes, after a
collision, when a cell of the remaining path stops being passable, when it is farther than
``max_deviation`` from the path, and every ``replan_every`` steps. A collision (a FORWARD that did not
move the agent) also marks an obstacle on the map one agent radius beyond the blocked step, so the next
plan goes around what the depth did not show. The goal is *reached* within ``goal_tolerance`` metres; a
snapped goal is re-planned once on arrival (the map may now show a way on) before the controller reports
it reached with ``snapped=True``.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pyastar2d

from longhot_mjx.agents.htp.mapping import FREE, UNKNOWN, ExploredMap, MapWindow, label_components
from longhot_mjx.env.config import FORWARD, TURN_LEFT, TURN_RIGHT

#: Statuses of a `NavStep`.
MOVING, REACHED, UNREACHABLE = "moving", "reached", "unreachable"


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """How `plan_path` weighs cells (lengths in metres).

    Attributes:
      allow_diagonal: 8-connected moves (else 4-connected).
      unknown_cost: weight of an unknown cell, or None (default) for unknown cells blocked.
      clearance_cost: the most weight added to a cell next to an inflated cell.
      clearance_range: cells farther than this from every inflated cell get no added weight.
      max_snap: a goal farther than this from every reachable cell is unreachable (None: no limit).
      straightness: weight added per metre a cell lies off the straight segment from start to goal, to
        break pyastar2d's ties between equally cheap cell paths in favour of the straightest (a path
        then costs at most this much per cell and metre of deviation more than the cheapest).
    """

    allow_diagonal: bool = True
    unknown_cost: float | None = None
    clearance_cost: float = 2.0
    clearance_range: float = 0.4
    max_snap: float | None = None
    straightness: float = 0.01

    def __post_init__(self) -> None:
        if self.unknown_cost is not None and not self.unknown_cost >= 1:
            raise ValueError(f"unknown_cost must be >= 1 (or None), got {self.unknown_cost}")
        if self.clearance_cost < 0 or self.clearance_range < 0:
            raise ValueError("clearance_cost and clearance_range must be >= 0")
        if self.max_snap is not None and self.max_snap < 0:
            raise ValueError(f"max_snap must be >= 0 (or None), got {self.max_snap}")
        if self.straightness < 0:
            raise ValueError(f"straightness must be >= 0, got {self.straightness}")


@dataclasses.dataclass(frozen=True)
class Plan:
    """A planned path.

    Attributes:
      cells: int64 ``(P, 2)`` local ``(iy, ix)`` cells of `window`, start first, goal last (P >= 1).
      points: float64 ``(P, 2)`` map-frame centres of `cells`.
      goal_xy: float64 ``(2,)`` where the path leads: the goal itself, or the snapped cell's centre.
      snapped: the goal was not reachable and was moved to the nearest reachable cell.
      start_snapped: the agent's cell was blocked and the path starts at the nearest passable cell.
      cost: sum of the weights of the cells entered (pyastar2d's path cost).
      length: metres along the cell centres.
      window: the `MapWindow` it was planned on.
    """

    cells: np.ndarray
    points: np.ndarray
    goal_xy: np.ndarray
    snapped: bool
    start_snapped: bool
    cost: float
    length: float
    window: MapWindow


def _free_and_passable(window: MapWindow, config: PlannerConfig) -> tuple[np.ndarray, np.ndarray]:
    free = ~window.inflated & (window.state == FREE)
    if config.unknown_cost is None:
        return free, free
    return free, free | (~window.inflated & (window.state == UNKNOWN))


def passable_cells(window: MapWindow, config: PlannerConfig | None = None) -> np.ndarray:
    """bool ``(h, w)``: the cells `cost_map` leaves finite, without its clearance costs (cheaper)."""
    return _free_and_passable(window, config or PlannerConfig())[1]


def cost_map(window: MapWindow, config: PlannerConfig | None = None) -> np.ndarray:
    """float32 ``(h, w)`` cell weights (>= 1) for pyastar2d, ``inf`` where blocked (see module docstring)."""
    config = config or PlannerConfig()
    free, passable = _free_and_passable(window, config)
    weights = np.full(window.shape, np.inf, np.float32)
    weights[free] = 1.0
    if config.unknown_cost is not None:
        weights[passable & ~free] = config.unknown_cost
    if config.clearance_cost > 0 and config.clearance_range > 0 and window.inflated.any():
        dist = cv2.distanceTransform((~window.inflated).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        dist = dist * window.cell_size
        extra = config.clearance_cost * np.clip(1.0 - dist / config.clearance_range, 0.0, 1.0)
        weights[passable] += extra[passable].astype(np.float32)
    return weights


def astar(weights: np.ndarray, start: tuple[int, int], goal: tuple[int, int], allow_diagonal: bool = True):
    """pyastar2d's A*: int64 ``(P, 2)`` cells from `start` to `goal` (both ``(iy, ix)``), or None.

    Args:
      weights: float32 ``(h, w)`` >= 1, ``inf`` for blocked cells; entering a cell costs its weight.
    """
    weights = np.ascontiguousarray(weights, np.float32)
    for name, c in (("start", start), ("goal", goal)):
        if not (0 <= c[0] < weights.shape[0] and 0 <= c[1] < weights.shape[1]):
            raise ValueError(f"{name} cell {tuple(c)} lies outside the {weights.shape} grid")
        if not np.isfinite(weights[c[0], c[1]]):
            raise ValueError(f"{name} cell {tuple(c)} is blocked")
    path = pyastar2d.astar_path(
        weights, (int(start[0]), int(start[1])), (int(goal[0]), int(goal[1])), allow_diagonal
    )
    return None if path is None else np.asarray(path, np.int64).reshape(-1, 2)


def path_cost(weights: np.ndarray, cells: np.ndarray) -> float:
    """Sum of the weights of the cells a path enters (every cell but the first)."""
    cells = np.asarray(cells)
    return float(np.sum(weights[cells[1:, 0], cells[1:, 1]], dtype=np.float64))


def _nearest(cells: np.ndarray, window: MapWindow, xy: np.ndarray) -> tuple[np.ndarray, float]:
    d = np.hypot(*(window.to_world(cells) - xy).T)
    i = int(np.argmin(d))
    return cells[i], float(d[i])


def _segment_distance(window: MapWindow, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """float32 ``(h, w)`` metres from each cell centre to the segment between cells `a` and `b`."""
    h, w = window.shape
    ys = (np.arange(h, dtype=np.float64) - a[0])[:, None]
    xs = (np.arange(w, dtype=np.float64) - a[1])[None, :]
    dy, dx = float(b[0] - a[0]), float(b[1] - a[1])
    length2 = dy * dy + dx * dx
    t = np.clip((ys * dy + xs * dx) / length2, 0.0, 1.0) if length2 > 0 else np.zeros((h, w))
    return (np.hypot(ys - t * dy, xs - t * dx) * window.cell_size).astype(np.float32)


def plan_path(
    window: MapWindow,
    start_xy: np.ndarray,
    goal_xy: np.ndarray,
    config: PlannerConfig | None = None,
    weights: np.ndarray | None = None,
) -> Plan | None:
    """A* from map-frame `start_xy` to `goal_xy` (both ``(2,)``) on `window`; None if nothing is passable
    around the start or the goal is farther than ``max_snap`` from every reachable cell.

    `weights`: ``cost_map(window, config)`` if already computed (it is not checked)."""
    config = config or PlannerConfig()
    start_xy = np.asarray(start_xy, np.float64).reshape(2)
    goal_xy = np.asarray(goal_xy, np.float64).reshape(2)
    if not (np.isfinite(start_xy).all() and np.isfinite(goal_xy).all()):
        raise ValueError("start and goal must be finite")
    if weights is None:
        weights = cost_map(window, config)
    passable = np.isfinite(weights)
    if not passable.any():
        return None
    start = window.to_cell(start_xy)
    start_snapped = not (window.contains(start) and passable[start[0], start[1]])
    if start_snapped:
        start, _ = _nearest(np.argwhere(passable), window, start_xy)
    labels = label_components(passable, diagonal=config.allow_diagonal)
    goal = window.to_cell(goal_xy)
    snapped = not (window.contains(goal) and labels[goal[0], goal[1]] == labels[start[0], start[1]])
    end_xy = goal_xy
    if snapped:
        goal, dist = _nearest(np.argwhere(labels == labels[start[0], start[1]]), window, goal_xy)
        if config.max_snap is not None and dist > config.max_snap:
            return None
        end_xy = window.to_world(goal)
    search = weights
    if config.straightness > 0:
        search = weights + np.float32(config.straightness) * _segment_distance(window, start, goal)
    cells = astar(search, tuple(start), tuple(goal), config.allow_diagonal)
    if cells is None:  # cannot happen within one component; kept as a guard against a library change
        return None
    steps = np.abs(np.diff(cells, axis=0))
    return Plan(
        cells=cells,
        points=window.to_world(cells),
        goal_xy=np.asarray(end_xy, np.float64),
        snapped=bool(snapped),
        start_snapped=bool(start_snapped),
        cost=path_cost(weights, cells),
        length=float(np.hypot(steps[:, 0], steps[:, 1]).sum() * window.cell_size),
        window=window,
    )


def segment_clear(
    passable: np.ndarray, window: MapWindow, a_xy: np.ndarray, b_xy: np.ndarray, free_start: float = 0.0
) -> bool:
    """Whether the straight segment from `a_xy` to `b_xy` (map frame) crosses passable cells only.

    Samples every half cell. Blocked samples within `free_start` metres of `a_xy` are allowed when they
    come before every passable one (leaving a blocked cell the agent stands in).
    """
    a, b = np.asarray(a_xy, np.float64), np.asarray(b_xy, np.float64)
    length = float(np.hypot(*(b - a)))
    n = max(2, int(math.ceil(length / (window.cell_size / 2))) + 1)
    s = np.linspace(0.0, 1.0, n)
    pts = a + s[:, None] * (b - a)
    cells = window.to_cell(pts)
    inside = window.contains(cells)
    ok = np.zeros(n, bool)
    ok[inside] = passable[cells[inside, 0], cells[inside, 1]]
    if ok.all():
        return True
    first = int(np.argmax(ok)) if ok.any() else n
    lead_ok = s[first - 1] * length <= free_start if first > 0 else True
    return bool(ok[first:].all() and first < n and lead_ok)


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """How `PointNavController` follows plans (metres, degrees, steps).

    Attributes:
      forward_step, turn_degrees: the env's motion (`env.config.EnvConfig` defaults).
      heading_tolerance_deg: go FORWARD when the waypoint lies within this many degrees of the heading.
      lookahead: farthest distance along the path a waypoint may be.
      goal_tolerance: the goal is reached within this distance.
      replan_every: re-plan at least this often (steps).
      max_deviation: re-plan when the agent is farther than this from its path.
      mark_collisions: mark an obstacle on the map where a FORWARD was blocked.
      window_margin: margin of the map window planned on (see `ExploredMap.window`).
    """

    forward_step: float = 0.25
    turn_degrees: float = 30.0
    heading_tolerance_deg: float = 15.0
    lookahead: float = 1.0
    goal_tolerance: float = 0.3
    replan_every: int = 10
    max_deviation: float = 0.5
    mark_collisions: bool = True
    window_margin: float = 1.0

    def __post_init__(self) -> None:
        if self.forward_step <= 0 or self.turn_degrees <= 0 or self.lookahead <= 0:
            raise ValueError("forward_step, turn_degrees and lookahead must be positive")
        if not 0 < self.heading_tolerance_deg < 180:
            raise ValueError(f"heading_tolerance_deg must be in (0, 180), got {self.heading_tolerance_deg}")
        if self.heading_tolerance_deg < self.turn_degrees / 2:
            raise ValueError("heading_tolerance_deg below half a turn: some waypoints could never be faced")
        if self.goal_tolerance <= 0 or self.replan_every < 1 or self.max_deviation <= 0:
            raise ValueError("goal_tolerance and max_deviation must be positive, replan_every >= 1")


@dataclasses.dataclass(frozen=True)
class NavStep:
    """One decision of the controller.

    Attributes:
      action: `env.config.FORWARD`, `TURN_LEFT` or `TURN_RIGHT`; None when reached or unreachable.
      status: `MOVING`, `REACHED` or `UNREACHABLE`.
      snapped: the plan leads to a snapped goal (with `REACHED`: the nearest reachable point was reached,
        not the goal itself).
      waypoint: float64 ``(2,)`` map-frame point steered to (None unless moving).
      plan: the plan followed (None when unreachable).
      collided: the previous FORWARD was blocked.
    """

    action: int | None
    status: str
    snapped: bool = False
    waypoint: np.ndarray | None = None
    plan: Plan | None = None
    collided: bool = False


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def face_heading(yaw: float, heading: float, tolerance_deg: float = 15.0) -> int | None:
    """The turn towards `heading` (rad, map frame) from `yaw`: `TURN_LEFT` when it lies counter-clockwise,
    `TURN_RIGHT` otherwise, None once within `tolerance_deg` (e.g. to face a node-direction's centre)."""
    err = _wrap(float(heading) - float(yaw))
    if abs(err) <= math.radians(tolerance_deg) + 1e-6:
        return None
    return TURN_LEFT if err > 0 else TURN_RIGHT


class PointNavController:
    """Drives the agent to a map-frame point with FORWARD / TURN_LEFT / TURN_RIGHT (host-only).

    Use: `set_goal`, then every step, after folding the step's observation into the map,
    ``nav = controller.step(explored_map, obs["odometry"])`` and send ``nav.action`` unless it is None.
    """

    def __init__(self, planner: PlannerConfig | None = None, config: ControllerConfig | None = None):
        self.planner = planner or PlannerConfig()
        self.config = config or ControllerConfig()
        self.reset()

    def reset(self) -> None:
        """Forget the goal, the plan and the last action (a new episode)."""
        self._goal: np.ndarray | None = None
        self._plan: Plan | None = None
        self._path_global: np.ndarray | None = None
        self._progress = 0
        self._since_plan = 0
        self._last_action: int | None = None
        self._last_pose: np.ndarray | None = None

    @property
    def goal(self) -> np.ndarray | None:
        """float64 ``(2,)`` the current map-frame goal, or None."""
        return None if self._goal is None else self._goal.copy()

    @property
    def plan(self) -> Plan | None:
        return self._plan

    def set_goal(self, goal_xy: np.ndarray) -> None:
        """Aim at map-frame `goal_xy` ``(2,)``; a goal other than the current one drops the plan."""
        g = np.asarray(goal_xy, np.float64).reshape(-1)
        if g.shape != (2,) or not np.isfinite(g).all():
            raise ValueError(f"goal must be 2 finite numbers, got {np.asarray(goal_xy).tolist()}")
        if self._goal is None or float(np.hypot(*(g - self._goal))) > 1e-9:
            self._goal = g
            self._plan = None

    def _replan(self, window: MapWindow, xy: np.ndarray, weights: np.ndarray | None = None) -> None:
        assert self._goal is not None
        self._plan = plan_path(window, xy, self._goal, self.planner, weights)
        self._path_global = None if self._plan is None else window.to_global(self._plan.cells)
        self._progress = 0
        self._since_plan = 0

    def _path_blocked(self, window: MapWindow, passable: np.ndarray) -> bool:
        assert self._path_global is not None
        cells = window.to_local(self._path_global[self._progress :])
        inside = window.contains(cells)
        if not inside.all():
            return True
        return not passable[cells[:, 0], cells[:, 1]].all()

    def step(self, explored_map: ExploredMap, odometry: np.ndarray, collided: bool | None = None) -> NavStep:
        """The next action towards the goal.

        Args:
          explored_map: the map, already updated with this step's observation (collisions are marked
            on it when ``config.mark_collisions``).
          odometry: float ``(3,)`` the agent's map-frame ``(x, y, yaw)``.
          collided: whether the previous FORWARD was blocked (the env's ``collided``). None infers it
            from the odometry: the controller's last action was FORWARD and the pose did not change. Pass
            it explicitly when other modules may act between two calls (or `reset` the controller).
        """
        if self._goal is None:
            raise ValueError("PointNavController.step before set_goal")
        pose = np.asarray(odometry, np.float64).reshape(-1)
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise ValueError(f"odometry must be 3 finite numbers, got {np.asarray(odometry).tolist()}")
        cfg = self.config
        xy, yaw = pose[:2], float(pose[2])
        if collided is None:
            last = self._last_pose
            collided = (
                self._last_action == FORWARD
                and last is not None
                and float(np.hypot(*(xy - last[:2]))) < 1e-3
                and abs(_wrap(yaw - last[2])) < 1e-6
            )
        collided = bool(collided) and self._last_action == FORWARD
        if collided and cfg.mark_collisions:
            reach = cfg.forward_step + explored_map.config.agent_radius
            explored_map.mark_obstacle(xy + reach * np.array([math.cos(yaw), math.sin(yaw)]))

        window = explored_map.window(cfg.window_margin)
        # The weights (a distance transform of the window) only when a plan is made; every step needs
        # only which cells are passable.
        passable = passable_cells(window, self.planner)
        self._since_plan += 1
        replanned = False
        if (
            self._plan is None
            or collided
            or self._since_plan >= cfg.replan_every
            or self._path_blocked(window, passable)
        ):
            self._replan(window, xy)
            replanned = True
        if self._plan is not None and not replanned:
            if self._deviation(window, xy) > cfg.max_deviation:
                self._replan(window, xy)
                replanned = True
        if self._plan is None:
            return self._emit(None, UNREACHABLE, pose, collided=collided)

        if float(np.hypot(*(self._plan.goal_xy - xy))) <= cfg.goal_tolerance:
            if self._plan.snapped and not replanned:  # the map may now show a way further
                self._replan(window, xy)
                if self._plan is None:
                    return self._emit(None, UNREACHABLE, pose, collided=collided)
            if float(np.hypot(*(self._plan.goal_xy - xy))) <= cfg.goal_tolerance:
                return self._emit(None, REACHED, pose, snapped=self._plan.snapped, collided=collided)

        waypoint = self._waypoint(window, passable, xy, explored_map.config.agent_radius)
        bearing = math.atan2(waypoint[1] - xy[1], waypoint[0] - xy[0])
        turn = face_heading(yaw, bearing, cfg.heading_tolerance_deg)
        action = FORWARD if turn is None else turn
        return self._emit(action, MOVING, pose, waypoint=waypoint, collided=collided)

    def _emit(self, action, status, pose, *, snapped=False, waypoint=None, collided=False) -> NavStep:
        self._last_action = action
        self._last_pose = pose.copy()
        plan = self._plan
        return NavStep(
            action=action,
            status=status,
            snapped=bool(snapped or (plan is not None and plan.snapped)),
            waypoint=waypoint,
            plan=plan,
            collided=bool(collided),
        )

    def _deviation(self, window: MapWindow, xy: np.ndarray) -> float:
        """Distance to the nearest path point ahead of the progress mark (advances the mark)."""
        assert self._path_global is not None
        pts = window.to_world(window.to_local(self._path_global))
        lo = self._progress
        hi = min(len(pts), lo + 1 + int(math.ceil(2 * self.config.lookahead / window.cell_size)))
        d = np.hypot(*(pts[lo:hi] - xy).T)
        i = int(np.argmin(d))
        self._progress = lo + i
        return float(d[i])

    def _waypoint(self, window: MapWindow, passable: np.ndarray, xy: np.ndarray, radius: float) -> np.ndarray:
        assert self._path_global is not None and self._plan is not None
        self._deviation(window, xy)
        pts = window.to_world(window.to_local(self._path_global))
        goal_i = len(pts) - 1
        pts = pts.copy()
        pts[goal_i] = self._plan.goal_xy
        lo = self._progress
        seg = np.hypot(*np.diff(pts[lo:], axis=0).T)
        along = np.concatenate([[0.0], np.cumsum(seg)])
        cand = lo + np.nonzero(along <= self.config.lookahead)[0]
        free_start = radius + window.cell_size
        for i in cand[::-1]:
            if i > lo and segment_clear(passable, window, xy, pts[i], free_start=free_start):
                return pts[i]
        return pts[min(lo + 1, goal_i)]


__all__ = [
    "MOVING",
    "REACHED",
    "UNREACHABLE",
    "ControllerConfig",
    "NavStep",
    "Plan",
    "PlannerConfig",
    "PointNavController",
    "astar",
    "cost_map",
    "passable_cells",
    "face_heading",
    "path_cost",
    "plan_path",
    "segment_clear",
]

"""HTP's low-level controller: discrete actions along A* plans on the explored map to a point goal
(host-only, NumPy; paper §3.1.4, docs/task.md §7).

Plans come from `planning.plan_path` (the cell weights, the start and goal snapping and the tie-breaking
are described there), all positions in the odometry (map) frame.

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

import numpy as np

from longhot_mjx.agents.htp.mapping import ExploredMap, MapWindow
from longhot_mjx.agents.htp.planning import Plan, PlannerConfig, passable_cells, plan_path, segment_clear
from longhot_mjx.env.config import FORWARD, TURN_LEFT, TURN_RIGHT

#: Statuses of a `NavStep`.
MOVING, REACHED, UNREACHABLE = "moving", "reached", "unreachable"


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
    "PlannerConfig",  # the planner settings `PointNavController` takes (defined in `planning`)
    "PointNavController",
    "face_heading",
]

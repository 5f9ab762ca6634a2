"""HTP's explore sub-task (host-only, NumPy; paper §3.2.1): frontier exploration, and the sweep for when
no frontier is left.

`Explorer` owns the exploration state of one episode (`ExploreState`) and reads the agent's modules: the
explored map, its passable view (`passable.PassableObjectsMap`), the graph, the frontier tracker, the A*
controller and the frontier scorer.

* **Explore** (`Explorer.explore`): frontiers of the explored map with their parent node-directions
  (`frontiers.FrontierTracker`); the reachable frontier with the best score (NearestFrontier: the shortest
  geodesic path, `frontiers.NearestFrontier`) is the goal of the A* controller (`astar.PointNavController`).
  The paper picks among the node-directions' representative frontiers (``frontier_candidates =
  "representatives"``), but a frontier inherits the parent of any frontier it shares a cell with, and the
  boundary of the explored area is mostly one growing curve, so after a while nearly every frontier has
  the parent of the first update (all 8 in a default test episode after 1,500 steps): one representative
  is left, the one nearest the mean of all frontier points, and the agent shuttles between distant
  frontiers without ever taking the near ones. Nearest-frontier exploration therefore lets every
  reachable frontier compete (``"all"``, the default); the parents are kept for pictures and for
  score-weighted variants. The paper re-chooses the goal every step; here frontiers are detected and
  scored every ``frontier_every`` (4) exploration steps, and at once when the goal stops bordering
  unknown cells (nearest-frontier choices rarely change in between, and the geodesic scoring is the
  agent's costliest part), and the goal only changes for a frontier ``frontier_switch_margin`` (1 m)
  nearer (two frontiers about as near otherwise keep the agent turning between them; with score-weighted
  exploration, `weighting`, a frontier ``score_switch_margin`` better). At a reached
  frontier the agent looks around (``look_around_steps`` turns) before the frontier point is given up; an
  unreachable one is given up at once.
* **Sweep** (`Explorer.sweep`, a case the paper leaves open): with no frontier and nothing to revisit,
  go to the reachable place nearest by path that lies farther than ``sweep_radius`` (3 m) from every
  graph node (where the agent never stood, so objects may hide there unseen within the 5 m of closeness)
  and look around there.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from longhot_mjx.agents.htp.astar import MOVING, REACHED, PointNavController
from longhot_mjx.agents.htp.frontiers import (
    FrontierScorer,
    FrontierSet,
    FrontierTracker,
    detect_frontiers,
    geodesic_distances,
    node_direction_representatives,
    reachable_mask,
    select_frontier,
)
from longhot_mjx.agents.htp.graph import TopologicalGraph
from longhot_mjx.agents.htp.interface import HTPConfig, HTPObservation
from longhot_mjx.agents.htp.mapping import UNKNOWN, ExploredMap
from longhot_mjx.agents.htp.passable import PassableObjectsMap
from longhot_mjx.env.config import TURN_LEFT

#: ``(goal_xy, obs) -> action or None``: the agent's A* drive to a point (`agent.HTPAgent.drive_to`).
DriveTo = Callable[[np.ndarray, HTPObservation], "int | None"]


@dataclasses.dataclass
class ExploreState:
    """The explore and sweep sub-tasks' state in one episode.

    Attributes:
      blacklist: frontier points given up (reached and looked around in vain, or unreachable).
      frontier_goal: float64 ``(2,)`` the frontier point the agent drives to, or None.
      frontiers: the last scoring, for pictures: points ``(F, 2)``, scores ``(F,)``, the chosen index.
      since_select: exploration steps since the frontiers were last detected and scored.
      look_around: turns taken at the reached frontier goal.
      sweep_goal: float64 ``(2,)`` the place the sweep drives to, or None; sweep_look: turns taken there.
      swept: sweep goals covered (or found unreachable), not chosen again.
    """

    blacklist: list[np.ndarray] = dataclasses.field(default_factory=list)
    frontier_goal: np.ndarray | None = None
    frontiers: tuple[np.ndarray, np.ndarray, int | None] = dataclasses.field(
        default_factory=lambda: (np.zeros((0, 2)), np.zeros(0), None)
    )
    since_select: int = 0
    look_around: int = 0
    sweep_goal: np.ndarray | None = None
    sweep_look: int = 0
    swept: list[np.ndarray] = dataclasses.field(default_factory=list)


class Explorer:
    """The explore and sweep sub-tasks of one agent (see the module docstring).

    Args:
      config: the agent's `HTPConfig`.
      explored: the explored map; nav_map: its passable view (planning and frontiers read it).
      graph: the topological graph (the sweep avoids its nodes); tracker: gives frontiers their parents.
      controller: the agent's A* controller; scorer: the frontier scorer (higher is better).
      drive_to: the agent's A* drive to a point (the sweep uses it).
      switch_margin: the goal frontier changes only for one scoring at least this much more (None: the
        config's ``frontier_switch_margin``, in the metres of `frontiers.NearestFrontier`'s scores).
      commit: keep the goal frontier until it is reached and looked around, found unreachable, or no
        longer borders unknown space (frontiers are still detected and scored every ``frontier_every``
        steps, for pictures and parents); else it may change at every scoring.
    """

    def __init__(
        self,
        config: HTPConfig,
        explored: ExploredMap,
        nav_map: PassableObjectsMap,
        graph: TopologicalGraph,
        tracker: FrontierTracker,
        controller: PointNavController,
        scorer: FrontierScorer,
        drive_to: DriveTo,
        switch_margin: float | None = None,
        commit: bool = False,
    ):
        self.config = config
        self.switch_margin = config.frontier_switch_margin if switch_margin is None else float(switch_margin)
        self.commit = bool(commit)
        self.map = explored
        self.nav_map = nav_map
        self.graph = graph
        self.tracker = tracker
        self.controller = controller
        self.scorer = scorer
        self.drive_to = drive_to
        self.state = ExploreState()

    def reset(self) -> None:
        """A new episode (the modules are reset by their owner)."""
        self.state = ExploreState()

    # ------------------------------------------------------------------------------------- explore
    def explore(self, obs: HTPObservation, pose: np.ndarray, node: int, info: dict[str, Any]) -> int | None:
        """This step's exploration action; None when no frontier is left to go to."""
        cfg, st = self.config, self.state
        xy, yaw = pose[:2], float(pose[2])
        info["mode"] = "explore"
        st.since_select += 1
        keep = (
            st.frontier_goal is not None
            and st.since_select < cfg.frontier_every
            and self._near_unknown(st.frontier_goal)
        )
        if not keep:
            st.since_select = 0
            window = self.nav_map.window(cfg.controller.window_margin)
            fs = self.tracker.update(detect_frontiers(window, xy, cfg.frontier), node, xy, yaw)
            scores = self._frontier_scores(fs, xy)
            if self.commit and st.frontier_goal is not None and self._near_unknown(st.frontier_goal):
                # Committed: the goal stays while it borders unknown space; the scores are for pictures.
                d = np.hypot(*(fs.points - st.frontier_goal).T)
                near = len(fs) > 0 and d.min() <= cfg.blacklist_radius
                st.frontiers = (fs.points, scores, int(np.argmin(d)) if near else None)
                return self._drive(obs, pose, node, info)
            choice = select_frontier(scores)
            if choice is not None and st.frontier_goal is not None:  # keep the goal unless clearly beaten
                d = np.hypot(*(fs.points - st.frontier_goal).T)
                cur = int(np.argmin(np.where(np.isfinite(scores), d, np.inf)))
                near = d[cur] <= cfg.blacklist_radius and np.isfinite(scores[cur])
                if near and scores[choice] < scores[cur] + self.switch_margin:
                    choice = cur
            st.frontiers = (fs.points, scores, choice)
            if choice is None:
                st.frontier_goal = None
                info.update(frontiers=fs.points, frontier_scores=scores, frontier_choice=None)
                return None
            point = fs.points[choice]
            if st.frontier_goal is None or np.hypot(*(point - st.frontier_goal)) > cfg.blacklist_radius:
                st.frontier_goal = point
                st.look_around = 0
        return self._drive(obs, pose, node, info)

    def _drive(self, obs: HTPObservation, pose: np.ndarray, node: int, info: dict[str, Any]) -> int | None:
        """The A* step towards the goal frontier; at a reached one, look around, then give it up."""
        cfg, st = self.config, self.state
        points, scores, choice = st.frontiers
        info.update(frontiers=points, frontier_scores=scores, frontier_choice=choice)
        assert st.frontier_goal is not None
        self.controller.set_goal(st.frontier_goal)
        nav = self.controller.step(self.nav_map, pose, collided=obs.collided)
        if nav.status == MOVING:
            info.update(subgoal=self.controller.goal, waypoint=nav.waypoint)
            return int(nav.action)
        if nav.status == REACHED and st.look_around < cfg.look_around_steps:
            st.look_around += 1
            info["mode"] = "look_around"
            return TURN_LEFT
        st.blacklist.append(st.frontier_goal.copy())  # unreachable, or looked around in vain
        st.frontier_goal = None
        st.look_around = 0
        return self.explore(obs, pose, node, info)

    def _near_unknown(self, xy: np.ndarray) -> bool:
        """Whether an unknown cell lies within ``blacklist_radius`` of map-frame `xy` (still a frontier)."""
        m = self.map
        r = max(1, int(math.ceil(self.config.blacklist_radius / m.cell_size)))
        iy, ix = (int(v) for v in m.to_cell(np.asarray(xy, np.float64)))
        n = m.shape[0]
        patch = m.state[max(iy - r, 0) : min(iy + r + 1, n), max(ix - r, 0) : min(ix + r + 1, n)]
        return bool((patch == UNKNOWN).any())

    def _frontier_scores(self, fs: FrontierSet, xy: np.ndarray) -> np.ndarray:
        """The scorer's scores of the candidate frontiers (``frontier_candidates``; others -inf)."""
        allowed = np.zeros(len(fs), bool)
        if self.config.frontier_candidates == "all":
            allowed[:] = True
        else:
            allowed[list(node_direction_representatives(fs).values())] = True
        blacklist = self.state.blacklist
        if blacklist and len(fs):
            bl = np.asarray(blacklist)
            d = np.hypot(*(fs.points[:, None, :] - bl[None, :, :]).transpose(2, 0, 1))
            allowed &= d.min(axis=1) > self.config.blacklist_radius
        if not (allowed & fs.reachable).any():
            return np.full(len(fs), -np.inf)
        # NearestFrontier's search stops at the nearest reachable frontier: let only candidates count.
        candidates = dataclasses.replace(fs, reachable=fs.reachable & allowed)
        return np.where(allowed, self.scorer(candidates, xy), -np.inf)

    # ------------------------------------------------------------------------------------- sweep
    def sweep(
        self, obs: HTPObservation, pose: np.ndarray, info: dict[str, Any], retry: bool = True
    ) -> int | None:
        """Go and look around where the agent never stood (None when every place is covered)."""
        cfg, st = self.config, self.state
        if cfg.sweep_radius is None:
            return None
        if st.sweep_goal is None:
            st.sweep_goal = self._sweep_target(pose[:2])
            st.sweep_look = 0
            if st.sweep_goal is None:
                return None
        info["mode"] = "sweep"
        action = self.drive_to(st.sweep_goal, obs)
        if action is not None:
            return action
        if st.sweep_look < cfg.look_around_steps:
            st.sweep_look += 1
            return TURN_LEFT
        st.swept.append(st.sweep_goal)  # covered (or unreachable): not chosen again
        st.sweep_goal = None
        return self.sweep(obs, pose, info, retry=False) if retry else TURN_LEFT

    def _sweep_target(self, xy: np.ndarray) -> np.ndarray | None:
        """The reachable cell nearest by path that lies farther than ``sweep_radius`` from every graph node
        and every earlier sweep goal, or None."""
        window = self.nav_map.window(self.config.controller.window_margin)
        reach = reachable_mask(window, xy)
        if not reach.any():
            return None
        seeds = np.concatenate(
            [self.graph.positions.reshape(-1, 2), np.asarray(self.state.swept).reshape(-1, 2)]
        )
        cells = window.to_cell(seeds)
        cells = cells[window.contains(cells)]
        free = np.ones(window.shape, np.uint8)
        free[cells[:, 0], cells[:, 1]] = 0
        far = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * window.cell_size
        cand = reach & (far > self.config.sweep_radius)
        if not cand.any():
            return None
        dist = np.where(cand, geodesic_distances(window, xy), np.inf)
        if not np.isfinite(dist).any():
            return None
        best = np.unravel_index(int(np.argmin(dist)), dist.shape)
        return window.to_world(np.asarray(best))


__all__ = ["DriveTo", "ExploreState", "Explorer"]

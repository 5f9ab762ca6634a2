"""HTP for one world: the control flow of paper §3.2 over the HTP modules (host-only, NumPy).

`HTPAgent` turns one world's observation per step into one env action. Each step it

1. folds the depth into the explored map (`mapping.ExploredMap`, odometry frame) and, after a blocked
   FORWARD (the env's ``collided``), marks the obstacle one step ahead (`astar` then plans around it);
   the planner and the frontiers read it through `passable.PassableObjectsMap`, which shows the task's
   objects (located by their colours in the RGB frame, when the step provides the colour detections)
   passable, as they are (docs/task.md §3) - depth alone would make an object in a doorway a wall;
2. localises the agent on the topological graph (`graph.TopologicalGraph`, nodes 2 m apart, D = 12
   node-directions) and stores the frame's closeness scores (10 objects, `closeness.OUTPUT_NAMES`) in the
   current node-direction's ``"closeness"`` slot, replacing what an earlier view from there stored (and,
   for an exploration source that reads them, ``uses_latents``, the frame's F_A latent in the ``"feature"``
   slot, `node_latents.store_latent`);
3. asks the high-level controller (`controller.high_level_action`) for the sub-task from O_h, O_g and the
   best stored closeness of every object; a sub-task other than the running one interrupts it;
4. runs the sub-task's module:

   * **Explore**: frontier exploration (`explore.Explorer.explore`): NearestFrontier (the shortest path,
     `frontiers.NearestFrontier`) by default; with an exploration-score source (``exploration``,
     `weighting.ExplorationScores`) the paper's weighted frontier exploration: the frontier of the
     node-direction with the highest score F_E (`weighting.WeightedFrontier`; HTP-CNN's source stores
     each frame's three scores at theta - 1, theta, theta + 1 of the current node,
     `weighting.FrameExplorationScores`), over frontier segments with per-cell parents;
   * **Exhausted exploration** (cases the paper leaves open): with no frontier left the agent *revisits*:
     it runs the pick-drop module for the still-needed object with the highest stored closeness, however
     low (`pickdrop.TaskState.revisit_target`). With nothing to revisit it *sweeps*
     (`explore.Explorer.sweep`). With nothing left at all it forgets its exclusions and turns in place.
   * **Pickup[o] / Drop**: the pick-drop module (`pickdrop`, whose docstring gives its rules and the
     judging of PICKUP / DROP outcomes).

Ablations (`interface.HTPConfig`'s ``graph_memory``, ``random_closeness``, ``random_exploration``,
``random_nav_fraction``, and the "off" values of the additions above, `ablations`): the random ones draw
from the episode's stream (`reset`'s ``seed``, `ablations.episode_rng`); with every switch at its default
nothing draws from it.

The agent's state is a few named parts: the modules (map, graph, tracker, controller, object-nav), the
exploration state (`explore.ExploreState`, in ``explorer.state``), the sub-tasks' state
(`pickdrop.TaskState`, ``tasks``) and the step bookkeeping (`StepState`, ``steps``).

Object-nav (pluggable, `navigation.ObjectNav`): `navigation.DelegatedObjectNav` returns `DELEGATE`, the
batch step then executes the PPO object-nav checkpoint's action for the target (computed inside jit,
`evaluation.htp_step`); `navigation.ColourObjectNav` needs no checkpoint (see its docstring).

Decisions (`HTPDecision`) carry the env action (or `DELEGATE`), the object-nav request (target slot and
whether its recurrent state starts afresh) and an info dict for pictures: the sub-task, the module's
phase, the A* subgoal and waypoint, the frontiers with their scores and the chosen one, the node
positions and each node's best closeness per object.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from longhot_mjx.agents.htp.ablations import (
    NAV_ACTIONS,
    RandomExplorationScores,
    RandomFrontier,
    episode_rng,
)
from longhot_mjx.agents.htp.astar import MOVING, PointNavController, face_heading
from longhot_mjx.agents.htp.controller import GOAL, NUM_OBJECTS, TaskKnowledge, high_level_action
from longhot_mjx.agents.htp.explore import Explorer, ExploreState
from longhot_mjx.agents.htp.frontiers import FrontierScorer, FrontierTracker, NearestFrontier
from longhot_mjx.agents.htp.graph import TopologicalGraph, direction_to_heading
from longhot_mjx.agents.htp.interface import (
    CLOSENESS_SLOT,
    DELEGATE,
    DETECTION_COLUMNS,
    HTPConfig,
    HTPDecision,
    HTPObservation,
)
from longhot_mjx.agents.htp.mapping import ExploredMap
from longhot_mjx.agents.htp.navigation import (
    ColourObjectNav,
    DelegatedObjectNav,
    ObjectNav,
    estimate_centre,
)
from longhot_mjx.agents.htp.node_latents import add_latent_slot, store_latent
from longhot_mjx.agents.htp.passable import PassableObjectsMap
from longhot_mjx.agents.htp.pickdrop import PickDropAttempt, TaskState
from longhot_mjx.agents.htp.weighting import ExplorationScores, WeightedFrontier
from longhot_mjx.env.config import DROP, FORWARD, PICKUP, TURN_LEFT, TURN_RIGHT
from longhot_mjx.scenes.objects import K_MAX


@dataclasses.dataclass
class StepState:
    """The step bookkeeping of one episode.

    Attributes:
      t: steps taken. info: the last step's info dict (see the module docstring).
      nav_used: this step ran the object-nav component (its recurrent state is then no longer fresh).
      recent: ``(x, y, action)`` of the last three steps, for `HTPAgent._undither`.
      best_seen: float64 ``(10,)`` the best closeness seen per object (what the agent keeps of it
        without the graph's memory, ``HTPConfig.graph_memory`` off).
    """

    t: int = 0
    info: dict[str, Any] = dataclasses.field(default_factory=dict)
    nav_used: bool = False
    recent: list[tuple[float, float, int]] = dataclasses.field(default_factory=list)
    best_seen: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(NUM_OBJECTS))


class HTPAgent:
    """HTP for one world (see the module docstring): HTP-NearestFrontier, or with an exploration-score
    source the score-weighted variant (HTP-CNN with `weighting.FrameExplorationScores`).

    Args:
      config: `HTPConfig`.
      object_nav: the object-nav component (default `DelegatedObjectNav`, the checkpoint in the step).
      exploration: the exploration-score source of weighted frontier exploration (None: NearestFrontier).
        A source whose ``uses_latents`` attribute is true (HTP-GCN's) makes the agent keep F_A's latents
        at its node-directions: every observation must then carry ``latent``.
    """

    def __init__(
        self,
        config: HTPConfig | None = None,
        object_nav: ObjectNav | None = None,
        exploration: ExplorationScores | None = None,
    ):
        self.config = cfg = config or HTPConfig()
        self.object_nav: ObjectNav = object_nav if object_nav is not None else DelegatedObjectNav()
        self.rng = episode_rng(None)  # the episode's random stream (ablations only), re-made by `reset`
        if exploration is not None and cfg.random_exploration:
            exploration = RandomExplorationScores(exploration, lambda: self.rng)
        self.exploration = exploration
        self.map = ExploredMap(cfg.map)
        self.nav_map = PassableObjectsMap(self.map, cfg.object_clear_radius)
        slots = {CLOSENESS_SLOT: NUM_OBJECTS, **(exploration.slots if exploration is not None else {})}
        self.graph = TopologicalGraph(cfg.graph, slots)
        self.latents = bool(getattr(exploration, "uses_latents", False))
        if self.latents:
            add_latent_slot(self.graph)
        weighted = exploration is not None
        self.tracker = FrontierTracker(cfg.graph.num_directions, segments=weighted, config=cfg.frontier)
        self.controller = PointNavController(cfg.planner, cfg.controller)
        margin = cfg.score_switch_margin if weighted else cfg.frontier_switch_margin
        if exploration is None and cfg.random_exploration:  # a random frontier, kept until it is done
            scorer: FrontierScorer = RandomFrontier(lambda: self.rng)
            margin = 0.0
        elif exploration is None:
            scorer = NearestFrontier(cfg.frontier_search_radius)
        else:
            scorer = WeightedFrontier(exploration, self.graph, distance_weight=cfg.score_distance_weight)
        self.explorer = Explorer(
            cfg,
            self.map,
            self.nav_map,
            self.graph,
            self.tracker,
            self.controller,
            scorer,
            self.drive_to,
            margin,
            commit=(weighted and cfg.weighted_commit) or (not weighted and cfg.random_exploration),
        )
        self.target_colours = np.zeros(0, np.int64)
        self.tasks = TaskState()
        self.steps = StepState()

    @property
    def info(self) -> dict[str, Any]:
        """The last step's info dict (see the module docstring)."""
        return self.steps.info

    @info.setter
    def info(self, value: dict[str, Any]) -> None:
        self.steps.info = value

    @property
    def explore_state(self) -> ExploreState:
        """The exploration state of the running episode."""
        return self.explorer.state

    # ------------------------------------------------------------------------------------- episode
    def reset(self, target_colours: Sequence[int], seed: int | Sequence[int] | None = None) -> None:
        """Start an episode whose K targets have palette colours `target_colours` (K,); `seed` (the
        evaluation's seed and the episode's index in the evaluated set) keys the random stream of the
        ablations (`ablations.episode_rng`; None: seed 0)."""
        colours = np.asarray(target_colours, np.int64).reshape(-1)
        if len(colours) == 0 or colours.min() < 0 or colours.max() >= K_MAX:
            raise ValueError(f"target colours must be 1..{K_MAX} palette indices, got {colours.tolist()}")
        if len(set(colours.tolist())) != len(colours):
            raise ValueError(f"target colours repeat: {colours.tolist()}")
        self.target_colours = colours
        self.rng = episode_rng(seed)
        self.map.reset()
        self.nav_map.reset()
        self.graph.reset()
        self.tracker.reset()
        self.controller.reset()
        self.object_nav.reset()
        if self.exploration is not None:
            self.exploration.reset()
        self.explorer.reset()
        self.tasks = TaskState()
        self.steps = StepState()

    # ------------------------------------------------------------------------------------- step
    def step(self, obs: HTPObservation) -> HTPDecision:
        """The decision for this step's observation (call `reset` first)."""
        k = len(self.target_colours)
        if k == 0:
            raise ValueError("HTPAgent.step before reset")
        hand = np.asarray(obs.hand, np.float64).reshape(-1) > 0.5
        goal = np.asarray(obs.goal_state, np.float64).reshape(-1) > 0.5
        score = np.asarray(obs.closeness, np.float64).reshape(-1)
        if self.config.random_closeness and score.shape == (NUM_OBJECTS,):
            score = self.rng.random(NUM_OBJECTS)
        if hand.shape != (k + 1,) or goal.shape != (k,) or score.shape != (NUM_OBJECTS,):
            raise ValueError(
                f"observation for K={k} needs hand ({k + 1},), goal_state ({k},), closeness "
                f"({NUM_OBJECTS},); got {np.shape(obs.hand)}, {np.shape(obs.goal_state)}, "
                f"{np.shape(obs.closeness)}"
            )
        cfg, tasks, steps = self.config, self.tasks, self.steps
        pose = np.asarray(obs.odometry, np.float64).reshape(-1)
        xy, yaw = pose[:2], float(pose[2])
        self.map.update(obs.depth, pose)
        score = tasks.without_failed_drops(score, xy, cfg.failed_drop_radius)
        if obs.collided:
            reach = cfg.forward_step + self.map.config.agent_radius
            self.nav_map.mark_obstacle(xy + reach * np.array([math.cos(yaw), math.sin(yaw)]))
        if cfg.passable_objects and obs.detections is not None:
            det = np.asarray(obs.detections, np.float64)
            for obj in np.nonzero(det[:, 0] >= cfg.min_detection_pixels)[0]:
                self.nav_map.set_object(int(obj), estimate_centre(pose, det[obj, 1], det[obj, 2]))
        loc = self.graph.update(xy, yaw, steps.t)
        if cfg.graph_memory:
            self.graph.write(CLOSENESS_SLOT, score.astype(np.float32))
        else:
            steps.best_seen = np.maximum(steps.best_seen, score)
        if self.latents:
            if obs.latent is None:
                raise ValueError("this agent stores F_A latents: HTPObservation.latent is needed")
            store_latent(self.graph, obs.latent)
        if self.exploration is not None:
            self.exploration.observe(self.graph, obs, loc)
        tasks.excluded &= ~(score > cfg.closeness_threshold)
        info: dict[str, Any] = {"step": steps.t, "subgoal": None, "waypoint": None}
        steps.info = info
        steps.nav_used = False
        action = self._decide(obs, hand, goal, score, pose, loc.node)
        if cfg.undither:
            action = self._undither(action, pose, info.get("waypoint"))
        steps.t += 1
        nav_target, nav_reset = -1, False
        if action == DELEGATE:
            assert tasks.pick is not None
            nav_target, nav_reset = self._slot(tasks.pick.target), tasks.pick.nav_fresh
        if tasks.pick is not None:
            tasks.pick.nav_fresh = tasks.pick.nav_fresh and not steps.nav_used
        if action in (PICKUP, DROP):
            tasks.pending = (action, hand.copy(), goal.copy(), xy.copy())
        info.update(
            action=action,
            node_positions=self.graph.positions,
            node_closeness=self.node_closeness(),
            node=loc.node,
            direction=loc.direction,
        )
        return HTPDecision(action=int(action), nav_target=nav_target, nav_reset=nav_reset, info=info)

    def _undither(self, action: int, pose: np.ndarray, waypoint: np.ndarray | None) -> int:
        """FORWARD instead of a third turn back and forth on the spot towards a waypoint within 45 degrees.

        The A* controller's waypoint can flip between two cells as a turn shows the map a little more,
        each flip asking for the opposite turn; the agent would then turn left and right for good.
        """
        xy = (float(pose[0]), float(pose[1]))
        recent = self.steps.recent
        if (
            waypoint is not None
            and action in (TURN_LEFT, TURN_RIGHT)
            and len(recent) >= 2
            and all(abs(x - xy[0]) + abs(y - xy[1]) < 1e-6 for x, y, _ in recent[-2:])
            and {recent[-1][2], recent[-2][2]} == {TURN_LEFT, TURN_RIGHT}
            and action == recent[-2][2]
        ):
            bearing = math.atan2(waypoint[1] - xy[1], waypoint[0] - xy[0])
            if abs((bearing - float(pose[2]) + math.pi) % (2 * math.pi) - math.pi) <= math.radians(45):
                action = FORWARD
                self.info["undithered"] = True
        recent.append((*xy, int(action)))
        del recent[:-3]
        return action

    def _slot(self, obj: int) -> int:
        """The object-nav one-hot slot of object `obj` (colour indices, container, goal: the same ids)."""
        return int(obj)

    def best_closeness(self) -> np.ndarray:
        """float64 ``(10,)`` the highest closeness stored for each object over all node-directions (without
        the graph's memory: the best seen so far)."""
        if not self.config.graph_memory:
            return self.steps.best_seen.copy()
        table = self.graph.slot(CLOSENESS_SLOT)
        if table.shape[0] == 0:
            return np.zeros(NUM_OBJECTS)
        return table.reshape(-1, NUM_OBJECTS).max(axis=0).astype(np.float64)

    def node_closeness(self) -> np.ndarray:
        """float32 ``(N, 10)`` each node's best closeness per object (over its node-directions)."""
        return self.graph.slot(CLOSENESS_SLOT).max(axis=1)

    def _knowledge(self, hand: np.ndarray, goal: np.ndarray) -> TaskKnowledge:
        k = len(self.target_colours)
        return TaskKnowledge(
            target_colours=self.target_colours,
            held=hand[:k],
            holds_container=bool(hand[k]),
            delivered=goal,
            best_closeness=self.best_closeness(),
            excluded=self.tasks.excluded,
        )

    # ------------------------------------------------------------------------------------- decisions
    def _decide(self, obs, hand, goal, score, pose, node) -> int:
        cfg, tasks, info = self.config, self.tasks, self.info
        k = len(self.target_colours)
        if tasks.pending is not None:
            forced = tasks.check_outcome(hand, goal, k, cfg, self.graph)
            if forced is not None:
                info.update(high_level=tasks.task, mode="recollect")
                return forced
        task = high_level_action(self._knowledge(hand, goal), cfg.closeness_threshold, cfg.hand_capacity)
        if task != tasks.task:  # interruption (or the end of a sub-task)
            tasks.task = task
            tasks.pick = None
            self.explorer.state.look_around = 0
        info["high_level"] = task
        if task.kind != "explore":
            assert task.target is not None
            if tasks.pick is not None and tasks.pick.revisit and tasks.pick.target == task.target:
                tasks.pick.revisit = False  # the revisited object is now discovered: carry on
            elif tasks.pick is None or tasks.pick.revisit:
                tasks.pick = PickDropAttempt(task.target)
            return self._pick_drop(obs, score, pose, node)
        if tasks.pick is not None and tasks.pick.revisit:
            action = self._pick_drop(obs, score, pose, node)
            if tasks.pick is not None:
                return action
        action = self.explorer.explore(obs, pose, node, info)
        if action is not None:
            return action
        if cfg.revisit_when_explored:
            obj = tasks.revisit_target(
                hand, goal, self.target_colours, cfg.hand_capacity, self.best_closeness()
            )
            if obj is not None:
                tasks.pick = PickDropAttempt(obj, revisit=True)
                return self._pick_drop(obs, score, pose, node)
        action = self.explorer.sweep(obs, pose, info)
        if action is not None:
            return action
        if cfg.wander:
            tasks.excluded[:] = False
            tasks.revisit_excluded[:] = False
        info["mode"] = "wander" if cfg.wander else "idle"
        return TURN_LEFT

    # ------------------------------------------------------------------------------------- pick-drop
    def _pick_drop(self, obs: HTPObservation, score: np.ndarray, pose: np.ndarray, node: int) -> int:
        """This step's action of the pick-drop module (`pickdrop`'s module docstring)."""
        cfg, tasks, info = self.config, self.tasks, self.info
        pd = tasks.pick
        assert pd is not None
        obj = pd.target
        info.update(target=obj, revisit=pd.revisit)
        ready = pd.wait == 0
        pd.wait = max(pd.wait - 1, 0)
        if score[obj] >= cfg.closeness_threshold and ready:
            info["mode"] = "drop" if obj == GOAL else "pickup"
            return DROP if obj == GOAL else PICKUP
        if not cfg.graph_memory and pd.phase != "object_nav":  # no stored place to go to: object-nav now
            pd.phase = "object_nav"
            self.object_nav.start(self._slot(obj))
        if pd.phase == "approach":
            table = self.graph.slot(CLOSENESS_SLOT)[:, :, obj]
            flat = int(np.argmax(table))
            pd.node, pd.direction = (int(v) for v in np.divmod(flat, self.graph.num_directions))
            pd.steps += 1
            if node != pd.node and pd.steps <= cfg.approach_steps:
                action = self.drive_to(self.graph.positions[pd.node], obs)
                info["mode"] = "approach"
                if action is not None:
                    return action
            elif pd.steps > cfg.approach_steps:
                tasks.give_up()
                return self._after_give_up(obs, pose, node)
            pd.phase = "orient"
        if pd.phase == "orient":
            heading = direction_to_heading(pd.direction, self.graph.num_directions)
            turn = face_heading(float(pose[2]), heading, cfg.orient_tolerance_deg)
            info["mode"] = "orient"
            if turn is not None:
                return turn
            pd.phase = "object_nav"
            self.object_nav.start(self._slot(obj))
        pd.nav_steps += 1
        if pd.nav_steps > cfg.pick_drop_steps:
            tasks.give_up()
            return self._after_give_up(obs, pose, node)
        info["mode"] = "object_nav"
        if cfg.random_nav_fraction > 0 and self.rng.random() < cfg.random_nav_fraction:
            info["random_nav"] = True
            return NAV_ACTIONS[int(self.rng.integers(len(NAV_ACTIONS)))]
        self.steps.nav_used = True
        return self.object_nav.act(self, obs, self._slot(obj))

    def _after_give_up(self, obs: HTPObservation, pose: np.ndarray, node: int) -> int:
        """This step's action once the pick-drop module gave up: the controller's next sub-task."""
        action = self.explorer.explore(obs, pose, node, self.info)
        self.tasks.task = None
        self.info["mode"] = "give_up"
        return TURN_LEFT if action is None else action

    # ------------------------------------------------------------------------------------- helpers
    def drive_to(self, goal_xy: np.ndarray, obs: HTPObservation) -> int | None:
        """The A* controller's action towards odometry-frame `goal_xy`; None once reached or unreachable."""
        goal_xy = np.asarray(goal_xy, np.float64)
        current = self.controller.goal
        if current is None or np.hypot(*(goal_xy - current)) > 0.25:
            self.controller.set_goal(goal_xy)
        nav = self.controller.step(self.nav_map, np.asarray(obs.odometry, np.float64), collided=obs.collided)
        if nav.status == MOVING:
            self.info.update(subgoal=self.controller.goal, waypoint=nav.waypoint)
            return int(nav.action)
        return None


__all__ = [
    "CLOSENESS_SLOT",
    "DELEGATE",
    "DETECTION_COLUMNS",
    "ColourObjectNav",
    "DelegatedObjectNav",
    "HTPAgent",
    "HTPConfig",
    "HTPDecision",
    "HTPObservation",
    "ObjectNav",
    "PassableObjectsMap",
    "StepState",
    "estimate_centre",
]

"""HTP for one world: the control flow of paper §3.2 over the HTP modules (host-only, NumPy).

`HTPAgent` turns one world's observation per step into one env action. Each step it

1. folds the depth into the explored map (`mapping.ExploredMap`, odometry frame) and, after a blocked
   FORWARD (the env's ``collided``), marks the obstacle one step ahead (`astar` then plans around it);
   the planner and the frontiers read it through `PassableObjectsMap`, which shows the task's objects
   (located by their colours in the RGB frame, when the step provides the colour detections) passable,
   as they are (docs/task.md §3) - depth alone would make an object in a doorway a wall;
2. localises the agent on the topological graph (`graph.TopologicalGraph`, nodes 2 m apart, D = 12
   node-directions) and stores the frame's closeness scores (10 objects, `closeness.OUTPUT_NAMES`) in the
   current node-direction's ``"closeness"`` slot, replacing what an earlier view from there stored;
3. asks the high-level controller (`controller.high_level_action`) for the sub-task from O_h, O_g and the
   best stored closeness of every object; a sub-task other than the running one interrupts it;
4. runs the sub-task's module:

   * **Explore** (NearestFrontier): frontiers of the explored map with their parent node-directions
     (`frontiers.FrontierTracker`); the reachable frontier with the shortest geodesic path
     (`frontiers.NearestFrontier`) is the goal of the A* controller (`astar.PointNavController`). The
     paper picks among the node-directions' representative frontiers (``frontier_candidates =
     "representatives"``), but a frontier inherits the parent of any frontier it shares a cell with, and
     the boundary of the explored area is mostly one growing curve, so after a while nearly every
     frontier has the parent of the first update (all 8 in a default test episode after 1,500 steps):
     one representative is left, the one nearest the mean of all frontier points, and the agent shuttles
     between distant frontiers without ever taking the near ones. Nearest-frontier exploration
     therefore lets every reachable frontier compete (``"all"``, the default); the parents are kept for
     pictures and for score-weighted variants. The paper re-chooses the goal every step; here
     frontiers are detected and scored every ``frontier_every`` (4) exploration steps, and at once when
     the goal stops bordering unknown cells (nearest-frontier choices rarely change in between, and the
     geodesic scoring is the agent's costliest part), and the goal only changes for a frontier
     ``frontier_switch_margin`` (1 m) nearer (two frontiers about as near otherwise keep the agent
     turning between them). At a reached frontier the agent looks around (``look_around_steps`` turns)
     before the frontier point is given up; an unreachable one is given up at once.
   * **Exhausted exploration** (cases the paper leaves open): an object seen only from farther than
     1.5 m is never "discovered" (closeness > F_O^th), so with no frontier left the agent *revisits*: it
     runs the pick-drop module for the still-needed object with the highest stored closeness, however
     low. With nothing to revisit it *sweeps*: it goes to the reachable place nearest by path that lies
     farther than ``sweep_radius`` (3 m) from every graph node (where it never stood, so objects may hide
     there unseen within the 5 m of closeness) and looks around there. With nothing left at all it
     forgets its exclusions and turns in place.
   * **Pickup[o] / Drop** (the pick-drop module): A* to the node of the node-direction with the highest
     stored closeness for ``o`` (the goal for Drop), turn to face that direction, then hand over to the
     object-nav policy targeting ``o``. PICKUP (DROP for the goal) is emitted as soon as the *current*
     frame's closeness for ``o`` is at least F_O^th (in every phase). After ``pick_drop_steps`` (T_p)
     object-nav steps, or ``max_failed_pickups`` PICKUPs that left the hand unchanged, the module gives
     up and ``o`` counts as undiscovered until a new frame scores it above F_O^th.

Rules around the pick and drop actions (the paper's "sub-task is successful when the hand state or goal
state is changed"): a PICKUP is checked at the next step against O_h; after a failed one the agent takes
``retry_gap`` object-nav steps before trying again (e.g. the container stood nearer than the wanted
target, so the rules offered the container). A DROP empties the hands,
the container included (docs/task.md §4):
at the goal the held targets are delivered and, with targets left (a drop while revisiting), the
container - now at the agent's feet - is picked straight back up; a DROP that delivered nothing puts the
items down here, so the agent picks them up again and counts the goal as undiscovered until a new frame
scores it above F_O^th. Such a drop also tells the agent that the goal is not within reach of that spot:
within ``failed_drop_radius`` of it the goal's closeness is read as 0 for the rest of the episode (in the
graph too), so a closeness predictor that keeps scoring a view of no goal above F_O^th cannot hold the
agent in a drop / pick-up loop there.

Object-nav (pluggable, `ObjectNav`): `DelegatedObjectNav` returns `DELEGATE`, the batch step then executes
the PPO object-nav checkpoint's action for the target (computed inside jit, `evaluation.htp_step`);
`ColourObjectNav` needs no checkpoint: it finds the target by its colour in the RGB image (per-object pixel
counts and mean camera-frame hit points, ``HTPObservation.detections``) and drives to the estimated
centre with the A* controller (see its docstring).

Decisions (`HTPDecision`) carry the env action (or `DELEGATE`), the object-nav request (target slot and
whether its recurrent state starts afresh) and an info dict for pictures: the sub-task, the module's
phase, the A* subgoal and waypoint, the frontiers with their scores and the chosen one, the node
positions and each node's best closeness per object.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any, Literal, Protocol

import cv2
import numpy as np

from longhot_mjx.agents.htp.astar import (
    MOVING,
    REACHED,
    ControllerConfig,
    PlannerConfig,
    PointNavController,
    face_heading,
)
from longhot_mjx.agents.htp.controller import (
    CONTAINER,
    GOAL,
    NUM_OBJECTS,
    HighLevelAction,
    TaskKnowledge,
    high_level_action,
)
from longhot_mjx.agents.htp.frontiers import (
    FrontierConfig,
    FrontierSet,
    FrontierTracker,
    NearestFrontier,
    detect_frontiers,
    geodesic_distances,
    node_direction_representatives,
    reachable_mask,
    select_frontier,
)
from longhot_mjx.agents.htp.graph import GraphConfig, TopologicalGraph, direction_to_heading
from longhot_mjx.agents.htp.mapping import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    ExploredMap,
    MapConfig,
    MapWindow,
    inflate,
)
from longhot_mjx.env.config import DROP, FORWARD, PICKUP, TURN_LEFT, TURN_RIGHT
from longhot_mjx.scenes.objects import K_MAX, OBJECT_RADIUS

#: The action that stands for "the object-nav checkpoint's action" (executed by the batch step).
DELEGATE = -1
#: The graph slot holding each node-direction's closeness scores (one per object).
CLOSENESS_SLOT = "closeness"
#: Columns of `HTPObservation.detections`: pixel count, mean forward and rightward offset (m).
DETECTION_COLUMNS = ("pixels", "forward", "right")


def _controller_config() -> ControllerConfig:
    # The agent marks collisions itself (any module's FORWARD may be the blocked one).
    return ControllerConfig(mark_collisions=False)


@dataclasses.dataclass(frozen=True)
class HTPConfig:
    """The constants of HTP's control flow (docs/task.md §7 defaults) and of the modules it drives.

    Attributes:
      closeness_threshold: F_O^th (0.7 <=> 1.5 m).
      pick_drop_steps: T_p, object-nav steps of one pick-drop attempt.
      hand_capacity: targets held without the container (docs/task.md §4).
      forward_step: metres of a FORWARD (where a blocked one marks its obstacle).
      orient_tolerance_deg: the pick-drop module faces a node-direction within this many degrees.
      approach_steps: steps the pick-drop module may spend reaching its node before giving up.
      max_failed_pickups: PICKUPs that did not change O_h before the module gives up.
      retry_gap: object-nav steps between a failed PICKUP and the next one.
      look_around_steps: turns at a reached frontier point before giving it up.
      blacklist_radius: frontiers whose point lies this close to a given-up point are not chosen (m).
      frontier_search_radius: NearestFrontier's first search radius (m).
      frontier_every: frontiers are detected and the nearest one chosen again at least every this many
        exploration steps, and at once when unknown cells no longer lie near the goal (1: every step).
      frontier_candidates: "all" reachable frontiers compete, or only each node-direction's
        "representatives" (see the module docstring for why "all" is the default).
      frontier_switch_margin: the goal frontier changes only for one at least this much nearer (m of
        path), so that two frontiers about as near do not make the agent turn back and forth.
      revisit_when_explored: with no frontier left, go for the best-scored needed object (module doc).
      sweep_radius: with no frontier and nothing to revisit, go where no graph node lies within this many
        metres and look around there (None: never).
      min_detection_pixels: pixels of its colour that make an object seen (`ColourObjectNav`, and the
        object positions of `passable_objects`).
      passable_objects: plan and find frontiers on a map whose task objects are passable (see
        `PassableObjectsMap`), at their centres estimated from the colour detections, when given.
      object_clear_radius: metres around an object's estimated centre shown passable.
      failed_drop_radius: within this many metres of a DROP that delivered nothing, the goal's closeness
        is read as 0 (0: never).
      graph, map, planner, controller, frontier: the modules' configs.
    """

    closeness_threshold: float = 0.7
    pick_drop_steps: int = 100
    hand_capacity: int = 2
    forward_step: float = 0.25
    orient_tolerance_deg: float = 15.0
    approach_steps: int = 300
    max_failed_pickups: int = 5
    retry_gap: int = 2
    look_around_steps: int = 12
    blacklist_radius: float = 0.5
    frontier_search_radius: float = 4.0
    frontier_every: int = 4
    frontier_switch_margin: float = 1.0
    frontier_candidates: Literal["all", "representatives"] = "all"
    revisit_when_explored: bool = True
    sweep_radius: float | None = 3.0
    min_detection_pixels: int = 3
    passable_objects: bool = True
    object_clear_radius: float = 0.3
    failed_drop_radius: float = 1.0
    graph: GraphConfig = dataclasses.field(default_factory=GraphConfig)
    map: MapConfig = dataclasses.field(default_factory=MapConfig)
    planner: PlannerConfig = dataclasses.field(default_factory=PlannerConfig)
    controller: ControllerConfig = dataclasses.field(default_factory=_controller_config)
    frontier: FrontierConfig = dataclasses.field(default_factory=FrontierConfig)

    def __post_init__(self) -> None:
        if not 0 < self.closeness_threshold < 1:
            raise ValueError(f"closeness_threshold must be in (0, 1), got {self.closeness_threshold}")
        for name in (
            "pick_drop_steps",
            "hand_capacity",
            "approach_steps",
            "max_failed_pickups",
            "frontier_every",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("retry_gap", "look_around_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.frontier_candidates not in ("all", "representatives"):
            raise ValueError(
                f"frontier_candidates must be all or representatives, got {self.frontier_candidates!r}"
            )
        if self.frontier_switch_margin < 0:
            raise ValueError(f"frontier_switch_margin must be >= 0, got {self.frontier_switch_margin}")
        if self.failed_drop_radius < 0:
            raise ValueError(f"failed_drop_radius must be >= 0, got {self.failed_drop_radius}")
        if self.forward_step <= 0 or self.blacklist_radius < 0 or self.frontier_search_radius <= 0:
            raise ValueError("need forward_step > 0, frontier_search_radius > 0 and blacklist_radius >= 0")
        if self.sweep_radius is not None and not self.sweep_radius > 0:
            raise ValueError(f"sweep_radius must be positive (or None), got {self.sweep_radius}")
        if self.min_detection_pixels < 1:
            raise ValueError(f"min_detection_pixels must be >= 1, got {self.min_detection_pixels}")


@dataclasses.dataclass(frozen=True)
class HTPObservation:
    """What one world shows the agent at one step (host NumPy).

    Attributes:
      depth: float ``(H, W)`` or ``(H, W, 1)`` planar depth (m).
      odometry: float ``(3,)`` x, y, yaw relative to the start pose.
      hand: float ``(K + 1,)`` O_h (held targets, then the container); goal_state: float ``(K,)`` O_g.
      closeness: float ``(10,)`` the current frame's closeness per object (F_O or the oracle).
      collided: the previous FORWARD was blocked.
      detections: float ``(10, 3)`` per object the pixels of its colour and their mean camera-frame
        forward and rightward offsets (m) (`DETECTION_COLUMNS`), or None (needed by `ColourObjectNav`).
    """

    depth: np.ndarray
    odometry: np.ndarray
    hand: np.ndarray
    goal_state: np.ndarray
    closeness: np.ndarray
    collided: bool = False
    detections: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class HTPDecision:
    """One step's decision.

    Attributes:
      action: env action 0..4, or `DELEGATE` (the object-nav checkpoint's action for `nav_target`).
      nav_target: object slot (0..9, the one-hot of `env.objectnav`) object-nav targets, -1 when unused.
      nav_reset: the object-nav policy starts a new hand-over (zero recurrent state, no previous action).
      info: what pictures show (see the module docstring).
    """

    action: int
    nav_target: int = -1
    nav_reset: bool = False
    info: dict[str, Any] = dataclasses.field(default_factory=dict)


class ObjectNav(Protocol):
    """The object-nav component as the agent sees it (host side)."""

    #: Whether `HTPObservation.detections` must be filled.
    needs_detections: bool

    def reset(self) -> None:
        """A new episode."""

    def start(self, target: int) -> None:
        """A new hand-over for object `target`."""

    def act(self, agent: HTPAgent, obs: HTPObservation, target: int) -> int:
        """The action towards object `target` (a FORWARD/TURN action, or `DELEGATE`)."""


class DelegatedObjectNav:
    """The PPO object-nav checkpoint: its action is computed in the batch step (returns `DELEGATE`)."""

    needs_detections = False

    def reset(self) -> None:
        pass

    def start(self, target: int) -> None:
        pass

    def act(self, agent: HTPAgent, obs: HTPObservation, target: int) -> int:
        return DELEGATE


class ColourObjectNav:
    """Object-nav without a checkpoint: find the target by its colour, A* to its estimated centre.

    Each step, when at least ``min_detection_pixels`` pixels show the target's colour, its centre is
    estimated as the mean hit point of those pixels pushed one object radius further along the view ray,
    in the odometry frame; the latest estimate is kept for the hand-over. The agent's A* controller drives
    to it (the map marks objects occupied, so the goal snaps to the nearest reachable cell); once there it
    faces the estimate and goes FORWARD (objects do not block motion). With no estimate yet it turns in
    place (TURN_LEFT) to look for the target. A heuristic stand-in for the learned policy, documented as
    such in results: its perception is the colour classifier of `evaluation.htp_step` (exact for the
    in-jit renderer's shading).
    """

    needs_detections = True

    def __init__(self, min_pixels: int = 3):
        self.min_pixels = int(min_pixels)
        self.reset()

    def reset(self) -> None:
        self.estimate: np.ndarray | None = None
        self._target = -1

    def start(self, target: int) -> None:
        self._target = int(target)
        self.estimate = None

    def act(self, agent: HTPAgent, obs: HTPObservation, target: int) -> int:
        if obs.detections is None:
            raise ValueError("ColourObjectNav needs HTPObservation.detections (the batch step's colours)")
        if int(target) != self._target:
            self.start(target)
        pose = np.asarray(obs.odometry, np.float64)
        det = np.asarray(obs.detections, np.float64)[int(target)]
        if det[0] >= self.min_pixels:
            self.estimate = estimate_centre(pose, det[1], det[2])
        if self.estimate is None:
            return TURN_LEFT
        nav = agent.drive_to(self.estimate, obs)
        if nav is not None:
            return nav
        bearing = math.atan2(self.estimate[1] - pose[1], self.estimate[0] - pose[0])
        turn = face_heading(float(pose[2]), bearing, agent.config.orient_tolerance_deg)
        return FORWARD if turn is None else turn


def estimate_centre(pose: np.ndarray, forward: float, right: float, radius: float = OBJECT_RADIUS):
    """float64 ``(2,)`` odometry-frame centre of a cylinder whose visible surface averages at camera-frame
    (`forward`, `right`) metres from the agent at `pose` (x, y, yaw): that point, `radius` further on."""
    dist = math.hypot(forward, right)
    scale = (dist + radius) / dist if dist > 1e-6 else 1.0
    f, r = forward * scale, right * scale
    c, s = math.cos(float(pose[2])), math.sin(float(pose[2]))
    return np.array([pose[0] + f * c + r * s, pose[1] + f * s - r * c])


class PassableObjectsMap:
    """An `ExploredMap` as the planner and the frontiers see it, with the task's objects passable.

    Objects do not block motion (docs/task.md §3), but depth shows them like furniture,
    so the explored map marks
    their cells occupied; a target, the container or the goal standing in a doorway would then close it
    for good. This view hands out the map's windows (`window`, cached per map version) with the
    occupied cells within ``radius`` of each object's last estimated centre (`set_object`) shown free,
    except cells within one cell of a felt collision (`mark_obstacle`), which are real obstacles.
    The underlying map is left as it is.
    """

    def __init__(self, explored_map: ExploredMap, radius: float = 0.3, moved: float = 0.3):
        self.map = explored_map
        self.radius = float(radius)
        self.moved = float(moved)
        self.reset()

    def reset(self) -> None:
        self.objects: dict[int, np.ndarray] = {}
        self._felt: list[np.ndarray] = []
        self._cache: tuple[tuple, Any] | None = None
        self._changes = 0

    @property
    def config(self) -> MapConfig:
        return self.map.config

    def set_object(self, obj: int, xy: np.ndarray) -> None:
        """Object `obj` was seen centred at odometry-frame `xy` (2,).

        The first estimate of a place is kept while later ones fall within ``moved`` of it: estimates
        from other view angles differ by a few centimetres, and a passable disc that shifted with every
        view would change the planner's passable cells, and so its waypoints, from one step to the next.
        """
        xy = np.asarray(xy, np.float64).reshape(2)
        old = self.objects.get(obj)
        if old is None or np.hypot(*(old - xy)) > self.moved:
            self.objects[obj] = xy
            self._changes += 1

    def mark_obstacle(self, xy: np.ndarray) -> None:
        """`ExploredMap.mark_obstacle`, remembered so that no object disc clears it."""
        self.map.mark_obstacle(xy)
        self._felt.append(np.asarray(xy, np.float64).reshape(-1, 2))
        self._changes += 1

    def window(self, margin: float = 1.0) -> MapWindow:
        base = self.map.window(margin)
        if not self.objects:
            return base
        key = (self.map.version, margin, self._changes)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        cs = base.cell_size
        r = int(math.ceil(self.radius / cs))
        offs = np.stack(np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij"), -1).reshape(
            -1, 2
        )
        offs = offs[np.hypot(*offs.T) * cs <= self.radius]
        cells = (base.to_cell(np.asarray(list(self.objects.values())))[:, None, :] + offs[None]).reshape(
            -1, 2
        )
        cells = cells[base.contains(cells)]
        keep = np.zeros(base.shape, bool)
        if self._felt:
            felt = base.to_cell(np.concatenate(self._felt))
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    near = felt + (dy, dx)
                    near = near[base.contains(near)]
                    keep[near[:, 0], near[:, 1]] = True
        state = base.state.copy()
        clear = np.zeros(base.shape, bool)
        clear[cells[:, 0], cells[:, 1]] = True
        clear &= (state == OCCUPIED) & ~keep
        if not clear.any():
            self._cache = (key, base)
            return base
        state[clear] = FREE
        win = MapWindow(
            state=state,
            inflated=inflate(state == OCCUPIED, cs, self.map.config.agent_radius),
            offset=base.offset,
            corner=base.corner,
            cell_size=cs,
        )
        self._cache = (key, win)
        return win


@dataclasses.dataclass
class _PickDrop:
    """State of one pick-drop attempt (for object `target`)."""

    target: int
    revisit: bool = False
    phase: str = "approach"  # approach -> orient -> object_nav
    node: int = -1
    direction: int = -1
    steps: int = 0  # steps spent approaching
    nav_steps: int = 0
    failed: int = 0
    wait: int = 0  # object-nav steps before the next PICKUP may be tried
    nav_fresh: bool = True


class HTPAgent:
    """HTP-NearestFrontier for one world (see the module docstring).

    Args:
      config: `HTPConfig`.
      object_nav: the object-nav component (default `DelegatedObjectNav`, the checkpoint in the step).
    """

    def __init__(self, config: HTPConfig | None = None, object_nav: ObjectNav | None = None):
        self.config = config or HTPConfig()
        self.object_nav: ObjectNav = object_nav if object_nav is not None else DelegatedObjectNav()
        self.map = ExploredMap(self.config.map)
        self.nav_map = PassableObjectsMap(self.map, self.config.object_clear_radius)
        self.graph = TopologicalGraph(self.config.graph, {CLOSENESS_SLOT: NUM_OBJECTS})
        self.tracker = FrontierTracker(self.config.graph.num_directions)
        self.controller = PointNavController(self.config.planner, self.config.controller)
        self.scorer = NearestFrontier(self.config.frontier_search_radius)
        self.target_colours = np.zeros(0, np.int64)

    # ------------------------------------------------------------------------------------- episode
    def reset(self, target_colours: Sequence[int]) -> None:
        """Start an episode whose K targets have palette colours `target_colours` (K,)."""
        colours = np.asarray(target_colours, np.int64).reshape(-1)
        if len(colours) == 0 or colours.min() < 0 or colours.max() >= K_MAX:
            raise ValueError(f"target colours must be 1..{K_MAX} palette indices, got {colours.tolist()}")
        if len(set(colours.tolist())) != len(colours):
            raise ValueError(f"target colours repeat: {colours.tolist()}")
        self.target_colours = colours
        self.map.reset()
        self.nav_map.reset()
        self.graph.reset()
        self.tracker.reset()
        self.controller.reset()
        self.object_nav.reset()
        self.t = 0
        self.excluded = np.zeros(NUM_OBJECTS, bool)
        self.revisit_excluded = np.zeros(NUM_OBJECTS, bool)
        self.task: HighLevelAction | None = None
        self.pick: _PickDrop | None = None
        # (action, hand, goal, xy) before the last PICKUP / DROP
        self.pending: tuple[int, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.failed_drops: list[np.ndarray] = []  # where DROPs delivered nothing
        self.recollect = 0
        self.blacklist: list[np.ndarray] = []
        self.frontier_goal: np.ndarray | None = None
        self._frontiers: tuple[np.ndarray, np.ndarray, int | None] = (np.zeros((0, 2)), np.zeros(0), None)
        self._since_select = 0
        self.look_around = 0
        self.sweep_goal: np.ndarray | None = None
        self.sweep_look = 0
        self.swept: list[np.ndarray] = []
        self._nav_used = False
        self._recent: list[tuple[float, float, int]] = []

    # ------------------------------------------------------------------------------------- step
    def step(self, obs: HTPObservation) -> HTPDecision:
        """The decision for this step's observation (call `reset` first)."""
        k = len(self.target_colours)
        if k == 0:
            raise ValueError("HTPAgent.step before reset")
        hand = np.asarray(obs.hand, np.float64).reshape(-1) > 0.5
        goal = np.asarray(obs.goal_state, np.float64).reshape(-1) > 0.5
        score = np.asarray(obs.closeness, np.float64).reshape(-1)
        if hand.shape != (k + 1,) or goal.shape != (k,) or score.shape != (NUM_OBJECTS,):
            raise ValueError(
                f"observation for K={k} needs hand ({k + 1},), goal_state ({k},), closeness "
                f"({NUM_OBJECTS},); got {np.shape(obs.hand)}, {np.shape(obs.goal_state)}, "
                f"{np.shape(obs.closeness)}"
            )
        cfg = self.config
        pose = np.asarray(obs.odometry, np.float64).reshape(-1)
        xy, yaw = pose[:2], float(pose[2])
        self.map.update(obs.depth, pose)
        score = self._without_failed_drops(score, xy)
        if obs.collided:
            reach = cfg.forward_step + self.map.config.agent_radius
            self.nav_map.mark_obstacle(xy + reach * np.array([math.cos(yaw), math.sin(yaw)]))
        if cfg.passable_objects and obs.detections is not None:
            det = np.asarray(obs.detections, np.float64)
            for obj in np.nonzero(det[:, 0] >= cfg.min_detection_pixels)[0]:
                self.nav_map.set_object(int(obj), estimate_centre(pose, det[obj, 1], det[obj, 2]))
        loc = self.graph.update(xy, yaw, self.t)
        self.graph.write(CLOSENESS_SLOT, score.astype(np.float32))
        self.excluded &= ~(score > cfg.closeness_threshold)
        info: dict[str, Any] = {"step": self.t, "subgoal": None, "waypoint": None}
        self.info = info
        self._nav_used = False
        action = self._decide(obs, hand, goal, score, pose, loc.node)
        action = self._undither(action, pose, info.get("waypoint"))
        self.t += 1
        nav_target, nav_reset = -1, False
        if action == DELEGATE:
            assert self.pick is not None
            nav_target, nav_reset = self._slot(self.pick.target), self.pick.nav_fresh
        if self.pick is not None:
            self.pick.nav_fresh = self.pick.nav_fresh and not self._nav_used
        if action in (PICKUP, DROP):
            self.pending = (action, hand.copy(), goal.copy(), xy.copy())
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
        recent = self._recent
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

    def _without_failed_drops(self, score: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """`score` with the goal's closeness set to 0 within `failed_drop_radius` of a failed drop."""
        r = self.config.failed_drop_radius
        if r > 0 and any(float(np.hypot(*(xy - p))) < r for p in self.failed_drops):
            score = score.copy()
            score[GOAL] = 0.0
        return score

    def _slot(self, obj: int) -> int:
        """The object-nav one-hot slot of object `obj` (colour indices, container, goal: the same ids)."""
        return int(obj)

    def best_closeness(self) -> np.ndarray:
        """float64 ``(10,)`` the highest closeness stored for each object over all node-directions."""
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
            excluded=self.excluded,
        )

    # ------------------------------------------------------------------------------------- decisions
    def _decide(self, obs, hand, goal, score, pose, node) -> int:
        cfg = self.config
        k = len(self.target_colours)
        if self.pending is not None:
            forced = self._check_outcome(hand, goal)
            if forced is not None:
                self.info.update(high_level=self.task, mode="recollect")
                return forced
        task = high_level_action(self._knowledge(hand, goal), cfg.closeness_threshold, cfg.hand_capacity)
        if task != self.task:  # interruption (or the end of a sub-task)
            self.task = task
            self.pick = None
            self.look_around = 0
        self.info["high_level"] = task
        if task.kind != "explore":
            assert task.target is not None
            if self.pick is not None and self.pick.revisit and self.pick.target == task.target:
                self.pick.revisit = False  # the revisited object is now discovered: carry on
            elif self.pick is None or self.pick.revisit:
                self.pick = _PickDrop(task.target)
            return self._pick_drop(obs, score, pose, node)
        if self.pick is not None and self.pick.revisit:
            action = self._pick_drop(obs, score, pose, node)
            if self.pick is not None:
                return action
        action = self._explore(obs, pose, node)
        if action is not None:
            return action
        if cfg.revisit_when_explored:
            obj = self._revisit_target(hand, goal, k)
            if obj is not None:
                self.pick = _PickDrop(obj, revisit=True)
                return self._pick_drop(obs, score, pose, node)
        action = self._sweep(obs, pose)
        if action is not None:
            return action
        self.excluded[:] = False
        self.revisit_excluded[:] = False
        self.info["mode"] = "wander"
        return TURN_LEFT

    def _check_outcome(self, hand: np.ndarray, goal: np.ndarray) -> int | None:
        """Judge last step's PICKUP / DROP; an action when items must be picked up again."""
        assert self.pending is not None
        action, hand0, goal0, xy0 = self.pending
        self.pending = None
        k = len(self.target_colours)
        changed = not np.array_equal(hand, hand0)
        if action == PICKUP:
            if self.recollect > 0:
                self.recollect = self.recollect - 1 if changed else 0
                return PICKUP if self.recollect > 0 else None
            if not changed and self.pick is not None:
                self.pick.failed += 1
                self.pick.wait = self.config.retry_gap
                if self.pick.failed >= self.config.max_failed_pickups:
                    self._give_up()
            return None
        # DROP: everything in hand went down; delivered where the goal was within reach.
        delivered = int(goal.sum() - goal0.sum())
        held_targets = int(hand0[:k].sum())
        dropped = held_targets + int(hand0[k])
        self.pick = None
        if held_targets > 0 and delivered == 0:  # not at the goal: pick it all up again
            self.excluded[GOAL] = True
            self.recollect = dropped
            self._forget_goal_near(xy0)
        elif hand0[k] and not goal.all():  # delivered (a revisit) with targets left: take the container back
            self.recollect = 1
        # `recollect` counts the PICKUPs still to emit, this one included.
        return PICKUP if self.recollect > 0 else None

    def _forget_goal_near(self, xy: np.ndarray) -> None:
        """Remember a failed drop at `xy`; zero the goal closeness stored at graph nodes near it."""
        r = self.config.failed_drop_radius
        if r <= 0:
            return
        self.failed_drops.append(np.asarray(xy, np.float64).copy())
        table = self.graph.slot(CLOSENESS_SLOT)
        near = np.nonzero(np.hypot(*(self.graph.positions - xy).T) < r)[0] if len(table) else []
        d = self.graph.num_directions
        for node in near:
            rows = np.array(table[node], np.float32)
            rows[:, GOAL] = 0.0
            self.graph.write(CLOSENESS_SLOT, rows, int(node), np.arange(d))

    def _give_up(self) -> None:
        assert self.pick is not None
        obj = self.pick.target
        if self.pick.revisit:
            self.revisit_excluded[obj] = True
        else:
            self.excluded[obj] = True
        self.pick = None

    def _revisit_target(self, hand: np.ndarray, goal: np.ndarray, k: int) -> int | None:
        """The still-needed object with the highest stored closeness above 0 (None if there is none)."""
        held = hand[:k]
        n_held = int(held.sum())
        remaining = ~goal & ~held
        wanted = np.zeros(NUM_OBJECTS, bool)
        if hand[k] or n_held < self.config.hand_capacity:
            wanted[self.target_colours[remaining]] = True
        if n_held > 0:
            wanted[GOAL] = True
        if n_held == 0 and not hand[k] and remaining.any():
            wanted[CONTAINER] = True
        best = np.where(wanted & ~self.revisit_excluded, self.best_closeness(), 0.0)
        return int(np.argmax(best)) if best.max() > 0 else None

    # ------------------------------------------------------------------------------------- pick-drop
    def _pick_drop(self, obs: HTPObservation, score: np.ndarray, pose: np.ndarray, node: int) -> int:
        cfg = self.config
        pd = self.pick
        assert pd is not None
        obj = pd.target
        self.info.update(target=obj, revisit=pd.revisit)
        ready = pd.wait == 0
        pd.wait = max(pd.wait - 1, 0)
        if score[obj] >= cfg.closeness_threshold and ready:
            self.info["mode"] = "drop" if obj == GOAL else "pickup"
            return DROP if obj == GOAL else PICKUP
        if pd.phase == "approach":
            table = self.graph.slot(CLOSENESS_SLOT)[:, :, obj]
            flat = int(np.argmax(table))
            pd.node, pd.direction = (int(v) for v in np.divmod(flat, self.graph.num_directions))
            pd.steps += 1
            if node != pd.node and pd.steps <= cfg.approach_steps:
                action = self.drive_to(self.graph.positions[pd.node], obs)
                self.info["mode"] = "approach"
                if action is not None:
                    return action
            elif pd.steps > cfg.approach_steps:
                self._give_up()
                return self._after_give_up(obs, pose, node)
            pd.phase = "orient"
        if pd.phase == "orient":
            heading = direction_to_heading(pd.direction, self.graph.num_directions)
            turn = face_heading(float(pose[2]), heading, cfg.orient_tolerance_deg)
            self.info["mode"] = "orient"
            if turn is not None:
                return turn
            pd.phase = "object_nav"
            self.object_nav.start(self._slot(obj))
        pd.nav_steps += 1
        if pd.nav_steps > cfg.pick_drop_steps:
            self._give_up()
            return self._after_give_up(obs, pose, node)
        self.info["mode"] = "object_nav"
        self._nav_used = True
        return self.object_nav.act(self, obs, self._slot(obj))

    def _after_give_up(self, obs: HTPObservation, pose: np.ndarray, node: int) -> int:
        """This step's action once the pick-drop module gave up: the controller's next sub-task."""
        action = self._explore(obs, pose, node)
        self.task = None
        self.info["mode"] = "give_up"
        return TURN_LEFT if action is None else action

    # ------------------------------------------------------------------------------------- explore
    def _explore(self, obs: HTPObservation, pose: np.ndarray, node: int) -> int | None:
        """NearestFrontier exploration; None when no frontier is left to go to."""
        cfg = self.config
        xy, yaw = pose[:2], float(pose[2])
        self.info["mode"] = "explore"
        self._since_select += 1
        keep = (
            self.frontier_goal is not None
            and self._since_select < cfg.frontier_every
            and self._near_unknown(self.frontier_goal)
        )
        if not keep:
            self._since_select = 0
            window = self.nav_map.window(cfg.controller.window_margin)
            fs = self.tracker.update(detect_frontiers(window, xy, cfg.frontier), node, xy, yaw)
            scores = self._frontier_scores(fs, xy)
            choice = select_frontier(scores)
            if choice is not None and self.frontier_goal is not None:  # keep the goal unless clearly beaten
                d = np.hypot(*(fs.points - self.frontier_goal).T)
                cur = int(np.argmin(np.where(np.isfinite(scores), d, np.inf)))
                near = d[cur] <= cfg.blacklist_radius and np.isfinite(scores[cur])
                if near and scores[choice] < scores[cur] + cfg.frontier_switch_margin:
                    choice = cur
            self._frontiers = (fs.points, scores, choice)
            if choice is None:
                self.frontier_goal = None
                self.info.update(frontiers=fs.points, frontier_scores=scores, frontier_choice=None)
                return None
            point = fs.points[choice]
            if self.frontier_goal is None or np.hypot(*(point - self.frontier_goal)) > cfg.blacklist_radius:
                self.frontier_goal = point
                self.look_around = 0
        points, scores, choice = self._frontiers
        self.info.update(frontiers=points, frontier_scores=scores, frontier_choice=choice)
        assert self.frontier_goal is not None
        self.controller.set_goal(self.frontier_goal)
        nav = self.controller.step(self.nav_map, pose, collided=obs.collided)
        if nav.status == MOVING:
            self.info.update(subgoal=self.controller.goal, waypoint=nav.waypoint)
            return int(nav.action)
        if nav.status == REACHED and self.look_around < cfg.look_around_steps:
            self.look_around += 1
            self.info["mode"] = "look_around"
            return TURN_LEFT
        self.blacklist.append(self.frontier_goal.copy())  # unreachable, or looked around in vain
        self.frontier_goal = None
        self.look_around = 0
        return self._explore(obs, pose, node)

    def _near_unknown(self, xy: np.ndarray) -> bool:
        """Whether an unknown cell lies within ``blacklist_radius`` of map-frame `xy` (still a frontier)."""
        m = self.map
        r = max(1, int(math.ceil(self.config.blacklist_radius / m.cell_size)))
        iy, ix = (int(v) for v in m.to_cell(np.asarray(xy, np.float64)))
        n = m.shape[0]
        patch = m.state[max(iy - r, 0) : min(iy + r + 1, n), max(ix - r, 0) : min(ix + r + 1, n)]
        return bool((patch == UNKNOWN).any())

    def _frontier_scores(self, fs: FrontierSet, xy: np.ndarray) -> np.ndarray:
        """NearestFrontier scores of the candidate frontiers (``frontier_candidates``; others -inf)."""
        allowed = np.zeros(len(fs), bool)
        if self.config.frontier_candidates == "all":
            allowed[:] = True
        else:
            allowed[list(node_direction_representatives(fs).values())] = True
        if self.blacklist and len(fs):
            bl = np.asarray(self.blacklist)
            d = np.hypot(*(fs.points[:, None, :] - bl[None, :, :]).transpose(2, 0, 1))
            allowed &= d.min(axis=1) > self.config.blacklist_radius
        if not (allowed & fs.reachable).any():
            return np.full(len(fs), -np.inf)
        # NearestFrontier's search stops at the nearest reachable frontier: let only candidates count.
        candidates = dataclasses.replace(fs, reachable=fs.reachable & allowed)
        return np.where(allowed, self.scorer(candidates, xy), -np.inf)

    # ------------------------------------------------------------------------------------- sweep
    def _sweep(self, obs: HTPObservation, pose: np.ndarray, retry: bool = True) -> int | None:
        """Go and look around where the agent never stood (None when every place is covered)."""
        cfg = self.config
        if cfg.sweep_radius is None:
            return None
        if self.sweep_goal is None:
            self.sweep_goal = self._sweep_target(pose[:2])
            self.sweep_look = 0
            if self.sweep_goal is None:
                return None
        self.info["mode"] = "sweep"
        action = self.drive_to(self.sweep_goal, obs)
        if action is not None:
            return action
        if self.sweep_look < cfg.look_around_steps:
            self.sweep_look += 1
            return TURN_LEFT
        self.swept.append(self.sweep_goal)  # covered (or unreachable): not chosen again
        self.sweep_goal = None
        return self._sweep(obs, pose, retry=False) if retry else TURN_LEFT

    def _sweep_target(self, xy: np.ndarray) -> np.ndarray | None:
        """The reachable cell nearest by path that lies farther than ``sweep_radius`` from every graph node
        and every earlier sweep goal, or None."""
        window = self.nav_map.window(self.config.controller.window_margin)
        reach = reachable_mask(window, xy)
        if not reach.any():
            return None
        seeds = np.concatenate([self.graph.positions.reshape(-1, 2), np.asarray(self.swept).reshape(-1, 2)])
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
    "estimate_centre",
]

"""HTP's interface types: the agent's config, what one world shows it each step and what it decides
(host-only, NumPy).

`HTPConfig` holds the constants of HTP's control flow (`agent.HTPAgent`, docs/task.md §7 defaults) and the
configs of the modules it drives; `HTPObservation` is one world's step as the batch step hands it over;
`HTPDecision` the agent's answer. `DELEGATE` stands for the object-nav checkpoint's action, computed in the
batch step.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import numpy as np

from longhot_mjx.agents.htp.astar import ControllerConfig, PlannerConfig
from longhot_mjx.agents.htp.frontiers import FrontierConfig
from longhot_mjx.agents.htp.graph import GraphConfig
from longhot_mjx.agents.htp.mapping import MapConfig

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
      weighted_commit: score-weighted exploration (`weighting.WeightedFrontier`) keeps its goal frontier
        until it is reached and looked around, found unreachable, or no longer borders unknown space. Every
        view rewrites the scores of the node-directions around the heading, so a goal re-chosen at every
        scoring flips between frontiers on either side as the agent turns towards one (measured: the agent
        turned left and right on the spot for whole episodes).
      score_distance_weight: score-weighted exploration subtracts this much score per metre of straight-line
        distance from the agent to the frontier (0: the paper's rule, the highest score wherever it is).
      score_switch_margin: without ``weighted_commit``, the goal changes only for a frontier whose
        node-direction scores at least this much more (F_E units, 0.05 = 0.25 m of the label's gain).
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
      graph_memory: the pick-drop module drives to the node-direction where the graph stored the
        target's best closeness and hands over to object-nav there. False (the paper's "HTP w/o graph"):
        the agent remembers per object only the best closeness seen so far (what the high-level
        controller needs to call it discovered), not where; the pick-drop module hands over to object-nav
        at once, wherever the agent stands. The explored map (frontiers, A* planning) and the graph's
        nodes (frontier parents, the sweep's "where the agent stood") are kept; no closeness is written
        to the graph's node-directions (pictures show none).
      random_closeness: replace each frame's closeness (F_O or the oracle) by 10 uniform numbers in
        [0, 1) drawn from the episode's stream (`ablations.episode_rng`): both the stored scores and the
        PICKUP / DROP decisions read them (the paper's "random closeness scores").
      random_exploration: replace the exploration scores by uniform numbers in [0, 1) at each scoring
        (the paper's "random exploration scores"): score-weighted exploration's F_E table
        (`ablations.RandomExplorationScores`); NearestFrontier's path-length rule, so the goal is a
        random reachable frontier kept until reached, unreachable or explored (`ablations.RandomFrontier`).
      random_nav_fraction: each object-nav step is replaced, with this probability, by a uniformly random
        FORWARD / TURN_LEFT / TURN_RIGHT (the paper's 50%: 0.5); a replaced step does not run the
        object-nav component.
      wander: with nothing left at all (no frontier, nothing to revisit or sweep), forget the objects
        given up and the failed revisits so they can be tried again, while turning in place. False: turn
        in place and keep them.
      undither: a third turn back and forth on the spot towards a waypoint within 45 degrees becomes a
        FORWARD (`agent.HTPAgent._undither`). False: the A* controller's turns as they come.
      graph, map, planner, controller, frontier: the modules' configs.

    The additions to NearestFrontier that the paper does not have, and their "off" values:
    ``revisit_when_explored=False``, ``sweep_radius=None``, ``wander=False``, ``look_around_steps=0``,
    ``failed_drop_radius=0``, ``undither=False``, ``frontier_switch_margin=0``,
    ``frontier_candidates="representatives"``. `longhot evaluate --set htp.KEY=VALUE` sets any field.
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
    weighted_commit: bool = True
    score_distance_weight: float = 0.0
    score_switch_margin: float = 0.05
    frontier_candidates: Literal["all", "representatives"] = "all"
    revisit_when_explored: bool = True
    sweep_radius: float | None = 3.0
    min_detection_pixels: int = 3
    passable_objects: bool = True
    object_clear_radius: float = 0.3
    failed_drop_radius: float = 1.0
    graph_memory: bool = True
    random_closeness: bool = False
    random_exploration: bool = False
    random_nav_fraction: float = 0.0
    wander: bool = True
    undither: bool = True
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
        for name in ("frontier_switch_margin", "score_switch_margin", "score_distance_weight"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.failed_drop_radius < 0:
            raise ValueError(f"failed_drop_radius must be >= 0, got {self.failed_drop_radius}")
        if self.forward_step <= 0 or self.blacklist_radius < 0 or self.frontier_search_radius <= 0:
            raise ValueError("need forward_step > 0, frontier_search_radius > 0 and blacklist_radius >= 0")
        if self.sweep_radius is not None and not self.sweep_radius > 0:
            raise ValueError(f"sweep_radius must be positive (or None), got {self.sweep_radius}")
        if not 0 <= self.random_nav_fraction <= 1:
            raise ValueError(f"random_nav_fraction must be in [0, 1], got {self.random_nav_fraction}")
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
      exploration: float ``(3,)`` the current frame's exploration scores F_E for the right, middle and
        left thirds of the view (`exploration.RANGE_NAMES`), or None (needed by HTP-CNN,
        `weighting.FrameExplorationScores`).
      latent: float ``(32,)`` the current frame's F_A latent (`autoencoder.encode`), or None (needed by
        an agent that stores latents at its node-directions: HTP-GCN, `gcn_scores`).
    """

    depth: np.ndarray
    odometry: np.ndarray
    hand: np.ndarray
    goal_state: np.ndarray
    closeness: np.ndarray
    collided: bool = False
    detections: np.ndarray | None = None
    exploration: np.ndarray | None = None
    latent: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class HTPDecision:
    """One step's decision.

    Attributes:
      action: env action 0..4, or `DELEGATE` (the object-nav checkpoint's action for `nav_target`).
      nav_target: object slot (0..9, the one-hot of `env.objectnav`) object-nav targets, -1 when unused.
      nav_reset: the object-nav policy starts a new hand-over (zero recurrent state, no previous action).
      info: what pictures show (see `agent`'s module docstring).
    """

    action: int
    nav_target: int = -1
    nav_reset: bool = False
    info: dict[str, Any] = dataclasses.field(default_factory=dict)


__all__ = [
    "CLOSENESS_SLOT",
    "DELEGATE",
    "DETECTION_COLUMNS",
    "HTPConfig",
    "HTPDecision",
    "HTPObservation",
]

"""Pictures of what an HTP agent knows and plans, as in the paper's Fig. 5 (host-only, NumPy + OpenCV).

`draw_htp_state(agent, pose, view)` draws one `agents.htp.agent.HTPAgent` after a step, top-down:

* the explored map (``agent.map``): unknown cells mid grey, free cells light grey, occupied cells dark grey;
* the topological graph (``agent.graph``): edges as yellow lines, nodes as yellow discs at their end points;
* the frontiers of the last frontier update (``agent.info["frontiers"]``, present on exploration steps) as
  yellow circles, the chosen one doubled, with their exploration scores in red (NearestFrontier scores a
  frontier by minus its path length in metres; a frontier that may not be chosen, score -inf, gets no
  number);
* when the high-level action is Pickup[o] or Drop (o = the goal), each node's best stored closeness for o
  in blue (``agent.node_closeness()``; nodes whose closeness rounds to 0.00 get no number);
* the A* subgoal as an orange star, with the planned path (orange line, ``agent.controller.plan``) and its
  waypoint (orange dot), on steps where the A* controller moved the agent;
* the objects the agent has located (``agent.nav_map.objects``: centres estimated from the colour
  detections, where the last sighting put them) as discs in their colours, ringed black;
* the agent (a white disc ringed red, with a black heading line) and, if given, its trail (red);
* optionally the ground truth (`GroundTruth`: walls, furniture and the objects where they stand),
  faint, under everything else, and named "ground truth" in the legend; the agent never sees it;
* a caption line (the step, the high-level action, the module's phase and the chosen action) above, a
  legend with a scale bar below.

Where a picture looks (the frame, the extent, the resolution) is a `viz.htp_view.HTPView`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from longhot_mjx.agents.htp.controller import CONTAINER, GOAL
from longhot_mjx.agents.htp.mapping import FREE, OCCUPIED
from longhot_mjx.env.config import ACTION_NAMES
from longhot_mjx.scenes import objects
from longhot_mjx.scenes.floorplan import AGENT_RADIUS, FloorPlan
from longhot_mjx.viz.htp_view import HTPView
from longhot_mjx.viz.topdown import AGENT_PATH, BACKGROUND, _legend, _legend_height, _u8
from longhot_mjx.viz.video import HeaderLine, draw_header, header_height

if TYPE_CHECKING:
    from longhot_mjx.agents.htp.agent import HTPAgent

UNKNOWN_RGB = (160, 160, 160)
FREE_RGB = (236, 236, 236)
OCCUPIED_RGB = (64, 64, 64)
GRAPH_RGB = (235, 190, 0)
FRONTIER_RGB = (255, 220, 0)
SCORE_RGB = (220, 20, 20)
CLOSENESS_RGB = (20, 60, 230)
SUBGOAL_RGB = (255, 130, 0)
AGENT_RGB = AGENT_PATH
#: Colour of the ground-truth obstacles, and how much of the ground-truth layer shows through.
TRUTH_RGB = (40, 40, 120)
TRUTH_ALPHA = 0.45
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_FONT_SCALE = 0.38
_DELEGATE_NAME = "object-nav"


def object_rgb(obj: int) -> tuple[int, int, int]:
    """uint8 RGB of closeness object `obj` (a palette colour, `CONTAINER` or `GOAL`)."""
    if obj == CONTAINER:
        return _u8(objects.CONTAINER_RGB)
    if obj == GOAL:
        return _u8(objects.GOAL_RGB)
    if not 0 <= obj < objects.K_MAX:
        raise ValueError(f"object ids are 0..{GOAL}, got {obj}")
    return _u8(objects.TARGET_RGB[obj])


def object_name(obj: int) -> str:
    """The name of closeness object `obj`: its palette colour's, ``container`` or ``goal``."""
    if obj == CONTAINER:
        return "container"
    if obj == GOAL:
        return "goal"
    if not 0 <= obj < objects.K_MAX:
        raise ValueError(f"object ids are 0..{GOAL}, got {obj}")
    return objects.TARGET_NAMES[obj]


def high_level_label(task: Any) -> str:
    """``Explore``, ``Pickup[red]``, ``Pickup[container]`` or ``Drop`` (a `HighLevelAction`; None: ``-``)."""
    if task is None:
        return "-"
    if task.kind == "explore":
        return "Explore"
    if task.kind == "drop":
        return "Drop"
    return f"Pickup[{object_name(int(task.target))}]"


@dataclasses.dataclass(frozen=True)
class GroundTruth:
    """An episode's layout as it is (world frame, metres), drawn faintly; the agent never sees it.

    Attributes:
      targets: float ``(K, 2)`` target centres; target_rgb: float ``(K, 3)`` their colours in [0, 1].
      goal, container: float ``(2,)`` centres.
      plan: the floor plan (walls and furniture drawn as outlines), or None.
      in_scene: bool ``(K,)`` targets standing in the scene (held and delivered ones are not drawn);
        None: all.
      container_in_scene: False while the container is held.
    """

    targets: np.ndarray
    target_rgb: np.ndarray
    goal: np.ndarray
    container: np.ndarray
    plan: FloorPlan | None = None
    in_scene: np.ndarray | None = None
    container_in_scene: bool = True

    def __post_init__(self) -> None:
        t = np.asarray(self.targets, np.float64)
        if t.ndim != 2 or t.shape[1] != 2:
            raise ValueError(f"ground-truth targets must be (K, 2), got {t.shape}")
        if np.shape(self.target_rgb) != (len(t), 3):
            raise ValueError(f"target_rgb must be ({len(t)}, 3), got {np.shape(self.target_rgb)}")
        if self.in_scene is not None and np.shape(self.in_scene) != (len(t),):
            raise ValueError(f"in_scene must be ({len(t)},), got {np.shape(self.in_scene)}")
        if np.shape(self.goal) != (2,) or np.shape(self.container) != (2,):
            raise ValueError("goal and container must be (2,) points")


# -------------------------------------------------------------------------------------- drawing helpers


def _pt(p: np.ndarray) -> tuple[int, int]:
    return int(p[0]), int(p[1])


def _text(img: np.ndarray, text: str, org: tuple[int, int], colour: tuple[int, int, int]) -> None:
    """Text with a white outline, legible on any grey, from `org` (bottom-left), kept inside the picture."""
    (w, h), _ = cv2.getTextSize(text, _FONT, _FONT_SCALE, 1)
    x = min(max(org[0], 1), img.shape[1] - w - 2)
    y = min(max(org[1], h + 1), img.shape[0] - 2)
    cv2.putText(img, text, (x, y), _FONT, _FONT_SCALE, (255, 255, 255), 3, cv2.LINE_AA)
    cv2.putText(img, text, (x, y), _FONT, _FONT_SCALE, colour, 1, cv2.LINE_AA)


def star_points(centre: tuple[int, int], outer: float, inner_ratio: float = 0.45) -> np.ndarray:
    """int32 ``(10, 2)`` corners of a five-pointed star with its top point up."""
    a = -math.pi / 2 + np.arange(10) * math.pi / 5
    r = np.where(np.arange(10) % 2 == 0, outer, outer * inner_ratio)
    pts = np.stack([centre[0] + r * np.cos(a), centre[1] + r * np.sin(a)], axis=-1)
    return np.round(pts).astype(np.int32)


def _sizes(ppm: float) -> dict[str, int]:
    return {
        "node": max(3, int(round(0.12 * ppm))),
        "frontier": max(5, int(round(0.3 * ppm))),
        "star": max(7, int(round(0.4 * ppm))),
        "object": max(3, int(round(objects.OBJECT_RADIUS * ppm))),
        "agent": max(5, int(round(AGENT_RADIUS * ppm))),
        "line": max(1, int(round(ppm / 10))),
    }


def legend_entries(ground_truth: bool) -> list[tuple[str, tuple[int, int, int]]]:
    """The legend of a picture (label, colour), with the ground-truth entry when it is drawn."""
    out = [
        ("unknown", UNKNOWN_RGB),
        ("free", FREE_RGB),
        ("occupied", OCCUPIED_RGB),
        ("graph", GRAPH_RGB),
        ("frontier", FRONTIER_RGB),
        ("frontier score", SCORE_RGB),
        ("closeness", CLOSENESS_RGB),
        ("A* subgoal/path", SUBGOAL_RGB),
        ("agent", AGENT_RGB),
    ]
    if ground_truth:
        out.append(("ground truth (faint)", TRUTH_RGB))
    return out


def legend_height(cols: int, ppm: float, ground_truth: bool) -> int:
    """Rows of the legend strip of a picture `cols` wide."""
    return _legend_height(cols, ppm, legend_entries(ground_truth))


def default_caption(agent: HTPAgent) -> list[HeaderLine]:
    """The caption of `agent`'s last step: ``step T   Pickup[red] <swatch> [approach] -> FORWARD`` (the
    high-level action with its object's colour, the module's phase, the action chosen)."""
    info = getattr(agent, "info", {}) or {}
    items: list[Any] = [f"step {info.get('step', '-')}   {high_level_label(info.get('high_level'))}"]
    target = _closeness_target(info)
    if target is not None:
        items.append(object_rgb(target))
    mode = info.get("mode")
    if mode:
        items.append(f"[{mode}{', revisit' if info.get('revisit') else ''}]")
    action = info.get("action")
    if action is not None:
        name = ACTION_NAMES[action] if 0 <= action < len(ACTION_NAMES) else _DELEGATE_NAME
        items.append(f"-> {name}")
    return [items]


def _closeness_target(info: dict[str, Any]) -> int | None:
    """The object whose closeness the picture shows: the high-level action's, or a revisit's."""
    task = info.get("high_level")
    if task is not None and task.target is not None:
        return int(task.target)
    target = info.get("target")
    return None if target is None else int(target)


def _draw_truth(img: np.ndarray, view: HTPView, truth: GroundTruth, sz: dict[str, int]) -> None:
    """The ground-truth layer, blended faintly into `img` (in place)."""
    layer = img.copy()
    if truth.plan is not None:
        for b in truth.plan.obstacle_boxes:
            (c0, r1), (c1, r0) = view.world_to_pixel(np.array([[b[0], b[1]], [b[2], b[3]]]))
            cv2.rectangle(layer, (int(c0), int(r0)), (int(c1), int(r1)), TRUTH_RGB, thickness=1)
    shown = np.ones(len(truth.targets), bool) if truth.in_scene is None else np.asarray(truth.in_scene, bool)
    rings = [(p, _u8(c)) for p, c, s in zip(truth.targets, truth.target_rgb, shown, strict=True) if s]
    if truth.container_in_scene:
        rings.append((truth.container, _u8(objects.CONTAINER_RGB)))
    rings.append((truth.goal, _u8(objects.GOAL_RGB)))
    for p, colour in rings:
        c = _pt(view.world_to_pixel(np.asarray(p, np.float64)))
        cv2.circle(layer, c, sz["object"] + 1, TRUTH_RGB, 1, cv2.LINE_AA)
        cv2.circle(layer, c, sz["object"], colour, 2, cv2.LINE_AA)
    changed = np.any(layer != img, axis=-1)
    mix = (1 - TRUTH_ALPHA) * img[changed].astype(np.float64) + TRUTH_ALPHA * layer[changed]
    img[changed] = np.round(mix).astype(np.uint8)


def _gone_objects(agent: HTPAgent, hand: np.ndarray | None, goal_state: np.ndarray | None) -> set[int]:
    """Objects held (O_h) or delivered (O_g): no longer where the agent saw them."""
    colours = np.asarray(agent.target_colours, np.int64).reshape(-1)
    k = len(colours)
    gone: set[int] = set()
    if hand is not None:
        h = np.asarray(hand, np.float64).reshape(-1) > 0.5
        if h.shape != (k + 1,):
            raise ValueError(f"hand must be ({k + 1},) for the agent's {k} targets, got {h.shape}")
        gone |= {int(c) for c in colours[h[:k]]}
        if h[k]:
            gone.add(CONTAINER)
    if goal_state is not None:
        g = np.asarray(goal_state, np.float64).reshape(-1) > 0.5
        if g.shape != (k,):
            raise ValueError(f"goal_state must be ({k},) for the agent's {k} targets, got {g.shape}")
        gone |= {int(c) for c in colours[g]}
    return gone


def draw_htp_map(
    agent: HTPAgent,
    pose: Sequence[float],
    view: HTPView,
    *,
    trail: np.ndarray | None = None,
    ground_truth: GroundTruth | None = None,
    hand: np.ndarray | None = None,
    goal_state: np.ndarray | None = None,
) -> np.ndarray:
    """uint8 ``view.shape + (3,)`` RGB: the map part of `draw_htp_state` (no caption, no legend)."""
    pose = np.asarray(pose, np.float64).reshape(-1)
    if pose.shape != (3,) or not np.isfinite(pose).all():
        raise ValueError(f"pose must be 3 finite numbers (odometry x, y, yaw), got {pose.tolist()}")
    gone = _gone_objects(agent, hand, goal_state)
    sz = _sizes(view.ppm)
    state = agent.map.state_at(view.pixel_centres())
    img = np.empty((*view.shape, 3), np.uint8)
    img[:] = UNKNOWN_RGB
    img[state == FREE] = FREE_RGB
    img[state == OCCUPIED] = OCCUPIED_RGB
    if ground_truth is not None:
        _draw_truth(img, view, ground_truth, sz)
    info = getattr(agent, "info", {}) or {}
    line = sz["line"]
    if trail is not None and len(trail) > 1:
        px = view.to_pixel(np.asarray(trail, np.float64).reshape(-1, 2)).astype(np.int32)
        cv2.polylines(img, [px.reshape(-1, 1, 2)], False, AGENT_RGB, line, cv2.LINE_AA)
    subgoal = info.get("subgoal")
    plan = agent.controller.plan
    if subgoal is not None and plan is not None and len(plan.points) > 1:
        px = view.to_pixel(plan.points).astype(np.int32)
        cv2.polylines(img, [px.reshape(-1, 1, 2)], False, SUBGOAL_RGB, line, cv2.LINE_AA)
    # The graph: edges, then nodes at their end points.
    nodes = view.to_pixel(agent.graph.positions.reshape(-1, 2))
    for i, j in agent.graph.edges:
        cv2.line(img, _pt(nodes[i]), _pt(nodes[j]), GRAPH_RGB, line + 1, cv2.LINE_AA)
    for p in nodes:
        cv2.circle(img, _pt(p), sz["node"] + 1, (0, 0, 0), -1, cv2.LINE_AA)
        cv2.circle(img, _pt(p), sz["node"], GRAPH_RGB, -1, cv2.LINE_AA)
    # Frontiers: yellow circles, the chosen one doubled.
    points = info.get("frontiers")
    scores = info.get("frontier_scores")
    choice = info.get("frontier_choice")
    fpx = np.zeros((0, 2), np.int64) if points is None else view.to_pixel(np.asarray(points).reshape(-1, 2))
    for k, p in enumerate(fpx):
        cv2.circle(img, _pt(p), sz["frontier"], FRONTIER_RGB, 2, cv2.LINE_AA)
        if choice is not None and k == int(choice):
            cv2.circle(img, _pt(p), sz["frontier"] + 4, FRONTIER_RGB, 2, cv2.LINE_AA)
    # Objects the agent has located.
    nav_map = getattr(agent, "nav_map", None)
    for obj, xy in sorted((getattr(nav_map, "objects", None) or {}).items()):
        if int(obj) in gone:
            continue
        c = _pt(view.to_pixel(np.asarray(xy, np.float64)))
        cv2.circle(img, c, sz["object"] + 1, (0, 0, 0), -1, cv2.LINE_AA)
        cv2.circle(img, c, sz["object"], object_rgb(int(obj)), -1, cv2.LINE_AA)
    # The A* subgoal and the waypoint.
    waypoint = info.get("waypoint")
    if subgoal is not None and waypoint is not None:
        cv2.circle(img, _pt(view.to_pixel(np.asarray(waypoint))), max(2, line + 1), SUBGOAL_RGB, -1)
    if subgoal is not None:
        star = star_points(_pt(view.to_pixel(np.asarray(subgoal))), sz["star"])
        cv2.fillPoly(img, [star], SUBGOAL_RGB, cv2.LINE_AA)
        cv2.polylines(img, [star], True, (0, 0, 0), 1, cv2.LINE_AA)
    # The agent.
    centre = _pt(view.to_pixel(pose[:2]))
    yaw = view.heading(pose[2])
    r = sz["agent"]
    tip = (int(round(centre[0] + 2 * r * math.cos(yaw))), int(round(centre[1] - 2 * r * math.sin(yaw))))
    cv2.circle(img, centre, r, (255, 255, 255), -1, cv2.LINE_AA)
    cv2.circle(img, centre, r, AGENT_RGB, 2, cv2.LINE_AA)
    cv2.line(img, centre, tip, (0, 0, 0), 2, cv2.LINE_AA)
    # Numbers last, on top: closeness (blue) near the nodes, exploration scores (red) near the frontiers.
    target = _closeness_target(info)
    if target is not None and len(nodes):
        values = agent.node_closeness()[:, target]
        for p, v in zip(nodes, values, strict=True):
            if v < 0.005:  # never seen from there (or too far): no number, "0.00" everywhere hides the rest
                continue
            _text(img, f"{v:.2f}", (int(p[0]) + sz["node"] + 2, int(p[1]) - sz["node"] - 2), CLOSENESS_RGB)
    if scores is not None:
        for p, s in zip(fpx, np.asarray(scores, np.float64).reshape(-1), strict=True):
            if np.isfinite(s):
                label = f"{s:.1f}"
                (w, h), _ = cv2.getTextSize(label, _FONT, _FONT_SCALE, 1)
                # Centred under the circle.
                _text(img, label, (int(p[0]) - w // 2, int(p[1]) + sz["frontier"] + h + 5), SCORE_RGB)
    return img


def draw_htp_state(
    agent: HTPAgent,
    pose: Sequence[float],
    view: HTPView | None = None,
    *,
    trail: np.ndarray | None = None,
    ground_truth: GroundTruth | None = None,
    hand: np.ndarray | None = None,
    goal_state: np.ndarray | None = None,
    caption: Sequence[HeaderLine] | None = None,
    legend: bool = True,
) -> np.ndarray:
    """A picture of `agent`'s state after its last step (see the module docstring).

    Args:
      agent: an `HTPAgent` that has stepped at least once (its ``info`` is the last step's).
      pose: float ``(3,)`` the agent's odometry ``(x, y, yaw)`` (the observation it last stepped on).
      view: where to look (default `HTPView.around` the agent, in the odometry frame).
      trail: float ``(M, 2)`` odometry-frame positions so far, drawn in red.
      ground_truth: drawn faintly (the view needs the episode's start pose).
      hand, goal_state: the observation's O_h ``(K + 1,)`` and O_g ``(K,)``; objects held or delivered are
        not drawn where the agent last saw them.
      caption: header lines (text and RGB swatches, `viz.video.draw_header`); default `default_caption`.
      legend: draw the legend strip with a scale bar.
    Returns:
      uint8 ``(header_height(len(caption)) + view.shape[0] + legend rows, view.shape[1], 3)`` RGB: the
      caption rows, then the map (`draw_htp_map`), then the legend (`legend_height`, 0 without it).
    """
    if view is None:
        view = HTPView.around(agent, pose)
    if ground_truth is not None and view.start_pose is None:
        raise ValueError("ground truth needs a view with the episode's start_pose (world frame)")
    lines = list(default_caption(agent) if caption is None else caption)
    body = draw_htp_map(
        agent, pose, view, trail=trail, ground_truth=ground_truth, hand=hand, goal_state=goal_state
    )
    rows, cols = view.shape
    top = header_height(len(lines)) if lines else 0
    bottom = legend_height(cols, view.ppm, ground_truth is not None) if legend else 0
    img = np.empty((top + rows + bottom, cols, 3), np.uint8)
    img[:] = BACKGROUND
    if lines:
        draw_header(img, lines)
    img[top : top + rows] = body
    if legend:
        _legend(img, top + rows, view.ppm, legend_entries(ground_truth is not None))
    return img


__all__ = [
    "CLOSENESS_RGB",
    "FREE_RGB",
    "FRONTIER_RGB",
    "GRAPH_RGB",
    "OCCUPIED_RGB",
    "SCORE_RGB",
    "SUBGOAL_RGB",
    "UNKNOWN_RGB",
    "GroundTruth",
    "default_caption",
    "draw_htp_map",
    "draw_htp_state",
    "high_level_label",
    "legend_entries",
    "legend_height",
    "object_name",
    "object_rgb",
    "star_points",
]

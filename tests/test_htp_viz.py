"""Pictures of HTP's state (viz.htp) on a hand-made agent; recorded HTP episodes (evaluation.htp_video)."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from envkit import tiny_episode
from longhot_mjx import cli
from longhot_mjx.agents.htp.agent import CLOSENESS_SLOT, HTPAgent
from longhot_mjx.agents.htp.controller import CONTAINER, EXPLORE, GOAL, HighLevelAction
from longhot_mjx.agents.htp.mapping import FREE, OCCUPIED, UNKNOWN
from longhot_mjx.env.config import FORWARD, EnvConfig
from longhot_mjx.env.pool import build_pool
from longhot_mjx.errors import ConfigError
from longhot_mjx.evaluation.htp import evaluate_htp_pool
from longhot_mjx.evaluation.htp_video import run_htp_episode, still_name, video_name
from longhot_mjx.evaluation.rollout import RECORD_KEYS
from longhot_mjx.scenes import objects
from longhot_mjx.viz import htp as vh
from longhot_mjx.viz.htp_view import HTPView
from longhot_mjx.viz.video import header_height

ORACLE_COLOUR = "htp-nearest-frontier-oracle-closeness-colour-nav"
PPM = 20.0
EXTENT = (-2.0, -3.0, 6.0, 4.0)  # odometry frame, 8 m x 7 m
NODES = np.array([[0.0, 0.0], [2.5, 0.0], [2.5, 2.5]])
FRONTIERS = np.array([[4.5, 1.0], [4.0, -2.0]])
SUBGOAL = np.array([1.0, 2.5])
WALL = np.array([3.0, -0.5])  # a felt obstacle, at a cell centre
POSE = np.array([-1.0, 2.0, math.pi / 2])


def make_agent() -> HTPAgent:
    """An agent in a hand-made state: a free cone ahead of the start, one felt obstacle, three nodes on
    a path (two edges), stored closeness for red (palette 0; none at node 0), two frontiers and an A*
    subgoal."""
    agent = HTPAgent()
    agent.reset([0, 1])
    agent.map.update(np.full((32, 32), 5.0), np.zeros(3))  # nothing within 5 m: the view cone is free
    agent.map.mark_obstacle(WALL)
    for t, xy in enumerate(NODES):
        agent.graph.update(xy, 0.0, t)
    for i, value in enumerate([0.0, 0.55, 0.9]):
        score = np.zeros(10, np.float32)
        score[0] = value
        agent.graph.write(CLOSENESS_SLOT, score, node=i)
    agent.info = {
        "step": 7,
        "high_level": HighLevelAction("pickup", 0),
        "mode": "approach",
        "action": FORWARD,
        "frontiers": FRONTIERS,
        "frontier_scores": np.array([-4.3, -np.inf]),
        "frontier_choice": 0,
        "subgoal": SUBGOAL,
        "waypoint": None,
    }
    return agent


def colour_at(img: np.ndarray, view: HTPView, xy, top: int) -> np.ndarray:
    c, r = view.to_pixel(np.asarray(xy, np.float64))
    return img[top + r, c].astype(int)


def near(img_rgb: np.ndarray, colour, tol: int = 40) -> bool:
    return int(np.abs(img_rgb.astype(int) - np.asarray(colour)).max()) <= tol


def count_colour(patch: np.ndarray, colour, tol: int = 40) -> int:
    return int((np.abs(patch.astype(int) - np.asarray(colour)).max(axis=-1) <= tol).sum())


def test_view_pixels_follow_the_topdown_convention_and_the_start_pose():
    view = HTPView((0.0, 0.0, 10.0, 5.0), 10.0)
    assert view.shape == (50, 100)
    np.testing.assert_array_equal(view.to_pixel(np.array([[0.05, 0.05], [9.95, 4.95]])), [[0, 49], [99, 0]])
    # Pixel centres map back to their own pixels.
    centres = view.pixel_centres()
    assert centres.shape == (50, 100, 2)
    rows, cols = np.mgrid[0:50, 0:100]
    np.testing.assert_array_equal(view.to_pixel(centres), np.stack([cols, rows], axis=-1))
    # With the start pose, odometry (1, 0) is one metre along the start heading (+y): world (2, 4).
    world = HTPView((0.0, 0.0, 10.0, 5.0), 10.0, start_pose=(2.0, 3.0, math.pi / 2))
    np.testing.assert_array_equal(world.to_pixel(np.array([1.0, 0.0])), world.pixel(np.array([2.0, 4.0])))
    np.testing.assert_array_equal(world.to_pixel(world.pixel_centres()), np.stack([cols, rows], axis=-1))
    assert world.heading(0.0) == pytest.approx(math.pi / 2)
    with pytest.raises(ValueError, match="start_pose"):
        view.world_to_pixel(np.zeros(2))
    with pytest.raises(ValueError, match="extent"):
        HTPView((0.0, 0.0, -1.0, 5.0))
    with pytest.raises(ValueError, match="pixels_per_metre"):
        HTPView((0.0, 0.0, 1.0, 1.0), 0.0)


def test_hand_made_state_draws_map_graph_frontiers_subgoal_and_scores_where_they_are():
    agent = make_agent()
    view = HTPView(EXTENT, PPM)
    img = vh.draw_htp_state(agent, POSE, view)
    top = header_height(1)
    assert view.shape == (140, 160)
    assert img.shape == (top + 140 + vh.legend_height(160, PPM, False), 160, 3) and img.dtype == np.uint8
    # The map: cells under the chosen points are what the agent's map says.
    free, unknown = np.array([1.5, -0.6]), np.array([-1.5, -2.5])
    assert agent.map.state_at(free) == FREE and agent.map.state_at(unknown) == UNKNOWN
    assert agent.map.state_at(WALL) == OCCUPIED
    np.testing.assert_array_equal(colour_at(img, view, free, top), vh.FREE_RGB)
    np.testing.assert_array_equal(colour_at(img, view, unknown, top), vh.UNKNOWN_RGB)
    np.testing.assert_array_equal(colour_at(img, view, WALL, top), vh.OCCUPIED_RGB)
    # Nodes are yellow discs, edges yellow lines between them (mid-points), not across the missing edge.
    for xy in NODES:
        np.testing.assert_array_equal(colour_at(img, view, xy, top), vh.GRAPH_RGB)
    assert near(colour_at(img, view, NODES[:2].mean(axis=0), top), vh.GRAPH_RGB)
    assert near(colour_at(img, view, NODES[1:].mean(axis=0), top), vh.GRAPH_RGB)
    assert not near(colour_at(img, view, NODES[[0, 2]].mean(axis=0), top), vh.GRAPH_RGB)
    # Frontiers: yellow circles around their points (the chosen one doubled), not filled.
    r = max(5, round(0.3 * PPM))
    for k, xy in enumerate(FRONTIERS):
        c, row = view.to_pixel(xy)
        assert near(img[top + row, c + r], vh.FRONTIER_RGB) and near(img[top + row, c - r], vh.FRONTIER_RGB)
        assert not near(img[top + row, c], vh.FRONTIER_RGB)
        assert near(img[top + row, c + r + 4], vh.FRONTIER_RGB) == (k == 0)
    # The subgoal: an orange star.
    np.testing.assert_array_equal(colour_at(img, view, SUBGOAL, top), vh.SUBGOAL_RGB)
    # The agent: a white disc ringed in the agent colour, heading up (+y): white below its centre.
    c, row = view.to_pixel(POSE[:2])
    np.testing.assert_array_equal(img[top + row + 2, c], (255, 255, 255))
    assert near(img[top + row, c + max(5, round(0.2 * PPM))], vh.AGENT_RGB, 60)
    # Red scores under the frontier with a finite score only; blue closeness beside every node.
    for xy, scored in zip(FRONTIERS, [True, False], strict=True):
        c, row = view.to_pixel(xy)
        box = img[top + row + r : top + row + r + 20, c - 3 * r : c + 3 * r]
        assert (count_colour(box, vh.SCORE_RGB) > 5) == scored
    for xy, seen in zip(NODES, [False, True, True], strict=True):  # node 0 stored closeness 0: no number
        c, row = view.to_pixel(xy)
        box = img[top + row - 16 : top + row, c - 4 : c + 34]
        assert (count_colour(box, vh.CLOSENESS_RGB) > 5) == seen
    # Exploring: no object to score, so no blue numbers.
    agent.info["high_level"] = EXPLORE
    explore = vh.draw_htp_state(agent, POSE, view)
    assert count_colour(explore[top : top + 140], vh.CLOSENESS_RGB) == 0
    assert count_colour(img[top : top + 140], vh.CLOSENESS_RGB) > 20


def test_caption_names_the_high_level_action_and_its_object():
    agent = make_agent()
    assert vh.default_caption(agent) == [
        ["step 7   Pickup[red]", vh.object_rgb(0), "[approach]", "-> FORWARD"]
    ]
    assert vh.high_level_label(HighLevelAction("drop", GOAL)) == "Drop"
    assert vh.high_level_label(HighLevelAction("pickup", CONTAINER)) == "Pickup[container]"
    assert vh.high_level_label(EXPLORE) == "Explore" and vh.high_level_label(None) == "-"
    assert vh.object_name(GOAL) == "goal" and vh.object_name(1) == objects.TARGET_NAMES[1]
    with pytest.raises(ValueError, match="object ids"):
        vh.object_rgb(12)


def test_world_frame_ground_truth_and_located_objects():
    agent = make_agent()
    start = (5.0, 5.0, math.pi / 2)  # odometry x is world +y
    view = HTPView((0.0, 0.0, 12.0, 12.0), PPM, start_pose=start)
    container = np.array([1.0, -2.0])  # odometry frame: world (7, 6)
    agent.nav_map.set_object(CONTAINER, container)
    truth = vh.GroundTruth(
        targets=np.array([[2.0, 10.0]]),
        target_rgb=objects.TARGET_RGB[:1],
        goal=np.array([10.0, 2.0]),
        container=np.array([7.0, 6.0]),
    )
    img = vh.draw_htp_state(agent, POSE, view, ground_truth=truth)
    top = header_height(1)
    rows, cols = view.shape
    assert img.shape[0] == top + rows + vh.legend_height(cols, PPM, True)
    # Node 1, odometry (2.5, 0), stands at world (5, 7.5).
    c, r = view.world_to_pixel(np.array([5.0, 7.5]))
    np.testing.assert_array_equal(img[top + r, c], vh.GRAPH_RGB)
    # The located container is a disc in its colour.
    np.testing.assert_array_equal(colour_at(img, view, container, top), vh.object_rgb(CONTAINER))
    # The ground-truth goal: a faint green ring (blended, never the pure colour) around (10, 2).
    c, r = view.world_to_pixel(truth.goal)
    ring = img[top + r - 6 : top + r + 7, c - 6 : c + 7].astype(int)
    green = np.asarray(vh.object_rgb(GOAL))
    unknown = np.asarray(vh.UNKNOWN_RGB)
    blend = np.round((1 - vh.TRUTH_ALPHA) * unknown + vh.TRUTH_ALPHA * green)
    assert count_colour(ring, blend, 8) > 5 and count_colour(ring, green, 8) == 0
    # Held (O_h's container entry set), the container is no longer drawn where it was seen.
    held = vh.draw_htp_state(agent, POSE, view, hand=np.array([0, 0, 1]))
    assert not near(colour_at(held, view, container, top), vh.object_rgb(CONTAINER))
    with pytest.raises(ValueError, match="start_pose"):
        vh.draw_htp_state(agent, POSE, HTPView(EXTENT), ground_truth=truth)
    with pytest.raises(ValueError, match="hand"):
        vh.draw_htp_state(agent, POSE, view, hand=np.zeros(5))
    with pytest.raises(ValueError, match="pose"):
        vh.draw_htp_state(agent, np.array([0.0, np.nan, 0.0]), view)


def test_default_view_covers_what_the_agent_knows():
    agent = make_agent()
    view = HTPView.around(agent, POSE, margin=1.0, pixels_per_metre=10)
    x0, y0, x1, y1 = view.extent
    pts = np.concatenate([NODES, FRONTIERS, POSE[None, :2]])
    assert (pts[:, 0] >= x0 + 1).all() and (pts[:, 0] <= x1 - 1).all()
    assert (pts[:, 1] >= y0 + 1).all() and (pts[:, 1] <= y1 - 1).all()
    assert (
        vh.draw_htp_state(agent, POSE, legend=False).shape[0]
        == header_height(1) + HTPView.around(agent, POSE).shape[0]
    )


# -- recorded episodes ------------------------------------------------------------------------------------


def read_frames(path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened()
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    return frames


def test_recorded_tiny_episode_is_the_evaluated_one(tmp_path):
    ep = tiny_episode()
    pool = build_pool([ep])
    config = EnvConfig(num_objects=3, collision="analytic", max_steps=30)
    run = run_htp_episode(ORACLE_COLOUR, pool, 0, config, out_dir=tmp_path, still_every=10)
    (rec,) = evaluate_htp_pool(ORACLE_COLOUR, pool, config, batch_size=1)
    assert run.record == rec and rec["steps"] == 30
    assert len(run.actions) == len(run.decisions) == len(run.modes) == 30 and run.odometry.shape == (31, 3)
    assert run.hand.shape == (31, 4) and run.goal_state.shape == (31, 3)
    assert run.video == tmp_path / video_name(0)
    frames = read_frames(run.video)
    assert len(frames) == run.frames == 31
    names = [p.name for p in run.stills]
    assert names[0] == still_name(0, 0, "start") and names[-1] == still_name(0, 30, "end")
    for t in (10, 20):  # periodic stills (named after an event if one happened then)
        assert any(n.startswith(f"htp_episode_0000_t{t:04d}_") for n in names)
    assert [p for p in run.stills if "_every" in p.name] == [
        tmp_path / still_name(0, t, "every") for t in (10, 20)
    ]
    first = cv2.imread(str(run.stills[0]))
    assert first.shape == frames[0].shape
    # The video's first frame is the start still, up to the codec's loss.
    assert np.abs(first.astype(int) - frames[0].astype(int)).mean() < 8
    assert all(p.stat().st_size < 300_000 for p in run.stills)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([video_name(0), *names])  # no temp files
    # Without a folder nothing is written, and the run is the same.
    again = run_htp_episode(ORACLE_COLOUR, pool, 0, config)
    assert again.record == rec and again.video is None and not again.stills
    np.testing.assert_array_equal(again.actions, run.actions)
    with pytest.raises(ConfigError, match="outside the pool"):
        run_htp_episode(ORACLE_COLOUR, pool, 1, config)


def test_evaluate_command_writes_htp_videos(tmp_path, capsys):
    argv = ["evaluate", "--method", ORACLE_COLOUR, "--split", "test", "--episodes", "1", "--workers", "1"]
    argv += ["--set", "max_steps=12", "--set", "collision=analytic", "--batch", "1", "--video", "1"]
    assert cli.main([*argv, "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    [entry] = doc["videos"]
    rec = doc["records"][0]
    assert entry["matches_evaluation"] and entry["frames"] == 13 and entry["file"].endswith(video_name(0))
    assert {k: entry["metrics"][k] for k in RECORD_KEYS} == {k: rec[k] for k in RECORD_KEYS}
    assert len(read_frames(entry["file"])) == 13 and entry["stills"]
    assert "htp_episode_0000.mp4" in capsys.readouterr().out

"""HTP's weighted frontier exploration: per-cell frontier parents (segments), HTP-CNN's score source, the
weighted scorer, and an agent that goes to the frontier of the best-scored node-direction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from longhot_mjx.agents.htp.agent import HTPAgent, HTPConfig, HTPObservation
from longhot_mjx.agents.htp.frontiers import FrontierSet, FrontierTracker, detect_frontiers
from longhot_mjx.agents.htp.graph import TopologicalGraph
from longhot_mjx.agents.htp.mapping import FREE, OCCUPIED, UNKNOWN, MapWindow
from longhot_mjx.agents.htp.weighting import (
    EXPLORATION_SLOT,
    FrameExplorationScores,
    WeightedFrontier,
    slot_table,
)

CELL = 0.1
D = 12


def arc_room() -> np.ndarray:
    """A walled free square (cells 1..29) whose east wall is open onto unknown space over 2.8 m: one
    frontier, a straight line of cells at ix = 29, iy 1..28 (x = 2.95 m, y 0.15..2.85 m)."""
    s = np.full((30, 40), UNKNOWN, np.int8)
    s[:, :30] = FREE
    s[0, :30] = s[-1, :30] = s[:, 0] = OCCUPIED
    return s


def test_segments_give_each_part_of_a_frontier_the_direction_it_was_seen_in():
    win = MapWindow.from_state(arc_room(), CELL)
    agent = np.array([1.5, 1.5])
    fs = detect_frontiers(win, agent)
    assert len(fs) == 1  # one frontier, the open east side
    whole = FrontierTracker(D).update(fs, node=0, agent_xy=agent, agent_yaw=0.0)
    assert whole.parents.tolist() == [0]  # per frontier: the bearing of its centroid
    tracker = FrontierTracker(D, segments=True)
    seg = tracker.update(fs, node=0, agent_xy=agent, agent_yaw=0.0)
    # Per cell: bearings from (1.5, 1.5) to x = 2.95 span -43..+43 degrees; bins of 30 degrees centred on
    # 0: cells below -15 degrees get direction 11 (theta - 1), above +15 direction 1, the rest 0.
    assert sorted(seg.parents.tolist()) == [0, 1, 11]
    assert seg.sizes.sum() == fs.sizes.sum() and seg.reachable.all()
    for k in range(len(seg)):
        bearing = np.degrees(np.arctan2(*(seg.centroids[k] - agent)[::-1]))
        want = {0: (-15, 15), 1: (15, 45), 11: (-45, -15)}[int(seg.parents[k])]
        assert want[0] <= bearing <= want[1]
        assert np.isin(seg.point_cells[k], seg.members(k)).all()  # a representative point on its segment

    # Seen again from another node and heading: the cells keep their parents; cells new to the
    # boundary (the wall opened further north... here: one cell more) get the new node-direction.
    s = arc_room()
    s[-1, 29] = FREE  # the north wall's last cell opens: a new frontier cell at the top
    fs2 = detect_frontiers(MapWindow.from_state(s, CELL), agent)
    seg2 = tracker.update(fs2, node=3, agent_xy=agent, agent_yaw=math.pi / 2)
    assert sorted(seg2.parents.tolist()) == [0, 1, 11, 3 * D + 2]  # bearing 43 deg from heading bin 3: 2
    assert seg2.sizes[seg2.parents == 3 * D + 2].tolist() == [1]


def test_frame_scores_land_at_the_three_node_directions_around_the_heading():
    graph = TopologicalGraph(slots={EXPLORATION_SLOT: 1})
    source = FrameExplorationScores()
    loc = graph.update([0.0, 0.0], 0.0, step=0)  # heading bin 0: the right third is direction 11
    obs = HTPObservation(
        depth=np.zeros((4, 4)),
        odometry=np.zeros(3),
        hand=np.zeros(3),
        goal_state=np.zeros(2),
        closeness=np.zeros(10),
        exploration=np.array([0.7, 0.2, 0.4]),
    )
    source.observe(graph, obs, loc)
    table = slot_table(graph, EXPLORATION_SLOT)
    assert table.shape == (1, D)
    assert table[0, 11] == pytest.approx(0.7) and table[0, 0] == pytest.approx(0.2)
    assert table[0, 1] == pytest.approx(0.4) and np.isnan(table[0, 2:11]).all()
    with pytest.raises(ValueError, match="needs HTPObservation.exploration"):
        source.observe(graph, HTPObservation(**{**obs.__dict__, "exploration": None}), loc)
    with pytest.raises(ValueError, match="3 finite numbers"):
        source.observe(
            graph, HTPObservation(**{**obs.__dict__, "exploration": np.array([0.1, np.nan, 0])}), loc
        )


def fake_set(points, parents) -> FrontierSet:
    win = MapWindow.from_state(np.full((60, 60), FREE), CELL)
    points = np.asarray(points, np.float64)
    f = len(points)
    return FrontierSet(
        cells=win.to_cell(points),
        owner=np.arange(f),
        sizes=np.ones(f, np.int64),
        centroids=points,
        points=points,
        point_cells=win.to_cell(points),
        reachable=np.ones(f, bool),
        parents=np.asarray(parents, np.int64),
        window=win,
    )


def test_weighted_scorer_takes_the_best_node_direction_and_breaks_ties_by_distance():
    graph = TopologicalGraph(slots={EXPLORATION_SLOT: 1})
    graph.update([0.0, 0.0], 0.0, step=0)
    graph.write(EXPLORATION_SLOT, np.array([[0.3], [0.3], [0.6]]), 0, [2, 3, 4])
    scorer = WeightedFrontier(FrameExplorationScores(), graph, default=0.0)
    fs = fake_set([[4.0, 1.0], [1.0, 1.0], [2.0, 5.0], [3.0, 3.0]], [2, 3, 4, 7])
    scores = scorer(fs, np.zeros(2))
    assert int(np.argmax(scores)) == 2  # node-direction 4 scores 0.6
    assert scores[3] == pytest.approx(0.0, abs=1e-4)  # direction 7 was never scored: the default
    graph.write(EXPLORATION_SLOT, 0.3, 0, 4)
    scores = scorer(fs, np.zeros(2))
    assert int(np.argmax(scores)) == 1  # 2, 3 and 4 tie at 0.3: the nearest frontier (1, 1)
    graph.write(EXPLORATION_SLOT, 0.6, 0, 4)
    local = WeightedFrontier(FrameExplorationScores(), graph, distance_weight=0.1)
    # 0.6 - 0.1 * 5.39 m at (2, 5) against 0.3 - 0.1 * 1.41 m at (1, 1): the distance outweighs the score.
    assert int(np.argmax(local(fs, np.zeros(2)))) == 1


def blank(agent: HTPAgent, exploration) -> HTPObservation:
    return HTPObservation(
        depth=np.full((16, 16), 5.0, np.float32),  # nothing within range: the view cone is free
        odometry=np.zeros(3),
        hand=np.zeros(3),
        goal_state=np.zeros(2),
        closeness=np.zeros(10, np.float32),
        exploration=np.asarray(exploration, np.float32),
    )


@pytest.mark.parametrize(
    ("scores", "side"), [((0.9, 0.1, 0.1), "right"), ((0.1, 0.9, 0.1), "middle"), ((0.1, 0.1, 0.9), "left")]
)
def test_agent_goes_to_the_frontier_of_the_best_scored_third(scores, side):
    agent = HTPAgent(HTPConfig(), exploration=FrameExplorationScores())
    agent.reset([3, 5])
    d = agent.step(blank(agent, scores))
    assert d.info["mode"] == "explore" and d.info["frontier_choice"] is not None
    goal = agent.explore_state.frontier_goal
    bearing = math.degrees(math.atan2(goal[1], goal[0]))
    lo, hi = {"right": (-46, -15), "middle": (-15, 15), "left": (15, 46)}[side]
    assert lo <= bearing <= hi, bearing
    # The view's boundary is one frontier, split into three segments by the thirds it was seen in; the
    # NearestFrontier agent keeps it whole (one parent, one point).
    assert len(d.info["frontiers"]) == 3
    nearest = HTPAgent(HTPConfig())
    nearest.reset([3, 5])
    assert len(nearest.step(blank(nearest, scores)).info["frontiers"]) == 1


@pytest.mark.parametrize("commit", [True, False])
def test_the_goal_frontier_is_kept_while_new_views_rescore_the_others(commit):
    agent = HTPAgent(HTPConfig(weighted_commit=commit), exploration=FrameExplorationScores())
    agent.reset([3, 5])
    agent.step(blank(agent, (0.9, 0.1, 0.1)))  # the right third's frontier becomes the goal
    first = agent.explore_state.frontier_goal.copy()
    assert math.atan2(first[1], first[0]) < 0
    for _ in range(HTPConfig().frontier_every):  # views now score the left third best; then a rescoring
        agent.step(blank(agent, (0.1, 0.1, 0.9)))
    goal = agent.explore_state.frontier_goal
    # Committed, the goal stays until reached, unreachable or explored; else the rescoring moves it left.
    assert np.array_equal(goal, first) == commit
    assert commit or math.atan2(goal[1], goal[0]) > math.radians(15)

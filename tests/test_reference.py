"""Reference routes: G_ref's greedy order and tie rule, and G_ref^R against routes known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from longhot_mjx.errors import EpisodeError
from longhot_mjx.scenes.apartments import TinyGenerator
from longhot_mjx.scenes.geodesics import VisibilityGraph, segments_blocked
from longhot_mjx.scenes.reference import (
    REACH,
    TIE,
    compute_reference,
    distance_table,
    greedy_order,
    is_greedy,
    reach_route_length,
)

#: An open plane (one box far away).
OPEN = VisibilityGraph(np.array([[-100.0, -100.0, -99.0, -99.0]]))


def _rotate(points, angle: float = 0.3) -> np.ndarray:
    """Turn points about the origin, so that no circle point lies where the answer is."""
    c, s = math.cos(angle), math.sin(angle)
    return np.asarray(points, float) @ np.array([[c, s], [-s, c]])


def test_collinear_regions_end_at_the_goal_disc():
    # Straight through the container's and the target's discs, stopping R short of the goal.
    centres = _rotate([[5.0, 0.0], [10.0, 0.0], [15.0, 0.0]])
    assert reach_route_length(OPEN, _rotate([[0.0, 0.0]])[0], centres) == pytest.approx(
        15.0 - REACH, abs=1e-6
    )


def test_touching_a_disc_on_the_way():
    # The container off the line: the route touches its disc where the reflection law holds (by symmetry
    # straight below its centre), then heads for the goal's disc: 2 * |(0,0)-(5,1.5)| - R.
    start, centres = _rotate([[0.0, 0.0]])[0], _rotate([[5.0, 3.0], [10.0, 0.0]])
    truth = 2 * math.hypot(5.0, 3.0 - REACH) - REACH
    assert reach_route_length(OPEN, start, centres) == pytest.approx(truth, abs=1e-6)
    # Without sliding the touching point, the circle points' spacing alone would cost millimetres.
    assert reach_route_length(OPEN, start, centres, circle_points=8) == pytest.approx(truth, abs=1e-6)


def test_start_within_reach_and_everything_within_reach():
    # The start is within R of the container: that leg is empty.
    assert reach_route_length(OPEN, np.array([0.0, 0.0]), [[1.0, 0.0], [10.0, 0.0]]) == pytest.approx(8.5)
    assert reach_route_length(OPEN, np.array([0.0, 0.0]), [[1.0, 0.0], [0.0, 1.0]]) == 0.0


def test_reach_through_a_wall():
    # A wall with no door between the start and the goal: within R of the goal's centre across the wall.
    wall = VisibilityGraph(np.array([[-0.05, -10.0, 0.05, 10.0]]))
    start = np.array([-3.0, 0.0])
    assert reach_route_length(wall, start, [[1.0, 0.0]]) == pytest.approx(3.0 - (REACH - 1.0), abs=1e-9)
    assert wall.distance(start, np.array([1.0, 0.0])) > 20.0  # centre to centre: round the wall's end


def test_unreachable_region_raises():
    # The goal in a closed box room, more than R from any point outside it.
    room = np.array(
        [[4.0, -3.0, 10.0, -2.9], [4.0, 2.9, 10.0, 3.0], [4.0, -3.0, 4.1, 3.0], [9.9, -3.0, 10.0, 3.0]]
    )
    with pytest.raises(EpisodeError, match="no route"):
        reach_route_length(VisibilityGraph(room), np.array([0.0, 0.0]), [[7.0, 0.0]])


def test_greedy_order_and_its_tie_rule():
    pairs = np.array([[0.0, 3.0, 1.0], [3.0, 0.0, 2.0], [1.0, 2.0, 0.0]])
    assert greedy_order(np.array([2.0, 5.0, 4.0]), pairs) == (0, 2, 1)
    # Equal distances, and distances within TIE of each other: the lowest index wins.
    assert greedy_order(np.array([4.0, 4.0, 4.0]), pairs)[0] == 0
    assert greedy_order(np.array([4.0 + TIE / 2, 5.0, 4.0]), pairs)[0] == 0
    assert greedy_order(np.array([4.0 + 3 * TIE, 5.0, 4.0]), pairs)[0] == 2
    assert is_greedy((0, 2, 1), np.array([4.0, 5.0, 4.0]), pairs)
    assert is_greedy((2, 0, 1), np.array([4.0, 5.0, 4.0]), pairs)  # a tie: either is greedy
    assert not is_greedy((1, 0, 2), np.array([4.0, 5.0, 4.0]), pairs)
    with pytest.raises(EpisodeError, match="unreachable"):
        greedy_order(np.array([math.inf, math.inf]), np.zeros((2, 2)))


def test_reference_of_a_tiny_flat_episode():
    g = VisibilityGraph.from_plan(TinyGenerator()(0))
    start, container, goal = np.array([1.0, 1.0]), np.array([3.0, 5.0]), np.array([6.5, 1.5])
    targets = np.array([[2.0, 1.0], [2.0, 3.0], [1.0, 5.0]])
    ref = compute_reference(g, start, container, targets, goal)
    d = distance_table(g, np.vstack([start, container, targets, goal]))
    np.testing.assert_allclose(d, d.T)
    # From the container (3, 5): target 2 (2.0 m), then target 1, then target 0; then through the door.
    assert ref.order == (2, 1, 0)
    stops = [0, 1, 4, 3, 2, 5]
    np.testing.assert_allclose(ref.legs, [d[a, b] for a, b in zip(stops[:-1], stops[1:], strict=True)])
    assert ref.g_ref == pytest.approx(ref.legs.sum())
    assert 0 < ref.g_ref_r < ref.g_ref
    fine = reach_route_length(g, start, np.vstack([container, targets[[2, 1, 0]], goal]), circle_points=512)
    assert ref.g_ref_r == pytest.approx(fine, abs=0.02)
    # A route by hand: up to (2, 3.9), within R of the container, target 2 and target 1 at once; down within R
    # of target 0; over the partition's lower end (its inflated top at y = 2.7) to within R of the goal.
    hand = np.array([start, [2.0, 3.9], [2.0, 2.45], [3.75, 2.72], [4.25, 2.72], [5.3, 2.2]])
    assert not segments_blocked(hand[:-1], hand[1:], g.boxes).any()
    for centre, p in [(container, 1), (targets[2], 1), (targets[1], 1), (targets[0], 2), (goal, 5)]:
        assert np.hypot(*(hand[p] - centre)) <= REACH
    assert ref.g_ref_r <= np.hypot(*np.diff(hand, axis=0).T).sum()

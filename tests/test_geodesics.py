"""Exact geodesics: the visibility graph against distances known in closed form, and its exact tests."""

from __future__ import annotations

import math

import numpy as np
import pytest

from longhot_mjx.scenes.apartments import TinyGenerator
from longhot_mjx.scenes.floorplan import AGENT_RADIUS
from longhot_mjx.scenes.geodesics import (
    DEFAULT_SIDES,
    VisibilityGraph,
    arc_excess,
    clearance,
    segments_blocked,
)

R = AGENT_RADIUS


def _angle(v: np.ndarray) -> float:
    return math.atan2(v[1], v[0])


def around_corners(a: np.ndarray, b: np.ndarray, corners: list[np.ndarray], turn: int) -> float:
    """Length of the path from `a` to `b` that wraps, in order, circles of radius R about `corners`.

    `turn` +1: the path turns left (counter-clockwise round the corners), -1: right. The path is the
    tangent from `a` to the first circle, arcs and the straight common tangents between consecutive
    circles (same radius: parallel to the centre line, as long as it), the tangent to `b`.
    """
    total = 0.0

    def tangent_from(p: np.ndarray, c: np.ndarray) -> tuple[float, float]:
        """Length of the tangent from p to circle c, and the angle on c where it touches."""
        d = float(np.hypot(*(p - c)))
        return math.sqrt(d * d - R * R), _angle(p - c) + turn * math.acos(R / d)

    def tangent_to(p: np.ndarray, c: np.ndarray) -> tuple[float, float]:
        d = float(np.hypot(*(p - c)))
        return math.sqrt(d * d - R * R), _angle(p - c) - turn * math.acos(R / d)

    t, entry = tangent_from(a, corners[0])
    total += t
    for c0, c1 in zip(corners[:-1], corners[1:], strict=True):
        out = _angle(c1 - c0) - turn * math.pi / 2  # common tangent of equal circles: normal to c0 -> c1
        total += R * ((turn * (out - entry)) % (2 * math.pi)) + float(np.hypot(*(c1 - c0)))
        entry = out
    t, leave = tangent_to(b, corners[-1])
    return total + R * ((turn * (leave - entry)) % (2 * math.pi)) + t


def _check(graph: VisibilityGraph, a, b, truth: float) -> float:
    """The graph's distance: never below the truth, within the polygon's bound above it."""
    d = graph.distance(np.asarray(a, float), np.asarray(b, float))
    assert d >= truth - 1e-9, (d, truth)
    return d / truth - 1.0


def test_straight_line_is_euclidean():
    g = VisibilityGraph(np.array([[0.0, 0.0, 1.0, 1.0]]))
    assert g.distance(np.array([-1.0, -0.5]), np.array([3.0, -0.5])) == pytest.approx(4.0, abs=1e-12)
    # Grazing the inflated side (0.2 below the box) is allowed: touching is not entering.
    assert g.distance(np.array([-1.0, -0.2]), np.array([3.0, -0.2])) == pytest.approx(4.0, abs=1e-12)


def test_pillar_in_a_room():
    """A square pillar between two points: over its top, two quarter-ish arcs and its width."""
    pillar = np.array([[0.0, 0.0, 1.0, 1.0]])
    g = VisibilityGraph(pillar)
    a, b = np.array([-2.0, 0.5]), np.array([3.0, 0.5])
    truth = around_corners(a, b, [np.array([0.0, 1.0]), np.array([1.0, 1.0])], turn=-1)
    # Worked by hand: tangents 2 x 2.0518, arcs 2 x 0.2 x 0.3422, the pillar's width 1.
    assert truth == pytest.approx(2 * 2.05183 + 2 * 0.2 * 0.34218 + 1.0, abs=1e-4)
    assert 0 <= _check(g, a, b, truth) <= 1e-3


def test_corridor_corner():
    """An L-shaped corridor: round the inner corner of its walls, a quarter turn about one circle."""
    walls = np.array(
        [
            [0.0, 0.0, 5.0, 0.1],  # the inner block's walls: x in [0, 5], y in [0, 5] is solid
            [0.0, 0.0, 5.0, 5.0],
            [-1.5, -1.5, 5.0, -1.4],  # outer walls of the corridor, 1.4 m away
            [-1.5, -1.5, -1.4, 5.0],
        ]
    )
    g = VisibilityGraph(walls)
    a, b = np.array([4.0, -0.7]), np.array([-0.7, 4.0])
    truth = around_corners(a, b, [np.array([0.0, 0.0])], turn=-1)
    assert 0 <= _check(g, a, b, truth) <= arc_excess()


def test_doorway():
    """Through a doorway, round the end of the wall below it (two corners 0.1 m apart)."""
    t = 0.05
    walls = np.array([[-t, -5.0, t, 0.0], [-t, 1.2, t, 5.0]])  # a wall on x = 0 with a door at 0 < y < 1.2
    g = VisibilityGraph(walls)
    a, b = np.array([-2.0, -1.0]), np.array([2.0, -1.0])
    truth = around_corners(a, b, [np.array([-t, 0.0]), np.array([t, 0.0])], turn=-1)
    assert 0 <= _check(g, a, b, truth) <= arc_excess()
    # Straight through the door: Euclidean.
    assert g.distance(np.array([-2.0, 0.6]), np.array([2.0, 0.6])) == pytest.approx(4.0, abs=1e-12)
    # In a closed room, a door narrower than the agent (0.39 m < 2 r) is shut.
    room = [[-5, -5, 5, -4.9], [-5, 4.9, 5, 5], [-5, -5, -4.9, 5], [4.9, -5, 5, 5]]
    shut = VisibilityGraph(np.array([[-t, -5.0, t, 0.0], [-t, 0.39, t, 5.0], *room]))
    assert shut.distance(np.array([-2.0, 0.2]), np.array([2.0, 0.2])) == math.inf


@pytest.mark.parametrize("shape", ["pillar", "corner", "doorway"])
def test_error_bound_over_random_cases(shape):
    """Random closed-form cases: the graph is never short, 0.5 % long at p99 and 1 % at most."""
    rng = np.random.default_rng({"pillar": 1, "corner": 2, "doorway": 3}[shape])
    errors = []
    for _ in range(60):
        w, h = rng.uniform(0.1, 2.0, size=2)
        box = np.array([0.0, 0.0, w, h])
        g = VisibilityGraph(box[None])
        if shape == "pillar":  # from left to right of the pillar, over its top or under it
            a = np.array([-rng.uniform(0.5, 4.0), rng.uniform(0.0, h)])
            b = np.array([w + rng.uniform(0.5, 4.0), rng.uniform(0.0, h)])
            ways = [
                ([np.array([0.0, h]), np.array([w, h])], -1),
                ([np.array([0.0, 0.0]), np.array([w, 0.0])], 1),
            ]
        elif shape == "corner":  # from below the box to its left, round its lower-left corner
            a = np.array([rng.uniform(0.0, w), -rng.uniform(0.3, 4.0)])
            b = np.array([-rng.uniform(0.3, 4.0), rng.uniform(0.0, h)])
            ways = [([np.array([0.0, 0.0])], -1)]
        else:  # a wall piece beside a doorway: from one side to the other, round its top (or bottom) end
            box = np.array([-0.05, -5.0, 0.05, 0.0])
            g = VisibilityGraph(box[None])
            a = np.array([-rng.uniform(0.3, 4.0), -rng.uniform(0.3, 3.0)])
            b = np.array([rng.uniform(0.3, 4.0), -rng.uniform(0.3, 3.0)])
            ways = [
                ([np.array([-0.05, 0.0]), np.array([0.05, 0.0])], -1),
                ([np.array([-0.05, -5.0]), np.array([0.05, -5.0])], 1),
            ]
        if not segments_blocked(a[None], b[None], g.boxes)[0]:
            truth = float(np.hypot(*(b - a)))
        else:
            truth = min(around_corners(a, b, corners, turn) for corners, turn in ways)
        errors.append(_check(g, a, b, truth))
    errors = np.asarray(errors)
    assert len(errors) >= 50
    assert np.percentile(errors, 99) <= 0.005 and errors.max() <= 0.01
    assert errors.max() <= arc_excess(DEFAULT_SIDES)  # the stated per-arc bound holds for the whole path


def test_segments_blocked_matches_dense_sampling():
    """The exact segment test against the clearance sampled densely along random segments."""
    plan = TinyGenerator()(0)
    boxes = plan.obstacle_boxes
    rng = np.random.default_rng(0)
    a = rng.uniform([-0.5, -0.5], [8.5, 6.5], size=(400, 2))
    b = a + rng.normal(scale=2.0, size=(400, 2))
    got = segments_blocked(a, b, boxes)
    t = np.linspace(0.0, 1.0, 2001)[:, None]
    worst = np.array([clearance(p + t * (q - p), boxes).min() for p, q in zip(a, b, strict=True)])
    clear = np.abs(worst - R) > 2e-3  # sampling resolves the margin only away from grazing
    assert clear.sum() > 350
    np.testing.assert_array_equal(got[clear], worst[clear] < R)


def test_tiny_flat_distances_through_the_door():
    """Across the tiny flat's partition: through its door, never shorter than the straight line."""
    g = VisibilityGraph.from_plan(TinyGenerator()(0))
    a, b = np.array([2.0, 1.0]), np.array([6.0, 1.0])
    d = g.distance(a, b)
    # Round the partition's lower end (x = 4 +- 0.05, y = 2.5): the same closed form as a doorway.
    truth = around_corners(a, b, [np.array([3.95, 2.5]), np.array([4.05, 2.5])], turn=-1)
    assert truth <= d <= truth * (1 + arc_excess())
    src = g.source(a)
    np.testing.assert_allclose(src.to(np.array([b, [2.0, 2.0]])), [d, 1.0], rtol=1e-12)
    with pytest.raises(ValueError, match="closer than the agent radius"):
        g.source(np.array([4.0, 1.0]))  # inside the partition


@pytest.mark.parametrize(
    "box, a",
    [
        ([7.55, 5.25, 7.65, 7.1], [7.85, 6.05]),  # a wall piece of a test scene, the point on its side
        ([0.0, 0.0, 1.0, 1.0], [1.2, 0.5]),
        ([2.35, 1.15, 3.45, 2.05], [3.65, 1.75]),
    ],
)
def test_a_point_on_an_inflated_side_gets_round_the_corner(box, a):
    """From a point exactly r from a box's side (a navigable cell centre can be), along the side and round
    its corner: the segment along the side must not be lost to rounding in the tangent test."""
    box, a = np.asarray(box), np.asarray(a, float)
    g = VisibilityGraph(box[None])
    assert clearance(a, g.boxes) == pytest.approx(R, abs=1e-12)
    b = np.array([box[2] - 1.0, box[1] - 1.2])  # below-left of the lower-right corner
    truth = around_corners(a, b, [box[[2, 1]]], turn=-1)
    assert 0 <= _check(g, a, b, truth) <= arc_excess()

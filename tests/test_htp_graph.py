"""HTP's topological graph: nodes beyond 2 m, edges on transitions, heading bins, last visits and slots."""

from __future__ import annotations

import math

import numpy as np
import pytest

from longhot_mjx.agents.htp.graph import (
    GraphConfig,
    TopologicalGraph,
    direction_to_heading,
    heading_to_direction,
)


def test_heading_bins_are_30_degrees_centred_on_multiples_of_30():
    deg = np.array([0, 14.9, 15.1, 29, 30, 44.9, 90, 179, 181, -14.9, -15.1, -30, -90, 345.1, 360, 720 + 60])
    want = np.array([0, 0, 1, 1, 1, 1, 3, 6, 6, 0, 11, 11, 9, 0, 0, 2])
    np.testing.assert_array_equal(heading_to_direction(np.deg2rad(deg)), want)
    assert heading_to_direction(math.radians(15.0)) == 1  # half-way: the counter-clockwise bin
    assert isinstance(heading_to_direction(0.3), int)
    # Every heading the agent can have (k turns of 30 degrees, accumulated in float32) is a bin centre.
    yaw = np.float32(0.0)
    for k in range(1, 40):
        yaw = np.float32((yaw + np.float32(math.radians(30)) + np.pi) % (2 * np.pi) - np.pi)
        assert heading_to_direction(float(yaw)) == k % 12
    np.testing.assert_allclose(
        direction_to_heading(np.arange(12)),
        np.deg2rad([0, 30, 60, 90, 120, 150, -180, -150, -120, -90, -60, -30]),
    )
    assert heading_to_direction(direction_to_heading(7, 8), 8) == 7


def test_a_node_is_added_only_beyond_the_distance_threshold():
    g = TopologicalGraph()
    loc = g.update([0.0, 0.0], 0.0, step=0)
    assert (loc.node, loc.new_node, loc.new_edge, loc.previous_node) == (0, True, False, -1)
    for x in [0.5, 1.0, 1.5, 2.0]:  # within 2 m of node 0 (2.0 exactly is within)
        loc = g.update([x, 0.0], 0.0, step=1)
        assert loc.node == 0 and not loc.new_node
    loc = g.update([2.01, 0.0], 0.0, step=2)
    assert (loc.node, loc.new_node, loc.new_edge, loc.previous_node) == (1, True, True, 0)
    np.testing.assert_allclose(g.positions, [[0.0, 0.0], [2.01, 0.0]])
    # Nearest-node localisation: 1.2 m from node 0 and 0.81 m from node 1 -> node 1, no new node.
    loc = g.update([1.2, 0.0], 0.0, step=3)
    assert (loc.node, loc.new_node, loc.new_edge) == (1, False, False)
    # 2 m from node 1 but 2.6 m from node 0: still within node 1.
    assert g.update([2.01, 2.0], 0.0, step=4).node == 1
    assert g.update([2.01, 2.02], 0.0, step=5).new_node
    assert g.num_nodes == 3


def test_edges_join_consecutive_nodes_only():
    g = TopologicalGraph(GraphConfig(node_distance=2.0))
    path = [(0, 0), (1, 0), (2.5, 0), (4.6, 0), (2.6, 0.2), (0.5, 0.1), (0.5, 2.6)]
    nodes = [g.update(p, 0.0, step=t).node for t, p in enumerate(path)]
    assert nodes == [0, 0, 1, 2, 1, 0, 3]
    np.testing.assert_array_equal(g.edges, [[0, 1], [0, 3], [1, 2]])
    adj = g.adjacency
    assert (adj == adj.T).all() and not adj.diagonal().any()
    np.testing.assert_array_equal(g.neighbours(0), [1, 3])
    # Going back over an existing edge (node 3 -> node 0) adds nothing new.
    loc = g.update((0.3, 0.0), 0.0, step=7)
    assert (loc.node, loc.previous_node, loc.new_edge) == (0, 3, False) and len(g.edges) == 3


def test_last_visit_times():
    g = TopologicalGraph()
    for t, p in enumerate([(0, 0), (3, 0), (3.5, 0), (0.2, 0), (0.1, 0.1)]):
        g.update(p, 0.0, step=10 + t)
    np.testing.assert_array_equal(g.last_visit, [14, 12])


def test_slots_store_per_node_direction_values():
    g = TopologicalGraph(slots={"feature": 4, "explore": 1, "close": 10})
    g.update([0, 0], math.radians(60), step=0)
    assert g.current_direction == 2
    g.write("feature", [1, 2, 3, 4])
    g.write("explore", [[0.1], [0.2], [0.3]], directions=[g.current_direction + d for d in (-1, 0, 1)])
    g.update([0, 0], math.radians(-30), step=1)
    g.write("explore", 0.9, directions=[-1, 0, 1])  # wraps: 11, 0, 1
    feat, filled = g.slot("feature"), g.filled("feature")
    assert feat.shape == (1, 12, 4) and filled.sum() == 1 and filled[0, 2]
    np.testing.assert_allclose(feat[0, 2], [1, 2, 3, 4])
    assert (feat[0, :2] == 0).all()
    np.testing.assert_allclose(
        g.slot("explore")[0, :, 0], [0.9, 0.9, 0.2, 0.3, 0, 0, 0, 0, 0, 0, 0, 0.9], atol=1e-7
    )
    assert not g.filled("close").any()
    with pytest.raises(ValueError):
        g.slot("feature")[0, 0, 0] = 5.0  # read-only views
    with pytest.raises(ValueError, match="takes"):
        g.write("feature", [1, 2, 3])
    with pytest.raises(KeyError, match="no slot"):
        g.write("nope", 1.0)
    with pytest.raises(IndexError):
        g.write("explore", 1.0, node=3)


def test_growth_keeps_everything():
    g = TopologicalGraph(slots={"s": 2})
    for i in range(40):  # beyond the initial capacity of 16
        g.update([3.0 * i, 0.0], 0.0, step=i)
        g.write("s", [i, -i])
    assert g.num_nodes == 40 and len(g.edges) == 39
    np.testing.assert_allclose(g.slot("s")[:, 0], np.stack([np.arange(40), -np.arange(40)], -1))
    np.testing.assert_array_equal(g.last_visit, np.arange(40))
    np.testing.assert_allclose(g.positions[:, 0], 3.0 * np.arange(40))
    assert g.node_direction(3, 13) == 37 and g.split_node_direction(37) == (3, 1)
    g.reset()
    assert g.num_nodes == 0 and g.current_node == -1 and g.slot("s").shape == (0, 12, 2)
    with pytest.raises(ValueError, match="finite"):
        g.update([np.nan, 0.0], 0.0, step=0)

"""F_A's latents at the graph's node-directions: stored where the agent stands and faces, replaced by a
later view, read back per node and as padded batches."""

from __future__ import annotations

import math

import numpy as np
import pytest

from longhot_mjx.agents.htp.graph import TopologicalGraph
from longhot_mjx.agents.htp.node_latents import (
    LATENT_SLOT,
    add_latent_slot,
    latent_table,
    node_features,
    pad_graph,
    stack_graphs,
    store_latent,
)


def z(v: float) -> np.ndarray:
    return np.full(32, v, np.float32)


def walk() -> TopologicalGraph:
    """Node 0 at the origin seen facing 0 and 30 degrees, then node 1 at 3 m seen facing 180 degrees."""
    g = TopologicalGraph(slots={"closeness": 10})
    add_latent_slot(g)
    add_latent_slot(g)  # a second call is a no-op
    g.update(np.zeros(2), 0.0, 0)
    store_latent(g, z(1.0))
    g.update(np.zeros(2), math.radians(30), 1)
    store_latent(g, z(2.0))
    g.update(np.array([3.0, 0.0]), math.pi, 2)
    store_latent(g, z(3.0))
    return g


def test_latents_land_at_the_current_node_direction_and_are_replaced():
    g = walk()
    table, filled = latent_table(g)
    assert table.shape == (2, 12, 32) and table.dtype == np.float32
    assert np.argwhere(filled).tolist() == [[0, 0], [0, 1], [1, 6]]
    np.testing.assert_array_equal(table[0, 0], z(1.0))
    np.testing.assert_array_equal(table[0, 1], z(2.0))
    np.testing.assert_array_equal(table[1, 6], z(3.0))
    assert not table[~filled].any()
    # Back at node 0 facing 0 degrees: the newer view replaces the older.
    g.update(np.array([0.5, 0.0]), 0.0, 3)
    store_latent(g, z(4.0))
    np.testing.assert_array_equal(latent_table(g)[0][0, 0], z(4.0))
    assert g.slot_sizes == {"closeness": 10, LATENT_SLOT: 32}


def test_node_features_concatenate_directions_in_order():
    g = walk()
    v = node_features(g)
    assert v.shape == (2, 12 * 32)
    np.testing.assert_array_equal(v[0, :32], z(1.0))
    np.testing.assert_array_equal(v[0, 32:64], z(2.0))
    np.testing.assert_array_equal(v[1, 6 * 32 : 7 * 32], z(3.0))
    both = node_features(g, (LATENT_SLOT, "closeness"))
    assert both.shape == (2, 12 * 42)
    np.testing.assert_array_equal(both[0, :32], z(1.0))


def test_padded_graphs_have_fixed_shapes():
    g = walk()
    p = pad_graph(g, 5)
    assert p.features.shape == (5, 12, 32) and p.filled.shape == (5, 12)
    assert p.node_mask.tolist() == [True, True, False, False, False]
    assert p.adjacency.shape == (5, 5) and p.adjacency[0, 1] == p.adjacency[1, 0] == 1
    assert p.adjacency.sum() == 2 and p.last_visit.tolist() == [1, 2, -1, -1, -1] and int(p.current) == 1
    np.testing.assert_array_equal(p.features[1, 6], z(3.0))
    assert not p.features[2:].any() and not p.filled[2:].any()
    one = TopologicalGraph()
    one.update(np.zeros(2), 0.0, 0)
    store_latent(one, z(5.0))  # the default graph declares the latent slot itself
    batch = stack_graphs([p, pad_graph(one, 5)])
    assert batch.features.shape == (2, 5, 12, 32) and batch.node_mask.sum(axis=1).tolist() == [2, 1]
    assert pad_graph(g, 5, (LATENT_SLOT, "closeness")).features.shape == (5, 12, 42)


def test_bad_calls_are_refused():
    g = TopologicalGraph(slots={"closeness": 10})
    add_latent_slot(g)
    with pytest.raises(ValueError, match="before the graph's first update"):
        store_latent(g, z(1.0))
    g.update(np.zeros(2), 0.0, 0)
    with pytest.raises(ValueError, match=r"\(32,\)"):
        store_latent(g, np.zeros(16))
    with pytest.raises(ValueError, match="non-finite"):
        store_latent(g, np.full(32, np.nan))
    with pytest.raises(ValueError, match="holds 32 floats, not 16"):
        add_latent_slot(g, 16)
    with pytest.raises(ValueError, match="more than max_nodes"):
        pad_graph(walk(), 1)
    with pytest.raises(ValueError, match="at least one graph"):
        stack_graphs([])

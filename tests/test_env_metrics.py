"""Metrics on hand-computed trajectories and aggregation (docs/task.md §6)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from envkit import run_actions, tiny_env
from longhot_mjx.env.config import DROP, FORWARD, PICKUP, TURN_LEFT
from longhot_mjx.env.metrics import aggregate, efficiency, mean_ci95


def test_success_spl_and_energy_of_a_short_delivery():
    # Two targets beside the goal; G_ref = 1.0. Walk 0.5 m, pick both, drop at the goal: success, SPL = 1.
    env = tiny_env(
        episode=dict(
            start_position=[5.5, 1.2],
            goal=[6.5, 2.0],
            targets=[[6.0, 1.2], [6.3, 1.6]],
            g_ref=1.0,
            g_ref_r=0.3,
        )
    )
    s = run_actions(env, [FORWARD, FORWARD, PICKUP, PICKUP, DROP])[-1]
    m = {k: float(v) for k, v in s.metrics.items()}
    assert m["success"] == 1.0 and m["progress"] == 1.0 and m["picked"] == 1.0
    assert m["g_pl"] == pytest.approx(0.5)
    assert m["spl"] == pytest.approx(1.0)  # min(G_ref / G_pl, 1) = min(2, 1)
    assert m["spl_r"] == m["ppl_r"] == pytest.approx(0.6)  # against G_ref^R: 0.3 / 0.5
    assert m["energy"] == pytest.approx(0.0)


def test_a_delivery_without_moving_has_efficiency_one():
    # Everything within reach of the start: pick both targets and drop at the goal without a step. The
    # factor is min(G_ref / 0, 1) = 1, so SPL = PPL = SPL-R = 1.
    env = tiny_env(
        episode=dict(start_position=[6.0, 1.6], goal=[6.5, 2.0], targets=[[6.0, 1.2], [6.3, 1.6]], g_ref=1.0)
    )
    s = run_actions(env, [PICKUP, PICKUP, DROP])[-1]
    m = {k: float(v) for k, v in s.metrics.items()}
    assert m["success"] == 1.0 and m["g_pl"] == 0.0
    assert m["spl"] == m["ppl"] == m["spl_r"] == m["ppl_r"] == 1.0
    assert float(efficiency(jnp.float32(2.0), jnp.float32(0.0))) == 1.0
    assert float(efficiency(jnp.float32(2.0), jnp.float32(4.0))) == 0.5


def test_ppl_picked_and_energy_of_a_partial_episode():
    # Three targets; deliver one after walking 1.0 m with G_ref = 0.5: PPL = (1/3) * 0.5.
    env = tiny_env(
        episode=dict(
            start_position=[5.0, 1.2],
            goal=[6.5, 2.0],
            targets=[[5.2, 1.2], [2.0, 2.0], [1.0, 5.0]],
            g_ref=0.5,
        )
    )
    s = run_actions(env, [PICKUP, FORWARD, FORWARD, FORWARD, FORWARD, DROP])[-1]
    m = {k: float(v) for k, v in s.metrics.items()}
    assert m["success"] == 0.0
    assert m["progress"] == pytest.approx(1 / 3)
    assert m["picked"] == pytest.approx(1 / 3)
    assert m["g_pl"] == pytest.approx(1.0)
    assert m["spl"] == 0.0
    assert m["ppl"] == pytest.approx((1 / 3) * 0.5)
    # Energy: the delivered target counts 0; the other two have not moved.
    pool = env.pool
    from longhot_mjx.env.fields import field_at

    d = [
        float(field_at(pool.goal_field[0], pool.grid_origin[0], pool.cell_size, np.asarray(p)))
        for p in [[5.2, 1.2], [2.0, 2.0], [1.0, 5.0]]
    ]
    assert m["energy"] == pytest.approx((d[1] + d[2]) / sum(d), rel=1e-5)


def test_energy_grows_when_a_target_is_carried_away():
    env = tiny_env(episode=dict(start_position=[2.0, 1.2], targets=[[2.2, 1.2], [2.0, 2.0], [1.0, 5.0]]))
    s = run_actions(
        env, [PICKUP, TURN_LEFT, TURN_LEFT, TURN_LEFT, TURN_LEFT, TURN_LEFT, TURN_LEFT] + [FORWARD] * 4
    )
    # Carried 1 m west, away from the goal in the east room: energy above 1.
    assert float(s[-1].metrics["energy"]) > 1.0


def test_mean_ci95_wilson_and_normal():
    r = mean_ci95([1, 1, 0, 1], binary=True)
    assert r["mean"] == 0.75
    lo, hi = r["ci95"]
    # Wilson interval for 3/4 at 95%: (0.3006, 0.9544).
    assert lo == pytest.approx(0.3006, abs=1e-3) and hi == pytest.approx(0.9544, abs=1e-3)
    for n in range(1, 30):  # all failures / all successes: the interval holds its mean exactly
        lo0, hi0 = mean_ci95([0] * n, binary=True)["ci95"]
        lo1, hi1 = mean_ci95([1] * n, binary=True)["ci95"]
        assert lo0 == 0.0 < hi0 and lo1 < hi1 == 1.0
    r2 = mean_ci95([0.2, 0.4, 0.6])
    half = 1.959963984540054 * 0.2 / np.sqrt(3)
    assert r2["ci95"] == pytest.approx([0.4 - half, 0.4 + half])
    with pytest.raises(ValueError):
        mean_ci95([])
    with pytest.raises(ValueError):
        mean_ci95([0.5], binary=True)
    assert mean_ci95([0.0, 0.0])["ci95"] == [0.0, 0.0]
    agg = aggregate(
        [{"success": 1, "progress": 1.0}, {"success": 0, "progress": 0.5}], ["success", "progress"]
    )
    assert agg["progress"]["mean"] == 0.75

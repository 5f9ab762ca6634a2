"""Long-HOT metrics (docs/task.md §6): per episode in JAX,
aggregated with 95% confidence intervals on the host.

Success: all K targets delivered. Progress: fraction delivered. %Picked: fraction picked at least once.
SPL = Success * min(G_ref / G_pl, 1); PPL = Progress * min(G_ref / G_pl, 1), G_pl the length moved (the
factor is 1 when G_pl = 0, as min(G_ref / 0, 1) is). SPL-R and PPL-R (an addition, docs/task.md §6): the same
against G_ref^R, the route in G_ref's order that only comes within R of each object and of the goal
(`scenes.reference`; stored with the episode for R = 1.5 m), so that an agent scores 1 only if it is as
short; the paper's SPL and PPL stay the primary figures.
Energy: sum_k d(target_k, goal) now / at the start (geodesic; a held target is at the agent, a delivered
one at 0).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import jax.numpy as jnp
import numpy as np

from longhot_mjx.env.fields import pooled_grid_at
from longhot_mjx.env.rules import DELIVERED, HELD, WorldState

#: The paper's metrics (its tables' columns), then SPL-R and PPL-R.
PAPER_METRICS = ("success", "progress", "spl", "ppl", "energy", "picked")
METRIC_NAMES = (*PAPER_METRICS, "spl_r", "ppl_r")


def goal_distances(
    world: WorldState, goal_field: jnp.ndarray, origin: jnp.ndarray, cell_size: float
) -> jnp.ndarray:
    """float32 (K,) geodesic distance of each target to the goal where it is now.

    `goal_field` is the pool's (P, H, W) array (indexed by the world's episode).
    """
    where = jnp.where((world.target_status == HELD)[:, None], world.pose[None, :2], world.target_pos)
    d = pooled_grid_at(goal_field, world.episode, origin, cell_size, where)
    return jnp.where(world.target_status == DELIVERED, 0.0, d)


def efficiency(g_ref: jnp.ndarray, g_pl: jnp.ndarray) -> jnp.ndarray:
    """min(G_ref / G_pl, 1), which is 1 when G_pl = 0."""
    return jnp.where(g_pl > 0, jnp.minimum(g_ref / jnp.where(g_pl > 0, g_pl, 1.0), 1.0), 1.0)


def episode_metrics(
    world: WorldState,
    g_ref: jnp.ndarray,
    initial_goal_distance: jnp.ndarray,
    goal_field: jnp.ndarray,
    origin: jnp.ndarray,
    cell_size: float,
    g_ref_r: jnp.ndarray | None = None,
) -> dict[str, jnp.ndarray]:
    """The metrics of `world` as if the episode ended now; float32 scalars keyed by `METRIC_NAMES`.

    `g_ref_r`: G_ref^R of the episode (SPL-R and PPL-R; G_ref when None).
    """
    delivered = world.target_status == DELIVERED
    success = jnp.all(delivered).astype(jnp.float32)
    progress = jnp.mean(delivered.astype(jnp.float32))
    eff = efficiency(g_ref, world.path_length)
    eff_r = efficiency(g_ref if g_ref_r is None else g_ref_r, world.path_length)
    energy = jnp.sum(goal_distances(world, goal_field, origin, cell_size)) / jnp.maximum(
        initial_goal_distance, 1e-6
    )
    return {
        "success": success,
        "progress": progress,
        "spl": success * eff,
        "ppl": progress * eff,
        "energy": energy.astype(jnp.float32),
        "picked": jnp.mean(world.picked_ever.astype(jnp.float32)),
        "spl_r": success * eff_r,
        "ppl_r": progress * eff_r,
    }


#: Metrics whose per-episode values are 0/1 outcomes (Wilson interval); the others are means of values.
BINARY_METRICS = ("success",)


def mean_ci95(values: Sequence[float], binary: bool = False) -> dict[str, object]:
    """Mean and 95% confidence interval of per-episode values (host).

    `binary` (0/1 outcomes such as success): the Wilson score interval. Otherwise the normal interval of the
    mean (z = 1.96, sample standard deviation), clipped to [0, 1] where every value lies in [0, 1].
    """
    x = np.asarray(values, np.float64)
    n = len(x)
    if n == 0:
        raise ValueError("no episodes to aggregate")
    m = float(x.mean())
    z = 1.959963984540054
    if binary:
        if not np.all((x == 0) | (x == 1)):
            raise ValueError("binary metric values must be 0 or 1")
        denom = 1 + z * z / n
        centre = (m + z * z / (2 * n)) / denom
        half = z * math.sqrt(m * (1 - m) / n + z * z / (4 * n * n)) / denom
        # min / max: at m = 0 or 1 rounding can put the bound a hair past the mean (1e-17).
        lo, hi = min(centre - half, m), max(centre + half, m)
    else:
        sd = float(x.std(ddof=1)) if n > 1 else 0.0
        half = z * sd / math.sqrt(n)
        lo, hi = m - half, m + half
    if x.min() >= 0.0:
        lo = max(lo, 0.0)
    if x.max() <= 1.0 and x.min() >= 0.0:
        hi = min(hi, 1.0)
    return {"mean": m, "ci95": [float(lo), float(hi)]}


def aggregate(records: Sequence[Mapping[str, float]], names: Sequence[str] = METRIC_NAMES) -> dict[str, dict]:
    """{name: {"mean", "ci95"}} over per-episode records (host)."""
    return {k: mean_ci95([float(r[k]) for r in records], binary=k in BINARY_METRICS) for k in names}

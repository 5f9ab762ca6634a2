"""MultiON episode pools: many m-ON episodes with their scene arrays and target fields, for the device.

The MultiON counterpart of `env.pool.EpisodePool` (docs/task.md §9): an m-ON episode has a start and m
ordered targets but no goal or container, so the pool holds only the targets' geodesic fields (m per
episode instead of K + 2). Box arrays follow the MJCF template's slots, as in the transport pool, so
both collision back-ends (`env.base.make_collides`) and the ray caster work on it unchanged. Building is
host-only (NumPy + scikit-fmm); the pool is a pytree the jitted env indexes by episode number.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
from collections.abc import Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np
from flax import struct

from longhot_mjx.env.pool import FAR, extend_field
from longhot_mjx.errors import EpisodeError, SceneGenerationError
from longhot_mjx.scenes.mjcf import SlotCounts, layout_arrays, slots_for
from longhot_mjx.scenes.objects import CLASS_FURNITURE, CLASS_WALL, TARGET_RGB
from longhot_mjx.scenes.splits import load_grid, load_plan


@struct.dataclass
class MultiONPool:
    """P m-ON episodes on the device (leading axis P everywhere).

    Attributes:
      start_pose: float32 (P, 3) x, y, yaw.
      targets: float32 (P, m, 2) the targets in the order they must be found.
      target_color: int32 (P, m) palette indices (`objects.TARGET_NAMES`); target_rgb: float32 (P, m, 3).
      legs: float32 (P, m) the reference path's legs (start -> target 0, target i-1 -> target i).
      box_min, box_max: float32 (P, NB, 3); box_class: int32 (P, NB); box_valid: bool (P, NB): the
        obstacle boxes in the MJCF template's slot order (as `EpisodePool`).
      target_fields: float32 (P, m, H, W) geodesic distance to each target (extended into obstacles by the
        distance to the nearest navigable cell; `FAR` outside the grid).
      navigable: bool (P, H, W) the inflated occupancy.
      grid_origin: float32 (P, 2); grid_shape: int32 (P, 2) each episode's own grid size (rows, columns).
      cell_size, slots, episode_ids, scene_ids: static metadata.
    """

    start_pose: jnp.ndarray
    targets: jnp.ndarray
    target_color: jnp.ndarray
    target_rgb: jnp.ndarray
    legs: jnp.ndarray
    box_min: jnp.ndarray
    box_max: jnp.ndarray
    box_class: jnp.ndarray
    box_valid: jnp.ndarray
    target_fields: jnp.ndarray
    navigable: jnp.ndarray
    grid_origin: jnp.ndarray
    grid_shape: jnp.ndarray
    cell_size: float = struct.field(pytree_node=False, default=0.1)
    slots: SlotCounts = struct.field(pytree_node=False, default=SlotCounts(0, 0))
    episode_ids: tuple[str, ...] = struct.field(pytree_node=False, default=())
    scene_ids: tuple[str, ...] = struct.field(pytree_node=False, default=())

    @property
    def size(self) -> int:
        """Number of episodes P."""
        return int(self.start_pose.shape[0])

    @property
    def num_objects(self) -> int:
        """Targets per episode m."""
        return int(self.targets.shape[1])

    @property
    def g_ref(self) -> jnp.ndarray:
        """float32 (P,): the reference path lengths (sum of the legs)."""
        return jnp.sum(self.legs, axis=-1)


def _episode_arrays(ep: Any, slots: SlotCounts, cell_size: float) -> dict[str, np.ndarray]:
    """Host-side arrays of one episode (unpadded grids)."""
    plan = load_plan(ep.scene_family, int(ep.scene_seed))
    grid = load_grid(ep.scene_family, int(ep.scene_seed), cell_size)
    try:
        layout = layout_arrays(plan, slots)
    except SceneGenerationError as err:
        raise EpisodeError(f"episode {ep.episode_id}: {err}") from err
    targets = np.asarray(ep.targets, np.float64).reshape(-1, 2)
    colors = np.asarray(ep.target_colors, np.int32)
    return {
        "start_pose": np.array([*ep.start_position, ep.start_yaw], np.float32),
        "targets": targets.astype(np.float32),
        "target_color": colors,
        "target_rgb": TARGET_RGB[colors],
        "legs": np.asarray(ep.legs, np.float32),
        "box_min": (layout["geom_pos"] - layout["geom_size"]).astype(np.float32),
        "box_max": (layout["geom_pos"] + layout["geom_size"]).astype(np.float32),
        "box_class": np.where(np.arange(slots.boxes) < slots.walls, CLASS_WALL, CLASS_FURNITURE).astype(
            np.int32
        ),
        "box_valid": layout["active"],
        "target_fields": np.stack(
            [extend_field(grid.geodesic_field(t), grid.navigable, cell_size) for t in targets]
        ),
        "navigable": grid.navigable,
        "grid_origin": grid.origin.astype(np.float32),
        "grid_shape": np.asarray(grid.navigable.shape, np.int32),
    }


def build_multion_pool(
    episodes: Sequence[Any], slots: SlotCounts | None = None, cell_size: float = 0.1, workers: int = 1
) -> MultiONPool:
    """Stack m-ON `episodes` (objects with `MultiONEpisode`'s fields) into a `MultiONPool` (host-only).

    `workers` > 1 computes the geodesic fields in that many processes; the result does not depend on it.
    """
    if not episodes:
        raise EpisodeError("cannot build a MultiON pool from no episodes")
    ms = {int(ep.num_objects) for ep in episodes}
    if len(ms) != 1:
        raise EpisodeError(f"a MultiON pool needs one number of targets, got {sorted(ms)}")
    if slots is None:
        all_slots = [slots_for(f) for f in sorted({ep.scene_family for ep in episodes})]
        slots = SlotCounts(max(s.walls for s in all_slots), max(s.furniture for s in all_slots))
    n = len(episodes)
    if workers > 1:
        # spawn, not fork: the parent has JAX's threads running.
        with cf.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as ex:
            parts = list(ex.map(_episode_arrays, episodes, [slots] * n, [cell_size] * n, chunksize=8))
    else:
        parts = [_episode_arrays(ep, slots, cell_size) for ep in episodes]
    shape = (max(p["navigable"].shape[0] for p in parts), max(p["navigable"].shape[1] for p in parts))
    fills = {"target_fields": FAR, "navigable": False}
    stacked = {}
    for key in parts[0]:
        items = [p[key] for p in parts]
        if key in fills:
            items = [_pad(a, shape, fills[key]) for a in items]
        stacked[key] = jnp.asarray(np.stack(items, axis=0))
    return MultiONPool(
        **stacked,
        cell_size=float(cell_size),
        slots=slots,
        episode_ids=tuple(str(ep.episode_id) for ep in episodes),
        scene_ids=tuple(str(ep.scene_id) for ep in episodes),
    )


def _pad(a: np.ndarray, shape: tuple[int, int], fill: float | bool) -> np.ndarray:
    pad = [(0, 0)] * (a.ndim - 2) + [(0, shape[0] - a.shape[-2]), (0, shape[1] - a.shape[-1])]
    return np.pad(a, pad, constant_values=fill)


__all__ = ["MultiONPool", "build_multion_pool"]

"""Episode pools: many episodes, with their scene arrays and geodesic fields, stacked for the device.

Building a pool is host-only (NumPy + scikit-fmm; the fields are `scenes.marching.marching_field`s, whose
error against the exact geodesics is measured in docs/geodesics.md); the resulting `EpisodePool` is a
pytree of arrays that the jitted environment indexes by episode number. Every episode of a pool has the
same number of targets K, the same number of box slots and the same (padded) field shape, so one compiled
step serves them all.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import multiprocessing
from collections.abc import Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np
import scipy.ndimage as ndi
from flax import struct

from longhot_mjx.errors import EpisodeError, SceneGenerationError
from longhot_mjx.scenes.marching import marching_domain, marching_field
from longhot_mjx.scenes.mjcf import SlotCounts, layout_arrays, slots_for
from longhot_mjx.scenes.objects import CLASS_FURNITURE, CLASS_WALL, TARGET_RGB
from longhot_mjx.scenes.occupancy import OccupancyGrid
from longhot_mjx.scenes.splits import load_grid, load_plan

#: Value of a field where no navigable cell is reachable (outside the apartment).
FAR = 1.0e4


@struct.dataclass
class EpisodePool:
    """P episodes on the device (leading axis P everywhere).

    Attributes:
      start_pose: float32 (P, 3) x, y, yaw.
      goal: float32 (P, 2).
      targets: float32 (P, K, 2) initial target positions.
      target_color: int32 (P, K) palette indices (`objects.TARGET_NAMES`).
      target_rgb: float32 (P, K, 3).
      container: float32 (P, 2).
      g_ref: float32 (P,) reference path length G_ref (m).
      g_ref_r: float32 (P,) reach-aware reference length G_ref^R (m).
      box_min: float32 (P, NB, 3) and box_max: float32 (P, NB, 3) axis-aligned obstacle boxes in the MJCF
        template's slot order (`slots.walls` wall slots, then furniture slots; unused slots are tiny boxes
        parked far below the floor, `box_valid` False).
      box_class: int32 (P, NB) `CLASS_WALL` / `CLASS_FURNITURE`.
      box_valid: bool (P, NB).
      goal_field: float32 (P, H, W) geodesic distance to the goal at every cell (extended into obstacles by
        the distance to the nearest navigable cell; `FAR` outside).
      target_fields: float32 (P, K, H, W) geodesic distance to each target's initial position.
      container_field: float32 (P, H, W) geodesic distance to the container's initial position.
      reference_order: int32 (P, K) the order in which G_ref visits the targets.
      navigable: bool (P, H, W) the inflated occupancy (True = an agent centre may stand there).
      occupied: bool (P, H, W) cells whose centre lies inside an obstacle box (for the oracle map).
      grid_origin: float32 (P, 2) world position of cell (0, 0)'s lower-left corner.
      cell_size: the grid's cell edge (m), static.
      episode_ids / scene_ids: host-side tuples of strings (static metadata, not traced).
    """

    start_pose: jnp.ndarray
    goal: jnp.ndarray
    targets: jnp.ndarray
    target_color: jnp.ndarray
    target_rgb: jnp.ndarray
    container: jnp.ndarray
    g_ref: jnp.ndarray
    g_ref_r: jnp.ndarray
    box_min: jnp.ndarray
    box_max: jnp.ndarray
    box_class: jnp.ndarray
    box_valid: jnp.ndarray
    goal_field: jnp.ndarray
    target_fields: jnp.ndarray
    container_field: jnp.ndarray
    reference_order: jnp.ndarray
    navigable: jnp.ndarray
    occupied: jnp.ndarray
    grid_origin: jnp.ndarray
    grid_shape: jnp.ndarray
    cell_size: float = struct.field(pytree_node=False, default=0.1)
    slots: SlotCounts = struct.field(pytree_node=False, default=SlotCounts(0, 0))
    episode_ids: tuple[str, ...] = struct.field(pytree_node=False, default=())
    scene_ids: tuple[str, ...] = struct.field(pytree_node=False, default=())

    @property
    def size(self) -> int:
        """Number of episodes P."""
        return int(self.goal.shape[0])

    @property
    def num_objects(self) -> int:
        """Targets per episode K."""
        return int(self.targets.shape[1])

    @property
    def num_boxes(self) -> int:
        """Box slots per episode NB."""
        return int(self.box_min.shape[1])


def extend_field(field: np.ndarray, navigable: np.ndarray, cell_size: float) -> np.ndarray:
    """Fill non-navigable and unreachable cells with (value at the nearest reachable cell + the gap).

    The agent's continuous position can lie over a cell whose centre is not navigable (it stands within
    half a cell of the inflated boundary); this keeps every lookup finite and continuous there.
    """
    reach = np.isfinite(field) & navigable
    if not reach.any():
        raise ValueError("field has no reachable cell")
    gap, (iy, ix) = ndi.distance_transform_edt(~reach, return_indices=True)
    out = field[iy, ix] + gap * cell_size
    return np.where(reach, field, out).astype(np.float32)


def _episode_arrays(ep: Any, slots: SlotCounts, cell_size: float) -> dict[str, np.ndarray]:
    """Host-side arrays of one episode (unpadded grids; boxes in the MJCF template's slot order)."""
    plan = load_plan(ep.scene_family, int(ep.scene_seed))
    grid: OccupancyGrid = load_grid(ep.scene_family, int(ep.scene_seed), cell_size)
    try:
        layout = layout_arrays(plan, slots)
    except SceneGenerationError as err:
        raise EpisodeError(f"episode {ep.episode_id}: {err}") from err
    box_min = (layout["geom_pos"] - layout["geom_size"]).astype(np.float32)
    box_max = (layout["geom_pos"] + layout["geom_size"]).astype(np.float32)
    box_class = np.where(np.arange(slots.boxes) < slots.walls, CLASS_WALL, CLASS_FURNITURE).astype(np.int32)
    box_valid = layout["active"]
    targets = np.asarray(ep.targets, np.float64).reshape(-1, 2)
    domain = marching_domain(grid)

    def field(source: np.ndarray) -> np.ndarray:
        f = marching_field(grid, np.asarray(source, np.float64), domain=domain)
        return extend_field(f, grid.navigable, cell_size)

    goal_field = field(ep.goal)
    target_fields = np.stack([field(t) for t in targets], axis=0)
    container_field = field(ep.container)
    occupied = grid.clearance <= 0.0
    colors = np.asarray(ep.target_colors, np.int32)
    return {
        "start_pose": np.array([*ep.start_position, ep.start_yaw], np.float32),
        "goal": np.asarray(ep.goal, np.float32),
        "targets": targets.astype(np.float32),
        "target_color": colors,
        "target_rgb": TARGET_RGB[colors],
        "container": np.asarray(ep.container, np.float32),
        "g_ref": np.float32(ep.g_ref),
        "g_ref_r": np.float32(ep.g_ref_r),
        "box_min": box_min,
        "box_max": box_max,
        "box_class": box_class,
        "box_valid": box_valid,
        "goal_field": goal_field,
        "target_fields": target_fields,
        "container_field": container_field,
        "reference_order": np.asarray(ep.reference_order, np.int32),
        "navigable": grid.navigable,
        "occupied": occupied,
        "grid_origin": grid.origin.astype(np.float32),
        "grid_shape": np.asarray(grid.navigable.shape, np.int32),
    }


def _pad_grid(a: np.ndarray, shape: tuple[int, int], fill: float | bool) -> np.ndarray:
    pad = [(0, 0)] * (a.ndim - 2) + [(0, shape[0] - a.shape[-2]), (0, shape[1] - a.shape[-1])]
    return np.pad(a, pad, constant_values=fill)


def build_pool(
    episodes: Sequence[Any],
    slots: SlotCounts | None = None,
    cell_size: float = 0.1,
    workers: int = 1,
) -> EpisodePool:
    """Stack `episodes` (objects with the fields of `scenes.records.Episode`) into an `EpisodePool`.

    Host-only. Boxes follow the MJCF template's slots (`slots`, by default those of the episodes' scene
    family; walls first, then furniture, each padded), so the pool can drive a compiled model. `workers` > 1
    computes the geodesic fields in that many processes; the result does not depend on it.
    """
    if not episodes:
        raise EpisodeError("cannot build an episode pool from no episodes")
    ks = {int(ep.num_objects) for ep in episodes}
    if len(ks) != 1:
        raise EpisodeError(f"an episode pool needs one number of targets, got {sorted(ks)}")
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
    fills = {
        "goal_field": FAR,
        "target_fields": FAR,
        "container_field": FAR,
        "navigable": False,
        "occupied": False,
    }
    stacked = {}
    for key in parts[0]:
        items = [_pad_grid(p[key], shape, fills[key]) if key in fills else p[key] for p in parts]
        stacked[key] = jnp.asarray(np.stack(items, axis=0))
    return EpisodePool(
        **stacked,
        cell_size=float(cell_size),
        slots=slots,
        episode_ids=tuple(str(ep.episode_id) for ep in episodes),
        scene_ids=tuple(str(ep.scene_id) for ep in episodes),
    )


def save_pool(pool: EpisodePool, path: str) -> None:
    """Write a pool as an uncompressed .npz (arrays only; loading never unpickles)."""
    import os
    import tempfile

    arrays = {
        f.name: np.asarray(getattr(pool, f.name)) for f in dataclasses.fields(pool) if f.name not in _STATIC
    }
    arrays["cell_size"] = np.float32(pool.cell_size)
    arrays["slots"] = np.asarray([pool.slots.walls, pool.slots.furniture], np.int64)
    arrays["episode_ids"] = np.asarray(pool.episode_ids, dtype=str)
    arrays["scene_ids"] = np.asarray(pool.scene_ids, dtype=str)
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, suffix=".npz.tmp")
    os.close(fd)
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


_STATIC = ("cell_size", "slots", "episode_ids", "scene_ids")


def load_pool(path: str) -> EpisodePool:
    """Read a pool written by `save_pool` (allow_pickle=False)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as err:
        raise EpisodeError(f"{path}: not an episode pool file ({err})") from err
    missing = [f.name for f in dataclasses.fields(EpisodePool) if f.name not in data]
    if missing:
        raise EpisodeError(f"{path}: episode pool lacks {missing}")
    kw = {k: jnp.asarray(v) for k, v in data.items() if k not in _STATIC}
    return EpisodePool(
        **kw,
        cell_size=float(data["cell_size"]),
        slots=SlotCounts(int(data["slots"][0]), int(data["slots"][1])),
        episode_ids=tuple(str(s) for s in data["episode_ids"]),
        scene_ids=tuple(str(s) for s in data["scene_ids"]),
    )


__all__ = ["FAR", "EpisodePool", "build_pool", "extend_field", "load_pool", "save_pool"]

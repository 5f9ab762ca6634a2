"""Training on several episode sets in turn: many distinct training episodes, few on the device at once.

A PPO run's episode pool sits on the device with every episode's distance fields (about 1.2 MB per 3-ON
episode, more per Long-HOT one), so a run of `num_episodes` = 1,000 sees each of them dozens of times in
40M env steps, and an agent can learn the episodes rather than the task (docs/task.md §9.6 measures this on
3-ON). With ``episode_sets = S`` the run trains on S consecutive sets of `num_episodes` episodes of the same
stream, set i being episodes ``i * num_episodes ... (i + 1) * num_episodes - 1`` of the train config's
(split, level, K, episode_seed), and update u on set `set_index(config, u)` (an equal share of the updates
each): S x num_episodes distinct episodes, num_episodes of them on the device.

`EpisodeSets` builds set i on the host (the task's `training_pool` with ``start = i * num_episodes``) and,
while the device trains on it, set i + 1 in a background thread, so the switch costs no wall time once the
host keeps up. Every set's pool is brought to one pytree structure and shape (`uniform_pool`: grids padded
to the largest grid of the split's scenes, `split_grid_shape`, and ids dropped), so the compiled update runs
on every set unchanged. At a switch every world
starts an episode of the new set (`Trainer.restart`); the episodes in flight end uncounted. A resumed run
rebuilds the set of its checkpoint's update, so it continues as the uninterrupted run would.
"""

from __future__ import annotations

import dataclasses
import functools
import threading
import time
from typing import Any

import numpy as np

from longhot_mjx.agents.kinds import agent_kind
from longhot_mjx.env.pool import FAR
from longhot_mjx.training.train_config import load_task_config

#: The pool fields laid out on the episode's grid (trailing axes H, W) and their padding values.
GRID_FILLS = {
    "goal_field": FAR,
    "target_fields": FAR,
    "container_field": FAR,
    "navigable": False,
    "occupied": False,
}


def set_index(config: Any, update: int) -> int:
    """The episode set that update `update` (0-based, 0 <= update < num_updates) trains on."""
    return min(config.episode_sets - 1, update * config.episode_sets // config.num_updates)


def set_range(config: Any, index: int) -> tuple[int, int]:
    """[first, last) episode indices of set `index`."""
    return index * config.num_episodes, (index + 1) * config.num_episodes


def grid_shape(pool: Any) -> tuple[int, int]:
    """(H, W) of a pool's grids."""
    return tuple(int(d) for d in pool.navigable.shape[-2:])  # type: ignore[return-value]


@functools.lru_cache(maxsize=8)
def split_grid_shape(split: str, cell_size: float = 0.1) -> tuple[int, int]:
    """The largest (rows, columns) of the occupancy grids of `split`'s scenes: every pool of episodes of
    the split fits it (a pool's grids are its episodes' scene grids, padded to the largest)."""
    from longhot_mjx.scenes.occupancy import grid_shape_of
    from longhot_mjx.scenes.splits import load_plan, scene_seeds

    family, seeds = scene_seeds(split)
    # The grids' shapes from the plans' extents (`OccupancyGrid.from_plan` rasterises the same extent).
    plans = [load_plan(family, int(seed)) for seed in seeds]
    shapes = [grid_shape_of(p.width, p.depth, cell_size) for p in plans]
    return max(h for h, _ in shapes), max(w for _, w in shapes)


def uniform_pool(pool: Any, shape: tuple[int, int]) -> Any:
    """`pool` with its grids padded to `shape` (>= its own; fields FAR, occupancy False outside, as a pool
    pads its smaller episodes) and no episode or scene ids, so that pools of different sets share one pytree
    structure (the ids are static metadata: different ids would recompile the update)."""
    import jax.numpy as jnp

    h, w = grid_shape(pool)
    if shape[0] < h or shape[1] < w:
        raise ValueError(f"cannot pad a pool's {h} x {w} grids to {shape[0]} x {shape[1]}")
    changes: dict[str, Any] = {"episode_ids": (), "scene_ids": ()}
    for name, fill in GRID_FILLS.items():
        a = getattr(pool, name, None)
        if a is None or (h, w) == tuple(shape):
            continue
        pad = [(0, 0)] * (a.ndim - 2) + [(0, shape[0] - h), (0, shape[1] - w)]
        changes[name] = jnp.pad(a, pad, constant_values=np.asarray(fill, a.dtype))
    return pool.replace(**changes)


class _Build(threading.Thread):
    """One set's pool built in a background thread; `result()` joins it and returns the pool or raises what
    the build raised. (A daemon thread, but `EpisodeSets.close` joins it: one still sampling or pooling
    with its worker processes when the interpreter exits aborts the process, after a run's checkpoint and
    summary but with a failing exit status.)"""

    def __init__(self, fn, *args) -> None:
        super().__init__(daemon=True, name="episode-set")
        self._fn, self._args, self._value, self._error = fn, args, None, None
        self.start()

    def run(self) -> None:
        try:
            self._value = self._fn(*self._args)
        except BaseException as err:  # re-raised in the caller by result()
            self._error = err

    def result(self) -> Any:
        self.join()
        if self._error is not None:
            raise self._error
        return self._value


@dataclasses.dataclass
class EpisodeSets:
    """The episode pools of one run's sets (host): `env(i)` is set i's training env, and the next set is
    built in the background meanwhile; `workers` host processes sample and pool each set, and `shape` is the
    grid shape every set's pool is padded to (found on first use).
    """

    config: Any
    workers: int = 1
    shape: tuple[int, int] = (0, 0)
    _pending: dict[int, _Build] = dataclasses.field(default_factory=dict)

    def _build(self, index: int) -> Any:
        kind = agent_kind(self.config.agent)
        env_config = load_task_config(self.config)
        k = kind.task.episode_objects(self.config, env_config)
        start, _ = set_range(self.config, index)
        return kind.task.training_pool(self.config, k, self.workers, start=start)

    def prefetch(self, index: int) -> None:
        """Start building set `index` in the background (no-op past the last set or if under way)."""
        if index >= self.config.episode_sets or index in self._pending:
            return
        self._pending[index] = _Build(self._build, index)

    def pool(self, index: int) -> tuple[Any, float]:
        """Set `index`'s uniform pool and the seconds spent waiting for it; prefetches set index + 1."""
        t = time.perf_counter()
        self.prefetch(index)
        pool = self._pending.pop(index).result()
        waited = time.perf_counter() - t
        self.prefetch(index + 1)
        return uniform_pool(pool, self._shape(pool)), waited

    def _shape(self, pool: Any) -> tuple[int, int]:
        if self.shape == (0, 0):
            self.shape = split_grid_shape(self.config.split, float(pool.cell_size))
        h, w = grid_shape(pool)
        if h > self.shape[0] or w > self.shape[1]:  # not from the split's scenes: grow (recompiles once)
            self.shape = (max(self.shape[0], h), max(self.shape[1], w))
        return self.shape

    def env_from_pool(self, pool: Any) -> Any:
        """Set 0's training env on `pool`, already built by the caller (e.g. shared by a sweep's runs);
        prefetches set 1."""
        self.prefetch(1)
        pool = uniform_pool(pool, self._shape(pool))
        return agent_kind(self.config.agent).make_env(pool, load_task_config(self.config))

    def env(self, index: int) -> tuple[Any, float]:
        """Set `index`'s training env (the task's env on its pool) and the seconds waited for it."""
        pool, waited = self.pool(index)
        return agent_kind(self.config.agent).make_env(pool, load_task_config(self.config)), waited

    def close(self) -> None:
        """Wait for the pending builds (a run that stops mid-set waits for the next set's build, seconds to
        a minute, so that the process exits cleanly) and forget them; their errors are dropped."""
        for build in self._pending.values():
            build.join()
        self._pending.clear()


__all__ = [
    "GRID_FILLS",
    "EpisodeSets",
    "grid_shape",
    "set_index",
    "set_range",
    "split_grid_shape",
    "uniform_pool",
]

"""The explored map as HTP's planner and frontiers see it: the task's objects passable (host-only, NumPy)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from longhot_mjx.agents.htp.mapping import FREE, OCCUPIED, ExploredMap, MapConfig, MapWindow, inflate


class PassableObjectsMap:
    """An `ExploredMap` as the planner and the frontiers see it, with the task's objects passable.

    Objects do not block motion (docs/task.md §3), but depth shows them like furniture,
    so the explored map marks
    their cells occupied; a target, the container or the goal standing in a doorway would then close it
    for good. This view hands out the map's windows (`window`, cached per map version) with the
    occupied cells within ``radius`` of each object's last estimated centre (`set_object`) shown free,
    except cells within one cell of a felt collision (`mark_obstacle`), which are real obstacles.
    The underlying map is left as it is.
    """

    def __init__(self, explored_map: ExploredMap, radius: float = 0.3, moved: float = 0.3):
        self.map = explored_map
        self.radius = float(radius)
        self.moved = float(moved)
        self.reset()

    def reset(self) -> None:
        self.objects: dict[int, np.ndarray] = {}
        self._felt: list[np.ndarray] = []
        self._cache: tuple[tuple, Any] | None = None
        self._changes = 0

    @property
    def config(self) -> MapConfig:
        return self.map.config

    def set_object(self, obj: int, xy: np.ndarray) -> None:
        """Object `obj` was seen centred at odometry-frame `xy` (2,).

        The first estimate of a place is kept while later ones fall within ``moved`` of it: estimates
        from other view angles differ by a few centimetres, and a passable disc that shifted with every
        view would change the planner's passable cells, and so its waypoints, from one step to the next.
        """
        xy = np.asarray(xy, np.float64).reshape(2)
        old = self.objects.get(obj)
        if old is None or np.hypot(*(old - xy)) > self.moved:
            self.objects[obj] = xy
            self._changes += 1

    def mark_obstacle(self, xy: np.ndarray) -> None:
        """`ExploredMap.mark_obstacle`, remembered so that no object disc clears it."""
        self.map.mark_obstacle(xy)
        self._felt.append(np.asarray(xy, np.float64).reshape(-1, 2))
        self._changes += 1

    def window(self, margin: float = 1.0) -> MapWindow:
        base = self.map.window(margin)
        if not self.objects:
            return base
        key = (self.map.version, margin, self._changes)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        cs = base.cell_size
        r = int(math.ceil(self.radius / cs))
        offs = np.stack(np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij"), -1).reshape(
            -1, 2
        )
        offs = offs[np.hypot(*offs.T) * cs <= self.radius]
        cells = (base.to_cell(np.asarray(list(self.objects.values())))[:, None, :] + offs[None]).reshape(
            -1, 2
        )
        cells = cells[base.contains(cells)]
        keep = np.zeros(base.shape, bool)
        if self._felt:
            felt = base.to_cell(np.concatenate(self._felt))
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    near = felt + (dy, dx)
                    near = near[base.contains(near)]
                    keep[near[:, 0], near[:, 1]] = True
        state = base.state.copy()
        clear = np.zeros(base.shape, bool)
        clear[cells[:, 0], cells[:, 1]] = True
        clear &= (state == OCCUPIED) & ~keep
        if not clear.any():
            self._cache = (key, base)
            return base
        state[clear] = FREE
        win = MapWindow(
            state=state,
            inflated=inflate(state == OCCUPIED, cs, self.map.config.agent_radius),
            offset=base.offset,
            corner=base.corner,
            cell_size=cs,
        )
        self._cache = (key, win)
        return win


__all__ = ["PassableObjectsMap"]

"""The task's objects: sizes, colours and semantic classes shared by scenes, renderers and episodes."""

from __future__ import annotations

import numpy as np

#: Upright cylinders standing on the floor (docs/task.md §3, defaults).
OBJECT_RADIUS = 0.2
OBJECT_HEIGHT = 0.8
#: Most targets an episode can hold (the K = 8 ablation); one compiled model has this many target slots.
K_MAX = 8

GOAL_RGB = (0.1, 0.75, 0.15)
CONTAINER_RGB = (0.95, 0.85, 0.1)
#: Eight target colours, distinct from the goal's green and the container's yellow.
TARGET_PALETTE: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("red", (0.85, 0.1, 0.1)),
    ("blue", (0.1, 0.25, 0.9)),
    ("magenta", (0.85, 0.15, 0.75)),
    ("cyan", (0.1, 0.8, 0.85)),
    ("orange", (0.95, 0.5, 0.05)),
    ("purple", (0.45, 0.15, 0.7)),
    ("white", (0.97, 0.97, 0.97)),
    ("black", (0.06, 0.06, 0.06)),
)
TARGET_NAMES: tuple[str, ...] = tuple(name for name, _ in TARGET_PALETTE)
TARGET_RGB = np.asarray([rgb for _, rgb in TARGET_PALETTE], np.float32)  # (K_MAX, 3)

#: Colours of the static scene.
FLOOR_RGB = (0.55, 0.5, 0.45)
CEILING_RGB = (0.85, 0.85, 0.82)
WALL_RGB = (0.72, 0.72, 0.68)
FURNITURE_RGB = (0.45, 0.32, 0.2)

#: Semantic class of each pixel, the same in every renderer.
CLASS_NONE = 0
CLASS_FLOOR = 1
CLASS_CEILING = 2
CLASS_WALL = 3
CLASS_FURNITURE = 4
CLASS_TARGET = 5
CLASS_CONTAINER = 6
CLASS_GOAL = 7
CLASS_NAMES = ("none", "floor", "ceiling", "wall", "furniture", "target", "container", "goal")

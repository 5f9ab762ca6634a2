"""The floor plan of an apartment: axis-aligned wall and furniture boxes, rooms and doors (host-only).

Coordinates are metres, x to the east and y to the north, the apartment spanning ``[0, width] x [0, depth]``
(outer-wall centre lines). A plan is data: its canonical JSON and digest identify it byte for byte
(`FloorPlan.digest`). Plans are made by a `Generator` from a seed (the procedural apartments of
`scenes.apartments`).
"""

from __future__ import annotations

import abc
import dataclasses
import hashlib
import json
from typing import Any

import numpy as np

GENERATOR_VERSION = "2"
WALL_THICKNESS = 0.1
WALL_HEIGHT = 2.5
AGENT_RADIUS = 0.2
MIN_DOOR_WIDTH = 1.0


@dataclasses.dataclass(frozen=True)
class FloorPlan:
    """One apartment as data.

    Attributes:
      scene_id: ``"{family}-{seed:05d}"``.
      family: ``"standard"``, ``"large"`` or a test family such as ``"tiny"``.
      seed: the generator seed.
      generator_version: `GENERATOR_VERSION` of the code that made it.
      width, depth: extent along x and y in metres (outer-wall centre lines at 0 and at the extent).
      walls: float64 ``(Nw, 4)`` boxes ``[xmin, ymin, xmax, ymax]``, each `WALL_HEIGHT` high.
      furniture: float64 ``(Nf, 5)`` boxes ``[xmin, ymin, xmax, ymax, height]`` standing on the floor.
      rooms: float64 ``(Nr, 4)`` room rectangles ``[xmin, ymin, xmax, ymax]`` (wall centre lines).
      doors: float64 ``(Nd, 4)`` door openings ``[xmin, ymin, xmax, ymax]`` (the gap in a wall).
    """

    scene_id: str
    family: str
    seed: int
    generator_version: str
    width: float
    depth: float
    walls: np.ndarray
    furniture: np.ndarray
    rooms: np.ndarray
    doors: np.ndarray

    @property
    def obstacle_boxes(self) -> np.ndarray:
        """float64 ``(Nw + Nf, 4)`` footprints ``[xmin, ymin, xmax, ymax]`` of walls then furniture."""
        return np.concatenate([self.walls[:, :4], self.furniture[:, :4]], axis=0)

    @property
    def boxes3d(self) -> np.ndarray:
        """float64 ``(Nw + Nf, 6)`` boxes ``[cx, cy, cz, hx, hy, hz]``: walls, then furniture."""
        heights = np.concatenate([np.full(len(self.walls), WALL_HEIGHT), self.furniture[:, 4]])
        fp = self.obstacle_boxes
        centre = (fp[:, :2] + fp[:, 2:]) / 2
        half = (fp[:, 2:] - fp[:, :2]) / 2
        return np.column_stack([centre, heights / 2, half, heights / 2])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (lists of floats rounded to a millimetre)."""
        return {
            "scene_id": self.scene_id,
            "family": self.family,
            "seed": int(self.seed),
            "generator_version": self.generator_version,
            "width": round(float(self.width), 3),
            "depth": round(float(self.depth), 3),
            "walls": np.round(self.walls, 3).tolist(),
            "furniture": np.round(self.furniture, 3).tolist(),
            "rooms": np.round(self.rooms, 3).tolist(),
            "doors": np.round(self.doors, 3).tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FloorPlan:
        """Inverse of `to_dict`."""

        def arr(key: str, cols: int) -> np.ndarray:
            return np.asarray(d[key], dtype=np.float64).reshape(-1, cols)

        return cls(
            scene_id=str(d["scene_id"]),
            family=str(d["family"]),
            seed=int(d["seed"]),
            generator_version=str(d["generator_version"]),
            width=float(d["width"]),
            depth=float(d["depth"]),
            walls=arr("walls", 4),
            furniture=arr("furniture", 5),
            rooms=arr("rooms", 4),
            doors=arr("doors", 4),
        )

    def to_json(self) -> str:
        """Canonical JSON text (sorted keys, no spaces) of the plan."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    def digest(self) -> str:
        """sha256 of the canonical JSON: equal digests mean byte-identical plans."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()


class Generator(abc.ABC):
    """Turns a seed into a `FloorPlan` (jumanji-style generator object; host-only)."""

    family: str

    @abc.abstractmethod
    def __call__(self, seed: int) -> FloorPlan:
        """Return the plan of `seed`; raise `SceneGenerationError` if no valid plan can be made."""

"""The egocentric camera and lighting model every renderer follows (docs/task.md §3 defaults): a property of
the scenes (the MJCF template sets its headlight from it; both renderers read it), so it lives in scenes/."""

from __future__ import annotations

import dataclasses

from longhot_mjx.scenes.floorplan import WALL_HEIGHT

#: Camera height above the floor (m), horizontal field of view (degrees), depth clip (m).
CAMERA_HEIGHT = 0.88
HFOV_DEG = 90.0
MAX_DEPTH = 5.0
#: Ceiling height (m): the apartments have a ceiling at the top of the walls.
CEILING_HEIGHT = WALL_HEIGHT

#: Lighting: one headlight along the camera's view axis, no specular term.
#: shade = AMBIENT + DIFFUSE * max(0, -normal . camera_forward); colour = rgb * shade, clipped to 1.
LIGHT_AMBIENT = 0.45
LIGHT_DIFFUSE = 0.55


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """Resolution and optics of the egocentric camera. Images are square unless width != height."""

    height_px: int = 64
    width_px: int = 64
    camera_height: float = CAMERA_HEIGHT
    hfov_deg: float = HFOV_DEG
    max_depth: float = MAX_DEPTH

    def __post_init__(self) -> None:
        if self.height_px <= 0 or self.width_px <= 0:
            raise ValueError(f"image size must be positive, got {self.height_px}x{self.width_px}")
        if not 0 < self.hfov_deg < 180:
            raise ValueError(f"hfov_deg must be in (0, 180), got {self.hfov_deg}")

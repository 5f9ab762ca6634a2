"""Egocentric RGB, depth and semantic classes with `mujoco.Renderer` (host-only, OpenGL/EGL).

Conventions shared with every renderer of the project:

- RGB: uint8 ``(H, W, 3)``; row 0 is the top of the image, column 0 its left.
- Depth: float32 ``(H, W)`` metres, *planar*: the distance from the camera to the hit point measured along
  the optical axis (the z-buffer depth MuJoCo returns), not the length of the ray. A pixel whose ray
  makes angle ``a`` with the axis and travels ``r`` metres has depth ``r * cos(a)``. Clipped to
  ``[0, camera_config.max_depth]``; a pixel that hits nothing reads ``max_depth``.
- Classes: int8 ``(H, W)`` from `objects.CLASS_*`, from MuJoCo's segmentation pass mapped through
  geom id -> class (`GeomLayout.geom_classes`); nothing hit is `CLASS_NONE`.

The agent's own collision sphere (geom group `GROUP_AGENT`) is never drawn; the ceiling is.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from longhot_mjx.scenes import mjcf, objects
from longhot_mjx.scenes.camera import CameraConfig


def vertical_fovy_deg(config: CameraConfig) -> float:
    """MuJoCo's vertical field of view (degrees) that gives `config.hfov_deg` horizontally."""
    half = math.radians(config.hfov_deg) / 2
    return math.degrees(2 * math.atan(math.tan(half) * config.height_px / config.width_px))


class HostRenderer:
    """Renders the agent camera of a template model (`scenes.mjcf`).

    The renderer sets the model's ``agent_cam`` field of view and height from `camera_config` (so the
    model is changed in place). Use as a context manager or call `close()` when done.
    """

    def __init__(self, model: mujoco.MjModel, camera_config: CameraConfig | None = None):
        config = camera_config or CameraConfig()
        if config.width_px > model.vis.global_.offwidth or config.height_px > model.vis.global_.offheight:
            raise ValueError(
                f"image {config.width_px}x{config.height_px} exceeds the model's offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}"
            )
        cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, mjcf.CAMERA_NAME)
        if cam < 0:
            raise ValueError(f"model has no camera named {mjcf.CAMERA_NAME!r}: build it with scenes.mjcf")
        self.model = model
        self.config = config
        self._cam = cam
        model.cam_fovy[cam] = vertical_fovy_deg(config)
        model.cam_pos[cam, 2] = config.camera_height
        self._classes = self._geom_classes(model)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = 0
        for group in (mjcf.GROUP_STATIC, mjcf.GROUP_OBJECTS, mjcf.GROUP_CEILING):
            self._option.geomgroup[group] = 1
        self._renderer: mujoco.Renderer | None = mujoco.Renderer(model, config.height_px, config.width_px)
        self._data = mujoco.MjData(model)

    @staticmethod
    def _geom_classes(model: mujoco.MjModel) -> np.ndarray:
        """int8 ``(ngeom + 1,)``: class of geom id ``g`` at ``g + 1``; index 0 is 'nothing hit'."""
        table = np.full(model.ngeom + 1, objects.CLASS_NONE, np.int8)
        name_class = {"floor": objects.CLASS_FLOOR, "ceiling": objects.CLASS_CEILING}
        name_class.update({"container": objects.CLASS_CONTAINER, "goal": objects.CLASS_GOAL})
        for g in range(model.ngeom):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
            if name in name_class:
                table[g + 1] = name_class[name]
            elif name.startswith("wall_"):
                table[g + 1] = objects.CLASS_WALL
            elif name.startswith("furn_"):
                table[g + 1] = objects.CLASS_FURNITURE
            elif name.startswith("target_"):
                table[g + 1] = objects.CLASS_TARGET
        return table

    @property
    def data(self) -> mujoco.MjData:
        """The `MjData` that `render_pose` draws; place objects in it with `mjcf.set_objects`."""
        return self._data

    def _live(self) -> mujoco.Renderer:
        if self._renderer is None:
            raise RuntimeError("HostRenderer is closed")
        return self._renderer

    def render(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """RGB uint8 ``(H, W, 3)``, planar depth float32 ``(H, W)`` and classes int8 ``(H, W)``.

        Runs `mj_kinematics` and `mj_camlight` on `data` first, so poses written into ``qpos`` and
        ``mocap_pos`` are honoured.
        """
        r = self._live()
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_camlight(self.model, data)
        r.update_scene(data, camera=self._cam, scene_option=self._option)
        rgb = r.render().copy()
        r.enable_depth_rendering()
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        seg = r.render()
        r.disable_segmentation_rendering()
        ids = seg[..., 0].astype(np.int64)
        is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
        ids = np.where(is_geom & (ids >= 0) & (ids < self.model.ngeom), ids + 1, 0)
        classes = self._classes[ids]
        depth = np.clip(depth, 0.0, self.config.max_depth).astype(np.float32)
        depth[classes == objects.CLASS_NONE] = self.config.max_depth
        return rgb, depth, classes

    def render_pose(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`render` of the renderer's own `data` with the agent at ``(x, y, yaw)``."""
        mjcf.set_agent_pose(self._data, x, y, yaw)
        return self.render(self._data)

    def close(self) -> None:
        """Release the OpenGL context (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> HostRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""The host renderer: planar depth, colours and classes, hidden slots, sizes, determinism."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from longhot_mjx.render.host import HostRenderer, vertical_fovy_deg
from longhot_mjx.scenes import mjcf, objects
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.scenes.splits import load_plan

TINY = mjcf.slots_for("tiny")
WEST_WALL_FACE = 0.05  # inner face of the tiny flat's west wall (x, metres)


def _model(slots: mjcf.SlotCounts = TINY) -> mujoco.MjModel:
    model = mjcf.build_model(slots)
    mjcf.apply_layout(model, load_plan("tiny", 0), slots)
    return model


@pytest.fixture(scope="module")
def renderer():
    with HostRenderer(_model(), CameraConfig(64, 64)) as r:
        yield r


def _objects(visible: bool) -> tuple[np.ndarray, np.ndarray]:
    """Target 0 at (3, 3), the container at (2.5, 2), the goal at (2.5, 4); the other targets at (3, 2.5)."""
    pos = np.tile([3.0, 2.5], (mjcf.N_OBJECTS, 1))
    pos[0] = (3.0, 3.0)
    pos[mjcf.CONTAINER_SLOT] = (2.5, 2.0)
    pos[mjcf.GOAL_SLOT] = (2.5, 4.0)
    vis = np.zeros(mjcf.N_OBJECTS, bool)
    vis[[0, mjcf.CONTAINER_SLOT, mjcf.GOAL_SLOT]] = visible
    return pos, vis


@pytest.mark.parametrize("size", [64, 128, 256])
def test_shapes_dtypes_and_ranges(size):
    with HostRenderer(_model(), CameraConfig(size, size)) as r:
        rgb, depth, classes = r.render_pose(1.0, 3.0, 0.4)
    assert rgb.shape == (size, size, 3) and rgb.dtype == np.uint8
    assert depth.shape == (size, size) and depth.dtype == np.float32
    assert classes.shape == (size, size) and classes.dtype == np.int8
    assert depth.min() > 0 and depth.max() <= 5.0
    assert set(np.unique(classes)) <= set(range(len(objects.CLASS_NAMES)))
    # Looking level: floor in the bottom rows, ceiling in the top rows.
    assert np.all(classes[-1] == objects.CLASS_FLOOR) and np.all(classes[0] == objects.CLASS_CEILING)


def test_planar_depth_to_a_wall_matches_the_analytic_value(renderer):
    n = 64
    tan_half = math.tan(math.radians(45.0))
    for yaw in (math.pi, math.pi - 0.5, math.pi + 0.3):
        _, depth, classes = renderer.render_pose(1.0, 3.0, yaw)
        forward = np.array([math.cos(yaw), math.sin(yaw)])
        right = np.array([math.sin(yaw), -math.cos(yaw)])
        for col in (0, 16, 31, 32, 47, 63):
            s = ((col + 0.5) / n * 2 - 1) * tan_half  # image-plane offset of the pixel centre
            ray = forward + s * right
            planar = (WEST_WALL_FACE - 1.0) / ray[0]  # distance along the optical axis to x = 0.05
            if planar > 4.5 or not 0.2 < 3.0 + planar * ray[1] < 5.8:
                continue
            assert classes[n // 2, col] == objects.CLASS_WALL
            assert depth[n // 2, col] == pytest.approx(planar, abs=0.01), (yaw, col)
    # Face-on, planar depth is the same across the whole wall (a radial depth would not be).
    _, depth, classes = renderer.render_pose(1.0, 3.0, math.pi)
    assert depth[n // 2, n // 2] == pytest.approx(1.0 - WEST_WALL_FACE, abs=0.01)
    wall = classes == objects.CLASS_WALL
    assert wall.sum() > n * n / 3
    np.testing.assert_allclose(depth[wall], 1.0 - WEST_WALL_FACE, atol=0.01)


def test_lighting_follows_the_camera_model(renderer):
    for yaw in (math.pi, math.pi - 0.5):
        rgb, _, _ = renderer.render_pose(1.0, 3.0, yaw)
        shade = 0.45 + 0.55 * max(0.0, math.cos(yaw - math.pi))
        np.testing.assert_allclose(rgb[32, 32], np.asarray(objects.WALL_RGB) * shade * 255, atol=2)
    rgb, _, classes = renderer.render_pose(1.0, 3.0, math.pi)
    assert classes[63, 32] == objects.CLASS_FLOOR
    np.testing.assert_allclose(rgb[63, 32], np.asarray(objects.FLOOR_RGB) * 0.45 * 255, atol=2)


def test_objects_show_their_class_and_colour(renderer):
    mjcf.set_objects(renderer.data, *_objects(visible=True))
    rgb, depth, classes = renderer.render_pose(1.0, 3.0, 0.0)
    # Target 0 (red) straight ahead 2 m away: its front face at 1.8 m, a point 0.4 m up is ~8.5 px low.
    row = 32 + int(round((0.88 - 0.4) / 1.8 * 32))
    assert classes[row, 32] == objects.CLASS_TARGET
    np.testing.assert_allclose(rgb[row, 31:33], np.tile(objects.TARGET_RGB[0] * 255, (2, 1)), atol=10)
    assert depth[row, 32] == pytest.approx(1.8, abs=0.02)
    # The container is ahead-right (south), the goal ahead-left (north).
    ys, xs = np.nonzero(classes == objects.CLASS_GOAL)
    assert len(xs) > 20 and xs.mean() < 20
    ys, xs = np.nonzero(classes == objects.CLASS_CONTAINER)
    assert len(xs) > 20 and xs.mean() > 44
    goal_px = rgb[classes == objects.CLASS_GOAL].astype(float)
    assert np.argmax(np.median(goal_px, axis=0)) == 1  # green


def test_hidden_objects_never_show(renderer):
    mjcf.set_objects(renderer.data, *_objects(visible=False))
    for yaw in np.linspace(0, 2 * np.pi, 8, endpoint=False):
        for x, y in ((1.0, 3.0), (3.5, 3.0), (2.0, 1.0)):
            _, _, classes = renderer.render_pose(x, y, yaw)
            assert not np.isin(
                classes, [objects.CLASS_TARGET, objects.CLASS_CONTAINER, objects.CLASS_GOAL]
            ).any()


def test_parked_slots_never_show():
    """A tiny plan in the standard template (34 parked wall slots, 39 parked furniture) looks the same as in
    the tiny template, from poses all over the flat and looking everywhere."""
    config = CameraConfig(64, 64)
    poses = [(x, y, yaw) for x, y in ((1.0, 1.0), (3.0, 5.0), (6.0, 2.0)) for yaw in (0.0, 1.6, 3.1, 4.7)]
    with HostRenderer(_model(), config) as a, HostRenderer(_model(mjcf.slots_for("standard")), config) as b:
        for pose in poses:
            for img_a, img_b in zip(a.render_pose(*pose), b.render_pose(*pose), strict=True):
                np.testing.assert_array_equal(img_a, img_b)


def test_render_takes_external_data_and_is_deterministic(renderer):
    model = renderer.model
    data = mujoco.MjData(model)
    mjcf.set_objects(data, *_objects(visible=True))
    mjcf.set_agent_pose(data, 6.0, 2.0, 2.3)
    first = renderer.render(data)
    again = renderer.render(data)
    mjcf.set_objects(renderer.data, *_objects(visible=True))
    via_pose = renderer.render_pose(6.0, 2.0, 2.3)
    for a, b, c in zip(first, again, via_pose, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
    other = renderer.render_pose(6.0, 2.0, 2.0)
    assert not np.array_equal(first[0], other[0])


def test_camera_config_and_errors():
    model = _model()
    assert vertical_fovy_deg(CameraConfig(64, 64)) == pytest.approx(90.0)
    assert vertical_fovy_deg(CameraConfig(32, 64)) == pytest.approx(math.degrees(2 * math.atan(0.5)))
    with pytest.raises(ValueError, match="offscreen buffer"):
        HostRenderer(model, CameraConfig(512, 512))
    r = HostRenderer(model, CameraConfig(32, 64, max_depth=2.0))
    rgb, depth, _ = r.render_pose(2.0, 3.0, 0.0)
    assert rgb.shape == (32, 64, 3) and depth.max() == pytest.approx(2.0)
    r.close()
    r.close()
    with pytest.raises(RuntimeError, match="closed"):
        r.render_pose(2.0, 3.0, 0.0)

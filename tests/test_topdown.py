"""Top-down pictures: shapes, north-up placement of walls, furniture and objects, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from longhot_mjx.scenes import objects
from longhot_mjx.scenes.splits import load_grid, load_plan
from longhot_mjx.viz import draw_topdown, map_shape, topdown, world_to_pixel

PPM = 20


@pytest.fixture(scope="module")
def tiny_scene():
    return load_plan("tiny", 0), load_grid("tiny", 0)


def _at(img: np.ndarray, plan, xy) -> np.ndarray:
    c, r = world_to_pixel(np.asarray(xy, float), plan, PPM)
    return img[r, c]


def test_world_to_pixel_is_north_up(tiny_scene):
    plan, _ = tiny_scene
    rows, cols = map_shape(plan, PPM)
    assert (rows, cols) == (int(np.ceil((6 + 2 * topdown.MARGIN) * PPM)), int(np.ceil((8 + 1) * PPM)))
    m = topdown.MARGIN
    px = world_to_pixel(
        np.array([[-m + 1e-6, -m + 1e-6], [8 + m - 1e-6, 6 + m - 1e-6], [0.0, 0.0]]), plan, PPM
    )
    np.testing.assert_array_equal(px[0], [0, rows - 1])  # south-west corner: bottom left
    np.testing.assert_array_equal(px[1], [cols - 1, 0])  # north-east corner: top right
    np.testing.assert_array_equal(px[2], [m * PPM, rows - 1 - m * PPM])
    assert world_to_pixel(np.zeros((3, 4, 2)), plan, PPM).shape == (3, 4, 2)


def test_scene_colours_and_object_pixels(tiny_scene):
    plan, grid = tiny_scene
    targets = np.array([[1.0, 1.0], [2.0, 5.0], [7.0, 1.0]])
    rgb = np.array([[0.2, 0.4, 0.6], [0.9, 0.1, 0.3], [0.0, 1.0, 1.0]])
    img = draw_topdown(
        plan, grid, goal=(6.0, 3.0), targets=targets, target_rgb=rgb, container=(2.0, 3.0),
        start=(5.0, 1.0, np.pi / 2), path=np.array([[1.0, 2.0], [3.0, 2.0]]), pixels_per_metre=PPM,
    )  # fmt: skip
    rows, cols = map_shape(plan, PPM)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[1:] == (cols, 3) and img.shape[0] > rows
    for xy, c in zip(targets, rgb, strict=True):
        np.testing.assert_array_equal(_at(img, plan, xy), np.round(c * 255))
    np.testing.assert_array_equal(_at(img, plan, (6.0, 3.0)), np.round(np.asarray(objects.GOAL_RGB) * 255))
    np.testing.assert_array_equal(
        _at(img, plan, (2.0, 3.0)), np.round(np.asarray(objects.CONTAINER_RGB) * 255)
    )
    np.testing.assert_array_equal(_at(img, plan, (0.0, 3.0)), topdown.WALL)  # west wall
    np.testing.assert_array_equal(_at(img, plan, (4.0, 1.0)), topdown.WALL)  # partition
    np.testing.assert_array_equal(_at(img, plan, (6.1, 4.7)), topdown.FURNITURE)  # the table
    np.testing.assert_array_equal(_at(img, plan, (3.0, 4.5)), topdown.FLOOR)  # open floor
    np.testing.assert_array_equal(_at(img, plan, (0.15, 4.5)), topdown.FLOOR_BLOCKED)  # too near the wall
    np.testing.assert_array_equal(_at(img, plan, (4.0, 3.1)), topdown.FLOOR)  # the doorway
    np.testing.assert_array_equal(_at(img, plan, (-0.4, 3.0)), topdown.BACKGROUND)  # outside
    assert np.abs(_at(img, plan, (2.2, 2.0)).astype(int) - topdown.PATH).max() < 40
    assert _at(img, plan, (5.0, 1.2)).astype(int).sum() < 150  # the start arrow, pointing north


def test_defaults_and_determinism(tiny_scene):
    plan, _ = tiny_scene
    bare = draw_topdown(plan)
    assert bare.shape[:2][1] == map_shape(plan)[1]
    targets = np.array([[1.0, 1.0], [3.0, 5.0]])
    a = draw_topdown(plan, targets=targets, agent_path=np.array([[1.0, 1.0], [3.0, 3.0], [6.0, 3.0]]))
    b = draw_topdown(plan, targets=targets, agent_path=np.array([[1.0, 1.0], [3.0, 3.0], [6.0, 3.0]]))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(
        _at(a, plan, (3.0, 5.0)), np.round(objects.TARGET_RGB[1].astype(np.float64) * 255)
    )
    assert not np.array_equal(a, draw_topdown(plan, targets=targets))
    big = draw_topdown(load_plan("standard", 2000), pixels_per_metre=10)
    assert big.shape[1] == map_shape(load_plan("standard", 2000), 10)[1]


def test_bad_input(tiny_scene):
    plan, _ = tiny_scene
    with pytest.raises(ValueError, match="target_rgb"):
        draw_topdown(plan, targets=np.zeros((3, 2)), target_rgb=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="pixels_per_metre"):
        draw_topdown(plan, pixels_per_metre=0)

"""The MuJoCo scene template: compiles, serves many plans as data, collides only the agent, runs in MJX."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from longhot_mjx.errors import SceneGenerationError
from longhot_mjx.scenes import (
    camera,
    mjcf,
    objects,
)
from longhot_mjx.scenes.apartments import FAMILIES
from longhot_mjx.scenes.floorplan import AGENT_RADIUS
from longhot_mjx.scenes.occupancy import box_distances
from longhot_mjx.scenes.splits import SPLITS, load_plan

TINY = mjcf.slots_for("tiny")
STANDARD = mjcf.slots_for("standard")


def _tiny_model() -> mujoco.MjModel:
    model = mjcf.build_model(TINY)
    mjcf.apply_layout(model, load_plan("tiny", 0), TINY)
    return model


def _contacts(model: mujoco.MjModel, data: mujoco.MjData) -> list[tuple[int, int]]:
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    return [(int(data.contact[i].geom1), int(data.contact[i].geom2)) for i in range(data.ncon)]


@pytest.mark.parametrize("family", ["tiny", "standard", "large"])
def test_template_compiles_with_the_documented_geom_order(family):
    slots = mjcf.slots_for(family)
    model = mjcf.build_model(slots)
    layout = mjcf.GeomLayout.for_slots(slots)
    assert model.ngeom == layout.ngeom == 2 + slots.walls + slots.furniture + mjcf.N_OBJECTS + 1
    name = lambda g: mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
    assert name(layout.walls[0]) == "wall_000"
    assert name(layout.walls[1] - 1) == f"wall_{slots.walls - 1:03d}"
    assert name(layout.furniture[0]) == "furn_000"
    assert name(layout.targets[0] + 3) == "target_3"
    assert (name(layout.container), name(layout.goal), name(layout.agent)) == ("container", "goal", "agent")
    assert model.nmocap == mjcf.N_OBJECTS and model.nq == 3
    classes = layout.geom_classes()
    assert classes[layout.floor] == objects.CLASS_FLOOR and classes[layout.ceiling] == objects.CLASS_CEILING
    assert np.all(classes[slice(*layout.furniture)] == objects.CLASS_FURNITURE)
    assert classes[layout.goal] == objects.CLASS_GOAL and classes[layout.agent] == objects.CLASS_NONE


def test_materials_lighting_and_camera():
    model = mjcf.build_model(TINY)
    assert np.all(model.geom_matid >= 0), "every geom needs a material (mjx.ray)"
    assert np.all(model.mat_specular == 0) and np.all(model.mat_reflectance == 0)
    assert np.all(model.mat_emission == 0)
    np.testing.assert_allclose(model.vis.headlight.ambient, [camera.LIGHT_AMBIENT] * 3, atol=1e-6)
    np.testing.assert_allclose(model.vis.headlight.diffuse, [camera.LIGHT_DIFFUSE] * 3, atol=1e-6)
    np.testing.assert_allclose(model.vis.headlight.specular, 0.0)
    assert model.nlight == 0 and model.ntex == 0
    assert model.vis.global_.offwidth >= 256 and model.vis.global_.offheight >= 256
    # Ceiling plane faces down at the ceiling height; object colours follow the palette.
    layout = mjcf.GeomLayout.for_slots(TINY)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.geom_xpos[layout.ceiling, 2], camera.CEILING_HEIGHT)
    np.testing.assert_allclose(data.geom_xmat[layout.ceiling].reshape(3, 3)[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(model.geom_rgba[slice(*layout.targets), :3], objects.TARGET_RGB, atol=1e-6)
    np.testing.assert_allclose(model.geom_rgba[layout.goal, :3], objects.GOAL_RGB, atol=1e-6)
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, mjcf.CAMERA_NAME)
    assert model.cam_fovy[cam] == pytest.approx(camera.HFOV_DEG)
    for yaw in (0.0, 0.9, -2.5):
        mjcf.set_agent_pose(data, 1.5, -2.0, yaw)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        xmat = data.cam_xmat[cam].reshape(3, 3)
        np.testing.assert_allclose(-xmat[:, 2], [np.cos(yaw), np.sin(yaw), 0.0], atol=1e-9)  # looks ahead
        np.testing.assert_allclose(xmat[:, 1], [0.0, 0.0, 1.0], atol=1e-9)  # image up is world up
        np.testing.assert_allclose(data.cam_xpos[cam], [1.5, -2.0, camera.CAMERA_HEIGHT], atol=1e-9)


def test_one_model_serves_several_plans():
    model = mjcf.build_model(STANDARD)
    layout = mjcf.GeomLayout.for_slots(STANDARD)
    data = mujoco.MjData(model)
    for seed in (0, 1000, 2014):
        plan = load_plan("standard", seed)
        mjcf.apply_layout(model, plan, STANDARD)
        mujoco.mj_forward(model, data)
        n_w, n_f = len(plan.walls), len(plan.furniture)
        boxes = plan.boxes3d
        walls, furn = slice(*layout.walls), slice(*layout.furniture)
        np.testing.assert_allclose(data.geom_xpos[walls][:n_w], boxes[:n_w, :3])
        np.testing.assert_allclose(model.geom_size[walls][:n_w], boxes[:n_w, 3:])
        np.testing.assert_allclose(data.geom_xpos[furn][:n_f], boxes[n_w:, :3])
        np.testing.assert_allclose(model.geom_size[furn][:n_f], boxes[n_w:, 3:])
        # Unused slots are parked far below the floor, tiny and transparent.
        for rows, n in ((walls, n_w), (furn, n_f)):
            assert np.all(data.geom_xpos[rows][n:, 2] == mjcf.PARK_Z)
            assert np.all(model.geom_size[rows][n:] == mjcf.PARK_SIZE)
            assert np.all(model.geom_rgba[rows][n:, 3] == 0)
        arrays = mjcf.layout_arrays(plan, STANDARD)
        assert arrays["active"].sum() == n_w + n_f
        assert arrays["geom_pos"].shape == (STANDARD.boxes, 3) and arrays["geom_rgba"].dtype == np.float32


def test_slot_counts_hold_every_scene_of_every_split():
    maxima: dict[str, list[int]] = {}
    for family, seeds in SPLITS.values():
        slots = mjcf.slots_for(family)
        for seed in seeds:
            plan = load_plan(family, seed)
            mjcf.layout_arrays(plan, slots)  # raises if it does not fit
            m = maxima.setdefault(family, [0, 0])
            m[0], m[1] = max(m[0], len(plan.walls)), max(m[1], len(plan.furniture))
    for family, (walls, furniture) in maxima.items():
        slots = mjcf.slots_for(family)
        assert walls <= slots.walls and furniture <= slots.furniture
        # Walls cannot exceed the generator's worst case: 4 outer walls + 3 segments per inner wall.
        assert slots.walls >= 4 + 3 * (FAMILIES[family].rooms_range[1] - 1)


def test_a_plan_over_its_slots_raises():
    plan = load_plan("standard", 2000)
    with pytest.raises(SceneGenerationError, match=r"standard-02000.*walls.*furniture.*slots"):
        mjcf.layout_arrays(plan, TINY)
    model = mjcf.build_model(TINY)
    with pytest.raises(SceneGenerationError, match="standard-02000"):
        mjcf.apply_layout(model, plan, TINY)
    with pytest.raises(ValueError, match="slot counts"):
        mjcf.apply_layout(model, load_plan("tiny", 0), STANDARD)
    with pytest.raises(ValueError, match="no slot counts"):
        mjcf.slots_for("huge")


def test_agent_collides_with_walls_and_furniture_only_where_the_disc_test_says():
    model = _tiny_model()
    data = mujoco.MjData(model)
    layout = mjcf.GeomLayout.for_slots(TINY)
    scene = set(range(*layout.scene))
    # Pushed into the west wall, against the table, and in open space.
    mjcf.set_agent_pose(data, 0.2, 3.0, 0.0)
    hits = _contacts(model, data)
    assert hits and all({g1, g2} & set(range(*layout.walls)) and layout.agent in (g1, g2) for g1, g2 in hits)
    mjcf.set_agent_pose(data, 5.4, 4.7, 1.0)
    assert any(set(p) & set(range(*layout.furniture)) for p in _contacts(model, data))
    mjcf.set_agent_pose(data, 2.0, 3.0, 0.3)
    assert _contacts(model, data) == []
    # Random positions: a contact exactly when the planar clearance is below the agent radius.
    plan = load_plan("tiny", 0)
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.3, -0.3], [8.3, 6.3], size=(300, 2))
    clearance = box_distances(pts, plan.obstacle_boxes)
    for (x, y), c in zip(pts, clearance, strict=True):
        if abs(c - AGENT_RADIUS) < 1e-3:
            continue
        mjcf.set_agent_pose(data, x, y, 0.0)
        hits = _contacts(model, data)
        assert bool(hits) == (c < AGENT_RADIUS), (x, y, c)
        assert all(set(p) <= scene | {layout.agent} for p in hits)


def test_objects_collide_with_nothing():
    model = _tiny_model()
    data = mujoco.MjData(model)
    # Every object on the agent, and every other one inside the west wall or the table.
    pos = np.tile([2.0, 3.0], (mjcf.N_OBJECTS, 1))
    pos[::2] = (0.0, 3.0)
    pos[1::4] = (6.0, 4.7)
    mjcf.set_objects(data, pos, np.ones(mjcf.N_OBJECTS, bool))
    mjcf.set_agent_pose(data, 2.0, 3.0, 0.0)
    assert _contacts(model, data) == []
    np.testing.assert_allclose(data.mocap_pos[:, :2], pos)
    mjcf.set_objects(data, pos, np.arange(mjcf.N_OBJECTS) % 2 == 0)
    assert np.all(data.mocap_pos[1::2, 2] == mjcf.PARK_Z) and np.all(data.mocap_pos[::2, 2] == 0)
    with pytest.raises(ValueError, match="positions"):
        mjcf.set_objects(data, pos[:4], np.ones(4, bool))


def test_mjx_put_model_and_collision_in_jit():
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    model = _tiny_model()
    mx = mjx.put_model(model)
    d0 = mjx.make_data(mx)
    layout = mjcf.GeomLayout.for_slots(TINY)

    @jax.jit
    def probe(x, y):
        d = mjcf.set_agent_pose(d0, x, y, 0.5)
        d = mjcf.set_objects(d, jnp.full((mjcf.N_OBJECTS, 2), 2.0), jnp.ones(mjcf.N_OBJECTS, bool))
        d = mjx.collision(mx, mjx.kinematics(mx, d))
        contact = d._impl.contact
        return jnp.min(contact.dist), d.qpos, d.mocap_pos, contact.geom

    dist, qpos, mocap, geoms = probe(0.2, 3.0)
    assert float(dist) < 0
    assert set(np.unique(np.asarray(geoms))) <= set(range(*layout.scene)) | {layout.agent}
    np.testing.assert_allclose(np.asarray(qpos), [0.2, 3.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(np.asarray(mocap)[:, 2], 0.0)
    assert float(probe(2.0, 3.0)[0]) > 0

"""The MuJoCo scene template: one compiled model per scene family, scenes applied as data.

The template is built with `mujoco.MjSpec`. It holds a fixed number of wall and furniture box *slots*
(`SlotCounts`, per family), so one `MjModel` (and one `mjx.Model`) serves every apartment of a family:
a floor plan only changes ``geom_pos``/``geom_size``/``geom_rgba`` (and the bounds MuJoCo's broad phase
reads) of the slot geoms, never the model's structure.

Geom order (see `GeomLayout`; the same for every family, only the slot counts differ)::

    0                 floor       plane at z = 0, normal +z                      group 0
    1                 ceiling     plane at z = CEILING_HEIGHT, normal -z          group 2 (hide it from above)
    walls             wall_000 ... boxes, world body, collide with the agent      group 0
    furniture         furn_000 ... boxes, world body, collide with the agent      group 0
    targets           target_0 ... cylinders on mocap bodies, collide with nothing  group 1
    container, goal   cylinders on mocap bodies, collide with nothing             group 1
    agent             sphere of radius AGENT_RADIUS, collides with walls/furniture only  group 3

Target slot ``i`` always has colour ``objects.TARGET_PALETTE[i]``. Objects live on mocap bodies, so their
positions are per-world *state* (``data.mocap_pos``, rows in the order of `OBJECT_NAMES`); an object that
is not in the scene is parked below the floor. The agent is a body with joints slide-x, slide-y and
hinge-yaw (``qpos[0:3] = x, y, yaw``) and carries the egocentric camera ``agent_cam``: `CAMERA_HEIGHT`
above the floor, looking along the agent's heading (+x of the agent frame), vertical fov 90° (a
horizontal fov of 90° for square images).

Collision: wall/furniture geoms have contype 0, conaffinity 1; the agent has contype 1, conaffinity 0;
everything else 0/0. Walls and furniture share the world body, so the only candidate pairs are agent x
slot. The agent's collision geom is a sphere of radius `AGENT_RADIUS` centred `AGENT_Z` above the floor, below
the lowest furniture top: every obstacle box spans that height, so the sphere-box distance is exactly the
planar disc-box distance, and MJX's sphere/box test is exact (its capsule/box test misses some contacts
at box corners; MJX has no cylinder/box test).

Rendering: every geom has a material with no specular and no reflectance; the headlight follows
`scenes.camera` (ambient LIGHT_AMBIENT, diffuse LIGHT_DIFFUSE, specular 0); there are no other lights,
no skybox, haze or fog, and no multisampling. Near/far clip planes are 0.01 m / 200 m.

Host-only (NumPy + the MuJoCo C API), except `set_objects` and `set_agent_pose`, which also accept an
``mjx.Data`` and are then pure JAX functions (jittable).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import mujoco
import numpy as np

from longhot_mjx.errors import SceneGenerationError
from longhot_mjx.scenes import camera, objects
from longhot_mjx.scenes.floorplan import AGENT_RADIUS, FloorPlan

#: Where unused slots and objects that are not in the scene are parked (z, metres): far below the floor.
PARK_Z = -50.0
#: Half-size of a parked box slot (metres).
PARK_SIZE = 1e-3
#: Half-extent of the floor and ceiling planes (metres): covers every apartment of every family.
PLANE_HALF_SIZE = 200.0
#: Height (metres) of the centre of the agent's collision sphere.
AGENT_Z = 0.3
#: Camera clip planes (metres).
ZNEAR = 0.01
ZFAR = 200.0
#: Largest square image the offscreen buffer holds.
MAX_RENDER_SIZE = 256

#: Geom groups: hide `GROUP_CEILING` for top-down views; the agent camera never renders `GROUP_AGENT`.
GROUP_STATIC = 0
GROUP_OBJECTS = 1
GROUP_CEILING = 2
GROUP_AGENT = 3

#: Object slots in the order of ``mocap_pos`` rows: the K_MAX targets, the container, the goal.
OBJECT_NAMES: tuple[str, ...] = tuple(f"target_{i}" for i in range(objects.K_MAX)) + ("container", "goal")
N_OBJECTS = len(OBJECT_NAMES)
CONTAINER_SLOT = objects.K_MAX
GOAL_SLOT = objects.K_MAX + 1
#: rgb of each object slot, float32 ``(N_OBJECTS, 3)``.
OBJECT_RGB = np.concatenate(
    [objects.TARGET_RGB, np.asarray([objects.CONTAINER_RGB, objects.GOAL_RGB], np.float32)]
).astype(np.float32)

AGENT_QPOS = slice(0, 3)
CAMERA_NAME = "agent_cam"
AGENT_BODY = "agent"


@dataclasses.dataclass(frozen=True)
class SlotCounts:
    """Number of wall and furniture box slots of a compiled template."""

    walls: int
    furniture: int

    def __post_init__(self) -> None:
        if self.walls < 0 or self.furniture < 0:
            raise ValueError(f"slot counts must be >= 0, got walls={self.walls}, furniture={self.furniture}")

    @property
    def boxes(self) -> int:
        return self.walls + self.furniture


#: Slot counts per scene family. Walls: at least the generator's worst case (4 outer walls plus three
#: segments for each of at most rooms_max - 1 inner walls: 37 standard, 73 large). Furniture: the
#: maximum over every split (25 standard, 49 large, measured) with ~60% head-room.
FAMILY_SLOTS: dict[str, SlotCounts] = {
    "tiny": SlotCounts(walls=8, furniture=4),
    "standard": SlotCounts(walls=40, furniture=40),
    "large": SlotCounts(walls=80, furniture=80),
}


def slots_for(family: str) -> SlotCounts:
    """The `SlotCounts` of a scene family (``"tiny"``, ``"standard"``, ``"large"``)."""
    if family not in FAMILY_SLOTS:
        raise ValueError(f"no slot counts for scene family {family!r}; known: {sorted(FAMILY_SLOTS)}")
    return FAMILY_SLOTS[family]


@dataclasses.dataclass(frozen=True)
class GeomLayout:
    """Index ranges ``[start, stop)`` of each kind of geom in a template's geom arrays.

    ``scene`` is walls then furniture, contiguous: the rows `layout_arrays` returns. ``objects`` is the
    targets, the container and the goal, in `OBJECT_NAMES` order.
    """

    floor: int
    ceiling: int
    walls: tuple[int, int]
    furniture: tuple[int, int]
    targets: tuple[int, int]
    container: int
    goal: int
    agent: int
    ngeom: int

    @classmethod
    def for_slots(cls, slots: SlotCounts) -> GeomLayout:
        w0 = 2
        f0 = w0 + slots.walls
        t0 = f0 + slots.furniture
        c = t0 + objects.K_MAX
        return cls(
            floor=0,
            ceiling=1,
            walls=(w0, f0),
            furniture=(f0, t0),
            targets=(t0, c),
            container=c,
            goal=c + 1,
            agent=c + 2,
            ngeom=c + 3,
        )

    @property
    def scene(self) -> tuple[int, int]:
        return (self.walls[0], self.furniture[1])

    @property
    def objects(self) -> tuple[int, int]:
        return (self.targets[0], self.goal + 1)

    def geom_classes(self) -> np.ndarray:
        """int8 ``(ngeom,)`` semantic class (`objects.CLASS_*`) of every geom; the agent is CLASS_NONE."""
        cls = np.full(self.ngeom, objects.CLASS_NONE, np.int8)
        cls[self.floor] = objects.CLASS_FLOOR
        cls[self.ceiling] = objects.CLASS_CEILING
        cls[slice(*self.walls)] = objects.CLASS_WALL
        cls[slice(*self.furniture)] = objects.CLASS_FURNITURE
        cls[slice(*self.targets)] = objects.CLASS_TARGET
        cls[self.container] = objects.CLASS_CONTAINER
        cls[self.goal] = objects.CLASS_GOAL
        return cls


def _add_material(spec: mujoco.MjSpec, name: str, rgb: tuple[float, float, float] | np.ndarray) -> None:
    mat = spec.add_material()
    mat.name = name
    mat.rgba = [*map(float, rgb), 1.0]
    mat.specular = 0.0
    mat.shininess = 0.0
    mat.reflectance = 0.0
    mat.emission = 0.0
    mat.metallic = 0.0


def _configure_visual(spec: mujoco.MjSpec) -> None:
    vis = spec.visual
    vis.headlight.active = 1
    vis.headlight.ambient = [camera.LIGHT_AMBIENT] * 3
    vis.headlight.diffuse = [camera.LIGHT_DIFFUSE] * 3
    vis.headlight.specular = [0.0, 0.0, 0.0]
    vis.global_.offwidth = MAX_RENDER_SIZE
    vis.global_.offheight = MAX_RENDER_SIZE
    vis.global_.fovy = 90.0
    vis.quality.offsamples = 0
    vis.rgba.haze = [0.0, 0.0, 0.0, 0.0]
    vis.rgba.fog = [0.0, 0.0, 0.0, 0.0]
    # znear/zfar are fractions of the extent: fix the extent to 1 so they read in metres.
    spec.stat.extent = 1.0
    vis.map.znear = ZNEAR
    vis.map.zfar = ZFAR
    vis.map.haze = 0.0


def _camera_quat() -> np.ndarray:
    """Quaternion of the camera frame in the agent frame: camera -z = agent +x, camera +y = world up."""
    # Columns: camera x (image right) = -y, camera y (image up) = +z, camera z (backwards) = -x.
    mat = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.reshape(-1))
    return quat


def _static_geom(
    body: Any, name: str, gtype: mujoco.mjtGeom, material: str, rgba: np.ndarray | tuple, group: int
) -> Any:
    g = body.add_geom()
    g.name = name
    g.type = gtype
    g.material = material
    g.rgba = [*map(float, rgba[:3]), float(rgba[3]) if len(rgba) > 3 else 1.0]
    g.group = group
    g.contype = 0
    g.conaffinity = 0
    return g


def build_spec(slots: SlotCounts) -> mujoco.MjSpec:
    """The template as an `mujoco.MjSpec` with `slots` wall and furniture slots (all parked)."""
    spec = mujoco.MjSpec()
    spec.modelname = f"longhot_w{slots.walls}_f{slots.furniture}"
    spec.option.gravity = [0.0, 0.0, 0.0]
    # The agent is moved kinematically; collision detection is all that is used. Mid-phase BVHs are built
    # at compile time from the parked slots, so they are turned off: layouts move the slot geoms later.
    spec.option.disableflags = int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
    _configure_visual(spec)

    _add_material(spec, "floor", objects.FLOOR_RGB)
    _add_material(spec, "ceiling", objects.CEILING_RGB)
    _add_material(spec, "wall", objects.WALL_RGB)
    _add_material(spec, "furniture", objects.FURNITURE_RGB)
    for name, rgb in zip(OBJECT_NAMES, OBJECT_RGB, strict=True):
        _add_material(spec, name, rgb)
    _add_material(spec, "agent", (0.3, 0.3, 0.35))

    world = spec.worldbody
    floor = _static_geom(
        world, "floor", mujoco.mjtGeom.mjGEOM_PLANE, "floor", objects.FLOOR_RGB, GROUP_STATIC
    )
    floor.size = [PLANE_HALF_SIZE, PLANE_HALF_SIZE, 1.0]
    ceiling = _static_geom(
        world, "ceiling", mujoco.mjtGeom.mjGEOM_PLANE, "ceiling", objects.CEILING_RGB, GROUP_CEILING
    )
    ceiling.size = [PLANE_HALF_SIZE, PLANE_HALF_SIZE, 1.0]
    ceiling.pos = [0.0, 0.0, camera.CEILING_HEIGHT]
    ceiling.quat = [0.0, 1.0, 0.0, 0.0]  # half a turn about x: the plane's normal points down

    parked = np.array([0.0, 0.0, 0.0, 0.0])
    for kind, material, count in (("wall", "wall", slots.walls), ("furn", "furniture", slots.furniture)):
        for i in range(count):
            g = _static_geom(
                world, f"{kind}_{i:03d}", mujoco.mjtGeom.mjGEOM_BOX, material, parked, GROUP_STATIC
            )
            g.size = [PARK_SIZE] * 3
            g.pos = [0.0, 0.0, PARK_Z]
            g.conaffinity = 1

    for name, rgb in zip(OBJECT_NAMES, OBJECT_RGB, strict=True):
        body = world.add_body()
        body.name = name
        body.mocap = True
        body.pos = [0.0, 0.0, PARK_Z]
        g = _static_geom(body, name, mujoco.mjtGeom.mjGEOM_CYLINDER, name, rgb, GROUP_OBJECTS)
        g.size = [objects.OBJECT_RADIUS, objects.OBJECT_HEIGHT / 2, 0.0]
        g.pos = [0.0, 0.0, objects.OBJECT_HEIGHT / 2]

    agent = world.add_body()
    agent.name = AGENT_BODY
    for jname, jtype, axis in (
        ("agent_x", mujoco.mjtJoint.mjJNT_SLIDE, (1.0, 0.0, 0.0)),
        ("agent_y", mujoco.mjtJoint.mjJNT_SLIDE, (0.0, 1.0, 0.0)),
        ("agent_yaw", mujoco.mjtJoint.mjJNT_HINGE, (0.0, 0.0, 1.0)),
    ):
        j = agent.add_joint()
        j.name = jname
        j.type = jtype
        j.axis = list(axis)
    g = _static_geom(
        agent, "agent", mujoco.mjtGeom.mjGEOM_SPHERE, "agent", (0.3, 0.3, 0.35, 1.0), GROUP_AGENT
    )
    g.size = [AGENT_RADIUS, 0.0, 0.0]
    g.pos = [0.0, 0.0, AGENT_Z]
    g.contype = 1
    cam = agent.add_camera()
    cam.name = CAMERA_NAME
    cam.pos = [0.0, 0.0, camera.CAMERA_HEIGHT]
    cam.quat = _camera_quat().tolist()
    cam.fovy = camera.HFOV_DEG  # square images: vertical fov = horizontal fov
    return spec


def build_model(slots: SlotCounts) -> mujoco.MjModel:
    """Compile the template with `slots`; every slot is parked until `apply_layout`."""
    model = build_spec(slots).compile()
    _check_layout(model, GeomLayout.for_slots(slots))
    return model


def _check_layout(model: mujoco.MjModel, layout: GeomLayout) -> None:
    """Internal consistency: the compiled geom order is the one `GeomLayout` documents."""
    expect = {layout.floor: "floor", layout.ceiling: "ceiling", layout.agent: "agent"}
    expect.update({layout.container: "container", layout.goal: "goal"})
    expect.update({layout.targets[0] + i: f"target_{i}" for i in range(objects.K_MAX)})
    expect.update({layout.walls[0] + i: f"wall_{i:03d}" for i in range(layout.walls[1] - layout.walls[0])})
    n_furn = layout.furniture[1] - layout.furniture[0]
    expect.update({layout.furniture[0] + i: f"furn_{i:03d}" for i in range(n_furn)})
    if model.ngeom != layout.ngeom:
        raise AssertionError(f"template has {model.ngeom} geoms, layout expects {layout.ngeom}")
    for gid, name in expect.items():
        got = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, gid)
        if got != name:
            raise AssertionError(f"geom {gid} is {got!r}, layout expects {name!r}")


def layout_arrays(plan: FloorPlan, slots: SlotCounts) -> dict[str, np.ndarray]:
    """The wall and furniture slot fields of `plan`, rows in `GeomLayout.scene` order (S = slots.boxes).

    Returns:
      ``geom_pos`` float64 ``(S, 3)``, ``geom_size`` float64 ``(S, 3)`` (box half-sizes),
      ``geom_rgba`` float32 ``(S, 4)``, ``geom_rbound`` float64 ``(S,)`` (bounding-sphere radius),
      ``geom_aabb`` float64 ``(S, 6)`` (local centre and half-sizes), ``active`` bool ``(S,)``.
      Unused slots sit at ``(0, 0, PARK_Z)`` with half-size `PARK_SIZE`, alpha 0, ``active`` False.
    Raises:
      SceneGenerationError: the plan has more walls or furniture than `slots`.
    """
    n_w, n_f = len(plan.walls), len(plan.furniture)
    if n_w > slots.walls or n_f > slots.furniture:
        raise SceneGenerationError(
            f"scene {plan.scene_id}: {n_w} walls and {n_f} furniture boxes do not fit the template's "
            f"{slots.walls} wall and {slots.furniture} furniture slots"
        )
    boxes = plan.boxes3d  # (n_w + n_f, 6): centre, half-sizes
    if np.any(boxes[:, 3:] <= 0):
        raise SceneGenerationError(f"scene {plan.scene_id}: a wall or furniture box has a non-positive size")
    s = slots.boxes
    pos = np.tile(np.array([0.0, 0.0, PARK_Z]), (s, 1))
    size = np.full((s, 3), PARK_SIZE)
    rgba = np.zeros((s, 4), np.float32)
    active = np.zeros(s, bool)
    rows = np.concatenate([np.arange(n_w), slots.walls + np.arange(n_f)]).astype(np.int64)
    pos[rows] = boxes[:, :3]
    size[rows] = boxes[:, 3:]
    rgba[:n_w] = (*objects.WALL_RGB, 1.0)
    rgba[slots.walls : slots.walls + n_f] = (*objects.FURNITURE_RGB, 1.0)
    active[rows] = True
    return {
        "geom_pos": pos,
        "geom_size": size,
        "geom_rgba": rgba,
        "geom_rbound": np.linalg.norm(size, axis=1),
        "geom_aabb": np.concatenate([np.zeros((s, 3)), size], axis=1),
        "active": active,
    }


def apply_layout(model: mujoco.MjModel, plan: FloorPlan, slots: SlotCounts) -> mujoco.MjModel:
    """Write `plan` into the slot geoms of a host `model` compiled with `slots` (in place; returns it).

    Call `mujoco.mj_forward` (or `mj_kinematics`) afterwards to refresh ``data.geom_xpos``.
    """
    layout = GeomLayout.for_slots(slots)
    if model.ngeom != layout.ngeom:
        raise ValueError(
            f"model has {model.ngeom} geoms but a template with {slots} has {layout.ngeom}: "
            "pass the slot counts the model was built with"
        )
    arrays = layout_arrays(plan, slots)
    rows = slice(*layout.scene)
    for key in ("geom_pos", "geom_size", "geom_rgba", "geom_rbound", "geom_aabb"):
        getattr(model, key)[rows] = arrays[key]
    return model


def object_mocap_pos(positions: Any, visible: Any, xp: Any = np) -> Any:
    """float ``(N_OBJECTS, 3)`` mocap positions: ``(x, y, 0)`` if visible, ``(x, y, PARK_Z)`` if not.

    Args:
      positions: float ``(N_OBJECTS, 2)`` planar centres, rows in `OBJECT_NAMES` order.
      visible: bool ``(N_OBJECTS,)``.
      xp: the array module (numpy or jax.numpy).
    """
    positions = xp.asarray(positions)
    visible = xp.asarray(visible)
    if positions.shape != (N_OBJECTS, 2) or visible.shape != (N_OBJECTS,):
        raise ValueError(
            f"expected positions ({N_OBJECTS}, 2) and visible ({N_OBJECTS},), "
            f"got {positions.shape} and {visible.shape}"
        )
    z = xp.where(visible, 0.0, PARK_Z)
    return xp.concatenate([positions, z[:, None]], axis=1)


def set_objects(data: Any, positions: Any, visible: Any) -> Any:
    """Place the object cylinders (targets, container, goal); hidden ones are parked below the floor.

    `data` is a `mujoco.MjData` (written in place and returned) or an ``mjx.Data`` (a new one is returned;
    jittable). Positions float ``(N_OBJECTS, 2)`` and visible bool ``(N_OBJECTS,)`` in `OBJECT_NAMES` order.
    """
    if isinstance(data, mujoco.MjData):
        data.mocap_pos[:] = object_mocap_pos(np.asarray(positions, np.float64), np.asarray(visible, bool))
        return data
    import jax.numpy as jnp

    mocap = object_mocap_pos(positions, visible, xp=jnp).astype(data.mocap_pos.dtype)
    return data.replace(mocap_pos=mocap)


def set_agent_pose(data: Any, x: Any, y: Any, yaw: Any) -> Any:
    """Set the agent's planar pose (metres, radians; yaw 0 looks along +x, counter-clockwise positive).

    `data` is a `mujoco.MjData` (written in place and returned) or an ``mjx.Data`` (a new one is returned;
    jittable).
    """
    if isinstance(data, mujoco.MjData):
        data.qpos[AGENT_QPOS] = (float(x), float(y), float(yaw))
        return data
    import jax.numpy as jnp

    pose = jnp.stack([jnp.asarray(x), jnp.asarray(y), jnp.asarray(yaw)]).astype(data.qpos.dtype)
    return data.replace(qpos=data.qpos.at[AGENT_QPOS].set(pose))

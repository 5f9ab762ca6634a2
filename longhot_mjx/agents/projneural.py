"""ProjNeuralMap, MultiON's mapping baseline as Long-HOT adapts it (flax, jittable).

An allocentric top-down map of image features lives in the policy's carry, beside the GRU state. Each
step, for each world:

1. **Features**: RGB-D through the flat agents' visual CNN (`networks.visual_encoder`): the last
   convolution's ReLU output (h, w, 32) and the Dense `visual_features` vector.
2. **Projection** (`project_features`): every depth pixel that hits something (0 < depth < max_depth) is
   back-projected with the camera model of `render.raycast` (pixel (r, c) looks along slopes (u_c, v_r):
   ahead Z = depth, right X = u_c Z, up Y = v_r Z from the camera). A point whose height relative to the
   camera lies in `HEIGHT_BAND` (MultiON's -0.5 .. 1.0 m: obstacles, not the floor) is placed in the
   odometry frame with the agent's pose (``obs["odometry"]``, noiseless) and lands in one cell of the
   G x G map of `neural_map_cell` metres (the start pose at its centre). The pixel carries the features of
   the feature-map cell it lies in (cell (r h / R, c w / R)), and each map cell keeps the element-wise
   maximum of what it held and what lands on it: one scatter-max per frame on the batched map. The map is
   zero at the start of an episode (the features are ReLU outputs, never negative).
3. **Read-out** (`egocentric_crop`): an L x L crop of the map (same cells) centred on the agent and rotated
   with its heading, laid out as the oracle map (row 0 ahead, column 0 on the agent's left), each crop
   cell reading the map cell under its centre (zero off the map).
4. **Map encoder**: MultiON's map CNN: ReLU convolutions with kernels 4/3/2, strides 2/1/1, channels
   32/64/32, then Dense `map_features` (256).
5. **Core**: the visual vector, O_h and O_g (Dense `state_features` each, in place of MultiON's object-goal
   embedding), the previous action's embedding and the map vector into the GRU; policy and value heads.

Calling convention as `networks.ActorCritic` (time-major), with a pytree carry (`initial_carry`):

  carry   {"gru": float32 (B, H), "map": float32 (B, G, G, C)}   both zeroed where ``resets`` is set,
                                                                 before the step
  obs     dict of (T, B, ...): rgb, depth, odometry, hand, goal_state, prev_action
  resets  bool (T, B)
  ->      (carry, logits float32 (T, B, A), value float32 (T, B))

The map scan has no parameters: the features of all T x B frames are computed at once, the T map updates
and read-outs run in a `lax.scan`, and the map encoder and the GRU then run as in the flat networks. The
gradient flows through the scatter-max into every earlier frame's features that a read-out still shows.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.agents.kinds import agent_kind
from longhot_mjx.agents.layers import (
    ConvEncoder,
    Embedding,
    NetworkConfig,
    ScannedGRU,
    _dense,
    rgbd_input,
    visual_encoder,
)
from longhot_mjx.env.observations import map_points
from longhot_mjx.render.raycast import pixel_slopes
from longhot_mjx.scenes.camera import HFOV_DEG, CameraConfig

#: Heights (m) relative to the camera of the points that enter the map (MultiON's band).
HEIGHT_BAND = (-0.5, 1.0)


def map_cell_of(xy: jnp.ndarray, cells: int, cell_size: float) -> jnp.ndarray:
    """int32 (..., 2) map index (i along x, j along y) of odometry-frame points (..., 2); the start pose
    is at the map's centre: cell i covers x in [(i - G/2) s, (i - G/2 + 1) s)."""
    return jnp.floor(xy / cell_size + cells / 2).astype(jnp.int32)


def project_points(depth: jnp.ndarray, pose: jnp.ndarray, max_depth: float, hfov_deg: float = HFOV_DEG):
    """(points float32 (R, R, 2) in the odometry frame, valid bool (R, R)) of a depth image (R, R) seen
    from `pose` (x, y, yaw): pixels that hit something within (0, max_depth) in `HEIGHT_BAND`."""
    r_px, c_px = depth.shape
    u, v = pixel_slopes(CameraConfig(height_px=r_px, width_px=c_px, hfov_deg=hfov_deg, max_depth=max_depth))
    z = depth
    x_right = jnp.asarray(u)[None, :] * z
    y_up = jnp.asarray(v)[:, None] * z
    valid = (z > 0) & (z < max_depth) & (y_up > HEIGHT_BAND[0]) & (y_up < HEIGHT_BAND[1])
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    px = pose[0] + z * c + x_right * s
    py = pose[1] + z * s - x_right * c
    return jnp.stack([px, py], axis=-1), valid


def pixel_features(fmap: jnp.ndarray, size: tuple[int, int]) -> jnp.ndarray:
    """float32 (R, R', C): each pixel of an image of `size` given the features of the cell of the feature
    map (h, w, C) it lies in (nearest upsampling, cell (r h / R, c w / R'))."""
    h, w = fmap.shape[:2]
    rows = (np.arange(size[0]) * h) // size[0]
    cols = (np.arange(size[1]) * w) // size[1]
    return fmap[rows[:, None], cols[None, :]]


def project_features(
    nmap: jnp.ndarray,
    fmap: jnp.ndarray,
    depth: jnp.ndarray,
    pose: jnp.ndarray,
    cell_size: float,
    max_depth: float,
) -> jnp.ndarray:
    """The map (G, G, C) after one frame: the scatter-max of the frame's pixel features (from `fmap`,
    (h, w, C)) into the cells of its valid depth points (`depth` (R, R) at `pose`); points off the map are
    dropped."""
    g = nmap.shape[0]
    pts, valid = project_points(depth, pose, max_depth)
    ij = map_cell_of(pts, g, cell_size)
    ok = valid & jnp.all((ij >= 0) & (ij < g), axis=-1)
    ij = jnp.where(ok[..., None], ij, g)  # an index of g is out of range: mode="drop" skips it
    feats = pixel_features(fmap, depth.shape).astype(nmap.dtype)
    return nmap.at[ij[..., 0], ij[..., 1]].max(feats, mode="drop")


def egocentric_crop(nmap: jnp.ndarray, pose: jnp.ndarray, crop: int, cell_size: float) -> jnp.ndarray:
    """float32 (crop, crop, C): the map around `pose`, rotated with its heading (row 0 ahead, column 0 on
    the left), each cell the map cell under its centre; zero off the map."""
    g = nmap.shape[0]
    ij = map_cell_of(map_points(pose, crop, crop * cell_size), g, cell_size)
    inside = jnp.all((ij >= 0) & (ij < g), axis=-1)
    vals = nmap[jnp.clip(ij[..., 0], 0, g - 1), jnp.clip(ij[..., 1], 0, g - 1)]
    return jnp.where(inside[..., None], vals, 0.0)


class ProjNeuralActorCritic(nn.Module):
    """ProjNeuralMap's network (see the module docstring)."""

    kind: str
    config: NetworkConfig

    @nn.compact
    def __call__(self, carry: dict, obs: dict, resets: jnp.ndarray):
        cfg = self.config
        kind = agent_kind(self.kind)
        t, b = resets.shape
        flat = {k: v.reshape((t * b, *v.shape[2:])) for k, v in obs.items()}
        visual, fmap = visual_encoder(cfg, return_features=True)(rgbd_input(flat, cfg))
        fmap = fmap.reshape((t, b, *fmap.shape[1:]))
        depth = obs["depth"][..., 0].astype(jnp.float32)
        pose = obs["odometry"].astype(jnp.float32)
        cs, crop = cfg.neural_map_cell, cfg.neural_map_crop

        def one(nmap, f, d, p, reset):
            nmap = jnp.where(reset, jnp.zeros_like(nmap), nmap)
            nmap = project_features(nmap, f, d, p, cs, cfg.max_depth)
            return nmap, egocentric_crop(nmap, p, crop, cs)

        def step(nmap, xs):
            return jax.vmap(one)(nmap, *xs)

        nmap, views = jax.lax.scan(step, carry["map"], (fmap, depth, pose, resets))
        map_vec = ConvEncoder(
            (4, 3, 2), (2, 1, 1), (32, 64, 32), cfg.map_features, cfg.cnn_padding, cfg.compute_dtype
        )(views.reshape((t * b, *views.shape[2:])))
        prev = Embedding(kind.num_actions + 1, cfg.action_embedding, name="Embed_0")(
            flat["prev_action"].astype(jnp.int32) + 1
        )
        states = [nn.relu(_dense(cfg.state_features)(flat[k].astype(jnp.float32))) for k in kind.state_inputs]
        x = jnp.concatenate([visual, *states, prev, map_vec], axis=-1).reshape(t, b, -1)
        gru, y = ScannedGRU()(carry["gru"], (x, resets))
        logits = _dense(kind.num_actions, 0.01)(y)
        value = _dense(1, 1.0)(y)[..., 0]
        return {"gru": gru, "map": nmap}, logits, value

    def initial_carry(self, batch: int) -> dict:
        """{"gru": float32 (batch, H), "map": float32 (batch, G, G, 32)} zeros."""
        g = self.config.neural_map_cells
        return {
            "gru": jnp.zeros((batch, self.config.hidden_size), jnp.float32),
            "map": jnp.zeros((batch, g, g, 32), jnp.float32),
        }


__all__ = [
    "HEIGHT_BAND",
    "ProjNeuralActorCritic",
    "egocentric_crop",
    "map_cell_of",
    "pixel_features",
    "project_features",
    "project_points",
]

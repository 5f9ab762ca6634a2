"""Renderers of the agent's egocentric RGB-D: in-jit (JAX) and host (mujoco.Renderer), one camera model."""

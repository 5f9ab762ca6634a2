"""Test-wide settings: headless MuJoCo rendering and CPU JAX, fixed before anything imports them."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

"""longhot_mjx: the Long-HOT object-transport benchmark on MuJoCo/MJX and JAX."""

import os as _os

# Headless by design: MuJoCo renders offscreen through EGL unless the user chose another back-end.
_os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

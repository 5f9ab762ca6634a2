"""longhot_mjx: the Long-HOT object-transport benchmark on MuJoCo/MJX and JAX."""

import contextlib as _contextlib
import io as _io
import os as _os

# Headless by design: MuJoCo renders offscreen through EGL unless the user chose another back-end.
_os.environ.setdefault("MUJOCO_GL", "egl")

# mujoco-mjx prints a line for each optional back-end (Warp) it cannot import when first imported (also
# through brax); this project uses MJX's JAX back-end only, so import it once here with that output muted.
with _contextlib.redirect_stdout(_io.StringIO()):
    import mujoco.mjx as _mjx  # noqa: F401

__version__ = "0.1.0"

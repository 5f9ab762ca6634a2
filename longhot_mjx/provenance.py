"""Where a result came from: the code's commit and the machine (host-only)."""

from __future__ import annotations

import functools
import platform
import subprocess
from pathlib import Path

import longhot_mjx


@functools.lru_cache(maxsize=1)
def commit() -> str:
    """The git commit of the package's checkout (``+dirty`` with uncommitted changes), or the version.

    ``LONGHOT_COMMIT`` overrides it, for copies of the tree that carry no git metadata.
    """
    import os

    if os.environ.get("LONGHOT_COMMIT"):
        return os.environ["LONGHOT_COMMIT"]
    root = Path(longhot_mjx.__file__).resolve().parent.parent
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return f"longhot_mjx-{longhot_mjx.__version__}"
    return sha + ("+dirty" if dirty else "")


def cpu_model() -> str:
    """The CPU's model name and core count."""
    name = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import os

    return f"{name} ({os.cpu_count()} cores)"


def device() -> str:
    """The JAX device that runs the computation: GPU model, or the CPU model."""
    import jax

    d = jax.devices()[0]
    if d.platform == "cpu":
        return f"CPU: {cpu_model()}"
    return f"{d.platform.upper()}: {d.device_kind} x{jax.device_count()}"

"""Test-wide settings: headless MuJoCo rendering and CPU JAX, fixed before anything imports them, one
persistent XLA compilation cache for the whole run, and the fixtures several test modules share.

``MUJOCO_GL`` is set here, for the tests, and in ``longhot_mjx/__init__.py``, for every user of the
package: a test module may import ``mujoco`` (third-party, sorted first) before the package.

Much of the suite's time is XLA compiling, and the same env steps and PPO updates are compiled by several
tests, in both xdist workers and in the subprocesses some tests start. The first pytest process (the xdist
controller, or the only one) makes a temporary cache folder and names it in ``JAX_COMPILATION_CACHE_DIR``
before any worker starts, so every process of the run shares it; it is removed when the run ends. A cache
folder set by the caller is used and kept.
"""

import os
import shutil
import tempfile

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

_OWN_CACHE: str | None = None
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _OWN_CACHE = tempfile.mkdtemp(prefix="longhot-test-xla-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _OWN_CACHE


def pytest_unconfigure(config) -> None:
    if _OWN_CACHE is not None:
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)


@pytest.fixture(scope="session")
def tiny():
    """The tiny flat's default episode (`envkit.tiny_episode`) and its one-episode pool (built once per
    process: the pool is immutable)."""
    from envkit import tiny_episode
    from longhot_mjx.env.pool import build_pool

    ep = tiny_episode()
    return ep, build_pool([ep])

"""Training over several processes (hosts) with `jax.distributed` (host-only).

One `longhot train` process runs per host (or per GPU group); they form one JAX program whose mesh spans
every device of every process (`jax.devices()`), so `make_train` splits the worlds over all of them exactly
as over the devices of one host. Every process builds the same episode pool from the config (episode
sampling is seeded) and steps its own share of the worlds; process 0 alone writes the run folder (configs,
progress, checkpoints, summary), which must lie on a file system every process sees (for `--resume`).

With a single process every helper here is a no-op, so the same code path serves one host and many.
"""

from __future__ import annotations

import jax
import numpy as np

from longhot_mjx.errors import ConfigError


def initialize(
    coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None
) -> None:
    """Join the run's processes (`jax.distributed.initialize`); call before anything touches a device.

    With all three arguments None, JAX detects the cluster (SLURM, Open MPI, Kubernetes, Cloud TPU). On CPU
    the collectives go through gloo.
    """
    given = [coordinator is not None, num_processes is not None, process_id is not None]
    if any(given) and not all(given):
        raise ConfigError("--coordinator, --num-processes and --process-id go together (or none)")
    if num_processes is not None and not 0 <= process_id < num_processes:
        raise ConfigError(f"--process-id must be in [0, {num_processes}), got {process_id}")
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(coordinator, num_processes, process_id)
    except (RuntimeError, ValueError) as err:
        raise ConfigError(f"jax.distributed could not start: {err}") from err


def is_primary() -> bool:
    """Whether this process writes the run folder (process 0)."""
    return jax.process_index() == 0


def barrier(name: str) -> None:
    """Wait until every process reaches the barrier `name` (a no-op for one process)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def any_process(flag: bool) -> bool:
    """True on every process if `flag` is true on any (one collective; a no-op for one process)."""
    if jax.process_count() == 1:
        return flag
    from jax.experimental import multihost_utils

    return bool(np.asarray(multihost_utils.process_allgather(np.int32(flag))).any())

"""Checkpoints of the PPO policies (the flat agents and the object-nav policy; host-only), in the folder
format of `longhot_mjx.checkpoint` that every learned part shares:

  meta.json           {"format": 1, "agent": kind, "step": updates done, "env_steps": int,
                       "params_dtype": "float32" or "float16"}
  train_config.json   the full `TrainConfig` (`config.to_dict`)
  env_config.json     the full `EnvConfig` (`ObjectNavConfig` for the objectnav agent)
  params/             orbax: the network parameters
  opt_state/          orbax: the optax state (for resuming; absent from a policy-only checkpoint)

A *policy-only* checkpoint (`export_policy`, ``longhot export``) drops the optimiser state (Adam's two
moments, as many arrays again as the parameters, twice over): enough for evaluation and HTP, refused by
`load_train_state` (a run cannot resume from it). Its meta.json says ``"resumable": false``. It may store
its floating-point parameters as float16 (``"params_dtype": "float16"``, ``longhot export --dtype
float16``): half the size; `load_policy` casts them back to float32, so the network computes as before on
parameters rounded to float16's 11 significant bits (relative error <= 2**-11).

`save_checkpoint` writes everything into a temporary sibling folder and renames it into place, so a folder
that exists is complete. `load_policy` rebuilds the network from the folder alone. Every problem raises
`CheckpointError`.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.agents.kinds import AGENT_KINDS, agent_kind
from longhot_mjx.agents.networks import (
    ActorCritic,
    NetworkConfig,
    init_params,
    make_network,
)
from longhot_mjx.checkpoint import (
    FORMAT,
    is_count,
    open_checkpoint,
    read_checkpoint_json,
    restore_arrays,
    write_checkpoint,
)
from longhot_mjx.config import config_from_dict, to_dict
from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.objectnav import ObjectNavConfig
from longhot_mjx.errors import CheckpointError, LongHotError
from longhot_mjx.training.ppo import RunnerState, Trainer, make_optimizer
from longhot_mjx.training.train_config import TrainConfig

#: How a checkpoint may store its floating-point parameters (float32: as trained).
PARAMS_DTYPES = ("float32", "float16")


def save_checkpoint(
    path: str | os.PathLike,
    params: Any,
    opt_state: Any | None,
    step: int,
    train_config: TrainConfig,
    env_config: EnvConfig | ObjectNavConfig,
    params_dtype: str = "float32",
) -> Path:
    """Write a checkpoint folder at `path` (replacing one that is there); returns its path.

    `opt_state` None writes a policy-only checkpoint (no ``opt_state/``, ``"resumable": false``);
    `params_dtype` "float16" (policy-only checkpoints) stores the float32 parameters rounded to float16.
    """
    path = Path(path).absolute()
    if params_dtype not in PARAMS_DTYPES:
        raise CheckpointError(f"params_dtype must be one of {', '.join(PARAMS_DTYPES)}, got {params_dtype!r}")
    if params_dtype != "float32":
        if opt_state is not None:
            raise CheckpointError("only a policy-only checkpoint can store its parameters as float16")
        params = _to_float16(params)
    arrays = {"params": params} if opt_state is None else {"params": params, "opt_state": opt_state}
    meta = {
        "agent": train_config.agent,
        "step": int(step),
        "env_steps": int(step) * train_config.num_envs * train_config.num_steps,
        "resumable": opt_state is not None,
        "params_dtype": params_dtype,
    }
    configs = {"train_config.json": train_config, "env_config.json": env_config}
    return write_checkpoint(path, arrays, configs, meta)


@dataclasses.dataclass(frozen=True)
class CheckpointInfo:
    """What a checkpoint folder says about itself."""

    path: Path
    agent: str
    step: int
    env_steps: int
    train_config: TrainConfig
    env_config: EnvConfig | ObjectNavConfig
    resumable: bool = True
    params_dtype: str = "float32"


def read_checkpoint_info(path: str | os.PathLike, kind: str | None = None) -> CheckpointInfo:
    """Read and check the JSON side of a checkpoint (`kind`: the agent it must hold, if given)."""
    path, meta = open_checkpoint(
        path, "agent", kind, known=AGENT_KINDS, other_hint="HTP's F_O goes to --closeness"
    )
    agent = meta["agent"]
    resumable = meta.get("resumable", True)
    if not isinstance(resumable, bool):
        raise CheckpointError(f"{path}/meta.json: resumable must be true or false, got {resumable!r}")
    params_dtype = meta.get("params_dtype", "float32")
    if not isinstance(params_dtype, str) or params_dtype not in PARAMS_DTYPES:
        raise CheckpointError(
            f"{path}/meta.json: params_dtype must be one of {', '.join(PARAMS_DTYPES)}, got {params_dtype!r}"
        )
    if resumable and params_dtype != "float32":
        raise CheckpointError(f"{path}/meta.json: a resumable checkpoint stores float32 parameters")
    if "env_steps" in meta and not is_count(meta["env_steps"]):
        raise CheckpointError(
            f"{path}/meta.json: env_steps must be a non-negative integer, got {meta['env_steps']!r}"
        )
    if resumable and not (path / "opt_state").is_dir():
        raise CheckpointError(f"{path}: not a complete checkpoint, opt_state/ is missing")
    try:
        train = config_from_dict(
            TrainConfig, read_checkpoint_json(path / "train_config.json"), str(path / "train_config.json")
        )
        env_cls = agent_kind(agent).task.config_class
        env = config_from_dict(
            env_cls, read_checkpoint_json(path / "env_config.json"), str(path / "env_config.json")
        )
    except LongHotError as err:
        raise CheckpointError(f"{path}: mismatched checkpoint config ({err})") from err
    if train.agent != agent:
        raise CheckpointError(
            f"{path}: meta.json says agent {agent!r}, train_config.json says {train.agent!r}"
        )
    return CheckpointInfo(
        path, agent, meta["step"], int(meta.get("env_steps", 0)), train, env, resumable, params_dtype
    )


def _param_template(info: CheckpointInfo) -> Any:
    """Shapes and dtypes of the network's parameters as the checkpoint stores them."""
    net = info.train_config.network
    template = jax.eval_shape(
        lambda k: init_params(info.agent, net, info.env_config, k)[1], jax.random.PRNGKey(0)
    )
    return _to_float16(template) if info.params_dtype == "float16" else template


def _to_float16(tree: Any) -> Any:
    """float32 leaves (arrays or shape structs) as float16; others unchanged. Raises `CheckpointError` for
    values beyond float16's range."""

    def cast(x: Any) -> Any:
        if jnp.result_type(x) != jnp.float32:
            return x
        if isinstance(x, jax.ShapeDtypeStruct):
            return jax.ShapeDtypeStruct(x.shape, jnp.float16)
        x = np.asarray(x)
        if np.abs(x).max(initial=0.0) > np.finfo(np.float16).max:
            raise CheckpointError("a parameter exceeds float16's range; export it as float32")
        return x.astype(np.float16)

    return jax.tree.map(cast, tree)


def load_train_state(path: str | os.PathLike, kind: str | None = None) -> tuple[CheckpointInfo, Any, Any]:
    """(info, params, opt_state) of a checkpoint, for resuming a run."""
    info = read_checkpoint_info(path, kind)
    if not info.resumable:
        raise CheckpointError(
            f"{info.path}: a policy-only checkpoint (no optimiser state); a run cannot resume from it"
        )
    params_t = _param_template(info)
    params = restore_arrays(info.path / "params", params_t)
    opt_t = jax.eval_shape(make_optimizer(info.train_config).init, params_t)
    return info, params, restore_arrays(info.path / "opt_state", opt_t)


@dataclasses.dataclass(frozen=True)
class LoadedPolicy:
    """A trained flat agent: its network, parameters and configs (from `load_policy`)."""

    info: CheckpointInfo
    network: ActorCritic
    params: Any

    @property
    def network_config(self) -> NetworkConfig:
        return self.info.train_config.network

    def initial_carry(self, batch: int) -> Any:
        """The network's carry at the start of an episode (float32 (batch, hidden_size) zeros for the flat
        agents; a pytree for ProjNeuralMap)."""
        return self.network.initial_carry(batch)

    def act(
        self,
        carry: jnp.ndarray,
        obs: dict[str, jnp.ndarray],
        resets: jnp.ndarray,
        key: jax.Array,
        greedy: bool = False,
    ) -> tuple[jnp.ndarray, jnp.ndarray]:
        """Actions int32 (B,) and the next carry for observations (B, ...); `resets` bool (B,) (jittable)."""
        carry, logits, _ = _jitted_apply(self.network)(
            self.params, carry, jax.tree.map(lambda x: x[None], obs), resets[None]
        )
        if greedy:
            return jnp.argmax(logits[0], axis=-1).astype(jnp.int32), carry
        return jax.random.categorical(key, logits[0]).astype(jnp.int32), carry


@functools.lru_cache(maxsize=16)
def _jitted_apply(network: ActorCritic):
    return jax.jit(network.apply)


def load_policy(path: str | os.PathLike, kind: str | None = None) -> LoadedPolicy:
    """Rebuild the agent of the checkpoint at `path` from the folder alone (`kind`: expected agent)."""
    info = read_checkpoint_info(path, kind)
    params = restore_arrays(info.path / "params", _param_template(info))
    if info.params_dtype != "float32":
        params = jax.tree.map(lambda x: x.astype(jnp.float32) if x.dtype == jnp.float16 else x, params)
    return LoadedPolicy(info, make_network(info.agent, info.train_config.network), params)


#: What a policy-only checkpoint folder holds (the only folder `export_policy(force=True)` replaces).
EXPORT_ENTRIES = frozenset({"meta.json", "train_config.json", "env_config.json", "params"})


def is_policy_export(path: str | os.PathLike) -> bool:
    """Whether the folder `path` is a policy-only checkpoint and holds nothing else."""
    path = Path(path)
    try:
        entries = {p.name for p in path.iterdir()}
        meta = read_checkpoint_json(path / "meta.json")
    except (OSError, CheckpointError):
        return False
    return (
        entries <= EXPORT_ENTRIES
        and meta.get("format") == FORMAT
        and meta.get("agent") in AGENT_KINDS
        and meta.get("resumable") is False
    )


def check_export_target(src: Path, dst: str | os.PathLike, force: bool = False) -> Path:
    """Refuse an export to `dst` that would delete or change anything but a previous export.

    `dst` may not be, hold or lie inside the checkpoint `src`; an existing `dst` must be an empty folder,
    or with `force` a previous policy-only export (`is_policy_export`). Raises `CheckpointError`.
    """
    src, dst = Path(src).resolve(), Path(dst).resolve()
    if dst == src or dst in src.parents:
        raise CheckpointError(f"--out {dst} is or holds the checkpoint {src}; choose another folder")
    if src in dst.parents:
        raise CheckpointError(f"--out {dst} lies inside the checkpoint {src}; choose another folder")
    if dst.exists() and not dst.is_dir():
        raise CheckpointError(f"--out {dst} is a file, not a folder")
    if dst.is_dir() and any(dst.iterdir()):
        if not force:
            raise CheckpointError(
                f"--out {dst} is not empty; choose a new folder (--force replaces a previous export)"
            )
        if not is_policy_export(dst):
            raise CheckpointError(
                f"--out {dst} is not a previous policy-only export (its meta.json and files say otherwise); "
                "--force replaces only those"
            )
    return dst


def export_policy(
    src: str | os.PathLike, dst: str | os.PathLike, params_dtype: str = "float32", force: bool = False
) -> Path:
    """Write the policy-only checkpoint of checkpoint `src` to `dst` (same parameters, step and configs;
    `params_dtype` "float16" rounds the parameters to float16 for half the size).

    Refuses a `dst` that is not empty (with `force`: unless it is a previous export) and one that is,
    holds or lies inside `src` (`check_export_target`), before reading any array.
    """
    info = read_checkpoint_info(src)
    if Path(dst).absolute() == info.path:
        raise CheckpointError(f"{info.path}: export onto the checkpoint itself; choose another folder")
    check_export_target(info.path, dst, force)
    pol = load_policy(src)
    return save_checkpoint(dst, pol.params, None, info.step, info.train_config, info.env_config, params_dtype)


def save_runner(
    path: str | os.PathLike,
    runner: RunnerState,
    train_config: TrainConfig,
    env_config: EnvConfig | ObjectNavConfig,
) -> Path:
    """`save_checkpoint` of a PPO `RunnerState` (params, optimiser state, updates done)."""
    return save_checkpoint(
        path, runner.params, runner.opt_state, int(runner.update), train_config, env_config
    )


def resume_runner(
    trainer: Trainer,
    rng: jax.Array,
    path: str | os.PathLike,
    loaded: tuple[CheckpointInfo, Any, Any] | None = None,
) -> RunnerState:
    """`trainer.init(rng)` continued from a checkpoint: its params, optimiser state and update count.

    `loaded`: the checkpoint's `load_train_state` if already read. The worlds start fresh episodes (env
    states and GRU carries are not saved). Raises `CheckpointError` if the checkpoint's train config
    differs from the trainer's, naming the keys that differ.
    """
    info, params, opt_state = loaded if loaded is not None else load_train_state(path, trainer.config.agent)
    check_same_config(info, trainer.config)
    runner = trainer.init(rng)
    # Host copies go in: `place` lays them out over every device of every process (a run over several
    # processes cannot move this process's device arrays onto the others' devices).
    params, opt_state = jax.device_get((params, opt_state))
    runner = runner.replace(params=params, opt_state=opt_state, update=np.asarray(info.step, np.int32))
    return trainer.place(runner)


def check_same_config(info: CheckpointInfo, config: TrainConfig) -> None:
    """`CheckpointError` naming the differing keys if the checkpoint was trained with another config."""
    if info.train_config != config:
        a, b = _flat(to_dict(info.train_config)), _flat(to_dict(config))
        keys = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
        raise CheckpointError(f"{info.path}: trained with another config; differing keys: {', '.join(keys)}")


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out

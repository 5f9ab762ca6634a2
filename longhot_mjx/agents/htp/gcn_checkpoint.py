"""HTP-GCN checkpoints: the GCN Q-network together with the F_A encoder whose latents it was trained on
(host-only).

The GCN reads F_A's latents at every node-direction, so a GCN is only meaningful with the F_A it learned
from; its folder (the format of `longhot_mjx.checkpoint`) therefore carries that F_A too:

  meta.json                {"format": 1, "model": "gcn", "step": Q-learning updates, "param_dtype": ...,
                            "autoencoder": {"step": F_A's training steps, "source": the folder it came from}}
  gcn_config.json          the `gcn.GCNConfig`
  autoencoder_config.json  F_A's `autoencoder.AutoencoderConfig`
  train_config.json        the Q-learning run's config (optional; provenance only)
  params/                  orbax: the GCN's parameters (float16 or float32, ``param_dtype``)
  autoencoder/             orbax: F_A's parameters (same dtype)

Both are loaded as float32. A folder of another part, one without autoencoder/, or a GCN whose latent size is
not its F_A's raises `CheckpointError` in one line.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

from longhot_mjx.agents.htp.autoencoder import (
    PARAM_DTYPES,
    AutoencoderConfig,
    LoadedAutoencoder,
    cast_params,
    init_autoencoder,
)
from longhot_mjx.agents.htp.gcn import MODEL, GCNConfig, init_gcn
from longhot_mjx.checkpoint import open_checkpoint, read_checkpoint_json, restore_arrays, write_checkpoint
from longhot_mjx.config import config_from_dict
from longhot_mjx.errors import CheckpointError, LongHotError


@dataclasses.dataclass(frozen=True)
class LoadedGCN:
    """A trained HTP-GCN: its folder, GCN config, updates, float32 GCN parameters and its F_A."""

    path: Path
    config: GCNConfig
    step: int
    params: Any
    autoencoder: LoadedAutoencoder


def save_gcn(
    path: str | os.PathLike,
    params: Any,
    config: GCNConfig,
    autoencoder: LoadedAutoencoder,
    step: int = 0,
    train_config: Any = None,
    param_dtype: str = "float16",
) -> Path:
    """Write an HTP-GCN checkpoint folder at `path` (replacing one there) with `autoencoder` inside it."""
    if config.latent != autoencoder.config.latent:
        raise CheckpointError(
            f"the GCN reads {config.latent}-d latents, the F_A gives {autoencoder.config.latent}-d ones"
        )
    arrays = {
        "params": cast_params(params, param_dtype),
        "autoencoder": cast_params(autoencoder.params, param_dtype),
    }
    configs: dict[str, Any] = {"gcn_config.json": config, "autoencoder_config.json": autoencoder.config}
    if train_config is not None:
        configs["train_config.json"] = train_config
    meta = {
        "model": MODEL,
        "step": int(step),
        "param_dtype": param_dtype,
        "autoencoder": {"step": int(autoencoder.step), "source": autoencoder.path.name},
    }
    return write_checkpoint(path, arrays, configs, meta)


def _config(path: Path, name: str, cls: type) -> Any:
    file = path / name
    data = read_checkpoint_json(file)
    try:
        return config_from_dict(cls, data, str(file))
    except (LongHotError, ValueError) as err:
        raise CheckpointError(f"{path}: mismatched checkpoint config ({err})") from err


def load_gcn(path: str | os.PathLike) -> LoadedGCN:
    """Rebuild a trained HTP-GCN and its F_A from the checkpoint folder alone. Raises `CheckpointError`."""
    path, meta = open_checkpoint(
        path, "model", MODEL, other_hint="a trained agent goes to --checkpoint, F_O to --closeness"
    )
    dtype = meta.get("param_dtype")
    if dtype not in PARAM_DTYPES:
        raise CheckpointError(
            f"{path}/meta.json: param_dtype must be one of {', '.join(PARAM_DTYPES)}, got {dtype!r}"
        )
    fa_meta = meta.get("autoencoder")
    if not (path / "autoencoder").is_dir() or not isinstance(fa_meta, dict):
        raise CheckpointError(f"{path}: not a complete HTP-GCN checkpoint, its F_A (autoencoder/) is missing")
    config = _config(path, "gcn_config.json", GCNConfig)
    fa_config = _config(path, "autoencoder_config.json", AutoencoderConfig)
    if config.latent != fa_config.latent:
        raise CheckpointError(
            f"{path}: the GCN reads {config.latent}-d latents, its F_A gives {fa_config.latent}-d ones"
        )

    def template(init: Any) -> Any:
        shapes = jax.eval_shape(init, jax.random.PRNGKey(0))
        return jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, jnp.dtype(dtype)), shapes)

    params = restore_arrays(path / "params", template(lambda k: init_gcn(config, k)))
    fa = restore_arrays(path / "autoencoder", template(lambda k: init_autoencoder(fa_config, k)))
    fa_step = fa_meta.get("step", 0)
    autoencoder = LoadedAutoencoder(
        path / "autoencoder",
        fa_config,
        int(fa_step) if isinstance(fa_step, int) else 0,
        cast_params(fa, "float32"),
        dtype,
    )
    return LoadedGCN(path, config, meta["step"], cast_params(params, "float32"), autoencoder)


__all__ = ["LoadedGCN", "load_gcn", "save_gcn"]

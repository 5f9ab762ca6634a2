"""Checkpoint folders, one format for every learned part: the PPO policies (`training.checkpoint`), HTP's
object-closeness F_O (`agents.htp.closeness`) and those to come (host-only).

A checkpoint is a folder:

  meta.json     {"format": 1, KEY: NAME, "step": training steps done, ...}: KEY is ``agent`` for a PPO
                policy (NAME its `agents.kinds` kind) and ``model`` for any other learned part (NAME e.g.
                ``closeness``); each part adds its own fields after these
  *.json        the configs that rebuild the network (and, for provenance, those of its training run)
  params/       orbax: the network parameters
  ...           further orbax trees (a PPO run's ``opt_state/``)

`write_checkpoint` stages the folder as a temporary sibling and renames it into place, so a folder that
exists is complete. `open_checkpoint` makes the checks every part shares (a folder; meta.json a JSON object
of this format naming the expected part; a non-negative step; params/ present) and `restore_arrays` reads
an orbax tree checked against the shapes and dtypes of the network it is for. Nothing is unpickled: the
configs are JSON, the arrays orbax's tensorstore format. Every problem raises `CheckpointError`.

This module sits below agents and training (both read checkpoints) and knows nothing of either.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any, Literal

import jax
import jax.numpy as jnp

from longhot_mjx.config import save_config_json
from longhot_mjx.errors import CheckpointError
from longhot_mjx.files import orbax_checkpointer, read_json, save_orbax, staged_folder

#: The folder format this version writes and reads (meta.json's ``format``).
FORMAT = 1
#: Largest JSON file of a checkpoint read (its configs and meta.json are a few KB).
MAX_JSON_BYTES = 2**22

Holder = Literal["agent", "model"]
_OTHER: dict[str, Holder] = {"agent": "model", "model": "agent"}


def write_checkpoint(
    path: str | os.PathLike, arrays: Mapping[str, Any], configs: Mapping[str, Any], meta: Mapping[str, Any]
) -> Path:
    """Write a checkpoint folder at `path` (replacing one that is there); returns its absolute path.

    `arrays`: {folder name: pytree} saved with orbax (``params`` at least); `configs`: {file name: dataclass
    config} saved as JSON; `meta`: meta.json's fields after ``format`` (the holder key and ``step`` first).
    """
    path = Path(path).absolute()
    with staged_folder(path) as tmp:
        save_orbax(tmp, **arrays)
        for name, config in configs.items():
            save_config_json(config, tmp / name)
        (tmp / "meta.json").write_text(json.dumps({"format": FORMAT, **meta}, indent=2) + "\n")
    return path


def read_checkpoint_json(path: Path) -> dict[str, Any]:
    """The JSON object in a checkpoint file; `CheckpointError` if missing or corrupt."""
    if not path.is_file():
        raise CheckpointError(f"{path.parent}: not a checkpoint, {path.name} is missing")
    data = read_json(path, CheckpointError, "checkpoint file", MAX_JSON_BYTES, "corrupt checkpoint file")
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: corrupt checkpoint file (expected a JSON object)")
    return data


def is_count(v: Any) -> bool:
    """Whether `v` is a non-negative int (not a bool), as meta.json's counts must be."""
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def open_checkpoint(
    path: str | os.PathLike,
    key: Holder,
    name: str | None = None,
    known: Collection[str] | None = None,
    other_hint: str = "",
) -> tuple[Path, dict[str, Any]]:
    """(absolute path, meta.json) of the checkpoint folder at `path`, after the checks every part shares.

    `key`: meta.json's holder key this reader expects (``agent`` or ``model``); `name`: the part it must
    hold, if one; `known`: every name it could hold (None: any string). `other_hint` is added to the error
    for a checkpoint of the other holder key, saying where that one goes (e.g. "HTP's F_O goes to
    --closeness"). Raises `CheckpointError`, naming the folder and the problem.
    """
    path = Path(path).absolute()
    if not path.is_dir():
        what = "a file, not a checkpoint folder" if path.exists() else "no checkpoint folder there"
        raise CheckpointError(f"{path}: {what}")
    if not (path / "meta.json").exists() and not (path / "params").exists():
        raise CheckpointError(f"{path}: not a checkpoint folder (no meta.json, no params/)")
    meta = read_checkpoint_json(path / "meta.json")
    other = _OTHER[key]
    if key not in meta and isinstance(meta.get(other), str):
        hint = f" ({other_hint})" if other_hint else ""
        mine = "a trained agent's" if key == "agent" else f"a {name or 'model'!r} model's"
        raise CheckpointError(f"{path}: a {meta[other][:40]!r} {other} checkpoint{hint}, not {mine}")
    fmt = meta.get("format")
    if isinstance(fmt, bool) or fmt != FORMAT:
        raise CheckpointError(f"{path}: checkpoint format {fmt!r}, this version reads {FORMAT}")
    held = meta.get(key)
    if known is not None and (not isinstance(held, str) or held not in known):
        raise CheckpointError(f"{path}/meta.json: unknown {key} {held!r}; known: {', '.join(known)}")
    if name is not None and held != name:
        raise CheckpointError(f"{path}: checkpoint holds a {held!r} {key}, not {name!r}")
    if not is_count(meta.get("step")):
        raise CheckpointError(
            f"{path}/meta.json: step must be a non-negative integer, got {meta.get('step')!r}"
        )
    if not (path / "params").is_dir():
        raise CheckpointError(f"{path}: not a complete checkpoint, params/ is missing")
    return path, meta


def restore_arrays(path: Path, target: Any) -> Any:
    """The orbax pytree at `path`, checked against `target`'s structure, shapes and dtypes.

    The arrays land on this process's first device whatever devices wrote them, so a checkpoint saved on
    a GPU (or over several devices) loads on a CPU and the other way round.
    """
    device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    abstract = jax.tree.map(
        lambda x: jax.ShapeDtypeStruct(jnp.shape(x), jnp.result_type(x), sharding=device), target
    )
    ckpt = orbax_checkpointer()
    try:
        _check_stored_shapes(ckpt, path, abstract)
        restored = ckpt.restore(path, abstract)
    except CheckpointError:
        raise
    except Exception as err:  # orbax raises many kinds for unreadable or mismatched arrays
        first = next((line.strip() for line in str(err).splitlines() if line.strip()), "")
        first = first if len(first) <= 300 else first[:297] + "..."
        raise CheckpointError(
            f"{path}: corrupt or mismatched checkpoint arrays ({type(err).__name__}: {first})"
        ) from None
    finally:
        ckpt.close()  # its background threads and event loop end here, not at interpreter exit
    shapes = lambda t: jax.tree.map(lambda x: (tuple(jnp.shape(x)), str(jnp.result_type(x))), t)  # noqa: E731
    if jax.tree.structure(restored) != jax.tree.structure(target) or shapes(restored) != shapes(target):
        raise CheckpointError(f"{path}: checkpoint arrays do not match the network of its config")
    return restored


def _leaf_shapes(tree: Any) -> dict[tuple[str, ...], tuple[tuple[int, ...], str]]:
    """{path of key names: (shape, dtype)} of the array leaves of `tree` (any pytree of orbax or JAX)."""

    def name(k: Any) -> str:
        for attr in ("key", "name", "idx"):
            if hasattr(k, attr):
                return str(getattr(k, attr))
        return str(k)

    leaves = jax.tree_util.tree_leaves_with_path(tree)
    return {
        tuple(name(k) for k in p): (tuple(v.shape), str(v.dtype)) for p, v in leaves if hasattr(v, "shape")
    }


def _check_stored_shapes(ckpt: Any, path: Path, abstract: Any) -> None:
    """`CheckpointError` if an array stored at `path` has another shape or dtype than the same array of
    `abstract`, read from orbax's metadata before any array: a restore that fails part-way leaves orbax's
    other reads running, and their errors would print long after ours."""
    absl = logging.getLogger("absl")
    level = absl.level
    absl.setLevel(logging.CRITICAL)  # a damaged folder's metadata is reported by the restore, in one line
    try:
        meta = ckpt.metadata(path)
    except Exception:  # noqa: BLE001 (unreadable metadata: the restore names the problem)
        return
    finally:
        absl.setLevel(level)
    stored = _leaf_shapes(getattr(meta, "item_metadata", meta))
    for key, want in _leaf_shapes(abstract).items():
        if key in stored and stored[key] != want:
            (s_shape, s_dtype), (w_shape, w_dtype) = stored[key], want
            raise CheckpointError(
                f"{path}: corrupt or mismatched checkpoint arrays: {'.'.join(key)} is stored as "
                f"{s_dtype}{list(s_shape)}, the network of its config has {w_dtype}{list(w_shape)}"
            )


__all__ = [
    "FORMAT",
    "MAX_JSON_BYTES",
    "is_count",
    "open_checkpoint",
    "read_checkpoint_json",
    "restore_arrays",
    "write_checkpoint",
]

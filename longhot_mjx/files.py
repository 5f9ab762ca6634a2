"""Writing files and folders so that nothing half-written is left behind (host-only).

Every writer stages its output next to the destination (a hidden temporary file or folder on the same file
system) and renames it into place; on any error the temporary is removed.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write `text` to `path` atomically (temp file in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def write_json(path: str | os.PathLike, doc: Any) -> Path:
    """`doc` as indented JSON at `path`, atomically."""
    return write_text(path, json.dumps(doc, indent=1) + "\n")


def append_json_line(path: str | os.PathLike | None, row: Any) -> None:
    """Append `row` as one JSON line to `path` (created if missing; nothing if `path` is None).

    Each row is written and the file closed before the next, so a run stopped part-way leaves every
    earlier line whole.
    """
    if path is None:
        return
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        f.write(json.dumps(row) + "\n")


@contextlib.contextmanager
def staged_folder(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary sibling folder to fill; on success it replaces the folder `path` (if any)."""
    path = Path(path).absolute()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        yield tmp
        if path.exists():
            old = path.with_name(f".{path.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def orbax_checkpointer() -> Any:
    """An orbax `StandardCheckpointer` that acts for this process alone.

    In a run over several processes (`jax.distributed`) one process writes a checkpoint and each reads
    its own copy, so orbax must not wait for the others (its default is a save by all of them together).
    """
    import jax
    import orbax.checkpoint as ocp

    if jax.process_count() == 1:
        return ocp.StandardCheckpointer()
    me = jax.process_index()
    options = ocp.options.MultiprocessingOptions(primary_host=me, active_processes={me})
    return ocp.StandardCheckpointer(multiprocessing_options=options)


def save_orbax(folder: Path, **trees: Any) -> None:
    """Save each pytree of arrays in `trees` with orbax as ``folder/<name>``, without orbax's commit marker
    (it records the absolute temporary path and is not needed to restore)."""
    import jax

    ckpt = orbax_checkpointer()
    for name, tree in trees.items():
        if jax.process_count() > 1:  # replicated arrays of a multi-process run, saved by one process
            tree = jax.device_get(tree)
        ckpt.save(folder / name, tree)
    ckpt.wait_until_finished()
    ckpt.close()
    for marker in folder.glob("*/commit_success.txt"):
        marker.unlink()

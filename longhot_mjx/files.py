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


def save_orbax(folder: Path, **trees: Any) -> None:
    """Save each pytree of arrays in `trees` with orbax as ``folder/<name>``, without orbax's commit marker
    (it records the absolute temporary path and is not needed to restore)."""
    import orbax.checkpoint as ocp

    ckpt = ocp.StandardCheckpointer()
    for name, tree in trees.items():
        ckpt.save(folder / name, tree)
    ckpt.wait_until_finished()
    ckpt.close()
    for marker in folder.glob("*/commit_success.txt"):
        marker.unlink()

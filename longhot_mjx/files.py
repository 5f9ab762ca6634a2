"""Files and folders written so that nothing half-written is left behind, read with caps (host-only).

Writers stage their output next to the destination, on the same file system, as a hidden temporary named
``.NAME.PID-HOST.XXXXXXXX.tmp`` (the writing process and its machine), and rename it into place; on any error
the temporary is removed. A process killed mid-write cannot remove its own: the next writer of the same
destination on that machine removes every temporary whose process no longer runs
(`remove_stale_temporaries`), and a resumed training run removes those of its checkpoints.

Files get the mode an ordinary ``open()`` gives (0666 less the umask), folders 0777 less the umask, so
that what one user generates others may read where the umask allows it (``tempfile`` alone makes
everything private).

Readers (`read_json`) cap the file's size, reject NaN and Infinity (not JSON) and nesting too deep to parse,
each as one line naming the file. Commands check where their output goes before any work
(`check_output_folder`, `check_replaceable`), and a result computed but not written is kept in a
temporary file named in the error (`write_json_or_keep`).
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import re
import shutil
import socket
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from longhot_mjx.errors import LongHotError, OutputError

#: Hidden temporaries of the writers here: ``.NAME.PID-HOST.RANDOM.tmp`` (and an extension for writers that
#: need one, such as OpenCV's video writer).
TEMP_RE = re.compile(
    r"^\.(?P<name>.+)\.(?P<pid>\d+)-(?P<host>[A-Za-z0-9]*)\.[A-Za-z0-9_]+\.tmp(\.[A-Za-z0-9]+)?$"
)
#: Largest JSON file `read_json` reads (a metrics.json record is ~250 bytes: 10,000 episodes make ~2.5 MB).
MAX_JSON_BYTES = 256 * 2**20
#: Free space below which an output folder is refused before any work.
MIN_FREE_BYTES = 2**20


# -- modes and temporaries ----------------------------------------------------------------------


def current_umask() -> int:
    """The process's umask (read without changing it where /proc tells it)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9]", "", socket.gethostname())[:32]


def temp_prefix(name: str) -> str:
    """The start of this process's temporaries for the destination `name`."""
    return f".{name}.{os.getpid()}-{_host()}."


def temp_file(path: str | os.PathLike, extension: str = "") -> tuple[int, Path]:
    """(open descriptor, path) of a new hidden temporary beside `path`, mode 0666 less the umask
    (`extension`, e.g. ".mp4", ends its name)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=temp_prefix(path.name), suffix=".tmp" + extension)
    os.fchmod(fd, 0o666 & ~current_umask())
    return fd, Path(tmp)


def temp_folder(path: str | os.PathLike) -> Path:
    """A new hidden temporary folder beside `path`, mode 0777 less the umask."""
    path = Path(path)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=temp_prefix(path.name), suffix=".tmp"))
    tmp.chmod(0o777 & ~current_umask())
    return tmp


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def remove_stale_temporaries(
    folder: str | os.PathLike, name: str | None = None, every_process: bool = False
) -> list[Path]:
    """Remove the temporaries (`TEMP_RE`) in `folder` of processes of this machine that no longer run.

    `name`: only those of that destination. `every_process`: those of any process and machine (for a
    folder that the caller owns alone, such as the checkpoints of a run it resumes). Returns what it removed.
    """
    folder = Path(folder)
    removed: list[Path] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    host, me = _host(), os.getpid()
    for entry in entries:
        m = TEMP_RE.match(entry.name)
        if not m or (name is not None and m["name"] != name):
            continue
        pid = int(m["pid"])
        if not every_process and (m["host"] != host or pid == me or _alive(pid)):
            continue
        p = Path(entry.path)
        try:
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(p)
            else:
                p.unlink()
        except FileNotFoundError:
            continue
        removed.append(p)
    return removed


def remove_tree(path: str | os.PathLike) -> None:
    """Delete the folder `path` all at once for readers: renamed to a temporary first, then removed (a kill
    in between leaves a temporary that the next writer removes, never a half-deleted folder)."""
    path = Path(path)
    tmp = path.with_name(f"{temp_prefix(path.name)}{os.urandom(4).hex()}.tmp")
    os.replace(path, tmp)
    shutil.rmtree(tmp, ignore_errors=True)


# -- writers ------------------------------------------------------------------------------------


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` atomically (temporary beside it, flushed to disk, then renamed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path.parent, path.name)
    fd, tmp = temp_file(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write `text` (UTF-8) to `path` atomically."""
    return write_bytes(path, text.encode("utf-8"))


def find_nonfinite(doc: Any, where: str = "") -> tuple[str, float] | None:
    """(dotted key, value) of the first NaN or infinite float in a JSON-ready `doc`, or None."""
    if isinstance(doc, float):
        return None if math.isfinite(doc) else (where or "<top>", doc)
    if isinstance(doc, dict):
        items = ((f"{where}.{k}" if where else str(k), v) for k, v in doc.items())
    elif isinstance(doc, list | tuple):
        items = ((f"{where}[{i}]", v) for i, v in enumerate(doc))
    else:
        return None
    for key, value in items:
        found = find_nonfinite(value, key)
        if found:
            return found
    return None


def json_text(doc: Any) -> str:
    """`doc` as indented JSON; `OutputError` naming the key of a NaN or infinity (which JSON cannot hold)."""
    bad = find_nonfinite(doc)
    if bad:
        raise OutputError(f"{bad[0]} is {bad[1]}, which JSON cannot hold")
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"


def write_json(path: str | os.PathLike, doc: Any) -> Path:
    """`doc` as indented JSON at `path`, atomically (NaN and infinities refused, see `json_text`)."""
    try:
        text = json_text(doc)
    except OutputError as err:
        raise OutputError(f"{path}: not written, {err}") from None
    return write_text(path, text)


def write_json_or_keep(path: str | os.PathLike, doc: Any) -> Path:
    """`write_json`, but if the file system refuses, the document goes to a temporary file that the error
    names, so that a long computation is not lost to a full disk or a folder removed meanwhile."""
    try:
        return write_json(path, doc)
    except OSError as err:
        reason = err.strerror or str(err)
    try:
        fd, kept = tempfile.mkstemp(prefix=f"longhot-{Path(path).name}.", suffix=".json")
        with os.fdopen(fd, "w") as f:
            f.write(json_text(doc))
    except OSError:
        raise OutputError(f"{path}: cannot write ({reason}), and no temporary copy could be kept") from None
    raise OutputError(f"{path}: cannot write ({reason}); the results are kept in {kept}")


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
    remove_stale_temporaries(path.parent, path.name)
    tmp = temp_folder(path)
    try:
        yield tmp
        if not (path.exists() or path.is_symlink()):
            os.replace(tmp, path)
        elif not _exchange(tmp, path):  # no atomic swap here: move the old one aside first
            old = path.with_name(f"{temp_prefix(path.name)}{os.urandom(4).hex()}.tmp")
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        # After a swap `tmp` holds the old folder, removed below.
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _exchange(a: Path, b: Path) -> bool:
    """Swap the paths `a` and `b` in one step (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    done = renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange)
    return done == 0


# -- readers ------------------------------------------------------------------------------------


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def read_json(
    path: str | os.PathLike,
    error: type[LongHotError] = LongHotError,
    what: str = "JSON file",
    max_bytes: int = MAX_JSON_BYTES,
    invalid: str | None = None,
) -> Any:
    """The JSON value in `path`; every problem raises `error` with one line naming the file.

    Refuses files larger than `max_bytes`, bytes that are not UTF-8, NaN and Infinity, and nesting too
    deep for the parser (`invalid`: the words for a file that does not parse, default "not a valid WHAT").
    """
    path = Path(path)
    invalid = invalid or f"not a valid {what}"
    try:
        if path.is_dir():
            raise error(f"{path}: a folder, not a {what}")
        size = path.stat().st_size
        if size > max_bytes:
            raise error(f"{path}: {size:,} bytes, larger than a {what} may be ({max_bytes:,})")
        text = path.read_bytes().decode("utf-8")
        return json.loads(text, parse_constant=_no_constant)
    except OSError as err:
        raise error(f"{path}: cannot read {what} ({err.strerror or err})") from None
    except UnicodeDecodeError as err:
        raise error(f"{path}: {invalid} (not UTF-8 text: {err.reason} at byte {err.start})") from None
    except RecursionError:
        raise error(f"{path}: {invalid} (nested too deeply to read)") from None
    except ValueError as err:  # json.JSONDecodeError and the NaN / Infinity refusal
        raise error(f"{path}: {invalid} ({_one_line(str(err))})") from None


def _one_line(text: str) -> str:
    return " ".join(text.split())


def folder_digest(path: str | os.PathLike) -> str:
    """sha256 (hex) of the files under the folder `path`: their relative paths and bytes, in sorted order
    (a file's digest for a file)."""
    import hashlib

    path = Path(path)
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        name = "" if f == path else f.relative_to(path).as_posix()
        h.update(f"{name}\0{f.stat().st_size}\0".encode())
        with f.open("rb") as stream:
            for block in iter(lambda: stream.read(2**20), b""):
                h.update(block)
    return h.hexdigest()


# -- output checks ------------------------------------------------------------------------------


def check_output_folder(path: str | os.PathLike, flag: str = "--out") -> Path:
    """Check, before any work, that a folder can be created (or written) at `path`.

    Every existing part of the path must be a folder, the deepest existing one writable (tried by creating
    and removing a temporary file in it) and with at least `MIN_FREE_BYTES` free. Creates nothing.
    Raises `OutputError` naming `flag` and the problem.
    """
    if str(path) == "":
        raise OutputError(f"{flag} is empty; name a folder")
    path = Path(path)
    probe = path
    while not probe.exists():
        if probe.is_symlink():
            raise OutputError(f"{flag} {path}: {probe} is a broken symbolic link")
        parent = probe.parent
        if parent == probe:
            break
        probe = parent
    if not probe.is_dir():
        raise OutputError(f"{flag} {path}: {probe} is a file, not a folder")
    try:
        fd, tmp = tempfile.mkstemp(dir=probe, prefix=temp_prefix("probe"), suffix=".tmp")
        os.close(fd)
        os.unlink(tmp)
    except OSError as err:
        reason = err.strerror or str(err)
        if err.errno in (errno.EACCES, errno.EPERM):
            reason = "permission denied"
        raise OutputError(f"{flag} {path}: cannot write in {probe} ({reason})") from None
    try:
        free = shutil.disk_usage(probe).free
    except OSError:
        free = MIN_FREE_BYTES
    if free < MIN_FREE_BYTES:
        raise OutputError(f"{flag} {path}: the disk of {probe} is full ({free:,} bytes free)")
    return path


def check_replaceable(path: str | os.PathLike, kind: str, is_kind: Callable[[Path], bool]) -> Path:
    """Check that the file `path`, if it exists, may be replaced: a file that `is_kind` accepts as a
    `kind` (one this command writes); a folder or any other file there is refused (`OutputError`)."""
    path = Path(path)
    if path.is_symlink() or path.exists():
        if path.is_dir():
            raise OutputError(f"{path}: a folder is where the {kind} goes; move it or choose another --out")
        if not path.is_file():
            raise OutputError(f"{path}: not a regular file; the {kind} cannot go there")
        if not is_kind(path):
            raise OutputError(
                f"{path}: exists and is not a {kind}; refusing to overwrite it "
                "(move it or choose another --out)"
            )
    return path


def looks_like_json_object(keys: tuple[str, ...]) -> Callable[[Path], bool]:
    """A test for `check_replaceable`: the file is a JSON object holding every key of `keys`."""

    def test(path: Path) -> bool:
        try:
            doc = read_json(path)
        except LongHotError:
            return False
        return isinstance(doc, dict) and all(k in doc for k in keys)

    return test


def starts_with(magic: bytes) -> Callable[[Path], bool]:
    """A test for `check_replaceable`: the file starts with the bytes `magic`."""

    def test(path: Path) -> bool:
        try:
            with path.open("rb") as f:
                return f.read(len(magic)) == magic
        except OSError:
            return False

    return test


# -- orbax --------------------------------------------------------------------------------------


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
    try:
        for name, tree in trees.items():
            if jax.process_count() > 1:  # replicated arrays of a multi-process run, saved by one process
                tree = jax.device_get(tree)
            ckpt.save(folder / name, tree)
        ckpt.wait_until_finished()
    finally:
        ckpt.close()
    for marker in folder.glob("*/commit_success.txt"):
        marker.unlink()

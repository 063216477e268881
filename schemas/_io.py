"""Atomic writes and content hashes: the two file primitives every artifact write uses."""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

__all__ = ["atomic_write", "sha256_file", "fsync_dir", "sync_files"]

_CHUNK = 1 << 20


def fsync_dir(folder: Path) -> None:
    """Make a rename inside ``folder`` durable (no-op where directories cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb", *,
                 durable: bool = True) -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success fsync and rename it over ``path``.

    If the body raises, the temporary file is removed and any previous ``path`` is left intact,
    so a reader never sees a half-written artifact. ``durable=False`` skips the fsyncs (for
    scratch files whose loss only costs recomputation): the rename is still atomic.

    Examples
    --------
    >>> with atomic_write("/tmp/x.txt", "w") as f:  # doctest: +SKIP
    ...     f.write("hello")
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_write supports modes 'wb' and 'w', not {mode!r}")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as fh:
            yield fh
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    if durable:
        fsync_dir(target.parent)


def sync_files(paths) -> None:
    """Make files written with ``atomic_write(..., durable=False)`` durable: fsync each, then
    each folder (the renames), all at once, so that one journal commit can serve many (a
    stage writes several outputs, ~4 ms a commit here).

    What a crash before this loses is only what was not yet recorded as done: callers sync
    before they write the record that vouches for the files.
    """
    from concurrent.futures import ThreadPoolExecutor

    files = sorted({str(p) for p in paths})
    if not files:
        return
    folders = sorted({os.path.dirname(f) for f in files})
    with ThreadPoolExecutor(max_workers=min(8, len(files))) as pool:
        list(pool.map(_fsync_file, files))
        list(pool.map(fsync_dir, folders))


def _fsync_file(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def sha256_file(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()

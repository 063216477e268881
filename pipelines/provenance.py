"""Provenance records: what made a stage's outputs (DESIGN.md, "Provenance and audits").

Like DVC's lock file: every input and output with its hash and size, every parameter's value,
sorted, written only by the runner, beside the outputs as ``<night>/<stage>/_provenance.json``.
"""

from __future__ import annotations

import functools
import importlib.metadata
import json
import os
import platform
import socket
import subprocess
from pathlib import Path
from typing import Any

from schemas import atomic_write, sha256_file

__all__ = ["FileRecord", "file_record", "git_state", "package_versions", "read_record",
           "write_record", "RECORD_FORMAT"]

RECORD_FORMAT = 1
_PACKAGES = ("numpy", "pandas", "pyarrow", "opencv-python-headless", "scipy", "dask",
             "distributed", "astropy", "sgp4", "pyserial")

FileRecord = dict[str, Any]


_HASHES: dict[tuple, str] = {}


def content_hash(path: Path) -> str:
    """sha256 of a file, remembered for this process by (path, inode, size, mtime).

    A night's stages all hash the same raw frames; the file's identity and time change with
    any rewrite (atomic writes replace the inode), so a remembered hash is never stale.
    """
    st = os.stat(path)
    key = (str(Path(path).resolve()), st.st_ino, st.st_size, st.st_mtime_ns)
    digest = _HASHES.get(key)
    if digest is None:
        digest = _HASHES[key] = sha256_file(path)
    return digest


def file_record(archive_root: Path, artifact: str, data_id: dict[str, str],
                path: Path) -> FileRecord:
    """One file: artifact type, data id, path relative to the root, sha256, size."""
    return {"artifact": artifact, "data_id": dict(sorted(data_id.items())),
            "path": Path(path).resolve().relative_to(archive_root.resolve()).as_posix(),
            "sha256": content_hash(path), "size": Path(path).stat().st_size}


@functools.cache
def git_state() -> dict[str, Any]:
    """The commit of the code that runs, and whether its tree had uncommitted changes."""
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], check=True,
                                capture_output=True, text=True, timeout=10).stdout.strip()
        status = subprocess.run(["git", "-C", str(here), "status", "--porcelain",
                                 "--untracked-files=no"], check=True, capture_output=True,
                                text=True, timeout=10).stdout
        return {"commit": commit, "dirty": bool(status.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


@functools.cache
def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "absent"
    try:
        out["skyrange"] = importlib.metadata.version("skyrange")
    except importlib.metadata.PackageNotFoundError:
        out["skyrange"] = "not installed"
    return out


def host() -> str:
    return socket.gethostname()


def read_record(path: Path) -> dict[str, Any] | None:
    """The record at ``path``, or None if absent or unreadable (then the stage re-runs)."""
    try:
        with open(path, encoding="utf-8") as fh:
            record = json.load(fh)
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    return record if isinstance(record, dict) and record.get("format") == RECORD_FORMAT else None


def write_record(path: Path, record: dict[str, Any]) -> None:
    with atomic_write(path, "w") as fh:
        json.dump(record, fh, indent=2, sort_keys=True, default=str)
        fh.write("\n")

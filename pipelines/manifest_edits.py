"""Recorded changes to a night's manifest: a command changes night.toml only through here.

:func:`edit_manifest` compares the new manifest with the one on disk key by key (TOML keys as
dotted paths, stations and regions by id: ``stations.marisel.camera.focal_px``), and when
anything differs writes night.toml atomically and appends one row per changed key to the
night's ``manifest_changes`` table: the change's number, time and command, the old and new
value (as TOML writes them), and the output the new values came from with its sha256. The
stages see night.toml as an input: the next run redoes what depends on it.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
import tomli_w

from schemas import Archive, NightManifest, read_table, sha256_file, write_manifest, write_table
from schemas.manifest import parse_manifest

from .locks import night_lock

__all__ = ["ManifestChange", "manifest_changes", "edit_manifest"]


@dataclass(frozen=True)
class ManifestChange:
    """One key of night.toml changed: its dotted path, station, old and new TOML value (None:
    the key was absent, or is removed)."""

    key: str
    station: str | None
    old: str | None
    new: str | None


def _flatten(value: Any, prefix: str, out: dict[str, Any]) -> dict[str, Any]:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(v, f"{prefix}.{k}" if prefix else k, out)
    elif isinstance(value, list) and all(isinstance(v, dict) and "id" in v for v in value):
        for v in value:
            _flatten(v, f"{prefix}.{v['id']}", out)
    elif isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
        for k, v in enumerate(value):
            _flatten(v, f"{prefix}[{k}]", out)
    else:
        out[prefix] = value
    return out


def _toml(value: Any) -> str:
    """A value as TOML writes it (``39919.9``, ``true``, ``"text"``)."""
    return tomli_w.dumps({"v": value}).removeprefix("v = ").rstrip("\n")


def manifest_changes(old: NightManifest, new: NightManifest) -> list[ManifestChange]:
    """Every key whose value differs between two manifests, sorted by key."""
    a = _flatten(old.to_dict(), "", {})
    b = _flatten(new.to_dict(), "", {})
    out = []
    for key in sorted(set(a) | set(b)):
        if key in a and key in b and a[key] == b[key] and type(a[key]) is type(b[key]):
            continue
        station = key.split(".")[1] if key.startswith("stations.") else None
        out.append(ManifestChange(key, station, _toml(a[key]) if key in a else None,
                                  _toml(b[key]) if key in b else None))
    return out


def edit_manifest(archive: Archive, night: str, new: NightManifest, *, command: str,
                  source: Path | None = None,
                  now_utc: _dt.datetime | None = None) -> tuple[list[ManifestChange], int | None]:
    """Write ``new`` as the night's night.toml and record what changed, holding the night's
    writer lock.

    Returns the changes and the change number they were recorded under (None, with no
    change: nothing is written). ``source``: the file the new values came from (recorded with
    its sha256). The new manifest is validated before anything is written, and the record is
    written before night.toml, so that night.toml never holds a change the table lacks.

    Raises
    ------
    ManifestError
        ``new`` is not a valid manifest (nothing is written).
    NightLocked
        Another writer holds the night.
    """
    path = archive.path("night_manifest", night=night)
    with night_lock(archive, night, "manifest edit"):
        changes = manifest_changes(archive.manifest(night), new)
        if not changes:
            return [], None
        parse_manifest(new.to_dict(), path)
        log_path = archive.path("manifest_changes", night=night)
        old = read_table("manifest_changes", log_path).to_pandas() if log_path.exists() else None
        seq = 0 if old is None or old.empty else int(old.change_seq.max()) + 1
        now = pd.Timestamp(now_utc or _dt.datetime.now(_dt.UTC))
        rel = sha = None
        if source is not None:
            rel, sha = archive.relative(source), sha256_file(source)
        rows = pd.DataFrame([{"change_seq": seq, "changed_utc": now, "command": command,
                              "key": c.key, "station": c.station, "old_value": c.old,
                              "new_value": c.new, "source": rel, "source_sha256": sha}
                             for c in changes])
        rows["changed_utc"] = pd.to_datetime(rows["changed_utc"], utc=True)
        write_table("manifest_changes", rows if old is None
                    else pd.concat([old, rows], ignore_index=True), log_path)
        write_manifest(path, new)
    return changes, seq

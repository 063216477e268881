"""Putting a plan into a night: its regions and schedule into night.toml, its windows, sky
chart and record beside it (``<night>/plan/``), and a list of what changed, in words.

night.toml is rewritten atomically (:func:`schemas.write_manifest`, validated first) and last,
after the plan's files, so a night is never left with a schedule whose plan is missing. A
night that already holds frames is never re-planned: its frames' regions come from its
schedule.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
from pathlib import Path

from schemas import Archive, ContractError, NightManifest, write_artifact, write_manifest

__all__ = ["apply_plan", "describe_changes"]


def describe_changes(old: NightManifest | None, new: NightManifest) -> list[str]:
    """What the new manifest changes, one line a change."""
    if old is None:
        return [f"new night {new.night}: stations {', '.join(s.id for s in new.stations)}, "
                f"{len(new.regions)} regions, {len(new.schedule)} schedule entries"]
    out = []
    before, after = {r.id: r for r in old.regions}, {r.id: r for r in new.regions}
    gone = sorted(set(before) - set(after))
    added = sorted(set(after) - set(before))
    moved = sorted(r for r in set(before) & set(after) if before[r] != after[r])
    if gone:
        out.append(f"regions removed: {', '.join(gone)}")
    if added:
        out.append(f"regions added: {', '.join(added)}")
    if moved:
        out.append(f"regions changed: {', '.join(moved)}")
    if old.schedule != new.schedule:
        span = (f" ({new.schedule[0].start_utc} to {new.schedule[-1].end_utc})"
                if new.schedule else "")
        out.append(f"schedule: {len(old.schedule)} entries replaced by "
                   f"{len(new.schedule)}{span}")
    if old.tle_file != new.tle_file:
        out.append(f"tle_file: {old.tle_file!r} -> {new.tle_file!r}")
    return out or ["nothing: night.toml already holds this plan"]


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def apply_plan(archive: Archive, night: str, old: NightManifest | None, new: NightManifest,
               *, tle_path: Path, windows, chart_png: bytes, record: dict,
               force: bool = False) -> list[str]:
    """Write the plan into ``night`` (see the module docstring); returns the changes.

    The element-set file becomes the night's ``tle.txt`` when the night has none (the
    predict stage reads it); a night's own element sets are never overwritten.
    """
    if old is not None and archive.find("raw_frame", night=night) and not force:
        raise ContractError(f"night {night} already holds frames, whose regions come from its "
                            "schedule: plan a night before capturing it (--force re-plans "
                            "anyway)")
    night_dir = archive.night_dir(night)
    night_dir.mkdir(parents=True, exist_ok=True)
    tle_dest = archive.path("tle", night=night)
    changes = []
    if not tle_dest.exists():
        shutil.copyfile(tle_path, tle_dest)
        changes.append(f"element sets: {tle_path} copied to {tle_dest.name}")
        new = dataclasses.replace(new, tle_file=tle_dest.name)
    elif old is not None and old.tle_file is None:
        new = dataclasses.replace(new, tle_file=tle_dest.name)
    changes = describe_changes(old, new) + changes
    record = dict(record, tle_sha256=_sha256(tle_path), changes=changes)
    write_artifact("plan_windows", windows, archive.path("plan_windows", night=night))
    write_artifact("plan_chart", chart_png, archive.path("plan_chart", night=night, ext="png"))
    write_artifact("plan_record", json.dumps(record, indent=2, sort_keys=True) + "\n",
                   archive.path("plan_record", night=night))
    write_manifest(archive.path("night_manifest", night=night), new)
    return changes

"""The files of a merge: finding the source night's own files (no link followed), what each
is, verified copies, and the capture logs (extended, never overwritten)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from schemas import Archive, NightManifest, atomic_write, read_table, sha256_file

from .report import NOT_FOLLOWED, MergeReport

__all__ = ["copy_verified", "classify", "night_files", "merge_capture_log", "check_captured"]


def copy_verified(src: Path, dest: Path, digest: str) -> str | None:
    """Copy atomically; None if the written file hashes to ``digest``, else the problem (and
    the bad copy is removed)."""
    with open(src, "rb") as fin, atomic_write(dest, "wb") as fout:
        shutil.copyfileobj(fin, fout, 1 << 20)
    got = sha256_file(dest)
    if got != digest:
        dest.unlink()
        return f"the copy hashes to {got[:12]}, the source to {digest[:12]}: removed"
    shutil.copystat(src, dest)
    return None


def classify(rel: str, manifest: NightManifest) -> str:
    """What a file of the source night is: manifest, capture_log, frame, original, data, or
    skip (stage outputs, logs, temporary files)."""
    parts = rel.split("/")
    if any(p.startswith(".") for p in parts):
        return "temporary"
    if rel == "night.toml":
        return "manifest"
    if parts[0] == "raw" and len(parts) == 3:
        if parts[2] == "capture.parquet":
            return "capture_log"
        if parts[2].endswith(".fits"):
            return "frame"
    if parts[0] == "raw" and len(parts) == 4 and parts[2] == "original":
        return "original"
    named = {f for f in (manifest.tle_file, manifest.catalog_file) if f}
    if rel in named or parts[0] == "catalog_cache" or (
            len(parts) == 1 and rel not in ("merge_log.parquet", "manifest_changes.parquet",
                                            "run.log")):
        return "data"
    return "skip"


def night_files(src_dir: Path, report: MergeReport) -> list[Path]:
    """The regular files of the source night, found without following any symbolic link;
    links and other non-regular files are added to ``report`` as skipped."""
    files = []
    for top, dirs, names in os.walk(src_dir, followlinks=False):
        top_path = Path(top)
        for name in sorted(dirs + names):
            p = top_path / name
            rel = p.relative_to(src_dir).as_posix()
            if p.is_symlink():
                try:
                    target = os.readlink(p)
                except OSError:
                    target = "?"
                report.add(rel, "skipped",
                           detail=f"{NOT_FOLLOWED}: a symbolic link (to {target}); merge copies "
                                  "only the night's own files")
            elif name in names and not p.is_file():
                report.add(rel, "skipped", detail=f"{NOT_FOLLOWED}: not a regular file")
            elif name in names:
                files.append(p)
        dirs[:] = [d for d in dirs if not (top_path / d).is_symlink()]
    return sorted(files)

def merge_capture_log(p: Path, target: Path, rel: str, station: str, report: MergeReport,
                       dry_run: bool) -> None:
    digest = sha256_file(p)
    if target.exists() and sha256_file(target) != digest:
        old = read_table("capture_log", target).to_pandas().astype(object)
        new = read_table("capture_log", p).to_pandas().astype(object)
        if len(old) < len(new) and new.iloc[:len(old)].reset_index(drop=True).equals(old):
            if not dry_run:
                problem = copy_verified(p, target, digest)
                if problem:
                    report.add(rel, "invalid", station=station, sha256=digest, detail=problem)
                    return
            report.add(rel, "extended", station=station, sha256=digest,
                       detail=f"{len(new) - len(old)} events after the {len(old)} already here")
            return
        report.add(rel, "conflict", station=station, sha256=digest,
                   detail=f"{target} holds another capture log of {station}: not overwritten")
        return
    if target.exists():
        report.add(rel, "identical", station=station, sha256=digest)
        return
    if dry_run:
        report.add(rel, "copied", station=station, sha256=digest)
        return
    problem = copy_verified(p, target, digest)
    report.add(rel, "invalid" if problem else "copied", station=station, sha256=digest,
               detail=problem)


def check_captured(log_path: Path, files: set[Path], src: Archive, night: str, station: str,
                    report: MergeReport) -> None:
    rows = read_table("capture_log", log_path).to_pandas()
    for fid in rows.loc[rows.event == "captured", "frame_id"]:
        if src.path("raw_frame", night=night, station=station, frame=fid) not in files:
            report.add(f"raw/{station}/{fid}.fits", "missing", station=station,
                       detail="the capture log records it captured, the source lacks it")


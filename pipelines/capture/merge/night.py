"""A merge of one night: every file of the source verified and copied (or listed), in an order
that leaves the destination night complete only once everything it lists is there, then the
manifests combined and the merge's rows appended to the night's ``merge_log``."""

from __future__ import annotations

import datetime as _dt
import os
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from schemas import (
    Archive,
    ContractError,
    NightManifest,
    read_raw_header,
    read_table,
    sha256_file,
    write_table,
)

from .files import check_captured, classify, copy_verified, merge_capture_log, night_files
from .manifests import merge_manifest
from .report import MergeReport

__all__ = ["merge_night"]

# frames and originals first, then logs and data, the manifest last: a night becomes
# complete in dest only once everything it lists is there
_ORDER = {"frame": 0, "original": 1, "capture_log": 2, "data": 3, "skip": 4,
          "temporary": 4, "manifest": 5}


def merge_night(src: Archive, dest: Archive, night: str, *, dry_run: bool = False,
                now_utc: _dt.datetime | None = None) -> MergeReport:
    """Merge ``night`` of archive ``src`` (one station's laptop) into ``dest``.

    Holds ``dest``'s writer lock for the night unless ``dry_run``; raises
    :class:`pipelines.locks.NightLocked` (one line naming the holder) if another writer has it.
    """
    src_dir, dest_dir = src.night_dir(night), dest.night_dir(night)
    if src_dir.resolve() == dest_dir.resolve():
        raise ContractError(f"{src_dir}: the source and the destination are the same night")
    manifest = src.manifest(night)  # the source must be a night
    if dry_run:
        return _merge(src, dest, night, manifest, dry_run, now_utc)
    from pipelines.locks import night_lock

    with night_lock(dest, night, "merge"):
        return _merge(src, dest, night, manifest, dry_run, now_utc)



@dataclass
class _NightMerge:
    """The copying of one merge: into ``dest_dir``, rows into ``report``; ``headers`` are the
    source's raw frames by (station, frame id), which its originals are checked against."""

    dest_dir: Path
    report: MergeReport
    dry_run: bool
    headers: dict[tuple[str, str], Path]

    def put(self, p: Path, rel: str, station: str | None, verified: str | None = None) -> None:
        """Copy ``p`` to ``rel`` unless a file is there (identical, or a conflict)."""
        report = self.report
        digest = sha256_file(p)
        target = self.dest_dir / rel
        if target.exists():
            if sha256_file(target) == digest:
                report.add(rel, "identical", station=station, sha256=digest)
            else:
                report.add(rel, "conflict", station=station, sha256=digest,
                           detail=f"{target} exists with other content: not overwritten")
            return
        if self.dry_run:
            report.add(rel, "copied", station=station, sha256=digest, detail=verified)
            return
        problem = copy_verified(p, target, digest)
        report.add(rel, "invalid" if problem else "copied", station=station, sha256=digest,
                   detail=problem or verified)

    def frame(self, p: Path, rel: str, station: str | None) -> None:
        """A raw frame: copied if it reads as the contract with its path's STATION, FRAMEID."""
        try:
            h = read_raw_header(p)
        except (ContractError, OSError) as exc:
            self.report.add(rel, "invalid", station=station, detail=f"not a raw frame: {exc}")
            return
        if h.station != station or h.frame_id != p.stem:
            self.report.add(rel, "invalid", station=station,
                            detail=f"header says station {h.station!r}, frame {h.frame_id!r}")
            return
        self.put(p, rel, station, "raw frame contract verified")

    def original(self, p: Path, rel: str, station: str | None) -> None:
        """A camera's original: copied if it has the sha256 its frame recorded (ORIGSHA)."""
        frame, _, ext = p.name.rpartition(".")
        want, why = self.origsha(station, frame, ext)
        if why:
            self.report.add(rel, "invalid", station=station, detail=why)
            return
        if want is not None and sha256_file(p) != want:
            self.report.add(rel, "invalid", station=station, sha256=sha256_file(p),
                            detail=f"sha256 differs from the ORIGSHA {want[:12]} its frame "
                                   "recorded: not copied")
            return
        self.put(p, rel, station, "sha256 = the frame's ORIGSHA" if want else None)

    def origsha(self, station: str, frame: str, ext: str) -> tuple[str | None, str | None]:
        """The ORIGSHA frame ``frame`` recorded for its original ``.ext`` (None: its twin, a
        RAW beside the JPEG, has no recorded hash), or the problem."""
        from astropy.io import fits

        frame_path = self.headers.get((station, frame))
        if frame_path is None:
            return None, f"no raw frame {frame} beside it"
        with fits.open(frame_path) as hdul:
            h = hdul[-1].header if len(hdul) > 1 else hdul[0].header
            name, sha = h.get("ORIGFILE"), h.get("ORIGSHA")
        if not name or not sha or Path(str(name)).suffix.lower().lstrip(".") != ext:
            return None, None  # its twin (a RAW beside the JPEG): no recorded hash
        return str(sha), None


def _merge(src: Archive, dest: Archive, night: str, manifest: NightManifest, dry_run: bool,
           now_utc: _dt.datetime | None) -> MergeReport:
    src_dir, dest_dir = src.night_dir(night), dest.night_dir(night)
    report = MergeReport(night, str(src.root), str(dest.root), dry_run=dry_run)
    files = night_files(src_dir, report)
    kinds = {p: classify(p.relative_to(src_dir).as_posix(), manifest) for p in files}
    headers = {(p.parent.name, p.stem): p for p in files if kinds[p] == "frame"}
    job = _NightMerge(dest_dir, report, dry_run, headers)
    manifest_file = None
    for p in sorted(files, key=lambda q: (_ORDER[kinds[q]], q.as_posix())):
        rel = p.relative_to(src_dir).as_posix()
        kind = kinds[p]
        station = rel.split("/")[1] if rel.startswith("raw/") and rel.count("/") >= 2 else None
        if kind == "manifest":
            manifest_file = p
        elif kind in ("skip", "temporary"):
            report.add(rel, "skipped", station=station,
                       detail="a temporary file" if kind == "temporary" else
                       "not night data (stage outputs are re-made by `skyrange run`)")
        elif kind == "frame":
            job.frame(p, rel, station)
        elif kind == "original":
            job.original(p, rel, station)
        elif kind == "capture_log":
            merge_capture_log(p, dest_dir / rel, rel, station, report, dry_run)
            check_captured(p, set(files), src, night, station, report)
        else:
            job.put(p, rel, station)
    if manifest_file is not None:
        merge_manifest(manifest, dest, night, report, dry_run)
    if not dry_run:
        _append_log(dest, night, report, now_utc)
    return report


def _append_log(dest: Archive, night: str, report: MergeReport,
                now_utc: _dt.datetime | None) -> None:
    path = dest.path("merge_log", night=night)
    old = read_table("merge_log", path).to_pandas() if path.exists() else None
    seq = 0 if old is None or old.empty else int(old.merge_seq.max()) + 1
    now = now_utc or _dt.datetime.now(_dt.UTC)
    rows = pd.DataFrame([{"merge_seq": seq, "merged_utc": pd.Timestamp(now),
                          "source": os.path.abspath(report.source), "path": e.path,
                          "station": e.station, "sha256": e.sha256, "status": e.status,
                          "detail": e.detail} for e in report.entries],
                        columns=["merge_seq", "merged_utc", "source", "path", "station",
                                 "sha256", "status", "detail"])
    rows["merged_utc"] = pd.to_datetime(rows["merged_utc"], utc=True)
    table = rows if old is None else pd.concat([old, rows], ignore_index=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_table("merge_log", table, path)

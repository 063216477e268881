"""Merging a station's archive into the night (each laptop captures its own).

``merge_night(src, dest, night)`` copies the night data of ``src`` into ``dest``: the raw frames,
the cameras' originals, the capture logs (kept per station, as captured), the night's element
sets and star catalog and cached catalog answers; the two manifests are combined (the stations
of both, the regions and the schedule of both). Every file is verified before it counts:

* a raw frame must read as the raw frame contract, with the STATION and FRAMEID of its path;
* an original must have the sha256 its frame recorded (ORIGSHA);
* every copy is hashed again after it is written and must match the source's sha256;
* every frame the station's capture log says was captured must be there.

A file already in ``dest`` with the same bytes is ``identical``; with other bytes it is a
``conflict`` and is never overwritten (the one exception: a capture log whose rows in ``dest``
are the first rows of the source's, i.e. the station captured on after an earlier merge, is
``extended``: nothing it held is lost). Stage outputs of the source are ``skipped``: `skyrange
run` makes them for the merged night. Each merge appends its rows to the night's
``merge_log`` and returns a :class:`MergeReport`.

Symbolic links in the source night are never followed, wherever they point (a station's
archive is data, and a link to ``/etc/passwd`` must not be copied in): each is ``skipped`` and
listed, as is anything that is not a regular file. A merge is *partial* by design when some
files fail (conflict, invalid, missing): every file that verifies is copied (atomically; nothing
in ``dest`` is overwritten), the others are listed, and the output says the merge is partial;
once they are resolved, merging again copies the rest (what is already there is
``identical``) and completes it. Merges take the destination night's writer lock
(:func:`pipelines.locks.night_lock`).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from schemas import (
    Archive,
    ContractError,
    NightManifest,
    atomic_write,
    read_raw_header,
    read_table,
    sha256_file,
    write_manifest,
    write_table,
)

__all__ = ["MergeEntry", "MergeReport", "merge_night", "combine_manifests"]

#: Statuses that make a merge fail (exit status 1 of ``skyrange merge``).
BAD = ("conflict", "invalid", "missing")
_NOT_FOLLOWED = "not followed"  # how the detail of a skipped link begins


@dataclass
class MergeEntry:
    path: str  # relative to the night folder
    status: str  # copied, identical, extended, conflict, invalid, missing, skipped, combined
    station: str | None = None
    sha256: str | None = None
    detail: str | None = None


@dataclass
class MergeReport:
    night: str
    source: str
    dest: str
    entries: list[MergeEntry] = field(default_factory=list)
    stations: tuple[str, ...] = ()
    dry_run: bool = False

    def add(self, path: str, status: str, **kw) -> MergeEntry:
        e = MergeEntry(path, status, **kw)
        self.entries.append(e)
        return e

    def count(self, status: str) -> int:
        return sum(e.status == status for e in self.entries)

    @property
    def ok(self) -> bool:
        return not any(e.status in BAD for e in self.entries)

    def frames(self, status: str = "copied") -> int:
        return sum(e.status == status and e.path.endswith(".fits") and "/original/" not in e.path
                   and e.path.startswith("raw/") for e in self.entries)

    @property
    def links(self) -> list[MergeEntry]:
        """The symbolic links (and other non-regular files) of the source, not followed."""
        return [e for e in self.entries if e.status == "skipped" and e.detail
                and e.detail.startswith(_NOT_FOLLOWED)]

    def lines(self) -> list[str]:
        counts = {s: self.count(s) for s in ("copied", "identical", "extended", "combined",
                                             "skipped", "conflict", "invalid", "missing")}
        verb = "would merge" if self.dry_run else ("merged" if self.ok else "partly merged")
        head = (f"{verb} night {self.night} from {self.source} into {self.dest}: "
                f"{self.frames()} new frames; "
                + ", ".join(f"{v} {k}" for k, v in counts.items() if v))
        out = [head, f"stations of the night: {', '.join(self.stations) or '-'}"]
        links = self.links
        for e in self.entries:
            if e.status in BAD or e.status in ("extended", "combined") or e in links:
                out.append(f"  {e.status.upper() if e.status in BAD else e.status}: {e.path}"
                           + (f": {e.detail}" if e.detail else ""))
        if not self.ok:
            done = self.count("copied") + self.count("extended") + self.count("combined")
            bad = sum(self.count(s) for s in BAD)
            would = "would be" if self.dry_run else "were"
            out.append(f"PARTIAL merge: {done} files {would} copied, {bad} not (listed above); "
                       "nothing was overwritten. Resolve those files (they differ or do not "
                       "verify) and merge again: the rerun copies the rest and completes it")
        return out


# ------------------------------------------------------------------------------------------
# Manifests
# ------------------------------------------------------------------------------------------

def _union_by_id(kind: str, mine: tuple, theirs: tuple, problems: list[str]) -> list:
    """``mine`` plus the entries of ``theirs`` with new ids; an id with other values keeps
    ``mine`` and is reported in ``problems``."""
    out = list(mine)
    for item in theirs:
        have = next((x for x in out if x.id == item.id), None)
        if have is None:
            out.append(item)
        elif have != item:
            problems.append(f"{kind} {item.id} differs between the manifests (kept this "
                            f"archive's): {have} / {item}")
    return out


def combine_manifests(dest: NightManifest, src: NightManifest) -> tuple[NightManifest, list[str]]:
    """``dest`` with the stations, regions and schedule entries of ``src`` it lacks; the
    problems (the same id with other values), where ``dest``'s values are kept."""
    problems = []
    if dest.night != src.night:
        raise ContractError(f"cannot merge night {src.night!r} into night {dest.night!r}")
    stations = _union_by_id("station", dest.stations, src.stations, problems)
    sides = [s.side for s in stations if s.side]
    if len(sides) != len(set(sides)):
        problems.append(f"two stations claim the same side: "
                        f"{', '.join(f'{s.id}={s.side}' for s in stations)}")
    regions = _union_by_id("region", dest.regions, src.regions, problems)
    schedule = list(dest.schedule) + [e for e in src.schedule if e not in dest.schedule]
    files = {}
    for key in ("tle_file", "catalog_file"):
        a, b = getattr(dest, key), getattr(src, key)
        if a and b and a != b:
            problems.append(f"{key} is {a!r} here and {b!r} in the source (kept {a!r})")
        files[key] = a or b
    out = dataclasses.replace(dest, stations=tuple(stations), regions=tuple(regions),
                              schedule=tuple(sorted(schedule, key=lambda e: e.start_utc)),
                              **files)
    return out, problems


# ------------------------------------------------------------------------------------------
# Files
# ------------------------------------------------------------------------------------------

def _copy_verified(src: Path, dest: Path, digest: str) -> str | None:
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


def _classify(rel: str, manifest: NightManifest) -> str:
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


def _night_files(src_dir: Path, report: MergeReport) -> list[Path]:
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
                           detail=f"{_NOT_FOLLOWED}: a symbolic link (to {target}); merge copies "
                                  "only the night's own files")
            elif name in names and not p.is_file():
                report.add(rel, "skipped", detail=f"{_NOT_FOLLOWED}: not a regular file")
            elif name in names:
                files.append(p)
        dirs[:] = [d for d in dirs if not (top_path / d).is_symlink()]
    return sorted(files)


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


def _merge(src: Archive, dest: Archive, night: str, manifest: NightManifest, dry_run: bool,
           now_utc: _dt.datetime | None) -> MergeReport:
    src_dir, dest_dir = src.night_dir(night), dest.night_dir(night)
    report = MergeReport(night, str(src.root), str(dest.root), dry_run=dry_run)
    files = _night_files(src_dir, report)
    kinds = {p: _classify(p.relative_to(src_dir).as_posix(), manifest) for p in files}

    headers = {}  # (station, frame) -> raw header extras (ORIGFILE, ORIGSHA)
    for p in files:
        if kinds[p] == "frame":
            headers[(p.parent.name, p.stem)] = p

    def origsha(station: str, frame: str, ext: str) -> tuple[str | None, str | None]:
        from astropy.io import fits

        frame_path = headers.get((station, frame))
        if frame_path is None:
            return None, f"no raw frame {frame} beside it"
        with fits.open(frame_path) as hdul:
            h = hdul[-1].header if len(hdul) > 1 else hdul[0].header
            name, sha = h.get("ORIGFILE"), h.get("ORIGSHA")
        if not name or not sha or Path(str(name)).suffix.lower().lstrip(".") != ext:
            return None, None  # its twin (a RAW beside the JPEG): no recorded hash
        return str(sha), None

    def put(p: Path, rel: str, station: str | None, verified: str | None = None) -> None:
        digest = sha256_file(p)
        target = dest_dir / rel
        if target.exists():
            if sha256_file(target) == digest:
                report.add(rel, "identical", station=station, sha256=digest)
            else:
                report.add(rel, "conflict", station=station, sha256=digest,
                           detail=f"{target} exists with other content: not overwritten")
            return
        if dry_run:
            report.add(rel, "copied", station=station, sha256=digest, detail=verified)
            return
        problem = _copy_verified(p, target, digest)
        report.add(rel, "invalid" if problem else "copied", station=station, sha256=digest,
                   detail=problem or verified)

    manifest_file = None
    # frames and originals first, then logs and data, the manifest last: a night becomes
    # complete in dest only once everything it lists is there
    order = {"frame": 0, "original": 1, "capture_log": 2, "data": 3, "skip": 4,
             "temporary": 4, "manifest": 5}
    for p in sorted(files, key=lambda q: (order[kinds[q]], q.as_posix())):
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
            try:
                h = read_raw_header(p)
            except (ContractError, OSError) as exc:
                report.add(rel, "invalid", station=station, detail=f"not a raw frame: {exc}")
                continue
            if h.station != station or h.frame_id != p.stem:
                report.add(rel, "invalid", station=station,
                           detail=f"header says station {h.station!r}, frame {h.frame_id!r}")
                continue
            put(p, rel, station, "raw frame contract verified")
        elif kind == "original":
            frame, _, ext = p.name.rpartition(".")
            want, why = origsha(station, frame, ext)
            if why:
                report.add(rel, "invalid", station=station, detail=why)
                continue
            if want is not None and sha256_file(p) != want:
                report.add(rel, "invalid", station=station, sha256=sha256_file(p),
                           detail=f"sha256 differs from the ORIGSHA {want[:12]} its frame "
                                  "recorded: not copied")
                continue
            put(p, rel, station, "sha256 = the frame's ORIGSHA" if want else None)
        elif kind == "capture_log":
            _merge_capture_log(p, dest_dir / rel, rel, station, report, dry_run)
            _check_captured(p, set(files), src, night, station, report)
        else:
            put(p, rel, station)
    if manifest_file is not None:
        _merge_manifest(manifest, dest, night, report, dry_run)
    if not dry_run:
        _append_log(dest, night, report, now_utc)
    return report


def _merge_capture_log(p: Path, target: Path, rel: str, station: str, report: MergeReport,
                       dry_run: bool) -> None:
    digest = sha256_file(p)
    if target.exists() and sha256_file(target) != digest:
        old = read_table("capture_log", target).to_pandas().astype(object)
        new = read_table("capture_log", p).to_pandas().astype(object)
        if len(old) < len(new) and new.iloc[:len(old)].reset_index(drop=True).equals(old):
            if not dry_run:
                problem = _copy_verified(p, target, digest)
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
    problem = _copy_verified(p, target, digest)
    report.add(rel, "invalid" if problem else "copied", station=station, sha256=digest,
               detail=problem)


def _check_captured(log_path: Path, files: set[Path], src: Archive, night: str, station: str,
                    report: MergeReport) -> None:
    rows = read_table("capture_log", log_path).to_pandas()
    for fid in rows.loc[rows.event == "captured", "frame_id"]:
        if src.path("raw_frame", night=night, station=station, frame=fid) not in files:
            report.add(f"raw/{station}/{fid}.fits", "missing", station=station,
                       detail="the capture log records it captured, the source lacks it")


def _merge_manifest(src_manifest: NightManifest, dest: Archive, night: str,
                    report: MergeReport, dry_run: bool) -> None:
    path = dest.path("night_manifest", night=night)
    if not path.exists():
        if not dry_run:
            write_manifest(path, src_manifest)
        report.add("night.toml", "copied",
                   detail=f"stations {', '.join(s.id for s in src_manifest.stations)}")
        report.stations = tuple(s.id for s in src_manifest.stations)
        return
    current = dest.manifest(night)
    combined, problems = combine_manifests(current, src_manifest)
    for problem in problems:
        report.add("night.toml", "conflict", detail=problem)
    report.stations = tuple(s.id for s in combined.stations)
    if combined == current:
        report.add("night.toml", "identical", detail="nothing new in the source's manifest")
        return
    added = [s.id for s in combined.stations if s not in current.stations]
    if not dry_run:
        write_manifest(path, combined)
    report.add("night.toml", "combined",
               detail=f"stations now {', '.join(report.stations)}"
                      + (f" ({', '.join(added)} added)" if added else ""))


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

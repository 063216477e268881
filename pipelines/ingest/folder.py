"""``ingest_folder``: a night from a folder of frames, made whole in a staging folder and only
then renamed into the archive (see :mod:`pipelines.ingest`)."""

from __future__ import annotations

import logging
import math
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from geometry.orbits import TleError, validate_tle_file
from schemas import (
    Archive,
    ContractError,
    FrameError,
    ManifestError,
    NightManifest,
    StationFile,
    read_station_file,
    validate_id,
    write_manifest,
    write_table,
)
from schemas.frames import FrameHeader

from .candidates import (
    CAMERA_SUFFIXES,
    FRAME_SUFFIXES,
    LOG_COLUMNS,
    Candidate,
    examine,
    frame_kind,
    log_table,
    reject,
    skipped_link,
    walk_folder,
)
from .checks import check_sites, check_times, dedupe
from .manifest import assign_regions, night_manifest
from .writing import ingest_catalog, staging, write_frame

__all__ = ["IngestError", "IngestResult", "ingest_folder"]

log = logging.getLogger("skyrange.ingest")


class IngestError(ContractError):
    """No night could be made; ``log`` holds every file looked at, with its reasons."""

    def __init__(self, message: str, log_table: pd.DataFrame | None = None):
        super().__init__(message)
        self.log = log_table if log_table is not None else pd.DataFrame(columns=LOG_COLUMNS)


@dataclass
class IngestResult:
    night: str
    ingested: int
    rejected: int
    stations: list[str]
    regions: list[str]
    log: pd.DataFrame
    warnings: list[str] = field(default_factory=list)


def _validate_inputs(tle, catalog, station_paths) -> list[StationFile]:
    """Station files, element sets and the catalog, checked before anything is copied."""
    stations = []
    for p in station_paths:
        try:
            stations.append(read_station_file(p))
        except ManifestError as exc:
            raise ContractError(f"--station {p}: {exc.problem}") from None
    ids = [s.station.id for s in stations]
    if len(set(ids)) != len(ids):
        raise ContractError(f"--station: two station files for one station id ({ids})")
    if tle is not None:
        try:
            validate_tle_file(tle)
        except (TleError, OSError, UnicodeDecodeError) as exc:
            raise ContractError(f"--tle: {exc}") from None
    if catalog is not None and not Path(catalog).is_file():
        raise ContractError(f"--catalog {catalog}: no such file")
    return stations


def ingest_folder(archive: Archive, folder: str | os.PathLike, night: str, *,
                  tle: str | os.PathLike | None = None,
                  catalog: str | os.PathLike | None = None,
                  left: str | None = None,
                  stations: Sequence[str | os.PathLike] = (),
                  pointing: tuple[float, float] | None = None) -> IngestResult:
    """Make night ``night`` in ``archive`` from the frames under ``folder`` (recursively).

    ``stations``: station files (what the frames lack); ``pointing``: (RA, Dec) in degrees
    for frames that carry no pointing at all. Raises :class:`IngestError` (with the log of
    every file) when no frame can be ingested, :class:`ContractError` for bad arguments;
    nothing is left in the archive then.
    """
    validate_id(night, "night")
    folder = Path(folder)
    night_dir = _check_arguments(archive, folder, night, pointing)
    station_files = _validate_inputs(tle, catalog, stations)
    by_id = {s.station.id: s for s in station_files}
    cands = _examine_folder(folder, station_files, pointing)
    live = _check_night(night, cands, by_id)
    with staging(archive, night) as stage:
        written = _write_frames(live, stage, night)
        headers = [c.mapped.header for c in written]
        if not headers:
            raise IngestError(f"{folder}: no frame could be ingested ({len(cands)} candidate "
                              "files; the reasons per file follow)", log_table(cands))
        manifest = _write_night(stage, night, written, headers, by_id, tle, catalog, left)
        table = log_table(cands)
        write_table("ingest_log", table, stage.path("ingest_log", night=night))
        if night_dir.exists():
            night_dir.rmdir()  # empty (checked above)
        os.replace(stage.night_dir(night), night_dir)
    warn = _warnings(night, manifest, headers)
    bad = int((table.status != "ingested").sum())
    log.info("ingested %d frames into %s (%d rejected)", len(headers), night, bad)
    for w in warn:
        log.warning("%s", w)
    return IngestResult(night, len(headers), bad, [s.id for s in manifest.stations],
                        [r.id for r in manifest.regions], table, warn)


def _check_arguments(archive: Archive, folder: Path, night: str,
                     pointing: tuple[float, float] | None) -> Path:
    """The night's folder, refused if it holds anything; a folder that is none, or a
    pointing that is no (RA, Dec), refused too."""
    if not folder.is_dir():
        raise ContractError(f"{folder}: not a folder")
    night_dir = archive.night_dir(night)
    if night_dir.exists() and any(night_dir.iterdir()):
        raise ContractError(f"night {night} already exists in {archive.root}; ingest into a new "
                            "night")
    if pointing is not None and not (-90 <= pointing[1] <= 90 and math.isfinite(pointing[0])):
        raise ContractError(f"--pointing {pointing}: need RA (deg) and Dec in [-90, 90]")
    return night_dir


def _examine_folder(folder: Path, station_files: list[StationFile], pointing
                    ) -> list[Candidate]:
    """Every frame file under ``folder`` examined (by path), then the links not followed;
    an IngestError if there is no frame file at all."""
    found, skipped = walk_folder(folder)
    links = [skipped_link(path, why) for path, why in skipped]
    files = sorted((p, k) for p in found if (k := frame_kind(p)))
    if not files:
        raise IngestError(f"{folder}: no frame files in it or below (FITS: "
                          f"{', '.join(FRAME_SUFFIXES)}; camera files: "
                          f"{', '.join(CAMERA_SUFFIXES)})", log_table(links))
    return [examine(p, k, folder, station_files, pointing) for p, k in files] + links


def _check_night(night: str, cands: list[Candidate], by_id: dict[str, StationFile]
                 ) -> list[Candidate]:
    """The candidates that pass the checks across the night; an IngestError if they are of
    more than two stations."""
    check_times(night, cands)
    check_sites(cands, by_id)
    dedupe(cands)
    live = [c for c in cands if c.mapped.header is not None]
    found = sorted({c.mapped.header.station for c in live})
    if len(found) > 2:
        raise IngestError(f"night {night}: frames of {len(found)} stations ({', '.join(found)}); "
                          "a stereo night has two: ingest each pair of stations into a night of "
                          "its own", log_table(cands))
    return live


def _write_frames(live: list[Candidate], stage: Archive, night: str) -> list[Candidate]:
    """Write each candidate's frame into ``stage``; one that cannot be written is refused.
    The candidates written, in order."""
    written = []
    for c in live:
        try:
            write_frame(c, stage, night)
        except (FrameError, OSError, ValueError) as exc:
            reject(c, "invalid", exc.problem if isinstance(exc, FrameError) else str(exc))
            continue
        written.append(c)
    return written


def _write_night(stage: Archive, night: str, written: list[Candidate],
                 headers: list[FrameHeader], by_id: dict[str, StationFile], tle, catalog,
                 left: str | None) -> NightManifest:
    """The manifest (regions noted in the log rows), the element sets and the catalog."""
    regions = assign_regions(headers)
    for c, i in zip(written, range(len(written)), strict=True):
        c.row["region"] = regions.get(i)
    tle_name = "tle.txt" if tle is not None else None
    cat_name = "stars.parquet" if catalog is not None else None
    manifest = night_manifest(night, headers, regions, left, tle_name, cat_name,
                              [c.mapped.shape for c in written],
                              {sid: by_id[sid] for sid in {h.station for h in headers}
                               if sid in by_id})
    if tle is not None:
        shutil.copyfile(tle, stage.path("tle", night=night))
    if catalog is not None:
        ingest_catalog(Path(catalog), stage.path("star_catalog", night=night))
    write_manifest(stage.path("night_manifest", night=night), manifest)
    return manifest


def _warnings(night: str, manifest: NightManifest, headers: list[FrameHeader]) -> list[str]:
    """What the night lacks for stereo ranging: a second station, frames not timed by a clock
    better than the camera's."""
    warn = []
    if len(manifest.stations) < 2:
        warn.append(f"night {night} has one station ({manifest.stations[0].id}): its frames "
                    "can be calibrated, but stereo ranging needs the other station's frames")
    coarse = sorted({(h.station, h.time_source, h.time_unc_s) for h in headers
                     if h.time_source == "CAMERA"})
    for sid, src, unc in coarse[:4]:
        warn.append(f"station {sid}: frames timed by a camera clock ({src}, +/- {unc:g} s): "
                    "stereo ranges of moving objects are only as good as that")
    return warn

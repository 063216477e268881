"""Ingest: make a night from any folder of frames that follow the raw frame contract.

Frames from another capture program, a collaborator or an old disk are found recursively,
validated, copied into the archive with their hashes checked, and the night manifest is derived
from their headers (stations from STATION and OBSGEO-*, cameras from INSTRUME/TELESCOP/FOCALPX,
regions from REGION or from clustered pointing guesses, the schedule from the exposure times).
A frame that breaks the contract is listed with its reason; the ingest goes on.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
from astropy import units as units
from astropy.io import fits

from geometry import angular_separation, radec_to_unit
from geometry.orbits import TleError, read_tles
from schemas import (
    Archive,
    CameraSpec,
    ContractError,
    FrameError,
    NightManifest,
    RegionSpec,
    ScheduleEntry,
    StationSpec,
    atomic_write,
    read_raw_header,
    sha256_file,
    validate_id,
    write_manifest,
    write_table,
)
from schemas.frames import FrameHeader

__all__ = ["IngestResult", "ingest_folder", "FRAME_SUFFIXES"]

log = logging.getLogger("skyrange.ingest")

FRAME_SUFFIXES = (".fits", ".fit", ".fts", ".fits.fz")
_REGION_RADIUS_DEG = 1.0  # pointing guesses closer than this are one region


@dataclass
class IngestResult:
    night: str
    ingested: int
    rejected: int
    stations: list[str]
    regions: list[str]
    log: pd.DataFrame


def _is_frame(path: Path) -> bool:
    name = path.name.lower()
    return path.is_file() and not name.startswith(".") and name.endswith(FRAME_SUFFIXES)


def _copy_checked(src: Path, dst: Path, digest: str) -> None:
    """Copy atomically and check that the copy has the source's hash."""
    h = hashlib.sha256()
    with open(src, "rb") as fin, atomic_write(dst) as fout:
        while chunk := fin.read(1 << 20):
            h.update(chunk)
            fout.write(chunk)
        if h.hexdigest() != digest:
            raise OSError(f"{src}: changed while being copied (hash mismatch)")
    if sha256_file(dst) != digest:
        dst.unlink(missing_ok=True)
        raise OSError(f"{dst}: the copy does not have the hash of {src}")


def _regions(headers: list[FrameHeader]) -> dict[int, str]:
    """Region id per frame: its REGION keyword, else a cluster of pointing guesses."""
    out: dict[int, str] = {}
    centres: list[np.ndarray] = []
    order = sorted(range(len(headers)), key=lambda i: headers[i].date_obs.jd)
    for i in order:
        h = headers[i]
        if h.region:
            out[i] = h.region
            continue
        u = radec_to_unit(np.radians(h.ra_deg), np.radians(h.dec_deg))
        for k, c in enumerate(centres):
            if np.degrees(angular_separation(u, c)) < _REGION_RADIUS_DEG:
                out[i] = f"R{k + 1:02d}"
                break
        else:
            centres.append(u)
            out[i] = f"R{len(centres):02d}"
    return out


def _manifest(night: str, headers: list[FrameHeader], regions: dict[int, str],
              left: str | None, tle_file: str | None, catalog_file: str | None,
              shapes: list[tuple[int, int]]) -> NightManifest:
    by_station: dict[str, list[int]] = {}
    for i, h in enumerate(headers):
        by_station.setdefault(h.station, []).append(i)
    if len(by_station) > 2:
        raise ContractError(f"night {night}: frames of {len(by_station)} stations "
                            f"({', '.join(sorted(by_station))}); a stereo night has two")
    names = sorted(by_station)
    if left is not None:
        if left not in by_station:
            raise ContractError(f"--left {left!r} is not among the stations {names}")
        names = [left] + [n for n in names if n != left]
    stations = []
    for side, sid in zip(("left", "right"), names, strict=False):
        idx = by_station[sid]
        lat = np.median([headers[i].lat_deg for i in idx])
        lon = np.median([headers[i].lon_deg for i in idx])
        hgt = np.median([headers[i].height_m for i in idx])
        moved = max(abs(headers[i].lat_deg - lat) + abs(headers[i].lon_deg - lon) for i in idx)
        if moved > 1e-3:
            raise ContractError(f"station {sid}: OBSGEO-B/L differ between its frames by up to "
                                f"{moved:.4f} deg; one station id per site")
        h0 = headers[idx[0]]
        height_px, width_px = shapes[idx[0]]
        stations.append(StationSpec(sid, float(lat), float(lon), float(hgt), side, CameraSpec(
            instrume=h0.instrume, telescop=h0.telescop, width_px=int(width_px),
            height_px=int(height_px),
            focal_px=float(np.median([headers[i].focal_px for i in idx])))))
    region_specs, schedule = [], []
    for rid in sorted(set(regions.values())):
        idx = [i for i, r in regions.items() if r == rid]
        u = radec_to_unit(np.radians([headers[i].ra_deg for i in idx]),
                          np.radians([headers[i].dec_deg for i in idx])).mean(axis=0)
        ra = float(np.degrees(np.arctan2(u[1], u[0])) % 360.0)
        dec = float(np.degrees(np.arcsin(u[2] / np.linalg.norm(u))))
        region_specs.append(RegionSpec(rid, ra, dec))
        starts = sorted(headers[i].date_obs for i in idx)
        exptime = float(np.median([headers[i].exptime_s for i in idx]))
        steps = np.diff([t.unix for t in starts])
        steps = steps[steps > 0.5]
        cadence = max(float(np.median(steps)) if len(steps) else exptime, exptime)
        end = max(headers[i].date_obs + headers[i].exptime_s * units.s for i in idx)
        schedule.append(ScheduleEntry(rid, starts[0].utc.isot[:19],
                                      (end + 1 * units.s).utc.isot[:19], exptime, cadence))
    return NightManifest(night=night, stations=tuple(stations), regions=tuple(region_specs),
                         schedule=tuple(sorted(schedule, key=lambda e: e.start_utc)),
                         tle_file=tle_file, catalog_file=catalog_file,
                         description=f"ingested: {len(headers)} frames")


def ingest_folder(archive: Archive, folder: str | os.PathLike, night: str, *,
                  tle: str | os.PathLike | None = None,
                  catalog: str | os.PathLike | None = None,
                  left: str | None = None) -> IngestResult:
    """Make night ``night`` in ``archive`` from the frames under ``folder`` (recursively)."""
    validate_id(night, "night")
    folder = Path(folder)
    if not folder.is_dir():
        raise ContractError(f"{folder}: not a folder")
    night_dir = archive.night_dir(night)
    if night_dir.exists() and any(night_dir.iterdir()):
        raise ContractError(f"night {night} already exists in {archive.root}; ingest into a new "
                            "night")
    rows, headers, sources, shapes = [], [], [], []
    seen: dict[tuple[str, str], Path] = {}
    for path in sorted(p for p in folder.rglob("*") if _is_frame(p)):
        digest = sha256_file(path)
        row = {"source_path": str(path), "sha256": digest, "station": None, "frame_id": None,
               "status": "ingested", "reason": None}
        try:
            h = read_raw_header(path)
            with fits.open(path, memmap=False) as hdul:
                hdu = next(x for x in hdul if x.header.get("NAXIS", 0) or
                           isinstance(x, fits.CompImageHDU))
                shape = (int(hdu.header.get("ZNAXIS2", hdu.header.get("NAXIS2"))),
                         int(hdu.header.get("ZNAXIS1", hdu.header.get("NAXIS1"))))
        except (FrameError, StopIteration, TypeError, ValueError) as exc:
            row.update(status="invalid", reason=str(exc))
            rows.append(row)
            continue
        row.update(station=h.station, frame_id=h.frame_id)
        key = (h.station, h.frame_id)
        if key in seen:
            row.update(status="duplicate", reason=f"station {h.station} frame {h.frame_id} "
                                                  f"already ingested from {seen[key]}")
            rows.append(row)
            continue
        seen[key] = path
        rows.append(row)
        headers.append(h)
        sources.append((path, digest))
        shapes.append(shape)
    if not headers:
        raise ContractError(f"{folder}: no frame follows the raw frame contract "
                            f"({len(rows)} candidate files)")
    regions = _regions(headers)
    tle_name = cat_name = None
    if tle is not None:
        try:
            read_tles(tle)
        except (TleError, OSError) as exc:
            raise ContractError(f"--tle {tle}: {exc}") from None
        tle_name = "tle.txt"
    if catalog is not None:
        cat_name = "stars.parquet"
    manifest = _manifest(night, headers, regions, left, tle_name, cat_name, shapes)
    for (src, digest), h in zip(sources, headers, strict=True):
        _copy_checked(src, archive.path("raw_frame", night=night, station=h.station,
                                        frame=h.frame_id), digest)
    if tle is not None:
        shutil.copyfile(tle, archive.path("tle", night=night))
    if catalog is not None:
        _ingest_catalog(Path(catalog), archive.path("star_catalog", night=night))
    write_manifest(archive.path("night_manifest", night=night), manifest)
    table = pd.DataFrame(rows, columns=["source_path", "sha256", "station", "frame_id",
                                        "status", "reason"])
    write_table("ingest_log", table, archive.path("ingest_log", night=night))
    bad = int((table.status != "ingested").sum())
    log.info("ingested %d frames into %s (%d rejected)", len(headers), night, bad)
    return IngestResult(night, len(headers), bad, [s.id for s in manifest.stations],
                        [r.id for r in manifest.regions], table)


def _ingest_catalog(src: Path, dst: Path) -> None:
    """A CSV with ra_deg, dec_deg, mag, or a Parquet catalog: validated, then organised."""
    from stages.catalog.importers import import_csv
    from stages.catalog.local import conform_catalog, write_catalog

    if src.suffix.lower() == ".csv":
        import_csv(src, dst)
    else:
        try:
            table = pq.read_table(src)
        except (OSError, ValueError) as exc:
            raise ContractError(f"--catalog {src}: not a readable Parquet file: {exc}") from None
        write_catalog(conform_catalog(table, src), dst)

"""Ingest: make a night from a folder of what observers bring.

Frames are found recursively: FITS written by skyrange's capture or any capture program, and
camera files (raw, JPEG, TIFF). Each is examined in full and every problem it has is listed (a
missing keyword, a value out of range, a time outside the night, an image calibrate cannot
use); a bad file is skipped with its reasons and the rest goes on. What a file lacks comes from
the station files (``--station``; :mod:`pipelines.frame_sources` says which keyword feeds
what). A frame that follows the raw frame contract is copied byte for byte, hash checked; any
other is written as a contract FITS (its pixels unchanged, its own header cards kept after the
contract's) with the original file kept beside it (``raw/<station>/original/``).

The night is built in a hidden staging folder and renamed into the archive only when it is
whole: the element sets and the catalog are validated before any frame is copied, and an ingest
that fails or is killed leaves no night behind (running the same command again starts over).

The manifest is derived from the frames: stations (the station files' cameras, the frames'
sites), regions (REGION keywords, else clustered pointing guesses), and a schedule of
non-overlapping windows, one per run of consecutive frames of one region. That schedule is
where a frame without REGION finds its region (:meth:`schemas.NightManifest.region_of`): the
raw bytes stay as they came.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import logging
import math
import os
import re
import shutil
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
from astropy import units as units
from astropy.io import fits
from astropy.time import Time

from geometry import angular_separation, radec_to_unit
from geometry.orbits import TleError, validate_tle_file
from geometry.stations import geodetic_to_itrs_km
from schemas import (
    CAMERA_IMAGE_SUFFIXES,
    CAMERA_RAW_SUFFIXES,
    Archive,
    CameraSpec,
    ContractError,
    FrameError,
    ManifestError,
    NightManifest,
    RegionSpec,
    ScheduleEntry,
    StationFile,
    StationSpec,
    atomic_write,
    read_station_file,
    sha256_file,
    validate_id,
    write_manifest,
    write_raw_frame,
    write_table,
)
from schemas.frames import (
    POINTING_KEYWORDS,
    REQUIRED_KEYWORDS,
    SENSOR_KEYWORDS,
    FrameHeader,
    _image_hdu,
    _open,
)

from .frame_sources import (
    ImageFormat,
    MappedFrame,
    contract_image,
    map_header,
)

__all__ = ["IngestError", "IngestResult", "ingest_folder", "FRAME_SUFFIXES", "CAMERA_SUFFIXES"]

log = logging.getLogger("skyrange.ingest")

FRAME_SUFFIXES = (".fits", ".fit", ".fts", ".fits.fz")
CAMERA_SUFFIXES = CAMERA_RAW_SUFFIXES + CAMERA_IMAGE_SUFFIXES
_REGION_RADIUS_DEG = 1.0  # pointing guesses closer than this are one region
_NIGHT_MARGIN_H = 3.0  # a frame may be this far outside the local noon-to-noon of its night
_LOG_COLUMNS = ["source_path", "sha256", "station", "frame_id", "status", "reason", "kind",
                "region", "date_obs", "notes"]
# the contract's own keywords are written from the mapped header, never copied (the original
# file, kept beside the frame, still has them)
_CONTRACT_CARDS = (frozenset(REQUIRED_KEYWORDS) | frozenset(POINTING_KEYWORDS)
                   | frozenset(SENSOR_KEYWORDS) | {"REGION"})
_DROP_PREFIXES = ("NAXIS", "ZNAXIS", "ZTILE", "ZCMPTYPE", "ZNAME", "ZVAL", "ZBITPIX", "ZSIMPLE",
                  "ZEXTEND", "ZQUANTIZ", "ZDITHER", "ZPCOUNT", "ZGCOUNT", "TTYPE", "TFORM",
                  "TFIELDS")
_DROP_CARDS = ("SIMPLE", "BITPIX", "NAXIS", "EXTEND", "BZERO", "BSCALE", "XTENSION", "PCOUNT",
               "GCOUNT", "CHECKSUM", "DATASUM", "END")


class IngestError(ContractError):
    """No night could be made; ``log`` holds every file looked at, with its reasons."""

    def __init__(self, message: str, log_table: pd.DataFrame | None = None):
        super().__init__(message)
        self.log = log_table if log_table is not None else pd.DataFrame(columns=_LOG_COLUMNS)


@dataclass
class IngestResult:
    night: str
    ingested: int
    rejected: int
    stations: list[str]
    regions: list[str]
    log: pd.DataFrame
    warnings: list[str] = field(default_factory=list)


@dataclass
class _Candidate:
    path: Path
    digest: str
    kind: str  # contract, mapped, camera
    mapped: MappedFrame
    fmt: ImageFormat | None
    row: dict


def _frame_kind(path: Path) -> str | None:
    name = path.name.lower()
    if not path.is_file() or name.startswith("."):
        return None
    if name.endswith(FRAME_SUFFIXES):
        return "fits"
    if name.endswith(CAMERA_SUFFIXES):
        return "camera"
    return None


def _walk(folder: Path) -> tuple[list[Path], list[tuple[Path, str]]]:
    """Every file under ``folder``, links followed once (a link to a folder already walked,
    a loop, is not), and the links not followed with the reason: dangling, or a loop."""
    files, skipped, seen = [], [], set()
    for root, dirs, names in os.walk(folder, followlinks=True):
        here = os.path.realpath(root)
        if here in seen:
            skipped.append((Path(root), "a link to a folder already searched (a loop, or two "
                                         "links to one folder): not followed again"))
            dirs[:] = []
            continue
        seen.add(here)
        dirs.sort()
        for name in sorted(names):
            path = Path(root) / name
            if path.is_symlink() and not path.exists():
                skipped.append((path, f"a dangling link (to {os.readlink(path)}): nothing to "
                                      "ingest"))
            else:
                files.append(path)
    return files, skipped


def _skipped_link(path: Path, why: str) -> _Candidate:
    row = {c: None for c in _LOG_COLUMNS}
    row.update(source_path=str(path), status="skipped", reason=why)
    return _Candidate(path, "", "link", MappedFrame(None, [why], []), None, row)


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


# --------------------------------------------------------------------------------------------
# Examining one file
# --------------------------------------------------------------------------------------------

def _fits_header(path: Path) -> fits.Header:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with _open(path) as hdul:
            return _image_hdu(hdul, path).header.copy()


def _examine(path: Path, kind: str, folder: Path, stations: Sequence[StationFile],
             pointing) -> _Candidate:
    digest = sha256_file(path)
    row = {c: None for c in _LOG_COLUMNS}
    row.update(source_path=str(path), sha256=digest, status="invalid")
    parts = path.relative_to(folder).parts[:-1]
    fmt = None
    try:
        if kind == "fits":
            header = _fits_header(path)
            mapped = map_header(header, path=path, folder_parts=parts, stations=stations,
                                pointing=pointing)
            fmt = mapped.fmt
            kind = "contract" if mapped.is_contract else "mapped"
        else:
            from schemas.camera_files import read_camera_file

            cam = read_camera_file(path)
            meta = {"camera_time": cam.camera_time, "exptime_s": cam.exptime_s,
                    "bayer_pattern": cam.bayer_pattern, "black_level_adu": cam.black_level_adu,
                    "white_level_adu": cam.white_level_adu, "model": cam.model,
                    "shape": tuple(cam.image.shape)}
            mapped = map_header({}, path=path, folder_parts=parts, stations=stations,
                                pointing=pointing, camera=meta)
    except FrameError as exc:
        mapped = MappedFrame(None, [exc.problem], [])
    except Exception as exc:  # noqa: BLE001 - no file content may stop the ingest
        mapped = MappedFrame(None, [f"not a readable frame: {type(exc).__name__}: {exc}"], [])
    if mapped.header is not None:
        h = mapped.header
        row.update(station=h.station, frame_id=h.frame_id, status="ingested", kind=kind,
                   date_obs=h.date_obs.utc.isot)
    else:
        row["reason"] = "\n".join(mapped.problems)  # one problem a line
    row["notes"] = "\n".join(mapped.notes) or None
    return _Candidate(path, digest, kind, mapped, fmt, row)


def _reject(c: _Candidate, status: str, reason: str) -> None:
    c.row["status"] = status
    c.row["reason"] = reason if not c.row["reason"] else f"{c.row['reason']}\n{reason}"
    c.mapped.header = None


# --------------------------------------------------------------------------------------------
# Checks across the night
# --------------------------------------------------------------------------------------------

_NIGHT_DATE = re.compile(r"^(\d{4}-\d{2}-\d{2})")


def _check_times(night: str, cands: list[_Candidate]) -> None:
    """Every frame's start inside its night: the local noon-to-noon (by the station's
    longitude) of the evening the night id names, with a margin; for a night id that is no
    date, within 18 h of the median frame."""
    good = [c for c in cands if c.mapped.header is not None]
    if not good:
        return
    m = _NIGHT_DATE.match(night)
    evening = None
    if m:
        with contextlib.suppress(ValueError):
            evening = Time(f"{m.group(1)}T12:00:00", format="isot", scale="utc")
    if evening is None:
        times = np.array([c.mapped.header.date_obs.unix for c in good])
        median = float(np.median(times))
    for c in good:
        h = c.mapped.header
        t = h.date_obs
        if evening is not None:
            lo = evening - (h.lon_deg / 15.0 + _NIGHT_MARGIN_H) * units.hour
            hi = lo + (24.0 + 2 * _NIGHT_MARGIN_H) * units.hour
            if not lo <= t <= hi:
                _reject(c, "invalid", f"DATE-OBS {t.utc.isot[:19]} is outside night {night} "
                                      f"(local noon to noon at longitude {h.lon_deg:.2f}, "
                                      f"{lo.utc.isot[:16]} to {hi.utc.isot[:16]} UTC)")
        elif abs(t.unix - median) > 18 * 3600:
            mid = Time(median, format="unix").utc.isot[:19]
            _reject(c, "invalid", f"DATE-OBS {t.utc.isot[:19]} is more than 18 h from the "
                                  f"night's other frames (median {mid})")


def _check_sites(cands: list[_Candidate], station_files: dict[str, StationFile]) -> None:
    """One site per station: the site most of a station's frames agree on (within its station
    file's tolerance, else 2 km; a tie goes to the station file's site) is the station's, and a
    frame farther from it is refused."""
    by_station: dict[str, list[_Candidate]] = {}
    for c in cands:
        if c.mapped.header is not None:
            by_station.setdefault(c.mapped.header.station, []).append(c)
    for sid, group in by_station.items():
        sites = [(c.mapped.header.lat_deg, c.mapped.header.lon_deg, c.mapped.header.height_m)
                 for c in group]
        sf = station_files.get(sid)
        tol = sf.site_tolerance_km if sf is not None else 2.0
        refs = ([(sf.station.lat_deg, sf.station.lon_deg, sf.station.height_m)]
                if sf is not None else []) + sorted(set(sites), key=sites.index)
        xyz = geodetic_to_itrs_km(*np.array(sites).T)
        dist = np.linalg.norm(geodetic_to_itrs_km(*np.array(refs).T)[:, None] - xyz[None], axis=-1)
        best = int(np.argmax((dist <= tol).sum(axis=1)))  # first of the most agreed-on
        ref = refs[best]
        for c, site, d in zip(group, sites, dist[best], strict=True):
            if d > tol:
                _reject(c, "invalid", f"site ({site[0]:.5f}, {site[1]:.5f}) is {d:.1f} km "
                                      f"from station {sid}'s ({ref[0]:.5f}, {ref[1]:.5f}), "
                                      f"where its other frames are; one station id per site")


def _dedupe(cands: list[_Candidate]) -> None:
    """One frame per (station, frame id): the same bytes twice is a duplicate; a name-derived
    id shared by different files gets a suffix; a FRAMEID keyword shared is an error."""
    seen: dict[tuple[str, str], _Candidate] = {}
    for c in cands:
        h = c.mapped.header
        if h is None:
            continue
        key = (h.station, h.frame_id)
        first = seen.get(key)
        if first is None:
            seen[key] = c
            continue
        if first.digest == c.digest:
            c.row.update(status="duplicate", reason=f"station {h.station} frame {h.frame_id} "
                                                    f"already ingested from {first.path}")
            c.mapped.header = None
            continue
        if c.kind != "contract":
            k = 2
            while (h.station, f"{h.frame_id}-{k}") in seen:
                k += 1
            new = dataclasses.replace(h, frame_id=f"{h.frame_id}-{k}")
            c.mapped.header = new
            c.row["frame_id"] = new.frame_id
            seen[(h.station, new.frame_id)] = c
            continue
        _reject(c, "invalid", f"FRAMEID {h.frame_id} of station {h.station} is also in "
                              f"{first.path}, with other content")


# --------------------------------------------------------------------------------------------
# Regions, schedule, manifest
# --------------------------------------------------------------------------------------------

def _regions(headers: list[FrameHeader]) -> dict[int, str]:
    """Region id per frame: its REGION keyword, else a cluster of pointing guesses.

    Two stations' frames exposed at the same time are one region whatever their guesses say
    (a stereo night points both cameras at one field; a mount's guess may be degrees off), so
    clusters holding simultaneous frames of different stations are merged."""
    cluster: dict[int, int] = {}
    centres: list[np.ndarray] = []
    taken = {h.region for h in headers if h.region}
    order = sorted(range(len(headers)), key=lambda i: headers[i].date_obs.jd)
    for i in order:
        h = headers[i]
        if h.region:
            continue
        if not h.has_pointing:  # a region only through a simultaneous frame (below)
            centres.append(np.full(3, np.nan))
            cluster[i] = len(centres) - 1
            continue
        u = radec_to_unit(np.radians(h.ra_deg), np.radians(h.dec_deg))
        for k, c in enumerate(centres):
            if np.degrees(angular_separation(u, c)) < _REGION_RADIUS_DEG:
                cluster[i] = k
                break
        else:
            centres.append(u)
            cluster[i] = len(centres) - 1
    parent = list(range(len(centres)))

    def root(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    mids = {i: headers[i].t_mid.unix for i in cluster}
    timed = sorted(cluster, key=lambda i: mids[i])
    for a, i in enumerate(timed):
        for j in timed[a + 1:]:
            if mids[j] - mids[i] > 0.5 * max(headers[i].exptime_s, headers[j].exptime_s):
                break
            if headers[i].station != headers[j].station:
                ra_, rb = root(cluster[i]), root(cluster[j])
                parent[max(ra_, rb)] = min(ra_, rb)
    # a cluster is a region if one of its frames has a pointing guess to centre it on
    pointed = {root(cluster[i]) for i in cluster if headers[i].has_pointing}
    roots = sorted(pointed)
    number = {r: n for n, r in enumerate(roots)}
    out = {i: h.region for i, h in enumerate(headers) if h.region}
    out.update({i: _cluster_id(number[root(k)], taken) for i, k in cluster.items()
                if root(k) in pointed})
    return out


def _cluster_id(k: int, taken: set) -> str:
    rid = f"R{k + 1:02d}"
    return rid if rid not in taken else f"R{k + 1:02d}-pointing"


def _schedule(headers: list[FrameHeader], regions: dict[int, str]) -> list[ScheduleEntry]:
    """One window per run of consecutive frames (both stations, by start time) of one region:
    windows of different regions never overlap unless their frames do, so the schedule tells
    each frame's region (:meth:`NightManifest.region_of`)."""
    order = sorted(regions, key=lambda i: (headers[i].date_obs.jd, i))
    runs: list[list[int]] = []
    for i in order:
        if runs and regions[runs[-1][-1]] == regions[i]:
            runs[-1].append(i)
        else:
            runs.append([i])
    entries = []
    for run in runs:
        rid = regions[run[0]]
        starts = sorted(headers[i].date_obs for i in run)
        exptime = float(np.median([headers[i].exptime_s for i in run]))
        steps = np.diff([t.unix for t in starts])
        steps = steps[steps > 0.5]
        cadence = max(float(np.median(steps)) if len(steps) else exptime, exptime)
        end = max(headers[i].date_obs + headers[i].exptime_s * units.s for i in run)
        first = Time(math.floor(starts[0].unix), format="unix", scale="utc")
        last = Time(math.ceil(end.unix) + 1, format="unix", scale="utc")
        entries.append(ScheduleEntry(rid, first.utc.isot[:19], last.utc.isot[:19], exptime,
                                     cadence))
    return entries


def _manifest(night: str, headers: list[FrameHeader], regions: dict[int, str],
              left: str | None, tle_file: str | None, catalog_file: str | None,
              shapes: list[tuple[int, int]], station_files: dict[str, StationFile],
              ) -> NightManifest:
    by_station: dict[str, list[int]] = {}
    for i, h in enumerate(headers):
        by_station.setdefault(h.station, []).append(i)
    names = sorted(by_station)
    sides = {sid: sf.station.side for sid, sf in station_files.items() if sf.station.side}
    if left is not None:
        if left not in by_station:
            raise ContractError(f"--left {left!r} is not among the stations {names}")
        names = [left] + [n for n in names if n != left]
    elif any(sides.get(n) == "left" for n in names):
        names = sorted(names, key=lambda n: (sides.get(n) != "left", n))
    elif any(sides.get(n) == "right" for n in names):
        names = sorted(names, key=lambda n: (sides.get(n) == "right", n))
    stations = []
    for side, sid in zip(("left", "right"), names, strict=False):
        idx = by_station[sid]
        lat = np.median([headers[i].lat_deg for i in idx])
        lon = np.median([headers[i].lon_deg for i in idx])
        hgt = np.median([headers[i].height_m for i in idx])
        # (one site per station: _check_sites refused the frames far from the agreed one)
        h0 = headers[idx[0]]
        height_px, width_px = shapes[idx[0]]
        sf = station_files.get(sid)
        base = sf.station.camera if sf is not None else CameraSpec()
        focal = (base.focal_px if sf is not None and sf.focal_given else
                 float(np.median([headers[i].focal_px for i in idx])))
        camera = CameraSpec(
            instrume=h0.instrume if h0.instrume != "unknown" else base.instrume,
            telescop=h0.telescop if h0.telescop != "unknown" else base.telescop,
            width_px=int(width_px), height_px=int(height_px), focal_px=float(focal),
            shutter_lag_s=base.shutter_lag_s, mirrored=base.mirrored,
            focal_calibrated=bool(sf is not None and sf.focal_given
                                  and base.focal_calibrated),
            bayer_pattern=h0.bayer_pattern or base.bayer_pattern,
            black_level_adu=(h0.black_level_adu if h0.black_level_adu is not None
                             else base.black_level_adu),
            saturation_adu=(h0.saturate_adu if h0.saturate_adu is not None
                            else base.saturation_adu))
        stations.append(StationSpec(sid, float(lat), float(lon), float(hgt), side, camera))
    region_specs = []
    for rid in sorted(set(regions.values())):
        idx = [i for i, r in regions.items() if r == rid and headers[i].has_pointing]
        if not idx:
            continue  # REGION keywords but no pointing: nowhere to centre it (solved blind)
        u = radec_to_unit(np.radians([headers[i].ra_deg for i in idx]),
                          np.radians([headers[i].dec_deg for i in idx])).mean(axis=0)
        ra = float(np.degrees(np.arctan2(u[1], u[0])) % 360.0)
        dec = float(np.degrees(np.arcsin(np.clip(u[2] / np.linalg.norm(u), -1, 1))))
        region_specs.append(RegionSpec(rid, ra, dec))
    known = {r.id for r in region_specs}
    schedule = _schedule(headers, {i: r for i, r in regions.items() if r in known})
    return NightManifest(night=night, stations=tuple(stations), regions=tuple(region_specs),
                         schedule=tuple(sorted(schedule, key=lambda e: (e.start_utc, e.region))),
                         tle_file=tle_file, catalog_file=catalog_file,
                         description=f"ingested: {len(headers)} frames")


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------

def _original_cards(header: fits.Header) -> fits.Header:
    """The file's own cards to keep after the contract's (structure and checksums dropped)."""
    out = fits.Header()
    for card in header.cards:
        key = card.keyword
        if key in _CONTRACT_CARDS or key in _DROP_CARDS or key.startswith(_DROP_PREFIXES):
            continue
        with contextlib.suppress(ValueError, fits.VerifyError):
            out.append(card.copy() if hasattr(card, "copy") else card, end=True)
    return out


def _write_frame(c: _Candidate, stage: Archive, night: str) -> None:
    h = c.mapped.header
    dst = stage.path("raw_frame", night=night, station=h.station, frame=h.frame_id)
    if c.kind == "contract":
        _copy_checked(c.path, dst, c.digest)
        return
    if c.kind == "camera":
        from schemas.camera_files import read_camera_file

        image = read_camera_file(c.path).image
        extra = None
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with _open(c.path) as hdul:
                hdu = _image_hdu(hdul, c.path)
                try:
                    data = hdu.data
                except Exception as exc:  # noqa: BLE001 - corrupt data of any kind
                    raise FrameError(c.path, f"corrupt image data: {exc}") from None
                image = contract_image(data, c.fmt, c.path)
                extra = _original_cards(hdu.header)
    name = c.path.name
    ext = "fits.fz" if name.lower().endswith(".fits.fz") else c.path.suffix.lower().lstrip(".")
    original = stage.path("raw_original", night=night, station=h.station, frame=h.frame_id,
                          ext=validate_id(ext, "extension"))
    _copy_checked(c.path, original, c.digest)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fits.verify.VerifyWarning)  # long comments cut short
        write_raw_frame(dst, image, h, extra=extra)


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


@contextlib.contextmanager
def _staging(archive: Archive, night: str):
    """A hidden folder beside the archive's nights where the night is built, under a lock;
    a killed ingest's leftovers are cleared by the next one."""
    archive.root.mkdir(parents=True, exist_ok=True)
    lock_path = archive.root / f".ingest-{night}.lock"
    with open(lock_path, "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ContractError(f"night {night}: another ingest of it is running") from None
        root = archive.root / f".ingest-{night}"
        if root.exists():
            shutil.rmtree(root)
        root.mkdir()
        try:
            yield Archive(root)
        finally:
            shutil.rmtree(root, ignore_errors=True)
            with contextlib.suppress(OSError):
                lock_path.unlink()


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
    if not folder.is_dir():
        raise ContractError(f"{folder}: not a folder")
    night_dir = archive.night_dir(night)
    if night_dir.exists() and any(night_dir.iterdir()):
        raise ContractError(f"night {night} already exists in {archive.root}; ingest into a new "
                            "night")
    if pointing is not None and not (-90 <= pointing[1] <= 90 and math.isfinite(pointing[0])):
        raise ContractError(f"--pointing {pointing}: need RA (deg) and Dec in [-90, 90]")
    station_files = _validate_inputs(tle, catalog, stations)
    by_id = {s.station.id: s for s in station_files}
    found, skipped = _walk(folder)
    links = [_skipped_link(path, why) for path, why in skipped]
    files = sorted((p, k) for p in found if (k := _frame_kind(p)))
    if not files:
        raise IngestError(f"{folder}: no frame files in it or below (FITS: "
                          f"{', '.join(FRAME_SUFFIXES)}; camera files: "
                          f"{', '.join(CAMERA_SUFFIXES)})", _log(links))
    cands = [_examine(p, k, folder, station_files, pointing) for p, k in files] + links
    _check_times(night, cands)
    _check_sites(cands, by_id)
    _dedupe(cands)
    live = [c for c in cands if c.mapped.header is not None]
    found = sorted({c.mapped.header.station for c in live})
    if len(found) > 2:
        raise IngestError(f"night {night}: frames of {len(found)} stations ({', '.join(found)}); "
                          "a stereo night has two: ingest each pair of stations into a night of "
                          "its own", _log(cands))
    with _staging(archive, night) as stage:
        written, headers, shapes = [], [], []
        for c in live:
            try:
                _write_frame(c, stage, night)
            except (FrameError, OSError, ValueError) as exc:
                _reject(c, "invalid", exc.problem if isinstance(exc, FrameError) else str(exc))
                continue
            written.append(c)
            headers.append(c.mapped.header)
            shapes.append(c.mapped.shape)
        table = _log(cands)
        if not headers:
            raise IngestError(f"{folder}: no frame could be ingested ({len(cands)} candidate "
                              "files; the reasons per file follow)", table)
        regions = _regions(headers)
        for c, i in zip(written, range(len(written)), strict=True):
            c.row["region"] = regions.get(i)
        tle_name = "tle.txt" if tle is not None else None
        cat_name = "stars.parquet" if catalog is not None else None
        manifest = _manifest(night, headers, regions, left, tle_name, cat_name, shapes,
                             {sid: by_id[sid] for sid in {h.station for h in headers}
                              if sid in by_id})
        if tle is not None:
            shutil.copyfile(tle, stage.path("tle", night=night))
        if catalog is not None:
            _ingest_catalog(Path(catalog), stage.path("star_catalog", night=night))
        write_manifest(stage.path("night_manifest", night=night), manifest)
        table = _log(cands)
        write_table("ingest_log", table, stage.path("ingest_log", night=night))
        if night_dir.exists():
            night_dir.rmdir()  # empty (checked above)
        os.replace(stage.night_dir(night), night_dir)
    warn = []
    if len(manifest.stations) < 2:
        warn.append(f"night {night} has one station ({manifest.stations[0].id}): its frames "
                    "can be calibrated, but stereo ranging needs the other station's frames")
    coarse = sorted({(h.station, h.time_source, h.time_unc_s) for h in headers
                     if h.time_source == "CAMERA"})
    for sid, src, unc in coarse[:4]:
        warn.append(f"station {sid}: frames timed by a camera clock ({src}, +/- {unc:g} s): "
                    "stereo ranges of moving objects are only as good as that")
    bad = int((table.status != "ingested").sum())
    log.info("ingested %d frames into %s (%d rejected)", len(headers), night, bad)
    for w in warn:
        log.warning("%s", w)
    return IngestResult(night, len(headers), bad, [s.id for s in manifest.stations],
                        [r.id for r in manifest.regions], table, warn)


def _log(cands: list[_Candidate]) -> pd.DataFrame:
    return pd.DataFrame([c.row for c in cands], columns=_LOG_COLUMNS)


def _ingest_catalog(src: Path, dst: Path) -> None:
    """A CSV with ra_deg, dec_deg, mag, or a Parquet catalog: validated, then organised."""
    from algorithms.catalog import conform_catalog, import_csv, write_catalog

    if src.suffix.lower() == ".csv":
        import_csv(src, dst)
    else:
        try:
            table = pq.read_table(src)
        except (OSError, ValueError) as exc:
            raise ContractError(f"--catalog {src}: not a readable Parquet file: {exc}") from None
        write_catalog(conform_catalog(table, src), dst)

"""The night manifest, ``night.toml``: stations, cameras, sky regions, schedule, input files.

Example::

    night = "2012-10-22"
    tle_file = "tle.txt"               # relative to the night folder
    catalog_file = "stars.parquet"     # optional local star catalog

    [[stations]]
    id = "feleacu"
    side = "left"                      # its role in a stereo pair
    cospar_id = 1234                   # optional: the COSPAR station number (IOD exports)
    lat_deg = 46.710139
    lon_deg = 23.593539
    height_m = 743.0
    [stations.camera]
    instrume = "Canon EOS 50D"
    telescop = "Celestron C6-NGT"
    width_px = 2352
    height_px = 1568
    focal_px = 79772.22
    shutter_lag_s = 0.0

    [[regions]]
    id = "SAO54449"
    ra_deg = 16.9
    dec_deg = 30.5

    [[schedule]]
    region = "SAO54449"
    start_utc = "2012-10-22T22:21:00"
    end_utc = "2012-10-22T22:24:00"
    exptime_s = 5.0
    cadence_s = 8.0
"""

from __future__ import annotations

import functools
import math
import os
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from ._io import atomic_write
from .errors import ManifestError
from .frames import BAYER_PATTERNS
from .ids import validate_id

__all__ = ["CameraSpec", "StationSpec", "RegionSpec", "ScheduleEntry", "NightManifest",
           "StationFile", "REGION_MATCH_DEG", "read_manifest", "write_manifest",
           "parse_manifest", "parse_station", "read_station_file"]

#: A frame without REGION and outside every scheduled window belongs to the nearest region
#: whose centre is at most this far from its pointing guess.
REGION_MATCH_DEG = 2.0


@dataclass(frozen=True)
class CameraSpec:
    instrume: str = "unknown"
    telescop: str = "unknown"
    width_px: int = 2352
    height_px: int = 1568
    focal_px: float = 79800.0
    shutter_lag_s: float = 0.0
    mirrored: bool = False
    #: sensor data as it comes off the chip (a frame's BAYERPAT, BLKLEVEL, SATURATE win)
    bayer_pattern: str | None = None
    black_level_adu: float | None = None
    saturation_adu: float | None = None
    #: focal_px came from the eq. 1-3 calibration (``skyrange calibrate focal --night
    #: --write-manifest``, or the simulator's truth): calibrate keeps it instead of fitting it
    focal_calibrated: bool = False


@dataclass(frozen=True)
class StationSpec:
    id: str
    lat_deg: float
    lon_deg: float
    height_m: float
    side: str | None = None
    camera: CameraSpec = field(default_factory=CameraSpec)
    #: the station's four-digit COSPAR number, as observers report under (SeeSat-L IOD lines,
    #: columns 17-20); optional: ``skyrange export --format iod`` warns without it
    cospar_id: int | None = None


@dataclass(frozen=True)
class RegionSpec:
    id: str
    ra_deg: float
    dec_deg: float
    width_deg: float | None = None
    height_deg: float | None = None


@dataclass(frozen=True)
class ScheduleEntry:
    region: str
    start_utc: str
    end_utc: str
    exptime_s: float = 5.0
    cadence_s: float = 8.0


@dataclass(frozen=True)
class NightManifest:
    night: str
    stations: tuple[StationSpec, ...]
    regions: tuple[RegionSpec, ...] = ()
    schedule: tuple[ScheduleEntry, ...] = ()
    tle_file: str | None = None
    catalog_file: str | None = None
    description: str = ""

    def station(self, station_id: str) -> StationSpec:
        for st in self.stations:
            if st.id == station_id:
                return st
        raise KeyError(f"night {self.night}: no station {station_id!r} in the manifest "
                       f"(stations: {', '.join(s.id for s in self.stations)})")

    def region(self, region_id: str) -> RegionSpec:
        for r in self.regions:
            if r.id == region_id:
                return r
        raise KeyError(f"night {self.night}: no region {region_id!r} in the manifest")

    def region_of(self, header) -> str | None:
        """The sky region of a frame: its REGION keyword, else the region scheduled at its
        exposure start (several scheduled at once: the one nearest its pointing guess), else
        the region nearest its pointing guess within :data:`REGION_MATCH_DEG`, else None.

        This is how a frame that did not come from skyrange's capture (no REGION keyword)
        is calibrated against the region ingest assigned it in the schedule: the raw bytes
        stay as they came, the assignment lives in night.toml.
        """
        if header.region:
            return header.region
        if not self.regions:
            return None
        ids, units, starts, ends, sched = self._region_index
        t = np.datetime64(header.date_obs.utc.isot, "ms")
        live = sorted({sched[k] for k in np.flatnonzero((starts <= t) & (t < ends))})
        ra, dec = np.radians(header.ra_deg), np.radians(header.dec_deg)
        u = np.array([np.cos(dec) * np.cos(ra), np.cos(dec) * np.sin(ra), np.sin(dec)])
        if len(live) == 1:
            return live[0]
        cos = units @ u if np.all(np.isfinite(u)) else np.zeros(len(ids))
        if live:
            return max(live, key=lambda r: (cos[ids.index(r)], r))
        best = int(np.argmax(cos))
        if np.degrees(np.arccos(np.clip(cos[best], -1.0, 1.0))) <= REGION_MATCH_DEG:
            return ids[best]
        return None

    @functools.cached_property
    def _region_index(self):
        ids = [r.id for r in self.regions]
        ra = np.radians([r.ra_deg for r in self.regions])
        dec = np.radians([r.dec_deg for r in self.regions])
        units = np.stack([np.cos(dec) * np.cos(ra), np.cos(dec) * np.sin(ra), np.sin(dec)], 1)
        starts = np.array([np.datetime64(e.start_utc, "ms") for e in self.schedule],
                          dtype="datetime64[ms]")
        ends = np.array([np.datetime64(e.end_utc, "ms") for e in self.schedule],
                        dtype="datetime64[ms]")
        return ids, units, starts, ends, [e.region for e in self.schedule]

    @property
    def left(self) -> StationSpec:
        return self._side("left", 0)

    @property
    def right(self) -> StationSpec:
        return self._side("right", 1)

    def _side(self, side: str, index: int) -> StationSpec:
        for st in self.stations:
            if st.side == side:
                return st
        if len(self.stations) < 2:
            raise KeyError(f"night {self.night}: a stereo night needs two stations")
        return self.stations[index]

    def to_dict(self) -> dict[str, Any]:
        def clean(d):
            if isinstance(d, dict):
                return {k: clean(v) for k, v in d.items() if v is not None}
            if isinstance(d, (list, tuple)):
                return [clean(v) for v in d]
            return d
        return clean(asdict(self))


def _get(table: dict, key: str, typ, where: str, path, default=...):
    if key not in table:
        if default is ...:
            raise ManifestError(path, f"{where}: missing key {key!r}")
        return default
    value = table[key]
    if typ is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, typ) or (typ in (int, float) and isinstance(value, bool)):
        raise ManifestError(path, f"{where}: key {key!r} must be {typ.__name__}, got {value!r}")
    return value


def _id(value: str, kind: str, where: str, path) -> str:
    try:
        return validate_id(value, kind)
    except ValueError as exc:
        raise ManifestError(path, f"{where}: {exc}") from None


def _range(value: float, lo: float, hi: float, key: str, where: str, path) -> float:
    if not lo <= value <= hi:
        raise ManifestError(path, f"{where}: {key} = {value} outside [{lo}, {hi}]")
    return value


def _camera(cam: dict, cw: str, path) -> CameraSpec:
    focal_px = _get(cam, "focal_px", float, cw, path, None)
    focal_mm = _get(cam, "focal_mm", float, cw, path, None)
    pixel_um = _get(cam, "pixel_um", float, cw, path, None)
    if focal_px is None and (focal_mm is not None or pixel_um is not None):
        if focal_mm is None or pixel_um is None or focal_mm <= 0 or pixel_um <= 0:
            raise ManifestError(path, f"{cw}: give focal_px, or both focal_mm and pixel_um "
                                      "(> 0)")
        focal_px = focal_mm * 1000.0 / pixel_um
    elif focal_px is not None and focal_mm is not None and pixel_um is not None:
        raise ManifestError(path, f"{cw}: give focal_px or focal_mm with pixel_um, not both")
    pattern = _get(cam, "bayer_pattern", str, cw, path, None)
    if pattern is not None and pattern.upper() not in BAYER_PATTERNS:
        raise ManifestError(path, f"{cw}: bayer_pattern must be one of "
                                  f"{', '.join(BAYER_PATTERNS)}, got {pattern!r}")
    camera = CameraSpec(
        instrume=_get(cam, "instrume", str, cw, path, "unknown"),
        telescop=_get(cam, "telescop", str, cw, path, "unknown"),
        width_px=_get(cam, "width_px", int, cw, path, 2352),
        height_px=_get(cam, "height_px", int, cw, path, 1568),
        focal_px=79800.0 if focal_px is None else focal_px,
        shutter_lag_s=_get(cam, "shutter_lag_s", float, cw, path, 0.0),
        mirrored=_get(cam, "mirrored", bool, cw, path, False),
        bayer_pattern=None if pattern is None else pattern.upper(),
        black_level_adu=_get(cam, "black_level_adu", float, cw, path, None),
        saturation_adu=_get(cam, "saturation_adu", float, cw, path, None),
        focal_calibrated=_get(cam, "focal_calibrated", bool, cw, path, False))
    if not (camera.focal_px > 0 and camera.width_px > 0 and camera.height_px > 0):
        raise ManifestError(path, f"{cw}: focal_px, width_px and height_px must be > 0")
    if camera.black_level_adu is not None and not camera.black_level_adu >= 0:
        raise ManifestError(path, f"{cw}: black_level_adu must be >= 0")
    if camera.saturation_adu is not None and not camera.saturation_adu > (
            camera.black_level_adu or 0.0):
        raise ManifestError(path, f"{cw}: saturation_adu must be above the black level")
    return camera


def parse_station(st: object, where: str, path: object) -> StationSpec:
    """One ``[[stations]]`` table (of night.toml or a station file), validated."""
    if not isinstance(st, dict):
        raise ManifestError(path, f"{where}: must be a table")
    camera = _camera(_get(st, "camera", dict, where, path, {}), f"{where}.camera", path)
    side = _get(st, "side", str, where, path, None)
    if side not in (None, "left", "right"):
        raise ManifestError(path, f"{where}: side must be 'left' or 'right', got {side!r}")
    cospar = _get(st, "cospar_id", int, where, path, None)
    if cospar is not None and not 0 < cospar <= 9999:
        raise ManifestError(path, f"{where}: cospar_id must be a station number of at most four "
                                  f"digits (1 to 9999), got {cospar!r}")
    return StationSpec(
        id=_id(_get(st, "id", str, where, path), "station id", where, path),
        lat_deg=_range(_get(st, "lat_deg", float, where, path), -90, 90, "lat_deg", where,
                       path),
        lon_deg=_range(_get(st, "lon_deg", float, where, path), -180, 360, "lon_deg", where,
                       path),
        height_m=_range(_get(st, "height_m", float, where, path), -1000, 10000, "height_m",
                        where, path),
        side=side, camera=camera, cospar_id=cospar)


def parse_manifest(data: dict, path: object = "<night.toml>") -> NightManifest:
    """Validate a parsed TOML document and build the manifest."""
    night = _id(_get(data, "night", str, "top level", path), "night", "top level", path)
    stations = [parse_station(st, f"stations[{i}]", path)
                for i, st in enumerate(_get(data, "stations", list, "top level", path))]
    if not stations:
        raise ManifestError(path, "top level: 'stations' is empty")
    ids = [s.id for s in stations]
    if len(set(ids)) != len(ids):
        raise ManifestError(path, f"stations: duplicate station ids {ids}")
    regions = []
    for i, r in enumerate(_get(data, "regions", list, "top level", path, [])):
        where = f"regions[{i}]"
        if not isinstance(r, dict):
            raise ManifestError(path, f"{where}: must be a table")
        regions.append(RegionSpec(
            id=_id(_get(r, "id", str, where, path), "region id", where, path),
            ra_deg=_range(_get(r, "ra_deg", float, where, path), 0, 360, "ra_deg", where, path),
            dec_deg=_range(_get(r, "dec_deg", float, where, path), -90, 90, "dec_deg", where,
                           path),
            width_deg=_get(r, "width_deg", float, where, path, None),
            height_deg=_get(r, "height_deg", float, where, path, None)))
    region_ids = {r.id for r in regions}
    schedule = []
    for i, e in enumerate(_get(data, "schedule", list, "top level", path, [])):
        where = f"schedule[{i}]"
        if not isinstance(e, dict):
            raise ManifestError(path, f"{where}: must be a table")
        entry = ScheduleEntry(
            region=_get(e, "region", str, where, path),
            start_utc=_get(e, "start_utc", str, where, path),
            end_utc=_get(e, "end_utc", str, where, path),
            exptime_s=_get(e, "exptime_s", float, where, path, 5.0),
            cadence_s=_get(e, "cadence_s", float, where, path, 8.0))
        if entry.region not in region_ids:
            raise ManifestError(path, f"{where}: region {entry.region!r} is not in 'regions'")
        if entry.exptime_s <= 0 or entry.cadence_s < entry.exptime_s:
            raise ManifestError(path, f"{where}: need 0 < exptime_s <= cadence_s")
        if entry.end_utc <= entry.start_utc:
            raise ManifestError(path, f"{where}: end_utc must be after start_utc")
        schedule.append(entry)
    files = {}
    for key in ("tle_file", "catalog_file"):
        value = _get(data, key, str, "top level", path, None)
        if value is not None and (os.path.isabs(value) or ".." in Path(value).parts):
            raise ManifestError(path, f"top level: {key} must be a path inside the night folder, "
                                      f"got {value!r}")
        files[key] = value
    return NightManifest(night=night, stations=tuple(stations), regions=tuple(regions),
                         schedule=tuple(schedule), description=_get(
                             data, "description", str, "top level", path, ""), **files)


def read_manifest(path: str | os.PathLike) -> NightManifest:
    """Read and validate ``night.toml``; errors name the file and the key."""
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ManifestError(path, "file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ManifestError(path, f"not valid TOML: {exc}") from None
    return parse_manifest(data, path)


def write_manifest(path: str | os.PathLike, manifest: NightManifest) -> Path:
    """Write ``night.toml`` atomically (validated by parsing it back first)."""
    doc = manifest.to_dict()
    parse_manifest(doc, path)
    with atomic_write(path, "wb") as fh:
        fh.write(tomli_w.dumps(doc).encode())
    return Path(path)


# --------------------------------------------------------------------------------------------
# Station files: what a station's frames lack
# --------------------------------------------------------------------------------------------

_STATION_KEYS = {"id", "lat_deg", "lon_deg", "height_m", "side", "camera", "cospar_id",
                 "time_source", "time_uncertainty_s", "clock_offset_s", "site_tolerance_km"}
_CAMERA_KEYS = {"instrume", "telescop", "width_px", "height_px", "focal_px", "focal_mm",
                "pixel_um", "shutter_lag_s", "mirrored", "bayer_pattern", "black_level_adu",
                "saturation_adu", "focal_calibrated"}


@dataclass(frozen=True)
class StationFile:
    """A station file: one night.toml ``[[stations]]`` entry as top-level keys (``id``,
    ``lat_deg``, ``lon_deg``, ``height_m``, ``side``, ``[camera]`` with ``focal_px`` or
    ``focal_mm`` and ``pixel_um``), plus how the station's frames are timed.

    ``clock_offset_s`` is the camera clock minus UTC (a camera set to UTC+3 has +10800):
    it is subtracted from every time the station's files give by that clock, i.e. files with
    no TIMESRC of their own. ``time_source`` / ``time_uncertainty_s`` say what that clock is
    (default CAMERA, 1 s): a camera clock is never passed off as GPS time.
    ``site_tolerance_km``: a frame whose site keywords are farther than this from the station
    is reported (the keywords are used), and site matching of frames to stations uses it.
    """

    station: StationSpec
    path: str
    time_source: str | None = None
    time_uncertainty_s: float | None = None
    clock_offset_s: float = 0.0
    focal_given: bool = False
    site_tolerance_km: float = 2.0


def read_station_file(path: str | os.PathLike) -> StationFile:
    """Read and validate a station file; errors name the file and the key."""
    from .frames import TIME_SOURCES

    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ManifestError(path, "station file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(path, f"station file not readable: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ManifestError(path, f"station file is not valid TOML: {exc}") from None
    unknown = sorted(set(data) - _STATION_KEYS)
    if unknown:
        raise ManifestError(path, f"station file: unknown keys {unknown} (known: "
                                  f"{', '.join(sorted(_STATION_KEYS))})")
    cam = data.get("camera", {})
    if isinstance(cam, dict) and sorted(set(cam) - _CAMERA_KEYS):
        raise ManifestError(path, f"station file: unknown [camera] keys "
                                  f"{sorted(set(cam) - _CAMERA_KEYS)} (known: "
                                  f"{', '.join(sorted(_CAMERA_KEYS))})")
    station = parse_station(data, "station file", path)
    where = "station file"
    source = _get(data, "time_source", str, where, path, None)
    if source is not None and source not in TIME_SOURCES:
        raise ManifestError(path, f"{where}: time_source must be one of "
                                  f"{', '.join(TIME_SOURCES)}, got {source!r}")
    unc = _get(data, "time_uncertainty_s", float, where, path, None)
    if unc is not None and not (math.isfinite(unc) and unc >= 0):
        raise ManifestError(path, f"{where}: time_uncertainty_s must be >= 0, got {unc!r}")
    offset = _get(data, "clock_offset_s", float, where, path, 0.0)
    if not (math.isfinite(offset) and abs(offset) <= 2 * 86400):
        raise ManifestError(path, f"{where}: clock_offset_s must be within +/- 2 days, got "
                                  f"{offset!r}")
    tol = _get(data, "site_tolerance_km", float, where, path, 2.0)
    if not (math.isfinite(tol) and tol > 0):
        raise ManifestError(path, f"{where}: site_tolerance_km must be > 0, got {tol!r}")
    focal_given = isinstance(cam, dict) and ("focal_px" in cam or "focal_mm" in cam)
    return StationFile(station=station, path=str(path), time_source=source,
                       time_uncertainty_s=unc, clock_offset_s=offset, focal_given=focal_given,
                       site_tolerance_km=tol)

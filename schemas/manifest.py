"""The night manifest, ``night.toml``: stations, cameras, sky regions, schedule, input files.

Example::

    night = "2012-10-22"
    tle_file = "tle.txt"               # relative to the night folder
    catalog_file = "stars.parquet"     # optional local star catalog

    [[stations]]
    id = "feleacu"
    side = "left"                      # its role in a stereo pair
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

import os
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from ._io import atomic_write
from .errors import ManifestError
from .ids import validate_id

__all__ = ["CameraSpec", "StationSpec", "RegionSpec", "ScheduleEntry", "NightManifest",
           "read_manifest", "write_manifest", "parse_manifest"]


@dataclass(frozen=True)
class CameraSpec:
    instrume: str = "unknown"
    telescop: str = "unknown"
    width_px: int = 2352
    height_px: int = 1568
    focal_px: float = 79800.0
    shutter_lag_s: float = 0.0
    mirrored: bool = False


@dataclass(frozen=True)
class StationSpec:
    id: str
    lat_deg: float
    lon_deg: float
    height_m: float
    side: str | None = None
    camera: CameraSpec = field(default_factory=CameraSpec)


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


def parse_manifest(data: dict, path: object = "<night.toml>") -> NightManifest:
    """Validate a parsed TOML document and build the manifest."""
    night = _id(_get(data, "night", str, "top level", path), "night", "top level", path)
    stations = []
    for i, st in enumerate(_get(data, "stations", list, "top level", path)):
        where = f"stations[{i}]"
        if not isinstance(st, dict):
            raise ManifestError(path, f"{where}: must be a table")
        cam = _get(st, "camera", dict, where, path, {})
        cw = f"{where}.camera"
        camera = CameraSpec(
            instrume=_get(cam, "instrume", str, cw, path, "unknown"),
            telescop=_get(cam, "telescop", str, cw, path, "unknown"),
            width_px=_get(cam, "width_px", int, cw, path, 2352),
            height_px=_get(cam, "height_px", int, cw, path, 1568),
            focal_px=_get(cam, "focal_px", float, cw, path, 79800.0),
            shutter_lag_s=_get(cam, "shutter_lag_s", float, cw, path, 0.0),
            mirrored=_get(cam, "mirrored", bool, cw, path, False))
        if camera.focal_px <= 0 or camera.width_px <= 0 or camera.height_px <= 0:
            raise ManifestError(path, f"{cw}: focal_px, width_px and height_px must be > 0")
        side = _get(st, "side", str, where, path, None)
        if side not in (None, "left", "right"):
            raise ManifestError(path, f"{where}: side must be 'left' or 'right', got {side!r}")
        stations.append(StationSpec(
            id=_id(_get(st, "id", str, where, path), "station id", where, path),
            lat_deg=_range(_get(st, "lat_deg", float, where, path), -90, 90, "lat_deg", where,
                           path),
            lon_deg=_range(_get(st, "lon_deg", float, where, path), -180, 360, "lon_deg", where,
                           path),
            height_m=_get(st, "height_m", float, where, path),
            side=side, camera=camera))
    if not stations:
        raise ManifestError(path, "top level: 'stations' is empty")
    ids = [s.id for s in stations]
    if len(set(ids)) != len(ids):
        raise ManifestError(path, f"stations: duplicate station ids {ids}")
    regions = []
    for i, r in enumerate(_get(data, "regions", list, "top level", path, [])):
        where = f"regions[{i}]"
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

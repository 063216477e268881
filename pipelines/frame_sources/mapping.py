"""A frame's header mapped to the raw frame contract: each concern's keywords read by its own
module (:mod:`.image`, :mod:`.times`, :mod:`.site`, :mod:`.pointing`, :mod:`.optics`,
:mod:`.sensor`), composed here, with what the file lacks from the station files."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from schemas import FrameError, FrameHeader, StationFile
from schemas.frames import parse_header

from .image import ImageFormat, image_format
from .optics import frame_focal
from .pointing import frame_pointing, wcs_centre
from .sensor import sensor_levels
from .site import site_and_station
from .times import exposure_time, frame_time
from .values import frame_id_from_name, id_keyword

__all__ = ["MappedFrame", "map_header"]

_LIGHTS = {"LIGHT", "LIGHT FRAME", "OBJECT", "SCIENCE", "LIGHTFRAME"}
_NOT_LIGHTS = ("DARK", "FLAT", "BIAS", "ZERO", "OFFSET")


@dataclass
class MappedFrame:
    """A file's header mapped to the contract, with all its problems and notes."""

    header: FrameHeader | None
    problems: list[str]
    notes: list[str]
    is_contract: bool = False  # already follows the contract: copied byte for byte
    station_file: StationFile | None = None
    fmt: ImageFormat | None = None  # a FITS file's image format (None: a camera file)
    shape: tuple[int, int] | None = None  # (rows, columns)


def _image(header: Mapping, camera: Mapping | None, problems: list[str], notes: list[str]
           ) -> tuple[ImageFormat | None, tuple[int, int] | None]:
    """A FITS file's image format (None for a camera file) and the image's (rows, columns)."""
    if camera is not None:
        return None, camera.get("shape")
    fmt = image_format(header)
    problems.extend(fmt.problems)
    if fmt.conversion:
        notes.append(f"image: {fmt.conversion}")
    return fmt, fmt.shape


def _check_light(header: Mapping, camera: Mapping | None, problems: list[str],
                 notes: list[str]) -> None:
    """IMAGETYP (FRAME, OBSTYPE): lights are ingested; darks, flats, biases are not."""
    g = header.get
    imagetyp = g("IMAGETYP", g("FRAME", g("OBSTYPE")))
    if imagetyp is None:
        if camera is None:
            notes.append("no IMAGETYP: taken as a light frame")
    elif not isinstance(imagetyp, str) or imagetyp.strip().upper() not in _LIGHTS:
        kind = str(imagetyp).strip().upper()
        what = next((k.lower() for k in _NOT_LIGHTS if k in kind), None)
        problems.append(f"IMAGETYP {imagetyp!r}: " + (f"a {what} frame, not a light"
                                                        if what else "not a light frame"))


def _as_contract(header: Mapping, path: object, camera: Mapping | None,
                 fmt: ImageFormat | None) -> tuple[FrameHeader | None, bool]:
    """The header as the contract reads it (None if it does not follow it), and whether the
    file is a contract frame as it is (copied byte for byte)."""
    if camera is not None:
        return None, False
    try:
        contract = parse_header(header, path)
    except FrameError:
        return None, False
    return contract, fmt is not None and not fmt.problems and fmt.conversion is None


def _ids(header: Mapping, path: object, problems: list[str]) -> tuple[str | None, str | None]:
    """(frame id, region): FRAMEID, else the file's name; REGION, else None."""
    fid = id_keyword(header, "FRAMEID", problems)
    if fid is None and not any(p.startswith("FRAMEID") for p in problems):
        fid = frame_id_from_name(Path(str(path)))  # none given: the file's name
    return fid, id_keyword(header, "REGION", problems)


def _names(header: Mapping, camera: Mapping | None, cam) -> tuple[str, str]:
    """(INSTRUME, TELESCOP): the keywords, else the camera file's model, else the station
    file's camera, else 'unknown'."""
    g = header.get
    instrume = g("INSTRUME") if isinstance(g("INSTRUME"), str) and g("INSTRUME").strip() else (
        camera.get("model") if camera is not None and camera.get("model") else
        (cam.instrume if cam is not None else "unknown"))
    telescop = g("TELESCOP") if isinstance(g("TELESCOP"), str) and g("TELESCOP").strip() else (
        cam.telescop if cam is not None else "unknown")
    return instrume, telescop


def map_header(header: Mapping, *, path: object, folder_parts: Sequence[str] = (),
               stations: Sequence[StationFile] = (), pointing: tuple[float, float] | None = None,
               camera: Mapping | None = None) -> MappedFrame:
    """Map a frame's header (FITS cards, or a camera file's metadata in ``camera``) to the
    contract, taking what it lacks from ``stations``; every problem is listed.

    ``camera`` (for camera raw/JPEG/TIFF files): ``camera_time`` (naive datetime by the camera
    clock), ``exptime_s``, ``bayer_pattern``, ``black_level_adu``, ``white_level_adu``,
    ``model``, ``shape``; ``header`` is then empty.
    """
    problems: list[str] = []
    notes: list[str] = []
    fmt, shape = _image(header, camera, problems, notes)
    _check_light(header, camera, problems, notes)
    contract, is_contract = _as_contract(header, path, camera, fmt)
    exptime = exposure_time(header, camera, problems)
    site, sid, sfile, how = site_and_station(header, folder_parts, stations, problems, notes)
    start, time_key, time_source, time_unc = frame_time(header, camera, exptime, sfile,
                                                        problems, notes)
    wcs = wcs_centre(header, shape)  # (ra, dec, focal_px) at the centre, or NaNs
    ra, dec, pointing_key = frame_pointing(header, wcs, pointing, problems, notes)
    focal, focal_key = frame_focal(header, wcs, sfile, problems, notes)
    cam = sfile.station.camera if sfile is not None else None
    bayer, black, saturate = sensor_levels(header, camera, cam, problems, notes)
    fid, region = _ids(header, path, problems)
    instrume, telescop = _names(header, camera, cam)
    if is_contract and not problems:
        return MappedFrame(contract, [], notes, is_contract=True, station_file=sfile, fmt=fmt,
                           shape=shape)
    if problems:
        return MappedFrame(None, problems, notes, station_file=sfile, fmt=fmt, shape=shape)
    header_out = FrameHeader(
        station=sid, frame_id=fid, date_obs=start, exptime_s=float(exptime),
        lat_deg=float(site[0]), lon_deg=float(site[1]), height_m=float(site[2]),
        ra_deg=float(ra), dec_deg=float(dec), focal_px=float(focal), time_source=time_source,
        time_unc_s=float(time_unc), instrume=str(instrume).strip() or "unknown",
        telescop=str(telescop).strip() or "unknown", region=region,
        bayer_pattern=bayer, black_level_adu=None if black is None else float(black),
        saturate_adu=None if saturate is None else float(saturate))
    notes.insert(0, f"mapped to the contract: time from {time_key}, pointing from "
                    f"{pointing_key}, focal length from {focal_key}, station {sid} from {how}")
    return MappedFrame(header_out, [], notes, station_file=sfile, fmt=fmt, shape=shape)

"""The raw frame contract (DESIGN.md): every capture program and the simulator write this.

Primary HDU (or, tile-compressed, the first extension): a 2-D grayscale image, uint8, uint16
(BZERO 32768) or float32, with the keywords of :data:`REQUIRED_KEYWORDS`; the pointing guess
(:data:`POINTING_KEYWORDS`, RA and DEC) is optional, both or neither: a frame without one is
solved blind. Sensor keywords (:data:`SENSOR_KEYWORDS`) are optional.
"""

from __future__ import annotations

import functools
import math
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from astropy import units as u
from astropy.coordinates import EarthLocation
from astropy.io import fits
from astropy.time import Time

from ._io import atomic_write
from .errors import FrameError
from .fits_plain import check_length, plain_cards, plain_header, plain_image
from .ids import validate_id

__all__ = ["REQUIRED_KEYWORDS", "POINTING_KEYWORDS", "SENSOR_KEYWORDS", "TIME_SOURCES",
           "BAYER_PATTERNS", "FrameHeader", "read_raw_frame", "read_raw_header", "write_raw_frame",
           "open_fits", "image_hdu"]

#: keyword -> (python type, meaning)
REQUIRED_KEYWORDS: dict[str, tuple[type, str]] = {
    "DATE-OBS": (str, "exposure start, ISO 8601 UTC"),
    "TIMESYS": (str, "time scale, must be UTC"),
    "EXPTIME": (float, "exposure time [s]"),
    "STATION": (str, "station id"),
    "OBSGEO-B": (float, "geodetic latitude [deg]"),
    "OBSGEO-L": (float, "geodetic longitude [deg east]"),
    "OBSGEO-H": (float, "height above WGS84 ellipsoid [m]"),
    "FOCALPX": (float, "focal length [px]"),
    "FRAMEID": (str, "frame id, unique in night and station"),
    "TIMESRC": (str, "GPS-PPS, GPS-NMEA, NTP, CAMERA or SIM"),
    "TIMEUNC": (float, "time uncertainty [s]"),
    "INSTRUME": (str, "camera"),
    "TELESCOP": (str, "telescope"),
    "IMAGETYP": (str, "must be LIGHT"),
}

#: Where a frame's time comes from. CAMERA: the camera's (or capture computer's) own clock,
#: corrected by the station file's clock offset; never passed off as GPS time.
TIME_SOURCES = ("GPS-PPS", "GPS-NMEA", "NTP", "CAMERA", "SIM")

#: The pointing guess, optional (both or neither): without one a frame is solved blind.
POINTING_KEYWORDS: dict[str, tuple[type, str]] = {
    "RA": (float, "guess of the ICRS RA of the centre [deg]"),
    "DEC": (float, "guess of the ICRS Dec of the centre [deg]"),
}

#: Optional keywords of sensor data as it came off the chip: keyword -> meaning.
SENSOR_KEYWORDS: dict[str, str] = {
    "BAYERPAT": "mosaic of pixels (0,0) (0,1) (1,0) (1,1)",
    "BLKLEVEL": "black level of the raw data [ADU]",
    "SATURATE": "saturation level of the raw data [ADU]",
}
BAYER_PATTERNS = ("RGGB", "BGGR", "GRBG", "GBRG")
_ALLOWED_DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32))
_ISO = re.compile(r"^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(\.\d+)?\Z")


@dataclass(frozen=True)
class FrameHeader:
    """The parsed header of a raw frame: what every stage needs to know about it."""

    station: str
    frame_id: str
    date_obs: Time
    exptime_s: float
    lat_deg: float
    lon_deg: float
    height_m: float
    ra_deg: float  # NaN: no pointing guess (the frame is solved blind)
    dec_deg: float
    focal_px: float
    time_source: str
    time_unc_s: float
    instrume: str
    telescop: str
    region: str | None = None
    imagetyp: str = "LIGHT"
    bayer_pattern: str | None = None
    black_level_adu: float | None = None
    saturate_adu: float | None = None

    @functools.cached_property
    def t_mid(self) -> Time:
        """Mid-exposure time (UTC): the epoch the geometry uses. Computed once per header
        (astropy's arithmetic takes ~0.3 ms; stages ask for it per frame, again and again)."""
        return self.date_obs + (self.exptime_s / 2.0) * u.s

    @property
    def has_pointing(self) -> bool:
        """Whether the frame carries a pointing guess (RA/DEC)."""
        return math.isfinite(self.ra_deg) and math.isfinite(self.dec_deg)

    @property
    def location(self) -> EarthLocation:
        """The station as an astropy EarthLocation (WGS84)."""
        return EarthLocation.from_geodetic(self.lon_deg * u.deg, self.lat_deg * u.deg,
                                           self.height_m * u.m, ellipsoid="WGS84")

    def to_cards(self) -> fits.Header:
        """The header keywords of the contract, with comments."""
        h = fits.Header()
        date = self.date_obs.utc.isot
        values = {
            "DATE-OBS": date, "TIMESYS": "UTC", "EXPTIME": float(self.exptime_s),
            "STATION": self.station, "OBSGEO-B": float(self.lat_deg),
            "OBSGEO-L": float(self.lon_deg), "OBSGEO-H": float(self.height_m),
            "FOCALPX": float(self.focal_px), "FRAMEID": self.frame_id,
            "TIMESRC": self.time_source, "TIMEUNC": float(self.time_unc_s),
            "INSTRUME": self.instrume, "TELESCOP": self.telescop, "IMAGETYP": self.imagetyp,
        }
        for key, value in values.items():
            h[key] = (value, REQUIRED_KEYWORDS[key][1])
        if self.has_pointing:
            for key, value in (("RA", self.ra_deg), ("DEC", self.dec_deg)):
                h[key] = (float(value), POINTING_KEYWORDS[key][1])
        if self.region is not None:
            h["REGION"] = (self.region, "sky region of the manifest")
        for key, value in (("BAYERPAT", self.bayer_pattern), ("BLKLEVEL", self.black_level_adu),
                           ("SATURATE", self.saturate_adu)):
            if value is not None:
                h[key] = (value, SENSOR_KEYWORDS[key])
        return h


def _keyword(header: fits.Header, key: str, path: object):
    typ, _ = REQUIRED_KEYWORDS.get(key) or POINTING_KEYWORDS[key]
    if key not in header:
        raise FrameError(path, f"missing keyword {key}")
    value = header[key]
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise FrameError(path, f"keyword {key} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise FrameError(path, f"keyword {key} is not finite: {value!r}")
        return value
    if not isinstance(value, str):
        raise FrameError(path, f"keyword {key} must be a string, got {value!r}")
    return value.strip()


def parse_header(header: fits.Header, path: object = "<header>") -> FrameHeader:
    """Validate the contract's keywords in ``header`` and return the parsed header."""
    v = {key: _keyword(header, key, path) for key in REQUIRED_KEYWORDS}
    given = [key for key in POINTING_KEYWORDS if key in header]
    if len(given) == 1:
        raise FrameError(path, f"keyword {given[0]} without "
                               f"{'DEC' if given[0] == 'RA' else 'RA'}: give both or neither")
    v.update({key: _keyword(header, key, path) if given else math.nan
              for key in POINTING_KEYWORDS})
    if v["TIMESYS"].upper() != "UTC":
        raise FrameError(path, f"keyword TIMESYS must be 'UTC', got {v['TIMESYS']!r}")
    if v["IMAGETYP"].upper() != "LIGHT":
        raise FrameError(path, f"keyword IMAGETYP must be 'LIGHT', got {v['IMAGETYP']!r}")
    if not _ISO.match(v["DATE-OBS"]):
        raise FrameError(path, f"keyword DATE-OBS is not ISO 8601 (YYYY-MM-DDThh:mm:ss[.s]): "
                               f"{v['DATE-OBS']!r}")
    try:
        date_obs = Time(v["DATE-OBS"], format="isot", scale="utc", precision=6)
    except ValueError as exc:
        raise FrameError(path, f"keyword DATE-OBS is not a valid time: {exc}") from None
    if v["TIMESRC"] not in TIME_SOURCES:
        raise FrameError(path, f"keyword TIMESRC must be one of {', '.join(TIME_SOURCES)}, "
                               f"got {v['TIMESRC']!r}")
    checks = [("EXPTIME", v["EXPTIME"] > 0, "must be > 0"),
              ("OBSGEO-B", -90 <= v["OBSGEO-B"] <= 90, "must be within [-90, 90]"),
              ("OBSGEO-L", -360 <= v["OBSGEO-L"] <= 360, "must be within [-360, 360]"),
              ("RA", not given or -360 <= v["RA"] <= 360, "must be within [0, 360)"),
              ("DEC", not given or -90 <= v["DEC"] <= 90, "must be within [-90, 90]"),
              ("FOCALPX", v["FOCALPX"] > 0, "must be > 0"),
              ("TIMEUNC", v["TIMEUNC"] >= 0, "must be >= 0")]
    for key, ok, what in checks:
        if not ok:
            raise FrameError(path, f"keyword {key} {what}, got {v[key]!r}")
    try:
        station = validate_id(v["STATION"], "STATION")
        frame_id = validate_id(v["FRAMEID"], "FRAMEID")
        region = header.get("REGION")
        region = validate_id(region.strip(), "REGION") if isinstance(region, str) else None
    except ValueError as exc:
        raise FrameError(path, f"keyword {exc}") from None
    sensor = _sensor_keywords(header, path)
    return FrameHeader(
        station=station, frame_id=frame_id, date_obs=date_obs, exptime_s=v["EXPTIME"],
        lat_deg=v["OBSGEO-B"], lon_deg=v["OBSGEO-L"], height_m=v["OBSGEO-H"],
        ra_deg=v["RA"] % 360.0, dec_deg=v["DEC"], focal_px=v["FOCALPX"],
        time_source=v["TIMESRC"], time_unc_s=v["TIMEUNC"], instrume=v["INSTRUME"],
        telescop=v["TELESCOP"], region=region, imagetyp=v["IMAGETYP"].upper(), **sensor)


def _sensor_keywords(header, path: object) -> dict:
    """BAYERPAT, BLKLEVEL and SATURATE, when present (all optional)."""
    out: dict = {}
    pattern = header.get("BAYERPAT")
    if pattern is not None:
        if not isinstance(pattern, str) or pattern.strip().upper() not in BAYER_PATTERNS:
            raise FrameError(path, f"keyword BAYERPAT must be one of {', '.join(BAYER_PATTERNS)}"
                                   f", got {pattern!r}")
        out["bayer_pattern"] = pattern.strip().upper()
    for key, name, ok in (("BLKLEVEL", "black_level_adu", lambda x: x >= 0),
                          ("SATURATE", "saturate_adu", lambda x: x > 0)):
        value = header.get(key)
        if value is None:
            continue
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or not math.isfinite(value) or not ok(value)):
            raise FrameError(path, f"keyword {key} must be a finite number "
                                   f"{'>= 0' if key == 'BLKLEVEL' else '> 0'}, got {value!r}")
        out[name] = float(value)
    return out


def _data_bytes(hdu) -> int:
    """Bytes the HDU's header announces for its data (without the padding to 2880)."""
    if isinstance(hdu, fits.CompImageHDU):  # a binary table (and heap) on disk
        return int(hdu.fileinfo()["datSpan"])
    h = hdu.header
    axes = [int(h.get(f"NAXIS{i + 1}", 0)) for i in range(int(h.get("NAXIS", 0)))]
    return abs(int(h.get("BITPIX", 8))) // 8 * math.prod(axes) if axes else 0


def image_hdu(hdul: fits.HDUList, path: object):
    """The HDU holding the image (the primary, or the first extension with data, compressed
    or not); a FrameError if there is none or the file is cut short."""
    for hdu in hdul:
        if isinstance(hdu, fits.CompImageHDU) or (
                isinstance(hdu, (fits.PrimaryHDU, fits.ImageHDU)) and hdu.header.get("NAXIS", 0)):
            need = hdu.fileinfo()["datLoc"] + _data_bytes(hdu)
            size = Path(path).stat().st_size if isinstance(path, (str, os.PathLike)) else None
            if size is not None:
                check_length(path, size, need)
            return hdu
    size = Path(path).stat().st_size if isinstance(path, (str, os.PathLike)) else 0
    if size % 2880:
        raise FrameError(path, f"no image HDU: truncated (the file has {size} bytes, not whole "
                               "2880-byte FITS blocks)")
    raise FrameError(path, "no image HDU (primary and extensions hold no data)")


def open_fits(path: str | os.PathLike):
    """The file's HDUs, read whole; a FrameError if it is missing or no FITS file."""
    try:
        with warnings.catch_warnings():
            # truncation is reported by image_hdu as a FrameError, not as a log warning
            warnings.filterwarnings("ignore", message="File may have been truncated")
            return fits.open(path, memmap=False, lazy_load_hdus=False)
    except FileNotFoundError:
        raise FrameError(path, "file not found") from None
    except (OSError, ValueError, TypeError) as exc:
        raise FrameError(path, f"not a readable FITS file: {exc}") from None


def read_raw_header(path: str | os.PathLike) -> FrameHeader:
    """Parse and validate only the header of a raw frame (plain or tile-compressed)."""
    try:
        values = plain_header(path)
    except FileNotFoundError:
        raise FrameError(path, "file not found") from None
    except (IsADirectoryError, PermissionError) as exc:
        raise FrameError(path, f"not a readable FITS file: {exc}") from None
    if values is not None:
        return parse_header(values, path)
    with open_fits(path) as hdul:
        return parse_header(image_hdu(hdul, path).header, path)


def read_raw_frame(path: str | os.PathLike) -> tuple[np.ndarray, FrameHeader]:
    """Read a raw frame: the image (2-D, native byte order) and its validated header.

    Raises
    ------
    FrameError
        Unreadable file, no image, wrong dimensionality or type, or a keyword of the contract
        missing or invalid; the message names the file and the keyword.
    """
    plain = _plain_frame(path)
    if plain is not None:
        return plain
    with open_fits(path) as hdul:
        hdu = image_hdu(hdul, path)
        header = parse_header(hdu.header, path)
        try:
            data = hdu.data
        except (OSError, ValueError, TypeError) as exc:
            raise FrameError(path, f"corrupt image data: {exc}") from None
        if data is None or data.ndim != 2:
            raise FrameError(path, f"image must be 2-D grayscale, got shape "
                                   f"{None if data is None else data.shape}")
        image = np.ascontiguousarray(data, dtype=data.dtype.newbyteorder("="))
    if image.dtype not in _ALLOWED_DTYPES:
        raise FrameError(path, f"image type {image.dtype} not allowed (uint8, uint16, float32)")
    return image, header


def _plain_frame(path) -> tuple[np.ndarray, FrameHeader] | None:
    """:func:`read_raw_frame` of a plain frame without astropy (:mod:`.fits_plain`, the same
    pixels and header, a fifth of the time), or None: astropy then reads it, and reports
    whatever is wrong with it."""
    if not isinstance(path, (str, os.PathLike)):
        return None
    try:
        cards = plain_cards(path)
        image = None if cards is None else plain_image(path, *cards)
    except (OSError, ValueError, FrameError):
        return None
    if image is None:
        return None
    return image, parse_header(cards[0], path)


def write_raw_frame(path: str | os.PathLike, image: np.ndarray, header: FrameHeader,
                    *, compress: bool = False, extra: fits.Header | None = None) -> Path:
    """Write a raw frame atomically, as the contract says: the image in the primary HDU.

    Uncompressed by default: a 2352 x 1568 frame then reads in about 1 ms, against about 30 ms
    to decode the Rice-compressed one (half the size), and the night pipeline reads every frame
    twice (star matching, differencing). ``compress=True`` trades that for disk: integer
    images use Rice (lossless), float32 images GZIP_2 without quantisation (Rice on floats
    would quantise, i.e. lose data). The reader takes both.
    """
    image = np.asarray(image)
    if image.ndim != 2 or image.dtype not in _ALLOWED_DTYPES:
        raise FrameError(path, f"image must be 2-D uint8, uint16 or float32, got "
                               f"{image.dtype} {image.shape}")
    cards = header.to_cards()
    if extra is not None:
        for card in extra.cards:
            if card.keyword not in cards:
                cards.append(card)
    if compress:
        # Tiles of 16 rows: astropy decodes tile by tile in Python, so one-row tiles (its
        # default) cost twice the reading time for no gain in size.
        tile = (min(16, image.shape[0]), image.shape[1])
        kw = ({"compression_type": "GZIP_2", "quantize_level": 0.0}
              if image.dtype == np.float32 else {"compression_type": "RICE_1"})
        kw["tile_shape"] = tile
        hdul = fits.HDUList([fits.PrimaryHDU(), fits.CompImageHDU(image, header=cards, **kw)])
    else:
        hdul = fits.HDUList([fits.PrimaryHDU(image, header=cards)])
    with atomic_write(path, "wb") as fh:
        hdul.writeto(fh, output_verify="exception", checksum=False)
    return Path(path)

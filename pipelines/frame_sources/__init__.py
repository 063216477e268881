"""What observers bring, mapped to the raw frame contract (DESIGN.md, "Real frames").

Capture programs (N.I.N.A., Ekos/INDI, SharpCap, MaxIm DL, APT, POCS, ...) write FITS with
keywords of their own; camera files (raw, JPEG, TIFF) carry EXIF and no site at all. This package
reads what a file says, takes what it lacks from the station's station file, and returns the
contract header with *every* problem found (not only the first), so an observer fixes a folder
in one round. Pure functions: no file is written here. One module per concern: the image
(:mod:`.image`), time (:mod:`.times`), site and station (:mod:`.site`), pointing and WCS
(:mod:`.pointing`), focal length (:mod:`.optics`), sensor levels (:mod:`.sensor`), composed by
:func:`map_header` (:mod:`.mapping`).

Which keyword feeds what (first found wins; the README has this table for users):

============  ==========================================================================
contract      read from
============  ==========================================================================
DATE-OBS      DATE-OBS / DATE-BEG (exposure start; ISO 8601, or the old DD/MM/YY with
              TIME-OBS / UT / UTSTART), else DATE-AVG / MJD-AVG (mid-exposure) minus half the
              exposure, else MJD-OBS; TIMESYS UTC (TT, TAI, GPS converted); camera files: EXIF
              DateTimeOriginal. Times by a camera clock have the station's clock_offset_s
              subtracted.
EXPTIME       EXPTIME, EXPOSURE, EXP_TIME; camera files: EXIF ExposureTime
site          OBSGEO-B/L/H, SITELAT/SITELONG/SITEELEV, LAT-OBS/LONG-OBS/ELEV-OBS,
              OBSGEO-X/Y/Z (m); else the station file
RA, DEC       the frame's WCS at the image centre (CRVAL/CRPIX/CD or PC), RA/DEC (deg, or
              sexagesimal strings: RA in hours), OBJCTRA/OBJCTDEC (sexagesimal), RA-MNT/DEC-MNT;
              an EQUINOX other than 2000 is precessed (FK5) to ICRS; else ``--pointing``
FOCALPX       FOCALPX, else the WCS's pixel scale, else FOCALLEN (mm) over XPIXSZ (um, binned)
              or PIXSIZE1 x XBINNING, else the station file's camera
STATION       STATION; else the station file whose site is within its tolerance of the site
              keywords; else the station file named like a folder the file is in; else the
              only station file
TIMESRC/UNC   TIMESRC / TIMEUNC; else the station file's time_source / time_uncertainty_s;
              else CAMERA, 1 s
BAYERPAT      BAYERPAT, COLORTYP, a FILTER that is a mosaic (RGGB, ...), shifted by
              XBAYROFF/YBAYROFF (BAYOFFX/BAYOFFY); camera raws: LibRaw's pattern
BLKLEVEL      BLKLEVEL, else minus PEDESTAL (MaxIm: added to get zero-based ADU); camera raws:
              LibRaw's black level; else the station file's black_level_adu. OFFSET is a camera
              setting in its own units, not ADU: not used.
SATURATE      SATURATE; camera raws: LibRaw's white level; else the station file's
              saturation_adu
FRAMEID       FRAMEID, else the file name (made a valid id)
INSTRUME ...  INSTRUME, TELESCOP; else the station file's camera
IMAGETYP      LIGHT, 'Light Frame', OBJECT, SCIENCE are lights; darks, flats, biases are
              skipped; absent: taken as a light
============  ==========================================================================
"""

from .image import ImageFormat, contract_image, image_format
from .mapping import MappedFrame, map_header
from .site import site_distance_km
from .times import DEFAULT_TIME_UNCERTAINTY_S, MAX_EXPTIME_S
from .values import frame_id_from_name

__all__ = ["MappedFrame", "ImageFormat", "image_format", "map_header", "frame_id_from_name",
           "contract_image", "site_distance_km", "DEFAULT_TIME_UNCERTAINTY_S",
           "MAX_EXPTIME_S"]

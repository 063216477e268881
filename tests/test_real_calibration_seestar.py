"""A smart telescope's frames calibrate (issue 15): a ZWO Seestar S50's raw Bayer (GRBG) frames
of NGC 7023, 1080 x 1920 at 2.39"/px, against the embedded Gaia catalog (G < 10), with the
defaults. The field is sparse for that catalog (four to seven stars in 0.9 square degrees)
and the alt-az mount turns it (58 deg on the plate-solved frames), so the region's box and
the blind solve's 4-star patterns both miss; the sparse fallback (triangles of the blind
stars around the guess, roll and scale free) solves it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from astropy.io import fits
from astropy.wcs import WCS

from algorithms.astrometry.wcs import wcs_from_row
from pipelines.ingest import ingest_folder
from pipelines.night import run_nights
from schemas import Archive, read_table
from stages.catalog.stage import CatalogStage
from stages.starmatch.stage import CalibrateStage

REAL = Path(__file__).resolve().parents[2] / "shared" / "testdata" / "real" / "seestar"
pytestmark = [pytest.mark.skipif(not REAL.is_dir(), reason="../shared/testdata/real is absent "
                                 "(real frames are not in the repository)"),
              pytest.mark.filterwarnings("ignore::astropy.wcs.FITSFixedWarning")]
SOLVED = "*20240730*.fit"  # two 10 s frames, 11 s apart, each with ASTAP's TAN solution
UNSOLVED = "*20250630*.fit"  # two 20 s frames of the next year, no solution
WCS_KEYS = ("WCSAXES", "CRPIX1", "CRPIX2", "PC1_1", "PC1_2", "PC2_1", "PC2_2", "CDELT1",
            "CDELT2", "CUNIT1", "CUNIT2", "CTYPE1", "CTYPE2", "CRVAL1", "CRVAL2", "LONPOLE",
            "LATPOLE", "MJDREF", "RADESYS", "EQUINOX")


def _calibrate(tmp_path: Path, pattern: str, night: str, *, strip_wcs: bool = False,
               catalog: Path | None = None):
    """Ingest the frames matching ``pattern`` with a station file that gives only the site's
    time source (the focal length is the lens data of the header: 250 mm, 2.9 um, 0.8 % off),
    then run the catalog and calibrate stages."""
    station = tmp_path / "s50.toml"
    station.write_text('id = "s50"\nlat_deg = 32.8965\nlon_deg = -79.7625\nheight_m = 5.0\n'
                       'time_source = "NTP"\ntime_uncertainty_s = 0.5\n')
    folder = tmp_path / "in"
    folder.mkdir()
    for p in sorted(REAL.glob(pattern)):
        if not strip_wcs:
            (folder / p.name).symlink_to(p)
            continue
        with fits.open(p) as hdul:  # the only pointing left is the target's RA / DEC
            header = hdul[0].header.copy()
            for key in WCS_KEYS:
                header.remove(key, ignore_missing=True)
            fits.PrimaryHDU(hdul[0].data, header).writeto(folder / p.name)
    archive = Archive(tmp_path / "archive")
    ingest_folder(archive, folder, night, stations=[station], catalog=catalog)
    (report,) = run_nights(archive, [night], stages=[CatalogStage, CalibrateStage])
    assert report.error is None
    cal = read_table("calibrations", archive.path("calibrations", night=night)).to_pandas()
    return cal.set_index("frame_id")


def _offsets_from_astap(row, frame_id: str) -> np.ndarray:
    """Pixel distance between our solution and the file's own (ASTAP) at the centre and 10 px
    inside each corner."""
    theirs = WCS(fits.getheader(REAL / f"{frame_id}.fit"))
    ours = wcs_from_row(row)
    pts = np.array([[539.5, 959.5], [10, 10], [1069, 10], [10, 1909], [1069, 1909]])
    ra, dec = ours.all_pix2world(pts[:, 0], pts[:, 1], 0)
    x, y = theirs.all_world2pix(ra, dec, 0)
    return np.hypot(x - pts[:, 0], y - pts[:, 1])


def test_the_plate_solved_frames_calibrate_and_agree_with_their_own_solution(tmp_path):
    cal = _calibrate(tmp_path, SOLVED, "2024-07-30")
    assert list(cal.status) == ["ok", "ok"], list(cal.reason)
    assert list(cal["mode"]) == ["sparse", "warm"]  # the second follows the first
    assert (cal.rms_px <= 0.15).all(), list(cal.rms_px)
    for frame_id, row in cal.iterrows():
        d = _offsets_from_astap(row, frame_id)
        assert d.max() < 0.5, (frame_id, d)  # centre and corners


def test_without_their_solution_they_calibrate_from_the_targets_coordinates(tmp_path):
    """RA / DEC are the target's (0.09 deg from the frame centre), the roll is unknown and
    the focal length is the lens data's: the same solution as with the file's WCS."""
    cal = _calibrate(tmp_path, SOLVED, "2024-07-30", strip_wcs=True)
    assert list(cal.status) == ["ok", "ok"], list(cal.reason)
    assert 206264.8 / cal.focal_px.mean() == pytest.approx(2.374, abs=0.002)  # ASTAP: 2.3742
    for frame_id, row in cal.iterrows():
        assert _offsets_from_astap(row, frame_id).max() < 0.5


def test_a_field_with_too_few_catalog_stars_says_so(tmp_path):
    """The next year's frames are centred on HD 200775: four stars of G < 10 fall in them,
    under the six a calibration needs; the reason names the remedy."""
    cal = _calibrate(tmp_path, UNSOLVED, "2025-06-29")
    assert list(cal.status) == ["no match", "no match"]
    assert all("too few stars in this field" in r and "--catalog" in r for r in cal.reason)


def test_with_a_deeper_catalog_the_sparse_field_calibrates(tmp_path):
    """A deeper local catalog wins over the embedded one: the 2024 frame's own sources to
    about G 11, placed on the sky by its ASTAP solution (a stand-in for a deeper catalog of
    that field; the sky did not move in a year to within a pixel), calibrate the 2025
    frames."""
    from test_starmatch_blind import real_sources

    first = sorted(REAL.glob(SOLVED))[0]
    xy, flux, header, _ = real_sources(first, n=60)
    ra, dec = WCS(header).all_pix2world(xy[:, 0], xy[:, 1], 0)
    mag = 7.18 - 2.5 * np.log10(flux / flux[0])  # the brightest is HD 200775, G 7.18
    csv = tmp_path / "deeper.csv"
    csv.write_text("ra_deg,dec_deg,mag\n" + "".join(
        f"{a:.7f},{d:.7f},{m:.2f}\n" for a, d, m in zip(ra, dec, mag, strict=True)))
    cal = _calibrate(tmp_path, UNSOLVED, "2025-06-29", catalog=csv)
    assert list(cal.status) == ["ok", "ok"], list(cal.reason)
    # the stand-in's places carry its own centroid and plate-solution errors (~0.15 px)
    assert (cal.stars_used >= 25).all() and (cal.rms_px <= 0.3).all(), list(cal.rms_px)
    assert 206264.8 / cal.focal_px.mean() == pytest.approx(2.374, abs=0.003)

"""Real frames calibrate (issue 15): a PANOPTES Canon DSLR's raw Bayer crops (POCS), ingested
with station files, against the embedded Gaia catalog, with the defaults: with the mount's own
pointing (1.94 deg off), with a guess 5 deg off, with the focal length 3 % off."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from astropy.io import fits

from pipelines.ingest import ingest_folder
from pipelines.night import run_nights
from schemas import Archive, read_table
from stages.catalog.stage import CatalogStage
from stages.starmatch.stage import CalibrateStage

REAL = Path(__file__).resolve().parents[2] / "shared" / "testdata" / "real"
pytestmark = pytest.mark.skipif(not (REAL / "pocs").is_dir(),
                                reason="../shared/testdata/real is absent (real frames are "
                                       "not in the repository)")
NIGHT = "2016-09-08"
WCS_KEYS = ("CTYPE1", "CTYPE2", "CRVAL1", "CRVAL2", "CRPIX1", "CRPIX2", "CD1_1", "CD1_2",
            "CD2_1", "CD2_2")


def _station(path: Path, focal_mm: float = 85.0) -> Path:
    path.write_text(f"""id = "pan001"
lat_deg = 19.54
lon_deg = -155.58
height_m = 3400.0
time_source = "NTP"
time_uncertainty_s = 0.5
[camera]
focal_mm = {focal_mm}
pixel_um = 4.3
black_level_adu = 2048.0
saturation_adu = 13600.0
""")
    return path


def _frames(folder: Path, move_deg: float | None = None) -> Path:
    """The two POCS frames, or copies whose only pointing is the mount's moved ``move_deg``
    in declination (the solved frame's WCS removed; NaN: no pointing at all)."""
    folder.mkdir()
    for p in sorted((REAL / "pocs").glob("*.fits*")):
        if move_deg is None:
            (folder / p.name).symlink_to(p)
            continue
        with fits.open(p) as hdul:
            hdu = hdul[-1]
            header = fits.Header([c for c in hdu.header.cards if c.keyword not in WCS_KEYS
                                  and not c.keyword.startswith(("_", "XTENSION", "PCOUNT",
                                                                "GCOUNT", "Z"))])
            if np.isfinite(move_deg):
                header["DEC-MNT"] = hdu.header["DEC-MNT"] + move_deg
            else:  # no pointing at all
                del header["RA-MNT"], header["DEC-MNT"], header["HA-MNT"]
            fits.PrimaryHDU(hdu.data, header=header).writeto(folder / p.name.replace(".fz", ""))
    return folder


def _calibrate(tmp_path: Path, **kw) -> tuple[Archive, object]:
    archive = Archive(tmp_path / "archive")
    ingest_folder(archive, _frames(tmp_path / "in", kw.pop("move_deg", None)), NIGHT,
                  stations=[_station(tmp_path / "pan001.toml", **kw)])
    (report,) = run_nights(archive, [NIGHT], stages=[CatalogStage, CalibrateStage])
    assert report.error is None
    cal = read_table("calibrations", archive.path("calibrations", night=NIGHT)).to_pandas()
    return archive, cal.set_index("frame_id")


def _check(cal) -> None:
    assert list(cal.status) == ["ok", "ok"], list(cal.reason)
    assert (cal.rms_px <= 0.15).all(), list(cal.rms_px)
    f = cal.focal_px.to_numpy()
    assert abs(f[0] / f[1] - 1) < 2e-4, f  # the two frames agree within 0.02 %
    assert 206264.8 / f.mean() == pytest.approx(10.31, abs=0.02)  # the plate scale


def test_the_dslr_frames_calibrate_with_the_mounts_own_pointing(tmp_path):
    _, cal = _calibrate(tmp_path)
    _check(cal)
    assert cal.loc["unsolved", "mode"] == "blind"  # its mount was 1.94 deg off
    assert cal.loc["solved", "mode"] == "cold"  # guided by its own WCS
    assert cal.loc["solved", "stars_used"] >= 50


def test_the_dslr_frames_calibrate_with_a_guess_5_degrees_off(tmp_path):
    _, cal = _calibrate(tmp_path, move_deg=5.0)
    _check(cal)
    assert list(cal["mode"]) == ["blind", "blind"]  # 128 s apart: each run starts cold


def test_the_dslr_frames_calibrate_with_no_pointing_at_all(tmp_path):
    _, cal = _calibrate(tmp_path, move_deg=float("nan"))
    _check(cal)
    assert list(cal["mode"]) == ["blind", "blind"]
    assert cal.region.isna().all()


def test_the_dslr_frames_calibrate_with_the_focal_length_3_percent_off(tmp_path):
    _, cal = _calibrate(tmp_path, focal_mm=85.0 * 1.03)
    _check(cal)


def test_the_solution_agrees_with_astrometry_nets_within_its_stated_accuracy(tmp_path):
    """astrometry.net's TAN-SIP of solved.fits.fz was fitted on 12-27 stars and is off by up to
    ~4 px at the corners (README of the frames); at the centre it is good to a pixel."""
    from astropy.wcs import WCS

    from algorithms.astrometry.wcs import wcs_from_row

    archive, cal = _calibrate(tmp_path)
    with fits.open(REAL / "pocs" / "solved.fits.fz") as hdul:
        theirs = WCS(hdul[1].header)
    ours = wcs_from_row(cal.loc["solved"])
    pts = np.array([[349.5, 349.5], [20, 20], [679, 20], [20, 679], [679, 679]])
    ra, dec = ours.all_pix2world(pts[:, 0], pts[:, 1], 0)
    x, y = theirs.all_world2pix(ra, dec, 0)
    d = np.hypot(x - pts[:, 0], y - pts[:, 1])
    assert d[0] < 1.0 and d.max() < 4.5, d


# --- differencing a pair of real frames -------------------------------------------------------

def _pair_night(tmp_path: Path, streak_sigma: float | None) -> Archive:
    """Station pan001 takes unsolved.fits; pan002 (30 km north) a copy of solved.fits timed
    with it: the same sky (the mount tracks; stars are at infinity), another camera frame.
    With ``streak_sigma``, pan001's frame gets a streak that many sigma of its per-channel
    sky noise high in every channel."""
    folder = tmp_path / "in"
    for station, name in (("pan001", "unsolved.fits"), ("pan002", "solved.fits.fz")):
        (folder / station).mkdir(parents=True)
        with fits.open(REAL / "pocs" / name) as hdul:
            hdu = hdul[-1]
            data = hdu.data.astype(np.float64)
            header = fits.Header([c for c in hdu.header.cards if not c.keyword.startswith(
                ("XTENSION", "PCOUNT", "GCOUNT", "Z", "LAT-OBS", "LONG-OBS", "ELEV-OBS"))])
        if station == "pan002":
            header["DATE-OBS"] = "2016-09-09T08:12:26"
        elif streak_sigma is not None:
            green = data[0::2, 1::2]
            sky = np.median(green)
            noise = 1.4826 * np.median(np.abs(green - sky))
            y, x = np.mgrid[0:700, 0:700]
            # 80 px from (200, 300) at 30 deg, Gaussian profile sigma 1.2 px
            t = np.clip((x - 200) * np.cos(0.52) + (y - 300) * np.sin(0.52), 0, 80)
            px, py = 200 + t * np.cos(0.52), 300 + t * np.sin(0.52)
            d2 = (x - px) ** 2 + (y - py) ** 2
            data = data + streak_sigma * noise * np.exp(-d2 / (2 * 1.2 ** 2))
        data = np.round(data).astype(np.uint16)
        fits.PrimaryHDU(data, header=header).writeto(folder / station / "frame.fits")
    files = []
    for sid, lat, side in (("pan001", 19.54, "left"), ("pan002", 19.81, "right")):
        p = _station(tmp_path / f"{sid}.toml")
        p.write_text(p.read_text().replace('id = "pan001"', f'id = "{sid}"\nside = "{side}"')
                     .replace("lat_deg = 19.54", f"lat_deg = {lat}"))
        files.append(p)
    archive = Archive(tmp_path / "archive")
    ingest_folder(archive, folder, NIGHT, stations=files)
    from stages.difference.stage import DifferenceStage
    from stages.pair import PairStage

    (report,) = run_nights(archive, [NIGHT], stages=[PairStage, CatalogStage, CalibrateStage,
                                                    DifferenceStage])
    assert report.error is None
    return archive


def test_a_pair_of_real_frames_differences_to_no_candidate(tmp_path):
    archive = _pair_night(tmp_path, None)
    dp = read_table("difference_pairs", archive.path("difference_pairs", night=NIGHT))
    assert dp.column("status").to_pylist() == ["ok"]
    cands = read_table("candidates", archive.path("candidates", night=NIGHT)).to_pandas()
    assert len(cands) == 0, cands[["side", "x_px", "y_px", "n_px"]]


def test_a_streak_at_5_sigma_of_the_channel_noise_is_found(tmp_path):
    archive = _pair_night(tmp_path, 5.0)
    cands = read_table("candidates", archive.path("candidates", night=NIGHT)).to_pandas()
    left = cands[cands.side == "left"]
    # distance of each candidate from the injected segment (200, 300) + t (cos, sin), 0..80
    t = np.clip((left.x_px - 200) * np.cos(0.52) + (left.y_px - 300) * np.sin(0.52), 0, 80)
    off = np.hypot(left.x_px - 200 - t * np.cos(0.52), left.y_px - 300 - t * np.sin(0.52))
    assert len(left) >= 1 and (off < 3.0).all(), left[["x_px", "y_px", "n_px"]]
    assert left.n_px.sum() >= 40  # most of the streak, whatever a star's mask cut from it
    assert len(cands) == len(left)  # and nothing else

"""The calibrate stage on simulated nights: every frame calibrated or told why not.

The night: the small scenario, offsets up to 300 px, the left camera upside down (roll 180
deg), the right one mirror-reversed. Reference stars come from the night's catalog by a box
query (tests/starmatch_helpers.py) until the catalog stage writes them.
"""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pandas as pd
import pytest
from starmatch_helpers import R_COLS, compare_with_truth, reference_stars, write_reference_stars

from algorithms.astrometry import CalibrateConfig
from algorithms.astrometry.calibrate import FrameState, ReferenceStars, calibrate_frame
from algorithms.astrometry.wcs import wcs_from_row
from geometry import star_unit_vectors_itrs
from pipelines.runner import run_stage
from pipelines.simulate import get_scenario, simulate_night
from pipelines.simulate.starfield import star_field
from schemas import Archive, read_raw_frame, read_table, sha256_file
from stages import STAGES
from stages.starmatch import CalibrateStage


def _scenario(**kw):
    sc = get_scenario("small")
    left, right = sc.stations
    return sc.with_(stations=(left, dataclasses.replace(right, mirrored=True)),
                    offset_px_max=300.0, roll_deg=(180.0, None), max_pairs=8, **kw)


@pytest.fixture(scope="module")
def night(tmp_path_factory):
    archive = Archive(tmp_path_factory.mktemp("calib-night") / "archive")
    res = simulate_night(archive, _scenario(), seed=11, workers=2)
    write_reference_stars(archive, res.night)
    run_stage(CalibrateStage(), archive, res.night)
    cal = read_table("calibrations", archive.path("calibrations", night=res.night)).to_pandas()
    matches = read_table("star_matches", archive.path("star_matches", night=res.night))
    return archive, res.night, cal, matches.to_pandas()


def _frame(archive, night, frame_id):
    station = frame_id.split("-")[0]
    return read_raw_frame(archive.path("raw_frame", night=night, station=station,
                                       frame=frame_id))


def _stars(archive, night, region="SAO54449"):
    return ReferenceStars.from_table(reference_stars(archive, night, region))


def test_the_stage_is_found_by_discovery_and_splits_the_night_into_runs(night):
    archive, n, cal, _ = night
    assert STAGES["calibrate"] is CalibrateStage
    assert sorted(cal.run_id.unique()) == ["feleacu.SAO54449.feleacu-00000",
                                           "marisel.SAO54449.marisel-00000"]


def test_every_frame_is_calibrated_cold_first_then_warm(night):
    _, _, cal, _ = night
    assert len(cal) == 16 and set(cal.status) == {"ok"}
    first = cal.frame_id.str.endswith("-00000")
    assert set(cal[first]["mode"]) == {"cold"} and set(cal[~first]["mode"]) == {"warm"}


def test_an_upside_down_and_a_mirrored_camera_are_recognised(night):
    _, _, cal, _ = night
    by = cal.set_index("frame_id")
    assert abs(abs(by.loc["feleacu-00000", "alpha_deg"]) - 180.0) < 3.0
    assert not by.loc["feleacu-00000", "mirrored"] and by.loc["marisel-00000", "mirrored"]
    dets = {fid: np.linalg.det(r[R_COLS].to_numpy(float).reshape(3, 3))
            for fid, r in by.iterrows()}
    assert all(np.isclose(d, -1.0 if fid.startswith("marisel") else 1.0)
               for fid, d in dets.items())


def test_r_agrees_with_the_true_r(night):
    archive, n, cal, _ = night
    cmp = compare_with_truth(archive, n, cal)
    assert len(cmp) == len(cal)
    assert cmp.boresight_arcsec.median() < 0.5
    assert cmp.max_px.max() < 0.2  # true rays land within 0.2 px of where R puts them
    # the rotation angle is dominated by the roll about the boresight (see the unit test)
    assert cmp.angle_arcsec.median() < 10.0


def test_residuals_are_small_and_most_stars_in_view_are_used(night):
    _, _, cal, matches = night
    assert cal.rms_px.max() <= 0.3
    assert (cal.stars_used / cal.stars_predicted).min() >= 0.8
    used = matches[matches.used]
    assert used.resid_px.max() < 0.7 and (matches.flag[matches.used] == "ok").all()


def test_the_quaternion_and_focal_length_describe_the_same_camera(night):
    from geometry import quaternion_to_rotation

    _, _, cal, _ = night
    for _, r in cal.iterrows():
        R = r[R_COLS].to_numpy(float).reshape(3, 3)
        q = quaternion_to_rotation(r[["qx", "qy", "qz", "qw"]].to_numpy(float))
        proper = np.diag([-1.0, 1, 1]) @ R if r.mirrored else R
        assert np.allclose(q, proper, atol=1e-9)


def test_the_wcs_maps_catalog_stars_to_their_pixels(night):
    archive, n, cal, matches = night
    ref = reference_stars(archive, n, "SAO54449").set_index("star_id")
    worst = 0.0
    for _, r in cal.iterrows():
        m = matches[(matches.frame_id == r.frame_id) & matches.used]
        px, py = wcs_from_row(r).world_to_pixel_values(ref.loc[m.star_id, "ra_deg"],
                                                       ref.loc[m.star_id, "dec_deg"])
        worst = max(worst, float(np.max(np.hypot(px - m.x_px, py - m.y_px))))
    assert worst < 0.3


def test_a_rerun_writes_identical_bytes(night, tmp_path):
    archive, n, _, _ = night
    path = archive.path("calibrations", night=n)
    before = sha256_file(path), sha256_file(archive.path("star_matches", night=n))
    run_stage(CalibrateStage(), archive, n, force=True)
    assert (sha256_file(path), sha256_file(archive.path("star_matches", night=n))) == before


def test_a_blank_frame_and_another_regions_sky_give_no_match(night):
    archive, n, _, _ = night
    image, header = _frame(archive, n, "feleacu-00001")
    stars = _stars(archive, n)
    blank = np.random.default_rng(0).poisson(5.0, image.shape).astype(np.uint8)
    assert calibrate_frame(blank, header, stars).row["status"] == "no match"
    # another sky: an independent star field of the same density around the same guess
    field = star_field(np.random.default_rng(99), header.ra_deg, header.dec_deg, 1.5,
                       mag_min=9.0, mag_max=12.0, density_mag12_per_deg2=25.0, slope=0.42,
                       first_id=1)
    res = calibrate_frame(image, header, ReferenceStars.from_table(field))
    assert res.row["status"] == "no match" and np.isnan(res.row["r11"])
    assert "verified" in res.row["reason"]


def test_frames_behind_clouds_give_no_match(tmp_path):
    archive = Archive(tmp_path / "archive")
    res = simulate_night(archive, _scenario().with_(cloud_fraction=1.0, max_pairs=2), seed=12,
                         workers=2)
    write_reference_stars(archive, res.night)
    run_stage(CalibrateStage(), archive, res.night)
    cal = read_table("calibrations", archive.path("calibrations", night=res.night))
    assert set(cal.column("status").to_pylist()) == {"no match"}


def _prior(cal, frame_id):
    r = cal.set_index("frame_id").loc[frame_id]
    return FrameState(r[R_COLS].to_numpy(float).reshape(3, 3), float(r.focal_px),
                      __import__("astropy.time").time.Time(r.t_mid.to_pydatetime(),
                                                           scale="utc"))


def _shifted(image, dx, dy):
    out = np.full_like(image, int(np.median(image)))
    H, W = image.shape
    out[max(dy, 0):H + min(dy, 0), max(dx, 0):W + min(dx, 0)] = \
        image[max(-dy, 0):H + min(-dy, 0), max(-dx, 0):W + min(-dx, 0)]
    return out


def test_warm_mode_widens_its_window_for_a_mount_jump(night):
    archive, n, cal, _ = night
    image, header = _frame(archive, n, "feleacu-00002")
    res = calibrate_frame(_shifted(image, 45, -30), header, _stars(archive, n),
                          CalibrateConfig(fit_focal="no"), prior=_prior(cal, "feleacu-00001"))
    assert res.row["status"] == "ok" and res.row["mode"] == "warm"
    assert "cold" not in res.timings


def _jump_within_cold_range(cal, frame_id, size):
    r = cal.set_index("frame_id").loc[frame_id]
    return (int(-np.sign(r.dx_px) * size[0]), int(-np.sign(r.dy_px) * size[1]))


def test_a_jump_beyond_the_warm_windows_falls_back_to_cold(night):
    archive, n, cal, _ = night
    image, header = _frame(archive, n, "feleacu-00002")
    dx, dy = _jump_within_cold_range(cal, "feleacu-00002", (150, 110))
    res = calibrate_frame(_shifted(image, dx, dy), header, _stars(archive, n),
                          CalibrateConfig(fit_focal="no"), prior=_prior(cal, "feleacu-00001"))
    assert res.row["status"] == "ok" and res.row["mode"] == "cold"


def test_a_pointing_error_beyond_the_cold_range_is_found_by_asterisms(night):
    archive, n, cal, _ = night
    image, header = _frame(archive, n, "feleacu-00002")
    dx, dy = _jump_within_cold_range(cal, "feleacu-00002", (-420, -50))  # away from centre
    res = calibrate_frame(_shifted(image, dx, dy), header, _stars(archive, n))
    assert res.row["status"] == "ok" and res.row["mode"] == "asterism"
    assert abs(res.row["dx_px"]) > 300


def test_a_corrupt_frame_is_reported_and_the_rest_of_the_night_goes_on(night, tmp_path):
    archive, n, _, _ = night
    other = Archive(tmp_path / "archive")
    for rel in ("night.toml", "catalog", "raw/feleacu/feleacu-00000.fits",
                "raw/feleacu/feleacu-00001.fits"):
        src = archive.night_dir(n) / rel
        dst = other.night_dir(n) / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        (shutil.copytree if src.is_dir() else shutil.copy)(src, dst)
    (other.night_dir(n) / "raw/feleacu/feleacu-00002.fits").write_bytes(b"not a FITS file")
    run_stage(CalibrateStage(), other, n)
    cal = read_table("calibrations", other.path("calibrations", night=n)).to_pandas()
    assert dict(zip(cal.frame_id, cal.status, strict=True)) == {
        "feleacu-00000": "ok", "feleacu-00001": "ok", "feleacu-00002": "failed"}


def test_reference_directions_are_apparent_places(night):
    # aberration moves the stars by ~20 arcsec: calibrating on catalog places rotated by
    # sidereal time alone would cost that; the stage uses star_unit_vectors_itrs
    archive, n, cal, matches = night
    r = cal.iloc[0]
    ref = reference_stars(archive, n, "SAO54449").set_index("star_id")
    m = matches[(matches.frame_id == r.frame_id) & matches.used]
    from astropy.time import Time

    t = Time(r.t_mid.to_pydatetime(), scale="utc")
    man = archive.manifest(n)
    st = man.station(r.station)
    from geometry import Station

    loc = Station(st.id, st.lat_deg, st.lon_deg, st.height_m)
    u = star_unit_vectors_itrs(ref.loc[m.star_id, "ra_deg"], ref.loc[m.star_id, "dec_deg"], t,
                               location=loc)
    R = r[R_COLS].to_numpy(float).reshape(3, 3)
    c = u @ R.T
    x = r.xc_px + r.focal_px * c[:, 0] / c[:, 2]
    assert np.max(np.abs(x - m.x_px.to_numpy())) < 0.5
    assert isinstance(pd.Timestamp(r.t_mid), pd.Timestamp)


def test_the_papers_eq14_solver_is_an_option_whose_r_does_not_verify(night):
    # nine free entries fit the stars, but on a 1.7 deg field they are ill-conditioned: the
    # nearest rotation to them misses the stars by tens of px, so the frame is not accepted
    archive, n, _, _ = night
    image, header = _frame(archive, n, "feleacu-00003")
    res = calibrate_frame(image, header, _stars(archive, n),
                          CalibrateConfig(fit_focal="no", solver="eq14"))
    assert res.row["status"] == "no match" and np.isnan(res.row["r11"])


def test_psf_centroids_weighed_by_their_sigma_bring_r_closer_to_the_truth(night):
    # the paper's refinement (7 x 7, pixels within 5 % of the maximum) and equal weights,
    # against the default: PSF-fit centroids, each star weighed by 1/sigma^2 in the solve
    archive, n, cal, _ = night
    stars = _stars(archive, n)
    rows = {"paper": [], "default": []}
    for frame_id in cal.frame_id:
        image, header = _frame(archive, n, frame_id)
        for label, s in (("paper", CalibrateConfig(fit_focal="no", centroid="paper",
                                                   weighted=False)),
                         ("default", CalibrateConfig(fit_focal="no"))):
            res = calibrate_frame(image, header, stars, s)
            assert res.row["status"] == "ok"
            rows[label].append(res.row)
    angle = {k: compare_with_truth(archive, n, pd.DataFrame(v)).angle_arcsec.median()
             for k, v in rows.items()}
    assert angle["default"] < 0.5 * angle["paper"]


def test_the_solved_pointing_is_within_1_3_times_its_cramer_rao_bound(night):
    """Issue 15: the boresight error against the simulator's truth, over the calibrated
    frames, against the bound the frames report (per axis; the error is 2-D)."""
    archive, n, cal, _ = night
    truth = read_table("truth_frames", archive.path("truth_frames", night=n)).to_pandas()
    truth = truth.set_index("frame_id")
    ok = cal[cal.status == "ok"].set_index("frame_id")
    err = []
    for fid, row in ok.iterrows():
        b = row[R_COLS].to_numpy(float).reshape(3, 3)[2]
        bt = truth.loc[fid, R_COLS].to_numpy(float).reshape(3, 3)[2]
        err.append(np.degrees(np.arccos(np.clip(b @ bt, -1.0, 1.0))) * 3600.0)
    crb = ok.pointing_crb_arcsec.to_numpy(float)
    assert len(err) >= 12 and np.all(np.isfinite(crb)) and np.all(crb > 0)
    ratio = np.sqrt(np.mean(np.square(err))) / (np.sqrt(2.0) * np.sqrt(np.mean(crb ** 2)))
    assert 0.5 <= ratio <= 1.3, ratio  # neither under- nor over-stated

"""A camera clock is never passed off as GPS time (issue 14).

Each frame's TIMEUNC moves its points along the track by the apparent rate times TIMEUNC. The
streaks' centroid match takes that into the range; the paper's axis match does not (a
time-shifted centroid meets the other streak's axis where the object was at the shifted
instant). The report names a station whose clock is too coarse for stereo ranging.
"""

from __future__ import annotations

import dataclasses
import logging
import shutil

import numpy as np
import pandas as pd
import pytest
from astropy.io import fits

from algorithms.stereo import Blobs, TriangulateConfig, match_pair
from algorithms.stereo.match import timing_sigma_px
from geometry.triangulate import range_per_disparity_km
from pipelines.cli import main
from pipelines.night import run_nights
from pipelines.runner import run_stage
from schemas import Archive, read_table
from stages.report import ReportStage
from stages.report.timing import archive_timing_warnings
from stages.triangulate import TriangulateStage

EXPTIME_S = 5.0


def _blobs(segments) -> Blobs:
    """Blobs from ((x0, y0), (x1, y1)) segments: centroid = midpoint, axis from the ends."""
    seg = np.asarray(segments, float).reshape(-1, 2, 2)
    p0, p1 = seg[:, 0], seg[:, 1]
    length = np.hypot(*(p1 - p0).T)
    u = (p1 - p0) / length[:, None]
    c = 0.5 * (p0 + p1)
    n = len(seg)
    return Blobs(np.arange(n), c[:, 0], c[:, 1], u[:, 0], u[:, 1], p0[:, 0], p0[:, 1],
                 p1[:, 0], p1[:, 1], length, np.full(n, 2.5), np.zeros(n, bool))


def _streaks(rig, angle_deg: float, speed_km_s: float = 3.0):
    """Left and right segments of the rig's target moving across the line of sight, at an
    angle (deg) to the left image's x axis."""
    R, X = rig["cam_l"].R, rig["target"]
    a = np.radians(angle_deg)
    V = speed_km_s * (np.cos(a) * R[0] + np.sin(a) * R[1])
    segs = []
    for cam, o in ((rig["cam_l"], rig["o_l"]), (rig["cam_r"], rig["o_r"])):
        ends = [cam.project_points(X + s * V * EXPTIME_S / 2, o)[:2] for s in (-1, 1)]
        segs.append([[float(v) for v in e] for e in ends])
    return segs


def _epipolar_angle_deg(rig) -> float:
    cam, X = rig["cam_l"], rig["target"]
    near = cam.project_points(X + 1e-3 * (rig["o_r"] - rig["o_l"]), rig["o_l"])
    here = cam.project_points(X, rig["o_l"])
    return float(np.degrees(np.arctan2(near[1] - here[1], near[0] - here[0])))


def _match(rig, segs, **kw):
    return match_pair(_blobs([segs[0]]), _blobs([segs[1]]), rig["cam_l"], rig["o_l"],
                      rig["cam_r"], rig["o_r"], **kw)


# --- the sigma ---------------------------------------------------------------------------------


def test_a_streak_at_a_known_rate_gets_rate_times_timeunc_along_the_track_in_quadrature(
        paper_stereo_rig):
    rig = paper_stereo_rig
    assert timing_sigma_px(60.0, EXPTIME_S, 0.5) == 6.0  # 12 px/s for 0.5 s
    # a streak along the epipolar line: only the centroids can be matched, and an along-track
    # error is a disparity error (cos theta ~ 1) of ~140 km per px here
    segs = _streaks(rig, _epipolar_angle_deg(rig) + 0.2)
    rate = np.hypot(*np.subtract(*segs[0])) / EXPTIME_S  # px/s
    before = _match(rig, segs)
    after = _match(rig, segs, time_unc_left_s=0.5)
    assert list(before.method) == list(after.method) == ["centroid"]
    assert list(after.outcome) == ["detection"]
    cos_t = np.cos(np.radians(after.axis_angle_deg[0]))
    km_per_px = range_per_disparity_km(rig["o_l"], rig["o_r"], after.position_km,
                                       rig["cam_l"].focal_px)[0]
    expected = np.hypot(before.sigma_range_km[0], rate * 0.5 * cos_t * km_per_px)
    assert after.sigma_range_km[0] == pytest.approx(expected, rel=0.03)
    assert after.sigma_range_km[0] > 5 * before.sigma_range_km[0]  # the clock dominates
    assert after.sigma_time_px[0] == pytest.approx(rate * 0.5, rel=1e-3)


def test_zero_timeunc_leaves_every_sigma_as_without_it_to_the_bit(paper_stereo_rig):
    rig = paper_stereo_rig
    epi = _epipolar_angle_deg(rig)
    for angle in (30.0, 90.0, epi + 0.2):  # axis matches and a centroid match
        segs = _streaks(rig, angle)
        base = _match(rig, segs, sigma_cal_left_px=0.05, sigma_cal_right_px=0.07, dt_s=0.002)
        zero = _match(rig, segs, sigma_cal_left_px=0.05, sigma_cal_right_px=0.07, dt_s=0.002,
                      time_unc_left_s=0.0, time_unc_right_s=0.0)
        assert list(zero.outcome) == list(base.outcome) == ["detection"]
        np.testing.assert_array_equal(zero.sigma_range_km, base.sigma_range_km)
        np.testing.assert_array_equal(zero.range_left_km, base.range_left_km)
        np.testing.assert_array_equal(zero.position_km, base.position_km)
        assert np.all(zero.sigma_time_px == 0.0)
    assert timing_sigma_px(37.0, EXPTIME_S, 0.0) == 0.0


# --- a simulated night ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ranged(small_night, tmp_path_factory):
    """The small simulated night (TIMESRC SIM, TIMEUNC 1 ms) through the whole pipeline."""
    src, night = small_night
    archive = Archive(tmp_path_factory.mktemp("timing") / "archive")
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    (report,) = run_nights(archive, [night])
    assert report.error is None
    return archive, night


def _with_clock(ranged, dest, *, source: str, time_unc_s: float, stations=None,
                config: TriangulateConfig | None = None) -> tuple[Archive, str]:
    """A copy of the ranged night whose frames (of ``stations``, default the right one) say
    TIMESRC ``source`` and TIMEUNC ``time_unc_s``, triangulated and reported again."""
    src, night = ranged
    archive = Archive(dest)
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    manifest = archive.manifest(night)
    for station in stations or (manifest.right.id,):
        for path in sorted((archive.night_dir(night) / "raw" / station).glob("*.fits")):
            with fits.open(path, mode="update") as hdul:
                hdul[0].header["TIMESRC"] = source
                hdul[0].header["TIMEUNC"] = time_unc_s
    # the pixels are those the calibrations were made from: only the headers changed
    run_stage(TriangulateStage(config), archive, night, force=True, upstream_checked=True)
    run_stage(ReportStage(), archive, night, force=True, upstream_checked=True)
    return archive, night


def _detections(archive: Archive, night: str) -> pd.DataFrame:
    det = read_table("detections", archive.path("detections", night=night)).to_pandas()
    return det.sort_values("pair_id").reset_index(drop=True)


def test_sigma_range_grows_with_timeunc_on_simulated_pairs_matched_by_their_centroids(
        ranged, tmp_path):
    # no blob long enough for an axis: the pairs' streaks are matched by their centroids
    points = TriangulateConfig(min_axis_length_px=1e6)
    sigmas = []
    for k, unc in enumerate((0.001, 0.05, 0.2)):
        archive, night = _with_clock(ranged, tmp_path / f"a{k}", source="CAMERA",
                                     time_unc_s=unc, config=points)
        det = _detections(archive, night)
        assert len(det) >= 8
        sigmas.append(det.set_index("pair_id").sigma_range_km)
    common = sigmas[0].index.intersection(sigmas[1].index).intersection(sigmas[2].index)
    assert len(common) >= 8
    s0, s1, s2 = (s.reindex(common).to_numpy() for s in sigmas)
    assert np.all(s1 > s0) and np.all(s2 > s1)
    assert np.median(s2) > 1.2 * np.median(s0)


def test_an_axis_matched_range_and_its_sigma_do_not_move_with_timeunc(ranged, tmp_path):
    src, night = ranged
    archive, _ = _with_clock(ranged, tmp_path / "a", source="CAMERA", time_unc_s=0.5)
    gps, det = _detections(src, night), _detections(archive, night)
    matches = read_table("triangulation_matches",
                         archive.path("triangulation_matches", night=night)).to_pandas()
    assert (matches[matches.outcome == "detection"].method == "axis").all()
    assert list(det.pair_id) == list(gps.pair_id) and len(det) >= 8
    np.testing.assert_array_equal(det.sigma_range_km, gps.sigma_range_km)
    np.testing.assert_array_equal(det.range_left_km, gps.range_left_km)
    # the along-track shift the clock allows is recorded: rate x hypot(1 ms, 0.5 s)
    ratio = det.sigma_time_px / gps.sigma_time_px
    assert np.allclose(ratio, np.hypot(0.001, 0.5) / np.hypot(0.001, 0.001), rtol=1e-9)


# --- the report ----------------------------------------------------------------------------------


def test_the_report_warns_of_a_station_on_a_camera_clock(ranged, tmp_path, caplog):
    archive, night = _with_clock(ranged, tmp_path / "a", source="CAMERA", time_unc_s=0.5)
    page = archive.path("report_html", night=night).read_text()
    top = page[:page.index("<h2>")]  # under the title, before the first section
    assert "timing-warning" in top
    assert "Timing too coarse for stereo ranging at station marisel" in top
    assert "CAMERA, TIMEUNC 0.5 s" in top and " km (" in top
    assert "feleacu" not in top.split("<h1>")[1]  # the GPS-timed station is not named
    with caplog.at_level(logging.WARNING, logger="skyrange.stage.report"):
        assert main(["--archive", str(archive.root), "report", night, "--force"]) == 0
    assert "Timing too coarse for stereo ranging at station marisel" in caplog.text
    (warning,) = archive_timing_warnings(archive, night)  # the same, read from the archive
    assert warning in caplog.text


def test_the_report_does_not_warn_of_a_gps_pps_night(ranged, tmp_path):
    archive, night = _with_clock(ranged, tmp_path / "a", source="GPS-PPS", time_unc_s=1e-3,
                                 stations=("feleacu", "marisel"))
    page = archive.path("report_html", night=night).read_text()
    assert "timing-warning" not in page and "Timing too coarse" not in page


@pytest.mark.slow
def test_a_real_camera_clock_offset_biases_a_centroid_match_and_not_an_axis_match(tmp_path):
    """The simulator exposes the right station 0.3 s late while its frames say otherwise (its
    clock_offset_s): the axis-matched ranges are as good as a synchronous night's, the
    centroid-matched ones are off by about rate x 0.3 s x cos theta x km per px."""
    from pipelines.simulate import get_scenario, simulate_night

    sc = get_scenario("small")
    sc = dataclasses.replace(sc, stations=tuple(
        dataclasses.replace(s, clock_offset_s=0.3) if s.side == "right" else s
        for s in sc.stations))
    archive = Archive(tmp_path / "archive")
    night = simulate_night(archive, sc, seed=1, workers=2).night
    (report,) = run_nights(archive, [night])
    assert report.error is None
    truth = read_table("truth_objects", archive.path("truth_objects", night=night)).to_pandas()
    truth = truth.set_index("pair_id").range_left_km

    def errors():
        det = _detections(archive, night)
        return det.range_left_km.to_numpy() - truth.reindex(det.pair_id).to_numpy(), det

    err_axis, det = errors()
    assert len(det) >= 8 and np.median(np.abs(err_axis)) < 60  # unbiased: ~30 km
    run_stage(TriangulateStage(TriangulateConfig(min_axis_length_px=1e6)), archive, night,
              force=True)
    err_cen, det = errors()
    assert len(det) >= 8 and np.median(err_cen) < -250  # 2.2 px late along the track

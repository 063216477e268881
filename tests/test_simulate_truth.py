"""The simulator's ground truth is consistent with its images and with the geometry core."""

from __future__ import annotations

import numpy as np
import pandas as pd
from astropy import units as u
from astropy.time import Time

from geometry import (
    Camera,
    Station,
    apparent_direction_itrs,
    propagate_itrs,
    read_tles,
    star_tracking_rotation,
    star_unit_vectors_itrs,
)
from pipelines.simulate import get_scenario
from pipelines.simulate.plan import NightPlan
from schemas import read_raw_frame, read_table


def _truth(archive, night):
    frames = read_table("truth_frames", archive.path("truth_frames", night=night)).to_pandas()
    objects = read_table("truth_objects", archive.path("truth_objects", night=night)).to_pandas()
    return frames, objects


def _camera(row, width, height) -> Camera:
    R = np.array([[row[f"r{i}{j}"] for j in (1, 2, 3)] for i in (1, 2, 3)])
    return Camera(R, row.focal_px, width, height, row.xc_px, row.yc_px)


def _stations(archive, night):
    m = archive.manifest(night)
    return m, {s.id: Station(s.id, s.lat_deg, s.lon_deg, s.height_m) for s in m.stations}


def test_truth_position_projects_to_the_truth_streak_centre(small_night):
    archive, night = small_night
    frames, objects = _truth(archive, night)
    manifest, stations = _stations(archive, night)
    tles = {t.satnum: t for t in read_tles(archive.path("tle", night=night))}
    worst = 0.0
    for _, obj in objects.iterrows():
        left_frame, right_frame = obj.pair_id.split("__")
        for side, frame_id in (("left", left_frame), ("right", right_frame)):
            fr = frames.set_index("frame_id").loc[frame_id]
            cam = _camera(fr, manifest.stations[0].camera.width_px,
                          manifest.stations[0].camera.height_px)
            t_mid = Time(pd.Timestamp(fr.t_mid).to_datetime64(), scale="utc")
            state = propagate_itrs([tles[int(obj.object_id)]], t_mid)
            d = apparent_direction_itrs(state.position_km[0, 0], state.velocity_km_s[0, 0],
                                        stations[fr.station].itrs_km)
            x, y, _ = cam.project(d)
            worst = max(worst, np.hypot(x - obj[f"{side}_xc"], y - obj[f"{side}_yc"]))
    assert worst < 0.01


def _streak_centroid(img, x0, y0, x1, y1, half_width=4.0, background=5.0):
    h, w = img.shape
    yy, xx = np.mgrid[0:h, 0:w]
    p0, p1 = np.array([x0, y0]), np.array([x1, y1])
    d = p1 - p0
    length = np.hypot(*d)
    t = ((xx - x0) * d[0] + (yy - y0) * d[1]) / length
    n = np.abs((xx - x0) * d[1] - (yy - y0) * d[0]) / length
    sel = (t > -half_width) & (t < length + half_width) & (n < half_width)
    wgt = img[sel].astype(float) - background
    return np.array([np.sum(wgt * xx[sel]), np.sum(wgt * yy[sel])]) / np.sum(wgt)


def test_rendered_streak_centre_is_where_the_truth_says(small_night):
    archive, night = small_night
    _, objects = _truth(archive, night)
    errors = []
    for _, obj in objects[objects.visible_left].iterrows():
        frame_id = obj.pair_id.split("__")[0]
        img, _ = read_raw_frame(archive.path("raw_frame", night=night, station="feleacu",
                                             frame=frame_id))
        c = _streak_centroid(img, obj.left_x0, obj.left_y0, obj.left_x1, obj.left_y1)
        errors.append(np.hypot(*(c - [obj.left_xc, obj.left_yc])))
    print(f"streak centroid vs truth: median {np.median(errors):.3f} px, "
          f"max {np.max(errors):.3f} px over {len(errors)} frames")
    assert len(errors) >= 8
    assert np.median(errors) < 0.3 and np.max(errors) < 0.5


def test_rendered_stars_land_where_the_geometry_says(small_night):
    archive, night = small_night
    frames, _ = _truth(archive, night)
    manifest, stations = _stations(archive, night)
    plan = NightPlan(get_scenario("small"), 1, None)
    errors = []
    for frame_id in ["feleacu-00002", "marisel-00005", "feleacu-00007"]:
        fr = frames.set_index("frame_id").loc[frame_id]
        img, header = read_raw_frame(archive.path("raw_frame", night=night,
                                                  station=fr.station, frame=frame_id))
        cam = _camera(fr, img.shape[1], img.shape[0])
        stars = plan.region_stars[fr.region]
        t_mid = Time(pd.Timestamp(fr.t_mid).to_datetime64(), scale="utc")
        u_st = star_unit_vectors_itrs(
            stars.ra_deg.to_numpy(), stars.dec_deg.to_numpy(), t_mid,
            pm_ra_cosdec_mas_yr=stars.pm_ra_cosdec_mas_yr.to_numpy(),
            pm_dec_mas_yr=stars.pm_dec_mas_yr.to_numpy(), ref_epoch=2000.0,
            location=stations[fr.station].location)
        x, y, _ = cam.project(u_st)
        inside = cam.in_image(x, y, margin=8)
        sigma = 2.6 / 2.3548
        peak = plan.sc.flux_mag12_dnu * 10 ** (-0.4 * (stars.mag.to_numpy() - 12)) / (
            2 * np.pi * sigma**2)
        xy = np.stack([x, y], axis=-1)
        for i in np.flatnonzero(inside & (peak > 90) & (peak < 200)):
            others = np.hypot(*(xy[inside] - xy[i]).T)
            if np.sum(others < 12) > 1:
                continue
            xi, yi = int(round(x[i])), int(round(y[i]))
            win = img[yi - 3:yi + 4, xi - 3:xi + 4].astype(float)
            ring = img[yi - 8:yi + 9, xi - 8:xi + 9].astype(float)
            wgt = win - np.median(ring)
            gy, gx = np.mgrid[yi - 3:yi + 4, xi - 3:xi + 4]
            c = np.array([np.sum(wgt * gx), np.sum(wgt * gy)]) / np.sum(wgt)
            errors.append(np.hypot(c[0] - x[i], c[1] - y[i]))
    errors = np.array(errors)
    print(f"star centroid vs geometry: median {np.median(errors):.3f} px, "
          f"95th percentile {np.percentile(errors, 95):.3f} px over {len(errors)} stars")
    # Noise-limited (Poisson and read noise, faint neighbours, hot pixels): the renderer itself
    # is exact (test_simulate_render.py); here the geometry of a whole night is checked.
    assert len(errors) >= 15
    assert np.median(errors) < 0.07 and np.percentile(errors, 90) < 0.15


def test_star_tracking_camera_keeps_stars_still_during_the_exposure(paper_feleacu):
    from geometry import rotation_from_radec

    t_mid = Time("2012-10-22T22:22:00", scale="utc")
    R_mid = rotation_from_radec(16.9, 30.5, 30.0, t_mid, location=paper_feleacu.location)
    cam = Camera(R_mid, 79800.0, 2352, 1568)
    ra, dec = [16.9, 17.3, 16.5], [30.5, 30.9, 30.2]
    x0, y0, _ = cam.project(star_unit_vectors_itrs(ra, dec, t_mid,
                                                   location=paper_feleacu.location))
    for dt in (-2.5, 2.5):
        t = t_mid + dt * u.s
        moved = Camera(star_tracking_rotation(R_mid, dt), 79800.0, 2352, 1568)
        x, y, _ = moved.project(star_unit_vectors_itrs(ra, dec, t,
                                                       location=paper_feleacu.location))
        assert np.max(np.hypot(x - x0, y - y0)) < 0.02


def test_camera_of_each_frame_points_near_the_header_guess(small_night):
    archive, night = small_night
    frames, _ = _truth(archive, night)
    sc = get_scenario("small")
    limit = sc.offset_px_max + 4 * sc.jump_px + 6 * sc.jitter_px + 5
    for _, fr in frames.iterrows():
        _, header = read_raw_frame(archive.path("raw_frame", night=night, station=fr.station,
                                                frame=fr.frame_id))
        cam = _camera(fr, sc.width_px, sc.height_px)
        guess = star_unit_vectors_itrs(header.ra_deg, header.dec_deg, header.t_mid,
                                       location=header.location)
        x, y, _ = cam.project(guess)
        assert np.hypot(x - cam.xc, y - cam.yc) < limit


def test_pair_frames_share_their_nominal_exposure_times(small_night):
    archive, night = small_night
    left = archive.find("raw_frame", night=night, station="feleacu")
    right = archive.find("raw_frame", night=night, station="marisel")
    assert len(left) == len(right) == 10
    for a, b in zip(left, right, strict=True):
        ha, hb = read_raw_frame(a.path)[1], read_raw_frame(b.path)[1]
        assert ha.date_obs == hb.date_obs and ha.region == hb.region


def test_mount_slips_persist_from_frame_to_frame():
    sc = get_scenario("small").with_(jump_probability=0.3, jump_px=40.0, jitter_px=0.0,
                                     drift_px_per_min=0.0)
    plan = NightPlan(sc, 4, None)
    offsets = np.array([plan.offset(0, "SAO54449", k, 0.0) for k in range(len(plan.starts))])
    steps = np.hypot(*np.diff(offsets, axis=0).T)
    assert np.sum(steps > 1e-9) >= 1  # some slips happened
    assert np.sum(steps < 1e-9) >= len(steps) // 3  # and between them the pointing holds

"""Acceptance sweeps of issue 4 over many simulated nights (slow: `make test-all`).

Every frame is matched cold (no previous frame), with offsets up to 300 px and any roll, on
20 seeds of the small scenario with varied defects (JPEG, noise and sky, mirror, 180 deg) and
on full-size frames of the paper scenario. Success must be >= 99 % of the frames with 10 or
more reference stars in view and no wrong match (a calibrated camera that puts a true ray more
than 1 px from where the true camera does). Figures are printed.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from starmatch_helpers import R_COLS, compare_with_truth, reference_stars, stars_in_view

from algorithms.astrometry.calibrate import (
    CALIBRATION_COLUMNS,
    ReferenceStars,
    calibrate_frame,
)
from algorithms.astrometry.wcs import wcs_from_row
from geometry import Camera, star_unit_vectors_itrs
from pipelines.simulate import get_scenario, simulate_night
from schemas import Archive, read_raw_frame, read_table

pytestmark = pytest.mark.slow


def _variant(seed: int):
    sc = get_scenario("small").with_(offset_px_max=300.0, max_pairs=8)
    left, right = sc.stations
    kind = seed % 5
    if kind == 1:
        sc = sc.with_(jpeg_quality=60)
    elif kind == 2:
        sc = sc.with_(background_dnu=15.0, read_noise_dnu=3.0, gradient_dnu=8.0)
    elif kind == 3:
        sc = sc.with_(stations=(left, dataclasses.replace(right, mirrored=True)))
    elif kind == 4:
        sc = sc.with_(roll_deg=(180.0, 179.0), seeing_fwhm_px=3.6)
    return sc


def _cold_everywhere(archive: Archive, night: str):
    man = archive.manifest(night)
    stars = {r.id: ReferenceStars.from_table(reference_stars(archive, night, r.id))
             for r in man.regions}
    ref_tables = {r.id: reference_stars(archive, night, r.id).set_index("star_id")
                  for r in man.regions}
    truth = read_table("truth_frames", archive.path("truth_frames", night=night)).to_pandas()
    truth = truth.set_index("frame_id")
    rows, wcs_err, meas_err = [], [], []
    for ref in archive.find("raw_frame", night=night):
        image, header = read_raw_frame(ref.path)
        res = calibrate_frame(image, header, stars[header.region])
        rows.append(res.row)
        if res.row["status"] == "ok":
            m = res.matches[res.matches.used]
            cat = ref_tables[header.region].loc[m.star_id]
            px, py = wcs_from_row(res.row).world_to_pixel_values(cat.ra_deg, cat.dec_deg)
            tr = truth.loc[header.frame_id]
            cam = Camera(tr[R_COLS].to_numpy(float).reshape(3, 3), tr.focal_px, image.shape[1],
                         image.shape[0])
            u = star_unit_vectors_itrs(cat.ra_deg.to_numpy(), cat.dec_deg.to_numpy(),
                                       header.t_mid, location=header.location)
            tx, ty, _ = cam.project(u)
            wcs_err.append(float(np.max(np.hypot(px - tx, py - ty))))
            meas_err.append(float(np.max(np.hypot(px - m.x_px, py - m.y_px))))
    cal = pd.DataFrame(rows, columns=CALIBRATION_COLUMNS)
    return cal, (wcs_err, meas_err)


def _summary(label, archive, night, cal, wcs_err):
    cmp = compare_with_truth(archive, night, cal).set_index("frame_id")
    view = stars_in_view(archive, night)
    truth = read_table("truth_frames", archive.path("truth_frames", night=night)).to_pandas()
    cloud = truth.set_index("frame_id").cloud
    c = cal.set_index("frame_id")
    eligible = (view.reindex(c.index) >= 10) & ~cloud.reindex(c.index)
    ok = c.status == "ok"
    return {"label": label, "frames": len(c), "eligible": int(eligible.sum()),
            "ok_eligible": int((ok & eligible).sum()),
            "wrong": int((cmp.max_px > 1.0).sum()),
            "angle_arcsec": cmp.angle_arcsec.tolist(),
            "boresight_arcsec": cmp.boresight_arcsec.tolist(), "max_px": cmp.max_px.tolist(),
            "rms_px": c[ok].rms_px.tolist(), "wcs_px": wcs_err[0], "wcs_meas_px": wcs_err[1],
            "failures": c[eligible & ~ok].reason.tolist()}


def _report(stats):
    eligible = sum(s["eligible"] for s in stats)
    ok = sum(s["ok_eligible"] for s in stats)
    wrong = sum(s["wrong"] for s in stats)
    cat = {k: np.concatenate([s[k] for s in stats]) for k in
           ("angle_arcsec", "boresight_arcsec", "max_px", "rms_px", "wcs_px", "wcs_meas_px")}
    print(f"\n[starmatch sweep] {len(stats)} nights, {sum(s['frames'] for s in stats)} frames, "
          f"cold start on every frame: {ok}/{eligible} eligible frames calibrated "
          f"({100 * ok / max(eligible, 1):.2f} %), wrong matches {wrong}; "
          f"R vs truth: median rotation angle {np.median(cat['angle_arcsec']):.2f} arcsec "
          f"(95 % {np.percentile(cat['angle_arcsec'], 95):.2f}), median boresight "
          f"{np.median(cat['boresight_arcsec']):.3f} arcsec, worst pixel discrepancy "
          f"{cat['max_px'].max():.3f} px; rms residual median {np.median(cat['rms_px']):.3f} "
          f"max {cat['rms_px'].max():.3f} px; WCS: catalog star to its true pixel worst "
          f"{cat['wcs_px'].max():.3f} px (to its measured centroid: median of frame maxima "
          f"{np.median(cat['wcs_meas_px']):.3f}, worst {cat['wcs_meas_px'].max():.3f} px)")
    for s in stats:
        if s["failures"]:
            print(f"  {s['label']}: {s['failures']}")
    return ok, eligible, wrong, cat


def test_cold_start_over_twenty_seeds_of_varied_small_nights(tmp_path):
    stats = []
    for seed in range(20):
        archive = Archive(tmp_path / f"s{seed}")
        res = simulate_night(archive, _variant(seed), seed=100 + seed, workers=1)
        cal, wcs_err = _cold_everywhere(archive, res.night)
        stats.append(_summary(f"seed {100 + seed} variant {seed % 5}", archive, res.night, cal,
                              wcs_err))
    ok, eligible, wrong, cat = _report(stats)
    assert ok >= 0.99 * eligible and wrong == 0
    assert cat["rms_px"].max() <= 0.3 and cat["wcs_px"].max() <= 0.3
    assert np.median(cat["boresight_arcsec"]) <= 0.5


def test_cold_start_on_full_size_frames_of_the_paper_night(tmp_path):
    stats = []
    for seed in (1, 2, 3):
        archive = Archive(tmp_path / f"p{seed}")
        sc = get_scenario("paper").with_(max_pairs=4, offset_px_max=300.0)
        res = simulate_night(archive, sc, seed=seed, workers=1)
        cal, wcs_err = _cold_everywhere(archive, res.night)
        stats.append(_summary(f"paper seed {seed}", archive, res.night, cal, wcs_err))
    ok, eligible, wrong, cat = _report(stats)
    assert ok >= 0.99 * eligible and wrong == 0
    assert cat["rms_px"].max() <= 0.3 and cat["wcs_px"].max() <= 0.3

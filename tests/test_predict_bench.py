"""Predictions from a public-catalog-sized TLE file cost seconds per night (issue 8)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from sgp4.api import WGS72, Satrec
from sgp4.exporter import export_tle

from geometry import Station, parse_tles, read_tles
from schemas import read_table
from stages.predict import predict_pairs
from stages.predict.stage import PairCameras
from stages.triangulate import camera_from_row


def _random_catalog(n: int, epoch_jd: float, seed: int = 0) -> list:
    """``n`` element sets shaped like a public catalog: ~75 % LEO, the rest MEO/HEO/GEO."""
    rng = np.random.default_rng(seed)
    lines = []
    for k in range(n):
        kind = rng.choice(["leo", "meo", "heo", "geo"], p=[0.75, 0.1, 0.05, 0.1])
        mm = {"leo": rng.uniform(11, 16), "meo": rng.uniform(1.9, 2.3),
              "heo": rng.uniform(1.9, 2.1), "geo": rng.uniform(0.99, 1.01)}[kind]
        e = {"leo": rng.uniform(0, 0.02), "meo": rng.uniform(0, 0.01),
             "heo": rng.uniform(0.6, 0.74), "geo": rng.uniform(0, 0.001)}[kind]
        inc = {"leo": rng.uniform(50, 100), "meo": rng.uniform(50, 66),
               "heo": 63.4, "geo": rng.uniform(0, 5)}[kind]
        sat = Satrec()
        sat.sgp4init(WGS72, "i", 60000 + k, epoch_jd - 2433281.5, 1e-5, 0.0, 0.0, e,
                     np.radians(rng.uniform(0, 360)), np.radians(inc),
                     np.radians(rng.uniform(0, 360)), mm * 2 * np.pi / 1440.0,
                     np.radians(rng.uniform(0, 360)))
        l1, l2 = export_tle(sat)
        lines += [f"OBJ {k}", l1, l2]
    return parse_tles(lines, strict=False, errors=[])


@pytest.mark.bench
def test_bench_predictions_for_a_public_catalog(standin_short_paper, testdata):
    archive, night = standin_short_paper
    real = read_tles(testdata / "tle_2012-10-22_gnss_molniya.txt")
    tles = real + _random_catalog(15000 - len(real), real[0].satrec().jdsatepoch)
    manifest = archive.manifest(night)
    pairs = read_table("pairs", archive.path("pairs", night=night)).to_pandas()
    cal = read_table("calibrations", archive.path("calibrations", night=night)).to_pandas()
    cal = cal.set_index("frame_id")
    w, h = manifest.left.camera.width_px, manifest.left.camera.height_px
    items = [PairCameras(p.pair_id, p.t_mid, camera_from_row(cal.loc[p.left_frame], w, h),
                         camera_from_row(cal.loc[p.right_frame], w, h), "calibrated",
                         "calibrated") for p in pairs.itertuples(index=False)]
    st = [Station(s.id, s.lat_deg, s.lon_deg, s.height_m).itrs_km
          for s in (manifest.left, manifest.right)]
    t0 = time.perf_counter()
    table = predict_pairs(tles, items, st[0], st[1])
    seconds = time.perf_counter() - t0
    per_night = seconds / len(items) * 600
    print(f"\npredictions: {len(tles)} element sets x {len(items)} pairs in {seconds:.2f} s "
          f"({per_night:.1f} s for a 600-pair night; {len(table)} rows)")
    small = predict_pairs(real, items, st[0], st[1])
    key = ["pair_id", "object_id"]
    assert small.set_index(key).index.isin(table.set_index(key).index).all()
    assert per_night < 60

"""Acceptance (issue 7): a two-station rehearsal with the simulated rig (each station into
its own archive, then merged) produces a night that the night pipeline turns into
detections, capture to detections, end to end, the ranges checked against the truth the
rig rendered."""

from __future__ import annotations

import time

import numpy as np
import pytest
from astropy.time import Time

from pipelines.capture.rehearsal import rehearse_night
from pipelines.night import run_nights
from pipelines.simulate import get_scenario
from schemas import Archive, read_table

QUARTER = dict(width_px=588, height_px=392, focal_scale=0.25)  # 4x4-binned frames


def true_ranges(r, night: Archive, station: str) -> dict[str, float]:
    """Range (km) from ``station`` to the rendered satellite at each frame's true
    mid-exposure (the rig's shutter truth), by frame id."""
    from astropy.io import fits

    from geometry import Station, propagate_itrs, read_tles

    st = night.manifest("n1").station(station)
    site = Station(st.id, st.lat_deg, st.lon_deg, st.height_m)
    tle = read_tles(night.path("tle", night="n1"), strict=False)
    cam = {e["file"]: e for e in r.stations[station].rig.camera.exposures if e["file"]}
    out = {}
    for ref in night.find("raw_frame", night="n1", station=station):
        with fits.open(ref.path) as hdul:
            e = cam[hdul[-1].header["ORIGFILE"]]
        t = Time((e["open_utc"] + e["close_utc"]) / 2, format="unix", scale="utc")
        pos = propagate_itrs(tle, t).position_km[0, 0]
        out[ref["frame"]] = float(np.linalg.norm(pos - site.itrs_km))
    return out


@pytest.mark.parametrize("scenario_changes, min_detected", [(QUARTER, 0.8)])
def test_rehearsed_night_runs_to_detections(tmp_path, scenario_changes, min_detected):
    t0 = time.time()
    night = Archive(tmp_path / "archive")
    r = rehearse_night(night, "n1", get_scenario("small").with_(**scenario_changes), seed=0)
    t_capture = time.time() - t0
    assert all(m.ok for m in r.merges.values())
    frames = {st: len(night.find("raw_frame", night="n1", station=st))
              for st in ("feleacu", "marisel")}
    assert frames["feleacu"] == frames["marisel"] == r.stations["feleacu"].summary.captured

    report, = run_nights(night, ["n1"])
    t_run = time.time() - t0 - t_capture
    assert report.error is None, report.error
    pairs = read_table("pairs", night.path("pairs", night="n1")).to_pandas()
    det = read_table("detections", night.path("detections", night="n1")).to_pandas()
    n_pairs = int((pairs.status == "paired").sum())
    assert n_pairs == frames["feleacu"]
    assert len(det) >= min_detected * n_pairs
    assert det.pair_id.is_unique and (det.object_id == "90001").all()  # identified, no false

    truth = true_ranges(r, night, "feleacu")
    err = det.range_left_km.to_numpy() - np.array([truth[f] for f in det.left_frame])
    z = err / det.sigma_range_km.to_numpy()
    print(f"\ncapture to detections: {sum(frames.values())} frames "
          f"{scenario_changes['width_px']}x{scenario_changes['height_px']}, {n_pairs} pairs, "
          f"{len(det)} detections; range error vs truth: mean {err.mean():+.0f} km, "
          f"rms {np.sqrt((err ** 2).mean()):.0f} km, max |err| {np.abs(err).max():.0f} km, "
          f"sigma {det.sigma_range_km.mean():.0f} km, max |err|/sigma {np.abs(z).max():.2f}; "
          f"rehearsal {t_capture:.1f} s, run {t_run:.1f} s")
    assert np.abs(z).max() < 3.5  # every range within its stated uncertainty
    assert np.abs(err).max() < 0.03 * np.mean(list(truth.values()))

"""Issue 18's acceptance for the orbits (slow: ~20 tracks of an hour each), measured on
truth-derived tracks of the paper night's MEO objects (tests/orbit_acceptance.py), and the
orbit fit's time per track (bench)."""

from __future__ import annotations

import pytest
from orbit_acceptance import MEO, figures, summary


@pytest.fixture(scope="module")
def hour_passes():
    rows = [figures(sat, start, 60.0, seed) for sat, start in MEO.items() for seed in range(5)]
    s = summary(rows)
    print("\nhour-long MEO passes at 8 s:", {k: round(v, 4) for k, v in s.items()})
    return s


@pytest.mark.slow
def test_orbit_at_the_detections_has_at_most_half_their_3d_rms(hour_passes):
    assert hour_passes["ratio_max"] <= 0.5


@pytest.mark.slow
def test_element_set_points_within_0_2_deg_six_hours_past_the_pass(hour_passes):
    assert hour_passes["sep_6h_deg_max"] <= 0.2


@pytest.mark.slow
def test_covariance_3_sigma_covers_the_epoch_position_error_in_90_percent(hour_passes):
    assert hour_passes["coverage_epoch_3d"] >= 0.9


@pytest.mark.bench
def test_bench_orbit_fit_per_track():
    for minutes in (2.4, 60.0):
        s = summary([figures(23953, MEO[23953], minutes, seed) for seed in range(3)])
        print(f"\norbit fit of a {minutes:g}-min track (8 s cadence): "
              f"{s['seconds_per_track']:.2f} s per track")

"""Linking detections into tracks by their motion (algorithms.tracks), on hand-made passes.

Two objects cross on the sky: at the pair of the crossing their directions coincide to a
few arcsec, and they are at similar ranges; before and after, each moves on its own straight
line. Their detections carry no identification: only the motion can keep them apart.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from algorithms.tracks import TracksConfig, build_tracks, link_region

T0 = pd.Timestamp("2012-10-22T22:00:00", tz="UTC")
CADENCE_S = 8.0


def _pass(ra0, dec0, rate_ra, rate_dec, range0_km, range_rate, n, *, skip=(), obj=None,
          pair0=0):
    """Detections of one object moving on a straight line (arcsec/s), one per pair."""
    rows = []
    for k in range(n):
        if k in skip:
            continue
        t = k * CADENCE_S
        rows.append({
            "pair_id": f"p{pair0 + k:03d}", "x_left": 100.0 + k, "y_left": 200.0 + ra0,
            "t_obs": T0 + pd.Timedelta(seconds=t),
            "ra_left_deg": ra0 + rate_ra * t / 3600.0 / np.cos(np.radians(dec0)),
            "dec_left_deg": dec0 + rate_dec * t / 3600.0,
            "sigma_left_arcsec": 0.5, "sigma_along_arcsec": 1.2,
            "range_left_km": range0_km + range_rate * t, "sigma_range_km": 10.0,
            "object_id": obj})
    return rows


def _pairs(n, region="R1"):
    return pd.DataFrame({"pair_id": [f"p{k:03d}" for k in range(n)], "region": region,
                         "t_mid": [T0 + pd.Timedelta(seconds=k * CADENCE_S) for k in range(n)],
                         "status": "paired"})


def _crossing(skip_a=(), skip_b=()):
    # A moves east, B north-east; both pass (30.1, 45.1) at pair 10 (t = 80 s)
    t_x = 80.0
    a = _pass(30.1 - 36 * t_x / 3600 / np.cos(np.radians(45.1)), 45.1, 36.0, 0.0, 20300.0,
              0.5, 21, skip=skip_a)
    b = _pass(30.1 - 25 * t_x / 3600 / np.cos(np.radians(45.1)), 45.1 - 25 * t_x / 3600,
              25.0, 25.0, 20330.0, -0.3, 21, skip=skip_b)
    for r in a:
        r["truth"] = "A"
    for r in b:
        r["truth"] = "B"
        r["x_left"] += 1000.0
    return pd.DataFrame(a + b)


def _link(det, n_pairs=21, config=None):
    tracks, members = build_tracks(det.drop(columns="truth"), _pairs(n_pairs), (), config)
    got = members.merge(det[["pair_id", "x_left", "truth"]], on=["pair_id", "x_left"])
    return tracks, got


def test_two_objects_crossing_keep_their_own_tracks():
    tracks, got = _link(_crossing())
    assert len(tracks) == 2 and (tracks.status == "ok").all()
    assert got.groupby("track_id").truth.nunique().max() == 1
    assert sorted(got.groupby("track_id").size()) == [21, 21]


def test_a_crossing_with_missed_pairs_on_both_sides_keeps_the_tracks():
    tracks, got = _link(_crossing(skip_a=(9, 10), skip_b=(11,)))
    assert len(tracks) == 2
    assert got.groupby("track_id").truth.nunique().max() == 1
    assert sorted(got.groupby("track_id").size()) == [19, 20]


def test_more_missed_pairs_than_allowed_split_the_track():
    det = pd.DataFrame(_pass(30.0, 45.0, 36.0, 0.0, 20300.0, 0.5, 12, skip=(4, 5, 6)))
    det["truth"] = "A"
    tracks, _ = _link(det, 12, TracksConfig(max_missed_pairs=2))
    assert len(tracks) == 2
    tracks, _ = _link(det, 12, TracksConfig(max_missed_pairs=3))
    assert len(tracks) == 1


def test_uncorrelated_tracks_are_numbered_from_90000_by_start_time_skipping_the_catalog():
    a = _pass(30.0, 45.0, 36.0, 0.0, 20300.0, 0.5, 6)
    b = _pass(50.0, 20.0, 20.0, 5.0, 25000.0, 1.0, 6, pair0=1)
    c = _pass(70.0, 10.0, 20.0, 5.0, 25000.0, 1.0, 5, obj="12345", pair0=1)
    for r in b + c:
        r["t_obs"] = r["t_obs"] + pd.Timedelta(seconds=CADENCE_S)
    det = pd.DataFrame(a + b + c)
    tracks, _ = build_tracks(det, _pairs(8), catalog_numbers=[90000, 12345])
    assert tracks.track_id.tolist() == ["T0001", "T0002", "T0003"]
    # b and c start together: the tie goes by region, then the first detection's key
    assert tracks.object_id.tolist() == ["90001", "90002", "12345"]
    assert tracks.correlated.tolist() == [False, False, True]


def test_identified_and_unidentified_detections_link_alike():
    det = _crossing()
    plain, _ = _link(det)
    det["object_id"] = det.truth.map({"A": "111", "B": "222"})
    named, got = _link(det)
    assert plain.n_detections.tolist() == named.n_detections.tolist()
    assert sorted(named.object_id) == ["111", "222"] and named.correlated.all()


def test_a_single_detection_is_a_short_track_without_a_number():
    det = pd.DataFrame(_pass(30.0, 45.0, 36.0, 0.0, 20300.0, 0.5, 1))
    tracks, members = build_tracks(det, _pairs(3))
    assert tracks.status.tolist() == ["short"] and tracks.object_id.isna().all()
    assert len(members) == 1


def test_link_region_labels_in_order_of_creation():
    det = _crossing()
    t_s = (det.t_obs - T0).dt.total_seconds().to_numpy()
    pair = det.pair_id.str[1:].astype(int).to_numpy()
    labels = link_region(det, t_s, pair, np.arange(21) * CADENCE_S)
    assert set(labels) == {0, 1}
    assert (labels[det.truth.to_numpy() == "A"] == labels[0]).all()

"""The detections' times and directions, and the tracks stage, on the stand-in night.

The stand-in night (tests/triangulate_standin.py) has the paper's six passes cut to 40 s,
streaks from the simulator's truth with pixels lost at one end now and then (a star's mask),
and false blobs. Truth directions at each detection's ``t_obs``: the object's SGP4 state,
its apparent direction (the simulator's and predictions' model), in the convention of
:mod:`geometry.topocentric` (pinned against astropy in test_geometry_topocentric).
"""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest
from astropy.time import Time

from geometry import Station, apparent_direction_itrs, parse_tles, propagate_itrs
from geometry.sky import angular_separation, radec_to_unit
from geometry.topocentric import topocentric_radec_deg
from pipelines.runner import run_stage
from schemas import Archive, read_table
from stages.tracks import TracksStage


def _t(archive, name, night):
    return read_table(name, archive.path(name, night=night)).to_pandas()


@pytest.fixture(scope="module")
def tracked(standin_short_paper, tmp_path_factory):
    src, night = standin_short_paper
    archive = Archive(tmp_path_factory.mktemp("tracks") / "archive")
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    run_stage(TracksStage(), archive, night)
    return archive, night


def _truth_errors(archive, night):
    """Per identified detection and station: the angle (arcsec) between its direction and
    the truth at t_obs, and its stated sigma (the larger of across and along)."""
    det = _t(archive, "detections", night)
    det = det[det.object_id.notna()]
    man = archive.manifest(night)
    tles = {str(t.satnum): t for t in parse_tles(
        archive.path("tle", night=night).read_text().splitlines())}
    out = []
    for side, st in (("left", man.left), ("right", man.right)):
        o = Station(st.id, st.lat_deg, st.lon_deg, st.height_m).itrs_km
        for d in det.itertuples():
            t = Time(d.t_obs.tz_convert(None).to_datetime64(), scale="utc")
            s = propagate_itrs([tles[d.object_id]], t)
            ray = apparent_direction_itrs(s.position_km[0], s.velocity_km_s[0], o)
            ra, dec = topocentric_radec_deg(ray, o, Time([t]))
            truth = radec_to_unit(np.radians(ra[0]), np.radians(dec[0]))
            got = radec_to_unit(np.radians(getattr(d, f"ra_{side}_deg")),
                                np.radians(getattr(d, f"dec_{side}_deg")))
            err = np.degrees(angular_separation(got, truth)) * 3600
            sig = max(d.sigma_along_arcsec, getattr(d, f"sigma_{side}_arcsec"))
            out.append((d.cut, err, sig))
    return pd.DataFrame(out, columns=["cut", "err_arcsec", "sigma_arcsec"])


def test_directions_at_t_obs_are_within_their_stated_sigmas_of_the_truth(tracked):
    """As a Gaussian error would be: 97 % within 3 sigma, none beyond 5 (with the synthetic
    element sets, where ../shared is absent, two of 152 whole streaks are at 3.6 sigma)."""
    e = _truth_errors(*tracked)
    assert len(e) and e.cut.notna().any()  # the stand-in cuts some streaks
    z = e.err_arcsec / e.sigma_arcsec
    assert (z <= 3).mean() >= 0.97 and (z <= 5).all(), e[z > 3]
    whole = e[e.cut.isna()]
    assert whole.err_arcsec.median() < 2.0


def test_a_whole_streak_is_observed_at_its_mid_exposure(tracked):
    det = _t(tracked[0], "detections", tracked[1])
    whole = det[det.cut.isna()]
    assert (whole.t_obs == whole.t_mid).all()
    assert (det.sigma_along_arcsec >= 0).all() and det.ra_left_deg.notna().all()


def test_each_object_forms_one_track_per_pass(tracked):
    archive, night = tracked
    tracks = _t(archive, "tracks", night)
    members = _t(archive, "track_detections", night)
    det = _t(archive, "detections", night)
    ok = tracks[tracks.status == "ok"]
    real = ok[ok.correlated]
    assert real.object_id.is_unique  # one track per object (one pass each)
    got = members.merge(tracks[["track_id", "object_id"]], on="track_id",
                        suffixes=("", "_track"))
    named = got[got.object_id.notna() & got.track_id.isin(real.track_id)]
    assert (named.object_id == named.object_id_track).all()  # no detection of another
    identified = det[det.object_id.notna()]
    assert len(named) >= 0.95 * len(identified)


def test_tracks_tables_follow_their_schemas_and_order(tracked):
    archive, night = tracked
    tracks = _t(archive, "tracks", night)
    assert tracks.track_id.tolist() == [f"T{k:04d}" for k in range(1, len(tracks) + 1)]
    assert tracks.t_start.is_monotonic_increasing
    members = _t(archive, "track_detections", night)
    assert set(members.track_id) == set(tracks.track_id)
    counts = members.groupby("track_id").size()
    assert (tracks.set_index("track_id").n_detections == counts).all()

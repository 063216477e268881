"""The ``orbits`` stage on the simulated small night: its detections made from the
simulator's truth (truth/objects.parquet: the true ECEF positions at the light-time epochs)
with the issue-18 columns added here (~1" directions, ~10 km ranges), one track of the GPS
object and one too short to fit."""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
from astropy.coordinates import GCRS, ITRS, CartesianRepresentation, EarthLocation
from astropy.time import Time
from sgp4.api import Satrec

from geometry.orbits import C_KM_S
from pipelines.runner import run_stage
from schemas import ARTIFACTS, get_artifact, read_table
from stages.orbits import OrbitsStage

#: the detections' columns of issue 18 (Part A adds them to `detections`, plan contract)
PLAN_COLUMNS = (("t_obs", pa.timestamp("ns", tz="UTC")), ("ra_left_deg", pa.float64()),
                ("dec_left_deg", pa.float64()), ("ra_right_deg", pa.float64()),
                ("dec_right_deg", pa.float64()), ("sigma_left_arcsec", pa.float64()),
                ("sigma_right_arcsec", pa.float64()), ("sigma_along_arcsec", pa.float64()),
                ("cut", pa.string()))
SIGMA_ARCSEC, SIGMA_RANGE_KM = 1.0, 10.0


@pytest.fixture
def with_plan_columns(monkeypatch):
    """`detections` with the plan's columns, until the tracks part lands them."""
    det = get_artifact("detections")
    have = set(det.schema.names)
    extra = [pa.field(n, t, nullable=True) for n, t in PLAN_COLUMNS if n not in have]
    if extra:
        schema = pa.schema(list(det.schema) + extra)
        monkeypatch.setitem(ARTIFACTS, "detections", dataclasses.replace(det, schema=schema))


def _station(manifest_station):
    return EarthLocation.from_geodetic(manifest_station.lon_deg * u.deg,
                                       manifest_station.lat_deg * u.deg,
                                       manifest_station.height_m * u.m)


def truth_detections(archive, night, seed=0) -> pd.DataFrame:
    """The night's detections as the triangulate stage and issue 18 make them, from the
    truth: each station's direction to the light-time position, noisy; the ranges noisy."""
    from schemas import read_manifest
    manifest = read_manifest(archive.path("night_manifest", night=night))
    truth = read_table("truth_objects", archive.path("truth_objects", night=night)).to_pandas()
    truth = truth.sort_values("t_mid").reset_index(drop=True)
    rng = np.random.default_rng(seed)
    t = Time(truth.t_mid.dt.tz_convert(None).to_numpy("datetime64[ns]"), scale="utc")
    lt = truth[["x_ecef_lt_km", "y_ecef_lt_km", "z_ecef_lt_km"]].to_numpy()
    tau = truth.range_left_km.to_numpy() / C_KM_S
    t_em = t - tau * u.s
    obj = ITRS(CartesianRepresentation(lt.T * u.km), obstime=t_em).transform_to(
        GCRS(obstime=t_em)).cartesian.xyz.to_value(u.km).T
    out = {"night": night, "pair_id": truth.pair_id, "t_mid": truth.t_mid, "t_obs": truth.t_mid,
           "left_frame": "l", "right_frame": "r", "x_left": truth.left_xc,
           "y_left": truth.left_yc, "x_right": truth.right_xc, "y_right": truth.right_yc,
           "epipolar_dist_px": 0.1, "sigma_range_km": SIGMA_RANGE_KM,
           "object_id": truth.object_id, "sigma_time_px": 0.0,
           "sigma_along_arcsec": SIGMA_ARCSEC, "cut": None}
    for side, st in (("left", manifest.left), ("right", manifest.right)):
        pos = _station(st).get_gcrs_posvel(t)[0].xyz.to_value(u.km).T
        d = obj - pos
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        d += rng.normal(0.0, SIGMA_ARCSEC * np.pi / 648000.0, d.shape)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        out[f"ra_{side}_deg"] = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360.0
        out[f"dec_{side}_deg"] = np.degrees(np.arcsin(d[:, 2]))
        out[f"sigma_{side}_arcsec"] = SIGMA_ARCSEC
        out[f"range_{side}_km"] = (truth[f"range_{side}_km"].to_numpy()
                                   + rng.normal(0.0, SIGMA_RANGE_KM, len(truth)))
    noise = rng.normal(0.0, SIGMA_RANGE_KM / np.sqrt(3), lt.shape)
    for i, k in enumerate("xyz"):
        out[f"{k}_ecef_km"] = lt[:, i] + noise[:, i]
    return pd.DataFrame(out)


def write_tracks(archive, night, dets: pd.DataFrame) -> None:
    """Two tracks: the GPS object's detections (identified), and three of them alone."""
    n_short = 3
    members = pd.concat([dets.assign(track_id="T0001"),
                         dets.iloc[:n_short].assign(track_id="T0002", object_id=None)])
    members = members[["track_id", "pair_id", "x_left", "y_left", "t_obs", "object_id"]]
    tracks = pd.DataFrame({
        "track_id": ["T0001", "T0002"], "object_id": [dets.object_id.iloc[0], "90000"],
        "correlated": [True, False], "region": "r",
        "n_detections": np.array([len(dets), n_short], np.int32),
        "t_start": [dets.t_obs.min()] * 2, "t_end": [dets.t_obs.max(), dets.t_obs.iloc[2]],
        "status": "ok", "reason": None})
    from schemas import write_table
    write_table("tracks", tracks, archive.path("tracks", night=night))
    write_table("track_detections", members, archive.path("track_detections", night=night))
    write_table("detections", dets[get_artifact("detections").schema.names],
                archive.path("detections", night=night))


@pytest.fixture
def fitted_night(small_night_copy, with_plan_columns):
    archive, night = small_night_copy
    dets = truth_detections(archive, night)
    write_tracks(archive, night, dets)
    run_stage(OrbitsStage(), archive, night, upstream_checked=True)
    orbits = read_table("orbits", archive.path("orbits", night=night)).to_pandas()
    residuals = read_table("orbit_residuals",
                           archive.path("orbit_residuals", night=night)).to_pandas()
    return archive, night, dets, orbits, residuals


def test_identified_track_gets_an_orbit_closer_to_the_truth_than_its_detections(fitted_night):
    archive, night, dets, orbits, _ = fitted_night
    row = orbits.set_index("track_id").loc["T0001"]
    assert row.status == "ok" and row.n_obs == len(dets) and row.correlated
    assert 0.5 < row.rms_weighted < 2.0
    assert len(row.covariance) == 36
    cov = np.reshape(row.covariance, (6, 6))
    assert np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)
    # against its catalog set (the simulator's truth) over the pass, against the detections'
    # own 3-D error (10 km here)
    cat_3d = np.sqrt(row.cat_radial_rms_km ** 2 + row.cat_intrack_rms_km ** 2
                     + row.cat_crosstrack_rms_km ** 2)
    assert cat_3d < 0.5 * SIGMA_RANGE_KM
    assert pd.isna(row.flag)


def test_fitted_element_set_parses_with_the_tracks_catalog_number(fitted_night):
    _, _, dets, orbits, _ = fitted_night
    row = orbits.set_index("track_id").loc["T0001"]
    sat = Satrec.twoline2rv(row.tle_line1, row.tle_line2)
    assert str(sat.satnum) == dets.object_id.iloc[0]
    assert abs(sat.jdsatepoch + sat.jdsatepochF
               - Time(row.epoch.tz_convert(None).to_datetime64(), scale="utc").jd) < 1e-7


def test_short_track_fails_with_its_reason(fitted_night):
    _, _, _, orbits, residuals = fitted_night
    row = orbits.set_index("track_id").loc["T0002"]
    assert row.status == "failed" and "fewer than 5" in row.reason and row.object_id == "90000"
    assert "T0002" not in set(residuals.track_id)


def test_residuals_have_a_row_per_detection_and_station(fitted_night):
    _, _, dets, _, residuals = fitted_night
    res = residuals[residuals.track_id == "T0001"]
    assert len(res) == 2 * len(dets) and set(res.station) == {"feleacu", "marisel"}
    assert res.used.all()
    z = np.concatenate([res.z_ra, res.z_dec, res.z_range])
    assert 0.4 < np.sqrt(np.mean(z ** 2)) < 2.0

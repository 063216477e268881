"""The weighted least-squares orbit of a track (both stations' angles and the ranges),
on tracks made from a real GPS element set: SGP4 moved to GCRS by astropy and seen from the
paper's stations with the light time (tests/orbit_truth.py), independent of the fit's own
propagator and frames."""

from __future__ import annotations

import numpy as np
import pytest
from orbit_truth import STATIONS, element_set, simulated_track, truth_gcrs
from sgp4.api import Satrec

from algorithms.orbits import OrbitsConfig, fit_track
from geometry import Station
from geometry.orbits import tle_checksum

SITES = {"left": Station("feleacu", *STATIONS["feleacu"]),
         "right": Station("marisel", *STATIONS["marisel"])}
GPS = 23953  # NAVSTAR 38, the paper's GPS PRN 10
QUICK = OrbitsConfig(elements_after_h=1.0, elements_step_s=600.0)


def fit(track, **kw):
    return fit_track(track.assign(pair_id=[f"p{i:03d}" for i in range(len(track))]), SITES,
                     90000, kw.pop("cfg", QUICK), **kw)


@pytest.fixture(scope="module")
def noisy_track():
    return simulated_track(GPS, "2012-10-22T22:10:00", 20.0, seed=4)


def test_noise_free_track_is_fitted_to_its_truth_light_time_and_frames_included():
    track = simulated_track(GPS, "2012-10-22T22:20:00", 6.0, sigma_arcsec=1e-3,
                            sigma_range_km=1e-3)
    orbit = fit(track)
    res = orbit.residuals
    assert np.max(np.hypot(res.d_ra_arcsec, res.d_dec_arcsec)) < 0.02
    assert np.max(np.abs(res.d_range_km)) < 0.005
    # without the light time (~0.07 s) the fit would put the object ~0.27 km back in-track
    l1, l2 = element_set(GPS)
    truth = truth_gcrs(l1, l2, orbit.epoch.reshape(1))[0]
    assert np.linalg.norm(orbit.fit.state[:3] - truth[:3]) < 0.03


def test_orbit_at_the_detections_is_far_closer_to_the_truth_than_the_detections(noisy_track):
    orbit = fit(noisy_track)
    n = len(noisy_track)
    truth = noisy_track[["truth_x", "truth_y", "truth_z"]].to_numpy()
    at = orbit.fit.residuals.emission_states[:n, :3]
    tri = at - orbit.residuals[["dx_km", "dy_km", "dz_km"]].to_numpy()[:n]
    rms = lambda d: np.sqrt(np.mean(np.sum(d ** 2, axis=1)))  # noqa: E731
    assert rms(at - truth) < 0.1 * rms(tri - truth)
    assert 0.9 < orbit.fit.rms_weighted < 1.1  # the sigmas describe the noise


def test_covariance_covers_the_epoch_position_error(noisy_track):
    orbit = fit(noisy_track)
    l1, l2 = element_set(GPS)
    err = orbit.fit.state[:3] - truth_gcrs(l1, l2, orbit.epoch.reshape(1))[0, :3]
    assert err @ np.linalg.inv(orbit.fit.covariance[:3, :3]) @ err < 14.16  # chi2(3), 3 sigma


def test_outliers_are_rejected_and_the_rest_kept():
    track = simulated_track(GPS, "2012-10-22T22:10:00", 10.0, seed=2, outliers=3)
    orbit = fit(track)
    assert np.array_equal(~orbit.fit.used, track.outlier.to_numpy())
    assert orbit.fit.rounds >= 2


def test_catalog_comparison_agrees_with_the_true_element_set(noisy_track):
    l1, l2 = element_set(GPS)
    orbit = fit(noisy_track, catalog=Satrec.twoline2rv(l1, l2))
    assert max(orbit.catalog_ric_rms_km) < 1.0 and not orbit.far_from_elements


def test_a_manoeuvred_object_is_flagged_far_from_its_elements(noisy_track):
    l1, l2 = element_set(GPS)
    # the catalog set of an object that has since moved: its mean anomaly 0.5 deg off
    shifted = l2[:43] + f"{(float(l2[43:51]) + 0.5) % 360:8.4f}" + l2[51:68]
    shifted += str(tle_checksum(shifted))
    orbit = fit(noisy_track, catalog=Satrec.twoline2rv(l1, shifted))
    assert orbit.far_from_elements and orbit.catalog_ric_rms_km[1] > 100.0

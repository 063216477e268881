"""SGP4 element sets fitted to an orbit, and the radial / in-track / cross-track comparison."""

from __future__ import annotations

import astropy.units as u
import numpy as np
from astropy.time import Time
from orbit_truth import element_set
from sgp4.api import Satrec

from algorithms.orbits import fit_element_set, osculating_elements, ric_difference
from geometry import parse_tles
from geometry.orbits import tle_checksum

EPOCH = Time("2012-10-22T22:30:00", scale="utc")


def test_element_set_fitted_to_sgp4_positions_reproduces_them_over_six_hours():
    l1, l2 = element_set(23953)
    sat = Satrec.twoline2rv(l1, l2)
    times = EPOCH + np.arange(0.0, 7 * 3600.0, 300.0) * u.s
    _, r, _ = sat.sgp4_array(times.jd1, times.jd2)
    _, r0, v0 = sat.sgp4(EPOCH.jd1, EPOCH.jd2)
    fitted = fit_element_set(EPOCH, times, np.asarray(r), np.concatenate([r0, v0]), 90123)
    assert fitted.rms_km < 0.1  # the lines' rounding is ~50 m
    _, back, _ = Satrec.twoline2rv(fitted.line1, fitted.line2).sgp4_array(times.jd1, times.jd2)
    assert np.max(np.linalg.norm(np.asarray(back) - r, axis=1)) < 0.2


def test_fitted_lines_carry_checksums_the_catalog_number_and_the_epoch():
    l1, l2 = element_set(25030)
    sat = Satrec.twoline2rv(l1, l2)
    times = EPOCH + np.arange(0.0, 3600.0, 300.0) * u.s
    _, r, _ = sat.sgp4_array(times.jd1, times.jd2)
    _, r0, v0 = sat.sgp4(EPOCH.jd1, EPOCH.jd2)
    f = fit_element_set(EPOCH, times, np.asarray(r), np.concatenate([r0, v0]), 90001)
    for line in (f.line1, f.line2):
        assert len(line) == 69 and int(line[68]) == tle_checksum(line)
    (tle,) = parse_tles(["FIT", f.line1, f.line2], strict=True)
    assert tle.satnum == 90001
    assert abs((tle.epoch - EPOCH).to_value(u.s)) < 1e-3


def test_osculating_elements_of_a_circular_inclined_orbit():
    mu = 398_600.8
    a, inc = 26560.0, np.radians(55.0)
    v = np.sqrt(mu / a)
    el = osculating_elements([a, 0.0, 0.0], [0.0, v * np.cos(inc), v * np.sin(inc)])
    assert np.isclose(el["a"], a) and el["e"] < 1e-12 and np.isclose(el["i"], inc)
    assert np.isclose(el["node"], 0.0)


def test_ric_difference_names_radial_in_track_and_cross_track_offsets():
    state = np.array([[26560.0, 0.0, 0.0, 0.0, 3.874, 0.0]])
    for offset, axis in (([1.0, 0, 0], 0), ([0, 1.0, 0], 1), ([0, 0, 1.0], 2)):
        ric = ric_difference(state, state[:, :3] - np.array(offset))
        assert np.allclose(ric[0], np.eye(3)[axis])

"""The orbit class of an element set: one rule for the simulator's truth and the predictions."""

from __future__ import annotations

from collections import Counter

import pytest

from geometry import Tle, orbit_class, read_tles
from geometry.orbits import tle_checksum

# a NAVSTAR-like line 2 (e 0.0046, 2.0056 rev/day) whose e and n the tests replace
L1 = "1 23953U 96041A   12295.56862083 -.00000058  00000-0  10000-3 0  4669"
L2 = "2 23953  54.1838  68.3225 0046148 227.0427 132.5717  2.00565018117085"


def _tle(ecc7: str, mean_motion: str) -> Tle:
    line = L2[:26] + ecc7 + L2[33:52] + mean_motion + L2[63:68]
    return Tle("TEST", L1, line + str(tle_checksum(line)), 23953)


@pytest.mark.parametrize("ecc7,n,cls", [
    ("0046148", " 2.00565018", "MEO"),  # GPS
    ("7131618", " 2.24795407", "HEO"),  # Molniya
    ("2500001", " 2.00565018", "HEO"),  # just over e 0.25
    ("2500000", " 2.00565018", "MEO"),  # at e 0.25: the period decides
    ("3991407", " 7.63401140", "HEO"),  # eccentric before fast
    ("0013730", " 1.00298513", "GEO"),  # geosynchronous
    ("0001000", " 0.91000000", "GEO"),
    ("0001000", " 1.10000000", "MEO"),  # the GEO band is open
    ("0001000", "15.50000000", "LEO"),
    ("0001000", " 6.00000000", "MEO"),  # the LEO bound is open
    ("0001000", " 6.00100000", "LEO"),
])
def test_class_follows_eccentricity_then_mean_motion(ecc7, n, cls):
    assert orbit_class(_tle(ecc7, n)) == cls


def test_paper_night_sets_are_gnss_molniya_and_one_geosynchronous(testdata):
    tles = read_tles(testdata / "tle_2012-10-22_gnss_molniya.txt", strict=False)
    classes = {t.name.strip(): orbit_class(t) for t in tles}
    assert Counter(classes.values()) == {"MEO": 185, "HEO": 46, "GEO": 1}
    assert classes["MOLNIYA 1-S"] == "GEO"
    assert classes["MOLNIYA 1-44"] == "HEO"  # e 0.40: the only set between 0.25 and 0.5
    assert all(c == "MEO" for name, c in classes.items()
               if "GLONASS" in name or "NAVSTAR" in name)

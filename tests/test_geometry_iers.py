"""Importing geometry configures astropy for offline use (bundled IERS tables only)."""

from __future__ import annotations

import warnings

import pytest
from astropy.time import Time
from astropy.utils import iers

import geometry


def test_import_configures_astropy_offline():
    geometry.configure_offline()
    assert iers.conf.auto_download is False
    assert iers.conf.auto_max_age is None
    assert iers.conf.iers_degraded_accuracy == "warn"


def test_paper_night_has_earth_orientation_without_download():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no degraded-accuracy warning for 2012
        dut1 = Time("2012-10-22T22:30:00", scale="utc").delta_ut1_utc
    # IERS Bulletin B 298 (final values): UT1-UTC 353.8588 ms on 2012-10-22 0h UTC and
    # 353.0058 ms on 10-23, i.e. 353.06 ms at 22:30 by linear interpolation; a table missing
    # or not applied gives 0 (or a leap second off), different bulletins agree to ~0.1 ms
    assert dut1 == pytest.approx(0.35306, abs=0.001)

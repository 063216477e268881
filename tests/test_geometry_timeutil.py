"""Time tags: conversion to UTC astropy Time and mid-exposure epochs."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest
from astropy.time import Time

from geometry import mid_exposure, to_time

REF = Time("2012-10-22T22:30:00", scale="utc")


def _same(t, ref=REF, tol_s=1e-6):
    assert t.scale == "utc"
    assert np.all(np.abs((t - ref).sec) < tol_s)


def test_mid_exposure_is_start_plus_half_exptime():
    t = mid_exposure("2012-10-22T22:29:57.5", 5.0)
    _same(t)


def test_mid_exposure_broadcasts_arrays():
    t = mid_exposure(["2012-10-22T22:29:57.5", "2012-10-22T22:29:55"], [5.0, 10.0])
    _same(t)
    assert t.shape == (2,)


def test_mid_exposure_rejects_negative_exptime():
    with pytest.raises(ValueError):
        mid_exposure(REF, -1.0)


def test_to_time_accepts_iso_strings():
    _same(to_time("2012-10-22T22:30:00"))
    _same(to_time("2012-10-22 22:30:00.000"))


def test_to_time_converts_time_in_other_scales_to_utc():
    t = to_time(REF.tai)
    _same(t)


def test_to_time_naive_datetime_is_utc():
    _same(to_time(dt.datetime(2012, 10, 22, 22, 30)))


def test_to_time_aware_datetime_is_converted_to_utc():
    tz = dt.timezone(dt.timedelta(hours=3))  # the paper's UTC+3
    _same(to_time(dt.datetime(2012, 10, 23, 1, 30, tzinfo=tz)))


def test_to_time_accepts_numpy_datetime64_scalar_and_array():
    _same(to_time(np.datetime64("2012-10-22T22:30:00.000000000")))
    t = to_time(np.array(["2012-10-22T22:30:00", "2012-10-22T22:30:00"], dtype="M8[ns]"))
    _same(t)
    assert t.shape == (2,)


def test_to_time_accepts_pandas_timestamps():
    pd = pytest.importorskip("pandas")
    _same(to_time(pd.Timestamp("2012-10-22T22:30:00")))
    _same(to_time(pd.Timestamp("2012-10-23T01:30:00", tz="Etc/GMT-3")))
    idx = pd.DatetimeIndex(["2012-10-22T22:30:00", "2012-10-22T22:30:00"], tz="UTC")
    _same(to_time(idx))
    _same(to_time(pd.Series(idx)))


def test_to_time_refuses_bare_numbers():
    with pytest.raises(TypeError):
        to_time(2456223.4375)

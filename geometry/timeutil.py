"""Time tags: conversion to astropy ``Time`` (UTC) and mid-exposure epochs.

DESIGN "Conventions": FITS ``DATE-OBS`` is the exposure start (UTC); geometry uses the
mid-exposure time.
"""

from __future__ import annotations

import datetime as _dt

import astropy.units as u
import numpy as np
from astropy.time import Time

__all__ = ["mid_exposure", "to_time"]


def _datetime_to_utc_naive(x: _dt.datetime) -> _dt.datetime:
    if x.tzinfo is not None and x.utcoffset() is not None:
        x = x.astimezone(_dt.UTC).replace(tzinfo=None)
    return x


def to_time(x) -> Time:
    """Convert a time tag (or an array of them) to an astropy ``Time`` in the UTC scale.

    Accepted: ``Time`` (any scale: converted), ISO 8601 strings (``"2012-10-22T22:30:00"``,
    ``"2012-10-22 22:30:00.5"``), ``datetime.datetime`` (naive = UTC; aware = converted to
    UTC), ``datetime.date`` (midnight UTC), ``numpy.datetime64`` (taken as UTC), pandas
    ``Timestamp`` / ``DatetimeIndex`` / ``Series`` (naive = UTC; tz-aware = converted), and
    lists or arrays of any one of these. Bare numbers are refused (ambiguous).
    """
    if isinstance(x, Time):
        return x.utc
    if hasattr(x, "to_datetime64"):  # pandas Timestamp (tz-aware: the UTC instant)
        return Time(np.datetime64(x.to_datetime64(), "ns"), scale="utc")
    if hasattr(x, "dtype") and hasattr(x, "to_numpy") and not isinstance(x, np.ndarray):
        # pandas Index / Series; tz-aware values become their UTC instants
        arr = x.to_numpy(dtype="datetime64[ns]") if hasattr(x.dtype, "tz") else x.to_numpy()
        return to_time(arr)
    if isinstance(x, _dt.datetime):
        return Time(_datetime_to_utc_naive(x), scale="utc")
    if isinstance(x, _dt.date):
        return Time(_dt.datetime(x.year, x.month, x.day), scale="utc")
    if isinstance(x, (str, np.str_, np.datetime64)):
        return Time(x, scale="utc")
    if isinstance(x, (list, tuple, np.ndarray)):
        arr = np.asarray(x)
        if arr.dtype.kind == "M":
            return Time(arr, scale="utc")
        if arr.dtype.kind in "US":
            return Time(arr, scale="utc")
        if arr.dtype.kind == "O":
            flat = [to_time(v) for v in arr.ravel()]
            if not flat:
                raise ValueError("empty object array")
            t = Time(flat)
            return t.utc.reshape(arr.shape)
        raise TypeError(f"cannot interpret array of dtype {arr.dtype} as times")
    raise TypeError(f"cannot interpret {type(x).__name__} as a time")


def mid_exposure(date_obs, exptime_s) -> Time:
    """Mid-exposure epoch: ``DATE-OBS`` (exposure start, UTC) + ``EXPTIME`` / 2.

    Parameters
    ----------
    date_obs : time-like
        Anything :func:`to_time` accepts (scalar or array).
    exptime_s : float or array_like
        Exposure time(s), seconds; broadcast against ``date_obs``.

    Returns
    -------
    Time
        UTC scale.
    """
    exptime_s = np.asarray(exptime_s, dtype=float)
    if np.any(exptime_s < 0) or not np.all(np.isfinite(exptime_s)):
        raise ValueError("exptime_s must be finite and >= 0")
    return (to_time(date_obs) + (exptime_s / 2.0) * u.s).utc

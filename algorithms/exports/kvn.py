"""What the KVN writers of CCSDS messages share: epochs and keyword lines."""

from __future__ import annotations

import math

import pandas as pd

__all__ = ["ccsds_time", "kvn", "comment_lines"]


def ccsds_time(t) -> str:
    """``YYYY-MM-DDThh:mm:ss.ffffff`` (UTC, microseconds: the ms of the contract and more), the
    CCSDS ASCII time code A of the NDM standards (CCSDS 502.0-B-2, 7.5.10)."""
    ts = pd.Timestamp(t)
    if ts.tzinfo is not None:
        ts = ts.tz_convert("UTC").tz_localize(None)
    ts = ts.round("us")
    return ts.strftime("%Y-%m-%dT%H:%M:%S.") + f"{ts.microsecond:06d}"


def kvn(key: str, value) -> str:
    """One ``KEY = value`` line; a float must be finite."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{key}: {value} is not a finite number")
    return f"{key} = {value}"


def comment_lines(comments) -> list[str]:
    """``COMMENT`` lines, one per line of each comment (KVN has no multi-line values)."""
    return [f"COMMENT {line}".rstrip() for c in comments for line in str(c).splitlines()]

"""Per-process views of a night's tables, for partitioned stages whose units each need a few
rows of them (a pair's candidates, a frame's calibration).

Converting the night's Arrow table to pandas, and scanning it for one pair, cost more than
the unit itself on a night of hundreds of pairs; here each is done once per worker process.
"""

from __future__ import annotations

import os

import pandas as pd

__all__ = ["table_frame", "rows_where"]

_FRAMES: dict[tuple, pd.DataFrame] = {}
_GROUPS: dict[tuple, tuple] = {}
_LIMIT = 16


def table_frame(io, connection: str) -> pd.DataFrame | None:
    """The night's single table of an input connection as a DataFrame, or None if absent;
    converted once per process (keyed by path, size and mtime: a rewrite is read again)."""
    refs = io.refs(connection)
    if not refs:
        return None
    path = refs[0].path
    st = os.stat(path)
    key = (str(path), st.st_size, st.st_mtime_ns)
    frame = _FRAMES.get(key)
    if frame is None:  # (another thread's stage may clear the cache meanwhile: keep our own)
        frame = io.read(refs[0]).to_pandas()
        if len(_FRAMES) >= _LIMIT:
            _FRAMES.clear()
        _FRAMES[key] = frame
    return frame


def rows_where(df: pd.DataFrame, column: str, value) -> pd.DataFrame:
    """The rows of ``df`` with ``column == value``, in table order (as a boolean mask gives
    them), from a grouping made once per table and column. The cache holds the table itself,
    so its identity cannot be reused while the entry lives."""
    key = (id(df), column)
    hit = _GROUPS.get(key)
    if hit is None or hit[0] is not df:
        if len(_GROUPS) >= _LIMIT:
            _GROUPS.clear()
        hit = _GROUPS[key] = (df, dict(tuple(df.groupby(column, sort=False))), df.iloc[:0])
    return hit[1].get(value, hit[2])

"""Pairing the two stations' frames by mid-exposure time (paper Sec. 2.2), on their headers in
memory (no I/O): the ``pair`` stage's algorithm.

The GPS-triggered cameras of both stations expose together; a frame pairs with the other
station's frame whose mid-exposure is nearest, if within a tolerance. Every frame appears in
the output: paired, or unpaired / invalid with the reason, so nothing is silently dropped.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from schemas import make_pair_id

__all__ = ["pair_frames", "pairs_table"]

_COLUMNS = ["frame_id", "t_mid", "region"]


def pairs_table(frames: list[tuple[dict, Any]], manifest, tolerance_s: float) -> pd.DataFrame:
    """The night's ``pairs`` table from its frames: ``(ids, header)`` per raw frame, ``ids``
    the archive's ``station`` and ``frame``, ``header`` its FrameHeader or, where it could not
    be read, why. The manifest says which station is left and which right, and each frame's
    region (REGION, else the region ingest scheduled for it)."""
    left_id, right_id = manifest.left.id, manifest.right.id
    rows = {left_id: [], right_id: []}
    bad = []
    for ids, h in frames:
        if isinstance(h, str):
            bad.append((ids, h))
            continue
        if h.station not in rows:
            bad.append((ids, f"station {h.station!r} is neither the left ({left_id}) nor "
                             f"the right ({right_id}) station of the manifest"))
            continue
        rows[h.station].append({"frame_id": h.frame_id,
                                "t_mid": pd.Timestamp(h.t_mid.utc.datetime64, tz="UTC"),
                                "region": manifest.region_of(h)})
    left = pd.DataFrame(rows[left_id], columns=_COLUMNS).sort_values("t_mid", kind="stable")
    right = pd.DataFrame(rows[right_id], columns=_COLUMNS).sort_values("t_mid", kind="stable")
    table = pair_frames(left.reset_index(drop=True), right.reset_index(drop=True), tolerance_s)
    invalid = [{"pair_id": f"invalid__{ids['station']}.{ids['frame']}", "region": None,
                "t_mid": pd.NaT,
                "left_frame": ids["frame"] if ids["station"] == left_id else None,
                "right_frame": ids["frame"] if ids["station"] == right_id else None,
                "dt_s": np.nan, "status": "invalid", "reason": reason}
               for ids, reason in bad]
    if invalid:
        table = pd.concat([table, pd.DataFrame(invalid, columns=table.columns)],
                          ignore_index=True)
    table["left_station"], table["right_station"] = left_id, right_id
    return table


def pair_frames(left: pd.DataFrame, right: pd.DataFrame, tolerance_s: float) -> pd.DataFrame:
    """Pair two stations' frames by mid-exposure time, one to one.

    ``left``/``right`` have columns ``frame_id``, ``t_mid`` (datetime64[ns, UTC]), ``region``.
    Candidate pairs within the tolerance are taken in order of increasing time difference.
    Returns the rows of the ``pairs`` artifact without the station columns.
    """
    lt = left.t_mid.to_numpy(dtype="datetime64[ns]").astype(np.int64)
    rt = right.t_mid.to_numpy(dtype="datetime64[ns]").astype(np.int64)
    cand = []
    if len(lt) and len(rt):
        order = np.argsort(rt, kind="stable")
        for i, t in enumerate(lt):
            k = np.searchsorted(rt[order], t)
            for j in order[max(k - 1, 0):k + 1]:
                dt = (rt[j] - t) / 1e9
                if abs(dt) <= tolerance_s:
                    cand.append((abs(dt), i, int(j), dt))
    cand.sort()
    used_l, used_r, rows = set(), set(), []
    for _, i, j, dt in cand:
        if i in used_l or j in used_r:
            continue
        lr, rr = left.iloc[i], right.iloc[j]
        if lr.region and rr.region and lr.region != rr.region:
            continue
        used_l.add(i)
        used_r.add(j)
        mid = pd.Timestamp((lt[i] + rt[j]) // 2, tz="UTC")
        rows.append({"pair_id": make_pair_id(lr.frame_id, rr.frame_id),
                     "region": lr.region or rr.region, "t_mid": mid,
                     "left_frame": lr.frame_id, "right_frame": rr.frame_id, "dt_s": dt,
                     "status": "paired", "reason": None})
    for side, table, used, times, other in (("left", left, used_l, lt, rt),
                                            ("right", right, used_r, rt, lt)):
        for i in range(len(table)):
            if i in used:
                continue
            row = table.iloc[i]
            if len(other):
                nearest = float(np.min(np.abs(other - times[i])) / 1e9)
                reason = (f"no frame of the other station within {tolerance_s:g} s "
                          f"(nearest {nearest:.3f} s)")
            else:
                reason = "the other station has no valid frames"
            rows.append({
                "pair_id": (f"{row.frame_id}__unpaired" if side == "left"
                            else f"unpaired__{row.frame_id}"),
                "region": row.region, "t_mid": row.t_mid,
                "left_frame": row.frame_id if side == "left" else None,
                "right_frame": row.frame_id if side == "right" else None,
                "dt_s": np.nan, "status": "unpaired", "reason": reason})
    return pd.DataFrame(rows, columns=["pair_id", "region", "t_mid", "left_frame",
                                       "right_frame", "dt_s", "status", "reason"])

"""Which camera places each pair's frames for the predictions, from the night's calibrations
in memory (no I/O), and why a night gave no prediction."""

from __future__ import annotations

import numpy as np
import pandas as pd

from algorithms.astrometry.camera import camera_from_row
from geometry.orbits import Tle

from .predict import PairCameras

__all__ = ["pair_cameras", "why_no_prediction"]


def pair_cameras(pairs: pd.DataFrame, cals: pd.DataFrame | None, manifest) -> list[PairCameras]:
    """Per stereo pair (``pairs`` rows, in their order), its time and both cameras: the
    frame's own calibration (``calibrated``), else that of the nearest calibrated frame in time
    of its station and region (``neighbour``), else none (``none``; also without ``cals``)."""
    st_l, st_r = manifest.left, manifest.right
    ok, rows = {}, {}
    if cals is not None:
        good = cals[cals.status == "ok"].sort_values("t_mid")
        ok = {sid: g for sid, g in good.groupby("station")}
        # first row of each (station, frame): a look-up per pair, not a scan of the night
        rows = {(sid, fid): r for sid, g in ok.items()
                for fid, r in g.drop_duplicates("frame_id").set_index("frame_id",
                                                                     drop=False).iterrows()}

    def camera(frame, station, region, t):
        if cals is None:
            return None, "none"
        g = ok.get(station.id)
        if g is None or g.empty:
            return None, "none"
        w, h = station.camera.width_px, station.camera.height_px
        mine = rows.get((station.id, frame))
        if mine is not None:
            return camera_from_row(mine, w, h), "calibrated"
        same = g[g.region == region] if region is not None else g
        if same.empty:
            return None, "none"
        k = int(np.argmin(np.abs((same.t_mid - t).dt.total_seconds().to_numpy())))
        return camera_from_row(same.iloc[k], w, h), "neighbour"

    items = []
    for p in pairs.itertuples(index=False):
        cl, sl = camera(p.left_frame, st_l, p.region, p.t_mid)
        cr, sr = camera(p.right_frame, st_r, p.region, p.t_mid)
        items.append(PairCameras(p.pair_id, p.t_mid, cl, cr, sl, sr))
    return items


def why_no_prediction(tles: list[Tle], items: list[PairCameras], tle_file: str | None,
                      margin_px: float) -> str | None:
    """Why a night gave no prediction, in words that say what to check (None when it
    has no stereo pair: the pair stage says why)."""
    if not items:
        return None
    source = tle_file or "tle.txt"
    placed = [p for p in items if p.cam_left is not None or p.cam_right is not None]
    if not tles:
        return (f"no prediction: {source} holds no valid element set, so no detection "
                "can be identified")
    if not placed:
        return ("no prediction: no frame of a pair is calibrated, so no field is known "
                "to predict in")
    days = sorted({t.epoch.utc.iso[:10] for t in tles})
    first, last = min(p.t_mid for p in placed), max(p.t_mid for p in placed)
    if len(tles) == 1:
        which = (f"the one element set of {source} ({tles[0].name.strip() or tles[0].satnum}"
                 f", epoch {days[0]}) does not come")
    else:
        span = f"epoch {days[0]}" if len(days) == 1 else f"epochs {days[0]} to {days[-1]}"
        which = f"none of the {len(tles)} element sets of {source} ({span}) comes"
    return (f"no object over any field: {which} within {margin_px:g} px of a "
            f"field of the {len(placed)} pairs ({first:%Y-%m-%d %H:%M} to {last:%H:%M} "
            "UTC), so no detection can be identified; check that the element sets are "
            "this night's and hold the objects observed")

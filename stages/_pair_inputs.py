"""What one pair's differencing reads (the ``difference`` and ``rematch`` stages): the get step
of both. :func:`pair_inputs` gathers, from the night's ``calibrations`` and ``star_matches``
tables (:class:`FrameTables`), the :class:`algorithms.diffim.PairInputs` that
:func:`algorithms.diffim.difference_pair` differences.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from algorithms.diffim import DifferenceConfig, PairInputs
from algorithms.diffim.registration import frame_stars
from geometry.sensor import SensorView

__all__ = ["FrameTables", "pair_inputs"]


@dataclass(frozen=True)
class FrameTables:
    """The night's ``calibrations`` table, and a frame's rows of it and of ``star_matches``
    (``frame_id -> rows``, in table order): looked up, not scanned, once per pair."""

    calibrations: pd.DataFrame
    calibration_rows: Callable[[str], pd.DataFrame]
    match_rows: Callable[[str], pd.DataFrame]

    @classmethod
    def grouped(cls, calibrations: pd.DataFrame, matches: pd.DataFrame) -> FrameTables:
        """From tables in memory (rematch's, with its re-matched frames): grouped here, once."""
        return cls(calibrations, _lookup(calibrations), _lookup(matches))


def _lookup(frame: pd.DataFrame) -> Callable[[str], pd.DataFrame]:
    groups, empty = dict(tuple(frame.groupby("frame_id", sort=False))), frame.iloc[:0]
    return lambda fid: groups.get(fid, empty)


def _earlier_frames(cal: pd.DataFrame, me, fid: str, cfg: DifferenceConfig) -> list[str]:
    """This station's calibrated frames before frame ``fid`` (row ``me``), newest first."""
    if pd.isna(me["t_mid"]):
        return []
    same = cal[(cal.station == me["station"]) & (cal.status == cfg.calibrated_status)
               & cal.t_mid.notna()]
    if me["region"] is not None:
        same = same[same.region == me["region"]]
    dt = (me["t_mid"] - same.t_mid).dt.total_seconds()
    same = same[(dt > 0) & (dt <= cfg.history_max_gap_s)].assign(dt=dt)
    return same.sort_values("dt").frame_id.head(cfg.history_frames).tolist()


def pair_inputs(pair: dict, tables: FrameTables, load_frame,
                cfg: DifferenceConfig) -> PairInputs:
    """What :func:`algorithms.diffim.difference_pair` needs for one ``pairs`` row, from the night's
    ``calibrations`` and ``star_matches`` tables; ``load_frame(station, frame_id)`` gives
    (image, None) or (None, why). Frames are loaded only where they are used."""
    pair = {k: (None if (v is None or (isinstance(v, float) and np.isnan(v))) else v)
            for k, v in pair.items()}
    stations = {"left": pair["left_station"], "right": pair["right_station"]}
    images, errors, calibrated, stars, history, saturation = {}, {}, {}, {}, {}, {}

    def load(station, fid):
        view, why = load_frame(station, fid)
        if isinstance(view, SensorView):
            return view.image, why, view.saturation
        return view, why, None

    def frame_matches(fid):
        return frame_stars(tables.match_rows(fid), fid, cfg.star_flag)

    for side in ("left", "right"):
        fid = pair.get(f"{side}_frame")
        images[side] = errors[side] = None
        calibrated[side] = (False, "no frame")
        if fid is None:
            continue
        mine = tables.calibration_rows(fid)
        if mine.empty:
            calibrated[side] = (False, "not in calibrations")
        else:
            c = mine.iloc[0]
            ok = c["status"] == cfg.calibrated_status
            calibrated[side] = (bool(ok), f"calibration status {c['status']!r}"
                                + (f" ({c['reason']})" if c["reason"] else ""))
        stars[fid] = frame_matches(fid)
        need = cfg.mode != "stereo" or pair.get("status") == "paired"
        if need and calibrated[side][0]:
            images[side], errors[side], saturation[side] = load(stations[side], fid)
        if cfg.mode == "running_average" and calibrated[side][0]:
            history[side] = []
            for hid in _earlier_frames(tables.calibrations, mine.iloc[0], fid, cfg):
                stars[hid] = frame_matches(hid)
                img, _, _ = load(stations[side], hid)
                history[side].append((hid, img))
    return PairInputs(pair, images, errors, calibrated, stars, history, saturation)


"""A run of frames: :func:`split_runs` cuts the night's frames into runs, and
:func:`calibrate_run` calibrates one (cold start, then warm from the previous frame)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from geometry.sensor import SensorView

from .config import CalibrateConfig
from .frame import calibrate_frame
from .result import FrameResult, FrameState, failed_result
from .sky import BlindSearch, ReferenceStars, SkyCache

__all__ = ["split_runs", "calibrate_run"]


def split_runs(frames: pd.DataFrame, max_gap_s: float) -> list[list[int]]:
    """Runs of consecutive frames (row positions of ``frames``): one station and region, in
    time order, a new run after a gap over ``max_gap_s``. ``frames`` has columns station,
    region, t_mid (UTC timestamps), frame_id."""
    runs = []
    if len(frames) == 0:
        return runs
    df = frames.reset_index(drop=True).copy()
    df["_pos"] = np.arange(len(df))
    df["_region"] = df.region.fillna("")
    for _, g in df.sort_values(["station", "_region", "t_mid", "frame_id"],
                               kind="stable").groupby(["station", "_region"], sort=True):
        t = g.t_mid.to_numpy(dtype="datetime64[ns]").astype(np.int64) / 1e9
        start = 0
        for i in range(1, len(g) + 1):
            if i == len(g) or t[i] - t[i - 1] > max_gap_s:
                runs.append([int(p) for p in g._pos.iloc[start:i]])
                start = i
    runs.sort(key=lambda r: (frames.station.iloc[r[0]], frames.frame_id.iloc[r[0]]))
    return runs


def calibrate_run(load_frames, stars: ReferenceStars | None, s: CalibrateConfig,
                  run_id: str, saturation: float | None = None,
                  blind: BlindSearch | None = None) -> list[FrameResult]:
    """Calibrate a run: ``load_frames`` yields (header, image or an error message) in time
    order; the first frame is matched cold, the next ones warm from the last calibrated
    frame (within ``max_gap_s``), falling back to cold. An image may be a
    :class:`geometry.sensor.SensorView` (black level off, mosaic as luminance): its saturation
    level then replaces ``saturation``. With ``blind``, a frame that no search places is
    solved blind, and the run goes on with the blind stars around its pointing; a run without
    reference stars of its own starts on the blind ones."""
    out = []
    prior: FrameState | None = None
    cache = SkyCache()
    if stars is None and blind is not None and s.blind:
        stars = blind.stars
    for header, image in load_frames:
        frame_saturation = saturation
        if isinstance(image, SensorView):
            image, frame_saturation = image.image, image.saturation
        if isinstance(image, str):
            res = failed_result(header, "failed", image)
        elif stars is None:
            res = failed_result(header, "failed", (
                f"no reference stars for region {header.region!r} (see the catalog stage's "
                "catalog_regions)" if header.region is not None else
                "no region: no REGION keyword, no region of night.toml's schedule at its "
                "time and none near its pointing guess"))
        else:
            if prior is not None and abs(prior.seconds_to(header.t_mid)) > s.max_gap_s:
                prior = None
            try:
                res = calibrate_frame(image, header, stars, s, prior, frame_saturation, cache,
                                      blind)
            except (ValueError, np.linalg.LinAlgError) as exc:
                res = failed_result(header, "failed", f"{type(exc).__name__}: {exc}")
            if res.state is not None:
                prior = res.state
            if res.row.get("mode") in ("blind", "sparse"):
                # the region's reference stars may not cover where the frame really points
                H, W = image.shape
                reach = np.degrees(0.75 * np.hypot(W, H) / res.row["focal_px"])
                stars = blind.around(res.row["wcs_crval1_deg"], res.row["wcs_crval2_deg"],
                                     reach)
        res.row["run_id"] = run_id
        out.append(res)
    return out

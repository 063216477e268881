"""The ``rematch`` stage: one retry of each pair with too many candidates (paper Sec. 5).

"If a very high number of satellite candidates are found in the detection step, this is a
signal that the reference stars are not matched properly in the two frames, and the star
matching process is re-initialized by searching for rotations and translations in the whole
parameter space": differencing marks such a pair ``needs_rematch`` (status
``too_many_candidates``). Calibration cannot read differencing's outputs (the stage graph
would have a cycle), so the retry is a stage of its own, after ``difference``:

1. both frames of the pair are star-matched again cold (the calibrate package's
   :func:`~algorithms.astrometry.calibrate_frame` without a prior: +/- ``cold_range_px``, every
   angle, both parities, the asterism fallback), with the calibrate stage's parameters
   (``calibrate_*`` here);
2. the pair is differenced once more on the new calibrations and star matches, with the
   difference stage's parameters (``difference_*`` here). No second retry.

Outputs are the night's final tables, which triangulation, predictions and the report read:
``calibrations_final``, ``star_matches_final``, ``candidates_final`` (the first tables with
the retried frames' and pairs' rows replaced) and ``difference_pairs_final`` (every pair:
``retried``, the first status and reason, and how it ended: ``ok``, ``too_many_candidates``
again, ``calibration_failed`` when the cold match found nothing, ...). A pair that needed no
retry keeps its rows as they were.

Set a parameter of calibrate or difference here too (``calibrate_<name>``,
``difference_<name>``) for the retry to use it.

The stage's connections and Config come first; then the get-run-put wrapper: ``run_unit``
gets one pair's rows and frames through the StageIO and runs the retry's computations
(:mod:`.retry`, no I/O) and :func:`algorithms.diffim.difference_pair`; ``merge`` puts the
final tables (:func:`.retry.final_tables`).
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from algorithms.astrometry import (
    CalibrateConfig,
    ReferenceStars,
    failed_result,
    result_tables,
    with_starting_focal,
)
from algorithms.diffim import DifferenceConfig, difference_pair
from schemas import FrameError, get_artifact
from stages._frames import camera_of, read_frame, read_view
from stages._pair_inputs import FrameTables, pair_inputs
from stages.base import Connection, Stage, register_stage

from .config import RematchConfig
from .retry import RETRY_RUN_ID, cold_rematch, final_tables, retried_row, with_frames_replaced

__all__ = ["RematchConfig", "RematchStage", "RETRY_RUN_ID"]


@register_stage
class RematchStage(Stage):
    """Cold star re-match and one re-differencing of each pair with too many candidates."""

    name = "rematch"
    version = "7"  # 3: difference v5 for the retried pairs (tentative candidates); 4: v6; 5: v7;
    # 6: difference v8, calibrate v5 (the sensor view; REGION from the schedule); 7: v7
    needs_stereo = True
    inputs = {
        "manifest": Connection("night_manifest", "the cameras' focal lengths",
                               prerequisite=True),
        "pairs": Connection("pairs", "which frames form each pair"),
        "calibrations": Connection("calibrations", "the first calibrations"),
        "star_matches": Connection("star_matches", "the first star matches"),
        "candidates": Connection("candidates", "the first candidates"),
        "difference_pairs": Connection("difference_pairs", "which pairs need a retry"),
        "frames": Connection("raw_frame", "the frames to re-match and re-difference"),
        "reference_stars": Connection("reference_stars", "reference stars of each region",
                                      optional=True),
    }
    outputs = {
        "calibrations_final": Connection("calibrations_final", "calibrations after the retry"),
        "star_matches_final": Connection("star_matches_final", "star matches after the retry"),
        "candidates_final": Connection("candidates_final", "candidates after the retry"),
        "difference_pairs_final": Connection("difference_pairs_final", "per pair: retried, "
                                                                       "first and final status"),
    }
    Config = RematchConfig

    def calibrate_config(self) -> CalibrateConfig:
        return self.config.calibrate_config()

    def difference_config(self) -> DifferenceConfig:
        return self.config.difference_config()

    def units(self, io) -> list[str]:
        self.difference_config().validate()
        dp = io.read_one("difference_pairs").to_pandas()
        return sorted(dp.pair_id[dp.needs_rematch.astype(bool)].tolist())

    def run_unit(self, io, unit: str) -> dict[str, Any]:
        """One pair: both frames re-matched cold, the pair differenced again on the new
        calibrations and star matches; its rows, for the merge."""
        pair = io.rows("pairs", "pair_id", unit).iloc[0].to_dict()
        first = io.rows("difference_pairs", "pair_id", unit).iloc[0]
        results, views, stars = [], {}, {}
        for side in ("left", "right"):
            station, frame = pair[f"{side}_station"], pair.get(f"{side}_frame")
            if not isinstance(frame, str):
                continue
            res, view = self._rematch_frame(io, station, frame, stars)
            if res is not None:
                results.append(res)
                views[(station, frame)] = view
        new_cal, new_matches = result_tables(results)
        cal, matches = with_frames_replaced(io.table("calibrations"), io.table("star_matches"),
                                            new_cal, new_matches)

        def load(station, frame):
            if views.get((station, frame)) is not None:
                return views[(station, frame)], None
            return read_frame(io, station, frame)

        dcfg = self.difference_config()
        inputs = pair_inputs(pair, FrameTables.grouped(cal, matches), load, dcfg)
        row, cands, _ = difference_pair(inputs, dcfg)
        row = retried_row(row, first, results, dcfg)
        return {"calibrations": new_cal, "star_matches": new_matches, "candidates": cands,
                "difference_pairs": pd.DataFrame(
                    [row], columns=get_artifact("difference_pairs_final").schema.names)}

    def _rematch_frame(self, io, station: str, frame: str, stars: dict):
        """Get one frame (its sensor view, its header with its region and starting focal
        length, its region's reference stars, kept in ``stars`` by region) and re-match it
        cold (:func:`.retry.cold_rematch`): its FrameResult and view, (None, None) when the
        archive has no such frame."""
        refs = io.refs("frames", station=station, frame=frame)
        if not refs:
            return None, None
        try:
            view, header = read_view(io, refs[0])  # (the header with its scheduled region)
        except FrameError as exc:
            return failed_result(io.read_header(refs[0]), "failed",
                                 f"unreadable frame: {exc}"), None
        header = with_starting_focal(header, io.manifest,
                                     self.calibrate_config().focal_source)
        region = header.region
        if region not in stars:
            found = io.refs("reference_stars", region=region) if region else []
            stars[region] = ReferenceStars.from_table(io.read(found[0])) if found else None
        return cold_rematch(view, header, stars[region], self.calibrate_config(),
                            camera_of(io, header.station)), view

    def merge(self, io, results: list[tuple[str, dict[str, Any]]]) -> None:
        """Put: the night's final tables (:func:`.retry.final_tables`)."""
        first = {name: io.read_one(name).to_pandas()
                 for name in ("calibrations", "star_matches", "candidates", "difference_pairs")}
        for art, df in final_tables(first, results).items():
            io.write(art, df)

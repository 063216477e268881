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
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from algorithms.astrometry import (
    CalibrateConfig,
    ReferenceStars,
    calibrate_frame,
    failed_result,
    result_tables,
    with_starting_focal,
)
from algorithms.diffim import DifferenceConfig, difference_pair
from schemas import FrameError, get_artifact
from stages._frames import camera_of, read_frame, read_view
from stages._pair_inputs import pair_inputs
from stages.base import Connection, Stage, register_stage

from .config import RematchConfig

__all__ = ["RematchConfig", "RematchStage", "RETRY_RUN_ID"]

#: ``run_id`` of a frame's calibration made by the retry.
RETRY_RUN_ID = "rematch"


def _columns(artifact: str) -> list[str]:
    return get_artifact(artifact).schema.names


def _empty(artifact: str) -> pd.DataFrame:
    return pd.DataFrame(columns=_columns(artifact))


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

    # -- one pair -----------------------------------------------------------------------------
    def _recalibrate(self, io, station: str, frame: str, cache: dict):
        """The cold re-match of one frame: its FrameResult, and its image (or None)."""
        refs = io.refs("frames", station=station, frame=frame)
        if not refs:
            return None, None
        try:
            view, header = read_view(io, refs[0])
        except FrameError as exc:
            return failed_result(io.read_header(refs[0]), "failed",
                                 f"unreadable frame: {exc}"), None
        image = view.image  # (read_view gave the header its scheduled region)
        header = with_starting_focal(header, io.manifest,
                                     self.calibrate_config().focal_source)
        region = header.region
        if region not in cache:
            found = io.refs("reference_stars", region=region) if region else []
            cache[region] = ReferenceStars.from_table(io.read(found[0])) if found else None
        stars = cache[region]
        if stars is None:
            res = failed_result(header, "failed", f"no reference stars for region {region!r}")
        else:
            try:
                settings = self.calibrate_config().for_camera(camera_of(io, header.station))
                res = calibrate_frame(image, header, stars, settings,
                                      prior=None, saturation=view.saturation)
            except (ValueError, np.linalg.LinAlgError) as exc:
                res = failed_result(header, "failed", f"{type(exc).__name__}: {exc}")
        res.row["run_id"] = RETRY_RUN_ID
        return res, view

    def run_unit(self, io, unit: str) -> dict[str, Any]:
        pairs = io.read_one("pairs").to_pandas()
        pair = pairs[pairs.pair_id == unit].iloc[0].to_dict()
        dp = io.read_one("difference_pairs").to_pandas()
        first = dp[dp.pair_id == unit].iloc[0]
        cal = io.read_one("calibrations").to_pandas()
        matches = io.read_one("star_matches").to_pandas()
        results, images, cache = [], {}, {}
        for side in ("left", "right"):
            station, frame = pair[f"{side}_station"], pair.get(f"{side}_frame")
            if not isinstance(frame, str):
                continue
            res, image = self._recalibrate(io, station, frame, cache)
            if res is not None:
                results.append(res)
                images[(station, frame)] = image
        new_cal, new_matches = result_tables(results)
        redone = set(new_cal.frame_id)
        cal2 = pd.concat([cal[~cal.frame_id.isin(redone)], new_cal], ignore_index=True)
        matches2 = pd.concat([matches[~matches.frame_id.isin(redone)], new_matches],
                             ignore_index=True)

        def load(station, frame):
            if images.get((station, frame)) is not None:
                return images[(station, frame)], None
            return read_frame(io, station, frame)

        dcfg = self.difference_config()
        row, cands, _ = difference_pair(pair_inputs(pair, cal2, matches2, load, dcfg), dcfg)
        modes = ", ".join(f"{r.row['frame_id']}: {r.row['status']}"
                          + (f" ({r.row['mode']})" if r.row["mode"] else "")
                          for r in results)
        head = f"retried after a cold star re-match ({modes})"
        if row["status"] == "too_many_candidates":
            crowded = ", ".join(f"{row[f'n_{s}']} candidates on the {s} side"
                                for s in ("left", "right") if row[f"n_{s}"] > dcfg.max_candidates)
            row["reason"] = (f"{head}: still {crowded} (limit {dcfg.max_candidates}); no "
                             "further retry")
        else:
            row["reason"] = head + (f": {row['reason']}" if row["reason"] else "")
        row.update(retried=True, first_status=first.status,
                   first_reason=first.reason if isinstance(first.reason, str) else None)
        return {"calibrations": new_cal, "star_matches": new_matches, "candidates": cands,
                "difference_pairs": pd.DataFrame([row],
                                                 columns=_columns("difference_pairs_final"))}

    # -- the final tables ---------------------------------------------------------------------
    def merge(self, io, results: list[tuple[str, dict[str, Any]]]) -> None:
        def table(name):
            return io.read_one(name).to_pandas()

        def retried(key):
            parts = [r[key] for _, r in results if key in r and len(r[key])]
            return pd.concat(parts, ignore_index=True) if parts else None

        cal, matches = table("calibrations"), table("star_matches")
        cands, dp = table("candidates"), table("difference_pairs")
        new_cal = retried("calibrations")
        if new_cal is not None:
            # a frame in two retried pairs is re-matched the same way twice: keep one
            new_cal = new_cal.drop_duplicates(["station", "frame_id"], keep="first")
            redone = set(zip(new_cal.station, new_cal.frame_id, strict=True))
            keep = [k not in redone for k in zip(cal.station, cal.frame_id, strict=True)]
            cal = pd.concat([cal[keep], new_cal], ignore_index=True)
            keep = [k not in redone
                    for k in zip(matches.station, matches.frame_id, strict=True)]
            matches = matches[keep]
            new_matches = retried("star_matches")
            if new_matches is not None:
                new_matches = new_matches.drop_duplicates(["station", "frame_id", "star_id"],
                                                          keep="first")
                matches = pd.concat([matches, new_matches], ignore_index=True)
        done = {u for u, _ in results}
        new_cands = retried("candidates")
        cands = cands[~cands.pair_id.isin(done)]
        if new_cands is not None:
            cands = pd.concat([cands, new_cands], ignore_index=True)
        dp = dp.assign(retried=False, first_status=dp.status, first_reason=dp.reason)
        new_dp = retried("difference_pairs")
        if new_dp is not None:
            dp = pd.concat([dp[~dp.pair_id.isin(done)], new_dp], ignore_index=True)
        for art, df in (("calibrations_final", cal), ("star_matches_final", matches),
                        ("candidates_final", cands), ("difference_pairs_final", dp)):
            io.write(art, df if len(df) else _empty(art))

"""The ``rematch`` stage's computations, on tables and images in memory (no I/O): the cold
re-match of one frame, the night's tables with a pair's re-matched frames in them, the
retried pair's status and reason, and the night's final tables from every retried pair.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from algorithms.astrometry import (
    CalibrateConfig,
    FrameResult,
    ReferenceStars,
    calibrate_frame,
    failed_result,
)
from algorithms.diffim import DifferenceConfig
from schemas import get_artifact

__all__ = ["RETRY_RUN_ID", "cold_rematch", "with_frames_replaced", "retried_row",
           "final_tables"]

#: ``run_id`` of a frame's calibration made by the retry.
RETRY_RUN_ID = "rematch"


def cold_rematch(view, header, stars: ReferenceStars | None, config: CalibrateConfig,
                 camera) -> FrameResult:
    """One frame star-matched again cold (no prior: the whole parameter space) with the
    retry's calibrate parameters (``config``, set for the station's ``camera``); a failed
    result when the region has no reference stars or the solve breaks down."""
    if stars is None:
        res = failed_result(header, "failed", f"no reference stars for region {header.region!r}")
    else:
        try:
            res = calibrate_frame(view.image, header, stars, config.for_camera(camera),
                                  prior=None, saturation=view.saturation)
        except (ValueError, np.linalg.LinAlgError) as exc:
            res = failed_result(header, "failed", f"{type(exc).__name__}: {exc}")
    res.row["run_id"] = RETRY_RUN_ID
    return res


def with_frames_replaced(cal: pd.DataFrame, matches: pd.DataFrame, new_cal: pd.DataFrame,
                         new_matches: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The night's calibrations and star matches with the re-matched frames' rows in place
    of their first ones: what the pair is differenced on again."""
    redone = set(new_cal.frame_id)
    cal2 = pd.concat([cal[~cal.frame_id.isin(redone)], new_cal], ignore_index=True)
    matches2 = pd.concat([matches[~matches.frame_id.isin(redone)], new_matches],
                         ignore_index=True)
    return cal2, matches2


def retried_row(row: dict, first, results: list[FrameResult],
                dcfg: DifferenceConfig) -> dict:
    """The retried pair's ``difference_pairs_final`` row: the re-differencing's, its reason
    saying how each frame was re-matched, with the first status and reason (``first``, the
    pair's first ``difference_pairs`` row)."""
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
    return row


def final_tables(first: dict[str, pd.DataFrame],
                 results: list[tuple[str, dict[str, Any]]]) -> dict[str, pd.DataFrame]:
    """The night's final tables, by artifact: the first ``calibrations``, ``star_matches``,
    ``candidates`` and ``difference_pairs`` (``first``) with the retried frames' and pairs'
    rows (``results``, by unit) in place of theirs."""
    def retried(key):
        parts = [r[key] for _, r in results if key in r and len(r[key])]
        return pd.concat(parts, ignore_index=True) if parts else None

    cal, matches = first["calibrations"], first["star_matches"]
    cands, dp = first["candidates"], first["difference_pairs"]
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
    out = {"calibrations_final": cal, "star_matches_final": matches,
           "candidates_final": cands, "difference_pairs_final": dp}
    return {art: df if len(df) else pd.DataFrame(columns=get_artifact(art).schema.names)
            for art, df in out.items()}

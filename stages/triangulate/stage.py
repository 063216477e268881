"""The ``triangulate`` stage: per pair, match candidates, triangulate, identify (Sec. 6).

Partitioned by pair. Reads the pairs, the calibrations of both frames, the candidates of both
sides (and the differencing status of the pair), the two frames' headers for their time
uncertainty (TIMEUNC: a camera clock's error moves the object along its track, see
:mod:`algorithms.stereo.match`) and, when present, the predictions for identification. Writes
``detections`` (DESIGN.md contract), ``triangulation_pairs`` (every pair: ranged or not, with
the reason) and ``triangulation_matches`` (every couple tried).

Its connections and Config come first; then the get-run-put wrapper: ``gather`` gets one
pair's rows through the StageIO (:class:`algorithms.stereo.PairTables`),
:func:`algorithms.stereo.triangulate_pair` (no I/O) ranges it, and ``merge`` writes every
pair's rows, with one for each pair not triangulated.
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from algorithms.astrometry import camera_from_row
from algorithms.stereo import (
    SIDES,
    PairTables,
    TriangulateConfig,
    sigma_calibration_px,
    triangulate_pair,
    unranged_rows,
)

from ..base import Connection, Stage, register_stage

__all__ = ["TriangulateStage", "TriangulateConfig", "camera_from_row", "sigma_calibration_px"]

#: Inputs that the ``rematch`` stage finalises: its table, when there is one, replaces the first.
_FINAL = {"calibrations": "calibrations_final", "candidates": "candidates_final",
          "difference_pairs": "difference_pairs_final"}


@register_stage
class TriangulateStage(Stage):
    """Stereo correspondence, triangulation in ITRS, range gate, identification (Sec. 6)."""

    name = "triangulate"
    version = "12"  # 12: detections.t_obs, ra/dec per station, their sigmas, cut (issue 18)
    inputs = {
        "manifest": Connection("night_manifest", "stations and image sizes", prerequisite=True),
        "pairs": Connection("pairs", "the stereo pairs"),
        "calibrations": Connection("calibrations", "R, f, principal point per frame",
                                   optional=True),
        "candidates": Connection("candidates", "candidate blobs of both sides", optional=True),
        "difference_pairs": Connection("difference_pairs", "differencing status per pair",
                                       optional=True),
        "calibrations_final": Connection("calibrations_final", "calibrations after the retry "
                                         "of pairs with too many candidates (rematch stage): "
                                         "used instead of calibrations when present",
                                         optional=True),
        "candidates_final": Connection("candidates_final", "candidates after the retry: used "
                                       "instead of candidates when present", optional=True),
        "difference_pairs_final": Connection("difference_pairs_final", "final differencing "
                                             "status per pair, retried or not: used instead "
                                             "of difference_pairs when present",
                                             optional=True),
        "predictions": Connection("predictions", "predicted positions, for identification",
                                  optional=True),
        "frames": Connection("raw_frame", "headers only: each frame's time uncertainty "
                                          "(TIMEUNC; none: 0)", optional=True),
    }
    outputs = {
        "detections": Connection("detections", "validated stereo detections"),
        "pairs_status": Connection("triangulation_pairs", "per pair: ranged or why not"),
        "matches": Connection("triangulation_matches", "every couple tried, with its outcome"),
    }
    Config = TriangulateConfig

    def units(self, io) -> list[str]:
        pairs = _table(io, "pairs")
        return sorted(pairs.pair_id[pairs.status == "paired"].tolist())

    def gather(self, io, unit: str) -> PairTables:
        """Get: pair ``unit``'s rows of the night's tables (the rematch stage's final tables
        where there are some), and its frames' time uncertainty."""
        pair = _rows(io, "pairs", "pair_id", unit).iloc[0]
        frames = {"left": pair.left_frame, "right": pair.right_frame}
        stations = {"left": io.manifest.left.id, "right": io.manifest.right.id}

        def rows(connection: str, column: str, value) -> pd.DataFrame | None:
            """The pair's rows of a table, None when the night has no such table."""
            return None if _table(io, connection) is None else _rows(io, connection, column,
                                                                     value)

        cals = (None if _table(io, "calibrations") is None else
                {side: _rows(io, "calibrations", "frame_id", frames[side]) for side in SIDES})
        return PairTables(unit, pair, cals, rows("difference_pairs", "pair_id", unit),
                          rows("candidates", "pair_id", unit),
                          rows("predictions", "pair_id", unit),
                          {side: _time_unc_s(io, stations[side], frames[side])
                           for side in SIDES})

    def run_unit(self, io, unit: str) -> dict[str, Any]:
        """Get, run (:func:`~algorithms.stereo.triangulate_pair`), give back the pair's rows."""
        return triangulate_pair(self.gather(io, unit), io.manifest, self.config, io.night)

    def merge(self, io, results) -> None:
        """Put: every pair's rows, and a status row for each pair not triangulated."""
        extra = unranged_rows(_table(io, "pairs"), {u for u, _ in results})
        if extra:
            results = list(results) + [("~unpaired", {"pairs_status": pd.DataFrame(extra)})]
        super().merge(io, results)


def _final(io, connection: str) -> str:
    """The connection to read for ``connection``: for the inputs the ``rematch`` stage
    finalises, its final table when there is one."""
    if connection in _FINAL and io.refs(_FINAL[connection]):
        return _FINAL[connection]
    return connection


def _table(io, connection: str) -> pd.DataFrame | None:
    """The night's table of an input (:func:`_final`; None if absent), converted once per
    process by the StageIO."""
    return io.table(_final(io, connection))


def _rows(io, connection: str, column: str, value) -> pd.DataFrame:
    """The rows of the night's table (:func:`_table`) with ``column == value``."""
    return io.rows(_final(io, connection), column, value)


def _time_unc_s(io, station: str, frame: str) -> float:
    """A frame's time uncertainty (its header's TIMEUNC, s); 0 when the archive holds no such
    frame (a night of tables only)."""
    refs = io.refs("frames", station=station, frame=frame)
    return float(io.read_header(refs[0]).time_unc_s) if refs else 0.0

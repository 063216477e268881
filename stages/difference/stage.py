"""The ``difference`` stage: satellite candidates on both sides of every pair (Sec. 5, 8).

One unit per row of ``pairs``. Every pair gets one row of ``difference_pairs`` whatever
happens, with a status:

``ok``                   detection ran on both sides (stereo) or on every side it could
                         (running average);
``partial``              running average: one side had no usable earlier frames or frame;
``not_paired``           the pairing stage did not pair it (stereo needs both frames);
``calibration_failed``   a frame has no successful star calibration (stereo);
``too_few_stars``        fewer common matched stars than ``min_common_stars``;
``poor_registration``    the left/right star transform leaves more than
                         ``max_transform_rms_px``, or its scale is off by more than
                         ``max_scale_deviation``;
``size_mismatch``        the two frames differ in size (unless ``allow_size_mismatch``);
``frame_error``          a raw frame could not be read;
``too_many_candidates``  a side has more than ``max_candidates`` objects: the star match is
                         presumably wrong; ``needs_rematch`` is set, no candidates are written,
                         and the ``rematch`` stage re-matches both frames cold and differences
                         the pair once more (:mod:`stages.rematch`);
``no_history``           running average: neither side has usable earlier frames.

``n_left``/``n_right`` count the objects found on each side, -1 where the side did not run.

Its connections and Config come first, then the get-run-put wrapper: ``gather`` gets one
pair's inputs through the StageIO, :func:`algorithms.diffim.difference_pair` (no I/O)
differences them, and ``run_unit`` returns the rows that the default ``merge`` writes.
"""

from __future__ import annotations

from functools import partial

import pandas as pd

from algorithms.diffim import PAIR_COLUMNS, DifferenceConfig, PairInputs, difference_pair
from stages._frames import read_frame
from stages._pair_inputs import FrameTables, pair_inputs
from stages.base import Connection, Stage, register_stage

__all__ = ["DifferenceConfig", "DifferenceStage"]


@register_stage
class DifferenceStage(Stage):
    """Satellite candidates by left/right (or running-average) difference analysis."""

    name = "difference"
    # 3: mirrored star transforms; 4: streaks that cross a saturated star; 5: tentative
    # candidates (streak parts near a saturated star that its artifact filter would drop);
    # 6: thresholds relative to each frame's sky level and noise by default; 7: a streak
    # joined to a saturated star's spike loses the spike, not its candidacy; 8: frames seen
    # through the sensor view (black level off, a Bayer mosaic as luminance, the file's
    # saturation level)
    version = "8"
    needs_stereo = True
    inputs = {
        "manifest": Connection("night_manifest", "the cameras' black level, saturation and "
                                                 "mosaic, where the frames do not say",
                               prerequisite=True),
        "pairs": Connection("pairs", "which frames form each pair"),
        "calibrations": Connection("calibrations", "per frame: did star matching succeed"),
        "star_matches": Connection("star_matches", "refined star pixels of each frame: the "
                                                   "transform between two frames"),
        "frames": Connection("raw_frame", "the images"),
    }
    outputs = {
        "candidates": Connection("candidates", "candidate blobs per pair and side"),
        "difference_pairs": Connection("difference_pairs", "per pair: status, transform"),
    }
    Config = DifferenceConfig

    def units(self, io) -> list[str]:
        self.config.validate()
        pairs = io.read_one("pairs").column("pair_id").to_pylist()
        return sorted(pairs)

    def gather(self, io, unit: str) -> PairInputs:
        """Get: what pair ``unit`` needs, read through ``io`` (the night's tables converted
        and grouped once per process by the StageIO; the frames read where they are used)."""
        pair = io.rows("pairs", "pair_id", unit).iloc[0].to_dict()
        tables = FrameTables(io.table("calibrations"),
                             partial(io.rows, "calibrations", "frame_id"),
                             partial(io.rows, "star_matches", "frame_id"))
        return pair_inputs(pair, tables, lambda st, fid: read_frame(io, st, fid), self.config)

    def run_unit(self, io, unit: str) -> dict:
        """Get, run (:func:`~algorithms.diffim.difference_pair`), and give back the pair's rows
        (merge puts them)."""
        row, cands, _ = difference_pair(self.gather(io, unit), self.config)
        return {"candidates": cands, "difference_pairs": pd.DataFrame([row],
                                                                      columns=PAIR_COLUMNS)}

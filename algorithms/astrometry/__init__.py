"""Astrometric calibration of a frame (paper Sec. 4.3-4.5): star matching and the rotation R.

Modules: :mod:`.config` (the ``calibrate`` stage's parameters), :mod:`.project` (reference
stars into the image), :mod:`.search` (the eq. 11 search, coarse to fine), :mod:`.refine`
(per-star refinement), :mod:`.asterism` (triangle fallback), :mod:`.blind` (blind solve by
star patterns), :mod:`.rotation` (Wahba/SVD R, reprojection refinement, the paper's eq. 14),
:mod:`.wcs` (TAN WCS); :mod:`.calibrate` chains them per frame and per run; :mod:`.camera`
reads a calibrations row back as a Camera.
"""

from .calibrate import (
    CALIBRATION_COLUMNS,
    MATCH_COLUMNS,
    BlindSearch,
    FrameResult,
    ReferenceStars,
    calibrate_frame,
    calibrate_run,
    failed_result,
    result_tables,
    split_runs,
)
from .camera import camera_from_row
from .config import CalibrateConfig, with_starting_focal

__all__ = ["CALIBRATION_COLUMNS", "MATCH_COLUMNS", "BlindSearch", "CalibrateConfig",
           "FrameResult", "ReferenceStars", "calibrate_frame", "calibrate_run", "camera_from_row",
           "failed_result", "result_tables", "split_runs", "with_starting_focal"]

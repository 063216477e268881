"""Star matching and rotation calibration (paper Sec. 4.3-4.5): the ``calibrate`` stage.

Pure modules: :mod:`.project` (reference stars into the image), :mod:`.search` (the eq. 11
search, coarse to fine), :mod:`.refine` (per-star refinement), :mod:`.asterism` (triangle
fallback), :mod:`.rotation` (Wahba/SVD R, reprojection refinement, the paper's eq. 14),
:mod:`.wcs` (TAN WCS); :mod:`.calibrate` chains them per frame and per run; :mod:`.stage`
is the stage wrapper.
"""

from .calibrate import (
    CALIBRATION_COLUMNS,
    MATCH_COLUMNS,
    FrameResult,
    MatchSettings,
    ReferenceStars,
    calibrate_frame,
    failed_result,
    result_tables,
)
from .stage import CalibrateConfig, CalibrateStage, with_starting_focal

__all__ = ["CALIBRATION_COLUMNS", "MATCH_COLUMNS", "CalibrateConfig", "CalibrateStage",
           "FrameResult", "MatchSettings", "ReferenceStars", "calibrate_frame",
           "failed_result", "result_tables", "with_starting_focal"]

"""Stereo correspondence and triangulation (paper Sec. 6), and identification of detections.

Modules: :mod:`.match` (epipolar matching, triangulation, validation, sigma),
:mod:`.identify` (detections against predicted catalog positions), :mod:`.stage` (the
``triangulate`` stage, partitioned by pair).
"""

from .identify import IdentifyParams, identify
from .match import Blobs, MatchParams, MatchResult, blob_uncertainty, match_pair
from .stage import TriangulateConfig, TriangulateStage, camera_from_row, sigma_calibration_px

__all__ = ["Blobs", "blob_uncertainty", "IdentifyParams", "MatchParams", "MatchResult",
           "TriangulateConfig",
           "TriangulateStage", "camera_from_row", "identify", "match_pair",
           "sigma_calibration_px"]

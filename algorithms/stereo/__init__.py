"""Stereo correspondence, triangulation and identification (paper Sec. 6).

Modules: :mod:`.config` (the ``triangulate`` stage's parameters), :mod:`.match` (epipolar
matching, triangulation, validation, sigma), :mod:`.identify` (detections against predicted
catalog positions), :mod:`.pair` (one pair end to end, from its tables in memory).
"""

from .config import TriangulateConfig
from .identify import identify
from .match import Blobs, MatchResult, blob_uncertainty, match_pair
from .pair import SIDES, PairTables, sigma_calibration_px, triangulate_pair, unranged_rows

__all__ = ["SIDES", "Blobs", "MatchResult", "PairTables", "TriangulateConfig",
           "blob_uncertainty", "identify", "match_pair", "sigma_calibration_px",
           "triangulate_pair", "unranged_rows"]

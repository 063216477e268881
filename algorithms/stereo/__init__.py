"""Stereo correspondence, triangulation and identification (paper Sec. 6).

Modules: :mod:`.config` (the ``triangulate`` stage's parameters), :mod:`.match` (epipolar
matching, triangulation, validation, sigma), :mod:`.identify` (detections against predicted
catalog positions).
"""

from .config import TriangulateConfig
from .identify import identify
from .match import Blobs, MatchResult, blob_uncertainty, match_pair

__all__ = ["Blobs", "MatchResult", "TriangulateConfig", "blob_uncertainty", "identify",
           "match_pair"]

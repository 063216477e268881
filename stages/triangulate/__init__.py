"""Stereo correspondence and triangulation (paper Sec. 6), and identification of detections.

The algorithm is :mod:`algorithms.stereo` (epipolar matching, triangulation, validation,
sigma; detections against predicted catalog positions); :mod:`.stage` is the
``triangulate`` stage, partitioned by pair.
"""

from .stage import TriangulateConfig, TriangulateStage, camera_from_row, sigma_calibration_px

__all__ = ["TriangulateConfig", "TriangulateStage", "camera_from_row", "sigma_calibration_px"]

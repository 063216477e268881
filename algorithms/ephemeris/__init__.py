"""Predicted positions of the night's element sets (paper Sec. 7, "predicted range").

Modules: :mod:`.predict` (every element set propagated with SGP4 to each pair's mid-exposure:
its ECEF position, the ranges from both stations, its pixel positions in both frames, with
in-field flags; blocks of pairs with a prefilter, so that a public catalog takes seconds),
:mod:`.cameras` (which camera places a pair's frames: its calibration, else the nearest
calibrated frame of its station and region; and why a night gave no prediction).
"""

from .cameras import pair_cameras, why_no_prediction
from .predict import PairCameras, predict_pairs

__all__ = ["PairCameras", "pair_cameras", "predict_pairs", "why_no_prediction"]

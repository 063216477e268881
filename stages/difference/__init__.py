"""Differencing stage: satellite pixel detection on both sides of each pair (paper Sec. 5,
eq. 15-21; the running-average background of Sec. 8).

The algorithm is :mod:`algorithms.diffim` (the star transform between two frames, eq. 15-21,
saturated stars, blobs, one pair end to end); here are :mod:`.stage` (the ``difference``
stage, registered on import) and :mod:`.diagnostics` (PNG cutouts for the night report).
"""

from .stage import DifferenceConfig, DifferenceStage

__all__ = ["DifferenceConfig", "DifferenceStage"]

"""Tracks: the detections of one object over one pass (issue 18).

The algorithm is :mod:`algorithms.tracks` (linking by motion, numbering); :mod:`.stage` is
the ``tracks`` stage, one run per night.
"""

from .stage import TracksConfig, TracksStage

__all__ = ["TracksConfig", "TracksStage"]

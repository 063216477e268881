"""The on-demand ``focal`` stage (:mod:`.stage`): each camera's focal length from a night's
calibrated frames (paper Sec. 3.2, eq. 1-3), with its figures; the algorithms are
:mod:`algorithms.focal`."""

from .stage import (
    FocalConfig,
    FocalStage,
    NoEstimate,
    figure_title,
    manifest_observers,
    night_focal,
    stations_table,
    truth_focal,
)

__all__ = ["FocalConfig", "FocalStage", "NoEstimate", "figure_title", "manifest_observers",
           "night_focal", "stations_table", "truth_focal"]

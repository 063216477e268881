"""Intrinsic calibration: the focal length in pixels from star pairs (paper Sec. 3.2, eq. 1-3).

Two ways in: a star table (the paper's Table 1 layout, or ``ra_deg, dec_deg, x, y``) read by
:mod:`.star_table` and summarised by :func:`.pairs.estimate_focal`; or a night's calibrated
frames (:mod:`.frames`), each camera's f refined from all their used stars (:mod:`.joint`).

Modules: :mod:`.pairs` (eq. 1-3 and its pinhole form, summaries), :mod:`.star_table`,
:mod:`.frames` (the used stars of calibrated frames), :mod:`.joint` (joint least squares, per
station), :mod:`.figures` (Fig. 3-like PNGs), :mod:`.night` (a night's estimate per station,
its table) with its parameters in :mod:`.config`. The on-demand ``focal`` stage that runs them
on a night is :mod:`stages.focal`.
"""

from .config import FocalConfig
from .figures import plot_focal_pairs, plot_station_focal, station_focal_png
from .frames import FrameStars, frame_star_sets
from .joint import JointFocal, StationFocal, joint_focal_fit, refine_focal_from_frames
from .night import (
    NoEstimate,
    figure_title,
    manifest_observers,
    night_focal,
    stations_table,
    truth_focal,
)
from .pairs import (
    STD_DDOF,
    FocalEstimate,
    estimate_focal,
    pair_focal_lengths,
    paper_pair_focals,
    pinhole_pair_focals,
    sigma_clipped_mean,
    summarise,
)
from .star_table import DEFAULT_SIDE, StarSet, read_star_table

__all__ = ["DEFAULT_SIDE", "STD_DDOF", "FocalConfig", "FocalEstimate", "FrameStars",
           "JointFocal", "NoEstimate", "StarSet", "StationFocal", "estimate_focal",
           "figure_title", "frame_star_sets", "joint_focal_fit", "manifest_observers",
           "night_focal", "pair_focal_lengths", "paper_pair_focals", "pinhole_pair_focals",
           "plot_focal_pairs", "plot_station_focal", "read_star_table",
           "refine_focal_from_frames", "sigma_clipped_mean", "station_focal_png",
           "stations_table", "summarise", "truth_focal"]

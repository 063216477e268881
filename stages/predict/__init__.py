"""Predictions from the night's element sets (paper Sec. 7, "predicted range"): the
``predict`` stage (:mod:`.stage`); the algorithm is :mod:`algorithms.ephemeris`.

Every element set of the night's TLE file is propagated with SGP4 (vectorised over all sets,
``sgp4.SatrecArray`` through :func:`geometry.propagate_teme`) to each pair's mid-exposure: its
ECEF position, the ranges from both stations, and, through each frame's calibrated R, its pixel
position in both images (the apparent direction: light time and diurnal aberration,
:func:`geometry.apparent_direction_itrs`), with in-field flags.

A public catalog holds ~15,000 sets, most of them in low orbits. Pairs are taken in blocks of
consecutive times; all sets are propagated once at each block's middle, and only those that an
upper bound on their angular motion allows near one of the block's fields are propagated at
every pair: seconds per night, not minutes.
"""

from .stage import PredictConfig, PredictStage, orbit_class, predict_pairs

__all__ = ["PredictConfig", "PredictStage", "orbit_class", "predict_pairs"]

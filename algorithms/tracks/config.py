"""The ``tracks`` stage's parameters: the one place they are defined.

The stage (:mod:`stages.tracks`) declares this Config; :func:`.link.link_region` and
:func:`.tables.build_tracks` read it.
"""

from __future__ import annotations

from dataclasses import dataclass

from algorithms.params import param

__all__ = ["TracksConfig"]


@dataclass(frozen=True)
class TracksConfig:
    max_missed_pairs: int = param(4, "a track goes on across this many consecutive pairs of "
                                     "its region without a detection of it (the paper "
                                     "night's tumbling Molniya is dark in 3 frames of 7)")
    max_gap_s: float = param(120.0, "a longer pause between two pairs of a region ends every "
                                    "track of it (a new pass)")
    max_rate_arcsec_s: float = param(150.0, "a track of one detection: the next one lies "
                                            "within this angular rate times the time step "
                                            "(MEO ~40, Molniya at apogee ~10 arcsec/s)")
    max_range_rate_km_s: float = param(8.0, "a track of one detection: the next one's range "
                                            "lies within this rate times the time step")
    history: int = param(5, "the motion is fitted to the track's last this many detections")
    gate_sigmas: float = param(5.0, "a detection joins a track when within this many sigmas "
                                    "of its predicted direction and range")
    gate_floor_arcsec: float = param(10.0, "least angular gate of a track with a motion "
                                           "(curvature of the path over the fitted span)")
    ident_penalty: float = param(4.0, "cost added to linking two detections identified as "
                                      "different catalog objects (an identification helps, "
                                      "the motion decides)")
    min_detections: int = param(3, "a track of fewer detections has status 'short' (no "
                                   "orbit from it, no number of its own)")
    first_uncorrelated: int = param(90000, "the uncorrelated tracks' own catalog numbers "
                                           "start here (as stvid's), by start time, skipping "
                                           "the numbers of the night's element sets")

"""Calibrating one frame, and a run of consecutive frames (cold start, then warm).

A frame is calibrated in the first mode that gives a verified match:

* ``warm``: the previous calibrated frame of the run predicts this one (its R turned with the
  Earth, ``R(t) = R_prev Rz(omega (t - t_prev))``: the mount tracks the stars), searched in
  small windows that widen (``warm_ranges_px``) before giving up;
* ``cold``: the header's pointing guess, every angle, both parities, +/- ``cold_range_px``;
* ``asterism``: triangle matching of extracted sources, when the cold search found nothing
  that verifies;
* ``blind``: when the guess is degrees off (or the focal length a few per cent): the frame's
  brightest sources are hashed into star patterns and looked up in an index of the night's
  blind stars (:mod:`.blind`), and the stars of the match give R; the rest of the run then
  refines on the blind stars around that pointing (the region's reference stars may not
  cover it);
* ``sparse``: for a field too sparse for the blind solve's 4-star patterns (a few bright
  stars of a shallow catalog: the embedded one in a 0.7 x 1.3 deg field) with a pointing
  guess but an unknown roll (an alt-az mount) and a focal length from the lens data:
  triangles of the blind stars around the guess against the brightest sources, roll, parity
  and scale free (:func:`.asterism.match_similar_triangles`); the run then goes on as after
  a blind solve. The searches above are skipped for a region with fewer than ``min_stars``
  reference stars, whose frames may still be solved blind or sparse on the blind stars.

Verification is what stands between a placement and an R: the stars are refined where the
placement puts them, R is solved with outlier rejection, the stars re-predicted through R and
refined again, and the match is accepted only if at least ``min_stars`` stars and
``min_fraction`` of the reference stars in view are found within the residual limits with an
rms under ``max_rms_px``. Clouds, a blank frame or another region's sky give "no match".

A run (:func:`split_runs`) is the frames of one station and region in time order without a
gap over ``max_gap_s``; each run starts cold, so runs can be calibrated in parallel.

This module gathers the public names of the modules that do it: :mod:`.sky` (reference stars,
blind stars, the run's sky cache), :mod:`.verify` (verification of a placement, blind and
sparse), :mod:`.frame` (one frame, mode after mode), :mod:`.result` (a frame's rows) and
:mod:`.run` (runs of frames).
"""

from .frame import calibrate_frame
from .result import (
    CALIBRATION_COLUMNS,
    MATCH_COLUMNS,
    FrameResult,
    FrameState,
    failed_result,
    pointing_crb_arcsec,
    result_tables,
)
from .run import calibrate_run, split_runs
from .sky import BlindSearch, ReferenceStars, SkyCache

__all__ = ["ReferenceStars", "FrameState", "FrameResult", "SkyCache",
           "calibrate_frame", "calibrate_run", "split_runs", "result_tables",
           "CALIBRATION_COLUMNS", "MATCH_COLUMNS", "BlindSearch", "failed_result",
           "pointing_crb_arcsec"]

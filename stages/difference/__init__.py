"""Differencing stage: satellite pixel detection on both sides of each pair (paper Sec. 5,
eq. 15-21; the running-average background of Sec. 8).

Modules: :mod:`.registration` (the star transform between two frames), :mod:`.detect` (eq.
15-21, the overlap region, saturated stars), :mod:`.blobs` (components, fragment merging,
shape), :mod:`.analysis` (one side end to end, stereo and running-average backgrounds),
:mod:`.diagnostics` (PNG cutouts for the night report), :mod:`.stage` (the ``difference``
stage, registered on import).
"""

from .analysis import SideResult, detect_side, running_background, stereo_background
from .blobs import group_fragments, label_pixels, measure_objects
from .detect import DetectParams, candidate_pixels, difference_rule
from .registration import Registration, RegistrationError, fit_registration
from .stage import (
    CANDIDATE_COLUMNS,
    PAIR_COLUMNS,
    DifferenceConfig,
    DifferenceStage,
    PairInputs,
    difference_pair,
    pair_inputs,
    read_frame,
)

__all__ = ["CANDIDATE_COLUMNS", "PAIR_COLUMNS", "DetectParams", "DifferenceConfig",
           "DifferenceStage", "PairInputs", "Registration", "RegistrationError", "SideResult",
           "candidate_pixels", "detect_side", "difference_pair", "difference_rule",
           "fit_registration", "group_fragments", "label_pixels", "measure_objects",
           "pair_inputs", "read_frame", "running_background", "stereo_background"]

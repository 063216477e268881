"""Difference imaging of a stereo pair (paper Sec. 5, eq. 15-21; the running-average
background of Sec. 8).

Modules: :mod:`.config` (the ``difference`` stage's parameters), :mod:`.registration` (the
star transform between two frames), :mod:`.detect` (eq. 15-21, the overlap region),
:mod:`.saturation` (saturated stars and their artifacts), :mod:`.blobs` (components, fragment
merging, shape), :mod:`.analysis` (one side end to end, stereo and running-average
backgrounds), :mod:`.pair` (one pair end to end).
"""

from .analysis import SideResult, detect_side, running_background, stereo_background
from .blobs import group_fragments, label_pixels, measure_objects
from .config import DifferenceConfig
from .detect import candidate_pixels, difference_rule
from .pair import CANDIDATE_COLUMNS, PAIR_COLUMNS, PairInputs, difference_pair
from .registration import Registration, RegistrationError, fit_registration

__all__ = ["CANDIDATE_COLUMNS", "PAIR_COLUMNS", "DifferenceConfig",
           "PairInputs", "Registration", "RegistrationError", "SideResult",
           "candidate_pixels", "detect_side", "difference_pair", "difference_rule",
           "fit_registration", "group_fragments", "label_pixels", "measure_objects",
           "running_background", "stereo_background"]

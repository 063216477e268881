"""Star matching and rotation calibration (paper Sec. 4.3-4.5): the ``calibrate`` stage.

The algorithm is :mod:`algorithms.astrometry` (reference stars into the image, the eq. 11
search, refinement, the asterism and blind fallbacks, the rotation R, the TAN WCS, one frame
and one run end to end); :mod:`.stage` is the stage wrapper.
"""

from .stage import CalibrateConfig, CalibrateStage

__all__ = ["CalibrateConfig", "CalibrateStage"]

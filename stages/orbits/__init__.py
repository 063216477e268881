"""An orbit per track (issue 18): the ``orbits`` stage (:mod:`.stage`); the algorithm is
:mod:`algorithms.orbits`.

Each track's detections (with their true times, both stations' directions and sigmas) are
fitted for an orbit and an SGP4 element set from the detections alone; an identified track's
orbit is then compared with its catalog element set over the pass.
"""

from .stage import OrbitsStage

__all__ = ["OrbitsStage"]

"""The ``orbits`` stage's parameters (issue 18): the one place they are defined.

The stage (:mod:`stages.orbits`) declares this Config; :func:`.track.fit_track` reads it.
"""

from __future__ import annotations

from dataclasses import dataclass

from algorithms.params import param

__all__ = ["OrbitsConfig"]


@dataclass(frozen=True)
class OrbitsConfig:
    min_detections: int = param(5, "tracks with fewer detections get no orbit (status "
                                   "failed)")
    j2: bool = param(True, "the Earth's J2 in the force model")
    third_body: bool = param(True, "the Moon's and the Sun's tidal attraction in the force "
                                   "model (~1-3 km in 6 h at MEO)")
    iod_switch_deg: float = param(20.0, "first orbit: Herrick-Gibbs while the angles between "
                                        "the three positions are under this, Gibbs above "
                                        "[deg]")
    reject_sigmas: float = param(4.0, "a detection any of whose normalised residuals exceeds "
                                      "this is left out of the fit (iterated)")
    max_reject_rounds: int = param(5, "fit-and-reject rounds at most")
    elements_after_h: float = param(6.0, "the element set is fitted to the orbit's positions "
                                         "over the pass and this long after it [h]")
    elements_step_s: float = param(120.0, "spacing of those positions after the pass [s]")
    far_sigmas: float = param(5.0, "an identified track whose orbit differs from its catalog "
                                   "element set by more than this many sigmas of its position "
                                   "(and far_floor_km) is flagged far_from_elements")
    far_floor_km: float = param(30.0, "... and by more than this [km] (a catalog element "
                                      "set's own error at MEO is a few km)")

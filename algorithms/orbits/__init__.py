"""Orbits from stereo tracks (issue 18): a first orbit (Gibbs / Herrick-Gibbs), a weighted
least-squares fit of both stations' angles and the triangulated ranges (two-body + J2 + Moon
and Sun, light-time included, in GCRS = EME2000), its covariance and residuals, an SGP4
element set fitted to it, and the comparison with a catalog element set (radial / in-track /
cross-track). The stage is :mod:`stages.orbits`.
"""

from .compare import ric_basis, ric_difference
from .config import OrbitsConfig
from .dynamics import ForceModel
from .elements import ElementSet, fit_element_set, osculating_elements
from .fit import FitResult, Observations, fit_orbit
from .iod import gibbs, herrick_gibbs, initial_state
from .propagate import propagate
from .track import TrackOrbit, fit_track, force_model, track_observations

__all__ = ["ElementSet", "FitResult", "ForceModel", "Observations", "OrbitsConfig",
           "TrackOrbit", "fit_element_set", "fit_orbit", "fit_track", "force_model", "gibbs",
           "herrick_gibbs", "initial_state", "osculating_elements", "propagate", "ric_basis",
           "ric_difference", "track_observations"]

"""The ``calibrate`` stage's parameters (paper Sec. 4.3-4.5): the one place they are defined.

The stage (:mod:`stages.starmatch`) declares this Config; :func:`.calibrate.calibrate_frame`
and :func:`.calibrate.calibrate_run` read it, and the ``rematch`` stage composes it into its
own (``calibrate_<name>``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from algorithms.params import param

__all__ = ["CalibrateConfig", "with_starting_focal"]


@dataclass(frozen=True)
class CalibrateConfig:
    cold_range_px: float = param(300.0, "cold search: |dx|, |dy| up to this [px] (Sec. 4.4)")
    warm_range_px: float = param(24.0, "warm search: first window around the prediction [px]")
    warm_widen_px: float = param(80.0, "warm search: the widened window tried next [px]; "
                                       "then cold")
    warm_angle_deg: float = param(0.3, "warm search: angle range around the prediction [deg]")
    try_mirrored: bool = param(True, "cold search also tries the mirror-reversed star pattern")
    max_search_stars: int = param(40, "brightest reference stars used by the search")
    max_peaks: int = param(6, "distinct coarse maxima followed down the pyramid and verified")
    refine_half_px: int = param(3, "refinement window half-size: 3 = 7x7 (Sec. 4.4)")
    refine_frac: float = param(0.05, "refinement: pixels within this fraction of the local "
                                     "maximum are averaged (Sec. 4.4)")
    centroid: str = param("psf", "after the paper's refinement: 'psf' (Gaussian fit with "
                                 "saturated pixels left out, and each star's uncertainty), "
                                 "'window' (Gaussian-windowed centroid) or 'paper' (none)")
    weighted: bool = param(True, "weigh the stars by 1/sigma^2 of their centroids in the "
                                 "rotation solve and reject those many sigmas off ('psf' "
                                 "centroids only)")
    min_snr: float = param(5.0, "a star's peak must stand this many noise sigma above the sky")
    min_stars: int = param(6, "fewest stars for an accepted calibration")
    min_fraction: float = param(0.5, "fewest accepted stars, as a fraction of the reference "
                                     "stars in view")
    max_rms_px: float = param(1.0, "largest rms reprojection residual accepted [px]")
    min_score: float = param(1.0, "fewest mean log contrast (eq. 11 per star) of the stars in "
                                  "view: clear frames score 2.5-3.6, frames behind clouds ~0.5")
    reject_floor_px: float = param(0.6, "outlier rejection never drops residuals under this "
                                        "[px]")
    crowded_px: float = param(8.0, "reference stars closer than this to another are not used "
                                   "[px]")
    fit_focal: str = param("auto", "refine the focal length with R: 'auto' (unless the "
                                   "camera's focal_px came from the eq. 1-3 calibration: "
                                   "night.toml focal_calibrated), 'yes' or 'no'")
    solver: str = param("wahba", "'wahba' (orthonormal R, SVD then reprojection refinement) or "
                                 "'eq14' (the paper's Gauss-Newton on nine entries, projected "
                                 "to the nearest rotation)")
    asterism: bool = param(True, "triangle-matching fallback when the cold search fails")
    blind: bool = param(True, "blind-solve fallback (star patterns against the catalog "
                              "stage's blind_stars) when the guess is degrees off")
    blind_focal_tol: float = param(0.05, "blind solve: the focal length may be this far off "
                                         "(lens data), either way")
    correlation: str = param("auto", "search correlation: 'auto', 'sparse' or 'fft'")
    max_gap_s: float = param(120.0, "a gap longer than this between frames starts a new run "
                                    "(cold) [s]")
    max_run_frames: int = param(24, "a run of more frames is cut into runs of at most this "
                                    "many, each starting cold (0.1-0.2 s), so that a long run "
                                    "does not hold up the night on one worker [frames]")
    focal_source: str = param("manifest", "starting focal length: 'manifest' (the camera's "
                                          "focal_px in night.toml, e.g. refined by `skyrange "
                                          "calibrate focal --night`) or 'header' (each "
                                          "frame's FOCALPX)")

    @property
    def warm_ranges_px(self) -> tuple[float, float]:
        """The warm search's windows, in the order tried."""
        return (self.warm_range_px, self.warm_widen_px)

    def for_camera(self, camera=None) -> CalibrateConfig:
        """This config for a frame of ``camera`` (night.toml): ``fit_focal`` 'auto' decided
        ('yes' unless the camera's focal_px came from the eq. 1-3 calibration)."""
        choice = str(self.fit_focal).lower()
        if choice not in ("auto", "yes", "no", "true", "false"):
            raise ValueError(f"calibrate: fit_focal must be 'auto', 'yes' or 'no', got "
                             f"{self.fit_focal!r}")
        fit = (choice in ("yes", "true") or choice == "auto" and not (
            camera is not None and camera.focal_calibrated))
        return dataclasses.replace(self, fit_focal="yes" if fit else "no")

    @property
    def fits_focal(self) -> bool:
        """Refine the focal length with R (``fit_focal`` decided by :meth:`for_camera`)."""
        choice = str(self.fit_focal).lower()
        if choice == "auto":
            raise ValueError("calibrate: fit_focal 'auto' depends on the camera: calibrate "
                             "with config.for_camera(camera)")
        return choice in ("yes", "true")


def with_starting_focal(header, manifest, source: str):
    """The frame's header with the focal length calibration starts from.

    ``source`` 'manifest': the camera's ``focal_px`` in night.toml (where ``skyrange calibrate
    focal --night --write-manifest`` puts a refined value); 'header': the frame's FOCALPX.
    """
    if source not in ("manifest", "header"):
        raise ValueError(f"calibrate: focal_source must be 'manifest' or 'header', got "
                         f"{source!r}")
    if source == "header" or header.station not in {s.id for s in manifest.stations}:
        return header
    return dataclasses.replace(header, focal_px=manifest.station(header.station).camera.focal_px)

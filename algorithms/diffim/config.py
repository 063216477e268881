"""The ``difference`` stage's parameters (paper Sec. 5, 8): the one place they are defined.

The stage (:mod:`stages.difference`) declares this Config; the detector (:mod:`.detect`,
:mod:`.saturation`, :mod:`.analysis`) and the pair's differencing (:mod:`.pair`) read it, and
the ``rematch`` stage composes it into its own (``difference_<name>``).
"""

from __future__ import annotations

from dataclasses import dataclass

from algorithms.params import param

__all__ = ["DifferenceConfig"]


@dataclass(frozen=True)
class DifferenceConfig:
    mode: str = param("stereo", "background: 'stereo' (the other station's simultaneous "
                                "frame, Sec. 5) or 'running_average' (this station's earlier "
                                "frames aligned on the stars, Sec. 8)")
    transform: str = param("similarity", "star transform between frames: 'similarity' "
                                         "(rotation, scale, translation) or 'rigid' (the "
                                         "paper's rotation + translation)")
    eta: float = param(0.4, "fraction of max(I_F, I_B) the difference must exceed (eq. 16)")
    static_threshold_dnu: float = param(10.0, "paper mode: T of eq. 17 and 21 [DNU]")
    threshold_mode: str = param("noise", "'noise' (each image's sky subtracted, T a multiple "
                                         "of the sky noise: the paper's T = 10 DNU over its "
                                         "5 DNU sky, on any sky), 'paper' (T in DNU) or "
                                         "'auto' (paper for 8-bit frames, noise otherwise)")
    noise_mask_sigma: float = param(2.0, "noise mode: star-mask threshold above the sky / sky "
                                         "noise (the paper's T: 5 DNU over a 5 DNU sky)")
    noise_diff_sigma: float = param(4.8, "noise mode: difference threshold / sky noise (the "
                                         "paper's T = 10 DNU is 4 times its sky's noise; 4.8 "
                                         "ranges Molniyas better, see detect.py)")
    background_sigma_px: float = param(1.0, "sigma of the Gaussian G smoothing the warped "
                                            "image into the background (eq. 15) [px]")
    dilate_radius_px: int = param(4, "radius of the disc D dilating the star masks (eq. 18)")
    min_pixels: int = param(10, "smallest connected component kept [px]")
    merge_distance_px: float = param(12.0, "fragments closer than this are one object [px]")
    saturation_dnu: float = param(0.0, "saturation level; 0: full scale of the frame type")
    saturation_min_px: int = param(3, "saturated groups smaller than this (hot pixels, "
                                      "cosmic rays) are no stars [px]")
    saturation_grow_px: int = param(4, "candidates this close to saturated pixels are "
                                       "blooming [px]")
    saturation_radial_tol_px: float = param(2.0, "a component whose axis passes this close "
                                                 "to the core (beyond its radius) is radial")
    saturation_gap_px: float = param(6.0, "... and that starts this close to the blooming "
                                          "(spike, bleed trail) is a saturated star's [px]")
    saturation_link_px: float = param(12.0, "saturated groups this close are one star [px]")
    saturation_zone_scale: float = param(0.3, "... plus this times the core radius cubed "
                                              "[1/px^2]")
    saturation_flat_frac: float = param(
        0.9, "a radial component is a satellite crossing the star, not a spike or a bleed "
             "trail, when its far half is at least this fraction as bright as its near half "
             "(artifacts fade away from the core); 0: every radial component is an artifact")
    saturation_rescue: bool = param(
        True, "keep a radial component tentatively (candidates.tentative, for the stereo "
              "match to confirm) when it is a part of a streak passing the star: with the "
              "fragments the size filter dropped beside it its axis misses the core, or a kept "
              "component on the far side of the star continues its line (then both are one "
              "object); False: drop every radial component")
    saturation_fragment_px: int = param(4, "... fragments of at least this many pixels (a "
                                           "streak's are as wide as its profile; noise hits "
                                           "are 1-2 px) [px]")
    saturation_counterpart_frac: float = param(
        0.4, "a saturated group is a star only if the background (the other frame warped, "
             "eq. 15) reaches this fraction of the saturation level near its core; a "
             "saturated satellite has no counterpart there (parallax). 0: every group is a "
             "star")
    saturation_counterpart_px: int = param(3, "... within this distance of the group's "
                                              "densest saturated pixel [px]")
    max_candidates: int = param(30, "more objects on a side => needs_rematch (Sec. 5)")
    min_common_stars: int = param(4, "fewest common matched stars to register two frames")
    max_transform_rms_px: float = param(1.0, "largest rms residual of the star transform [px]")
    max_scale_deviation: float = param(0.01, "largest |scale - 1| of the star transform")
    allow_size_mismatch: bool = param(False, "difference frames of different sizes (else "
                                             "status size_mismatch)")
    star_flag: str = param("ok", "star_matches flag of a star found in the image")
    calibrated_status: str = param("ok", "calibrations status of a calibrated frame")
    edge_reach_px: float = param(1.5, "a blob this close to the image or overlap edge "
                                      "touches it [px]")
    history_frames: int = param(4, "running average: earlier frames used")
    history_alpha: float = param(0.5, "running average: weight of the newest frame (B <- "
                                      "(1 - a) B + a I)")
    history_combine: str = param("mean", "running average: 'mean' (weighted) or 'median'")
    history_max_gap_s: float = param(60.0, "running average: oldest earlier frame used [s]")

    def validate(self) -> None:
        choices = {"mode": ("stereo", "running_average"), "transform": ("similarity", "rigid"),
                   "threshold_mode": ("auto", "paper", "noise"),
                   "history_combine": ("mean", "median")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"difference: {name}={getattr(self, name)!r}; use one of "
                                 f"{', '.join(allowed)}")


"""The ``triangulate`` stage's parameters (paper Sec. 6): the one place they are defined.

The stage (:mod:`stages.triangulate`) declares this Config; :func:`.match.match_pair` and
:func:`.identify.identify` read it.
"""

from __future__ import annotations

from dataclasses import dataclass

from algorithms.params import param

__all__ = ["TriangulateConfig"]


@dataclass(frozen=True)
class TriangulateConfig:
    range_min_km: float = param(15000.0, "range gate, nearest (Sec. 6) [km]")
    range_max_km: float = param(50000.0, "range gate, farthest (Sec. 6) [km]")
    max_epipolar_px: float = param(50.0, "right centroid to the gated epipolar segment (Sec. 6) "
                                         "[px]")
    max_crossing_px: float = param(5.0, "the epipolar line must pass this close to the other "
                                        "blob's axis segment [px] (+3 calibration sigmas)")
    max_overlay_px: float = param(1.0, "both ends of the left streak, carried into the right "
                                       "image at the triangulated range, lie this close to "
                                       "the right streak's axis [px] (+3 calibration sigmas)")
    max_point_offset_sigmas: float = param(3.0, "a point-like blob's centroid lies within this "
                                                "many position sigmas of the epipolar line")
    max_brightness_ratio: float = param(3.0, "brighter/fainter mean DNU of the two blobs")
    max_sigma_range_frac: float = param(0.05, "detections whose range sigma exceeds this "
                                              "fraction of the range are not kept")
    part_brightness_ratio: float = param(1.5, "a point-like part of a short streak is "
                                              "matched to it only if their mean DNU agree "
                                              "within this factor")
    width_excess: float = param(1.25, "a blob wider than this many times its counterpart's "
                                      "width may be pulled sideways by what it took in: a "
                                      "quarter of the excess joins its position sigma")
    max_angle_diff_deg: float = param(20.0, "largest orientation difference of the two streaks")
    min_angle_tol_deg: float = param(3.0, "a part of a streak matched to the whole: its "
                                          "direction agrees within 3 sigma of the two axes, "
                                          "or this")
    min_length_ratio: float = param(0.4, "shortest/longest streak length, unless one is cut by "
                                         "the image edge")
    min_axis_length_px: float = param(6.0, "shorter blobs have no elongation axis (point match)")
    sigma_axis_px: float = param(0.1, "1-sigma position of a streak's axis across it [px], "
                                      "when blob_uncertainty is off")
    blob_uncertainty: bool = param(True, "each blob's own centroid and axis uncertainty from "
                                         "its pixel count, width and length (instead of "
                                         "sigma_axis_px)")
    sigma_centroid_px: float = param(0.45, "1-sigma centroid position along a streak [px]")
    partial_ratio: float = param(0.8, "a couple whose shorter streak is under this fraction "
                                      "of the longer (or cut by the image edge) is matched "
                                      "as a part of a streak, in whichever direction holds")
    sigma_point_px: float = param(0.7, "1-sigma position of a point-like blob [px]")
    sigma_cal_floor_px: float = param(0.01, "least pointing uncertainty of a calibration [px]")
    symmetric_k: float = param(5.0, "left-right and right-left ranges agree within k sigma")
    symmetric_floor_km: float = param(5.0, "... plus this [km]")
    refine: bool = param(False, "refine triangulated points on the reprojection error")
    centroid: str = param("geometric", "'geometric' (x_px: on the axis, midpoint of the "
                                       "detected part) or 'weighted' (xw_px) centroid")
    edge_cut_px: float = param(8.0, "a blob touching the edge of what was searched (image or "
                                    "overlap) whose extent comes this close to the image "
                                    "border is cut by the image edge, else by the overlap")
    cut_length_ratio: float = param(0.9, "a blob shorter than this fraction of the other "
                                         "side's streak is cut (by a star's zone, a faint end)")
    cut_offset_sigmas: float = param(3.0, "two streaks of about one length whose matched "
                                          "points lie off their middles by more than this many "
                                          "along-streak sigmas: one of them is cut")
    both_cut_factor: float = param(1.0, "both streaks cut: this many half lengths of the "
                                        "longer one join the along-streak offset bound")
    ident_max_arcsec: float = param(300.0, "identification: largest angular distance between "
                                           "predicted and measured position, in each image")
    ident_range_frac: float = param(0.15, "identification: loose range gate, fraction of the "
                                          "predicted range (+5 sigma)")

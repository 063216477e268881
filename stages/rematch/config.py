"""The ``rematch`` stage's parameters: the calibrate stage's for the cold re-match
(``calibrate_<name>``) and the difference stage's for the re-differencing
(``difference_<name>``), each with the default and doc of the parameter it stands for.

Each field names the parameter it stands for; its default and doc are read from that
parameter's one definition (:class:`algorithms.astrometry.CalibrateConfig`,
:class:`algorithms.diffim.DifferenceConfig`), its doc prefixed with the class's name.
``tests/test_rematch_stage.py`` pins that every parameter of both is here, in their order.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from algorithms.astrometry import CalibrateConfig
from algorithms.diffim import DifferenceConfig

__all__ = ["RematchConfig", "PARTS"]

#: (prefix, Config) of the parameters the retry takes over, in the order of its fields
PARTS = (("calibrate_", CalibrateConfig), ("difference_", DifferenceConfig))


def _stands_for(cls: type, name: str) -> Any:
    """A field for parameter ``name`` of ``cls``: its default, its doc marked with ``cls``."""
    f = cls.__dataclass_fields__[name]
    return dataclasses.field(default=f.default,
                             metadata={"doc": f"({cls.__name__}) {f.metadata.get('doc', '')}"})


def _calibrate(name: str) -> Any:
    return _stands_for(CalibrateConfig, name)


def _difference(name: str) -> Any:
    return _stands_for(DifferenceConfig, name)


def _part(config: Any, prefix: str, cls: type) -> Any:
    return cls(**{f.name: getattr(config, prefix + f.name) for f in dataclasses.fields(cls)})


@dataclass(frozen=True)
class RematchConfig:
    """The retry's calibrate_* and difference_* parameters (defaults: those of the calibrate
    and difference stages)."""

    # -- CalibrateConfig's parameters, for the cold re-match
    calibrate_cold_range_px: float = _calibrate("cold_range_px")
    calibrate_warm_range_px: float = _calibrate("warm_range_px")
    calibrate_warm_widen_px: float = _calibrate("warm_widen_px")
    calibrate_warm_angle_deg: float = _calibrate("warm_angle_deg")
    calibrate_try_mirrored: bool = _calibrate("try_mirrored")
    calibrate_max_search_stars: int = _calibrate("max_search_stars")
    calibrate_max_peaks: int = _calibrate("max_peaks")
    calibrate_refine_half_px: int = _calibrate("refine_half_px")
    calibrate_refine_frac: float = _calibrate("refine_frac")
    calibrate_centroid: str = _calibrate("centroid")
    calibrate_weighted: bool = _calibrate("weighted")
    calibrate_min_snr: float = _calibrate("min_snr")
    calibrate_min_stars: int = _calibrate("min_stars")
    calibrate_min_fraction: float = _calibrate("min_fraction")
    calibrate_max_rms_px: float = _calibrate("max_rms_px")
    calibrate_min_score: float = _calibrate("min_score")
    calibrate_reject_floor_px: float = _calibrate("reject_floor_px")
    calibrate_crowded_px: float = _calibrate("crowded_px")
    calibrate_fit_focal: str = _calibrate("fit_focal")
    calibrate_solver: str = _calibrate("solver")
    calibrate_asterism: bool = _calibrate("asterism")
    calibrate_blind: bool = _calibrate("blind")
    calibrate_blind_focal_tol: float = _calibrate("blind_focal_tol")
    calibrate_correlation: str = _calibrate("correlation")
    calibrate_max_gap_s: float = _calibrate("max_gap_s")
    calibrate_max_run_frames: int = _calibrate("max_run_frames")
    calibrate_focal_source: str = _calibrate("focal_source")
    # -- DifferenceConfig's parameters, for the re-differencing
    difference_mode: str = _difference("mode")
    difference_transform: str = _difference("transform")
    difference_eta: float = _difference("eta")
    difference_static_threshold_dnu: float = _difference("static_threshold_dnu")
    difference_threshold_mode: str = _difference("threshold_mode")
    difference_noise_mask_sigma: float = _difference("noise_mask_sigma")
    difference_noise_diff_sigma: float = _difference("noise_diff_sigma")
    difference_background_sigma_px: float = _difference("background_sigma_px")
    difference_dilate_radius_px: int = _difference("dilate_radius_px")
    difference_min_pixels: int = _difference("min_pixels")
    difference_merge_distance_px: float = _difference("merge_distance_px")
    difference_saturation_dnu: float = _difference("saturation_dnu")
    difference_saturation_min_px: int = _difference("saturation_min_px")
    difference_saturation_grow_px: int = _difference("saturation_grow_px")
    difference_saturation_radial_tol_px: float = _difference("saturation_radial_tol_px")
    difference_saturation_gap_px: float = _difference("saturation_gap_px")
    difference_saturation_link_px: float = _difference("saturation_link_px")
    difference_saturation_zone_scale: float = _difference("saturation_zone_scale")
    difference_saturation_flat_frac: float = _difference("saturation_flat_frac")
    difference_saturation_rescue: bool = _difference("saturation_rescue")
    difference_saturation_fragment_px: int = _difference("saturation_fragment_px")
    difference_saturation_counterpart_frac: float = _difference("saturation_counterpart_frac")
    difference_saturation_counterpart_px: int = _difference("saturation_counterpart_px")
    difference_max_candidates: int = _difference("max_candidates")
    difference_min_common_stars: int = _difference("min_common_stars")
    difference_max_transform_rms_px: float = _difference("max_transform_rms_px")
    difference_max_scale_deviation: float = _difference("max_scale_deviation")
    difference_allow_size_mismatch: bool = _difference("allow_size_mismatch")
    difference_star_flag: str = _difference("star_flag")
    difference_calibrated_status: str = _difference("calibrated_status")
    difference_edge_reach_px: float = _difference("edge_reach_px")
    difference_history_frames: int = _difference("history_frames")
    difference_history_alpha: float = _difference("history_alpha")
    difference_history_combine: str = _difference("history_combine")
    difference_history_max_gap_s: float = _difference("history_max_gap_s")

    def calibrate_config(self) -> CalibrateConfig:
        """The calibrate stage's Config of the cold re-match."""
        return _part(self, "calibrate_", CalibrateConfig)

    def difference_config(self) -> DifferenceConfig:
        """The difference stage's Config of the re-differencing."""
        return _part(self, "difference_", DifferenceConfig)

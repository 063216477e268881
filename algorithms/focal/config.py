"""The ``focal`` stage's parameters (:class:`FocalConfig`), read by :func:`.night.night_focal`."""

from __future__ import annotations

from dataclasses import dataclass

from algorithms.params import param

__all__ = ["FocalConfig"]


@dataclass(frozen=True)
class FocalConfig:
    min_stars: int = param(3, "frames with fewer used stars are left out")
    reject_k: float = param(4.0, "joint fit: a star farther than reject_k x 1.4826 x the "
                                 "median reprojection distance is rejected ...")
    reject_floor_px: float = param(0.6, "... or, if larger, than this [px]")
    iterations: int = param(20, "Gauss-Newton iterations per fit, at most")

"""Each camera's focal length from a night's calibrated frames (paper Sec. 3.2), on the
night's tables in memory (no I/O): the ``focal`` stage's algorithm. Per station of the
manifest, the paper's eq. 1-3 estimate over the star pairs, its pinhole generalisation and the
joint least squares (:mod:`.joint`), as one row of ``focal_stations``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from geometry import Station

from .config import FocalConfig
from .frames import frame_star_sets
from .joint import StationFocal, refine_focal_from_frames

__all__ = ["NoEstimate", "figure_title", "manifest_observers", "night_focal", "stations_table",
           "truth_focal"]


@dataclass(frozen=True)
class NoEstimate:
    """Why a station has no focal estimate: status ``no_frames`` or ``failed``, the reason."""

    status: str
    reason: str


def manifest_observers(manifest) -> dict[str, Station]:
    """The observer of each station of a night manifest, by station id."""
    return {s.id: Station(s.id, s.lat_deg, s.lon_deg, s.height_m) for s in manifest.stations}


def truth_focal(truth_frames: pd.DataFrame | None) -> dict[str, float]:
    """A simulated night's true focal length per station (the median over its frames)."""
    if truth_frames is None:
        return {}
    return truth_frames.groupby("station").focal_px.median().to_dict()


def night_focal(calibrations: pd.DataFrame, matches: pd.DataFrame,
                reference_stars: dict[str, pd.DataFrame], stations: dict[str, Station],
                config: FocalConfig | None = None, *,
                station: str | None = None) -> dict[str, StationFocal | NoEstimate]:
    """Per station of ``stations`` (or only ``station``), sorted: its :class:`StationFocal`
    from the used stars of its calibrated frames, or :class:`NoEstimate`.

    The tables are those of :func:`.frames.frame_star_sets`; its errors (a matched star that
    is not a reference star, a station of the calibrations not in ``stations``) are raised.
    """
    config = config or FocalConfig()
    frames = frame_star_sets(calibrations, matches, reference_stars, stations,
                             station=station, min_stars=config.min_stars)
    out: dict[str, StationFocal | NoEstimate] = {}
    for st in sorted(stations) if station is None else [station]:
        mine = [fr for fr in frames if fr.station == st]
        if not mine:
            out[st] = NoEstimate("no_frames", f"no calibrated frame with {config.min_stars} or "
                                              "more used stars")
            continue
        try:
            out[st] = refine_focal_from_frames(
                mine, reject_k=config.reject_k, reject_floor_px=config.reject_floor_px,
                iterations=config.iterations)[st]
        except ValueError as exc:  # the joint fit: too few stars for its parameters
            out[st] = NoEstimate("failed", str(exc))
    return out


def stations_table(results: dict[str, StationFocal | NoEstimate], manifest,
                   truth: dict[str, float]) -> pd.DataFrame:
    """The ``focal_stations`` rows of :func:`night_focal`'s results."""
    rows = []
    for st, r in results.items():
        row = {"station": st, "manifest_px": manifest.station(st).camera.focal_px,
               "truth_px": float(truth.get(st, np.nan))}
        if isinstance(r, NoEstimate):
            nan = float("nan")
            row.update(status=r.status, reason=r.reason, frames=0, calibrations_px=nan,
                       pairs=0, joint_stars=0, joint_rejected=0,
                       **{k: nan for k in _ESTIMATES})
        else:
            p, q, j = r.pairs, r.pinhole, r.joint
            row.update(
                status="ok", reason=None, frames=r.frames, calibrations_px=r.calibrations_px,
                pairs=p.pairs, pairs_median_px=p.median_px, pairs_mean_px=p.mean_px,
                pairs_std_px=p.std_px, pairs_robust_px=p.robust_px,
                pinhole_median_px=q.median_px, pinhole_mean_px=q.mean_px,
                pinhole_std_px=q.std_px, pinhole_robust_px=q.robust_px,
                joint_focal_px=j.focal_px, joint_sigma_px=j.sigma_px,
                joint_frame_scatter_px=j.frame_scatter_px, joint_rms_px=j.rms_px,
                joint_stars=j.stars, joint_rejected=j.rejected)
        rows.append(row)
    return pd.DataFrame(rows, columns=_COLUMNS)


_ESTIMATES = ("pairs_median_px", "pairs_mean_px", "pairs_std_px", "pairs_robust_px",
              "pinhole_median_px", "pinhole_mean_px", "pinhole_std_px", "pinhole_robust_px",
              "joint_focal_px", "joint_sigma_px", "joint_frame_scatter_px", "joint_rms_px")
_COLUMNS = ["station", "status", "reason", "frames", "manifest_px", "calibrations_px",
            "truth_px", "pairs", *_ESTIMATES, "joint_stars", "joint_rejected"]


def figure_title(night: str, result: StationFocal) -> str:
    """The title of a station's figure."""
    return (f"{night} {result.station}: focal distances from the star pairs of "
            f"{result.frames} calibrated frames")

"""One stereo pair end to end (paper Sec. 6): from the rows of the night's tables that concern
the pair, in memory, to its rows of ``detections``, ``triangulation_pairs`` and
``triangulation_matches``. No I/O: the ``triangulate`` stage gathers a :class:`PairTables`.

The pair is ranged only when both frames are calibrated and the differencing succeeded; else
its status row says why not (``not_ranged`` and the reason) and it has no matches. A ranged
pair's couples are matched and triangulated (:func:`.match.match_pair`), and its detections
identified against the predicted positions where there are any (:func:`.identify.identify`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from algorithms.astrometry.camera import camera_from_row
from geometry import Station
from geometry.camera import star_tracking_rotation
from schemas import get_artifact

from .config import TriangulateConfig
from .identify import identify
from .match import Blobs, MatchResult, match_pair
from .observed import observed_columns

__all__ = ["SIDES", "PairTables", "sigma_calibration_px", "triangulate_pair", "unranged_rows"]

SIDES = ("left", "right")


@dataclass(frozen=True)
class PairTables:
    """What one pair's triangulation reads, gathered by the stage.

    ``calibrations`` holds, per side, the rows of the night's calibrations for that side's
    frame (None: the night has no calibrations table); ``difference``, ``candidates`` and
    ``predictions`` the pair's rows of those tables (None: the night has no such table);
    ``time_unc_s`` each side's frame TIMEUNC (0 where the archive holds no frame).
    """

    pair_id: str
    pair: Any
    calibrations: dict[str, pd.DataFrame] | None
    difference: pd.DataFrame | None
    candidates: pd.DataFrame | None
    predictions: pd.DataFrame | None
    time_unc_s: dict[str, float]


def sigma_calibration_px(row, floor: float) -> float:
    """Pointing uncertainty of a calibrated frame: star residual rms / sqrt(stars - 3)."""
    rms = row.get("rms_px", np.nan)
    used = row.get("stars_used", 0)
    if rms is None or not np.isfinite(rms) or used is None or used <= 0:
        return float(floor)
    return float(max(floor, rms / np.sqrt(max(int(used) - 3, 1))))


def _empty(artifact: str) -> pd.DataFrame:
    return pd.DataFrame(columns=get_artifact(artifact).schema.names)


def _status_row(pair_id: str, pair) -> dict[str, Any]:
    return {"pair_id": pair_id, "region": pair.region, "t_mid": pair.t_mid,
            "left_frame": pair.left_frame, "right_frame": pair.right_frame,
            "status": "ok", "reason": None, "n_left": 0, "n_right": 0, "n_matches": 0,
            "n_detections": 0, "sigma_cal_left_px": np.nan, "sigma_cal_right_px": np.nan}


def _calibrated_sides(t: PairTables, manifest) -> dict[str, tuple] | str:
    """Per side, (its calibrations row, its station of the manifest); or why not ranged."""
    if t.calibrations is None:
        return "no calibrations for this night (run the calibration stage)"
    sides = {}
    for side, frame, st in (("left", t.pair.left_frame, manifest.left),
                            ("right", t.pair.right_frame, manifest.right)):
        rows = t.calibrations[side]
        rows = rows[rows.station == st.id]
        if rows.empty:
            return f"no calibration of the {side} frame {frame}"
        row = rows.iloc[0]
        if row.status != "ok":
            why = f": {row.reason}" if isinstance(row.reason, str) and row.reason else ""
            return f"calibration failed on the {side} frame {frame} ({row.status}{why})"
        sides[side] = (row, st)
    return sides


def _cameras(sides: dict[str, tuple], dt: float) -> dict[str, tuple]:
    """Per side, (its camera, its station's ITRS position [km])."""
    out = {}
    for side in SIDES:
        row, st = sides[side]
        cam = camera_from_row(row, st.camera.width_px, st.camera.height_px)
        if side == "right" and dt:
            # a star-tracking camera turns with the sky: in ITRS, R(t) = R(t_mid) Rz(w (t -
            # t_mid)). The right streak's point matched to the left centroid was seen at the
            # left mid-exposure, dt before the right one: map it with the right R of that time.
            cam = dataclasses.replace(cam, R=star_tracking_rotation(cam.R, -dt))
        out[side] = (cam, Station(st.id, st.lat_deg, st.lon_deg, st.height_m).itrs_km)
    return out


def _differencing_problem(difference: pd.DataFrame | None, status: dict) -> str | None:
    """Why the pair is not ranged after its differencing, or None (a retried pair's status
    reason says how it went at first)."""
    if difference is None or not len(difference):
        return None
    d = difference.iloc[0]
    if d.status != "ok":
        why = d.reason
        return (f"differencing failed ({d.status}"
                + (f": {why}" if isinstance(why, str) and why else "") + ")")
    if bool(d.get("retried", False)):
        status["reason"] = f"{d.first_status} at first; {d.reason}"
    return None


def triangulate_pair(t: PairTables, manifest, config: TriangulateConfig,
                     night: str) -> dict[str, pd.DataFrame]:
    """The pair's rows of ``detections``, ``pairs_status`` (``triangulation_pairs``) and
    ``matches`` (``triangulation_matches``), from its tables and the night manifest."""
    c = config
    status = _status_row(t.pair_id, t.pair)
    out: dict[str, pd.DataFrame] = {}

    def not_ranged(reason: str) -> dict[str, pd.DataFrame]:
        status.update(status="not_ranged", reason=reason)
        return _with_empty(out, status)

    sides = _calibrated_sides(t, manifest)
    if isinstance(sides, str):
        return not_ranged(sides)
    dt = float(t.pair.dt_s) if np.isfinite(t.pair.dt_s) else 0.0
    cams = _cameras(sides, dt)
    (cam_l, o_l), (cam_r, o_r) = cams.values()
    sig_l = sigma_calibration_px(sides["left"][0], c.sigma_cal_floor_px)
    sig_r = sigma_calibration_px(sides["right"][0], c.sigma_cal_floor_px)
    status.update(sigma_cal_left_px=sig_l, sigma_cal_right_px=sig_r)
    problem = _differencing_problem(t.difference, status)
    if problem is not None:
        return not_ranged(problem)
    if t.candidates is None:
        return not_ranged("no candidates for this night (run the differencing stage)")
    mine = t.candidates
    left, right = (Blobs.from_frame(mine[mine.side == side].sort_values("blob_id"),
                                    c.centroid, c.blob_uncertainty) for side in SIDES)
    status.update(n_left=len(left), n_right=len(right))
    exptime = next((s.exptime_s for s in manifest.schedule if s.region == t.pair.region), 5.0)
    res = match_pair(left, right, cam_l, o_l, cam_r, o_r, c, exptime_s=exptime,
                     sigma_cal_left_px=sig_l, sigma_cal_right_px=sig_r, dt_s=dt,
                     time_unc_left_s=t.time_unc_s["left"],
                     time_unc_right_s=t.time_unc_s["right"])
    det = res.detections
    status.update(n_matches=len(res.i), n_detections=len(det))
    ids = np.full(len(res.i), None, dtype=object)
    dl = np.full(len(res.i), np.nan)
    dr, de = dl.copy(), dl.copy()
    if t.predictions is not None and len(det):
        got = identify(res.x_left[det], res.y_left[det], res.x_right[det],
                       res.y_right[det], res.range_left_km[det], res.sigma_range_km[det],
                       t.predictions, cam_l.focal_px, cam_r.focal_px, c)
        ids[det], dl[det], dr[det], de[det] = got
    out["matches"] = _matches_table(t.pair_id, left, right, res, ids, (dl, dr, de))
    if len(det):
        # the left frame's mid-exposure: the pair's t_mid is the middle of both frames'
        t_left = t.pair.t_mid - pd.Timedelta(int(round(dt * 0.5e9)), unit="ns")
        seen = observed_columns(left, right, res, det, cams, t_left, dt,
                                {"left": sig_l, "right": sig_r}, c)
        out["detections"] = _detections_table(night, t.pair_id, t.pair, res, ids,
                                               seen.as_dict())
    return _with_empty(out, status)  # with the counts and sigmas above


def _with_empty(out: dict[str, pd.DataFrame], status: dict) -> dict[str, pd.DataFrame]:
    """The pair's three tables: its status row, and an empty table for those it has none of
    (made only then: three empty frames a pair were a tenth of triangulate's time)."""
    det, matches = out.get("detections"), out.get("matches")
    return {"detections": _empty("detections") if det is None else det,
            "pairs_status": pd.DataFrame([status]),
            "matches": _empty("triangulation_matches") if matches is None else matches}


def _matches_table(pair_id: str, left: Blobs, right: Blobs, res: MatchResult, ids,
                   ident: tuple) -> pd.DataFrame:
    """Every couple tried: the ``triangulation_matches`` rows of the pair."""
    dl, dr, de = ident
    return pd.DataFrame({
        "pair_id": pair_id, "left_blob": left.blob_id[res.i].astype(np.int32),
        "right_blob": right.blob_id[res.j].astype(np.int32),
        "x_left": res.x_left, "y_left": res.y_left, "x_right": res.x_right,
        "y_right": res.y_right, "epipolar_dist_px": res.epipolar_dist_px,
        "crossing_dist_px": res.crossing_dist_px, "axis_angle_deg": res.axis_angle_deg,
        "method": res.method, "range_left_km": res.range_left_km,
        "range_rl_km": res.range_rl_km, "sigma_range_km": res.sigma_range_km,
        "outcome": res.outcome, "object_id": ids, "ident_left_arcsec": dl,
        "ident_right_arcsec": dr, "ident_range_err_km": de})


def _detections_table(night: str, pair_id: str, pair, res: MatchResult, ids,
                      observed: dict) -> pd.DataFrame:
    """The validated couples: the pair's ``detections`` rows (DESIGN.md contract), then the
    ``observed`` columns (true time, directions, sigmas: :func:`.observed.observed_columns`)."""
    det = res.detections
    pos = res.position_km[det]
    return pd.DataFrame({
        "night": night, "pair_id": pair_id, "t_mid": pair.t_mid,
        "left_frame": pair.left_frame, "right_frame": pair.right_frame,
        "x_left": res.x_left[det], "y_left": res.y_left[det],
        "x_right": res.x_right[det], "y_right": res.y_right[det],
        "x_ecef_km": pos[:, 0], "y_ecef_km": pos[:, 1], "z_ecef_km": pos[:, 2],
        "range_left_km": res.range_left_km[det],
        "range_right_km": res.range_right_km[det],
        "epipolar_dist_px": res.epipolar_dist_px[det],
        "sigma_range_km": res.sigma_range_km[det], "object_id": ids[det],
        "sigma_time_px": res.sigma_time_px[det], **observed})


def unranged_rows(pairs: pd.DataFrame, done: set[str]) -> list[dict[str, Any]]:
    """The ``triangulation_pairs`` rows of the pairs not triangulated (not paired): every pair
    of the night has one, with the pairing's status and reason."""
    extra = []
    for row in pairs.itertuples(index=False):
        if row.pair_id in done:
            continue
        extra.append({"pair_id": row.pair_id, "region": row.region, "t_mid": row.t_mid,
                      "left_frame": row.left_frame, "right_frame": row.right_frame,
                      "status": "not_ranged",
                      "reason": f"{row.status}: {row.reason}" if row.reason else row.status,
                      "n_left": 0, "n_right": 0, "n_matches": 0, "n_detections": 0,
                      "sigma_cal_left_px": np.nan, "sigma_cal_right_px": np.nan})
    return extra

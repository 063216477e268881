"""The ``triangulate`` stage: per pair, match candidates, triangulate, identify (Sec. 6).

Partitioned by pair. Reads the pairs, the calibrations of both frames, the candidates of both
sides (and the differencing status of the pair), the two frames' headers for their time
uncertainty (TIMEUNC: a camera clock's error moves the object along its track, see
:mod:`.match`) and, when present, the predictions for identification. Writes ``detections``
(DESIGN.md contract), ``triangulation_pairs`` (every pair: ranged or not, with the reason) and
``triangulation_matches`` (every couple tried).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pandas as pd

from algorithms.stereo import Blobs, TriangulateConfig, identify, match_pair
from geometry import Camera, Station
from geometry.camera import star_tracking_rotation
from schemas import get_artifact

from .._night import rows_where, table_frame
from ..base import Connection, Stage, register_stage

__all__ = ["TriangulateStage", "TriangulateConfig", "camera_from_row", "sigma_calibration_px"]


def camera_from_row(row, width: int, height: int) -> Camera:
    """A Camera from a ``calibrations`` (or ``truth_frames``) row."""
    R = np.array([[row[f"r{i}{j}"] for j in (1, 2, 3)] for i in (1, 2, 3)], float)
    return Camera(R, float(row["focal_px"]), width, height, float(row["xc_px"]),
                  float(row["yc_px"]))


def sigma_calibration_px(row, floor: float) -> float:
    """Pointing uncertainty of a calibrated frame: star residual rms / sqrt(stars - 3)."""
    rms = row.get("rms_px", np.nan)
    used = row.get("stars_used", 0)
    if rms is None or not np.isfinite(rms) or used is None or used <= 0:
        return float(floor)
    return float(max(floor, rms / np.sqrt(max(int(used) - 3, 1))))


#: Inputs that the ``rematch`` stage finalises: its table, when there is one, replaces the first.
_FINAL = {"calibrations": "calibrations_final", "candidates": "candidates_final",
          "difference_pairs": "difference_pairs_final"}


def _table(io, connection: str) -> pd.DataFrame | None:
    """The night's table of an input (None if absent), once per process; for the inputs the
    ``rematch`` stage finalises, its final table when there is one."""
    if connection in _FINAL and io.refs(_FINAL[connection]):
        connection = _FINAL[connection]
    return table_frame(io, connection)


def _rows(io, connection: str, column: str, value) -> pd.DataFrame:
    """The rows of the night's table (:func:`_table`) with ``column == value``."""
    return rows_where(_table(io, connection), column, value)


def _time_unc_s(io, station: str, frame: str) -> float:
    """A frame's time uncertainty (its header's TIMEUNC, s); 0 when the archive holds no such
    frame (a night of tables only)."""
    refs = io.refs("frames", station=station, frame=frame)
    return float(io.read_header(refs[0]).time_unc_s) if refs else 0.0


def _empty(artifact: str) -> pd.DataFrame:
    return pd.DataFrame(columns=get_artifact(artifact).schema.names)


@register_stage
class TriangulateStage(Stage):
    """Stereo correspondence, triangulation in ITRS, range gate, identification (Sec. 6)."""

    name = "triangulate"
    version = "11"  # 11: each frame's TIMEUNC in the sigmas, detections.sigma_time_px
    inputs = {
        "manifest": Connection("night_manifest", "stations and image sizes", prerequisite=True),
        "pairs": Connection("pairs", "the stereo pairs"),
        "calibrations": Connection("calibrations", "R, f, principal point per frame",
                                   optional=True),
        "candidates": Connection("candidates", "candidate blobs of both sides", optional=True),
        "difference_pairs": Connection("difference_pairs", "differencing status per pair",
                                       optional=True),
        "calibrations_final": Connection("calibrations_final", "calibrations after the retry "
                                         "of pairs with too many candidates (rematch stage): "
                                         "used instead of calibrations when present",
                                         optional=True),
        "candidates_final": Connection("candidates_final", "candidates after the retry: used "
                                       "instead of candidates when present", optional=True),
        "difference_pairs_final": Connection("difference_pairs_final", "final differencing "
                                             "status per pair, retried or not: used instead "
                                             "of difference_pairs when present",
                                             optional=True),
        "predictions": Connection("predictions", "predicted positions, for identification",
                                  optional=True),
        "frames": Connection("raw_frame", "headers only: each frame's time uncertainty "
                                          "(TIMEUNC; none: 0)", optional=True),
    }
    outputs = {
        "detections": Connection("detections", "validated stereo detections"),
        "pairs_status": Connection("triangulation_pairs", "per pair: ranged or why not"),
        "matches": Connection("triangulation_matches", "every couple tried, with its outcome"),
    }
    Config = TriangulateConfig

    def units(self, io) -> list[str]:
        pairs = _table(io, "pairs")
        return sorted(pairs.pair_id[pairs.status == "paired"].tolist())

    def run_unit(self, io, unit: str) -> dict[str, Any]:
        c = self.config
        manifest = io.manifest
        pair = _rows(io, "pairs", "pair_id", unit).iloc[0]
        status = {"pair_id": unit, "region": pair.region, "t_mid": pair.t_mid,
                  "left_frame": pair.left_frame, "right_frame": pair.right_frame,
                  "status": "ok", "reason": None, "n_left": 0, "n_right": 0, "n_matches": 0,
                  "n_detections": 0, "sigma_cal_left_px": np.nan,
                  "sigma_cal_right_px": np.nan}
        out = {"detections": _empty("detections"),
               "pairs_status": pd.DataFrame([status]),
               "matches": _empty("triangulation_matches")}

        def not_ranged(reason: str) -> dict[str, Any]:
            status.update(status="not_ranged", reason=reason)
            out["pairs_status"] = pd.DataFrame([status])
            return out

        cals = _table(io, "calibrations")
        if cals is None:
            return not_ranged("no calibrations for this night (run the calibration stage)")
        sides = {}
        for side, frame, st in (("left", pair.left_frame, manifest.left),
                                ("right", pair.right_frame, manifest.right)):
            rows = _rows(io, "calibrations", "frame_id", frame)
            rows = rows[rows.station == st.id]
            if rows.empty:
                return not_ranged(f"no calibration of the {side} frame {frame}")
            row = rows.iloc[0]
            if row.status != "ok":
                why = f": {row.reason}" if isinstance(row.reason, str) and row.reason else ""
                return not_ranged(f"calibration failed on the {side} frame {frame} "
                                  f"({row.status}{why})")
            sides[side] = (row, st)
        (row_l, st_l), (row_r, st_r) = sides["left"], sides["right"]
        cam_l = camera_from_row(row_l, st_l.camera.width_px, st_l.camera.height_px)
        cam_r = camera_from_row(row_r, st_r.camera.width_px, st_r.camera.height_px)
        dt = float(pair.dt_s) if np.isfinite(pair.dt_s) else 0.0
        if dt:
            # a star-tracking camera turns with the sky: in ITRS, R(t) = R(t_mid) Rz(w (t -
            # t_mid)). The right streak's point matched to the left centroid was seen at the
            # left mid-exposure, dt before the right one: map it with the right R of that time.
            cam_r = dataclasses.replace(cam_r, R=star_tracking_rotation(cam_r.R, -dt))
        o_l = Station(st_l.id, st_l.lat_deg, st_l.lon_deg, st_l.height_m).itrs_km
        o_r = Station(st_r.id, st_r.lat_deg, st_r.lon_deg, st_r.height_m).itrs_km
        sig_l = sigma_calibration_px(row_l, c.sigma_cal_floor_px)
        sig_r = sigma_calibration_px(row_r, c.sigma_cal_floor_px)
        status.update(sigma_cal_left_px=sig_l, sigma_cal_right_px=sig_r)
        diff = _table(io, "difference_pairs")
        if diff is not None:
            d = _rows(io, "difference_pairs", "pair_id", unit)
            if len(d) and d.iloc[0].status != "ok":
                why = d.iloc[0].reason
                return not_ranged(f"differencing failed ({d.iloc[0].status}"
                                  + (f": {why}" if isinstance(why, str) and why else "") + ")")
            if len(d) and bool(d.iloc[0].get("retried", False)):
                status["reason"] = (f"{d.iloc[0].first_status} at first; "
                                    f"{d.iloc[0].reason}")
        cand = _table(io, "candidates")
        if cand is None:
            return not_ranged("no candidates for this night (run the differencing stage)")
        mine = _rows(io, "candidates", "pair_id", unit)
        left = Blobs.from_frame(mine[mine.side == "left"].sort_values("blob_id"), c.centroid,
                               c.blob_uncertainty)
        right = Blobs.from_frame(mine[mine.side == "right"].sort_values("blob_id"), c.centroid,
                                c.blob_uncertainty)
        status.update(n_left=len(left), n_right=len(right))
        exptime = next((s.exptime_s for s in manifest.schedule if s.region == pair.region), 5.0)
        res = match_pair(left, right, cam_l, o_l, cam_r, o_r, c, exptime_s=exptime,
                         sigma_cal_left_px=sig_l, sigma_cal_right_px=sig_r, dt_s=dt,
                         time_unc_left_s=_time_unc_s(io, st_l.id, pair.left_frame),
                         time_unc_right_s=_time_unc_s(io, st_r.id, pair.right_frame))
        det = res.detections
        status.update(n_matches=len(res.i), n_detections=len(det))
        ids = np.full(len(res.i), None, dtype=object)
        dl = np.full(len(res.i), np.nan)
        dr, de = dl.copy(), dl.copy()
        preds = _table(io, "predictions")
        if preds is not None and len(det):
            pp = _rows(io, "predictions", "pair_id", unit)
            got = identify(res.x_left[det], res.y_left[det], res.x_right[det],
                           res.y_right[det], res.range_left_km[det], res.sigma_range_km[det],
                           pp, cam_l.focal_px, cam_r.focal_px, c)
            ids[det], dl[det], dr[det], de[det] = got
        out["matches"] = pd.DataFrame({
            "pair_id": unit, "left_blob": left.blob_id[res.i].astype(np.int32),
            "right_blob": right.blob_id[res.j].astype(np.int32),
            "x_left": res.x_left, "y_left": res.y_left, "x_right": res.x_right,
            "y_right": res.y_right, "epipolar_dist_px": res.epipolar_dist_px,
            "crossing_dist_px": res.crossing_dist_px, "axis_angle_deg": res.axis_angle_deg,
            "method": res.method, "range_left_km": res.range_left_km,
            "range_rl_km": res.range_rl_km, "sigma_range_km": res.sigma_range_km,
            "outcome": res.outcome, "object_id": ids, "ident_left_arcsec": dl,
            "ident_right_arcsec": dr, "ident_range_err_km": de})
        out["pairs_status"] = pd.DataFrame([status])  # with the counts and sigmas above
        if len(det):
            pos = res.position_km[det]
            out["detections"] = pd.DataFrame({
                "night": io.night, "pair_id": unit, "t_mid": pair.t_mid,
                "left_frame": pair.left_frame, "right_frame": pair.right_frame,
                "x_left": res.x_left[det], "y_left": res.y_left[det],
                "x_right": res.x_right[det], "y_right": res.y_right[det],
                "x_ecef_km": pos[:, 0], "y_ecef_km": pos[:, 1], "z_ecef_km": pos[:, 2],
                "range_left_km": res.range_left_km[det],
                "range_right_km": res.range_right_km[det],
                "epipolar_dist_px": res.epipolar_dist_px[det],
                "sigma_range_km": res.sigma_range_km[det], "object_id": ids[det],
                "sigma_time_px": res.sigma_time_px[det]})
        return out

    def merge(self, io, results) -> None:
        pairs = _table(io, "pairs")
        done = {u for u, _ in results}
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
        if extra:
            results = list(results) + [("~unpaired", {"pairs_status": pd.DataFrame(extra)})]
        super().merge(io, results)

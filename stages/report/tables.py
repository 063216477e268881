"""Per-frame and per-object range comparison (Table 2 of the paper).

Observation span: from the first to the last pair with the object predicted in both fields.
Detection rate: pairs where it was detected and ranged (an identified detection) over pairs
where it was predicted in both fields. Errors are measured minus predicted range from the left
station, the prediction taken at the light-time epoch the stereo measurement belongs to.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from schemas import get_artifact

__all__ = ["frame_table", "object_table", "report_json", "false_detections"]

_CLASS = {"MEO": "MEO", "HEO": "HEO", "GEO": "GEO", "LEO": "LEO"}


def frame_table(predictions: pd.DataFrame, detections: pd.DataFrame,
                pair_status: pd.DataFrame) -> pd.DataFrame:
    """Rows of ``report_frames``: (pair, object) in both fields or detected, and false
    detections (object_id null)."""
    cols = get_artifact("report_frames").schema.names
    status = pair_status.set_index("pair_id")
    pred = predictions.copy()
    pred["in_both"] = pred.in_left & pred.in_right
    det = detections.copy()
    # one measurement per pair and object: pieces of one streak give several, keep the best
    ident = det[det.object_id.notna()].sort_values(["pair_id", "object_id", "sigma_range_km"])
    ident = ident.drop_duplicates(["pair_id", "object_id"])
    meas = ident[["pair_id", "object_id", "range_left_km", "sigma_range_km"]].rename(
        columns={"range_left_km": "measured_km"})
    merged = pred.merge(meas, on=["pair_id", "object_id"], how="left")
    merged = merged[merged.in_both | merged.measured_km.notna()]
    rows = pd.DataFrame({
        "pair_id": merged.pair_id, "t_mid": merged.t_mid, "object_id": merged.object_id,
        "name": merged.name, "in_both": merged.in_both.astype(bool),
        "detected": merged.measured_km.notna(),
        "predicted_range_km": merged.range_left_lt_km,
        "measured_range_km": merged.measured_km,
        "error_km": merged.measured_km - merged.range_left_lt_km,
        "sigma_range_km": merged.sigma_range_km})
    false = det[det.object_id.isna()]
    if len(false):
        rows = pd.concat([rows, pd.DataFrame({
            "pair_id": false.pair_id, "t_mid": false.t_mid, "object_id": None, "name": None,
            "in_both": False, "detected": True, "predicted_range_km": np.nan,
            "measured_range_km": false.range_left_km, "error_km": np.nan,
            "sigma_range_km": false.sigma_range_km})], ignore_index=True)
    rows["pair_status"] = [status.status.get(p, "unknown") for p in rows.pair_id]
    rows["reason"] = [status.reason.get(p) if p in status.index else None for p in rows.pair_id]
    return rows.reset_index(drop=True)[cols]


def object_table(frames: pd.DataFrame, predictions: pd.DataFrame,
                 pairs: pd.DataFrame) -> pd.DataFrame:
    """Rows of ``report_objects`` (the paper's Table 2) from :func:`frame_table`'s rows."""
    cols = get_artifact("report_objects").schema.names
    known = frames[frames.object_id.notna()]
    if known.empty:
        return pd.DataFrame(columns=cols)
    cls = predictions.drop_duplicates("object_id").set_index("object_id").orbit_class
    region = pairs.set_index("pair_id").region
    rows = []
    for oid, g in known.groupby("object_id", sort=False):
        vis = g[g.in_both]
        det = g[g.detected & g.in_both]
        span = vis if len(vis) else g
        first, last = span.t_mid.min(), span.t_mid.max()
        regions = region.reindex(span.pair_id).dropna()
        rows.append({
            "object_id": oid, "name": g.name.iloc[0], "class": _CLASS.get(cls.get(oid), "MEO"),
            "region": regions.mode().iloc[0] if len(regions) else None,
            "first_utc": first, "last_utc": last,
            "span_s": (last - first).total_seconds(),
            "frames_visible": len(vis), "frames_detected": len(det),
            "detection_rate": len(det) / len(vis) if len(vis) else np.nan,
            "mean_predicted_range_km": float(vis.predicted_range_km.mean()) if len(vis)
            else np.nan,
            "mean_measured_range_km": float(det.measured_range_km.mean()) if len(det)
            else np.nan,
            "mean_error_km": float(det.error_km.mean()) if len(det) else np.nan,
            "mae_km": float(det.error_km.abs().mean()) if len(det) else np.nan,
            "mean_sigma_km": float(det.sigma_range_km.mean()) if len(det) else np.nan})
    return pd.DataFrame(rows, columns=cols)


def false_detections(frames: pd.DataFrame) -> int:
    return int((frames.object_id.isna() & frames.detected).sum())


def _num(v):
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return None
    return round(float(v), 3)


def report_json(objects: pd.DataFrame, frames: pd.DataFrame) -> dict:
    """The machine-readable summary printed by ``skyrange report NIGHT --json``."""
    out = []
    for r in objects.to_dict("records"):
        out.append({"object_id": r["object_id"], "name": r["name"], "class": r["class"],
                    "frames_visible": int(r["frames_visible"]),
                    "frames_detected": int(r["frames_detected"]),
                    "detection_rate": _num(r["detection_rate"]),
                    "mean_predicted_range_km": _num(r["mean_predicted_range_km"]),
                    "mean_error_km": _num(r["mean_error_km"]), "mae_km": _num(r["mae_km"])})
    return {"objects": out, "false_detections": false_detections(frames)}

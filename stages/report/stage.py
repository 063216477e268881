"""The ``report`` stage: Table 2 per object, the per-frame table, CSVs and the HTML report."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base import Connection, Stage, param, register_stage
from .html import calibration_plot, cutout_figure, range_plot, render_report
from .tables import false_detections, frame_table, object_table

__all__ = ["ReportConfig", "ReportStage"]


@dataclass(frozen=True)
class ReportConfig:
    cutouts: int = param(4, "example detections shown with image cutouts (0: none)")
    cutout_px: int = param(48, "half size of a cutout [px]")


@register_stage
class ReportStage(Stage):
    """Range comparison per object and frame (Table 2, Figs. 16-18) and the night report."""

    name = "report"
    version = "2"
    inputs = {
        "pairs": Connection("pairs", "pairs and their regions"),
        "predictions": Connection("predictions", "predicted ranges and in-field flags"),
        "detections": Connection("detections", "measured ranges, identified"),
        "pair_status": Connection("triangulation_pairs", "which pairs were ranged, or why not"),
        "calibrations": Connection("calibrations", "calibration quality", optional=True),
        "calibrations_final": Connection("calibrations_final", "calibration quality after the "
                                         "retry (rematch stage): used instead when present",
                                         optional=True),
        "frames": Connection("raw_frame", "cutouts of example detections", optional=True),
    }
    outputs = {
        "objects": Connection("report_objects", "Table 2"),
        "frames_table": Connection("report_frames", "per pair and object"),
        "html": Connection("report_html", "the report"),
        "objects_csv": Connection("report_objects_csv", "Table 2 as CSV"),
        "frames_csv": Connection("report_frames_csv", "per-frame table as CSV"),
    }
    Config = ReportConfig

    def run_night(self, io) -> None:
        pairs = io.read_one("pairs").to_pandas()
        pred = io.read_one("predictions").to_pandas()
        det = io.read_one("detections").to_pandas()
        status = io.read_one("pair_status").to_pandas()
        frames = frame_table(pred, det, status)
        objects = object_table(frames, pred, pairs)
        io.write("objects", objects)
        io.write("frames_table", frames)
        io.write("objects_csv", objects.to_csv(index=False, float_format="%.3f"))
        io.write("frames_csv", frames.to_csv(index=False, float_format="%.3f"))
        plots = []
        for r in objects.itertuples(index=False):
            g = frames[frames.object_id == r.object_id]
            plots.append((r.name, range_plot(f"{r.name} ({r.object_id})", g)))
        cal_png = None
        refs = io.refs("calibrations_final") or io.refs("calibrations")
        if refs:
            cal = io.read(refs[0]).to_pandas()
            if len(cal) and "rms_px" in cal:
                cal_png = calibration_plot(cal)
        cutouts = self._cutouts(io, det)
        io.write("html", render_report(io.night, objects, frames, status, plots, cal_png,
                                       cutouts, false_detections(frames)))

    def _cutouts(self, io, det) -> list[str]:
        n = self.config.cutouts
        if n <= 0 or det.empty:
            return []
        refs = {r["frame"]: r for r in io.refs("frames")}
        if not refs:
            return []
        chosen = det.sort_values("pair_id").iloc[np.linspace(0, len(det) - 1, min(n, len(det)))
                                                 .round().astype(int)]
        h = self.config.cutout_px
        out = []
        for d in chosen.itertuples(index=False):
            if d.left_frame not in refs or d.right_frame not in refs:
                continue
            crops, pts = [], []
            for frame, x, y in ((d.left_frame, d.x_left, d.y_left),
                                (d.right_frame, d.x_right, d.y_right)):
                image, _ = io.read(refs[frame])
                xi, yi = int(round(x)), int(round(y))
                x0, y0 = max(xi - h, 0), max(yi - h, 0)
                crops.append(np.asarray(image[y0:yi + h, x0:xi + h], float))
                pts.append((x - x0, y - y0))
            label = d.object_id if isinstance(d.object_id, str) else "unidentified"
            out.append(cutout_figure(f"{d.pair_id}: {label}, {d.range_left_km:.0f} km",
                                     crops[0], crops[1], pts[0], pts[1]))
        return out

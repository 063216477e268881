"""The ``report`` stage: Table 2 per object, the per-frame table, CSVs and the HTML report."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import pandas as pd

from schemas import get_artifact

from ..base import Connection, Stage, param, register_stage
from .html import calibration_plot, cutout_figure, focal_section, range_plot, render_report
from .orbits import residual_plot, with_orbits
from .plan import with_plan
from .tables import false_detections, frame_table, object_table
from .timing import night_timing_warnings, with_timing_warnings

__all__ = ["ReportConfig", "ReportStage"]


@dataclass(frozen=True)
class ReportConfig:
    cutouts: int = param(4, "example detections shown with image cutouts (0: none)")
    cutout_px: int = param(48, "half size of a cutout [px]")


@register_stage
class ReportStage(Stage):
    """Range comparison per object and frame (Table 2, Figs. 16-18) and the night report."""

    name = "report"
    # 3: a warning for each station whose clock is too coarse for ranging; 4: tracks and orbits
    version = "4"
    inputs = {
        "pairs": Connection("pairs", "pairs and their regions"),
        "predictions": Connection("predictions", "predicted ranges and in-field flags; "
                                  "without them (no element sets) the report shows the "
                                  "detections without the range comparison (Table 2)",
                                  optional=True),
        "detections": Connection("detections", "measured ranges, identified"),
        "pair_status": Connection("triangulation_pairs", "which pairs were ranged, or why not"),
        "calibrations": Connection("calibrations", "calibration quality", optional=True),
        "calibrations_final": Connection("calibrations_final", "calibration quality after the "
                                         "retry (rematch stage): used instead when present",
                                         optional=True),
        "frames": Connection("raw_frame", "cutouts of example detections; the headers' "
                                          "time source and uncertainty (timing warning)",
                             optional=True),
        "focal": Connection("focal_stations", "each camera's focal length from the night's "
                                              "calibrated frames, when the focal stage (on "
                                              "demand) has run", optional=True),
        "focal_figures": Connection("focal_figure", "its figures (Fig. 3-like)",
                                    optional=True),
        "tracks": Connection("tracks", "the night's tracks, catalog and uncorrelated: shown "
                             "when the tracks stage ran", optional=True),
        "orbits": Connection("orbits", "each track's fitted orbit and element set",
                             optional=True),
        "orbit_residuals": Connection("orbit_residuals", "residual plots per track",
                                      optional=True),
        "plan_windows": Connection("plan_windows", "the night's plan (skyrange plan): shown "
                                   "when present", prerequisite=True, optional=True),
        "plan_chart": Connection("plan_chart", "the plan's sky chart: shown when present",
                                 prerequisite=True, optional=True),
    }
    outputs = {
        "objects": Connection("report_objects", "Table 2"),
        "frames_table": Connection("report_frames", "per pair and object"),
        "html": Connection("report_html", "the report"),
        "objects_csv": Connection("report_objects_csv", "Table 2 as CSV"),
        "frames_csv": Connection("report_frames_csv", "per-frame table as CSV"),
    }
    Config = ReportConfig

    # The figures (PNG, ~80 ms each) are the report's cost: each is a unit, drawn on the
    # workers of a cluster, and the merge writes the tables and assembles the HTML.
    unit_kind = "figure"

    def units(self, io):
        t = _tables(io)
        out = [f"range-{i:04d}" for i in range(len(t.objects))]
        if _calibration(io) is not None:
            out.append("calibration")
        out += [f"cutout-{i:04d}" for i in range(len(self._cutout_rows(io, t.detections)))]
        orbits = io.table("orbits")
        if orbits is not None and io.refs("orbit_residuals"):
            out += [f"residuals-{k}" for k in sorted(orbits.track_id[orbits.status == "ok"])]
        return out

    def run_unit(self, io, unit):
        t = _tables(io)
        kind, _, index = unit.partition("-")
        if kind == "range":
            r = t.objects.iloc[int(index)]
            g = t.frames[t.frames.object_id == r.object_id]
            return {"png": range_plot(f"{r['name']} ({r.object_id})", g), "name": r["name"]}
        if kind == "calibration":
            return {"png": calibration_plot(_calibration(io))}
        if kind == "residuals":
            res = io.table("orbit_residuals")
            obj = io.table("orbits").set_index("track_id").object_id.get(index)
            return {"png": residual_plot(index, str(obj), res[res.track_id == index])}
        d = self._cutout_rows(io, t.detections).iloc[int(index)]
        return {"png": self._cutout(io, d)}

    def merge(self, io, results) -> None:
        t = _tables(io)
        io.write("objects", t.objects)
        io.write("frames_table", t.frames)
        io.write("objects_csv", t.objects.to_csv(index=False, float_format="%.3f"))
        io.write("frames_csv", t.frames.to_csv(index=False, float_format="%.3f"))
        by_unit = dict(results)
        plots = [(by_unit[u]["name"], by_unit[u]["png"]) for u in sorted(by_unit)
                 if u.startswith("range-")]
        cutouts = [by_unit[u]["png"] for u in sorted(by_unit) if u.startswith("cutout-")]
        cal_png = by_unit["calibration"]["png"] if "calibration" in by_unit else None
        page = render_report(io.night, t.objects, t.frames, t.status, plots, cal_png,
                             cutouts, false_detections(t.frames), predicted=t.predicted,
                             focal_html=_focal_section(io))
        residuals = [(u.partition("-")[2], by_unit[u]["png"]) for u in sorted(by_unit)
                     if u.startswith("residuals-")]
        page = with_orbits(page, io.table("tracks"), io.table("orbits"), residuals)
        io.write("html", with_plan(self._timing_warned(io, page, t.detections),
                                   *self._plan(io)))

    def _plan(self, io) -> tuple[pd.DataFrame | None, bytes | None]:
        """The night's plan windows and sky chart, when ``skyrange plan`` made them."""
        windows, charts = io.refs("plan_windows"), io.refs("plan_chart", ext="png")
        return (io.read(windows[0]).to_pandas() if windows else None,
                io.read(charts[0]) if charts else None)

    def _timing_warned(self, io, page: str, detections: pd.DataFrame) -> str:
        """The page with a warning under its title for each station whose clock is too coarse
        for stereo ranging (:mod:`.timing`), also logged (the command line shows it)."""
        warnings = night_timing_warnings(io, detections)
        for w in warnings:
            io.log.warning("%s: %s", io.night, w)
        return with_timing_warnings(page, warnings)

    def _cutout_rows(self, io, det) -> pd.DataFrame:
        """The example detections: ``cutouts`` of them, evenly through the night, whose two
        frames are in the archive."""
        n = self.config.cutouts
        if n <= 0 or det.empty:
            return det.iloc[:0]
        frames = {r["frame"] for r in io.refs("frames")}
        chosen = det.sort_values("pair_id").iloc[np.linspace(0, len(det) - 1, min(n, len(det)))
                                                 .round().astype(int)]
        keep = chosen.left_frame.isin(frames) & chosen.right_frame.isin(frames)
        return chosen[keep.to_numpy()]

    def _cutout(self, io, d) -> str:
        refs = {r["frame"]: r for r in io.refs("frames", frame=d.left_frame)}
        refs.update({r["frame"]: r for r in io.refs("frames", frame=d.right_frame)})
        h = self.config.cutout_px
        crops, pts = [], []
        for frame, x, y in ((d.left_frame, d.x_left, d.y_left),
                            (d.right_frame, d.x_right, d.y_right)):
            image, _ = io.read(refs[frame])
            xi, yi = int(round(x)), int(round(y))
            x0, y0 = max(xi - h, 0), max(yi - h, 0)
            crops.append(np.asarray(image[y0:yi + h, x0:xi + h], float))
            pts.append((x - x0, y - y0))
        label = d.object_id if isinstance(d.object_id, str) else "unidentified"
        return cutout_figure(f"{d.pair_id}: {label}, {d.range_left_km:.0f} km",
                             crops[0], crops[1], pts[0], pts[1])


@dataclass(frozen=True)
class _Tables:
    objects: pd.DataFrame
    frames: pd.DataFrame
    detections: pd.DataFrame
    status: pd.DataFrame
    #: whether the night has predictions (the predict stage ran: element sets were given)
    predicted: bool = True


_CACHE: dict[tuple, _Tables] = {}
_LOCK = threading.Lock()


def _tables(io) -> _Tables:
    """Table 2 and the per-frame table, computed once per process and set of inputs (every
    figure unit and the merge need them)."""
    found = [io.refs(k) for k in ("pairs", "predictions", "detections", "pair_status")]
    refs = [f[0] if f else None for f in found]
    key = tuple((str(r.path), r.path.stat().st_mtime_ns, r.path.stat().st_size)
                if r is not None else None for r in refs)
    tables = _CACHE.get(key)
    if tables is None:
        pairs = io.read_one("pairs").to_pandas()
        predicted = refs[1] is not None
        pred = (io.read(refs[1]) if predicted
                else get_artifact("predictions").schema.empty_table()).to_pandas()
        det = io.read_one("detections").to_pandas()
        status = io.read_one("pair_status").to_pandas()
        frames = frame_table(pred, det, status)
        tables = _Tables(object_table(frames, pred, pairs), frames, det, status, predicted)
        with _LOCK:  # a few nights' worth: nights run side by side in one driver
            while len(_CACHE) >= 4:
                _CACHE.pop(next(iter(_CACHE)))
            _CACHE[key] = tables
    return tables


def _focal_section(io) -> str | None:
    """The focal stage's table and figures as a report section; None if it has not run."""
    refs = io.refs("focal")
    if not refs:
        return None
    figures = [(ref["station"], io.read(ref)) for ref in io.refs("focal_figures")]
    return focal_section(io.read(refs[0]).to_pandas(), figures)


def _calibration(io) -> pd.DataFrame | None:
    refs = io.refs("calibrations_final") or io.refs("calibrations")
    if not refs:
        return None
    cal = io.read(refs[0]).to_pandas()
    return cal if len(cal) and "rms_px" in cal else None

"""The self-contained HTML night report: tables, plots (PNG embedded), failures."""

from __future__ import annotations

import base64
import html
import io

import numpy as np
import pandas as pd

__all__ = ["render_report", "range_plot", "calibration_plot", "cutout_figure", "focal_section",
           "figure", "png_data_uri", "table_html"]


def png_data_uri(fig) -> str:
    """The figure as an embeddable PNG (no software tag: the same figure, the same bytes)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, metadata={"Software": None})
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def figure(**kw):
    """A figure of its own, drawn with Agg, without pyplot: pyplot's figure registry is
    global and not thread-safe, and figures are drawn in threads (nights side by side in one
    process, a multi-threaded dask worker)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def range_plot(name: str, frames: pd.DataFrame) -> str:
    """Range against time: predicted (line) and measured (dots, 1-sigma bars), Figs. 16-18."""
    fig = figure(figsize=(6.0, 3.2))
    ax = fig.subplots()
    vis = frames[frames.in_both].sort_values("t_mid")
    det = frames[frames.detected].sort_values("t_mid")
    t0 = frames.t_mid.min()
    ax.plot((vis.t_mid - t0).dt.total_seconds(), vis.predicted_range_km, "-", color="green",
            label="predicted")
    ax.errorbar((det.t_mid - t0).dt.total_seconds(), det.measured_range_km,
                yerr=det.sigma_range_km, fmt="o", ms=3, color="tab:blue", ecolor="lightblue",
                label="measured")
    ax.set_xlabel(f"seconds after {t0:%Y-%m-%d %H:%M:%S} UTC")
    ax.set_ylabel("range from the left station [km]")
    ax.set_title(name)
    ax.legend(loc="best", fontsize=8)
    # fixed margins for this figure size: tight_layout measures every text, ~40 ms a figure
    fig.subplots_adjust(left=0.14, right=0.97, bottom=0.16, top=0.9)
    return png_data_uri(fig)


def calibration_plot(cal: pd.DataFrame) -> str:
    fig = figure(figsize=(6.0, 3.0))
    ax = fig.subplots()
    for station, g in cal.groupby("station"):
        g = g.sort_values("t_mid")
        ok = g.status == "ok"
        ax.plot(g.t_mid[ok], g.rms_px[ok], ".", label=f"{station} rms")
        if (~ok).any():
            ax.plot(g.t_mid[~ok], np.zeros((~ok).sum()), "x", color="red",
                    label=f"{station} failed")
    ax.set_ylabel("star residual rms [px]")
    ax.legend(loc="best", fontsize=8)
    fig.autofmt_xdate()
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.24, top=0.95)
    return png_data_uri(fig)


def cutout_figure(title: str, left: np.ndarray, right: np.ndarray, pl, pr) -> str:
    fig = figure(figsize=(4.0, 2.2))
    axes = fig.subplots(1, 2)
    for ax, img, pt, side in ((axes[0], left, pl, "left"), (axes[1], right, pr, "right")):
        lo, hi = np.percentile(img, [5, 99.5]) if img.size else (0, 1)
        ax.imshow(img, cmap="gray", vmin=lo, vmax=max(hi, lo + 1), origin="upper")
        ax.plot([pt[0]], [pt[1]], "+", color="red", ms=10)
        ax.set_title(side, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=8)
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.8, wspace=0.06)
    return png_data_uri(fig)


def focal_section(stations: pd.DataFrame, figures: list[tuple[str, bytes]]) -> str:
    """The focal stage's results (paper Sec. 3.2, eq. 1-3): per station the manifest's focal
    length, the star pairs' median, the joint least squares with its 1-sigma, and its figure
    (PNG bytes, by station)."""
    show = stations[["station", "status", "frames", "manifest_px", "pairs_median_px",
                     "pinhole_median_px", "joint_focal_px", "joint_sigma_px", "reason"]]
    parts = ["<h2>Focal length from the calibrated frames (Sec. 3.2, eq. 1-3)</h2>",
             _table(show, "{:.2f}")]
    for station, png in figures:
        src = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
        parts.append(f"<div><img alt='focal {html.escape(station)}' src='{src}'></div>")
    return "\n".join(parts)


def table_html(df: pd.DataFrame, floatfmt: str = "{:.2f}") -> str:
    """A DataFrame as an HTML table (floats with ``floatfmt``, NaN and None empty)."""
    return _table(df, floatfmt)


def _table(df: pd.DataFrame, floatfmt: str = "{:.2f}") -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    body = []
    for row in df.itertuples(index=False):
        cells = []
        for v in row:
            if isinstance(v, float):
                text = "" if not np.isfinite(v) else floatfmt.format(v)
            else:
                text = "" if v is None or v is pd.NaT else str(v)
            cells.append(f"<td>{html.escape(text)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def render_report(night: str, objects: pd.DataFrame, frames: pd.DataFrame,
                  pair_status: pd.DataFrame, plots: list[tuple[str, str]],
                  calibration_png: str | None, cutouts: list[str], n_false: int, *,
                  predicted: bool = True, focal_html: str | None = None) -> str:
    """The whole report as one HTML string (deterministic: same inputs, same bytes).

    ``predicted``: whether the night has predictions. Without them (no element sets) the
    report says so, shows no range comparison, and calls the detections unidentified rather
    than false (there was nothing to identify them with). ``focal_html``: the focal stage's
    section (:func:`focal_section`), after the calibration quality, when it has run.
    """
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>skyrange night "
             f"{html.escape(night)}</title><style>body{{font-family:sans-serif;margin:2em}}"
             "table{border-collapse:collapse;font-size:0.85em}td,th{border:1px solid #bbb;"
             "padding:2px 6px;text-align:right}</style></head><body>",
             f"<h1>Night {html.escape(night)}</h1>"]
    n_pairs = len(pair_status)
    ranged = int((pair_status.status == "ok").sum())
    n_det = int(pair_status.n_detections.sum())
    if predicted:
        parts.append(f"<p>{n_pairs} pairs, {ranged} ranged, {n_det} detections, "
                     f"<b>{n_false} false detections</b> (matching no catalog object).</p>")
        parts.append("<h2>Per object (paper Table 2)</h2>")
        show = objects.copy()
        show["detection_rate"] = 100.0 * show.detection_rate
        show = show.rename(columns={"detection_rate": "detection_rate_%"})
        parts.append(_table(show.drop(columns=["region"])))
        parts.append("<h2>Range against time (Figs. 16-18)</h2>")
        for name, png in plots:
            parts.append(f"<div><img alt='{html.escape(name)}' src='{png}'></div>")
    else:
        parts.append(f"<p>{n_pairs} pairs, {ranged} ranged, {n_det} detections, "
                     "not identified.</p>")
        parts.append("<p class='no-predictions'><b>No predictions for this night</b> (no "
                     "element sets were given, so the predict stage did not run): the "
                     "detections are shown without the range comparison of Table 2 and are "
                     "not identified. Put the night's element sets in tle.txt and run the "
                     "night again to have them.</p>")
        det = frames[frames.detected].sort_values(["t_mid", "pair_id"])
        parts.append("<h2>Detections</h2>")
        parts.append(_table(det[["pair_id", "t_mid", "measured_range_km", "sigma_range_km"]])
                     if len(det) else "<p>None.</p>")
    if cutouts:
        parts.append("<h2>Example detections</h2>")
        parts.extend(f"<img src='{png}'>" for png in cutouts)
    if calibration_png:
        parts.append("<h2>Calibration quality through the night</h2>")
        parts.append(f"<img src='{calibration_png}'>")
    if focal_html:
        parts.append(focal_html)
    parts.append("<h2>What failed, and why</h2>")
    bad = pair_status[pair_status.status != "ok"]
    if bad.empty:
        parts.append("<p>Every pair was ranged.</p>")
    else:
        counts = bad.reason.fillna("(no reason)").value_counts().rename_axis("reason")
        parts.append(_table(counts.reset_index(name="pairs"), "{:.0f}"))
    false = frames[frames.object_id.isna() & frames.detected]
    if predicted and len(false):
        parts.append("<h3>False detections</h3>")
        parts.append(_table(false[["pair_id", "t_mid", "measured_range_km",
                                   "sigma_range_km"]]))
    parts.append("</body></html>\n")
    return "\n".join(parts)

"""Figures of the focal calibration, like the paper's Fig. 3 (PNG, written atomically)."""

from __future__ import annotations

import io
import os
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from schemas import atomic_write

from .joint import StationFocal

matplotlib.use("Agg")  # no screen: figures are only ever written to files

__all__ = ["plot_focal_pairs", "plot_station_focal", "station_focal_png"]


def plot_focal_pairs(values, median: float, path: str | os.PathLike,
                     title: str | None = None) -> Path:
    """Write a PNG of the pair focal lengths and their median, like the paper's Fig. 3.

    Parameters
    ----------
    values : array_like
        Pair focal lengths (px), e.g. :attr:`FocalEstimate.values`.
    median : float
        Value of the horizontal line (px).
    path : str or os.PathLike
        PNG to write (atomically: a reader never sees a partial file).
    title : str, optional
    """
    v = np.asarray(values, dtype=float)
    fig = Figure(figsize=(8.0, 4.5), dpi=100)
    ax = fig.add_subplot()
    ax.plot(np.arange(1, v.size + 1), v, ".", ms=4, color="tab:blue", label="star pairs")
    ax.axhline(median, color="tab:red", lw=1.2, label=f"median {median:,.2f} px")
    ax.set_xlabel("star pair index")
    ax.set_ylabel("focal length f(i, j) [px]")
    ax.set_title(title or "Focal distances computed from all star pairs")
    ax.ticklabel_format(axis="y", useOffset=False, style="plain")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    with atomic_write(path, "wb") as fh:
        fh.write(buf.getvalue())
    return Path(path)


def plot_station_focal(result: StationFocal, path: str | os.PathLike, *,
                       manifest_px: float | None = None, truth_px: float | None = None,
                       title: str | None = None) -> Path:
    """Write :func:`station_focal_png` to ``path`` atomically (a reader never sees a partial
    file)."""
    png = station_focal_png(result, manifest_px=manifest_px, truth_px=truth_px, title=title)
    with atomic_write(path, "wb") as fh:
        fh.write(png)
    return Path(path)


def station_focal_png(result: StationFocal, *, manifest_px: float | None = None,
                      truth_px: float | None = None, title: str | None = None) -> bytes:
    """PNG like the paper's Fig. 3: the pair values of all frames and their median (top), the
    single-frame least-squares values with the joint estimate (bottom); ``manifest_px`` and
    ``truth_px`` (when given and finite) as dotted lines."""
    r = result
    fig = Figure(figsize=(9.0, 7.0), dpi=100)
    top, bottom = fig.subplots(2, 1, gridspec_kw={"height_ratios": (3, 2)})
    v = r.pairs.values
    top.plot(np.arange(1, v.size + 1), v, ".", ms=1.5, color="tab:blue", alpha=0.5,
             label=f"star pairs, eq. 1 ({v.size} pairs, {r.frames} frames)")
    top.axhline(r.pairs.median_px, color="tab:red", lw=1.2,
                label=f"median {r.pairs.median_px:,.2f} px")
    top.axhline(r.pinhole.median_px, color="tab:orange", lw=1.0, ls="--",
                label=f"pinhole pairs median {r.pinhole.median_px:,.2f} px")
    lo, hi = np.percentile(v, [1, 99])
    pad = 0.3 * (hi - lo)
    top.set_ylim(lo - pad, hi + pad)
    top.set_xlabel("star pair index (frames in order)")
    top.set_ylabel("f(i, j) [px]")
    top.set_title(title or f"Focal distances from the star pairs of calibrated frames "
                           f"({r.station})")
    ff, fs = r.joint.frame_focal_px, r.joint.frame_sigma_px
    k = np.arange(1, ff.size + 1)
    bottom.errorbar(k, ff, yerr=fs, fmt="o", ms=3, color="tab:blue", label="single frame LSQ")
    j = r.joint
    bottom.axhspan(j.focal_px - j.sigma_px, j.focal_px + j.sigma_px, color="tab:green",
                   alpha=0.25)
    bottom.axhline(j.focal_px, color="tab:green", lw=1.2,
                   label=f"joint LSQ {j.focal_px:,.2f} +/- {j.sigma_px:.2f} px")
    for value, colour, label in ((manifest_px, "tab:gray", "manifest"),
                                 (truth_px, "black", "truth")):
        if value is not None and np.isfinite(value):
            for ax in (top, bottom):
                ax.axhline(value, color=colour, lw=1.0, ls=":",
                           label=f"{label} {value:,.2f} px" if ax is bottom or
                           label == "truth" else None)
    bottom.set_xlabel("frame")
    bottom.set_ylabel("f [px]")
    for ax in (top, bottom):
        ax.ticklabel_format(axis="y", useOffset=False, style="plain")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()

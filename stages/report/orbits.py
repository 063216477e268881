"""The tracks-and-orbits section of the night report (issue 18, beyond the paper): every track
with its orbit's fit and its comparison with the catalog, the uncorrelated tracks with their
own element sets, the known objects far from theirs, and a residual plot per fitted orbit."""

from __future__ import annotations

import html

import numpy as np
import pandas as pd

from .html import figure, png_data_uri, table_html

__all__ = ["residual_plot", "with_orbits"]

_TRACK_COLUMNS = ["track_id", "object_id", "kind", "region", "n_detections", "t_start",
                  "t_end", "orbit", "n_obs", "rms_weighted", "rms_3d_km", "cat_radial_rms_km",
                  "cat_intrack_rms_km", "cat_crosstrack_rms_km", "flag"]


def residual_plot(track_id: str, object_id: str, residuals: pd.DataFrame) -> str:
    """Orbit minus measurement against time for one track: RA (times cos Dec) and Dec in
    arcsec, range in km, per station; the detections the fit rejected as crosses."""
    fig = figure(figsize=(6.0, 4.6))
    axes = fig.subplots(3, 1, sharex=True)
    t0 = residuals.t_obs.min()
    for station, g in residuals.groupby("station", sort=True):
        t = (g.t_obs - t0).dt.total_seconds().to_numpy()
        used = g.used.to_numpy(bool)
        for ax, col in zip(axes, ("d_ra_arcsec", "d_dec_arcsec", "d_range_km"), strict=True):
            v = g[col].to_numpy(float)
            line = ax.plot(t[used], v[used], ".", ms=4, label=station)[0]
            if (~used).any():
                ax.plot(t[~used], v[~used], "x", color=line.get_color(), ms=5,
                        label=f"{station} rejected")
    for ax, label in zip(axes, ("RA cos Dec [\"]", "Dec [\"]", "range [km]"), strict=True):
        ax.axhline(0.0, color="grey", lw=0.6)
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0].set_title(f"{track_id} ({object_id}): orbit minus measured", fontsize=9)
    axes[0].legend(loc="best", fontsize=7)
    axes[-1].set_xlabel(f"seconds after {t0:%Y-%m-%d %H:%M:%S} UTC", fontsize=8)
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.1, top=0.93, hspace=0.12)
    return png_data_uri(fig)


def _kind(tracks: pd.DataFrame) -> pd.Series:
    return pd.Series(np.where(tracks.correlated.to_numpy(bool), "catalog",
                              np.where(tracks.object_id.isna(), "short", "uncorrelated")),
                     index=tracks.index)


def _track_rows(tracks: pd.DataFrame, orbits: pd.DataFrame | None) -> pd.DataFrame:
    show = tracks.assign(kind=_kind(tracks))
    if orbits is None or orbits.empty:
        show = show.assign(orbit="not fitted (orbits stage not run)")
    else:
        fit = orbits.drop(columns=["object_id", "correlated"]).rename(
            columns={"status": "orbit", "reason": "orbit_reason"})
        show = show.merge(fit, on="track_id", how="left")
        show["orbit"] = show.orbit.fillna("not fitted")
    for col in _TRACK_COLUMNS:
        if col not in show:
            show[col] = None
    for col in ("t_start", "t_end"):  # to the millisecond, UTC as every time of the report
        show[col] = pd.to_datetime(show[col], utc=True).dt.strftime("%Y-%m-%d %H:%M:%S.%f"
                                                                     ).str[:-3]
    return show.sort_values("track_id")[_TRACK_COLUMNS]


def _sets(rows: pd.DataFrame) -> str:
    lines = []
    for r in rows.itertuples(index=False):
        if isinstance(r.tle_line1, str) and isinstance(r.tle_line2, str):
            name = r.object_id if r.correlated else f"UCT {r.object_id}"
            lines += [str(name), r.tle_line1, r.tle_line2]
    return ("<pre>" + html.escape("\n".join(lines)) + "</pre>") if lines else ""


def with_orbits(page: str, tracks: pd.DataFrame | None, orbits: pd.DataFrame | None,
                plots: list[tuple[str, str]]) -> str:
    """``page`` with a "Tracks and orbits" section before its end; unchanged without tracks.
    ``plots``: (track id, residual plot) of each fitted track."""
    if tracks is None:
        return page
    kind = _kind(tracks)
    n_cat, n_uct = int((kind == "catalog").sum()), int((kind == "uncorrelated").sum())
    n_short = int((kind == "short").sum())
    n_fit = 0 if orbits is None else int((orbits.status == "ok").sum())
    parts = ["<h2>Tracks and orbits</h2>",
             f"<p>{len(tracks)} tracks: {n_cat} of catalog objects, <b>{n_uct} uncorrelated"
             f"</b> (numbered from 90000), {n_short} too short to number; {n_fit} orbits "
             "fitted from the detections alone (angles from both stations and the "
             "triangulated ranges; the catalog element sets only compared with).</p>"]
    if len(tracks):
        parts.append(table_html(_track_rows(tracks, orbits)))
    fitted = (orbits[orbits.status == "ok"].sort_values("track_id") if orbits is not None
              else None)
    if fitted is not None and len(fitted):
        uct = fitted[~fitted.correlated.to_numpy(bool)]
        parts.append("<h3>Uncorrelated tracks</h3>")
        parts.append("<p>Objects no element set of the night matches, with the element sets "
                     "fitted to their orbits:</p>" + _sets(uct) if len(uct) else
                     "<p>None: every track is a catalog object.</p>")
        far = fitted[fitted.flag.notna()]
        if len(far):
            parts.append("<h3>Known objects far from their element sets</h3><p>A manoeuvre "
                         "or a wrong element set:</p>")
            parts.append(table_html(far[["track_id", "object_id", "flag", "cat_radial_rms_km",
                                         "cat_intrack_rms_km", "cat_crosstrack_rms_km"]]))
        parts.append("<h3>Element sets fitted to the orbits (SGP4)</h3>" + _sets(fitted))
    if plots:
        parts.append("<h3>Residuals per track</h3>")
        parts.extend(f"<div><img alt='residuals {html.escape(k)}' src='{png}'></div>"
                     for k, png in plots)
    end = page.rindex("</body>")
    return page[:end] + "\n".join(parts) + "\n" + page[end:]

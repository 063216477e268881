"""The plan's sky chart: alt-az from the left station (north up, east left, as the sky is seen
looking up), both stations' elevation limits, the planned fields and the targets' tracks."""

from __future__ import annotations

import io
import math

import numpy as np

from geometry import Station

from .schedule import Schedule
from .tracks import Conditions, Tracks, field_size_rad
from .windows import tangent_basis

__all__ = ["sky_chart_png"]

#: the range at which the right station's elevation limit is drawn in the left's sky (a MEO
#: object's: the two limits differ by the parallax, ~0.1 deg at 20,000 km)
LIMIT_RANGE_KM = 20_000.0


def _altaz(enu_basis, d_itrs):
    """Zenith distance and azimuth (deg, rad) of ITRS directions (..., 3)."""
    e, n, up = np.moveaxis(np.asarray(d_itrs) @ enu_basis.T, -1, 0)
    el = np.degrees(np.arcsin(np.clip(up / np.sqrt(e**2 + n**2 + up**2), -1, 1)))
    return 90.0 - el, np.arctan2(e, n)


def _figure():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 7.6))
    FigureCanvasAgg(fig)
    return fig


def _limits(ax, tracks: Tracks, cond: Conditions, sites) -> None:
    az = np.radians(np.linspace(0, 360, 361))
    ax.plot(az, np.full(az.shape, 90.0), color="black", lw=1.0)
    el = math.radians(cond.min_elevation_deg)
    for k, (site, style) in enumerate(zip(sites, ("-", "--"), strict=False)):
        basis = site.enu_basis
        local = np.stack([np.sin(az) * math.cos(el), np.cos(az) * math.cos(el),
                          np.full(az.shape, math.sin(el))], -1) @ basis
        point = site.itrs_km + LIMIT_RANGE_KM * local
        zd, a = _altaz(sites[0].enu_basis, point - sites[0].itrs_km)
        ax.plot(a, zd, style, color="tab:red" if k == 0 else "tab:orange", lw=1.2,
                label=f"{site.name}: elevation {cond.min_elevation_deg:g} deg")


def _field_outline(tracks: Tracks, centre, k: int, cond: Conditions, basis):
    hw, hh = field_size_rad(tracks.stations[0], 0.0)
    east, north = tangent_basis(np.asarray(centre))
    r = math.radians(cond.roll_deg)
    across = east * math.cos(r) - north * math.sin(r)
    up = north * math.cos(r) + east * math.sin(r)
    s = np.linspace(-1, 1, 9)
    edge = np.concatenate([np.stack([s, -np.ones_like(s)], 1), np.stack([np.ones_like(s), s], 1),
                           np.stack([s[::-1], np.ones_like(s)], 1),
                           np.stack([-np.ones_like(s), s[::-1]], 1)])
    pts = centre + edge[:, :1] * hw * across + edge[:, 1:] * hh * up
    return _altaz(basis, pts @ tracks.to_itrs[k].T)


def sky_chart_png(tracks: Tracks, schedule: Schedule, region_ids: list[str],
                  cond: Conditions, title: str) -> bytes:
    """The chart as PNG bytes (deterministic: no time stamp in the file)."""
    sites = [Station(s.id, s.lat_deg, s.lon_deg, s.height_m) for s in tracks.stations]
    basis = sites[0].enu_basis
    fig = _figure()
    ax = fig.add_subplot(projection="polar")
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(1)  # east to the left: the sky seen from below
    ax.set_rlim(0, 90)
    ax.set_yticks([30, 60, 90], labels=[f"{e}\N{DEGREE SIGN}" for e in (60, 30, 0)])
    ax.set_rlabel_position(22.5)
    ax.set_xticks(np.radians([0, 90, 180, 270]), labels=["N", "E", "S", "W"])
    _limits(ax, tracks, cond, sites)
    caught = sorted({s for v in schedule.visits for s in v.caught})
    d_itrs = np.einsum("tij,stj->sti", tracks.to_itrs, tracks.direction[0])
    for i, s in enumerate(caught):
        zd, a = _altaz(basis, d_itrs[s])
        vis = tracks.good[s]
        ax.plot(np.where(vis, a, np.nan), np.where(vis, zd, np.nan), color=f"C{i % 10}",
                lw=0.5, alpha=0.35, label="observable track" if i == 0 else None)
        for v in schedule.visits:
            if s in v.caught:
                i0, i1 = v.caught[s]
                ax.plot(a[i0:i1 + 1], zd[i0:i1 + 1], color=f"C{i % 10}", lw=3.0)
    ax.plot([], [], color="grey", lw=3.0, label="planned window (colour: object)")
    ax.plot([], [], color="black", lw=0.8, label="field, numbered by visit")
    for n, v in enumerate(schedule.visits, start=1):
        k = (v.i0 + v.i1) // 2
        zd, a = _field_outline(tracks, v.centre, k, cond, basis)
        ax.plot(a, zd, color="black", lw=0.8)
        label = region_ids[n - 1] if len(schedule.visits) <= 12 else str(n)
        ax.annotate(label, (float(np.mean(a)), float(np.mean(zd))), fontsize=6,
                    xytext=(3, 3), textcoords="offset points")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper left", bbox_to_anchor=(-0.08, -0.06), fontsize=7, frameon=False,
              ncol=2)
    fig.subplots_adjust(left=0.08, right=0.92, bottom=0.14, top=0.92)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    return buf.getvalue()

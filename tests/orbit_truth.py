"""Truth-derived tracks for the orbit tests: a real element set (SGP4, TEME) moved to GCRS by
astropy's own frame transforms, seen from the paper's stations with the light time, and
measurements drawn with noise (angles ~1", ranges ~10 km), in the detections' columns.

The truth path shares nothing with algorithms.orbits but astropy: SGP4 for the motion, a
SkyCoord transform for the frames, EarthLocation for the stations.
"""

from __future__ import annotations

from pathlib import Path

import astropy.units as u
import numpy as np
import pandas as pd
import pytest
from astropy.coordinates import GCRS, ITRS, TEME, CartesianDifferential, CartesianRepresentation
from astropy.time import Time
from sgp4.api import Satrec

from geometry import dms_to_deg

TLE_FILE = Path(__file__).resolve().parents[2] / "shared/testdata/tle_2012-10-22_gnss_molniya.txt"
C_KM_S = 299_792.458
#: the paper's stations (Sec. 7): Feleacu (left), Marisel (right)
STATIONS = {
    "feleacu": (float(dms_to_deg(46, 42, 36.50)), float(dms_to_deg(23, 35, 36.74)), 743.0),
    "marisel": (float(dms_to_deg(46, 40, 34.362)), float(dms_to_deg(23, 7, 8.904)), 1130.0),
}


def element_set(satnum: int) -> tuple[str, str]:
    """The two lines of catalog number ``satnum`` in the night's real element sets (the test
    skips where ../shared is absent)."""
    if not TLE_FILE.is_file():
        pytest.skip(f"{TLE_FILE} absent: the night's real element sets live outside the "
                    "repository (CI has them)")
    lines = TLE_FILE.read_text().splitlines()
    for i, line in enumerate(lines):
        if line.startswith("1 ") and int(line[2:7]) == satnum:
            return line, lines[i + 1]
    raise KeyError(satnum)


def truth_gcrs(line1: str, line2: str, times: Time) -> np.ndarray:
    """(n, 6) GCRS states (km, km/s) of an element set at ``times`` (SGP4, astropy TEME)."""
    sat = Satrec.twoline2rv(line1, line2)
    t = times.utc.reshape(-1)
    e, r, v = sat.sgp4_array(t.jd1, t.jd2)
    assert not np.any(e)
    rep = CartesianRepresentation(r.T * u.km, differentials=CartesianDifferential(v.T * u.km / u.s))
    g = TEME(rep, obstime=t).transform_to(GCRS(obstime=t))
    return np.hstack([g.cartesian.xyz.to_value(u.km).T,
                      g.velocity.d_xyz.to_value(u.km / u.s).T])


def station_gcrs(name: str, times: Time) -> np.ndarray:
    from astropy.coordinates import EarthLocation
    lat, lon, h = STATIONS[name]
    loc = EarthLocation.from_geodetic(lon * u.deg, lat * u.deg, h * u.m)
    return loc.get_gcrs_posvel(times)[0].xyz.to_value(u.km).T


def retarded(line1, line2, times: Time, station: str):
    """Truth GCRS state at the emission time of the light reaching ``station`` at ``times``,
    and the station's GCRS position there."""
    st = station_gcrs(station, times)
    tau = np.zeros(len(times))
    for _ in range(3):
        x = truth_gcrs(line1, line2, times - tau * u.s)
        tau = np.linalg.norm(x[:, :3] - st, axis=1) / C_KM_S
    return x, st, tau


def simulated_track(satnum: int, start: str, minutes: float, cadence_s: float = 8.0, *,
                    sigma_arcsec: float = 1.0, sigma_range_km: float = 10.0, seed: int = 0,
                    outliers: int = 0) -> pd.DataFrame:
    """One detection per cadence step: the plan's detection columns, noisy, plus the truth.

    ``t_obs`` the reception time; ``x/y/z_ecef_km`` the triangulated position (the left ray's
    measured direction at the measured range, in ITRS at t_obs - tau as DESIGN has it);
    ``truth_*`` GCRS at the left station's emission time. ``outliers`` detections (column
    ``outlier``) get a 30" error on the left RA.
    """
    rng = np.random.default_rng(seed)
    line1, line2 = element_set(satnum)
    times = Time(start, scale="utc") + np.arange(0.0, minutes * 60.0 + 1e-9, cadence_s) * u.s
    out = {"t_obs": times.datetime64, "object_id": str(satnum)}
    for side, station in (("left", "feleacu"), ("right", "marisel")):
        x, st, tau = retarded(line1, line2, times, station)
        d = x[:, :3] - st
        rho = np.linalg.norm(d, axis=1)
        u_true = d / rho[:, None]
        noisy = u_true + rng.normal(0.0, sigma_arcsec * np.pi / 648000.0, u_true.shape)
        noisy -= np.sum(noisy * u_true, 1, keepdims=True) * u_true  # tangent noise only
        noisy = u_true + noisy
        noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
        ra = np.degrees(np.arctan2(noisy[:, 1], noisy[:, 0])) % 360.0
        dec = np.degrees(np.arcsin(noisy[:, 2]))
        rng_km = rho + rng.normal(0.0, sigma_range_km, len(rho))
        out.update({f"ra_{side}_deg": ra, f"dec_{side}_deg": dec,
                    f"range_{side}_km": rng_km,
                    f"sigma_{side}_arcsec": np.full(len(rho), sigma_arcsec)})
        if side == "left":
            out.update({f"truth_{k}": x[:, i] for i, k in enumerate("xyz")})
            out.update({f"truth_v{k}": x[:, 3 + i] for i, k in enumerate("xyz")})
            tri = st + noisy * rng_km[:, None]
            t_em = times - tau * u.s
            itrs = GCRS(CartesianRepresentation(tri.T * u.km), obstime=t_em).transform_to(
                ITRS(obstime=t_em)).cartesian.xyz.to_value(u.km)
            out.update({"x_ecef_km": itrs[0], "y_ecef_km": itrs[1], "z_ecef_km": itrs[2]})
    n = len(times)
    out["sigma_along_arcsec"] = np.full(n, sigma_arcsec)
    out["sigma_range_km"] = np.full(n, sigma_range_km)
    out["outlier"] = np.zeros(n, bool)
    frame = pd.DataFrame(out)
    frame["t_obs"] = pd.to_datetime(frame["t_obs"]).dt.tz_localize("UTC")
    if outliers:
        bad = rng.choice(n, outliers, replace=False)
        frame.loc[bad, "outlier"] = True
        frame.loc[bad, "ra_left_deg"] += 30.0 / 3600.0 / np.cos(
            np.radians(frame.loc[bad, "dec_left_deg"]))
    return frame

"""Helpers of the star-matching tests: reference stars from a simulated night's catalog, and
comparison of calibrations with the simulator's truth.

Until the catalog stage writes ``reference_stars``, the tests make them by a box query of the
night's ``star_catalog`` around each region (mag 9-12, proper motions applied to the night).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from geometry import Camera, rotation_angle_between
from schemas import Archive, read_table, write_table

R_COLS = [f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]


def reference_stars(archive: Archive, night: str, region: str, *, margin_px: float = 450.0,
                    mag_min: float = 9.0, mag_max: float = 12.0,
                    epoch_jyear: float = 2012.81) -> pd.DataFrame:
    """Box query (half-size: the field's half-diagonal + ``margin_px``) of the catalog."""
    man = archive.manifest(night)
    reg = man.region(region)
    cam = man.stations[0].camera
    cat = read_table("star_catalog", archive.path("star_catalog", night=night)).to_pandas()
    dt = epoch_jyear - cat.epoch_jyear.to_numpy()
    cosd = np.cos(np.radians(cat.dec_deg.to_numpy()))
    dec = cat.dec_deg.to_numpy() + cat.pm_dec_mas_yr.to_numpy() * dt / 3.6e6
    ra = (cat.ra_deg.to_numpy() + cat.pm_ra_cosdec_mas_yr.to_numpy() * dt / 3.6e6 / cosd) % 360
    half = np.degrees((0.5 * np.hypot(cam.width_px, cam.height_px) + margin_px) / cam.focal_px)
    dra = ((ra - reg.ra_deg + 180.0) % 360.0 - 180.0) * np.cos(np.radians(reg.dec_deg))
    sel = ((np.abs(dra) <= half) & (np.abs(dec - reg.dec_deg) <= half)
           & (cat.mag.to_numpy() >= mag_min) & (cat.mag.to_numpy() <= mag_max))
    return pd.DataFrame({"star_id": cat.star_id.to_numpy()[sel], "ra_deg": ra[sel],
                         "dec_deg": dec[sel], "mag": cat.mag.to_numpy()[sel],
                         "catalog": cat.catalog.to_numpy()[sel],
                         "epoch_jyear": np.full(int(sel.sum()), epoch_jyear)})


def write_reference_stars(archive: Archive, night: str, **kw) -> None:
    for reg in archive.manifest(night).regions:
        write_table("reference_stars", reference_stars(archive, night, reg.id, **kw),
                    archive.path("reference_stars", night=night, region=reg.id))


def compare_with_truth(archive: Archive, night: str, cal: pd.DataFrame) -> pd.DataFrame:
    """Per calibrated frame: rotation angle to the true R, boresight error (arcsec), the
    largest pixel discrepancy over the image (true rays through the calibrated camera)."""
    truth = read_table("truth_frames", archive.path("truth_frames", night=night)).to_pandas()
    man = archive.manifest(night)
    t = truth.set_index("frame_id")
    rows = []
    for _, row in cal[cal.status == "ok"].iterrows():
        tr = t.loc[row.frame_id]
        cam = man.station(row.station).camera
        R = row[R_COLS].to_numpy(float).reshape(3, 3)
        Rt = tr[R_COLS].to_numpy(float).reshape(3, 3)
        ang = np.degrees(rotation_angle_between(R, Rt)) * 3600
        bore = np.degrees(np.arctan2(np.linalg.norm(np.cross(R[2], Rt[2])), R[2] @ Rt[2])) * 3600
        W, H = cam.width_px, cam.height_px
        ct = Camera(Rt, tr.focal_px, W, H)
        ce = Camera(R, row.focal_px, W, H, row.xc_px, row.yc_px)
        gx, gy = (a.ravel() for a in np.meshgrid(np.linspace(0, W - 1, 5),
                                                 np.linspace(0, H - 1, 5)))
        ex, ey, _ = ce.project(ct.unproject(gx, gy))
        rows.append({"frame_id": row.frame_id, "angle_arcsec": ang, "boresight_arcsec": bore,
                     "max_px": float(np.max(np.hypot(ex - gx, ey - gy)))})
    return pd.DataFrame(rows, columns=["frame_id", "angle_arcsec", "boresight_arcsec",
                                       "max_px"])


def stars_in_view(archive: Archive, night: str, region_margin_px: float = 4.0) -> pd.Series:
    """Per frame: reference stars (mag 9-12) inside the image through the TRUE camera."""
    from astropy.time import Time

    from geometry import star_unit_vectors_itrs

    man = archive.manifest(night)
    truth = read_table("truth_frames", archive.path("truth_frames", night=night)).to_pandas()
    out = {}
    refs = {r.id: reference_stars(archive, night, r.id) for r in man.regions}
    for _, tr in truth.iterrows():
        st = man.station(tr.station)
        ref = refs[tr.region]
        import astropy.units as u
        from astropy.coordinates import EarthLocation
        loc = EarthLocation.from_geodetic(st.lon_deg * u.deg, st.lat_deg * u.deg,
                                          st.height_m * u.m)
        uv = star_unit_vectors_itrs(ref.ra_deg.to_numpy(), ref.dec_deg.to_numpy(),
                                    Time(tr.t_mid), location=loc)
        cam = Camera(tr[R_COLS].to_numpy(float).reshape(3, 3), tr.focal_px,
                     st.camera.width_px, st.camera.height_px)
        x, y, front = cam.project(uv)
        out[tr.frame_id] = int(np.count_nonzero(front & cam.in_image(x, y, region_margin_px)))
    return pd.Series(out)

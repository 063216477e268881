"""What the simulated camera sees (:class:`SimSky`): the night's stars and satellites through
the mount's pointing, rendered; :func:`load_sky` makes it from a night in the archive."""

from __future__ import annotations

import math

import numpy as np
from astropy.time import Time

from schemas import Archive, read_table

__all__ = ["SimSky", "load_sky"]


class SimSky:
    """What a camera at a station sees: catalog stars and satellites, rendered."""

    def __init__(self, station, width: int, height: int, focal_px: float, *, stars=None,
                 tles=(), roll_deg: float = 0.0, psf_sigma_px: float = 1.1,
                 flux_mag12_dnu: float = 1500.0, background_dnu: float = 5.0,
                 sat_dnu: float = 35.0, seed: int = 0):
        from geometry import Station

        self.station = station if isinstance(station, Station) else Station(
            station.id, station.lat_deg, station.lon_deg, station.height_m)
        self.width, self.height, self.focal = width, height, focal_px
        self.stars, self.tles = stars, list(tles)
        self.roll, self.sigma = roll_deg, psf_sigma_px
        self.flux12, self.background, self.sat_dnu = flux_mag12_dnu, background_dnu, sat_dnu
        self.seed = seed

    def render(self, t_open: float, t_close: float, ra_deg: float, dec_deg: float,
               frame_no: int) -> np.ndarray:
        from astropy import units as u

        from geometry import (
            Camera,
            apparent_direction_itrs,
            propagate_itrs,
            rotation_from_radec,
            star_unit_vectors_itrs,
        )
        from geometry.camera import star_tracking_rotation
        from pipelines.simulate.render import FrameScene, render_frame

        t0 = Time(t_open, format="unix", scale="utc")
        exptime = t_close - t_open
        tm = t0 + exptime / 2 * u.s
        R = rotation_from_radec(ra_deg, dec_deg, self.roll, tm, location=self.station.location)
        cam = Camera(R, self.focal, self.width, self.height)
        star_xy, star_flux = np.zeros((0, 2)), np.zeros(0)
        if self.stars is not None and len(self.stars):
            s = self.stars
            radius = math.degrees(math.hypot(self.width, self.height) / self.focal)
            dra = ((s.ra_deg.to_numpy() - ra_deg + 180) % 360 - 180) * math.cos(
                math.radians(dec_deg))
            near = np.hypot(dra, s.dec_deg.to_numpy() - dec_deg) < radius
            s = s[near]
            if len(s):
                u_st = star_unit_vectors_itrs(
                    s.ra_deg.to_numpy(), s.dec_deg.to_numpy(), tm,
                    pm_ra_cosdec_mas_yr=s.pm_ra_cosdec_mas_yr.to_numpy(),
                    pm_dec_mas_yr=s.pm_dec_mas_yr.to_numpy(), ref_epoch=2000.0,
                    location=self.station.location)
                sx, sy, front = cam.project(u_st)
                keep = front & cam.in_image(sx, sy, margin=-20)
                star_xy = np.stack([sx[keep], sy[keep]], axis=-1)
                star_flux = self.flux12 * 10 ** (-0.4 * (s.mag.to_numpy()[keep] - 12.0))
        sat_xy, sat_flux = [], []
        if self.tles and exptime > 0:
            k = 96  # samples along a streak: dense enough to look continuous
            frac = (np.arange(k) + 0.5) / k
            times = t0 + frac * exptime * u.s
            prop = propagate_itrs(self.tles, times)
            for oi in range(len(self.tles)):
                pos, vel = prop.position_km[oi], prop.velocity_km_s[oi]
                if not np.all(np.isfinite(pos)):
                    continue
                d = apparent_direction_itrs(pos, vel, self.station.itrs_km)
                rk = star_tracking_rotation(R, (frac - 0.5) * exptime)
                ck = np.einsum("kij,kj->ki", rk, d)
                if np.any(ck[:, 2] <= 0):
                    continue
                x = cam.xc + self.focal * ck[:, 0] / ck[:, 2]
                y = cam.yc + self.focal * ck[:, 1] / ck[:, 2]
                if not np.any(cam.in_image(x, y, margin=-30)):
                    continue
                length = float(np.hypot(x[-1] - x[0], y[-1] - y[0]))
                sat_xy.append(np.stack([x, y], axis=-1))
                sat_flux.append(self.sat_dnu * np.sqrt(2 * np.pi) * self.sigma
                                * (length + np.sqrt(2 * np.pi) * self.sigma))
        scene = FrameScene(width=self.width, height=self.height, psf_sigma_px=self.sigma,
                           star_xy=star_xy, star_flux=star_flux, sat_xy=sat_xy,
                           sat_flux=sat_flux, background_dnu=self.background, hot_pixels=None,
                           cosmic_rays=0.0)
        return render_frame(scene, np.random.default_rng([self.seed, frame_no]))



def load_sky(archive: Archive, night: str, station, *, roll_deg: float = 0.0,
             seed: int = 0) -> SimSky:
    """The sky of a night in the archive (its star catalog and element sets) for a station."""
    from geometry import read_tles

    manifest = archive.manifest(night)
    stars = None
    if manifest.catalog_file:
        path = archive.path("star_catalog", night=night)
        if path.exists():
            stars = read_table("star_catalog", path).to_pandas()
    tles = []
    if manifest.tle_file:
        path = archive.path("tle", night=night)
        if path.exists():
            tles = read_tles(path, strict=False)
    cam = station.camera
    return SimSky(station, cam.width_px, cam.height_px, cam.focal_px, stars=stars, tles=tles,
                  roll_deg=roll_deg, seed=seed)

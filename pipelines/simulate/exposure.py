"""One simulated exposure of one station: its camera (pointing offset, roll, star-tracking
mount), the stars and satellite streaks in it, the scene to render, the frame's header, and
its ground truth.

A satellite is seen where it was one light-time earlier, in the Earth frame of reception, with
the station's diurnal aberration; the camera of a star-tracking mount turns with the sky,
``R(t) = R(t_mid) Rz(omega (t - t_mid))``, so a streak is the track's projection through it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from astropy import units as u
from astropy.time import Time

from geometry import (
    Camera,
    Station,
    apparent_direction_itrs,
    propagate_itrs,
    rotation_from_radec,
    star_tracking_rotation,
    star_unit_vectors_itrs,
)
from schemas import Archive, FrameHeader

from .plan import SEED_CLOUD, SEED_FRAME, NightPlan
from .render import FrameScene
from .scenario import StationSim

__all__ = ["SimulatedFrame", "simulate_exposure"]

_FWHM_TO_SIGMA = 1.0 / (2.0 * np.sqrt(2.0 * np.log(2.0)))


@dataclass
class SimulatedFrame:
    """What one exposure gives: the render job (path, scene, seed keys, header), its row of
    truth_frames and of its station's capture_log."""

    job: tuple
    truth: dict
    capture: dict


def _shift_rotation(dx_px: float, dy_px: float, focal_px: float) -> np.ndarray:
    """Camera-frame rotation that moves the image content by (dx, dy) px at the centre."""
    target = np.array([dx_px / focal_px, dy_px / focal_px, 1.0])
    target /= np.linalg.norm(target)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, target)
    s = np.linalg.norm(axis)
    if s < 1e-15:
        return np.eye(3)
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    c = float(z @ target)
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def _flicker(night: NightPlan, satnum: int, seq: int) -> float:
    if not night.flicker[satnum]:
        return 1.0
    phase = 2 * np.pi * seq / night.sc.flicker_period_frames + night.flicker_phase[satnum]
    return 6.0 * ((1 + np.cos(phase)) / 2) ** 3


def _camera(plan: NightPlan, fr: dict, region_first: dict[str, Time]
            ) -> tuple[np.ndarray, Camera]:
    """The frame's camera rotation (ITRS to camera, at mid-exposure) and camera: the region's
    centre at the station's roll, moved by the pointing offset."""
    si, seq, region = fr["si"], fr["seq"], fr["region"]
    sc = plan.sc
    ssim: StationSim = sc.stations[si]
    f_px = plan.focal[si]
    ra_c, dec_c = plan.region_centre[region]
    r_base = rotation_from_radec(ra_c, dec_c, plan.roll[si, region], fr["t_mid"],
                                 mirrored=ssim.mirrored, location=plan.stations[si].location)
    dt_region = (fr["start"] - region_first[region]).to_value(u.s)
    dxy = plan.offset(si, region, seq, dt_region)
    R = _shift_rotation(dxy[0], dxy[1], f_px) @ r_base
    return R, Camera(R, f_px, sc.width_px, sc.height_px)


def _stars(plan: NightPlan, fr: dict, cam: Camera, station: Station
           ) -> tuple[np.ndarray, np.ndarray]:
    """(xy [px], flux [DN]) of the region's stars in (or near) the frame, at mid-exposure."""
    sc = plan.sc
    stars = plan.region_stars[fr["region"]]
    u_st = star_unit_vectors_itrs(
        stars.ra_deg.to_numpy(), stars.dec_deg.to_numpy(), fr["t_mid"],
        pm_ra_cosdec_mas_yr=stars.pm_ra_cosdec_mas_yr.to_numpy(),
        pm_dec_mas_yr=stars.pm_dec_mas_yr.to_numpy(), ref_epoch=2000.0,
        location=station.location)
    sx, sy, front = cam.project(u_st)
    keep = front & cam.in_image(sx, sy, margin=-30)
    star_xy = np.stack([sx[keep], sy[keep]], axis=-1)
    star_flux = sc.flux_mag12_dnu * 10 ** (-0.4 * (stars.mag.to_numpy()[keep] - 12.0))
    return star_xy, star_flux


def _streaks(plan: NightPlan, fi: int, fr: dict, coarse, R: np.ndarray, cam: Camera,
             station: Station, sigma: float, cloud: bool, truth_obj: dict
             ) -> tuple[list, list]:
    """(xy tracks, fluxes) of the satellites crossing the frame; each one's truth (ends,
    centre, visibility, brightness) goes to ``truth_obj[seq, satnum][si]``."""
    sc = plan.sc
    si, seq = fr["si"], fr["seq"]
    f_px = plan.focal[si]
    sat_xy, sat_flux = [], []
    for oi, tle in enumerate(plan.tles):
        pos = coarse.position_km[oi, 3 * fi:3 * fi + 3]
        vel = coarse.velocity_km_s[oi, 3 * fi:3 * fi + 3]
        if not np.all(np.isfinite(pos)):
            continue
        d3 = apparent_direction_itrs(pos, vel, station.itrs_km)
        dts = np.array([-0.5, 0.0, 0.5]) * sc.exptime_s
        rs = star_tracking_rotation(R, dts)
        c3 = np.einsum("kij,kj->ki", rs, d3)
        if np.any(c3[:, 2] <= 0):
            continue
        x3 = cam.xc + f_px * c3[:, 0] / c3[:, 2]
        y3 = cam.yc + f_px * c3[:, 1] / c3[:, 2]
        if not np.any(cam.in_image(x3, y3, margin=-60)):
            continue
        length = float(np.hypot(x3[2] - x3[0], y3[2] - y3[0]))
        k = max(8, int(np.ceil(length * sc.streak_substeps_per_px)))
        frac = (np.arange(k) + 0.5) / k
        tk = fr["start_actual"] + frac * sc.exptime_s * u.s
        fine = propagate_itrs([tle], tk)
        dk = apparent_direction_itrs(fine.position_km[0], fine.velocity_km_s[0],
                                     station.itrs_km)
        rk = star_tracking_rotation(R, (frac - 0.5) * sc.exptime_s)
        ck = np.einsum("kij,kj->ki", rk, dk)
        xy = np.stack([cam.xc + f_px * ck[:, 0] / ck[:, 2],
                       cam.yc + f_px * ck[:, 1] / ck[:, 2]], axis=-1)
        b = plan.brightness[tle.satnum] * _flicker(plan, tle.satnum, seq)
        flux = b * np.sqrt(2 * np.pi) * sigma * (length + np.sqrt(2 * np.pi) * sigma)
        sat_xy.append(xy)
        sat_flux.append(flux)
        key = (seq, tle.satnum)
        visible = bool(cam.in_image(x3[1], y3[1]) and b > 0 and not cloud)
        truth_obj.setdefault(key, {})[si] = {
            "x0": x3[0], "y0": y3[0], "x1": x3[2], "y1": y3[2], "xc": x3[1], "yc": y3[1],
            "visible": visible, "brightness": b}
    return sat_xy, sat_flux


def _scene(plan: NightPlan, si: int, sigma: float, cloud: bool, stars, streaks) -> FrameScene:
    """What the renderer draws: stars, streaks, the sky and the station camera's defects."""
    sc = plan.sc
    cp = plan.camera_props[si]
    (star_xy, star_flux), (sat_xy, sat_flux) = stars, streaks
    return FrameScene(
        width=sc.width_px, height=sc.height_px, psf_sigma_px=sigma, star_xy=star_xy,
        star_flux=star_flux, sat_xy=sat_xy, sat_flux=sat_flux,
        background_dnu=sc.background_dnu, gradient_dnu=sc.gradient_dnu,
        gradient_angle_rad=cp["gradient_angle"], spike_angle_rad=cp["spike"],
        elongation_angle_rad=cp["elong"], spikes=sc.spikes,
        saturation_dnu=sc.saturation_dnu, read_noise_dnu=sc.read_noise_dnu,
        gain_dnu_per_e=sc.gain_dnu_per_e, hot_pixels=cp["hot"],
        cosmic_rays=sc.cosmic_rays_per_frame, jpeg_quality=sc.jpeg_quality,
        transparency=0.03 if cloud else 1.0, sky_factor=2.5 if cloud else 1.0)


def _time_source(ssim: StationSim) -> tuple[str, float]:
    """A station whose clock is off is not GPS-timed: its frames say so (camera clock,
    uncertain by at least the offset), as a real camera clock's would."""
    return (("CAMERA", max(0.001, abs(ssim.clock_offset_s)))
            if ssim.clock_offset_s else ("SIM", 0.001))


def simulate_exposure(archive: Archive, night_id: str, plan: NightPlan, seed: int, fi: int,
                      fr: dict, coarse, region_first: dict[str, Time],
                      truth_obj: dict) -> SimulatedFrame:
    """Frame ``fi`` of the night (``fr``: station index, sequence number, region, times, id);
    ``coarse``: every object's state at the start, middle and end of every frame."""
    sc = plan.sc
    si, seq, region = fr["si"], fr["seq"], fr["region"]
    ssim: StationSim = sc.stations[si]
    R, cam = _camera(plan, fr, region_first)
    stars = _stars(plan, fr, cam, plan.stations[si])
    cloud = bool(plan.rng(SEED_CLOUD, si, seq).random() < sc.cloud_fraction)
    rng_f = plan.rng(SEED_FRAME, si, seq, 7)
    sigma = sc.seeing_fwhm_px * _FWHM_TO_SIGMA * float(
        np.clip(1 + rng_f.normal(0, sc.seeing_jitter), 0.7, 1.4))
    streaks = _streaks(plan, fi, fr, coarse, R, cam, plan.stations[si], sigma, cloud, truth_obj)
    scene = _scene(plan, si, sigma, cloud, stars, streaks)
    tsrc, tunc = _time_source(ssim)
    ra_c, dec_c = plan.region_centre[region]
    f_px = plan.focal[si]
    header = FrameHeader(
        station=ssim.id, frame_id=fr["frame_id"],
        date_obs=Time(fr["start"].utc.isot, scale="utc", precision=6),
        exptime_s=sc.exptime_s, lat_deg=ssim.lat_deg, lon_deg=ssim.lon_deg,
        height_m=ssim.height_m, ra_deg=ra_c, dec_deg=dec_c, focal_px=f_px,
        time_source=tsrc, time_unc_s=tunc, instrume=ssim.instrume,
        telescop=ssim.telescop, region=region)
    path = archive.path("raw_frame", night=night_id, station=ssim.id, frame=fr["frame_id"])
    truth = {
        "frame_id": fr["frame_id"], "station": ssim.id, "region": region,
        "t_mid": fr["t_mid"].utc.datetime64,
        **{f"r{i + 1}{j + 1}": R[i, j] for i in range(3) for j in range(3)},
        "focal_px": f_px, "xc_px": cam.xc, "yc_px": cam.yc, "mirrored": ssim.mirrored,
        "clock_offset_s": ssim.clock_offset_s, "cloud": cloud}
    capture = {
        "seq": seq, "station": ssim.id, "frame_id": fr["frame_id"], "event": "captured",
        "trigger_time": fr["start"].utc.datetime64, "date_obs": fr["start"].utc.datetime64,
        "exptime_s": sc.exptime_s, "time_source": tsrc, "time_unc_s": tunc,
        "gps_fix": True, "detail": None}
    return SimulatedFrame((path, scene, (seed, SEED_FRAME, si, seq), header), truth, capture)

"""Plan, render and write a simulated stereo night, with its ground truth.

The geometry is the rigorous one the pipeline assumes (DESIGN.md conventions): stars are
apparent places (astropy ICRS -> topocentric ITRS, aberration included) at mid-exposure; the
camera of a star-tracking mount is fixed on the sky, so in ITRS it turns with the Earth during
the exposure, ``R(t) = R(t_mid) Rz(omega (t - t_mid))``; a satellite is seen where it was one
light-time earlier, in the Earth frame of reception, with the station's diurnal aberration.
"""

from __future__ import annotations

import logging
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from astropy import units as u
from astropy.time import Time

from geometry import (
    Camera,
    Station,
    apparent_direction_itrs,
    itrs_to_radec_deg,
    orbit_class,
    propagate_itrs,
    radec_to_unit,
    read_tles,
    rotation_from_radec,
    star_tracking_rotation,
    star_unit_vectors_itrs,
    unit_to_radec,
)
from geometry.orbits import C_KM_S, Tle
from schemas import (
    Archive,
    CameraSpec,
    FrameHeader,
    NightManifest,
    RegionSpec,
    ScheduleEntry,
    StationSpec,
    atomic_write,
    make_pair_id,
    write_manifest,
    write_raw_frame,
    write_table,
)

from .elements import element_set_through, tle_text
from .render import FrameScene, render_frame
from .scenario import PassSpec, Scenario, StationSim
from .starfield import star_field

__all__ = ["SimulationResult", "simulate_night"]

log = logging.getLogger("skyrange.simulate")

_FWHM_TO_SIGMA = 1.0 / (2.0 * np.sqrt(2.0 * np.log(2.0)))
# Seed streams: one integer per purpose, so each draw is independent of the others' order.
_S_OBJECTS, _S_STARS, _S_POINTING, _S_CAMERA, _S_FRAME, _S_CLOUD = range(1, 7)


@dataclass
class SimulationResult:
    night: str
    root: Path
    frames: int
    pairs: int
    objects: int
    seconds: float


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


def _mean_radec(ra_deg, dec_deg) -> tuple[float, float]:
    vec = radec_to_unit(np.radians(ra_deg), np.radians(dec_deg)).reshape(-1, 3).mean(axis=0)
    ra, dec = unit_to_radec(vec / np.linalg.norm(vec))
    return float(np.degrees(ra) % 360.0), float(np.degrees(dec))


class _Night:
    """The planned night: objects, regions, schedule, stars and pointing."""

    def __init__(self, scenario: Scenario, seed: int, tle_path: Path | None):
        self.sc = scenario
        self.seed = seed
        self.stations = [Station(s.id, s.lat_deg, s.lon_deg, s.height_m)
                         for s in scenario.stations]
        self.left = next(i for i, s in enumerate(scenario.stations) if s.side == "left")
        self.focal = [s.focal_px * scenario.focal_scale for s in scenario.stations]
        self.passes = list(scenario.passes)
        self._objects(tle_path)
        self._regions()
        self._schedule()
        self._stars()
        self._pointing()

    def rng(self, *keys: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, *keys])

    # -- objects ------------------------------------------------------------------------------
    def _mid(self, p: PassSpec) -> Time:
        t0, t1 = Time(p.start_utc, scale="utc"), Time(p.end_utc, scale="utc")
        return t0 + (t1 - t0) / 2

    def _objects(self, tle_path: Path | None) -> None:
        left = self.stations[self.left]
        self.pass_tles: list[Tle] = []
        self.pass_centres: list[tuple[float, float]] = []
        if tle_path is not None:
            everything = read_tles(tle_path, strict=False)
            by_name = {t.name.strip().upper(): t for t in everything}
            for p in self.passes:
                tle = by_name.get(p.catalog_name.upper())
                if tle is None:
                    raise KeyError(f"{tle_path}: no element set named {p.catalog_name!r} "
                                   f"(for pass {p.name})")
                tm = self._mid(p)
                st = propagate_itrs([tle], tm)
                d = apparent_direction_itrs(st.position_km[0, 0], st.velocity_km_s[0, 0],
                                            left.itrs_km)
                ra, dec = itrs_to_radec_deg(d, tm, location=left.location)
                self.pass_tles.append(tle)
                self.pass_centres.append((float(ra), float(dec)))
            self.tles = everything
        else:
            rng = self.rng(_S_OBJECTS)
            for i, p in enumerate(self.passes):
                tm = self._mid(p)
                u_dir = star_unit_vectors_itrs(p.mid_ra_deg, p.mid_dec_deg, tm,
                                               location=left.location)
                point = left.itrs_km + p.range_km * u_dir
                self.pass_tles.append(element_set_through(
                    point, tm, p.orbit_class, satnum=90001 + i, name=p.name.upper(), rng=rng))
                self.pass_centres.append((p.mid_ra_deg, p.mid_dec_deg))
            self.tles = list(self.pass_tles)
        self.brightness = {t.satnum: 30.0 for t in self.tles}
        self.flicker = {t.satnum: False for t in self.tles}
        self.orbit_class = {t.satnum: _class_of(t) for t in self.tles}
        self.display = {t.satnum: t.name.strip() for t in self.tles}
        for p, t in zip(self.passes, self.pass_tles, strict=True):
            self.brightness[t.satnum] = p.brightness_dnu
            self.flicker[t.satnum] = p.flicker
            self.orbit_class[t.satnum] = p.orbit_class
        self.flicker_phase = {t.satnum: self.rng(_S_OBJECTS, t.satnum).random() * 2 * np.pi
                              for t in self.tles}

    # -- regions and schedule -------------------------------------------------------------------
    def _regions(self) -> None:
        self.region_centre: dict[str, tuple[float, float]] = {}
        for region in self.sc.regions:
            pts = [c for p, c in zip(self.passes, self.pass_centres, strict=True)
                   if p.region == region]
            self.region_centre[region] = _mean_radec([c[0] for c in pts], [c[1] for c in pts])
        f = min(self.focal)
        self.fov_deg = (np.degrees(self.sc.width_px / f), np.degrees(self.sc.height_px / f))

    def _schedule(self) -> None:
        sc = self.sc
        windows = []
        for region in sc.regions:
            spans = sorted((Time(p.start_utc, scale="utc") - sc.margin_s * u.s,
                            Time(p.end_utc, scale="utc") + sc.margin_s * u.s)
                           for p in self.passes if p.region == region)
            merged = [list(spans[0])]
            for a, b in spans[1:]:
                if (a - merged[-1][1]).to_value(u.s) <= sc.cadence_s:
                    merged[-1][1] = max(merged[-1][1], b)
                else:
                    merged.append([a, b])
            windows += [(region, a, b) for a, b in merged]
        windows.sort(key=lambda w: w[1].jd)
        self.windows = windows
        self.starts: list[tuple[str, Time]] = []
        for region, a, b in windows:
            n = int(np.floor(((b - a).to_value(u.s) - sc.exptime_s) / sc.cadence_s)) + 1
            self.starts += [(region, a + k * sc.cadence_s * u.s) for k in range(max(n, 0))]
        if sc.max_pairs is not None:
            self.starts = self.starts[:sc.max_pairs]
        counts: dict[str, int] = {}
        self.region_index = []
        for region, _ in self.starts:
            self.region_index.append(counts.get(region, 0))
            counts[region] = counts.get(region, 0) + 1
        self._slips: dict[tuple[int, str], np.ndarray] = {}

    # -- stars --------------------------------------------------------------------------------
    def _stars(self) -> None:
        sc = self.sc
        f = min(self.focal)
        half_diag = np.degrees(np.hypot(sc.width_px, sc.height_px) / 2 / f)
        margin = np.degrees((sc.offset_px_max + 4 * sc.jump_px + 60) / f)
        self.star_radius_deg = half_diag + margin + 0.05
        frames = []
        for i, region in enumerate(sc.regions):
            ra, dec = self.region_centre[region]
            frames.append(star_field(
                self.rng(_S_STARS, i), ra, dec, self.star_radius_deg,
                mag_min=sc.brightest_mag, mag_max=sc.image_mag_limit,
                density_mag12_per_deg2=sc.density_mag12_per_deg2, slope=sc.density_slope,
                first_id=(i + 1) * 1_000_000))
        self.region_stars = dict(zip(sc.regions, frames, strict=True))

    # -- pointing -----------------------------------------------------------------------------
    def _pointing(self) -> None:
        sc = self.sc
        self.roll: dict[tuple[int, str], float] = {}
        self.offset0: dict[tuple[int, str], np.ndarray] = {}
        self.drift: dict[tuple[int, str], np.ndarray] = {}
        for si, _ in enumerate(sc.stations):
            rng = self.rng(_S_POINTING, si)
            base = sc.roll_deg[si] if si < len(sc.roll_deg) else None
            base = rng.uniform(0, 360) if base is None else base
            for region in sc.regions:
                self.roll[si, region] = (base + rng.normal(0, 1.0)) % 360.0
                r = sc.offset_px_max * np.sqrt(rng.random())
                a = rng.random() * 2 * np.pi
                self.offset0[si, region] = r * np.array([np.cos(a), np.sin(a)])
                b = rng.random() * 2 * np.pi
                self.drift[si, region] = (sc.drift_px_per_min * rng.random() / 60.0
                                          * np.array([np.cos(b), np.sin(b)]))
        self.camera_props = []
        for si, _ in enumerate(sc.stations):
            rng = self.rng(_S_CAMERA, si)
            n = sc.hot_pixels
            hot = (rng.integers(0, sc.height_px, n), rng.integers(0, sc.width_px, n),
                   rng.uniform(40, 255, n))
            self.camera_props.append({"hot": hot, "spike": rng.uniform(0, np.pi / 2),
                                      "elong": rng.uniform(0, np.pi),
                                      "gradient_angle": rng.uniform(0, 2 * np.pi)})

    def offset(self, si: int, region: str, seq: int, t_from_region_start_s: float) -> np.ndarray:
        """Pointing offset (px) of a frame: initial offset, drift, mount slips, jitter.

        A slip (probability ``jump_probability`` per frame) moves the pointing for good: the
        offset carries the sum of all slips so far in the region's sequence of frames.
        """
        sc = self.sc
        key = (si, region)
        if key not in self._slips:
            n = sum(1 for r, _ in self.starts if r == region)
            rng = self.rng(_S_POINTING, si, 1000 + sc.regions.index(region))
            happens = rng.random(n) < sc.jump_probability
            steps = rng.normal(0, sc.jump_px / 2, (n, 2)) * happens[:, None]
            self._slips[key] = np.cumsum(steps, axis=0)
        k = self.region_index[seq]
        jitter = self.rng(_S_FRAME, si, seq).normal(0, sc.jitter_px, 2)
        return (self.offset0[key] + self.drift[key] * t_from_region_start_s
                + self._slips[key][k] + jitter)


def _class_of(tle: Tle) -> str:
    """The truth's class of an object no pass names: geometry's, in the simulator's words."""
    cls = orbit_class(tle)
    return "HEO-MOLNIYA" if cls == "HEO" else cls


def _flicker(night: _Night, satnum: int, seq: int) -> float:
    if not night.flicker[satnum]:
        return 1.0
    phase = 2 * np.pi * seq / night.sc.flicker_period_frames + night.flicker_phase[satnum]
    return 6.0 * ((1 + np.cos(phase)) / 2) ** 3


def _render_and_write(job: tuple) -> None:
    path, scene, seed_keys, header = job
    image = render_frame(scene, np.random.default_rng(list(seed_keys)))
    write_raw_frame(path, image, header)


def simulate_night(archive: Archive, scenario: Scenario, *, seed: int = 0,
                   tle_path: str | os.PathLike | None = None, night: str | None = None,
                   workers: int | None = None) -> SimulationResult:
    """Write a simulated night into ``archive`` (raw frames, manifest, TLEs, stars, truth).

    The same scenario, seed and element sets give byte-identical files.
    """
    t_start = time.time()
    sc = scenario
    night_id = night or sc.night
    plan = _Night(sc, seed, Path(tle_path) if tle_path else None)
    archive.night_dir(night_id).mkdir(parents=True, exist_ok=True)
    nst = len(sc.stations)
    left_i = plan.left
    right_i = next(i for i, s in enumerate(sc.stations) if s.side == "right")
    region_first = {}
    for region, t0 in plan.starts:
        region_first.setdefault(region, t0)

    # Satellites at start, middle and end of every exposure, for every station.
    frames: list[dict] = []
    for seq, (region, t0) in enumerate(plan.starts):
        for si, st in enumerate(sc.stations):
            t_act = t0 + st.clock_offset_s * u.s
            frames.append({"si": si, "seq": seq, "region": region, "start": t0,
                           "start_actual": t_act,
                           "t_mid": t_act + sc.exptime_s / 2 * u.s,
                           "frame_id": f"{st.id}-{seq:05d}"})
    times3 = Time([f["start_actual"] + k * sc.exptime_s / 2 * u.s
                   for f in frames for k in range(3)])
    coarse = propagate_itrs(plan.tles, times3)

    truth_frames, jobs, truth_obj = [], [], {}
    cap_rows = {si: [] for si in range(nst)}
    for fi, fr in enumerate(frames):
        si, seq, region = fr["si"], fr["seq"], fr["region"]
        ssim: StationSim = sc.stations[si]
        station = plan.stations[si]
        f_px = plan.focal[si]
        ra_c, dec_c = plan.region_centre[region]
        r_base = rotation_from_radec(ra_c, dec_c, plan.roll[si, region], fr["t_mid"],
                                     mirrored=ssim.mirrored, location=station.location)
        dt_region = (fr["start"] - region_first[region]).to_value(u.s)
        dxy = plan.offset(si, region, seq, dt_region)
        R = _shift_rotation(dxy[0], dxy[1], f_px) @ r_base
        cam = Camera(R, f_px, sc.width_px, sc.height_px)

        stars = plan.region_stars[region]
        u_st = star_unit_vectors_itrs(
            stars.ra_deg.to_numpy(), stars.dec_deg.to_numpy(), fr["t_mid"],
            pm_ra_cosdec_mas_yr=stars.pm_ra_cosdec_mas_yr.to_numpy(),
            pm_dec_mas_yr=stars.pm_dec_mas_yr.to_numpy(), ref_epoch=2000.0,
            location=station.location)
        sx, sy, front = cam.project(u_st)
        keep = front & cam.in_image(sx, sy, margin=-30)
        star_xy = np.stack([sx[keep], sy[keep]], axis=-1)
        star_flux = sc.flux_mag12_dnu * 10 ** (-0.4 * (stars.mag.to_numpy()[keep] - 12.0))

        cloud = bool(plan.rng(_S_CLOUD, si, seq).random() < sc.cloud_fraction)
        rng_f = plan.rng(_S_FRAME, si, seq, 7)
        sigma = sc.seeing_fwhm_px * _FWHM_TO_SIGMA * float(
            np.clip(1 + rng_f.normal(0, sc.seeing_jitter), 0.7, 1.4))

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

        cp = plan.camera_props[si]
        scene = FrameScene(
            width=sc.width_px, height=sc.height_px, psf_sigma_px=sigma, star_xy=star_xy,
            star_flux=star_flux, sat_xy=sat_xy, sat_flux=sat_flux,
            background_dnu=sc.background_dnu, gradient_dnu=sc.gradient_dnu,
            gradient_angle_rad=cp["gradient_angle"], spike_angle_rad=cp["spike"],
            elongation_angle_rad=cp["elong"], spikes=sc.spikes,
            saturation_dnu=sc.saturation_dnu, read_noise_dnu=sc.read_noise_dnu,
            gain_dnu_per_e=sc.gain_dnu_per_e, hot_pixels=cp["hot"],
            cosmic_rays=sc.cosmic_rays_per_frame, jpeg_quality=sc.jpeg_quality,
            transparency=0.03 if cloud else 1.0, sky_factor=2.5 if cloud else 1.0)
        # a station whose clock is off is not GPS-timed: its frames say so (camera clock,
        # uncertain by at least the offset), as a real camera clock's would
        tsrc, tunc = (("CAMERA", max(0.001, abs(ssim.clock_offset_s)))
                      if ssim.clock_offset_s else ("SIM", 0.001))
        header = FrameHeader(
            station=ssim.id, frame_id=fr["frame_id"],
            date_obs=Time(fr["start"].utc.isot, scale="utc", precision=6),
            exptime_s=sc.exptime_s, lat_deg=ssim.lat_deg, lon_deg=ssim.lon_deg,
            height_m=ssim.height_m, ra_deg=ra_c, dec_deg=dec_c, focal_px=f_px,
            time_source=tsrc, time_unc_s=tunc, instrume=ssim.instrume,
            telescop=ssim.telescop, region=region)
        path = archive.path("raw_frame", night=night_id, station=ssim.id, frame=fr["frame_id"])
        jobs.append((path, scene, (seed, _S_FRAME, si, seq), header))
        truth_frames.append({
            "frame_id": fr["frame_id"], "station": ssim.id, "region": region,
            "t_mid": fr["t_mid"].utc.datetime64,
            **{f"r{i + 1}{j + 1}": R[i, j] for i in range(3) for j in range(3)},
            "focal_px": f_px, "xc_px": cam.xc, "yc_px": cam.yc, "mirrored": ssim.mirrored,
            "clock_offset_s": ssim.clock_offset_s, "cloud": cloud})
        cap_rows[si].append({
            "seq": seq, "station": ssim.id, "frame_id": fr["frame_id"], "event": "captured",
            "trigger_time": fr["start"].utc.datetime64, "date_obs": fr["start"].utc.datetime64,
            "exptime_s": sc.exptime_s, "time_source": tsrc, "time_unc_s": tunc,
            "gps_fix": True, "detail": None})

    _write_frames(jobs, workers)
    objects = _truth_objects(plan, frames, truth_obj, left_i, right_i)
    _write_tables(archive, night_id, sc, plan, truth_frames, objects, cap_rows)
    n_pairs = len(plan.starts)
    log.info("simulated %s: %d frames, %d pairs in %.1f s", night_id, len(frames), n_pairs,
             time.time() - t_start)
    return SimulationResult(night_id, archive.night_dir(night_id), len(frames), n_pairs,
                            len(plan.tles), time.time() - t_start)


def _write_frames(jobs: list[tuple], workers: int | None) -> None:
    workers = workers or min(os.cpu_count() or 1, 8)
    if workers <= 1 or len(jobs) < 4:
        for job in jobs:
            _render_and_write(job)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for _ in pool.map(_render_and_write, jobs, chunksize=4):
            pass


def _truth_objects(plan: _Night, frames: list[dict], truth_obj: dict, left_i: int,
                   right_i: int) -> pd.DataFrame:
    by_key = {(f["seq"], f["si"]): f for f in frames}
    left_st, right_st = plan.stations[left_i], plan.stations[right_i]
    sats = {t.satnum: t for t in plan.tles}
    rows = []
    nan = float("nan")
    for (seq, satnum), per_station in sorted(truth_obj.items()):
        lf, rf = by_key[seq, left_i], by_key[seq, right_i]
        tm = lf["t_mid"]
        st = propagate_itrs([sats[satnum]], tm)
        pos = st.position_km[0, 0]
        lt = np.linalg.norm(pos - left_st.itrs_km) / C_KM_S
        pos_lt = propagate_itrs([sats[satnum]], tm - lt * u.s).position_km[0, 0]
        L = per_station.get(left_i, {})
        Rt = per_station.get(right_i, {})
        rows.append({
            "pair_id": make_pair_id(lf["frame_id"], rf["frame_id"]),
            "object_id": str(satnum), "name": plan.display[satnum],
            "orbit_class": plan.orbit_class[satnum], "t_mid": tm.utc.datetime64,
            "x_ecef_km": pos[0], "y_ecef_km": pos[1], "z_ecef_km": pos[2],
            "x_ecef_lt_km": pos_lt[0], "y_ecef_lt_km": pos_lt[1], "z_ecef_lt_km": pos_lt[2],
            "range_left_km": float(np.linalg.norm(pos - left_st.itrs_km)),
            "range_right_km": float(np.linalg.norm(pos - right_st.itrs_km)),
            **{f"left_{k}": L.get(k, nan) for k in ("x0", "y0", "x1", "y1", "xc", "yc")},
            **{f"right_{k}": Rt.get(k, nan) for k in ("x0", "y0", "x1", "y1", "xc", "yc")},
            "visible_left": bool(L.get("visible", False)),
            "visible_right": bool(Rt.get("visible", False)),
            "brightness_dnu": float(max(L.get("brightness", 0.0), Rt.get("brightness", 0.0))),
        })
    columns = ["pair_id", "object_id", "name", "orbit_class", "t_mid", "x_ecef_km",
               "y_ecef_km", "z_ecef_km", "x_ecef_lt_km", "y_ecef_lt_km", "z_ecef_lt_km",
               "range_left_km", "range_right_km", "left_x0", "left_y0", "left_x1", "left_y1",
               "right_x0", "right_y0", "right_x1", "right_y1", "left_xc", "left_yc",
               "right_xc", "right_yc", "visible_left", "visible_right", "brightness_dnu"]
    return pd.DataFrame(rows, columns=columns)


def _write_tables(archive: Archive, night: str, sc: Scenario, plan: _Night,
                  truth_frames: list[dict], objects: pd.DataFrame, cap_rows: dict) -> None:
    stations = tuple(
        StationSpec(s.id, s.lat_deg, s.lon_deg, s.height_m, s.side, CameraSpec(
            instrume=s.instrume, telescop=s.telescop, width_px=sc.width_px,
            height_px=sc.height_px, focal_px=plan.focal[i], mirrored=s.mirrored,
            focal_calibrated=True))
        for i, s in enumerate(sc.stations))
    regions = tuple(RegionSpec(r, *plan.region_centre[r], width_deg=float(plan.fov_deg[0]),
                               height_deg=float(plan.fov_deg[1])) for r in sc.regions)
    used = {r for r, _ in plan.starts}
    schedule = tuple(ScheduleEntry(r, a.utc.isot[:19], b.utc.isot[:19], sc.exptime_s,
                                   sc.cadence_s) for r, a, b in plan.windows if r in used)
    manifest = NightManifest(
        night=night, stations=stations, regions=regions, schedule=schedule,
        tle_file="tle.txt", catalog_file="stars.parquet",
        description=f"simulated: scenario {sc.name}: {sc.description}")
    write_manifest(archive.path("night_manifest", night=night), manifest)
    tle_path = archive.path("tle", night=night)
    with atomic_write(tle_path, "w") as fh:
        fh.write(tle_text(plan.tles))
    catalog = pd.concat(plan.region_stars.values(), ignore_index=True)
    catalog = catalog[catalog.mag <= sc.catalog_mag_limit].sort_values("star_id")
    write_table("star_catalog", catalog, archive.path("star_catalog", night=night))
    write_table("truth_frames", pd.DataFrame(truth_frames),
                archive.path("truth_frames", night=night))
    write_table("truth_objects", objects, archive.path("truth_objects", night=night))
    for si, rows in cap_rows.items():
        write_table("capture_log", pd.DataFrame(rows),
                    archive.path("capture_log", night=night, station=sc.stations[si].id))

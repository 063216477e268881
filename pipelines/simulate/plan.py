"""The plan of a simulated night: objects (element sets), regions, the schedule, the star
fields and each station's pointing and camera (hot pixels, spikes), all drawn from seeded
streams so that the same scenario and seed give the same night."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from astropy import units as u
from astropy.time import Time

from geometry import (
    Station,
    apparent_direction_itrs,
    itrs_to_radec_deg,
    orbit_class,
    propagate_itrs,
    radec_to_unit,
    read_tles,
    star_unit_vectors_itrs,
    unit_to_radec,
)
from geometry.orbits import Tle

from .elements import element_set_through
from .scenario import PassSpec, Scenario
from .starfield import star_field

__all__ = ["NightPlan", "SEED_OBJECTS", "SEED_STARS", "SEED_POINTING", "SEED_CAMERA",
           "SEED_FRAME", "SEED_CLOUD"]

# Seed streams: one integer per purpose, so each draw is independent of the others' order.
SEED_OBJECTS, SEED_STARS, SEED_POINTING, SEED_CAMERA, SEED_FRAME, SEED_CLOUD = range(1, 7)


def _mean_radec(ra_deg, dec_deg) -> tuple[float, float]:
    vec = radec_to_unit(np.radians(ra_deg), np.radians(dec_deg)).reshape(-1, 3).mean(axis=0)
    ra, dec = unit_to_radec(vec / np.linalg.norm(vec))
    return float(np.degrees(ra) % 360.0), float(np.degrees(dec))


class NightPlan:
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
            rng = self.rng(SEED_OBJECTS)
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
        self.flicker_phase = {t.satnum: self.rng(SEED_OBJECTS, t.satnum).random() * 2 * np.pi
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
        windows = self._span_windows() if sc.span_utc is not None else self._pass_windows()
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

    def _span_windows(self) -> list[tuple[str, Time, Time]]:
        """Frames every cadence from ``span_utc[0]`` to ``[1]``, each in the region of the pass
        nearest in time (inside a pass window: that pass's region; the first such pass where
        windows overlap); consecutive frames of one region make one window."""
        sc = self.sc
        a, b = (Time(t, scale="utc") for t in sc.span_utc)
        n = int(np.floor(((b - a).to_value(u.s) - sc.exptime_s) / sc.cadence_s)) + 1
        t0 = np.array([(Time(p.start_utc, scale="utc") - a).to_value(u.s) for p in self.passes])
        t1 = np.array([(Time(p.end_utc, scale="utc") - a).to_value(u.s) for p in self.passes])
        windows: list[list] = []
        # a window ends 1 ms after its last frame's exposure, so that frame counts in it
        for k in range(max(n, 0)):
            t = k * sc.cadence_s + sc.exptime_s / 2
            region = self.passes[int(np.argmin(np.maximum(t0 - t, 0) + np.maximum(t - t1, 0)))
                                 ].region
            start = a + k * sc.cadence_s * u.s
            if windows and windows[-1][0] == region:
                windows[-1][2] = start + (sc.exptime_s + 1e-3) * u.s
            else:
                windows.append([region, start, start + (sc.exptime_s + 1e-3) * u.s])
        return [tuple(w) for w in windows]

    def _pass_windows(self) -> list[tuple[str, Time, Time]]:
        """Each region's pass windows widened by the margin, overlapping ones merged."""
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
        return windows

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
                self.rng(SEED_STARS, i), ra, dec, self.star_radius_deg,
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
            rng = self.rng(SEED_POINTING, si)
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
            rng = self.rng(SEED_CAMERA, si)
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
            rng = self.rng(SEED_POINTING, si, 1000 + sc.regions.index(region))
            happens = rng.random(n) < sc.jump_probability
            steps = rng.normal(0, sc.jump_px / 2, (n, 2)) * happens[:, None]
            self._slips[key] = np.cumsum(steps, axis=0)
        k = self.region_index[seq]
        jitter = self.rng(SEED_FRAME, si, seq).normal(0, sc.jitter_px, 2)
        return (self.offset0[key] + self.drift[key] * t_from_region_start_s
                + self._slips[key][k] + jitter)


def _class_of(tle: Tle) -> str:
    """The truth's class of an object no pass names: geometry's, in the simulator's words."""
    cls = orbit_class(tle)
    return "HEO-MOLNIYA" if cls == "HEO" else cls

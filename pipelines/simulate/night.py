"""Plan, render and write a simulated stereo night, with its ground truth.

The geometry is the rigorous one the pipeline assumes (DESIGN.md conventions): stars are
apparent places (astropy ICRS -> topocentric ITRS, aberration included) at mid-exposure; the
camera of a star-tracking mount is fixed on the sky, so in ITRS it turns with the Earth during
the exposure, ``R(t) = R(t_mid) Rz(omega (t - t_mid))``; a satellite is seen where it was one
light-time earlier, in the Earth frame of reception, with the station's diurnal aberration.

The plan (objects, regions, schedule, stars, pointing) is :mod:`.plan`'s; one exposure's camera,
stars, streaks and truth are :mod:`.exposure`'s; this module writes the night.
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

from geometry import propagate_itrs
from geometry.orbits import C_KM_S
from schemas import (
    Archive,
    CameraSpec,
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

from .elements import tle_text
from .exposure import simulate_exposure
from .plan import NightPlan
from .render import render_frame
from .scenario import Scenario

__all__ = ["SimulationResult", "simulate_night", "write_frames"]

log = logging.getLogger("skyrange.simulate")


@dataclass
class SimulationResult:
    night: str
    root: Path
    frames: int
    pairs: int
    objects: int
    seconds: float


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
    plan = NightPlan(sc, seed, Path(tle_path) if tle_path else None)
    archive.night_dir(night_id).mkdir(parents=True, exist_ok=True)
    nst = len(sc.stations)
    left_i = plan.left
    right_i = next(i for i, s in enumerate(sc.stations) if s.side == "right")
    region_first = {}
    for region, t0 in plan.starts:
        region_first.setdefault(region, t0)
    frames = _frames(plan)
    # Satellites at start, middle and end of every exposure, for every station.
    times3 = Time([f["start_actual"] + k * sc.exptime_s / 2 * u.s
                   for f in frames for k in range(3)])
    coarse = propagate_itrs(plan.tles, times3)

    truth_frames, jobs, truth_obj = [], [], {}
    cap_rows = {si: [] for si in range(nst)}
    for fi, fr in enumerate(frames):
        out = simulate_exposure(archive, night_id, plan, seed, fi, fr, coarse, region_first,
                                truth_obj)
        jobs.append(out.job)
        truth_frames.append(out.truth)
        cap_rows[fr["si"]].append(out.capture)

    write_frames(jobs, workers)
    objects = _truth_objects(plan, frames, truth_obj, left_i, right_i)
    _write_tables(archive, night_id, sc, plan, truth_frames, objects, cap_rows)
    n_pairs = len(plan.starts)
    log.info("simulated %s: %d frames, %d pairs in %.1f s", night_id, len(frames), n_pairs,
             time.time() - t_start)
    return SimulationResult(night_id, archive.night_dir(night_id), len(frames), n_pairs,
                            len(plan.tles), time.time() - t_start)


def _frames(plan: NightPlan) -> list[dict]:
    """Every frame of the night, by start time then station: its station index, sequence
    number, region, start (by the schedule, and by the station's clock), mid-exposure, id."""
    sc = plan.sc
    frames: list[dict] = []
    for seq, (region, t0) in enumerate(plan.starts):
        for si, st in enumerate(sc.stations):
            t_act = t0 + st.clock_offset_s * u.s
            frames.append({"si": si, "seq": seq, "region": region, "start": t0,
                           "start_actual": t_act,
                           "t_mid": t_act + sc.exptime_s / 2 * u.s,
                           "frame_id": f"{st.id}-{seq:05d}"})
    return frames


def write_frames(jobs: list[tuple], workers: int | None) -> None:
    """Render and write the frames, in ``workers`` processes (default: the cores, up to 8)."""
    workers = workers or min(os.cpu_count() or 1, 8)
    if workers <= 1 or len(jobs) < 4:
        for job in jobs:
            _render_and_write(job)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for _ in pool.map(_render_and_write, jobs, chunksize=4):
            pass


def _truth_objects(plan: NightPlan, frames: list[dict], truth_obj: dict, left_i: int,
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


def _write_tables(archive: Archive, night: str, sc: Scenario, plan: NightPlan,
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

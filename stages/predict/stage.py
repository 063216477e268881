"""The ``predict`` stage (see the package docstring)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from astropy.time import Time

from geometry import (
    Camera,
    Station,
    apparent_direction_itrs,
    orbit_class,
    parse_tles,
    propagate_teme,
    teme_to_itrs_matrices,
)
from geometry.orbits import C_KM_S, EARTH_ROTATION_RAD_S, Tle
from schemas import get_artifact

from ..base import Connection, Stage, param, register_stage

__all__ = ["PredictConfig", "PredictStage", "orbit_class", "predict_pairs", "PairCameras"]


@dataclass(frozen=True)
class PredictConfig:
    margin_px: float = param(150.0, "predictions are kept for objects within this distance "
                                    "outside either frame [px]")
    block_pairs: int = param(24, "pairs per propagation block (the prefilter's time step)")


@dataclass
class PairCameras:
    """What a pair needs for predictions: its time and both cameras (or None)."""

    pair_id: str
    t_mid: pd.Timestamp
    cam_left: Camera | None
    cam_right: Camera | None
    pointing_left: str
    pointing_right: str


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def predict_pairs(tles: list[Tle], pairs: list[PairCameras], o_l, o_r, *,
                  margin_px: float = 150.0, block_pairs: int = 24) -> pd.DataFrame:
    """Rows of the ``predictions`` artifact for ``pairs`` (see the package docstring)."""
    cols = get_artifact("predictions").schema.names
    if not tles or not pairs:
        return pd.DataFrame(columns=cols)
    o_l, o_r = np.asarray(o_l, float), np.asarray(o_r, float)
    names = np.array([t.name.strip() or str(t.satnum) for t in tles], dtype=object)
    ids = np.array([str(t.satnum) for t in tles], dtype=object)
    classes = np.array([orbit_class(t) for t in tles], dtype=object)
    sats = [t.satrec() for t in tles]
    order = sorted(range(len(pairs)), key=lambda k: pairs[k].t_mid)
    block_pairs = max(block_pairs, 1)
    blocks = [[pairs[k] for k in order[b0:b0 + block_pairs]]
              for b0 in range(0, len(order), block_pairs)]
    # every time of the night (pairs, then block middles): one TEME -> ITRS evaluation
    ns = np.array([p.t_mid.value for b in blocks for p in b], dtype=np.int64)
    mids, k = [], 0
    for b in blocks:
        mids.append(ns[k] + (ns[k + len(b) - 1] - ns[k]) // 2)
        k += len(b)
    all_ns = np.concatenate([ns, np.array(mids, dtype=np.int64)])
    all_times = Time(all_ns.astype("datetime64[ns]"), scale="utc")
    t_pairs = all_times[:len(ns)]
    t_mid_blocks = all_times[len(ns):]
    M, Mdot = teme_to_itrs_matrices(all_times, with_rate=True)

    def itrs(sel, tsel):
        """ITRS states (n_sat, n_time, 3) of satellites ``sel`` at the times ``tsel``."""
        teme = propagate_teme(sel, all_times[tsel])
        m, md = M[tsel], Mdot[tsel]
        r = np.einsum("tij,stj->sti", m, teme.position_km)
        v = (np.einsum("tij,stj->sti", m, teme.velocity_km_s)
             + np.einsum("tij,stj->sti", md, teme.position_km))
        return r, v

    out = []
    first = 0
    for bi, block in enumerate(blocks):
        tsel = np.arange(first, first + len(block))
        first += len(block)
        cams = [(p, c) for p in block for c in (p.cam_left, p.cam_right) if c is not None]
        if not cams:
            continue
        times = t_pairs[tsel]
        t_c = t_mid_blocks[bi]
        half_span = float(max(abs((times - t_c).sec))) + 1.0
        r_c, v_c = itrs(sats, np.array([len(t_pairs) + bi]))
        X, V = r_c[:, 0], v_c[:, 0]
        L = X - o_l
        rng = np.linalg.norm(L, axis=-1)
        speed = np.linalg.norm(V, axis=-1)
        near = rng - speed * half_span
        with np.errstate(divide="ignore", invalid="ignore"):
            omega = np.where(near > 100.0, 1.5 * speed / near, np.inf) + EARTH_ROTATION_RAD_S
        u = _unit(L)
        keep = np.zeros(len(sats), bool)
        for _, cam in cams:
            radius = np.hypot(cam.width, cam.height) / 2.0 + margin_px + 50.0
            radius_rad = radius / cam.focal_px
            ang = np.arccos(np.clip(u @ cam.boresight, -1.0, 1.0))
            keep |= np.isfinite(rng) & (ang <= radius_rad + omega * half_span)
        idx = np.flatnonzero(keep)
        if not len(idx):
            continue
        fine_r, fine_v = itrs([sats[k] for k in idx], tsel)
        for ti, p in enumerate(block):
            Xk = fine_r[:, ti]
            Vk = fine_v[:, ti]
            good = np.isfinite(Xk[:, 0])
            if not good.any():
                continue
            Xk, Vk, kk = Xk[good], Vk[good], idx[good]
            lt = np.linalg.norm(Xk - o_l, axis=-1) / C_KM_S
            X_lt = Xk - Vk * lt[:, None]
            pix = {}
            for side, cam, o in (("left", p.cam_left, o_l), ("right", p.cam_right, o_r)):
                if cam is None:
                    nan = np.full(len(kk), np.nan)
                    pix[side] = (nan, nan, np.zeros(len(kk), bool), np.zeros(len(kk), bool))
                    continue
                d = apparent_direction_itrs(Xk, Vk, o)
                x, y, _ = cam.project(d)
                pix[side] = (x, y, cam.in_image(x, y), cam.in_image(x, y, margin=-margin_px))
            near_any = pix["left"][3] | pix["right"][3]
            if not near_any.any():
                continue
            s = near_any
            n = int(s.sum())
            out.append({
                "pair_id": np.full(n, p.pair_id, dtype=object),
                "t_mid": np.full(n, p.t_mid.value, dtype=np.int64), "object_id": ids[kk[s]],
                "name": names[kk[s]], "orbit_class": classes[kk[s]],
                "x_ecef_km": Xk[s, 0], "y_ecef_km": Xk[s, 1], "z_ecef_km": Xk[s, 2],
                "x_ecef_lt_km": X_lt[s, 0], "y_ecef_lt_km": X_lt[s, 1],
                "z_ecef_lt_km": X_lt[s, 2],
                "range_left_km": np.linalg.norm(Xk[s] - o_l, axis=-1),
                "range_right_km": np.linalg.norm(Xk[s] - o_r, axis=-1),
                "range_left_lt_km": np.linalg.norm(X_lt[s] - o_l, axis=-1),
                "x_left_px": pix["left"][0][s], "y_left_px": pix["left"][1][s],
                "x_right_px": pix["right"][0][s], "y_right_px": pix["right"][1][s],
                "in_left": pix["left"][2][s], "in_right": pix["right"][2][s],
                "pointing_left": np.full(n, p.pointing_left, dtype=object),
                "pointing_right": np.full(n, p.pointing_right, dtype=object)})
    if not out:
        return pd.DataFrame(columns=cols)
    # one table from the pairs' columns (a DataFrame per pair cost 4 ms each)
    table = pd.DataFrame({c: np.concatenate([o[c] for o in out]) for c in out[0]})
    table["t_mid"] = pd.to_datetime(table["t_mid"], unit="ns", utc=True)
    return table[cols]


def _camera(row, width, height) -> Camera:
    R = np.array([[row[f"r{i}{j}"] for j in (1, 2, 3)] for i in (1, 2, 3)], float)
    return Camera(R, float(row["focal_px"]), width, height, float(row["xc_px"]),
                  float(row["yc_px"]))


@register_stage
class PredictStage(Stage):
    """SGP4 predictions for every pair: ECEF, ranges, pixels in both calibrated frames."""

    name = "predict"
    version = "2"
    needs_stereo = True
    inputs = {
        "manifest": Connection("night_manifest", "stations, image sizes", prerequisite=True),
        "tle": Connection(
            "tle", "the night's element sets", prerequisite=True,
            missing="no element sets ({path} not found): without predictions, detections are "
                    "not identified and the report has no range comparison (Table 2); to "
                    "have them, put the night's two-line element sets there (a new night "
                    "takes them at ingest: `skyrange ingest FOLDER --night {night} --tle "
                    "FILE`)"),
        "pairs": Connection("pairs", "the stereo pairs and their mid-exposure"),
        "calibrations": Connection("calibrations", "R, f per frame (pixels, in-field flags)",
                                   optional=True),
        "calibrations_final": Connection("calibrations_final", "calibrations after the retry "
                                         "of pairs with too many candidates (rematch stage): "
                                         "used instead of calibrations when present",
                                         optional=True),
    }
    outputs = {"predictions": Connection("predictions", "per pair and object near a field")}
    Config = PredictConfig

    def run_night(self, io) -> None:
        manifest = io.manifest
        errors: list = []
        tles = parse_tles(io.read_one("tle"), source=manifest.tle_file or "tle.txt",
                          strict=False, errors=errors)
        for err in errors:
            io.warn(f"skipped element set: {err}")
        pairs = io.read_one("pairs").to_pandas()
        pairs = pairs[pairs.status == "paired"].sort_values("pair_id")
        refs = io.refs("calibrations_final") or io.refs("calibrations")
        cals = io.read(refs[0]).to_pandas() if refs else None
        st_l, st_r = manifest.left, manifest.right
        o_l = Station(st_l.id, st_l.lat_deg, st_l.lon_deg, st_l.height_m).itrs_km
        o_r = Station(st_r.id, st_r.lat_deg, st_r.lon_deg, st_r.height_m).itrs_km
        ok, rows = {}, {}
        if cals is not None:
            good = cals[cals.status == "ok"].sort_values("t_mid")
            ok = {sid: g for sid, g in good.groupby("station")}
            # first row of each (station, frame): a look-up per pair, not a scan of the night
            rows = {(sid, fid): r for sid, g in ok.items()
                    for fid, r in g.drop_duplicates("frame_id").set_index("frame_id",
                                                                         drop=False).iterrows()}

        def camera(frame, station, region, t):
            if cals is None:
                return None, "none"
            g = ok.get(station.id)
            if g is None or g.empty:
                return None, "none"
            w, h = station.camera.width_px, station.camera.height_px
            mine = rows.get((station.id, frame))
            if mine is not None:
                return _camera(mine, w, h), "calibrated"
            same = g[g.region == region] if region is not None else g
            if same.empty:
                return None, "none"
            k = int(np.argmin(np.abs((same.t_mid - t).dt.total_seconds().to_numpy())))
            return _camera(same.iloc[k], w, h), "neighbour"

        items = []
        for p in pairs.itertuples(index=False):
            cl, sl = camera(p.left_frame, st_l, p.region, p.t_mid)
            cr, sr = camera(p.right_frame, st_r, p.region, p.t_mid)
            items.append(PairCameras(p.pair_id, p.t_mid, cl, cr, sl, sr))
        table = predict_pairs(tles, items, o_l, o_r, margin_px=self.config.margin_px,
                              block_pairs=self.config.block_pairs)
        if table.empty and (problem := self._why_empty(tles, items, manifest.tle_file)):
            io.warn(problem)
        io.write("predictions", table)

    def _why_empty(self, tles: list[Tle], items: list[PairCameras],
                   tle_file: str | None) -> str | None:
        """Why a night gave no prediction, in words that say what to check (None when it
        has no stereo pair: the pair stage says why)."""
        if not items:
            return None
        source = tle_file or "tle.txt"
        placed = [p for p in items if p.cam_left is not None or p.cam_right is not None]
        if not tles:
            return (f"no prediction: {source} holds no valid element set, so no detection "
                    "can be identified")
        if not placed:
            return ("no prediction: no frame of a pair is calibrated, so no field is known "
                    "to predict in")
        days = sorted({t.epoch.utc.iso[:10] for t in tles})
        first, last = min(p.t_mid for p in placed), max(p.t_mid for p in placed)
        if len(tles) == 1:
            which = (f"the one element set of {source} ({tles[0].name.strip() or tles[0].satnum}"
                     f", epoch {days[0]}) does not come")
        else:
            span = f"epoch {days[0]}" if len(days) == 1 else f"epochs {days[0]} to {days[-1]}"
            which = f"none of the {len(tles)} element sets of {source} ({span}) comes"
        return (f"no object over any field: {which} within {self.config.margin_px:g} px of a "
                f"field of the {len(placed)} pairs ({first:%Y-%m-%d %H:%M} to {last:%H:%M} "
                "UTC), so no detection can be identified; check that the element sets are "
                "this night's and hold the objects observed")

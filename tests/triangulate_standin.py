"""TEST STAND-IN for the calibration and differencing stages (issue 8 tests only).

Until star matching (``calibrations``) and differencing (``candidates``) land, the triangulation,
prediction and report tests build those inputs from the simulator's ground truth:

- ``calibrations`` from truth/frames.parquet: the TRUE R per frame (status "ok"), optionally
  rotated by a small random error (with ``rms_px``/``stars_used`` set to say how large);
- ``candidates`` from truth/objects.parquet: each streak's endpoints clipped to the image,
  sometimes with pixels lost at one end (as a bright star's mask does), centroid = midpoint,
  axis from the endpoints, a little pixel noise; plus false candidates (random blobs, star
  residuals at the same sky place in both images, a consistent object outside the range gate).

This is never product code: it lives in tests/ and nothing in stages/ or pipelines/ imports it.
"""

from __future__ import annotations

from unittest import mock

import numpy as np
import pandas as pd

from algorithms.stereo import blob_uncertainty
from geometry import Camera, Station, rotation_to_quaternion
from pipelines.simulate import simulate_night
from schemas import Archive, make_pair_id, read_table, write_table

TLE_REAL = "tle_2012-10-22_gnss_molniya.txt"
DETECT_DNU = 8.0  # streaks fainter than this are not detected by the stand-in differencing


def simulate_truth_only(archive: Archive, scenario, *, seed: int, night: str,
                        tle_path=None) -> None:
    """simulate_night without rendering the frames (truth, manifest and TLEs only), plus the
    ``pairs`` table the pairing stage would make from the frames' mid-exposures."""
    with mock.patch("pipelines.simulate.night.write_frames", lambda jobs, workers: None):
        simulate_night(archive, scenario, seed=seed, tle_path=tle_path, night=night)
    write_standin_pairs(archive, night)


def write_standin_pairs(archive: Archive, night: str) -> pd.DataFrame:
    manifest = archive.manifest(night)
    tf = read_table("truth_frames", archive.path("truth_frames", night=night)).to_pandas()
    left = tf[tf.station == manifest.left.id].copy()
    right = tf[tf.station == manifest.right.id].copy()
    left["seq"] = left.frame_id.str.rsplit("-", n=1).str[1]
    right["seq"] = right.frame_id.str.rsplit("-", n=1).str[1]
    m = left.merge(right, on="seq", suffixes=("_l", "_r"))
    dt = (m.t_mid_r - m.t_mid_l).dt.total_seconds()
    pairs = pd.DataFrame({
        "pair_id": [make_pair_id(a, b) for a, b in zip(m.frame_id_l, m.frame_id_r,
                                                       strict=True)],
        "region": m.region_l, "t_mid": m.t_mid_l + (m.t_mid_r - m.t_mid_l) / 2,
        "left_station": manifest.left.id, "right_station": manifest.right.id,
        "left_frame": m.frame_id_l, "right_frame": m.frame_id_r, "dt_s": dt,
        "status": "paired", "reason": None})
    write_table("pairs", pairs, archive.path("pairs", night=night))
    return pairs


def _small_rotation(rng, sigma_rad):
    w = rng.normal(0, sigma_rad, 3)
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    u, _, vt = np.linalg.svd(np.eye(3) + k + 0.5 * k @ k)
    return u @ vt


def write_standin_calibrations(archive: Archive, night: str, *, error_px: float = 0.0,
                               seed: int = 0, fail_frames=()) -> pd.DataFrame:
    """``calibrations`` from the true rotations (rotated by ~``error_px`` 1-sigma per axis)."""
    tf = read_table("truth_frames", archive.path("truth_frames", night=night)).to_pandas()
    rng = np.random.default_rng([seed, 4242])
    rows = []
    n_stars = 40
    for r in tf.itertuples(index=False):
        R = np.array([[getattr(r, f"r{i}{j}") for j in (1, 2, 3)] for i in (1, 2, 3)])
        if error_px > 0:
            R = R @ _small_rotation(rng, error_px / r.focal_px)
        proper = np.diag([-1.0, 1, 1]) @ R if np.linalg.det(R) < 0 else R
        q = rotation_to_quaternion(proper)
        failed = r.frame_id in fail_frames
        rows.append({
            "frame_id": r.frame_id, "station": r.station, "region": r.region,
            "t_mid": r.t_mid, "status": "failed" if failed else "ok",
            "reason": "stand-in: too few stars matched" if failed else None,
            "mode": "truth-standin", "run_id": None, "dx_px": 0.0, "dy_px": 0.0,
            "alpha_deg": 0.0, "mirrored": bool(r.mirrored), "score": 1.0,
            "stars_predicted": n_stars, "stars_matched": n_stars, "stars_used": n_stars,
            "rms_px": error_px * np.sqrt(n_stars - 3) if error_px > 0 else np.nan,
            **{f"r{i + 1}{j + 1}": R[i, j] for i in range(3) for j in range(3)},
            "qx": q[0], "qy": q[1], "qz": q[2], "qw": q[3], "focal_px": r.focal_px,
            "xc_px": r.xc_px, "yc_px": r.yc_px, **{k: np.nan for k in (
                "wcs_crpix1", "wcs_crpix2", "wcs_crval1_deg", "wcs_crval2_deg", "wcs_cd11_deg",
                "wcs_cd12_deg", "wcs_cd21_deg", "wcs_cd22_deg", "pointing_crb_arcsec")}})
    table = pd.DataFrame(rows)
    write_table("calibrations", table, archive.path("calibrations", night=night))
    return table


def _clip_segment(p0, p1, w, h):
    """Liang-Barsky clip of p0->p1 to the sensor; None if outside."""
    lo = np.array([-0.5, -0.5])
    hi = np.array([w - 0.5, h - 0.5])
    d = p1 - p0
    t0, t1 = 0.0, 1.0
    for k in range(2):
        if abs(d[k]) < 1e-12:
            if p0[k] < lo[k] or p0[k] > hi[k]:
                return None
            continue
        a, b = (lo[k] - p0[k]) / d[k], (hi[k] - p0[k]) / d[k]
        a, b = min(a, b), max(a, b)
        t0, t1 = max(t0, a), min(t1, b)
    if t0 >= t1:
        return None
    return p0 + t0 * d, p0 + t1 * d, (t0 > 0 or t1 < 1)


def _blob(pair_id, side, frame, bid, q0, q1, rng, edge, noise_px, brightness):
    d = q1 - q0
    length = float(np.hypot(*d))
    u = d / length if length > 0 else np.array([1.0, 0.0])
    n = np.array([-u[1], u[0]])
    k = noise_px / 0.5  # noise scale: 0.5 px along a streak's ends
    width = 2.6
    n_px = int(max(10, (length + 2) * 3))
    # across the axis and in direction, the blob errs as much as its pixel count and width
    # say it does (algorithms.stereo.blob_uncertainty; pinned on its own against thresholded
    # noisy streaks and on the real chain)
    # (``noise_px`` scales the errors along the streak: lost or extra end pixels)
    sig_perp, sig_ang = blob_uncertainty(n_px, width, length)
    perp = rng.normal(0, float(sig_perp))
    turn = rng.normal(0, float(sig_ang))
    c0 = 0.5 * (q0 + q1)
    u2 = np.cos(turn) * u + np.sin(turn) * n
    q0 = c0 - 0.5 * length * u2 + perp * n + rng.normal(0, noise_px) * u2
    q1 = c0 + 0.5 * length * u2 + perp * n + rng.normal(0, noise_px) * u2
    d = q1 - q0
    length = float(np.hypot(*d))
    angle = float(np.degrees(np.arctan2(d[1], d[0])))
    c = 0.5 * (q0 + q1) + rng.normal(0, 0.3 * k) * u2
    cw = c + rng.normal(0, 0.2 * k) * u2 + rng.normal(0, 0.05 * k) * n
    return {"pair_id": pair_id, "side": side, "frame_id": frame, "blob_id": bid, "n_px": n_px,
            "n_fragments": 1, "x_px": c[0], "y_px": c[1], "xw_px": cw[0], "yw_px": cw[1],
            "angle_deg": angle, "x0_px": q0[0], "y0_px": q0[1], "x1_px": q1[0],
            "y1_px": q1[1], "length_px": length, "width_px": width,
            "mean_dnu": brightness, "peak_dnu": brightness * 1.5,
            "bbox_x0": int(min(q0[0], q1[0]) - 2), "bbox_y0": int(min(q0[1], q1[1]) - 2),
            "bbox_x1": int(max(q0[0], q1[0]) + 2), "bbox_y1": int(max(q0[1], q1[1]) + 2),
            "touches_edge": bool(edge), "tentative": False}


def write_standin_candidates(archive: Archive, night: str, *, seed: int = 0,
                             noise_px: float = 0.5, loss_probability: float = 0.3,
                             n_false: int = 4, star_residuals: int = 1,
                             out_of_gate: bool = True) -> pd.DataFrame:
    """``candidates`` from the truth streaks (see the module docstring)."""
    manifest = archive.manifest(night)
    w, h = manifest.left.camera.width_px, manifest.left.camera.height_px
    truth = read_table("truth_objects", archive.path("truth_objects", night=night)).to_pandas()
    pairs = read_table("pairs", archive.path("pairs", night=night)).to_pandas()
    tf = read_table("truth_frames", archive.path("truth_frames", night=night)).to_pandas()
    tf = tf.set_index("frame_id")
    st_l = Station("l", manifest.left.lat_deg, manifest.left.lon_deg, manifest.left.height_m)
    st_r = Station("r", manifest.right.lat_deg, manifest.right.lon_deg, manifest.right.height_m)
    rows = []
    for pr in pairs[pairs.status == "paired"].itertuples(index=False):
        rng = np.random.default_rng([seed, int(pr.left_frame.rsplit("-", 1)[1])])
        bid = {"left": 0, "right": 0}

        def add(side, frame, q0, q1, edge, bright, rng=rng, pr=pr, bid=bid):
            rows.append(_blob(pr.pair_id, side, frame, bid[side], q0, q1, rng, edge, noise_px,
                              bright))
            bid[side] += 1

        for o in truth[truth.pair_id == pr.pair_id].itertuples(index=False):
            if o.brightness_dnu < DETECT_DNU:
                continue
            for side, frame in (("left", pr.left_frame), ("right", pr.right_frame)):
                if tf.loc[frame].cloud:
                    continue
                p0 = np.array([getattr(o, f"{side}_x0"), getattr(o, f"{side}_y0")])
                p1 = np.array([getattr(o, f"{side}_x1"), getattr(o, f"{side}_y1")])
                if not (np.all(np.isfinite(p0)) and np.all(np.isfinite(p1))):
                    continue
                clipped = _clip_segment(p0, p1, w, h)
                if clipped is None:
                    continue
                q0, q1, edge = clipped
                if np.hypot(*(q1 - q0)) < 3:
                    continue
                if rng.random() < loss_probability:  # a star's mask eats one end
                    cut = rng.uniform(0.05, 0.35)
                    if rng.random() < 0.5:
                        q0 = q0 + cut * (q1 - q0)
                    else:
                        q1 = q1 - cut * (q1 - q0)
                add(side, frame, q0, q1, edge, o.brightness_dnu)
        for side, frame in (("left", pr.left_frame), ("right", pr.right_frame)):
            for _ in range(n_false):  # hot pixels, cosmic rays, residuals: random blobs
                c = rng.uniform([20, 20], [w - 20, h - 20])
                a = rng.uniform(0, np.pi)
                half = rng.uniform(1, 15)
                d = half * np.array([np.cos(a), np.sin(a)])
                add(side, frame, c - d, c + d, False, rng.uniform(10, 60))
        cams = {}
        for side, frame in (("left", pr.left_frame), ("right", pr.right_frame)):
            r = tf.loc[frame]
            R = np.array([[r[f"r{i}{j}"] for j in (1, 2, 3)] for i in (1, 2, 3)])
            cams[side] = Camera(R, r.focal_px, w, h, r.xc_px, r.yc_px)
        for _ in range(star_residuals):  # the same star left over in both differences
            x, y = rng.uniform([50, 50], [w - 50, h - 50])
            u = cams["left"].unproject(x, y)
            xr, yr, _ = cams["right"].project(u)
            if cams["right"].in_image(xr, yr, margin=10):
                for side, (cx, cy) in (("left", (x, y)), ("right", (float(xr), float(yr)))):
                    a = rng.uniform(0, np.pi)
                    d = 2.0 * np.array([np.cos(a), np.sin(a)])
                    add(side, frame if side == "right" else pr.left_frame,
                        np.array([cx, cy]) - d, np.array([cx, cy]) + d, False, 30.0)
        if out_of_gate:  # a real object, but at 9,000 or 80,000 km: outside the range gate
            x, y = rng.uniform([100, 100], [w - 100, h - 100])
            u = cams["left"].unproject(x, y)
            dist = 9000.0 if rng.random() < 0.5 else 80000.0
            X = st_l.itrs_km + dist * u
            xr, yr, _ = cams["right"].project(X - st_r.itrs_km)
            if cams["right"].in_image(xr, yr, margin=40):
                a = rng.uniform(0, np.pi)
                d = 20.0 * np.array([np.cos(a), np.sin(a)])
                add("left", pr.left_frame, np.array([x, y]) - d, np.array([x, y]) + d, False,
                    40.0)
                xr, yr = float(xr), float(yr)
                add("right", pr.right_frame, np.array([xr, yr]) - d, np.array([xr, yr]) + d,
                    False, 40.0)
    table = pd.DataFrame(rows)
    if table.empty:
        from schemas import get_artifact

        table = pd.DataFrame(columns=get_artifact("candidates").schema.names)
    write_table("candidates", table, archive.path("candidates", night=night))
    return table


def standin_night(root, scenario, *, seed: int, night: str, tle_path=None,
                  cal_error_px: float = 0.0, noise_px: float = 0.5, n_false: int = 4,
                  fail_frames=()) -> Archive:
    """A truth-only simulated night with stand-in calibrations and candidates."""
    archive = Archive(root)
    simulate_truth_only(archive, scenario, seed=seed, night=night, tle_path=tle_path)
    write_standin_calibrations(archive, night, error_px=cal_error_px, seed=seed,
                               fail_frames=fail_frames)
    write_standin_candidates(archive, night, seed=seed, noise_px=noise_px, n_false=n_false)
    return archive


def truth_comparison(archive: Archive, night: str) -> pd.DataFrame:
    """Each detection beside the truth object it belongs to (nearest truth centre in the left
    image within 60 px), with range error and normalised error; ``truth_id`` None = false."""
    det = read_table("detections", archive.path("detections", night=night)).to_pandas()
    truth = read_table("truth_objects", archive.path("truth_objects", night=night)).to_pandas()
    st = archive.manifest(night).left
    o_l = Station("l", st.lat_deg, st.lon_deg, st.height_m).itrs_km
    out = []
    for d in det.itertuples(index=False):
        t = truth[truth.pair_id == d.pair_id]
        if len(t):
            dist = np.hypot(t.left_xc - d.x_left, t.left_yc - d.y_left).fillna(1e9)
            # the centroid may sit anywhere on the streak: distance to the streak segment
            k = int(np.argmin(dist.to_numpy()))
            best = t.iloc[k]
            ok = dist.iloc[k] < 60
        else:
            ok = False
        row = {"pair_id": d.pair_id, "object_id": d.object_id, "range_km": d.range_left_km,
               "sigma_km": d.sigma_range_km, "truth_id": None, "true_range_km": np.nan,
               "orbit_class": None, "brightness_dnu": np.nan}
        if ok:
            X = np.array([best.x_ecef_lt_km, best.y_ecef_lt_km, best.z_ecef_lt_km])
            row.update(truth_id=best.object_id, true_range_km=float(np.linalg.norm(X - o_l)),
                       orbit_class=best.orbit_class, brightness_dnu=best.brightness_dnu,
                       pos_err_km=float(np.linalg.norm(
                           np.array([d.x_ecef_km, d.y_ecef_km, d.z_ecef_km]) - X)))
        out.append(row)
    df = pd.DataFrame(out)
    if len(df):
        df["error_km"] = df.range_km - df.true_range_km
        df["z"] = df.error_km / df.sigma_km
    return df


def evaluate(archive: Archive, night: str) -> dict:
    """The acceptance figures of issue 8 against the simulator's truth.

    Detection rate: truth (pair, object) visible in both frames -> a detection within 60 px of
    its left centre; per class MEO (all), Molniya (frames brighter than 20 DNU). False: a
    detection near no truth object, or identified as none. MAE and |z| <= 2 per class.
    """
    truth = read_table("truth_objects", archive.path("truth_objects", night=night)).to_pandas()
    comp = truth_comparison(archive, night)
    both = truth[truth.visible_left & truth.visible_right].copy()
    found = set(zip(comp.pair_id, comp.truth_id, strict=True)) if len(comp) else set()
    both["found"] = [(p, o) in found for p, o in zip(both.pair_id, both.object_id,
                                                     strict=True)]
    both["candidates"] = _has_candidates(archive, night, both)
    out = {"false": int(comp.truth_id.isna().sum()) if len(comp) else 0,
           "unidentified": int(comp.object_id.isna().sum()) if len(comp) else 0,
           "misidentified": int(((comp.object_id != comp.truth_id) & comp.truth_id.notna()
                                 & comp.object_id.notna()).sum()) if len(comp) else 0}
    for cls, sel_t, sel_c in (
            ("MEO", both.orbit_class.str.startswith("MEO"),
             comp.orbit_class.fillna("").str.startswith("MEO") if len(comp) else None),
            ("HEO", both.orbit_class.str.startswith("HEO") & (both.brightness_dnu > 20),
             comp.orbit_class.fillna("").str.startswith("HEO") if len(comp) else None),
            ("GEO", both.orbit_class == "GEO",
             (comp.orbit_class == "GEO") if len(comp) else None)):
        t = both[sel_t]
        c = comp[sel_c] if sel_c is not None else comp
        given = t[t.candidates]
        out[cls] = {"visible": len(t), "found": int(t.found.sum()),
                    "with_candidates": len(given), "found_with_candidates":
                    int(given.found.sum()),
                    "rate": float(t.found.mean()) if len(t) else float("nan"),
                    "n": len(c), "mae_km": float(c.error_km.abs().mean()) if len(c) else
                    float("nan"),
                    "mean_err_km": float(c.error_km.mean()) if len(c) else float("nan"),
                    "within_2sigma": float((c.z.abs() <= 2).mean()) if len(c) else
                    float("nan")}
    return out


def short_paper_scenario(seconds: float = 40.0):
    """The paper scenario with every pass window cut to its middle ``seconds``."""
    import astropy.units as u
    from astropy.time import Time

    from pipelines.simulate import get_scenario

    sc = get_scenario("paper")
    passes = []
    for p in sc.passes:
        t0, t1 = Time(p.start_utc, scale="utc"), Time(p.end_utc, scale="utc")
        mid = t0 + (t1 - t0) / 2
        a = (mid - seconds / 2 * u.s).utc.isot[:19]
        b = (mid + seconds / 2 * u.s).utc.isot[:19]
        passes.append(type(p)(**{**p.__dict__, "start_utc": a, "end_utc": b}))
    return sc.with_(name="paper-short", passes=tuple(passes), margin_s=8.0)


def run_products(archive: Archive, night: str, *, report: bool = True) -> None:
    from pipelines.runner import run_stage
    from stages.predict import PredictStage
    from stages.report import ReportStage
    from stages.triangulate import TriangulateStage

    run_stage(PredictStage(), archive, night)
    run_stage(TriangulateStage(), archive, night)
    if report:
        run_stage(ReportStage(), archive, night)


def _has_candidates(archive: Archive, night: str, truth: pd.DataFrame) -> np.ndarray:
    """Per truth row: does each side have a candidate within 5 px of the true streak?"""
    name = ("candidates_final" if archive.path("candidates_final", night=night).exists()
            else "candidates")  # after the rematch stage's retries, when it ran
    cand = read_table(name, archive.path(name, night=night)).to_pandas()
    by_pair = {k: g for k, g in cand.groupby("pair_id")}
    out = []
    for t in truth.itertuples(index=False):
        g = by_pair.get(t.pair_id)
        ok = g is not None
        for side in ("left", "right"):
            if not ok:
                break
            c = g[g.side == side]
            p0 = np.array([getattr(t, f"{side}_x0"), getattr(t, f"{side}_y0")])
            p1 = np.array([getattr(t, f"{side}_x1"), getattr(t, f"{side}_y1")])
            d = p1 - p0
            q = np.stack([c.x_px.to_numpy(), c.y_px.to_numpy()], axis=1) - p0
            tt = np.clip(q @ d / max(d @ d, 1e-9), 0, 1)
            dist = np.hypot(*(q - tt[:, None] * d).T) if len(c) else np.array([np.inf])
            ok = bool(np.min(dist) < 5.0)
        out.append(ok)
    return np.array(out, bool)

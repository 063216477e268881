"""A frame's result: its ``calibrations`` row and ``star_matches`` rows, what the next frame of
its run needs from it, and the tables of some frames' results."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from astropy.time import Time

from geometry import Camera, RigidTransform, itrs_to_radec_deg, rotation_to_quaternion

from .rotation import MIRROR
from .sky import ReferenceStars, SkyCache
from .verify import Verified
from .wcs import WCS_COLUMNS, fit_tan_wcs

__all__ = ["CALIBRATION_COLUMNS", "MATCH_COLUMNS", "FrameState", "FrameResult", "empty_row",
           "failed_result", "pointing_crb_arcsec", "frame_row", "match_table", "match_columns",
           "result_tables"]

_R_COLS = [f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]
CALIBRATION_COLUMNS = [
    "frame_id", "station", "region", "t_mid", "status", "reason", "mode", "run_id", "dx_px",
    "dy_px", "alpha_deg", "mirrored", "score", "stars_predicted", "stars_matched",
    "stars_used", "rms_px", *_R_COLS, "qx", "qy", "qz", "qw", "focal_px", "xc_px", "yc_px",
    *WCS_COLUMNS, "pointing_crb_arcsec"]
MATCH_COLUMNS = ["frame_id", "station", "star_id", "mag", "x_pred_px", "y_pred_px", "x_px",
                 "y_px", "x_fit_px", "y_fit_px", "resid_px", "peak_dnu", "background_dnu",
                 "flag", "used"]


@dataclass
class FrameState:
    """What the next frame of a run needs from this one (warm mode)."""

    R: np.ndarray
    focal_px: float
    t_mid: Time
    _since: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def seconds_to(self, t: Time) -> float:
        """``t - t_mid`` in seconds; the last answer kept (the run's gap check and the warm
        prediction ask it of the same frame: an astropy difference costs ~0.1 ms)."""
        if self._since is None or self._since[0] is not t:
            self._since = (t, float((t - self.t_mid).to_value("s")))
        return self._since[1]


@dataclass
class FrameResult:
    """A frame's ``calibrations`` row, its ``star_matches`` rows (a table, or its columns: a
    table is made when :attr:`matches` is asked for, and :func:`result_tables` makes one for
    a run's frames at once), and the state the next frame of its run starts from."""

    row: dict
    match_rows: pd.DataFrame | dict
    state: FrameState | None = None
    seconds: float = 0.0
    timings: dict = field(default_factory=dict)

    @property
    def matches(self) -> pd.DataFrame:
        """The frame's ``star_matches`` rows."""
        if isinstance(self.match_rows, dict):
            self.match_rows = pd.DataFrame(self.match_rows, columns=MATCH_COLUMNS)
        return self.match_rows

    @property
    def n_matches(self) -> int:
        rows = self.match_rows
        return len(rows["star_id"]) if isinstance(rows, dict) else len(rows)


def empty_row(header, status: str, reason: str | None, mode: str | None) -> dict:
    """A frame's row with no calibration: NaN and zero counts."""
    nan = float("nan")
    row = {c: nan for c in CALIBRATION_COLUMNS}
    row.update({"frame_id": header.frame_id, "station": header.station,
                "region": header.region,
                "t_mid": pd.Timestamp(header.t_mid.utc.datetime64, tz="UTC"),
                "status": status, "reason": reason, "mode": mode, "run_id": None,
                "mirrored": None, "stars_predicted": 0, "stars_matched": 0, "stars_used": 0,
                "focal_px": float(header.focal_px)})
    return row


def failed_result(header, status: str, reason: str) -> FrameResult:
    """The result of a frame that did not calibrate, and why."""
    return FrameResult(empty_row(header, status, reason, None),
                       pd.DataFrame(columns=MATCH_COLUMNS))


def pointing_crb_arcsec(sigma_px: np.ndarray, focal_px: float) -> float:
    """The Cramer-Rao bound (1 sigma per axis) of a camera's boresight direction from stars
    measured with independent centroid uncertainties ``sigma_px``: a common shift of all the
    stars is known to ``1 / sqrt(sum 1 / sigma_i^2)`` px (the roll and the focal length,
    fitted too, are nearly uncorrelated with it about the image centre). NaN without sigmas."""
    s = np.asarray(sigma_px, float)
    s = s[np.isfinite(s) & (s > 0)]
    if not len(s):
        return float("nan")
    return float(np.degrees(1.0 / np.sqrt(np.sum(1.0 / s ** 2)) / focal_px) * 3600.0)


def frame_row(header, v: Verified, mode, npts, centre, W, H, t_mid, loc, sky: SkyCache) -> dict:
    """The ``calibrations`` row of a verified match: R, the offset from the pointing guess, the
    TAN WCS and the pointing's Cramer-Rao bound. ``loc``: the station (None: the header's,
    made only if the sky cache cannot take the WCS's directions to ICRS)."""
    row = empty_row(header, "ok", None, mode)
    R = v.R
    mirrored = bool(np.linalg.det(R) < 0)
    q = rotation_to_quaternion(MIRROR @ R if mirrored else R)
    # (dx, dy, alpha) of the final fit relative to the nominal camera (eq. 10 about the centre)
    ok = np.isfinite(npts[v.idx]).all(axis=1)
    src = (npts[v.idx][ok] - centre) * np.array([-1.0 if mirrored else 1.0, 1.0])
    if ok.sum() >= 2:
        rt = RigidTransform.fit(src, v.xy_fit[ok] - centre)
        dx, dy, alpha = rt.tx, rt.ty, float(np.degrees(rt.angle_rad))
    else:
        dx = dy = alpha = float("nan")  # no pointing guess to be off from
    cam = Camera(R, v.focal_px, W, H)

    def icrs(d):
        """The sky cache's ICRS places, else astropy's (what fit_tan_wcs does without one)."""
        got = sky.icrs_deg(d, t_mid)
        return got if got is not None else itrs_to_radec_deg(
            d, t_mid, location=header.location if loc is None else loc)

    row.update({"dx_px": dx, "dy_px": dy, "alpha_deg": alpha,
                "mirrored": mirrored, "score": v.score, "stars_predicted": v.n_pred,
                "stars_matched": v.n_matched, "stars_used": v.n_used, "rms_px": v.rms,
                **{c: float(R.ravel()[i]) for i, c in enumerate(_R_COLS)},
                "qx": q[0], "qy": q[1], "qz": q[2], "qw": q[3], "focal_px": v.focal_px,
                "xc_px": cam.xc, "yc_px": cam.yc, **fit_tan_wcs(cam, t_mid, loc, to_icrs=icrs),
                "pointing_crb_arcsec": pointing_crb_arcsec(v.sigma[v.used], v.focal_px)
                if v.sigma is not None else float("nan")})
    return row


def match_columns(header, stars: ReferenceStars, v: Verified) -> dict[str, np.ndarray]:
    """The ``star_matches`` columns of a verified match: each reference star in view."""
    n = len(v.idx)
    return {
        "frame_id": np.full(n, header.frame_id, object),
        "station": np.full(n, header.station, object),
        "star_id": stars.star_id[v.idx], "mag": stars.mag[v.idx],
        "x_pred_px": v.xy_pred[:, 0], "y_pred_px": v.xy_pred[:, 1],
        "x_px": v.xy_meas[:, 0], "y_px": v.xy_meas[:, 1],
        "x_fit_px": v.xy_fit[:, 0], "y_fit_px": v.xy_fit[:, 1], "resid_px": v.resid,
        "peak_dnu": v.peak, "background_dnu": v.bg, "flag": v.flag.astype(str),
        "used": v.used}


def match_table(header, stars: ReferenceStars, v: Verified) -> pd.DataFrame:
    """The ``star_matches`` rows of a verified match: each reference star in view."""
    return pd.DataFrame(match_columns(header, stars, v), columns=MATCH_COLUMNS)


def result_tables(results: list[FrameResult]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The ``calibrations`` and ``star_matches`` rows of some frames' results (the frames'
    match columns joined into one table: a table per frame costs ~0.7 ms)."""
    cal = pd.DataFrame([r.row for r in results], columns=CALIBRATION_COLUMNS)
    parts = [r.match_rows for r in results if r.n_matches]
    if parts and all(isinstance(p, dict) for p in parts):
        matches = pd.DataFrame({c: np.concatenate([p[c] for p in parts])
                                for c in MATCH_COLUMNS}, columns=MATCH_COLUMNS)
    elif parts:
        matches = pd.concat([r.matches for r in results if r.n_matches], ignore_index=True)
    else:
        matches = pd.DataFrame(columns=MATCH_COLUMNS)
    for col in ("stars_predicted", "stars_matched", "stars_used"):
        cal[col] = cal[col].astype("int32")
    return cal, matches

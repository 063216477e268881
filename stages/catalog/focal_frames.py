"""Focal length refined from the matched stars of calibrated frames (paper Sec. 3.2, 2nd mode).

Once the ``calibrate`` stage has run, every calibrated frame holds tens of matched reference
stars with refined pixels. Two estimates of each camera's focal length come from them, pooled
over all calibrated frames of a station in a night:

- **star pairs** (paper eq. 1-3): for every pair of used stars of a frame,
  ``f(i, j) = l(i, j) / tan(theta(i, j))``, theta from the stars' *apparent* directions
  (:func:`geometry.star_unit_vectors_itrs` at the frame's mid-exposure from the station:
  aberration changes separations by up to ~1e-4 relative, i.e. the size of what is measured).
  Eq. 1 is exact only when one of the two stars sits on the optical axis: a pinhole stretches
  the image away from the axis (``f / cos^2 phi`` pixels per radian at field angle phi), and a
  pair straddling the axis gives ``f (1 - theta^2 / 4)``; the pair values are biased by the
  square of field angles, up to ~1e-4 relative in a 2-degree field (about the 0.01 % wanted).
  :func:`pinhole_pair_focals` removes that: it solves, per pair, the f for which the rays of
  the two pixels through the principal point make the stars' angle.
- **joint least squares**: one f per camera and one rotation R per frame, minimising the pixel
  reprojection error of all used stars of all frames (Gauss-Newton, the frames' rotations
  eliminated by a Schur complement, outliers rejected between fits). Its formal 1-sigma comes
  from the normal matrix scaled by the residual variance; the scatter of single-frame fits
  (one f per frame) gives an independent check of it.

Inputs: ``calibrations``, ``star_matches`` and ``reference_stars`` tables (pandas) and the
stations. Outputs: :class:`StationFocal` per station; :func:`plot_station_focal` draws the
Fig. 3-like PNG. No I/O except the PNG.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
from astropy.time import Time
from matplotlib.figure import Figure

from geometry import Station, angular_separation, star_unit_vectors_itrs
from schemas._io import atomic_write

from .focal import STD_DDOF, FocalEstimate, sigma_clipped_mean

matplotlib.use("Agg")

__all__ = [
    "FrameStars",
    "JointFocal",
    "StationFocal",
    "frame_star_sets",
    "joint_focal_fit",
    "paper_pair_focals",
    "pinhole_pair_focals",
    "refine_focal_from_frames",
    "plot_station_focal",
    "summarise",
]

_R_COLS = tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))


# --------------------------------------------------------------------------------------------
# Input: the used stars of every calibrated frame
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FrameStars:
    """The used matched stars of one calibrated frame.

    Attributes
    ----------
    frame_id, station : str
    t_mid : astropy.time.Time
        Mid-exposure (UTC).
    R : numpy.ndarray, shape (3, 3)
        The frame's calibrated rotation (``c = R u``).
    focal_px, xc_px, yc_px : float
        The calibration's focal length and principal point (px).
    star_id : numpy.ndarray of int64, shape (n,)
    u : numpy.ndarray, shape (n, 3)
        Apparent topocentric ITRS unit vectors of the stars at ``t_mid``.
    xy : numpy.ndarray, shape (n, 2)
        Refined pixels (``x_px``, ``y_px`` of ``star_matches``).
    """

    frame_id: str
    station: str
    t_mid: Time
    R: np.ndarray
    focal_px: float
    xc_px: float
    yc_px: float
    star_id: np.ndarray
    u: np.ndarray = field(repr=False)
    xy: np.ndarray = field(repr=False)

    def __len__(self) -> int:
        return int(self.star_id.size)


def frame_star_sets(calibrations: pd.DataFrame, matches: pd.DataFrame,
                    reference_stars: dict[str, pd.DataFrame], stations: dict[str, Station],
                    *, station: str | None = None, min_stars: int = 3) -> list[FrameStars]:
    """The used stars of every calibrated (status ``ok``) frame, with their apparent directions.

    Parameters
    ----------
    calibrations, matches : pandas.DataFrame
        The ``calibrations`` and ``star_matches`` tables of a night.
    reference_stars : dict of str to pandas.DataFrame
        ``reference_stars`` table (star_id, ra_deg, dec_deg) per region.
    stations : dict of str to geometry.Station
        Observer of each station id.
    station : str, optional
        Only this station's frames.
    min_stars : int
        Frames with fewer used stars are left out.

    Returns
    -------
    list of FrameStars
        Sorted by (station, frame_id).

    Raises
    ------
    ValueError
        A frame's region has no reference stars, a matched star is not among them, or a
        station is unknown.
    """
    cal = calibrations[calibrations["status"] == "ok"]
    if station is not None:
        cal = cal[cal["station"] == station]
    cal = cal.sort_values(["station", "frame_id"], kind="stable")
    used = matches[matches["used"].astype(bool)]
    used = used[np.isfinite(used["x_px"]) & np.isfinite(used["y_px"])]
    by_frame = {k: g.sort_values("star_id", kind="stable")
                for k, g in used.groupby(["station", "frame_id"], sort=False)}
    rows = []  # (calibration row, matches of the frame, ra, dec)
    for row in cal.itertuples(index=False):
        m = by_frame.get((row.station, row.frame_id))
        if m is None or len(m) < min_stars:
            continue
        ref = reference_stars.get(row.region)
        if ref is None:
            raise ValueError(f"frame {row.frame_id}: no reference stars for region "
                             f"{row.region!r}")
        ref = ref.set_index("star_id")
        missing = ~m["star_id"].isin(ref.index)
        if missing.any():
            raise ValueError(f"frame {row.frame_id}: matched star "
                             f"{int(m['star_id'][missing].iloc[0])} is not a reference star "
                             f"of region {row.region!r}")
        ref = ref.loc[m["star_id"].to_numpy()]
        rows.append((row, m, ref["ra_deg"].to_numpy(float), ref["dec_deg"].to_numpy(float)))
    out = []
    for st in sorted({r[0].station for r in rows}):
        if st not in stations:
            raise ValueError(f"station {st!r} of the calibrations is not in the manifest")
        mine = [r for r in rows if r[0].station == st]
        # One rigorous astropy evaluation for the whole station: one epoch per star.
        sizes = [len(r[1]) for r in mine]
        t_rows = np.repeat([pd.Timestamp(r[0].t_mid).value for r in mine], sizes)
        obstime = Time(t_rows.astype("datetime64[ns]"), scale="utc")
        u_all = star_unit_vectors_itrs(np.concatenate([r[2] for r in mine]),
                                       np.concatenate([r[3] for r in mine]), obstime,
                                       location=stations[st]).reshape(-1, 3)
        starts = np.concatenate([[0], np.cumsum(sizes)])
        for k, (row, m, _, _) in enumerate(mine):
            R = np.array([getattr(row, c) for c in _R_COLS], float).reshape(3, 3)
            out.append(FrameStars(
                frame_id=row.frame_id, station=st,
                t_mid=Time(pd.Timestamp(row.t_mid).to_datetime64(), scale="utc"), R=R,
                focal_px=float(row.focal_px), xc_px=float(row.xc_px), yc_px=float(row.yc_px),
                star_id=m["star_id"].to_numpy(np.int64), u=u_all[starts[k]:starts[k + 1]],
                xy=m[["x_px", "y_px"]].to_numpy(float)))
    return out


# --------------------------------------------------------------------------------------------
# Star pairs (eq. 1-3)
# --------------------------------------------------------------------------------------------

def paper_pair_focals(u, xy) -> np.ndarray:
    """``l / tan(theta)`` for all pairs i < j of one frame's stars (paper eq. 1-3).

    ``u`` are unit directions (n, 3), ``xy`` pixels (n, 2); pairs in
    ``numpy.triu_indices(n, 1)`` order. theta is the robust atan2 form of eq. 3.
    """
    u, xy = np.asarray(u, float), np.asarray(xy, float)
    i, j = np.triu_indices(len(u), 1)
    theta = angular_separation(u[i], u[j])
    return np.hypot(*(xy[i] - xy[j]).T) / np.tan(theta)


def pinhole_pair_focals(u, xy, xc: float, yc: float, iterations: int = 4) -> np.ndarray:
    """Per pair, the f for which the pixel rays through ``(xc, yc)`` make the stars' angle.

    Eq. 1 generalised to a pinhole camera: with ``d = (x - xc, y - yc)``, the rays are
    ``(d, f)`` and f solves ``angle((d_i, f), (d_j, f)) = theta(i, j)``. Newton's method from
    the eq. 1 value (which is off by ~phi^2, phi the field angle) converges in 2-3 steps.
    """
    u, xy = np.asarray(u, float), np.asarray(xy, float)
    i, j = np.triu_indices(len(u), 1)
    theta = angular_separation(u[i], u[j])
    d = xy - np.array([xc, yc])
    di, dj = d[i], d[j]
    cross_xy = di[:, 0] * dj[:, 1] - di[:, 1] * dj[:, 0]
    diff = di - dj

    def angle(f):
        # |a x b| with a = (di, f), b = (dj, f): (f (diy - djy), f (djx - dix), cross_xy)
        c = np.sqrt((f * diff[:, 1]) ** 2 + (f * diff[:, 0]) ** 2 + cross_xy ** 2)
        return np.arctan2(c, np.einsum("ij,ij->i", di, dj) + f * f)

    f = np.hypot(*diff.T) / np.tan(theta)
    for _ in range(iterations):
        h = 1e-6 * f
        g = angle(f) - theta
        slope = (angle(f + h) - angle(f - h)) / (2 * h)
        f = f - g / slope
    return f


def summarise(values, ddof: int = STD_DDOF) -> FocalEstimate:
    """Median, mean, std, 3-sigma clipped mean and count of pair values."""
    v = np.asarray(values, float)
    return FocalEstimate(median_px=float(np.median(v)), mean_px=float(np.mean(v)),
                         std_px=float(np.std(v, ddof=ddof)) if v.size > ddof else float("nan"),
                         robust_px=sigma_clipped_mean(v), pairs=int(v.size), values=v)


# --------------------------------------------------------------------------------------------
# Joint least squares: one f, one R per frame
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class JointFocal:
    """Joint least-squares focal length of one camera over many frames.

    Attributes
    ----------
    focal_px : float
    sigma_px : float
        Formal 1-sigma: ``sqrt(s^2 / S)`` with ``s^2`` the residual variance per coordinate
        and ``S`` the Schur complement of the frames' rotations in the normal matrix.
    frame_scatter_px : float
        Standard deviation of the single-frame estimates over sqrt(frames): an empirical
        1-sigma of the pooled value (NaN with one frame).
    rms_px : float
        Rms reprojection distance of the stars kept.
    stars, rejected, frames : int
        Star measurements kept, rejected as outliers; frames.
    frame_focal_px, frame_sigma_px : numpy.ndarray
        Single-frame estimates (own f and R per frame) and their formal 1-sigma.
    frame_ids : tuple of str
    rotations : tuple of numpy.ndarray
        The refined R of each frame (joint fit).
    """

    focal_px: float
    sigma_px: float
    frame_scatter_px: float
    rms_px: float
    stars: int
    rejected: int
    frames: int
    frame_focal_px: np.ndarray = field(repr=False, compare=False)
    frame_sigma_px: np.ndarray = field(repr=False, compare=False)
    frame_ids: tuple = field(repr=False, compare=False, default=())
    rotations: tuple = field(repr=False, compare=False, default=())

    def summary(self) -> dict:
        return {"focal_px": self.focal_px, "sigma_px": self.sigma_px,
                "frame_scatter_px": self.frame_scatter_px, "rms_px": self.rms_px,
                "stars": self.stars, "rejected": self.rejected, "frames": self.frames}


def _rodrigues(w: np.ndarray) -> np.ndarray:
    t = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if t < 1e-15:
        return np.eye(3) + K
    K /= t
    return np.eye(3) + np.sin(t) * K + (1.0 - np.cos(t)) * K @ K


def _frame_system(R, u, xy, f, xc, yc):
    """Residuals (2n,), rotation Jacobian (2n, 3) and focal Jacobian (2n,) of one frame."""
    c = u @ R.T
    cx, cy, cz = c[:, 0], c[:, 1], c[:, 2]
    r = np.concatenate([xc + f * cx / cz - xy[:, 0], yc + f * cy / cz - xy[:, 1]])
    # R <- exp([w]x) R: dc/dw = -[c]x, i.e. dc = w x c
    zero = np.zeros_like(cx)
    dcx = np.stack([zero, c[:, 2], -c[:, 1]], axis=1)   # d(cx)/dw
    dcy = np.stack([-c[:, 2], zero, c[:, 0]], axis=1)   # d(cy)/dw
    dcz = np.stack([c[:, 1], -c[:, 0], zero], axis=1)   # d(cz)/dw
    jx = f * (dcx / cz[:, None] - (cx / cz**2)[:, None] * dcz)
    jy = f * (dcy / cz[:, None] - (cy / cz**2)[:, None] * dcz)
    return r, np.concatenate([jx, jy]), np.concatenate([cx / cz, cy / cz])


def _solve(frames, keep, f0, iterations):
    """Gauss-Newton on (f, w_1..w_K); returns f, rotations, Schur complement, SSR, dof."""
    Rs = [fr.R.copy() for fr in frames]
    f = float(f0)
    S = np.nan
    for _ in range(iterations):
        S, t, parts = 0.0, 0.0, []
        for fr, R, k in zip(frames, Rs, keep, strict=True):
            r, Jw, Jf = _frame_system(R, fr.u[k], fr.xy[k], f, fr.xc_px, fr.yc_px)
            A, b = Jw.T @ Jw, Jw.T @ Jf
            gw, gf = Jw.T @ r, float(Jf @ r)
            Ainv_b, Ainv_g = np.linalg.solve(A, b), np.linalg.solve(A, gw)
            S += float(Jf @ Jf) - float(b @ Ainv_b)
            t += gf - float(b @ Ainv_g)
            parts.append((Ainv_b, Ainv_g))
        df = -t / S
        f += df
        for n, (Ainv_b, Ainv_g) in enumerate(parts):
            Rs[n] = _rodrigues(-(Ainv_g + Ainv_b * df)) @ Rs[n]
        if abs(df) < 1e-9 * f:
            break
    ssr, nobs = 0.0, 0
    res = []
    for fr, R, k in zip(frames, Rs, keep, strict=True):
        r, _, _ = _frame_system(R, fr.u, fr.xy, f, fr.xc_px, fr.yc_px)
        n = len(fr)
        dist = np.hypot(r[:n], r[n:])
        res.append(dist)
        ssr += float(np.sum(dist[k] ** 2))
        nobs += 2 * int(np.count_nonzero(k))
    dof = nobs - 3 * len(frames) - 1
    return f, Rs, S, ssr, dof, res


def joint_focal_fit(frames: list[FrameStars], focal0: float | None = None, *,
                    reject_k: float = 4.0, reject_floor_px: float = 0.6,
                    iterations: int = 20) -> JointFocal:
    """One focal length and one rotation per frame from the stars of ``frames``.

    Minimises ``sum |project(R_k u, f) - xy|^2`` over all used stars of all frames (principal
    point fixed at each frame's ``xc_px, yc_px``), starting from each frame's calibrated R and
    ``focal0`` (default: the median of the frames' ``focal_px``). Between fits, stars whose
    reprojection distance exceeds ``max(reject_k * 1.4826 * median, reject_floor_px)`` are
    dropped (the median over all kept stars), until the set is stable.

    Raises
    ------
    ValueError
        No frames, or too few stars for the parameters.
    """
    if not frames:
        raise ValueError("joint_focal_fit: no frames")
    f0 = float(np.median([fr.focal_px for fr in frames]) if focal0 is None else focal0)
    keep = [np.ones(len(fr), bool) for fr in frames]
    for _ in range(10):
        nobs = 2 * sum(int(k.sum()) for k in keep)
        if nobs <= 3 * len(frames) + 1 or any(k.sum() < 2 for k in keep):
            raise ValueError(f"joint_focal_fit: too few stars ({nobs // 2}) for "
                             f"{len(frames)} frames")
        f, Rs, S, ssr, dof, res = _solve(frames, keep, f0, iterations)
        kept = np.concatenate([d[k] for d, k in zip(res, keep, strict=True)])
        thr = max(reject_k * 1.4826 * float(np.median(kept)), reject_floor_px)
        new = [d <= thr for d in res]
        if all(np.array_equal(a, b) for a, b in zip(new, keep, strict=True)):
            break
        keep = new
    sigma = float(np.sqrt(ssr / dof / S)) if dof > 0 else float("nan")
    per_f, per_s = [], []
    for fr, k in zip(frames, keep, strict=True):
        if 2 * k.sum() > 4:
            fk, _, Sk, ssrk, dofk, _ = _solve([fr], [k], f, iterations)
            per_f.append(fk)
            per_s.append(float(np.sqrt(ssrk / dofk / Sk)) if dofk > 0 else np.nan)
        else:
            per_f.append(np.nan)
            per_s.append(np.nan)
    per_f, per_s = np.array(per_f), np.array(per_s)
    good = np.isfinite(per_f)
    scatter = (float(np.std(per_f[good], ddof=1) / np.sqrt(good.sum())) if good.sum() > 1
               else float("nan"))
    nkeep = sum(int(k.sum()) for k in keep)
    return JointFocal(
        focal_px=f, sigma_px=sigma, frame_scatter_px=scatter,
        rms_px=float(np.sqrt(ssr / nkeep)), stars=nkeep,
        rejected=sum(len(k) - int(k.sum()) for k in keep), frames=len(frames),
        frame_focal_px=per_f, frame_sigma_px=per_s,
        frame_ids=tuple(fr.frame_id for fr in frames), rotations=tuple(Rs))


# --------------------------------------------------------------------------------------------
# Per station
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class StationFocal:
    """Focal length of one station's camera refined from a night's calibrated frames.

    Attributes
    ----------
    station : str
    frames : int
        Calibrated frames used.
    pairs : FocalEstimate
        The paper's eq. 1 (``l / tan theta``) over the star pairs of every frame, pooled.
    pinhole : FocalEstimate
        :func:`pinhole_pair_focals` over the same pairs.
    joint : JointFocal
        :func:`joint_focal_fit`.
    calibrations_px : float
        The f the calibrations were made with (their median ``focal_px``).
    pair_frame : numpy.ndarray of int
        Index into ``joint.frame_ids`` of every pair value (for plots).
    """

    station: str
    frames: int
    pairs: FocalEstimate
    pinhole: FocalEstimate
    joint: JointFocal
    calibrations_px: float
    pair_frame: np.ndarray = field(repr=False, compare=False)

    def summary(self) -> dict:
        p = self.pairs.summary()
        p["frames"] = self.frames
        q = self.pinhole.summary()
        q["frames"] = self.frames
        return {"frames": self.frames, "calibrations_px": self.calibrations_px,
                "pairs": p, "pinhole_pairs": q, "joint": self.joint.summary()}


def refine_focal_from_frames(frames: list[FrameStars], **fit_kw) -> dict[str, StationFocal]:
    """:class:`StationFocal` per station of ``frames`` (see the module docstring)."""
    out = {}
    for st in sorted({fr.station for fr in frames}):
        mine = [fr for fr in frames if fr.station == st]
        paper, pin, idx = [], [], []
        for k, fr in enumerate(mine):
            paper.append(paper_pair_focals(fr.u, fr.xy))
            pin.append(pinhole_pair_focals(fr.u, fr.xy, fr.xc_px, fr.yc_px))
            idx.append(np.full(paper[-1].size, k))
        out[st] = StationFocal(
            station=st, frames=len(mine), pairs=summarise(np.concatenate(paper)),
            pinhole=summarise(np.concatenate(pin)), joint=joint_focal_fit(mine, **fit_kw),
            calibrations_px=float(np.median([fr.focal_px for fr in mine])),
            pair_frame=np.concatenate(idx))
    return out


# --------------------------------------------------------------------------------------------
# Figure
# --------------------------------------------------------------------------------------------

def plot_station_focal(result: StationFocal, path: str | os.PathLike, *,
                       manifest_px: float | None = None, truth_px: float | None = None,
                       title: str | None = None) -> Path:
    """PNG like the paper's Fig. 3: the pair values of all frames and their median (top), the
    single-frame least-squares values with the joint estimate (bottom). Written atomically."""
    r = result
    fig = Figure(figsize=(9.0, 7.0), dpi=100)
    top, bottom = fig.subplots(2, 1, gridspec_kw={"height_ratios": (3, 2)})
    v = r.pairs.values
    top.plot(np.arange(1, v.size + 1), v, ".", ms=1.5, color="tab:blue", alpha=0.5,
             label=f"star pairs, eq. 1 ({v.size} pairs, {r.frames} frames)")
    top.axhline(r.pairs.median_px, color="tab:red", lw=1.2,
                label=f"median {r.pairs.median_px:,.2f} px")
    top.axhline(r.pinhole.median_px, color="tab:orange", lw=1.0, ls="--",
                label=f"pinhole pairs median {r.pinhole.median_px:,.2f} px")
    lo, hi = np.percentile(v, [1, 99])
    pad = 0.3 * (hi - lo)
    top.set_ylim(lo - pad, hi + pad)
    top.set_xlabel("star pair index (frames in order)")
    top.set_ylabel("f(i, j) [px]")
    top.set_title(title or f"Focal distances from the star pairs of calibrated frames "
                           f"({r.station})")
    ff, fs = r.joint.frame_focal_px, r.joint.frame_sigma_px
    k = np.arange(1, ff.size + 1)
    bottom.errorbar(k, ff, yerr=fs, fmt="o", ms=3, color="tab:blue", label="single frame LSQ")
    j = r.joint
    bottom.axhspan(j.focal_px - j.sigma_px, j.focal_px + j.sigma_px, color="tab:green",
                   alpha=0.25)
    bottom.axhline(j.focal_px, color="tab:green", lw=1.2,
                   label=f"joint LSQ {j.focal_px:,.2f} +/- {j.sigma_px:.2f} px")
    for value, colour, label in ((manifest_px, "tab:gray", "manifest"),
                                 (truth_px, "black", "truth")):
        if value is not None and np.isfinite(value):
            for ax in (top, bottom):
                ax.axhline(value, color=colour, lw=1.0, ls=":",
                           label=f"{label} {value:,.2f} px" if ax is bottom or
                           label == "truth" else None)
    bottom.set_xlabel("frame")
    bottom.set_ylabel("f [px]")
    for ax in (top, bottom):
        ax.ticklabel_format(axis="y", useOffset=False, style="plain")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    with atomic_write(path, "wb") as fh:
        fh.write(buf.getvalue())
    return Path(path)

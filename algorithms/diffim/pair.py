"""Differencing one stereo pair, independent of the archive (paper Sec. 5, 8).

:func:`difference_pair` registers the two frames on their common stars, builds each side's
background (the other frame warped, or this station's earlier frames) and detects the
candidates on both sides; its row says what went wrong when it did.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from schemas import get_artifact

from .analysis import detect_side, running_background, stereo_background
from .config import DifferenceConfig
from .registration import RegistrationError, common_stars, fit_registration

__all__ = ["PairInputs", "difference_pair", "PAIR_COLUMNS", "CANDIDATE_COLUMNS"]

PAIR_COLUMNS = get_artifact("difference_pairs").schema.names
CANDIDATE_COLUMNS = get_artifact("candidates").schema.names


@dataclass
class PairInputs:
    """What one pair needs, read from the archive (:func:`stages._pair_inputs.pair_inputs`).

    ``images[side]`` is the frame or None (unreadable: ``errors[side]``); ``stars[frame_id]``
    the matched stars of every frame involved; ``history[side]`` the earlier frames
    ``[(frame_id, image), ...]`` newest first (running average only).
    """

    pair: dict
    images: dict
    errors: dict
    calibrated: dict  # side -> (ok, reason)
    stars: dict
    history: dict
    saturation: dict = field(default_factory=dict)  # side -> the view's level (None: type's)


def _no_candidates() -> pd.DataFrame:
    """An empty ``candidates`` table (a copy of one made once: 0.4 ms saved a pair)."""
    return _NO_CANDIDATES.copy()


_NO_CANDIDATES = pd.DataFrame(columns=CANDIDATE_COLUMNS)


def _pair_row(pair: dict, mode: str, transform: str) -> dict:
    return {"pair_id": pair["pair_id"], "left_frame": pair.get("left_frame"),
            "right_frame": pair.get("right_frame"), "status": "ok", "reason": None,
            "mode": mode, "transform": transform, "scale": np.nan, "angle_deg": np.nan,
            "tx_px": np.nan, "ty_px": np.nan, "transform_rms_px": np.nan, "stars_common": 0,
            "n_left": -1, "n_right": -1, "needs_rematch": False}


def _register(stars: dict, src_frame: str, dst_frame: str, cfg: DifferenceConfig):
    """(Registration or None, problem status, reason) for src -> dst frame pixels."""
    ids, src, dst = common_stars(stars[src_frame], stars[dst_frame])
    if len(ids) < cfg.min_common_stars:
        return None, "too_few_stars", (f"{len(ids)} matched stars common to {src_frame} and "
                                       f"{dst_frame} (need {cfg.min_common_stars})")
    try:
        reg = fit_registration(src, dst, cfg.transform)
    except RegistrationError as exc:
        return None, "too_few_stars", str(exc)
    if reg.n_used < cfg.min_common_stars:
        return reg, "poor_registration", (f"only {reg.n_used} of {reg.n_common} common stars "
                                          "agree on a transform")
    if reg.rms_px > cfg.max_transform_rms_px:
        return reg, "poor_registration", (f"star transform {src_frame} -> {dst_frame} leaves "
                                          f"{reg.rms_px:.2f} px rms (limit "
                                          f"{cfg.max_transform_rms_px:g} px)")
    if abs(reg.transform.scale - 1.0) > cfg.max_scale_deviation and not cfg.allow_size_mismatch:
        return reg, "poor_registration", (f"star transform scale {reg.transform.scale:.5f} "
                                          f"(limit |scale - 1| <= {cfg.max_scale_deviation:g})")
    return reg, None, None


def _candidates(results: dict, pair_id: str, frames: dict) -> pd.DataFrame:
    """The sides' objects as rows of ``candidates`` (pair, side and frame ids in front)."""
    objects = [res.objects for res in results.values()]
    if not any(len(o) for o in objects):
        return _no_candidates()
    out = pd.concat(objects, ignore_index=True)
    sides = [side for side, res in results.items() for _ in range(len(res.objects))]
    out.insert(0, "frame_id", [frames[side] for side in sides])
    out.insert(0, "side", sides)
    out.insert(0, "pair_id", [pair_id] * len(sides))
    return out if list(out.columns) == CANDIDATE_COLUMNS else out[CANDIDATE_COLUMNS]


def _side_params(params: DifferenceConfig, inp: PairInputs, side: str) -> DifferenceConfig:
    """The frame's own saturation level (its file's or its station's, in the view) unless the
    configuration sets one."""
    level = inp.saturation.get(side)
    if params.saturation_dnu > 0 or level is None:
        return params
    return replace(params, saturation_dnu=float(level))


def difference_pair(inp: PairInputs, cfg: DifferenceConfig, *, keep_images: bool = False
                    ) -> tuple[dict, pd.DataFrame, dict]:
    """Difference one pair: (its ``difference_pairs`` row, its candidates, per-side details).

    Pure given the inputs; never raises for bad data (the row says what went wrong).
    """
    cfg.validate()
    pair = inp.pair
    row = _pair_row(pair, cfg.mode, cfg.transform)
    frames = {"left": pair.get("left_frame"), "right": pair.get("right_frame")}
    results: dict = {}
    kw = dict(min_pixels=cfg.min_pixels, merge_distance_px=cfg.merge_distance_px,
              edge_reach_px=cfg.edge_reach_px, keep_images=keep_images)

    def fail(status, reason):
        row.update(status=status, reason=reason)
        return row, _no_candidates(), results

    both = frames["left"] is not None and frames["right"] is not None
    # the left -> right star transform, when there is a pair to register
    reg = None
    if both and all(inp.calibrated[s][0] for s in ("left", "right")):
        reg, problem, why = _register(inp.stars, frames["left"], frames["right"], cfg)
        if reg is not None:
            t = reg.transform
            row.update(scale=t.scale, angle_deg=float(np.degrees(t.angle_rad)), tx_px=t.tx,
                       ty_px=t.ty, transform_rms_px=reg.rms_px, stars_common=reg.n_used)
    else:
        problem = why = None

    if cfg.mode == "stereo":
        failure = _stereo_sides(inp, cfg, frames, both, reg, problem, why, kw, results)
        if failure:
            return fail(*failure)
    else:
        reasons = _history_sides(inp, cfg, frames, kw, results)
        if not results:
            return fail("no_history", "; ".join(reasons) or "no frame")
        if reasons:
            row.update(status="partial", reason="; ".join(reasons))
    return _pair_tables(row, results, pair["pair_id"], frames, cfg)


def _stereo_sides(inp: PairInputs, cfg: DifferenceConfig, frames: dict, both: bool, reg,
                  problem, why, kw: dict, results: dict) -> tuple[str, str] | None:
    """Detect both sides of a stereo pair, each against the other warped onto it (into
    ``results``); returns (status, reason) if the pair cannot be differenced."""
    if inp.pair.get("status") != "paired" or not both:
        return ("not_paired", f"pairing status {inp.pair.get('status')!r}: "
                              f"{inp.pair.get('reason') or 'no second frame'}")
    for side in ("left", "right"):
        if not inp.calibrated[side][0]:
            return ("calibration_failed", f"{side} frame {frames[side]}: "
                                          f"{inp.calibrated[side][1]}")
    for side in ("left", "right"):
        if inp.images[side] is None:
            return ("frame_error", f"{side} frame {frames[side]}: {inp.errors[side]}")
    if problem:
        return (problem, why)
    L, R = inp.images["left"], inp.images["right"]
    if L.shape != R.shape and not cfg.allow_size_mismatch:
        return ("size_mismatch", f"left frame {L.shape[1]}x{L.shape[0]} px, right "
                                 f"frame {R.shape[1]}x{R.shape[0]} px")
    if L.dtype != R.dtype:
        common = np.result_type(L.dtype, R.dtype, np.float32)
        L, R = L.astype(common), R.astype(common)
    lr = reg.transform.matrix
    rl = reg.transform.inverse().matrix
    for side, fg, other, m in (("left", L, R, lr), ("right", R, L, rl)):
        p = _side_params(cfg, inp, side)
        bg, region = stereo_background(other, m, fg.shape, p)
        results[side] = detect_side(fg, bg, region, p, **kw)
    return None


def _history_sides(inp: PairInputs, cfg: DifferenceConfig, frames: dict, kw: dict,
                   results: dict) -> list[str]:
    """Detect each side against this station's earlier frames (into ``results``); returns
    why a side could not be differenced."""
    reasons = []
    for side in ("left", "right"):
        fid = frames[side]
        if fid is None:
            continue
        if inp.images[side] is None:
            reasons.append(f"{side} frame {fid}: {inp.errors[side]}")
            continue
        if not inp.calibrated[side][0]:
            reasons.append(f"{side} frame {fid}: {inp.calibrated[side][1]}")
            continue
        fg = inp.images[side]
        history, skipped = [], []
        for k, (hid, himg) in enumerate(inp.history.get(side, [])):
            hreg, hprob, hwhy = _register(inp.stars, fid, hid, cfg)
            if hprob or himg is None:
                skipped.append(f"{hid} ({hwhy or 'unreadable'})")
                continue
            weight = cfg.history_alpha * (1.0 - cfg.history_alpha) ** k
            history.append((himg, hreg.transform.matrix, weight))
        if not history:
            reasons.append(f"{side} frame {fid}: no usable earlier frame"
                           + (f" ({'; '.join(skipped)})" if skipped else ""))
            continue
        p = _side_params(cfg, inp, side)
        bg, region = running_background(history, fg.shape, fg.dtype, p,
                                        cfg.history_combine)
        results[side] = detect_side(fg, bg, region, p, **kw)
    return reasons


def _pair_tables(row: dict, results: dict, pair_id: str, frames: dict, cfg: DifferenceConfig
                 ) -> tuple[dict, pd.DataFrame, dict]:
    """The pair's row, its candidates and details, once its sides are detected; a side with
    too many candidates marks the pair for the rematch stage instead."""
    for side, res in results.items():
        row[f"n_{side}"] = len(res.objects)
    crowded = {s: len(r.objects) for s, r in results.items()
               if len(r.objects) > cfg.max_candidates}
    if crowded:
        row.update(status="too_many_candidates", needs_rematch=True, reason=(
            ", ".join(f"{n} candidates on the {s} side" for s, n in crowded.items())
            + f" (limit {cfg.max_candidates}): the star match is presumably wrong; star "
              "matching must re-initialise these frames (cold search), then re-run (the "
              "rematch stage does, once)"))
        return row, _no_candidates(), results
    cands = _candidates(results, pair_id, frames)
    return row, cands, results



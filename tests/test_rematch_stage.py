"""The ``rematch`` stage: a pair with too many candidates is star-matched again cold and
differenced once more; triangulation and predictions use the retried result (paper Sec. 5).

On copies of the simulated small night, calibrated by the real calibrate stage; one frame's
calibration is made deliberately wrong (its R turned and its star matches moved by 12 px, as
a warm match stuck on the wrong peak would leave them), so that its pair's stars no longer
align and differencing finds too many candidates.
"""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pandas as pd
import pytest
from _truth_calibration import score_candidates

from algorithms.astrometry import CalibrateConfig
from pipelines.runner import run_stage, stage_order
from schemas import Archive, read_raw_frame, read_table, write_raw_frame, write_table
from stages import STAGES
from stages.difference import DifferenceConfig
from stages.rematch import RETRY_RUN_ID, RematchConfig, RematchStage
from stages.rematch.config import PARTS

BAD = "marisel-00003"
BAD_PAIR = "feleacu-00003__marisel-00003"
SHIFT_PX = 12.0


@pytest.fixture(scope="module")
def calibrated(small_night, tmp_path_factory):
    """The small night with pair, catalog and calibrate run (do not modify: copy it)."""
    src, night = small_night
    arch = Archive(tmp_path_factory.mktemp("rematch") / "archive")
    shutil.copytree(src.night_dir(night), arch.night_dir(night))
    for name in ("pair", "catalog", "calibrate"):
        run_stage(STAGES[name](), arch, night)
    return arch, night


def _copy(calibrated, dest) -> tuple[Archive, str]:
    arch, night = calibrated
    out = Archive(dest)
    shutil.copytree(arch.night_dir(night), out.night_dir(night))
    return out, night


def _spoil(arch: Archive, night: str, frame: str = BAD) -> pd.Series:
    """Make ``frame``'s calibration wrong by SHIFT_PX in x; returns its true row."""
    cal = read_table("calibrations", arch.path("calibrations", night=night)).to_pandas()
    matches = read_table("star_matches", arch.path("star_matches", night=night)).to_pandas()
    i = cal.index[cal.frame_id == frame][0]
    good = cal.loc[i].copy()
    R = good[[f"r{a}{b}" for a in (1, 2, 3) for b in (1, 2, 3)]].to_numpy(float).reshape(3, 3)
    a = SHIFT_PX / good.focal_px  # x = f cx/cz: turning the camera about its y axis moves x
    turn = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0,
                                                                     np.cos(a)]])
    for k, v in enumerate((turn @ R).ravel()):
        cal.loc[i, f"r{k // 3 + 1}{k % 3 + 1}"] = v
    cal.loc[i, "dx_px"] += SHIFT_PX
    m = matches.frame_id == frame
    for col in ("x_pred_px", "x_px", "x_fit_px"):
        matches.loc[m, col] += SHIFT_PX
    write_table("calibrations", cal, arch.path("calibrations", night=night))
    write_table("star_matches", matches, arch.path("star_matches", night=night))
    return good


def _final(arch, night, name):
    return read_table(name, arch.path(name, night=night)).to_pandas()


def _angle_arcsec(row_a, row_b) -> float:
    cols = [f"r{a}{b}" for a in (1, 2, 3) for b in (1, 2, 3)]
    Ra = np.asarray(row_a[cols], float).reshape(3, 3)
    Rb = np.asarray(row_b[cols], float).reshape(3, 3)
    c = (np.trace(Ra @ Rb.T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))) * 3600.0)


def test_rematch_runs_after_difference_and_before_the_consumers():
    order = [s.name for s in stage_order()]
    assert order.index("difference") < order.index("rematch")
    assert order.index("rematch") < min(order.index(n) for n in ("triangulate", "predict",
                                                                 "report"))
    # its parameters are calibrate's and difference's, with their defaults
    cfg = RematchConfig()
    assert cfg.calibrate_cold_range_px == 300.0 and cfg.difference_max_candidates == 30


def test_rematch_config_holds_every_calibrate_and_difference_parameter_once_in_order():
    """A parameter added to CalibrateConfig or DifferenceConfig must be added to
    RematchConfig too (a field naming it), with its default and doc, or the retry ignores it."""
    expected = [(prefix + f.name, f.default, f"({cls.__name__}) {f.metadata['doc']}")
                for prefix, cls in PARTS for f in dataclasses.fields(cls)]
    got = [(f.name, f.default, f.metadata["doc"]) for f in dataclasses.fields(RematchConfig)]
    assert got == expected


def test_rematch_config_gives_the_retry_the_parameters_set_on_it():
    cfg = RematchConfig(calibrate_cold_range_px=150.0, difference_max_candidates=3)
    assert cfg.calibrate_config() == CalibrateConfig(cold_range_px=150.0)
    assert cfg.difference_config() == DifferenceConfig(max_candidates=3)


def test_a_wrong_calibration_is_retried_cold_and_the_pair_is_ranged(calibrated, tmp_path):
    arch, night = _copy(calibrated, tmp_path / "a")
    true_row = _spoil(arch, night)
    run_stage(STAGES["difference"](), arch, night)
    first = _final(arch, night, "difference_pairs").set_index("pair_id")
    assert first.loc[BAD_PAIR, "status"] == "too_many_candidates"
    assert first.loc[BAD_PAIR, "needs_rematch"]
    assert (first.drop(BAD_PAIR).status == "ok").all()

    for name in ("rematch", "predict", "triangulate", "report"):
        run_stage(STAGES[name](), arch, night)
    dp = _final(arch, night, "difference_pairs_final").set_index("pair_id")
    assert len(dp) == len(first)
    row = dp.loc[BAD_PAIR]
    assert row.retried and row.status == "ok" and not row.needs_rematch
    assert row.first_status == "too_many_candidates" and "cold star re-match" in row.reason
    assert row.n_left >= 1 and row.n_right >= 1
    others = dp.drop(BAD_PAIR)
    assert not others.retried.any() and (others.first_status == others.status).all()

    # both frames re-matched cold; the spoilt one is back on its true R
    cal = _final(arch, night, "calibrations_final").set_index("frame_id")
    cal0 = _final(arch, night, "calibrations").set_index("frame_id")
    assert set(cal.index) == set(cal0.index)
    redone = cal[cal.run_id == RETRY_RUN_ID]
    assert set(redone.index) == {BAD, "feleacu-00003"}
    assert (redone.status == "ok").all() and redone["mode"].isin(["cold", "asterism"]).all()
    assert _angle_arcsec(cal.loc[BAD], true_row) < 1.0
    assert _angle_arcsec(cal0.loc[BAD], true_row) > 20.0  # ~12 px x 2.5 "/px x 2 (binned)
    same = cal.drop(redone.index)
    assert np.allclose(same.r11.to_numpy(), cal0.loc[same.index].r11.to_numpy())
    sm = _final(arch, night, "star_matches_final")
    assert (sm[sm.frame_id == BAD].x_px.notna().sum()) >= 6

    # the retried pair's candidates include the satellite, on both sides
    cands = _final(arch, night, "candidates_final")
    truth = _final(arch, night, "truth_objects")
    streaks, _ = score_candidates(cands[cands.pair_id == BAD_PAIR],
                                  truth[truth.pair_id == BAD_PAIR])
    assert streaks.visible.all() and streaks.detected.all()

    # triangulation used the retried calibration and candidates
    tp = _final(arch, night, "triangulation_pairs").set_index("pair_id")
    assert tp.loc[BAD_PAIR, "status"] == "ok" and tp.loc[BAD_PAIR, "n_detections"] >= 1
    assert "too_many_candidates at first" in tp.loc[BAD_PAIR, "reason"]
    det = _final(arch, night, "detections")
    d = det[det.pair_id == BAD_PAIR]
    t = truth[truth.pair_id == BAD_PAIR].iloc[0]
    assert len(d) == 1 and d.iloc[0].object_id == t.object_id
    assert abs(d.iloc[0].range_left_km - t.range_left_km) < 200.0  # binned pixels: 2x coarser
    pred = _final(arch, night, "predictions")
    assert pred[pred.pair_id == BAD_PAIR].in_right.all()


def test_a_retry_that_cannot_match_ends_as_calibration_failed(calibrated, tmp_path):
    arch, night = _copy(calibrated, tmp_path / "b")
    _spoil(arch, night)
    # the frame is blank as well: its cold re-match finds no stars
    path = arch.path("raw_frame", night=night, station="marisel", frame=BAD)
    img, hdr = read_raw_frame(path)
    rng = np.random.default_rng(0)
    write_raw_frame(path, rng.poisson(5.0, img.shape).astype(img.dtype), hdr)
    for name in ("difference", "rematch", "predict", "triangulate"):
        run_stage(STAGES[name](), arch, night)
    dp = _final(arch, night, "difference_pairs_final").set_index("pair_id")
    row = dp.loc[BAD_PAIR]
    assert row.first_status == "too_many_candidates" and row.retried
    assert row.status == "calibration_failed" and BAD in row.reason
    cal = _final(arch, night, "calibrations_final").set_index("frame_id")
    assert cal.loc[BAD, "status"] == "no match" and cal.loc[BAD, "run_id"] == RETRY_RUN_ID
    tp = _final(arch, night, "triangulation_pairs").set_index("pair_id")
    assert tp.loc[BAD_PAIR, "status"] == "not_ranged"
    assert "calibration failed on the right frame" in tp.loc[BAD_PAIR, "reason"]
    assert len(_final(arch, night, "candidates_final").query("pair_id == @BAD_PAIR")) == 0


def test_one_retry_only_and_nothing_to_retry_copies_the_tables(calibrated, tmp_path):
    arch, night = _copy(calibrated, tmp_path / "c")
    # nothing to retry: the final tables are the first ones
    run_stage(STAGES["difference"](), arch, night)
    run_stage(RematchStage(), arch, night)
    dp = _final(arch, night, "difference_pairs_final")
    assert not dp.retried.any() and (dp.status == "ok").all()
    for first, final in (("calibrations", "calibrations_final"),
                         ("candidates", "candidates_final"),
                         ("star_matches", "star_matches_final")):
        pd.testing.assert_frame_equal(_final(arch, night, first), _final(arch, night, final))
    # a limit nothing can meet: each pair is retried once, then given up
    one = dict(max_candidates=0)
    run_stage(STAGES["difference"](DifferenceConfig(**one)), arch, night, force=True)
    run_stage(RematchStage(RematchConfig(difference_max_candidates=0)), arch, night,
              force=True)
    dp = _final(arch, night, "difference_pairs_final")
    assert dp.retried.all() and (dp.status == "too_many_candidates").all()
    assert dp.reason.str.contains("no further retry").all()
    assert len(_final(arch, night, "candidates_final")) == 0

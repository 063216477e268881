"""The predict, triangulate and report stages on a stand-in night (see triangulate_standin)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest
from triangulate_standin import evaluate, run_products, standin_night, write_standin_pairs

from pipelines.cli import main
from pipelines.runner import run_stage
from pipelines.simulate import get_scenario
from schemas import Archive, read_table
from stages.predict import PredictConfig, PredictStage
from stages.triangulate import TriangulateStage


def _t(archive, name, night):
    return read_table(name, archive.path(name, night=night)).to_pandas()


def test_standin_night_meets_the_acceptance_figures(standin_short_paper):
    archive, night = standin_short_paper
    ev = evaluate(archive, night)
    print(ev)
    assert ev["false"] == 0 and ev["unidentified"] == 0 and ev["misidentified"] == 0
    assert ev["MEO"]["rate"] >= 0.95
    assert ev["HEO"]["visible"] == 0 or ev["HEO"]["rate"] >= 0.85
    assert ev["MEO"]["mae_km"] <= 25
    assert np.isnan(ev["HEO"]["mae_km"]) or ev["HEO"]["mae_km"] <= 150
    for cls in ("MEO", "HEO"):
        assert np.isnan(ev[cls]["within_2sigma"]) or ev[cls]["within_2sigma"] >= 0.9


def test_detections_follow_the_contract(standin_short_paper):
    archive, night = standin_short_paper
    det = _t(archive, "detections", night)
    assert len(det) > 20
    assert (det.night == night).all()
    assert det.range_left_km.between(15000, 50000).all()
    assert (det.sigma_range_km > 0).all()
    assert (det.epipolar_dist_px <= 50).all()
    pos = det[["x_ecef_km", "y_ecef_km", "z_ecef_km"]].to_numpy()
    assert np.all(np.linalg.norm(pos, axis=1) > 20000)


def test_a_pair_whose_calibration_failed_is_not_ranged_with_the_reason(standin_short_paper):
    archive, night = standin_short_paper
    status = _t(archive, "triangulation_pairs", night)
    pairs = _t(archive, "pairs", night)
    assert set(status.pair_id) == set(pairs.pair_id)  # every pair accounted for
    bad = status[status.left_frame == "feleacu-00003"].iloc[0]
    assert bad.status == "not_ranged"
    assert "calibration failed on the left frame feleacu-00003" in bad.reason
    assert "too few stars" in bad.reason
    assert (status[status.pair_id != bad.pair_id].status == "ok").all()
    assert not (_t(archive, "detections", night).pair_id == bad.pair_id).any()


def test_predictions_agree_with_the_simulator(standin_short_paper):
    archive, night = standin_short_paper
    pred = _t(archive, "predictions", night)
    truth = _t(archive, "truth_objects", night)
    m = pred.merge(truth, on=["pair_id", "object_id"], suffixes=("", "_true"))
    assert len(m) >= 0.95 * len(truth)
    cal = m.pointing_left == "calibrated"
    assert np.nanmax(np.abs(m.x_left_px[cal] - m.left_xc[cal])) < 1e-3
    assert np.nanmax(np.abs(m.y_right_px - m.right_yc)) < 1e-3
    assert np.max(np.abs(m.range_left_km - m.range_left_km_true)) < 1e-3
    lt = m[["x_ecef_lt_km", "y_ecef_lt_km", "z_ecef_lt_km"]].to_numpy()
    lt_true = m[["x_ecef_lt_km_true", "y_ecef_lt_km_true", "z_ecef_lt_km_true"]].to_numpy()
    assert np.max(np.linalg.norm(lt - lt_true, axis=1)) < 1e-3
    # the pair with the failed calibration is predicted through the neighbouring frame
    assert (pred.pointing_left == "neighbour").any()


def test_prefilter_keeps_everything_a_brute_force_propagation_finds(standin_short_paper,
                                                                    tmp_path):
    archive, night = standin_short_paper
    copy = Archive(tmp_path / "a")
    shutil.copytree(archive.night_dir(night), copy.night_dir(night))
    run_stage(PredictStage(PredictConfig(block_pairs=1)), copy, night, force=True)
    fine = _t(copy, "predictions", night)
    coarse = _t(archive, "predictions", night)
    pd.testing.assert_frame_equal(fine, coarse)


def test_report_json_lists_the_objects(standin_short_paper, capsys):
    archive, night = standin_short_paper
    assert main(["--archive", str(archive.root), "report", night, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["false_detections"] == 0
    objs = {o["name"]: o for o in out["objects"]}
    assert len(objs) >= 5
    for o in objs.values():
        assert set(o) == {"object_id", "name", "class", "frames_visible", "frames_detected",
                          "detection_rate", "mean_predicted_range_km", "mean_error_km",
                          "mae_km"}
        assert o["class"] in ("MEO", "HEO", "GEO")
        assert 0 <= o["detection_rate"] <= 1
    html = archive.path("report_html", night=night).read_text()
    assert html.count("data:image/png;base64,") >= len(objs)
    assert "calibration failed on the left frame feleacu-00003" in html
    assert archive.path("report_objects_csv", night=night).read_text().startswith("object_id")
    assert main(["--archive", str(archive.root), "report", night]) == 0
    assert "false detections: 0" in capsys.readouterr().out


def test_reruns_write_identical_bytes(standin_short_paper, tmp_path):
    archive, night = standin_short_paper
    copy = Archive(tmp_path / "a")
    shutil.copytree(archive.night_dir(night), copy.night_dir(night))
    for stage in ("predict", "triangulate", "report"):
        shutil.rmtree(copy.stage_dir(night, stage))
    run_products(copy, night)
    for name in ("predictions", "detections", "triangulation_pairs", "triangulation_matches",
                 "report_objects", "report_frames", "report_html"):
        assert (copy.path(name, night=night).read_bytes()
                == archive.path(name, night=night).read_bytes()), name


def test_without_calibrations_or_candidates_every_pair_says_why(tmp_path):
    archive = Archive(tmp_path / "a")
    from triangulate_standin import simulate_truth_only

    simulate_truth_only(archive, get_scenario("small"), seed=2, night="bare")
    write_standin_pairs(archive, "bare")
    run_stage(TriangulateStage(), archive, "bare")
    status = _t(archive, "triangulation_pairs", "bare")
    assert (status.status == "not_ranged").all()
    assert status.reason.str.contains("no calibrations").all()
    assert len(_t(archive, "detections", "bare")) == 0


def test_small_night_standin_and_unpaired_frames(tmp_path):
    archive = standin_night(tmp_path / "a", get_scenario("small"), seed=3, night="small")
    pairs = _t(archive, "pairs", "small")
    extra = pairs.iloc[[0]].copy()
    extra["pair_id"], extra["status"] = "feleacu-09999__unpaired", "unpaired"
    extra["right_frame"], extra["reason"] = None, "no frame of the other station within 0.5 s"
    from schemas import write_table

    write_table("pairs", pd.concat([pairs, extra]), archive.path("pairs", night="small"))
    run_products(archive, "small")
    status = _t(archive, "triangulation_pairs", "small")
    row = status[status.pair_id == "feleacu-09999__unpaired"].iloc[0]
    assert row.status == "not_ranged" and row.reason.startswith("unpaired: no frame")
    ev = evaluate(archive, "small")
    assert ev["false"] == 0 and ev["MEO"]["rate"] >= 0.95


@pytest.mark.parametrize("dummy", [0])
def test_stages_are_registered_in_dependency_order(dummy):
    from pipelines.runner import stage_order
    from stages.base import STAGES

    names = [c.name for c in stage_order()]
    assert {"predict", "triangulate", "report"} <= set(STAGES)
    assert names.index("predict") < names.index("triangulate") < names.index("report")

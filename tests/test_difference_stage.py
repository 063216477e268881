"""The ``difference`` stage on a simulated night (inputs from the truth stand-in of
tests/_truth_calibration.py until the star matching stage lands)."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pandas as pd
import pytest
from _truth_calibration import score_candidates, truth_calibration, write_truth_calibration

from pipelines.runner import ArchiveIO, run_stage
from schemas import Archive, read_raw_frame, read_table, write_raw_frame, write_table
from stages.difference import DifferenceConfig, DifferenceStage
from stages.difference.diagnostics import write_pair_cutouts
from stages.pair import PairStage


def _night_copy(small_night, tmp_path) -> tuple[Archive, str]:
    archive, night = small_night
    root = tmp_path / "archive"
    shutil.copytree(archive.root, root)
    arch = Archive(root)
    run_stage(PairStage(), arch, night)
    return arch, night


@pytest.fixture(scope="module")
def stereo_run(small_night, tmp_path_factory):
    arch, night = _night_copy(small_night, tmp_path_factory.mktemp("diff-stereo"))
    write_truth_calibration(arch, night)
    run_stage(DifferenceStage(), arch, night)
    return arch, night


def _read(arch, night, truth_arch=None):
    pairs = read_table("difference_pairs", arch.path("difference_pairs", night=night))
    cands = read_table("candidates", arch.path("candidates", night=night))
    truth_arch = truth_arch or arch
    truth = read_table("truth_objects", truth_arch.path("truth_objects", night=night))
    return pairs.to_pandas(), cands.to_pandas(), truth.to_pandas()


def test_every_streak_found_on_both_sides_and_little_else(stereo_run):
    arch, night = stereo_run
    pairs, cands, truth = _read(arch, night)
    assert (pairs.status == "ok").all() and len(pairs) == 10
    assert not pairs.needs_rematch.any()
    assert (pairs["transform"] == "similarity").all() and (pairs["mode"] == "stereo").all()
    # the two focal lengths differ by 0.08 %: the similarity's scale sees it
    assert np.allclose(pairs.scale, 79839.60 / 79772.22, atol=1e-4)
    assert (pairs.transform_rms_px < 0.3).all()
    streaks, scored = score_candidates(cands, truth)
    vis = streaks[streaks.visible]
    assert len(vis) == 20 and vis.detected.all()
    assert (vis.angle_err_deg.abs() < 1.0).all()
    assert (vis.centroid_err_px < 1.0).all()
    false = scored[~scored.is_satellite].groupby(["pair_id", "side"]).size()
    per_frame = false.reindex(pd.MultiIndex.from_product([pairs.pair_id, ["left", "right"]]),
                              fill_value=0)
    assert per_frame.median() <= 3
    assert (pairs.n_left == cands[cands.side == "left"].groupby("pair_id").size()
            .reindex(pairs.pair_id, fill_value=0).to_numpy()).all()


def test_rerun_gives_identical_bytes(stereo_run, tmp_path):
    arch, night = stereo_run
    before = {k: arch.path(k, night=night).read_bytes() for k in ("candidates",
                                                                   "difference_pairs")}
    out = Archive(tmp_path / "again")
    run_stage(DifferenceStage(), arch, night, out=out, record=False)
    for k, data in before.items():
        assert out.path(k, night=night).read_bytes() == data


def test_bad_pairs_get_a_status_and_the_night_goes_on(small_night, tmp_path):
    arch, night = _night_copy(small_night, tmp_path)
    cal, matches = truth_calibration(arch, night, fail={"marisel-00001": "no match"})
    # pair 2: the right frame's stars are scrambled (a wrong match): poor registration
    bad = matches.frame_id == "marisel-00002"
    rng = np.random.default_rng(0)
    matches.loc[bad, "x_px"] += rng.normal(0, 5.0, bad.sum())
    # pair 3: too few stars in common
    few = matches.index[matches.frame_id == "feleacu-00003"][3:]
    matches = matches.drop(few)
    write_table("calibrations", cal, arch.path("calibrations", night=night))
    write_table("star_matches", matches, arch.path("star_matches", night=night))
    # pair 4: the right frame is smaller; pair 5: the left frame is unreadable
    path = arch.path("raw_frame", night=night, station="marisel", frame="marisel-00004")
    img, hdr = read_raw_frame(path)
    write_raw_frame(path, np.ascontiguousarray(img[:700, :1000]), hdr)
    arch.path("raw_frame", night=night, station="feleacu", frame="feleacu-00005").write_bytes(
        b"SIMPLE  = garbage")
    run_stage(DifferenceStage(DifferenceConfig(max_candidates=30)), arch, night)
    pairs, cands, _ = _read(arch, night)
    status = dict(zip(pairs.pair_id.str[:13], pairs.status, strict=True))
    assert status["feleacu-00001"] == "calibration_failed"
    assert status["feleacu-00002"] == "poor_registration"
    assert status["feleacu-00003"] == "too_few_stars"
    assert status["feleacu-00004"] == "size_mismatch"
    assert status["feleacu-00005"] == "frame_error"
    assert [s for k, s in status.items() if k not in {f"feleacu-0000{i}" for i in range(1, 6)}
            ] == ["ok"] * 5
    assert pairs[pairs.status != "ok"].reason.str.len().min() > 10
    assert "marisel-00001" in pairs.set_index("status").reason["calibration_failed"]
    assert set(cands.pair_id.str[:13]) == {f"feleacu-0000{i}" for i in (0, 6, 7, 8, 9)}


def test_too_many_candidates_mark_the_pair_for_rematching(stereo_run, tmp_path):
    arch, night = stereo_run
    out = Archive(tmp_path / "out")
    run_stage(DifferenceStage(DifferenceConfig(max_candidates=0)), arch, night, out=out,
              record=False)
    pairs, cands, _ = _read(out, night, arch)
    assert (pairs.status == "too_many_candidates").all() and pairs.needs_rematch.all()
    assert "re-initialise" in pairs.reason.iloc[0] and len(cands) == 0
    assert (pairs.n_left >= 1).all()


def test_running_average_mode_detects_with_one_station(small_night, tmp_path):
    arch, night = _night_copy(small_night, tmp_path)
    # the right station lost frames 6-9: those left frames are unpaired, a single station
    for i in range(6, 10):
        arch.path("raw_frame", night=night, station="marisel",
                  frame=f"marisel-0000{i}").unlink()
    run_stage(PairStage(), arch, night, force=True)
    write_truth_calibration(arch, night)
    cfg = DifferenceConfig(mode="running_average")
    run_stage(DifferenceStage(cfg), arch, night)
    pairs, cands, truth = _read(arch, night)
    assert (pairs["mode"] == "running_average").all()
    by = pairs.set_index("pair_id")
    assert by.loc["feleacu-00000__marisel-00000", "status"] == "no_history"
    assert "no usable earlier frame" in by.loc["feleacu-00000__marisel-00000", "reason"]
    assert set(by.status) <= {"ok", "no_history"}
    single = [f"feleacu-0000{i}__unpaired" for i in range(6, 10)]
    assert (by.loc[single, "status"] == "ok").all() and (by.loc[single, "n_right"] == -1).all()
    # score the single-station frames against the truth of their (lost) pair
    cands = cands.assign(pair_id=cands.pair_id.str.replace("__unpaired", "", regex=False))
    truth = truth.assign(pair_id=truth.pair_id.str.replace(r"__marisel-0000[6-9]", "",
                                                           regex=True))
    streaks, scored = score_candidates(cands, truth)
    had_history = streaks[streaks.visible & (streaks.pair_id != "feleacu-00000__marisel-00000")]
    left = had_history[had_history.side == "left"]
    assert len(left) == 9 and left.detected.all()
    assert (left.centroid_err_px < 1.0).all()
    assert (~scored.is_satellite).sum() <= 3 * len(pairs)


def test_diagnostic_cutouts(stereo_run, tmp_path):
    arch, night = stereo_run
    io = ArchiveIO(DifferenceStage(), arch, night)
    paths = write_pair_cutouts(io, "feleacu-00003__marisel-00003", tmp_path / "cut",
                               extra_points={"left": [(100.0, 100.0)]})
    names = {p.name for p in paths}
    assert {"feleacu-00003__marisel-00003-left-blob000.png",
            "feleacu-00003__marisel-00003-left-point000.png",
            "feleacu-00003__marisel-00003-right-blob000.png"} <= names
    img = cv2.imread(str(sorted(paths)[0]))
    assert img is not None and img.shape[0] == 96 * 3 and img.shape[1] > 4 * 96 * 3

"""Pairing by mid-exposure time: every frame is paired or recorded with its reason."""

from __future__ import annotations

import shutil

import pandas as pd
import pytest

from pipelines.runner import run_stage
from schemas import Archive, read_table
from stages.pair import PairConfig, PairStage, pair_frames


def _frames(ids, seconds, region="R1"):
    t0 = pd.Timestamp("2012-10-22T22:00:00", tz="UTC")
    return pd.DataFrame({"frame_id": ids, "region": region,
                         "t_mid": [t0 + pd.Timedelta(seconds=s) for s in seconds]})


def test_frames_within_tolerance_pair_one_to_one():
    out = pair_frames(_frames(["a", "b", "c"], [0, 8, 16]),
                      _frames(["x", "y", "z"], [0.1, 8.4, 16.9]), 0.5)
    paired = out[out.status == "paired"]
    assert list(paired.pair_id) == ["a__x", "b__y"]
    assert paired.dt_s.tolist() == pytest.approx([0.1, 0.4])
    unpaired = out[out.status == "unpaired"].set_index("pair_id")
    assert set(unpaired.index) == {"c__unpaired", "unpaired__z"}
    assert "nearest 0.900 s" in unpaired.loc["c__unpaired", "reason"]


def test_the_closest_candidate_wins():
    out = pair_frames(_frames(["a", "b"], [0, 0.6]), _frames(["x"], [0.45]), 0.5)
    assert list(out[out.status == "paired"].pair_id) == ["b__x"]


def test_frames_of_different_regions_do_not_pair():
    out = pair_frames(_frames(["a"], [0]), _frames(["x"], [0.1], region="R2"), 0.5)
    assert set(out.status) == {"unpaired"}


def test_pair_mid_time_is_the_mean_of_both_mid_exposures():
    out = pair_frames(_frames(["a"], [0]), _frames(["x"], [0.2]), 0.5)
    assert out.t_mid.iloc[0] == pd.Timestamp("2012-10-22T22:00:00.1", tz="UTC")


def test_stage_pairs_a_simulated_night_and_records_a_corrupt_frame(small_night, tmp_path):
    src, night = small_night
    archive = Archive(tmp_path / "a")
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    bad = archive.path("raw_frame", night=night, station="marisel", frame="marisel-00003")
    bad.write_bytes(bad.read_bytes()[:5000])
    run_stage(PairStage(), archive, night)
    table = read_table("pairs", archive.path("pairs", night=night)).to_pandas()
    assert (table.status == "paired").sum() == 9
    invalid = table[table.status == "invalid"]
    assert list(invalid.right_frame) == ["marisel-00003"]
    assert "marisel-00003.fits" in invalid.reason.iloc[0]
    assert list(table[table.status == "unpaired"].left_frame) == ["feleacu-00003"]
    assert set(table.left_station) == {"feleacu"}


def test_tolerance_is_a_parameter(small_night, tmp_path):
    src, night = small_night
    archive = Archive(tmp_path / "a")
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    run_stage(PairStage(PairConfig(tolerance_s=0.0001)), archive, night)
    table = read_table("pairs", archive.path("pairs", night=night)).to_pandas()
    assert (table.status == "paired").sum() == 10  # simulated clocks agree exactly

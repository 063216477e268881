"""Calibrate stage options: the starting focal length, and runs cut for parallel work."""

from __future__ import annotations

import dataclasses
import shutil

import pytest

from pipelines.runner import run_stage
from schemas import Archive, read_table, write_manifest
from stages.catalog.stage import CatalogStage
from stages.starmatch import CalibrateConfig, CalibrateStage


@pytest.fixture
def night_with_refined_focal(small_night, tmp_path):
    src, night = small_night
    archive = Archive(tmp_path / "a")
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    m = archive.manifest(night)
    refined = tuple(dataclasses.replace(s, camera=dataclasses.replace(
        s.camera, focal_px=round(s.camera.focal_px * 1.0002, 2))) for s in m.stations)
    write_manifest(archive.path("night_manifest", night=night),
                   dataclasses.replace(m, stations=refined))
    run_stage(CatalogStage(), archive, night)
    return archive, night, {s.id: s.camera.focal_px for s in refined}


def _focal(archive, night):
    cal = read_table("calibrations", archive.path("calibrations", night=night)).to_pandas()
    ok = cal[cal.status == "ok"]
    assert len(ok) >= 18
    return ok.groupby("station").focal_px.agg(["min", "max"])


def test_calibration_uses_the_manifest_focal_length(night_with_refined_focal):
    archive, night, refined = night_with_refined_focal
    run_stage(CalibrateStage(), archive, night)
    focal = _focal(archive, night)
    for station, f in refined.items():
        assert focal.loc[station, "min"] == focal.loc[station, "max"] == pytest.approx(f)


def test_calibration_can_start_from_the_frame_headers(night_with_refined_focal, small_night):
    archive, night, refined = night_with_refined_focal
    run_stage(CalibrateStage(CalibrateConfig(focal_source="header")), archive, night)
    truth = small_night[0].manifest(night)
    for station, row in _focal(archive, night).iterrows():
        assert row["min"] == pytest.approx(truth.station(station).camera.focal_px)


def test_long_runs_are_cut_so_they_spread_over_workers(small_night):
    from pipelines.stage_io import ReadOnlyIO

    archive, night = small_night
    stage = CalibrateStage(CalibrateConfig(max_run_frames=4))
    units = stage.units(ReadOnlyIO(stage, archive, night))
    assert len(units) == 6  # 10 frames per station -> runs of 4, 3 and 3
    sizes = sorted(len(stage._plan(ReadOnlyIO(stage, archive, night))[0][u][1]) for u in units)
    assert sizes == [3, 3, 3, 3, 4, 4]

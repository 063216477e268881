"""The on-demand ``focal`` stage and ``calibrate focal --night N --write-manifest`` (issue 17).

The stage turns the calibrate stage's outputs into each camera's focal length (paper Sec. 3.2,
eq. 1-3 and the joint least squares) as declared outputs with provenance; a night's run leaves
it out until it has run there; the report shows its figures; and night.toml changes only
through ``--write-manifest``, which prints each key it changed and records it.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import shutil

import pytest
from test_focal_frames import off_focal_night, run_cli

from pipelines.night import night_stages
from pipelines.runner import read_stage_record, run_stage, stage_order
from schemas import Archive, read_table, sha256_file, write_manifest
from stages.catalog import CatalogStage
from stages.focal import FocalStage, NoEstimate, night_focal, stations_table
from stages.report import ReportStage
from stages.starmatch import CalibrateStage


@pytest.fixture(scope="module")
def calibrated(small_night, tmp_path_factory):
    """The small night with frames and manifest 0.1 % off in f, catalog and calibrate run."""
    src, night = small_night
    return off_focal_night(src, night, tmp_path_factory.mktemp("focal-stage") / "a"), night


@pytest.fixture
def night_copy(calibrated, tmp_path):
    src, night = calibrated
    archive = Archive(tmp_path / "archive")
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    return archive, night


def table(archive: Archive, name: str, night: str):
    return read_table(name, archive.path(name, night=night)).to_pandas()


def test_stage_writes_a_row_per_station_and_a_figure_per_estimate(night_copy):
    archive, night = night_copy
    result = run_stage(FocalStage(), archive, night)
    assert result.status == "ran"
    assert sorted((r.artifact, r["station"] if r.artifact == "focal_figure" else "")
                  for r in result.outputs) == [("focal_figure", "feleacu"),
                                               ("focal_figure", "marisel"),
                                               ("focal_stations", "")]
    rows = table(archive, "focal_stations", night)
    assert rows.station.tolist() == ["feleacu", "marisel"] and set(rows.status) == {"ok"}
    for ref in result.outputs:
        if ref.artifact == "focal_figure":
            assert ref.path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_stage_record_names_its_inputs_and_outputs_with_their_hashes(night_copy):
    archive, night = night_copy
    run_stage(FocalStage(), archive, night)
    record = read_stage_record("focal", archive, night)
    assert {i["artifact"] for i in record["inputs"]} == {
        "calibrations", "star_matches", "reference_stars", "night_manifest", "truth_frames"}
    assert len(record["outputs"]) == 3
    for out in record["outputs"]:
        assert sha256_file(archive.root / out["path"]) == out["sha256"]
    assert run_stage(FocalStage(), archive, night).status == "skipped"


def test_stage_table_holds_the_numbers_the_read_only_command_prints(night_copy, capsys):
    archive, night = night_copy
    run_stage(FocalStage(), archive, night)
    assert run_cli(archive, "calibrate", "focal", "--night", night, "--json") == 0
    printed = json.loads(capsys.readouterr().out)["stations"]
    for r in table(archive, "focal_stations", night).itertuples(index=False):
        e = printed[r.station]
        assert (r.joint_focal_px, r.joint_sigma_px, r.pairs_median_px, r.pinhole_median_px,
                r.frames, r.manifest_px, r.truth_px) == (
            e["joint"]["focal_px"], e["joint"]["sigma_px"], e["pairs"]["median_px"],
            e["pinhole_pairs"]["median_px"], e["frames"], e["manifest_px"], e["truth_px"])


def test_a_station_without_calibrated_frames_gets_a_row_saying_why(calibrated):
    archive, night = calibrated
    manifest = archive.manifest(night)
    cal = table(archive, "calibrations", night)
    cal = cal[cal.station == "feleacu"]
    refs = {r: read_table("reference_stars", archive.path("reference_stars", night=night,
                                                          region=r)).to_pandas()
            for r in set(cal.region.dropna())}
    from stages.focal import manifest_observers

    results = night_focal(cal, table(archive, "star_matches", night), refs,
                          manifest_observers(manifest))
    assert isinstance(results["marisel"], NoEstimate)
    rows = stations_table(results, manifest, {}).set_index("station")
    assert rows.loc["marisel", "status"] == "no_frames"
    assert "no calibrated frame with 3 or more used stars" in rows.loc["marisel", "reason"]
    assert rows.loc["feleacu", "status"] == "ok"


def test_a_night_run_leaves_the_stage_out_until_it_has_run_there(night_copy):
    archive, night = night_copy
    everything = [cls.name for cls in stage_order()]
    assert "focal" in everything and FocalStage.on_demand
    assert [cls.name for cls in night_stages(archive, night)] == [
        n for n in everything if n != "focal"]
    run_stage(FocalStage(), archive, night)
    assert [cls.name for cls in night_stages(archive, night)] == everything


# --- night.toml through --write-manifest ------------------------------------------------------

def rerun_after_night_toml_changed(archive: Archive, night: str) -> None:
    """What `skyrange run` would redo before the focal stage: catalog and calibrate read it."""
    assert run_stage(CatalogStage(), archive, night).status == "ran"
    assert run_stage(CalibrateStage(), archive, night).status == "ran"


def test_write_manifest_prints_and_records_each_key_it_changes(night_copy, capsys):
    archive, night = night_copy
    m = archive.manifest(night)  # the simulator's manifest says calibrated: say it is not
    before = dataclasses.replace(m, stations=tuple(dataclasses.replace(
        s, camera=dataclasses.replace(s.camera, focal_calibrated=False)) for s in m.stations))
    write_manifest(archive.path("night_manifest", night=night), before)
    rerun_after_night_toml_changed(archive, night)
    assert run_cli(archive, "calibrate", "focal", "--night", night, "--station", "marisel",
                   "--write-manifest") == 0
    text = capsys.readouterr().out
    after = archive.manifest(night)
    joint = table(archive, "focal_stations", night).set_index("station").joint_focal_px
    new = after.station("marisel").camera
    assert new.focal_px == round(joint["marisel"], 2) and new.focal_calibrated
    assert after.station("feleacu") == before.station("feleacu")
    log = table(archive, "manifest_changes", night)
    assert log.key.tolist() == ["stations.marisel.camera.focal_calibrated",
                                "stations.marisel.camera.focal_px"]
    assert log.old_value.tolist() == ["false", repr(before.station("marisel").camera.focal_px)]
    assert log.new_value.tolist() == ["true", repr(new.focal_px)]
    assert set(log.change_seq) == {0} and set(log.station) == {"marisel"}
    assert set(log.command) == {f"skyrange calibrate focal --night {night} --write-manifest "
                                "--station marisel"}
    source = archive.path("focal_stations", night=night)
    assert set(log.source) == {archive.relative(source)}
    assert set(log.source_sha256) == {sha256_file(source)}
    for c in log.itertuples(index=False):
        assert f"night.toml {c.key}: {c.old_value} -> {c.new_value}" in text
    assert "recorded as change 0" in text and "feleacu: joint" not in text


def test_write_manifest_refuses_calibrations_older_than_night_toml(night_copy, capsys):
    archive, night = night_copy
    assert run_cli(archive, "calibrate", "focal", "--night", night, "--write-manifest") == 0
    capsys.readouterr()
    manifest = archive.path("night_manifest", night=night).read_bytes()
    assert run_cli(archive, "calibrate", "focal", "--night", night, "--write-manifest") == 2
    assert "stale" in capsys.readouterr().err
    assert archive.path("night_manifest", night=night).read_bytes() == manifest
    assert set(table(archive, "manifest_changes", night).change_seq) == {0}
    rerun_after_night_toml_changed(archive, night)
    assert run_cli(archive, "calibrate", "focal", "--night", night, "--write-manifest") == 0


# --- the report -------------------------------------------------------------------------------

def test_report_shows_the_focal_figures_once_the_stage_has_run(standin_short_paper, night_copy,
                                                              tmp_path):
    focal, night = night_copy
    run_stage(FocalStage(), focal, night)
    src, name = standin_short_paper
    archive = Archive(tmp_path / "standin")
    shutil.copytree(src.night_dir(name), archive.night_dir(name))
    html = archive.path("report_html", night=name)
    without = html.read_bytes()
    assert b"Focal length from the calibrated frames" not in without
    assert run_stage(ReportStage(), archive, name, force=True).status == "ran"
    assert html.read_bytes() == without  # no focal outputs: the same report
    shutil.copytree(focal.night_dir(night) / "focal" / "figures",
                    archive.night_dir(name) / "focal" / "figures")
    shutil.copy(focal.path("focal_stations", night=night),
                archive.path("focal_stations", night=name))
    assert run_stage(ReportStage(), archive, name).status == "ran"
    page = html.read_text()
    assert "Focal length from the calibrated frames (Sec. 3.2, eq. 1-3)" in page
    for st in ("feleacu", "marisel"):
        png = archive.path("focal_figure", night=name, station=st, ext="png").read_bytes()
        assert base64.b64encode(png).decode("ascii") in page

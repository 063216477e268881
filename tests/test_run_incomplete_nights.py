"""Nights that lack something no stage makes (a second station, a star catalog, element sets):
`skyrange run` does what it can, says in one line what it could not do and what to give, and
exits with status 3; never a traceback (issue 14, items 7 and 8)."""

from __future__ import annotations

import dataclasses
import json
import shutil

import pytest

from geometry.orbits import tle_checksum
from pipelines.cli import EXIT_INCOMPLETE, main
from pipelines.night import run_nights
from pipelines.runner import NOT_RUN
from schemas import write_manifest
from stages.base import Connection, Stage, StageDeclarationError
from stages.starmatch.stage import CalibrateStage

STEREO = ["pair", "difference", "rematch", "predict", "triangulate", "tracks", "orbits",
          "report"]


@pytest.fixture
def night(small_night_copy):
    return small_night_copy


def _edit_manifest(archive, night, **changes):
    manifest = dataclasses.replace(archive.manifest(night), **changes)
    write_manifest(archive.path("night_manifest", night=night), manifest)


def _run(archive, night, capsys, *args):
    code = main(["--archive", str(archive.root), "run", night, "--workers", "1", *args])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out


def _statuses(report):
    return {r.stage: r.status for r in report.results}


def _one_station(archive, night):
    manifest = archive.manifest(night)
    _edit_manifest(archive, night, stations=manifest.stations[:1])
    shutil.rmtree(archive.night_dir(night) / "raw" / manifest.stations[1].id)


def test_a_one_station_night_is_calibrated_and_stops_before_pairing_in_one_line(night, capsys):
    archive, name = night
    _one_station(archive, name)
    code, out = _run(archive, name, capsys)
    assert code == EXIT_INCOMPLETE
    assert f"{name} calibrate: ran" in out
    (line,) = [x for x in out.splitlines() if "not run" in x and "one station" in x]
    assert line.startswith(f"{name}: not run: {', '.join(STEREO)}: night {name} has one "
                           "station (feleacu)")
    assert "skyrange merge" in line and "night.toml" in line
    assert archive.path("calibrations", night=name).is_file()
    assert not archive.path("pairs", night=name).exists()


def test_a_night_with_frames_of_one_station_only_is_a_one_station_night(night):
    archive, name = night
    shutil.rmtree(archive.night_dir(name) / "raw" / "marisel")
    (report,) = run_nights(archive, [name])
    assert report.error is None
    status = _statuses(report)
    assert status["calibrate"] == "ran"
    assert {status[s] for s in STEREO} == {NOT_RUN}
    assert "frames of one station only (feleacu; none in" in report.results[-1].reason


def test_a_night_whose_named_star_catalog_is_missing_says_what_to_give_and_goes_on(
        night, capsys):
    archive, name = night
    archive.path("star_catalog", night=name).unlink()  # night.toml names it: not replaced
    code, out = _run(archive, name, capsys)
    assert code == EXIT_INCOMPLETE
    (line,) = [x for x in out.splitlines() if ": not run: " in x]
    assert line.startswith(f"{name}: not run: catalog: no star catalog (")
    assert "stars.parquet: file not found, night.toml catalog_file names it" in line
    assert "skyrange catalog import csv STARS.csv" in line and "--catalog FILE" in line
    assert f"{name} pair: ran" in out  # a stage that does not need it


def test_a_night_without_a_star_catalog_gets_the_embedded_one_and_says_so(night, capsys):
    archive, name = night
    archive.path("star_catalog", night=name).unlink()
    _edit_manifest(archive, name, catalog_file=None)
    code, out = _run(archive, name, capsys, "--stage", "catalog")
    assert code == 0
    assert f"{name} catalog: ran" in out and ": not run: " not in out
    (warning,) = [x for x in out.splitlines() if "warning" in x]
    assert "using the embedded one, Gaia DR3 to G 10" in warning


def test_without_a_star_catalog_default_catalog_none_says_what_to_give(night, capsys):
    archive, name = night
    archive.path("star_catalog", night=name).unlink()
    _edit_manifest(archive, name, catalog_file=None)
    code, out = _run(archive, name, capsys, "--stage", "catalog", "--set",
                     "default_catalog=none")
    assert code == EXIT_INCOMPLETE
    (line,) = [x for x in out.splitlines() if ": not run: " in x]
    assert line.startswith(f"{name}: not run: catalog: no star catalog (")
    assert "night.toml names no catalog_file and default_catalog='none'" in line
    assert "skyrange catalog import csv STARS.csv" in line and "--catalog FILE" in line


def test_a_stage_needing_its_producer_is_not_run_when_that_stage_could_not_run(
        night, monkeypatch):
    archive, name = night
    archive.path("star_catalog", night=name).unlink()  # named in night.toml: no catalog
    stars = CalibrateStage.inputs["reference_stars"]
    monkeypatch.setitem(CalibrateStage.inputs, "reference_stars",
                        dataclasses.replace(stars, needs_producer=True))
    (report,) = run_nights(archive, [name])
    status = _statuses(report)
    assert [status[s] for s in ("catalog", "calibrate", "difference", "rematch")] == [NOT_RUN] * 4
    assert {r.reason for r in report.results if r.status == NOT_RUN} == {
        report.results[0].reason}
    assert status["pair"] == status["triangulate"] == status["report"] == "ran"


def test_without_element_sets_the_report_is_written_without_predictions_and_says_so(
        night, capsys):
    archive, name = night
    archive.path("tle", night=name).unlink()
    code, out = _run(archive, name, capsys)
    assert code == EXIT_INCOMPLETE
    (line,) = [x for x in out.splitlines() if ": not run: " in x]
    assert line.startswith(f"{name}: not run: predict: no element sets (")
    assert "--tle FILE" in line
    assert f"{name} triangulate: ran without predictions (stage predict not run)" in out
    assert f"{name} report: ran without predictions (stage predict not run)" in out
    html = archive.path("report_html", night=name).read_text()
    assert "No predictions for this night" in html and "Table 2" in html
    assert "false detections" not in html


def test_element_sets_over_none_of_the_fields_are_reported(night, capsys):
    archive, name = night
    path = archive.path("tle", night=name)
    title, line1, line2 = path.read_text().splitlines()[:3]
    anomaly = (float(line2[43:51]) + 180.0) % 360.0  # the other side of its orbit
    line2 = f"{line2[:43]}{anomaly:8.4f}{line2[51:68]}"
    path.write_text(f"{title}\n{line1}\n{line2}{tle_checksum(line2)}\n")
    code, out = _run(archive, name, capsys)
    assert code == 0
    (warning,) = [x for x in out.splitlines() if "warning" in x]
    assert warning.startswith(f"{name} predict: warning: no object over any field: the one "
                              "element set of tle.txt (GPS TEST, epoch 2012-10-22)")
    record = json.loads(archive.provenance_path(name, "predict").read_text())
    assert record["warnings"] == [warning.split("warning: ", 1)[1]]


def test_the_warning_is_shown_again_when_the_stage_is_found_current(night, capsys):
    archive, name = night
    path = archive.path("tle", night=name)
    title, line1, line2 = path.read_text().splitlines()[:3]
    line2 = f"{line2[:43]}{(float(line2[43:51]) + 180.0) % 360.0:8.4f}{line2[51:68]}"
    path.write_text(f"{title}\n{line1}\n{line2}{tle_checksum(line2)}\n")
    _run(archive, name, capsys)
    code, out = _run(archive, name, capsys)
    assert f"{name} predict: skipped (up to date)" in out
    assert f"{name} predict: warning: no object over any field" in out


def test_outputs_of_a_stage_that_can_no_longer_run_are_removed(night):
    archive, name = night
    run_nights(archive, [name])
    archive.path("tle", night=name).unlink()
    (report,) = run_nights(archive, [name])
    assert _statuses(report)["predict"] == NOT_RUN
    assert not archive.path("predictions", night=name).exists()
    assert not archive.provenance_path(name, "predict").exists()
    assert _statuses(report)["triangulate"] == "ran"  # its input changed: now without them


def test_a_missing_declaration_on_an_input_made_by_a_stage_is_refused():
    with pytest.raises(StageDeclarationError, match="'missing' is for a required prerequisite"):
        class Bad(Stage):  # noqa: F841
            name = "bad"
            version = "1"
            inputs = {"pairs": Connection("pairs", missing="no pairs: run pair")}
            outputs = {"out": Connection("detections")}

            def run_night(self, io):
                pass


def test_needs_producer_on_a_required_input_is_refused():
    with pytest.raises(StageDeclarationError, match="needs_producer is for an optional input"):
        class Bad(Stage):  # noqa: F841
            name = "bad"
            version = "1"
            inputs = {"pairs": Connection("pairs", needs_producer=True)}
            outputs = {"out": Connection("detections")}

            def run_night(self, io):
                pass

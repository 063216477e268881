"""Recorded edits of night.toml (pipelines.manifest_edits, issue 17)."""

from __future__ import annotations

import dataclasses
import datetime as dt

import pytest

from pipelines.manifest_edits import ManifestChange, edit_manifest, manifest_changes
from schemas import ManifestError, read_table

NIGHT = "2012-10-22"


def with_focal(manifest, station: str, focal_px: float):
    return dataclasses.replace(manifest, stations=tuple(
        dataclasses.replace(s, camera=dataclasses.replace(s.camera, focal_px=focal_px))
        if s.id == station else s for s in manifest.stations))


def test_changes_name_each_key_with_its_old_and_new_toml_value(manifest):
    new = dataclasses.replace(with_focal(manifest, "marisel", 79839.6), description="refit")
    assert manifest_changes(manifest, new) == [
        ManifestChange("description", None, '""', '"refit"'),
        ManifestChange("stations.marisel.camera.focal_px", "marisel", "79800.0", "79839.6")]


def test_no_change_writes_nothing(archive, manifest):
    path = archive.path("night_manifest", night=NIGHT)
    before = path.read_bytes()
    assert edit_manifest(archive, NIGHT, manifest, command="test") == ([], None)
    assert path.read_bytes() == before
    assert not archive.path("manifest_changes", night=NIGHT).exists()


def test_edits_are_written_and_numbered_in_order(archive, manifest):
    t = dt.datetime(2024, 3, 1, 12, tzinfo=dt.UTC)
    first = with_focal(manifest, "feleacu", 79772.22)
    assert edit_manifest(archive, NIGHT, first, command="one", now_utc=t)[1] == 0
    changes, seq = edit_manifest(archive, NIGHT, with_focal(first, "marisel", 79839.6),
                                 command="two", now_utc=t)
    assert seq == 1 and [c.station for c in changes] == ["marisel"]
    assert archive.manifest(NIGHT) == with_focal(first, "marisel", 79839.6)
    log = read_table("manifest_changes", archive.path("manifest_changes", night=NIGHT))
    assert log.column("change_seq").to_pylist() == [0, 1]
    assert log.column("command").to_pylist() == ["one", "two"]
    assert log.column("source").to_pylist() == [None, None]


def test_an_invalid_manifest_is_refused_before_anything_is_written(archive, manifest):
    path = archive.path("night_manifest", night=NIGHT)
    before = path.read_bytes()
    with pytest.raises(ManifestError, match="focal_px"):
        edit_manifest(archive, NIGHT, with_focal(manifest, "feleacu", -1.0), command="bad")
    assert path.read_bytes() == before
    assert not archive.path("manifest_changes", night=NIGHT).exists()

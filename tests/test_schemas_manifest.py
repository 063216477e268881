"""night.toml: parsed and validated with errors that name the file and the key."""

from __future__ import annotations

import tomllib

import pytest

from schemas import ManifestError, read_manifest, write_manifest


def _write(tmp_path, text):
    path = tmp_path / "night.toml"
    path.write_text(text)
    return path


GOOD = """
night = "2012-10-22"
tle_file = "tle.txt"
[[stations]]
id = "feleacu"
lat_deg = 46.71
lon_deg = 23.59
height_m = 743
side = "left"
[stations.camera]
focal_px = 79772.22
[[stations]]
id = "marisel"
lat_deg = 46.68
lon_deg = 23.12
height_m = 1130
[[regions]]
id = "SAO54449"
ra_deg = 16.9
dec_deg = 30.5
[[schedule]]
region = "SAO54449"
start_utc = "2012-10-22T22:21:00"
end_utc = "2012-10-22T22:24:00"
"""


def test_manifest_parses_stations_regions_and_schedule(tmp_path):
    m = read_manifest(_write(tmp_path, GOOD))
    assert [s.id for s in m.stations] == ["feleacu", "marisel"]
    assert m.left.id == "feleacu" and m.right.id == "marisel"
    assert m.station("feleacu").camera.focal_px == 79772.22
    assert m.station("marisel").camera.focal_px == 79800.0
    assert m.region("SAO54449").dec_deg == 30.5
    assert m.schedule[0].cadence_s == 8.0


def test_a_stations_cospar_number_is_optional_and_kept(tmp_path):
    m = read_manifest(_write(tmp_path, GOOD.replace('side = "left"',
                                                    'side = "left"\ncospar_id = 4171')))
    assert (m.station("feleacu").cospar_id, m.station("marisel").cospar_id) == (4171, None)
    assert read_manifest(write_manifest(tmp_path / "again.toml", m)) == m


def test_manifest_round_trips(tmp_path, manifest):
    path = write_manifest(tmp_path / "night.toml", manifest)
    assert read_manifest(path) == manifest
    assert tomllib.loads(path.read_text())["night"] == manifest.night


@pytest.mark.parametrize("edit,message", [
    (lambda t: t.replace('night = "2012-10-22"', ""), "missing key 'night'"),
    (lambda t: t.replace('night = "2012-10-22"', 'night = "../x"'), "night"),
    (lambda t: t.replace("lat_deg = 46.71", 'lat_deg = "north"'),
     r"stations\[0\]: key 'lat_deg' must be float"),
    (lambda t: t.replace("lat_deg = 46.71", "lat_deg = 146.71"), "lat_deg = 146.71 outside"),
    (lambda t: t.replace('id = "marisel"', 'id = "feleacu"'), "duplicate station ids"),
    (lambda t: t.replace('region = "SAO54449"', 'region = "SAO1"'), "not in 'regions'"),
    (lambda t: t.replace('side = "left"', 'side = "up"'), "side must be"),
    (lambda t: t.replace('tle_file = "tle.txt"', 'tle_file = "/etc/passwd"'),
     "inside the night folder"),
    (lambda t: t + "\n[[[broken", "not valid TOML"),
    (lambda t: t.replace('side = "left"', 'side = "left"\ncospar_id = 12345'),
     "cospar_id must be a station number of at most four digits"),
    (lambda t: t.replace('side = "left"', 'side = "left"\ncospar_id = "2007"'),
     "key 'cospar_id' must be int"),
])
def test_invalid_manifest_is_refused_naming_file_and_key(tmp_path, edit, message):
    path = _write(tmp_path, edit(GOOD))
    with pytest.raises(ManifestError, match=message) as err:
        read_manifest(path)
    assert str(path) in str(err.value)


def test_missing_manifest_is_reported(tmp_path):
    with pytest.raises(ManifestError, match="file not found"):
        read_manifest(tmp_path / "night.toml")


def test_a_region_or_schedule_entry_that_is_not_a_table_is_a_clear_error():
    from schemas.manifest import parse_manifest

    base = {"night": "n1", "stations": [{"id": "a", "lat_deg": 1.0, "lon_deg": 2.0,
                                         "height_m": 3.0}]}
    for key in ("regions", "schedule"):
        with pytest.raises(ManifestError, match=rf"{key}\[0\]: must be a table"):
            parse_manifest({**base, key: [1]})

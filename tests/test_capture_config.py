"""The station configuration file (pipelines.capture.config)."""

from __future__ import annotations

import pytest

from pipelines.capture.config import ConfigError, read_station_config

EXAMPLE = """
station = "feleacu"
shutter_lag_s = 0.105
[gps]
port = "/dev/ttyUSB0"
pps_line = "CTS"
pps_polarity = "clear"
[trigger]
port = "/dev/ttyUSB1"
shutter_line = "DTR"
focus_line = "none"
mode = "bulb"
[mount]
port = "/dev/ttyUSB2"
epoch = "jnow"
[tether]
folder = "tether"
timeout_s = 15
[disk]
min_free_mb = 800
"""


def test_an_example_config_reads_into_its_parts(tmp_path):
    p = tmp_path / "feleacu.toml"
    p.write_text(EXAMPLE)
    c = read_station_config(p)
    assert c.station == "feleacu" and c.shutter_lag_s == 0.105
    assert c.gps_port.url == "/dev/ttyUSB0" and c.gps.pps_line == "CTS"
    assert c.gps.pps_polarity == "clear"
    assert c.trigger.shutter_line == "DTR" and c.trigger.focus_line is None
    assert c.trigger.mode == "bulb" and c.mount.epoch == "jnow"
    assert c.tether.folder == tmp_path / "tether" and c.tether.timeout_s == 15.0
    assert c.min_free_mb == 800.0 and c.schedule == ()


def test_an_unknown_key_is_named(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(EXAMPLE.replace('mode = "bulb"', 'mdoe = "bulb"'))
    with pytest.raises(ConfigError, match="unknown key 'mdoe'"):
        read_station_config(p)


def test_a_wrong_line_is_an_error_naming_the_table(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(EXAMPLE.replace('shutter_line = "DTR"', 'shutter_line = "CTS"'))
    with pytest.raises(ConfigError, match=r"\[trigger\].*shutter_line"):
        read_station_config(p)


def test_a_schedule_in_the_config_is_validated_like_the_manifest(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(EXAMPLE + """
[[regions]]
id = "SAO54449"
ra_deg = 16.9
dec_deg = 30.5
[[schedule]]
region = "SAO54449"
start_utc = "2012-10-22T22:21:00"
end_utc = "2012-10-22T22:24:00"
""")
    c = read_station_config(p)
    assert c.regions[0].id == "SAO54449" and c.schedule[0].cadence_s == 8.0
    p.write_text(EXAMPLE + '[[schedule]]\nregion = "X"\nstart_utc = "a"\nend_utc = "b"\n')
    with pytest.raises(ConfigError, match="not in 'regions'"):
        read_station_config(p)


def test_frames_are_uncompressed_unless_the_disk_table_asks(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(EXAMPLE)
    assert read_station_config(p).compress_frames is False
    p.write_text(EXAMPLE + "compress_frames = true\n")
    assert read_station_config(p).compress_frames is True
    p.write_text(EXAMPLE + 'compress_frames = "yes"\n')
    with pytest.raises(ConfigError, match=r"\[disk\]: compress_frames must be true or false"):
        read_station_config(p)

"""The station configuration file (pipelines.capture.config)."""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.capture.config import (
    BAUDRATES,
    MAX_CONFIG_BYTES,
    ConfigError,
    parse_station_config,
    read_station_config,
)
from schemas import validate_id


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")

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

#: one region and one scheduled window of it, as a station config may carry
SCHEDULE = """
[[regions]]
id = "SAO54449"
ra_deg = 16.9
dec_deg = 30.5
[[schedule]]
region = "SAO54449"
start_utc = "2012-10-22T22:21:00"
end_utc = "2012-10-22T22:24:00"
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
    p.write_text(EXAMPLE + SCHEDULE)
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


# -- hostile files (issue 16 item 6) ---------------------------------------------------------

def _write(tmp_path, text: str | bytes):
    p = tmp_path / "s.toml"
    if isinstance(text, str):
        p.write_text(text)
    else:
        p.write_bytes(text)
    return p


def test_non_utf8_bytes_are_a_config_error_naming_the_offset(tmp_path):
    p = _write(tmp_path, EXAMPLE.encode() + b'\n# caf\xe9\n')
    with pytest.raises(ConfigError, match=r"not UTF-8 text \(byte 0xe9 at offset \d+\)"):
        read_station_config(p)


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    p = _write(tmp_path, b"\xef\xbb\xbf" + EXAMPLE.encode())
    assert read_station_config(p).station == "feleacu"


def test_a_folder_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="is a folder, not a file"):
        read_station_config(tmp_path)


def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="not a regular file"):
        read_station_config(fifo)


def test_a_huge_file_is_refused(tmp_path):
    p = _write(tmp_path, EXAMPLE + "#" * (MAX_CONFIG_BYTES + 1))
    with pytest.raises(ConfigError, match="larger than"):
        read_station_config(p)


def test_a_negative_baudrate_is_refused(tmp_path):
    p = _write(tmp_path, EXAMPLE.replace('port = "/dev/ttyUSB0"',
                                         'port = "/dev/ttyUSB0"\nbaudrate = -9600'))
    with pytest.raises(ConfigError, match=r"\[gps\]: baudrate must be one of .*got -9600"):
        read_station_config(p)


@pytest.mark.parametrize("baud", ["9601", "0", "true", "9600.0"])
def test_a_baudrate_outside_the_standard_set_is_refused(tmp_path, baud):
    p = _write(tmp_path, EXAMPLE.replace('port = "/dev/ttyUSB2"',
                                         f'port = "/dev/ttyUSB2"\nbaudrate = {baud}'))
    with pytest.raises(ConfigError, match=r"\[mount\]: .*baudrate"):
        read_station_config(p)


@pytest.mark.parametrize("baud", BAUDRATES)
def test_every_standard_baudrate_is_accepted(tmp_path, baud):
    p = _write(tmp_path, EXAMPLE.replace('port = "/dev/ttyUSB0"',
                                         f'port = "/dev/ttyUSB0"\nbaudrate = {baud}'))
    assert read_station_config(p).gps_port.baudrate == baud


@pytest.mark.parametrize("value", ["nan", "+nan", "inf", "-inf", "0", "-1.0", "0.0"])
def test_a_tether_timeout_must_be_finite_and_positive(tmp_path, value):
    p = _write(tmp_path, EXAMPLE.replace("timeout_s = 15", f"timeout_s = {value}"))
    with pytest.raises(ConfigError, match=r"\[tether\]: timeout_s must be a number in \(0,"):
        read_station_config(p)


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "1e300"])
def test_min_free_mb_must_be_finite_and_in_range(tmp_path, value):
    p = _write(tmp_path, EXAMPLE.replace("min_free_mb = 800", f"min_free_mb = {value}"))
    with pytest.raises(ConfigError, match=r"\[disk\]: min_free_mb must be a number in \[0,"):
        read_station_config(p)


@pytest.mark.parametrize("table,line", [
    ("gps", "fit_pairs = 0"), ("gps", "fit_pairs = true"), ("gps", "earliest_year = 0"),
    ("gps", "holdover_ppm = nan"), ("gps", "nmea_max_delay_s = 2.0"),
    ("trigger", "pulse_s = -0.1"), ("trigger", "pulse_s = nan"),
    ("mount", "retries = -1"), ("mount", "tolerance_deg = inf"),
    ("mount", "timeout_s = \"none\""), ("capture", "poll_s = 0"),
    ("capture", "fix_wait_s = nan"), ("gps", "fit_pairs = 99999999999999999999999"),
])
def test_every_number_is_checked(tmp_path, table, line):
    text = EXAMPLE + "[capture]\n" if table == "capture" else EXAMPLE
    text = text.replace(f"[{table}]\n", f"[{table}]\n{line}\n", 1)
    p = _write(tmp_path, text)
    with pytest.raises(ConfigError, match=rf"\[{table}\]: {line.split()[0]} must be"):
        read_station_config(p)


@pytest.mark.parametrize("station", [r"feleacu\n", r"fele\nacu", r"feleacu\r", "../x", ""])
def test_a_station_id_with_a_newline_is_refused(tmp_path, station):
    p = _write(tmp_path, EXAMPLE.replace('station = "feleacu"', f'station = "{station}"'))
    with pytest.raises(ConfigError, match="station"):
        read_station_config(p)


@pytest.mark.parametrize("text", [r'folder = "te\u0000ther"', r'folder = "a\nb"', "folder = 5",
                                  'folder = ""'])
def test_the_tether_folder_is_a_plain_string(tmp_path, text):
    p = _write(tmp_path, EXAMPLE.replace('folder = "tether"', text))
    with pytest.raises(ConfigError, match=r"\[tether\]: folder"):
        read_station_config(p)


def test_a_port_with_a_control_character_is_refused(tmp_path):
    p = _write(tmp_path, EXAMPLE.replace('"/dev/ttyUSB1"', r'"/dev/tty\u0000USB1"'))
    with pytest.raises(ConfigError, match=r"\[trigger\]: port .* not printable"):
        read_station_config(p)


# -- fuzzing: nothing but ConfigError --------------------------------------------------------

_BASE = EXAMPLE + """
[capture]
poll_s = 0.05
""" + SCHEDULE

_LEAVES = (st.booleans() | st.datetimes() | st.dates() | st.times() | st.integers()
           | st.integers(-2**70, 2**70)
           | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12)
           | st.sampled_from(["none", "", "\n", "DCD", "RTS", "j2000", "feleacu\n", "../x",
                              "2012-10-22T22:22:00", "SAO54449"]))
_VALUES = st.recursive(_LEAVES, lambda inner: st.lists(inner, max_size=3)
                       | st.dictionaries(st.text(max_size=8), inner, max_size=3), max_leaves=6)


def _paths(data, prefix=()):
    if isinstance(data, dict):
        for k, v in data.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


def _assert_sane(c):
    """What a parsed config promises: finite numbers in range, safe ids and strings."""
    if c.station is not None:
        validate_id(c.station)
    for part in (c, c.gps, c.trigger, c.mount, c.tether):
        for f in dataclasses.fields(part):
            v = getattr(part, f.name)
            if isinstance(v, float):
                assert math.isfinite(v), (f.name, v)
    for port in (c.gps_port, c.trigger_port, c.mount_port):
        if port is not None:
            assert port.baudrate in BAUDRATES
            assert port.url and all(ch.isprintable() for ch in port.url)
    assert "\x00" not in str(c.tether.folder)
    assert c.tether.timeout_s > 0 and c.tether.poll_s > 0 and c.poll_s > 0
    assert c.min_free_mb >= 0 and c.frame_mb > 0
    assert c.mount.retries >= 0 and c.gps.fit_pairs >= 2


def _read_or_config_error(tmp_path, raw: bytes):
    p = tmp_path / "fuzz.toml"
    p.write_bytes(raw)
    try:
        c = read_station_config(p)
    except ConfigError:
        return
    _assert_sane(c)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_parse_or_raise_config_error(fuzz_dir, raw):
    _read_or_config_error(fuzz_dir, raw)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(st.integers(0, len(_BASE)), st.integers(0, 8),
                          st.binary(max_size=6)), min_size=1, max_size=4))
def test_byte_mutations_of_a_valid_config_parse_or_raise_config_error(fuzz_dir, edits):
    raw = bytearray(_BASE.encode())
    for at, cut, insert in edits:
        raw[at:at + cut] = insert
    _read_or_config_error(fuzz_dir, bytes(raw))


@settings(max_examples=600, deadline=None)
@given(st.data())
def test_value_mutations_of_a_valid_config_parse_or_raise_config_error(data):
    tree = tomllib.loads(_BASE)
    for _ in range(data.draw(st.integers(1, 3))):
        paths = list(_paths(tree))
        where = data.draw(st.sampled_from(paths))
        node = tree
        for k in where[:-1]:
            node = node[k]
        node[where[-1]] = data.draw(_VALUES)
    try:
        c = parse_station_config(tree, base_dir=Path("/tmp"))
    except ConfigError:
        return
    _assert_sane(c)


@pytest.mark.parametrize("text", ["regions = [1]", "schedule = \"x\"", "regions = [[]]"])
def test_regions_and_schedule_must_be_arrays_of_tables(tmp_path, text):
    p = _write(tmp_path, text + "\n" + EXAMPLE)
    with pytest.raises(ConfigError, match="must be an array of tables"):
        read_station_config(p)


def test_the_base_of_the_fuzzing_is_valid(tmp_path):
    _assert_sane(read_station_config(_write(tmp_path, _BASE)))

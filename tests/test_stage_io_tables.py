"""The StageIO's tables: ``io.table`` and ``io.rows`` give the night's per-night tables as
pandas frames, converted and grouped once per process, whichever IO object asks (each batch of
units gets its own ReadOnlyIO), and read again when the file is rewritten."""

from __future__ import annotations

import dataclasses
import threading

import pandas as pd
import pytest
from toy_stage import TOY_LINES

from pipelines import stage_io
from pipelines.stage_io import ArchiveIO, ReadOnlyIO
from schemas import write_artifact
from schemas.errors import ContractError
from stages.base import Connection, Stage

NIGHT = "2012-10-22"


class LinesReader(Stage):
    """Reads the toy lines table (never registered: only its declaration is used)."""

    name = "lines-reader"
    version = "1"
    inputs = {"lines": Connection(TOY_LINES.name, "a per-night table")}
    outputs = {"copy": Connection(TOY_LINES.name, "never written here")}

    def run_night(self, io) -> None:
        raise AssertionError("not run in these tests")


def lines(n: int) -> pd.DataFrame:
    return pd.DataFrame({"line_no": range(n), "text": [f"t{i % 3}" for i in range(n)],
                         "weight": [float(i) for i in range(n)]})


@pytest.fixture
def with_lines(archive):
    write_artifact(TOY_LINES, lines(9), archive.path(TOY_LINES.name, night=NIGHT))
    return archive


@pytest.fixture
def reads(monkeypatch):
    """The table files read from disk, one entry per read."""
    seen = []
    real = stage_io.read_artifact
    monkeypatch.setattr(stage_io, "read_artifact",
                        lambda artifact, path: seen.append(path) or real(artifact, path))
    return seen


def test_two_reads_of_a_table_through_one_io_read_its_file_once(with_lines, reads):
    io = ArchiveIO(LinesReader(), with_lines, NIGHT)
    first, second = io.table("lines"), io.table("lines")
    pd.testing.assert_frame_equal(first, lines(9))
    assert second is first
    assert len(reads) == 1


def test_units_with_their_own_io_share_one_conversion(with_lines, reads):
    a = ReadOnlyIO(LinesReader(), with_lines, NIGHT)
    b = ReadOnlyIO(LinesReader(), with_lines, NIGHT)
    assert a.table("lines") is b.table("lines")
    assert len(reads) == 1


def test_a_rewritten_table_is_read_again(with_lines, reads):
    io = ArchiveIO(LinesReader(), with_lines, NIGHT)
    assert len(io.table("lines")) == 9
    write_artifact(TOY_LINES, lines(4), with_lines.path(TOY_LINES.name, night=NIGHT))
    pd.testing.assert_frame_equal(io.table("lines"), lines(4))
    assert len(io.rows("lines", "text", "t0")) == 2
    assert len(reads) == 2


def test_rows_are_those_a_mask_selects_in_table_order(with_lines):
    io = ArchiveIO(LinesReader(), with_lines, NIGHT)
    table = io.table("lines")
    got = io.rows("lines", "text", "t1")
    pd.testing.assert_frame_equal(got, table[table.text == "t1"])
    assert got.line_no.tolist() == [1, 4, 7]


def test_rows_of_a_value_not_in_the_table_are_an_empty_frame_with_its_columns(with_lines):
    io = ArchiveIO(LinesReader(), with_lines, NIGHT)
    none = io.rows("lines", "text", "absent")
    assert none.empty and list(none.columns) == ["line_no", "text", "weight"]


def test_an_absent_table_is_none_and_asking_for_its_rows_is_an_error(archive):
    io = ArchiveIO(LinesReader(), archive, NIGHT)
    assert io.table("lines") is None
    with pytest.raises(ContractError, match="no instance"):
        io.rows("lines", "text", "t0")


def test_an_undeclared_input_is_refused(with_lines):
    io = ArchiveIO(LinesReader(), with_lines, NIGHT)
    with pytest.raises(ContractError, match="declare it first"):
        io.table("calibrations")


def test_threads_reading_one_table_together_each_get_the_whole_table(with_lines):
    io = ArchiveIO(LinesReader(), with_lines, NIGHT)
    got, start = [], threading.Barrier(8)

    def read():
        start.wait()
        got.append((io.table("lines"), io.rows("lines", "text", "t2")))

    threads = [threading.Thread(target=read) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 8
    for table, rows in got:
        pd.testing.assert_frame_equal(table, lines(9))
        assert rows.line_no.tolist() == [2, 5, 8]


class ManifestReader(Stage):
    """Reads the night manifest (never registered: only its declaration is used)."""

    name = "manifest-reader"
    version = "1"
    inputs = {"manifest": Connection("night_manifest", "stations", prerequisite=True)}
    outputs = {"copy": Connection(TOY_LINES.name, "never written here")}

    def run_night(self, io) -> None:
        raise AssertionError("not run in these tests")


def test_the_manifest_is_parsed_once_per_process_and_again_after_a_rewrite(archive,
                                                                           monkeypatch):
    from schemas import Archive, write_manifest

    parsed = []
    real = Archive.manifest
    monkeypatch.setattr(Archive, "manifest",
                        lambda self, night: parsed.append(night) or real(self, night))
    first = ReadOnlyIO(ManifestReader(), archive, NIGHT).manifest
    assert ReadOnlyIO(ManifestReader(), Archive(archive.root), NIGHT).manifest is first
    assert len(parsed) == 1
    write_manifest(archive.path("night_manifest", night=NIGHT),
                   dataclasses.replace(first, description="rewritten"))
    again = ReadOnlyIO(ManifestReader(), archive, NIGHT).manifest
    assert again.description == "rewritten" and len(parsed) == 2

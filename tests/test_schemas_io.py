"""Atomic writes and ids: the primitives every artifact write relies on."""

from __future__ import annotations

import pytest

from schemas import IdError, atomic_write, validate_id


def test_atomic_write_replaces_file_on_success(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with atomic_write(target, "w") as fh:
        fh.write("new")
    assert target.read_text() == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_interrupted_write_keeps_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "a.bin"
    target.write_bytes(b"old contents")
    with pytest.raises(RuntimeError), atomic_write(target) as fh:
        fh.write(b"half of the new")
        raise RuntimeError("killed mid-write")
    assert target.read_bytes() == b"old contents"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]


@pytest.mark.parametrize("bad", ["", "..", "../x", "a/b", "/abs", "a\\b", "x..y", " a", "a b",
                                 ".hidden", "-flag"])
def test_unsafe_ids_are_refused(bad):
    with pytest.raises(IdError):
        validate_id(bad, "night")


@pytest.mark.parametrize("good", ["2012-10-22", "feleacu", "SAO54449", "f_0001.a"])
def test_slugs_are_accepted(good):
    assert validate_id(good) == good


def test_non_string_id_is_refused():
    with pytest.raises(IdError, match="must be a string"):
        validate_id(12)

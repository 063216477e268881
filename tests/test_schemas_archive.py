"""The archive resolves every path from artifact templates and refuses unsafe ids."""

from __future__ import annotations

import pytest

from schemas import Archive, ContractError, IdError, default_root


def test_default_root_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SKYRANGE_ARCHIVE", str(tmp_path))
    assert default_root() == tmp_path
    monkeypatch.delenv("SKYRANGE_ARCHIVE")
    assert str(default_root()) == "archive"


def test_paths_come_from_templates(tmp_path):
    arch = Archive(tmp_path)
    assert arch.path("raw_frame", night="2012-10-22", station="feleacu", frame="f1") == (
        tmp_path / "2012-10-22/raw/feleacu/f1.fits")


def test_path_with_dotdot_id_is_refused(tmp_path):
    with pytest.raises(IdError):
        Archive(tmp_path).path("raw_frame", night="2012-10-22", station="..", frame="f1")


def test_path_needs_every_dimension(tmp_path):
    with pytest.raises(ContractError, match=r"missing \['frame'\]"):
        Archive(tmp_path).path("raw_frame", night="n1", station="s1")


def test_find_lists_instances_with_their_data_ids(tmp_path):
    arch = Archive(tmp_path)
    for st, fr in [("b", "2"), ("a", "1"), ("a", "3")]:
        p = arch.path("raw_frame", night="n1", station=st, frame=fr)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"")
    (tmp_path / "n1/raw/a/.f9.fits.tmp").write_bytes(b"")
    refs = arch.find("raw_frame", night="n1")
    assert [(r["station"], r["frame"]) for r in refs] == [("a", "1"), ("a", "3"), ("b", "2")]
    assert [r["frame"] for r in arch.find("raw_frame", night="n1", station="b")] == ["2"]


def test_find_with_every_dimension_given_names_the_one_instance_or_none(tmp_path):
    arch = Archive(tmp_path)
    p = arch.path("raw_frame", night="n1", station="a", frame="1")
    p.parent.mkdir(parents=True)
    p.write_bytes(b"")
    (p.parent / "2.fits").mkdir()  # a folder is no instance
    assert arch.find("raw_frame", night="n1", station="a", frame="1") == \
        arch.find("raw_frame", night="n1", station="a")[:1]
    assert arch.find("raw_frame", night="n1", station="a", frame="2") == []
    assert arch.find("raw_frame", night="n1", station="b", frame="1") == []


def test_nights_lists_folders_with_a_manifest(archive):
    (archive.root / "not-a-night").mkdir()
    assert archive.nights() == ["2012-10-22"]


def test_manifest_must_match_its_folder(archive):
    other = archive.root / "2012-10-23"
    other.mkdir()
    (other / "night.toml").write_bytes(
        archive.path("night_manifest", night="2012-10-22").read_bytes())
    with pytest.raises(ContractError, match="declares night '2012-10-22'"):
        archive.manifest("2012-10-23")

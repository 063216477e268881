"""CLI of the catalog stage: catalog import, catalog query."""

from __future__ import annotations

import argparse
import json

import pytest
from test_catalog_importers import TYCHO2_LINES

from pipelines.commands import catalog as catalog_commands


def run(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="skyrange")
    catalog_commands.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(list(argv))
    return args.func(args)


def test_import_csv_then_query_json(tmp_path, capsys):
    src = tmp_path / "stars.csv"
    src.write_text("id,ra,dec,v\n1,359.8,30.0,10.0\n2,0.3,30.2,11.5\n3,0.2,30.1,13.0\n"
                   "4,5.0,30.0,10.0\n")
    out = tmp_path / "cat.parquet"
    assert run("catalog", "import", "csv", str(src), str(out), "--ra-col", "ra",
               "--dec-col", "dec", "--mag-col", "v", "--id-col", "id") == 0
    capsys.readouterr()
    assert run("catalog", "query", str(out), "--ra", "0", "--dec", "30", "--width", "1",
               "--height", "1", "--mag-min", "9", "--mag-max", "12", "--json") == 0
    got = json.loads(capsys.readouterr().out)
    assert [s["star_id"] for s in got["stars"]] == [1, 2] and got["count"] == 2
    assert got["stars"][1]["mag"] == 11.5 and got["stars"][0]["pm_dec_mas_yr"] is None
    assert 1 <= got["row_groups_read"] <= got["row_groups_total"]


def test_query_prints_csv_by_default(tmp_path, capsys):
    src = tmp_path / "stars.csv"
    src.write_text("ra_deg,dec_deg,mag\n10.0,-20.0,10.0\n")
    out = tmp_path / "cat.parquet"
    run("catalog", "import", "csv", str(src), str(out))
    capsys.readouterr()
    assert run("catalog", "query", str(out), "--ra", "10", "--dec", "-20", "--width", "0.5",
               "--height", "0.5") == 0
    captured = capsys.readouterr()
    assert captured.out.splitlines()[0].startswith("star_id,ra_deg,dec_deg,mag")
    assert captured.out.splitlines()[1].startswith("0,10.0,-20.0,10.0,")
    assert "1 stars (read 1 of 1 row groups)" in captured.err


def test_import_tycho2(tmp_path, capsys):
    src = tmp_path / "catalog.dat"
    src.write_text("\n".join(TYCHO2_LINES) + "\n")
    assert run("catalog", "import", "tycho2", str(src), str(tmp_path / "t.parquet")) == 0
    assert "4 stars" in capsys.readouterr().out


def test_query_of_a_missing_file_exits_2_naming_it(tmp_path, capsys):
    assert run("catalog", "query", str(tmp_path / "nope.parquet"), "--ra", "0", "--dec", "0",
               "--width", "1", "--height", "1") == 2
    assert "nope.parquet: file not found" in capsys.readouterr().err


def test_skyrange_cli_has_the_catalog_commands(capsys):
    from pipelines.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["catalog", "query", "--help"])
    assert exc.value.code == 0


GAIA_IDS = [4295806720, 6917528997577384320, 2**53 + 1, 5937173300407375616]


def import_gaia_csv(tmp_path, capsys):
    src = tmp_path / "gaia.csv"
    src.write_text("source_id,ra,dec,phot_g_mean_mag\n" + "".join(
        f"{sid},{10 + 0.01 * k},{20 + 0.01 * k},11\n" for k, sid in enumerate(GAIA_IDS)))
    out = tmp_path / "cat.parquet"
    assert run("catalog", "import", "csv", str(src), str(out), "--ra-col", "ra", "--dec-col",
               "dec", "--mag-col", "phot_g_mean_mag", "--id-col", "source_id") == 0
    capsys.readouterr()
    return out


def test_import_csv_keeps_gaia_source_ids_exactly_in_json(tmp_path, capsys):
    out = import_gaia_csv(tmp_path, capsys)
    assert run("catalog", "query", str(out), "--ra", "10", "--dec", "20", "--width", "1",
               "--height", "1", "--json") == 0
    got = json.loads(capsys.readouterr().out)
    assert sorted(s["star_id"] for s in got["stars"]) == sorted(GAIA_IDS)


def test_import_csv_keeps_gaia_source_ids_exactly_in_csv(tmp_path, capsys):
    out = import_gaia_csv(tmp_path, capsys)
    assert run("catalog", "query", str(out), "--ra", "10", "--dec", "20", "--width", "1",
               "--height", "1") == 0
    rows = capsys.readouterr().out.splitlines()[1:]
    assert sorted(int(r.split(",")[0]) for r in rows) == sorted(GAIA_IDS)


def test_import_csv_with_a_non_integer_id_exits_2_naming_the_line(tmp_path, capsys):
    src = tmp_path / "stars.csv"
    src.write_text("id,ra_deg,dec_deg,mag\nTYC 1234-567-1,1,2,10\n")
    assert run("catalog", "import", "csv", str(src), str(tmp_path / "c.parquet"),
               "--id-col", "id") == 2
    assert "stars.csv: line 2: bad value 'TYC 1234-567-1' in column 'id'" in \
        capsys.readouterr().err

"""CLI of the focal calibration from a star table: ``skyrange calibrate focal STARS.csv``."""

from __future__ import annotations

import argparse
import json

from algorithms.focal import estimate_focal, read_star_table
from pipelines.commands import focal as focal_commands

TABLE1 = "paper_table1_reference_stars.csv"


def run(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="skyrange")
    focal_commands.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(list(argv))
    return args.func(args)


def test_focal_json_is_one_object_keyed_by_side(testdata, capsys):
    assert run("calibrate", "focal", str(testdata / TABLE1), "--json") == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["left", "right"]
    assert set(out["right"]) == {"median_px", "mean_px", "std_px", "robust_px", "pairs"}
    s = read_star_table(testdata / TABLE1)["right"]
    assert out["right"]["median_px"] == estimate_focal(s.ra_rad, s.dec_rad, s.x, s.y).median_px
    assert out["right"]["pairs"] == out["left"]["pairs"] == 276


def test_focal_summary_prints_each_side(testdata, capsys):
    assert run("calibrate", "focal", str(testdata / TABLE1), "--side", "left") == 0
    out = capsys.readouterr().out
    assert out.startswith("left: f = 79,7") and "right" not in out


def test_focal_plot_into_a_directory_writes_one_png_per_side(testdata, tmp_path, capsys):
    assert run("calibrate", "focal", str(testdata / TABLE1), "--plot", str(tmp_path)) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["focal_left.png", "focal_right.png"]


def test_focal_plot_file_needs_one_side(testdata, tmp_path, capsys):
    png = tmp_path / "fig3.png"
    assert run("calibrate", "focal", str(testdata / TABLE1), "--plot", str(png)) == 2
    assert "--side" in capsys.readouterr().err and not png.exists()
    assert run("calibrate", "focal", str(testdata / TABLE1), "--plot", str(png),
               "--side", "right") == 0
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_focal_bad_table_exits_2_naming_the_file(tmp_path, capsys):
    path = tmp_path / "stars.csv"
    path.write_text("ra_deg,x,y\n1,2,3\n")
    assert run("calibrate", "focal", str(path)) == 2
    assert "stars.csv: missing column 'dec_deg'" in capsys.readouterr().err


def test_register_shares_a_calibrate_command_with_other_modules(testdata, capsys):
    parser = argparse.ArgumentParser(prog="skyrange")
    sub = parser.add_subparsers(dest="command")
    other = sub.add_parser("calibrate").add_subparsers(dest="calibrate_command")
    other.add_parser("rotation").set_defaults(func=lambda args: 0)
    focal_commands.register(sub)
    assert parser.parse_args(["calibrate", "rotation"]).func(None) == 0
    args = parser.parse_args(["calibrate", "focal", str(testdata / TABLE1), "--json"])
    assert args.func(args) == 0


def test_skyrange_cli_has_calibrate_focal(testdata, capsys):
    from pipelines.cli import main

    assert main(["calibrate", "focal", str(testdata / TABLE1), "--json", "--side", "right"]) == 0
    assert list(json.loads(capsys.readouterr().out)) == ["right"]

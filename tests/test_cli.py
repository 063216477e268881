"""The skyrange command line: stages, nights, run, audit."""

from __future__ import annotations

import json

import pytest
from toy_stage import ToyStage

from pipelines.cli import main
from stages.base import STAGES

NIGHT = "2012-10-22"


@pytest.fixture(autouse=True)
def toy_registered():
    STAGES["toy"] = ToyStage
    yield
    STAGES.pop("toy", None)


def test_help_is_available_for_every_command(capsys):
    for cmd in ["stages", "nights", "run", "audit"]:
        with pytest.raises(SystemExit) as exc:
            main([cmd, "--help"])
        assert exc.value.code == 0
    assert "usage: skyrange" in capsys.readouterr().out


def test_stages_lists_inputs_outputs_and_parameters(capsys):
    assert main(["stages", "--json"]) == 0
    (toy,) = [s for s in json.loads(capsys.readouterr().out) if s["name"] == "toy"]
    assert toy["inputs"] == {"tle": "tle"} and toy["outputs"] == {"lines": "toy_lines"}
    assert {p["name"] for p in toy["params"]} == {"factor", "label"}


def test_nights_lists_the_archive(archive, capsys):
    assert main(["--archive", str(archive.root), "nights"]) == 0
    assert capsys.readouterr().out.strip() == NIGHT


def test_nights_follows_the_environment(archive, capsys, monkeypatch):
    monkeypatch.setenv("SKYRANGE_ARCHIVE", str(archive.root))
    assert main(["nights", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == [NIGHT]


def test_run_then_rerun_skips_and_force_runs(archive, capsys):
    root = ["--archive", str(archive.root)]
    assert main([*root, "run", NIGHT, "--stage", "toy"]) == 0
    assert "toy: ran" in capsys.readouterr().out
    assert main([*root, "run", NIGHT, "--stage", "toy"]) == 0
    assert "toy: skipped" in capsys.readouterr().out
    assert main([*root, "run", NIGHT, "--stage", "toy", "--force"]) == 0
    assert "toy: ran" in capsys.readouterr().out


def test_run_with_a_parameter_override(archive, capsys):
    assert main(["--archive", str(archive.root), "run", NIGHT, "--stage", "toy",
                 "--set", "factor=3"]) == 0
    record = json.loads(archive.provenance_path(NIGHT, "toy").read_text())
    assert record["params"]["factor"] == 3.0


def test_run_with_a_bad_parameter_is_a_clear_error(archive, capsys):
    assert main(["--archive", str(archive.root), "run", NIGHT, "--stage", "toy",
                 "--set", "speed=3"]) == 2
    assert "KEY one of ['factor', 'label']" in capsys.readouterr().err


def test_audit_exit_status_is_1_when_an_output_differs(archive, capsys):
    root = ["--archive", str(archive.root)]
    main([*root, "run", NIGHT, "--stage", "toy"])
    assert main([*root, "audit", NIGHT]) == 0
    assert "identical" in capsys.readouterr().out
    path = archive.path("toy_lines", night=NIGHT)
    data = bytearray(path.read_bytes())
    data[-20] ^= 0xFF
    path.write_bytes(bytes(data))
    assert main([*root, "audit", NIGHT, "--stage", "toy"]) == 1
    assert "differs" in capsys.readouterr().out


def test_unknown_night_is_a_clear_error(archive, capsys):
    assert main(["--archive", str(archive.root), "run", "../etc", "--stage", "toy"]) == 2
    assert "skyrange: error:" in capsys.readouterr().err
